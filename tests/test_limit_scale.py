"""Certification at a limit scale: ``verify(solution, limit_scale=s)`` and a certified λ*.

Fast tests judge the built-in guess (no solver run) at several scales against references
computed from its dense samples and its NLP claims; the ``slow`` test solves an
infeasible speed and checks that its λ* holds between the NLP's samples.
"""

import dataclasses

import numpy as np
import pytest
from solutions import guess_solution

from bipedopt import optimize_gait, verify
from bipedopt.constraints.distribution import ROW_TOLERANCE
from bipedopt.exceptions import ParameterError
from bipedopt.optimize.cache import problem_of

N = 300  # the guess's dense samples: verify on as many shares their grid


@pytest.fixture(scope="module")
def guess():
    return guess_solution("heel-toe", 0.9, N)


def _worst_ratio(values, limit, s):
    return float((np.abs(values) / (s * limit)).max() - 1.0)


@pytest.mark.parametrize("s", [1.0, 1.3, 2.5])
def test_limit_families_are_fractions_of_the_scaled_limits(guess, s):
    """Reference: the worst |x| / (s x_max) - 1 of the solution's dense samples, on the
    same grid -- velocities as stored, torques and powers of the samples at scale s (the
    double-support QP's limits are scaled too)."""
    robot = guess.robot
    report = verify(guess, n=N, limit_scale=s)
    assert [t for _, t in report.grid_points] == pytest.approx(
        np.concatenate([np.linspace(0.0, 1.0, c) for c in guess.motion.sample_counts(N)]))
    dense = guess.motion.samples(N, guess.distribution, s)
    omega = guess.v[:, robot.actuated_v]
    tau = dense["tau"]
    assert report.checks["velocity"].value == pytest.approx(
        _worst_ratio(omega, robot.velocity_limit, s), rel=1e-12)
    assert report.checks["torque"].value == pytest.approx(
        _worst_ratio(tau, robot.torque_limit, s), rel=1e-9)
    assert report.checks["power"].value == pytest.approx(
        _worst_ratio(tau * omega, robot.power_limit, s), rel=1e-9)
    assert report.limit_scale == s


def test_scale_one_is_the_printed_limits_and_the_default(guess):
    """A solution not infeasible is judged at the printed limits.

    To ProxSuite's last bits: its vectorised arithmetic depends on where its arrays lie in
    memory, so two verifications of one gait differ there where a QP has active rows.
    """
    default, one = verify(guess, n=N), verify(guess, n=N, limit_scale=1.0)
    assert default.limit_scale == one.limit_scale == 1.0
    assert default.checks.keys() == one.checks.keys()
    for name, check in default.checks.items():
        assert check.value == pytest.approx(one.checks[name].value, rel=1e-12, abs=1e-12), name
    assert str(default).startswith(f"verification on {N} samples: ")


def test_an_infeasible_solution_is_judged_at_its_limit_scale(guess):
    """The gait of an infeasible speed is the one at s = λ*: verify's default scale.

    The constraint families are judged as at an explicit scale; the stored checks see that
    the relabelled guess is no gait at λ* = 1.3 (its dense torques were sampled at 1).
    """
    from bipedopt.constraints import FAMILIES

    infeasible = dataclasses.replace(guess, status="infeasible", limit_scale=1.3)
    default = verify(infeasible, n=N)
    explicit = verify(guess, n=N, limit_scale=1.3)
    assert default.limit_scale == 1.3
    families = [f.name for f in FAMILIES if f.name in explicit.checks]
    assert {k: default.checks[k].value for k in families} == \
        {k: explicit.checks[k].value for k in families}
    assert not default.checks["stored torque"].passed and explicit.checks["stored torque"].passed
    assert default.checks["torque"].value != verify(guess, n=N).checks["torque"].value
    assert str(default).startswith(f"verification on {N} samples at limit scale 1.3000: ")


@pytest.mark.parametrize("s", [0.0, -1.0, np.nan, np.inf, "1", True])
def test_a_bad_limit_scale_is_a_clear_error(guess, s):
    with pytest.raises(ParameterError, match=r"limit_scale = .* must be a finite number > 0"):
        verify(guess, n=N, limit_scale=s)


def test_the_distribution_check_uses_the_nlps_limits_at_the_scale(guess):
    """The guess's double-support wrenches are the QP's without actuator rows. Under the
    NLP's limits at scale s -- s (1 - margin) Table IV -- they are the QP's as long as
    their torques and powers lie within them. Reference: the smallest such s, from the
    claimed torques and powers; 1 % above it the check passes, 1 % below it fails."""
    robot, options = guess.robot, guess.problem_options
    keep = (1.0 - options.limit_margin) * (1.0 + ROW_TOLERANCE)
    s_min = 0.0
    for i, c in enumerate(guess.nlp_samples):
        if len(guess.motion.contacts(i)) < 2:
            continue
        w = c.weights > 0
        tau, omega = c.torque[w], c.v[w][:, robot.actuated_v]
        s_min = max(s_min, (np.abs(tau) / (keep * robot.torque_limit)).max(),
                    (np.abs(tau * omega) / (keep * robot.power_limit)).max())
    assert verify(guess, n=N, limit_scale=1.01 * s_min).checks["distribution"].passed
    assert not verify(guess, n=N, limit_scale=0.99 * s_min).checks["distribution"].passed


# -- an infeasible speed (slow) ----------------------------------------------------------------


@pytest.mark.slow
def test_an_infeasible_speeds_limit_scale_holds_between_the_samples():
    """Flat-foot 0.8 m/s is infeasible; the gait at the λ* of the NLP's samples exceeds
    the limits at that scale between them (the knee and ankle torques), so certification
    added samples there and re-solved λ*. Reference: :func:`verify` at the returned λ* on
    a grid finer than the one used inside, and the NLP's rows at that scale."""
    v = 0.8
    sol = optimize_gait(v, "flat-foot", atlas=False)  # (the cold path)
    assert sol.status == "infeasible", sol.message
    assert sol.limit_scale > 1.0 and sol.report.limit_scale == sol.limit_scale
    assert sol.report.passed, str(sol.report)
    report = verify(sol, n=3000)
    assert report.limit_scale == sol.limit_scale and report.passed, str(report)
    problem = problem_of(sol)[0]
    assert problem.options.extra_samples  # certification added samples for λ*
    g = np.array(problem.functions["g"](sol.x, [v, sol.limit_scale])).ravel()
    assert np.all(g >= problem.lbg - 1e-6) and np.all(g <= problem.ubg + 1e-6)
    # both values are reported: the certified one and the NLP samples' one
    assert 1.0 < sol.limit_scale_samples != sol.limit_scale
    assert f"λ* = {sol.limit_scale:.4f}" in sol.message
    assert f"at the NLP's samples alone λ* = {sol.limit_scale_samples:.4f}" in sol.message
    assert "certified on the dense grid" in sol.message
