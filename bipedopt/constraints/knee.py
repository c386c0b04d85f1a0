"""No knee counter-flexion: each knee bends one way only."""

from __future__ import annotations

from bipedopt.constraints.base import ConstraintFamily


class Knee(ConstraintFamily):
    """Knee flexion >= 0 (about +y, with the joint's sign)."""

    name = "knee"
    equation = "§5 (no counter-flexion)"
    unit = "rad"
    tolerance = 1e-8
    check = "grid"
    sampled = True

    def grid_values(self, grid):
        """Worst violation per grid sample."""
        robot = grid.robot
        model = robot.model
        knees = [model.joints[robot.joint_ids[s][1]].idx_q for s in ("left", "right")]
        sign = [robot.joint_sign(robot.joint_ids[s][1]) for s in ("left", "right")]
        return -(sign * grid.q[:, knees]).min(axis=1)
