"""The reconciliation study's options and row logic (docs/make_reconciliation.py).

The options each what-if needs are checked for their meaning against independent
references: the T_DS bounds of the NLP, the links' absolute angle rates against finite
differences of Pinocchio's link placements, the velocity rows of the NLP and the grid
check against those rates. The script's row logic (verdicts, range ends, crossover,
the bisection of a needed limit, the resumable CSV) runs on fake records and a fake solver.
"""

import importlib.util
import math
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pinocchio as pin
import pytest

from bipedopt.constraints import family
from bipedopt.constraints.base import PhaseGrid
from bipedopt.exceptions import ChoiceError, ParameterError
from bipedopt.gait.transcription import ProblemOptions
from bipedopt.optimize.evaluate import claims_of
from bipedopt.optimize.guess import initial_guess
from bipedopt.optimize.problem import build_problem
from bipedopt.optimize.sweep import Origin, SweepPoint, SweepResult
from bipedopt.robot.biped import Biped

SCRIPT = Path(__file__).resolve().parents[1] / "docs" / "make_reconciliation.py"


@pytest.fixture(scope="module")
def recon():
    spec = importlib.util.spec_from_file_location("make_reconciliation", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules["make_reconciliation"] = module  # (its dataclasses look their module up)
    spec.loader.exec_module(module)
    yield module
    del sys.modules["make_reconciliation"]


@pytest.fixture(scope="module")
def robot():
    return Biped.hydroid()


# -- the options ----------------------------------------------------------------------------


def test_equal_ds_bounds_hold_t_ds_fixed_in_the_nlp():
    problem = build_problem("heel-toe", options=ProblemOptions(min_ds_duration=0.04,
                                                               max_ds_duration=0.04))
    k = problem.block("T_ds").start
    assert problem.lbx[k] == problem.ubx[k] == 0.04


def test_ds_bounds_out_of_order_name_the_option():
    with pytest.raises(ParameterError, match="max_ds_duration"):
        ProblemOptions(min_ds_duration=0.1, max_ds_duration=0.05)
    with pytest.raises(ChoiceError, match="limited_speeds"):
        ProblemOptions(limited_speeds="absolut")


def _link_pitch(robot, q, name):
    data = robot.model.createData()
    pin.forwardKinematics(robot.model, data, q)
    R = data.oMi[robot.model.getJointId(name)].rotation
    return math.atan2(R[0, 2], R[0, 0])  # rotation about +y


def test_link_rate_matrix_is_the_child_links_absolute_angle_rate(robot):
    """A v equals minus the d/dt of each driven link's pitch (finite differences).

    The paper's angles are counter-clockwise in the x-right, y-up view: minus the pitch
    about +y (docs/model.md).
    """
    rng = np.random.default_rng(3)
    A = robot.link_rate_matrix()
    h = 1e-6
    for _ in range(5):
        q = rng.uniform(-0.6, 0.6, 9)
        v = rng.normal(size=9)
        for row, name in zip(A, robot.actuated_joint_names, strict=True):
            rate = (_link_pitch(robot, q + h * v, name)
                    - _link_pitch(robot, q - h * v, name)) / (2 * h)
            assert row @ v == pytest.approx(-rate, abs=1e-6)


def test_absolute_velocity_rows_of_the_nlp_bound_the_link_rates(robot):
    options = ProblemOptions(limited_speeds="absolute")
    problem = build_problem("flat-foot", options=options)
    v = 0.6
    x = problem.complete(initial_guess(problem, v), v)
    g = np.array(problem.functions["g"](x, [v, 1.0])).ravel()
    claims = {c.key: c for c in claims_of(problem, x, v)}
    A, keep = robot.link_rate_matrix(), 1.0 - options.limit_margin
    rows = [r for r in problem.rows if r.family == "velocity"]
    assert rows
    for r in rows:
        key, k = r.label.rstrip("]").split("[")
        expected = A @ claims[key].v[int(k)] / (keep * robot.velocity_limit)
        np.testing.assert_allclose(g[r.start:r.start + r.size], expected, atol=1e-9)


def test_grid_velocity_check_follows_the_speed_matrix(robot):
    rng = np.random.default_rng(5)
    v = rng.normal(scale=8.0, size=(7, 9))
    base = dict(robot=robot, index=0, key="ss", name="ss", fraction=np.linspace(0, 1, 7),
                labels=[""] * 7, q=np.zeros((7, 9)), v=v, a=np.zeros((7, 9)),
                torque=np.zeros((7, 6)), contact_rows=np.zeros((7, 0)), row_families=(),
                failing=[None] * 7, closure=np.zeros(7), heights=np.zeros((7, 4)))
    A = robot.link_rate_matrix()
    fam = family("velocity")
    relative = fam.grid_values(PhaseGrid(**base))
    absolute = fam.grid_values(PhaseGrid(**base, speed_matrix=A))
    np.testing.assert_allclose(
        relative, (np.abs(v[:, robot.actuated_v]) / robot.velocity_limit).max(axis=1) - 1)
    np.testing.assert_allclose(absolute, (np.abs(v @ A.T) / robot.velocity_limit).max(axis=1) - 1)
    assert not np.allclose(relative, absolute)


@pytest.mark.slow
def test_fixed_t_ds_solution_keeps_it():
    """The motion recomputed from the solution's x has T_DS = 0.04 s and T = d / v.

    (From the built-in guess heel-toe at 0.9 m/s is then infeasible, λ* about 4.75.)
    """
    from bipedopt.optimize.solve import SolveOptions, solve_from
    from bipedopt.verify import verify

    options = SolveOptions(problem=ProblemOptions(min_ds_duration=0.04, max_ds_duration=0.04))
    sol = solve_from(0.9, "heel-toe", options=options)
    assert sol.status in ("optimal", "infeasible")
    assert sol.motion.T_ds == pytest.approx(0.04, abs=1e-9)
    assert sol.motion.T == pytest.approx(sol.motion.d / 0.9, rel=1e-12)
    report = verify(sol)
    for name in ("dynamics", "stored step", "stored impact"):  # (recomputed from the motion)
        assert report.checks[name].passed, report.checks[name]


# -- the script's row logic -----------------------------------------------------------------


def _row(**changes):
    row = {"ff_lo": 0.1, "ff_hi": 0.725, "ht_lo": 0.1, "ht_hi": 0.925, "ff_min_speed": 0.25,
           "ht_ds_09": 0.18, "ht_status_09": "optimal", "landing_iz_min": 2e-6,
           "grid_low": 0.1}
    return {**row, **changes}


def test_verdicts_of_the_printed_data_reproduce_nothing(recon):
    assert set(recon.verdicts(_row()).values()) == {"no"}


def test_verdicts_accept_the_paper_within_the_tolerances(recon):
    out = recon.verdicts(_row(ff_lo=0.22, ff_hi=0.99, ht_lo=0.52, ht_hi=0.94,
                              ff_min_speed=0.34, ht_ds_09=0.045, landing_iz_min=0.5))
    assert set(out.values()) == {"yes"}


def test_verdicts_low_end_at_the_grid_bottom_is_unknown_near_the_claim(recon):
    out = recon.verdicts(_row(ff_lo=0.2, grid_low=0.2))
    assert out["ff_low"] == "n/m"
    assert recon.verdicts(_row(ff_lo=0.1))["ff_low"] == "no"


def test_verdicts_of_a_gait_without_a_feasible_speed(recon):
    out = recon.verdicts(_row(ht_lo=math.nan, ht_hi=math.nan, ht_status_09="infeasible"))
    assert out["ht_low"] == "no" and out["ff_larger"] == "n/m"
    assert recon.verdicts(_row(ht_lo=math.nan, ht_status_09=""))["ht_low"] == "n/m"


def test_verdicts_t_ds_needs_an_optimal_gait(recon):
    assert recon.verdicts(_row(ht_ds_09=0.04, ht_status_09="infeasible"))["ht_ds"] == "no"
    assert recon.verdicts(_row(ht_ds_09=math.nan))["ht_ds"] == "n/m"


def test_verdicts_of_a_screen_answer_the_gait_1_high_end_only(recon):
    assert recon.verdicts({"needed": 14.2})["ff_high"] == "yes"
    out = recon.verdicts({"needed": math.inf})
    assert out["ff_high"] == "no"
    assert {v for k, v in out.items() if k != "ff_high"} == {"n/m"}


def _result(gait, costs):
    points = [SweepPoint(speed=v, status="optimal" if math.isfinite(c) else "infeasible",
                         cost=c, step_length=0.3, ds_duration=0.1,
                         limit_scale=0.9 if math.isfinite(c) else 1.2, binding=[],
                         origin=Origin.WARM, seconds=1.0, iterations=1)
              for v, c in costs.items()]
    return SweepResult(gait, None, points)


def test_range_minimum_and_crossover_of_fake_sweeps(recon):
    ff = _result("flat-foot", {0.1: 5.0, 0.2: 4.0, 0.3: 4.5, 0.4: 6.0, 0.5: 8.0,
                               0.6: math.nan, 0.7: 9.0})
    ht = _result("heel-toe", {0.1: 9.0, 0.2: 8.0, 0.3: 7.0, 0.4: 5.0, 0.5: 6.0, 0.6: 7.0,
                              0.7: 7.5})
    assert recon.range_ends(ff) == (0.1, 0.5)  # the longest feasible interval
    assert recon.minimum(ff) == (0.2, 4.0)
    assert recon.crossover(ff, ht) == 0.4  # gait 2 cheaper at 0.4, 0.5 and 0.7, not at 0.3
    assert math.isnan(recon.crossover(ht, ff))


def test_needed_limit_bisects_to_the_tolerance(recon):
    variant = next(v for v in recon.VARIANTS if v.name == "knee_torque")
    calls = []

    def solve(params):  # optimal iff the knee torque limit is at least 13.7 N.m
        calls.append(params.knee.torque)
        return SimpleNamespace(status="optimal" if params.knee.torque >= 13.7 else "infeasible",
                               limit_scale=13.7 / params.knee.torque)

    value, tries = recon.needed_limit(variant, solve)
    assert 13.7 <= value <= 13.7 * (1 + recon.LIMIT_TOLERANCE)
    assert calls[0] == 10.0 * recon.OPEN_FACTOR and len(tries) == len(calls)


def test_needed_limit_is_infinite_when_opening_it_does_not_suffice(recon):
    variant = next(v for v in recon.VARIANTS if v.name == "hip_power")
    value, tries = recon.needed_limit(
        variant, lambda p: SimpleNamespace(status="infeasible", limit_scale=1.2))
    assert value == math.inf and len(tries) == 1


def _fake_probe(variant, gait, v):
    """Gait 1 optimal on [0.2, 0.85], cheapest at 0.36; gait 2 optimal from 0.5."""
    ok = 0.2 <= v <= 0.85 if gait == "flat-foot" else v >= 0.5
    impulses = [{"label": "landing", "left": (0.0, 0.3, 0.0), "right": (0.0, 0.2, 0.0)}]
    return SimpleNamespace(status="optimal" if ok else "infeasible", cost=(v - 0.36) ** 2,
                           limit_scale=0.9 if ok else 1.1, ds_duration=0.06,
                           impulses=impulses)


def test_probe_row_brackets_the_ends_by_the_probes(recon):
    row = recon.probe_row(recon.VARIANTS[0], 1, _fake_probe)
    assert (row["ff_lo"], row["ff_hi"], row["ht_lo"]) == (0.24, 0.8, 0.52)
    assert row["ff_min_speed"] == 0.36 and row["landing_iz_min"] == 0.2
    out = recon.verdicts({**row, "name": "x"})
    assert (out["ff_low"], out["ht_low"], out["ff_min"], out["ff_high"]) == \
        ("yes", "yes", "yes", "no")
    assert out["ht_ds"] == "no" and out["impulses"] == "yes"


def test_probe_row_of_the_high_probes_leaves_the_low_ends_unmeasured(recon):
    variant = recon.Variant("x", "x", measured="probe", probes=recon.PROBES_HIGH)
    row = recon.probe_row(variant, 1, _fake_probe)
    assert row["ff_hi"] == 0.8 and math.isnan(row["ff_lo"]) and math.isnan(row["ht_lo"])
    out = recon.verdicts({**row, "name": "x"})
    assert (out["ff_low"], out["ht_low"], out["ff_min"], out["ff_high"]) == \
        ("n/m", "n/m", "n/m", "no")


def test_variant_changes_only_what_it_names(recon):
    by = {v.name: v for v in recon.VARIANTS}
    p = by["knee_torque"].parameters(**recon._joint_limit("knee", "torque", 12.0))
    assert (p.knee.torque, p.knee.velocity, p.knee.power) == (12.0, 10.0, 100.0)
    assert p.hip == recon.HydroidParameters().hip
    opts = by["tds_paper"].options("heel-toe", None).problem
    assert (opts.min_ds_duration, opts.max_ds_duration) == (0.04, 0.04)
    assert by["printed"].options("heel-toe", None) is None and by["printed"].biped() is None
    assert by["mu_2.5"].biped().friction == 2.5
    assert by["mu_2.5"].biped() is by["mu_2.5"].biped()  # built once per process


def test_rows_are_kept_and_not_measured_again(recon, tmp_path, monkeypatch):
    path = tmp_path / "rows.csv"
    rows = {v.name: {"name": v.name, "change": v.change, "measured": v.measured,
                     "ff_hi": 0.5} for v in recon.VARIANTS}
    recon.write_rows(rows, path)
    monkeypatch.setattr(recon, "measure", lambda *a, **k: pytest.fail("measured again"))
    back = recon.run(jobs=1, path=path)
    assert set(back) == set(rows) and back["printed"]["ff_hi"] == 0.5
    assert list(back) == [v.name for v in recon.VARIANTS]  # in the table's order
