"""Fingerprint of the package's answers, to show a change preserves them.

Run:  python benchmarks/bench_equivalence.py --record before.json     (on the old code)
      python benchmarks/bench_equivalence.py --compare before.json    (on the new code)

Records, through the public API only (so any version can be fingerprinted):

* ``optimize_gait(v, gait)`` from the built-in start at a fixed set of speeds per gait:
  status, cost, d, T_DS, λ*, iterations and the certification's checks;
* a warm-started sweep of each gait over a short speed list, bisected to 0.005 m/s;
* the certification of the shipped solution files (``docs/data/*.npz``).

``--compare`` prints every difference: a status that differs, or a cost, d, T_DS or
λ* that differs by more than 1e-6 relative, is a mismatch (exit code 1).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

from bipedopt import load_solution, optimize_gait, sweep_speeds, verify

try:  # (files of format /1 carry no motion: it is recomputed from their decision vector)
    from bipedopt.optimize.evaluate import with_motion
except ImportError:  # (a version before the motion was saved)
    def with_motion(solution):
        return solution

SPEEDS = {"flat-foot": (0.2, 0.3, 0.45, 0.6, 0.7, 0.8, 0.9, 1.0),
          "heel-toe": (0.2, 0.35, 0.5, 0.6, 0.75, 0.9, 0.95, 1.1)}
SWEEP = {"flat-foot": (0.6, 0.65, 0.7, 0.75, 0.8), "heel-toe": (0.8, 0.85, 0.9, 0.95, 1.0)}
FIELDS = ("cost", "step_length", "ds_duration", "limit_scale")
RELATIVE = 1e-6
DATA = Path(__file__).resolve().parents[1] / "docs" / "data"


def _entry(sol) -> dict:
    out = {"status": sol.status, **{f: float(getattr(sol, f)) for f in FIELDS},
           "iterations": int(sol.stats.get("iterations", 0))}
    if sol.report is not None:
        out["checks"] = {c.name: float(c.value) for c in sol.report.checks.values()}
    return out


def record() -> dict:
    """Every fingerprinted answer, keyed by a readable label."""
    out: dict[str, dict] = {}
    for gait, speeds in SPEEDS.items():
        for v in speeds:
            t = time.perf_counter()
            out[f"optimize {gait} {v:.2f}"] = _entry(optimize_gait(v, gait))
            print(f"optimize {gait} {v:.2f}: {out[f'optimize {gait} {v:.2f}']['status']} "
                  f"({time.perf_counter() - t:.1f} s)", flush=True)
    for gait, speeds in SWEEP.items():
        res = sweep_speeds(gait, list(speeds), progress=False)
        for p in res.points:
            out[f"sweep {gait} {p.speed:.4f}"] = {"status": p.status,
                                                  **{f: float(getattr(p, f)) for f in FIELDS}}
        print(f"sweep {gait}: {len(res.points)} points", flush=True)
    for path in sorted(DATA.glob("*.npz")):
        report = verify(with_motion(load_solution(path)))
        out[f"verify {path.name}"] = {"status": "passed" if report.passed else "failed",
                                      "checks": {c.name: float(c.value)
                                                 for c in report.checks.values()}}
    return out


def _differs(a: float, b: float) -> bool:
    if math.isnan(a) and math.isnan(b):
        return False
    return not abs(a - b) <= RELATIVE * max(abs(a), abs(b), 1e-12)


def compare(before: dict, after: dict) -> list[str]:
    """One line per mismatch of status or of a fingerprinted field."""
    lines = []
    for key in sorted(set(before) | set(after)):
        a, b = before.get(key), after.get(key)
        if a is None or b is None:
            lines.append(f"{key}: only {'after' if a is None else 'before'}")
            continue
        if a["status"] != b["status"]:
            lines.append(f"{key}: status {a['status']} -> {b['status']}")
        for f in FIELDS:
            if f in a and _differs(a[f], b[f]):
                lines.append(f"{key}: {f} {a[f]:.10g} -> {b[f]:.10g}")
    return lines


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--record", metavar="JSON", help="write the fingerprint")
    group.add_argument("--compare", metavar="JSON", help="compare with a recorded one")
    args = parser.parse_args()
    t = time.perf_counter()
    now = record()
    print(f"{len(now)} answers in {time.perf_counter() - t:.0f} s")
    if args.record:
        Path(args.record).write_text(json.dumps(now, indent=1, sort_keys=True))
        return 0
    before = json.loads(Path(args.compare).read_text())
    lines = compare(before, now)
    worst = max((abs(now[k][f] - before[k][f]) / max(abs(before[k][f]), 1e-12)
                 for k in now if k in before for f in FIELDS
                 if f in now[k] and math.isfinite(now[k][f]) and math.isfinite(before[k][f])),
                default=0.0)
    print(f"{len(before)} recorded, {len(now)} now; largest relative difference "
          f"{worst:.2e}; {len(lines)} mismatches")
    for line in lines:
        print("  " + line)
    return 1 if lines else 0


if __name__ == "__main__":
    sys.exit(main())
