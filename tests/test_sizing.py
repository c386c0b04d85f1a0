"""Limit scales of one group of limits, and actuator sizing (``bipedopt.optimize.sizing``).

Fast tests: the NLP's limit rows against their definition computed from its own sample
Functions (the default problem's rows unchanged, the variant scaling only its cells),
certification of a scaled group against the dense samples, the limit cells, robots with
limits, the inputs. The ``slow`` tests solve: ``limit_scales`` against re-solving on a
robot whose limits are scaled, and ``size_actuators`` against solves on the sized robot.
"""

import dataclasses
import json
import math

import numpy as np
import pytest
from solutions import guess_solution

from bipedopt import ProblemOptions, optimize_gait, verify
from bipedopt.cli import main
from bipedopt.exceptions import ChoiceError, ParameterError
from bipedopt.optimize.problem import build_problem
from bipedopt.optimize.sizing import (
    GroupScale,
    LimitScales,
    cell_weights,
    limit_scales,
    size_actuators,
)
from bipedopt.robot.limits import (
    LIMIT_CELLS,
    cell_limit,
    joint_kinds,
    limit_cells,
    limit_factors,
    with_limits,
)
from bipedopt.solution import WarmStart

N = 300  # the guess's dense samples (verify on as many shares their grid)
FAMILY_LIMIT = {"torque": "torque_limit", "velocity": "velocity_limit", "power": "power_limit"}


@pytest.fixture(scope="module")
def problems():
    """The default flat-foot NLP and its variant whose scale multiplies the knee's limits."""
    return (build_problem("flat-foot"),
            build_problem("flat-foot", options=ProblemOptions(scaled_limits=("knee",))))


def _limit_rows_by_definition(problem, x, v, s, factors):
    """Each limit row |value| / (f s (1 - margin) limit) from the NLP's own samples Function.

    ``factors(family)``: per actuated joint, whether s multiplies its limit.
    """
    robot, keep = problem.robot, 1.0 - problem.options.limit_margin
    out = problem.functions["samples"](x, [v, s])
    by_label = {}
    for i, lay in enumerate(problem.phases):
        qd, tau = np.array(out[5 * i + 1]), np.array(out[5 * i + 3])
        omega = qd[:, robot.actuated_v]
        for k in range(len(lay.quadrature_tau)):
            values = {"torque": tau[k], "velocity": omega[k], "power": tau[k] * omega[k]}
            for fam, value in values.items():
                scale = np.where(factors(fam), s, 1.0)
                limit = getattr(robot, FAMILY_LIMIT[fam])
                by_label[fam, f"{lay.key}[{k}]"] = value / (scale * keep * limit)
    return by_label


def test_limit_rows_are_their_definition_and_only_the_variant_scales_only_its_cells(
        problems, rng):
    """At a random point and s = 1.3: the default's limit rows are every limit scaled by s,
    the variant's scale only the knee's (reference: the samples Function, to 1e-12), and
    every other row of g, the bounds and the cost are the same in both, bit for bit."""
    default, variant = problems
    v, s = 0.9, 1.3
    lo, hi = np.maximum(default.lbx, -2.0), np.minimum(default.ubx, 2.0)
    x = lo + (hi - lo) * rng.random(default.nx)
    knee = np.array(joint_kinds(default.robot)) == "knee"
    g = {}
    for name, problem, factors in (("default", default, lambda fam: np.ones(6, bool)),
                                   ("variant", variant, lambda fam: knee)):
        g[name] = np.array(problem.functions["g"](x, [v, s])).ravel()
        reference = _limit_rows_by_definition(problem, x, v, s, factors)
        limit_rows = [r for r in problem.rows if r.family in FAMILY_LIMIT]
        assert len(limit_rows) == len(reference)
        for r in limit_rows:
            np.testing.assert_allclose(g[name][r.start:r.start + r.size],
                                       reference[r.family, r.label], rtol=1e-12, atol=1e-14)
    assert [(r.family, r.label, r.start) for r in default.rows] == \
        [(r.family, r.label, r.start) for r in variant.rows]
    other = np.concatenate([np.arange(r.start, r.start + r.size) for r in default.rows
                            if r.family not in FAMILY_LIMIT])
    assert np.array_equal(g["default"][other], g["variant"][other])
    assert np.array_equal(default.lbg, variant.lbg) and np.array_equal(default.ubg, variant.ubg)
    assert float(default.functions["cost"](x, [v, s])) == float(
        variant.functions["cost"](x, [v, s]))


def test_scaled_limits_names_become_cells_and_bad_names_are_refused():
    assert ProblemOptions(scaled_limits=("knee",)).scaled_limits == (
        "torque.knee", "velocity.knee", "power.knee")
    assert ProblemOptions(scaled_limits=["torque", "power.hip"]).scaled_limits == (
        "torque.hip", "torque.knee", "torque.ankle", "power.hip")
    assert ProblemOptions(scaled_limits=("torque", "velocity", "power")).scaled_limits is None
    with pytest.raises(ChoiceError, match="unknown limit group 'kne'.*Did you mean 'knee'"):
        ProblemOptions(scaled_limits=("kne",))
    for bad in ((), "knee", 3):
        with pytest.raises(ParameterError, match="scaled_limits"):
            ProblemOptions(scaled_limits=bad)


def test_limit_cells_and_factors(hydroid):
    assert joint_kinds(hydroid) == ["hip", "knee", "ankle"] * 2
    assert limit_cells(("ankle", "torque.hip")) == ("torque.hip", "torque.ankle",
                                                    "velocity.ankle", "power.ankle")
    assert limit_factors(hydroid, "torque", 1.5, None) == 1.5
    np.testing.assert_array_equal(limit_factors(hydroid, "power", 1.5, ("power.knee",)),
                                  [1, 1.5, 1, 1, 1.5, 1])
    np.testing.assert_array_equal(limit_factors(hydroid, "torque", 1.5, ("power.knee",)),
                                  np.ones(6))
    assert [cell_limit(hydroid, c) for c in LIMIT_CELLS] == [30, 10, 20, 6, 10, 20,
                                                             180, 100, 300]


def test_with_limits_changes_the_named_cells_of_both_legs_only(hydroid):
    robot = with_limits(hydroid, {"torque.knee": 14.0, "power.ankle": 250.0})
    np.testing.assert_array_equal(robot.torque_limit, [30, 14, 20, 30, 14, 20])
    np.testing.assert_array_equal(robot.power_limit, [180, 100, 250, 180, 100, 250])
    np.testing.assert_array_equal(robot.velocity_limit, hydroid.velocity_limit)
    assert robot.spec.torque_limits["right_knee"] == 14.0
    np.testing.assert_array_equal(hydroid.torque_limit, [30, 10, 20, 30, 10, 20])
    with pytest.raises(ChoiceError, match="unknown limit cell 'knee'"):
        with_limits(hydroid, {"knee": 14.0})


@pytest.fixture(scope="module")
def guess():
    return guess_solution("heel-toe", 0.9, N)


def test_verify_judges_the_scaled_cells_at_s_and_the_others_at_one(guess):
    """Reference: the worst |x| / (f x_max) - 1 on the verification grid, f = s on the knee
    and 1 elsewhere, the double-support torques those of the QP under those limits."""
    robot, s = guess.robot, 1.4
    sol = dataclasses.replace(guess, problem_options=dataclasses.replace(
        guess.problem_options, scaled_limits=("knee",)))
    report = verify(sol, n=N, limit_scale=s)
    assert report.scaled_limits == ("torque.knee", "velocity.knee", "power.knee")
    assert "at limit scale 1.4000 of torque.knee" in str(report)
    dense = sol.motion.samples(N, sol.distribution, s, scaled_limits=sol.problem_options
                               .scaled_limits)
    f = np.where(np.array(joint_kinds(robot)) == "knee", s, 1.0)
    omega, tau = guess.v[:, robot.actuated_v], dense["tau"]
    for fam, values, limit in (("velocity", omega, robot.velocity_limit),
                               ("torque", tau, robot.torque_limit),
                               ("power", tau * omega, robot.power_limit)):
        worst = float((np.abs(values) / (f * limit)).max() - 1.0)
        assert report.checks[fam].value == pytest.approx(worst, rel=1e-9), fam


def test_weights_resolve_in_order_and_bad_ones_are_refused():
    w = dict(zip(LIMIT_CELLS, cell_weights({"torque": 2.0, "torque.knee": 5.0}), strict=True))
    assert w["torque.hip"] == w["torque.ankle"] == 2.0 and w["torque.knee"] == 5.0
    assert w["velocity.hip"] == 1.0
    with pytest.raises(ParameterError, match=r"weights\['knee'\]"):
        cell_weights({"knee": 0.0})
    with pytest.raises(ChoiceError, match="unknown limit group 'elbow'"):
        cell_weights({"elbow": 1.0})


@pytest.mark.parametrize("kwargs, match", [
    ({"check_speeds": [1.2]}, "speeds below v_max"),
    ({"margin": 0.05}, "margin"),
    ({"weights": [1.0]}, "weights"),
])
def test_size_actuators_refuses_bad_inputs_before_solving(kwargs, match):
    with pytest.raises(ParameterError, match=match):
        size_actuators("flat-foot", 1.0, **kwargs)


def test_limit_scales_refuses_an_unknown_grouping():
    with pytest.raises(ChoiceError, match="unknown grouping 'legs'"):
        limit_scales(0.9, "flat-foot", by="legs")


def test_cli_bad_output_file_is_one_line_error_before_any_solve(capsys, tmp_path):
    assert main(["scales", "--out", str(tmp_path / "x.txt")]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and ".csv or .json" in err
    assert main(["size", "--out", str(tmp_path / "missing" / "x.csv")]) == 1
    assert "an existing folder" in capsys.readouterr().err


def test_limit_scales_save_csv_and_json(tmp_path):
    res = LimitScales("flat-foot", 0.9, "joint", 1.23, {
        "hip": GroupScale("hip", limit_cells(("hip",)), 2.2),
        "knee": GroupScale("knee", limit_cells(("knee",)), math.inf)})
    text = res.save(tmp_path / "s.csv").read_text().splitlines()
    assert text[0] == "group,cells,scale,status,certified"
    assert text[2].startswith("knee,torque.knee velocity.knee power.knee,inf")
    data = json.loads(res.save(tmp_path / "s.json").read_text())
    assert data["uniform"] == 1.23 and data["rows"][0]["scale"] == 2.2
    assert res.limiting == "hip" and res["knee"] == math.inf


# -- solves -------------------------------------------------------------------------------


def _gait_only(sol):
    """``sol``'s gait as a start, without its λ* state (which is of its own NLP's scale)."""
    return dataclasses.replace(sol, status="optimal", limit_scale=math.nan,
                               warm=WarmStart(problem=sol.warm.problem))


@pytest.mark.slow
def test_limit_scales_by_joint_agree_with_resolving_at_the_scaled_limits(hydroid):
    """Each joint's scale s: a robot with that joint's limits times s (1 + 0.5 %) walks
    0.9 m/s optimally, times 0.98 s it does not (both from the group's gait)."""
    res = limit_scales(0.9, "flat-foot", by="joint")
    assert set(res.groups) == {"hip", "knee", "ankle"}
    for group, gs in res.groups.items():
        assert gs.certified and math.isfinite(gs.scale) and gs.scale > res.uniform, group
        for factor, optimal in ((1.005, True), (0.98, False)):
            robot = with_limits(hydroid, {c: factor * gs.scale * cell_limit(hydroid, c)
                                          for c in gs.cells})
            sol = optimize_gait(0.9, "flat-foot", robot=robot,
                                initial_guess=_gait_only(gs.solution))
            assert (sol.status == "optimal") == optimal, (group, factor, sol.message)


@pytest.mark.slow
def test_size_actuators_flat_foot_one_meter_per_second(hydroid):
    """The sized robot walks 1.0 m/s optimally; with the knee torque and the hip torque each
    2 % lower it does not (solves on the sized robot and certified there, from the sizing
    optimum's gait: from the printed robot's λ* gait the solve ends in another, infeasible
    local optimum)."""
    res = size_actuators("flat-foot", 1.0, check_speeds=(), certify=False)
    assert res.status == "sized" and res.speeds == (1.0,)
    assert res.robot.torque_limit[1] == pytest.approx(res.limits["torque.knee"])
    assert optimize_gait(1.0, "flat-foot").status == "infeasible"  # (the printed limits)
    start = res.gaits[1.0]
    assert optimize_gait(1.0, "flat-foot", robot=res.robot,
                         initial_guess=start).status == "optimal"
    for cell in ("torque.knee", "torque.hip"):
        assert 1.0 in res.binding[cell]
        low = with_limits(res.robot, {cell: 0.98 * res.limits[cell]})
        assert optimize_gait(1.0, "flat-foot", robot=low,
                             initial_guess=start).status != "optimal", cell
