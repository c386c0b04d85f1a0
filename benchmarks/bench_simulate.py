"""Forward simulation: steps walked, tracking error and real-time factor per gait and controller.

Run:  python benchmarks/bench_simulate.py [--steps 20] [--dt 0.001]
          [--controller qp open-loop] [--mass-scale 1.0] [--ensemble 1e-12]
          [SOL.npz ...]

Default solutions: the optimal gaits at 0.5 m/s of the shipped atlas (flat-foot and
heel-toe) and docs/data/heel_toe_0.9.npz. Per solution, controller and initial hip
offset it prints the steps walked, whether and why the robot fell, the max joint
tracking error after the first step, the peak torque use, the slip and impact events
and the real-time factor (simulated seconds per wall-clock second at 1/dt control; the
issue's goal is >= 1). ``--ensemble DX``: three runs each, the initial hip x moved by 0,
+DX and -DX [m] (the simulation is not bit-reproducible: moving it by 1e-12 m shows how
far its outcome moves).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import bipedopt
from bipedopt.simulate import MassScale, simulate
from bipedopt.simulate import simulation as _simulation

ROOT = Path(__file__).resolve().parents[1]
DEFAULT = (ROOT / "bipedopt" / "data" / "atlas" / "flat-foot" / "v0.500.npz",
           ROOT / "bipedopt" / "data" / "atlas" / "heel-toe" / "v0.500.npz",
           ROOT / "docs" / "data" / "heel_toe_0.9.npz")


class _OffsetWalk(_simulation._Walk):
    """A walk whose initial hip x is moved by ``offset`` [m] (the ensemble's runs)."""

    offset = 0.0

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.q = self.q.copy()
        self.q[0] += self.offset


def run(path: Path, steps: int, dt: float, controller: str, mass_scale: float,
        offset: float = 0.0) -> str:
    """One simulation, as a line of the table."""
    sol = bipedopt.load_solution(path)
    disturbances = [MassScale(mass_scale)] if mass_scale != 1.0 else []
    _OffsetWalk.offset = offset
    walk, _simulation._Walk = _simulation._Walk, _OffsetWalk
    try:
        sim = simulate(sol, steps=steps, dt=dt, controller=controller,
                       disturbances=disturbances)
    finally:
        _simulation._Walk = walk
    outcome = f"fell at {sim.fell_time:6.3f} s: {sim.fell_reason}" if sim.fell else "walking"
    return (f"{sol.gait:<10} {sol.speed:4.2f} {controller:<9} {offset:+7.0e}"
            f" {sim.steps_completed:3d}/{steps:<3d}"
            f" {sim.max_tracking_error():8.4f} {sim.limit_use['torque'].max():5.2f}"
            f" {len(sim.events_of('slip')):5d} {len(sim.events_of('impact')):7d}"
            f" {sim.real_time_factor:6.2f}  {outcome}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("solutions", nargs="*", type=Path, default=list(DEFAULT))
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--dt", type=float, default=1e-3)
    parser.add_argument("--controller", nargs="+", default=["qp", "open-loop"])
    parser.add_argument("--mass-scale", type=float, default=1.0,
                        help="every link's mass and inertia scaled (model mismatch)")
    parser.add_argument("--ensemble", type=float, default=0.0, metavar="DX",
                        help="three runs, the initial hip x moved by 0, +DX, -DX [m]")
    args = parser.parse_args()
    offsets = [0.0, args.ensemble, -args.ensemble] if args.ensemble else [0.0]
    print(f"{'gait':<10} {'v':>4} {'control':<9} {'hip dx':>7} {'steps':>7} {'err[rad]':>8}"
          f" {'tau':>5} {'slips':>5} {'impacts':>7} {'RTF':>6}  outcome")
    for path in args.solutions:
        for controller in args.controller:
            for offset in offsets:
                print(run(path, args.steps, args.dt, controller, args.mass_scale, offset),
                      flush=True)


if __name__ == "__main__":
    main()
