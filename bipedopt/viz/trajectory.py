"""Several consecutive steps stitched from one periodic step, resampled for display.

A :class:`~bipedopt.GaitSolution` holds one step, t in [0, T], left foot in
stance. Step k (k = 0, 1, ...) of the walk is that step with the legs swapped
for odd k (eq. (7): qf1 <-> qf2, q1 <-> q4, q2 <-> q3, in the paper's absolute
coordinates) and moved forward by k d::

    q_paper_k(t) = A^k q_paper(t - k T) + k d e_x,   t in [k T, (k + 1) T]

which is continuous because q_paper(T) = A q_paper(0) + d e_x (periodicity).
Contact wrenches swap sides with the legs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from bipedopt.exceptions import ParameterError
from bipedopt.robot.biped import PAPER_COORDINATES, SIDES

_SWAP = {"qf1": "qf2", "qf2": "qf1", "q1": "q4", "q4": "q1", "q2": "q3", "q3": "q2"}
SWAP_INDEX = np.array([PAPER_COORDINATES.index(_SWAP.get(n, n)) for n in PAPER_COORDINATES])
"""Permutation of the paper coordinates that swaps the legs (eq. (7))."""
X_INDEX = PAPER_COORDINATES.index("x")
Z_INDEX = PAPER_COORDINATES.index("y")  # the paper's y is the hip height (world z)


@dataclass
class WalkTrajectory:
    """Frames of a multi-step walk, uniformly spaced in time.

    Attributes:
        t: frame times (M,) [s], from 0 to ``steps * T``.
        q: Pinocchio coordinates (M x 9).
        q_paper: the paper's coordinates (M x 9).
        step: index of the step each frame belongs to (M,).
        foot_wrench: side -> (M x 3) ``(f_x, f_z, m_y)`` at the ``<side>_sole`` frame,
            world axes [N, N, N.m] (see docs/model.md).
        steps: number of steps.
        duration: T, one step [s].
        step_length: d [m].
        robot: the :class:`~bipedopt.Biped`.
    """

    t: np.ndarray
    q: np.ndarray
    q_paper: np.ndarray
    step: np.ndarray
    foot_wrench: dict[str, np.ndarray]
    steps: int
    duration: float
    step_length: float
    robot: object

    def centre_of_pressure(self, side: str, min_force: float = 1.0) -> np.ndarray:
        r"""Ground point where ``side``'s contact force acts (M x 3) [m]; NaN when unloaded.

        The point on the ground line z = 0 on the line of action of the wrench
        ``(f_x, f_z, m_y)`` given at the sole frame (world axes):

        .. math:: r_z = -z_{sole}, \quad r_x = (r_z f_x - m_y) / f_z

        Args:
            side: ``"left"`` or ``"right"``.
            min_force: feet with f_z below this [N] count as unloaded.
        """
        robot = self.robot
        w = self.foot_wrench[side]
        sole = np.array([robot.frame_position(q, robot.spec.leg(side).sole) for q in self.q])
        out = np.full((len(self.t), 3), np.nan)
        loaded = w[:, 1] > min_force
        rz = -sole[loaded, 2]
        out[loaded, 0] = sole[loaded, 0] + (rz * w[loaded, 0] - w[loaded, 2]) / w[loaded, 1]
        out[loaded, 1] = sole[loaded, 1]
        out[loaded, 2] = 0.0
        return out


def _check_steps(steps) -> int:
    if isinstance(steps, bool) or not isinstance(steps, int | np.integer) or steps < 1:
        raise ParameterError("steps", steps, "an integer >= 1")
    return int(steps)


def _check_positive(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.floating) \
            or not math.isfinite(value) or value <= 0:
        raise ParameterError(name, value, "a finite number > 0")
    return float(value)


def robot_of(solution):
    """The solution's robot (the Hydroid when the solution carries none)."""
    if solution.robot is not None:
        return solution.robot
    from bipedopt.robot.biped import Biped

    return Biped.hydroid()


def walk(solution, steps: int = 4, fps: float = 30.0, rate: float = 1.0) -> WalkTrajectory:
    """Stitch ``steps`` consecutive steps of ``solution`` and resample them.

    Args:
        solution: a :class:`~bipedopt.GaitSolution`.
        steps: number of steps (>= 1).
        fps: frames per second of wall-clock playback.
        rate: playback speed (1 = real time, 0.5 = half speed); frames are
            ``rate / fps`` seconds of walking apart.

    Returns:
        The :class:`WalkTrajectory`; its last frame is the end of the last step.

    Raises:
        ParameterError: ``steps``, ``fps`` or ``rate`` is invalid, or the solution
            has no samples.
    """
    steps = _check_steps(steps)
    fps = _check_positive("fps", fps)
    rate = _check_positive("rate", rate)
    robot = robot_of(solution)
    t_step = np.asarray(solution.t, dtype=float)
    if t_step.size < 2 or not np.all(np.isfinite(solution.q)):
        raise ParameterError("solution.t", t_step.size, "at least 2 finite samples",
                             "Re-create the samples with solution.sample().")
    T = float(t_step[-1])
    d = float(solution.step_length)
    qp_step = np.asarray(solution.q, dtype=float) @ robot.model_to_paper.T
    dt = rate / fps
    n = int(math.floor(steps * T / dt + 1e-9)) + 1
    t = np.arange(n) * dt
    if t[-1] < steps * T - 1e-9:
        t = np.append(t, steps * T)
    k = np.minimum((t / T).astype(int), steps - 1)
    local = t - k * T
    qp = np.column_stack([np.interp(local, t_step, qp_step[:, j]) for j in range(9)])
    wrench = {s: np.column_stack([np.interp(local, t_step, solution.foot_wrench[s][:, j])
                                  for j in range(3)]) for s in SIDES}
    odd = k % 2 == 1
    qp[odd] = qp[odd][:, SWAP_INDEX]  # eq. (7)
    qp[:, X_INDEX] += k * d
    for i in range(3):
        left, right = wrench["left"][:, i].copy(), wrench["right"][:, i].copy()
        wrench["left"][odd, i], wrench["right"][odd, i] = right[odd], left[odd]
    q = qp @ robot.paper_to_model.T
    return WalkTrajectory(t=t, q=q, q_paper=qp, step=k, foot_wrench=wrench, steps=steps,
                          duration=T, step_length=d, robot=robot)
