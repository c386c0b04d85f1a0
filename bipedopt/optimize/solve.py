"""`optimize_gait`: solve the parametric optimization of one gait at one speed.

Strategy (each stage warm-starts the next; all use IPOPT with exact Hessians). The
Table IV limits are multiplied by a *limit scale* s, an NLP parameter:

1. The cost (8) is minimised at the printed limits (s = 1) from the start: the
   built-in guess, or a neighbouring solution together with its multipliers (IPOPT
   warm start, small initial barrier parameter). From a neighbour that is infeasible
   or near its limits (λ* >= :data:`NEAR_LIMIT`), λ* (step 2) comes first and the
   cost is solved only if λ* <= 1.
2. λ*: the companion problem "minimise s subject to every constraint" gives the
   smallest feasible scale -- from the certified optimum of 1 (λ* <= 1: how much
   margin the limits leave; computed after step 4, on the certified problem) or, if 1
   failed, from the start. If that fails too, a *homotopy on s* (cost minimised for
   s = 3, 2, 1.5, 1.2, wide limits first) gives it a better start.
3. If 1 failed and λ* <= 1, the cost is minimised at s = 1 from the companion's
   (feasible) gait and multipliers. If λ* > 1 the speed is infeasible: the result
   carries λ*, the gait found at s = λ* and the families violated under the printed
   limits.
4. The result is certified by :func:`bipedopt.verify`; where a sampled family fails
   between samples, samples are added there and the problem re-solved (warm; the
   refined NLP's derivatives reuse the first one's per-sample kernels,
   :mod:`bipedopt.optimize.kernels`). Only a passing report gives
   ``status == "optimal"``. If a re-solve with added samples fails, λ* on that refined
   NLP tells why: above 1, the speed is infeasible once the constraints hold there too
   (the result carries that λ* and gait); otherwise ``"failed"``.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections import OrderedDict
from dataclasses import dataclass, field, replace

import numpy as np

from bipedopt.exceptions import ParameterError
from bipedopt.gait.catalog import get_gait
from bipedopt.optimize.evaluate import dense_samples
from bipedopt.optimize.guess import initial_guess as builtin_guess
from bipedopt.optimize.ipopt import DEFAULT_IPOPT as DEFAULT_IPOPT
from bipedopt.optimize.ipopt import FEASIBLE_IPOPT as FEASIBLE_IPOPT
from bipedopt.optimize.ipopt import SOLVER_KINDS as SOLVER_KINDS
from bipedopt.optimize.ipopt import WARM_IPOPT as WARM_IPOPT
from bipedopt.optimize.ipopt import Result, Solvers
from bipedopt.optimize.problem import GaitProblem, Knots, ProblemOptions, build_problem
from bipedopt.solution import GaitSolution

_Solvers = Solvers  # (the name under which other modules import it)

_CACHE: OrderedDict = OrderedDict()
CACHE_SIZE = 6
"""Built problems kept (least recently used first out): each holds its SX graph and IPOPT
solvers (a benchmark-sweep worker, with six kept, peaked at 640 MB after 48 builds); a
sweep's certification builds one per set of added samples (61 distinct in the step-0.01
benchmark sweep, 9 of them built twice after an eviction)."""
log = logging.getLogger("bipedopt")


@dataclass(frozen=True)
class SolveOptions:
    """Options of :func:`optimize_gait`.

    Attributes:
        problem: transcription options (:class:`ProblemOptions`).
        homotopy: limit scales of the fallback continuation, ending at 1 (none above
            1: no fallback).
        limit_scale: compute λ* (one more solve) also for feasible speeds.
        verify_samples: grid size of the certification.
        ipopt: extra IPOPT options (merged over
            :data:`~bipedopt.optimize.ipopt.DEFAULT_IPOPT`).
        samples: number of dense samples stored in the solution.
        refine_rounds: certification rounds that add samples where a sampled constraint
            family fails between samples (0: certify once).
        fallback: when the cost solve at the printed limits fails, solve the companion
            problem for λ* (and, if that fails, the homotopy). False: stop there
            (``"failed"``, λ* unknown) -- a sweep's restart, whose warm attempt
            already gave λ*.
        scale_first: solve λ* first and the cost only if λ* <= 1 (done anyway from a
            warm start near its limits, :data:`NEAR_LIMIT`, or infeasible). From the
            built-in guess at a speed expected infeasible this halves the time
            (flat-foot 0.85 / 1.1 m/s: 4.6 / 5.3 s instead of 8.3 / 9.8 s; measured
            again with the cap counting IPOPT's iterations: 312 / 384 iterations
            instead of 418 / 745, at 0.85 the same λ*, at 1.1 another local minimum,
            1.509 against 1.492); at a feasible one it costs more (flat-foot 0.6 m/s:
            10.1 vs 7.9 s).
    """

    problem: ProblemOptions = field(default_factory=ProblemOptions)
    homotopy: tuple[float, ...] = (3.0, 2.0, 1.5, 1.2, 1.0)
    limit_scale: bool = True
    verify_samples: int = 2000
    ipopt: dict = field(default_factory=dict)
    samples: int = 400
    refine_rounds: int = 3
    fallback: bool = True
    scale_first: bool = False


def cached_problem(robot, gait, knots, distribution="qp",
                   options: ProblemOptions | None = None) -> GaitProblem:
    """Build (once per robot, gait, knots and options) and return the problem."""
    robot = robot or _default_robot()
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


_DEFAULT_ROBOT: list = []


def _default_robot():
    from bipedopt.robot.biped import Biped

    if not _DEFAULT_ROBOT:
        _DEFAULT_ROBOT.append(Biped.hydroid())
    return _DEFAULT_ROBOT[0]


NEAR_LIMIT = 0.97
"""A warm start from an optimal neighbour with λ* >= this (or from an infeasible one)
solves λ* first: past the range end the cost is not solved at all."""

def _check_speed(v) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float | np.floating | np.integer):
        raise ParameterError("v", v, "a walking speed in m/s (a number > 0)")
    if not math.isfinite(v) or v <= 0:
        raise ParameterError("v", v, "finite and > 0 [m/s]",
                             "The built-in initial guess covers 0.2 to 1.0 m/s.")
    return float(v)


def optimize_gait(v: float, gait: str = "heel-toe", *, robot=None, knots=None,
                  initial_guess=None, distribution: str = "qp",
                  options: SolveOptions | None = None) -> GaitSolution:
    """Optimal periodic step of ``gait`` at walking speed ``v``.

    Args:
        v: walking speed, the hip's mean forward speed [m/s].
        gait: ``"heel-toe"`` (gait 2, alias ``"gait2"``) or ``"flat-foot"`` (gait 1,
            ``"gait1"``).
        robot: a :class:`bipedopt.Biped` (default: the planar Hydroid).
        knots: spline knots per phase: None (the paper's), ``Knots(ss, ds)``,
            ``{"ss": n, "ds": m}`` or ``(ss, ds)``.
        initial_guess: a :class:`GaitSolution` (e.g. at a neighbouring speed, same
            gait and knots, or coarser nested knots) or a decision vector; default:
            the built-in guess (:mod:`bipedopt.optimize.guess`).
        distribution: ``"qp"`` or ``"paper"`` (see :class:`ProblemOptions`).
        options: :class:`SolveOptions`.

    Returns:
        A :class:`GaitSolution`; an infeasible speed is a result with
        ``status == "infeasible"``, not an exception.

    Raises:
        ParameterError: v is not a finite positive number; bad knots.
        ChoiceError: unknown gait or distribution mode (the message lists the valid ones).
    """
    v = _check_speed(v)
    gait_ = get_gait(gait)
    options = options or SolveOptions()
    problem_options = replace(options.problem, distribution=distribution)
    robot = robot or _default_robot()
    knots_ = Knots.parse(knots, gait_)
    problem_options = _inherit_samples(problem_options, initial_guess, gait_, knots_)
    t0 = time.perf_counter()
    problem = cached_problem(robot, gait_, knots_, distribution, problem_options)
    build_seconds = time.perf_counter() - t0
    solvers = _Solvers(problem, options.ipopt)
    x0, warm, dual = _start(problem, initial_guess, v)
    stages = []
    t_solve = time.perf_counter()

    def run_cost(x, s, dual=None) -> Result:
        res = solvers.solve_cost(x, v, s, dual)
        st = res.stats
        stages.append({"stage": f"cost@{s:g}" + (" warm" if dual is not None else ""),
                       "status": st["return_status"], "iterations": st["iter_count"]})
        log.info("%s v=%.3f: cost at limit scale %g: %s after %d iterations (cost %.1f)",
                 gait_.name, v, s, st["return_status"], st["iter_count"], res.f)
        return res

    def run_scale(x, s0, on=None, near=False) -> Result:
        """λ* on the problem ``on`` (default: this one).

        Warm from the neighbour's λ* solve (primal-dual; carried over by labels when
        certification added samples since), else from x. A warm λ* above a scale at
        which x is known feasible is a local minimum: then it starts again from x.
        ``near``: x is feasible but for a few rows (as when ``feasible_at`` is known,
        x starts with the warm options and zero multipliers).
        """
        from bipedopt.optimize.refine import warm_point

        res = None
        on = on or problem
        solvers_ = solvers if on is problem else _Solvers(on, options.ipopt)
        prev = getattr(initial_guess, "companion", None)
        if warm and prev is not None and prev[0].robot is on.robot \
                and prev[0].gait.name == on.gait.name and prev[0].knots == on.knots:
            x_prev, dual = warm_point(prev[0], prev[1].x, prev[1].lam_x, prev[1].lam_g, on,
                                      v)
            res = solvers_.solve_scale(np.clip(x_prev, on.lbx, on.ubx), v, prev[1].scale,
                                       dual)
            stages.append({"stage": "limit scale warm", "status": res.stats["return_status"],
                           "iterations": res.stats["iter_count"]})
            if res.success and feasible_at is not None and res.scale > feasible_at:
                res = None  # a local minimum above a scale known feasible: start from x
        if res is None or not res.success:
            # from a gait feasible at s0, IPOPT's default start (barrier 0.1) first
            # inflates s to centre the many tight limit rows (flat-foot 0.6 m/s: up to
            # s = 5.7, 373 iterations); the warm options with zero multipliers do not
            # (76 iterations, the same λ*)
            zero = (np.zeros(on.nx), np.zeros(on.ng)) if feasible_at or near else None
            res = solvers_.solve_scale(x, v, s0, zero, kind="feasible" if zero else None)
            stages.append({"stage": "limit scale", "status": res.stats["return_status"],
                           "iterations": res.stats["iter_count"]})
        st = res.stats
        log.info("%s v=%.3f: limit scale %.4f: %s after %d iterations", gait_.name, v,
                 res.scale, st["return_status"], st["iter_count"])
        return res

    def cost_from(companion: Result) -> Result:
        """The cost at the printed limits from the companion's feasible gait.

        Warm, with its multipliers (flat-foot 0.25, 0.5, 0.55 m/s cold: 32, 87, 60
        iterations; from IPOPT's default start: failed after 300, 53, 175), else from
        the default start.
        """
        res = run_cost(companion.x, 1.0, (companion.lam_x, companion.lam_g))
        return res if res.success else run_cost(companion.x, 1.0)

    # 1. the printed limits directly (from a warm start: with its multipliers) -- unless
    #    the start is infeasible or near its limits: then λ* first, warm from the
    #    neighbour's companion (a few iterations), and the cost only if λ* <= 1 (a cost
    #    solve at an infeasible speed runs into its iteration cap: flat-foot 0.73 m/s
    #    from 0.72, 575 iterations, 25 s, where λ* took 5)
    s_guess = getattr(initial_guess, "limit_scale", math.nan)
    s0 = 1.05 * s_guess if math.isfinite(s_guess) and s_guess > 1 else 1.5
    status_guess = getattr(initial_guess, "status", "")
    companion, feasible_at, best = None, None, None
    if options.scale_first or warm and (status_guess == "infeasible"
                                        or (status_guess == "optimal"
                                            and s_guess >= NEAR_LIMIT)):
        companion = run_scale(x0, s0)
    known = companion is not None and companion.success
    infeasible = known and companion.scale > 1.0
    from_companion = known and not infeasible and dual is None
    if from_companion:
        # no multipliers to warm-start the cost from the neighbour: start it from the
        # companion's gait, which is feasible (flat-foot 0.73 m/s from 0.74, λ* = 0.996:
        # 300 iterations from the neighbour's gait at its λ*, then 300 from this one)
        best = cost_from(companion)
    elif not infeasible:
        best = run_cost(x0, 1.0, dual)
        if not best.success and dual is not None and not known:
            best = run_cost(x0, 1.0)
    if (best is None or not best.success) and options.fallback:
        # 2. the companion from the start: the smallest feasible scale λ*, then (if
        #    λ* <= 1) the cost at the printed limits from that feasible gait
        if companion is None:
            # from the built-in guess, start λ* where the cost solve stopped: nearer a
            # feasible gait than the guess (heel-toe 0.3 / 0.95, flat-foot 0.75 m/s: 61 /
            # 38 / 106 iterations instead of 489 / 383 / 439; heel-toe 0.38 m/s: λ* 0.70,
            # optimal, where the guess led to a local λ* of 2.35, "infeasible")
            companion = run_scale(best.x if best is not None and not warm else x0, s0)
        if not companion.success and any(s > 1.0 for s in options.homotopy):
            # 3. continuation on the limit scale, wide to narrow, then the companion
            x_ok, s_ok = x0, 3.0
            for s in (s for s in options.homotopy if s > 1.0):
                res = run_cost(x_ok, s)
                if res.success:
                    x_ok, s_ok = res.x, s
            companion = run_scale(x_ok, s_ok)
        if companion.success and companion.scale <= 1.0 and not from_companion:
            best = cost_from(companion)
    # (a speed solved at the printed limits gets λ* after its certification, on the
    # certified problem: one IPOPT solver fewer when certification adds samples)
    limit_scale = companion.scale if companion is not None and companion.success else math.nan
    solve_seconds = time.perf_counter() - t_solve
    solved = best is not None and best.success
    if solved:
        x_final, status = best.x, "optimal"
        message = "solved: " + ", ".join(f"{s['stage']} {s['status']}" for s in stages)
    elif companion is not None and companion.success and limit_scale > 1.0:
        x_final, status = companion.x, "infeasible"
        message = (f"infeasible under the printed limits: the limits must be scaled by "
                   f"λ* = {limit_scale:.4f} (gait shown at that scale)")
    else:
        x_final = companion.x if companion is not None and companion.success else (
            best.x if best is not None else x0)
        status = "failed"
        message = "no solution found: " + ", ".join(f"{s['stage']} {s['status']}"
                                                    for s in stages)
    stats = {"iterations": int(sum(s["iterations"] for s in stages)), "stages": stages,
             "build_seconds": build_seconds, "solve_seconds": solve_seconds,
             "n_motion": problem.n_motion, "nx": problem.nx, "ng": problem.ng}
    sol = make_solution(problem, x_final, v, status, message, limit_scale, stats,
                        options.samples)
    if companion is not None and companion.success:
        sol.companion = (problem, companion)
    if solved:
        sol.lam_x, sol.lam_g = best.lam_x, best.lam_g
        t_cert = time.perf_counter()
        sol, unsolved = _certify(sol, problem, robot, gait_, knots_, distribution, options,
                                 stats, v)
        stats["certify_seconds"] = time.perf_counter() - t_cert
        # certification added samples and the re-solve on that NLP failed: its λ* tells a
        # speed infeasible under the added rows (λ* > 1) from a solver failure (flat-foot
        # 0.73 m/s from the λ*-first start: λ* 0.996 before the samples, 1.006 with them)
        unsolved = unsolved if options.fallback else None
        final = sol._problem() if unsolved is None else unsolved
        if (options.limit_scale or unsolved is not None) and not (
                sol.companion is not None and sol.companion[0] is final):
            # (λ* is already known when the start went through it and certification
            # added no samples)
            t_scale = time.perf_counter()
            if unsolved is None:
                feasible_at, x_scale = 1.0, sol.x  # feasible at the printed limits
            else:  # (feasible but for the added rows: the same start, 124 vs 297 iterations)
                from bipedopt.optimize.refine import transfer

                feasible_at = None
                x_scale = np.clip(transfer(sol, final), final.lbx, final.ubx)
            companion = run_scale(x_scale, 1.0, on=final, near=unsolved is not None)
            if companion.success and unsolved is not None and companion.scale > 1.0:
                before = (f"without them λ* was {sol.limit_scale:.4f}, and "
                          if math.isfinite(sol.limit_scale) else "")
                message = (f"infeasible under the printed limits: with the samples "
                           f"certification added, the limits must be scaled by λ* = "
                           f"{companion.scale:.4f} (gait shown at that scale; {before}"
                           f"certification failed: {'; '.join(sol.report.failures())})")
                sol = make_solution(final, companion.x, v, "infeasible", message,
                                    companion.scale, stats, options.samples)
            if companion.success:
                sol.limit_scale, sol.companion = companion.scale, (final, companion)
            stats["solve_seconds"] += time.perf_counter() - t_scale
            stats["iterations"] = int(sum(s["iterations"] for s in stages))
    return sol


SAMPLE_GRID = 0.002
"""Samples added by certification are snapped to multiples of this phase fraction, so
that neighbouring speeds of a sweep add the same samples (one problem, cached)."""


def _inherit_samples(options: ProblemOptions, guess, gait, knots) -> ProblemOptions:
    """A warm start of the same gait and knots brings the samples its certification added."""
    if not isinstance(guess, GaitSolution) or guess.gait != gait.name:
        return options
    if dict(guess.knots) != {"ss": knots.ss, "ds": knots.ds}:
        return options
    added = tuple(tuple(p) for p in guess.problem_options.get("extra_samples", ()))
    extra = tuple(dict.fromkeys((*options.extra_samples, *added)))
    return replace(options, extra_samples=extra)


def _certify(sol: GaitSolution, problem: GaitProblem, robot, gait, knots, distribution,
             options: SolveOptions, stats: dict, v: float):
    """Verify; where a sampled family fails between samples, add samples there and re-solve.

    Each round adds constraint-only samples at the worst violations found by the dense
    check (DESIGN: "certify on a fine grid ... add samples where the certification
    fails"), warm-starts from the current optimum (primal and dual: the added rows
    start with zero multipliers) and verifies again.

    Returns:
        ``(solution, unsolved)``: the last certified or failed solution, and the refined
        problem whose re-solve failed (None if none did).
    """
    from bipedopt.optimize.refine import warm_point
    from bipedopt.verify import SAMPLED, verify

    unsolved = None
    for round_ in range(options.refine_rounds + 1):
        report = verify(sol, n=options.verify_samples)
        sol.report = report
        failing = [c.name for c in report.checks.values() if not c.passed]
        if not failing:
            return sol, None
        old = tuple(problem.options.extra_samples)
        new = _snap(report.violation_samples(), {*old, *_nodes(problem)})
        if round_ == options.refine_rounds or not set(failing) <= set(SAMPLED) or not new:
            break
        log.info("%s v=%.3f: certification failed (%s); adding %d samples", gait.name, v,
                 ", ".join(failing), len(new))
        source = problem
        problem = cached_problem(robot, gait, knots, distribution,
                                 replace(problem.options, extra_samples=(*old, *new)))
        x0, dual = warm_point(source, sol.x, sol.lam_x, sol.lam_g, problem, v)
        solvers = _Solvers(problem, options.ipopt)
        # from the optimum, with the added rows violated at zero multipliers: the
        # monotone barrier took 166 iterations where the adaptive one took 225 (heel-toe
        # 0.25, 0.6, 0.9 and flat-foot 0.4, 0.6 m/s; 48 vs 105 at heel-toe 0.9)
        res = solvers.solve_cost(x0, v, 1.0, dual, kind="feasible" if dual else None)
        if not res.success and dual is not None:
            res = solvers.solve_cost(x0, v, 1.0)
        st = res.stats
        stats["stages"].append({"stage": f"cost@1 +{len(new)} samples",
                                "status": st["return_status"], "iterations": st["iter_count"]})
        stats["iterations"] += st["iter_count"]
        if not res.success:
            unsolved = problem
            break
        stats["extra_samples"] = len(problem.options.extra_samples)
        stats["nx"], stats["ng"] = problem.nx, problem.ng  # the certified NLP's size
        companion = sol.companion
        sol = make_solution(problem, res.x, v, "optimal", sol.message, sol.limit_scale, stats,
                            options.samples)
        sol.companion = companion
        sol.lam_x, sol.lam_g = res.lam_x, res.lam_g
    sol.status = "failed"
    sol.message += "; certification failed: " + "; ".join(sol.report.failures())
    return sol, unsolved


def _nodes(problem: GaitProblem) -> set[tuple[str, float]]:
    return {(lay.key, float(t)) for lay in problem.phases for t in lay.quadrature_tau}


FINE_SAMPLE_GRID = 0.0002
"""The grid of a violation that the :data:`SAMPLE_GRID` cannot separate from the samples
already there (heel-toe 0.11 m/s: a 1.7e-3 N pull in a 0.8 s double support, within
0.001 of the phase from a sample)."""


def _snap(samples, existing, grid: float | None = None) -> tuple[tuple[str, float], ...]:
    """Samples snapped to ``grid``, without those already (nearly) present.

    ``grid`` defaults to :data:`SAMPLE_GRID`, then, if that leaves no new sample,
    :data:`FINE_SAMPLE_GRID`.
    """
    out: list[tuple[str, float]] = []
    step = grid or SAMPLE_GRID
    for key, tau in sorted(samples):
        t = round(round(tau / step) * step, 6)
        if all(k != key or abs(t - e) > 0.5 * step for k, e in (*existing, *out)):
            out.append((key, t))
    if not out and grid is None:
        return _snap(samples, existing, FINE_SAMPLE_GRID)
    return tuple(out)


def _start(problem: GaitProblem, guess, v: float):
    """Initial decision vector, whether it is a warm start, and warm-start multipliers.

    Multipliers are carried only from a solution of this very problem (same rows).
    """
    if guess is None:
        return builtin_guess(problem, v), False, None
    if isinstance(guess, GaitSolution):
        from bipedopt.optimize.refine import transfer, warm_point

        if guess.lam_g is None or guess.gait != problem.gait.name:  # (transfer says why)
            return np.clip(transfer(guess, problem), problem.lbx, problem.ubx), True, None
        x, dual = warm_point(guess._problem(), guess.x, guess.lam_x, guess.lam_g, problem,
                             guess.speed)
        return np.clip(x, problem.lbx, problem.ubx), True, dual
    x = np.asarray(guess, dtype=float).ravel()
    if x.shape != (problem.nx,):
        raise ParameterError("initial_guess", f"array of shape {x.shape}",
                             f"a GaitSolution or an array of {problem.nx} values")
    return x, True, None


def make_solution(problem: GaitProblem, x, v: float, status: str, message: str,
                  limit_scale: float, stats: dict, n: int = 400) -> GaitSolution:
    """Assemble a :class:`GaitSolution` from a decision vector."""
    p = [v, 1.0]
    g = np.array(problem.functions["g"](x, p)).ravel()
    margins = problem.margins(g)
    violated = [f for f, (m, _) in margins.items() if m < -1e-6]
    scale = limit_scale if status == "infeasible" and math.isfinite(limit_scale) else 1.0
    dense = dense_samples(problem, x, v, n, scale)
    d = float(x[problem.block("d").slice][0])
    T_ds = float(x[problem.block("T_ds").slice][0])
    impulses = [{"time": e["time"], "label": e["label"], "left": e["left"],
                 "right": e["right"]} for e in dense["impulses"]]
    return GaitSolution(
        gait=problem.gait.name, speed=v, status=status, message=message,
        cost=float(problem.functions["cost"](x, p)), step_length=d, duration=d / v,
        ds_duration=T_ds, limit_scale=float(limit_scale), violated=violated,
        t=dense["t"], q=dense["q"], v=dense["v"], a=dense["a"], tau=dense["tau"],
        phase=dense["phase"], foot_wrench=dense["foot_wrench"], impulses=impulses,
        margins=margins, stats=stats, knots={"ss": problem.knots.ss, "ds": problem.knots.ds},
        x=np.asarray(x, dtype=float), distribution=problem.options.distribution,
        problem_options=dataclasses.asdict(problem.options), robot=problem.robot,
        problem=problem)
