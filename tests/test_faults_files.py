"""Faults of solution files: damaged, foreign, incomplete or tampered files, a full disk.

Each case asserts the error's type and what its message names, and that nothing
finished is lost or half-written. The reference files are the shipped gaits of
docs/data (an optimal and an infeasible one), which pass verification as they are.
"""

import dataclasses
import os
import shutil

import numpy as np
import pytest
from faults import FLAT_FOOT, HEEL_TOE, edit_npz, flip_byte, full_disk, listing, truncate

from bipedopt import load_solution, verify
from bipedopt.cli import main
from bipedopt.exceptions import ParameterError, SolutionFileError
from bipedopt.verify import MIN_GRID

N = 500  # grid samples: the stored checks do not depend on it


@pytest.fixture
def heel_toe(tmp_path):
    return shutil.copy(HEEL_TOE, tmp_path / "heel_toe.npz")


@pytest.fixture(scope="module")
def solution():
    return load_solution(HEEL_TOE)


def _cli_error(capsys) -> str:
    """The one line a CLI command printed on stderr."""
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("bipedopt: error: "), lines
    return lines[0]


# -- loading a damaged, foreign or incomplete file ---------------------------------------


@pytest.mark.parametrize(("damage", "problem"), [
    (lambda p: truncate(p, 5000), r"is not a readable \.npz archive \(truncated"),
    (lambda p: truncate(p, 0), r"is empty"),
    (lambda p: p.write_bytes(os.urandom(3000)), r"is not a readable \.npz archive"),
    (lambda p: flip_byte(p, 0.3), r"is not a readable \.npz archive"),
], ids=["truncated", "empty", "random bytes", "flipped byte"])
def test_a_damaged_file_is_one_solution_file_error(heel_toe, damage, problem):
    damage(heel_toe)
    with pytest.raises(SolutionFileError, match=problem) as err:
        load_solution(heel_toe)
    assert err.value.path == str(heel_toe) and "saved by GaitSolution.save" in str(err.value)


def test_a_foreign_archive_is_refused(tmp_path):
    path = tmp_path / "other.npz"
    np.savez(path, weights=np.zeros(3))
    with pytest.raises(SolutionFileError, match=r"other.npz: is a \.npz archive without "
                                                r"bipedopt's metadata \(its arrays: weights\)"):
        load_solution(path)


def test_another_format_tag_is_refused(tmp_path):
    path = edit_npz(HEEL_TOE, tmp_path / "tag.npz", meta=lambda m: m.update(format="other/3"))
    with pytest.raises(SolutionFileError, match=r"tag.npz: has format 'other/3', not a "
                                                r"bipedopt solution"):
        load_solution(path)


def test_garbled_metadata_is_refused(tmp_path):
    path = edit_npz(HEEL_TOE, tmp_path / "meta.npz", raw_meta='{"format": "bipedopt.')
    with pytest.raises(SolutionFileError, match=r"meta.npz: its metadata is not valid JSON"):
        load_solution(path)


@pytest.mark.parametrize(("drop", "meta", "missing"), [
    (("tau",), None, r"array 'tau' missing"),
    (("motion_params_1",), None, r"array 'motion_params_1' missing"),
    (("nlp_0_torque",), None, r"array 'nlp_0_torque' missing"),
    ((), lambda m: m.pop("impulses"), r"impulses missing"),
], ids=["tau", "a phase's splines", "the NLP's claims", "impulses"])
def test_an_incomplete_file_names_what_is_missing(tmp_path, drop, meta, missing):
    path = edit_npz(HEEL_TOE, tmp_path / "part.npz", drop=drop, meta=meta)
    with pytest.raises(SolutionFileError, match=rf"part.npz: is incomplete: {missing}"):
        load_solution(path)


def test_dense_samples_of_different_lengths_are_refused(tmp_path):
    def cut(arrays):
        arrays["tau"] = arrays["tau"][:-1]

    path = edit_npz(HEEL_TOE, tmp_path / "rows.npz", arrays=cut)
    with pytest.raises(SolutionFileError, match=r"dense samples disagree in length "
                                                r"\(t 400, q 400, v 400, a 400, tau 399"):
        load_solution(path)


# -- saving: whole or not at all ----------------------------------------------------------


def test_a_full_disk_leaves_nothing_of_a_new_file(solution, tmp_path, monkeypatch):
    full_disk(monkeypatch)
    with pytest.raises(SolutionFileError, match=r"new.npz: cannot be written \(No space left "
                                                r"on device\); nothing was written"):
        solution.save(tmp_path / "new.npz")
    assert listing(tmp_path) == {}


def test_a_full_disk_keeps_the_file_being_replaced(solution, heel_toe, monkeypatch):
    before = heel_toe.read_bytes()
    full_disk(monkeypatch)
    with pytest.raises(SolutionFileError, match=r"No space left on device.*any file there "
                                                r"is unchanged"):
        solution.save(heel_toe)
    assert heel_toe.read_bytes() == before
    assert list(listing(heel_toe.parent)) == ["heel_toe.npz"]


def test_a_failing_flush_to_disk_keeps_the_old_file(solution, heel_toe, monkeypatch):
    """Delayed allocation reports a full disk at fsync: the rename must not happen."""
    before = heel_toe.read_bytes()

    def fsync(fd):
        raise OSError(28, os.strerror(28))

    monkeypatch.setattr(os, "fsync", fsync)
    with pytest.raises(SolutionFileError, match=r"heel_toe.npz: cannot be written"):
        solution.save(heel_toe)
    assert heel_toe.read_bytes() == before
    assert list(listing(heel_toe.parent)) == ["heel_toe.npz"]


def test_an_interrupted_save_keeps_the_old_file(solution, heel_toe, monkeypatch):
    before = heel_toe.read_bytes()

    def interrupted(file, *args, **kwargs):
        file.write(b"PK\x03\x04 partial")
        raise KeyboardInterrupt

    monkeypatch.setattr(np, "savez_compressed", interrupted)
    with pytest.raises(KeyboardInterrupt):
        solution.save(heel_toe)
    assert heel_toe.read_bytes() == before
    assert list(listing(heel_toe.parent)) == ["heel_toe.npz"]


def test_saving_to_a_folder_or_a_missing_folder_is_a_clear_error(solution, tmp_path):
    (tmp_path / "taken").mkdir()
    with pytest.raises(SolutionFileError, match=r"taken: cannot be written \(Is a directory\)"):
        solution.save(tmp_path / "taken")
    with pytest.raises(SolutionFileError, match=r"cannot be written \(No such file or directory"):
        solution.save(tmp_path / "nowhere" / "sol.npz")
    assert listing(tmp_path) == {}


def test_a_saved_solution_loads_back_and_verifies(solution, tmp_path):
    back = load_solution(solution.save(tmp_path / "again.npz"))
    np.testing.assert_array_equal(back.x, solution.x)
    assert back.cost == solution.cost
    assert verify(back, n=N).passed


# -- the CLI on such files ----------------------------------------------------------------


@pytest.mark.parametrize("command", [["info"], ["verify"], ["play", "--html", "page.html"]])
@pytest.mark.parametrize(("damage", "problem"), [
    (lambda p: truncate(p, 5000), "is not a readable .npz archive"),
    (lambda p: truncate(p, 0), "is empty"),
    (lambda p: edit_npz(HEEL_TOE, p, drop=("q",)), "is incomplete: array 'q' missing"),
], ids=["truncated", "empty", "incomplete"])
def test_the_cli_on_a_bad_file_prints_one_line_and_exits_1(heel_toe, damage, problem,
                                                            command, capsys, monkeypatch):
    monkeypatch.chdir(heel_toe.parent)
    damage(heel_toe)
    assert main([command[0], str(heel_toe), *command[1:]]) == 1
    line = _cli_error(capsys)
    assert str(heel_toe) in line and problem in line
    assert not (heel_toe.parent / "page.html").exists()


# -- verify trusts nothing stored ---------------------------------------------------------


def _nan_tau(arrays):
    arrays["tau"] = arrays["tau"].copy()
    arrays["tau"][7, 2] = np.nan


def _shift_q(arrays):
    arrays["q"] = arrays["q"] + 0.01


def _scale_left_wrench(arrays):
    arrays["foot_wrench_left"] = 1.1 * arrays["foot_wrench_left"]


def _halve_impulse(meta):
    meta["impulses"][0]["left"][1] *= 0.5


@pytest.mark.parametrize(("source", "edit", "failing", "where"), [
    (HEEL_TOE, {"meta": lambda m: m.update(cost=1.0)}, "stored cost",
     "cost: stored 1, recomputed 1005.12"),
    (HEEL_TOE, {"arrays": _nan_tau}, "stored torque", "tau[7, 2] stored nan"),
    (HEEL_TOE, {"arrays": _shift_q}, "stored motion", "q["),
    (HEEL_TOE, {"arrays": _scale_left_wrench}, "stored torque", "foot_wrench left["),
    (HEEL_TOE, {"meta": _halve_impulse}, "stored impact", "left[1]"),
    (HEEL_TOE, {"meta": lambda m: m.update(step_length=0.5)}, "stored step",
     "step_length: stored 0.5"),
    (HEEL_TOE, {"meta": lambda m: m.update(limit_scale=1.3)}, "stored scale",
     "λ* 1.3 of an optimal gait (<= 1)"),
    (FLAT_FOOT, {"meta": lambda m: m.update(limit_scale=1.5)}, "stored scale",
     "λ* 1.5, implied by the limits at the samples 1.2181"),
], ids=["cost", "tau NaN", "q", "foot wrench", "impulse", "step length", "λ* of an optimum",
        "λ* of an infeasible gait"])
def test_verify_fails_a_tampered_file_naming_the_mismatch(tmp_path, capsys, source, edit,
                                                          failing, where):
    assert main(["verify", str(source), "--samples", str(N)]) == 0  # as shipped: PASSED
    assert f"ok   {failing}" in capsys.readouterr().out
    path = edit_npz(source, tmp_path / "edited.npz", **edit)
    assert main(["verify", str(path), "--samples", str(N)]) == 3
    out = capsys.readouterr().out
    line = next(x for x in out.splitlines() if f" {failing} " in x)
    assert line.lstrip().startswith("FAIL") and where in line, line
    assert "FAILED" in out.splitlines()[1]


def test_a_solution_whose_motion_was_replaced_fails_the_stored_checks(solution):
    """The stored samples belong to the motion they were sampled from."""
    motion = dataclasses.replace(solution.motion, d=1.01 * solution.motion.d)
    report = verify(dataclasses.replace(solution, motion=motion), n=N)
    assert not report.checks["stored motion"].passed
    assert not report.checks["stored step"].passed


@pytest.mark.parametrize("n", [0, MIN_GRID - 1, -5, 2.5, True, "2000"])
def test_a_grid_below_the_minimum_is_a_parameter_error(solution, n):
    with pytest.raises(ParameterError, match=rf"n = {n!r} is invalid: it must be an integer "
                                             rf">= {MIN_GRID}"):
        verify(solution, n=n)
    assert verify(solution, n=MIN_GRID).n == MIN_GRID
