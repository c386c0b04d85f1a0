"""Power limits of Table IV: ``|Γ_j q̇_j| <= P_max,j`` (relative joint speed)."""

from __future__ import annotations

from bipedopt.constraints.base import JointLimitFamily


class Power(JointLimitFamily):
    """Joint powers within their Table IV limits."""

    name = "power"
    equation = "Table IV"

    def limits(self, robot):
        """The printed limit of each actuated joint."""
        return robot.power_limit

    def expression(self, s):
        """The joint powers at an NLP sample."""
        return s.tau * s.joint_speed

    def joint_values(self, grid):
        """The limited quantity per grid sample and actuated joint."""
        return grid.torque * grid.joint_velocity
