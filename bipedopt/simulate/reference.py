"""The planned gait as a reference for every step of a walk: legs swapped, shifted, phased.

A :class:`~bipedopt.GaitSolution` describes one step: the ``left`` foot is the stance foot
and its footprint's sole point is at x = 0. Step k of a walk is that step with the legs
swapped k times (eq. (7)) and shifted to the stance footprint of step k. The plan is
tabulated once on a dense grid per phase (:meth:`~bipedopt.gait.motion.GaitMotion.samples`)
and interpolated linearly inside the phase that holds the query time, so the velocity and
acceleration jumps at the phase boundaries (impacts) stay sharp.

The phase variable of the tracking controller is the hip's forward position relative to
the stance footprint: the plan's hip x grows monotonically over the step, so it maps
one-to-one to the plan's time (:meth:`PlannedGait.phase_time`).
"""

from __future__ import annotations

from bisect import bisect_left, bisect_right
from dataclasses import dataclass

import numpy as np

from bipedopt.gait.catalog import FOOT_POINTS, SIDES
from bipedopt.gait.motion import swap_paper

GRID = 2000
"""Dense samples per planned step (about 0.2 ms apart at 0.43 s per step): linear
interpolation of q between them errs by at most (dt^2 / 8) |q''| < 1e-6 rad."""

OTHER = {"left": "right", "right": "left"}
_STATE = ("q", "v", "a", "tau")


@dataclass(frozen=True)
class Reference:
    """The planned state of one instant, in world coordinates.

    Attributes:
        step: index of the step (0: left foot is the stance foot).
        time: time within the step [s], in [0, T].
        phase: index of the plan's phase holding ``time``.
        q, v, a: Pinocchio coordinates, velocities, accelerations (nq,) each.
        tau: planned torques (na,) [N.m], in ``robot.actuated_joint_names`` order.
        support: side -> foot points the plan has on the ground (the side's set is empty
            for a swinging foot).
        landing: (side, frame role) of the swing foot's landing point once the plan is
            within :data:`LANDING_WINDOW` of the landing (or past it), else None.
    """

    step: int
    time: float
    phase: int
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    tau: np.ndarray
    support: dict[str, frozenset]
    landing: tuple[str, str] | None = None


LANDING_WINDOW = {"heel": 0.0, "sole": 0.0}
"""[s] before the planned landing, by landing point, from which the controller drives a
swing foot that is not down yet onto the ground (the landing task of
:mod:`bipedopt.simulate.controller`); at 0 only a foot late for the landing. Before the
planned landing the plan's own approach, tracked joint by joint, brings the foot to the
ground: its landing point slows to rest there along both axes. The landing task asks
instead that the point stop along the ground at once and descend at a constant speed;
imposed while the plan's foot still decelerates, it fights that deceleration with the
swing hip's torque, lifts the point and delays the landing."""


class PlannedGait:
    """A gait solution tabulated for tracking (see the module docstring).

    Args:
        sol: a :class:`~bipedopt.GaitSolution` with its motion.
        grid: dense samples per step.
    """

    def __init__(self, sol, grid: int = GRID):
        motion = sol._motion()
        self.robot = sol.robot
        self.gait = motion.gait
        self.T = float(motion.T)  # [s]
        self.d = float(motion.d)  # [m]
        samples = motion.samples(grid, sol.distribution)
        self.starts = np.array(motion.starts, dtype=float)
        self.ends = np.array(motion.ends, dtype=float)
        self._blocks = self._phase_blocks(motion, grid)
        self._tables = [self._table(samples, swap) for swap in (False, True)]
        self._rows = [np.hstack([table[key] for key in _STATE]) for table in self._tables]
        self._columns = self._state_columns()
        self._ends = [float(e) for e in self.ends]
        self._phase_times = [samples["t"][rows].tolist() for rows in self._blocks]
        self._supports = [[self._support(step, phase) for phase in range(len(self._blocks))]
                          for step in (0, 1)]
        self._landings = [self._landing_point(step) for step in (0, 1)]
        x = samples["q"][:, 0]  # the hip (base) x, relative to the stance footprint
        self._x = np.maximum.accumulate(x)
        self._x_time = samples["t"]
        self.hip_height_min = float(samples["q"][:, 1].min())  # [m]
        self.tau_swap = self._torque_swap()
        lift = max(e for e, ph in zip(self.ends, self.gait.phases, strict=True)
                   if len(ph.configuration.support) > 1)  # the rear foot's last support
        self.landing_half = 0.5 * (lift + self.T)  # [s] the swing's second half begins

    # -- the tables --------------------------------------------------------------------

    @staticmethod
    def _phase_blocks(motion, grid: int) -> list[slice]:
        """Rows of each phase in the samples (each phase has both its ends)."""
        out, start = [], 0
        for count in motion.sample_counts(grid):
            out.append(slice(start, start + count))
            start += count
        return out

    def _table(self, samples, swap: bool) -> dict[str, np.ndarray]:
        """q, v, a, tau of the samples, the legs swapped when ``swap`` (eq. (7))."""
        robot = self.robot
        # eq. (7) is linear in the paper's coordinates: one matrix for every sample
        swap_map = np.array([robot.from_paper(swap_paper(robot.to_paper(e)))
                             for e in np.eye(robot.model.nq)]).T
        out = {"t": samples["t"]}
        for key in ("q", "v", "a"):
            out[key] = samples[key] @ swap_map.T if swap else samples[key]
        out["tau"] = samples["tau"][:, self._torque_swap()] if swap else samples["tau"]
        return out

    def _state_columns(self) -> dict[str, slice]:
        """The columns of q, v, a and tau in a row of ``_rows``."""
        out, start = {}, 0
        for key in _STATE:
            width = self._tables[0][key].shape[1]
            out[key] = slice(start, start + width)
            start += width
        return out

    def _torque_swap(self) -> np.ndarray:
        """Column permutation of the torques that swaps the legs (same role, other side)."""
        robot = self.robot
        names = list(robot.actuated_joint_ids)
        perm = []
        for jid in names:
            side = next(s for s in SIDES if jid in robot.joint_ids[s])
            role = robot.joint_ids[side].index(jid)
            other = robot.joint_ids[OTHER[side]][role]
            if robot.joint_sign(jid) != robot.joint_sign(other):
                raise NotImplementedError("legs whose joint axes differ in sign")
            perm.append(names.index(other))
        return np.array(perm)

    # -- queries -----------------------------------------------------------------------

    def stance_side(self, step: int) -> str:
        """The stance foot of step ``step`` (left on even steps)."""
        return "left" if step % 2 == 0 else "right"

    def phase_of(self, time: float) -> int:
        """Index of the phase holding ``time`` (the earlier phase at a boundary)."""
        return min(bisect_left(self._ends, time), len(self._ends) - 1)

    def phase_time(self, x_rel: float) -> float:
        """The plan's time [s] at which its hip is ``x_rel`` ahead of the stance footprint.

        Clamped to [0, T]: before the plan's first hip position the step has not begun,
        past its last the landing is late.
        """
        return float(np.interp(x_rel, self._x, self._x_time))

    def support(self, step: int, phase: int) -> dict[str, frozenset]:
        """Foot points the plan has on the ground in ``phase`` of ``step`` (by world side)."""
        return dict(self._supports[step % 2][phase])

    def _support(self, step: int, phase: int) -> dict[str, frozenset]:
        hold = self.gait.phases[phase].configuration.support
        swap = step % 2 == 1
        out = {side: frozenset() for side in SIDES}
        for side, foothold in hold.items():
            out[OTHER[side] if swap else side] = frozenset(
                p for p in FOOT_POINTS[foothold.point] if p != "sole")
        return out

    def at(self, step: int, time: float, origin: float) -> Reference:
        """The plan of ``step`` at ``time`` [s], its stance footprint at x = ``origin`` [m].

        Linear interpolation between the two samples of the phase holding ``time`` that
        bracket it (the phase's first two, or last two, at its ends).
        """
        time = min(max(float(time), 0.0), self.T)
        phase = self.phase_of(time)
        t = self._phase_times[phase]
        j = min(max(bisect_right(t, time) - 1, 0), len(t) - 2)
        w = (time - t[j]) / (t[j + 1] - t[j]) if t[j + 1] > t[j] else 0.0
        k = self._blocks[phase].start + j
        table = self._rows[step % 2]
        row = (1.0 - w) * table[k] + w * table[k + 1]
        columns = self._columns
        q = row[columns["q"]]
        q[0] += origin
        landing = self._landings[step % 2]
        if time < self.T - LANDING_WINDOW[landing[1]]:
            landing = None
        return Reference(step, time, phase, q, row[columns["v"]], row[columns["a"]],
                         row[columns["tau"]], self.support(step, phase), landing)

    def landing_point(self, step: int) -> tuple[str, str]:
        """(side, frame role) of the point the swing foot of ``step`` lands on."""
        return self._landings[step % 2]

    def _landing_point(self, step: int) -> tuple[str, str]:
        hold = self.gait.landing.at.support
        swing = next(s for s in hold if s != "left")  # the plan's swing side
        return (swing if step % 2 == 0 else OTHER[swing]), hold[swing].point

    def footprint_origin(self, point: str, x: float) -> float:
        """The footprint's sole-point x [m] of a foot whose ``point`` touches down at ``x``.

        The footprint is where the sole point lies when the foot is flat: the heel
        lands l_f behind it, the toe L_f - l_f ahead of it.
        """
        foot = self.robot.foot
        return x + foot.heel if point == "heel" else x - foot.toe


__all__ = ["GRID", "LANDING_WINDOW", "PlannedGait", "Reference"]
