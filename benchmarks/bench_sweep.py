"""Benchmark the two-gait speed sweep (paper Fig. 8) and its growth with the speed count.

Run:  python benchmarks/bench_sweep.py [--from 0.1] [--to 1.2] [--step 0.01] [--jobs 2]
          [--chain-length 10] [--out points.csv] [--no-relax]
      python benchmarks/bench_sweep.py --growth      # one gait, the range at 4x and 2x
                                                      # the step: N and 2N speeds

Prints wall time, points solved, relaxation rounds, feasible intervals and seconds per
point.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from bipedopt.optimize.sweep import sweep_gaits
from bipedopt.optimize.sweep.continuation import CHAIN_LENGTH


def run(gaits, speeds, jobs: int, resolution: float, chain_length: int = CHAIN_LENGTH,
        out=None, relax: bool = True) -> float:
    """Sweep ``gaits`` as ``bipedopt sweep --jobs`` does: one process pool for all."""
    t = time.perf_counter()
    results = sweep_gaits(gaits, speeds, jobs=jobs, resolution=resolution,
                          chain_length=chain_length, out=out, progress=False, relax=relax)
    for gait, res in zip(gaits, results, strict=True):
        n = len(res.points)
        solved = sum(p.seconds for p in res.points)
        print(f"{gait:<10} {n:4d} points ({solved:.0f} s of solves), "
              f"{res.relaxation_rounds} relaxation rounds  intervals "
              f"{res.feasible_intervals()}  "
              f"ends {[(e['end'], e['families']) for e in res.binding_at_ends()]}")
    return time.perf_counter() - t


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--from", dest="lo", type=float, default=0.10)
    parser.add_argument("--to", dest="hi", type=float, default=1.20)
    parser.add_argument("--step", type=float, default=0.01)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--resolution", type=float, default=0.005)
    parser.add_argument("--chain-length", type=int, default=CHAIN_LENGTH,
                        help="speeds per continuation chain (the work unit)")
    parser.add_argument("--out", default=None,
                        help="keep the points in this CSV (a fresh file: no resumption)")
    parser.add_argument("--no-relax", dest="relax", action="store_false",
                        help="keep the chains' records (no relaxation to a fixed point)")
    parser.add_argument("--growth", action="store_true")
    parser.add_argument("--full", action="store_true",
                        help="--growth: also time the range at the full step (4N speeds)")
    args = parser.parse_args()
    speeds = np.round(np.arange(args.lo, args.hi + 1e-9, args.step), 6)
    if args.growth:
        # the same range at 4x and 2x the step (and 1x with --full): N, 2N (4N) speeds,
        # one gait, no bisection
        for factor in (4, 2, 1) if args.full else (4, 2):
            sub = np.round(np.arange(args.lo, args.hi + 1e-9, factor * args.step), 6)
            t = run(["heel-toe"], sub, args.jobs, 0.0, args.chain_length, relax=args.relax)
            print(f"step {factor * args.step:.3f}: {len(sub)} speeds: {t:.1f} s "
                  f"({t / len(sub):.2f} s per speed)")
        return
    if args.out and Path(args.out).exists():
        parser.error(f"--out {args.out} exists: the benchmark times a sweep from scratch")
    t = run(["flat-foot", "heel-toe"], speeds, args.jobs, args.resolution, args.chain_length,
            args.out, args.relax)
    target = 180 if args.relax else 120
    print(f"two-gait sweep of {len(speeds)} speeds: {t:.1f} s (target <= {target} s)")


if __name__ == "__main__":
    main()
