"""Torque limits of Table IV: ``|Γ_j| <= Γ_max,j``."""

from __future__ import annotations

from bipedopt.constraints.base import JointLimitFamily


class Torque(JointLimitFamily):
    """Joint torques within their Table IV limits."""

    name = "torque"
    equation = "Table IV"

    def limits(self, robot):
        """The printed limit of each actuated joint."""
        return robot.torque_limit

    def expression(self, s):
        """The joint torques at an NLP sample."""
        return s.tau

    def joint_values(self, grid):
        """The limited quantity per grid sample and actuated joint."""
        return grid.torque
