"""bipedopt.viz: multi-step stitching, meshcat (live and static page), the paper's figures.

The solution drawn is the built-in initial guess (tests/solutions.py): a valid,
periodic step, not an optimum. Screenshots need headless Chromium (Debian
``chromium``; ``.ci/run`` installs it).
"""

import socket
from urllib.parse import urlparse

import matplotlib.image
import numpy as np
import pinocchio as pin
import pytest
from matplotlib.figure import Figure
from solutions import guess_solution

from bipedopt.exceptions import ParameterError
from bipedopt.optimize.evaluate import swap_paper
from bipedopt.robot.biped import PAPER_COORDINATES
from bipedopt.viz import (
    MeshcatPlayer,
    SideCamera,
    find_chromium,
    play,
    plot_feet,
    plot_reactions,
    plot_stick,
    plot_torques,
    save_figures,
    screenshot,
    sole_centre_of_pressure,
    to_html,
    walk,
)

needs_chromium = pytest.mark.skipif(find_chromium() is None,
                                    reason="headless Chromium not installed "
                                    "(apt-get install chromium)")
X, Y = PAPER_COORDINATES.index("x"), PAPER_COORDINATES.index("y")


@pytest.fixture(scope="module")
def sol():
    return guess_solution()


# -- stitching ---------------------------------------------------------------------------


def test_walk_is_the_step_swapped_and_shifted_every_step(sol):
    robot = sol.robot
    traj = walk(sol, steps=3, fps=250.0)
    T, d = sol.duration, sol.step_length
    assert traj.t[0] == 0.0 and traj.t[-1] == pytest.approx(3 * T, abs=1e-12)
    assert np.allclose(np.diff(traj.t)[:-1], 1 / 250.0)
    qp_step = sol.q @ robot.model_to_paper.T
    for i in np.linspace(0, len(traj.t) - 2, 40).astype(int):
        k, local = traj.step[i], traj.t[i] - traj.step[i] * T
        ref = np.array([np.interp(local, sol.t, qp_step[:, j]) for j in range(9)])
        for _ in range(k):  # eq. (7) k times, with evaluate.swap_paper's shift of -d
            ref = swap_paper(ref, -d)
        assert np.allclose(traj.q_paper[i], ref, atol=1e-12), (i, k)
        assert np.allclose(traj.q[i], robot.from_paper(ref), atol=1e-12)
    # continuous across the step boundaries: frame-to-frame change bounded by the speeds
    vmax = np.abs(sol.v @ robot.model_to_paper.T).max(axis=0)
    vmax = np.maximum(vmax, swap_paper(vmax))  # odd steps: qf1 moves as qf2 did, ...
    jumps = np.abs(np.diff(traj.q_paper, axis=0)).max(axis=0)
    assert np.all(jumps <= 1.05 * vmax / 250.0 + 1e-9)
    assert traj.q_paper[-1, X] - traj.q_paper[0, X] == pytest.approx(3 * d, abs=1e-9)


def test_walk_swaps_the_foot_wrenches_with_the_legs(sol):
    traj = walk(sol, steps=2, fps=100.0)
    for i in np.flatnonzero(traj.step == 1)[::7]:
        local = traj.t[i] - sol.duration
        for side, other in (("left", "right"), ("right", "left")):
            ref = [np.interp(local, sol.t, sol.foot_wrench[other][:, j]) for j in range(3)]
            assert np.allclose(traj.foot_wrench[side][i], ref)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"steps": 0}, "steps = 0 is invalid"), ({"steps": 1.5}, "steps"),
    ({"fps": -1.0}, "fps = -1.0 is invalid"), ({"rate": float("nan")}, "rate"),
])
def test_walk_rejects_bad_arguments(sol, kwargs, match):
    with pytest.raises(ParameterError, match=match):
        walk(sol, **kwargs)


def test_centre_of_pressure_reproduces_the_wrench(sol):
    traj = walk(sol, steps=1, fps=400.0)
    robot = sol.robot
    supported = np.zeros(len(traj.t), dtype=bool)
    for side in ("left", "right"):
        cop = traj.centre_of_pressure(side)
        for i in np.flatnonzero(np.isfinite(cop[:, 0])):
            fx, fz, my = traj.foot_wrench[side][i]
            r = cop[i] - robot.frame_position(traj.q[i], f"{side}_sole")
            assert cop[i, 2] == 0.0
            assert r[2] * fx - r[0] * fz == pytest.approx(my, abs=1e-9)  # (r x f)_y = m_y
            supported[i] = True
        unloaded = traj.foot_wrench[side][:, 1] <= 1.0
        assert np.all(np.isnan(cop[unloaded]))
    assert supported.all()  # some foot carries the robot at every instant


# -- meshcat -----------------------------------------------------------------------------


def _port_open(url: str) -> bool:
    parts = urlparse(url)
    with socket.socket() as s:
        s.settimeout(1.0)
        return s.connect_ex((parts.hostname, parts.port)) == 0


def test_live_viewer_plays_a_short_walk_and_closes_its_server(sol, capsys):
    player = play(sol, steps=1, rate=2.0)
    try:
        url = player.url
        assert f"meshcat viewer: {url}" in capsys.readouterr().out
        assert urlparse(url).hostname == "127.0.0.1"
        assert player.running and _port_open(url)
        names = {n for n, _, _ in player.visual_poses(sol.q[0])}
        assert {f"{sol.robot.name}/visuals/left_thigh_0", f"{sol.robot.name}/visuals/trunk_0"} \
            <= names
        proc = player.viewer.window.server_proc
    finally:
        player.close()
    assert proc.poll() is not None and not player.running  # the process is gone
    player.close()  # idempotent


def test_player_needs_visual_geometry(sol):
    class NoVisuals:
        visual_model = None

    with pytest.raises(ParameterError, match="visual"):
        MeshcatPlayer(NoVisuals())


def test_static_page_is_self_contained(sol, tmp_path):
    path = to_html(sol, tmp_path / "sub" / "walk.html", steps=2)
    html = path.read_text(encoding="utf-8")
    assert 300_000 < len(html) < 5_000_000
    assert "<script src" not in html and "<link " not in html  # nothing fetched from a server
    assert "new MeshCat.Viewer" in html
    n = html.count('fetch("data:')
    assert n > 10 and f"var expected = {n}," in html  # the seek hook counts the commands
    assert "heel-toe, v = 0.90 m/s" in html


def _visual_corners(robot, q) -> np.ndarray:
    """World corners [m] of the boxes bounding the robot's visuals at ``q`` (Pinocchio)."""
    data, gdata = robot.model.createData(), robot.visual_model.createData()
    pin.forwardKinematics(robot.model, data, q)
    pin.updateGeometryPlacements(robot.model, data, robot.visual_model, gdata)
    corners = []
    for g, m in zip(robot.visual_model.geometryObjects, gdata.oMg, strict=True):
        shape = g.geometry
        shape.computeLocalAABB()  # coal: boxes, cylinders and meshes alike
        lo = np.asarray(shape.aabb_local.min_) * g.meshScale
        hi = np.asarray(shape.aabb_local.max_) * g.meshScale
        for pick in np.array(np.meshgrid([0, 1], [0, 1], [0, 1])).T.reshape(-1, 3):
            corners.append(m.act(np.where(pick, hi, lo)))
    return np.array(corners)


def _colour_masks(png):
    """Pixels of the robot's three colours, shaded; text strips (meshcat's control bar at
    the top, the caption at the bottom) excluded."""
    img = matplotlib.image.imread(png)[..., :3].astype(float)
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    scene = np.zeros(r.shape, dtype=bool)
    scene[24:-32] = True
    return {
        "blue": scene & (b > 0.45) & (b - r > 0.25) & (b - g > 0.12),  # left leg .20 .40 .85
        "red": scene & (r > 0.45) & (r - g > 0.3) & (r - b > 0.3),     # right leg .85 .25 .20
        "grey": scene & (np.abs(r - g) < 0.04) & (np.abs(g - b) < 0.04)  # trunk .55, shaded
        & (r > 0.25) & (r < 0.8),
    }, img


@pytest.mark.slow
@needs_chromium
def test_static_page_renders_the_walking_robot_in_headless_chromium(sol, tmp_path):
    fps, steps, width, height = 30.0, 2, 800, 600
    traj = walk(sol, steps, fps)
    path = to_html(sol, tmp_path / "walk.html", steps=steps, fps=fps)
    camera = SideCamera.for_walk(traj, width / height)
    frames = {"early": 2, "late": len(traj.t) - 3}
    masks, centroids = {}, {}
    for name, i in frames.items():
        png = screenshot(f"{path.as_uri()}#t={i / fps}", tmp_path / f"{name}.png",
                         width=width, height=height)
        m, _ = _colour_masks(png)
        masks[name] = m
        # where the robot must be: its visuals' bounding corners projected, plus a margin
        uv = camera.project(_visual_corners(sol.robot, traj.q[i]), width, height)
        lo, hi = uv.min(axis=0) - 20, uv.max(axis=0) + 20
        vv, uu = np.mgrid[0:height, 0:width]
        inside = (uu >= lo[0]) & (uu <= hi[0]) & (vv >= lo[1]) & (vv <= hi[1])
        for colour in ("blue", "red", "grey"):
            count = int(m[colour].sum())
            assert count > 300, (name, colour, count)
            assert m[colour][inside].sum() >= 0.97 * count, (name, colour, lo, hi)
        robot_px = m["blue"] | m["red"]
        centroids[name] = np.array([uu[robot_px].mean(), vv[robot_px].mean()])
        hip = [traj.q_paper[i, X], 0.0, traj.q_paper[i, Y]]
        assert abs(centroids[name][0] - camera.project([hip], width, height)[0, 0]) < 120
    changed = np.any(masks["early"]["blue"] != masks["late"]["blue"])
    assert changed
    moved = centroids["late"][0] - centroids["early"][0]
    x_early, x_late = (traj.q_paper[i, X] for i in frames.values())
    expected = (camera.project([[x_late, 0, 0.5]], width, height)[0, 0]
                - camera.project([[x_early, 0, 0.5]], width, height)[0, 0])
    assert expected > 100
    assert moved == pytest.approx(expected, rel=0.35)


@pytest.mark.slow
@needs_chromium
def test_live_viewer_shows_the_robot_in_headless_chromium(sol, tmp_path):
    with MeshcatPlayer(sol.robot, quiet=True) as player:
        traj = walk(sol, steps=1, fps=30.0)
        player.play(traj, fps=60.0)
        png = screenshot(player.url, tmp_path / "live.png", budget_ms=3000)
    masks, _ = _colour_masks(png)
    assert masks["blue"].sum() > 300 and masks["red"].sum() > 300 and masks["grey"].sum() > 300


@pytest.mark.slow
@needs_chromium
def test_a_robot_with_mesh_visuals_plays_too(tmp_path):
    """Talos (example-robot-data meshes) reduced to the sagittal plane, its guess step."""
    from bipedopt.optimize.guess import initial_guess
    from bipedopt.optimize.solve import cached_problem, make_solution
    from bipedopt.robot.examples import load_example

    problem = cached_problem(load_example("talos"), "heel-toe", None)
    sol = make_solution(problem, initial_guess(problem, 0.9), 0.9, "failed", "guess",
                        float("nan"), {"iterations": 0}, n=120)
    path = to_html(sol, tmp_path / "talos.html", steps=1)
    assert path.stat().st_size > 2_000_000  # the meshes are embedded
    png = screenshot(f"{path.as_uri()}#t=0.2", tmp_path / "talos.png", budget_ms=8000)
    _, img = _colour_masks(png)
    traj = walk(sol, 1)
    camera = SideCamera.for_walk(traj)
    i = int(round(0.2 * 30))
    uv = camera.project(_visual_corners(sol.robot, traj.q[i]), 800, 600)
    lo, hi = np.clip(uv.min(axis=0), 0, None).astype(int), uv.max(axis=0).astype(int)
    dark = img.max(axis=2) < 0.3  # Talos's black covers; the page is white and sand
    dark[:24] = False
    assert dark[lo[1]:hi[1], lo[0]:hi[0]].sum() > 2000
    assert dark[lo[1]:hi[1], lo[0]:hi[0]].sum() > 0.95 * dark.sum()


# -- figures -----------------------------------------------------------------------------


def test_plot_torques_has_six_torques_and_the_table_iv_limits(sol):
    fig = plot_torques(sol)
    assert isinstance(fig, Figure)
    robot = sol.robot
    axes = fig.axes
    assert len(axes) == 3
    torque_lines = {}
    for ax, role in zip(axes, ("ankle", "knee", "hip"), strict=True):
        assert ax.get_ylabel() == f"{role} torque [N.m]"
        joints = [ln for ln in ax.lines if ln.get_gid() in robot.actuated_joint_names]
        assert sorted(ln.get_gid() for ln in joints) == [f"left_{role}", f"right_{role}"]
        torque_lines.update({ln.get_gid(): ln for ln in joints})
        limits = sorted(float(ln.get_ydata()[0]) for ln in ax.lines if ln.get_gid() == "limit")
        k = robot.actuated_joint_names.index(f"left_{role}")
        assert limits == [-robot.torque_limit[k], robot.torque_limit[k]]
    assert axes[-1].get_xlabel() == "t [s]"
    assert len(torque_lines) == 6
    for k, name in enumerate(robot.actuated_joint_names):
        assert np.array_equal(torque_lines[name].get_ydata(), sol.tau[:, k])
        assert np.array_equal(torque_lines[name].get_xdata(), sol.t)
    drawn = [max(ln.get_ydata()[0] for ln in ax.lines if ln.get_gid() == "limit")
             for ax in axes]
    assert drawn == [20.0, 10.0, 30.0]  # Table IV: ankle, knee, hip [N.m]


def test_plot_stick_draws_each_instant_with_the_stance_foot_on_the_ground(sol):
    count = 7
    fig = plot_stick(sol, count=count)
    (ax,) = fig.axes
    sticks = [ln for ln in ax.lines if str(ln.get_gid()).startswith("stick-")]
    assert len(sticks) == 3 * count
    assert {ln.get_gid() for ln in sticks} == {f"stick-{k}-{p}" for k in range(count)
                                              for p in ("left", "right", "trunk")}
    assert ax.get_xlabel() == "x [m]" and ax.get_ylabel() == "z [m]"
    assert ax.get_aspect() == 1.0
    robot = sol.robot
    by_gid = {ln.get_gid(): np.column_stack([ln.get_xdata(), ln.get_ydata()]) for ln in sticks}
    times = np.linspace(sol.t[0], sol.t[-1], count)
    for k, tk in enumerate(times):
        q = np.array([np.interp(tk, sol.t, sol.q[:, j]) for j in range(9)])
        for side in ("left", "right"):
            pts = by_gid[f"stick-{k}-{side}"]
            assert pts.shape == (6, 2)  # hip, knee, ankle, heel, toe, ankle
            for j, frame in ((3, "heel"), (4, "toe")):
                p = robot.frame_position(q, f"{side}_{frame}")
                assert np.allclose(pts[j], p[[0, 2]], atol=1e-12)
        left = by_gid[f"stick-{k}-left"]
        if sol.phase[np.searchsorted(sol.t, tk, side="right") - 1] == "single support":
            assert np.allclose(left[[3, 4], 1], 0.0, atol=1e-6)  # flat stance foot
    assert sticks[0].get_color() != sticks[1].get_color()


def test_plot_feet_shows_qf1_and_qf2_of_the_paper(sol):
    fig = plot_feet(sol)
    (ax,) = fig.axes
    lines = {ln.get_gid(): ln for ln in ax.lines}
    assert set(lines) == {"qf1", "qf2"}
    qp = np.array([sol.robot.to_paper(q) for q in sol.q])
    assert np.allclose(lines["qf1"].get_ydata(), qp[:, 0], atol=1e-12)
    assert np.allclose(lines["qf2"].get_ydata(), qp[:, 1], atol=1e-12)
    assert ax.get_ylabel() == "foot angle [rad]" and ax.get_xlabel() == "t [s]"
    ss = sol.phase == "single support"
    assert np.allclose(qp[ss, 0], 0.0, atol=1e-9)  # the stance foot is flat in single support


def test_plot_reactions_forces_friction_and_cop(sol):
    fig = plot_reactions(sol)
    robot = sol.robot
    assert len(fig.axes) == 4
    lines = {ln.get_gid(): ln for ax in fig.axes for ln in ax.lines}
    for side in ("left", "right"):
        for q in ("normal", "tangential", "friction", "cop"):
            assert f"{q}-{side}" in lines
        w = sol.foot_wrench[side]
        assert np.array_equal(lines[f"normal-{side}"].get_ydata(), w[:, 1])
        assert np.array_equal(lines[f"tangential-{side}"].get_ydata(), w[:, 0])
        ratio = lines[f"friction-{side}"].get_ydata()
        on = w[:, 1] >= 1.0
        assert np.allclose(ratio[on], np.abs(w[on, 0]) / w[on, 1])
        assert np.all(np.isnan(ratio[~on]))
    assert lines["mu"].get_ydata()[0] == robot.friction
    assert lines["heel"].get_ydata()[0] == -robot.foot.heel
    assert lines["toe"].get_ydata()[0] == robot.foot.toe
    assert [ax.get_ylabel() for ax in fig.axes] == [
        "normal force f_z [N]", "tangential force f_x [N]", "|f_x| / f_z [-]",
        "CoP ahead of ankle [m]"]


def test_sole_cop_matches_the_distribution_qp(sol):
    """The CoP drawn equals the one of bipedopt.dynamics.distribution (an independent code)."""
    dense = sol.sample(300)
    assert np.allclose(dense["t"], sol.t)
    cop = sole_centre_of_pressure(sol)
    compared = 0
    for i, dist in enumerate(dense["distributions"]):
        for side in ("left", "right"):
            ref = dist.cop[side]
            if np.isfinite(ref) and np.isfinite(cop[side][i]):
                assert cop[side][i] == pytest.approx(ref, abs=1e-6), (i, side)
                compared += 1
    assert compared > len(sol.t)


@pytest.mark.slow
def test_save_figures_writes_png_and_svg(sol, tmp_path):
    paths = save_figures(sol, tmp_path / "figs", formats=("png", "svg"))
    assert [p.name for p in paths] == [f"{n}.{f}" for n in ("stick", "feet", "torques",
                                                            "reactions") for f in ("png", "svg")]
    for p in paths:
        head = p.read_bytes()[:8]
        assert head.startswith(b"\x89PNG") if p.suffix == ".png" else b"<?xml" in head
        assert p.stat().st_size > 10_000


def test_gait_solution_methods_delegate_to_viz(sol, tmp_path):
    assert len(sol.plot_stick(count=3).axes[0].lines) >= 9
    assert len(sol.plot_feet().axes) == 1
    assert len(sol.plot_torques().axes) == 3
    assert len(sol.plot_reactions().axes) == 4
    assert sol.to_html(tmp_path / "w.html", steps=1).stat().st_size > 300_000
