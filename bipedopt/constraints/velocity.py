"""Velocity limits of Table IV on the relative joint speeds: ``|q̇_j| <= q̇_max,j``."""

from __future__ import annotations

from bipedopt.constraints.base import JointLimitFamily


class Velocity(JointLimitFamily):
    """Relative joint speeds within their Table IV limits."""

    name = "velocity"
    equation = "Table IV"

    def limits(self, robot):
        """The printed limit of each actuated joint."""
        return robot.velocity_limit

    def expression(self, s):
        """The relative joint speeds at an NLP sample."""
        return s.joint_speed

    def joint_values(self, grid):
        """The limited quantity per grid sample and actuated joint."""
        return grid.joint_velocity
