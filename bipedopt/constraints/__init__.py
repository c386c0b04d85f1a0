"""Constraint families: one object per family, the one list everyone reads.

Each family (:class:`~bipedopt.constraints.base.ConstraintFamily`) has its name, the
paper's equation, and the unit, tolerance and numeric check of its certification. The
NLP's rows carry the family names, :func:`bipedopt.verify` checks the families on what
certification evaluates, a sweep reports the limit families that bind, and
``bipedopt info`` prints the margins, all in :data:`FAMILIES` order.
"""

from __future__ import annotations

from bipedopt.constraints.base import (
    CHECKS,
    CONTACT_TOLERANCE,
    ConstraintFamily,
    ImpactEvent,
    PhaseGrid,
)
from bipedopt.constraints.clearance import Clearance
from bipedopt.constraints.closure import Closure
from bipedopt.constraints.cop import CoP
from bipedopt.constraints.distribution import Distribution
from bipedopt.constraints.dynamics import Dynamics
from bipedopt.constraints.friction import Friction
from bipedopt.constraints.impact import Impact
from bipedopt.constraints.impulse import Impulse
from bipedopt.constraints.knee import Knee
from bipedopt.constraints.periodicity import Periodicity
from bipedopt.constraints.position import Position
from bipedopt.constraints.power import Power
from bipedopt.constraints.reach import Duration, Reach
from bipedopt.constraints.takeoff import Takeoff
from bipedopt.constraints.torque import Torque
from bipedopt.constraints.touchdown import Touchdown
from bipedopt.constraints.unilateral import Unilateral
from bipedopt.constraints.velocity import Velocity
from bipedopt.exceptions import ChoiceError

FAMILIES: tuple[ConstraintFamily, ...] = (
    Torque(), Velocity(), Power(), Unilateral(), Friction(), CoP(), Clearance(), Touchdown(),
    Position(), Impulse(), Takeoff(), Knee(), Reach(), Duration(),
    Dynamics(), Closure(), Impact(), Periodicity(), Distribution(),
)
"""Every constraint family, limits of the walking problem first."""
NAMES: tuple[str, ...] = tuple(f.name for f in FAMILIES)
"""The family names, in :data:`FAMILIES` order."""
LIMITS: tuple[str, ...] = tuple(f.name for f in FAMILIES if f.limit)
"""The limits of the walking problem: the families a sweep reports when they bind."""
SAMPLED: tuple[str, ...] = tuple(f.name for f in FAMILIES if f.sampled)
"""Families certified between the NLP's samples: fixed by adding samples there."""
_BY_NAME = {f.name: f for f in FAMILIES}


def family(name: str) -> ConstraintFamily:
    """The family called ``name``.

    Raises:
        ChoiceError: no such family; the message lists the names.
    """
    if name not in _BY_NAME:
        raise ChoiceError("constraint family", name, NAMES)
    return _BY_NAME[name]


def ordered(names) -> list[str]:
    """``names`` in :data:`FAMILIES` order (names not in the registry last, as given)."""
    names = list(names)
    return [n for n in NAMES if n in names] + [n for n in names if n not in _BY_NAME]


__all__ = ["CHECKS", "CONTACT_TOLERANCE", "FAMILIES", "LIMITS", "NAMES", "SAMPLED",
           "ConstraintFamily", "ImpactEvent", "PhaseGrid", "family", "ordered"]
