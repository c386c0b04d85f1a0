"""Disturbances of a simulated walk: a push, model mismatch, sensor noise, a ground step.

Each is a small frozen dataclass; :func:`apply_disturbances` folds them into the
:class:`World` the simulation runs in: the simulated robot (the controller keeps the
plan's model), the ground height, what the controller senses and the pushes.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from bipedopt.exceptions import ParameterError


def _finite(name: str, value, positive: bool = False) -> float:
    if not (isinstance(value, int | float) and not isinstance(value, bool)
            and math.isfinite(value) and (value > 0 or not positive)):
        raise ParameterError(name, value, "a finite number" + (" > 0" if positive else ""))
    return float(value)


@dataclass(frozen=True)
class Push:
    """An impulse on the trunk at the hip, along x (forward > 0) [N.s], at ``time`` [s]."""

    impulse: float
    time: float

    def __post_init__(self):
        _finite("push impulse", self.impulse)
        if _finite("push time", self.time) < 0:
            raise ParameterError("push time", self.time, ">= 0")

    def __str__(self) -> str:
        return f"push {self.impulse:+g} N.s at {self.time:g} s"


@dataclass(frozen=True)
class MassScale:
    """Every link's mass and rotational inertia scaled by ``factor`` (model mismatch)."""

    factor: float

    def __post_init__(self):
        _finite("mass scale", self.factor, positive=True)

    def __str__(self) -> str:
        return f"masses x {self.factor:g}"


@dataclass(frozen=True)
class SensorNoise:
    """Gaussian noise on the sensed q [rad, m] and v [rad/s, m/s] (standard deviations)."""

    q_std: float = 1e-3
    v_std: float = 1e-2
    seed: int = 0

    def __post_init__(self):
        if _finite("q_std", self.q_std) < 0 or _finite("v_std", self.v_std) < 0:
            raise ParameterError("sensor noise", (self.q_std, self.v_std), ">= 0")

    def __str__(self) -> str:
        return f"sensor noise q {self.q_std:g}, v {self.v_std:g} (seed {self.seed})"


@dataclass(frozen=True)
class GroundStep:
    """The ground ``height`` [m] higher (lower if < 0) from ``x`` [m] on."""

    x: float
    height: float

    def __post_init__(self):
        _finite("ground step x", self.x)
        _finite("ground step height", self.height)

    def __str__(self) -> str:
        return f"ground step {self.height:+g} m at x = {self.x:g} m"


@dataclass
class World:
    """The simulated world (see the module docstring).

    Attributes:
        robot: the simulated robot (a copy when masses are scaled).
        friction: the ground's mu.
        steps: ground steps, by x.
        pushes: pushes not yet applied, by time.
        noise: the sensor noise, or None.
        disturbances: all of them, as given.
    """

    robot: object
    friction: float
    steps: list = field(default_factory=list)
    pushes: list = field(default_factory=list)
    noise: SensorNoise | None = None
    disturbances: tuple = ()

    def __post_init__(self):
        self._rng = np.random.default_rng(self.noise.seed if self.noise else 0)

    def ground(self, x: float) -> float:
        """Ground height at x [m]."""
        if not self.steps:
            return 0.0
        return sum(s.height for s in self.steps if x >= s.x)

    def sense(self, q, v):
        """What the controller sees of the state (q, v)."""
        if self.noise is None:
            return q, v
        return (q + self.noise.q_std * self._rng.standard_normal(q.shape),
                v + self.noise.v_std * self._rng.standard_normal(v.shape))

    def before_tick(self, walk) -> None:
        """Apply the pushes due before the end of the coming tick."""
        while self.pushes and self.pushes[0].time < walk.t + walk.dt:
            walk.push(self.pushes.pop(0))


def scaled_robot(robot, factor: float):
    """A copy of ``robot`` whose links' masses and inertias are scaled by ``factor``.

    The copy has its own model and limit arrays; it keeps the URDF text of ``robot``
    (kinematics, names), and a solution saved with it records the scaled inertias
    (:meth:`~bipedopt.robot.biped.Biped.inertia_table`), so it reloads the scaled robot.
    """
    table = np.asarray(robot.inertia_table())
    table[:, 0] *= factor
    table[:, 4:] *= factor
    out = copy.copy(robot)
    out.model = pin.Model(robot.model)
    for name in ("torque_limit", "velocity_limit", "power_limit", "position_limit"):
        setattr(out, name, np.array(getattr(robot, name), copy=True))
    out.set_inertias(table)
    return out


def apply_disturbances(robot, disturbances) -> World:
    """The :class:`World` of ``robot`` under ``disturbances``."""
    disturbances = tuple(disturbances)
    kinds = (Push, MassScale, SensorNoise, GroundStep)
    for d in disturbances:
        if not isinstance(d, kinds):
            raise ParameterError("disturbance", d, "a Push, MassScale, SensorNoise or "
                                 "GroundStep (bipedopt.simulate)")
    sim_robot = robot
    for d in disturbances:
        if isinstance(d, MassScale):
            sim_robot = scaled_robot(sim_robot, d.factor)
    noise = [d for d in disturbances if isinstance(d, SensorNoise)]
    return World(sim_robot, robot.friction,
                 steps=sorted((d for d in disturbances if isinstance(d, GroundStep)),
                              key=lambda s: s.x),
                 pushes=sorted((d for d in disturbances if isinstance(d, Push)),
                               key=lambda p: p.time),
                 noise=noise[-1] if noise else None, disturbances=disturbances)


__all__ = ["GroundStep", "MassScale", "Push", "SensorNoise", "World", "apply_disturbances",
           "scaled_robot"]
