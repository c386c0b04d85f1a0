"""`optimize_gait`: where the solves of one speed begin, and which answer is kept.

The NLP of a gait at a speed has several local optima, and IPOPT finds the one whose
basin holds its start. So the answer at a speed is the best of a few solves, each the
single-start pipeline (:class:`~bipedopt.optimize.solve.GaitSolve`: cost, λ*,
certification) from one start:

* the atlas's neighbours (:mod:`bipedopt.optimize.atlas`): the certified gait of a relaxed
  sweep at the speed, or those nearest below and above it, warm starts on the branch the
  sweep found -- the default on the Hydroid, whose atlas (every speed of the docs sweep)
  ships with the package, so that the default call and the sweep give the same answer;
  each on the NLP with the samples its certification added, as the sweep solves a speed
  from a neighbour;
* the built-in starts asked for (``starts=k``, :mod:`bipedopt.optimize.starts`), cold, which
  span the gait's structural choices; with neither, the built-in guess alone.

Its stages, one function each:

1. :func:`atlas_starts` and :func:`generate_starts`: the starts;
2. :func:`solve_starts`: each start's solve, here one after the other or in parallel on
   an executor;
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
from bipedopt.gait.transcription import Knots, ProblemOptions
from bipedopt.optimize.atlas import Atlas, robot_key
from bipedopt.optimize.cache import default_robot
from bipedopt.optimize.solve import (
    GaitSolve,
    SolveOptions,
    check_robot_and_options,
    check_speed,
    relatively_close,
    solve_from,
)
from bipedopt.optimize.starts import StartSpec, resolve_starts
from bipedopt.solution import GaitSolution, LocalOptimum, WarmStart

SAME_OPTIMUM = 1e-4
"""Two end points are the same local optimum when their statuses agree and their costs
and step lengths agree within this (relative)."""

SAME_SPEED = 1e-9
"""An atlas entry this close to the speed [m/s] is at the speed."""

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


def optimize_gait(v: float, gait: str = "heel-toe", *, robot=None, knots=None,
                  initial_guess=None, distribution: str = "qp",
                  options: SolveOptions | None = None, starts=None,
                  executor: Executor | None = None, atlas=None) -> GaitSolution:
    """Optimal periodic step of ``gait`` at walking speed ``v``.

    Args:
        v: walking speed, the hip's mean forward speed [m/s].
        gait: ``"heel-toe"`` (gait 2, alias ``"gait2"``) or ``"flat-foot"`` (gait 1,
            ``"gait1"``).
        robot: a :class:`bipedopt.Biped` (default: the planar Hydroid).
        knots: spline knots per phase: None (the paper's), ``Knots(ss, ds)``,
            ``{"ss": n, "ds": m}`` or ``(ss, ds)``.
        initial_guess: a :class:`GaitSolution` (e.g. at a neighbouring speed, same
            gait and knots, or coarser nested knots), a decision vector, or a built-in
            start (:class:`~bipedopt.optimize.starts.StartSpec`); then that one start is
            solved (no atlas, no other starts).
        distribution: ``"qp"`` or ``"paper"`` (see :class:`ProblemOptions`).
        options: :class:`~bipedopt.optimize.solve.SolveOptions` of every start's solve.
        starts: also solve from built-in starts, cold: a count k (the first k of
            :func:`~bipedopt.optimize.starts.builtin_starts`, 1 .. 16) or a list of
            :class:`~bipedopt.optimize.starts.StartSpec`. None: none, unless no atlas
            entry is near (then the built-in guess).
        executor: a ``concurrent.futures.Executor`` that solves the starts in parallel
            (a process pool needs a picklable ``robot``); None: one after the other here.
        atlas: an :class:`~bipedopt.optimize.atlas.Atlas` whose neighbours of ``v`` are
            solved from too; None: the shipped one (the Hydroid's, with the default
            transcription); False: no atlas.

    Returns:
        The best start's :class:`GaitSolution` (optimal before infeasible before failed;
        then the lowest cost, or the lowest λ*); with more than one start, ``optima``
        lists every distinct end point and ``stats["starts"]`` the starts' count and time.
        An infeasible speed is a result with ``status == "infeasible"``, not an exception.

    Raises:
        ParameterError: v is not a finite positive number; bad knots; bad ``starts``
            (not a count in 1 .. 16 nor a list of StartSpec, or given with
            ``initial_guess``); an ``executor`` that is none; a bad ``atlas``, or one
            that can start no solve of this problem (another robot, gait, knots,
            distribution or transcription).
        ChoiceError: unknown gait or distribution mode (the message lists the valid ones).
    """
    v = check_speed(v)
    check_robot_and_options(robot, options)
    g = get_gait(gait)
    near = atlas_starts(v, g, robot, knots, distribution, options, initial_guess, atlas)
    if starts is None and not near:
        if executor is not None:
            raise ParameterError("executor", executor, "given only with starts= or an atlas "
                                 "near v (the starts it solves in parallel)")
        return solve_from(v, g, robot=robot, knots=knots, initial_guess=initial_guess,
                          distribution=distribution, options=options)
    specs = [] if starts is None else generate_starts(starts, initial_guess, executor)
    if executor is not None and not callable(getattr(executor, "submit", None)):
        raise ParameterError("executor", executor, "a concurrent.futures.Executor")
    t0 = time.perf_counter()
    starts_ = [*((StartSpec(name=f"atlas {s.speed:.3f} m/s"), s) for s in near),
               *((spec, spec) for spec in specs)]
    runs = solve_starts(v, g.name, robot, knots, distribution, options, starts_, executor)
    best = pick_best(runs)
    return with_optima(runs[best], collect_optima(runs), runs, time.perf_counter() - t0)


def atlas_starts(v: float, gait, robot, knots, distribution: str, options, initial_guess,
                 atlas) -> list[GaitSolution]:
    """The atlas entries a solve at ``v`` starts from (none if they cannot start it).

    An atlas starts a solve of its own robot, gait, knots and distribution, with the
    default transcription (the atlas's gaits are of that NLP; any other transcription
    option asks for another NLP), and only when no ``initial_guess`` is given. An entry
    at ``v`` itself is the only start: it is the relaxed sweep's answer at ``v``, which
    the sweep's fixed point holds at least as good (within 0.1 %) as a solve from each
    of its neighbours; else the entries nearest below and above ``v``.

    Raises:
        ParameterError: ``atlas`` is not an Atlas, None or False; or an atlas given that
            can start no solve of this problem: of another robot, without gaits of this
            gait, knots and distribution, or with another transcription
            (:func:`check_atlas_fits`; the shipped one, by default, starts only the
            Hydroid's solves of its own problem, and nothing otherwise).
    """
    if atlas is False or initial_guess is not None:
        return []
    if atlas is not None and not isinstance(atlas, Atlas):
        raise ParameterError("atlas", atlas, "an Atlas, None (the shipped one) or False")
    robot, explicit = robot or default_robot(), atlas is not None
    if atlas is None:  # (the shipped atlas starts the Hydroid's solves, no other robot's)
        atlas = Atlas.builtin()
        if atlas is None:
            return []
    elif (key := robot_key(robot)) != atlas.robot:
        raise ParameterError("atlas", f"an atlas of robot {atlas.robot}",
                             f"an atlas of the robot solved for ({key})",
                             "Build one from a sweep of this robot (Atlas.from_store), or pass "
                             "atlas=False.")
    problem = (options or SolveOptions()).problem
    default = replace(problem, extra_samples=()) == ProblemOptions(
        distribution=problem.distribution)
    knots = Knots.parse(knots, gait)
    if explicit:
        check_atlas_fits(atlas, gait, knots, distribution, default)
    elif not default:
        return []
    near = atlas.neighbours(gait, v, robot, knots, distribution)
    return [s for s in near if abs(s.speed - v) <= SAME_SPEED] or near


def check_atlas_fits(atlas: Atlas, gait, knots: Knots, distribution: str,
                     default_transcription: bool) -> None:
    """Refuse an atlas passed explicitly that can start no solve of this problem.

    Its entries start a solve only of their own gait, knots and distribution, with the
    default transcription (:func:`atlas_starts`). An atlas the caller chose that holds
    none of those would leave the solve cold without a word; one that holds some but none
    near ``v`` is a normal case (the built-in guess then starts the solve).

    Raises:
        ParameterError: naming what the atlas holds and what the solve asks for.
    """
    fix = "Build one from a sweep of this problem (Atlas.from_store), or pass atlas=False."
    if not default_transcription:
        raise ParameterError("atlas", "an atlas with SolveOptions(problem=...) other than "
                             "the default transcription", "given with the default "
                             "transcription (its gaits are of that NLP)",
                             "Pass atlas=False to solve another transcription.")
    sols = atlas.entries.get(gait.name, ())
    if not len(sols):
        held = ", ".join(sorted(g for g, e in atlas.entries.items() if len(e))) or "none"
        raise ParameterError("atlas", f"an atlas of the gaits: {held}",
                             f"an atlas holding {gait.name} gaits", fix)
    kinds = {(h.knots, h.distribution) for h in map(sols.header, range(len(sols)))}
    if (knots, distribution) not in kinds:
        held = "; ".join(f"{k}, distribution {d!r}" for k, d in sorted(kinds, key=repr))
        raise ParameterError("atlas", f"an atlas of {gait.name} gaits with {held}",
                             f"an atlas of {gait.name} gaits with {knots}, distribution "
                             f"{distribution!r} (the problem solved)", fix)


def generate_starts(starts, initial_guess=None, executor=None) -> list[StartSpec]:
    """The starts of a multi-start solve (:func:`~bipedopt.optimize.starts.resolve_starts`).

    A spec without a name of its own (``"custom"``) is named by its place, ``"start i"``,
    so that :attr:`LocalOptimum.found_by` tells the starts apart.

    Raises:
        ParameterError: see :func:`optimize_gait`.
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
                 starts: list[tuple[StartSpec, object]],
                 executor: Executor | None) -> list[StartRun]:
    """Solve from every start (:func:`solve_start`), in the starts' order.

    Each start is a pair (its spec, what the solve begins at: the spec itself, cold, or a
    solution, warm). On an executor the units run in parallel
    (:func:`solve_start_detached`); their solutions come back without solver state and
    are given the caller's robot, whose built problems this process keeps
    (:func:`bipedopt.optimize.cache.problem_of`).
    """
    args = (v, gait, robot, knots, distribution, options)
    if executor is None:
        solutions = solve_in_turn(args, [start for _, start in starts])
    else:
        futures = [executor.submit(solve_start_detached, *args, start) for _, start in starts]
        here = robot or default_robot()
        solutions = [replace(f.result(), robot=here) for f in futures]
    return [StartRun(spec, sol, _seconds(sol)) for (spec, _), sol in zip(starts, solutions,
                                                                          strict=True)]


def solve_in_turn(args: tuple, starts: list) -> list[GaitSolution]:
    """The starts' solves one after the other, here.

    A start whose cost stage ends on the optimum an earlier start's did, certified,
    takes that start's solution (:meth:`GaitSolve.run` with ``earlier``): one optimum is
    certified and given its λ* once. (In parallel every start runs whole.)
    """
    solutions, earlier = [], []
    for start in starts:
        solve = GaitSolve(*args[:4], start, *args[4:])
        sol = solve.run(tuple(earlier))
        reached = solve.cost_optimum(sol) if "same_as" not in sol.stats else None
        if reached is not None:
            earlier.append(reached)
        solutions.append(sol)
    return solutions


def solve_start(v: float, gait: str, robot, knots, distribution: str, options,
                start) -> GaitSolution:
    """The single-start pipeline from ``start``: a StartSpec (cold) or a solution (warm)."""
    return GaitSolve(v, gait, robot, knots, start, distribution, options).run()


def solve_start_detached(v: float, gait: str, robot, knots, distribution: str, options,
                         start) -> GaitSolution:
    """:func:`solve_start` as an executor's work unit: the solution without solver state.

    The problem and the λ* solve hold CasADi objects, which do not pickle; the
    multipliers and the λ* point stay (a warm start rebuilds the problem,
    :func:`bipedopt.optimize.cache.problem_of` and
    :func:`~bipedopt.optimize.cache.companion_of`).
    """
    sol = solve_start(v, gait, robot, knots, distribution, options, start)
    return replace(sol, warm=WarmStart(sol.lam_x, sol.lam_g, scale_point=sol.warm.scale_point))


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
    return relatively_close(a, b, SAME_OPTIMUM)


def _seconds(sol: GaitSolution) -> float:
    """Wall time of a solve from its statistics [s]."""
    return float(sum(sol.stats.get(k, 0.0)
                     for k in ("build_seconds", "solve_seconds", "certify_seconds")))
