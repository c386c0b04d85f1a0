"""Take-off: the foot part that leaves the ground moves up just after the transition."""

from __future__ import annotations

import pinocchio as pin

from bipedopt.constraints.base import ConstraintFamily


class Takeoff(ConstraintFamily):
    """Vertical velocity >= 0 of each point that lifts off, just after its transition."""

    name = "takeoff"
    equation = "§4.4"
    unit = "N.s, m/s"
    check = "events"

    def crossing_rows(self, nlp, c):
        """The vertical velocity of each point that lifts off, just after the transition."""
        for side, point in c.transition.takeoff:
            nlp.add(self.name, f"{c.label} {side} {point}",
                    nlp.point_velocity(side, point, c.q, c.v_plus)[2])

    def event_values(self, event):
        """Violations at the impact, by label."""
        robot, model = event.robot, event.robot.model
        out = {}
        for side, point in event.transition.takeoff:
            Jp = pin.getFrameJacobian(model, event.data, robot.frame_ids[side][point],
                                      pin.LOCAL_WORLD_ALIGNED)
            out[f"take-off {side} {point}"] = -(Jp @ event.entry["result"].v_plus)[2]
        return out
