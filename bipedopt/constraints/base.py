"""The constraint-family abstraction: one object per family, read by everyone who needs it.

A :class:`ConstraintFamily` is one kind of condition a walking gait must meet (a Table IV
limit, the friction cone, a foot above the ground ...). It knows its name, the paper's
equation, the unit and tolerance of its certification, and how to check it numerically
on what certification evaluates (Pinocchio numerics):

* ``samples``: at the optimizer's constraint samples, against what the optimizer claims
  there (:class:`~bipedopt.gait.motion.PhaseSamples`);
* ``grid``: on a dense grid of each phase (:class:`PhaseGrid`), between the samples;
* ``events``: at each impact (:class:`ImpactEvent`).

The NLP writes each family's rows under the family's name
(:mod:`bipedopt.optimize.problem`), the sweep reports the families that bind, and
``bipedopt info`` prints the margins in :data:`bipedopt.constraints.FAMILIES` order.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from bipedopt.robot.limits import limit_factors

CHECKS = ("samples", "grid", "events")
"""Where certification checks a family (``None``: the NLP's rows only)."""

@dataclass
class SampleExpressions:
    """One constraint sample of the NLP, as CasADi expressions (what sample rows constrain).

    Attributes:
        label: the sample's label (``"ss[3]"``): every row of the sample carries it.
        fraction: its normalised time in the phase, in [0, 1].
        q, v: Pinocchio coordinates and velocities.
        tau: joint torques [N.m].
        joint_speed: the actuated joints' relative speeds [rad/s].
        contact_rows: ``C λ`` (eqs. (29), (31)), satisfied when >= 0.
        row_families: the family of each contact row.
        closed: the closed-chain legs whose angles are lifted variables.
        kin: the phase's :class:`~bipedopt.gait.parametrization.PhaseKinematics`.
        theta: its independent coordinates at the sample; ``d`` the step length.
        ground: (side, point) on the ground at the sample.
        limited_speed: what the velocity limits bound, when not ``joint_speed``
            (``ProblemOptions.limited_speeds == "absolute"``: the links' angle rates).
    """

    label: str
    fraction: float
    q: object
    v: object
    tau: object
    joint_speed: object
    contact_rows: object
    row_families: tuple[str, ...]
    closed: tuple[str, ...]
    kin: object
    theta: object
    d: object
    ground: set
    limited_speed: object = None


@dataclass
class CrossingExpressions:
    """A transition of the NLP (an impact, a take-off or both), as CasADi expressions.

    Attributes:
        label: ``"landing"`` or ``"<phase key> end"``.
        index: the index of the phase it ends.
        transition: the gait's :class:`~bipedopt.gait.catalog.Transition`.
        q: the configuration at the transition.
        v_minus: the velocity just before it.
        contacts: the contact set just after an impact (None without one).
        v_plus, impulse: after an impact, the velocity and the contact impulses (eqs. (3)-(6));
            without an impact ``v_plus`` is ``v_minus``.
    """

    label: str
    index: int
    transition: object
    q: object
    v_minus: object
    contacts: tuple | None = None
    v_plus: object = None
    impulse: object = None


@dataclass
class PhaseGrid:
    """A phase evaluated on a dense grid (certification's evidence for the grid checks).

    Attributes:
        robot: the :class:`bipedopt.Biped`.
        index, key, name: the phase's index in the gait, knot key and name.
        fraction: normalised times of the grid samples (m,).
        labels: one location label per sample (phase name and time).
        q, v, a: Pinocchio coordinates, velocities, accelerations (m x nq).
        torque: joint torques (m x na) [N.m], from the distribution (or the unique wrench).
        contact_rows: ``C λ`` per sample (m x rows): every contact inequality row,
            satisfied when >= 0 [N, N.m].
        row_families: the family of each contact row (``"unilateral"``, ``"friction"``,
            ``"cop"``).
        failing: per sample, the families the distribution could not meet.
        closure: per sample, the largest offset of a contact point from its foothold and
            of its velocity and acceleration from zero [m, m/s, m/s^2].
        heights: heel and toe heights (m x 4, ``SIDES`` x heel, toe) [m]; +inf for the
            points on the ground at that sample.
        limit_scale: the scale s of the Table IV limits the phase is judged against (the
            distribution's and the limit families'): 1 for the printed limits, λ* for a
            gait solved at s = λ*.
        scaled_limits: the limit cells (:data:`~bipedopt.robot.limits.LIMIT_CELLS`) s
            multiplies; None: all (the others are judged at their printed value), as
            :attr:`~bipedopt.gait.transcription.ProblemOptions.scaled_limits`.
        speed_matrix: A with ``v @ A.T`` the speeds the velocity limits bound, when not the
            relative joint speeds (:meth:`bipedopt.Biped.link_rate_matrix`).
    """

    robot: object
    index: int
    key: str
    name: str
    fraction: np.ndarray
    labels: list[str]
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    torque: np.ndarray
    contact_rows: np.ndarray
    row_families: tuple[str, ...]
    failing: list
    closure: np.ndarray
    heights: np.ndarray
    limit_scale: float = 1.0
    scaled_limits: tuple[str, ...] | None = None
    speed_matrix: np.ndarray | None = None

    @property
    def joint_velocity(self) -> np.ndarray:
        """Relative speeds of the actuated joints (m x na) [rad/s]."""
        return self.v[:, self.robot.actuated_v]

    @property
    def limited_velocity(self) -> np.ndarray:
        """The speeds the velocity limits bound (m x na) [rad/s] (see ``speed_matrix``)."""
        return self.joint_velocity if self.speed_matrix is None else self.v @ self.speed_matrix.T


@dataclass
class ImpactEvent:
    """One impact of the step (certification's evidence for the event checks).

    Attributes:
        robot: the :class:`bipedopt.Biped`.
        motion: the :class:`~bipedopt.gait.motion.GaitMotion` of the step.
        index: the transition's index in the gait.
        entry: the numeric impact (:meth:`GaitMotion.impacts` entry: ``q``, ``v_minus``,
            ``v_plus``, ``result``, ``label``).
        data: Pinocchio data with the joint Jacobians computed at ``entry["q"]``.
    """

    robot: object
    motion: object
    index: int
    entry: dict
    data: object

    @property
    def transition(self):
        """The gait's transition."""
        return self.motion.gait.transitions[self.index]


class ConstraintFamily:
    """One family of constraints (base class).

    Attributes:
        name: the family's name, the same in the NLP's rows, the certification report,
            the sweep's binding column and ``bipedopt info``.
        equation: where the paper states it.
        unit: unit of the certification value (a violation: <= tolerance passes).
        tolerance: certification tolerance in ``unit``.
        kind: ``"inequality"`` or ``"equality"``.
        check: where certification checks it (one of :data:`CHECKS`, or None).
        sampled: a violation between the NLP's samples is fixed by adding samples there.
        group: families whose added samples are chosen together (one wrench's rows).
        limit: a limit of the walking problem, reported when it binds (sweeps, info).
        scaled: its bounds are Table IV limits times the limit scale s (the NLP's parameter;
            certification judges a gait at the scale it was solved at).
    """

    name: str = ""
    equation: str = ""
    unit: str = ""
    tolerance: float = 1e-6
    kind: str = "inequality"
    check: str | None = None
    sampled: bool = False
    group: str | None = None
    limit: bool = True
    scaled: bool = False

    def tol(self, robot) -> float:
        """The certification tolerance for ``robot``."""
        return self.tolerance

    def grid_values(self, grid: PhaseGrid) -> np.ndarray:
        """Worst violation per grid sample (check ``"grid"``)."""
        raise NotImplementedError(f"{self.name} is not checked on the grid")

    def detail(self, grid: PhaseGrid, k: int) -> str:
        """What is violated at grid sample ``k`` beyond its location (e.g. the joint)."""
        return ""

    def event_values(self, event: ImpactEvent) -> dict[str, float]:
        """Violations at an impact, by label (check ``"events"``)."""
        raise NotImplementedError(f"{self.name} is not checked at impacts")

    def sample_rows(self, nlp, s: SampleExpressions) -> None:
        """Write this family's rows at one NLP sample into ``nlp`` (``nlp.add``)."""

    def crossing_rows(self, nlp, c: CrossingExpressions) -> None:
        """Write this family's rows at one transition of the NLP into ``nlp``."""

    def sample_values(self, motion, claims, options) -> tuple[list[float], list[str]]:
        """Violations at the NLP's samples and their locations (check ``"samples"``).

        Args:
            motion: the :class:`~bipedopt.gait.motion.GaitMotion`.
            claims: per phase, the :class:`~bipedopt.gait.motion.PhaseSamples`.
            options: the :class:`~bipedopt.gait.transcription.ProblemOptions` of the NLP.
        """
        raise NotImplementedError(f"{self.name} is not checked at the NLP's samples")

    def __repr__(self) -> str:
        return f"<constraint family {self.name!r}>"


class JointLimitFamily(ConstraintFamily):
    """A Table IV limit per actuated joint, ``|value_j| <= limit_j``, certified on the grid.

    The certification value is the largest ``|value_j| / (s limit_j) - 1`` (a fraction of
    the limit at the grid's limit scale s, :attr:`PhaseGrid.limit_scale`); the NLP keeps
    ``options.limit_margin`` of each limit free at its samples, scaled by the same s.
    """

    unit = "(fraction of limit)"
    check = "grid"
    sampled = True
    scaled = True

    def limits(self, robot) -> np.ndarray:
        """The printed limit of each actuated joint."""
        raise NotImplementedError

    def joint_values(self, grid: PhaseGrid) -> np.ndarray:
        """The limited quantity per grid sample and actuated joint (m x na)."""
        raise NotImplementedError

    def expression(self, s: SampleExpressions):
        """The limited quantity per actuated joint at an NLP sample."""
        raise NotImplementedError

    def sample_rows(self, nlp, s: SampleExpressions) -> None:
        r"""One two-sided row per joint in units of its scaled, margined limit.

        .. math:: -1 \le \frac{x_j}{s\,(1 - m)\,x_{max,j}} \le 1

        with s the limit scale (an NLP parameter; 1 for the limits it does not multiply,
        ``options.scaled_limits``) and m ``options.limit_margin``.
        """
        keep = 1.0 - nlp.options.limit_margin
        scale = limit_factors(nlp.robot, self.name, nlp.scale, nlp.options.scaled_limits)
        nlp.add(self.name, s.label,
                self.expression(s) / (scale * keep * ca.DM(self.limits(nlp.robot))),
                -1.0, 1.0)

    def ratios(self, grid: PhaseGrid) -> np.ndarray:
        """``|value| / (s limit)`` per sample and joint (s: the grid's limit scale)."""
        scale = limit_factors(grid.robot, self.name, grid.limit_scale, grid.scaled_limits)
        return np.abs(self.joint_values(grid)) / (scale * self.limits(grid.robot))

    def grid_values(self, grid: PhaseGrid) -> np.ndarray:
        """Worst violation per grid sample."""
        return self.ratios(grid).max(axis=1) - 1.0

    def detail(self, grid: PhaseGrid, k: int) -> str:
        """The joint or the failing families at grid sample ``k``."""
        return grid.robot.actuated_joint_names[int(self.ratios(grid)[k].argmax())]


class ContactFamily(ConstraintFamily):
    """Rows of the contact wrench inequalities ``C λ >= 0`` of one kind (eqs. (29), (31)).

    Certified on the grid on the distribution's wrenches, to a fraction
    :data:`CONTACT_TOLERANCE` of the robot's weight m g (the relative tolerance of the
    limit families): a force that vanishes at a take-off dips a few micronewtons below
    zero between samples. The three kinds share one wrench, so certification adds samples
    for them together (group ``"contact"``).
    """

    unit = "N, N.m"
    check = "grid"
    sampled = True
    group = "contact"

    def tol(self, robot) -> float:
        """The certification tolerance for ``robot``."""
        return CONTACT_TOLERANCE * robot.total_mass * 9.81

    def sample_rows(self, nlp, s: SampleExpressions) -> None:
        """This kind's rows of ``C λ >= 0`` at one NLP sample (none if the contacts have none)."""
        sel = [i for i, f in enumerate(s.row_families) if f == self.name]
        if sel:
            nlp.add(self.name, s.label, s.contact_rows[sel])

    def grid_values(self, grid: PhaseGrid) -> np.ndarray:
        """Worst violation per grid sample."""
        sel = [i for i, f in enumerate(grid.row_families) if f == self.name]
        return -grid.contact_rows[:, sel].min(axis=1, initial=np.inf)

    def detail(self, grid: PhaseGrid, k: int) -> str:
        """The joint or the failing families at grid sample ``k``."""
        return grid.failing[k] or ""


CONTACT_TOLERANCE = 1e-6
"""Tolerance of the contact families on the grid, as a fraction of the robot's weight m g."""

