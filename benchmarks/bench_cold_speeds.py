"""Cold solves from the built-in guess over a grid of speeds (both gaits).

Run:  python benchmarks/bench_cold_speeds.py [--from 0.2] [--to 1.0] [--step 0.05]
          [--gait heel-toe flat-foot] [--quality-speeds]

Each speed is solved from scratch (the built-in initial guess, no neighbour, no atlas:
``optimize_gait(v, gait, atlas=False)``, as for a robot without an atlas): prints status,
cost, λ*, seconds and the IPOPT iterations per stage. The built-in guess should work at
every speed in [0.2, 1.0] m/s: every status "optimal" or "infeasible" (λ* > 1), never
"failed", in agreement with the sweep's ranges (docs/results.md). ``--quality-speeds``:
the 12 speeds per gait of ``bench_quality.py`` instead of the grid. The last line gives
the median time per call (the first call of each gait includes building its NLP), the
issue's "cold from the built-in starts" figure (target <= 5 s on 2 cores with compiled
kernels).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from bipedopt import optimize_gait


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--from", dest="lo", type=float, default=0.2)
    parser.add_argument("--to", dest="hi", type=float, default=1.0)
    parser.add_argument("--step", type=float, default=0.05)
    parser.add_argument("--gait", nargs="+", default=["heel-toe", "flat-foot"])
    parser.add_argument("--quality-speeds", action="store_true",
                        help="the speeds of bench_quality.py (12 per gait), not the grid")
    args = parser.parse_args()
    grid = np.round(np.arange(args.lo, args.hi + 1e-9, args.step), 6)
    if args.quality_speeds:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        from bench_quality import SPEEDS
    counts: dict[str, int] = {}
    seconds: list[float] = []
    t_all = time.perf_counter()
    for gait in args.gait:
        for v in (SPEEDS[gait] if args.quality_speeds else grid):
            t = time.perf_counter()
            sol = optimize_gait(float(v), gait, atlas=False)
            seconds.append(time.perf_counter() - t)
            stages = " ".join(f"{s['stage']}:{s['iterations']}" for s in sol.stats["stages"])
            print(f"{gait:<10} {v:5.2f} {sol.status:<10} {sol.cost:8.1f} λ*={sol.limit_scale:6.3f} "
                  f"{seconds[-1]:5.1f} s  {stages}", flush=True)
            counts[sol.status] = counts.get(sol.status, 0) + 1
    print(f"{sum(counts.values())} cold solves in {time.perf_counter() - t_all:.0f} s: {counts}; "
          f"median {statistics.median(seconds):.2f} s per call")


if __name__ == "__main__":
    main()
