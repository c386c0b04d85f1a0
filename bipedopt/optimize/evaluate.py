"""Numeric re-evaluation of a decision vector: dense motion, torques, wrenches, impulses.

The motion comes from the splines and the closed-chain kinematics of the problem;
torques and contact wrenches are recomputed with Pinocchio numerics (single
support: the unique solution; double support: the ProxSuite distribution QP, or
the paper's closed form for ``distribution="paper"``); impulses with the numeric
impact map. Nothing here reuses the NLP's force variables.
"""

from __future__ import annotations

import numpy as np

from bipedopt.dynamics.contact import contact_set, impact
from bipedopt.dynamics.distribution import distribute_batch, paper_distribution
from bipedopt.gait.catalog import LEG_SWAP, PAPER_ORDER
from bipedopt.gait.splines import basis


def phase_numbers(problem, x, v: float) -> tuple[float, float, float, list[np.ndarray]]:
    """(d, T_DS, T, [spline parameter matrix per phase]) of decision vector ``x``."""
    out = problem.functions["phase_params"](x, [v, 1.0])
    d, T_ds, T = (float(o) for o in out[:3])
    return d, T_ds, T, [np.array(m) for m in out[3:]]


def phase_motion(problem, x, v: float, i: int, tau: np.ndarray):
    """q, v, a (N x 9, Pinocchio) of phase ``i`` at normalised times ``tau``."""
    d, T_ds, T, params = phase_numbers(problem, x, v)
    Ti = problem.gait.durations(T_ds, T)[i]
    lay = problem.phases[i]
    E0, E1, E2 = basis(lay.n_knots, tau)
    Pm = params[i]
    motion = problem.kinematics.phase(lay.configuration).motion.map(len(tau))
    q, qd, qdd = motion((Pm @ E0.T), (Pm @ E1.T) / Ti, (Pm @ E2.T) / Ti**2, d)
    return np.array(q).T, np.array(qd).T, np.array(qdd).T


def _times(problem, x, v: float, n: int):
    d, T_ds, T, _ = phase_numbers(problem, x, v)
    durations = problem.gait.durations(T_ds, T)
    starts = problem.gait.phase_starts(T_ds, T)
    counts = [max(8, int(round(n * Ti / T))) for Ti in durations]
    return durations, starts, counts


def dense_samples(problem, x, v: float, n: int = 400, limit_scale: float = 1.0) -> dict:
    """Dense samples of one step (about ``n`` points, each phase's ends included).

    Double-support wrenches are the distribution QP's with the Table IV torque and
    power limits scaled by ``limit_scale`` (the scale the gait was solved at).

    Returns:
        dict with ``t, q, v, a, tau, phase, foot_wrench, distributions, impulses``.
    """
    robot = problem.robot
    durations, starts, counts = _times(problem, x, v, n)
    out = {k: [] for k in ("t", "q", "v", "a", "tau", "phase")}
    wrench = {"left": [], "right": []}
    dists = []
    for i, lay in enumerate(problem.phases):
        tau = np.linspace(0.0, 1.0, counts[i])
        q, qd, qdd = phase_motion(problem, x, v, i, tau)
        contacts = lay.contacts
        if problem.options.distribution == "paper" and len(contacts) > 1:
            ds = [paper_distribution(robot, *s, contacts) for s in zip(q, qd, qdd, strict=True)]
        else:
            ds = distribute_batch(robot, q, qd, qdd, contacts,
                                  limits=(limit_scale * robot.torque_limit,
                                          limit_scale * robot.power_limit))
        dists.extend(ds)
        out["t"].append(starts[i] + durations[i] * tau)
        out["q"].append(q)
        out["v"].append(qd)
        out["a"].append(qdd)
        out["tau"].append(np.array([dd.tau for dd in ds]))
        out["phase"].append(np.full(len(tau), lay.name))
        for side in wrench:
            wrench[side].append(np.array([dd.wrenches[side] for dd in ds]))
    res = {k: np.concatenate(vs) for k, vs in out.items()}
    res["foot_wrench"] = {s: np.concatenate(w) for s, w in wrench.items()}
    res["distributions"] = dists
    res["impulses"] = transition_impacts(problem, x, v)
    return res


def transition_impacts(problem, x, v: float) -> list[dict]:
    """Numeric impacts at every transition with an impact (Pinocchio, eqs. (3)-(6)).

    Each entry: ``time``, ``label``, ``q``, ``v_minus``, ``v_plus``, ``result``
    (:class:`~bipedopt.dynamics.contact.ImpactResult`) and per side the impulse
    wrench (ix, iz, m_y) at the sole frame [N.s, N.m.s].
    """
    robot = problem.robot
    _, T_ds, T, _ = phase_numbers(problem, x, v)
    ends = problem.gait.phase_ends(T_ds, T)
    out = []
    for i, transition in enumerate(problem.gait.transitions):
        if transition.impact is None:
            continue
        q, qd, _ = phase_motion(problem, x, v, i, np.array([1.0]))
        contacts = contact_set(transition.impact)
        res = impact(robot, q[0], qd[0], contacts)
        entry = {"time": ends[i], "label": "landing" if transition.swap else
                 f"{problem.phases[i].key} end", "q": q[0], "v_minus": qd[0],
                 "v_plus": res.v_plus, "result": res}
        for side in ("left", "right"):
            entry[side] = res.wrenches.get(side, np.zeros(3))
        out.append(entry)
    return out


def swap_paper(q_paper: np.ndarray, d: float = 0.0) -> np.ndarray:
    """Eq. (7) leg swap of a paper configuration, x shifted back by ``d``."""
    idx = {n: i for i, n in enumerate(PAPER_ORDER)}
    out = np.array([q_paper[idx[LEG_SWAP[n]]] for n in PAPER_ORDER])
    out[idx["x"]] -= d
    return out
