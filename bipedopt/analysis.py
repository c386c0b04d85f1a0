"""Analyses of the model that explain what the optimizer finds.

:func:`rear_toe_impulse_ratios`: at a landing impact (eqs. (4), (5)) the rear foot keeps
only its toe on the ground. The foot is light and the ankle transmits no impulsive
torque, so the toe impulse points almost along the toe-ankle line, whose slope is
``(L_f - l_f) / H_f`` = 2 for the Hydroid: far outside the friction cone (mu = 0.7).
Hence (30) can only hold with a (near) zero rear-toe impulse, i.e. feasible gaits land
so that the rear toe needs no impulse -- which is why (30) is imposed non-strictly.
"""

from __future__ import annotations

import numpy as np

from bipedopt.dynamics.contact import contact_set, impact
from bipedopt.gait.catalog import get_gait
from bipedopt.gait.parametrization import ChainKinematics


def rear_toe_impulse_ratios(robot=None, gait: str = "flat-foot", n: int = 300,
                            seed: int = 0) -> np.ndarray:
    """|i_x / i_z| of the rear-toe impulse over random landings with a positive i_z.

    Random landing configurations of ``gait`` (hip position, trunk and, for heel
    landings, foot angle; step length 0.2-0.6 m) and random pre-impact single-support
    velocities; the impact map of eq. (4) or (5) is
    solved with Pinocchio and the rear toe's impulse kept when its normal part is
    positive.

    Args:
        robot: a :class:`bipedopt.Biped` (default: the Hydroid).
        gait: gait whose landing is analysed.
        n: number of random landings tried.
        seed: random seed.

    Returns:
        The ratios (one per landing with i_z > 0).
    """
    from bipedopt.robot.biped import Biped

    robot = robot or Biped.hydroid()
    g = get_gait(gait)
    kin = ChainKinematics(robot)
    landing = g.landing
    land = kin.phase(landing.at)
    ss = kin.phase(g.phases[-1].configuration)
    contacts = contact_set(landing.impact)
    rear = next(c.side for c in contacts if c.kind == "toe")
    rng = np.random.default_rng(seed)
    ranges = {"q5": (-0.2, 0.2), "x": (None, None), "y": (0.70, 0.80), "qf2": (0.0, 0.3)}
    ratios = []
    for _ in range(n):
        d = rng.uniform(0.2, 0.6)
        theta = []
        for name in land.independent:
            lo, hi = ranges[name]
            theta.append(rng.uniform(0.3 * d, 0.7 * d) if name == "x" else rng.uniform(lo, hi))
        q_paper = np.array(land.configuration(theta, d)).ravel()
        if not np.all(np.isfinite(q_paper)) or np.max(np.array(land.reach(theta, d))) > 0.999:
            continue
        idx = [list(("qf1", "qf2", "q1", "q2", "q3", "q4", "q5", "x", "y")).index(nm)
               for nm in ss.independent]
        dtheta = rng.normal(scale=1.0, size=len(idx))
        q, v, _ = (np.array(o).ravel() for o in ss.motion(q_paper[idx], dtheta,
                                                           np.zeros(len(idx)), d))
        res = impact(robot, q, v, contacts)
        i_x, i_z = res.impulses[rear][:2]
        if i_z > 1e-9:
            ratios.append(abs(i_x / i_z))
    return np.array(ratios)
