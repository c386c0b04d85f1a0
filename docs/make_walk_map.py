"""Which of the atlas' optimal gaits the QP controller walks: 20 steps on the nominal Hydroid.

Run:  python docs/make_walk_map.py [--steps 20] [--grid 0.05] [--jobs 2] [--out docs/data]

Every optimal entry of the shipped atlas on the ``--grid`` (both gaits) is walked
``--steps`` steps by :func:`bipedopt.simulate.simulate` under the QP controller, nominal
masses, no disturbance. ``walk_map.csv`` gets one row per gait and speed as each finishes
(a rerun simulates only the missing ones): steps walked, whether and why the robot fell,
the largest joint tracking error after the first step, slips and impacts.
"""

from __future__ import annotations

import argparse
import csv
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import bipedopt
from bipedopt.optimize.atlas import Atlas, on_grid
from bipedopt.simulate import simulate

ROOT = Path(__file__).resolve().parents[1]
ATLAS = ROOT / "bipedopt" / "data" / "atlas"
FIELDS = ("gait", "speed", "steps", "fell", "error", "slips", "impacts")


def walk(gait: str, speed: float, steps: int) -> dict:
    """The row of one atlas entry walked ``steps`` steps."""
    sol = bipedopt.load_solution(ATLAS / gait / f"v{speed:.3f}.npz")
    sim = simulate(sol, steps=steps)
    return {"gait": gait, "speed": f"{speed:.3f}", "steps": sim.steps_completed,
            "fell": f"{sim.fell_time:.3f} s: {sim.fell_reason}" if sim.fell else "",
            "error": f"{sim.max_tracking_error():.4f}", "slips": len(sim.events_of("slip")),
            "impacts": len(sim.events_of("impact"))}


def main() -> None:
    """Walk every optimal atlas entry on the grid not in ``walk_map.csv`` yet."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--grid", type=float, default=0.05)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "data")
    args = parser.parse_args()
    path = args.out / "walk_map.csv"
    done = set()
    if path.exists():
        with path.open() as f:
            done = {(r["gait"], r["speed"]) for r in csv.DictReader(f)}
    atlas = Atlas.builtin()
    todo = []
    for gait, entries in atlas.entries.items():
        for i in range(len(entries)):
            head = entries.header(i)
            if head.status == "optimal" and on_grid(head.speed, args.grid) \
                    and (gait, f"{head.speed:.3f}") not in done:
                todo.append((gait, head.speed))
    with ProcessPoolExecutor(args.jobs) as pool:
        futures = [pool.submit(walk, gait, v, args.steps) for gait, v in todo]
        for future in futures:
            row = future.result()
            new = not path.exists()
            with path.open("a", newline="") as f:
                writer = csv.DictWriter(f, fieldnames=FIELDS)
                if new:
                    writer.writeheader()
                writer.writerow(row)
            print(f"{row['gait']:<10} {row['speed']} {row['steps']:>3} steps err "
                  f"{row['error']} slips {row['slips']:>3} {row['fell']}", flush=True)


if __name__ == "__main__":
    main()
