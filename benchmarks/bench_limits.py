"""The time of ``limit_scales`` and ``size_actuators`` (bipedopt.optimize.sizing).

Run:  python benchmarks/bench_limits.py [--gait flat-foot] [--scales-speed 0.9]
          [--family] [--size-speed 1.0] [--check-speeds 0.8] [--no-certify]

Times, each after its default solve (timed too, the start every part shares):

1. ``limit_scales(v, gait, by="joint")`` (and with ``--family`` ``by="family"``, whose
   velocity and power groups at flat-foot 0.9 m/s take several hundred IPOPT iterations
   each to end locally infeasible) at ``--scales-speed``: each group's solve and
   certification, with its scale;
2. ``size_actuators(gait, v_max)`` at ``--size-speed``: the sizing NLP (build, IPOPT and
   the samples added where the sized gait fails between samples), then its certification
   on the sized robot at ``v_max``, at ``--check-speeds`` (default 0.8 m/s alone; the
   library's default is every 0.1 m/s) and each binding limit's scale alone.

Printed: the seconds of each stage and the results (scales, sized limits, statuses).
Kernels stay on CasADi's virtual machine unless ``BIPEDOPT_COMPILE`` says otherwise.
"""

from __future__ import annotations

import argparse
import logging
import time

from bipedopt import optimize_gait
from bipedopt.optimize.sizing import limit_scales, size_actuators


def _speeds(text: str) -> tuple[float, ...]:
    return tuple(float(v) for v in text.split(",") if v)


def bench_scales(gait: str, v: float, family: bool) -> None:
    """Time the default solve, then ``limit_scales`` by joint and by family from it."""
    t = time.perf_counter()
    base = optimize_gait(v, gait)
    print(f"default solve {gait} {v} m/s: {base.status}, λ* {base.limit_scale:.4f}, "
          f"{time.perf_counter() - t:.1f} s", flush=True)
    for by in ("joint", "family") if family else ("joint",):
        t = time.perf_counter()
        res = limit_scales(v, gait, by=by, base=base)
        seconds = time.perf_counter() - t
        print(res.table())
        per_group = ", ".join(f"{g} {s.solution.stats.get('solve_seconds', float('nan')):.1f}"
                              for g, s in res.groups.items())
        print(f"limit_scales by {by}: {seconds:.1f} s ({per_group} s of solving)", flush=True)


def bench_sizing(gait: str, v_max: float, checks: tuple[float, ...], certify: bool) -> None:
    """Time ``size_actuators`` and report its stages' seconds."""
    t = time.perf_counter()
    res = size_actuators(gait, v_max, check_speeds=checks, certify=certify)
    seconds = time.perf_counter() - t
    print(res.table())
    print(f"size_actuators {gait} {v_max} m/s: {seconds:.1f} s (sizing NLP "
          f"{res.stats.get('sizing_seconds', float('nan')):.1f} s, "
          f"{res.stats.get('iterations', '?')} IPOPT iterations; the rest: the default "
          f"solve, and {len(res.checks) + len(res.lowered)} certification solves)", flush=True)


def main() -> None:
    """Run both parts."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--gait", default="flat-foot")
    parser.add_argument("--scales-speed", type=float, default=0.9)
    parser.add_argument("--size-speed", type=float, default=1.0)
    parser.add_argument("--family", action="store_true", help="also by family")
    parser.add_argument("--check-speeds", type=_speeds, default=(0.8,))
    parser.add_argument("--no-certify", action="store_true")
    parser.add_argument("--verbose", action="store_true", help="the solves' progress lines")
    args = parser.parse_args()
    if args.verbose:
        logging.basicConfig(level=logging.INFO, format="  %(message)s")
    bench_scales(args.gait, args.scales_speed, args.family)
    bench_sizing(args.gait, args.size_speed, args.check_speeds, not args.no_certify)


if __name__ == "__main__":
    main()
