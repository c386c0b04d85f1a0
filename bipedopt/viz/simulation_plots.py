"""Figures of a forward simulation: tracking error, and torques against their limits.

Each function takes a :class:`~bipedopt.simulate.Simulation` and returns a
:class:`matplotlib.figure.Figure` built without ``pyplot``, as in :mod:`bipedopt.viz.plots`
(same colours: left leg blue, right leg red). The time axis is the records' start times;
double support (both feet carrying at least 1 N) is shaded; the steps walked are dotted
vertical lines (gid ``step``), pushes orange ones (gid ``push``) and a fall a red one
(gid ``fall``).
"""

from __future__ import annotations

import math

import numpy as np
from matplotlib.figure import Figure

from bipedopt.constraints import family
from bipedopt.robot.biped import SIDES
from bipedopt.viz.plots import COLOURS, MIN_LOAD, ROLES
from bipedopt.viz.simulation_page import PUSH_COLOUR
from bipedopt.viz.trajectory import robot_of

TRACKING_TARGET = 0.02
"""[rad] the joint tracking error a walk should stay below once its first step is walked
(issue 22's acceptance)."""
ROLE_STYLES = {"hip": "-", "knee": "--", "ankle": ":"}


def _shade_double_support(ax, sim) -> None:
    """Shade the records in which both feet carry at least :data:`MIN_LOAD`."""
    both = np.all([np.asarray(sim.wrench[s])[:, 1] >= MIN_LOAD for s in SIDES], axis=0)
    t, h = np.asarray(sim.t), np.asarray(sim.h)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], both.astype(int), [0]])))
    for start, stop in zip(edges[::2], edges[1::2], strict=True):
        ax.axvspan(t[start], t[stop - 1] + h[stop - 1], color="0.9", zorder=0, lw=0)


def _mark_events(ax, sim) -> None:
    """Vertical lines at the steps walked, the pushes and the fall."""
    for event in sim.events:
        if event.kind == "step":
            ax.axvline(event.time, color="0.4", ls=":", lw=0.9, gid="step")
        elif event.kind == "push":
            ax.axvline(event.time, color=PUSH_COLOUR, lw=1.2, gid="push")
    if sim.fell and math.isfinite(sim.fell_time):
        ax.axvline(sim.fell_time, color="r", lw=1.2, gid="fall")


def _time_axis(ax, sim) -> None:
    ax.set_xlim(0.0, max(sim.duration, 1e-9))
    ax.grid(True, alpha=0.3)


def _name(sim) -> str:
    return f"{sim.gait}, v = {sim.speed:.2f} m/s, {sim.controller} controller"


def plot_tracking_error(sim, bound: float = TRACKING_TARGET, fig: Figure | None = None
                        ) -> Figure:
    """Joint tracking error against time, with the bound it should stay below.

    Two axes: the recorded max over the actuated joints of ``|q - q_ref|`` [rad]
    (``Simulation.tracking_error``, the control tick's; gid ``max``) with the bound
    (dashed, gid ``bound``); each actuated joint's ``q - q_ref`` [rad] of every record
    (gid = the joint name).

    Args:
        sim: a :class:`~bipedopt.simulate.Simulation`.
        bound: the line drawn [rad] (default: the issue's 0.02 rad).
        fig: the figure to draw in (default: a new one).
    """
    robot = robot_of(sim)
    fig = fig or Figure(figsize=(8.0, 6.0), layout="constrained")
    top, bottom = fig.subplots(2, 1, sharex=True)
    t = np.asarray(sim.t)
    top.plot(t, sim.tracking_error, color="k", lw=1.2, gid="max",
             label="max over the joints |q - q_ref|")
    top.axhline(bound, color="r", ls="--", lw=0.9, gid="bound", label=f"{bound:g} rad")
    after = sim.max_tracking_error(after_step=1)
    top.set_title(f"{_name(sim)}: tracking error"
                  + (f" (max after step 1: {after:.4f} rad)" if math.isfinite(after) else ""))
    error = np.asarray(sim.q) - np.asarray(sim.q_ref)
    names = list(robot.actuated_joint_names)
    for side in SIDES:
        for role in ROLES:
            joint = getattr(robot.spec.leg(side), role)
            column = robot.actuated_v[names.index(joint)]
            bottom.plot(t, error[:, column], color=COLOURS[side], ls=ROLE_STYLES[role],
                        lw=1.0, gid=joint, label=joint)
    top.set_ylabel("max |q - q_ref| [rad]")
    top.set_ylim(0.0, 1.3 * max(bound, float(np.max(sim.tracking_error, initial=0.0))))
    bottom.set_ylabel("q - q_ref [rad]")
    bottom.set_xlabel("t [s]")
    for ax in (top, bottom):
        _shade_double_support(ax, sim)
        _mark_events(ax, sim)
        _time_axis(ax, sim)
        ax.legend(fontsize="small", loc="upper right", ncols=3)
    return fig


def plot_simulation_torques(sim, fig: Figure | None = None) -> Figure:
    """The simulated joint torques against their Table IV limits.

    Three axes (ankle, knee, hip), each with the left and right joint's torque (gid =
    the joint name, labelled with its limit use max |tau| / limit) and the limits
    ``+-Gamma_max`` (dashed, gid ``limit``).

    Args:
        sim: a :class:`~bipedopt.simulate.Simulation`.
        fig: the figure to draw in (default: a new one).
    """
    robot = robot_of(sim)
    torque = family("torque")
    limits = torque.limits(robot)
    fig = fig or Figure(figsize=(8.0, 7.0), layout="constrained")
    axes = fig.subplots(len(ROLES), 1, sharex=True)
    names = list(robot.actuated_joint_names)
    tau, t = np.asarray(sim.tau), np.asarray(sim.t)
    for ax, role in zip(axes, ROLES, strict=True):
        _shade_double_support(ax, sim)
        limit, peak = 0.0, 0.0
        for side in SIDES:
            joint = getattr(robot.spec.leg(side), role)
            k = names.index(joint)
            use = float(np.abs(tau[:, k]).max(initial=0.0)) / float(limits[k])
            ax.plot(t, tau[:, k], color=COLOURS[side], lw=1.0, gid=joint,
                    label=f"{joint} (use {use:.2f})")
            limit = max(limit, float(limits[k]))
            peak = max(peak, float(np.abs(tau[:, k]).max(initial=0.0)))
        for sign in (1, -1):
            ax.axhline(sign * limit, color="k", ls="--", lw=0.9, gid="limit",
                       label=f"{torque.equation} limit" if sign == 1 else None)
        _mark_events(ax, sim)
        ax.set_ylabel(f"{role} torque [N.m]")
        span = 1.15 * max(limit, peak)
        ax.set_ylim(-span, span)
        _time_axis(ax, sim)
        ax.legend(fontsize="small", loc="upper right", ncols=3)
    axes[-1].set_xlabel("t [s]")
    axes[0].set_title(f"{_name(sim)}: joint torques")
    return fig


__all__ = ["TRACKING_TARGET", "plot_simulation_torques", "plot_tracking_error"]
