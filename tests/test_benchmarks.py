"""The SLSQP baseline of benchmarks/bench_optimize.py measures what it says.

On a problem with a known optimum: min (x0 - 1)^2 + (x1 - 2)^2 s.t. x0 + x1 <= 2 (and
an inactive x0 - x1 >= -5) has its optimum 0.5 at (0.5, 1.5).
"""

import importlib.util
import math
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


def _load(name):
    path = Path(__file__).resolve().parent.parent / "benchmarks" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_agreement_reports_status_and_cost_disagreements_away_from_range_ends():
    """A sweep optimal on [0.10, 0.14], infeasible from 0.15: the default answers are
    made to agree at 0.10, differ by 0.5 % at 0.11 (within 1 %), by 2 % at 0.12, and in
    status at 0.14 (next to the end: excused) and at 0.17 (not excused)."""
    from bipedopt.optimize.sweep import SweepResult
    from bipedopt.optimize.sweep.result import Origin, SweepPoint

    bench = _load("bench_agreement")
    speeds = [0.10, 0.11, 0.12, 0.13, 0.14, 0.15, 0.16, 0.17]
    points = [SweepPoint(v, "optimal" if v < 0.145 else "infeasible", 100.0, 0.3, 0.1,
                         0.9 if v < 0.145 else 1.1, [], Origin.WARM, 1.0, 10) for v in speeds]
    sweep = SweepResult("heel-toe", {}, points)
    answers = {("heel-toe", v): {"status": p.status, "cost": p.cost,
                                 "limit_scale": p.limit_scale, "seconds": 1.0}
               for v, p in zip(speeds, points, strict=True)}
    answers["heel-toe", 0.11]["cost"] = 100.5
    answers["heel-toe", 0.12]["cost"] = 102.0
    answers["heel-toe", 0.14]["status"] = "infeasible"
    answers["heel-toe", 0.17]["status"] = "optimal"
    lines, rows = bench.compare("heel-toe", sweep, answers)
    assert len(rows) == len(speeds)
    assert len(lines) == 2, lines
    assert lines[0].startswith("heel-toe 0.120: cost 102.0 vs sweep 100.0 (+2.00 %)")
    assert lines[1].startswith("heel-toe 0.170: default optimal")


def test_a_smaller_start_count_is_read_off_the_optima_of_the_first_starts():
    """The optima of 16 starts: the first 4 starts' best is the one a 4-start solve
    returns (an optimum found only by later starts does not count)."""
    from bipedopt.optimize.starts import builtin_starts
    from bipedopt.solution import LocalOptimum

    bench = _load("bench_quality")
    names = [s.name for s in builtin_starts(16)]
    spec = builtin_starts(1)[0]
    optima = (LocalOptimum(spec, (names[9],), "optimal", 90.0, 0.3, 0.1, 0.8, 10, 1.0),
              LocalOptimum(spec, (names[2], names[12]), "optimal", 95.0, 0.3, 0.1, 0.8, 10, 1.0),
              LocalOptimum(spec, (names[0],), "infeasible", 120.0, 0.3, 0.1, 1.2, 10, 1.0))
    sol = SimpleNamespace(optima=optima)
    assert bench.derived_answer(sol, 4)["cost"] == 95.0
    assert bench.derived_answer(sol, 16)["cost"] == 90.0
    one = bench.derived_answer(sol, 1)
    assert (one["status"], one["limit_scale"]) == ("infeasible", 1.2)


def test_plan_torques_scale_with_the_masses_in_single_support():
    """bench_plan_torques: single-support torques are unique and linear in the inertias.

    With every link's mass and inertia times 1.1, eq. (1) in single support (the stance
    wrench fixed by the base rows) gives exactly 1.1 times the torques (1e-9 relative);
    the plan of heel-toe 0.9 m/s, whose three joints reach 0.99 of their limits, then
    needs 1.09 of them.
    """
    import bipedopt

    bench = _load("bench_plan_torques")
    sol = bipedopt.load_solution(bench.DEFAULT[2])
    nominal, heavier = bench.demand(sol, 1.0, 200), bench.demand(sol, 1.1, 200)
    np.testing.assert_allclose(heavier.single_peak, 1.1 * nominal.single_peak, rtol=1e-9)
    assert nominal.single_over == 0.0 and nominal.double_infeasible == 0
    assert (heavier.single_peak > 1.08).sum() >= 3 and heavier.single_joints >= 3
    assert heavier.double_infeasible > 0


def test_the_recorded_first_qp_is_the_one_the_simulation_solved():
    """bench_qp_repeat: the recorded inputs are the controller's first QP.

    Solved in a new solver, they give the torques the simulation applied at its first
    tick, to 1e-9 N.m (ProxSuite's answers from equal inputs differ by ~1e-13), and the
    first QP's inputs repeat bit for bit from one simulation to the next.
    """
    import bipedopt
    from bipedopt.simulate import MassScale, simulate

    bench = _load("bench_qp_repeat")
    sol = bipedopt.load_solution(bench.DEFAULT)
    inputs = bench.first_qp(sol)
    assert all(np.array_equal(a, b) for a, b in zip(inputs, bench.first_qp(sol), strict=True))
    sim = simulate(sol, steps=1, dt=1e-3, controller="qp", disturbances=[MassScale(1.1)])
    nv, na = sol.robot.model.nv, len(sol.robot.actuated_v)
    tau = bench.solve_fresh(inputs)[nv:nv + na]
    np.testing.assert_allclose(tau, np.asarray(sim.tau)[0], rtol=0, atol=1e-9)


def test_quality_reports_the_limit_scale_above_the_smallest_found_at_infeasible_speeds():
    """bench_quality: λ* over the smallest λ* of any path at a speed infeasible on both.

    The sweep's λ* 1.155 against a start's 1.118 is 3.31 % above it (to 1e-12); a cost
    regret or another status gives NaN, so it is never taken for a cost.
    """
    bench = _load("bench_quality")
    sweep = bench._answer("infeasible", 1788.8, 1.155, 1.0)
    starts = bench._answer("infeasible", 1624.9, 1.118, 1.0)
    paths = {"sweep": {("heel-toe", 1.05): sweep}, "starts=1": {("heel-toe", 1.05): starts}}
    best = bench.best_known(paths)[("heel-toe", 1.05)]
    assert best is starts
    assert abs(bench.scale_excess(sweep, best) - (1.155 / 1.118 - 1)) < 1e-12
    assert bench.scale_excess(starts, best) == 0.0
    optimal = bench._answer("optimal", 900.0, 0.9, 1.0)
    assert math.isnan(bench.scale_excess(optimal, best))
    assert math.isnan(bench.scale_excess(sweep, optimal))
    assert bench.regret(sweep, best) == 0.0  # (the cost targets do not see λ*)


def test_the_robustness_run_keeps_each_perturbed_sweep_in_its_store(tmp_path, monkeypatch):
    """bench_quality --store: each seed's sweep is kept in ``perturbed_<seed>.csv`` and a
    re-run resumes from it (no solve); sweeps that agree miss no target. The solver is
    the sweep tests' stand-in (the same answer whatever the seed)."""
    from test_sweep import CALLS, fake_solver

    from bipedopt.optimize.sweep import SweepResult

    bench = _load("bench_quality")
    monkeypatch.setattr(bench, "PerturbedSolver", lambda seed: fake_solver)
    calls = tmp_path / "calls.txt"
    monkeypatch.setenv(CALLS, str(calls))
    store = tmp_path / "store"
    assert bench.robustness(0, [0, 1], step=0.05, store=store) == []
    solved = len(calls.read_text().splitlines())
    for seed in (0, 1):
        kept = SweepResult.load(store / f"perturbed_{seed}.csv", "heel-toe")
        assert len(kept.points) >= 23 and kept.feasible_intervals()
    assert bench.robustness(0, [0, 1], step=0.05, store=store) == []
    assert len(calls.read_text().splitlines()) == solved
    # one seed compares nothing: not "every target met" (it said so)
    assert bench.robustness(0, [0], step=0.05, store=store) == [
        "robustness not checked: 1 seed run, the comparison needs two or more"]
