"""No knee counter-flexion: each knee bends one way only."""

from __future__ import annotations

import casadi as ca
import numpy as np

from bipedopt.constraints.base import ConstraintFamily
from bipedopt.gait.catalog import SIDES


class Knee(ConstraintFamily):
    """Knee flexion >= 0 (about +y, with the joint's sign)."""

    name = "knee"
    equation = "§5 (no counter-flexion)"
    unit = "rad"
    tolerance = 1e-8
    check = "grid"
    sampled = True

    def sample_rows(self, nlp, s):
        """Flexion >= ``options.knee_margin``; on a closed-chain leg also <= pi - the margin.

        The upper bound selects the inverse kinematics' branch among the solutions of the
        closure rows of a lifted closed-chain leg (the IK's flexion, pi minus the knee's
        interior angle, is always below pi).
        """
        robot, margin = nlp.robot, nlp.options.knee_margin
        knee_ids = [robot.joint_ids[side][1] for side in SIDES]
        knees = [robot.model.joints[j].idx_q for j in knee_ids]
        sign = ca.DM([robot.joint_sign(j) for j in knee_ids])  # flexion > 0 about +y
        ub = [np.pi - margin if side in s.closed else np.inf for side in SIDES]
        nlp.add(self.name, s.label, sign * s.q[knees] - margin, 0.0, np.array(ub))

    def grid_values(self, grid):
        """Worst violation per grid sample."""
        robot = grid.robot
        model = robot.model
        knees = [model.joints[robot.joint_ids[s][1]].idx_q for s in SIDES]
        sign = [robot.joint_sign(robot.joint_ids[s][1]) for s in SIDES]
        return -(sign * grid.q[:, knees]).min(axis=1)
