"""The gait catalog: each gait is data -- phases, footholds, impacts -- not code paths.

One step runs from t = 0 (just after the landing impact) to t = T (the next
landing). The ``left`` leg lands at t = 0 and is the stance leg in single
support; the ``right`` leg is the rear leg, which lands at t = T. Footprints are
numbered by step: the left foot's flat footprint has its sole point at x = 0
(``step=0``), the right foot's previous footprint at x = -d (``step=-1``) and its
next at x = +d (``step=+1``), d being the step length.

A leg in a phase is either *supported* (a :class:`Foothold`: one point of the
foot fixed on its footprint, or the whole sole) or *swinging*. Exactly one
supported leg may *carry the hip*: its shin and thigh angles are independent
coordinates and place the hip; every other supported leg closes the chain by
2-link inverse kinematics from the hip (knee direction fixed). A configuration
with no hip-carrying leg (the landing instant) has the hip position among its
coordinates.

Adding a gait is adding an entry to :data:`GAITS`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from bipedopt.exceptions import ChoiceError

SIDES = ("left", "right")
POINTS = ("sole", "heel", "toe")
# Paper coordinate names per side: foot, shin, thigh.
LEG_COORDINATES = {"left": ("qf1", "q1", "q2"), "right": ("qf2", "q4", "q3")}
PAPER_ORDER = ("qf1", "qf2", "q1", "q2", "q3", "q4", "q5", "x", "y")
# Eq. (7): the leg swap maps each paper coordinate to the one it takes its value from.
LEG_SWAP = {"qf1": "qf2", "qf2": "qf1", "q1": "q4", "q4": "q1", "q2": "q3", "q3": "q2",
            "q5": "q5", "x": "x", "y": "y"}


@dataclass(frozen=True)
class Foothold:
    """A foot's contact with the ground.

    Attributes:
        point: ``"sole"`` (flat foot: the whole sole on the ground, 3 constraints),
            ``"heel"`` or ``"toe"`` (the foot pivots about that point, 2 constraints).
        step: footprint index (0: x = 0, -1: x = -d, +1: x = +d for the sole point).
    """

    point: str
    step: int

    def __post_init__(self):
        if self.point not in POINTS:
            raise ChoiceError("foothold point", self.point, POINTS)

    @property
    def kind(self) -> str:
        """Contact kind: ``"flat"``, ``"heel"`` or ``"toe"``."""
        return "flat" if self.point == "sole" else self.point

    @classmethod
    def of_kind(cls, kind: str) -> Foothold:
        """A foothold with contact ``kind`` (``"flat"``, ``"heel"``, ``"toe"``) on footprint 0."""
        return cls({"flat": "sole"}.get(kind, kind), 0)

    @property
    def points(self) -> tuple[str, ...]:
        """The foot points on the ground: a flat sole has its heel and toe down too."""
        return FOOT_POINTS[self.point]


FOOT_POINTS = {"sole": ("heel", "sole", "toe"), "heel": ("heel",), "toe": ("toe",)}
"""The foot points on the ground for each foothold point."""


def points_in_contact(support: dict[str, Foothold]) -> set[tuple[str, str]]:
    """(side, point) of every foot point on the ground under ``support``."""
    return {(side, p) for side, hold in support.items() for p in hold.points}


@dataclass(frozen=True)
class Configuration:
    """How a phase's configuration follows from its independent coordinates.

    Attributes:
        support: foothold of each supported side (missing side = swinging).
        hip_leg: the supported side whose angles place the hip, or None (then the hip
            position x, y is independent).
    """

    support: dict[str, Foothold]
    hip_leg: str | None = None

    def independent(self) -> tuple[str, ...]:
        """The independent paper coordinates, in the paper's order (§4.2)."""
        names = {"q5"}
        for side in SIDES:
            foot, shin, thigh = LEG_COORDINATES[side]
            hold = self.support.get(side)
            if hold is None:
                names |= {foot, shin, thigh}
                continue
            if hold.point != "sole":
                names.add(foot)
            if side == self.hip_leg:
                names |= {shin, thigh}
        if self.hip_leg is None:
            names |= {"x", "y"}
        return tuple(n for n in PAPER_ORDER if n in names)

    def contacts(self) -> dict[str, str]:
        """Contact kind per supported side."""
        return {side: hold.kind for side, hold in self.support.items()}


@dataclass(frozen=True)
class Phase:
    """A continuous phase of the step.

    Attributes:
        name: ``"double support"`` or ``"single support"``.
        key: which knot count applies (``"ds"`` or ``"ss"``).
        configuration: support and closed-chain structure.
        end: optional fixed values of coordinates at the end of the phase
            (e.g. ``{"qf1": 0.0}``: the front foot is flat when its toe lands).
    """

    name: str
    key: str
    configuration: Configuration
    end: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class Transition:
    """What happens at the end of a phase.

    Attributes:
        impact: contact kind per side just after an impact (eqs. 3-6), or None for a
            smooth transition (take-off without impact).
        takeoff: (side, point) pairs whose vertical velocity must be >= 0 just after
            the transition (the foot or foot part that leaves the ground).
        at: configuration at the transition instant when it has more contacts than
            the phase before (the landing), else None.
        swap: True for the landing that ends the step (legs swap, eq. 7).
    """

    impact: dict[str, str] | None
    takeoff: tuple[tuple[str, str], ...] = ()
    at: Configuration | None = None
    swap: bool = False

    def grounded(self) -> set[tuple[str, str]]:
        """(side, point) on the ground at the transition instant.

        Those of ``at`` (the landing configuration) and of the contacts after the impact.
        """
        out = points_in_contact(self.at.support) if self.at is not None else set()
        if self.impact is not None:
            out |= points_in_contact({s: Foothold.of_kind(k) for s, k in self.impact.items()})
        return out


@dataclass(frozen=True)
class Gait:
    """A periodic gait: phases in time order, each followed by its transition.

    Attributes:
        name: canonical name.
        description: one line.
        phases: phases from t = 0.
        transitions: ``transitions[i]`` ends ``phases[i]``; the last one is the
            landing with leg swap.
        default_knots: knot count per phase key (the paper's).
    """

    name: str
    description: str
    phases: tuple[Phase, ...]
    transitions: tuple[Transition, ...]
    default_knots: dict[str, int]

    def durations(self, T_ds, T) -> list:
        """Duration of each phase from T_DS and the step duration T (T_SS = T - T_DS, eq. (9))."""
        return [T_ds if phase.key == "ds" else T - T_ds for phase in self.phases]

    def phase_starts(self, T_ds, T) -> list:
        """Time at the start of each phase [s] (the first starts at 0)."""
        starts, t = [], 0.0
        for duration in self.durations(T_ds, T):
            starts.append(t)
            t = t + duration
        return starts

    def phase_ends(self, T_ds, T) -> list:
        """Time at the end of each phase [s] (the last ends at T)."""
        return self.phase_starts(T_ds, T)[1:] + [T]

    @property
    def landing(self) -> Transition:
        """The final transition (landing impact with leg swap)."""
        return self.transitions[-1]

    def ground_sets(self, i: int) -> tuple[set, set, set]:
        """Foot points on the ground in phase ``i``: ``(during, at its start, at its end)``.

        At t = 0 the points of the landing configuration are down, legs swapped (the step
        starts just after the previous landing); at a phase's start those of the phase
        before and of its transition; at its end those of the transition that ends it.
        """
        other = {"left": "right", "right": "left"}
        before = points_in_contact({other[s]: h for s, h in self.landing.at.support.items()})
        for k, phase in enumerate(self.phases):
            during = points_in_contact(phase.configuration.support)
            after = self.transitions[k].grounded()
            if k == i:
                return during, before, after
            before = during | after
        raise IndexError(f"gait {self.name!r} has {len(self.phases)} phases, not {i + 1}")

    def grounded(self, i: int, tau: float) -> set[tuple[str, str]]:
        """Foot points on the ground in phase ``i`` at normalised time ``tau`` in [0, 1]."""
        during, before, after = self.ground_sets(i)
        return during | (before if tau == 0.0 else set()) | (after if tau == 1.0 else set())

    def touchdown_points(self, i: int) -> list[tuple[str, str]]:
        """Heel/toe points that touch the ground at transition ``i`` (not down in phase ``i``)."""
        new = self.transitions[i].grounded() - points_in_contact(
            self.phases[i].configuration.support)
        return sorted(p for p in new if p[1] in ("heel", "toe"))


_SS = Phase("single support", "ss",
            Configuration({"left": Foothold("sole", 0)}, hip_leg="left"))

FLAT_FOOT = Gait(
    name="flat-foot",
    description="gait 1: flat-foot landing, double support with the rear foot on its toe",
    phases=(
        Phase("double support", "ds",
              Configuration({"left": Foothold("sole", 0), "right": Foothold("toe", -1)},
                            hip_leg="left")),
        _SS,
    ),
    transitions=(
        Transition(impact=None),  # rear toe take-off without impact
        Transition(  # eq. (4): right lands flat, left keeps its toe
            impact={"right": "flat", "left": "toe"},
            takeoff=(("left", "heel"),),
            at=Configuration({"left": Foothold("sole", 0), "right": Foothold("sole", 1)}),
            swap=True,
        ),
    ),
    default_knots={"ss": 4, "ds": 2},
)

HEEL_TOE = Gait(
    name="heel-toe",
    description="gait 2: heel landing, double support on front heel and rear toe, toe impact",
    phases=(
        Phase("double support", "ds",
              Configuration({"left": Foothold("heel", 0), "right": Foothold("toe", -1)},
                            hip_leg="left"),
              end={"qf1": 0.0}),
        _SS,
    ),
    transitions=(
        Transition(  # eq. (6): front toe lands (foot flat), rear foot takes off
            impact={"left": "flat"},
            takeoff=(("right", "toe"),),
        ),
        Transition(  # eq. (5): right heel lands, left keeps its toe
            impact={"right": "heel", "left": "toe"},
            takeoff=(("left", "heel"),),
            at=Configuration({"left": Foothold("sole", 0), "right": Foothold("heel", 1)}),
            swap=True,
        ),
    ),
    default_knots={"ss": 3, "ds": 3},
)

GAITS: dict[str, Gait] = {g.name: g for g in (FLAT_FOOT, HEEL_TOE)}
ALIASES = {"gait1": "flat-foot", "gait2": "heel-toe", "gait 1": "flat-foot",
           "gait 2": "heel-toe", "flat_foot": "flat-foot", "heel_toe": "heel-toe"}
"""Other names of the catalog's gaits: the paper's ("gait 1", "gait 2") and spellings."""


def get_gait(gait: str | Gait) -> Gait:
    """Return the catalog gait named ``gait`` (or an alias, or a Gait itself).

    Raises:
        ChoiceError: unknown name; the message lists the valid names.
    """
    if isinstance(gait, Gait):
        return gait
    if not isinstance(gait, str):
        raise ChoiceError("gait", gait, [*GAITS, *ALIASES])
    name = ALIASES.get(gait.lower(), gait.lower())
    if name not in GAITS:
        raise ChoiceError("gait", gait, [*GAITS, *ALIASES])
    return GAITS[name]
