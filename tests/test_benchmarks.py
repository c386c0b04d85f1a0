"""The SLSQP baseline of benchmarks/bench_optimize.py measures what it says.

On a problem with a known optimum: min (x0 - 1)^2 + (x1 - 2)^2 s.t. x0 + x1 <= 2 (and
an inactive x0 - x1 >= -5) has its optimum 0.5 at (0.5, 1.5).
"""

import importlib.util
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

BENCH = Path(__file__).resolve().parent.parent / "benchmarks" / "bench_optimize.py"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("bench_optimize", BENCH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _problem():
    def cost(x, p):
        return (x[0] - 1.0) ** 2 + (x[1] - 2.0) ** 2

    def g(x, p):
        return np.array([x[0] + x[1], x[0] - x[1]])

    return SimpleNamespace(functions={"cost": cost, "g": g}, lbg=np.array([-np.inf, -5.0]),
                           ubg=np.array([2.0, np.inf]), lbx=np.full(2, -10.0), ubx=np.full(2, 10.0))


def test_slsqp_reaches_the_known_optimum(bench):
    run = bench.slsqp_baseline(_problem(), np.array([3.0, -1.0]), 1.0, ftol=1e-12)
    assert run["success"]
    assert run["cost"] == pytest.approx(0.5, rel=1e-6)
    assert run["violation"] < 1e-8


def test_time_to_target_stops_at_the_first_iterate_within_the_tolerance(bench):
    run = bench.slsqp_baseline(_problem(), np.array([3.0, -1.0]), 1.0, ftol=1e-15,
                               target=0.5, cost_tol=1e-3)
    assert run["reached"] is not None and run["reached"] <= run["seconds"]
    assert run["best"] <= 0.5 * (1 + 1e-3)
    assert run["message"] == "`callback` raised `StopIteration`."
    assert run["violation"] < bench.FEASIBLE


def test_an_unreachable_target_is_not_reported_reached(bench):
    # below the optimum: SLSQP converges by its own test and the target stays unreached
    run = bench.slsqp_baseline(_problem(), np.array([3.0, -1.0]), 1.0, ftol=1e-12,
                               target=0.4, cost_tol=1e-3)
    assert run["reached"] is None
    assert run["best"] == pytest.approx(0.5, rel=1e-6)
