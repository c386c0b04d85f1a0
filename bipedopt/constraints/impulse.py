"""Eqs. (30)-(31) at impacts: impulses in the friction cone, their CoP in the sole."""

from __future__ import annotations

import numpy as np

from bipedopt.constraints.base import ConstraintFamily
from bipedopt.dynamics.contact import contact_set
from bipedopt.dynamics.distribution import distribution_constraints


class Impulse(ConstraintFamily):
    """Impact impulses: normal part >= 0 (non-strict), tangential inside μ, CoP in the sole.

    Non-strict because a rear toe that keeps contact through an impact cannot take an
    impulse inside the cone (:func:`bipedopt.analysis.rear_toe_impulse_ratios`).
    """

    name = "impulse"
    equation = "eqs. (30), (31)"
    unit = "N.s, m/s"
    check = "events"

    def event_values(self, event):
        """Violations at the impact, by label."""
        contacts = contact_set(event.transition.impact)
        C, _, _ = distribution_constraints(event.robot, contacts)
        value = -(C @ event.entry["result"].impulse).min(initial=np.inf)
        return {"impulse cone/CoP (30)-(31)": value}
