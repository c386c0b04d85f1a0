"""The robustness study: the largest push each gait recovers from, forward and backward.

Run:  python docs/make_push_study.py [--steps 8] [--resolution 0.25] [--out docs/data]

For each gait below, a horizontal impulse on the trunk at the hip (``Push``) is applied in
the middle of the third step's single support; the push is recovered when the QP
controller still walks all ``--steps`` steps. Per direction the magnitude is doubled from
1 N.s until a push is not recovered, then bisected to ``--resolution`` N.s; a gait that
does not walk the steps unpushed recovers none (NaN). Every
simulation is a row of ``push_runs.csv`` (kept: a rerun simulates only what is missing);
the largest recovered pushes go to ``push_study.csv``.

Gaits: the atlas' optimal gaits at 0.5 m/s (flat-foot, heel-toe) and at 0.7 m/s
(flat-foot: its range ends at 0.725 m/s, so it has no gait at 0.9), and
``docs/data/heel_toe_0.9.npz``.
"""

from __future__ import annotations

import argparse
import csv
import math
from pathlib import Path

import bipedopt
from bipedopt.simulate import Push, simulate

ROOT = Path(__file__).resolve().parents[1]
ATLAS = ROOT / "bipedopt" / "data" / "atlas"
GAITS = (ATLAS / "flat-foot" / "v0.500.npz", ATLAS / "heel-toe" / "v0.500.npz",
         ATLAS / "flat-foot" / "v0.700.npz", ROOT / "docs" / "data" / "heel_toe_0.9.npz")
RUN_FIELDS = ("gait", "speed", "impulse", "time", "recovered", "steps", "fell_reason")
LARGEST = 64.0
"""[N.s] the search stops doubling here (about 1.4 m/s of the 44.8 kg robot's speed)."""


def push_time(sol) -> float:
    """The middle of the third step's single support [s] (two steps walked before)."""
    motion = sol.motion
    return 2.0 * motion.T + motion.T_ds + 0.5 * (motion.T - motion.T_ds)


class Runs:
    """The simulations done, by (gait, speed, impulse), kept in a CSV as they finish."""

    def __init__(self, path: Path):
        self.path = path
        self.rows: dict[tuple, dict] = {}
        if path.exists():
            with path.open() as f:
                for row in csv.DictReader(f):
                    self.rows[_key(row["gait"], float(row["speed"]), float(row["impulse"]))] = row

    def recovered(self, sol, impulse: float, steps: int) -> bool:
        """Whether the QP controller walks ``steps`` steps after ``impulse`` [N.s]."""
        key = _key(sol.gait, sol.speed, impulse)
        if key not in self.rows:
            t = push_time(sol)
            sim = simulate(sol, steps=steps, disturbances=[Push(impulse, t)])
            row = {"gait": sol.gait, "speed": f"{sol.speed:.3f}", "impulse": f"{impulse:.4f}",
                   "time": f"{t:.4f}", "recovered": str(not sim.fell),
                   "steps": sim.steps_completed, "fell_reason": sim.fell_reason}
            self._append(row)
            self.rows[key] = row
            print(f"  {sol.gait} {sol.speed:.2f} {impulse:+8.3f} N.s: "
                  f"{'recovered' if not sim.fell else sim.fell_reason}", flush=True)
        return self.rows[key]["recovered"] == "True"

    def _append(self, row: dict) -> None:
        new = not self.path.exists()
        with self.path.open("a", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=RUN_FIELDS)
            if new:
                writer.writeheader()
            writer.writerow(row)
            f.flush()


def _key(gait: str, speed: float, impulse: float) -> tuple:
    return gait, round(speed, 3), round(impulse, 4)


def largest_recovered(runs: Runs, sol, sign: float, steps: int, resolution: float) -> float:
    """The largest push magnitude [N.s] along ``sign`` recovered, to ``resolution``.

    NaN when the gait does not walk the steps unpushed: no push is recovered then.
    """
    if not runs.recovered(sol, 0.0, steps):
        return math.nan
    good, bad = 0.0, 1.0
    while bad <= LARGEST and runs.recovered(sol, sign * bad, steps):
        good, bad = bad, 2.0 * bad
    if bad > LARGEST:
        return good
    while bad - good > resolution:
        mid = 0.5 * (good + bad)
        good, bad = (mid, bad) if runs.recovered(sol, sign * mid, steps) else (good, mid)
    return good


def main() -> None:
    """Search every gait's largest push both ways; write the two CSVs."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--steps", type=int, default=8, help="steps to walk in all")
    parser.add_argument("--resolution", type=float, default=0.25, help="[N.s]")
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "data")
    args = parser.parse_args()
    runs = Runs(args.out / "push_runs.csv")
    rows = []
    for path in GAITS:
        sol = bipedopt.load_solution(path)
        forward = largest_recovered(runs, sol, 1.0, args.steps, args.resolution)
        backward = largest_recovered(runs, sol, -1.0, args.steps, args.resolution)
        rows.append({"gait": sol.gait, "speed": f"{sol.speed:.2f}",
                     "push_time": f"{push_time(sol):.3f}", "forward": f"{forward:.2f}",
                     "backward": f"{backward:.2f}"})
        outcome = ("falls unpushed" if math.isnan(forward) else
                   f"forward {forward:.2f} N.s, backward {backward:.2f} N.s")
        print(f"{sol.gait} {sol.speed:.2f} m/s: {outcome}", flush=True)
    with (args.out / "push_study.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


if __name__ == "__main__":
    main()
