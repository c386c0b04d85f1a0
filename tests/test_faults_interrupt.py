"""Interrupts: Ctrl-C (SIGINT) and SIGTERM stop a solve, a sweep and the CLI at once.

A solve's interrupt is deferred past CasADi (:func:`bipedopt.optimize.ipopt._deferred_interrupts`),
tested on a small NLP and once on a real ``bipedopt optimize``; sweeps run in a child
process on the slow stand-in solver (:mod:`sweep_faults`) and are signalled during a solve.
"""

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from sweep_faults import ROOT, calls, default_signals, kill, start_sweep, wait_calls
from test_sweep import CALLS, fake_solver

from bipedopt.optimize import ipopt
from bipedopt.optimize.sweep import SweepResult, sweep_gaits

CLI = ["sweep", "--gait", "heel-toe", "--from", "0.2", "--to", "0.9", "--step", "0.05",
       "--resolution", "0.01", "--chain-length", "6", "--quiet", "--no-relax"]


def _toy_solver(max_iter: int = 3000):
    """IPOPT on a chained Rosenbrock problem (slow iterations) with the iteration cap."""
    n = 4000
    x = ca.SX.sym("x", n)
    f = ca.sum1(100 * (x[1:] - x[:-1] ** 2) ** 2 + (1 - x[:-1]) ** 2)
    cap = ipopt._IterationLimit()
    solver = ca.nlpsol("toy", "ipopt", {"x": x, "f": f, "g": ca.sin(x[:-1]) * ca.cos(x[1:])},
                       {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                        "iteration_callback": cap, "iteration_callback_step": 1,
                        "ipopt.max_iter": max_iter, "ipopt.tol": 1e-14})
    return solver, cap, {"x0": np.full(n, -1.0), "lbg": -0.5, "ubg": 0.5}


def _signal_in(seconds: float, signum=signal.SIGINT, times: int = 1) -> threading.Timer:
    def fire():
        for _ in range(times):
            os.kill(os.getpid(), signum)
            time.sleep(0.01)

    timer = threading.Timer(seconds, fire)
    timer.start()
    return timer


def test_ctrl_c_during_a_solve_stops_ipopt_and_raises_after_it():
    solver, _, kw = _toy_solver()
    _signal_in(0.3)
    t = time.monotonic()
    with pytest.raises(KeyboardInterrupt):
        with ipopt._deferred_interrupts():
            solver(**kw)
    assert solver.stats()["return_status"] == "User_Requested_Stop"  # (the callback)
    assert time.monotonic() - t < 1.3
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler and not ipopt._PENDING


def test_a_second_ctrl_c_interrupts_casadi_at_once_and_still_raises():
    """The handler sends itself a second SIGINT: it is handled at once, inside the solve
    (CasADi aborts it), and the first interrupt is raised after it all the same."""
    seen = []

    def handler(signum, frame):
        seen.append(signum)
        if len(seen) == 1:
            os.kill(os.getpid(), signal.SIGINT)
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGINT, handler)
    try:
        solver, _, kw = _toy_solver()
        _signal_in(0.3)
        with pytest.raises(KeyboardInterrupt):
            with ipopt._deferred_interrupts():
                solver(**kw)
    finally:
        signal.signal(signal.SIGINT, old)
    assert len(seen) == 2 and not ipopt._PENDING
    assert solver.stats()["return_status"] in ("User_Requested_Stop",
                                               "NonIpopt_Exception_Thrown")


def test_a_signal_handler_that_does_not_raise_leaves_the_solve_alone():
    """Only a handler's KeyboardInterrupt stops a solve: a handler that only takes note
    (a user's SIGTERM logger) runs, and the solve goes on to its end."""
    seen = []
    old = signal.signal(signal.SIGTERM, lambda signum, frame: seen.append(signum))
    try:
        solver, _, kw = _toy_solver(max_iter=15)
        _signal_in(0.05, signal.SIGTERM)
        with ipopt._deferred_interrupts():
            solver(**kw)
            time.sleep(0.1)  # (the signal arrives inside the block, if the solve was quick)
    finally:
        signal.signal(signal.SIGTERM, old)
    assert seen == [signal.SIGTERM] and not ipopt._PENDING
    assert solver.stats()["return_status"] == "Maximum_Iterations_Exceeded"


@pytest.mark.slow
def test_ctrl_c_stops_bipedopt_optimize_at_once_with_one_line():
    """One SIGINT during a real solve: exit 130 within 2 s, one line, no fallback run."""
    env = dict(os.environ, PYTHONPATH=str(ROOT), BIPEDOPT_COMPILE="0")
    proc = subprocess.Popen([sys.executable, "-m", "bipedopt", "optimize", "--gait", "flat-foot",
                             "--speed", "0.6"], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, preexec_fn=default_signals)
    first = proc.stderr.readline()  # (the first solve's line: the strategy has begun)
    assert "flat-foot v=0.600" in first, first
    code, out, err, seconds = kill(proc, signal.SIGINT)
    assert code == 130 and seconds < 2.0
    assert err.splitlines() == ["bipedopt: interrupted (SIGINT)"]
    assert "Traceback" not in err and "verif" not in out.lower()


def _child_sweep(tmp_path: Path, *args: str, new_session: bool = False):
    out = tmp_path / "s.csv"
    proc = start_sweep(tmp_path, [*CLI, "--out", str(out), *args], sleep=0.5,
                       new_session=new_session)
    return proc, out


def _assert_resumes(tmp_path: Path, out: Path, stopped: set[float]) -> None:
    """The stopped sweep's records are whole and hold none of the ``stopped`` speeds; the
    re-run completes without solving any recorded speed again."""
    recorded = {round(p.speed, 6) for p in SweepResult.load(out).points}
    assert stopped and not stopped & recorded
    log = tmp_path / "again.txt"
    proc = start_sweep(tmp_path, [*CLI, "--out", str(out)], log=log)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    again = {round(float(c.split()[0]), 6) for c in calls(log)}
    assert stopped <= again and not recorded & again
    grid = {round(0.2 + 0.05 * i, 6) for i in range(15)}
    assert grid <= {round(p.speed, 6) for p in SweepResult.load(out).points}


def _speeds(lines: list[str]) -> set[float]:
    return {round(float(c.split()[0]), 6) for c in lines}


@pytest.mark.slow
@pytest.mark.parametrize(("signum", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_an_interrupted_sweep_keeps_its_points_and_says_how_to_resume(tmp_path, signum, code):
    proc, out = _child_sweep(tmp_path)
    log = tmp_path / "calls.txt"
    stopped = _speeds(wait_calls(log, 4, proc)[-1:])  # (in its 4th solve)
    got, stdout, err, seconds = kill(proc, signum)
    assert got == code and seconds < 2.0, err
    assert "Traceback" not in err
    assert err.strip().splitlines()[-1].startswith(
        f"heel-toe: interrupted with 12 of 15 speeds not solved; 3 finished points kept in "
        f"{out}: re-run the same command")
    assert "missing (interrupted)" in stdout
    assert len(SweepResult.load(out).points) == 3  # (the interrupted solve: no record)
    _assert_resumes(tmp_path, out, stopped)


@pytest.mark.slow
def test_ctrl_c_to_a_sweep_on_a_pool_stops_it_and_its_workers(tmp_path):
    """Ctrl-C as a terminal sends it: to the sweep and its two workers (the group)."""
    proc, out = _child_sweep(tmp_path, "--jobs", "2", new_session=True)
    log = tmp_path / "calls.txt"
    wait_calls(log, 4, proc)
    got, _, err, seconds = kill(proc, signal.SIGINT, group=True)
    assert got == 130 and seconds < 3.0, err
    assert "Traceback" not in err and "interrupted with" in err
    n = len(calls(log))
    time.sleep(1.0)
    assert len(calls(log)) == n  # (no worker solves on)
    recorded = {round(p.speed, 6) for p in SweepResult.load(out).points}
    stopped = _speeds(calls(log)) - recorded  # (each worker's solve when it was stopped)
    assert 1 <= len(stopped) <= 2
    _assert_resumes(tmp_path, out, stopped)


def test_sweep_gaits_stops_at_the_interrupted_gait(tmp_path, monkeypatch):
    """Ctrl-C in the first gait's sweep: the second is not begun, both say interrupted."""
    log = tmp_path / "calls.txt"
    monkeypatch.setenv(CALLS, str(log))
    monkeypatch.setenv("BIPEDOPT_TEST_STOP_AFTER", "4")
    speeds = [round(0.2 + 0.05 * i, 6) for i in range(8)]
    first, second = sweep_gaits(["flat-foot", "heel-toe"], speeds, solver=fake_solver,
                                progress=False, chain_length=4, out=tmp_path / "s.csv")
    assert first.interrupted and second.interrupted
    assert len(calls(log)) == 5 and not second.points and second.missing == speeds
    assert {p.speed for p in first.points} | set(first.missing) == set(speeds)


def test_an_interrupted_sweep_without_out_says_its_points_are_not_kept(capsys, monkeypatch,
                                                                        tmp_path):
    from bipedopt.optimize.sweep import sweep_speeds

    monkeypatch.setenv(CALLS, str(tmp_path / "calls.txt"))
    monkeypatch.setenv("BIPEDOPT_TEST_STOP_AFTER", "2")
    res = sweep_speeds("heel-toe", [0.3, 0.35, 0.4, 0.45], solver=fake_solver, progress=False)
    assert res.interrupted and len(res.points) == 2 and len(res.missing) == 2
    assert SweepResult.load(res.to_json(tmp_path / "res.json")).interrupted
    assert "2 finished points not kept (no out= file): pass --out FILE" in capsys.readouterr().err
