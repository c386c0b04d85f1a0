"""Fig. 8: the criterion (8) against walking speed, one line per gait, feasible ranges shaded.

The functions draw sweep results they are given (a
:class:`bipedopt.optimize.sweep.SweepResult`, or anything with its ``gait``, ``speeds``,
``cost``, ``status`` and ``feasible_intervals()``); they import nothing from
:mod:`bipedopt.optimize`, which sits below the figures.
"""

from __future__ import annotations

GAIT_COLOURS = {"flat-foot": "tab:green", "heel-toe": "tab:red"}
"""The paper's colour of each gait in Fig. 8."""


def plot_sweep(result, ax=None, label: str | None = None, color=None):
    """Cost (8) against speed of one sweep, feasible points filled, the others hollow.

    Args:
        result: the sweep's result.
        ax: matplotlib axes (default: a new figure's).
        label: legend label (default: the gait's name).
        color: line colour (default: matplotlib's next).

    Returns:
        The axes.
    """
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(6, 4))
    ok = result.status == "optimal"
    line = ax.plot(result.speeds[ok], result.cost[ok], "-o", ms=3, color=color,
                   label=label or result.gait)[0]
    if (~ok).any():
        ax.plot(result.speeds[~ok], result.cost[~ok], "o", mfc="none", ms=3,
                color=line.get_color(), alpha=0.5)
    for lo, hi in result.feasible_intervals():
        ax.axvspan(lo, hi, color=line.get_color(), alpha=0.08)
    ax.set_xlabel("walking speed v [m/s]")
    ax.set_ylabel("criterion (8) [N²·m·s]")
    return ax


def plot_sweeps(results, ax=None, path=None):
    """Fig. 8: the criterion against speed for several gaits, feasible ranges shaded.

    Args:
        results: the sweeps' results, one line each (:data:`GAIT_COLOURS`).
        ax: matplotlib axes (default: a new figure's).
        path: if given, the figure is also saved there.

    Returns:
        The figure.
    """
    import matplotlib.pyplot as plt

    fig = None
    if ax is None:
        fig, ax = plt.subplots(figsize=(7, 4.5))
    for r in results:
        plot_sweep(r, ax, color=GAIT_COLOURS.get(r.gait))
    ax.legend()
    ax.set_title("criterion (8) against walking speed (hollow: infeasible, at λ*)")
    ax.grid(alpha=0.3)
    fig = fig or ax.figure
    if path is not None:
        fig.savefig(path, dpi=120, bbox_inches="tight")
    return fig
