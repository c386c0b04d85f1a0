"""Optimize the heel-toe gait (gait 2) at 0.9 m/s, print the result and save it.

Run: ``python examples/01_optimize.py [--speed 0.9] [--gait heel-toe] [--out sol.npz]``
(about two minutes). ``--quick`` skips the solver and uses the built-in initial
guess instead (a valid step, not an optimum) so that CI runs in seconds.
"""

import argparse

from bipedopt import optimize_gait


def quick_solution(v: float, gait: str):
    """The built-in initial guess as a GaitSolution (status "failed": it is no optimum)."""
    from bipedopt.optimize.guess import initial_guess
    from bipedopt.optimize.solve import cached_problem, make_solution

    problem = cached_problem(None, gait, None)
    return make_solution(problem, initial_guess(problem, v), v, "failed",
                         "built-in initial guess (--quick: not optimized)", float("nan"),
                         {"iterations": 0})


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--speed", type=float, default=0.9, help="walking speed [m/s]")
    parser.add_argument("--gait", default="heel-toe", help="heel-toe or flat-foot")
    parser.add_argument("--out", default="heel_toe_0.9.npz", help="solution file to write")
    parser.add_argument("--quick", action="store_true", help="no solve: the built-in guess")
    args = parser.parse_args()

    # 1. Solve (build the NLP once, homotopy on the limit scale, certify).
    if args.quick:
        sol = quick_solution(args.speed, args.gait)
    else:
        sol = optimize_gait(args.speed, args.gait)

    # 2. The result: criterion (8), step length d, durations, limit scale.
    print(sol)
    print(sol.message)
    print(f"cost (8) = {sol.cost:.1f} N^2.m.s, d = {sol.step_length:.3f} m, "
          f"T = {sol.duration:.3f} s, T_DS = {sol.ds_duration:.3f} s")
    if sol.report is not None:
        print(sol.report)  # the independent certification

    # 3. Save it; `bipedopt info/plot/play/verify FILE` work on it.
    print(f"saved {sol.save(args.out)}")


if __name__ == "__main__":
    main()
