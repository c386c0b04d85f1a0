"""Seeing a simulation: the page with the plan's ghost, the live viewer, the figures, the CLI.

The walk drawn is one step of the atlas's flat-foot gait at 0.5 m/s under the QP
controller, pushed forward at 0.2 s (a push mark, touch-downs), simulated, saved and
drawn by ``bipedopt simulate``. The page's content is
read back from its meshcat commands (msgpack in data URLs) and compared with Pinocchio's
kinematics of the recorded arrays; screenshots need headless Chromium.
"""

import base64
import contextlib
import io
import re
import signal
import subprocess
from pathlib import Path
from urllib.parse import urlparse

import matplotlib.image
import numpy as np
import pinocchio as pin
import pytest
import umsgpack
from test_viz import _colour_masks, _port_open, _visual_corners

import bipedopt
from bipedopt.simulate import Push, load_simulation, simulate
from bipedopt.viz import (
    SideCamera,
    SimulationPlayer,
    find_chromium,
    play_simulation,
    plot_simulation_torques,
    plot_tracking_error,
    screenshot,
    simulation_frames,
)
from bipedopt.viz.simulation_page import (
    GHOST_RGBA,
    PUSH_SCALE,
    PUSH_SHOWN,
    event_marks,
    ghost_offset,
)

ROOT = Path(__file__).resolve().parents[1]
FLAT_FOOT = ROOT / "bipedopt" / "data" / "atlas" / "flat-foot" / "v0.500.npz"
GHOST_PATH = "/meshcat/bipedopt/plan"
needs_chromium = pytest.mark.skipif(find_chromium() is None,
                                    reason="headless Chromium not installed "
                                    "(apt-get install chromium)")


@pytest.fixture(scope="module")
def flat_foot():
    return bipedopt.load_solution(FLAT_FOOT)


@pytest.fixture(scope="module")
def cli_run(tmp_path_factory):
    """``bipedopt simulate FILE --steps 1 --push 3@0.2 --out F --html P``: exit code,
    output, F and P (one step pushed forward at 0.2 s: about 1 s of computing)."""
    from bipedopt.cli import main

    folder = tmp_path_factory.mktemp("cli")
    out, html = folder / "sim.npz", folder / "pages" / "sim.html"
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        code = main(["simulate", str(FLAT_FOOT), "--steps", "1", "--push", "3@0.2",
                     "--out", str(out), "--html", str(html)])
    return code, printed.getvalue(), out, html


@pytest.fixture(scope="module")
def sim(cli_run):
    """The simulation the CLI saved."""
    return load_simulation(cli_run[2])


@pytest.fixture(scope="module")
def page(cli_run):
    """The simulation's page the CLI wrote, and its meshcat commands."""
    path = cli_run[3]
    return path, _commands(path.read_text(encoding="utf-8"))


def _commands(html: str) -> list[dict]:
    """The meshcat commands of a static page, decoded."""
    data = re.findall(r'fetch\("data:application/octet-binary;base64,([^"]+)"\)', html)
    return [umsgpack.unpackb(base64.b64decode(d)) for d in data]


def _clips(commands) -> dict[str, dict[str, dict[int, list]]]:
    """Path -> track name -> frame -> value of the page's animation."""
    (anim,) = [c for c in commands if c["type"] == "set_animation"]
    return {a["path"]: {t["name"]: {k["time"]: k["value"] for k in t["keys"]}
                        for t in a["clip"]["tracks"]} for a in anim["animations"]}


def _row_at(sim, time: float) -> int:
    """The record holding ``time`` (a linear search, independent of the page's)."""
    rows = [i for i in range(len(sim.t)) if sim.t[i] <= time + 1e-12]
    return rows[-1]


# -- frames and page content -------------------------------------------------------------


def test_frames_show_the_record_holding_each_frame_time(sim):
    frames = simulation_frames(sim, fps=40.0, rate=0.5)
    assert np.allclose(np.diff(frames.t[:-1]), 0.5 / 40.0)
    assert frames.t[-1] == sim.duration and 0 < frames.t[-1] - frames.t[-2] <= 0.5 / 40.0
    for i in range(0, len(frames.t), 5):
        row = _row_at(sim, frames.t[i])
        np.testing.assert_array_equal(frames.q[i], sim.q[row])
        np.testing.assert_array_equal(frames.q_plan[i], sim.q_ref[row])
        np.testing.assert_array_equal(frames.foot_wrench["right"][i], sim.wrench["right"][row])


def test_page_is_self_contained_with_caption(page, sim):
    path, commands = page
    html = path.read_text(encoding="utf-8")
    assert "<script src" not in html and "<link " not in html
    assert f"var expected = {len(commands)}," in html  # the seek hook counts every command
    assert "flat-foot, v = 0.50 m/s, qp controller: 1/1 steps, walking" in html
    assert "push +3 N.s at 0.2 s" in html


def test_ghost_is_the_plan_at_the_same_phase_translucent_behind_the_robot(page, sim):
    """The ghost's visuals are keyed at q_ref of each frame's record, behind the robot."""
    _, commands = page
    robot = sim.robot
    (root,) = [c for c in commands if c["type"] == "set_transform" and c["path"] == GHOST_PATH]
    offset = np.reshape(root["matrix"], (4, 4)).T[:3, 3]
    assert offset[[0, 2]].tolist() == [0.0, 0.0]
    assert offset[1] == pytest.approx(0.3)  # the Hydroid is 0.24 m wide; a 0.06 m gap
    y = _visual_corners(robot, sim.q[0])[:, 1]
    assert y.min() + offset[1] > y.max() + 0.05  # the ghost never meets the robot
    objects = {c["path"]: c["object"] for c in commands if c["type"] == "set_object"
               and c["path"].startswith(f"{GHOST_PATH}/visuals/")}
    names = [g.name for g in robot.visual_model.geometryObjects]
    assert sorted(objects) == sorted(f"{GHOST_PATH}/visuals/{n}" for n in names)
    for obj in objects.values():
        (material,) = obj["materials"]
        assert material["transparent"] and material["opacity"] == pytest.approx(GHOST_RGBA[3])
    clips = _clips(commands)
    data, gdata = robot.model.createData(), robot.visual_model.createData()
    fps = 30.0
    checked = 0
    for frame in (0, 5, 11):
        q_ref = sim.q_ref[_row_at(sim, frame / fps)]
        pin.forwardKinematics(robot.model, data, q_ref)
        pin.updateGeometryPlacements(robot.model, data, robot.visual_model, gdata)
        for name, placement in zip(names, gdata.oMg, strict=True):
            track = clips[f"{GHOST_PATH}/visuals/{name}"][".position"]
            np.testing.assert_allclose(track[frame], placement.translation, atol=1e-12)
            checked += 1
        # the simulated robot is keyed at the simulated q, which differs after the push
        q = sim.q[_row_at(sim, frame / fps)]
        robot_track = clips[f"/meshcat/{robot.name}/visuals/trunk_0"][".position"]
        pin.forwardKinematics(robot.model, data, q)
        pin.updateGeometryPlacements(robot.model, data, robot.visual_model, gdata)
        np.testing.assert_allclose(robot_track[frame], gdata.oMg[names.index("trunk_0")]
                                   .translation, atol=1e-12)
    assert checked == 3 * len(names)


def test_events_are_marked_at_their_frames(page, sim):
    """The push's bar ends at the hip, shown for a while; each footprint from its touch-down."""
    _, commands = page
    clips = _clips(commands)
    transforms = {c["path"]: np.reshape(c["matrix"], (4, 4)).T for c in commands
                  if c["type"] == "set_transform"}
    marks = sorted({p.split("/")[4] for p in clips if p.startswith("/meshcat/bipedopt/events/")},
                   key=int)
    touchdowns = sim.events_of("touchdown")
    assert 2 <= len(marks) <= len(touchdowns) + 1
    robot, fps = sim.robot, 30.0
    (push,) = sim.events_of("push")
    kinds = {}
    for k in marks:
        scale = clips[f"/meshcat/bipedopt/events/{k}/shown"][".scale"]
        shown = [f for f, s in sorted(scale.items()) if min(s) > 1e-3]
        assert shown and shown == list(range(shown[0], shown[-1] + 1))  # one interval
        pose = transforms[f"/meshcat/bipedopt/events/{k}"]
        start = shown[0] / fps
        if f"/meshcat/bipedopt/events/{k}/shown/bar" in {
                c["path"] for c in commands if c["type"] == "set_object"}:
            kinds[k] = "push"
            assert start == pytest.approx(push.time, abs=1 / fps)
            hip = robot.model.createData()
            pin.forwardKinematics(robot.model, hip, sim.q[_row_at(sim, push.time)])
            hip_x = hip.oMi[robot.base_joint_ids[2]].translation
            length = max(s[1] for s in scale.values())
            assert length == pytest.approx(PUSH_SCALE * 3.0)
            np.testing.assert_allclose(pose[:3, 3] + [length, 0, 0], hip_x, atol=2e-3)
            assert len(shown) == min(round(PUSH_SHOWN * fps), max(scale) + 1 - shown[0])
        else:
            kinds[k] = "touchdown"
            assert abs(pose[2, 3]) < 1e-5  # a dot on the ground
            assert any(abs(e.time - start) <= 1 / fps for e in touchdowns)
            assert shown[-1] == max(scale)  # kept to the end
    assert sorted(kinds.values()).count("push") == 1
    # at 100 frames per second of walk the push's bar ends before the walk does
    (bar,) = [m for m in event_marks(sim, robot, 0.01) if m.kind == "push"]
    assert (bar.first, bar.stop) == (20, 20 + round(PUSH_SHOWN / 0.01))
    assert bar.shown(bar.stop - 1) and not bar.shown(bar.stop) and not bar.shown(19)


# -- live viewer -------------------------------------------------------------------------


def test_live_viewer_plays_the_walk_and_closes_its_server(sim, capsys):
    player = play_simulation(sim, rate=4.0)
    try:
        url = player.url
        assert f"meshcat viewer: {url}" in capsys.readouterr().out
        assert urlparse(url).hostname == "127.0.0.1"
        assert player.running and _port_open(url)
        assert player.ghost is not None and len(player.marks) >= 2
        proc = player.viewer.window.server_proc
    finally:
        player.close()
    assert proc.poll() is not None and not player.running


def test_an_interrupt_while_playing_stops_the_server(sim, monkeypatch):
    """Ctrl-C (KeyboardInterrupt) during the streaming: no meshcat server is left."""
    players = []
    show = SimulationPlayer.show_frame

    def interrupted(self, traj, i, points):
        players.append(self)
        if i == 2:
            raise KeyboardInterrupt
        show(self, traj, i, points)

    monkeypatch.setattr(SimulationPlayer, "show_frame", interrupted)
    with pytest.raises(KeyboardInterrupt):
        play_simulation(sim)
    assert players and not players[-1].running


# -- screenshots -------------------------------------------------------------------------


def _violet(png) -> np.ndarray:
    """Pixels of the ghost's violet (red and blue above green), text strips excluded."""
    img = matplotlib.image.imread(png)[..., :3].astype(float)
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    mask = (b - g > 0.12) & (r - g > 0.05) & (b > 0.6)
    mask[:24] = mask[-32:] = False
    return mask


@pytest.mark.slow
@needs_chromium
def test_simulation_page_renders_the_robot_and_its_ghost_in_headless_chromium(sim, tmp_path):
    """The robot's colours where it stands, the violet ghost where the plan stands behind."""
    fps, width, height, frame = 30.0, 800, 600, 9
    frames = simulation_frames(sim, fps)
    camera = SideCamera.for_walk(frames, width / height)
    shots = {}
    for ghost in (True, False):
        path = sim.to_html(tmp_path / f"sim-{ghost}.html", ghost=ghost)
        shots[ghost] = screenshot(f"{path.as_uri()}#t={frame / fps}",
                                  tmp_path / f"sim-{ghost}.png", width=width, height=height)
    masks, _ = _colour_masks(shots[True])
    vv, uu = np.mgrid[0:height, 0:width]

    def inside(corners):
        uv = camera.project(corners, width, height)
        lo, hi = uv.min(axis=0) - 20, uv.max(axis=0) + 20
        return (uu >= lo[0]) & (uu <= hi[0]) & (vv >= lo[1]) & (vv <= hi[1])

    robot_box = inside(_visual_corners(sim.robot, frames.q[frame]))
    for colour in ("blue", "red", "grey"):
        count = int(masks[colour].sum())
        assert count > 300, (colour, count)
        assert masks[colour][robot_box].sum() >= 0.97 * count, colour
    behind = [0, ghost_offset(sim.robot), 0]
    ghost_corners = _visual_corners(sim.robot, frames.q_plan[frame]) + behind
    violet = _violet(shots[True])
    assert violet.sum() > 300
    assert violet[inside(ghost_corners)].sum() >= 0.97 * violet.sum()
    assert _violet(shots[False]).sum() < 0.05 * violet.sum()  # no ghost, no violet


# -- figures -----------------------------------------------------------------------------


def test_plot_tracking_error_has_the_joints_the_max_and_the_bound(sim):
    fig = plot_tracking_error(sim)
    top, bottom = fig.axes
    lines = {ln.get_gid(): ln for ln in top.lines + bottom.lines}
    np.testing.assert_array_equal(lines["max"].get_xdata(), sim.t)
    np.testing.assert_array_equal(lines["max"].get_ydata(), sim.tracking_error)
    assert list(lines["bound"].get_ydata()) == [0.02, 0.02]
    robot = sim.robot
    joints = robot.actuated_joint_names
    errors = []
    for name in joints:
        column = robot.model.joints[robot.model.getJointId(name)].idx_q
        np.testing.assert_allclose(lines[name].get_ydata(), sim.q[:, column] - sim.q_ref[:, column],
                                   atol=0.0)
        errors.append(np.abs(lines[name].get_ydata()))
    # the recorded error is the control tick's (the parts of a tick cut by a touch-down
    # keep its value): equal at the records that start a tick
    ticks = np.abs(sim.t / sim.dt - np.round(sim.t / sim.dt)) < 1e-6
    assert ticks.mean() > 0.95
    np.testing.assert_allclose(np.max(errors, axis=0)[ticks], sim.tracking_error[ticks],
                               atol=1e-15)
    steps = [ln.get_xdata()[0] for ln in top.lines if ln.get_gid() == "step"]
    assert steps == [e.time for e in sim.events_of("step")]
    pushes = [ln.get_xdata()[0] for ln in top.lines if ln.get_gid() == "push"]
    assert pushes == [e.time for e in sim.events_of("push")]
    assert bottom.get_xlabel() == "t [s]"
    assert plot_tracking_error(sim, bound=0.05).axes[0].get_ylim()[1] >= 0.05


def test_plot_simulation_torques_against_table_iv(sim):
    fig = sim.plot_torques()
    assert len(fig.axes) == 3
    robot = sim.robot
    drawn = {}
    for ax, role in zip(fig.axes, ("ankle", "knee", "hip"), strict=True):
        assert ax.get_ylabel() == f"{role} torque [N.m]"
        limits = sorted(float(ln.get_ydata()[0]) for ln in ax.lines if ln.get_gid() == "limit")
        k = robot.actuated_joint_names.index(f"left_{role}")
        assert limits == [-robot.torque_limit[k], robot.torque_limit[k]]
        drawn.update({ln.get_gid(): ln for ln in ax.lines
                      if ln.get_gid() in robot.actuated_joint_names})
    assert [max(ln.get_ydata()[0] for ln in ax.lines if ln.get_gid() == "limit")
            for ax in fig.axes] == [20.0, 10.0, 30.0]  # Table IV: ankle, knee, hip [N.m]
    for k, name in enumerate(robot.actuated_joint_names):
        np.testing.assert_array_equal(drawn[name].get_ydata(), sim.tau[:, k])
        use = np.abs(sim.tau[:, k]).max() / robot.torque_limit[k]
        assert drawn[name].get_label() == f"{name} (use {use:.2f})"
        assert use == pytest.approx(sim.limit_use["torque"][k])


def test_simulation_methods_delegate_to_viz(sim):
    assert len(sim.plot_tracking_error().axes) == 2
    assert len(plot_simulation_torques(sim).axes) == 3


# -- persistence and CLI -----------------------------------------------------------------


def test_a_loaded_simulation_keeps_its_robot_and_draws_the_same_frames(sim, flat_foot):
    """The CLI's saved walk, loaded, draws as the same walk simulated here.

    Two runs of one simulation agree to its repeatability, not bit for bit (ProxSuite's
    solves differ by ~1e-6 N.m between runs; docs/simulation.md): the walk's q to
    1e-9 rad here, where a one-step walk has differed by 2.7e-12; the ghost's too, which
    is the plan at the simulated phase (the hip's position).
    """
    here = simulate(flat_foot, steps=1, disturbances=[Push(3.0, 0.2)])
    assert sim.robot.name == here.robot.name == flat_foot.robot.name
    assert sim.robot.visual_model.ngeoms == here.robot.visual_model.ngeoms > 0
    a, b = simulation_frames(here), simulation_frames(sim)
    np.testing.assert_allclose(a.q, b.q, rtol=0.0, atol=1e-9)
    np.testing.assert_allclose(a.q_plan, b.q_plan, rtol=0.0, atol=1e-9)
    assert [(m.kind, m.first) for m in a.marks] == [(m.kind, m.first) for m in b.marks]


def test_cli_simulate_writes_the_page(cli_run):
    """``--out F --html P``: both files, the outcome printed, the ghost on the page."""
    code, printed, out, html = cli_run
    assert code == 0
    assert "1/1 steps" in printed and f"wrote {html}" in printed and f"wrote {out}" in printed
    commands = _commands(html.read_text(encoding="utf-8"))
    assert any(c["path"] == GHOST_PATH for c in commands)
    assert load_simulation(out).steps_completed == 1


def test_a_page_to_an_unwritable_place_is_a_parameter_error(tmp_path):
    """The page's writer (the gait's and the simulation's) names the path; nothing is written."""
    from bipedopt.exceptions import ParameterError
    from bipedopt.viz.meshcat_player import write_page

    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(ParameterError, match="a writable file path"):
        write_page(blocker / "sim.html", "<html></html>")
    assert blocker.read_text() == ""


@pytest.mark.slow
def test_cli_simulate_play_once_serves_and_stops_the_server(monkeypatch, capsys):
    """``--play --once``: the viewer on 127.0.0.1 plays the walk with its ghost, then stops."""
    from bipedopt.cli import main

    players = []
    close = SimulationPlayer.close

    def recording_close(self):
        players.append((self, self.viewer.window.server_proc))
        close(self)

    monkeypatch.setattr(SimulationPlayer, "close", recording_close)
    assert main(["simulate", str(FLAT_FOOT), "--steps", "1", "--play", "--once"]) == 0
    out = capsys.readouterr().out
    assert re.search(r"meshcat viewer: http://127\.0\.0\.1:\d+/static/", out), out
    ((player, server),) = players
    assert player.ghost is not None and server.poll() is not None  # started, then stopped


@pytest.mark.slow
@pytest.mark.parametrize(("sig", "code"), [(signal.SIGINT, 0), (signal.SIGTERM, 143)])
def test_cli_simulate_play_listens_on_loopback_and_stops_on_a_signal(sig, code):
    """``simulate --play --port P`` serves on 127.0.0.1 only; a signal stops the server."""
    from test_faults_cli import bipedopt_process, free_port, listening, loopback_v4, wait_closed

    if not Path("/proc/net/tcp").exists():
        pytest.skip("no /proc/net/tcp: cannot see which addresses a server listens on")
    port = free_port()
    proc = bipedopt_process("simulate", str(FLAT_FOOT), "--steps", "1", "--play", "--port",
                            str(port), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        lines = []
        while not lines or "serving the animation" not in lines[-1]:
            lines.append(proc.stdout.readline())
            assert lines[-1], "".join(lines) + proc.stderr.read()
        assert f"meshcat viewer: http://127.0.0.1:{port}/static/" in "".join(lines)
        addresses = listening(port)
        assert addresses and all(loopback_v4(a) for a in addresses), addresses
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert proc.returncode == code and "Traceback" not in err, err
    assert wait_closed(port, 2.0), f"port {port} still open after {sig.name}"
