r"""Controllers of a simulated walk: the ProxSuite tracking QP and the open-loop replay.

:class:`QPController` solves at every control tick one small dense QP (ProxSuite's
``proxqp.dense.QP``, warm-started from the previous tick's solution of the same size)
over the joint accelerations a, the actuated torques Gamma and the contact wrenches
lambda of the contacts it holds:

.. math::

    \min_{a, \Gamma, \lambda}\;
    \tfrac12 \| a - a^\star \|^2 + \tfrac{w_\Gamma}{2} \| \Gamma - \Gamma_{ref} \|^2
    + \tfrac{\epsilon}{2} \| \lambda \|^2,
    \qquad a^\star = a_{ref} + K_d (v_{ref} - v) + K_p (q_{ref} - q),

subject to the contact dynamics ``M a + n = S^T Gamma + J^T lambda`` (eq. (1)) and
``J a + J̇ v = 0`` (eq. (2)); per contact ``f_z >= 0``, ``|f_x| <= mu f_z`` and, for a
flat foot, the centre of pressure within the sole (the rows of
:func:`bipedopt.dynamics.distribution.distribution_constraints`, eqs. (29), (31)); and
``|Gamma| <= Gamma_max`` (Table IV). The reference (q, v, a, Gamma) is the plan at the
phase variable's time (:mod:`bipedopt.simulate.reference`). The contacts it holds are the
ground contacts of the feet the plan has on the ground, and of a swing foot that lands
early; a foot the plan lifts is let go. A sliding contact is held along its normal, its
friction force ``s mu f_z``. Near the planned landing a swing foot not yet down is driven
onto the ground by a landing task in the cost (:meth:`QPController._landing_task`).

:class:`OpenLoopController` applies the planned torques alone.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
import proxsuite

from bipedopt.dynamics.contact import ContactSet, contact_set
from bipedopt.dynamics.distribution import distribution_constraints
from bipedopt.simulate.contact import symmetric

KP = 2500.0
"""Proportional gain [1/s^2] on every coordinate: a natural frequency of 50 rad/s (a
twentieth of the 1 kHz control rate)."""
KD = 100.0
"""Derivative gain [1/s]: critical damping (2 x 50 rad/s)."""
TORQUE_WEIGHT = 1e-4
"""w_Gamma [(rad/s^2)^2 / (N.m)^2]: a torque 10 N.m from the plan costs as much as an
acceleration 0.1 rad/s^2 from a*: the plan's torques break ties (the double-support
distribution) without holding the tracking back."""
WRENCH_WEIGHT = 1e-8
"""epsilon: keeps the QP strictly convex (lambda is fixed by a and Gamma already)."""
LANDING_SPEED = 0.05
"""[m/s] the descent speed the landing task asks of the swing foot's landing point."""
LANDING_GAIN = 60.0
"""[1/s] the landing task's velocity gain."""
LANDING_WEIGHT = 30.0
"""Weight of the landing task [(rad/s^2)^2 / (m/s^2)^2] against the joint tracking."""
EPS_ABS = 1e-8
"""ProxSuite's absolute accuracy [N, N.m, rad/s^2]."""

_dense = proxsuite.proxqp.dense
_SOLVED = proxsuite.proxqp.PROXQP_SOLVED
_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_ROWS = {"flat": [0, 2, 4], "heel": [0, 2], "toe": [0, 2]}


@dataclass(frozen=True)
class Command:
    """A controller's output at one tick.

    Attributes:
        tau: torques (na,) [N.m], actuated-joint order.
        status: ``"solved"``, ProxSuite's status name when it did not solve, or
            ``"open-loop"``.
        iterations: ProxSuite iterations (0 open loop).
    """

    tau: np.ndarray
    status: str
    iterations: int = 0


class OpenLoopController:
    """The planned torques alone (the reference's ``tau``)."""

    name = "open-loop"

    def __call__(self, q, v, reference, contacts, kin=None) -> Command:
        """The planned torques of ``reference``; the state is not looked at."""
        return Command(np.array(reference.tau, dtype=float), "open-loop")


class QPController:
    """The tracking QP of the module docstring.

    Args:
        robot: the :class:`bipedopt.Biped`.
        kp, kd: PD gains [1/s^2], [1/s].
        torque_weight: w_Gamma.
        mu: friction coefficient the controller honours (default: the robot's).
    """

    name = "qp"

    def __init__(self, robot, kp: float = KP, kd: float = KD,
                 torque_weight: float = TORQUE_WEIGHT, mu: float | None = None):
        self.robot = robot
        self.kp, self.kd, self.torque_weight = float(kp), float(kd), float(torque_weight)
        self.mu = robot.friction if mu is None else float(mu)
        self.data = robot.model.createData()
        self._solvers: dict[tuple, object] = {}
        self._rows: dict[ContactSet, np.ndarray] = {}
        nv, na = robot.model.nv, len(robot.actuated_v)
        self.nv, self.na = nv, na

    def __call__(self, q, v, reference, contacts, kin=None) -> Command:
        """Torques at state (q, v) tracking ``reference`` holding ``contacts``.

        Args:
            q: the configuration the controller sees.
            v: the velocity it sees.
            reference: the :class:`~bipedopt.simulate.reference.Reference`.
            contacts: (Contact, slide) pairs; a sliding contact (slide = +1 / -1: the
                friction force along +x / -x) is held along its normal only, its
                tangential force ``slide mu f_z``.
            kin: Pinocchio's terms of this very model at (q, v)
                (:class:`~bipedopt.simulate.contact.Kinematics`), if already computed.
        """
        contacts = tuple((c, int(slide)) for c, slide in contacts)
        M, nle, B, G, drift, C_lam = self._terms(q, v, contacts, kin)
        a_star = (reference.a + self.kd * (reference.v - v) + self.kp * (reference.q - q))
        H, g, A, b, C, lo, up = self._qp(M, nle, B, G, drift, C_lam, a_star, reference.tau)
        if reference.landing is not None and reference.landing[0] not in {
                c.side for c, _ in contacts}:
            self._landing_task(v, reference.landing, H, g, kin)
        solver, fresh = self._solver(contacts, H.shape[0], A.shape[0], C.shape[0])
        if fresh:  # (small, scaled QPs: no equilibration, as the distribution QP)
            solver.init(H, g, A, b, C, lo, up, compute_preconditioner=False)
        else:
            solver.update(H, g, A, b, C, lo, up)
        solver.solve()
        info = solver.results.info
        x = np.array(solver.results.x)
        limit = self.robot.torque_limit
        if not np.isfinite(x).all():
            return Command(np.clip(reference.tau, -limit, limit), info.status.name,
                           int(info.iter))
        tau = np.clip(x[self.nv:self.nv + self.na], -limit, limit)
        status = "solved" if info.status == _SOLVED else info.status.name
        return Command(tau, status, int(info.iter))

    def _terms(self, q, v, contacts, kin=None):
        """M, n(q, v) and per contact its force map B, rows G, drift G-dot v, cone rows."""
        model, data, robot = self.robot.model, self.data, self.robot
        if kin is None:
            pin.computeJointJacobians(model, data, q)
            pin.updateFramePlacements(model, data)
            M = symmetric(pin.crba(model, data, q))
            nle = pin.nonLinearEffects(model, data, q, v).copy()
        else:
            M, nle = kin.M, kin.nle
        fids = [robot.frame_ids[c.side][c.role] for c, _ in contacts]
        jacobians = [self._jacobian(fid, kin)[_ROWS[c.kind]]
                     for fid, (c, _) in zip(fids, contacts, strict=True)]
        pin.forwardKinematics(model, data, q, v, np.zeros(model.nv))
        B, G, drift, cones = [], [], [], []
        for fid, J, (c, slide) in zip(fids, jacobians, contacts, strict=True):
            acc = pin.getFrameClassicalAcceleration(model, data, fid, _LWA).vector[_ROWS[c.kind]]
            T = self._force_map(c, slide)  # wrench (fx, fz[, my]) = T lambda
            keep = slice(1 if slide else 0, None)
            B.append(J.T @ T)
            G.append(J[keep])
            drift.append(acc[keep])
            cones.append(self._cone(c) @ T)
        nv = model.nv
        return (M, nle, np.hstack(B) if B else np.zeros((nv, 0)),
                np.vstack(G) if G else np.zeros((0, nv)),
                np.concatenate(drift) if drift else np.zeros(0), _block_diag(cones))

    def _jacobian(self, fid: int, kin=None) -> np.ndarray:
        """The frame's 6 x nv Jacobian in world axes (from ``kin``, or this tick's data)."""
        if kin is not None:
            return kin.frames[fid][2]
        return pin.getFrameJacobian(self.robot.model, self.data, fid, _LWA)

    def _landing_task(self, v, landing, H, g, kin=None) -> None:
        r"""Add the landing task to the cost (in place): the landing point's approach.

        .. math::

            \tfrac{w}{2} \| J_p a + \dot J_p v - k (v_{land} - J_p v) \|^2,
            \qquad v_{land} = (0, -v_{down}),

        with J_p the point's (x, z) Jacobian rows. Near the planned landing
        (:attr:`~bipedopt.simulate.reference.Reference.landing`) a swing foot not yet down
        stops moving along the ground and descends at :data:`LANDING_SPEED`: the plan's
        own approach slows to zero velocity at the ground, so a foot a little behind it
        would never land, and one a little ahead would land moving along the ground.
        """
        model, data = self.robot.model, self.data
        side, role = landing
        fid = self.robot.frame_ids[side][role]
        J = self._jacobian(fid, kin)[[0, 2]]
        jdot_v = pin.getFrameClassicalAcceleration(model, data, fid, _LWA).vector[[0, 2]]
        target = LANDING_GAIN * (np.array([0.0, -LANDING_SPEED]) - J @ v) - jdot_v
        nv = self.nv
        H[:nv, :nv] += LANDING_WEIGHT * J.T @ J
        g[:nv] -= LANDING_WEIGHT * J.T @ target

    def _force_map(self, contact, slide: int) -> np.ndarray:
        """T with wrench = T lambda: identity sticking; sliding, f_x = slide mu f_z."""
        if not slide:
            return np.eye(contact.dim)
        T = np.eye(contact.dim)[:, 1:]
        T[0, 0] = slide * self.mu
        return T

    def _cone(self, contact) -> np.ndarray:
        """Rows C (wrench) >= 0 of one contact: unilateral, friction, CoP (eqs. (29), (31))."""
        key = contact_set([contact])
        if key not in self._rows:
            self._rows[key] = distribution_constraints(self.robot, key, self.mu)[0]
        return self._rows[key]

    def _qp(self, M, nle, B, G, drift, C_lam, a_star, tau_ref):
        """The QP's matrices (variables a, Gamma, lambda)."""
        nv, na = self.nv, self.na
        nc = B.shape[1]
        n = nv + na + nc
        w = np.concatenate([np.ones(nv), np.full(na, self.torque_weight),
                            np.full(nc, WRENCH_WEIGHT)])
        H = np.diag(w)
        g = -np.concatenate([a_star, self.torque_weight * tau_ref, np.zeros(nc)])
        A = np.zeros((nv + G.shape[0], n))
        A[:nv, :nv] = M
        A[:nv, nv:nv + na] = -self.robot.S.T
        A[:nv, nv + na:] = -B
        A[nv:, :nv] = G
        b = np.concatenate([-nle, -drift])
        m = C_lam.shape[0]
        C = np.zeros((m + na, n))
        C[:m, nv + na:] = C_lam
        C[m:, nv:nv + na] = np.eye(na)
        limit = self.robot.torque_limit
        lo = np.concatenate([np.zeros(m), -limit])
        up = np.concatenate([np.full(m, np.inf), limit])
        return H, g, A, b, C, lo, up

    def _solver(self, contacts: tuple, n: int, n_eq: int, n_in: int):
        """The ProxSuite QP of this contact set (made once; later ticks warm-start it)."""
        solver = self._solvers.get(contacts)
        if solver is not None:
            return solver, False
        solver = _dense.QP(n, n_eq, n_in)
        s = solver.settings
        s.eps_abs, s.eps_rel, s.verbose = EPS_ABS, 0.0, False
        s.max_iter = 200
        s.initial_guess = proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
        self._solvers[contacts] = solver
        return solver, True


def _block_diag(blocks) -> np.ndarray:
    """The block-diagonal matrix of ``blocks`` (0 x 0 if none)."""
    rows = sum(b.shape[0] for b in blocks)
    cols = sum(b.shape[1] for b in blocks)
    out = np.zeros((rows, cols))
    r = c = 0
    for b in blocks:
        out[r:r + b.shape[0], c:c + b.shape[1]] = b
        r, c = r + b.shape[0], c + b.shape[1]
    return out


__all__ = ["KD", "KP", "Command", "OpenLoopController", "QPController"]
