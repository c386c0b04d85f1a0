"""Print the Fig. 8 summary of a two-gait sweep CSV: the tables of docs/results.md.

Run: ``python docs/sweep_table.py [SWEEP.csv]`` (default docs/data/sweep_0.01.csv).
Prints, as markdown, the comparison with the paper (feasible ranges, what ends them,
the cost minima, the crossover above which gait 2 is cheaper, T_DS), then the cost at a
few speeds. Every value is read from the CSV (each speed's best record); the paper's
column is its Section 6 text and Fig. 8.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from bipedopt import SweepResult

HERE = Path(__file__).resolve().parent
GAITS = ("flat-foot", "heel-toe")
PAPER = {"range flat-foot": "[0.22, 1.0]", "range heel-toe": "[0.5, 0.94]",
         "minimum flat-foot": "≈ 0.36 m/s", "minimum heel-toe": "not stated",
         "crossover": "≈ 0.55 m/s", "tds flat-foot": "≈ 0.12 s at 0.9 m/s (Fig. 12)",
         "tds heel-toe": "≈ 0.04 s at 0.9 m/s (Fig. 13)",
         "end": "actuator power, or the unilateral contact (text)",
         "low": "no solution found (text)"}
COST_SPEEDS = (0.1, 0.25, 0.36, 0.5, 0.55, 0.6, 0.7, 0.72, 0.8, 0.9, 0.92)


def _optimal(res: SweepResult) -> list:
    return [p for p in res.points if p.status == "optimal"]


def _at(res: SweepResult, speed: float):
    return next((p for p in res.points if abs(p.speed - speed) < 1e-9), None)


def _range_rows(gait: str, res: SweepResult) -> list[tuple[str, str, str]]:
    """Feasible range, the λ* either side of its high end, the families that end it."""
    ends = res.binding_at_ends()
    intervals = ", ".join(f"[{lo:g}, {hi:g}]" for lo, hi in res.feasible_intervals())
    high = [e for e in ends if e["end"] == "high"][-1]
    last = _at(res, high["speed"])
    beyond = _at(res, high["beyond"]) if high["beyond"] is not None else None
    end = f"λ\\* {last.limit_scale:.3f} at {last.speed:g}"
    if beyond is not None:
        end += (f"; {beyond.speed:g} infeasible, λ\\* {beyond.limit_scale:.3f}, violated: "
                f"{', '.join(beyond.binding)}")
    low = min(p.speed for p in _optimal(res))
    return [(f"{gait}: feasible range [m/s]", PAPER[f"range {gait}"], intervals),
            (f"{gait}: high end", PAPER["end"], end),
            (f"{gait}: low end", PAPER["low"],
             f"optimal at {low:g}, the sweep's lowest speed")]


def _minimum_row(gait: str, res: SweepResult) -> tuple[str, str, str]:
    pts = _optimal(res)
    best = min(pts, key=lambda p: p.cost)
    return (f"{gait}: cost minimum", PAPER[f"minimum {gait}"],
            f"{best.cost:.1f} at {best.speed:g} m/s")


def _tds_row(gait: str, res: SweepResult) -> tuple[str, str, str]:
    tds = [p.ds_duration for p in _optimal(res)]
    return (f"{gait}: T_DS over the range [s]", PAPER[f"tds {gait}"],
            f"{min(tds):.3f} - {max(tds):.3f}")


def _crossover_row(flat: SweepResult, heel: SweepResult) -> tuple[str, str, str]:
    """The lowest speed above which gait 2 is cheaper at every speed both reach."""
    c1 = {round(p.speed, 6): p.cost for p in _optimal(flat)}
    c2 = {round(p.speed, 6): p.cost for p in _optimal(heel)}
    common = sorted(set(c1) & set(c2))
    k = len(common)
    while k > 0 and c2[common[k - 1]] < c1[common[k - 1]]:
        k -= 1
    if k == len(common):
        return ("crossover: gait 2 cheaper above", PAPER["crossover"], "none")
    cross = common[k]
    text = (f"{cross:g} m/s ({c2[cross]:.1f} vs {c1[cross]:.1f}): gait 2 cheaper at all "
            f"{len(common) - k} common speeds from {cross:g} to {common[-1]:g}")
    if k > 0:
        below = [v for v in common[:k] if c1[v] <= c2[v]]
        text += (f", gait 1 at {len(below)} of the {k} below "
                 f"({common[k - 1]:g}: {c2[common[k - 1]]:.1f} vs {c1[common[k - 1]]:.1f})")
    return ("crossover: gait 2 cheaper above", PAPER["crossover"], text)


def comparison(results: dict[str, SweepResult]) -> str:
    """Markdown table: quantity | paper | bipedopt."""
    rows = []
    for gait in GAITS:
        rows += _range_rows(gait, results[gait])
    rows += [_minimum_row(g, results[g]) for g in GAITS]
    rows.append(_crossover_row(results["flat-foot"], results["heel-toe"]))
    rows += [_tds_row(g, results[g]) for g in GAITS]
    lines = ["| | paper | bipedopt (paper's knots, printed limits) |", "|---|---|---|"]
    lines += [f"| {a} | {b} | {c} |" for a, b, c in rows]
    return "\n".join(lines)


def costs(results: dict[str, SweepResult]) -> str:
    """Markdown table of the cost (8) [N²·m·s] at ``COST_SPEEDS`` (status when not optimal)."""
    lines = ["| v [m/s] | " + " | ".join(f"{v:g}" for v in COST_SPEEDS) + " |",
             "|---" * (len(COST_SPEEDS) + 1) + "|"]
    for gait in GAITS:
        cells = []
        for v in COST_SPEEDS:
            p = _at(results[gait], v)
            cells.append("-" if p is None else f"{p.cost:.0f}" if p.status == "optimal"
                         else f"({p.status})")
        lines.append(f"| {gait} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str]) -> None:
    """Print the tables of the sweep file ``argv[0]``."""
    path = Path(argv[0]) if argv else HERE / "data" / "sweep_0.01.csv"
    results = {g: SweepResult.load(path, g) for g in GAITS}
    for gait, res in results.items():
        status = np.asarray(res.status)
        counts = {s: int(np.sum(status == s)) for s in ("optimal", "infeasible", "failed")}
        print(f"{gait}: {len(res.points)} speeds {counts}")
    print()
    print(comparison(results))
    print()
    print(costs(results))


if __name__ == "__main__":
    main(sys.argv[1:])
