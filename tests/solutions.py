"""A kinematically valid step for drawing tests: the built-in initial guess as a GaitSolution.

It is *not* an optimum (status ``"failed"``), but it has every field an optimized
solution has, and it takes about two seconds instead of minutes.
"""

import functools


@functools.cache
def guess_solution(gait: str = "heel-toe", v: float = 0.9, n: int = 300):
    """The built-in guess of ``gait`` at ``v`` [m/s], sampled at about ``n`` points (shared)."""
    from bipedopt.optimize.guess import initial_guess
    from bipedopt.optimize.solve import cached_problem, make_solution

    problem = cached_problem(None, gait, None)
    return make_solution(problem, initial_guess(problem, v), v, "failed", "built-in guess",
                         float("nan"), {"iterations": 0}, n=n)
