"""Print the Fig. 8 summary of a two-gait sweep CSV: the table of docs/results.md.

Run: ``python docs/sweep_table.py [SWEEP.csv]`` (default docs/data/sweep_0.01.csv).
Prints each gait's feasible intervals, the families at each range end, the holes
(speeds inside a range whose solve or certification failed), the speed of the
gait-1 cost minimum and the crossover speed above which gait 2 is cheaper.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from bipedopt import SweepResult

HERE = Path(__file__).resolve().parent


def _optimal(res: SweepResult) -> tuple[np.ndarray, np.ndarray]:
    ok = np.asarray(res.status) == "optimal"
    return np.asarray(res.speeds)[ok], np.asarray(res.cost)[ok]


def main(argv: list[str]) -> None:
    """Print the summary of the sweep file ``argv[0]``."""
    path = Path(argv[0]) if argv else HERE / "data" / "sweep_0.01.csv"
    results = {g: SweepResult.load(path, g) for g in ("flat-foot", "heel-toe")}
    for gait, res in results.items():
        status = np.asarray(res.status)
        counts = {s: int(np.sum(status == s)) for s in ("optimal", "infeasible", "failed")}
        print(f"{gait}: {len(res.points)} points {counts}")
        print(f"  feasible intervals {res.feasible_intervals()}")
        for e in res.binding_at_ends():
            print(f"  {e['end']:>4} end {e['speed']:.3f}: beyond {e['beyond']} "
                  f"{', '.join(e['families'])}; failed in between {e['failed']}")
        v, c = _optimal(res)
        k = int(np.argmin(c))
        print(f"  cost minimum {c[k]:.1f} at {v[k]:.3f} m/s")
    v1, c1 = _optimal(results["flat-foot"])
    v2, c2 = _optimal(results["heel-toe"])
    common = np.intersect1d(np.round(v1, 6), np.round(v2, 6))
    cheaper = [s for s in common if c2[np.isclose(v2, s)][0] < c1[np.isclose(v1, s)][0]]
    if cheaper:
        print(f"gait 2 cheaper than gait 1 at {len(cheaper)} of {len(common)} common speeds, "
              f"from {min(cheaper):.3f} m/s; both feasible up to {max(common):.3f}")


if __name__ == "__main__":
    main(sys.argv[1:])
