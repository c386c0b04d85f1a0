"""Eq. (32): the swing foot's heel and toe stay above the ground."""

from __future__ import annotations

from bipedopt.constraints.base import ConstraintFamily
from bipedopt.gait.catalog import SIDES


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

    def sample_rows(self, nlp, s):
        """Heights of the heel and toe points not on the ground, above a tapered margin.

        The margin ``options.clearance_margin`` is tapered as 4 tau (1 - tau) to zero at
        the phase ends, where the foot touches down or lifts off.
        """
        for side in SIDES:
            for point in ("heel", "toe"):
                if (side, point) not in s.ground:
                    nlp.add(self.name, f"{s.label} {side} {point}",
                            nlp.point_height(side, point, s.q),
                            nlp.options.clearance_margin * 4 * s.fraction * (1 - s.fraction))

    def grid_values(self, grid):
        """Worst violation per grid sample."""
        return -grid.heights.min(axis=1)
