"""What the planned step asks of the actuators when every link's mass is scaled.

Run:  python benchmarks/bench_plan_torques.py [--mass-scale 1.0 1.1] [--samples 2000]
          [SOL.npz ...]

Default solutions: those of ``bench_simulate.py``. For each solution and mass scale, the
inverse dynamics of the planned (q, v, a) on the plan's dense samples with the scaled
model: in single support the torques are unique (the base rows of eq. (1) fix the
stance wrench, eq. (28)), printed as each actuated joint's peak |tau| / Table IV limit,
with the share of the single support above a limit and the most joints above at once;
in double support the distribution QP (ProxSuite) with the Table IV torque and power
limits as constraints, printed as the samples that have no solution within them. A plan
that needs more than its limits cannot be tracked exactly by any controller that honours
them.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
from typing import NamedTuple

import numpy as np

import bipedopt
from bipedopt.robot.limits import distribution_limits
from bipedopt.simulate.disturbances import scaled_robot

ROOT = Path(__file__).resolve().parents[1]
DEFAULT = (ROOT / "bipedopt" / "data" / "atlas" / "flat-foot" / "v0.500.npz",
           ROOT / "bipedopt" / "data" / "atlas" / "heel-toe" / "v0.500.npz",
           ROOT / "docs" / "data" / "heel_toe_0.9.npz")


class Demand(NamedTuple):
    """The actuators' demand of one plan on a model (see the module docstring)."""

    single_peak: np.ndarray  # per actuated joint, max |tau| / limit in single support
    single_over: float  # share of single-support samples with a joint above its limit
    single_joints: int  # most joints above their limits at one sample
    double_infeasible: int  # double-support samples without torques within the limits
    double_samples: int


def demand(sol, factor: float, samples: int) -> Demand:
    """The inverse dynamics of ``sol``'s plan with masses and inertias times ``factor``."""
    robot = scaled_robot(sol.robot, factor) if factor != 1.0 else sol.robot
    motion = dataclasses.replace(sol.motion, robot=robot)
    limit = sol.robot.torque_limit
    limits = distribution_limits(sol.robot, 1.0)
    peak, over, joints, bad, total, single = np.zeros(len(limit)), 0, 0, 0, 0, 0
    for i, count in enumerate(motion.sample_counts(samples)):
        q, v, a = motion.phase_motion(i, np.linspace(0.0, 1.0, count))
        if len(motion.contacts(i)) > 1:
            found = motion.distributions(i, q, v, a, "qp", limits)
            bad += sum(d.status != "ok" for d in found)
            total += len(found)
            continue
        ratio = np.abs([d.tau for d in motion.distributions(i, q, v, a)]) / limit
        peak = np.maximum(peak, ratio.max(axis=0))
        over += int((ratio > 1.0).any(axis=1).sum())
        joints = max(joints, int((ratio > 1.0).sum(axis=1).max()))
        single += count
    return Demand(peak, over / max(single, 1), joints, bad, total)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("solutions", nargs="*", type=Path, default=list(DEFAULT))
    parser.add_argument("--mass-scale", type=float, nargs="+", default=[1.0, 1.1])
    parser.add_argument("--samples", type=int, default=2000, help="dense samples per step")
    args = parser.parse_args()
    for path in args.solutions:
        sol = bipedopt.load_solution(path)
        names = sol.robot.actuated_joint_names
        for factor in args.mass_scale:
            d = demand(sol, factor, args.samples)
            print(f"{sol.gait} {sol.speed:.2f} m/s, masses x{factor:g}: single support peak"
                  " |tau|/limit " + " ".join(f"{n} {r:.3f}" for n, r in
                                             zip(names, d.single_peak, strict=True)))
            print(f"    single support above a limit {d.single_over:.0%} of it, up to "
                  f"{d.single_joints} joints at once; double support without torques "
                  f"within the limits: {d.double_infeasible} of {d.double_samples} samples",
                  flush=True)


if __name__ == "__main__":
    main()
