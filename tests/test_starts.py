"""Built-in starts (bipedopt.optimize.starts) and the multi-start solve (strategy.py).

The reference start reproduces the built-in guess bit for bit and the step law it
documents; every built-in start is a finite guess within the bounds whose kinematic
rows (reach, joint ranges, knee, swing clearance, durations) hold to 1 mm / 1 mrad at
0.2 to 1.0 m/s, for both gaits and another robot; the ranking and grouping rules of the
multi-start solve are checked on fake results, and one real two-start solve against
the two starts solved alone.
"""

import dataclasses
import math
import pickle

import numpy as np
import pytest

from bipedopt import load_solution, optimize_gait
from bipedopt.exceptions import ParameterError
from bipedopt.optimize import strategy
from bipedopt.optimize.cache import cached_problem
from bipedopt.optimize.guess import initial_guess
from bipedopt.optimize.solve import make_solution
from bipedopt.optimize.starts import (
    DS_FRACTION,
    HIP_HEIGHT,
    RANGES,
    REFERENCE,
    StartSpec,
    builtin_starts,
)
from bipedopt.robot import load_example
from bipedopt.solution import LocalOptimum

GAITS = ("heel-toe", "flat-foot")
SPEEDS = (0.2, 0.6, 1.0)  # [m/s] the range the built-in guess is made for
KINEMATIC = ("reach", "position", "knee", "clearance", "duration")
KINEMATIC_TOL = 1e-3  # [m] / [rad]: the reference itself dips 1e-4 m at the heel-toe toe


@pytest.fixture(scope="module")
def talos():
    return load_example("talos")


@pytest.fixture(scope="module", params=["hydroid", "talos"])
def robot(request, talos):
    return None if request.param == "hydroid" else talos


def _legs(problem) -> float:
    return problem.robot.shin_length + problem.robot.thigh_length


# -- the starts -----------------------------------------------------------------------------


@pytest.mark.parametrize("gait", GAITS)
def test_reference_start_is_the_built_in_guess_to_the_bit(gait):
    problem = cached_problem(None, gait, None)
    for v in (0.3, 0.8):
        x = initial_guess(problem, v)
        assert initial_guess(problem, v, builtin_starts(1)[0]).tobytes() == x.tobytes()
        assert initial_guess(problem, v, StartSpec()).tobytes() == x.tobytes()
        # the step law of the module docstring, exactly
        d = (0.30 + 0.25 * v) * _legs(problem) / 0.8
        assert x[problem.block("d").slice][0] == d
        assert x[problem.block("T_ds").slice][0] == DS_FRACTION[gait] * (d / v)


@pytest.mark.parametrize("gait", GAITS)
def test_every_builtin_start_is_a_finite_kinematic_guess_within_the_bounds(gait, robot):
    problem = cached_problem(robot, gait, None)
    for spec in builtin_starts(16):
        for v in SPEEDS:
            x = initial_guess(problem, v, spec)
            assert np.isfinite(x).all(), spec.name
            assert np.all(x >= problem.lbx) and np.all(x <= problem.ubx), spec.name
            margins = problem.margins(np.array(problem.functions["g"](x, [v, 1.0])).ravel())
            for family in KINEMATIC:
                assert margins[family][0] >= -KINEMATIC_TOL, (spec.name, v, family,
                                                              margins[family])


@pytest.mark.parametrize("gait", GAITS)
def test_a_start_scales_with_the_robots_leg_length(gait, talos):
    hydroid = cached_problem(None, gait, None)
    other = cached_problem(talos, gait, None)
    assert _legs(other) != pytest.approx(_legs(hydroid))
    v, spec = 0.5, builtin_starts(4)[3]
    for problem in (hydroid, other):
        x = initial_guess(problem, v, spec)
        d = x[problem.block("d").slice][0]
        assert d == pytest.approx(spec.step * (0.30 + 0.25 * v) * _legs(problem) / 0.8,
                                  rel=1e-12)
        landing = problem.block("landing.q")
        hip_y = x[landing.start + landing.labels.index("y(T)")]
        assert hip_y == pytest.approx(problem.robot.foot.height + HIP_HEIGHT * _legs(problem),
                                      rel=1e-12)


def test_builtin_starts_are_distinct_deterministic_and_span_the_main_choices():
    specs = builtin_starts(16)
    assert specs[0] == REFERENCE
    assert len({tuple(s.knobs().items()) for s in specs}) == 16
    assert len({s.name for s in specs}) == 16
    assert builtin_starts(16) == specs and builtin_starts(4) == specs[:4]
    first = specs[:4]  # short and long steps, short and long double supports
    assert {s.step < 1.0 for s in first} == {True, False}
    assert {s.ds > 2.0 for s in first} == {True, False}
    assert {(s.step < 1.0, s.ds > 2.0) for s in first} == {(a, b) for a in (True, False)
                                                          for b in (True, False)}
    problem = cached_problem(None, "flat-foot", None)
    guesses = [initial_guess(problem, 0.5, s) for s in specs[:4]]
    assert initial_guess(problem, 0.5, specs[1]).tobytes() == guesses[1].tobytes()
    assert all(np.abs(a - b).max() > 1e-3 for i, a in enumerate(guesses)
               for b in guesses[i + 1:])


def test_perturbed_starts_are_reproducible_and_differ_between_seeds():
    spec = builtin_starts(3)[2]
    assert spec.perturbed(7) == spec.perturbed(7)
    assert spec.perturbed(7) != spec.perturbed(8)
    assert spec.perturbed(7, scale=0.5) != spec.perturbed(7)
    assert spec.perturbed(7, scale=0.0) == spec  # (the knobs; the name tells the seed)
    assert spec.perturbed(7).name == f"{spec.name}~7"
    wild = spec.perturbed(3, scale=50.0)  # clipped into every knob's range
    assert all(lo <= getattr(wild, k) <= hi for k, (lo, hi) in RANGES.items())
    assert pickle.loads(pickle.dumps(wild)) == wild


@pytest.mark.parametrize("starts, match", [
    (0, r"starts = 0 is invalid: it must be an int in 1 \.\. 16"),
    (-1, r"starts = -1 is invalid"),
    (17, r"starts = 17 is invalid.*list of StartSpec"),
    ("4", r"starts = '4' is invalid: it must be a number of built-in starts"),
    (True, r"starts = True is invalid"),
    ([], r"starts = \[\] is invalid"),
    ([StartSpec(), 3], r"starts\[1\] = 3 is invalid: it must be a StartSpec"),
])
def test_bad_starts_name_the_parameter(starts, match):
    with pytest.raises(ParameterError, match=match):
        optimize_gait(0.5, "flat-foot", starts=starts)


def test_starts_conflicts_and_bad_knobs_are_parameter_errors():
    with pytest.raises(ParameterError, match=r"starts = 2 is invalid.*without initial_guess"):
        optimize_gait(0.5, starts=2, initial_guess=np.zeros(3))
    with pytest.raises(ParameterError, match=r"executor = .* given only with starts="):
        optimize_gait(0.5, executor=object(), atlas=False)
    with pytest.raises(ParameterError, match=r"executor = .* concurrent\.futures\.Executor"):
        optimize_gait(0.5, starts=2, executor=object())
    with pytest.raises(ParameterError, match=r"StartSpec\.step = -1\.0 is invalid"):
        StartSpec(step=-1.0)
    with pytest.raises(ParameterError, match=r"StartSpec\.ds = 'long' is invalid"):
        StartSpec(ds="long")


# -- ranking and grouping (fake results) ----------------------------------------------------


@pytest.fixture(scope="module")
def guess_solution():
    problem = cached_problem(None, "flat-foot", None)
    x = initial_guess(problem, 0.5)
    return make_solution(problem, x, 0.5, "failed", "built-in guess", math.nan,
                         {"iterations": 7, "solve_seconds": 1.5}, 40)


def _run(base, name, status, cost, d=0.3, lam=math.nan):
    sol = dataclasses.replace(base, status=status, cost=cost, step_length=d, limit_scale=lam)
    return strategy.StartRun(StartSpec(name=name), sol, 1.5)


def test_the_best_run_is_optimal_then_cheapest_then_infeasible_by_lambda(guess_solution):
    g = guess_solution
    runs = [_run(g, "a", "failed", 10.0), _run(g, "b", "infeasible", 50.0, lam=1.2),
            _run(g, "c", "infeasible", 60.0, lam=1.1), _run(g, "d", "optimal", 900.0),
            _run(g, "e", "optimal", 800.0), _run(g, "f", "optimal", 800.0)]
    assert strategy.pick_best(runs) == 4  # (of equals, the earlier start)
    assert strategy.pick_best(runs[:3]) == 2
    assert strategy.pick_best(runs[:1]) == 0


def test_distinct_optima_group_within_the_tolerance_in_cost_and_step(guess_solution):
    g = guess_solution
    tol = strategy.SAME_OPTIMUM
    runs = [_run(g, "a", "optimal", 1000.0), _run(g, "b", "optimal", 1000.0 * (1 - tol / 2)),
            _run(g, "c", "optimal", 1000.0 * (1 + 3 * tol)),
            _run(g, "d", "optimal", 1000.0, d=0.3 * (1 + 3 * tol)),
            _run(g, "e", "infeasible", 1000.0, lam=1.05), _run(g, "f", "optimal", 900.0)]
    optima = strategy.collect_optima(runs)
    assert [o.found_by for o in optima] == [("f",), ("a", "b"), ("d",), ("c",), ("e",)]
    assert optima[1].cost == 1000.0 * (1 - tol / 2) and optima[1].start.name == "b"
    assert optima[0].start.name == runs[strategy.pick_best(runs)].spec.name
    assert all(o.iterations == 7 and o.seconds == 1.5 for o in optima)


def test_optima_are_saved_and_loaded_with_the_solution(guess_solution, tmp_path):
    runs = [_run(guess_solution, "a", "optimal", 800.0, lam=0.9),
            _run(guess_solution, "b", "infeasible", 810.0, lam=1.3)]
    sol = strategy.with_optima(runs[0], strategy.collect_optima(runs), runs, 3.0)
    assert sol.stats["starts"]["count"] == 2 and sol.stats["starts"]["optima"] == 2
    back = load_solution(sol.save(tmp_path / "multi.npz"))
    assert back.optima == sol.optima
    assert isinstance(back.optima[0], LocalOptimum) and back.optima[0].start == StartSpec()


def test_unnamed_starts_are_named_by_their_place():
    specs = strategy.generate_starts([StartSpec(step=0.7), StartSpec(name="mine")])
    assert [s.name for s in specs] == ["start 0", "mine"]


# -- a real two-start solve -----------------------------------------------------------------


@pytest.mark.slow
def test_two_starts_return_the_better_single_start_and_list_both():
    v, gait = 0.6, "flat-foot"
    specs = builtin_starts(2)
    alone = [optimize_gait(v, gait, atlas=False),  # the first start: the cold path itself
             strategy.solve_start_detached(v, gait, None, None, "qp", None, specs[1])]
    back = pickle.loads(pickle.dumps(alone[1]))  # what an executor sends back
    assert back.cost == alone[1].cost and back.x.tobytes() == alone[1].x.tobytes()
    sol = optimize_gait(v, gait, starts=2, atlas=False)
    best = min(alone, key=strategy.rank)
    assert sol.status == best.status and sol.cost == best.cost
    assert sol.x.tobytes() == best.x.tobytes()
    for spec, one in zip(specs, alone, strict=True):
        hits = [o for o in sol.optima if spec.name in o.found_by]
        assert len(hits) == 1
        assert hits[0].status == one.status
        assert hits[0].cost == pytest.approx(one.cost, rel=strategy.SAME_OPTIMUM)
        assert hits[0].step_length == pytest.approx(one.step_length, rel=strategy.SAME_OPTIMUM)
    assert sum(len(o.found_by) for o in sol.optima) == 2
    assert sol.optima[0].cost == sol.cost and sol.stats["starts"]["count"] == 2


@pytest.mark.slow
def test_a_start_ending_on_an_earlier_starts_optimum_takes_its_certified_solution(monkeypatch):
    """Heel-toe 0.625 m/s from the atlas (its gaits at 0.62 and 0.63 m/s): both starts' cost
    stages end on one optimum. Solved in turn, the second takes the first's certified
    solution, so certification runs once; the answer is that of both starts run whole
    on an executor (status, cost, λ*) to the optimum tolerance."""
    from concurrent.futures import ThreadPoolExecutor

    from bipedopt.optimize import solve as solve_module

    calls, real = [], solve_module.certify
    monkeypatch.setattr(solve_module, "certify",
                        lambda *a, **k: calls.append(1) or real(*a, **k))
    sol = optimize_gait(0.625, "heel-toe")
    assert [len(o.found_by) for o in sol.optima] == [2] and len(calls) == 1
    calls.clear()
    with ThreadPoolExecutor(1) as pool:
        whole = optimize_gait(0.625, "heel-toe", executor=pool)
    assert [len(o.found_by) for o in whole.optima] == [2] and len(calls) == 2
    assert sol.stats["starts"]["iterations"] < whole.stats["starts"]["iterations"]  # (no λ*)
    assert sol.status == whole.status == "optimal" and sol.report.passed
    assert sol.cost == pytest.approx(whole.cost, rel=strategy.SAME_OPTIMUM)
    assert sol.limit_scale == pytest.approx(whole.limit_scale, rel=strategy.SAME_OPTIMUM)
