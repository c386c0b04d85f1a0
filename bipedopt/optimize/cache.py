"""Built problems, kept per process: one NLP per (robot, gait, knots, options).

A sweep solves many speeds on one NLP (v is a parameter), and certification builds one
more per set of added samples; building takes seconds, so problems are kept (least
recently used first out) and shared.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import replace

import numpy as np

from bipedopt.gait.catalog import get_gait
from bipedopt.gait.transcription import Knots, ProblemOptions
from bipedopt.optimize.ipopt import Result
from bipedopt.optimize.problem import GaitProblem, build_problem
from bipedopt.solution import WarmStart

_CACHE: OrderedDict = OrderedDict()
CACHE_SIZE = 6
"""Built problems kept. Each holds its SX graph and IPOPT solvers, some 100 MB: a sweep
worker keeping six stays under about 650 MB."""
_DEFAULT_ROBOT: list = []


def default_robot():
    """The built-in Hydroid, built once per process."""
    from bipedopt.robot.biped import Biped

    if not _DEFAULT_ROBOT:
        _DEFAULT_ROBOT.append(Biped.hydroid())
    return _DEFAULT_ROBOT[0]


def cached_problem(robot, gait, knots, distribution="qp",
                   options: ProblemOptions | None = None) -> GaitProblem:
    """Build (once per robot, gait, knots and options) and return the problem."""
    robot = robot or default_robot()
    gait = get_gait(gait)
    knots = Knots.parse(knots, gait)
    options = replace(options or ProblemOptions(), distribution=distribution)
    key = (id(robot), gait.name, knots, options)
    if key in _CACHE:
        _CACHE.move_to_end(key)
    else:
        _CACHE[key] = build_problem(gait, robot=robot, knots=knots, options=options)
        while len(_CACHE) > CACHE_SIZE:
            _CACHE.popitem(last=False)
    return _CACHE[key]


def problem_of(solution) -> tuple[GaitProblem, np.ndarray]:
    """The NLP a solution was computed on, and the solution's decision vector in it.

    The problem of this process when the solution carries it, else the one its gait,
    knots and options build (cached).
    """
    warm = solution.warm
    if warm is not None and warm.problem is not None:
        return warm.problem, np.asarray(solution.x)
    problem = cached_problem(solution.robot, solution.gait, solution.knots,
                             solution.problem_options.distribution, solution.problem_options)
    return problem, _insert_dependent(problem, np.asarray(solution.x), solution.speed)


def companion_of(solution):
    """A solution's λ* solve, ``(problem, Result)``, from which a neighbour's λ* starts warm.

    The one of this process when the solution carries it; else, from a saved
    :class:`~bipedopt.solution.ScalePoint`, that point on the solution's rebuilt NLP
    (:func:`problem_of`); None if the solution has neither, or the point does not fit.
    """
    if solution is None or not isinstance(getattr(solution, "warm", None), WarmStart):
        return None
    warm = solution.warm
    if warm.companion is not None or warm.scale_point is None:
        return warm.companion
    problem, _ = problem_of(solution)
    point = warm.scale_point
    if point.x.shape != (problem.nx,) or point.lam_g.shape != (problem.ng,):
        return None
    stats = {"success": True, "return_status": "saved", "iter_count": 0}
    return problem, Result(np.asarray(point.x), point.scale, point.scale,
                           np.asarray(point.lam_x), np.asarray(point.lam_g), stats)


def _insert_dependent(problem, x: np.ndarray, v: float) -> np.ndarray:
    """``x`` in ``problem``'s layout, from a file whose NLP had the closed chain in closed form.

    Such a vector is the same without the ``.dependent`` blocks: they are inserted with
    their definitions. Any other size is returned unchanged (and does not fit).
    """
    dependent = [b for b in problem.blocks if b.name.endswith(".dependent")]
    if not dependent or x.size != problem.nx - sum(b.size for b in dependent):
        return x
    keep = np.ones(problem.nx, dtype=bool)
    for b in dependent:
        keep[b.slice] = False
    out = np.zeros(problem.nx)
    out[keep] = x
    full = problem.complete(out, v)
    for b in dependent:
        out[b.slice] = full[b.slice]
    return out
