"""Touch-down: the points that land move down (or not at all) just before the impact."""

from __future__ import annotations

import pinocchio as pin

from bipedopt.constraints.base import ConstraintFamily


class Touchdown(ConstraintFamily):
    """Vertical velocity <= 0 of each landing heel or toe just before its impact.

    Without it an impactless landing could approach from below the ground between the
    last samples (height 0 at the end with an upward velocity).
    """

    name = "touchdown"
    equation = "§4.4"
    unit = "N.s, m/s"
    check = "events"

    def crossing_rows(self, nlp, c):
        """Minus the vertical velocity of each landing heel or toe, just before the impact."""
        if c.transition.impact is None:
            return
        for side, point in nlp.gait.touchdown_points(c.index):
            nlp.add(self.name, f"{c.label} {side} {point}",
                    -nlp.point_velocity(side, point, c.q, c.v_minus)[2])

    def event_values(self, event):
        """Violations at the impact, by label."""
        robot, model = event.robot, event.robot.model
        out = {}
        for side, point in event.motion.gait.touchdown_points(event.index):
            Jp = pin.getFrameJacobian(model, event.data, robot.frame_ids[side][point],
                                      pin.LOCAL_WORLD_ALIGNED)
            out[f"touch-down {side} {point} moving down"] = (Jp @ event.entry["v_minus"])[2]
        return out
