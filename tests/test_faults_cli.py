"""Faults at the command line: bad arguments, a closed stdout, signals to ``play``, margins.

Each error case asserts the exit code and one line on stderr with no traceback. The
``play`` cases run ``bipedopt play`` in a subprocess on a shipped solution and a free port,
stop it by a signal, and check that it listened on 127.0.0.1 only and that its meshcat
server is gone afterwards.
"""

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from bipedopt.cli import BROKEN_PIPE, _margin_lines, main
from bipedopt.optimize.sweep.continuation import CHAIN_LENGTH, SEED_STARTS
from bipedopt.verify import Check, VerificationReport

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "docs" / "data" / "heel_toe_0.9.npz"


def one_line_error(capsys, silent: bool = False) -> str:
    """The one line on stderr; ``silent``: nothing on stdout either."""
    out, err = capsys.readouterr()
    assert not (silent and out), out
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith("bipedopt: error: ")
    return lines[0]


def bipedopt_process(*args, **kwargs) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen([sys.executable, "-m", "bipedopt", *args], env=env, cwd=ROOT,
                            **kwargs)


# -- bad arguments: one line, exit 1 (bipedopt's checks) or 2 (argparse's) -----------------


@pytest.mark.parametrize(("argv", "message"), [
    (["optimize", "--speed", "1e300", "--quiet"], "--speed = 1e+300 is invalid"),
    (["optimize", "--speed", "nan", "--quiet"], "--speed = nan is invalid"),
    (["optimize", "--speed", "0"], "--speed = 0.0 is invalid"),
    (["size", "--speed", "-1"], "--speed = -1.0 is invalid"),
    (["size", "--gait", "hopping"], "unknown gait 'hopping'"),
    (["size", "--weight", "bogus=2"], "unknown limit group 'bogus'"),
    (["scales", "--speed", "0"], "--speed = 0.0 is invalid"),
    (["scales", "--gait", "hopping"], "unknown gait 'hopping'"),
    (["sweep", "--from", "0.5", "--to", "20", "--out", "x.csv"],
     "bad speed range --from 0.5 --to 20.0 --step 0.05: need 0 < from <= to <= 10 m/s"),
    (["sweep", "--gait", "hopping", "--from", "0.5", "--to", "0.5"],
     "unknown gait 'hopping'"),
    (["atlas", "--from", "0.5", "--to", "1e300", "--out", "x.csv"], "bad speed range"),
])
def test_bad_values_are_one_line_errors(argv, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 1
    assert message in one_line_error(capsys, silent=True)
    assert not (tmp_path / "x.csv").exists()


@pytest.mark.parametrize("argv", [
    ["sweep", "--chain-length", "0"], ["sweep", "--jobs", "-1"], ["atlas", "--jobs", "0"],
    ["sweep", "--resolution", "-0.1"], ["play", "x.npz", "--port", "0"],
    ["play", "x.npz", "--port", "http"], ["sweep", "--knots", "three"],
    ["sweep", "--seed-starts", "0"], ["sweep", "--seed-starts", "17"],
    ["atlas", "--seed-starts", "17"], ["verify", "x.npz", "--samples", "5"],
])
def test_bad_arguments_are_usage_errors(argv, capsys):
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert f"error: argument {argv[-2]}" in err and "Traceback" not in err


def test_an_os_error_is_one_line(tmp_path, capsys, monkeypatch):
    """A file that cannot be written (here: under a file) after the solve: one line."""
    import dataclasses

    from solutions import guess_solution

    import bipedopt.optimize.strategy

    sol = guess_solution()
    sol = dataclasses.replace(sol, stats={**sol.stats, "solve_seconds": 0.0})
    monkeypatch.setattr(bipedopt.optimize.strategy, "optimize_gait", lambda v, g, **k: sol)
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["optimize", "--quiet", "--out", str(blocker / "sol.npz")]) == 1
    assert str(blocker) in one_line_error(capsys)
    assert blocker.read_text() == "x"


# -- a closed stdout ----------------------------------------------------------------------


class ClosedPipe:
    """A stdout whose reader went away: every write is a BrokenPipeError."""

    def write(self, text):
        raise BrokenPipeError(32, "Broken pipe")

    def flush(self):
        raise BrokenPipeError(32, "Broken pipe")


@pytest.mark.parametrize("argv", [["info"], ["info", str(SHIPPED)]])
def test_a_closed_stdout_ends_quietly(argv, monkeypatch, capsys):
    monkeypatch.setattr(sys, "stdout", ClosedPipe())
    assert main(argv) == BROKEN_PIPE
    assert capsys.readouterr().err == ""


@pytest.mark.parametrize("argv", [["verify", str(SHIPPED), "--samples", "200"], ["info"],
                                  ["sweep", "--help"]])
def test_a_pipe_closed_by_its_reader_ends_quietly(argv):
    """``bipedopt ... | head``: the reader is gone before the command writes."""
    proc = bipedopt_process(*argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) in (BROKEN_PIPE, 0) and err == "", err
    if argv[0] != "sweep":  # (--help may fit the pipe before the reader closes it)
        assert proc.returncode == BROKEN_PIPE


# -- one sign convention for margins --------------------------------------------------------


def test_info_margins_are_satisfied_at_zero_and_ok_within_the_tolerance():
    lines = _margin_lines({"torque": (-8.5e-9, "ds[0][3]"), "clearance": (-2e-5, "ds[1]"),
                           "power": (0.27, "ss[8][4]")})
    assert ">= 0 satisfied; ok when >= -1e-06" in lines[0]
    body = {line.split()[1]: line.split()[0] for line in lines[1:]}
    assert body == {"torque": "ok", "clearance": "FAIL", "power": "ok"}
    assert any("ok   torque       -8.500e-09" in line for line in lines)


def test_verify_prints_margins_with_the_same_sign_as_info():
    report = VerificationReport(checks={
        "clearance": Check("clearance", 2.0e-7, 1e-7, "ss t=0.4288s", "m"),
        "torque": Check("torque", 5e-8, 1e-6, "ds", "(fraction of limit)"),
        "power": Check("power", -0.27, 1e-6, "ss", "(fraction of limit)")}, n=200)
    lines = str(report).splitlines()
    assert lines[0] == "verification on 200 samples: FAILED"
    assert ">= 0 satisfied; ok when >= -tol" in lines[1]
    assert lines[2].split()[:3] == ["FAIL", "clearance", "-2.000e-07"]
    assert lines[3].split()[:3] == ["ok", "torque", "-5.000e-08"]
    assert lines[4].split()[:3] == ["ok", "power", "+2.700e-01"]


def test_a_zero_violation_prints_as_plus_zero():
    assert f"{Check('dynamics', 0.0, 1e-6).margin:+.1e}" == "+0.0e+00"


# -- sweep without --out, and --help ------------------------------------------------------


def test_sweep_says_what_it_solves_and_warns_without_out(monkeypatch, capsys):
    import bipedopt.optimize.sweep as sweep

    calls = []
    monkeypatch.setattr(sweep, "sweep_gaits", lambda *a, **k: calls.append((a, k)) or [])
    assert main(["sweep"]) == 0
    err = capsys.readouterr().err
    assert "sweeping flat-foot, heel-toe at 23 speeds from 0.1 to 1.2 m/s (step 0.05)" in err
    assert "warning: no --out: the points are not saved" in err
    assert calls and calls[0][1]["out"] is None
    assert main(["sweep", "--quiet", "--out", "s.csv", "--from", "0.5", "--to", "0.5"]) == 0
    assert capsys.readouterr().err == ""


def test_sweep_and_atlas_solve_each_seed_from_the_starts_asked_for(monkeypatch, tmp_path):
    """``--seed-starts K`` reaches ``sweep_gaits(seed_starts=K)``; by default all 16."""
    from types import SimpleNamespace

    import bipedopt.optimize.atlas as atlas
    import bipedopt.optimize.sweep as sweep

    calls = []
    monkeypatch.setattr(sweep, "sweep_gaits", lambda *a, **k: calls.append(k) or [])
    monkeypatch.setattr(atlas.Atlas, "from_store", classmethod(
        lambda cls, out, grid=None: SimpleNamespace(save=lambda path: path, entries={})))
    one = ["--from", "0.5", "--to", "0.5"]
    assert main(["sweep", "--quiet", *one, "--seed-starts", "3"]) == 0
    assert main(["sweep", "--quiet", *one]) == 0
    assert main(["atlas", *one, "--out", str(tmp_path / "a"), "--seed-starts", "1"]) == 0
    assert main(["atlas", *one, "--out", str(tmp_path / "a")]) == 0
    assert [k["seed_starts"] for k in calls] == [3, SEED_STARTS, 1, SEED_STARTS]


@pytest.mark.parametrize(("command", "defaults"), [
    ("optimize", ["(default: 0.9)", "(default: heel-toe)", "(default: qp)", "(default: 4)"]),
    ("sweep", ["(default: flat-foot heel-toe)", "(default: 0.1)", "(default: 1.2)",
               "(default: 0.05)", "(default: 0.005)", f"(default: {CHAIN_LENGTH})",
               "(default: 1)", f"(default: {SEED_STARTS})"]),
    ("play", ["(default: 127.0.0.1)", "(default: 4)", "(default: 1.0)"]),
    ("verify", ["(default: 2000)"]), ("plot", ["(default: figures)", "(default: png)"]),
    ("atlas", ["(default: 0.01)", "(default: 2)", "(default: every speed the sweep solved)",
               f"(default: {SEED_STARTS})"]),
    ("compile", ["(default: flat-foot heel-toe)"]),
])
def test_help_shows_the_defaults(command, defaults, capsys):
    with pytest.raises(SystemExit) as info:
        main([command, "--help"])
    assert info.value.code == 0
    out = " ".join(capsys.readouterr().out.split())
    for default in defaults:
        assert default in out, (command, default)


# -- play: 127.0.0.1 only, and no server left behind ----------------------------------------


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def listening(port: int) -> list[str]:
    """The local addresses of the TCP sockets listening on ``port`` (from /proc/net/tcp*)."""
    found = []
    for table, width in (("/proc/net/tcp", 8), ("/proc/net/tcp6", 32)):
        for line in Path(table).read_text().splitlines()[1:]:
            local, state = line.split()[1], line.split()[3]
            address, hex_port = local.split(":")
            if state == "0A" and int(hex_port, 16) == port:  # (0A: LISTEN)
                found.append(address if len(address) == width else "?")
    return found


def loopback_v4(address: str) -> bool:
    return address == "0100007F"  # (127.0.0.1, little-endian hex)


def start_play(port: int, *extra) -> subprocess.Popen:
    if not Path("/proc/net/tcp").exists():
        pytest.skip("no /proc/net/tcp: cannot see which addresses a server listens on")
    proc = bipedopt_process("play", str(SHIPPED), "--port", str(port), "--steps", "1",
                            "--rate", "4", *extra, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    line = proc.stdout.readline()
    if "meshcat viewer:" not in line:
        proc.kill()
        err = proc.communicate()[1]
        if "cannot start the meshcat server" in err:
            pytest.skip(f"meshcat cannot start a server here: {err.strip()[-200:]}")
        raise AssertionError(line + err)
    assert f"http://127.0.0.1:{port}/static/" in line or extra, line
    assert "serving the animation" in proc.stdout.readline()
    return proc


def wait_closed(port: int, seconds: float = 5.0) -> bool:
    end = time.monotonic() + seconds
    while listening(port):
        if time.monotonic() > end:
            return False
        time.sleep(0.1)
    return True


@pytest.mark.slow
@pytest.mark.parametrize(("sig", "code"), [(signal.SIGINT, 0), (signal.SIGTERM, 143),
                                           (signal.SIGHUP, 129)])
def test_play_listens_on_loopback_only_and_stops_its_server_on_a_signal(sig, code):
    port = free_port()
    proc = start_play(port)
    try:
        addresses = listening(port)
        assert addresses and all(loopback_v4(a) for a in addresses), addresses
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert proc.returncode == code, err
    assert "Traceback" not in err, err
    assert wait_closed(port, 2.0), f"port {port} still open after {sig.name}"
    with socket.socket() as s, pytest.raises(ConnectionRefusedError):
        s.connect(("127.0.0.1", port))


@pytest.mark.slow
def test_the_server_stops_when_play_is_killed():
    """SIGKILL runs no handler: the server sees its parent gone and stops by itself."""
    port = free_port()
    proc = start_play(port)
    proc.kill()
    proc.wait()
    assert wait_closed(port, 5.0), f"port {port} still open after SIGKILL of play"


@pytest.mark.slow
def test_play_on_another_host_warns_in_one_line():
    port = free_port()
    proc = start_play(port, "--host", "0.0.0.0")
    try:
        addresses = listening(port)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert addresses == ["00000000"], addresses  # 0.0.0.0, as asked; not [::]
    warnings = [line for line in err.splitlines() if "warning" in line]
    assert warnings == ["bipedopt: warning: the meshcat viewer listens on 0.0.0.0: anyone who "
                        "can reach this machine can watch it (use host 127.0.0.1 to keep it "
                        "local)"], err
    assert wait_closed(port, 2.0)


def test_listening_reads_the_socket_tables():
    """The helper the play tests rely on sees a socket this test opens (else they prove
    nothing)."""
    if not Path("/proc/net/tcp").exists():
        pytest.skip("no /proc/net/tcp")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        assert listening(port) == ["0100007F"]
    assert listening(port) == []
    assert np.all([loopback_v4("0100007F"), not loopback_v4("00000000")])
