"""Benchmark the model layer: Pinocchio numerics vs the CasADi transcription.

Run:  python benchmarks/bench_dynamics.py

Prints the time of one rnea call (pin.rnea vs the SymbolicModel's CasADi Function),
the largest differences on random states, the distribution QP time per sample, and the
time of ``verify`` (2000 samples) on the certified heel-toe gait at 0.9 m/s of
docs/data/heel_toe_0.9.npz.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pinocchio as pin

from bipedopt import Biped, load_solution, verify
from bipedopt.dynamics.distribution import distribute, distribute_batch
from bipedopt.dynamics.symbolic import SymbolicModel


def per_call(fn, n: int = 5000) -> float:
    t = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t) / n


def main() -> None:
    robot = Biped.hydroid()
    model, data = robot.model, robot.model.createData()
    t = time.perf_counter()
    sym = SymbolicModel(robot)
    build = time.perf_counter() - t
    rng = np.random.default_rng(0)
    q, v, a = rng.uniform(-1, 1, 9), rng.normal(size=9), rng.normal(size=9)
    t_pin = per_call(lambda: pin.rnea(model, data, q, v, a))
    t_sym = per_call(lambda: sym.rnea(q, v, a))
    err = 0.0
    for _ in range(200):
        q, v, a = rng.uniform(-1, 1, 9), rng.normal(size=9), rng.normal(size=9)
        err = max(err, np.abs(np.array(sym.rnea(q, v, a)).ravel()
                              - pin.rnea(model, data, q, v, a)).max())
    print(f"SymbolicModel build {build * 1e3:.1f} ms ({sym.backend})")
    print(f"rnea: pinocchio {t_pin * 1e6:.2f} us, CasADi SX {t_sym * 1e6:.2f} us "
          f"(x{t_sym / t_pin:.0f}); max |difference| on 200 states {err:.1e}")
    # QP timing on a double-support contact set (the state need not close the chain)
    q0 = robot.from_paper([0.0, -0.2, 0.25, -0.1, 0.0, 0.0, 0.0, -0.15, 0.0])
    contacts = {"left": "flat", "right": "toe"}
    t_one = per_call(lambda: distribute(robot, q0, np.zeros(9), np.zeros(9), contacts), 500)
    qs = np.tile(q0, (200, 1))
    t = time.perf_counter()
    distribute_batch(robot, qs, np.zeros((200, 9)), np.zeros((200, 9)), contacts)
    t_batch = (time.perf_counter() - t) / 200
    print(f"distribution QP: {t_one * 1e3:.3f} ms per sample, batch of 200 "
          f"{t_batch * 1e3:.3f} ms per sample")
    gait = load_solution(Path(__file__).resolve().parents[1] / "docs/data/heel_toe_0.9.npz")
    verify(gait)  # (builds the NLP's numeric functions once)
    t = time.perf_counter()
    for _ in range(5):
        report = verify(gait, n=2000)
    print(f"verify (2000 samples, heel-toe 0.9 m/s): {(time.perf_counter() - t) / 5:.3f} s, "
          f"{'passed' if report.passed else 'FAILED'}")


if __name__ == "__main__":
    main()
