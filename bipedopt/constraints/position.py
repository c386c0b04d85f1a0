"""Joint-angle limits of the URDF (the Hydroid's data give none)."""

from __future__ import annotations

import numpy as np

from bipedopt.constraints.base import ConstraintFamily

POSITION_TOLERANCE = 1e-6
"""Tolerance of the joint-angle limits on the grid [rad]: IPOPT's constraint tolerance,
since the NLP's position rows are these limits in radians, without a margin."""


class Position(ConstraintFamily):
    """Actuated joint angles within the URDF's finite limits."""

    name = "position"
    equation = "URDF limits"
    unit = "rad"
    tolerance = POSITION_TOLERANCE
    check = "grid"
    sampled = True

    def sample_rows(self, nlp, s):
        """The finite URDF limits of the actuated joints' angles, in radians, unmargined."""
        robot = nlp.robot
        iq = [int(robot.model.joints[j].idx_q) for j in robot.actuated_joint_ids]
        lo, hi = robot.position_limit[:, 0], robot.position_limit[:, 1]
        finite = np.isfinite(lo) & np.isfinite(hi) & (hi - lo < 100.0)
        if finite.any():
            sel = [iq[k] for k in np.flatnonzero(finite)]
            nlp.add(self.name, s.label, s.q[sel], lo[finite], hi[finite])

    def grid_values(self, grid):
        """Worst violation per grid sample."""
        robot = grid.robot
        lim = robot.position_limit
        lo = np.where(np.isfinite(lim[:, 0]), lim[:, 0], -np.inf)
        hi = np.where(np.isfinite(lim[:, 1]), lim[:, 1], np.inf)
        qa = grid.q[:, robot.actuated_v]
        return np.maximum((lo - qa).max(axis=1), (qa - hi).max(axis=1))
