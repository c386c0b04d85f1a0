"""Test helpers: kinematically consistent states of the planar biped.

Postures are built in the paper's absolute coordinates ``[qf1, qf2, q1, q2, q3, q4, q5,
x, y]`` (Appendix A): the front (left) foot is put on the ground at x = 0, the hip
follows from the front leg's angles and the rear (right) leg is closed onto its ground
point by 2-link inverse kinematics (knee flexed forward). Velocities and accelerations
are projected into the null space of the contact Jacobian so that J v = 0 and
J a + J̇ v = 0.
"""

from __future__ import annotations

import numpy as np

from bipedopt.dynamics.contact import contact_drift, contact_jacobian, contact_set


def _two_link_ik(hip, ankle, l_thigh, l_shin):
    """Absolute (paper) thigh and shin angles putting the ankle at ``ankle``, knee forward."""
    r = np.asarray(ankle) - np.asarray(hip)
    dist = np.hypot(*r)
    if dist >= l_thigh + l_shin:
        raise ValueError(f"leg cannot reach: distance {dist:.3f} m")
    alpha = np.arctan2(r[0], -r[1])  # angle of hip->ankle from the downward vertical
    beta_thigh = np.arccos((l_thigh**2 + dist**2 - l_shin**2) / (2 * l_thigh * dist))
    beta_shin = np.arcsin(l_thigh * np.sin(beta_thigh) / l_shin)
    return alpha + beta_thigh, alpha - beta_shin


def _ankle_from_point(point, qf, offset_forward, H_f):
    """Ankle position of a foot at angle ``qf`` whose point ``offset_forward`` of the sole
    point (along the sole; -l_f heel, 0 sole point, L_f - l_f toe) is at ``point``."""
    c, s = np.cos(qf), np.sin(qf)
    sole = np.asarray(point) - offset_forward * np.array([c, s])
    return sole - H_f * np.array([s, -c])  # sole = ankle + H_f (sin qf, -cos qf), eq. (A9)


def double_support_posture(robot, front="flat", *, q1=0.25, q2=0.35, q5=0.05, qf1=None,
                           qf2=-0.3, step=0.45):
    """Pinocchio q with the left (front) foot on the ground and the right toe at -step.

    Args:
        robot: the biped.
        front: ``"flat"`` (gait 1) or ``"heel"`` (gait 2) contact of the front foot.
        q1, q2: front shin and thigh absolute angles (paper, CCW) [rad].
        q5: trunk angle [rad].
        qf1: front foot angle (0 for flat; default 0.2 for heel) [rad].
        qf2: rear foot angle (< 0: heel up, rotating on the toe) [rad].
        step: horizontal distance from the front contact point back to the rear toe [m].
    """
    foot, l1, l2 = robot.foot, robot.shin_length, robot.thigh_length
    if front == "flat":
        qf1 = 0.0
        ankle1 = _ankle_from_point([0.0, 0.0], qf1, 0.0, foot.height)
    else:
        qf1 = 0.2 if qf1 is None else qf1
        ankle1 = _ankle_from_point([0.0, 0.0], qf1, -foot.heel, foot.height)
    hip = ankle1 - np.array([l2 * np.sin(q2) + l1 * np.sin(q1), -l2 * np.cos(q2) - l1 * np.cos(q1)])
    ankle2 = _ankle_from_point([-step, 0.0], qf2, foot.toe, foot.height)
    q3, q4 = _two_link_ik(hip, ankle2, l2, l1)
    return robot.from_paper([qf1, qf2, q1, q2, q3, q4, q5, hip[0], hip[1]])


def single_support_posture(robot, *, q1=0.0, q2=-0.05, q3=-0.2, q4=-0.4, q5=0.0, qf2=-0.1):
    """Pinocchio q with the left foot flat at the origin and the right foot in the air."""
    foot, l1, l2 = robot.foot, robot.shin_length, robot.thigh_length
    ankle1 = _ankle_from_point([0.0, 0.0], 0.0, 0.0, foot.height)
    hip = ankle1 - np.array([l2 * np.sin(q2) + l1 * np.sin(q1), -l2 * np.cos(q2) - l1 * np.cos(q1)])
    return robot.from_paper([0.0, qf2, q1, q2, q3, q4, q5, hip[0], hip[1]])


def null_space(J, tol=1e-10):
    """Orthonormal basis (nv x k) of the null space of J."""
    if J.shape[0] == 0:
        return np.eye(J.shape[1])
    _, s, Vt = np.linalg.svd(J)
    rank = int(np.sum(s > tol * max(1.0, s[0])))
    return Vt[rank:].T


def consistent_motion(robot, q, contacts, rng, *, v_scale=1.0, a_scale=1.0):
    """Random (v, a) with J v = 0 and J a + J̇ v = 0 (``a = N w - J^+ J̇ v``)."""
    J = contact_jacobian(robot, q, contacts)
    N = null_space(J)
    v = N @ (v_scale * rng.standard_normal(N.shape[1]))
    drift = contact_drift(robot, q, v, contacts)
    a = N @ (a_scale * rng.standard_normal(N.shape[1])) - np.linalg.pinv(J) @ drift
    return v, a


def motion_with_base_acceleration(robot, q, v, contacts, base_acc):
    """Consistent a whose base part (x, z, pitch) is closest to ``base_acc`` [m/s^2, rad/s^2]."""
    contacts = contact_set(contacts)
    J = contact_jacobian(robot, q, contacts)
    N = null_space(J)
    a0 = -np.linalg.pinv(J) @ contact_drift(robot, q, v, contacts)
    base = robot.base_v
    w = np.linalg.lstsq(N[base], np.asarray(base_acc) - a0[base], rcond=None)[0]
    return a0 + N @ w
