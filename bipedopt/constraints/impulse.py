"""Eqs. (30)-(31) at impacts: impulses in the friction cone, their CoP in the sole."""

from __future__ import annotations

import casadi as ca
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

    def crossing_rows(self, nlp, c):
        """``C i >= 0`` of the impulses; with ``rear_toe_impulse="zero"`` a rear toe's i = 0.

        A rear toe that keeps contact through the impact cannot take an impulse inside
        the friction cone (|i_x / i_z| ~ (L_f - l_f) / H_f = 2 > mu), so its cone rows --
        which then admit only i = 0 and have no interior -- may be replaced by the
        equivalent equality.
        """
        if c.contacts is None:
            return
        label = f"{c.label} impulse"
        C, _, _ = distribution_constraints(nlp.robot, c.contacts)
        keep = np.ones(C.shape[0], dtype=bool)
        start, row = 0, 0
        for contact in c.contacts:
            n_rows = 5 if contact.kind == "flat" else 3
            if contact.kind == "toe" and len(c.contacts) > 1 and \
                    nlp.options.rear_toe_impulse == "zero":
                nlp.add(self.name, f"{label} {contact.side} toe = 0",
                        c.impulse[start:start + contact.dim], 0.0, 0.0)
                keep[row:row + n_rows] = False
            start += contact.dim
            row += n_rows
        nlp.add(self.name, label, ca.DM(C[keep]) @ c.impulse)

    def event_values(self, event):
        """Violations at the impact, by label."""
        contacts = contact_set(event.transition.impact)
        C, _, _ = distribution_constraints(event.robot, contacts)
        value = -(C @ event.entry["result"].impulse).min(initial=np.inf)
        return {"impulse cone/CoP (30)-(31)": value}
