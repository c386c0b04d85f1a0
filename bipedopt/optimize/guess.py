"""The built-in initial guess: a kinematically plausible step at speed v.

How it is made (documented in docs/results.md) from the knobs of a start
(:class:`~bipedopt.optimize.starts.StartSpec`; the values below are the reference start's,
:data:`~bipedopt.optimize.starts.REFERENCE`):

The lengths below are the Hydroid's (legs l1 + l2 = 0.8 m, foot height 0.07 m); for
another robot they scale with its leg length L = l1 + l2.

1. step length ``d = (0.30 + 0.25 v) L / 0.8`` [m] (times ``step``) and step duration
   ``T = d / v``; the double support lasts 12 % (flat-foot) or 8 % (heel-toe) of the
   step (times ``ds``);
2. the hip moves at constant speed v and height ``H_f + 0.8875 L`` (0.78 m;
   ``hip_height``) from ``x = -d/2`` (t = 0) to ``x = d/2`` (t = T) (both shifted back by
   ``ds_centre`` times the double support's travel), the trunk upright (or leaning
   forward by ``trunk_lean``);
3. the feet: the front foot is flat (gait 1) or rotates about its heel from 0.15 rad to
   flat (gait 2) during double support; the rear foot rotates about its toe by up to
   -0.35 rad (both angles times ``foot_pitch``), then swings to its next footprint along
   a smooth path 5 cm (``clearance``) above the straight line, landing flat (gait 1) or
   on its heel (gait 2);
4. every leg is placed by 2-link inverse kinematics from the hip; the spline knot
   values are this reference at the knots and the end velocities its time derivatives
   (central differences).
"""

from __future__ import annotations

import numpy as np

from bipedopt.gait.catalog import PAPER_ORDER
from bipedopt.optimize.starts import (
    HEEL_ANGLE,
    REAR_ROLL,
    REFERENCE,
    REFERENCE_LEGS,
    STEP_BASE,
    STEP_SLOPE,
    StartSpec,
)


def _smooth(s):
    s = np.clip(s, 0.0, 1.0)
    return s * s * (3 - 2 * s)


class _Reference:
    """Reference whole-body motion of one step in paper coordinates, from a start's knobs.

    A factor of 1 multiplies exactly, and the upright trunk is ``0.0 - 0.0 = +0.0``: the
    reference start gives the same bits as the constants alone.
    """

    def __init__(self, problem, v: float, spec: StartSpec = REFERENCE):
        self.problem = problem
        self.kin = problem.kinematics
        self.heel_gait = "heel" in {c.kind for c in problem.phases[0].contacts}
        self.v = v
        legs = problem.robot.shin_length + problem.robot.thigh_length  # [m]
        self.hip_height = problem.robot.foot.height + spec.hip_height * legs
        self.d = (STEP_BASE + STEP_SLOPE * v) * legs / REFERENCE_LEGS * spec.step
        self.T = self.d / v
        self.T_ds = spec.ds_fraction("heel-toe" if self.heel_gait else "flat-foot") * self.T
        self.rear_roll = REAR_ROLL * spec.foot_pitch  # [rad]
        self.land_angle = HEEL_ANGLE * spec.foot_pitch if self.heel_gait else 0.0
        self.clearance = spec.clearance  # [m]
        self.hip_lag = spec.ds_centre * self.T_ds * v  # [m] behind the feet's midpoint at t = 0
        self.q5 = 0.0 - spec.trunk_lean  # [rad] (counter-clockwise from the upward vertical)

    def _ankle(self, point, step, qf):
        return np.array(self.kin.ankle(point, step, qf, self.d)).ravel()

    def feet(self, t):
        """(left ankle, left foot angle, right ankle, right foot angle) at time t."""
        T, T_ds = self.T, self.T_ds
        if t <= T_ds:
            s = t / T_ds
            if self.heel_gait:
                qf1 = self.land_angle * (1 - _smooth(s))
                left = self._ankle("heel", 0, qf1)
            else:
                qf1, left = 0.0, self._ankle("sole", 0, 0.0)
            qf2 = self.rear_roll * _smooth(s)
            right = self._ankle("toe", -1, qf2)
            return left, qf1, right, qf2
        s = (t - T_ds) / (T - T_ds)
        left = self._ankle("sole", 0, 0.0)
        start = self._ankle("toe", -1, self.rear_roll)
        if self.heel_gait:
            end = self._ankle("heel", 1, self.land_angle)
        else:
            end = self._ankle("sole", 1, 0.0)
        w = _smooth(s)
        right = (1 - w) * start + w * end
        right[1] += self.clearance * np.sin(np.pi * s)
        qf2 = self.rear_roll + (self.land_angle - self.rear_roll) * _smooth(1.6 * s)
        return left, 0.0, right, qf2

    def q(self, t) -> np.ndarray:
        """Full paper configuration at time t."""
        hip = np.array([-self.d / 2 - self.hip_lag + self.v * t, self.hip_height])
        left, qf1, right, qf2 = self.feet(t)
        q1, q2, _ = (float(x) for x in self.kin.leg_ik(hip, left))
        q4, q3, _ = (float(x) for x in self.kin.leg_ik(hip, right))
        values = dict(qf1=qf1, qf2=qf2, q1=q1, q2=q2, q3=q3, q4=q4, q5=self.q5, x=hip[0], y=hip[1])
        return np.array([values[n] for n in PAPER_ORDER])

    def qdot(self, t, side: int = 0) -> np.ndarray:
        """Time derivative; ``side`` -1/+1 for one-sided differences at a phase boundary."""
        h = 1e-5
        if side < 0:
            return (self.q(t) - self.q(t - h)) / h
        if side > 0:
            return (self.q(t + h) - self.q(t)) / h
        return (self.q(t + h) - self.q(t - h)) / (2 * h)


def initial_guess(problem, v: float, spec: StartSpec | None = None) -> np.ndarray:
    """The built-in initial guess of ``problem``'s decision vector at speed ``v`` [m/s].

    Args:
        problem: the :class:`~bipedopt.optimize.problem.GaitProblem`.
        v: walking speed [m/s].
        spec: the start (:class:`~bipedopt.optimize.starts.StartSpec`); default: the
            reference step.
    """
    ref = _Reference(problem, v, REFERENCE if spec is None else spec)
    x = np.zeros(problem.nx)
    x[problem.block("d").slice] = ref.d
    x[problem.block("T_ds").slice] = ref.T_ds
    q_T = ref.q(ref.T - 1e-9)
    for k, label in enumerate(problem.block("landing.q").labels):
        x[problem.block("landing.q").start + k] = q_T[PAPER_ORDER.index(label.split("(")[0])]
    bounds = [(0.0, ref.T_ds), (ref.T_ds, ref.T)]
    for lay, (t0, t1) in zip(problem.phases, bounds, strict=True):
        idx = [PAPER_ORDER.index(n) for n in lay.independent]
        key = lay.key
        x[problem.block(f"{key}.end_velocity").slice] = ref.qdot(t1 - 1e-7, side=-1)[idx]
        names = problem.block(f"{key}.end").labels if problem.has_block(f"{key}.end") else []
        for k, label in enumerate(names):
            x[problem.block(f"{key}.end").start + k] = ref.q(t1 - 1e-9)[
                PAPER_ORDER.index(label.split("(")[0])]
        if problem.has_block(f"{key}.knots"):
            n = lay.n_knots
            values = [ref.q(t0 + (t1 - t0) * j / (n - 1))[idx] for j in range(1, n - 1)]
            x[problem.block(f"{key}.knots").slice] = np.concatenate(values)
    from bipedopt.optimize.refine import fill_wrenches

    return fill_wrenches(problem, problem.complete(np.clip(x, problem.lbx, problem.ubx), v), v)

