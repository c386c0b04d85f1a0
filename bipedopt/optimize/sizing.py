"""What it would take: limit scales by joint or family, and actuators sized for a speed.

Two questions a robot or exoskeleton designer asks of an infeasible speed:

* :func:`limit_scales` -- *which actuator holds this speed back?* For each group of
  Table IV limits (a joint kind: its torque, velocity and power limits; or a family: its
  limits on every joint), the smallest scale of that group's limits alone, the others at
  their printed values, under which the speed is feasible: λ* of the NLP whose limit
  scale multiplies that group's limits only
  (:attr:`~bipedopt.gait.transcription.ProblemOptions.scaled_limits`), solved and
  certified by the λ* machinery of :func:`~bipedopt.optimize_gait` (the gait at that
  scale passes :func:`~bipedopt.verify` judged at the group's scale, the other limits
  at 1). Infinite when no scale of that group suffices.
* :func:`size_actuators` -- *what motors would I need?* The smallest weighted set of
  per-joint torque, velocity and power limits under which every speed up to ``v_max``
  is feasible.

The limits are addressed as *limit cells* (:mod:`bipedopt.robot.limits`): one family
and joint kind, shared by both legs (``"torque.knee"``).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field, replace

from bipedopt.exceptions import ChoiceError
from bipedopt.gait.catalog import get_gait
from bipedopt.optimize.solve import SolveOptions, check_robot_and_options, check_speed
from bipedopt.optimize.strategy import optimize_gait
from bipedopt.robot.limits import JOINT_KINDS, LIMIT_FAMILIES, limit_cells
from bipedopt.solution import GaitSolution

log = logging.getLogger("bipedopt")

GROUPINGS = {"joint": JOINT_KINDS, "family": LIMIT_FAMILIES}
"""The groups of :func:`limit_scales`: by joint kind (its torque, velocity and power
limits) or by family (its limits on every joint)."""
NO_SCALE = 1e3 * (1.0 - 1e-6)
"""A companion solve that ends with s at its upper bound (1e3) found no scale that suffices."""
IPOPT_INFEASIBLE = "Infeasible_Problem_Detected"
"""IPOPT's status when it converges to a point of locally least infeasibility."""


@dataclass(frozen=True)
class GroupScale:
    """The smallest scale of one group's limits alone that makes a speed feasible.

    Attributes:
        group: the group's name (a joint kind or a family).
        cells: its limit cells (:data:`~bipedopt.robot.limits.LIMIT_CELLS`).
        scale: the scale; ``inf`` when no scale of this group alone suffices (the
            companion problem is locally infeasible), NaN when its solve failed
            otherwise. At or below 1 for a speed feasible under the printed limits (the
            headroom the group leaves, at the NLP's samples).
        solution: the gait at that scale (``status`` ``"infeasible"`` above 1,
            ``"optimal"`` at or below it, ``"failed"``), certified at that scale of the
            group's limits.
    """

    group: str
    cells: tuple[str, ...]
    scale: float
    solution: GaitSolution | None = field(default=None, repr=False, compare=False)

    @property
    def certified(self) -> bool:
        """The gait at :attr:`scale` passed certification at that scale of the group."""
        sol = self.solution
        return bool(sol is not None and sol.status in ("optimal", "infeasible")
                    and sol.report is not None and sol.report.passed)


@dataclass(frozen=True)
class LimitScales:
    """Result of :func:`limit_scales`: one :class:`GroupScale` per group.

    Attributes:
        gait: gait name.
        speed: walking speed [m/s].
        by: ``"joint"`` or ``"family"``.
        uniform: λ*, the smallest scale of every limit at once (the default solve's).
        groups: group name -> its :class:`GroupScale`, in :data:`GROUPINGS` order.
        base: the default solve at ``speed`` (its gait starts every group's solve).
    """

    gait: str
    speed: float
    by: str
    uniform: float
    groups: dict[str, GroupScale]
    base: GaitSolution | None = field(default=None, repr=False, compare=False)

    def __getitem__(self, group: str) -> float:
        return self.groups[group].scale

    @property
    def limiting(self) -> str:
        """The group whose scale alone suffices soonest (the smallest finite scale), or ""."""
        finite = {g: s.scale for g, s in self.groups.items() if math.isfinite(s.scale)}
        return min(finite, key=finite.get) if finite else ""

    def rows(self) -> list[dict]:
        """One row per group: name, cells, scale, status, certified (and λ* all at once)."""
        rows = [{"group": g, "cells": " ".join(s.cells), "scale": s.scale,
                 "status": s.solution.status if s.solution is not None else "",
                 "certified": s.certified} for g, s in self.groups.items()]
        rows.append({"group": "all", "cells": "every limit", "scale": self.uniform,
                     "status": self.base.status if self.base is not None else "",
                     "certified": bool(self.base is not None and self.base.report is not None
                                       and self.base.report.passed)})
        return rows

    def table(self) -> str:
        """The scales as a text table."""
        lines = [f"{self.gait} at {self.speed:.3f} m/s: smallest scale of each {self.by}'s "
                 "limits alone (the others printed)",
                 f"  {'group':<9} {'scale':>9}  {'status':<11} certified"]
        for row in self.rows():
            lines.append(f"  {row['group']:<9} {row['scale']:>9.4f}  {row['status']:<11} "
                         f"{'yes' if row['certified'] else 'no'}")
        return "\n".join(lines)


def limit_scales(v: float, gait: str = "heel-toe", robot=None, by: str = "joint", *,
                 knots=None, base: GaitSolution | None = None,
                 options: SolveOptions | None = None) -> LimitScales:
    """The smallest scale of each joint's (or family's) limits alone that makes ``v`` feasible.

    For each group -- a joint kind (hip, knee, ankle: its torque, velocity and power
    limits, the legs sharing them) or a family (torque, velocity, power: on every
    joint) -- λ* of the problem whose limit scale multiplies that group's limits only,
    the others at their printed values
    (:attr:`~bipedopt.gait.transcription.ProblemOptions.scaled_limits`). Each is solved
    by :func:`~bipedopt.optimize_gait` from the default solve's gait at ``v`` and
    certified as λ* is (the gait at that scale passes :func:`~bipedopt.verify` judged at
    the group's scale, the other limits at 1).

    Args:
        v: walking speed [m/s].
        gait: gait name.
        robot: a :class:`bipedopt.Biped` (default: the Hydroid).
        by: ``"joint"`` or ``"family"``.
        knots: spline knots (default: the paper's).
        base: the default solve at ``v`` (of this gait, robot and knots), if at hand.
        options: :class:`~bipedopt.SolveOptions` of the solves (its ``problem`` is the
            transcription each group's variant starts from).

    Returns:
        The :class:`LimitScales`; a group whose limits alone cannot make ``v`` feasible
        has scale ``inf``.

    Raises:
        ParameterError: bad speed, robot or options.
        ChoiceError: unknown gait or ``by``.
    """
    v = check_speed(v)
    check_robot_and_options(robot, options)
    if by not in GROUPINGS:
        raise ChoiceError("grouping", by, GROUPINGS)
    g = get_gait(gait)
    if base is None:
        base = optimize_gait(v, g.name, robot=robot, knots=knots, options=options)
    groups = {group: group_scale(base, group, options) for group in GROUPINGS[by]}
    uniform = base.limit_scale
    return LimitScales(g.name, v, by, float(uniform), groups, base)


def group_scale(base: GaitSolution, group: str,
                options: SolveOptions | None = None) -> GroupScale:
    """λ* of ``group``'s limits alone at ``base``'s speed, solved from ``base``'s gait.

    The solve is :func:`~bipedopt.optimize_gait` on the variant of ``base``'s problem
    whose limit scale multiplies the group's limit cells only; its result is certified
    at that scale of the group's limits.
    """
    cells = limit_cells((group,))
    options = options or SolveOptions()
    variant = replace(options, problem=replace(base.problem_options, scaled_limits=cells))
    sol = optimize_gait(base.speed, base.gait, robot=base.robot, knots=base.knots,
                        initial_guess=base, distribution=base.distribution, options=variant)
    scale = _scale_of(sol)
    log.info("%s v=%.3f: scale of the %s limits alone: %.4f (%s)", base.gait, base.speed,
             group, scale, sol.status)
    return GroupScale(group, cells, scale, sol)


def _scale_of(sol: GaitSolution) -> float:
    """The group's scale a solve found: λ*, ``inf`` if none suffices, NaN if unknown."""
    s = sol.limit_scale
    if sol.status in ("optimal", "infeasible") and math.isfinite(s):
        return math.inf if s >= NO_SCALE else float(s)
    stages = sol.stats.get("stages", [])
    if any(st.get("status") == IPOPT_INFEASIBLE for st in stages if "scale" in st["stage"]):
        return math.inf
    return math.nan


__all__ = ["GROUPINGS", "GroupScale", "LimitScales", "group_scale", "limit_scales"]
