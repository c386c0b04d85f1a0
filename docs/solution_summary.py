"""Print the summaries of saved solutions, and the 0.9 m/s table of docs/results.md.

Usage:
    python docs/solution_summary.py               # the results.md table of both gaits at 0.9 m/s
    python docs/solution_summary.py --table A.npz [B.npz ...]   # that table for other files
    python docs/solution_summary.py A.npz [B.npz ...]           # a detailed summary of each

The table's files, docs/data/flat_foot_0.9.npz and docs/data/heel_toe_0.9.npz, are
written by ``python docs/make_figures.py`` (``optimize_gait(0.9, gait)`` and ``save``).
Every number comes from the file: the peaks are taken over its dense samples (the gait at
the printed limits when optimal, at the limit scale λ* when infeasible).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from bipedopt import load_solution

HERE = Path(__file__).resolve().parent
TABLE_FILES = (HERE / "data" / "flat_foot_0.9.npz", HERE / "data" / "heel_toe_0.9.npz")
ROLES = ("hip", "knee", "ankle")
SIDES = ("left", "right")


def _role_columns(robot) -> dict[str, list[int]]:
    """Columns of ``sol.tau`` of each joint role (both legs), from the robot's spec."""
    names = list(robot.actuated_joint_names)
    return {role: [names.index(getattr(robot.spec.leg(s), role)) for s in SIDES]
            for role in ROLES}


def peaks(sol) -> dict[str, tuple[float, float, float]]:
    """Peak |torque| [N.m], |joint speed| [rad/s] and |power| [W] per joint role.

    Returns:
        ``{role: (torque, speed, power)}``, each the largest over both legs and every
        dense sample, and under ``"limit " + role`` the Table IV limits in the same order.
    """
    robot = sol.robot
    speed = np.asarray(sol.v)[:, robot.actuated_v]
    tau = np.asarray(sol.tau)
    out = {}
    for role, cols in _role_columns(robot).items():
        out[role] = (float(np.abs(tau[:, cols]).max()), float(np.abs(speed[:, cols]).max()),
                     float(np.abs(tau[:, cols] * speed[:, cols]).max()))
        k = cols[0]
        out["limit " + role] = (float(robot.torque_limit[k]), float(robot.velocity_limit[k]),
                                float(robot.power_limit[k]))
    return out


def _impulse_row(sol) -> str:
    """Largest impulse component [N.s] at each impact, by the impact's label."""
    parts = []
    for imp in sol.impulses:
        biggest = max(float(np.abs(np.asarray(imp[s])[:2]).max()) for s in SIDES)
        parts.append(f"{imp['label']} {biggest:.2g}" if biggest < 1e-3 else
                     f"{imp['label']} {biggest:.2f}")
    return "; ".join(parts)


def table_rows(sol) -> list[tuple[str, str]]:
    """The (quantity, value) rows of one solution in the results.md table."""
    p = peaks(sol)
    rows = [("status", sol.status), ("cost (8) [N²·m·s]", f"{sol.cost:.1f}"),
            ("step length d [m]", f"{sol.step_length:.3f}"),
            ("step duration T [s]", f"{sol.duration:.3f}"),
            ("double support T_DS [s]", f"{sol.ds_duration:.3f}"),
            ("limit scale λ\\*", f"{sol.limit_scale:.3f}")]
    for role in ROLES:
        limit = p["limit " + role][0]
        rows.append((f"peak \\|Γ\\| {role} [N·m] (limit)", f"{p[role][0]:.1f} ({limit:g})"))
    for k, what in ((1, "speed"), (2, "power")):
        frac = max(p[r][k] / p["limit " + r][k] for r in ROLES)
        rows.append((f"largest joint {what} / its limit", f"{frac:.2f}"))
    rows.append(("violated at the printed limits", ", ".join(sol.violated) or "none"))
    rows.append(("largest impulse component per impact [N·s]", _impulse_row(sol)))
    return rows


def table(solutions) -> str:
    """Markdown table, one column per solution (by gait and speed)."""
    columns = [dict(table_rows(s)) for s in solutions]
    head = [f"{s.gait}, {s.speed:g} m/s" for s in solutions]
    lines = ["| quantity | " + " | ".join(head) + " |",
             "|---" * (len(head) + 1) + "|"]
    for quantity in columns[0]:
        lines.append(f"| {quantity} | " + " | ".join(c[quantity] for c in columns) + " |")
    return "\n".join(lines)


def summary(path: str | Path) -> None:
    """Print status, cost, step, limits, forces and impulses of the solution at ``path``."""
    sol = load_solution(path)
    robot = sol.robot
    print(f"## {path}: {sol!r}")
    print(f"status {sol.status}; cost {sol.cost:.1f}; d {sol.step_length:.4f} m; "
          f"T {sol.duration:.4f} s; T_DS {sol.ds_duration:.4f} s; limit scale "
          f"{sol.limit_scale:.4f}; knots {sol.knots}; iterations {sol.stats['iterations']}")
    print("max |torque| per joint [N.m] vs limit:")
    for k, name in enumerate(robot.actuated_joint_names):
        print(f"  {name:<12} {np.abs(sol.tau[:, k]).max():7.2f} / {robot.torque_limit[k]:5.1f}")
    for side in SIDES:
        fz = sol.foot_wrench[side][:, 1]
        on = fz != 0
        if on.any():
            ratio = np.abs(sol.foot_wrench[side][on, 0] / fz[on])
            print(f"  {side} foot: min normal force {fz[on].min():.2f} N, "
                  f"max |fx/fz| {ratio.max():.3f}")
    for imp in sol.impulses:
        print(f"  impact {imp['label']} at t = {imp['time']:.4f} s: left "
              f"{np.round(imp['left'], 4).tolist()} right {np.round(imp['right'], 4).tolist()}"
              " (ix, iz [N.s], m_y [N.m.s] at the sole)")
    print("smallest margins:", {k: round(v[0], 4) for k, v in sol.margins.items()})


def main(argv: list[str]) -> None:
    """Print the table (no arguments or ``--table FILES``) or the summary of each file."""
    if not argv or argv[0] == "--table":
        files = [Path(a) for a in argv[1:]] or list(TABLE_FILES)
        print(table([load_solution(f) for f in files]))
        return
    for path in argv:
        summary(path)


if __name__ == "__main__":
    main(sys.argv[1:])
