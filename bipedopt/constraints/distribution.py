"""The double-support redundancy: at each sample the NLP's wrench is the distribution QP's."""

from __future__ import annotations

import numpy as np

from bipedopt.constraints.base import ConstraintFamily
from bipedopt.dynamics.distribution import distribute_batch
from bipedopt.robot.limits import limit_factors

ROW_TOLERANCE = 1e-6
"""IPOPT's constraint tolerance on the NLP's normalised rows (``constr_viol_tol``)."""
NEAR_ACTIVE = 1e-4
"""Relative distance to a Table IV limit within which the NLP's torque (or power) at a
double-support sample counts as at the limit: the QP's bound there is the NLP's value.

IPOPT stops with such rows active to within its complementarity tolerance; the QP, its
bound exactly at the limit, then moves the torque onto it, and with one redundant
direction weakly coupled to that joint the other torques move far more than the
tolerance of this check. The check is about which wrench the NLP picked; the limits
themselves are checked on the grid."""


class Distribution(ConstraintFamily):
    """The per-sample problem min ΓᵀΓ (eqs. (19), (26) with eq. (29)) gives the NLP's torques.

    Checked at the NLP's weighted double-support samples with ProxSuite, under the NLP's
    limits: Table IV times the limit scale s with the NLP's margin, met to the NLP's row
    tolerance (a gait pressed against a limit leaves the QP a feasible set about that wide),
    a limit the NLP is within :data:`NEAR_ACTIVE` of held at the NLP's value. Only for
    ``distribution="qp"``: the paper's closed form is the NLP's own expression.
    """

    name = "distribution"
    equation = "eqs. (19), (26)"
    unit = "N.m"
    tolerance = 1e-3
    kind = "equality"
    check = "samples"
    limit = False
    scaled = True

    def sample_values(self, motion, claims, options, limit_scale: float = 1.0):
        """Largest torque difference per weighted double-support sample, and its location.

        ``limit_scale``: the scale s of the limits the NLP was solved at (its limits are
        ``s (1 - margin)`` times Table IV; s of the cells ``options.scaled_limits`` only).
        """
        robot = motion.robot
        act = robot.actuated_v
        values, where = [], []
        if options.distribution != "qp":
            return values, where
        keep = {name: limit_factors(robot, name, limit_scale, options.scaled_limits)
                * (1.0 - options.limit_margin) * (1.0 + ROW_TOLERANCE)
                for name in ("torque", "power")}
        for i, s in enumerate(claims):
            contacts = motion.contacts(i)
            if len(contacts) < 2:
                continue
            weighted = s.weights > 0  # constraint-only samples do not enter the cost
            q, v, a, tau = s.q[weighted], s.v[weighted], s.a[weighted], s.torque[weighted]
            limits = tuple(
                np.where(np.abs(used) >= (1.0 - NEAR_ACTIVE) * keep[name] * limit,
                         np.minimum(np.abs(used), keep[name] * limit), keep[name] * limit)
                for name, used, limit in (("torque", tau, robot.torque_limit),
                                          ("power", tau * v[:, act], robot.power_limit)))
            for k, dd in enumerate(distribute_batch(robot, q, v, a, contacts, limits=limits)):
                values.append(np.abs(dd.tau - tau[k]).max())
                where.append(f"{s.key}[{k}] ({dd.status})")
        return values, where
