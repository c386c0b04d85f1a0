"""Meshcat playback of a walk: live viewer on localhost and a self-contained HTML page.

The robot is drawn by :class:`pinocchio.visualize.MeshcatVisualizer` from the
:class:`~bipedopt.Biped`'s visual geometry. The scene adds a ground plane, a
marker at each loaded foot's centre of pressure and, optionally, the ground
reaction force as a green bar from that point (length ``force_scale`` [m/N]).
The camera looks at the sagittal (x-z) plane from the robot's right side
(from -y), x forward to the right.

Example::

    player = bipedopt.viz.play(sol, steps=4)   # prints the URL; keeps the server
    player.close()                             # stops the server it started
    bipedopt.viz.to_html(sol, "walk.html")     # open walk.html#t=0.5 to start paused
"""

from __future__ import annotations

import contextlib
import io
import math
import sys
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from bipedopt.exceptions import BipedOptError, ParameterError
from bipedopt.robot.biped import SIDES
from bipedopt.viz.trajectory import X_INDEX, Z_INDEX, WalkTrajectory, walk

BACKGROUND = (1.0, 1.0, 1.0)
GROUND_COLOUR = (0.93, 0.87, 0.70)  # sand: neither grey nor a leg colour
CONTACT_COLOUR = (0.10, 0.70, 0.25)
FORCE_COLOUR = (0.10, 0.70, 0.25)
HIDDEN = 1e-4  # scale of an object that is hidden (unloaded foot)
ROOT = "bipedopt"
"""Meshcat path of the scene's own objects (ground, markers, forces)."""

_SEEK_SCRIPT = """
// bipedopt: once meshcat has handled the page's %(n)d commands (they arrive through
// asynchronous fetch() calls), open paused at an animation time if the URL says
// page.html#t=SECONDS (or the page was written with a start time).
(function () {
  var expected = %(n)d, handled = 0;
  var match = /[#?&]t=([0-9.eE+-]+)/.exec(window.location.hash + "&" + window.location.search);
  var t0 = match ? parseFloat(match[1]) : %(t0)s;
  var handle = viewer.handle_command_bytearray.bind(viewer);
  viewer.handle_command_bytearray = function (bytes) {
    handle(bytes);
    handled += 1;
    if (handled === expected) {
      if (t0 !== null && isFinite(t0) && viewer.animator.actions.length > 0) {
        viewer.animator.play();
        viewer.animator.pause();
        viewer.animator.seek(t0);
        viewer.animator.display_progress(t0);
      }
      document.body.setAttribute("data-bipedopt-ready", "true");
    }
  };
})();
"""
_VIEWER_LINE = 'var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));'



@dataclass(frozen=True)
class SideCamera:
    """The side view :meth:`MeshcatPlayer.setup_scene` sets up (meshcat's perspective camera).

    Attributes:
        centre: world point [m] shown at the centre of the view (the scene is shifted
            so that this point is meshcat's orbit target, the origin).
        distance: camera distance towards -y [m].
        height: camera height above the centre [m].
        fov: vertical field of view [deg].
    """

    centre: tuple[float, float, float]
    distance: float
    height: float
    fov: float = 75.0

    @classmethod
    def for_range(cls, x_range: tuple[float, float], aspect: float = 4 / 3,
                  hip_height: float = 0.85, near: float = 0.0) -> SideCamera:
        """A view of ``x_range`` (plus 0.3 m each side) and of 2.1 hip heights [m].

        Args:
            x_range: smallest and largest x to show [m].
            aspect: width / height of the view.
            hip_height: the robot's hip height [m]; the view spans -0.25 to 1.85 times it
                (feet to above the trunk, for human-like proportions).
            near: how far the robot reaches towards the camera (-y) [m]; the view is
                framed on the plane y = -near.
        """
        x0, x1 = float(x_range[0]) - 0.3, float(x_range[1]) + 0.3
        shown_height = 2.1 * hip_height
        tan = math.tan(math.radians(cls.fov) / 2)
        distance = max(shown_height / 2, (x1 - x0) / (2 * aspect)) / tan + max(near, 0.0)
        return cls(((x0 + x1) / 2, 0.0, 0.8 * hip_height), distance, 0.08)

    @classmethod
    def for_walk(cls, traj: WalkTrajectory, aspect: float = 4 / 3) -> SideCamera:
        """The view :class:`MeshcatPlayer` uses for ``traj``: the hip's path +- 0.4 m."""
        hip_x = traj.q_paper[:, X_INDEX]
        hip_z = float(traj.q_paper[:, Z_INDEX].max())
        return cls.for_range((float(hip_x.min()) - 0.4, float(hip_x.max()) + 0.4), aspect,
                             hip_z if hip_z > 0 else 0.85, _reach_towards_camera(traj))

    def project(self, points, width: int, height: int) -> np.ndarray:
        """Pixel coordinates (u right, v down) of world ``points`` (N x 3) [m]."""
        p = np.atleast_2d(np.asarray(points, dtype=float)) - np.asarray(self.centre)
        eye = np.array([0.0, -self.distance, self.height])
        forward = -eye / np.linalg.norm(eye)
        right = np.cross(forward, [0.0, 0.0, 1.0])
        right /= np.linalg.norm(right)
        up = np.cross(right, forward)
        rel = p - eye
        depth = rel @ forward
        tan = math.tan(math.radians(self.fov) / 2)
        ndc_x = (rel @ right) / (depth * tan * width / height)
        ndc_y = (rel @ up) / (depth * tan)
        return np.column_stack([(ndc_x + 1) / 2 * width, (1 - ndc_y) / 2 * height])


def _reach_towards_camera(traj: WalkTrajectory) -> float:
    """Largest -y [m] of the robot's visual geometry centres in the first frame."""
    robot = traj.robot
    if robot.visual_model is None or robot.visual_model.ngeoms == 0:
        return 0.0
    data, gdata = robot.model.createData(), robot.visual_model.createData()
    pin.forwardKinematics(robot.model, data, traj.q[0])
    pin.updateGeometryPlacements(robot.model, data, robot.visual_model, gdata)
    return max(0.0, max(-float(m.translation[1]) for m in gdata.oMg))


class ViewerError(BipedOptError):
    """The meshcat viewer could not be started or used.

    Attributes:
        reason: what went wrong.
    """

    def __init__(self, reason: str, hint: str = ""):
        self.reason = reason
        super().__init__(f"meshcat viewer: {reason}." + (f" {hint}" if hint else ""))


def _started_viewer(meshcat, host: str, port: int | None, quiet: bool):
    """A ``meshcat.Visualizer`` of a server started on ``host``; its process on the window.

    The server's process is kept as ``viewer.window.server_proc``, where meshcat keeps
    the one it starts, so that :meth:`MeshcatPlayer.close` stops it.

    Raises:
        ViewerError: the server could not be started (a port in use, a bad host).
    """
    from bipedopt.viz.meshcat_server import is_loopback, start_server, stop_server

    if not (isinstance(host, str) and host):
        raise ParameterError("host", host, "an address or host name, e.g. '127.0.0.1'")
    if port is not None and not (isinstance(port, int) and not isinstance(port, bool)
                                 and 1 <= port <= 65535):
        raise ParameterError("port", port, "None (the first free one from 7000) or a port "
                             "number in 1..65535")
    if not is_loopback(host):
        warnings.warn(f"the meshcat viewer listens on {host}: anyone who can reach this "
                      "machine can watch it (use host 127.0.0.1 to keep it local)",
                      UserWarning, stacklevel=3)
    try:
        proc, zmq_url, _ = start_server(host, port)
    except (RuntimeError, OSError) as err:
        raise ViewerError(f"cannot start the meshcat server on {host}"
                          + (f" port {port}" if port else "") + f" ({err})",
                          "Is another process holding the port? Choose another with "
                          "--port (or port=).") from err
    try:
        with contextlib.redirect_stdout(io.StringIO() if quiet else sys.stdout):
            viewer = meshcat.Visualizer(zmq_url=zmq_url)
    except BaseException:
        stop_server(proc)
        raise
    viewer.window.server_proc = proc
    return viewer


def _colour(rgb) -> int:
    r, g, b = (int(round(255 * c)) for c in rgb)
    return (r << 16) + (g << 8) + b


def _translation(p) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = p
    return T


def _force_transform(point, force) -> tuple[np.ndarray, list[float]]:
    """Pose and scale of a unit bar along local y that starts at ``point`` along ``force``.

    R = R_y(phi) R_x(90 deg) maps local y to the force direction u in the x-z plane,
    phi = atan2(u_x, u_z).
    """
    fx, fz = float(force[0]), float(force[1])
    phi = math.atan2(fx, fz)
    c, s = math.cos(phi), math.sin(phi)
    Ry = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    Rx = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]])
    T = _translation(point)
    T[:3, :3] = Ry @ Rx
    return T, [1.0, math.hypot(fx, fz), 1.0]


class MeshcatPlayer:
    """A meshcat scene of one biped: robot, ground, contact markers, reaction forces.

    Args:
        robot: a :class:`~bipedopt.Biped` with visual geometry.
        viewer: an existing ``meshcat.Visualizer``; by default a new server is started
            (:mod:`bipedopt.viz.meshcat_server`) and stopped by :meth:`close`.
        forces: draw the ground reaction forces.
        force_scale: length of the force bars per newton [m/N].
        quiet: do not let meshcat print the server's URL.
        host: the address a started server's web page listens on: 127.0.0.1 (this
            machine only) by default; another (``0.0.0.0``: every interface) warns, as
            anyone who reaches it sees the viewer.
        port: the web page's port (default: the first free one from 7000).

    Raises:
        ParameterError: the robot has no visual geometry.
        ViewerError: the meshcat server could not be started.
    """

    def __init__(self, robot, viewer=None, *, forces: bool = True, force_scale: float = 1e-3,
                 quiet: bool = False, host: str = "127.0.0.1", port: int | None = None):
        if robot.visual_model is None or robot.visual_model.ngeoms == 0:
            raise ParameterError("robot.visual_model", None, "a geometry model with visuals",
                                 "Load the URDF with its <visual> tags (Biped.from_urdf with "
                                 "package_dirs pointing at the meshes).")
        with warnings.catch_warnings():  # meshcat 0.3 imports zmq.eventloop.ioloop
            warnings.simplefilter("ignore", DeprecationWarning)
            import meshcat
            from pinocchio.visualize import MeshcatVisualizer

        self.robot = robot
        self.forces = bool(forces)
        self.force_scale = float(force_scale)
        self._own_server = viewer is None
        if viewer is None:
            viewer = _started_viewer(meshcat, host, port, quiet)
        self.viewer = viewer
        self.viz = MeshcatVisualizer(robot.model, None, robot.visual_model)
        self.viz.initViewer(viewer=viewer)
        self.viz.loadViewerModel(rootNodeName=robot.name)
        self._placed = False
        self.camera: SideCamera | None = None

    # -- lifetime ------------------------------------------------------------------------

    @property
    def url(self) -> str:
        """The viewer's web address (http://127.0.0.1:.../static/)."""
        return self.viewer.url()

    def close(self) -> None:
        """Stop the meshcat server if this player started it (idempotent)."""
        window = self.viewer.window
        if self._own_server and getattr(window, "server_proc", None) is not None:
            window.server_proc.kill()
            window.server_proc.wait()
            window.server_proc = None
        if self._own_server:
            window.zmq_socket.close(linger=0)
        self._own_server = False

    @property
    def running(self) -> bool:
        """True while the server this player started is alive."""
        proc = getattr(self.viewer.window, "server_proc", None)
        return proc is not None and proc.poll() is None

    def __enter__(self) -> MeshcatPlayer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- scene ---------------------------------------------------------------------------

    def setup_scene(self, camera: SideCamera, ground_y: tuple[float, float] = (-0.3, 0.3)
                    ) -> None:
        """White background, ground plane, the side ``camera``, contact markers, forces.

        ``ground_y``: the ground plane's extent across the walking plane [m].
        """
        import meshcat.geometry as mg

        v = self.viewer
        self.camera = camera
        v["/Background"].set_property("top_color", list(BACKGROUND))
        v["/Background"].set_property("bottom_color", list(BACKGROUND))
        v["/Grid"].set_property("visible", False)
        v["/Axes"].set_property("visible", False)
        half_width = camera.distance * math.tan(math.radians(camera.fov) / 2) * 2.5
        v[f"{ROOT}/ground"].set_object(
            mg.Box([2 * half_width, ground_y[1] - ground_y[0], 0.02]),
            mg.MeshLambertMaterial(color=_colour(GROUND_COLOUR)))
        v[f"{ROOT}/ground"].set_transform(
            _translation([camera.centre[0], (ground_y[0] + ground_y[1]) / 2, -0.01]))
        # meshcat's orbit camera always looks at the world origin: move the scene
        # (robot, ground, markers under /meshcat) so that the view's centre is there.
        # The camera sits at /Cameras/default/rotated/<object>, in three.js axes
        # (x, z, -y): (0, h, D) is D metres towards -y and h metres up.
        v["/meshcat"].set_transform(_translation([-c for c in camera.centre]))
        v["/Cameras/default/rotated/<object>"].set_property(
            "position", [0.0, camera.height, camera.distance])
        for side in SIDES:
            v[f"{ROOT}/contacts/{side}"].set_object(
                mg.Sphere(0.025), mg.MeshLambertMaterial(color=_colour(CONTACT_COLOUR)))
            if self.forces:
                bar = v[f"{ROOT}/forces/{side}/bar"]
                bar.set_object(mg.Cylinder(1.0, 0.008),
                               mg.MeshLambertMaterial(color=_colour(FORCE_COLOUR)))
                bar.set_transform(_translation([0.0, 0.5, 0.0]))  # from 0 to 1 along y
        self._placed = True

    def visual_poses(self, q, viz=None) -> list[tuple[str, np.ndarray, np.ndarray]]:
        """(meshcat node, pose 4 x 4 in its parent, mesh scale) of each visual at ``q``.

        ``viz``: the visualizer whose nodes are posed (default: the robot's, whose poses
        are in the world).
        """
        viz = viz or self.viz
        pin.forwardKinematics(viz.model, viz.data, q)
        pin.updateGeometryPlacements(viz.model, viz.data, viz.visual_model, viz.visual_data)
        out = []
        for k, g in enumerate(viz.visual_model.geometryObjects):
            name = viz.getViewerNodeName(g, pin.GeometryType.VISUAL)
            out.append((name, viz.visual_data.oMg[k].homogeneous, np.asarray(g.meshScale)))
        return out

    def _contact_poses(self, point, wrench) -> dict[str, tuple[np.ndarray, list[float]]]:
        """Path -> (pose, scale) of one side's marker and force bar."""
        loaded = np.all(np.isfinite(point))
        p = point if loaded else np.zeros(3)
        marker = (_translation(p), [1.0] * 3 if loaded else [HIDDEN] * 3)
        if not loaded:
            return {"contacts": marker, "forces": (_translation(p), [HIDDEN] * 3)}
        T, scale = _force_transform(p, wrench[:2])
        return {"contacts": marker, "forces": (T, [1.0, scale[1] * self.force_scale, 1.0])}

    def display(self, q, points=None, wrenches=None) -> None:
        """Show configuration ``q`` (Pinocchio) and, per side, a CoP point and wrench."""
        if not self._placed:
            qp = self.robot.to_paper(q)
            x, z = float(qp[X_INDEX]), float(qp[Z_INDEX])
            self.setup_scene(SideCamera.for_range((x - 0.5, x + 0.5), hip_height=z
                                                  if z > 0 else 0.85))
        self.viz.display(np.asarray(q, dtype=float))
        for side in SIDES:
            point = (points or {}).get(side, np.full(3, np.nan))
            wrench = (wrenches or {}).get(side, np.zeros(3))
            for kind, (T, scale) in self._contact_poses(point, wrench).items():
                if kind == "forces" and not self.forces:
                    continue
                node = self.viewer[f"{ROOT}/{kind}/{side}"]
                node.set_transform(T)
                node.set_property("scale", scale)

    # -- trajectories --------------------------------------------------------------------

    def _prepare(self, traj: WalkTrajectory):
        if not self._placed:
            self.setup_scene(SideCamera.for_walk(traj))
        return {s: traj.centre_of_pressure(s) for s in SIDES}

    def play(self, traj: WalkTrajectory, fps: float = 30.0) -> None:
        """Stream the frames of ``traj`` to the viewer at ``fps`` frames per second.

        Afterwards the walk stays loaded as a meshcat animation (paused at its start):
        the viewer's *Animations* panel replays it.
        """
        points = self._prepare(traj)
        dt = 1.0 / fps
        start = time.perf_counter()
        for i in range(len(traj.q)):
            self.show_frame(traj, i, points)
            delay = start + (i + 1) * dt - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
        self.viewer.set_animation(self.animation(traj, fps, points), play=False)

    def animation(self, traj: WalkTrajectory, fps: float = 30.0, points=None):
        """The walk as a ``meshcat.animation.Animation`` (frame i at time i / fps)."""
        from meshcat.animation import Animation

        points = points if points is not None else self._prepare(traj)
        anim = Animation(default_framerate=fps)
        for i in range(len(traj.q)):
            with anim.at_frame(self.viewer, i) as frame:
                self.animate_frame(frame, traj, i, points)
        return anim

    def show_frame(self, traj: WalkTrajectory, i: int, points) -> None:
        """Show frame i of ``traj`` live (``points``: side -> the CoP of every frame)."""
        self.display(traj.q[i], {s: points[s][i] for s in SIDES},
                     {s: traj.foot_wrench[s][i] for s in SIDES})

    def animate_frame(self, frame, traj: WalkTrajectory, i: int, points) -> None:
        """Key frame i of ``traj`` into an animation ``frame`` (robot, contacts, forces)."""
        for name, T, scale in self.visual_poses(traj.q[i]):
            frame[name].set_transform(T)
            if not np.allclose(scale, 1.0):
                frame[name].set_property("scale", "vector3", scale.tolist())
        for side in SIDES:
            poses = self._contact_poses(points[side][i], traj.foot_wrench[side][i])
            for kind, (T, scale) in poses.items():
                if kind == "forces" and not self.forces:
                    continue
                node = frame[f"{ROOT}/{kind}/{side}"]
                node.set_transform(T)
                node.set_property("scale", "vector3", scale)

    def static_html(self, traj: WalkTrajectory, fps: float = 30.0, *, autoplay: bool = True,
                    start_time: float | None = None, title: str = "") -> str:
        """A self-contained HTML page that plays ``traj`` with no server and no network.

        Args:
            traj: the frames.
            fps: frames per second.
            autoplay: start playing (looping) on load.
            start_time: open paused at this animation time [s] instead; the page's URL
                fragment ``#t=SECONDS`` does the same for any page.
            title: caption shown at the bottom left (e.g. gait, speed, cost).
        """
        self.viz.display(traj.q[0])
        self.viewer.set_animation(self.animation(traj, fps), play=autoplay, repetitions=100000)
        html = self.viewer.static_html()
        t0 = "null" if start_time is None else repr(float(start_time))
        seek = _SEEK_SCRIPT % {"n": html.count('fetch("data:'), "t0": t0}
        # Run the seek hook right after the viewer is created, before any command
        # is fetched; fall back to the end of the page for other meshcat versions.
        at = html.find(_VIEWER_LINE)
        if at >= 0:
            at += len(_VIEWER_LINE)
            html = html[:at] + seek + html[at:]
        caption = ""
        if title:
            caption = ('<div style="position:fixed;left:8px;bottom:6px;font:14px sans-serif;'
                       f'color:#222">{_escape(title)}</div>\n')
        if at < 0:
            caption += f"<script>{seek}</script>\n"
        cut = html.rfind("</body>")
        return html[:cut] + caption + html[cut:]


def _check_aspect(aspect) -> float:
    if isinstance(aspect, bool) or not isinstance(aspect, int | float) \
            or not math.isfinite(aspect) or aspect <= 0:
        raise ParameterError("aspect", aspect, "a finite number > 0 (width / height)")
    return float(aspect)


def _escape(text: str) -> str:
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


def _title(solution) -> str:
    return (f"{solution.gait}, v = {solution.speed:.2f} m/s, {solution.status}: "
            f"d = {solution.step_length:.3f} m, T = {solution.duration:.3f} s, "
            f"T_DS = {solution.ds_duration:.3f} s, cost (8) = {solution.cost:.1f}")


def play(solution, steps: int = 4, rate: float = 1.0, *, fps: float = 30.0, viewer=None,
         forces: bool = True, open: bool = False, host: str = "127.0.0.1",
         port: int | None = None) -> MeshcatPlayer:
    """Play ``steps`` steps of ``solution`` in meshcat (live server on localhost).

    Prints the viewer's URL, streams the walk in real time (``rate`` < 1: slow
    motion) and leaves it loaded as an animation to replay from the viewer.

    Args:
        solution: a :class:`~bipedopt.GaitSolution`.
        steps: number of steps (legs swap every step).
        rate: playback speed (1 = real time).
        fps: frames per second.
        viewer: an existing ``meshcat.Visualizer`` (default: start a server).
        forces: draw the ground reaction forces.
        open: open the URL in the default web browser.
        host: the address a started server listens on (see :class:`MeshcatPlayer`).
        port: its web page's port (default: the first free one from 7000).

    Returns:
        The :class:`MeshcatPlayer`; call ``close()`` to stop a server it started
        (it also stops when Python exits, or when this process is killed).
    """
    traj = walk(solution, steps, fps, rate)
    player = MeshcatPlayer(traj.robot, viewer, forces=forces, quiet=True, host=host, port=port)
    print(f"meshcat viewer: {player.url}", flush=True)
    if open:
        player.viewer.open()
    try:
        player.play(traj, fps)
    except BaseException:
        player.close()
        raise
    return player


def to_html(solution, path: str | Path, steps: int = 4, rate: float = 1.0, *,
            fps: float = 30.0, forces: bool = True, autoplay: bool = True,
            start_time: float | None = None, aspect: float = 4 / 3) -> Path:
    """Write a self-contained HTML page that plays ``steps`` steps of ``solution``.

    The page (about 1 MB: meshcat's viewer is embedded) needs no server and no
    network. Open ``page.html#t=0.4`` to start paused at 0.4 s of animation.

    Args:
        solution: a :class:`~bipedopt.GaitSolution`.
        path: the ``.html`` file to write (parent directories are created).
        steps: number of steps (legs swap every step).
        rate: playback speed (1 = real time).
        fps: frames per second.
        forces: draw the ground reaction forces.
        autoplay: start playing on load (else paused at the first frame).
        start_time: open paused at this animation time [s].
        aspect: width / height of the window the camera is framed for
            (:meth:`SideCamera.for_walk`).

    Returns:
        The path written.
    """
    traj = walk(solution, steps, fps, rate)
    with MeshcatPlayer(traj.robot, forces=forces, quiet=True) as player:
        player.setup_scene(SideCamera.for_walk(traj, _check_aspect(aspect)))
        html = player.static_html(traj, fps, autoplay=autoplay, start_time=start_time,
                                  title=_title(solution))
    return write_page(path, html)


def write_page(path: str | Path, html: str) -> Path:
    """Write ``html`` to ``path`` (parent directories are created); return the path.

    Raises:
        ParameterError: the file cannot be written.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(html, encoding="utf-8")
    except OSError as err:
        raise ParameterError("path", str(path), "a writable file path", f"({err})") from err
    return path

