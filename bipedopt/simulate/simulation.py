"""The simulation loop and its result, :class:`Simulation`.

At every control tick (period dt) the controller sees the state (with sensor noise, if
any), the plan's reference at the phase variable and the contacts; its torques are held
over the tick while the contact dynamics (:mod:`bipedopt.simulate.contact`) advance the
state, cut at every touch-down for its impact. The walk stops when the requested steps
are walked (a step is walked when the swing foot touches the ground ahead of the stance
foot) or when the robot falls (:data:`FALL_RULES`).

The phase variable is the hip's x over the stance footprint; the reference moves on to
the next step (legs swapped, eq. (7)) when it passes the plan's landing position, whether
or not the swing foot is down (a foot that lands early stays held; one that lands late is
driven down and its footprint taken as planned until it lands). The open-loop replay
indexes the plan by the clock instead.
"""

from __future__ import annotations

import json
import math
import os
import time as _time
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pinocchio as pin

from bipedopt.dynamics.contact import Contact
from bipedopt.exceptions import ChoiceError, ParameterError, SolutionFileError
from bipedopt.gait.catalog import SIDES
from bipedopt.simulate.contact import (
    IMPACT_SPEED,
    POINTS,
    TOUCH_TOL,
    VELOCITY_TOL,
    close_foot,
    heights,
    kinematics,
    point_heights,
    project,
    sole_wrenches,
    solve_impact,
    solve_step,
    step_velocity_line,
    sticking_impact_velocity,
)
from bipedopt.simulate.controller import OpenLoopController, QPController
from bipedopt.simulate.disturbances import World, apply_disturbances
from bipedopt.simulate.reference import PlannedGait

FORMAT = "bipedopt.Simulation/1"
HIP_FRACTION = 0.7
"""Fall: the hip lower than this fraction of the plan's lowest hip height."""
TRACKING_BOUND = 0.5
"""Fall: an actuated joint or the trunk pitch this far from the reference [rad]."""
STEP_TIMEOUT = 2.0
"""Fall: no step walked for this many planned step durations."""
MIN_PACE = 0.5
"""The reference advances at least this fraction of the plan's rate within a step
(:meth:`_StepTracker.phase`): below the pace of every walk measured on the atlas' gaits
(the slowest, the flat-foot gait at 0.7 m/s, steps at 0.89 of its plan's rate;
docs/simulation.md), so that it holds a stalled hip, not a slow one."""
FALL_RULES = (f"hip below {HIP_FRACTION:.0%} of the plan's lowest hip height",
              "a knee or ankle on the ground",
              f"tracking error above {TRACKING_BOUND} rad",
              f"no step walked in {STEP_TIMEOUT:g} step durations")
CONTROLLERS = ("qp", "open-loop")
CLEARANCE = 1e-3
"""[m] a point whose first-order height at the end of a step exceeds this cannot cross the
ground in it (a step's second-order motion is microns)."""
MIN_SEGMENT = 1e-6
"""[s] a part of a tick before a touch-down shorter than this is not a step of its own:
its forces (impulse / length) would be impulses, the velocity mismatch of the held
contacts divided by a vanishing length."""
MAX_SEGMENTS = 64
"""Segments (cut by touch-downs) per tick at most; the last one holds every point that
would sink (as a contact at rest) instead of cutting the tick again."""


@dataclass
class Event:
    """A contact event of a simulated walk.

    Attributes:
        time: [s].
        kind: ``"touchdown"``, ``"liftoff"``, ``"impact"``, ``"slip"``, ``"stick"``,
            ``"push"`` or ``"step"`` (a step walked).
        side: the foot (``""`` when none).
        point: ``"heel"``, ``"toe"``, ``"flat"`` or ``""``.
        impulse: of an impact, side -> (i_x, i_z, i_my) at the sole [N.s, N.m.s]; of a
            push, {"trunk": (i_x,)}.
    """

    time: float
    kind: str
    side: str = ""
    point: str = ""
    impulse: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        """JSON-ready values."""
        return {"time": self.time, "kind": self.kind, "side": self.side, "point": self.point,
                "impulse": {k: list(map(float, v)) for k, v in self.impulse.items()}}


@dataclass
class Simulation:
    """A simulated walk.

    Rows are segments: a control tick, or the parts of a tick cut by touch-downs. Row i
    starts at ``t[i]`` in state ``(q[i], v[i])`` and lasts ``h[i]``, with the constant
    acceleration ``a[i] = (v_end - v[i]) / h[i]``, torque ``tau[i]`` and contact wrenches
    ``wrench[side][i]``; an impact between rows changes v, not q.

    Attributes:
        gait, speed: of the plan.
        controller: ``"qp"`` or ``"open-loop"``.
        dt: control period [s].
        steps_requested: steps asked for.
        t, h: segment start times and lengths (N,) [s].
        q, v, a: (N x nq) Pinocchio coordinates, velocities, accelerations.
        tau: (N x na) torques [N.m], actuated-joint order.
        wrench: side -> (N x 3) ``(f_x, f_z, m_y)`` at the sole frame, world axes [N, N.m].
        closed: (N x 4) whether each point of
            :data:`~bipedopt.simulate.contact.POINTS` is on the ground in the segment.
        sliding: (N x 2) whether the left / right foot slides in the segment.
        step: (N,) the step index (0: left stance).
        phase_time: (N,) the plan's time the reference was taken at [s].
        q_ref: (N x nq) the reference configuration.
        tracking_error: (N,) max |q - q_ref| over the actuated joints [rad].
        events: the :class:`Event` list.
        steps_completed: steps walked.
        fell: whether it fell; ``fell_reason`` which rule of :data:`FALL_RULES`, and
            ``fell_time`` when [s] (NaN if it did not).
        limit_use: ``"torque"`` / ``"power"`` -> per actuated joint max |tau| / limit,
            max |tau qdot| / limit.
        qp_failures: ticks at which the QP did not solve.
        wall_time: seconds of computing; ``real_time_factor`` = simulated / wall.
        disturbances: their descriptions.
        robot: the plan's :class:`~bipedopt.Biped` (the one drawn; a mass scale changes
            the simulated robot's inertias, not its shape).
    """

    gait: str
    speed: float
    controller: str
    dt: float
    steps_requested: int
    t: np.ndarray
    h: np.ndarray
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    tau: np.ndarray
    wrench: dict[str, np.ndarray]
    closed: np.ndarray
    sliding: np.ndarray
    step: np.ndarray
    phase_time: np.ndarray
    q_ref: np.ndarray
    tracking_error: np.ndarray
    events: list[Event]
    steps_completed: int
    fell: bool
    fell_reason: str
    fell_time: float
    limit_use: dict[str, np.ndarray]
    qp_failures: int
    wall_time: float
    disturbances: list[str] = field(default_factory=list)
    robot: object = field(default=None, repr=False)

    @property
    def duration(self) -> float:
        """Simulated time [s]."""
        return float(self.t[-1] + self.h[-1]) if len(self.t) else 0.0

    @property
    def real_time_factor(self) -> float:
        """Simulated seconds per wall-clock second."""
        return self.duration / self.wall_time if self.wall_time > 0 else math.inf

    def max_tracking_error(self, after_step: int = 1) -> float:
        """Max tracking error [rad] once the reference follows step ``after_step`` or later.

        The reference's step (:attr:`step`) moves on when the hip passes the plan's
        landing position, whether or not the swing foot has landed; NaN if it never gets
        there (a walk that falls in its first step).
        """
        rows = self.step >= after_step
        return float(self.tracking_error[rows].max()) if rows.any() else math.nan

    def events_of(self, kind: str) -> list[Event]:
        """The events of one kind."""
        return [e for e in self.events if e.kind == kind]

    def __repr__(self) -> str:
        outcome = (f"fell at {self.fell_time:.3f} s ({self.fell_reason})" if self.fell
                   else "walking")
        return (f"Simulation({self.gait!r} {self.speed:.2f} m/s, {self.controller}, "
                f"{self.steps_completed}/{self.steps_requested} steps, {outcome}, "
                f"max tracking error after step 1 {self.max_tracking_error():.4f} rad)")

    # -- seeing it ------------------------------------------------------------------------

    def play(self, rate: float = 1.0, **kwargs):
        """Play in meshcat beside the plan's ghost; see :func:`bipedopt.viz.play_simulation`."""
        from bipedopt.viz import play_simulation

        return play_simulation(self, rate, **kwargs)

    def to_html(self, path: str | Path, rate: float = 1.0, **kwargs) -> Path:
        """Write a page, the plan as a ghost; see :func:`bipedopt.viz.simulation_to_html`."""
        from bipedopt.viz import simulation_to_html

        return simulation_to_html(self, path, rate, **kwargs)

    def plot_tracking_error(self, **kwargs):
        """Tracking error against time; see :func:`bipedopt.viz.plot_tracking_error`."""
        from bipedopt.viz import plot_tracking_error

        return plot_tracking_error(self, **kwargs)

    def plot_torques(self, fig=None):
        """Torques against Table IV limits; see :func:`bipedopt.viz.plot_simulation_torques`."""
        from bipedopt.viz import plot_simulation_torques

        return plot_simulation_torques(self, fig)

    # -- persistence ----------------------------------------------------------------------

    ARRAYS = ("t", "h", "q", "v", "a", "tau", "closed", "sliding", "step", "phase_time",
              "q_ref", "tracking_error")

    def save(self, path: str | Path) -> Path:
        """Save to a ``.npz`` file, written to a temporary file then renamed into place."""
        from bipedopt.solution import _robot_meta

        path = Path(path)
        meta = {"format": FORMAT, "gait": self.gait, "speed": self.speed,
                "controller": self.controller, "dt": self.dt,
                "steps_requested": self.steps_requested,
                "steps_completed": self.steps_completed, "fell": self.fell,
                "fell_reason": self.fell_reason, "fell_time": self.fell_time,
                "qp_failures": self.qp_failures, "wall_time": self.wall_time,
                "disturbances": self.disturbances, "robot": _robot_meta(self.robot),
                "events": [e.to_json() for e in self.events]}
        arrays = {name: getattr(self, name) for name in self.ARRAYS}
        arrays |= {f"wrench_{s}": w for s, w in self.wrench.items()}
        arrays |= {f"limit_use_{k}": u for k, u in self.limit_use.items()}
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        try:
            with tmp.open("wb") as f:
                np.savez_compressed(f, meta=np.array(json.dumps(meta)), **arrays)
            os.replace(tmp, path)
        finally:
            tmp.unlink(missing_ok=True)
        return path


def load_simulation(path: str | Path) -> Simulation:
    """Load a :class:`Simulation` saved by :meth:`Simulation.save`.

    Raises:
        ParameterError: the file does not exist.
        SolutionFileError: it is not a saved simulation.
    """
    from bipedopt.solution import _robot_from_meta

    path = Path(path)
    if not path.is_file():
        raise ParameterError("path", str(path), "an existing file saved by Simulation.save")
    try:
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            arrays = {k: data[k] for k in data.files if k != "meta"}
    except (OSError, ValueError, KeyError) as err:
        raise SolutionFileError(str(path), f"not a readable simulation file ({err})",
                                "save one with Simulation.save") from err
    if meta.get("format") != FORMAT:
        raise SolutionFileError(str(path), f"format {meta.get('format')!r}, not {FORMAT!r}",
                                "save one with Simulation.save")
    events = [Event(**{**e, "impulse": {k: np.array(v) for k, v in e["impulse"].items()}})
              for e in meta.pop("events")]
    meta.pop("format")
    meta["robot"] = _robot_from_meta(meta.get("robot", {}))
    return Simulation(**meta, **{k: arrays[k] for k in Simulation.ARRAYS},
                      wrench={s: arrays[f"wrench_{s}"] for s in SIDES},
                      limit_use={k: arrays[f"limit_use_{k}"] for k in ("torque", "power")},
                      events=events)


# -- the loop -------------------------------------------------------------------------------


@dataclass
class _StepTracker:
    """Steps walked, the stance footprints, and the step the reference follows.

    A step is walked when the swing foot touches the ground ahead of the stance foot.
    The reference moves on to the next step when the hip passes the plan's landing
    position (phase time T): a foot that lands early finishes the planned approach
    (slowing to the plan's landing velocity); one that lands late is followed into the
    next step, its footprint taken as planned (d ahead) until it lands.
    """

    plan: PlannedGait
    origins: list = field(default_factory=lambda: [0.0])  # stance footprints' sole x [m]
    step: int = 0  # steps walked
    reference_step: int = 0
    since: float = 0.0  # time of the last step walked [s]
    entered: tuple = (0.0, 0.0)  # (time [s], phase time [s]) the reference's step began at

    @property
    def origin(self) -> float:
        """The stance footprint of the step the reference follows [m]."""
        return self.origins[self.reference_step]

    @property
    def late(self) -> bool:
        """Whether the reference has moved on to a step whose stance foot is not down yet."""
        return self.reference_step > self.step

    def touchdown(self, side: str, point: str, x: float, t: float) -> bool:
        """Count a touch-down of the swing foot ahead of the stance foot as a step walked."""
        if side == self.plan.stance_side(self.step):
            return False
        origin = self.plan.footprint_origin(point, x)
        if origin < self.origins[self.step] + 0.5 * self.plan.d:
            return False
        self.step += 1
        if len(self.origins) > self.step:
            self.origins[self.step] = origin  # (a late landing: the footprint it took)
        else:
            self.origins.append(origin)
        self.since = t
        return True

    def phase(self, x_hip: float, t: float) -> tuple[int, float, float]:
        """(step, phase time [s], stance origin [m]) of the reference at hip position x.

        The phase time is the plan's at the hip's position, but never less than
        :data:`MIN_PACE` times the time since the reference's step began (``t`` [s]):
        a hip that stops would stop the reference with it, a standing equilibrium of
        the closed loop (the robot balanced on its stance foot, its reference frozen).
        """
        plan = self.plan
        s = plan.phase_time(x_hip - self.origin)
        if s >= plan.T and self.reference_step <= self.step:
            if self.reference_step == self.step:  # late: the planned footprint for now
                self.origins.append(self.origin + plan.d)
            self.reference_step += 1
            s = plan.phase_time(x_hip - self.origin)
            self.entered = (t, s)
        started, s0 = self.entered
        return self.reference_step, max(s, min(plan.T, s0 + MIN_PACE * (t - started))), \
            self.origin


class _Walk:
    """The state of a walk in progress and its records (see :func:`simulate`)."""

    def __init__(self, sol, plan: PlannedGait, controller, dt: float, world: World):
        self.plan, self.controller, self.dt, self.world = plan, controller, dt, world
        self.robot = world.robot  # the simulated robot (the controller has the plan's)
        self.data = self.robot.model.createData()
        self.mu = world.friction
        ref = plan.at(0, 0.0, 0.0)
        self.q, self.v, self.t = ref.q.copy(), ref.v.copy(), 0.0
        kin = kinematics(self.robot, self.data, self.q, self.v, self.world.ground)
        self.feet = [f for f in (close_foot(self.robot, kin, side, ref.support[side])
                                 for side in SIDES) if f is not None]
        self.tracker = _StepTracker(plan)
        self.events: list[Event] = []
        self.rows: dict[str, list] = {k: [] for k in (*Simulation.ARRAYS, "wrench_left",
                                                      "wrench_right")}
        self.qp_failures = 0
        self.fell_reason = ""
        self._knees_ankles = [jid for side in SIDES for jid in self.robot.joint_ids[side][1:]]
        self._actuated = _as_slice(self.robot.actuated_v)

    # -- one tick -------------------------------------------------------------------------

    def reference(self):
        """The plan at the phase variable (QP) or at the clock (open loop)."""
        plan = self.plan
        if isinstance(self.controller, OpenLoopController):
            k = int(self.t // plan.T)
            return plan.at(k, self.t - k * plan.T, k * plan.d)
        step, s, origin = self.tracker.phase(self.q[0], self.t)
        ref = plan.at(step, s, origin)
        if self.tracker.late:  # the stance foot of the reference is still to land
            ref = replace(ref, landing=plan.landing_point(step - 1))
        return ref

    def tick(self) -> None:
        """Control, then advance the dynamics by dt."""
        kin = kinematics(self.robot, self.data, self.q, self.v, self.world.ground)
        self.advance(self._control(kin), kin)

    def _control(self, kin) -> np.ndarray:
        """The controller's torques at the present state (``kin``: Pinocchio's terms at it)."""
        tau, context, solved = self._command(kin, self.v, self.feet)
        if not solved:
            self.qp_failures += 1
        self.context = context
        return tau

    def _command(self, kin, v, feet) -> tuple[np.ndarray, tuple, bool]:
        """The controller at the configuration, velocity ``v``, the contacts ``feet``.

        ``kin``: Pinocchio's terms at (q, v). Returns the torques, the tick's context
        (the reference and the tracking error) and whether the controller solved; the
        walk's state is left as it is.
        """
        ref = self.reference()
        q_seen, v_seen = self.world.sense(self.q, v)
        held = [(self._held_contact(f, ref), f.slide) for f in feet if self._holds(f.side, ref)]
        # the controller shares Pinocchio's terms when it sees the true state of its model
        shared = q_seen is self.q and getattr(self.controller, "robot", None) is self.robot
        command = self.controller(q_seen, v_seen, ref, held, kin if shared else None)
        return (command.tau, (ref, self._tracking_error(ref)),
                command.status in ("solved", "open-loop"))

    def _holds(self, side: str, ref) -> bool:
        """Whether the controller holds the contact of a foot on the ground.

        It holds the feet the plan has on the ground, and the swing foot once the plan is
        in the landing half of the swing (a foot that lands early stays down); it lets go
        of a foot the plan lifts.
        """
        if ref.support[side]:
            return True
        plan = self.plan
        return side != plan.stance_side(ref.step) and ref.time >= plan.landing_half

    @staticmethod
    def _held_contact(foot, ref) -> Contact:
        """The contact the controller holds of a foot on the ground.

        A point the plan has lifted while the foot still rests on it (a flat foot whose
        heel the plan raises) is not held: the controller lifts it as planned, and the
        contact step releases it when its normal force would pull. A foot on none of the
        plan's points is held as it lies.
        """
        planned = foot.points & ref.support[foot.side]
        if not planned or planned == foot.points:
            return foot.contact
        return Contact(foot.side, "flat" if len(planned) == 2 else next(iter(planned)))

    def _tracking_error(self, ref) -> float:
        act = self._actuated
        return float(np.max(np.abs(self.q[act] - ref.q[act])))

    def advance(self, tau, kin=None) -> None:
        """Advance by dt under ``tau``, cutting the tick at touch-downs for their impacts.

        ``kin``: Pinocchio's terms at the tick's start, if computed. An impact that
        releases a point on the ground is a contact event the controller answers at
        once: the rest of the tick runs under its torques for the state and contacts
        after the impact. The tick's torques were planned with that point held and
        pushing; kept, they drive the released point back onto the ground within the
        tick (a heel-toe gait's rear toe, which the foot-flat impact releases as the plan
        does, returns 0.2-0.3 ms later and slides until the next tick). A touch-down
        under which a foot would slide is answered in :meth:`_impact`.
        """
        remaining = self.dt
        released = False
        for k in range(MAX_SEGMENTS):
            if remaining <= 1e-12:
                return
            if kin is None or k > 0:
                kin = kinematics(self.robot, self.data, self.q, self.v, self.world.ground)
            if released:
                tau = self._control(kin)
            sol, crossing = self._step(kin, tau, remaining, last=k == MAX_SEGMENTS - 1)
            if not crossing:
                self._note(sol.events)
                self._segment(kin, sol.feet, sol.forces, sol.v_plus, tau, remaining)
                return
            h = remaining * self._bisect(kin, sol, tau, remaining, crossing)
            self._before_touchdown(kin, sol, tau, h)
            tau, released = self._impact(tau, remaining - h)
            remaining -= h

    def _step(self, kin, tau, h: float, last: bool):
        """The step of length h and the points that would cross the ground in it.

        Points at the ground that do not approach it are held as contacts at rest
        (``touching``); in the last segment a tick allows, so is every crossing point.
        """
        sol = solve_step(self.robot, kin, self.feet, tau, h, self.mu, period=self.dt)
        crossing = self._crossing(kin, sol, h)
        resting = self._resting(kin, crossing)
        if resting:
            sol = solve_step(self.robot, kin, self.feet, tau, h, self.mu,
                             touching=[POINTS[i] for i in resting], period=self.dt)
            crossing = [i for i in self._crossing(kin, sol, h) if i not in resting]
        if crossing and last:
            sol = solve_step(self.robot, kin, self.feet, tau, h, self.mu,
                             touching=[POINTS[i] for i in crossing + resting],
                             period=self.dt)
            crossing = []
        return sol, crossing

    def _before_touchdown(self, kin, sol, tau, h: float) -> None:
        """Advance to a touch-down h [s] ahead, its contacts decided afresh for that length.

        Shorter than :data:`MIN_SEGMENT`, the state only drifts there at its velocity.
        """
        if h >= MIN_SEGMENT:
            part = solve_step(self.robot, kin, self.feet, tau, h, self.mu, period=self.dt)
            self._note(part.events)
            self._segment(kin, part.feet, part.forces, part.v_plus, tau, h)
        else:  # (the step's contacts, and so its events, are taken)
            self._note(sol.events)
            self.q, self.t, self.feet = self.q + h * self.v, self.t + h, sol.feet

    def _open(self, feet) -> np.ndarray:
        closed = {(f.side, p) for f in feet for p in f.points}
        return np.array([p not in closed for p in POINTS])

    def _crossing(self, kin, sol, h) -> list[int]:
        """Points off the ground that end the step below it.

        Points whose first-order end height ``z + h J_z v+`` clears the ground by
        :data:`CLEARANCE` are not looked at further (the second-order term is below
        h^2 |a| / 2, microns); the others' end heights are computed exactly.
        """
        z, Jz = point_heights(self.robot, kin)
        near = np.flatnonzero(self._open(sol.feet) & (z + h * (Jz @ sol.v_plus) < CLEARANCE))
        if not len(near):
            return []
        z = heights(self.robot, self.data, self.q + h * sol.v_plus, self.world.ground)
        return [k for k in near if z[k] < 0.0]

    def _resting(self, kin, crossing) -> list[int]:
        """Of the crossing points, those at the ground that do not approach it (no impact)."""
        if not crossing:
            return []
        z = heights(self.robot, self.data, self.q, self.world.ground)
        out = []
        for i in crossing:
            J = kin.frames[self.robot.frame_ids[POINTS[i][0]][POINTS[i][1]]][2]
            if z[i] <= TOUCH_TOL and J[2] @ self.v >= -IMPACT_SPEED:
                out.append(i)
        return out

    def _bisect(self, kin, sol, tau, h, crossing) -> float:
        """The fraction of the step at which the first crossing point reaches the ground.

        Bisection on the fraction theta until that point is within
        :data:`~bipedopt.simulate.contact.TOUCH_TOL` above the ground (or theta is known
        to 1e-12).
        """
        lo, hi = 0.0, 1.0
        line = step_velocity_line(self.robot, kin, sol.feet, tau, h, self.mu, self.dt)
        if self._lowest(h, line, crossing, 0.0) <= TOUCH_TOL:
            return 0.0
        while hi - lo > 1e-12:
            mid = 0.5 * (lo + hi)
            z = self._lowest(h, line, crossing, mid)
            if z < 0.0:
                hi = mid
            else:
                lo = mid
                if z <= TOUCH_TOL:
                    break
        return lo

    def _lowest(self, h: float, line, crossing, theta: float) -> float:
        """The lowest crossing point's height [m] after the fraction theta of the step.

        ``line``: (v0, v1), the end velocity v0 + theta v1 of the step's fraction theta
        (:func:`~bipedopt.simulate.contact.step_velocity_line`).
        """
        q = self.q
        if theta > 0.0:
            q = self.q + theta * h * (line[0] + theta * line[1])
        return float(heights(self.robot, self.data, q, self.world.ground)[crossing].min())

    def _impact(self, tau, rest: float = 0.0) -> tuple[np.ndarray, bool]:
        """Close the points that hit the ground and apply the impact (KKT impulse form).

        Returns the torques for the rest of the tick (``rest`` [s] of it are left) and
        whether the impact released a point that was on the ground (a ``liftoff``)
        under the tick's torques, which the controller then answers (:meth:`advance`).

        Its contacts are chosen over the impact and one control period after it under
        the tick's torques ``tau`` (:func:`~bipedopt.simulate.contact.solve_impact`): a
        loaded contact is released only where the impulse's pull exceeds its load.
        Where under them a foot would slide, in the impact or in the rest of the tick
        (:meth:`_slides_after`), the controller answers the touch-down
        (:meth:`_answer`): the tick's torques were planned without the new contact, its
        torques for the state after the impact honour the friction cones of the feet
        it holds, and the contacts are chosen under those.

        A point at the ground that approaches it no faster than
        :data:`~bipedopt.simulate.contact.IMPACT_SPEED` (one that rises, or comes to rest
        on it) is no impact: the next step holds it if its force pushes (``touching`` of
        :func:`~bipedopt.simulate.contact.solve_step`), or the impact of another point
        closes it with that one where the impulses make it approach (:meth:`_impact_map`).
        """
        robot = self.robot
        kin = kinematics(robot, self.data, self.q, self.v, self.world.ground)
        z, Jz = point_heights(robot, kin)
        new = [POINTS[k] for k in np.flatnonzero(self._open(self.feet))
               if z[k] <= TOUCH_TOL and Jz[k] @ self.v < -IMPACT_SPEED]
        if not new:
            return tau, False
        for side, point in new:
            x = kin.frames[robot.frame_ids[side][point]][0][0]
            self.events.append(Event(self.t, "touchdown", side, point))
            if self.tracker.touchdown(side, point, x, self.t):
                self.events.append(Event(self.t, "step", side, point))
        imp, joined = self._impact_map(kin, (z, Jz), new, tau)
        slides = any(f.slide for f in imp.feet) or self._slides_after(kin, imp, tau, rest)
        answer = self._answer(kin, imp) if slides else None
        if answer is not None:
            tau = answer
            imp, joined = self._impact_map(kin, (z, Jz), new, tau)
        self.v, self.feet = imp.v_plus, imp.feet
        self.q = project(robot, self.data, kin, self.feet, self.q)
        wrenches = sole_wrenches(robot, kin, imp.feet, imp.impulses)
        self.events.append(Event(self.t, "impact", impulse={
            f.side: wrenches[f.side] for f in imp.feet}))
        after = {(f.side, p) for f in imp.feet for p in f.points}
        events = [e for e in imp.events if e[0] != "liftoff" or e[1:] not in joined]
        self._note(events + [("touchdown", *p) for p in sorted(joined & after)])
        return tau, answer is None and any(e[0] == "liftoff" for e in events)

    def _slides_after(self, kin, imp, tau, rest: float) -> bool:
        """Whether a foot starts sliding in the rest of the tick after the impact ``imp``.

        The step of length ``rest`` [s] under the tick's torques from the state after
        the impact (``kin``: the terms at the impact). The impact's contacts are chosen over a
        whole control period; the forces over a shorter rest can still leave a cone.
        """
        if rest < MIN_SEGMENT:
            return False
        q = project(self.robot, self.data, kin, imp.feet, self.q)
        after = kinematics(self.robot, self.data, q, imp.v_plus, self.world.ground)
        step = solve_step(self.robot, after, imp.feet, tau, rest, self.mu, period=self.dt)
        return any(kind == "slip" for kind, _, _ in step.events)

    def _answer(self, kin, imp) -> np.ndarray | None:
        """The controller's torques just after the impact ``imp``, or None if its QP fails.

        The controller sees the state of a sticking impact (every foot of ``imp`` held,
        :func:`~bipedopt.simulate.contact.sticking_impact_velocity` at ``kin``): the
        contacts it then holds are chosen under its torques over the impact and the
        period after it (Lambda = i + dt lambda), and stick where Lambda lies in the
        cone. The state of ``imp`` itself, whose landing foot slides under the tick's
        torques, would ask the controller to stop that slide within the tick, which
        the torque limits need not allow. Where the QP fails (no torques within Table
        IV hold the feet, a hard landing), the tick's torques are kept.
        """
        v = sticking_impact_velocity(self.robot, kin, imp.feet)
        feet = [replace(f, slide=0) for f in imp.feet]
        tau, context, solved = self._command(
            kinematics(self.robot, self.data, self.q, v, self.world.ground), v, feet)
        if not solved:
            self.qp_failures += 1
            return None
        self.context = context
        return tau

    def _impact_map(self, kin, heights, new, tau):
        """The impact of the points ``new``, and the open points at the ground that joined it.

        An open point at the ground that the impulses make approach it (the other end of
        a landing sole) joins the impact's candidates, and the map is solved again:
        otherwise it would hit the ground at the same instant, an impact of its own that
        leaves the first point approaching in turn. ``heights``: the points' heights and
        their rows (:func:`~bipedopt.simulate.contact.point_heights` at ``kin``).
        """
        z, Jz = heights
        at_ground = [k for k in np.flatnonzero(self._open(self.feet))
                     if z[k] <= TOUCH_TOL and POINTS[k] not in new]
        candidates = {(f.side, p) for f in self.feet for p in f.points} | set(new)
        joined = set()
        for _ in range(len(POINTS)):
            imp = solve_impact(self.robot, kin, self.feet, self.mu, candidates,
                               step=(tau, self.dt))
            sinking = {POINTS[k] for k in at_ground if POINTS[k] not in joined
                       and Jz[k] @ imp.v_plus < -VELOCITY_TOL}
            if not sinking:
                break
            joined |= sinking
            candidates |= sinking
        return imp, joined

    def _note(self, events) -> None:
        for kind, side, point in events:
            self.events.append(Event(self.t, kind, side, point))
            if kind == "touchdown":  # (coming to rest on the ground, without impact)
                x = self.robot.frame_position(self.q, self.robot.model.frames[
                    self.robot.frame_ids[side][point]].name)[0]
                if self.tracker.touchdown(side, point, x, self.t):
                    self.events.append(Event(self.t, "step", side, point))

    def _segment(self, kin, feet, forces, v_plus, tau, h) -> None:
        """Record one segment and move to its end."""
        ref, error = self.context
        wrenches = sole_wrenches(self.robot, kin, feet, forces)
        sliding = {f.side for f in feet if f.slide}
        row = {"t": self.t, "h": h, "q": self.q, "v": self.v, "a": (v_plus - self.v) / h,
               "tau": np.array(tau, dtype=float), "closed": ~self._open(feet),
               "sliding": [side in sliding for side in SIDES], "step": ref.step,
               "phase_time": ref.time, "q_ref": ref.q, "tracking_error": error,
               "wrench_left": wrenches["left"], "wrench_right": wrenches["right"]}
        rows = self.rows
        for key, value in row.items():
            rows[key].append(value)
        self.q = project(self.robot, self.data, kin, feet, self.q + h * v_plus)
        self.v = v_plus
        self.t += h
        self.feet = feet

    def push(self, push) -> None:
        """An impulse on the trunk at the hip along x, with the contacts held (eq. (3))."""
        robot = self.robot
        kin = kinematics(robot, self.data, self.q, self.v, self.world.ground)
        kick = np.zeros_like(self.v)
        kick[robot.base_v[0]] = push.impulse  # the base x joint moves the hip along x
        kin.v = self.v + np.linalg.solve(kin.M, kick)
        imp = solve_impact(robot, kin, self.feet, self.mu)
        self.v, self.feet = imp.v_plus, imp.feet
        self.events.append(Event(self.t, "push", impulse={"trunk": np.array([push.impulse])}))
        self._note(imp.events)

    # -- falling ------------------------------------------------------------------------

    def fallen(self) -> str:
        """The fall rule that holds now (``""``: none)."""
        robot, q = self.robot, self.q
        if q[1] < HIP_FRACTION * self.plan.hip_height_min:
            return FALL_RULES[0]
        data = self.data
        pin.forwardKinematics(robot.model, data, q)
        oMi = data.oMi
        for jid in self._knees_ankles:
            p = oMi[jid].translation
            if p[2] <= self.world.ground(p[0]):
                return FALL_RULES[1]
        ref, _ = self.context
        pitch = robot.base_v[2]
        if self.context[1] > TRACKING_BOUND or abs(q[pitch] - ref.q[pitch]) > TRACKING_BOUND:
            return FALL_RULES[2]
        if self.t - self.tracker.since > STEP_TIMEOUT * self.plan.T:
            return FALL_RULES[3]
        return ""


def _as_slice(indices):
    """``indices`` as a slice when they are consecutive (a view instead of a copy)."""
    indices = np.asarray(indices)
    if len(indices) and np.array_equal(indices, np.arange(indices[0], indices[0] + len(indices))):
        return slice(int(indices[0]), int(indices[0]) + len(indices))
    return indices


def _controller(controller, robot, dt: float):
    if controller == "qp":
        return QPController(robot, dt=dt)
    if controller == "open-loop":
        return OpenLoopController()
    if callable(controller) and hasattr(controller, "name"):
        return controller
    raise ChoiceError("controller", controller, CONTROLLERS)


def _check_inputs(sol, steps, dt) -> None:
    from bipedopt.solution import GaitSolution

    if not isinstance(sol, GaitSolution):
        raise ParameterError("sol", type(sol).__name__, "a GaitSolution (bipedopt.load_solution)")
    if sol.status == "failed":
        raise SolutionFileError(repr(sol), "the solve failed: it has no gait to walk",
                                "simulate an optimal (certified) solution")
    if sol.motion is None:
        sol._motion()  # raises SolutionFileError with the fix
    if not (isinstance(steps, int) and not isinstance(steps, bool) and steps >= 1):
        raise ParameterError("steps", steps, "an integer >= 1")
    if not (isinstance(dt, int | float) and math.isfinite(dt) and 0 < dt <= 0.01):
        raise ParameterError("dt", dt, "in (0, 0.01] s", "The controller runs at 1/dt.")


def simulate(sol, steps: int = 20, dt: float = 1e-3, controller="qp",
             disturbances=()) -> Simulation:
    """Walk ``steps`` steps of a gait in forward simulation under a controller.

    Args:
        sol: an optimal (or infeasible: its torques exceed the limits) :class:`GaitSolution`.
        steps: steps to walk (each ends with a touch-down of the swing foot). The walk
            ends when they are walked, or when the robot falls (:data:`FALL_RULES`; the
            last of them, no step for :data:`STEP_TIMEOUT` step durations, bounds its
            time: a robot slower than the plan walks on while it steps).
        dt: control period and time step [s] (semi-implicit Euler, module
            :mod:`bipedopt.simulate.contact`).
        controller: ``"qp"`` (:class:`~bipedopt.simulate.controller.QPController`),
            ``"open-loop"`` (the planned torques) or a controller object: a ``name`` and
            ``__call__(q, v, reference, contacts, kin)`` returning a
            :class:`~bipedopt.simulate.controller.Command`, as those two.
        disturbances: :mod:`bipedopt.simulate.disturbances` objects (push, mass scale,
            sensor noise, ground step).

    Returns:
        The :class:`Simulation`.

    Raises:
        ParameterError: a bad argument. SolutionFileError: a solution without a gait.
        ChoiceError: an unknown controller.

    Warns:
        UserWarning: a push that was not applied because the walk ended on its feet
            before its time, or a ground step beyond the farthest footprint's toe (a walk
            that fell ends there: what it did not reach does not count).
    """
    _check_inputs(sol, steps, dt)
    start = _time.perf_counter()
    plan = PlannedGait(sol)
    world = apply_disturbances(sol.robot, disturbances)
    walk = _Walk(sol, plan, _controller(controller, sol.robot, float(dt)), float(dt), world)
    # (the walk ends walked or fallen: the last fall rule, no step for STEP_TIMEOUT step
    # durations, bounds it; a robot slower than the plan walks on as long as it steps)
    while walk.tracker.step < steps:
        world.before_tick(walk)
        walk.tick()
        reason = walk.fallen()
        if reason:
            walk.fell_reason = reason
            break
    if not walk.fell_reason:
        walked = f"the walk of {steps} step{'' if steps == 1 else 's'}"
        for push in world.pushes:  # (a push later than a walk that ended on its feet)
            warnings.warn(f"{push} was not applied: {walked} ended at {walk.t:.3f} s (ask "
                          "for more steps, or push earlier)", UserWarning, stacklevel=2)
        reach = max(walk.tracker.origins) + sol.robot.foot.toe  # (the farthest toe stood on)
        for ground in (g for g in world.steps if g.x > reach):
            warnings.warn(f"{ground} was not reached: {walked} stood on the ground up to x "
                          f"= {reach:.3f} m (ask for more steps, or move it nearer)",
                          UserWarning, stacklevel=2)
    return _result(sol, walk, steps, _time.perf_counter() - start)


def _result(sol, walk: _Walk, steps: int, wall: float) -> Simulation:
    rows = walk.rows
    arrays = {k: np.array(v) for k, v in rows.items()}
    robot = sol.robot
    tau, v = arrays["tau"], arrays["v"]
    act = robot.actuated_v
    limit_use = {"torque": np.abs(tau).max(axis=0) / robot.torque_limit,
                 "power": np.abs(tau * v[:, act]).max(axis=0) / robot.power_limit}
    fell = walk.fell_reason != ""
    return Simulation(
        gait=sol.gait, speed=sol.speed, controller=walk.controller.name, dt=walk.dt,
        steps_requested=steps, **{k: arrays[k] for k in Simulation.ARRAYS},
        wrench={s: arrays[f"wrench_{s}"] for s in SIDES}, events=walk.events,
        steps_completed=walk.tracker.step, fell=fell, fell_reason=walk.fell_reason,
        fell_time=walk.t if fell else math.nan, limit_use=limit_use,
        qp_failures=walk.qp_failures, wall_time=wall,
        disturbances=[str(d) for d in walk.world.disturbances], robot=sol.robot)


__all__ = ["FALL_RULES", "Event", "Simulation", "load_simulation", "simulate"]
