"""A decision vector as numbers: its motion and what the NLP claims at its samples.

:func:`motion_of` reads the spline parameters of every phase off the NLP (its
``phase_params`` Function) into a :class:`~bipedopt.gait.motion.GaitMotion`, which then
evaluates the motion, torques, wrenches and impacts with Pinocchio numerics;
:func:`claims_of` reads the NLP's own torques and wrenches at its constraint samples, which
certification checks against the model. Nothing else of the NLP reaches a solution.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from bipedopt.gait.motion import GaitMotion, PhaseSamples, swap_paper
from bipedopt.optimize.interrupts import evaluate


def phase_numbers(problem, x, v: float) -> tuple[float, float, float, list[np.ndarray]]:
    """(d, T_DS, T, [spline parameter matrix per phase]) of decision vector ``x``."""
    out = evaluate(problem.functions["phase_params"], x, [v, 1.0])
    d, T_ds, T = (float(o) for o in out[:3])
    return d, T_ds, T, [np.array(m) for m in out[3:]]


def motion_of(problem, x, v: float) -> GaitMotion:
    """The :class:`GaitMotion` of decision vector ``x`` at speed ``v``."""
    d, T_ds, T, params = phase_numbers(problem, x, v)
    return GaitMotion(problem.robot, problem.gait, problem.knots, d, T_ds, T, tuple(params))


def claims_of(problem, x, v: float) -> tuple[PhaseSamples, ...]:
    """Per phase, the NLP's motion, torques and wrenches at its constraint samples."""
    out = evaluate(problem.functions["samples"], x, [v, 1.0])
    return tuple(
        PhaseSamples(lay.key, np.asarray(lay.quadrature_tau, dtype=float),
                     np.asarray(lay.quadrature_w, dtype=float),
                     *(np.array(out[5 * i + k]) for k in range(5)))
        for i, lay in enumerate(problem.phases))


def with_motion(solution):
    """``solution`` with its motion and the NLP's claims recomputed from its decision vector.

    For files of format ``bipedopt.GaitSolution/1``, which carry the decision vector but no
    motion: the solution's NLP (:func:`~bipedopt.optimize.cache.problem_of`) maps ``x`` to
    both. A solution that has its motion is returned as it is.
    """
    if solution.motion is not None:
        return solution
    from bipedopt.optimize.cache import problem_of

    problem, x = problem_of(solution)
    return dataclasses.replace(solution, x=x, motion=motion_of(problem, x, solution.speed),
                               nlp_samples=claims_of(problem, x, solution.speed))


def phase_motion(problem, x, v: float, i: int, tau: np.ndarray):
    """q, v, a (N x 9, Pinocchio) of phase ``i`` at normalised times ``tau``."""
    return motion_of(problem, x, v).phase_motion(i, tau)


def dense_samples(problem, x, v: float, n: int = 400, limit_scale: float = 1.0) -> dict:
    """Dense samples of one step; see :meth:`GaitMotion.samples`."""
    return motion_of(problem, x, v).samples(n, problem.options.distribution, limit_scale,
                                            scaled_limits=problem.options.scaled_limits)


def transition_impacts(problem, x, v: float) -> list[dict]:
    """Numeric impacts at every transition with an impact; see :meth:`GaitMotion.impacts`."""
    return motion_of(problem, x, v).impacts()


__all__ = ["claims_of", "dense_samples", "motion_of", "phase_motion", "phase_numbers",
           "swap_paper", "transition_impacts", "with_motion"]
