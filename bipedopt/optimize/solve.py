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
4. The result is certified by :func:`bipedopt.verify`, at the limits it was solved at
   (the printed ones; λ* times them for an infeasible speed); where a sampled family
   fails between samples, samples are added there and the problem re-solved -- the cost,
   or λ* (warm; the refined NLP's derivatives reuse the first one's per-sample kernels,
   :mod:`bipedopt.optimize.kernels`; :mod:`bipedopt.optimize.certify`). Only a passing
   report gives ``status == "optimal"``; an infeasible speed's λ* is the certified one
   (``limit_scale_samples`` keeps the NLP-sample value). If a re-solve of the cost with
   added samples fails, λ* on that refined NLP tells why: above 1, the speed is
   infeasible once the constraints hold there too (the result carries that λ* and gait,
   certified in turn); otherwise ``"failed"``. The λ* <= 1 of an optimal gait is that of
   the certified NLP at its samples, not checked between them.

:class:`GaitSolve` holds one call's state, one method per stage; :meth:`GaitSolve.run`
makes every decision between them. The IPOPT plumbing is :mod:`bipedopt.optimize.ipopt`.
"""

from __future__ import annotations

import logging
import math
import numbers
import time
from dataclasses import dataclass, field, replace

import numpy as np

from bipedopt.exceptions import ParameterError
from bipedopt.gait.catalog import get_gait
from bipedopt.optimize.atlas import robot_key
from bipedopt.optimize.cache import cached_problem, companion_of, default_robot, problem_of
from bipedopt.optimize.certify import FINE_SAMPLE_GRID as FINE_SAMPLE_GRID
from bipedopt.optimize.certify import SAMPLE_GRID as SAMPLE_GRID
from bipedopt.optimize.certify import Certification, certify, distributed_at_scale, snap
from bipedopt.optimize.evaluate import claims_of, motion_of, phase_numbers
from bipedopt.optimize.guess import initial_guess as builtin_guess
from bipedopt.optimize.interrupts import evaluate
from bipedopt.optimize.ipopt import DEFAULT_IPOPT as DEFAULT_IPOPT
from bipedopt.optimize.ipopt import FEASIBLE_IPOPT as FEASIBLE_IPOPT
from bipedopt.optimize.ipopt import SOLVER_KINDS as SOLVER_KINDS
from bipedopt.optimize.ipopt import WARM_IPOPT as WARM_IPOPT
from bipedopt.optimize.ipopt import Result, Solvers, check_ipopt_options
from bipedopt.optimize.problem import GaitProblem, Knots, ProblemOptions
from bipedopt.optimize.refine import transfer, warm_point
from bipedopt.optimize.starts import StartSpec
from bipedopt.solution import GaitSolution, ScalePoint, WarmStart
from bipedopt.verify import check_stored_scale

_Solvers = Solvers  # (the names under which other modules import them)
_snap = snap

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
            built-in guess at a speed expected infeasible this saves the cost solve
            that runs into its iteration cap (about half the time); at a feasible one
            it costs one solve more.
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

    def __post_init__(self):
        object.__setattr__(self, "ipopt", check_ipopt_options(self.ipopt))
        _check_solve_options(self)


def _check_solve_options(options: SolveOptions) -> None:
    """Raise :class:`ParameterError` for a field of ``options`` no solve can use."""
    if not isinstance(options.problem, ProblemOptions):
        raise ParameterError("SolveOptions.problem", options.problem, "a ProblemOptions")
    scales = options.homotopy
    if not (isinstance(scales, tuple | list) and all(
            isinstance(s, numbers.Real) and not isinstance(s, bool) and math.isfinite(s)
            and s > 0 for s in scales)):
        raise ParameterError("SolveOptions.homotopy", scales,
                             "a tuple of finite limit scales > 0, e.g. (3.0, 2.0, 1.5, 1.2, 1.0)")
    for name, least in (("verify_samples", 1), ("samples", 2), ("refine_rounds", 0)):
        value = getattr(options, name)
        if not (isinstance(value, numbers.Integral) and not isinstance(value, bool)
                and value >= least):
            raise ParameterError(f"SolveOptions.{name}", value, f"an integer >= {least}")


NEAR_LIMIT = 0.97
"""A warm start from an optimal neighbour with λ* >= this (or from an infeasible one)
solves λ* first: past the range end the cost is not solved at all."""


MAX_SPEED = 10.0
"""The largest walking speed [m/s] a solve accepts. Walking keeps a foot on the ground,
which bounds the speed by about sqrt(g l) for legs of length l (Froude number 1):
10 m/s would take 10 m legs. Above it a speed is a typo (or a unit slip), and its NLP
overflows."""


def check_speed(v, name: str = "v") -> float:
    """``v`` as a float, or a :class:`ParameterError` saying why it is no walking speed.

    Args:
        v: the speed [m/s].
        name: what the error calls it (``"speeds[3]"`` in a sweep).
    """
    if isinstance(v, bool) or not isinstance(v, int | float | np.floating | np.integer):
        raise ParameterError(name, v, "a walking speed in m/s (a number > 0)")
    if not math.isfinite(v) or not 0 < v <= MAX_SPEED:
        raise ParameterError(name, v, f"finite and > 0 [m/s], at most {MAX_SPEED:g} m/s",
                             "The built-in initial guess covers 0.2 to 1.0 m/s.")
    return float(v)


def check_robot_and_options(robot, options) -> None:
    """Raise :class:`ParameterError` for a robot that is no Biped, options no SolveOptions.

    None is the default of each (the Hydroid, the default options).
    """
    from bipedopt.robot.biped import Biped

    if robot is not None and not isinstance(robot, Biped):
        raise ParameterError("robot", robot, "a bipedopt.Biped or None (the Hydroid)",
                             "e.g. Biped.hydroid() or Biped.from_urdf(path, spec).")
    if options is not None and not isinstance(options, SolveOptions):
        raise ParameterError("options", options, "a SolveOptions or None (the defaults)")


def solve_from(v: float, gait: str = "heel-toe", *, robot=None, knots=None,
               initial_guess=None, distribution: str = "qp",
               options: SolveOptions | None = None) -> GaitSolution:
    """The optimal periodic step of ``gait`` at ``v`` from one start (:class:`GaitSolve`).

    :func:`bipedopt.optimize_gait` (:mod:`bipedopt.optimize.strategy`) chooses the starts;
    a sweep solves each speed from one start (its neighbour's gait, or the built-in guess).

    Args:
        v: walking speed, the hip's mean forward speed [m/s].
        gait: ``"heel-toe"`` (gait 2, alias ``"gait2"``) or ``"flat-foot"`` (gait 1,
            ``"gait1"``).
        robot: a :class:`bipedopt.Biped` (default: the planar Hydroid).
        knots: spline knots per phase: None (the paper's), ``Knots(ss, ds)``,
            ``{"ss": n, "ds": m}`` or ``(ss, ds)``.
        initial_guess: a :class:`GaitSolution` (e.g. at a neighbouring speed, same
            gait and knots, or coarser nested knots), a decision vector, or a built-in
            start (:class:`~bipedopt.optimize.starts.StartSpec`, solved as the built-in
            guess is); default: the built-in guess (:mod:`bipedopt.optimize.guess`).
        distribution: ``"qp"`` or ``"paper"`` (see :class:`ProblemOptions`).
        options: :class:`SolveOptions`.

    Returns:
        A :class:`GaitSolution`; an infeasible speed is a result with
        ``status == "infeasible"``, not an exception.

    Raises:
        ParameterError: v is not a finite positive number; bad knots.
        ChoiceError: unknown gait or distribution mode (the message lists the valid ones).
    """
    v = check_speed(v)
    check_robot_and_options(robot, options)
    return GaitSolve(v, gait, robot, knots, initial_guess, distribution, options).run()


@dataclass(frozen=True)
class CostOptimum:
    """Where a start's cost stage ended on ``problem``, and the solution it led to.

    ``cost``, ``d`` and ``T_ds`` are the cost-stage end point's; ``solution`` the
    certified optimal solution the start's pipeline returned from there.

    Two cost-stage end points of one gait (robot, gait, knots) whose cost, d and T_DS
    agree within :data:`SAME_COST_OPTIMUM` (relative) are one local optimum, on NLPs that
    differ only by added samples too: the certified solution of either is the answer
    (certification judges the motion on its dense grid, whatever the NLP's samples).
    """

    problem: GaitProblem
    cost: float
    d: float
    T_ds: float
    solution: GaitSolution

    def holds(self, problem: GaitProblem, res: Result | None, v: float) -> bool:
        """Whether the cost solve ``res`` of ``problem`` ended on this optimum."""
        if not _converged(res) or _but_samples(problem) != _but_samples(self.problem):
            return False
        d, T_ds, _, _ = phase_numbers(problem, res.x, v)
        return all(relatively_close(a, b, SAME_COST_OPTIMUM)
                   for a, b in ((float(res.f), self.cost), (float(d), self.d),
                                (float(T_ds), self.T_ds)))


def relatively_close(a: float, b: float, tol: float) -> bool:
    """Whether ``a`` and ``b`` agree within ``tol`` relative to the larger of them."""
    return abs(a - b) <= tol * max(abs(a), abs(b))


def _but_samples(problem: GaitProblem) -> tuple:
    """What makes ``problem`` the NLP it is, but for the samples certification added."""
    return (problem.robot, problem.gait.name, problem.knots,
            replace(problem.options, extra_samples=()))


SAME_COST_OPTIMUM = 1e-3
"""Relative agreement of cost, d and T_DS of two cost-stage end points that are one
optimum. It is the sweep's (``sweep.relax.RELAX_TOLERANCE``: a cost within 0.1 % is no
other answer), which the default call is to agree with; the NLPs of two starts can
differ by their added samples, which moves one optimum's cost by about 1e-4."""


class GaitSolve:
    """One call of :func:`optimize_gait`: its problem, start and stages.

    Building it is the first stage (the problem, built or reused, and the start);
    :meth:`run` runs the others in order and makes every decision between them. Each
    solve is recorded in :attr:`stages`, which becomes the solution's
    ``stats["stages"]``.

    Attributes:
        v: walking speed [m/s].
        gait: the :class:`~bipedopt.gait.catalog.Gait`.
        robot: the :class:`bipedopt.Biped`.
        knots: the :class:`Knots`.
        distribution: ``"qp"`` or ``"paper"``.
        options: the :class:`SolveOptions`.
        guess: the ``initial_guess`` as given (a :class:`GaitSolution`, an array or None).
        problem: the NLP at the printed limits.
        solvers: its IPOPT solvers.
        x0: the start's decision vector.
        warm: whether the start is a given one (not the built-in guess).
        dual: the start's multipliers (only from a solution of this very problem), or None.
        s0: the limit scale a λ* solve from the start begins at: 5 % above the
            neighbour's λ* if that is above 1 (the start is near-feasible there), else 1.5.
        stages: one entry per IPOPT solve, in order.
        stats: the solution's statistics (set when the result is assembled).
    """

    def __init__(self, v: float, gait, robot, knots, initial_guess, distribution: str,
                 options: SolveOptions | None):
        self.v, self.gait = v, get_gait(gait)
        self.options = options or SolveOptions()
        problem_options = replace(self.options.problem, distribution=distribution)
        self.robot = robot or default_robot()
        self.knots, self.distribution = Knots.parse(knots, self.gait), distribution
        self.guess = initial_guess = _on_robot(initial_guess, self.robot)
        problem_options = _inherit_samples(problem_options, initial_guess, self.gait,
                                           self.knots)
        t0 = time.perf_counter()
        self.problem = cached_problem(self.robot, self.gait, self.knots, distribution,
                                      problem_options)
        self.build_seconds = time.perf_counter() - t0
        self.solvers = Solvers(self.problem, self.options.ipopt)
        self.x0, self.warm, self.dual = _start(self.problem, initial_guess, v)
        s_guess = getattr(initial_guess, "limit_scale", math.nan)
        self.s0 = 1.05 * s_guess if math.isfinite(s_guess) and s_guess > 1 else 1.5
        self.stages: list[dict] = []
        self.stats: dict = {}
        self.cost_result: Result | None = None  # the cost stage's end point, if it converged
        self.t_solve = time.perf_counter()

    def run(self, earlier: tuple[CostOptimum, ...] = ()) -> GaitSolution:
        """Solve, certify and return the :class:`GaitSolution` (the strategy's decisions).

        ``earlier``: where the cost stages of other starts of the same call ended, each
        with the certified solution its pipeline returned from there. A cost stage that
        ends on one of them (:meth:`CostOptimum.holds`) returns that solution
        (:meth:`twin`): λ* and certification from one optimum of one NLP give one answer,
        so they are not run again.
        """
        companion = self.limit_scale(self.x0, self.s0) if self.lambda_first() else None
        known = _converged(companion)
        infeasible = known and companion.scale > 1.0
        # no multipliers to warm-start the cost from the neighbour: start it from the
        # companion's gait, which is feasible
        from_companion = known and not infeasible and self.dual is None
        best = None
        if from_companion:
            best = self.cost_from(companion)
        elif not infeasible:
            best = self.cost_at_printed_limits(retry_cold=not known)
        if not _converged(best) and self.options.fallback:
            # the companion from the start: the smallest feasible scale λ*, then (if
            # λ* <= 1) the cost at the printed limits from that feasible gait
            if companion is None:
                companion = self.limit_scale(self.x0 if self.warm else best.x, self.s0)
            if not companion.success and any(s > 1.0 for s in self.options.homotopy):
                companion = self.homotopy()
            if companion.success and companion.scale <= 1.0 and not from_companion:
                best = self.cost_from(companion)
        self.cost_result = best if _converged(best) else None
        twin = next((e for e in earlier if e.holds(self.problem, best, self.v)), None)
        if twin is not None:
            return self.twin(twin)
        # (a speed solved at the printed limits gets λ* after its certification, on the
        # certified problem: one IPOPT solver fewer when certification adds samples)
        sol = self.assemble(best, companion)
        if sol.status == "infeasible":
            return self.certified_limit_scale(sol, companion)
        state = (self.problem, companion) if _converged(companion) else None
        if not _converged(best):
            return _finish(sol, companion=state)
        return self.final_limit_scale(self.certified(sol, best), state)

    def twin(self, earlier: CostOptimum) -> GaitSolution:
        """The solution of the start whose cost stage ended where this one's did.

        It carries this start's statistics: its own stages and time, and ``same_as``, the
        cost at which the other start's cost stage ended.
        """
        self.stats = {**earlier.solution.stats, "iterations": self.iterations(),
                      "stages": self.stages, "build_seconds": self.build_seconds,
                      "solve_seconds": time.perf_counter() - self.t_solve,
                      "certify_seconds": 0.0, "same_as": earlier.cost}
        return replace(earlier.solution, stats=self.stats)

    def cost_optimum(self, sol: GaitSolution) -> CostOptimum | None:
        """Where this start's cost stage ended, with its final solution ``sol``.

        None unless both the cost stage converged and ``sol`` is optimal (certified):
        later starts of the call are compared with it (:meth:`run`).
        """
        if self.cost_result is None or sol.status != "optimal":
            return None
        d, T_ds, _, _ = phase_numbers(self.problem, self.cost_result.x, self.v)
        return CostOptimum(self.problem, float(self.cost_result.f), float(d), float(T_ds), sol)

    def lambda_first(self) -> bool:
        """Whether λ* is solved before the cost.

        Asked for (``scale_first``), or from a neighbour that is infeasible or near its
        limits (λ* >= :data:`NEAR_LIMIT`): a cost solve at an infeasible speed runs into
        its iteration cap, where λ* warm from the neighbour's companion takes a few
        iterations; the cost is then solved only if λ* <= 1.
        """
        status = getattr(self.guess, "status", "")
        s_guess = getattr(self.guess, "limit_scale", math.nan)
        return self.options.scale_first or self.warm and (
            status == "infeasible" or (status == "optimal" and s_guess >= NEAR_LIMIT))

    # -- the stages -----------------------------------------------------------------------

    def cost(self, x, s: float, dual=None) -> Result:
        """The cost at limit scale ``s`` from ``x`` (``dual``: warm-start multipliers)."""
        res = self.solvers.solve_cost(x, self.v, s, dual)
        st = res.stats
        self.stages.append(res.stage(f"cost@{s:g}" + (" warm" if dual is not None else "")))
        log.info("%s v=%.3f: cost at limit scale %g: %s after %d iterations (cost %.1f)",
                 self.gait.name, self.v, s, st["return_status"], st["iter_count"], res.f)
        return res

    def cost_at_printed_limits(self, retry_cold: bool) -> Result:
        """The cost at s = 1 from the start, with its multipliers if it has them.

        ``retry_cold``: if the warm solve fails, solve again from IPOPT's default start.
        """
        res = self.cost(self.x0, 1.0, self.dual)
        if not res.success and self.dual is not None and retry_cold:
            res = self.cost(self.x0, 1.0)
        return res

    def cost_from(self, companion: Result) -> Result:
        """The cost at the printed limits from the companion's feasible gait.

        Warm, with its multipliers; if that fails, from IPOPT's default start.
        """
        res = self.cost(companion.x, 1.0, (companion.lam_x, companion.lam_g))
        return res if res.success else self.cost(companion.x, 1.0)

    def homotopy(self) -> Result:
        """λ* after a continuation on the limit scale, wide to narrow.

        The cost is solved at each scale of ``options.homotopy`` above 1, each from the
        last gait found; λ* starts from the last one that converged.
        """
        x_ok, s_ok = self.x0, 3.0
        for s in (s for s in self.options.homotopy if s > 1.0):
            res = self.cost(x_ok, s)
            if res.success:
                x_ok, s_ok = res.x, s
        return self.limit_scale(x_ok, s_ok)

    def limit_scale(self, x, s0: float, on: GaitProblem | None = None,
                    feasible_at: float | None = None, near: bool = False) -> Result:
        """λ*, the companion problem, on the problem ``on`` (default: this one).

        Warm from the neighbour's λ* solve (:meth:`limit_scale_from_neighbour`), else
        from ``x`` at scale ``s0``. From a gait feasible at a known scale
        (``feasible_at``) or feasible but for a few rows (``near``), ``x`` starts with
        the warm options and zero multipliers: IPOPT's default start (barrier 0.1)
        would first inflate s to centre the many tight limit rows.
        """
        on = on or self.problem
        solvers = self.solvers if on is self.problem else Solvers(on, self.options.ipopt)
        res = self.limit_scale_from_neighbour(on, solvers, feasible_at)
        if res is None or not res.success:
            zero = (np.zeros(on.nx), np.zeros(on.ng)) if feasible_at or near else None
            res = solvers.solve_scale(x, self.v, s0, zero, kind="feasible" if zero else None)
            self.stages.append(res.stage("limit scale"))
        st = res.stats
        log.info("%s v=%.3f: limit scale %.4f: %s after %d iterations", self.gait.name,
                 self.v, res.scale, st["return_status"], st["iter_count"])
        return res

    def limit_scale_from_neighbour(self, on: GaitProblem, solvers: Solvers,
                                   feasible_at: float | None) -> Result | None:
        """λ* warm from the neighbour's λ* solve (primal-dual), or None if it has none.

        Its point is carried over by labels when certification added samples since. A
        λ* above a scale at which the gait is known feasible (``feasible_at``) is a
        local minimum: then None too (λ* starts again from that gait).
        """
        prev = companion_of(self.guess)
        if not (self.warm and prev is not None and prev[0].robot is on.robot
                and prev[0].gait.name == on.gait.name and prev[0].knots == on.knots):
            return None
        x_prev, dual = warm_point(prev[0], prev[1].x, prev[1].lam_x, prev[1].lam_g, on,
                                  self.v)
        res = solvers.solve_scale(np.clip(x_prev, on.lbx, on.ubx), self.v, prev[1].scale,
                                  dual)
        self.stages.append(res.stage("limit scale warm"))
        if res.success and feasible_at is not None and res.scale > feasible_at:
            return None
        return res

    def assemble(self, best: Result | None, companion: Result | None) -> GaitSolution:
        """The solution the solves found, and its statistics (:attr:`stats`).

        Optimal if the cost at the printed limits converged; else infeasible if λ* > 1
        (the gait at s = λ*); else failed (the last gait found).
        """
        limit_scale = companion.scale if _converged(companion) else math.nan
        solve_seconds = time.perf_counter() - self.t_solve
        if _converged(best):
            x, status, message = best.x, "optimal", "solved: " + self.summary()
        elif _converged(companion) and limit_scale > 1.0:
            x, status, message = companion.x, "infeasible", _infeasible_message(limit_scale)
        else:
            x = companion.x if _converged(companion) else (
                best.x if best is not None else self.x0)
            status, message = "failed", "no solution found: " + self.summary()
        self.stats = {"iterations": self.iterations(), "stages": self.stages,
                      "build_seconds": self.build_seconds, "solve_seconds": solve_seconds,
                      "n_motion": self.problem.n_motion, "nx": self.problem.nx,
                      "ng": self.problem.ng}
        return self.solution(self.problem, x, status, message, limit_scale)

    def certified(self, sol: GaitSolution, best: Result) -> Certification:
        """Certify the optimum (:func:`bipedopt.optimize.certify.certify`), timed."""
        t_cert = time.perf_counter()
        cert = certify(sol, (best.lam_x, best.lam_g), self)
        self.stats["certify_seconds"] = time.perf_counter() - t_cert
        return cert

    def final_limit_scale(self, cert: Certification, companion) -> GaitSolution:
        """λ* of the certified gait (``options.limit_scale``), and the final solution.

        On the certified problem from the certified gait, feasible at the printed limits;
        or, when a re-solve with added samples failed, on that refined problem: its λ*
        tells a speed infeasible under the added rows (λ* > 1, then certified at that
        scale: :meth:`certified_limit_scale`) from a solver failure. Not solved again when
        the start went through λ* and certification added no samples (``companion``, the
        λ* solve so far, is on the certified problem). A λ* <= 1 holds at the NLP's
        samples: the gait at that scale is not certified between them.
        """
        unsolved = cert.unsolved if self.options.fallback else None
        final = cert.solution.warm.problem if unsolved is None else unsolved
        sol, dual, report = cert.solution, cert.dual, cert.report
        if not (self.options.limit_scale or unsolved is not None) or (
                companion is not None and companion[0] is final):
            return _finish(sol, companion=companion, dual=dual, report=report)
        t_scale = time.perf_counter()
        if unsolved is None:  # (feasible at the printed limits)
            res = self.limit_scale(sol.x, 1.0, on=final, feasible_at=1.0)
        else:  # (feasible but for the added rows)
            res = self.limit_scale(np.clip(transfer(sol, final), final.lbx, final.ubx), 1.0,
                                   on=final, near=True)
        self.stats["solve_seconds"] += time.perf_counter() - t_scale
        self.stats["iterations"] = self.iterations()
        if res.success and unsolved is not None and res.scale > 1.0:
            return self.infeasible_with_samples(cert, final, res)
        if res.success:
            companion = (final, res)
        return _finish(sol, companion=companion, dual=dual, report=report)

    def infeasible_with_samples(self, cert: Certification, final: GaitProblem,
                                res: Result) -> GaitSolution:
        """The gait at λ* > 1 of the refined problem whose re-solve failed, certified."""
        was = cert.solution.limit_scale
        before = f"without them λ* was {was:.4f}, and " if math.isfinite(was) else ""
        lead = "with the samples certification added, "
        notes = (f"{before}certification failed: {'; '.join(cert.report.failures())}",)
        sol = self.solution(final, res.x, "infeasible",
                            _infeasible_message(res.scale, lead, notes), res.scale)
        return self.certified_limit_scale(sol, res, lead, notes)

    def certified_limit_scale(self, sol: GaitSolution, res: Result, lead: str = "",
                              notes: tuple[str, ...] = ()) -> GaitSolution:
        """The infeasible ``sol`` (the gait at s = λ* of the λ* solve ``res``), certified.

        Verified at s = λ*; where a sampled family fails between samples, λ* is re-solved
        with samples added there (:func:`~bipedopt.optimize.certify.certify`), so the
        result's λ* holds between the samples too. Its ``limit_scale_samples`` is the
        λ* of ``res`` (at the NLP's samples); a certification that fails is stated in
        the message and the report, the status stays ``"infeasible"``.

        Args:
            sol: the solution at s = λ*, status ``"infeasible"``.
            res: the converged λ* solve it is the gait of.
            lead: how the message introduces λ* (:func:`_infeasible_message`).
            notes: what the message adds after λ*, before the certification's note.
        """
        t_cert = time.perf_counter()
        cert = certify(sol, (res.lam_x, res.lam_g), self)
        self.stats["certify_seconds"] = (self.stats.get("certify_seconds", 0.0)
                                         + time.perf_counter() - t_cert)
        final, last = cert.solution, cert.result or res
        note = _certification_note(res.scale, cert)
        message = _infeasible_message(final.limit_scale, lead, (*notes, note))
        return _finish(replace(final, message=message),
                       companion=(final.warm.problem, last), report=cert.report,
                       sample_scale=res.scale)

    # -- what the stages share ------------------------------------------------------------

    def solution(self, problem: GaitProblem, x, status: str, message: str,
                 limit_scale: float) -> GaitSolution:
        """The solution of ``problem`` at ``x`` (:func:`make_solution`), with :attr:`stats`.

        An infeasible one, the gait at s = λ*, takes the distribution QP's double-support
        wrenches at that scale (:func:`~bipedopt.optimize.certify.distributed_at_scale`):
        the λ* solve leaves them anywhere in their feasible set.
        """
        if status == "infeasible":
            x = distributed_at_scale(problem, x, self.v, limit_scale)
        return make_solution(problem, x, self.v, status, message, limit_scale, self.stats,
                             self.options.samples)

    def with_samples(self, problem: GaitProblem, samples) -> GaitProblem:
        """``problem`` with ``samples`` added (:func:`cached_problem`)."""
        extra = (*tuple(problem.options.extra_samples), *samples)
        return cached_problem(self.robot, self.gait, self.knots, self.distribution,
                              replace(problem.options, extra_samples=extra))

    def iterations(self) -> int:
        """IPOPT iterations of every stage so far."""
        return int(sum(s["iterations"] for s in self.stages))

    def summary(self) -> str:
        """The stages and how each ended, for the message."""
        return ", ".join(f"{s['stage']} {s['status']}" for s in self.stages)


def _converged(res: Result | None) -> bool:
    return res is not None and res.success


def _infeasible_message(scale: float, lead: str = "", notes: tuple[str, ...] = ()) -> str:
    """The message of an infeasible result: λ* (introduced by ``lead``) and ``notes``."""
    detail = "; ".join(("gait shown at that scale", *notes))
    return (f"infeasible under the printed limits: {lead}the limits must be scaled by "
            f"λ* = {scale:.4f} ({detail})")


def _certification_note(sample_scale: float, cert: Certification) -> str:
    """What the certification of the gait at λ* found, for the message."""
    samples = ("" if cert.result is None else
               f" (at the NLP's samples alone λ* = {sample_scale:.4f}; samples added where "
               f"that gait failed between them)")
    if cert.report.passed:
        return "certified on the dense grid at that scale" + samples
    unsolved = ("; re-solving λ* with the samples it added failed"
                if cert.unsolved is not None else "")
    return (f"λ* holds at the NLP's samples only{samples}: certification at that scale "
            f"failed: {'; '.join(cert.report.failures())}{unsolved}")


def _finish(sol: GaitSolution, *, companion=None, dual=None, report=None,
            sample_scale: float | None = None) -> GaitSolution:
    """The final solution: ``sol`` with the solver's state and the certification.

    Args:
        sol: the solution as :func:`make_solution` built it.
        companion: the last converged λ* solve, ``(problem, Result)``: a warm start of
            the next speed's λ*; the solution's ``limit_scale`` is its λ*.
        dual: the multipliers ``(lam_x, lam_g)`` at ``sol.x``, for a warm start.
        report: the certification of ``sol``; if an optimal solution's failed, the status
            is ``"failed"`` (only a passing report gives ``"optimal"``) and the message
            says why; an infeasible solution's message says so itself.
        sample_scale: λ* at the NLP's samples before certification added samples for it
            (``limit_scale_samples``; default: the companion's λ*).
    """
    changes: dict = {}
    if report is not None:
        changes["report"] = report
        if not report.passed and sol.status == "optimal":
            changes["status"] = "failed"
            changes["message"] = (sol.message + "; certification failed: "
                                  + "; ".join(report.failures()))
    lam_x, lam_g = dual if dual is not None else (sol.lam_x, sol.lam_g)
    if companion is not None:
        changes["limit_scale"] = companion[1].scale
        changes["limit_scale_samples"] = (companion[1].scale if sample_scale is None
                                          else sample_scale)
    companion = companion if companion is not None else sol.companion
    changes["warm"] = WarmStart(lam_x, lam_g, sol.warm.problem, companion,
                                scale_point_of(companion, sol.warm.problem))
    final = replace(sol, **changes)
    if report is not None and "limit_scale" in changes and "stored scale" in report.checks:
        # (the report was made before this λ*: its λ* check is made again for it)
        report = replace(report, checks=dict(report.checks))
        check_stored_scale(report, final)
        final = replace(final, report=report)
    return final


def scale_point_of(companion, problem) -> ScalePoint | None:
    """The saved form of ``companion`` (a λ* solve) if it is on ``problem``, else None.

    A saved solution rebuilds its own NLP only (:func:`problem_of`): a λ* point on
    another NLP (an unsolved refinement) could not be mapped back to it.
    """
    if companion is None or companion[0] is not problem or not companion[1].success:
        return None
    res = companion[1]
    return ScalePoint(res.x, res.lam_x, res.lam_g, float(res.scale))


def _on_robot(guess, robot):
    """``guess`` on ``robot`` itself when it is a solution of an equal robot.

    A loaded solution carries its own instance of its robot; the NLPs this process
    keeps are per robot instance (:func:`cached_problem`). Given an equal robot's
    (:func:`~bipedopt.optimize.atlas.robot_key`: same model, limits and friction), its
    NLP and its λ* solve are the ones this solve builds, and are not built twice.
    """
    if not isinstance(guess, GaitSolution) or guess.robot is robot or guess.robot is None:
        return guess
    return replace(guess, robot=robot) if robot_key(guess.robot) == robot_key(robot) else guess


def _inherit_samples(options: ProblemOptions, guess, gait, knots) -> ProblemOptions:
    """A warm start of the same gait and knots brings the samples its certification added."""
    if not isinstance(guess, GaitSolution) or guess.gait != gait.name:
        return options
    if guess.knots != knots:
        return options
    return with_samples_of(options, [guess])


def with_samples_of(options: ProblemOptions, solutions) -> ProblemOptions:
    """``options`` with the samples certification added to each of ``solutions``.

    The solutions are of the same gait and knots; the samples follow ``options``' own,
    each once, in order.
    """
    added = [tuple(p) for sol in solutions for p in sol.problem_options.extra_samples]
    extra = tuple(dict.fromkeys((*options.extra_samples, *added)))
    return replace(options, extra_samples=extra)


def _start(problem: GaitProblem, guess, v: float):
    """Initial decision vector, whether it is a warm start, and warm-start multipliers.

    A built-in start (None: the reference, or a :class:`StartSpec`) is not a warm start.

    Multipliers are carried only from a solution of this very problem (same rows).
    """
    if guess is None or isinstance(guess, StartSpec):  # (a built-in start: solved cold)
        return builtin_guess(problem, v, guess), False, None
    if isinstance(guess, GaitSolution):
        if guess.lam_g is None or guess.gait != problem.gait.name:  # (transfer says why)
            return np.clip(transfer(guess, problem), problem.lbx, problem.ubx), True, None
        source, x_src = problem_of(guess)
        x, dual = warm_point(source, x_src, guess.lam_x, guess.lam_g, problem, guess.speed)
        return np.clip(x, problem.lbx, problem.ubx), True, dual
    try:
        x = np.asarray(guess, dtype=float).ravel()
    except (TypeError, ValueError) as err:
        raise ParameterError("initial_guess", guess, "a GaitSolution, a StartSpec, None or "
                             f"an array of {problem.nx} numbers") from err
    if x.shape != (problem.nx,):
        raise ParameterError("initial_guess", f"array of shape {x.shape}",
                             f"a GaitSolution or an array of {problem.nx} values")
    _check_finite_start(x)
    return x, True, None


def _check_finite_start(x: np.ndarray) -> None:
    """Raise :class:`ParameterError` if the given start ``x`` has a NaN or inf.

    IPOPT would only report NaNs in the constraints, and the solve end in an error far
    from the cause. (A :class:`GaitSolution` start is not checked: a sweep's neighbour
    that IPOPT left there is a failed start, which the sweep retries, not an error.)
    """
    bad = np.flatnonzero(~np.isfinite(x))
    if bad.size:
        raise ParameterError("initial_guess", f"array with {bad.size} NaN/inf entries (the first "
                             f"at index {bad[0]}: {x[bad[0]]})", "finite everywhere",
                             "Start from a solution (its .x), or leave initial_guess=None for "
                             "the built-in guess.")


def make_solution(problem: GaitProblem, x, v: float, status: str, message: str,
                  limit_scale: float, stats: dict, n: int = 400) -> GaitSolution:
    """Assemble a :class:`GaitSolution` from a decision vector of ``problem``.

    The solution carries its motion and the NLP's claims at its samples (what
    certification judges), and ``problem`` as its warm-start state.
    """
    p = [v, 1.0]
    g = np.array(evaluate(problem.functions["g"], x, p)).ravel()
    margins = problem.margins(g)
    violated = [f for f, (m, _) in margins.items() if m < -1e-6]
    scale = limit_scale if status == "infeasible" and math.isfinite(limit_scale) else 1.0
    motion = motion_of(problem, x, v)
    dense = motion.samples(n, problem.options.distribution, scale,
                           scaled_limits=problem.options.scaled_limits)
    impulses = [{"time": e["time"], "label": e["label"], "left": e["left"],
                 "right": e["right"]} for e in dense["impulses"]]
    return GaitSolution(
        gait=problem.gait.name, speed=v, status=status, message=message,
        cost=float(evaluate(problem.functions["cost"], x, p)), step_length=motion.d,
        duration=motion.d / v, ds_duration=motion.T_ds, limit_scale=float(limit_scale),
        violated=violated, t=dense["t"], q=dense["q"], v=dense["v"], a=dense["a"],
        tau=dense["tau"], phase=dense["phase"], foot_wrench=dense["foot_wrench"],
        impulses=impulses, margins=margins, stats=stats, knots=problem.knots,
        x=np.asarray(x, dtype=float), problem_options=problem.options, robot=problem.robot,
        motion=motion, nlp_samples=claims_of(problem, x, v), warm=WarmStart(problem=problem))
