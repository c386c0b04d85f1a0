"""The closed chain: every contact point stays on its foothold (holonomic closure)."""

from __future__ import annotations

from bipedopt.constraints.base import ConstraintFamily


class Closure(ConstraintFamily):
    """Contact points on their footholds at position, velocity and acceleration level.

    In the NLP, the rows tie the lifted closed-chain legs' angles to the foothold; on the
    grid, the motion's contact points must neither move nor leave their footprint.
    """

    name = "closure"
    equation = "§4.2"
    unit = "m, m/s, m/s^2"
    tolerance = 1e-8
    kind = "equality"
    check = "grid"
    limit = False

    def grid_values(self, grid):
        """Worst violation per grid sample."""
        return grid.closure
