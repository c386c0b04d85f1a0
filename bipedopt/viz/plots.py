"""The paper's figures of one step: stick diagram, foot angles, torques, ground reactions.

Each function takes a :class:`~bipedopt.GaitSolution` and returns a
:class:`matplotlib.figure.Figure`. The figures are built without ``pyplot``
(no global state; they render with the Agg backend), so ``fig.savefig(path)``
writes PNG/SVG/PDF in scripts and they display inline in notebooks.

Colours follow the robot's URDF: left leg (leg 1 of the paper) blue, right leg
(leg 2) red, trunk grey. Double-support intervals are shaded.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
from matplotlib.figure import Figure

from bipedopt.constraints import family
from bipedopt.exceptions import ParameterError
from bipedopt.robot.biped import PAPER_COORDINATES, SIDES
from bipedopt.viz.trajectory import robot_of

COLOURS = {"left": (0.20, 0.40, 0.85), "right": (0.85, 0.25, 0.20), "trunk": (0.45, 0.45, 0.45)}
LEG_NUMBER = {"left": 1, "right": 2}
ROLES = ("ankle", "knee", "hip")
FIGURES = ("stick", "feet", "torques", "reactions")
"""Names of the figures :func:`save_figures` writes."""
MIN_LOAD = 1.0  # [N] a foot with less normal force counts as off the ground


def _shade_phases(ax, solution, label: bool = False) -> None:
    """Shade the double-support samples of ``solution`` on time axes ``ax``."""
    t, phase = np.asarray(solution.t), np.asarray(solution.phase).astype(str)
    start = 0
    for i in range(1, len(t) + 1):
        if i == len(t) or phase[i] != phase[start]:
            if "double" in phase[start]:
                ax.axvspan(t[start], t[i - 1], color="0.9", zorder=0,
                           label="double support" if label else None)
                label = False
            start = i


def _time_axis(ax, solution) -> None:
    ax.set_xlim(float(solution.t[0]), float(solution.t[-1]))
    ax.grid(True, alpha=0.3)


def _check_count(name: str, value, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < minimum:
        raise ParameterError(name, value, f"an integer >= {minimum}")
    return int(value)


def stick_points(robot, q) -> dict[str, np.ndarray]:
    """Sagittal (x, z) points [m] of the stick figure at Pinocchio configuration ``q``.

    Returns:
        ``"left"``/``"right"``: hip, knee, ankle, heel, toe, ankle (6 x 2);
        ``"trunk"``: hip and the trunk's top, drawn at twice its centre of mass (2 x 2).
    """
    model, data = robot.model, robot.model.createData()
    pin.framesForwardKinematics(model, data, robot.check_q(q))
    out = {}
    for side in SIDES:
        hip, knee, ankle = (data.oMi[j].translation for j in robot.joint_ids[side])
        frames = robot.frame_ids[side]
        heel, toe = data.oMf[frames["heel"]].translation, data.oMf[frames["toe"]].translation
        out[side] = np.array([hip, knee, ankle, heel, toe, ankle])[:, [0, 2]]
    trunk = robot.base_joint_ids[2]
    hip = data.oMi[trunk].translation
    top = data.oMi[trunk].act(2.0 * model.inertias[trunk].lever)
    out["trunk"] = np.array([hip, top])[:, [0, 2]]
    return out


def plot_stick(solution, count: int = 12, ax=None) -> Figure:
    """Stick diagram of one step (the paper's Figs. 9 and 10).

    The robot is drawn at ``count`` equally spaced instants of [0, T], later
    instants darker; the ground is the line z = 0.

    Args:
        solution: a :class:`~bipedopt.GaitSolution`.
        count: number of instants (>= 2).
        ax: axes to draw in (default: a new figure).

    Returns:
        The figure. Each instant k adds three lines with gid ``stick-<k>-left``,
        ``stick-<k>-right`` and ``stick-<k>-trunk``.
    """
    count = _check_count("count", count, 2)
    robot = robot_of(solution)
    new = ax is None
    fig, ax = _figure_axes(ax, (8.0, 4.0))
    t = np.asarray(solution.t)
    times = np.linspace(t[0], t[-1], count)
    xs = []
    for k, tk in enumerate(times):
        q = np.array([np.interp(tk, t, solution.q[:, j]) for j in range(robot.model.nq)])
        alpha = 0.35 + 0.65 * k / (count - 1)
        for part, pts in stick_points(robot, q).items():
            (line,) = ax.plot(pts[:, 0], pts[:, 1], color=COLOURS[part], alpha=alpha,
                              lw=2.0 if part == "trunk" else 1.3, solid_capstyle="round")
            line.set_gid(f"stick-{k}-{part}")
            xs.append(pts[:, 0])
    xs = np.concatenate(xs)
    ground = ax.axhline(0.0, color="k", lw=1.0)
    ground.set_gid("ground")
    ax.set_xlim(xs.min() - 0.05, xs.max() + 0.05)
    if new:  # a figure about as wide as the drawing (plus legend and labels)
        z_top = max(float(line.get_ydata().max()) for line in ax.lines
                    if str(line.get_gid()).startswith("stick"))
        aspect = (z_top + 0.1) / (xs.max() - xs.min() + 0.1)
        fig.set_size_inches(max(6.0, 4.2 / aspect + 1.0), 5.0)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("z [m]")
    ax.set_title(f"{_name(solution)}: one step\n{count} instants over "
                 f"T = {solution.duration:.3f} s, d = {solution.step_length:.3f} m")
    ax.plot([], [], color=COLOURS["left"], label="leg 1 (left)")
    ax.plot([], [], color=COLOURS["right"], label="leg 2 (right)")
    ax.legend(loc="upper left", fontsize="small")
    return fig


def plot_feet(solution, ax=None) -> Figure:
    """Foot orientations qf1 and qf2 over one step (the paper's Figs. 11 and 13).

    Absolute angles of the paper's coordinates (counter-clockwise positive, toe up).

    Returns:
        The figure: one axes with the lines ``qf1`` (leg 1, left) and ``qf2``.
    """
    robot = robot_of(solution)
    fig, ax = _figure_axes(ax, (7.0, 3.5))
    qp = np.asarray(solution.q) @ robot.model_to_paper.T
    _shade_phases(ax, solution, label=True)
    for side, name in (("left", "qf1"), ("right", "qf2")):
        ax.plot(solution.t, qp[:, PAPER_COORDINATES.index(name)], color=COLOURS[side],
                label=f"{name} (leg {LEG_NUMBER[side]}, {side})", gid=name)
    _time_axis(ax, solution)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("foot angle [rad]")
    ax.set_title(f"{_name(solution)}: foot orientations")
    ax.legend(fontsize="small")
    return fig


def plot_torques(solution, fig: Figure | None = None) -> Figure:
    """Joint torques over one step with the Table IV limits (the paper's Figs. 12 and 14).

    Returns:
        The figure: three axes (ankle, knee, hip), each with the left and right
        joint's torque (gid = the joint name) and the limits ``+-Gamma_max`` (dashed,
        gid ``limit``).
    """
    robot = robot_of(solution)
    torque = family("torque")
    limits = torque.limits(robot)
    fig = fig or Figure(figsize=(7.0, 7.0), layout="constrained")
    axes = fig.subplots(len(ROLES), 1, sharex=True)
    names = list(robot.actuated_joint_names)
    tau = np.asarray(solution.tau)
    for ax, role in zip(axes, ROLES, strict=True):
        _shade_phases(ax, solution)
        limit, peak = 0.0, 0.0
        for side in SIDES:
            joint = getattr(robot.spec.leg(side), role)
            k = names.index(joint)
            ax.plot(solution.t, tau[:, k], color=COLOURS[side], label=f"{joint}", gid=joint)
            limit = max(limit, float(limits[k]))
            peak = max(peak, float(np.abs(tau[:, k]).max(initial=0.0)))
        for sign in (1, -1):
            ax.axhline(sign * limit, color="k", ls="--", lw=0.9, gid="limit",
                       label=f"{torque.equation} limit" if sign == 1 else None)
        ax.set_ylabel(f"{role} torque [N.m]")
        span = 1.15 * max(limit, peak)
        ax.set_ylim(-span, span)
        _time_axis(ax, solution)
        ax.legend(fontsize="small", loc="upper right", ncols=3)
    axes[-1].set_xlabel("t [s]")
    axes[0].set_title(f"{_name(solution)}: joint torques")
    return fig


def sole_centre_of_pressure(solution) -> dict[str, np.ndarray]:
    r"""Centre of pressure of each foot along its sole [m], NaN off the ground.

    Signed distance ahead of the sole point under the ankle, in the foot's frame
    (``-l_f`` at the heel, ``L_f - l_f`` at the toe); eq. (31) requires it inside.

    .. math:: l = -m_y / f_{z,\text{foot}}, \quad f_\text{foot} = R^T f

    with R the rotation of the ``<side>_sole`` frame (the wrench is in world axes).
    """
    robot = robot_of(solution)
    model, data = robot.model, robot.model.createData()
    out = {s: np.full(len(solution.t), np.nan) for s in SIDES}
    for i, q in enumerate(np.asarray(solution.q)):
        pin.framesForwardKinematics(model, data, q)
        for side in SIDES:
            fx, fz, my = solution.foot_wrench[side][i]
            if fz < MIN_LOAD:
                continue
            R = data.oMf[robot.frame_ids[side]["sole"]].rotation
            f_foot = R.T @ np.array([fx, 0.0, fz])
            out[side][i] = -my / f_foot[2]
    return out


def plot_reactions(solution, fig: Figure | None = None) -> Figure:
    """Ground reactions over one step: forces, friction ratio, centre of pressure.

    Four axes, each with one line per foot (gid ``<quantity>-<side>``):
    normal force f_z [N]; tangential force f_x [N]; friction ratio |f_x| / f_z with
    the friction coefficient mu (gid ``mu``); centre of pressure along the sole [m]
    with the heel and toe (gid ``heel``, ``toe``). Ratios and CoP are drawn only
    where the foot carries at least 1 N.
    """
    robot = robot_of(solution)
    fig = fig or Figure(figsize=(7.0, 8.5), layout="constrained")
    axes = fig.subplots(4, 1, sharex=True)
    t = np.asarray(solution.t)
    cop = sole_centre_of_pressure(solution)
    peak_ratio = 0.0
    for side in SIDES:
        w = np.asarray(solution.foot_wrench[side])
        loaded = w[:, 1] >= MIN_LOAD
        ratio = np.where(loaded, np.abs(w[:, 0]) / np.where(loaded, w[:, 1], 1.0), np.nan)
        peak_ratio = max(peak_ratio, float(np.nanmax(ratio, initial=0.0)))
        style = {"color": COLOURS[side], "label": f"{side} foot (leg {LEG_NUMBER[side]})"}
        axes[0].plot(t, w[:, 1], gid=f"normal-{side}", **style)
        axes[1].plot(t, w[:, 0], gid=f"tangential-{side}", **style)
        axes[2].plot(t, ratio, gid=f"friction-{side}", **style)
        axes[3].plot(t, cop[side], gid=f"cop-{side}", **style)
    axes[2].axhline(robot.friction, color="k", ls="--", lw=0.9, gid="mu",
                    label=f"mu = {robot.friction:g} ({family('friction').equation})")
    axes[3].axhline(-robot.foot.heel, color="k", ls="--", lw=0.9, gid="heel", label="heel")
    axes[3].axhline(robot.foot.toe, color="k", ls=":", lw=0.9, gid="toe", label="toe")
    labels = ("normal force f_z [N]", "tangential force f_x [N]", "|f_x| / f_z [-]",
              "CoP ahead of ankle [m]")
    for ax, label in zip(axes, labels, strict=True):
        _shade_phases(ax, solution)
        _time_axis(ax, solution)
        ax.set_ylabel(label)
        ax.legend(fontsize="small", loc="upper right", ncols=3)
    axes[2].set_ylim(0.0, max(1.5 * robot.friction, min(3.0 * robot.friction, 1.1 * peak_ratio)))
    axes[3].set_ylim(-1.3 * robot.foot.heel, 1.15 * robot.foot.toe)
    axes[-1].set_xlabel("t [s]")
    axes[0].set_title(f"{_name(solution)}: ground reactions")
    return fig


def save_figures(solution, directory: str | Path, formats=("png",), dpi: int = 120
                 ) -> list[Path]:
    """Write the four figures to ``directory`` as ``<figure>.<format>``.

    Args:
        solution: a :class:`~bipedopt.GaitSolution`.
        directory: output directory (created).
        formats: file formats (``"png"``, ``"svg"``, ``"pdf"``).
        dpi: resolution of raster formats.

    Returns:
        The paths written, in :data:`FIGURES` order.
    """
    directory = Path(directory)
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ParameterError("directory", str(directory), "a directory that can be created",
                             f"({err})") from err
    makers = {"stick": plot_stick, "feet": plot_feet, "torques": plot_torques,
              "reactions": plot_reactions}
    paths = []
    for name in FIGURES:
        fig = makers[name](solution)
        for fmt in formats:
            path = directory / f"{name}.{fmt}"
            fig.savefig(path, dpi=dpi)
            paths.append(path)
    return paths


def _figure_axes(ax, size):
    if ax is not None:
        return ax.figure, ax
    fig = Figure(figsize=size, layout="constrained")
    return fig, fig.add_subplot()


def _name(solution) -> str:
    return f"{solution.gait}, v = {solution.speed:.2f} m/s"
