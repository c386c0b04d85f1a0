"""Faults of the sweep's store: killed sweeps, damaged or foreign files, concurrent sweeps.

Each sweep runs on the stand-in solver of ``test_sweep`` (feasible in [LOW, HIGH]), in
this process or, to be killed at a chosen moment, in a child process (:mod:`sweep_faults`).
Every case checks that nothing finished is lost, nothing unfinished is recorded, and
nothing finished is solved again.
"""

import csv
import os
import signal
import subprocess
import sys
import threading
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from sweep_faults import HOLD, calls, kill, start_sweep, wait_calls
from test_sweep import CALLS, fake_solver

from bipedopt.exceptions import ParameterError
from bipedopt.optimize.sweep import SweepResult, SweepStoreError, sweep_speeds
from bipedopt.optimize.sweep.result import HEADER
from bipedopt.solution import load_solution

SPEEDS = [round(0.2 + 0.05 * i, 6) for i in range(15)]  # 0.2 .. 0.9 [m/s]
KW = {"resolution": 0.01, "solver": fake_solver, "progress": False, "chain_length": 6,
      "relax": False}  # (one record per speed; the child sweeps relax)
CLI = ["sweep", "--gait", "heel-toe", "--from", "0.2", "--to", "0.9", "--step", "0.05",
       "--resolution", "0.01", "--chain-length", "6", "--quiet"]


def _speeds(log: Path) -> Counter:
    """How often each speed was solved, by the call log."""
    return Counter(round(float(c.split()[0]), 6) for c in calls(log) if c != HOLD)


def _rows(out: Path) -> list[dict]:
    """The whole records of ``out`` (a cut last line left out)."""
    text = out.read_text()
    return list(csv.DictReader(text[:text.rfind("\n") + 1].splitlines()))


def _assert_whole(out: Path, finished: bool = True) -> list[dict]:
    """The store holds whole records, none twice; finished, each speed's solution is its
    best record's."""
    text = out.read_text()
    assert text.endswith("\n") and text.splitlines()[0] == ",".join(HEADER)
    rows = _rows(out)
    keys = [(r["speed"], r["relax_round"], r["start"] if r["origin"] == "relax" else "")
            for r in rows]
    assert len(keys) == len(set(keys))  # (one chain or bisection record per speed, one
    # relaxation record per speed, round and start)
    for p in SweepResult.load(out).points if finished else []:
        if p.status in ("optimal", "infeasible"):
            sol = load_solution(out.with_name(out.name + ".solutions") /
                                f"heel-toe_{p.speed:.6f}.npz")
            assert sol.cost == p.cost and sol.speed == p.speed
    return rows


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The uninterrupted sweep of :data:`CLI`: its result and how often it solved each speed."""
    tmp = tmp_path_factory.mktemp("reference")
    proc = start_sweep(tmp, [*CLI, "--out", str(tmp / "s.csv")])
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    return SweepResult.load(tmp / "s.csv"), _speeds(tmp / "calls.txt")


def _resume(tmp_path: Path, reference, killed: Counter, killed_records: int = 1) -> None:
    """Re-run the killed sweep: the reference's records, no finished speed solved again."""
    log = tmp_path / "resume.txt"
    before = _rows(tmp_path / "s.csv")
    proc = start_sweep(tmp_path, [*CLI, "--out", str(tmp_path / "s.csv")], log=log)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert "Traceback" not in err
    result, solved = reference
    again = SweepResult.load(tmp_path / "s.csv")
    np.testing.assert_array_equal(again.speeds, result.speeds)
    np.testing.assert_array_equal(again.cost, result.cost)
    assert _rows(tmp_path / "s.csv")[:len(before)] == before  # (nothing lost or rewritten)
    # both runs made every solve of one run; again only the killed record's speed
    extra = killed + _speeds(log) - solved
    assert not solved - killed - _speeds(log) and len(extra) <= killed_records
    assert not {float(r["speed"]) for r in before} & set(extra)
    _assert_whole(tmp_path / "s.csv")


@pytest.mark.slow
def test_a_sweep_killed_during_a_solve_resumes_losing_nothing(tmp_path, reference):
    proc = start_sweep(tmp_path, [*CLI, "--out", str(tmp_path / "s.csv")], sleep=0.2)
    wait_calls(tmp_path / "calls.txt", 7, proc)  # (in its 7th solve)
    code, _, _, _ = kill(proc)
    assert code == -signal.SIGKILL
    rows = _assert_whole(tmp_path / "s.csv", finished=False)
    assert len(rows) == 6  # (the killed solve left no record)
    _resume(tmp_path, reference, _speeds(tmp_path / "calls.txt"))


@pytest.mark.slow
def test_a_sweep_killed_between_a_solution_and_its_record_resumes(tmp_path, reference):
    proc = start_sweep(tmp_path, [*CLI, "--out", str(tmp_path / "s.csv")], hold="record 5")
    log = tmp_path / "calls.txt"
    wait_calls(log, 0, proc, line=HOLD)
    kill(proc)
    rows = _assert_whole(tmp_path / "s.csv", finished=False)
    assert len(rows) == 4  # (the 5th solution saved, its record not written)
    _resume(tmp_path, reference, _speeds(log))


@pytest.mark.slow
def test_a_sweep_killed_while_writing_a_record_resumes_and_repairs_it(tmp_path, reference):
    out = tmp_path / "s.csv"
    proc = start_sweep(tmp_path, [*CLI, "--out", str(out)], hold="write 5")
    log = tmp_path / "calls.txt"
    wait_calls(log, 0, proc, line=HOLD)
    kill(proc)
    text = out.read_text()
    assert not text.endswith("\n") and len(text.splitlines()) == 6  # header, 4, half of 1
    with pytest.warns(RuntimeWarning, match=r"last record is incomplete.*ignored"):
        assert len(SweepResult.load(out).points) == 4
    _resume(tmp_path, reference, _speeds(log))


@pytest.mark.slow
def test_a_sweep_on_a_pool_killed_resumes_losing_nothing(tmp_path, reference):
    """SIGKILL to the sweep and its workers (its process group) during the chains."""
    proc = start_sweep(tmp_path, [*CLI, "--out", str(tmp_path / "s.csv"), "--jobs", "2"],
                       sleep=0.2, new_session=True)
    wait_calls(tmp_path / "calls.txt", 8, proc)
    kill(proc, group=True)
    _assert_whole(tmp_path / "s.csv", finished=False)
    # two workers: up to two records were being solved
    _resume(tmp_path, reference, _speeds(tmp_path / "calls.txt"), killed_records=2)


def test_a_finished_sweep_run_again_solves_nothing_and_writes_nothing(tmp_path, call_log):
    out = tmp_path / "s.csv"
    first = sweep_speeds("heel-toe", SPEEDS, out=out, **KW)
    n, text = len(calls(call_log)), out.read_text()
    again = sweep_speeds("heel-toe", SPEEDS, out=out, **KW)
    assert len(calls(call_log)) == n and out.read_text() == text
    assert again.points == first.points


def test_a_cut_last_record_is_ignored_with_a_warning_and_repaired(tmp_path, call_log):
    out = tmp_path / "s.csv"
    sweep_speeds("heel-toe", SPEEDS[:6], out=out, **KW)
    lines = out.read_text().splitlines(keepends=True)
    out.write_text("".join(lines[:-1]) + lines[-1][:25])  # (the last record cut)
    cut = round(float(lines[-1].split(",")[1]), 6)
    with pytest.warns(RuntimeWarning, match="last record is incomplete"):
        assert len(SweepResult.load(out).points) == len(lines) - 2
    n = len(calls(call_log))
    with pytest.warns(RuntimeWarning, match=r"removed its incomplete last record.*solved again"):
        res = sweep_speeds("heel-toe", SPEEDS[:6], out=out, **KW)
    assert [round(float(c.split()[0]), 6) for c in calls(call_log)[n:]] == [cut]
    assert len(res.points) == len(lines) - 1
    rows = _assert_whole(out)
    assert [r["speed"] for r in rows[:-1]] == [line.split(",")[1] for line in lines[1:-1]]


def test_a_csv_without_its_header_is_refused_untouched(tmp_path, call_log):
    out = tmp_path / "s.csv"
    sweep_speeds("heel-toe", SPEEDS[:6], out=out, **KW)
    headless = "".join(out.read_text().splitlines(keepends=True)[1:])
    out.write_text(headless)
    n = len(calls(call_log))
    with pytest.raises(SweepStoreError, match=r"s.csv: it has no header.*put the header back"):
        sweep_speeds("heel-toe", SPEEDS[:6], out=out, **KW)
    with pytest.raises(SweepStoreError, match="it has no header"):
        SweepResult.load(out)
    assert out.read_text() == headless and len(calls(call_log)) == n


def test_a_csv_of_something_else_is_refused_untouched(tmp_path, call_log):
    out = tmp_path / "s.csv"
    out.write_text("name,value\nfoo,1\n")
    with pytest.raises(SweepStoreError, match=r"its header \(name,value\) is not a sweep CSV"):
        sweep_speeds("heel-toe", SPEEDS[:6], out=out, **KW)
    assert out.read_text() == "name,value\nfoo,1\n" and not calls(call_log)


def test_a_damaged_record_inside_the_file_names_its_line(tmp_path, call_log):
    out = tmp_path / "s.csv"
    sweep_speeds("heel-toe", SPEEDS[:6], out=out, **KW)
    lines = out.read_text().splitlines(keepends=True)
    lines[3] = "heel-toe,0.3,optimal\r\n"
    out.write_text("".join(lines))
    with pytest.raises(SweepStoreError, match=r"line 4 has 3 fields where the header has 17"):
        sweep_speeds("heel-toe", SPEEDS[:6], out=out, **KW)
    fields = lines[4].rstrip("\r\n").split(",")
    fields[3] = "cheap"  # (the cost)
    lines[3] = ",".join(fields) + "\r\n"
    out.write_text("".join(lines))
    with pytest.raises(SweepStoreError, match=r"line 4 does not parse .*'cheap'"):
        SweepResult.load(out)


def test_out_a_directory_is_a_clear_error(tmp_path, call_log):
    with pytest.raises(ParameterError, match=r"out = .* must be a CSV file path, not a "
                                             r"directory.*sweep.csv"):
        sweep_speeds("heel-toe", SPEEDS[:6], out=tmp_path, **KW)
    assert not calls(call_log) and list(tmp_path.iterdir()) == []


def test_a_full_disk_is_a_clear_error_that_keeps_the_store_whole(tmp_path, call_log,
                                                                 monkeypatch):
    """ENOSPC on the 4th record (simulated): the three before it stay, nothing partial."""
    import errno

    from bipedopt.optimize.sweep import store

    out = tmp_path / "s.csv"
    real, count = store._Store._write_line, [0]

    def full(self, line):
        count[0] += 1
        if count[0] == 4:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        real(self, line)

    monkeypatch.setattr(store._Store, "_write_line", full)
    with pytest.raises(SweepStoreError, match=r"cannot record the point at .* \(No space "
                                              r"left on device\); free space"):
        sweep_speeds("heel-toe", SPEEDS, out=out, **KW)
    assert len(_assert_whole(out)) == 3
    assert not list(out.parent.glob("**/.*.tmp"))  # (no temporary file left behind)


def _sweep_in_child(tmp_path: Path, name: str, *args: str) -> subprocess.Popen:
    return start_sweep(tmp_path, [*CLI, "--out", str(tmp_path / "s.csv"), *args], sleep=0.1,
                       log=tmp_path / f"{name}.txt")


@pytest.mark.slow
def test_two_sweeps_on_one_store_solve_no_speed_twice(tmp_path, reference):
    """Started together on one file (one here, one on two workers, so that they meet in
    the middle), they share the speeds (claims): together they solve each speed as often
    as one sweep, and the solution beside each record is that record's."""
    first, second = _sweep_in_child(tmp_path, "a"), _sweep_in_child(tmp_path, "b", "--jobs", "2")
    for proc in (first, second):
        _, err = proc.communicate(timeout=120)
        assert proc.returncode == 0, err
    solved = _speeds(tmp_path / "a.txt") + _speeds(tmp_path / "b.txt")
    assert _speeds(tmp_path / "a.txt") and _speeds(tmp_path / "b.txt")  # (both worked)
    assert not solved - reference[1]  # (no speed solved more often than by one sweep)
    _assert_whole(tmp_path / "s.csv")
    np.testing.assert_array_equal(SweepResult.load(tmp_path / "s.csv").cost,
                                  reference[0].cost)


def test_a_claim_is_waited_for_and_a_dead_holders_claim_taken_over(tmp_path, call_log):
    """A live holder of a speed's claim makes a sweep wait; the claim file a killed
    process left behind is taken over (the kernel released its lock)."""
    from bipedopt.optimize.sweep.store import _Store

    out = tmp_path / "s.csv"
    store = _Store(out, "heel-toe")
    claims = store.dir / ".claims"
    (claims / "heel-toe_0.300000").write_text("99999999\n")  # (a dead process's)
    holder = subprocess.Popen([sys.executable, "-c", (
        "import fcntl, os, sys, time\n"
        f"fd = os.open({str(claims / 'heel-toe_0.350000')!r}, os.O_RDWR | os.O_CREAT)\n"
        "fcntl.flock(fd, fcntl.LOCK_EX); print('held', flush=True); time.sleep(1.0)\n")],
        stdout=subprocess.PIPE, text=True)
    assert holder.stdout.readline() == "held\n"
    t = time.monotonic()
    res = sweep_speeds("heel-toe", [0.3, 0.35, 0.4], out=out, **{**KW, "resolution": 0})
    assert time.monotonic() - t > 0.5 and holder.wait(timeout=10) == 0  # (it waited)
    assert [p.speed for p in res.points] == [0.3, 0.35, 0.4]
    assert sorted(_speeds(call_log)) == [0.3, 0.35, 0.4] and max(_speeds(call_log).values()) == 1
    assert not list(claims.iterdir())  # (released: the claims are gone)


def test_two_threads_on_one_store_solve_each_speed_once(tmp_path, call_log):
    """Claims hold between units of one process too (a shared store in two sweeps)."""
    out = tmp_path / "s.csv"
    results = []
    threads = [threading.Thread(target=lambda: results.append(
        sweep_speeds("heel-toe", SPEEDS, out=out, **KW))) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=120)
    assert len(results) == 2 and results[0].points == results[1].points
    assert max(_speeds(call_log).values()) == 1
    _assert_whole(out)


def test_a_dead_pool_worker_loses_no_finished_point(tmp_path):
    from test_sweep import dying_solver

    from bipedopt.optimize.sweep import SweepWorkerError

    out = tmp_path / "s.csv"
    with ProcessPoolExecutor(max_workers=1) as pool, \
            pytest.raises(SweepWorkerError, match="worker died.*re-run the same command"):
        sweep_speeds("heel-toe", [0.3, 0.35, 0.4, 0.7, 0.75], solver=dying_solver, out=out,
                     progress=False, chain_length=3, executor=pool)
    assert {r["speed"] for r in _assert_whole(out)} == {"0.3", "0.35", "0.4"}


@pytest.fixture
def call_log(tmp_path, monkeypatch):
    path = tmp_path / "calls.txt"
    monkeypatch.setenv(CALLS, str(path))
    return path


def test_a_damaged_saved_solution_is_warned_of_and_the_sweep_goes_on(tmp_path, call_log):
    """A solution file cut by something else than the store: its record stands, the
    speeds it would warm-start start without it."""
    out = tmp_path / "s.csv"
    sweep_speeds("heel-toe", SPEEDS[:3], out=out, **{**KW, "resolution": 0})
    damaged = out.with_name(out.name + ".solutions") / "heel-toe_0.250000.npz"
    damaged.write_bytes(damaged.read_bytes()[:100])
    n = len(calls(call_log))
    with pytest.warns(RuntimeWarning, match=r"heel-toe_0.250000.npz: unreadable solution"):
        res = sweep_speeds("heel-toe", SPEEDS[:6], out=out, **{**KW, "resolution": 0})
    assert [p.speed for p in res.points] == SPEEDS[:6]
    assert sorted(_speeds(call_log) - Counter({v: 1 for v in SPEEDS[:3]})) == SPEEDS[3:6]
    assert len(calls(call_log)) - n == 3



def _started_then_sleeping(started) -> None:
    started.set()  # (a forked child runs its target after the fork's hooks)
    time.sleep(3)


def test_a_process_forked_while_a_lock_is_held_does_not_keep_it(tmp_path):
    """A pool forks its workers while a thread of the sweep may hold the store's lock or a
    claim: the worker must not hold it on (every sweep on the store would wait for it)."""
    import fcntl
    import multiprocessing

    from bipedopt.optimize.sweep.store import _Store

    store = _Store(tmp_path / "s.csv", "heel-toe")
    fork = multiprocessing.get_context("fork")
    started = fork.Event()
    worker = fork.Process(target=_started_then_sleeping, args=(started,))
    with store._locked(fcntl.LOCK_EX), store.claim(0.3):
        worker.start()
    try:
        assert started.wait(timeout=10)
        for path in (store.dir / ".lock", store.dir / ".claims" / "heel-toe_0.300000"):
            fd = os.open(path, os.O_RDWR | os.O_CREAT)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # (BlockingIOError if held)
            finally:
                os.close(fd)
        assert worker.is_alive()
    finally:
        worker.kill()
        worker.join()
