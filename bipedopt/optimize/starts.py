"""Built-in starts: a deterministic family of reference steps spanning the gait's choices.

A start is a :class:`StartSpec`, the knobs of the reference step that
:func:`bipedopt.optimize.guess.initial_guess` turns into a decision vector: step length,
double-support fraction, foot pitch amplitudes, trunk lean, swing clearance and hip
height. Lengths follow the robot's geometry (leg length ``L = l1 + l2``), so the same
spec is a start for any robot.

The NLP has several local optima (long steps with a short double support, short steps
with a long one, ...); IPOPT finds the one whose basin holds its start. The built-in
family (:func:`builtin_starts`) puts starts in the main basins: its first member is the
reference step (:data:`REFERENCE`, the start of ``optimize_gait(v)``), the first four
span short/long steps and short/long double supports, and the first sixteen cover the
grid of step length x double support with foot pitch and trunk lean variants.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, fields, replace

import numpy as np

from bipedopt.exceptions import ParameterError

STEP_BASE = 0.30
"""Step length at zero speed [m] on legs of 0.8 m (the Hydroid's); :data:`STEP_SLOPE` per m/s."""
STEP_SLOPE = 0.25  # [m per m/s] on legs of 0.8 m
REFERENCE_LEGS = 0.8  # [m] the leg length l1 + l2 of the step law above
DS_FRACTION = {"heel-toe": 0.08, "flat-foot": 0.12}
"""Double-support share of the step of the reference, per gait."""
REAR_ROLL = -0.35  # [rad] rear foot angle at toe-off
HEEL_ANGLE = 0.15  # [rad] front foot angle at heel strike (heel-toe gait)
CLEARANCE = 0.05  # [m] swing foot lift above the straight line at mid-swing
HIP_HEIGHT = 0.8875  # hip height above the ankles, in leg lengths (0.78 m on the Hydroid)
RANGES = {"step": (0.1, 3.0), "ds": (0.05, 7.0), "ds_centre": (0.0, 1.0),
          "foot_pitch": (0.0, 3.0), "trunk_lean": (-0.5, 0.5), "clearance": (0.0, 0.3),
          "hip_height": (0.5, 0.99)}
"""The valid range of each knob of :class:`StartSpec` (``ds`` up to 7: a double support
shorter than the step for both gaits)."""


@dataclass(frozen=True)
class StartSpec:
    """The knobs of one built-in start (a reference step, :mod:`bipedopt.optimize.guess`).

    The default values are the reference step (:data:`REFERENCE`). Factors multiply the
    reference's value, so that a factor of 1 reproduces it to the last bit.

    Attributes:
        step: factor of the reference step length
            ``d = (0.30 + 0.25 v) L / 0.8`` [m] (L: the robot's leg length).
        ds: factor of the reference double-support share of the step (8 % heel-toe,
            12 % flat-foot, :data:`DS_FRACTION`).
        ds_centre: where the double support lies along the hip's travel: the share of
            it spent before the hip passes the midpoint between the feet (0: the hip is
            there at heel strike; 0.5: the double support is centred between the feet,
            which keeps a long one within the legs' reach).
        foot_pitch: factor of the foot rotations: the rear foot rolls about its toe to
            -0.35 rad before toe-off, and (heel-toe) the front foot strikes at 0.15 rad.
        trunk_lean: forward lean of the trunk [rad] (the paper's ``q5 = -trunk_lean``;
            0: upright).
        clearance: lift of the swing foot above the straight line at mid-swing [m].
        hip_height: hip height above the ankles, in leg lengths.
        name: a label for reports (not compared).

    Raises:
        ParameterError: a knob out of its range (the message names it).
    """

    step: float = 1.0
    ds: float = 1.0
    ds_centre: float = 0.0
    foot_pitch: float = 1.0
    trunk_lean: float = 0.0
    clearance: float = CLEARANCE
    hip_height: float = HIP_HEIGHT
    name: str = field(default="custom", compare=False)

    def __post_init__(self):
        for knob, (lo, hi) in RANGES.items():
            value = getattr(self, knob)
            if isinstance(value, bool) or not isinstance(value, int | float | np.floating):
                raise ParameterError(f"StartSpec.{knob}", value, "a number")
            if not (math.isfinite(value) and lo <= value <= hi):
                raise ParameterError(f"StartSpec.{knob}", value, f"in [{lo:g}, {hi:g}]")

    def ds_fraction(self, gait: str) -> float:
        """The double-support share of the step of this start for ``gait`` (a name)."""
        return DS_FRACTION[gait] * self.ds

    def perturbed(self, seed: int, scale: float = 1.0) -> StartSpec:
        """This start with seeded noise on its knobs (the same seed: the same spec).

        The factors and lengths are multiplied by ``exp(scale * sigma * N(0, 1))``, the
        lean shifted by ``scale * sigma * N(0, 1)`` (sigma: :data:`NOISE`); the result is
        clipped into each knob's range. ``scale = 0`` returns the same knobs.
        """
        rng = np.random.default_rng(seed)
        noise = rng.standard_normal(len(NOISE))
        changes = {}
        for (knob, sigma), n in zip(NOISE.items(), noise, strict=True):
            value = getattr(self, knob)
            if knob == "trunk_lean":
                value = value + scale * sigma * n
            else:
                value = value * math.exp(scale * sigma * n)
            changes[knob] = float(np.clip(value, *RANGES[knob]))
        return replace(self, **changes, name=f"{self.name}~{seed}")

    def knobs(self) -> dict[str, float]:
        """The knob values by name (the compared fields), e.g. for a JSON record."""
        return {f.name: getattr(self, f.name) for f in fields(self) if f.compare}


NOISE = {"step": 0.10, "ds": 0.20, "ds_centre": 0.20, "foot_pitch": 0.20, "trunk_lean": 0.05,
         "clearance": 0.20, "hip_height": 0.01}
"""Standard deviation of :meth:`StartSpec.perturbed`'s noise per knob at ``scale = 1``
(relative, except the lean [rad]); the hip height moves little, as a higher hip leaves
a long step no reach."""

REFERENCE = StartSpec(name="reference")
"""The reference step: the start of ``optimize_gait(v)`` from the built-in guess."""

_FAMILY = (
    REFERENCE,
    StartSpec(step=0.6, ds=4.5, ds_centre=0.5, name="short step, long DS"),
    StartSpec(ds=3.5, ds_centre=0.5, hip_height=0.86, name="long DS, low hip"),
    StartSpec(step=0.6, ds_centre=0.5, name="short step"),
    StartSpec(step=0.8, ds=2.5, ds_centre=0.5, name="medium step, medium DS"),
    StartSpec(step=0.8, ds=4.5, ds_centre=0.5, name="medium step, long DS"),
    StartSpec(step=0.6, ds=2.5, ds_centre=0.5, name="short step, medium DS"),
    StartSpec(ds=2.5, ds_centre=0.5, name="medium DS"),
    StartSpec(step=0.8, ds_centre=0.5, name="medium step"),
    StartSpec(step=0.8, ds=2.5, ds_centre=0.5, foot_pitch=0.5, name="medium, small foot pitch"),
    StartSpec(step=0.8, ds=2.5, ds_centre=0.5, foot_pitch=1.5, name="medium, large foot pitch"),
    StartSpec(step=0.6, ds=4.5, ds_centre=0.5, trunk_lean=0.1,
              name="short step, long DS, leaning"),
    StartSpec(step=0.8, ds=2.5, ds_centre=0.5, trunk_lean=0.1, name="medium, leaning"),
    StartSpec(step=0.8, ds_centre=0.5, trunk_lean=-0.05, name="medium step, leaning back"),
    StartSpec(step=0.6, ds=4.5, ds_centre=0.5, foot_pitch=1.5,
              name="short step, long DS, large foot pitch"),
    StartSpec(step=1.2, ds_centre=0.5, hip_height=0.85, name="long step, low hip"),
)


def builtin_starts(k: int = len(_FAMILY)) -> list[StartSpec]:
    """The first ``k`` built-in starts, in their fixed order (the first: :data:`REFERENCE`).

    Raises:
        ParameterError: ``k`` is not an int in 1 .. 16.
    """
    if isinstance(k, bool) or not isinstance(k, int | np.integer) or not (
            1 <= k <= len(_FAMILY)):
        raise ParameterError("starts", k, f"an int in 1 .. {len(_FAMILY)} (built-in starts)",
                             "For more, pass a list of StartSpec, e.g. with "
                             "StartSpec.perturbed(seed).")
    return list(_FAMILY[:k])


def resolve_starts(starts) -> list[StartSpec]:
    """The starts ``optimize_gait(starts=...)`` asks for: a count or a list of specs.

    Raises:
        ParameterError: ``starts`` is neither an int in 1 .. 16 nor a non-empty sequence
            of :class:`StartSpec` (the message names the parameter, or the item).
    """
    if isinstance(starts, int | np.integer) and not isinstance(starts, bool):
        return builtin_starts(int(starts))
    if isinstance(starts, Sequence) and not isinstance(starts, str) and starts:
        for i, spec in enumerate(starts):
            if not isinstance(spec, StartSpec):
                raise ParameterError(f"starts[{i}]", spec, "a StartSpec")
        return list(starts)
    raise ParameterError("starts", starts,
                         f"a number of built-in starts (an int in 1 .. {len(_FAMILY)}) or a "
                         "non-empty list of StartSpec")
