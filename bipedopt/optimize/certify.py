"""Certification of a solved gait, and the re-solves it asks for.

:func:`bipedopt.verify` judges a solution on a dense grid, under the limits it was solved
at: the printed ones for an optimal gait, the limits scaled by λ* for an infeasible one
(the gait at the smallest feasible limit scale). Where a family the NLP imposes only at
its samples (:data:`bipedopt.constraints.SAMPLED`) fails between them, :func:`certify`
adds constraint-only samples at the worst violations (DESIGN: "certify on a fine grid ...
add samples where the certification fails"), re-solves warm from the current point
(primal and dual: the added rows start with zero multipliers) what the solution solved --
the cost at the printed limits, or λ* -- and verifies again. The samples are snapped to a
grid (:data:`SAMPLE_GRID`), so that neighbouring speeds of a sweep add the same samples
and share one cached problem.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from bipedopt.constraints import SAMPLED
from bipedopt.dynamics.distribution import distribute_batch, distribution_qp
from bipedopt.optimize.interrupts import evaluate
from bipedopt.optimize.ipopt import Result, Solvers
from bipedopt.optimize.problem import GaitProblem
from bipedopt.optimize.refine import WRENCH_DIGITS, warm_point
from bipedopt.robot.limits import limit_factors
from bipedopt.solution import GaitSolution
from bipedopt.verify import VerificationReport, verify

log = logging.getLogger("bipedopt")

SAMPLE_GRID = 0.002
"""Samples added by certification are snapped to multiples of this phase fraction, so
that neighbouring speeds of a sweep add the same samples (one problem, cached)."""

PER_PHASE = {"optimal": 4, "infeasible": 8}
"""Samples added per phase and round where a gait of each status fails between samples.

The gait at λ* presses against the limits wherever it can (the smallest scale balances
them), so its violations between samples are spread over more of each phase than an
optimum's, and each re-solve of λ* moves them: it gets twice an optimum's samples per
round, within the same ``refine_rounds``."""

FINE_SAMPLE_GRID = 0.0002
"""The grid of a violation that the :data:`SAMPLE_GRID` cannot separate from the samples
already there (a short violation within half a grid step of a sample)."""


class Certified(Protocol):
    """What :func:`certify` needs of the solve whose result it certifies.

    Implemented by :class:`bipedopt.optimize.solve.GaitSolve`.

    Attributes:
        v: walking speed [m/s].
        options: the :class:`~bipedopt.optimize.solve.SolveOptions` (``refine_rounds``,
            ``verify_samples``, ``ipopt``).
        stats: the solution's statistics; each re-solve is appended to its stages.
    """

    v: float
    options: Any
    stats: dict

    def with_samples(self, problem: GaitProblem, samples) -> GaitProblem:
        """``problem`` with ``samples`` ((phase key, tau) pairs) added, cached."""

    def solution(self, problem: GaitProblem, x, status: str, message: str,
                 limit_scale: float) -> GaitSolution:
        """The solution of ``problem`` at decision vector ``x``."""


@dataclass
class Certification:
    """The outcome of :func:`certify`.

    Attributes:
        solution: the last solution verified (built as the solve built it: status
            ``"optimal"`` or ``"infeasible"``, no solver state attached).
        dual: the multipliers ``(lam_x, lam_g)`` at ``solution.x``.
        report: the verification of ``solution``; it passed unless every round failed.
        unsolved: the refined problem whose re-solve failed (None if none did).
        result: the last re-solve that converged (None if none ran): for an infeasible
            solution the λ* solve of ``solution``'s problem.
    """

    solution: GaitSolution
    dual: tuple
    report: VerificationReport
    unsolved: GaitProblem | None = None
    result: Result | None = None


def certify(sol: GaitSolution, dual: tuple, solve: Certified) -> Certification:
    """Verify ``sol``; where a sampled family fails between samples, add samples and re-solve.

    Each of at most ``solve.options.refine_rounds`` rounds adds samples where the
    verification fails (:func:`samples_to_add`) and re-solves on the refined problem what
    ``sol`` is the solution of: the cost at the printed limits for an optimal gait
    (:func:`resolve_with_samples`), λ* for an infeasible one
    (:func:`resolve_scale_with_samples`), which is verified at its λ*
    (:func:`bipedopt.verify.verify`'s default scale). The last solution is verified once
    more.

    Args:
        sol: the solution to certify, of status ``"optimal"`` or ``"infeasible"``.
        dual: its multipliers ``(lam_x, lam_g)`` (of the λ* solve if infeasible).
        solve: the solve that found it (:class:`Certified`).

    Returns:
        The :class:`Certification`: the last solution and its verification.
    """
    options = solve.options
    problem, last = sol.warm.problem, None
    resolve = resolve_scale_with_samples if sol.status == "infeasible" else resolve_with_samples
    for _ in range(options.refine_rounds):
        report = verify(sol, n=options.verify_samples)
        new = samples_to_add(report, problem, PER_PHASE[sol.status])
        if not new:
            return Certification(sol, dual, report, result=last)
        log.info("%s v=%.3f: certification failed (%s); adding %d samples",
                 problem.gait.name, solve.v, ", ".join(_failing(report)), len(new))
        refined = solve.with_samples(problem, new)
        res = resolve(problem, sol, dual, refined, solve.v, options.ipopt)
        solve.stats["stages"].append(res.stage(f"{_stage_name(sol)} +{len(new)} samples"))
        solve.stats["iterations"] += res.stats["iter_count"]
        if not res.success:
            return Certification(sol, dual, report, unsolved=refined, result=last)
        problem, dual, last = refined, (res.lam_x, res.lam_g), res
        solve.stats["extra_samples"] = len(problem.options.extra_samples)
        solve.stats["nx"], solve.stats["ng"] = problem.nx, problem.ng  # (the certified NLP)
        scale = res.scale if sol.status == "infeasible" else sol.limit_scale
        sol = solve.solution(problem, res.x, sol.status, sol.message, scale)
    return Certification(sol, dual, verify(sol, n=options.verify_samples), result=last)


def _stage_name(sol: GaitSolution) -> str:
    return "limit scale" if sol.status == "infeasible" else "cost@1"


def _failing(report: VerificationReport) -> list[str]:
    return [c.name for c in report.checks.values() if not c.passed]


def samples_to_add(report: VerificationReport, problem: GaitProblem,
                   per_phase: int = 4) -> tuple:
    """Samples where ``report`` fails, for a refined ``problem``; () if samples cannot help.

    Samples help only when every failing family is one the NLP imposes at its samples
    (:data:`bipedopt.constraints.SAMPLED`) and a violation lies away from the samples already
    there (:func:`snap`). At most ``per_phase`` per phase and group of families, at the
    worst violations (:meth:`~bipedopt.verify.VerificationReport.violation_samples`).
    """
    failing = _failing(report)
    if not failing or not set(failing) <= set(SAMPLED):
        return ()
    old = tuple(problem.options.extra_samples)
    return snap(report.violation_samples(per_phase=per_phase), {*old, *phase_nodes(problem)})


def resolve_with_samples(source: GaitProblem, sol: GaitSolution, dual: tuple,
                         problem: GaitProblem, v: float, ipopt: dict) -> Result:
    """The cost at the printed limits on ``problem``, warm from ``sol`` of ``source``.

    From the optimum, with the added rows violated at zero multipliers, the monotone
    barrier (:data:`~bipedopt.optimize.ipopt.FEASIBLE_IPOPT`) converges in fewer
    iterations than the adaptive one; if that fails, IPOPT's default start.
    """
    x0, dual0 = warm_point(source, sol.x, dual[0], dual[1], problem, v)
    solvers = Solvers(problem, ipopt)
    res = solvers.solve_cost(x0, v, 1.0, dual0, kind="feasible" if dual0 else None)
    if not res.success and dual0 is not None:
        res = solvers.solve_cost(x0, v, 1.0)
    return res


def resolve_scale_with_samples(source: GaitProblem, sol: GaitSolution, dual: tuple,
                               problem: GaitProblem, v: float, ipopt: dict) -> Result:
    """λ* (the companion problem) on ``problem``, warm from ``sol``, the gait at λ* of ``source``.

    From λ* with the added rows violated at zero multipliers, as for the cost
    (:func:`resolve_with_samples`): the monotone barrier from ``sol``'s scale, then, if
    that fails, IPOPT's default start.
    """
    x0, dual0 = warm_point(source, sol.x, dual[0], dual[1], problem, v)
    solvers = Solvers(problem, ipopt)
    res = solvers.solve_scale(x0, v, sol.limit_scale, dual0,
                              kind="feasible" if dual0 else None)
    if not res.success and dual0 is not None:
        res = solvers.solve_scale(x0, v, sol.limit_scale)
    return res


def phase_nodes(problem: GaitProblem) -> set[tuple[str, float]]:
    """(phase key, tau) of the problem's quadrature nodes, where rows are already imposed."""
    return {(lay.key, float(t)) for lay in problem.phases for t in lay.quadrature_tau}


def snap(samples, existing, grid: float | None = None) -> tuple[tuple[str, float], ...]:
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
        return snap(samples, existing, FINE_SAMPLE_GRID)
    return tuple(out)


def distributed_at_scale(problem: GaitProblem, x, v: float, scale: float) -> np.ndarray:
    """``x`` with each double-support sample's wrench the distribution QP's at limit scale s.

    The λ* problem minimises s alone: a double-support wrench that no binding limit pins
    is left anywhere in its feasible set, where the cost would pick the distribution
    QP's (min ΓᵀΓ, eqs. (19), (26)) -- what the ``distribution`` family certifies. The QP
    under the NLP's limits at ``scale`` (Table IV times ``scale (1 - margin)``) has the
    NLP's wrench as a feasible point, so its solution keeps every row of the NLP at that
    scale; a sample whose QP has no solution within its tolerance (a feasible set that
    is a point, to IPOPT's tolerance) keeps the NLP's wrench. Each wrench is then
    projected onto the base equations (eq. (11)): IPOPT meets them to its tolerance on
    rows in units of m g (1e-8 m g is 4e-6 N), certification to 1e-6 N; the projection
    moves the wrench by that residual. The motion is unchanged. The wrenches are rounded
    as a start's are (:data:`WRENCH_DIGITS`), so that the result has the same bits in
    every process.
    """
    x = np.array(x, dtype=float)
    if problem.options.distribution != "qp":
        return x
    robot = problem.robot
    limits = tuple(limit_factors(robot, name, scale, problem.options.scaled_limits)
                   * (1.0 - problem.options.limit_margin) * getattr(robot, f"{name}_limit")
                   for name in ("torque", "power"))
    out = evaluate(problem.functions["samples"], x, [v, 1.0])
    weight = robot.total_mass * 9.81  # [N], the wrench variables' unit
    for i, lay in enumerate(problem.phases):
        if not problem.has_block(f"{lay.key}.wrench"):
            continue
        q, qd, qdd = (np.array(out[5 * i + k]) for k in range(3))
        blk = problem.block(f"{lay.key}.wrench")
        lam = weight * x[blk.slice].reshape(len(q), -1)
        dists = distribute_batch(robot, q, qd, qdd, lay.contacts, limits=limits)
        for k, dd in enumerate(dists):
            if dd.status == "ok":
                lam[k] = dd.lam
            qp = distribution_qp(robot, q[k], qd[k], qdd[k], lay.contacts)
            lam[k] += np.linalg.lstsq(qp.A, qp.b - qp.A @ lam[k], rcond=None)[0]
        lam = np.round(lam.ravel() / weight, WRENCH_DIGITS)
        x[blk.slice] = np.clip(lam, problem.lbx[blk.slice], problem.ubx[blk.slice])
    return problem.complete(x, v)
