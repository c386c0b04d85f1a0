"""Eq. (32): the swing foot's heel and toe stay above the ground."""

from __future__ import annotations

from bipedopt.constraints.base import ConstraintFamily


class Clearance(ConstraintFamily):
    """Heel and toe heights >= 0 but for the points on the ground.

    The NLP keeps a margin at mid-phase samples (``options.clearance_margin``, tapered
    to zero where the foot touches down or lifts off); certification checks the height
    itself on the grid.
    """

    name = "clearance"
    equation = "eq. (32)"
    unit = "m"
    tolerance = 1e-7
    check = "grid"
    sampled = True

    def grid_values(self, grid):
        """Worst violation per grid sample."""
        return -grid.heights.min(axis=1)
