"""How a gait is transcribed: knot counts and the options of the NLP's samples and margins.

:class:`Knots` and :class:`ProblemOptions` say which spline and which constraint samples
a solution was computed on. They live with the gait, below the optimizer, because a
:class:`~bipedopt.GaitSolution` carries them and certification reads them (the NLP's
margins and the distribution mode), without depending on the optimizer.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bipedopt.exceptions import ChoiceError, ParameterError
from bipedopt.gait.catalog import Gait
from bipedopt.robot.limits import LIMIT_CELLS, limit_cells

DISTRIBUTIONS = ("qp", "paper")
"""Double-support wrench models of the NLP: the per-sample QP's, or the paper's closed form."""
LIMITED_SPEEDS = ("relative", "absolute")
"""What the Table IV velocity limits bound: the relative joint speeds, or the absolute angle
rates of the links the joints drive (:meth:`bipedopt.Biped.link_rate_matrix`)."""


@dataclass(frozen=True)
class Knots:
    """Number of spline knots per phase kind (>= 2 each).

    Attributes:
        ss: knots of the single-support phase (paper: 4 for gait 1, 3 for gait 2).
        ds: knots of the double-support phase (paper: 2 for gait 1, 3 for gait 2).
    """

    ss: int
    ds: int

    def __post_init__(self):
        for name in ("ss", "ds"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 2:
                raise ParameterError(f"knots.{name}", value, "an integer >= 2",
                                     "A clamped cubic spline needs at least its two end knots.")

    def __getitem__(self, key: str) -> int:
        return getattr(self, key)

    def refined(self) -> Knots:
        """Nested refinement: every knot interval halved (n -> 2 n - 1)."""
        return Knots(2 * self.ss - 1, 2 * self.ds - 1)

    @classmethod
    def parse(cls, knots, gait: Gait) -> Knots:
        """Knots from None (the paper's), a Knots, a dict or an (ss, ds) pair."""
        if knots is None:
            return cls(**gait.default_knots)
        if isinstance(knots, Knots):
            return knots
        if isinstance(knots, dict):
            unknown = set(knots) - {"ss", "ds"}
            if unknown:
                raise ChoiceError("knots key", sorted(unknown)[0], ("ss", "ds"))
            return cls(**{**gait.default_knots, **knots})
        try:
            ss, ds = knots
        except (TypeError, ValueError) as err:
            raise ParameterError("knots", knots, "None, Knots(ss, ds), {'ss': n, 'ds': m} "
                                 "or an (ss, ds) pair") from err
        return cls(ss, ds)


@dataclass(frozen=True)
class ProblemOptions:
    """Options of the NLP transcription.

    Attributes:
        nodes_per_interval: Gauss-Lobatto nodes per knot interval of the single support
            (constraint samples and quadrature nodes; 7 integrates degree 11 exactly).
        ds_nodes_per_interval: the same for the double support, where the torques vary
            fastest and the force redistribution has the least freedom.
        limit_margin: fraction of each Table IV limit kept free at the samples, to
            cover overshoot between samples (certification checks a dense grid).
        min_ds_duration: lower bound of T_DS [s].
        max_ds_duration: upper bound of T_DS [s]; equal to ``min_ds_duration``, it holds
            T_DS fixed (a what-if: the paper reports T_DS at one speed only).
        min_ss_duration: lower bound of T_SS [s].
        distribution: ``"qp"`` (DS wrenches are NLP variables; at the optimum each
            sample's wrench solves the distribution QP) or ``"paper"`` (closed form
            r2 = K^+ M, eqs. (19), (26), inside the NLP).
        clearance_margin: heel and toe height kept at mid-phase samples [m], tapered as
            4 tau (1 - tau) to zero at the phase ends where the foot touches down or
            lifts off (so eq. (32) holds between samples; certified densely).
        knee_margin: knee flexion kept at the samples [rad] (no counter-flexion).
        extra_samples: ``(phase key, tau)`` pairs of constraint-only samples (no cost
            weight), added where a certification found a violation between samples.
        lifted: lift each sample's spline values and each phase's boundary state into
            variables tied by equality rows (families ``"spline"``, ``"continuity"``),
            and the closed-chain legs' angles of the double-support samples, tied by the
            holonomic closure (family ``"closure"``): the same optimum, and since each
            sample's nonlinear rows then depend on a few variables only, a sparse exact
            Hessian far cheaper to evaluate than that of the nested closed forms.
        lift_dynamics: with ``lifted``, also lift each sample's joint torques (family
            ``"actuation"``), the single-support wrench (``"dynamics"``, eq. (28)) and the
            impacts' velocities and impulses (``"impact"``): the exact Hessian is cheaper
            still, but from the built-in guess IPOPT needs more iterations and may reach
            another local optimum, so it is off by default. From a neighbour's optimum it
            converges as well, each iteration cheaper: sweeps solve their warm starts with
            it (:func:`bipedopt.optimize.sweep.solve_gait`).
        limited_speeds: ``"relative"``: the Table IV velocity limit of a joint bounds its
            relative speed; ``"absolute"`` (a what-if): the absolute angle rate of the link
            it drives, the paper's q̇ (:data:`LIMITED_SPEEDS`). Torque and power limits are
            unchanged: the power an actuator delivers is its torque times its own speed.
        rear_toe_impulse: ``"zero"`` imposes (30) on a rear toe that keeps contact at an
            impact as the equivalent i = 0 (the cone admits nothing else); ``"cone"``
            keeps the inequality form (degenerate: no interior).
        scaled_limits: the Table IV limits the limit scale s (the NLP's parameter, λ* of
            the companion problem) multiplies, as limit cells
            (:data:`~bipedopt.robot.limits.LIMIT_CELLS`, e.g. ``"torque.knee"``) or the
            names of their families (``"torque"``) or joint kinds (``"knee"``), stored as
            cells; the others keep their printed values. None (and every cell) means all:
            λ* is then the uniform scale.
    """

    nodes_per_interval: int = 7
    ds_nodes_per_interval: int = 9
    limit_margin: float = 0.01
    min_ds_duration: float = 0.01
    max_ds_duration: float = 2.0
    limited_speeds: str = "relative"
    min_ss_duration: float = 0.1
    distribution: str = "qp"
    rear_toe_impulse: str = "cone"
    clearance_margin: float = 0.002
    knee_margin: float = 0.005
    extra_samples: tuple[tuple[str, float], ...] = ()
    lifted: bool = True
    lift_dynamics: bool = False
    scaled_limits: tuple[str, ...] | None = None

    def __post_init__(self):
        if self.rear_toe_impulse not in ("zero", "cone"):
            raise ChoiceError("rear_toe_impulse", self.rear_toe_impulse, ("zero", "cone"))
        if self.distribution not in DISTRIBUTIONS:
            raise ChoiceError("distribution", self.distribution, DISTRIBUTIONS)
        if self.limited_speeds not in LIMITED_SPEEDS:
            raise ChoiceError("limited_speeds", self.limited_speeds, LIMITED_SPEEDS)
        if not 0.0 <= self.min_ds_duration <= self.max_ds_duration:
            raise ParameterError("max_ds_duration", self.max_ds_duration,
                                 f">= min_ds_duration = {self.min_ds_duration} >= 0 [s]",
                                 "Set both equal to hold T_DS fixed.")
        if not 0.0 <= self.limit_margin < 0.5:
            raise ParameterError("limit_margin", self.limit_margin, "in [0, 0.5)")
        if self.scaled_limits is not None:
            object.__setattr__(self, "scaled_limits", _scaled_cells(self.scaled_limits))


def _scaled_cells(names) -> tuple[str, ...] | None:
    """``ProblemOptions.scaled_limits`` as limit cells (None: every cell).

    Raises:
        ParameterError: not a non-empty sequence of names.
        ChoiceError: a name is no limit cell, family or joint kind.
    """
    if isinstance(names, str) or not isinstance(names, tuple | list) or not names:
        raise ParameterError("scaled_limits", names, "None or a non-empty tuple of limit "
                             "names, e.g. ('knee',), ('torque',) or ('torque.knee',)")
    cells = limit_cells(names)
    return None if cells == LIMIT_CELLS else cells


__all__ = ["DISTRIBUTIONS", "LIMITED_SPEEDS", "Knots", "ProblemOptions"]
