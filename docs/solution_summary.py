"""Print the docs/results.md summary of saved solutions.

Usage: python docs/solution_summary.py a.npz [b.npz ...]
"""

import sys

import numpy as np

from bipedopt import load_solution


def summary(path: str) -> None:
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
    for side in ("left", "right"):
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


if __name__ == "__main__":
    for p in sys.argv[1:]:
        summary(p)
