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
ground contacts of the feet the plan has on the ground (of a foot resting on a point the
plan has lifted, the plan's points only), and of a swing foot that lands early; a foot
the plan lifts is let go. A sliding contact is held along its normal, its
friction force ``s mu f_z``. In a simulation (``dt`` given) the contact constraint is the
contact step's: ``J a + J̇ v = -J v / dt``, a held contact's velocity is removed over the
tick, so the forces the QP plans are the forces the step applies and its friction cone
and CoP rows hold for them. A swing foot not yet down when the plan's landing has passed
is driven onto the ground by a landing task in the cost (:meth:`QPController._landing_task`).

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
_ROWS = {"flat": slice(0, 5, 2), "heel": slice(0, 3, 2), "toe": slice(0, 3, 2)}
"""A contact's rows of its frame's 6 x nv Jacobian: x, z (and pitch, flat)."""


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
        dt: the contact step's length [s], if the controller is to plan its forces:
            the held contacts' constraint becomes ``G a + Gdot v = -G v / dt``, the
            velocity a held contact has is removed over the tick, as the contact step
            (:mod:`bipedopt.simulate.contact`) removes it. None: ``G a + Gdot v = 0``.
    """

    name = "qp"

    def __init__(self, robot, kp: float = KP, kd: float = KD,
                 torque_weight: float = TORQUE_WEIGHT, mu: float | None = None,
                 dt: float | None = None):
        self.robot = robot
        self.kp, self.kd, self.torque_weight = float(kp), float(kd), float(torque_weight)
        self.mu = robot.friction if mu is None else float(mu)
        self.contact_rate = 0.0 if dt is None else 1.0 / float(dt)  # [1/s]
        self.data = robot.model.createData()
        self._layouts: dict[tuple, _Layout] = {}
        self._rows: dict[ContactSet, np.ndarray] = {}
        nv, na = robot.model.nv, len(robot.actuated_v)
        self.nv, self.na = nv, na
        self._zero_a = np.zeros(nv)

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
        layout = self._layout(contacts)
        A, b = self._equalities(q, v, layout, kin)
        a_star = (reference.a + self.kd * (reference.v - v) + self.kp * (reference.q - q))
        H = layout.H
        g = -np.concatenate([a_star, self.torque_weight * reference.tau, layout.zero_lambda])
        if reference.landing is not None and reference.landing[0] not in layout.sides:
            H = H.copy()
            self._landing_task(v, reference.landing, H, g, kin)
        solver = layout.solver
        if layout.fresh:  # (small, scaled QPs: no equilibration, as the distribution QP)
            solver.init(H, g, A, b, layout.C, layout.lo, layout.up,
                        compute_preconditioner=False)
            layout.fresh = False
        else:
            solver.update(H, g, A, b, layout.C, layout.lo, layout.up)
        solver.solve()
        info = solver.results.info
        x = np.array(solver.results.x)
        limit = self.robot.torque_limit
        if not np.isfinite(x).all():
            return Command(np.clip(reference.tau, -limit, limit), info.status.name,
                           int(info.iter))
        tau = np.minimum(np.maximum(x[self.nv:self.nv + self.na], -limit), limit)
        status = "solved" if info.status == _SOLVED else info.status.name
        return Command(tau, status, int(info.iter))

    def _equalities(self, q, v, layout: _Layout, kin=None):
        r"""The tick's equalities A x = b (variables a, Gamma, lambda): eqs. (1), (2).

        .. math::

            M a - S^\top \Gamma - J^\top T \lambda = -n(q, v), \qquad
            G a = -\dot G v - G v / dt,

        G the held rows of each contact's Jacobian J (a sliding contact: its normal rows)
        and T its force map (wrench = T lambda); the last term only with ``dt``.
        """
        model, data, nv, na = self.robot.model, self.data, self.nv, self.na
        if kin is None:
            pin.computeJointJacobians(model, data, q)
            pin.updateFramePlacements(model, data)
            M = symmetric(pin.crba(model, data, q))
            nle = pin.nonLinearEffects(model, data, q, v)
        else:
            M, nle = kin.M, kin.nle
        A, b = layout.A.copy(), np.empty(layout.A.shape[0])
        A[:nv, :nv] = M
        b[:nv] = -nle
        jacobians = [self._jacobian(fid, kin)[rows]
                     for fid, rows in zip(layout.frames, layout.rows, strict=True)]
        pin.forwardKinematics(model, data, q, v, self._zero_a)
        col, row = nv + na, nv
        for fid, rows, J, T, keep in zip(layout.frames, layout.rows, jacobians, layout.maps,
                                         layout.keep, strict=True):
            acc = pin.getFrameClassicalAcceleration(model, data, fid, _LWA).vector[rows]
            G = J[keep]
            width = len(G)  # forces: as many as held rows
            A[:nv, col:col + width] = -J.T if T is None else -(J.T @ T)
            A[row:row + width, :nv] = G
            b[row:row + width] = -acc[keep]
            if self.contact_rate:  # the held contact's velocity, removed over the tick
                b[row:row + width] -= self.contact_rate * (G @ v)
            col, row = col + width, row + width
        return A, b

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

        with J_p the point's (x, z) Jacobian rows. Once the reference asks for it
        (:attr:`~bipedopt.simulate.reference.Reference.landing`: the plan's landing has
        passed, :data:`~bipedopt.simulate.reference.LANDING_WINDOW`) a swing foot not yet
        down stops moving along the ground and descends at :data:`LANDING_SPEED`: the
        plan's own approach slows to zero velocity at the ground, so a foot a little behind
        it would never land.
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

    def _layout(self, contacts: tuple) -> _Layout:
        """The QP layout of a contact set (made once; later ticks warm-start its solver)."""
        layout = self._layouts.get(contacts)
        if layout is None:
            layout = self._layouts[contacts] = self._new_layout(contacts)
        return layout

    def _new_layout(self, contacts: tuple) -> _Layout:
        """The constant parts of the QP of a contact set, and its ProxSuite solver.

        Variables (a, Gamma, lambda); the cost's diagonal, the dynamics' torque block
        -S^T, the inequalities (cone rows, eqs. (29), (31), and the torque bounds).
        """
        robot, nv, na = self.robot, self.nv, self.na
        maps = [self._force_map(c, slide) for c, slide in contacts]
        C_lam = _block_diag([self._cone(c) @ T for (c, _), T in zip(contacts, maps,
                                                                        strict=True)])
        nc = C_lam.shape[1]
        n, n_eq = nv + na + nc, nv + sum(c.dim - (1 if slide else 0) for c, slide in contacts)
        H = np.diag(np.concatenate([np.ones(nv), np.full(na, self.torque_weight),
                                    np.full(nc, WRENCH_WEIGHT)]))
        A = np.zeros((n_eq, n))
        A[:nv, nv:nv + na] = -robot.S.T
        m = C_lam.shape[0]
        C = np.zeros((m + na, n))
        C[:m, nv + na:] = C_lam
        C[m:, nv:nv + na] = np.eye(na)
        limit = robot.torque_limit
        lo = np.concatenate([np.zeros(m), -limit])
        up = np.concatenate([np.full(m, np.inf), limit])
        return _Layout(
            frames=[robot.frame_ids[c.side][c.role] for c, _ in contacts],
            rows=[_ROWS[c.kind] for c, _ in contacts],
            maps=[T if slide else None for (_, slide), T in zip(contacts, maps, strict=True)],
            keep=[slice(1 if slide else 0, None) for _, slide in contacts],
            sides=frozenset(c.side for c, _ in contacts), H=H, A=A, C=C, lo=lo, up=up,
            zero_lambda=np.zeros(nc), solver=self._solver(n, n_eq, C.shape[0]))

    @staticmethod
    def _solver(n: int, n_eq: int, n_in: int):
        """A ProxSuite dense QP warm-started with the previous result."""
        solver = _dense.QP(n, n_eq, n_in)
        s = solver.settings
        s.eps_abs, s.eps_rel, s.verbose = EPS_ABS, 0.0, False
        s.max_iter = 200
        s.initial_guess = proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
        return solver


@dataclass
class _Layout:
    """The QP of one contact set: what does not change from tick to tick, and its solver.

    Attributes:
        frames: per contact the frame id of its rows.
        rows: per contact its rows of the frame's 6 x nv Jacobian.
        maps: per contact T, wrench = T lambda (:meth:`QPController._force_map`); None
            for a sticking contact (T = I).
        keep: per contact its rows held (a sliding contact: the normal ones).
        sides: the sides with a contact.
        H: the cost's Hessian without the landing task.
        A: the equality matrix with its torque block (the others are the tick's).
        C, lo, up: the inequalities lo <= C x <= up.
        zero_lambda: zeros, the cost's linear term in lambda.
        solver: the ProxSuite QP; ``fresh`` until its first init.
    """

    frames: list
    rows: list
    maps: list
    keep: list
    sides: frozenset
    H: np.ndarray
    A: np.ndarray
    C: np.ndarray
    lo: np.ndarray
    up: np.ndarray
    zero_lambda: np.ndarray
    solver: object
    fresh: bool = True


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
