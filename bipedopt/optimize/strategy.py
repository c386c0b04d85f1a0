"""Multi-start solve: one speed from several built-in starts, the best certified gait kept.

The NLP of a gait at a speed has several local optima, and IPOPT finds the one whose
basin holds its start. ``optimize_gait(v, starts=k)`` therefore solves from a family of
starts that span the gait's structural choices (:mod:`bipedopt.optimize.starts`) and
keeps the best result. Its stages, one function each:

1. :func:`generate_starts`: the starts asked for (a count of built-in ones or specs);
2. :func:`solve_starts`: each start through the single-start pipeline
   (:class:`~bipedopt.optimize.solve.GaitSolve`: cost, λ*, certification), here one
   after the other or in parallel on an executor;
3. :func:`pick_best`: optimal beats infeasible beats failed; among optimal gaits the
   lowest cost, among infeasible ones the lowest λ*; ties go to the earlier start;
4. :func:`collect_optima`: every distinct end point
   (:class:`~bipedopt.solution.LocalOptimum`), so that the result shows how many local
   optima the starts found and which starts reached each.

Each start's solve is a work unit (:func:`solve_start_detached`): a module-level
function of picklable arguments whose result drops the solver state (CasADi objects), so
any ``concurrent.futures.Executor`` runs it. The units do not depend on the executor,
and the results are gathered in the starts' order: the answer is the same on any
executor.
"""

from __future__ import annotations

import math
import time
from concurrent.futures import Executor
from dataclasses import dataclass, replace

from bipedopt.exceptions import ParameterError
from bipedopt.gait.catalog import get_gait
from bipedopt.optimize.cache import default_robot
from bipedopt.optimize.solve import GaitSolve
from bipedopt.optimize.starts import StartSpec, resolve_starts
from bipedopt.solution import GaitSolution, LocalOptimum, WarmStart

SAME_OPTIMUM = 1e-4
"""Two end points are the same local optimum when their statuses agree and their costs
and step lengths agree within this (relative)."""

STATUS_RANK = {"optimal": 0, "infeasible": 1, "failed": 2}
"""Order of preference of the statuses (a certified gait first)."""


@dataclass(frozen=True)
class StartRun:
    """One start's solve.

    Attributes:
        spec: the start.
        solution: what the single-start pipeline returned from it.
        seconds: wall time of the solve (build, solve, certification) [s].
    """

    spec: StartSpec
    solution: GaitSolution
    seconds: float


def multi_start(v: float, gait, *, robot=None, knots=None, initial_guess=None,
                distribution: str = "qp", options=None, starts=None,
                executor: Executor | None = None) -> GaitSolution:
    """``optimize_gait(v, gait, starts=..., executor=...)``: the best of several starts.

    Args:
        v: walking speed [m/s] (checked by the caller).
        gait: the gait (a name or :class:`~bipedopt.gait.catalog.Gait`).
        robot: a :class:`bipedopt.Biped` (default: the Hydroid); picklable for a
            process pool.
        knots: spline knots per phase, as :func:`optimize_gait` takes them.
        distribution: ``"qp"`` or ``"paper"``.
        options: :class:`~bipedopt.optimize.solve.SolveOptions` of every start's solve.
        initial_guess: must be None (a multi-start solve begins at built-in starts).
        starts: a count of built-in starts (1 .. 16) or a list of :class:`StartSpec`.
        executor: a ``concurrent.futures.Executor`` for the starts, or None (here).

    Returns:
        The best start's :class:`GaitSolution` with ``optima`` (every distinct end
        point, the best first) and ``stats["starts"]`` (count, wall time, iterations).

    Raises:
        ParameterError: bad ``starts``, ``starts`` with ``initial_guess``, an
            ``executor`` without ``starts`` or without ``submit``.
    """
    specs = generate_starts(starts, initial_guess, executor)
    t0 = time.perf_counter()
    runs = solve_starts(v, get_gait(gait).name, robot, knots, distribution, options, specs,
                        executor)
    best = pick_best(runs)
    return with_optima(runs[best], collect_optima(runs), runs, time.perf_counter() - t0)


def generate_starts(starts, initial_guess=None, executor=None) -> list[StartSpec]:
    """The starts of a multi-start solve (:func:`~bipedopt.optimize.starts.resolve_starts`).

    A spec without a name of its own (``"custom"``) is named by its place, ``"start i"``,
    so that :attr:`LocalOptimum.found_by` tells the starts apart.

    Raises:
        ParameterError: see :func:`multi_start`.
    """
    if starts is None:
        raise ParameterError("executor", executor, "given only with starts= (the starts it "
                             "solves in parallel)")
    if initial_guess is not None:
        raise ParameterError("starts", starts, "given without initial_guess (a multi-start "
                             "solve begins at built-in starts)",
                             "Pass initial_guess=StartSpec(...) or starts=[StartSpec(...)] "
                             "for one start of your own.")
    if executor is not None and not callable(getattr(executor, "submit", None)):
        raise ParameterError("executor", executor, "a concurrent.futures.Executor")
    return [spec if spec.name != "custom" else replace(spec, name=f"start {i}")
            for i, spec in enumerate(resolve_starts(starts))]


def solve_starts(v: float, gait: str, robot, knots, distribution: str, options,
                 specs: list[StartSpec], executor: Executor | None) -> list[StartRun]:
    """Solve every start (:func:`solve_start`), in the starts' order.

    On an executor the units run in parallel (:func:`solve_start_detached`); their
    solutions come back without solver state and are given the caller's robot, whose
    built problems this process keeps (:func:`bipedopt.optimize.cache.problem_of`).
    """
    args = (v, gait, robot, knots, distribution, options)
    if executor is None:
        solutions = [solve_start(*args, spec) for spec in specs]
    else:
        futures = [executor.submit(solve_start_detached, *args, spec) for spec in specs]
        here = robot or default_robot()
        solutions = [replace(f.result(), robot=here) for f in futures]
    return [StartRun(spec, sol, _seconds(sol)) for spec, sol in zip(specs, solutions,
                                                                     strict=True)]


def solve_start(v: float, gait: str, robot, knots, distribution: str, options,
                spec: StartSpec) -> GaitSolution:
    """The single-start pipeline from ``spec`` (its built-in guess, solved cold)."""
    return GaitSolve(v, gait, robot, knots, spec, distribution, options).run()


def solve_start_detached(v: float, gait: str, robot, knots, distribution: str, options,
                         spec: StartSpec) -> GaitSolution:
    """:func:`solve_start` as an executor's work unit: the solution without solver state.

    The problem and the λ* solve hold CasADi objects, which do not pickle; the
    multipliers stay (a warm start rebuilds the problem,
    :func:`bipedopt.optimize.cache.problem_of`).
    """
    sol = solve_start(v, gait, robot, knots, distribution, options, spec)
    return replace(sol, warm=WarmStart(sol.lam_x, sol.lam_g))


def rank(sol: GaitSolution) -> tuple[int, float]:
    """Sort key of a result: its status (:data:`STATUS_RANK`), then cost or λ*."""
    status = STATUS_RANK.get(sol.status, len(STATUS_RANK))
    value = {"optimal": sol.cost, "infeasible": sol.limit_scale}.get(sol.status, 0.0)
    return status, value if math.isfinite(value) else math.inf


def pick_best(runs: list[StartRun]) -> int:
    """Index of the best run (:func:`rank`; of equals, the earliest)."""
    return min(range(len(runs)), key=lambda i: (rank(runs[i].solution), i))


def same_optimum(a: GaitSolution, b: GaitSolution) -> bool:
    """Whether two results are one end point (:data:`SAME_OPTIMUM`)."""
    return a.status == b.status and _close(a.cost, b.cost) and _close(a.step_length,
                                                                      b.step_length)


def collect_optima(runs: list[StartRun]) -> tuple[LocalOptimum, ...]:
    """Every distinct end point of ``runs``, the best first.

    Runs are grouped in the starts' order: a run joins the first group whose first run
    it matches (:func:`same_optimum`). A group's record keeps the numbers of its best
    run (:func:`rank`; of equals, the earliest), so that the first record is the
    solution :func:`pick_best` returns.
    """
    groups: list[list[StartRun]] = []
    for run in runs:
        group = next((g for g in groups if same_optimum(g[0].solution, run.solution)), None)
        if group is None:
            groups.append([run])
        else:
            group.append(run)
    groups.sort(key=lambda g: rank(g[pick_best(g)].solution))  # (stable: equals keep order)
    return tuple(_optimum(g) for g in groups)


def with_optima(best: StartRun, optima: tuple[LocalOptimum, ...], runs: list[StartRun],
                seconds: float) -> GaitSolution:
    """The best run's solution with the optima and the multi-start statistics."""
    sol = best.solution
    stats = {**sol.stats, "starts": {
        "count": len(runs), "best": best.spec.name, "optima": len(optima),
        "wall_seconds": seconds,
        "iterations": int(sum(r.solution.stats["iterations"] for r in runs))}}
    message = f"{sol.message} [best of {len(runs)} starts: {best.spec.name!r}]"
    return replace(sol, optima=optima, stats=stats, message=message)


def _optimum(group: list[StartRun]) -> LocalOptimum:
    best = group[pick_best(group)]
    sol = best.solution
    return LocalOptimum(start=best.spec, found_by=tuple(r.spec.name for r in group),
                        status=sol.status, cost=float(sol.cost),
                        step_length=float(sol.step_length),
                        ds_duration=float(sol.ds_duration),
                        limit_scale=float(sol.limit_scale),
                        iterations=int(sol.stats["iterations"]), seconds=best.seconds)


def _close(a: float, b: float) -> bool:
    return abs(a - b) <= SAME_OPTIMUM * max(abs(a), abs(b))


def _seconds(sol: GaitSolution) -> float:
    """Wall time of a solve from its statistics [s]."""
    return float(sum(sol.stats.get(k, 0.0)
                     for k in ("build_seconds", "solve_seconds", "certify_seconds")))
