"""Certification of a gait, independent of the NLP's expressions.

:func:`verify` re-evaluates the motion of a :class:`~bipedopt.GaitSolution` on a
grid much finer than the NLP's constraint samples and checks, with Pinocchio
numerics and the ProxSuite distribution QP:

* ``dynamics``: at the NLP samples, ``rnea(q, v, a) - S^T Γ - J^T λ`` with the NLP's
  torques and wrenches;
* ``distribution``: at the NLP's double-support samples, the ProxSuite QP on the
  final motion reproduces the NLP's torques (a limit the NLP holds within
  :data:`NEAR_ACTIVE` is kept at the NLP's value);
* ``closure``: contact points stay on their footholds (position, velocity, acceleration);
* ``torque``, ``velocity``, ``power``: Table IV limits (printed, unscaled) on the grid;
  ``position``: the URDF joint-angle limits (to :data:`POSITION_TOLERANCE`);
* ``contact``: unilateral, friction (μ) and CoP of every contact on the grid;
* ``clearance``: feet above the ground; ``knee``: no counter-flexion;
* ``impacts``: eqs. (3)-(6) (zero post-impact contact velocity, the next phase starts
  at v+), impulses in the friction cone (30) with their CoP in the sole (31), take-off
  velocities upward;
* ``periodicity``: the state after the landing, legs swapped (eq. 7) and shifted back
  by d, equals the state at t = 0.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from bipedopt.dynamics.contact import (
    contact_jacobian,
    contact_set,
    jacobian_rows,
)
from bipedopt.dynamics.distribution import distribute_batch, distribution_constraints
from bipedopt.optimize.evaluate import phase_motion, phase_numbers, swap_paper, transition_impacts
from bipedopt.optimize.problem import touchdown_points

SIDES = ("left", "right")
ROW_TOLERANCE = 1e-6
"""IPOPT's constraint tolerance on the NLP's normalised rows (``constr_viol_tol`` of
:data:`bipedopt.optimize.solve.DEFAULT_IPOPT`)."""
CONTACT_TOLERANCE = 1e-6
"""Tolerance of the contact family (unilateral, friction, CoP rows) on the grid, as a
fraction of the robot's weight m g (Hydroid: 4.4e-4 N): the relative tolerance of the
torque, velocity and power families (fractions of their limits). An absolute 1e-6 N
failed gaits whose rear-toe force, vanishing at take-off, dips to -3.8e-6 N between
two samples 0.001 of the phase apart (heel-toe 0.47 m/s, IPOPT at its acceptable level)."""
NEAR_ACTIVE = 1e-4
"""Relative distance to a Table IV limit within which the NLP's torque (or power) at a
double-support sample counts as at the limit in the ``distribution`` check: the QP's
bound there is the NLP's value. IPOPT stops with such rows active to within its
complementarity tolerance, and the QP, its bound exactly at the limit, then moves the
torque onto it. With one redundant direction weakly coupled to that joint, the other
torques move far more: heel-toe 0.9 m/s (paper knots) had the knee 6.2e-5 inside its limit
at a DS sample, and the QP's torques differed by 1.1e-3 N.m (9e-9 with the bound held).
This check is about which wrench the NLP picked; the limits themselves are checked on the grid."""
POSITION_TOLERANCE = ROW_TOLERANCE
"""Tolerance of the URDF joint-angle limits on the grid [rad]: IPOPT's constraint
tolerance, since the NLP's position rows are these limits in radians, without a
margin (unlike the torque, velocity and power rows, which keep 1 % free, and the knee's,
0.005 rad). At 1e-8 rad heel-toe 0.37 m/s failed, with the swing ankle 1.35e-8 rad past
its -1.6 rad limit at an NLP sample (3.95e-8 on the grid next to it): within what the
NLP allows there, so no added sample could fix it."""
SAMPLED = ("torque", "velocity", "power", "contact", "clearance", "knee", "position")
"""Families checked between the NLP's samples: fixed by adding samples there."""


@dataclass
class Check:
    """One certification check.

    Attributes:
        name: check family.
        value: the worst value found (a violation: <= tol passes).
        tol: tolerance.
        where: where the worst value occurs.
        unit: unit of value.
    """

    name: str
    value: float
    tol: float
    where: str = ""
    unit: str = ""

    @property
    def passed(self) -> bool:
        """Whether value <= tol."""
        return bool(self.value <= self.tol)


@dataclass
class VerificationReport:
    """Result of :func:`verify`: one :class:`Check` per family."""

    checks: dict[str, Check] = field(default_factory=dict)
    n: int = 0
    violations: dict[str, list[tuple[str, float, float]]] = field(default_factory=dict)

    def violation_samples(self, families=SAMPLED, per_phase: int = 4) -> set[tuple[str, float]]:
        """(phase key, tau) of the worst local violations of the sampled families."""
        out = set()
        for family in families:
            if family in self.checks and not self.checks[family].passed:
                pts = sorted(self.violations.get(family, []), key=lambda p: -p[2])
                for key in {p[0] for p in pts}:
                    chosen: list[float] = []
                    for k, tau, _ in pts:
                        if k == key and all(abs(tau - c) > 0.01 for c in chosen):
                            chosen.append(tau)
                        if len(chosen) == per_phase:
                            break
                    out |= {(key, round(t, 6)) for t in chosen}
        return out

    @property
    def passed(self) -> bool:
        """True when every check passes."""
        return all(c.passed for c in self.checks.values())

    def failures(self) -> list[str]:
        """One line per failing check."""
        return [f"{c.name}: {c.value:.3g} {c.unit} > {c.tol:.3g} at {c.where}"
                for c in self.checks.values() if not c.passed]

    def __str__(self) -> str:
        lines = [f"verification on {self.n} samples: {'PASSED' if self.passed else 'FAILED'}"]
        for c in self.checks.values():
            lines.append(f"  {'ok  ' if c.passed else 'FAIL'} {c.name:<13} {c.value:11.3e} "
                         f"(tol {c.tol:.1e} {c.unit}) {c.where}")
        return "\n".join(lines)


def _worst(report: VerificationReport, name: str, values, where, tol: float, unit: str) -> None:
    """Set the check ``name`` to the worst of ``values``.

    ``where`` locates it: one label per value, or a function of the worst one's index.
    """
    values = np.asarray(values, dtype=float).ravel()
    if values.size == 0:
        report.checks[name] = Check(name, -np.inf, tol, "no samples", unit)
        return
    k = int(np.argmax(values))
    label = where(k) if callable(where) else (where[k] if where else "")
    report.checks[name] = Check(name, float(values[k]), tol, label, unit)


def verify(solution, n: int = 2000) -> VerificationReport:
    """Certify ``solution`` on a grid of about ``n`` samples per step.

    Args:
        solution: a :class:`~bipedopt.GaitSolution`.
        n: number of grid samples (at least 10 x the NLP's constraint samples is
            advised; the default is ~40 x the paper's).

    Returns:
        The :class:`VerificationReport`; ``report.passed`` tells whether all holds.
    """
    problem = solution._problem()
    robot = problem.robot
    model, data = robot.model, robot.model.createData()
    x, v = np.asarray(solution.x), solution.speed
    report = VerificationReport(n=n)
    d, T_ds, T, _ = phase_numbers(problem, x, v)
    durations = problem.gait.durations(T_ds, T)
    starts = problem.gait.phase_starts(T_ds, T)
    act = robot.actuated_v

    # -- NLP samples: dynamics residual and distribution -------------------------------
    out = problem.functions["samples"](x, [v, 1.0])
    dyn, dyn_where, dist, dist_where = [], [], [], []
    for i, lay in enumerate(problem.phases):
        q_s, v_s, a_s, tau_s, lam_s = (np.array(out[5 * i + k]) for k in range(5))
        for k in range(q_s.shape[0]):
            h = pin.rnea(model, data, q_s[k], v_s[k], a_s[k])
            J = contact_jacobian(robot, q_s[k], lay.contacts)
            r = h - robot.S.T @ tau_s[k] - J.T @ lam_s[k]
            dyn.append(np.abs(r).max())
            dyn_where.append(f"{lay.key}[{k}]")
        weighted = lay.quadrature_w > 0  # constraint-only samples do not enter the cost
        q_s, v_s, a_s, tau_s = q_s[weighted], v_s[weighted], a_s[weighted], tau_s[weighted]
        if len(lay.contacts) > 1 and problem.options.distribution == "qp":
            # the NLP's per-sample problem: Table IV limits with the NLP's margin, met to
            # the NLP's row tolerance (a gait pressed against a limit in double support
            # leaves the QP a feasible set of about that width: exactly at the limit,
            # ProxSuite declares it infeasible); a limit the NLP's torque or power is
            # within NEAR_ACTIVE of is held at the NLP's value (see NEAR_ACTIVE)
            keep = (1.0 - problem.options.limit_margin) * (1.0 + ROW_TOLERANCE)
            nlp_limits = tuple(
                np.where(np.abs(used) >= (1.0 - NEAR_ACTIVE) * keep * limit,
                         np.minimum(np.abs(used), keep * limit), keep * limit)
                for used, limit in ((tau_s, robot.torque_limit),
                                    (tau_s * v_s[:, act], robot.power_limit)))
            qp = distribute_batch(robot, q_s, v_s, a_s, lay.contacts, limits=nlp_limits)
            for k, dd in enumerate(qp):
                dist.append(np.abs(dd.tau - tau_s[k]).max())
                dist_where.append(f"{lay.key}[{k}] ({dd.status})")
    _worst(report, "dynamics", dyn, dyn_where, 1e-6, "N, N.m")
    _worst(report, "distribution", dist, dist_where, 1e-3, "N.m")

    # -- dense grid ------------------------------------------------------------------
    # each family's worst value per grid sample (> its tolerance: violated); a check's
    # location is its worst sample's label (with the joint, or the failing families)
    lim = {"torque": robot.torque_limit, "velocity": robot.velocity_limit,
           "power": robot.power_limit}
    names = ("closure", "torque", "velocity", "power", "contact", "clearance", "knee",
             "position")
    viol: dict[str, list[np.ndarray]] = {k: [] for k in names}
    worst_joint: dict[str, list[np.ndarray]] = {k: [] for k in lim}
    pos_lo = np.where(np.isfinite(robot.position_limit[:, 0]), robot.position_limit[:, 0], -np.inf)
    pos_hi = np.where(np.isfinite(robot.position_limit[:, 1]), robot.position_limit[:, 1], np.inf)
    knees = [model.joints[robot.joint_ids[s][1]].idx_q for s in SIDES]
    knee_sign = np.array([robot.joint_sign(robot.joint_ids[s][1]) for s in SIDES])
    points_of_feet = [(s, p) for s in SIDES for p in ("heel", "toe")]
    feet = [robot.frame_ids[s][p] for s, p in points_of_feet]
    ground = _grounded(problem)
    keys, taus, labels, failing = [], [], [], []  # per grid sample
    limits = (robot.torque_limit, robot.power_limit)  # printed Table IV
    for i, lay in enumerate(problem.phases):
        m = max(20, int(round(n * durations[i] / T)))
        tau_grid = np.linspace(0.0, 1.0, m)
        q, qd, qdd = phase_motion(problem, x, v, i, tau_grid)
        contacts = lay.contacts
        C = distribution_constraints(robot, contacts)[0]
        # one foot: the base rows of eq. (1) fix its wrench (eq. (28)); two feet: the
        # ProxSuite distribution QP under the printed limits (or the paper's closed form)
        if problem.options.distribution == "paper" and len(contacts) > 1:
            from bipedopt.dynamics.distribution import paper_distribution

            ds = [paper_distribution(robot, *s, contacts) for s in zip(q, qd, qdd, strict=True)]
        else:
            ds = distribute_batch(robot, q, qd, qdd, contacts, limits=limits)
        tau = np.array([dd.tau for dd in ds])
        lam = np.array([dd.lam for dd in ds]).reshape(m, C.shape[1])
        anchors = _anchors(problem, robot, contacts, d)
        vel, acc, pos = _grid_kinematics(robot, data, q, qd, qdd, contacts,
                                         [fid for fid, _ in anchors] + feet)
        pos_err = np.zeros(m)
        for fid, anc in anchors:
            pos_err = np.maximum(pos_err, np.abs(pos[fid][:, [0, 2]] - anc).max(axis=1))
        viol["closure"].append(np.maximum(np.abs(np.hstack([vel, acc])).max(axis=1, initial=0.0),
                                          pos_err))
        rel = qd[:, act]
        for name, value in (("torque", tau), ("velocity", rel), ("power", tau * rel)):
            ratio = np.abs(value) / lim[name]
            viol[name].append(ratio.max(axis=1) - 1.0)
            worst_joint[name].append(ratio.argmax(axis=1))
        viol["contact"].append(-(lam @ C.T).min(axis=1, initial=np.inf))
        # heel and toe heights, but for the points on the ground: inside the phase those of
        # its support, at its ends also those of the neighbouring phases and of the impact
        heights = np.column_stack([pos[fid][:, 2] for fid in feet])
        for sel, tau_k in ((slice(0, 1), 0.0), (slice(1, m - 1), 0.5), (slice(m - 1, m), 1.0)):
            on = ground(i, tau_k)
            heights[sel, [j for j, pt in enumerate(points_of_feet) if pt in on]] = np.inf
        viol["clearance"].append(-heights.min(axis=1))
        viol["knee"].append(-(knee_sign * q[:, knees]).min(axis=1))
        qa = q[:, act]
        viol["position"].append(np.maximum((pos_lo - qa).max(axis=1), (qa - pos_hi).max(axis=1)))
        keys += [lay.key] * m
        taus.append(tau_grid)
        labels += [f"{lay.name} t={t:.4f}s" for t in starts[i] + durations[i] * tau_grid]
        failing += [dd.failing for dd in ds]
    taus = np.concatenate(taus)
    tols = {"closure": (1e-8, "m, m/s, m/s^2"), "torque": (1e-6, "(fraction of limit)"),
            "velocity": (1e-6, "(fraction of limit)"), "power": (1e-6, "(fraction of limit)"),
            "contact": (CONTACT_TOLERANCE * robot.total_mass * 9.81, "N, N.m"),
            "clearance": (1e-7, "m"), "knee": (1e-8, "rad"),
            "position": (POSITION_TOLERANCE, "rad")}

    def where(name):
        def label(k):
            if name in worst_joint:
                joint = int(np.concatenate(worst_joint[name])[k])
                return f"{labels[k]} {robot.actuated_joint_names[joint]}"
            return f"{labels[k]} {failing[k] or ''}" if name == "contact" else labels[k]
        return label

    for name, (tol, unit) in tols.items():
        values = np.concatenate(viol[name])
        _worst(report, name, values, where(name), tol, unit)
        report.violations[name] = [(keys[j], float(taus[j]), float(values[j]))
                                   for j in np.flatnonzero(values > tol)]

    # -- impacts and periodicity ---------------------------------------------------------
    imp_viol, imp_where = [], []
    for transition, e in zip([t for t in problem.gait.transitions if t.impact is not None],
                             transition_impacts(problem, x, v), strict=True):
        res = e["result"]
        contacts = contact_set(transition.impact)
        J = contact_jacobian(robot, e["q"], contacts)
        C, _, _ = distribution_constraints(robot, contacts)
        checks = {"post-impact contact velocity": np.abs(J @ res.v_plus).max(),
                  "impulse cone/CoP (30)-(31)": -(C @ res.impulse).min(initial=np.inf)}
        pin.computeJointJacobians(model, data, e["q"])
        phase = problem.gait.phases[problem.gait.transitions.index(transition)]
        for side, point in touchdown_points(transition, phase):
            Jp = pin.getFrameJacobian(model, data, robot.frame_ids[side][point],
                                      pin.LOCAL_WORLD_ALIGNED)
            checks[f"touch-down {side} {point} moving down"] = (Jp @ e["v_minus"])[2]
        for side, point in transition.takeoff:
            fid = robot.frame_ids[side][point]
            Jp = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
            checks[f"take-off {side} {point}"] = -(Jp @ res.v_plus)[2]
        # the next phase starts at v+ (the landing: after the leg swap, at t = 0)
        if transition.swap:
            q0, v0, _ = phase_motion(problem, x, v, 0, np.array([0.0]))
            q_sw = robot.from_paper(swap_paper(robot.to_paper(e["q"]), d))
            v_sw = robot.from_paper(swap_paper(robot.to_paper(res.v_plus)))
            checks["periodicity q"] = np.abs(q_sw - q0[0]).max()
            checks["periodicity v"] = np.abs(v_sw - v0[0]).max()
        else:
            idx = problem.gait.transitions.index(transition)
            q1, v1, _ = phase_motion(problem, x, v, idx + 1, np.array([0.0]))
            checks["next phase starts at v+"] = np.abs(v1[0] - res.v_plus).max()
            checks["next phase starts at q"] = np.abs(q1[0] - e["q"]).max()
        for label, value in checks.items():
            imp_viol.append(value)
            imp_where.append(f"{e['label']}: {label}")
    _worst(report, "impacts", imp_viol, imp_where, 1e-6, "N.s, m/s")
    return report


def _grid_kinematics(robot, data, q, v, a, contacts, frames):
    """Contact velocities and accelerations (N, nc) and frame positions on a grid.

    One forward pass per sample, with the calls of
    :func:`~bipedopt.dynamics.contact.contact_motion` (the contacts' rows resolved once).

    Returns:
        ``(velocity, acceleration, positions)``: positions maps each id of ``frames``
        to its world translations (N, 3) [m].
    """
    model = robot.model
    n = len(q)
    nc = sum(c.dim for c in contacts)
    vel, acc = np.zeros((n, nc)), np.zeros((n, nc))
    pos = {fid: np.zeros((n, 3)) for fid in frames}
    rows = jacobian_rows(robot, contact_set(contacts))
    world, oMf = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED, data.oMf
    for k in range(n):
        pin.forwardKinematics(model, data, q[k], v[k], a[k])
        pin.updateFramePlacements(model, data)
        for fid, sel, sl in rows:
            vel[k, sl] = pin.getFrameVelocity(model, data, fid, world).vector[sel]
            acc[k, sl] = pin.getFrameClassicalAcceleration(model, data, fid, world).vector[sel]
        for fid, p in pos.items():
            p[k] = oMf[fid].translation
    return vel, acc, pos


def _anchors(problem, robot, contacts, d):
    """(frame id, expected (x, z)) of each contact point on its foothold."""
    out = []
    lay = next(p for p in problem.phases if p.contacts == contacts)
    for side, hold in lay.configuration.support.items():
        x = problem.kinematics.point_x(hold.point, hold.step, d)
        out.append((robot.frame_ids[side][hold.point], np.array([float(x), 0.0])))
    return out


def _grounded(problem):
    """Function (phase index, tau) -> set of (side, point) that touch the ground."""
    from bipedopt.optimize.problem import _hold, _points_in_contact, _swapped

    gait = problem.gait
    sets = []
    before = _points_in_contact(_swapped(gait.landing.at))
    for i, phase in enumerate(gait.phases):
        tr = gait.transitions[i]
        after = _points_in_contact(tr.at.support) if tr.at is not None else set()
        if tr.impact is not None:
            after |= _points_in_contact({s: _hold(k) for s, k in tr.impact.items()})
        on = _points_in_contact(phase.configuration.support)
        sets.append((on, before, after))
        before = on | after

    def grounded(i, tau):
        on, before, after = sets[i]
        return on | (before if tau == 0.0 else set()) | (after if tau == 1.0 else set())

    return grounded
