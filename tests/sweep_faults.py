"""Fault injection for the sweep and interrupt tests: a sweep in a child, killed or signalled.

:func:`start_sweep` runs ``bipedopt sweep`` (:mod:`bipedopt.cli`) in a child process on
the stand-in solver of ``test_sweep`` made slow (:func:`slow_solver`: each solve is
logged to the call log, then lasts ``BIPEDOPT_TEST_SLEEP`` seconds), so that a test can
signal or kill it at a chosen moment at little cost: during a solve (:func:`wait_calls`),
or held by ``BIPEDOPT_TEST_HOLD`` between a solve's saved solution and its record
(``"record N"``) or halfway through writing the record (``"write N"``).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

TESTS = Path(__file__).resolve().parent
ROOT = TESTS.parent
CALLS = "BIPEDOPT_TEST_CALLS"
HOLD = "hold"  # (the call log's line of a held record)


def slow_solver(v, gait, *, robot=None, knots=None, initial_guess=None, options=None, starts=1):
    """``test_sweep.fake_solver``, lasting ``BIPEDOPT_TEST_SLEEP`` seconds (after its log)."""
    from test_sweep import fake_solver

    sol = fake_solver(v, gait, robot=robot, knots=knots, initial_guess=initial_guess,
                      options=options)
    time.sleep(float(os.environ.get("BIPEDOPT_TEST_SLEEP", "0")))
    return sol


def install_holds() -> None:
    """Patch the store's record writing as ``BIPEDOPT_TEST_HOLD`` says (``"<kind> N"``).

    ``record N``: the N-th record (counted from 1 in this process) waits, its solution
    saved, before its line is written; ``write N``: half its line is written, then it
    waits. Either logs :data:`HOLD` to the call log and waits a minute (to be killed).
    """
    hold = os.environ.get("BIPEDOPT_TEST_HOLD")
    if not hold:
        return
    from bipedopt.optimize.sweep.store import _Store

    kind, n = hold.split()
    write, count = _Store._write_line, [0]

    def held(store, line: bytes) -> None:
        count[0] += 1
        if count[0] == int(n):
            if kind == "write":
                fd = os.open(store.path, os.O_WRONLY | os.O_APPEND)
                os.write(fd, line[:len(line) // 2])
                os.close(fd)
            with open(os.environ[CALLS], "a") as f:
                f.write(f"{HOLD}\n")
            time.sleep(60)
        write(store, line)

    _Store._write_line = held


def default_signals() -> None:
    """In a child before it starts: SIGINT and SIGTERM to their defaults.

    A process started with a signal ignored (e.g. from a shell's background job) keeps
    it ignored, and Python then installs no Ctrl-C handler: the tests' signals would not
    arrive.
    """
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def start_sweep(tmp_path: Path, args: list[str], sleep: float = 0.0, hold: str = "",
                log: Path | None = None, new_session: bool = False) -> subprocess.Popen:
    """Start ``bipedopt sweep ARGS`` on :func:`slow_solver` in a child process.

    Its stdout and stderr go to pipes (text); ``log`` is its call log (default
    ``tmp_path / "calls.txt"``); ``new_session``: the child leads its own process group
    (so that a test can signal the group, as a terminal's Ctrl-C does).
    """
    env = dict(os.environ, PYTHONPATH=f"{ROOT}{os.pathsep}{TESTS}", BIPEDOPT_COMPILE="0",
               BIPEDOPT_TEST_SLEEP=str(sleep), BIPEDOPT_TEST_HOLD=hold,
               **{CALLS: str(log or tmp_path / "calls.txt")})
    env.pop("BIPEDOPT_TEST_STOP_AFTER", None)
    return subprocess.Popen([sys.executable, str(TESTS / "sweep_child.py"), *args], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=tmp_path, start_new_session=new_session,
                            preexec_fn=default_signals)


def calls(log: Path) -> list[str]:
    """The lines of a call log (none if it does not exist)."""
    return log.read_text().splitlines() if log.exists() else []


def wait_calls(log: Path, n: int, proc: subprocess.Popen | None = None,
               timeout: float = 60.0, line: str | None = None) -> list[str]:
    """Wait until the call log has ``n`` lines (or a line ``line``); its lines.

    Raises:
        AssertionError: ``timeout`` passed, or ``proc`` ended first.
    """
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        got = calls(log)
        if (line in got) if line is not None else len(got) >= n:
            return got
        if proc is not None and proc.poll() is not None:
            out, err = proc.communicate()
            raise AssertionError(f"the child ended ({proc.returncode}) first: {err[-2000:]}")
        time.sleep(0.02)
    raise AssertionError(f"no {line or n} in the call log after {timeout} s: {calls(log)}")


def kill(proc: subprocess.Popen, signum: int = signal.SIGKILL, group: bool = False,
         timeout: float = 30.0) -> tuple[int, str, str, float]:
    """Send ``signum`` (to its group with ``group``); ``(exit code, stdout, stderr, seconds)``.

    ``seconds``: from the signal to the child's end.
    """
    t = time.monotonic()
    if group:
        os.killpg(proc.pid, signum)
    else:
        proc.send_signal(signum)
    out, err = proc.communicate(timeout=timeout)
    return proc.returncode, out, err, time.monotonic() - t
