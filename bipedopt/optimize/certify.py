"""Certification of a solved gait, and the re-solves it asks for.

:func:`bipedopt.verify` judges a solution on a dense grid. Where a family the NLP
imposes only at its samples (:data:`bipedopt.constraints.SAMPLED`) fails between them,
:func:`certify` adds constraint-only samples at the worst violations (DESIGN: "certify
on a fine grid ... add samples where the certification fails"), re-solves warm from
the current optimum (primal and dual: the added rows start with zero multipliers) and
verifies again. The samples are snapped to a grid (:data:`SAMPLE_GRID`), so that
neighbouring speeds of a sweep add the same samples and share one cached problem.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any, Protocol

from bipedopt.constraints import SAMPLED
from bipedopt.optimize.ipopt import Result, Solvers
from bipedopt.optimize.problem import GaitProblem
from bipedopt.optimize.refine import warm_point
from bipedopt.solution import GaitSolution
from bipedopt.verify import VerificationReport, verify

log = logging.getLogger("bipedopt")

SAMPLE_GRID = 0.002
"""Samples added by certification are snapped to multiples of this phase fraction, so
that neighbouring speeds of a sweep add the same samples (one problem, cached)."""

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
            ``"optimal"``, no solver state attached).
        dual: the multipliers ``(lam_x, lam_g)`` at ``solution.x``.
        report: the verification of ``solution``; it passed unless every round failed.
        unsolved: the refined problem whose re-solve failed (None if none did).
    """

    solution: GaitSolution
    dual: tuple
    report: VerificationReport
    unsolved: GaitProblem | None = None


def certify(sol: GaitSolution, dual: tuple, solve: Certified) -> Certification:
    """Verify ``sol``; where a sampled family fails between samples, add samples and re-solve.

    Each of at most ``solve.options.refine_rounds`` rounds adds samples where the
    verification fails (:func:`samples_to_add`) and re-solves the cost on the refined
    problem (:func:`resolve_with_samples`); the last solution is verified once more.

    Args:
        sol: the solution to certify, of status ``"optimal"``.
        dual: its multipliers ``(lam_x, lam_g)``.
        solve: the solve that found it (:class:`Certified`).

    Returns:
        The :class:`Certification`: the last solution and its verification.
    """
    options = solve.options
    problem = sol.warm.problem
    for _ in range(options.refine_rounds):
        report = verify(sol, n=options.verify_samples)
        new = samples_to_add(report, problem)
        if not new:
            return Certification(sol, dual, report)
        log.info("%s v=%.3f: certification failed (%s); adding %d samples",
                 problem.gait.name, solve.v, ", ".join(_failing(report)), len(new))
        refined = solve.with_samples(problem, new)
        res = resolve_with_samples(problem, sol, dual, refined, solve.v, options.ipopt)
        solve.stats["stages"].append(res.stage(f"cost@1 +{len(new)} samples"))
        solve.stats["iterations"] += res.stats["iter_count"]
        if not res.success:
            return Certification(sol, dual, report, unsolved=refined)
        problem, dual = refined, (res.lam_x, res.lam_g)
        solve.stats["extra_samples"] = len(problem.options.extra_samples)
        solve.stats["nx"], solve.stats["ng"] = problem.nx, problem.ng  # (the certified NLP)
        sol = solve.solution(problem, res.x, "optimal", sol.message, sol.limit_scale)
    return Certification(sol, dual, verify(sol, n=options.verify_samples))


def _failing(report: VerificationReport) -> list[str]:
    return [c.name for c in report.checks.values() if not c.passed]


def samples_to_add(report: VerificationReport, problem: GaitProblem) -> tuple:
    """Samples where ``report`` fails, for a refined ``problem``; () if samples cannot help.

    Samples help only when every failing family is one the NLP imposes at its samples
    (:data:`bipedopt.constraints.SAMPLED`) and a violation lies away from the samples already
    there (:func:`snap`).
    """
    failing = _failing(report)
    if not failing or not set(failing) <= set(SAMPLED):
        return ()
    old = tuple(problem.options.extra_samples)
    return snap(report.violation_samples(), {*old, *phase_nodes(problem)})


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
