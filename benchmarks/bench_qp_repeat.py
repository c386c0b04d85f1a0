"""Does one tracking QP give one answer? The first QP of a simulation, solved afresh N times.

Run:  python benchmarks/bench_qp_repeat.py [--solves 12] [--runs 4] [SOL.npz]

A simulation repeats only to about 1e-12 (docs/simulation.md). This records the inputs
(H, g, A, b, C, l, u) of the controller's first QP in ``--runs`` simulations of one tick
(heel-toe at 0.5 m/s from the atlas by default, every mass scaled by 1.1), checks that
they are equal bit for bit, and solves them ``--solves`` times, each in a new
``proxsuite.proxqp.dense.QP`` with the controller's settings, each kept allocated so that
each works in other memory. It prints the distinct
answers (torques) found and how far apart they are: more than one answer from equal
inputs is ProxSuite's, not the simulation's.
"""

from __future__ import annotations

import argparse
import importlib
from pathlib import Path

import numpy as np
import proxsuite

import bipedopt
from bipedopt.simulate import MassScale, simulate

ROOT = Path(__file__).resolve().parents[1]
DEFAULT = ROOT / "bipedopt" / "data" / "atlas" / "heel-toe" / "v0.500.npz"
controller = importlib.import_module("bipedopt.simulate.controller")


class _Recorder:
    """Stands in for ``proxsuite.proxqp.dense``: records the first init's inputs."""

    inputs: list = []

    class QP:
        def __init__(self, *dims):
            self._qp = proxsuite.proxqp.dense.QP(*dims)
            self.settings = self._qp.settings

        def init(self, *args, **kwargs):
            if not _Recorder.inputs:
                _Recorder.inputs.append([np.array(a, copy=True) for a in args])
            return self._qp.init(*args, **kwargs)

        def update(self, *args, **kwargs):
            return self._qp.update(*args, **kwargs)

        def solve(self):
            return self._qp.solve()

        @property
        def results(self):
            return self._qp.results


def first_qp(sol) -> list[np.ndarray]:
    """The inputs of the first QP of a one-tick simulation of ``sol`` (masses x1.1)."""
    _Recorder.inputs = []
    dense, controller._dense = controller._dense, _Recorder
    try:
        simulate(sol, steps=1, dt=1e-3, controller="qp", disturbances=[MassScale(1.1)])
    finally:
        controller._dense = dense
    return _Recorder.inputs[0]


def solve_fresh(inputs: list[np.ndarray], keep: list | None = None) -> np.ndarray:
    """The QP's solution x from a new solver with the controller's settings.

    ``keep``: a list the solver is appended to, so that it stays allocated and the next
    one's workspace lies elsewhere in memory (a solver freed first leaves its memory to
    the next).
    """
    H, _, A, _, C = inputs[:5]
    qp = controller.QPController._solver(H.shape[0], A.shape[0], C.shape[0])
    qp.init(*inputs, compute_preconditioner=False)
    qp.solve()
    if keep is not None:
        keep.append(qp)
    return np.array(qp.results.x)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("solution", nargs="?", type=Path, default=DEFAULT)
    parser.add_argument("--solves", type=int, default=12)
    parser.add_argument("--runs", type=int, default=4)
    args = parser.parse_args()
    sol = bipedopt.load_solution(args.solution)
    records = [first_qp(sol) for _ in range(args.runs)]
    same = all(np.array_equal(a, b) for r in records[1:] for a, b in zip(r, records[0],
                                                                          strict=True))
    print(f"{args.runs} simulations: the first QP's inputs are "
          f"{'equal bit for bit' if same else 'NOT equal'}")
    nv, na = sol.robot.model.nv, len(sol.robot.actuated_v)
    kept: list = []
    taus = [solve_fresh(records[0], kept)[nv:nv + na] for _ in range(args.solves)]
    distinct: list[np.ndarray] = []
    for tau in taus:
        if not any(np.array_equal(tau, d) for d in distinct):
            distinct.append(tau)
    spread = max(float(np.abs(t - taus[0]).max()) for t in taus)
    print(f"{args.solves} fresh solves: {len(distinct)} distinct answers, torques apart by "
          f"up to {spread:.3g} N.m")
    print("answer of each solve:", " ".join(
        str(next(i for i, d in enumerate(distinct) if np.array_equal(t, d))) for t in taus))


if __name__ == "__main__":
    main()
