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
    """

    independent: tuple[str, ...]
    motion: ca.Function
    configuration: ca.Function
    reach: ca.Function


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

    def configuration(self, conf: Configuration, theta: dict, d):
        """Paper coordinates (9, SX) and reach ratios of ``conf`` for independent ``theta``."""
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
        reach = []
        for side in SIDES:
            hold = conf.support.get(side)
            if hold is None or side == conf.hip_leg:
                continue
            foot, shin, thigh = LEG_COORDINATES[side]
            q[shin], q[thigh], r = self.leg_ik(hip, self.ankle(hold.point, hold.step, q[foot], d))
            reach.append(r)
        return ca.vertcat(*(q[n] for n in PAPER_ORDER)), ca.vertcat(*reach)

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
        kin = PhaseKinematics(
            independent=names,
            motion=ca.Function("motion", [th, dth, ddth, d], [P @ qp, P @ vp, P @ ap],
                               ["theta", "dtheta", "ddtheta", "d"], ["q", "v", "a"]),
            configuration=ca.Function("configuration", [th, d], [qp], ["theta", "d"], ["q_paper"]),
            reach=ca.Function("reach", [th, d], [reach], ["theta", "d"], ["reach"]),
        )
        self._cache[key] = kin
        return kin

    def independent_of(self, conf: Configuration, q_paper) -> np.ndarray:
        """Select the independent coordinates of ``conf`` from a full paper configuration."""
        idx = [PAPER_ORDER.index(n) for n in conf.independent()]
        return np.asarray(q_paper)[idx]
