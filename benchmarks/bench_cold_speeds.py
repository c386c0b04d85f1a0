"""Cold solves from the built-in guess over a grid of speeds (both gaits).

Run:  python benchmarks/bench_cold_speeds.py [--from 0.2] [--to 1.0] [--step 0.05]
          [--gait heel-toe flat-foot]

Each speed is solved from scratch (the built-in initial guess, no neighbour), as
``optimize_gait(v, gait)`` does for a user: prints status, cost, λ*, seconds and the
IPOPT iterations per stage. The issue asks that the built-in guess work at every speed
in [0.2, 1.0] m/s: every status should be "optimal" or "infeasible" (λ* > 1), never
"failed", and agree with the sweep's ranges (docs/results.md).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from bipedopt import optimize_gait


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--from", dest="lo", type=float, default=0.2)
    parser.add_argument("--to", dest="hi", type=float, default=1.0)
    parser.add_argument("--step", type=float, default=0.05)
    parser.add_argument("--gait", nargs="+", default=["heel-toe", "flat-foot"])
    args = parser.parse_args()
    speeds = np.round(np.arange(args.lo, args.hi + 1e-9, args.step), 6)
    counts: dict[str, int] = {}
    t_all = time.perf_counter()
    for gait in args.gait:
        for v in speeds:
            t = time.perf_counter()
            sol = optimize_gait(float(v), gait, atlas=False)
            stages = " ".join(f"{s['stage']}:{s['iterations']}" for s in sol.stats["stages"])
            print(f"{gait:<10} {v:5.2f} {sol.status:<10} {sol.cost:8.1f} λ*={sol.limit_scale:6.3f} "
                  f"{time.perf_counter() - t:5.1f} s  {stages}", flush=True)
            counts[sol.status] = counts.get(sol.status, 0) + 1
    print(f"{sum(counts.values())} cold solves in {time.perf_counter() - t_all:.0f} s: {counts}")


if __name__ == "__main__":
    main()
