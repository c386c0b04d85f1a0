"""Periodicity: after the landing, legs swapped (eq. (7)), the step starts again."""

from __future__ import annotations

import numpy as np

from bipedopt.constraints.base import ConstraintFamily


class Periodicity(ConstraintFamily):
    """The landing's post-impact state, legs swapped and shifted back by d, is the state at 0.

    The NLP imposes it by construction (the first phase starts from the swapped landing);
    certification checks the motion it returned.
    """

    name = "periodicity"
    equation = "eq. (7)"
    unit = "N.s, m/s"
    kind = "equality"
    check = "events"
    limit = False

    def event_values(self, event):
        """Violations at the impact, by label."""
        if not event.transition.swap:
            return {}
        e = event.entry
        q0, v0, _ = event.motion.phase_motion(0, np.array([0.0]))
        q_sw, v_sw = event.motion.swapped(e["q"], e["result"].v_plus)
        return {"periodicity q": np.abs(q_sw - q0[0]).max(),
                "periodicity v": np.abs(v_sw - v0[0]).max()}
