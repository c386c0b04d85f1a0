"""The motion of one step as numbers: what certification, playback and simulation evaluate.

A :class:`GaitMotion` holds a step's spline parameters (one matrix per phase: rows are the
phase's independent coordinates, columns its knot positions then T_i times the end
slopes) with d, T_DS and T. From these alone, with the robot's model, it gives the
motion of every phase (closed-chain legs by 2-link inverse kinematics,
:mod:`bipedopt.gait.parametrization`), the torques and contact wrenches (Pinocchio
numerics: single support's unique wrench, double support's ProxSuite distribution QP or
the paper's closed form), the impacts at the transitions (eqs. (3)-(6)) and the leg swap
of eq. (7). Nothing here reads the optimizer's expressions or variables.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np

from bipedopt.dynamics.contact import contact_set, impact
from bipedopt.dynamics.distribution import distribute_batch, paper_distribution
from bipedopt.exceptions import SolutionFileError
from bipedopt.gait.catalog import LEG_SWAP, PAPER_ORDER, SIDES, Gait
from bipedopt.gait.parametrization import ChainKinematics
from bipedopt.gait.splines import basis
from bipedopt.gait.transcription import Knots
from bipedopt.robot.limits import distribution_limits

_KINEMATICS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def chain_kinematics(robot) -> ChainKinematics:
    """The robot's :class:`ChainKinematics` (its Functions built once per robot)."""
    kin = _KINEMATICS.get(robot)
    if kin is None:
        kin = _KINEMATICS[robot] = ChainKinematics(robot)
    return kin


def swap_paper(q_paper: np.ndarray, d: float = 0.0) -> np.ndarray:
    """Eq. (7) leg swap of a paper configuration, x shifted back by ``d``."""
    idx = {n: i for i, n in enumerate(PAPER_ORDER)}
    out = np.array([q_paper[idx[LEG_SWAP[n]]] for n in PAPER_ORDER])
    out[idx["x"]] -= d
    return out


@dataclass(frozen=True, eq=False)
class PhaseSamples:
    """What the optimizer claims at one phase's constraint samples (checked by certification).

    Attributes:
        key: the phase's knot key (``"ss"`` or ``"ds"``).
        fraction: the samples' normalised times in [0, 1].
        weights: their quadrature weights (0: a constraint-only sample).
        q, v, a: Pinocchio coordinates, velocities, accelerations (N x nq).
        torque: joint torques (N x na) [N.m].
        wrench: contact wrenches (N x nc) [N, N.m], in the phase's contact order.
    """

    key: str
    fraction: np.ndarray
    weights: np.ndarray
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    torque: np.ndarray
    wrench: np.ndarray

    FIELDS = ("fraction", "weights", "q", "v", "a", "torque", "wrench")

    def arrays(self, i: int) -> dict[str, np.ndarray]:
        """The samples as named arrays of phase ``i`` (for saving)."""
        return {f"nlp_{i}_{name}": getattr(self, name) for name in self.FIELDS}

    @classmethod
    def from_arrays(cls, key: str, i: int, arrays: dict) -> PhaseSamples:
        """Phase ``i``'s samples saved by :meth:`arrays`."""
        return cls(key, **{name: np.asarray(arrays[f"nlp_{i}_{name}"], dtype=float)
                           for name in cls.FIELDS})


@dataclass(frozen=True, eq=False)
class GaitMotion:
    """One step of a gait as spline parameters, evaluated numerically.

    Attributes:
        robot: the :class:`bipedopt.Biped`.
        gait: the :class:`~bipedopt.gait.catalog.Gait`.
        knots: knot counts per phase kind.
        d: step length [m].
        T_ds: double-support duration [s].
        T: step duration [s].
        params: per phase, the spline parameter matrix (coordinates x (knots + 2)).
    """

    robot: object
    gait: Gait
    knots: Knots
    d: float
    T_ds: float
    T: float
    params: tuple[np.ndarray, ...]

    @property
    def durations(self) -> list[float]:
        """Duration of each phase [s]."""
        return self.gait.durations(self.T_ds, self.T)

    @property
    def starts(self) -> list[float]:
        """Start time of each phase [s]."""
        return self.gait.phase_starts(self.T_ds, self.T)

    @property
    def ends(self) -> list[float]:
        """End time of each phase [s]."""
        return self.gait.phase_ends(self.T_ds, self.T)

    def contacts(self, i: int) -> tuple:
        """Contact set of phase ``i``."""
        return contact_set(self.gait.phases[i].configuration.contacts())

    def phase_motion(self, i: int, tau: np.ndarray):
        """q, v, a (N x nq, Pinocchio coordinates) of phase ``i`` at normalised times ``tau``."""
        phase = self.gait.phases[i]
        Ti = self.durations[i]
        E0, E1, E2 = basis(self.knots[phase.key], tau)
        Pm = self.params[i]
        motion = chain_kinematics(self.robot).phase(phase.configuration).motion.map(len(tau))
        q, qd, qdd = motion((Pm @ E0.T), (Pm @ E1.T) / Ti, (Pm @ E2.T) / Ti**2, self.d)
        return np.array(q).T, np.array(qd).T, np.array(qdd).T

    def anchors(self, i: int) -> list[tuple[int, np.ndarray]]:
        """(frame id, its (x, z) on the footprint) of each contact point of phase ``i``."""
        kin = chain_kinematics(self.robot)
        out = []
        for side, hold in self.gait.phases[i].configuration.support.items():
            x = kin.point_x(hold.point, hold.step, self.d)
            out.append((self.robot.frame_ids[side][hold.point], np.array([float(x), 0.0])))
        return out

    def distributions(self, i: int, q, v, a, distribution: str = "qp", limits=None) -> list:
        """Torques and wrenches of phase ``i`` at the states ``(q, v, a)``.

        One foot: the base rows of eq. (1) fix its wrench (eq. (28)). Two feet: the
        ProxSuite distribution QP under ``limits`` (torque, power), or the paper's closed
        form (eqs. (19), (26)) when ``distribution == "paper"``.
        """
        contacts = self.contacts(i)
        if distribution == "paper" and len(contacts) > 1:
            return [paper_distribution(self.robot, *s, contacts)
                    for s in zip(q, v, a, strict=True)]
        return distribute_batch(self.robot, q, v, a, contacts, limits=limits)

    def sample_counts(self, n: int) -> list[int]:
        """Samples per phase of a grid of about ``n`` per step (at least 8 each)."""
        return [max(8, int(round(n * Ti / self.T))) for Ti in self.durations]

    def samples(self, n: int = 400, distribution: str = "qp", limit_scale: float = 1.0,
                counts: list[int] | None = None,
                scaled_limits: tuple[str, ...] | None = None) -> dict:
        """Dense samples of one step (about ``n`` points, each phase's ends included).

        Double-support wrenches are the distribution QP's with the torque and power
        limits scaled by ``limit_scale`` (the scale the gait was solved at; of the limit
        cells ``scaled_limits`` only, None: all). ``counts``: the samples of each phase,
        evenly spread over it (default :meth:`sample_counts`).

        Returns:
            dict with ``t, q, v, a, tau, phase, foot_wrench, distributions, impulses``.
        """
        robot = self.robot
        limits = distribution_limits(robot, limit_scale, scaled_limits)
        out = {k: [] for k in ("t", "q", "v", "a", "tau", "phase")}
        wrench = {side: [] for side in SIDES}
        dists = []
        for i, count in enumerate(counts or self.sample_counts(n)):
            tau = np.linspace(0.0, 1.0, count)
            q, qd, qdd = self.phase_motion(i, tau)
            ds = self.distributions(i, q, qd, qdd, distribution, limits)
            dists.extend(ds)
            out["t"].append(self.starts[i] + self.durations[i] * tau)
            for key, value in (("q", q), ("v", qd), ("a", qdd)):
                out[key].append(value)
            out["tau"].append(np.array([dd.tau for dd in ds]))
            out["phase"].append(np.full(len(tau), self.gait.phases[i].name))
            for side in wrench:
                wrench[side].append(np.array([dd.wrenches[side] for dd in ds]))
        res = {k: np.concatenate(vs) for k, vs in out.items()}
        res["foot_wrench"] = {s: np.concatenate(w) for s, w in wrench.items()}
        res["distributions"] = dists
        res["impulses"] = self.impacts()
        return res

    def impacts(self) -> list[dict]:
        """Numeric impacts at every transition with an impact (Pinocchio, eqs. (3)-(6)).

        Each entry: ``index`` (of the transition), ``time``, ``label``, ``q``,
        ``v_minus``, ``v_plus``, ``result``
        (:class:`~bipedopt.dynamics.contact.ImpactResult`) and per side the impulse
        wrench (ix, iz, m_y) at the sole frame [N.s, N.m.s].
        """
        out = []
        for i, transition in enumerate(self.gait.transitions):
            if transition.impact is None:
                continue
            q, qd, _ = self.phase_motion(i, np.array([1.0]))
            res = impact(self.robot, q[0], qd[0], contact_set(transition.impact))
            entry = {"index": i, "time": self.ends[i],
                     "label": "landing" if transition.swap else
                     f"{self.gait.phases[i].key} end", "q": q[0], "v_minus": qd[0],
                     "v_plus": res.v_plus, "result": res}
            for side in SIDES:
                entry[side] = res.wrenches.get(side, np.zeros(3))
            out.append(entry)
        return out

    def swapped(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The state ``(q, v)`` at the landing, legs swapped (eq. (7)) and shifted back by d."""
        robot = self.robot
        return (robot.from_paper(swap_paper(robot.to_paper(q), self.d)),
                robot.from_paper(swap_paper(robot.to_paper(v))))

    def arrays(self) -> dict[str, np.ndarray]:
        """The parameters as named arrays (for saving; :meth:`from_arrays` reads them)."""
        return {"motion_numbers": np.array([self.d, self.T_ds, self.T]),
                **{f"motion_params_{i}": p for i, p in enumerate(self.params)}}

    @classmethod
    def from_arrays(cls, robot, gait: Gait, knots: Knots, arrays: dict) -> GaitMotion:
        """The motion saved by :meth:`arrays`."""
        d, T_ds, T = (float(x) for x in arrays["motion_numbers"])
        params = tuple(np.asarray(arrays[f"motion_params_{i}"], dtype=float)
                       for i in range(len(gait.phases)))
        for phase, p in zip(gait.phases, params, strict=True):
            shape = (len(phase.configuration.independent()), knots[phase.key] + 2)
            if p.shape != shape:
                raise SolutionFileError(
                    "the saved motion", f"its {phase.name} splines have shape {p.shape}, "
                    f"not {shape} ({knots[phase.key]} knots of {gait.name})",
                    "re-solve it with `bipedopt optimize` and save it again")
        return cls(robot, gait, knots, d, T_ds, T, params)


__all__ = ["GaitMotion", "PhaseSamples", "chain_kinematics", "swap_paper"]
