"""optimize_gait(v, starts=16) on one worker and on two (ProcessPoolExecutor(2)).

Run:  python benchmarks/bench_starts.py [--quick] [--starts 16] [--gait heel-toe flat-foot]

For each gait at two speeds (``--quick``: one), the multi-start solve runs in this
process (one worker, the starts one after the other) and on a pool of two processes
(kept for all speeds, so its workers reuse their built problems after the first).
Prints per run: status, cost, the cost the reference start alone reaches (the cold
``optimize_gait(v)``), the number of distinct local optima, and the wall time; then the
optima of the one-worker run (status, cost, d, T_DS, λ*, how many starts reached each).
Both runs must agree to the last bit (the starts are independent work units).
"""

from __future__ import annotations

import argparse
import time
from concurrent.futures import ProcessPoolExecutor

from bipedopt import optimize_gait

SPEEDS = {"heel-toe": (0.8, 0.4), "flat-foot": (0.4, 0.65)}  # [m/s] (--quick: the first)


def run(v: float, gait: str, starts: int, executor=None):
    """One multi-start solve and its wall time [s]."""
    t = time.perf_counter()
    sol = optimize_gait(v, gait, starts=starts, executor=executor, atlas=False)
    return sol, time.perf_counter() - t


def reference_cost(sol) -> str:
    """The cost the reference start reached (the cold single-start answer)."""
    hit = next(o for o in sol.optima if "reference" in o.found_by)
    return f"{hit.cost:8.1f} ({hit.status})"


def line(label: str, sol, seconds: float) -> str:
    return (f"  {label:<10} {sol.status:<10} cost {sol.cost:8.1f}  reference start "
            f"{reference_cost(sol)}  {len(sol.optima):2d} optima  {seconds:6.1f} s  "
            f"(best: {sol.stats['starts']['best']!r})")


def print_optima(sol) -> None:
    for o in sol.optima:
        print(f"      {o.status:<10} cost {o.cost:8.1f}  d {o.step_length:.3f} m  "
              f"T_DS {o.ds_duration:.3f} s  λ* {o.limit_scale:6.3f}  "
              f"{len(o.found_by):2d} starts (kept: {o.start.name!r}, {o.iterations} it, "
              f"{o.seconds:.1f} s)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="one speed per gait")
    parser.add_argument("--starts", type=int, default=16)
    parser.add_argument("--gait", nargs="+", default=list(SPEEDS))
    args = parser.parse_args()
    totals = {"one worker": 0.0, "two workers": 0.0}
    t_all = time.perf_counter()
    with ProcessPoolExecutor(2) as pool:
        for gait in args.gait:
            for v in SPEEDS[gait][:1] if args.quick else SPEEDS[gait]:
                print(f"{gait} {v:.2f} m/s, starts={args.starts}", flush=True)
                one, t_one = run(v, gait, args.starts)
                print(line("one worker", one, t_one), flush=True)
                two, t_two = run(v, gait, args.starts, pool)
                print(line("two", two, t_two), flush=True)
                same = one.x.tobytes() == two.x.tobytes() and [
                    (o.cost, o.found_by) for o in one.optima] == [
                    (o.cost, o.found_by) for o in two.optima]
                print(f"  same result on both: {same}; speed-up {t_one / t_two:.2f}")
                print_optima(one)
                totals["one worker"] += t_one
                totals["two workers"] += t_two
    print(f"total: one worker {totals['one worker']:.0f} s, two workers "
          f"{totals['two workers']:.0f} s ({time.perf_counter() - t_all:.0f} s in all)")


if __name__ == "__main__":
    main()
