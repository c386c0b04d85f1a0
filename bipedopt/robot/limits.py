"""The actuator limits of a biped as *limit cells*: one Table IV limit of both legs.

A cell is ``"<family>.<joint kind>"`` (``"torque.knee"``): the family (torque, velocity,
power) and the joint kind (hip, knee, ankle) of a limit; the two legs share their limits
by symmetry. Cells are what a limit scale multiplies
(:attr:`~bipedopt.gait.transcription.ProblemOptions.scaled_limits`) and what actuator
sizing sizes (:func:`bipedopt.size_actuators`).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from bipedopt.exceptions import ChoiceError

LIMIT_FAMILIES = ("torque", "velocity", "power")
"""The Table IV limit families, whose bounds the limit scale s multiplies."""
JOINT_KINDS = ("hip", "knee", "ankle")
"""The actuated joint kinds of a leg: the legs share their limits (by symmetry)."""
LIMIT_CELLS = tuple(f"{fam}.{kind}" for fam in LIMIT_FAMILIES for kind in JOINT_KINDS)
"""One Table IV limit of both legs, ``"<family>.<joint kind>"`` (``"torque.knee"``): the
units that a limit scale multiplies (:attr:`ProblemOptions.scaled_limits`) and that
actuator sizing sizes."""


def limit_cells(names) -> tuple[str, ...]:
    """The limit cells named by ``names``, in :data:`LIMIT_CELLS` order.

    Each name is a cell (``"torque.knee"``), a family (``"torque"``: its three joint
    kinds) or a joint kind (``"knee"``: its torque, velocity and power).

    Raises:
        ChoiceError: a name is none of these (the message lists the valid ones).
    """
    chosen = set()
    for name in names:
        cells = [c for c in LIMIT_CELLS if name in (c, *c.split("."))]
        if not isinstance(name, str) or not cells:
            raise ChoiceError("limit group", name, (*LIMIT_FAMILIES, *JOINT_KINDS, *LIMIT_CELLS))
        chosen.update(cells)
    return tuple(c for c in LIMIT_CELLS if c in chosen)


def joint_kinds(robot) -> list[str]:
    """The kind (:data:`JOINT_KINDS`) of each actuated joint, in ``actuated_joint_names`` order."""
    kind = {jid: JOINT_KINDS[k] for ids in robot.joint_ids.values() for k, jid in enumerate(ids)}
    return [kind[jid] for jid in robot.actuated_joint_ids]


def limit_factors(robot, family: str, scale, cells: tuple[str, ...] | None):
    """The factor of each actuated joint's ``family`` limit at limit scale ``scale``.

    ``cells`` are the limits the scale multiplies (None: all, and the factor is ``scale``
    itself); the others keep their printed value (factor 1). ``scale`` may be a CasADi
    expression (the NLP's parameter s).
    """
    if cells is None:
        return scale
    on = [f"{family}.{kind}" in cells for kind in joint_kinds(robot)]
    if isinstance(scale, ca.SX | ca.MX):
        return ca.vertcat(*(scale if o else 1.0 for o in on))
    return np.where(on, float(scale), 1.0)


def distribution_limits(robot, scale: float, cells: tuple[str, ...] | None = None) -> tuple:
    """The torque and power limits per actuated joint at limit scale ``scale`` (of ``cells``).

    The limits of the double-support distribution QP of a gait solved at that scale.
    """
    return (limit_factors(robot, "torque", scale, cells) * robot.torque_limit,
            limit_factors(robot, "power", scale, cells) * robot.power_limit)


LIMIT_ATTRIBUTES = {"torque": "torque_limit", "velocity": "velocity_limit",
                    "power": "power_limit"}
"""The :class:`~bipedopt.robot.biped.Biped` attribute of each family's limits."""


def cell_limit(robot, cell: str) -> float:
    """The printed limit of ``cell`` (its joint kind's, the legs' being equal) [N.m, rad/s, W]."""
    fam, kind = cell.split(".")
    values = getattr(robot, LIMIT_ATTRIBUTES[fam])
    return float(max(v for v, k in zip(values, joint_kinds(robot), strict=True) if k == kind))


def with_limits(robot, limits: dict[str, float], name: str | None = None):
    """A copy of ``robot`` whose limit cells ``limits`` have the given values (both legs).

    The values go in as :class:`~bipedopt.robot.biped.BipedSpec` overrides
    (``torque_limits``, ``velocity_limits``, ``power_limits``); the other limits are
    ``robot``'s own.

    Args:
        robot: a :class:`~bipedopt.robot.biped.Biped`.
        limits: limit cell (``"torque.knee"``) -> its value [N.m, rad/s, W].
        name: the copy's name (default: ``robot``'s).

    Raises:
        ChoiceError: a key is not a limit cell.
    """
    from dataclasses import replace

    from bipedopt.robot.biped import Biped

    overrides = {f"{fam}_limits": {n: float(v) for n, v in
                                   zip(robot.actuated_joint_names,
                                       getattr(robot, LIMIT_ATTRIBUTES[fam]), strict=True)}
                 for fam in LIMIT_FAMILIES}
    for cell in limits:
        if cell not in LIMIT_CELLS:
            raise ChoiceError("limit cell", cell, LIMIT_CELLS)
        fam, kind = cell.split(".")
        for joint, k in zip(robot.actuated_joint_names, joint_kinds(robot), strict=True):
            if k == kind:
                overrides[f"{fam}_limits"][joint] = float(limits[cell])
    spec = replace(robot.spec, **overrides)
    return Biped(robot.model.copy(), spec, robot.visual_model, name=name or robot.name,
                 urdf=robot.urdf)


__all__ = ["JOINT_KINDS", "LIMIT_ATTRIBUTES", "LIMIT_CELLS", "LIMIT_FAMILIES", "cell_limit",
           "distribution_limits", "joint_kinds", "limit_cells", "limit_factors",
           "with_limits"]
