"""Eqs. (1), (11), (28): the equations of motion with the contact wrenches."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from bipedopt.constraints.base import ConstraintFamily
from bipedopt.dynamics.contact import contact_jacobian


class Dynamics(ConstraintFamily):
    """``M a + h = S^T Γ + J^T λ`` at the NLP's samples, with the NLP's torques and wrenches.

    In the NLP these rows tie the double-support wrench variables (and the lifted
    single-support ones) to the base equations; certification evaluates the residual
    with Pinocchio's RNEA on what the optimizer claims at its samples.
    """

    name = "dynamics"
    equation = "eqs. (1), (11), (28)"
    unit = "N, N.m"
    kind = "equality"
    check = "samples"
    limit = False

    def sample_values(self, motion, claims, options):
        """Largest residual per NLP sample, and its location."""
        robot = motion.robot
        model, data = robot.model, robot.model.createData()
        values, where = [], []
        for i, s in enumerate(claims):
            contacts = motion.contacts(i)
            for k in range(s.q.shape[0]):
                h = pin.rnea(model, data, s.q[k], s.v[k], s.a[k])
                J = contact_jacobian(robot, s.q[k], contacts)
                r = h - robot.S.T @ s.torque[k] - J.T @ s.wrench[k]
                values.append(np.abs(r).max())
                where.append(f"{s.key}[{k}]")
        return values, where
