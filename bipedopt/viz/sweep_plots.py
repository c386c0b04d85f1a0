"""Fig. 8: the criterion (8) against walking speed, one line per gait, feasible ranges shaded.

Its companion (:func:`plot_limit_scales`): λ*(v) of each gait, and each joint's limit
scale alone at speeds about the ranges' ends -- which actuator ends each range; and the
trade-off between two actuators at one speed (:func:`plot_trade_off`).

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
    ax = _axes(ax, (7, 4.5))
    for r in results:
        plot_sweep(r, ax, color=GAIT_COLOURS.get(r.gait))
    ax.legend()
    ax.set_title("criterion (8) against walking speed (hollow: infeasible, at λ*)")
    ax.grid(alpha=0.3)
    return _saved(ax.figure, path)


JOINT_MARKERS = {"hip": "^", "knee": "s", "ankle": "D"}
"""The marker of each joint kind's limit scale in :func:`plot_limit_scales`."""


def plot_limit_scales(results, joint_scales=(), ax=None, path=None):
    """λ*(v) of each gait (lines) and each joint's limit scale alone (markers).

    A speed is feasible where λ* <= 1; the joint whose scale alone is smallest past a
    range's end is the actuator that ends it (a larger one of it alone extends the range
    the most). A joint whose limits alone cannot make the speed feasible (scale inf) is
    drawn hollow at the top of the axes.

    Args:
        results: the sweeps' results (their ``speeds``, ``limit_scale`` and ``gait``).
        joint_scales: rows with ``gait``, ``speed``, ``group`` (a joint kind; other groups
            are skipped) and ``scale``, e.g. those of
            :meth:`bipedopt.optimize.sizing.LimitScales.rows` or their CSV.
        ax: matplotlib axes (default: a new figure's).
        path: if given, the figure is also saved there.

    Returns:
        The figure.
    """
    import math

    import numpy as np

    ax = _axes(ax, (7, 4.5))
    for r in results:
        ax.plot(r.speeds, r.limit_scale, "-", color=GAIT_COLOURS.get(r.gait), lw=1.2,
                label=f"{r.gait}: λ* (every limit)")
    rows = [row for row in joint_scales if row["group"] in JOINT_MARKERS]
    finite = [float(row["scale"]) for row in rows if math.isfinite(float(row["scale"]))]
    top = max([*finite, *(np.nanmax(r.limit_scale) for r in results), 1.0]) * 1.08
    for joint, marker in JOINT_MARKERS.items():
        for gait in dict.fromkeys(row["gait"] for row in rows):
            mine = [row for row in rows if row["group"] == joint and row["gait"] == gait]
            v = np.array([float(row["speed"]) for row in mine])
            s = np.array([float(row["scale"]) for row in mine])
            inf = ~np.isfinite(s)
            colour = GAIT_COLOURS.get(gait)
            ax.plot(v[~inf], s[~inf], marker, color=colour, ms=5, ls="none",
                    label=f"{gait}: {joint} alone")
            ax.plot(v[inf], np.full(inf.sum(), top), marker, color=colour, mfc="none",
                    ms=5, ls="none")
    ax.axhline(1.0, color="0.3", lw=0.8, ls="--")
    ax.set_ylim(0.0, top * 1.02)
    ax.set_xlabel("walking speed v [m/s]")
    ax.set_ylabel("limit scale")
    ax.set_title("λ*(v), and the scale of one joint's limits alone (hollow at the top: none)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    return _saved(ax.figure, path)


def plot_trade_off(trade, ax=None, path=None):
    """The least limit of one actuator against another's at one speed, the others printed.

    Args:
        trade: a :class:`bipedopt.optimize.sizing.TradeOff` (or anything with its
            ``gait``, ``speed``, ``x_cell``, ``y_cell``, ``x`` and ``y``).
        ax: matplotlib axes (default: a new figure's).
        path: if given, the figure is also saved there.

    Returns:
        The figure.
    """
    import numpy as np

    ax = _axes(ax, (5, 4))
    x, y = np.asarray(trade.x, dtype=float), np.asarray(trade.y, dtype=float)
    ok = np.isfinite(y)
    ax.plot(x[ok], y[ok], "-o", ms=4, color=GAIT_COLOURS.get(trade.gait))
    ax.fill_between(x[ok], y[ok], y[ok].max(initial=0.0) * 1.15, alpha=0.1,
                    color=GAIT_COLOURS.get(trade.gait), label="feasible")
    units = {"torque": "N·m", "velocity": "rad/s", "power": "W"}
    for axis, cell in ((ax.set_xlabel, trade.x_cell), (ax.set_ylabel, trade.y_cell)):
        axis(f"{cell} limit [{units[cell.split('.')[0]]}]")
    ax.set_title(f"{trade.gait} at {trade.speed:g} m/s: least {trade.y_cell} limit\n"
                 f"against the {trade.x_cell} limit (the other limits printed)", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _saved(ax.figure, path)


def _axes(ax, figsize):
    """``ax``, or the axes of a new figure of ``figsize`` [in]."""
    import matplotlib.pyplot as plt

    return plt.subplots(figsize=figsize)[1] if ax is None else ax


def _saved(fig, path):
    """``fig``, also saved to ``path`` if given."""
    if path is not None:
        fig.savefig(path, dpi=120, bbox_inches="tight")
    return fig
