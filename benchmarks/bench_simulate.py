"""Forward simulation: steps walked, tracking error and real-time factor per gait and controller.

Run:  python benchmarks/bench_simulate.py [--steps 20] [--dt 0.001]
          [--controller qp open-loop] [--mass-scale 1.0] [SOL.npz ...]

Default solutions: the optimal gaits at 0.5 m/s of the shipped atlas (flat-foot and
heel-toe) and docs/data/heel_toe_0.9.npz. Per solution and controller it prints the steps
walked, whether and why the robot fell, the max joint tracking error after the first
step, the peak torque use, the slip events and the real-time factor (simulated seconds
per wall-clock second at 1/dt control; the issue's goal is >= 1).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import bipedopt
from bipedopt.simulate import MassScale, simulate

ROOT = Path(__file__).resolve().parents[1]
DEFAULT = (ROOT / "bipedopt" / "data" / "atlas" / "flat-foot" / "v0.500.npz",
           ROOT / "bipedopt" / "data" / "atlas" / "heel-toe" / "v0.500.npz",
           ROOT / "docs" / "data" / "heel_toe_0.9.npz")


def run(path: Path, steps: int, dt: float, controller: str, mass_scale: float) -> str:
    """One simulation, as a line of the table."""
    sol = bipedopt.load_solution(path)
    disturbances = [MassScale(mass_scale)] if mass_scale != 1.0 else []
    sim = simulate(sol, steps=steps, dt=dt, controller=controller, disturbances=disturbances)
    outcome = f"fell at {sim.fell_time:6.3f} s: {sim.fell_reason}" if sim.fell else "walking"
    return (f"{sol.gait:<10} {sol.speed:4.2f} {controller:<9} {sim.steps_completed:3d}/{steps:<3d}"
            f" {sim.max_tracking_error():8.4f} {sim.limit_use['torque'].max():5.2f}"
            f" {len(sim.events_of('slip')):5d} {sim.real_time_factor:6.2f}  {outcome}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("solutions", nargs="*", type=Path, default=list(DEFAULT))
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--dt", type=float, default=1e-3)
    parser.add_argument("--controller", nargs="+", default=["qp", "open-loop"])
    parser.add_argument("--mass-scale", type=float, default=1.0,
                        help="every link's mass and inertia scaled (model mismatch)")
    args = parser.parse_args()
    print(f"{'gait':<10} {'v':>4} {'control':<9} {'steps':>7} {'err[rad]':>8} {'tau':>5}"
          f" {'slips':>5} {'RTF':>6}  outcome")
    for path in args.solutions:
        for controller in args.controller:
            print(run(path, args.steps, args.dt, controller, args.mass_scale), flush=True)


if __name__ == "__main__":
    main()
