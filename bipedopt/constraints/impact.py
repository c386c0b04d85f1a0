"""Eqs. (3)-(6): inelastic impacts, and the next phase starting at the post-impact state."""

from __future__ import annotations

import numpy as np

from bipedopt.constraints.base import ConstraintFamily
from bipedopt.dynamics.contact import contact_jacobian, contact_set


class Impact(ConstraintFamily):
    """After an impact the new contacts do not move, and the next phase starts there.

    In the NLP these are the rows of the lifted impact map ``M (v+ - v-) = J^T i``,
    ``J v+ = 0``. Certification recomputes the impact with Pinocchio numerics, checks that
    the contact velocity vanishes, and that the next phase of the step starts at the
    impact's configuration and velocity (the landing's: :class:`Periodicity`).
    """

    name = "impact"
    equation = "eqs. (3)-(6)"
    unit = "N.s, m/s"
    kind = "equality"
    check = "events"
    limit = False

    def event_values(self, event):
        """Violations at the impact, by label."""
        e = event.entry
        J = contact_jacobian(event.robot, e["q"], contact_set(event.transition.impact))
        out = {"post-impact contact velocity": np.abs(J @ e["result"].v_plus).max()}
        if not event.transition.swap:
            q1, v1, _ = event.motion.phase_motion(event.index + 1, np.array([0.0]))
            out["next phase starts at v+"] = np.abs(v1[0] - e["result"].v_plus).max()
            out["next phase starts at q"] = np.abs(q1[0] - e["q"]).max()
        return out
