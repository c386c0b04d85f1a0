"""One answer per speed: the default ``optimize_gait`` against the sweep, at every speed.

Run:  python benchmarks/bench_agreement.py --sweep sweep.csv [--jobs 2] [--step 0.01]
          [--out agreement.csv]

For each gait and each speed of the sweep's grid (0.10 to 1.20 m/s at ``--step``) it
solves the default call ``optimize_gait(v, gait)`` (on the Hydroid: from the shipped
atlas) and compares it with the sweep's record at that speed. The target: the same
status at every speed farther than 0.01 m/s from a range end of the sweep, and optimal
costs within 1 %. Printed: every disagreement, the largest cost difference, the count of
speeds checked and each path's median time; ``--out`` keeps one row per speed.
"""

from __future__ import annotations

import argparse
import csv
import statistics
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from bipedopt.optimize.sweep import SweepResult

COST_TOLERANCE = 0.01
"""Largest relative cost difference of an optimal speed on both paths."""
END_MARGIN = 0.01
"""Speeds this close to a range end of the sweep [m/s] may differ in status."""


def default_answer(gait: str, v: float) -> dict:
    """Work unit: the default call at ``v``, its status, cost, λ* and wall time."""
    from bipedopt import optimize_gait

    t = time.perf_counter()
    sol = optimize_gait(v, gait)
    return {"status": sol.status, "cost": float(sol.cost),
            "limit_scale": float(sol.limit_scale), "seconds": time.perf_counter() - t}


def near_end(v: float, ends: list[float]) -> bool:
    """Whether ``v`` is within :data:`END_MARGIN` of a range end."""
    return any(abs(v - e) <= END_MARGIN + 1e-9 for e in ends)


def compare(gait: str, sweep: SweepResult, answers: dict) -> tuple[list[str], list[dict]]:
    """The disagreements of ``answers`` ((gait, v) -> answer) with ``sweep``, and the rows."""
    ends = [e for lo, hi in sweep.feasible_intervals() for e in (lo, hi)]
    records = {round(p.speed, 6): p for p in sweep.points}
    lines, rows = [], []
    for (g, v), a in sorted(answers.items()):
        p = records.get(round(v, 6))
        if g != gait or p is None:
            continue
        diff = a["cost"] / p.cost - 1.0 if a["status"] == p.status == "optimal" else np.nan
        excused = near_end(v, ends)
        rows.append({"gait": gait, "speed": v, "sweep_status": p.status, "sweep_cost": p.cost,
                     "default_status": a["status"], "default_cost": a["cost"],
                     "cost_difference": diff, "near_end": excused,
                     "seconds": a["seconds"]})
        if a["status"] != p.status and not excused:
            lines.append(f"{gait} {v:.3f}: default {a['status']} ({a['cost']:.1f}, λ* "
                         f"{a['limit_scale']:.3f}) vs sweep {p.status} ({p.cost:.1f}, λ* "
                         f"{p.limit_scale:.3f})")
        elif np.isfinite(diff) and abs(diff) > COST_TOLERANCE:
            lines.append(f"{gait} {v:.3f}: cost {a['cost']:.1f} vs sweep {p.cost:.1f} "
                         f"({100 * diff:+.2f} %)")
    return lines, rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sweep", required=True, help="the sweep's CSV (bipedopt sweep/atlas)")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--step", type=float, default=0.01)
    parser.add_argument("--out", default=None, help="one row per speed (CSV)")
    args = parser.parse_args()
    speeds = np.round(np.arange(0.10, 1.20 + 1e-9, args.step), 6)
    gaits = ("flat-foot", "heel-toe")
    t0 = time.perf_counter()
    with ProcessPoolExecutor(args.jobs) as pool:
        futures = {(g, float(v)): pool.submit(default_answer, g, float(v))
                   for g in gaits for v in speeds}
        answers = {k: f.result() for k, f in futures.items()}
    wall = time.perf_counter() - t0
    lines, rows = [], []
    for g in gaits:
        sweep = SweepResult.load(args.sweep, g)
        more, r = compare(g, sweep, answers)
        lines += more
        rows += r
        diffs = [abs(x["cost_difference"]) for x in r if np.isfinite(x["cost_difference"])]
        secs = [x["seconds"] for x in r]
        print(f"{g}: {len(r)} speeds, ranges {sweep.feasible_intervals()}, largest cost "
              f"difference {100 * max(diffs, default=0):.2f} %, default call median "
              f"{statistics.median(secs):.2f} s")
    if args.out:
        with Path(args.out).open("w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    print(f"{len(answers)} default calls in {wall:.0f} s on {args.jobs} workers; "
          + ("one answer per speed" if not lines else f"{len(lines)} disagreements:"))
    for line in lines:
        print("  " + line)


if __name__ == "__main__":
    main()
