"""Closed-chain configuration of a phase from its independent coordinates (paper §4.2).

Everything is written in the paper's absolute coordinates
``[qf1, qf2, q1, q2, q3, q4, q5, x, y]`` (counter-clockwise angles, y up) and
mapped to Pinocchio's relative coordinates with the robot's linear map
``q = P q_paper`` (exact for positions, velocities and accelerations).

A supported leg's ankle follows from its foothold: ``ankle = point - R(qf) r_point``
with ``r_point`` the point's offset from the ankle in the foot frame. The hip
leg places the hip: ``hip = ankle - l1 u(q_shin) - l2 u(q_thigh)`` with
``u(θ) = (sin θ, -cos θ)``. Other supported legs close the chain by analytic
2-link inverse kinematics from the hip with the knee in front (flexion).

For the NLP the closed-chain legs' angles can instead be given (lifted variables):
:attr:`PhaseKinematics.closed_motion` then returns the holonomic closure residuals at
position, velocity and acceleration level (the closed leg's ankle on its foothold),
whose exact Hessians are far cheaper than those of the differentiated closed form.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from bipedopt.gait.catalog import LEG_COORDINATES, PAPER_ORDER, SIDES, Configuration

REACH_LIMIT = 0.999  # hip-ankle distance / (l1 + l2) allowed for closed-chain legs


def _down(theta):
    """Unit vector of a link hanging at absolute angle theta (CCW from -y)."""
    return ca.vertcat(ca.sin(theta), -ca.cos(theta))


def _clamp(c):
    return ca.fmax(-1.0 + 1e-9, ca.fmin(1.0 - 1e-9, c))  # finite acos derivative


def _rot(theta, r):
    c, s = ca.cos(theta), ca.sin(theta)
    return ca.vertcat(c * r[0] - s * r[1], s * r[0] + c * r[1])


@dataclass
class PhaseKinematics:
    """CasADi Functions of one phase configuration.

    Attributes:
        independent: names of the independent paper coordinates Θ.
        motion: Function ``[theta, dtheta, ddtheta, d] -> [q, v, a]`` in Pinocchio coordinates.
        configuration: Function ``[theta, d] -> [q_paper]``.
        reach: Function ``[theta, d] -> [r]``: hip-ankle distance over (l1 + l2) of every
            closed-chain leg (must stay <= REACH_LIMIT; empty when none).
        dependent: names of the closed-chain legs' (shin, thigh) paper coordinates Φ,
            the IK outputs (empty when no leg closes the chain).
        closed_motion: Function ``[theta, dtheta, ddtheta, phi, dphi, ddphi, d] ->
            [q, v, a, closure]`` (Pinocchio coordinates) with Φ given instead of solved;
            ``closure`` stacks, per closed leg, the ankle's offset from its foothold
            position and its velocity and acceleration (2 rows each, zero iff Φ, dΦ,
            ddΦ are the IK's up to the knee branch and 2 pi).
        dependent_motion: Function ``[theta, dtheta, ddtheta, d] -> [phi, dphi, ddphi]``:
            Φ and its derivatives from the closed form (the values ``closed_motion``'s
            closure rows select).
    """

    independent: tuple[str, ...]
    motion: ca.Function
    configuration: ca.Function
    reach: ca.Function
    dependent: tuple[str, ...] = ()
    closed_motion: ca.Function | None = None
    dependent_motion: ca.Function | None = None


class ChainKinematics:
    """Closed-chain kinematics of a planar biped's legs (the paper's geometry).

    Args:
        robot: a :class:`bipedopt.Biped`; leg lengths and foot geometry come from its model.
    """

    def __init__(self, robot):
        self.robot = robot
        self.l1 = robot.shin_length
        self.l2 = robot.thigh_length
        f = robot.foot
        self.offsets = {"heel": (-f.heel, -f.height), "toe": (f.toe, -f.height),
                        "sole": (0.0, -f.height)}
        self.P = robot.paper_to_model
        self._cache: dict = {}

    def point_x(self, point: str, step: int, d):
        """World x of a foothold point on footprint ``step`` (sole point at step * d)."""
        return step * d + self.offsets[point][0]

    def ankle(self, point: str, step: int, qf, d):
        """World ankle position of a foot whose ``point`` is on footprint ``step``."""
        p = ca.vertcat(self.point_x(point, step, d), 0.0)
        return p - _rot(qf, self.offsets[point])

    def leg_ik(self, hip, ankle):
        """Shin and thigh angles placing ``ankle`` from ``hip`` (knee forward), and L/(l1+l2)."""
        D = ankle - hip
        L = ca.sqrt(ca.sumsqr(D))
        phi = ca.atan2(D[0], -D[1])
        # The clamp only acts beyond full extension (infeasible: reach <= REACH_LIMIT),
        # where it keeps the solver's trial points finite.
        alpha = ca.acos(_clamp((self.l2**2 + L**2 - self.l1**2) / (2 * self.l2 * L)))
        beta = ca.acos(_clamp((self.l1**2 + L**2 - self.l2**2) / (2 * self.l1 * L)))
        return phi - beta, phi + alpha, L / (self.l1 + self.l2)

    def configuration(self, conf: Configuration, theta: dict, d, closed: dict | None = None):
        """Paper coordinates (9, SX) and reach ratios of ``conf`` for independent ``theta``.

        With ``closed`` (values of the closed legs' shin and thigh angles) those angles are
        taken as given instead of solved, and a third output stacks each closed leg's
        closure residual ``hip + l1 u(shin) + l2 u(thigh) - ankle`` (2 rows per leg).
        """
        q = {name: theta[name] for name in theta}
        for side, hold in conf.support.items():
            foot = LEG_COORDINATES[side][0]
            if hold.point == "sole":
                q[foot] = ca.SX(0.0)
        if conf.hip_leg is not None:
            foot, shin, thigh = LEG_COORDINATES[conf.hip_leg]
            hold = conf.support[conf.hip_leg]
            ankle = self.ankle(hold.point, hold.step, q[foot], d)
            hip = ankle - self.l1 * _down(q[shin]) - self.l2 * _down(q[thigh])
            q["x"], q["y"] = hip[0], hip[1]
        hip = ca.vertcat(q["x"], q["y"])
        reach, residual = [], []
        for side in self.closed_legs(conf):
            hold = conf.support[side]
            foot, shin, thigh = LEG_COORDINATES[side]
            ankle = self.ankle(hold.point, hold.step, q[foot], d)
            if closed is None:
                q[shin], q[thigh], r = self.leg_ik(hip, ankle)
            else:
                q[shin], q[thigh] = closed[shin], closed[thigh]
                r = ca.sqrt(ca.sumsqr(ankle - hip)) / (self.l1 + self.l2)
                residual.append(hip + self.l1 * _down(q[shin]) + self.l2 * _down(q[thigh])
                                - ankle)
            reach.append(r)
        qp = ca.vertcat(*(q[n] for n in PAPER_ORDER))
        if closed is None:
            return qp, ca.vertcat(*reach)
        return qp, ca.vertcat(*reach), ca.vertcat(*residual)

    @staticmethod
    def closed_legs(conf: Configuration) -> list[str]:
        """Supported sides that close the chain by IK (all but the hip leg)."""
        return [side for side in SIDES if side in conf.support and side != conf.hip_leg]

    def phase(self, conf: Configuration) -> PhaseKinematics:
        """The (cached) Functions of configuration ``conf``."""
        key = repr(conf)
        if key in self._cache:
            return self._cache[key]
        names = conf.independent()
        n = len(names)
        th, dth, ddth = ca.SX.sym("theta", n), ca.SX.sym("dtheta", n), ca.SX.sym("ddtheta", n)
        d = ca.SX.sym("d")
        qp, reach = self.configuration(conf, {nm: th[i] for i, nm in enumerate(names)}, d)
        J = ca.jacobian(qp, th)
        vp = J @ dth
        ap = J @ ddth + ca.jacobian(vp, th) @ dth
        P = ca.DM(self.P)
        extra = {}
        dep = tuple(n for side in self.closed_legs(conf) for n in LEG_COORDINATES[side][1:])
        if dep and conf.hip_leg is not None:
            m = len(dep)
            phi, dphi, ddphi = ca.SX.sym("phi", m), ca.SX.sym("dphi", m), ca.SX.sym("ddphi", m)
            qc, _, c = self.configuration(conf, {nm: th[i] for i, nm in enumerate(names)}, d,
                                          {nm: phi[i] for i, nm in enumerate(dep)})
            s, ds, dds = ca.vertcat(th, phi), ca.vertcat(dth, dphi), ca.vertcat(ddth, ddphi)
            Jc, Gc = ca.jacobian(qc, s), ca.jacobian(c, s)
            vc, cv = Jc @ ds, Gc @ ds
            ac = Jc @ dds + ca.jacobian(vc, s) @ ds
            cc = Gc @ dds + ca.jacobian(cv, s) @ ds
            # sort the rows by leg: [c, c', c''] of each closed leg
            closure = ca.vertcat(*(ca.vertcat(c[2 * j:2 * j + 2], cv[2 * j:2 * j + 2],
                                              cc[2 * j:2 * j + 2]) for j in range(m // 2)))
            sel = [PAPER_ORDER.index(n) for n in dep]
            extra = dict(
                dependent=dep,
                closed_motion=ca.Function(
                    "closed_motion", [th, dth, ddth, phi, dphi, ddphi, d],
                    [P @ qc, P @ vc, P @ ac, closure],
                    ["theta", "dtheta", "ddtheta", "phi", "dphi", "ddphi", "d"],
                    ["q", "v", "a", "closure"]),
                dependent_motion=ca.Function(
                    "dependent_motion", [th, dth, ddth, d], [qp[sel], vp[sel], ap[sel]],
                    ["theta", "dtheta", "ddtheta", "d"], ["phi", "dphi", "ddphi"]))
        kin = PhaseKinematics(
            independent=names,
            motion=ca.Function("motion", [th, dth, ddth, d], [P @ qp, P @ vp, P @ ap],
                               ["theta", "dtheta", "ddtheta", "d"], ["q", "v", "a"]),
            configuration=ca.Function("configuration", [th, d], [qp], ["theta", "d"], ["q_paper"]),
            reach=ca.Function("reach", [th, d], [reach], ["theta", "d"], ["reach"]),
            **extra,
        )
        self._cache[key] = kin
        return kin

    def independent_of(self, conf: Configuration, q_paper) -> np.ndarray:
        """Select the independent coordinates of ``conf`` from a full paper configuration."""
        idx = [PAPER_ORDER.index(n) for n in conf.independent()]
        return np.asarray(q_paper)[idx]
