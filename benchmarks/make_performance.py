"""Run the benchmarks and write docs/performance.md from their output.

Run:  python benchmarks/make_performance.py            # every benchmark (about 10 min)
      python benchmarks/make_performance.py --quick    # bench_dynamics only (seconds)
      python benchmarks/make_performance.py --out page.md

Each benchmark of this folder runs as a subprocess (as a user would run it); its
output is echoed and parsed into rows of one table (what, value, the command that
measures it). The page also names the command that wrote it and the machine (CPU model,
cores, Python and the pinocchio, casadi and proxsuite versions, the kernels compiled in
the cache, the load average at the start, the date). A figure that cannot be found in a
benchmark's output is written as "not in the output" and the script exits with code 1.
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import re
import statistics
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MISSING = "not in the output"

Row = tuple[str, str]  # (what, value)


@dataclass(frozen=True)
class Benchmark:
    """One benchmark run: its script and arguments, and how its output becomes rows."""

    script: str
    args: tuple[str, ...]
    parse: Callable[[str], list[Row]]

    @property
    def command(self) -> str:
        """The command line a reader runs to measure the same figures."""
        return " ".join(["python", f"benchmarks/{self.script}", *self.args])


def _find(pattern: str, text: str) -> re.Match | None:
    return re.search(pattern, text, re.MULTILINE)


def _rows_or_missing(match: re.Match | None, rows: Callable[[re.Match], list[Row]],
                     whats: list[str]) -> list[Row]:
    """``rows(match)``, or each of ``whats`` marked missing when nothing matched."""
    return rows(match) if match else [(w, MISSING) for w in whats]


def parse_dynamics(out: str) -> list[Row]:
    """Rows of ``bench_dynamics.py``: rnea, the distribution QP and ``verify`` timings."""
    rows = _rows_or_missing(
        _find(r"rnea: pinocchio ([\d.]+) us, CasADi SX ([\d.]+) us", out),
        lambda m: [("inverse dynamics (rnea), Pinocchio", f"{m[1]} µs a call"),
                   ("inverse dynamics (rnea), CasADi transcription", f"{m[2]} µs a call")],
        ["inverse dynamics (rnea)"])
    rows += _rows_or_missing(
        _find(r"distribution QP: ([\d.]+) ms per sample, batch of 200 ([\d.]+) ms", out),
        lambda m: [("double-support distribution QP, one sample", f"{m[1]} ms"),
                   ("double-support distribution QP, batch of 200", f"{m[2]} ms a sample")],
        ["double-support distribution QP"])
    rows += _rows_or_missing(
        _find(r"verify \(2000 samples, heel-toe 0.9 m/s\): ([\d.]+) s, (\w+)", out),
        lambda m: [("certification (verify, 2000 samples) of heel-toe 0.9 m/s",
                    f"{m[1]} s ({m[2].lower()})")],
        ["certification (verify)"])
    return rows


_SOLVE = r"\s+([\d.]+)\s+(\d+)\s+(\w+)\s+([\d.]+)"  # seconds, iterations, status, cost


def _solve_value(m: re.Match, first: int) -> str:
    seconds, iterations, status, cost = m.group(first, first + 1, first + 2, first + 3)
    return f"{seconds} s ({iterations} iterations, {status}, cost {cost})"


def parse_optimize(out: str) -> list[Row]:
    """Rows of ``bench_optimize.py``: cold (both kernel modes), warm, and the baseline."""
    rows = []
    for gait in ("flat-foot", "heel-toe"):
        for m in re.finditer(rf"^{gait}\s+cold v=([\d.]+) \(([^)]*)\){_SOLVE}", out, re.M):
            kernels = "kernels on CasADi's virtual machine" if m[2] == "virtual machine" \
                else f"kernels {m[2]}"
            rows.append((f"cold `optimize_gait({m[1]}, \"{gait}\")`, {kernels}",
                         _solve_value(m, 3)))
        m = _find(rf"^{gait}\s+warm v=([\d.]+) \(from v=([\d.]+)\){_SOLVE}", out)
        if m:
            rows.append((f"warm {gait} {m[1]} m/s from the {m[2]} m/s solution",
                         _solve_value(m, 3)))
        m = _find(rf"^{gait}\s+ratio time to target / warm\s+(\S+)", out)
        if m:
            ratio = "none (SLSQP ended without getting there)" if m[1] == "-" else f"{m[1]} x"
            rows.append((f"SLSQP with finite differences to within 0.1 % of the warm "
                         f"optimum, {gait}, over the warm time", ratio))
    return rows or [("optimize_gait", MISSING)]


def parse_cold_speeds(out: str) -> list[Row]:
    """Rows of ``bench_cold_speeds.py``: the statuses and the time per cold solve."""
    seconds = [float(s) for s in re.findall(r"λ\*=\s*[\d.]+\s+([\d.]+) s", out)]
    m = _find(r"^(\d+) cold solves in (\d+) s: \{(.*)\}", out)
    if not m or not seconds:
        return [("cold solves over a speed grid", MISSING)]
    counts = m[3].replace("'", "")
    return [(f"{m[1]} cold solves, both gaits, 0.2-1.0 m/s every 0.05", f"{m[2]} s ({counts})"),
            ("one cold solve of that grid: median, slowest",
             f"{statistics.median(seconds):.1f} s, {max(seconds):.1f} s")]


def parse_sweep(out: str) -> list[Row]:
    """Rows of ``bench_sweep.py``: the two-gait sweep's wall time, work and ranges."""
    m = _find(r"^two-gait sweep of (\d+) speeds: ([\d.]+) s", out)
    work = re.findall(r"^(\S+)\s+(\d+) points \(([\d.]+) s of solves\)\s+intervals (\[.*?\])",
                      out, re.M)
    if not m or not work:
        return [("two-gait sweep", MISSING)]
    core = sum(float(w[2]) for w in work)
    points = sum(int(w[1]) for w in work)
    ranges = "; ".join(f"{w[0]} {w[3]}" for w in work)
    return [(f"two-gait sweep, {m[1]} speeds (0.10-1.20 m/s every 0.01, ends bisected to "
             f"0.005), 2 workers", f"{m[2]} s ({points} points, {core:.0f} core-s of solves)"),
            ("its feasible ranges [m/s]", ranges)]


def parse_growth(out: str) -> list[Row]:
    """Rows of ``bench_sweep.py --growth``: one gait's sweep at two speed counts."""
    rows = [(f"heel-toe sweep, {n} speeds (step {step}), no bisection",
             f"{t} s ({per} s a speed)")
            for step, n, t, per in re.findall(
                r"^step ([\d.]+): (\d+) speeds: ([\d.]+) s \(([\d.]+) s per speed\)", out, re.M)]
    return rows or [("sweep growth", MISSING)]


QUICK = (Benchmark("bench_dynamics.py", (), parse_dynamics),)
FULL = QUICK + (Benchmark("bench_optimize.py", (), parse_optimize),
                Benchmark("bench_cold_speeds.py", (), parse_cold_speeds),
                Benchmark("bench_sweep.py", (), parse_sweep),
                Benchmark("bench_sweep.py", ("--growth",), parse_growth))


def run(bench: Benchmark) -> str:
    """Run one benchmark from the repository root, echo and return its output."""
    print(f"$ {bench.command}", flush=True)
    # this checkout's bipedopt, whatever another editable install points to
    path = os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH")) if p)
    proc = subprocess.Popen([sys.executable, str(ROOT / "benchmarks" / bench.script),
                             *bench.args], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True,
                            env={**os.environ, "PYTHONPATH": path})
    lines = []
    for line in proc.stdout:
        print(line, end="", flush=True)
        lines.append(line)
    if proc.wait() != 0:
        print(f"{bench.command} exited with code {proc.returncode}", file=sys.stderr)
    return "".join(lines)


def _cpu_model() -> str:
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return platform.processor() or platform.machine()
    m = re.search(r"^model name\s*:\s*(.+)$", text, re.MULTILINE)
    return m[1].strip() if m else platform.machine()


def _compiled_kernels() -> str:
    from bipedopt.optimize.compiled import cache_dir

    folder = cache_dir()
    return f"{len(list(folder.glob('*.done')))} in {folder}" if folder.is_dir() else "none"


def machine(load: tuple[float, float, float]) -> list[Row]:
    """The machine the figures were measured on."""
    import casadi
    import pinocchio
    import proxsuite

    return [("CPU", _cpu_model()), ("cores", str(os.cpu_count())),
            ("Python", platform.python_version()),
            ("pinocchio, casadi, proxsuite", f"{pinocchio.__version__}, {casadi.__version__}, "
                                             f"{proxsuite.__version__}"),
            ("compiled kernels in the cache", _compiled_kernels()),
            ("load average (1, 5, 15 min) at the start", ", ".join(f"{x:.2f}" for x in load)),
            ("date", datetime.date.today().isoformat())]


def page(command: str, rows: list[tuple[str, str, str]], host: list[Row]) -> str:
    """The markdown of docs/performance.md."""
    lines = ["# Performance", "",
             f"Written by `{command}` (do not edit by hand: run it again). Timings vary by",
             "10-30 % from run to run on a shared virtual machine.", "",
             "| what | value | command that measures it |", "|---|---|---|"]
    lines += [f"| {what} | {value} | `{cmd}` |" for what, value, cmd in rows]
    lines += ["", "Machine:", ""] + [f"- {what}: {value}" for what, value in host]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Run the benchmarks, write the page; exit code 1 if a figure was not found."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help="run only the cheapest benchmark (bench_dynamics.py)")
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "performance.md")
    args = parser.parse_args(argv)
    load = os.getloadavg()
    rows = []
    for bench in QUICK if args.quick else FULL:
        rows += [(what, value, bench.command) for what, value in bench.parse(run(bench))]
    command = "python benchmarks/make_performance.py" + (" --quick" if args.quick else "")
    args.out.write_text(page(command, rows, machine(load)))
    print(f"wrote {args.out}")
    return 1 if any(value == MISSING for _, value, _ in rows) else 0


if __name__ == "__main__":
    sys.exit(main())
