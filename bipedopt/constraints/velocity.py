"""Velocity limits of Table IV on the relative joint speeds: ``|q̇_j| <= q̇_max,j``.

With ``ProblemOptions.limited_speeds == "absolute"`` (a what-if) they bound the absolute
angle rates of the links the joints drive instead.
"""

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
        """The relative joint speeds at an NLP sample (or the links' rates, see module)."""
        return s.joint_speed if s.limited_speed is None else s.limited_speed

    def joint_values(self, grid):
        """The limited quantity per grid sample and actuated joint."""
        return grid.limited_velocity
