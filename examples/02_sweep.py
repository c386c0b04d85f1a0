"""Optimize one gait at a few speeds, each warm-started from its neighbour.

Run: ``python examples/02_sweep.py [--gait heel-toe] [--speeds 0.8,0.9,1.0]``
(about two minutes per speed). A speed is *feasible* when its status is
``"optimal"``; an infeasible speed carries the limit scale lambda* > 1 by which the
Table IV limits would have to grow. This is the hand-written loop; for feasible
ranges with continuation and bisection of the range ends (the paper's Fig. 8) use
``bipedopt.sweep_speeds`` or ``bipedopt sweep``. ``--quick`` evaluates the
built-in guess at each speed instead of solving.
"""

import argparse
import math

from bipedopt import optimize_gait


def quick_solution(v: float, gait: str):
    """The built-in initial guess as a GaitSolution (status "failed": it is no optimum)."""
    from bipedopt.optimize.guess import initial_guess
    from bipedopt.optimize.solve import cached_problem, make_solution

    problem = cached_problem(None, gait, None)
    return make_solution(problem, initial_guess(problem, v), v, "failed",
                         "built-in initial guess (--quick: not optimized)", float("nan"),
                         {"iterations": 0}, n=100)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--gait", default="heel-toe", help="heel-toe or flat-foot")
    parser.add_argument("--speeds", default="0.8,0.9,1.0", help="comma-separated [m/s]")
    parser.add_argument("--quick", action="store_true", help="no solve: the built-in guess")
    args = parser.parse_args()
    speeds = [float(s) for s in args.speeds.split(",")]

    # 1. March through the speeds; each solve starts from the previous solution.
    results, previous = [], None
    for v in speeds:
        if args.quick:
            sol = quick_solution(v, args.gait)
        else:
            sol = optimize_gait(v, args.gait, initial_guess=previous)
        results.append(sol)
        if sol.status in ("optimal", "infeasible"):
            previous = sol  # warm start for the next speed

    # 2. The table: feasible where status is optimal, lambda* otherwise.
    print(f"{'v [m/s]':>8} {'status':>10} {'cost (8)':>10} {'d [m]':>7} {'T_DS [s]':>9} "
          f"{'lambda*':>8}")
    for sol in results:
        scale = "" if math.isnan(sol.limit_scale) else f"{sol.limit_scale:.3f}"
        print(f"{sol.speed:8.2f} {sol.status:>10} {sol.cost:10.1f} {sol.step_length:7.3f} "
              f"{sol.ds_duration:9.3f} {scale:>8}")


if __name__ == "__main__":
    main()
