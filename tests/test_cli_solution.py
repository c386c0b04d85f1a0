"""The CLI on saved solutions: info, verify, plot, play, and optimize's --out/--html/--figures.

The solution is the built-in initial guess saved to a file (tests/solutions.py), so
no test runs the optimizer; ``optimize`` is tested with ``optimize_gait`` replaced.
"""

import dataclasses
import re
import subprocess
import sys

import numpy as np
import pytest
from solutions import guess_solution

import bipedopt.optimize.strategy
from bipedopt import load_solution
from bipedopt.cli import main
from bipedopt.viz import MeshcatPlayer


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    return guess_solution().save(tmp_path_factory.mktemp("sol") / "guess.npz")


@pytest.fixture(scope="module")
def garbage(tmp_path_factory):
    path = tmp_path_factory.mktemp("bad") / "garbage.npz"
    path.write_bytes(b"this is not a numpy archive\n" * 10)
    return path


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("bipedopt: error: ")
    return lines[0]


# -- info --------------------------------------------------------------------------------


def test_info_summarizes_a_saved_solution(saved, capsys):
    assert main(["info", str(saved)]) == 0
    out = capsys.readouterr().out
    sol = guess_solution()
    assert out.startswith("GaitSolution('heel-toe', v=0.900 m/s, failed")
    assert f"cost (8) {sol.cost:.2f} N^2.m.s" in out
    assert f"step length {sol.step_length:.4f} m" in out
    for k, name in enumerate(sol.robot.actuated_joint_names):
        peak = np.abs(sol.tau[:, k]).max()
        assert re.search(rf"{name}\s+{peak:.2f} / {sol.robot.torque_limit[k]:.1f}", out), name
    assert "smallest margin of the NLP's rows per constraint family" in out
    assert "impact landing" in out


@pytest.mark.parametrize("command", ["info", "verify", "plot", "play"])
def test_unreadable_files_give_one_line_and_exit_1(command, garbage, tmp_path, capsys):
    assert main([command, str(tmp_path / "missing.npz")]) == 1
    assert "missing.npz" in _one_line_error(capsys)
    assert main([command, str(garbage)]) == 1
    assert "garbage.npz" in _one_line_error(capsys)
    assert main([command, str(tmp_path)]) == 1  # a directory
    _one_line_error(capsys)


def test_a_npz_without_metadata_is_rejected(tmp_path, capsys):
    path = tmp_path / "other.npz"
    np.savez(path, a=np.zeros(3))
    assert main(["info", str(path)]) == 1
    assert "saved by GaitSolution.save" in _one_line_error(capsys)


# -- verify ------------------------------------------------------------------------------


@pytest.mark.slow
def test_verify_prints_the_report_and_exits_3_when_a_check_fails(saved, capsys):
    from bipedopt.constraints import FAMILIES

    assert main(["verify", str(saved), "--samples", "200"]) == 3  # the guess is no optimum
    out = capsys.readouterr().out
    assert "verification on 200 samples: FAILED" in out
    for family in (f.name for f in FAMILIES if f.check is not None):
        assert re.search(rf"(ok  |FAIL) {family} ", out), family


def test_verify_of_a_motion_that_does_not_fit_its_gait_is_one_line(saved, tmp_path, capsys):
    sol = load_solution(saved)
    motion = dataclasses.replace(sol.motion, params=(sol.motion.params[0][:, :-1],
                                                     *sol.motion.params[1:]))
    path = dataclasses.replace(sol, motion=motion).save(tmp_path / "truncated.npz")
    assert main(["verify", str(path)]) == 1
    assert "splines have shape" in _one_line_error(capsys)


def test_a_solution_saved_before_the_closure_lifting_still_fits(saved, tmp_path):
    """Decision vectors of NLPs with the closed chain in closed form lack the ``.dependent``
    blocks: they are inserted when the solution's problem is looked up, the other entries
    kept as they are."""
    from bipedopt.optimize.cache import problem_of

    sol = load_solution(saved)
    problem, x = problem_of(sol)
    keep = np.ones(problem.nx, dtype=bool)
    for b in problem.blocks:
        if b.name.endswith(".dependent"):
            keep[b.slice] = False
    assert 0 < (~keep).sum() < problem.nx
    old = dataclasses.replace(sol, x=x[keep])
    back = load_solution(old.save(tmp_path / "before.npz"))
    np.testing.assert_allclose(problem_of(back)[1], x, rtol=0, atol=1e-12)


# -- plot --------------------------------------------------------------------------------


@pytest.mark.slow
def test_plot_writes_the_four_figures(saved, tmp_path, capsys):
    out_dir = tmp_path / "figs"
    assert main(["plot", str(saved), "--figures", str(out_dir), "--format", "png,svg"]) == 0
    names = sorted(p.name for p in out_dir.iterdir())
    assert names == sorted(f"{n}.{f}" for n in ("stick", "feet", "torques", "reactions")
                           for f in ("png", "svg"))
    assert capsys.readouterr().out.count("wrote ") == 8


def test_plot_into_an_uncreatable_directory_is_one_line(saved, tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["plot", str(saved), "--figures", str(blocker / "sub")]) == 1
    _one_line_error(capsys)


# -- play --------------------------------------------------------------------------------


@pytest.mark.slow
def test_play_html_writes_a_page(saved, tmp_path, capsys):
    page = tmp_path / "walk.html"
    assert main(["play", str(saved), "--html", str(page), "--steps", "1"]) == 0
    assert page.stat().st_size > 300_000
    assert f"wrote {page}" in capsys.readouterr().out


@pytest.mark.slow
def test_play_once_serves_plays_and_stops_the_server(saved, monkeypatch, capsys):
    servers = []
    close = MeshcatPlayer.close

    def recording_close(self):
        servers.append(self.viewer.window.server_proc)
        close(self)

    monkeypatch.setattr(MeshcatPlayer, "close", recording_close)
    assert main(["play", str(saved), "--once", "--steps", "1", "--rate", "3"]) == 0
    out = capsys.readouterr().out
    assert re.search(r"meshcat viewer: http://127\.0\.0\.1:\d+/static/", out), out
    assert len(servers) == 1 and servers[0].poll() is not None  # started, then stopped


# -- optimize (optimize_gait replaced by the guess) ----------------------------------------


@pytest.mark.slow
def test_optimize_writes_solution_page_and_figures(monkeypatch, tmp_path, capsys):
    calls = []

    def fake_optimize_gait(v, gait, **kwargs):
        calls.append((v, gait, kwargs))
        sol = guess_solution()
        return dataclasses.replace(sol, stats={**sol.stats, "solve_seconds": 0.0})

    monkeypatch.setattr(bipedopt.optimize.strategy, "optimize_gait", fake_optimize_gait)
    out, page, figs = tmp_path / "s.npz", tmp_path / "s.html", tmp_path / "figs"
    code = main(["optimize", "--speed", "0.9", "--gait", "heel-toe", "--quiet", "--out",
                 str(out), "--html", str(page), "--steps", "2", "--figures", str(figs)])
    assert code == 3  # the guess's status is "failed"
    assert calls == [(0.9, "heel-toe", {"knots": None, "distribution": "qp"})]
    assert load_solution(out).cost == pytest.approx(guess_solution().cost)
    assert page.stat().st_size > 300_000
    assert sorted(p.name for p in figs.iterdir()) == ["feet.png", "reactions.png",
                                                      "stick.png", "torques.png"]
    stdout = capsys.readouterr().out
    assert "optimizing heel-toe at 0.9 m/s" in stdout and f"wrote {page}" in stdout


# -- usage errors and help -----------------------------------------------------------------


@pytest.mark.parametrize("argv", [
    ["verify"], ["plot"], ["play"],
    ["verify", "x.npz", "--samples", "0"], ["plot", "x.npz", "--format", "bmp"],
    ["play", "x.npz", "--steps", "0"], ["play", "x.npz", "--rate", "-1"],
    ["play", "x.npz", "--rate", "fast"], ["optimize", "--steps", "two"],
    ["info", "a.npz", "b.npz"], ["plot", "x.npz", "--colour"],
])
def test_bad_arguments_exit_2(argv, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    assert "error:" in capsys.readouterr().err


@pytest.mark.parametrize(("command", "options"), [
    ("info", ["SOL.npz"]), ("verify", ["--samples"]), ("plot", ["--figures", "--format"]),
    ("play", ["--steps", "--rate", "--once", "--html", "--no-forces"]),
    ("optimize", ["--html", "--figures", "--out", "--speed", "--gait"]),
])
def test_each_subcommand_has_help(command, options, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main([command, "--help"])
    assert exit_info.value.code == 0
    out = capsys.readouterr().out
    for option in options:
        assert option in out, (command, option)


def test_console_entry_point_on_a_saved_solution(saved):
    result = subprocess.run([sys.executable, "-m", "bipedopt", "info", str(saved)],
                            capture_output=True, text=True, timeout=120, check=False)
    assert result.returncode == 0, result.stderr
    assert "peak |torque| per joint" in result.stdout


@pytest.mark.slow
def test_a_file_without_motion_is_verified_on_the_motion_of_its_decision_vector(saved, tmp_path,
                                                                                 capsys):
    """Files of format /1 carry x but no motion: it is recomputed from x through the NLP.

    Reference: the motion and claims the solution was saved with, to the last bit.
    """
    from bipedopt.optimize.evaluate import with_motion

    sol = load_solution(saved)
    path = dataclasses.replace(sol, motion=None, nlp_samples=()).save(tmp_path / "old.npz")
    bare = load_solution(path)
    assert bare.motion is None
    back = with_motion(bare)
    for a, b in zip(sol.motion.params, back.motion.params, strict=True):
        np.testing.assert_array_equal(a, b)
    for a, b in zip(sol.nlp_samples, back.nlp_samples, strict=True):
        np.testing.assert_array_equal(a.torque, b.torque)
    assert main(["verify", str(path), "--samples", "200"]) == 3  # the guess is no optimum
    assert "verification on 200 samples: FAILED" in capsys.readouterr().out
