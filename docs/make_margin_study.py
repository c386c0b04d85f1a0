"""Plans with a torque margin against model mismatch: do they walk when every mass is x1.1?

Run:  python docs/make_margin_study.py [--steps 20] [--margin 0.9] [--out docs/data]

A cost-optimal plan uses its torque limits to 0.99 somewhere in every step; on a robot
whose links are 10 % heavier its torques in single support scale with the masses, so it
asks for about 1.09 of Table IV, which no controller within Table IV can give
(docs/simulation.md). A plan solved under limits scaled by ``--margin`` leaves that room.
For each gait and speed below this solves the cost-optimal gait under Table IV torques
times the margin (``with_limits``; velocity and power limits as printed), warm from the
atlas entry, and walks both it and the atlas entry (the margin-free plan) ``--steps``
steps under the QP controller of the Hydroid with Table IV, on the nominal robot and
with every link's mass and inertia scaled by 1.1. Each row of ``margin_study.csv`` is
written as soon as it is done (a rerun solves and simulates only what is missing).
"""

from __future__ import annotations

import argparse
import csv
from dataclasses import replace
from pathlib import Path

import bipedopt
from bipedopt import Biped, optimize_gait
from bipedopt.robot.limits import cell_limit, with_limits
from bipedopt.simulate import MassScale, simulate

ROOT = Path(__file__).resolve().parents[1]
ATLAS = ROOT / "bipedopt" / "data" / "atlas"
SPEEDS = {"flat-foot": (0.5, 0.7), "heel-toe": (0.5, 0.7, 0.8, 0.9)}
MASS_SCALE = 1.1
FIELDS = ("gait", "speed", "margin", "status", "cost", "limit_scale", "steps_nominal",
          "error_nominal", "slips_nominal", "fell_nominal", "steps_heavier", "error_heavier",
          "slips_heavier", "fell_heavier")


def margin_robot(hydroid, margin: float):
    """The Hydroid with its torque limits times ``margin`` (the others as printed)."""
    return with_limits(hydroid, {f"torque.{k}": margin * cell_limit(hydroid, f"torque.{k}")
                                 for k in ("hip", "knee", "ankle")})


def margin_plan(gait: str, v: float, margin: float, hydroid):
    """The plan at ``v`` under Table IV torques x ``margin`` (the atlas entry at 1)."""
    entry = bipedopt.load_solution(ATLAS / gait / f"v{v:.3f}.npz")
    if margin == 1.0:
        return entry
    low = margin_robot(hydroid, margin)
    return optimize_gait(v, gait, robot=low, initial_guess=replace(entry, robot=low))


def walk(sol, hydroid, steps: int, mass_scale: float):
    """``sol`` walked on the Hydroid (Table IV controller), masses scaled."""
    on_hydroid = replace(sol, robot=hydroid)
    disturbances = [MassScale(mass_scale)] if mass_scale != 1.0 else []
    return simulate(on_hydroid, steps=steps, disturbances=disturbances)


def row_of(gait: str, v: float, margin: float, hydroid, steps: int) -> dict:
    """The CSV row of one gait, speed and margin: the plan, then its two walks if optimal."""
    sol = margin_plan(gait, v, margin, hydroid)
    row = {"gait": gait, "speed": f"{v:.3f}", "margin": f"{margin:g}", "status": sol.status,
           "cost": f"{sol.cost:.1f}", "limit_scale": f"{sol.limit_scale * margin:.4f}"}
    if sol.status != "optimal":
        return row
    for tag, scale in (("nominal", 1.0), ("heavier", MASS_SCALE)):
        sim = walk(sol, hydroid, steps, scale)
        row[f"steps_{tag}"] = sim.steps_completed
        row[f"error_{tag}"] = f"{sim.max_tracking_error():.4f}"
        row[f"slips_{tag}"] = len(sim.events_of("slip"))
        row[f"fell_{tag}"] = f"{sim.fell_time:.3f} s: {sim.fell_reason}" if sim.fell else ""
    return row


def main() -> None:
    """Solve and walk every row not in ``margin_study.csv`` yet; print them all."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--margin", type=float, default=0.9)
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "data")
    args = parser.parse_args()
    path = args.out / "margin_study.csv"
    done = {}
    if path.exists():
        with path.open() as f:
            done = {(r["gait"], r["speed"], r["margin"]): r for r in csv.DictReader(f)}
    hydroid = Biped.hydroid()
    for gait, speeds in SPEEDS.items():
        for v in speeds:
            for margin in (1.0, args.margin):
                key = (gait, f"{v:.3f}", f"{margin:g}")
                if key not in done:
                    done[key] = row_of(gait, v, margin, hydroid, args.steps)
                    new = not path.exists()
                    with path.open("a", newline="") as f:
                        writer = csv.DictWriter(f, fieldnames=FIELDS)
                        if new:
                            writer.writeheader()
                        writer.writerow(done[key])
                r = done[key]
                walks = [f"{tag} {r.get(f'steps_{tag}')} steps err {r.get(f'error_{tag}')} "
                         f"slips {r.get(f'slips_{tag}')} {r.get(f'fell_{tag}') or ''}".rstrip()
                         for tag in ("nominal", "heavier")] if r["status"] == "optimal" else []
                print(f"{gait:<10} {v:4.2f} margin {margin:4.2f}: {r['status']:<10} cost "
                      f"{r['cost']:>7} λ* {r['limit_scale']}  " + " | ".join(walks), flush=True)


if __name__ == "__main__":
    main()
