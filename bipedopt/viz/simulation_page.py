"""Seeing a forward simulation: the simulated robot and the plan's ghost, live or as a page.

The simulated robot is drawn as a gait is (:class:`~bipedopt.viz.meshcat_player.MeshcatPlayer`:
ground, centre-of-pressure markers, reaction forces from the recorded sole wrenches).
Beside it, one robot's width and :data:`GHOST_GAP` behind (+y, away from the camera;
0.3 m for the Hydroid), a translucent violet ghost shows the plan at the same phase: the
reference the controller tracked at that instant (``Simulation.q_ref``: the planned step
the walk is in, at the phase variable, on the walk's footprints), so where the two poses
differ the ghost shows.
Events are marked: a touch-down by a dark dot where the point landed (kept: the
footprints), a push by an orange bar into the hip, :data:`PUSH_SCALE` long per N.s, for
:data:`PUSH_SHOWN` seconds.

Frame k of an animation shows the record holding walk time ``k rate / fps`` (records are
control ticks, 1 ms by default: a frame is at most one tick from its time); the last frame
is the walk's end.

Example::

    sim = bipedopt.simulate(sol, steps=4)
    player = sim.play()        # meshcat on 127.0.0.1; prints the URL
    player.close()
    sim.to_html("sim.html")    # a self-contained page
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from bipedopt.exceptions import ParameterError
from bipedopt.robot.biped import SIDES
from bipedopt.viz.meshcat_player import (
    HIDDEN,
    ROOT,
    MeshcatPlayer,
    SideCamera,
    _check_aspect,
    _colour,
    _force_transform,
    _translation,
    write_page,
)
from bipedopt.viz.trajectory import WalkTrajectory, _check_positive, robot_of

GHOST = f"{ROOT}/plan"
"""Meshcat path of the ghost robot."""
GHOST_RGBA = (0.55, 0.30, 0.85, 0.35)
"""The ghost's colour and opacity: violet, neither a leg's nor the trunk's colour."""
GHOST_GAP = 0.06
"""[m] between the simulated robot and the ghost behind it (:func:`ghost_offset`)."""
TOUCHDOWN_COLOUR = (0.15, 0.15, 0.15)
PUSH_COLOUR = (0.95, 0.55, 0.10)
PUSH_SCALE = 0.05
"""[m per N.s] length of a push's bar."""
PUSH_SHOWN = 0.3
"""[s] of walk time a push's bar stays shown."""
FOOTPRINT = 0.01
"""[m] a touch-down this close to a marked one is not marked again (a point coming to
rest repeatedly where it landed)."""
MARKED = ("touchdown", "push")
"""The event kinds drawn in the scene."""


@dataclass(frozen=True)
class Mark:
    """An event drawn in the scene, shown from frame ``first`` until frame ``stop``.

    Attributes:
        kind: ``"touchdown"`` (a dot at ``point``) or ``"push"`` (a bar from ``point``
            along ``vector`` (x, z) [m], ending at the hip).
        time: of the event [s].
        point: world position [m].
        vector: the bar [m] (zero for a dot).
        first: the first frame that shows it.
        stop: the first frame that no longer does (None: it stays).
    """

    kind: str
    time: float
    point: np.ndarray
    vector: tuple[float, float]
    first: int
    stop: int | None

    def shown(self, frame: int) -> bool:
        """Whether ``frame`` shows the mark."""
        return self.first <= frame and (self.stop is None or frame < self.stop)

    def pose(self) -> tuple[np.ndarray, list[float]]:
        """Its node's pose (4 x 4) and scale when shown."""
        if self.kind == "push":
            return _force_transform(self.point, self.vector)
        return _translation(self.point), [1.0, 1.0, 1.0]


@dataclass
class SimulationFrames:
    """Frames of a simulated walk, uniformly spaced in walk time, with the plan's ghost.

    Attributes:
        t: walk time of each frame (M,) [s].
        q: simulated Pinocchio coordinates (M x nq).
        q_paper: the same in the paper's coordinates.
        q_plan: the plan at the same phase (M x nq): the ghost.
        foot_wrench: side -> (M x 3) ``(f_x, f_z, m_y)`` at the sole frame, world axes.
        robot: the :class:`~bipedopt.Biped`.
        marks: the events drawn (:class:`Mark`).
        title: the page's caption.
    """

    t: np.ndarray
    q: np.ndarray
    q_paper: np.ndarray
    q_plan: np.ndarray
    foot_wrench: dict[str, np.ndarray]
    robot: object
    marks: list[Mark] = field(default_factory=list)
    title: str = ""

    centre_of_pressure = WalkTrajectory.centre_of_pressure


def ghost_offset(robot) -> float:
    """[m] how far behind the robot (+y) its ghost stands: its width plus :data:`GHOST_GAP`.

    The width is twice the largest |y| of the visuals' bounding-box corners; the legs
    move in the x-z plane, so one configuration (the neutral one) gives it.
    """
    model, data = robot.model, robot.model.createData()
    gdata = robot.visual_model.createData()
    pin.forwardKinematics(model, data, pin.neutral(model))
    pin.updateGeometryPlacements(model, data, robot.visual_model, gdata)
    half = 0.0
    for g, placement in zip(robot.visual_model.geometryObjects, gdata.oMg, strict=True):
        g.geometry.computeLocalAABB()
        lo = np.asarray(g.geometry.aabb_local.min_) * g.meshScale
        hi = np.asarray(g.geometry.aabb_local.max_) * g.meshScale
        for corner in np.array(np.meshgrid(*zip(lo, hi, strict=True))).T.reshape(-1, 3):
            half = max(half, abs(float(placement.act(corner)[1])))
    return 2.0 * half + GHOST_GAP


def simulation_frames(sim, fps: float = 30.0, rate: float = 1.0, robot=None
                      ) -> SimulationFrames:
    """The frames of ``sim`` for playback at ``fps``, ``rate`` times real time.

    Args:
        sim: a :class:`~bipedopt.simulate.Simulation`.
        fps: frames per second of wall-clock playback.
        rate: playback speed (frames are ``rate / fps`` seconds of walk apart).
        robot: the robot to draw (default: the simulation's).

    Raises:
        ParameterError: ``fps`` or ``rate`` is invalid, or the simulation has no records.
    """
    fps, rate = _check_positive("fps", fps), _check_positive("rate", rate)
    if len(sim.t) == 0:
        raise ParameterError("sim", "no records", "a simulation of at least one tick")
    robot = robot if robot is not None else robot_of(sim)
    dt = rate / fps
    t = np.arange(int(math.floor(sim.duration / dt + 1e-9)) + 1) * dt
    if t[-1] < sim.duration:  # the last frame at the end (its events shown)
        t = np.append(t, sim.duration)
    # the record starting at a frame's time holds it, to the clock's rounding (records
    # are at least a microsecond long)
    rows = np.clip(np.searchsorted(sim.t, t + 1e-9, side="right") - 1, 0, len(sim.t) - 1)
    q = np.asarray(sim.q)[rows]
    return SimulationFrames(
        t=t, q=q, q_paper=q @ robot.model_to_paper.T, q_plan=np.asarray(sim.q_ref)[rows],
        foot_wrench={s: np.asarray(sim.wrench[s])[rows] for s in SIDES}, robot=robot,
        marks=event_marks(sim, robot, dt), title=title(sim))


def _state_at(sim, time: float) -> np.ndarray:
    """The simulated q at ``time`` [s]: a segment's start, or the end of the last one."""
    i = int(np.searchsorted(sim.t, time, side="left"))
    if i < len(sim.t):
        return np.asarray(sim.q[i])
    h = float(sim.h[-1])  # semi-implicit Euler: q + h (v + h a)
    return np.asarray(sim.q[-1]) + h * (np.asarray(sim.v[-1]) + h * np.asarray(sim.a[-1]))


def event_marks(sim, robot, dt: float) -> list[Mark]:
    """The touch-downs and pushes of ``sim`` as :class:`Mark` objects, frames ``dt`` apart."""
    model, data = robot.model, robot.model.createData()
    marks = []
    for event in sim.events:
        if event.kind not in MARKED:
            continue
        first = int(math.ceil(event.time / dt - 1e-9))
        pin.framesForwardKinematics(model, data, _state_at(sim, event.time))
        if event.kind == "touchdown":
            frame = robot.frame_ids.get(event.side, {}).get(event.point)
            if frame is None:
                continue
            point = data.oMf[frame].translation.copy()
            if not any(m.kind == "touchdown" and np.linalg.norm(m.point - point) < FOOTPRINT
                       for m in marks):
                marks.append(Mark("touchdown", event.time, point, (0.0, 0.0), first, None))
        else:
            hip = data.oMi[robot.base_joint_ids[2]].translation.copy()
            length = PUSH_SCALE * float(event.impulse["trunk"][0])
            start = hip - np.array([length, 0.0, 0.0])
            marks.append(Mark("push", event.time, start, (length, 0.0), first,
                              first + max(1, round(PUSH_SHOWN / dt))))
    return marks


def title(sim) -> str:
    """The caption of a simulation's page: gait, controller, outcome, disturbances."""
    outcome = (f"fell at {sim.fell_time:.3f} s ({sim.fell_reason})" if sim.fell
               else "walking")
    text = (f"{sim.gait}, v = {sim.speed:.2f} m/s, {sim.controller} controller: "
            f"{sim.steps_completed}/{sim.steps_requested} steps, {outcome}")
    if sim.disturbances:
        text += "; " + ", ".join(sim.disturbances)
    return text + " (violet: the plan at the same phase)"


class SimulationPlayer(MeshcatPlayer):
    """The scene of a simulated walk: the robot, the plan's ghost, the events.

    Args:
        robot: a :class:`~bipedopt.Biped` with visual geometry.
        viewer: an existing ``meshcat.Visualizer`` (default: start a server).
        ghost: draw the plan's ghost.
        **kwargs: of :class:`~bipedopt.viz.meshcat_player.MeshcatPlayer` (``forces``,
            ``force_scale``, ``quiet``, ``host``, ``port``).
    """

    def __init__(self, robot, viewer=None, *, ghost: bool = True, **kwargs):
        super().__init__(robot, viewer, **kwargs)
        self.ghost = None
        self.ghost_offset = ghost_offset(robot)  # [m]
        self.marks: list[Mark] = []
        if ghost:
            try:
                self.ghost = self._load_ghost()
            except BaseException:
                self.close()
                raise

    def _load_ghost(self):
        from pinocchio.visualize import MeshcatVisualizer

        ghost = MeshcatVisualizer(self.robot.model, None, self.robot.visual_model)
        ghost.initViewer(viewer=self.viewer)
        ghost.loadViewerModel(rootNodeName=GHOST, visual_color=list(GHOST_RGBA))
        return ghost

    def setup_scene(self, camera: SideCamera, ground_y=None) -> None:
        """The gait's scene, its ground deep enough for the ghost, the ghost placed behind."""
        if ground_y is None:
            ground_y = (-0.3, 0.3 + (self.ghost_offset if self.ghost is not None else 0.0))
        super().setup_scene(camera, ground_y)
        if self.ghost is not None:
            self.viewer[GHOST].set_transform(_translation([0.0, self.ghost_offset, 0.0]))

    def _prepare(self, traj: SimulationFrames):
        points = super()._prepare(traj)
        self.add_marks(traj.marks)
        return points

    def add_marks(self, marks: list[Mark]) -> None:
        """Add the event markers to the scene (shown or hidden by :meth:`mark_scales`).

        A marker's pose is on its node, its scale (shown or hidden) on the child
        ``shown``: a pose set on a node resets its scale, and meshcat's player does not
        rewrite a track's value it thinks unchanged.
        """
        import meshcat.geometry as mg

        self.marks = list(marks)
        for k, mark in enumerate(self.marks):
            node = self.viewer[f"{ROOT}/events/{k}"]
            node.set_transform(mark.pose()[0])
            if mark.kind == "push":
                bar = node["shown/bar"]
                bar.set_object(mg.Cylinder(1.0, 0.012),
                               mg.MeshLambertMaterial(color=_colour(PUSH_COLOUR)))
                bar.set_transform(_translation([0.0, 0.5, 0.0]))  # from 0 to 1 along y
            else:
                node["shown"].set_object(
                    mg.Sphere(0.015), mg.MeshLambertMaterial(color=_colour(TOUCHDOWN_COLOUR)))

    def mark_scales(self, i: int, changes: bool = True) -> list[tuple[str, list[float]]]:
        """(node, scale) of the marks at frame i: those that change there (all at frame 0).

        ``changes=False``: every mark (an animation keys each mark at every frame, as the
        contact markers: meshcat's player misplays tracks keyed only where they change).
        """
        out = []
        for k, mark in enumerate(self.marks):
            now = mark.shown(i)
            if not changes or i == 0 or now != mark.shown(i - 1):
                out.append((f"{ROOT}/events/{k}/shown",
                            mark.pose()[1] if now else [HIDDEN] * 3))
        return out

    def show_frame(self, traj: SimulationFrames, i: int, points) -> None:
        """Show frame i live: the robot, its contacts, the ghost, the marks that change."""
        super().show_frame(traj, i, points)
        if self.ghost is not None:
            self.ghost.display(traj.q_plan[i])
        for path, scale in self.mark_scales(i):
            self.viewer[path].set_property("scale", scale)

    def animate_frame(self, frame, traj: SimulationFrames, i: int, points) -> None:
        """Key frame i: the robot and its contacts, the ghost, the marks."""
        super().animate_frame(frame, traj, i, points)
        if self.ghost is not None:
            for name, T, scale in self.visual_poses(traj.q_plan[i], self.ghost):
                frame[name].set_transform(T)
                if not np.allclose(scale, 1.0):
                    frame[name].set_property("scale", "vector3", scale.tolist())
        for path, scale in self.mark_scales(i, changes=False):
            frame[path].set_property("scale", "vector3", list(scale))

    def static_html(self, traj: SimulationFrames, fps: float = 30.0, **kwargs) -> str:
        """The page of ``traj`` (see :meth:`MeshcatPlayer.static_html`), the ghost included."""
        if self.ghost is not None:
            self.ghost.display(traj.q_plan[0])
        return super().static_html(traj, fps, **kwargs)


def play_simulation(sim, rate: float = 1.0, *, fps: float = 30.0, viewer=None,
                    ghost: bool = True, forces: bool = True, open: bool = False,
                    host: str = "127.0.0.1", port: int | None = None, robot=None
                    ) -> SimulationPlayer:
    """Play a simulated walk in meshcat (live server on localhost), the plan as a ghost.

    Prints the viewer's URL, streams the walk in real time (``rate`` < 1: slow motion)
    and leaves it loaded as an animation to replay from the viewer. An interrupt
    (Ctrl-C) while it streams stops the server it started.

    Args:
        sim: a :class:`~bipedopt.simulate.Simulation`.
        rate: playback speed (1 = real time).
        fps: frames per second.
        viewer: an existing ``meshcat.Visualizer`` (default: start a server).
        ghost: draw the plan at the same phase as a translucent ghost.
        forces: draw the ground reaction forces.
        open: open the URL in the default web browser.
        host: the address a started server listens on (127.0.0.1: this machine only;
            see :class:`~bipedopt.viz.meshcat_player.MeshcatPlayer`).
        port: its web page's port (default: the first free one from 7000).
        robot: the robot to draw (default: the simulation's).

    Returns:
        The :class:`SimulationPlayer`; call ``close()`` to stop a server it started.
    """
    frames = simulation_frames(sim, fps, rate, robot)
    player = SimulationPlayer(frames.robot, viewer, ghost=ghost, forces=forces, quiet=True,
                              host=host, port=port)
    print(f"meshcat viewer: {player.url}", flush=True)
    if open:
        player.viewer.open()
    try:
        player.play(frames, fps)
    except BaseException:
        player.close()
        raise
    return player


def simulation_to_html(sim, path: str | Path, rate: float = 1.0, *, fps: float = 30.0,
                       ghost: bool = True, forces: bool = True, autoplay: bool = True,
                       start_time: float | None = None, aspect: float = 4 / 3,
                       robot=None) -> Path:
    """Write a self-contained HTML page that plays a simulated walk beside the plan's ghost.

    The page needs no server and no network; ``page.html#t=0.4`` opens it paused at 0.4 s
    of animation.

    Args:
        sim: a :class:`~bipedopt.simulate.Simulation`.
        path: the ``.html`` file to write (parent directories are created).
        rate: playback speed (1 = real time).
        fps: frames per second.
        ghost: draw the plan at the same phase as a translucent ghost.
        forces: draw the ground reaction forces.
        autoplay: start playing on load (else paused at the first frame).
        start_time: open paused at this animation time [s].
        aspect: width / height of the window the camera is framed for.
        robot: the robot to draw (default: the simulation's).

    Returns:
        The path written.
    """
    aspect = _check_aspect(aspect)
    frames = simulation_frames(sim, fps, rate, robot)
    with SimulationPlayer(frames.robot, ghost=ghost, forces=forces, quiet=True) as player:
        player.setup_scene(SideCamera.for_walk(frames, aspect))
        html = player.static_html(frames, fps, autoplay=autoplay, start_time=start_time,
                                  title=frames.title)
    return write_page(path, html)


__all__ = ["GHOST_GAP", "GHOST_RGBA", "Mark", "SimulationFrames", "SimulationPlayer",
           "event_marks", "ghost_offset", "play_simulation", "simulation_frames",
           "simulation_to_html", "title"]
