"""optimize_gait, GaitSolution and verify.

Fast tests use the built-in initial guess (no solver run); the ``slow`` tests solve the
heel-toe gait at 0.9 m/s once (module fixture) and check the certification against
independent recomputations and deliberate corruptions.
"""

import dataclasses
import math

import numpy as np
import pytest

from bipedopt import GaitSolution, load_solution, optimize_gait, verify
from bipedopt.dynamics.distribution import distribute_batch
from bipedopt.exceptions import ChoiceError, ParameterError, SolutionFileError
from bipedopt.optimize.cache import problem_of
from bipedopt.optimize.guess import initial_guess
from bipedopt.optimize.refine import fill_wrenches
from bipedopt.optimize.solve import SolveOptions, cached_problem, make_solution

V = 0.9


# -- bad input: raised before any solve ------------------------------------------------------


@pytest.mark.parametrize("v", [0.0, -0.5, math.nan, math.inf])
def test_bad_speed_is_a_clear_error(v):
    with pytest.raises(ParameterError, match=r"v = .* must be finite and > 0 \[m/s\]"):
        optimize_gait(v, "heel-toe")


def test_non_numeric_speed_is_a_clear_error():
    with pytest.raises(ParameterError, match=r"v = '0.9' is invalid: it must be a walking speed"):
        optimize_gait("0.9", "heel-toe")


def test_unknown_gait_lists_the_valid_choices():
    with pytest.raises(ChoiceError, match=r"unknown gait 'heel_toes'.*'flat-foot', 'heel-toe'"
                                          r".*Did you mean 'heel"):
        optimize_gait(V, "heel_toes")


@pytest.mark.parametrize("knots", [{"ss": 1}, (3, 0), {"dss": 3}])
def test_bad_knots_are_clear_errors(knots):
    with pytest.raises((ParameterError, ChoiceError), match=r"knots"):
        optimize_gait(V, "heel-toe", knots=knots)


def test_bad_distribution_mode_lists_the_choices():
    with pytest.raises(ChoiceError, match=r"unknown distribution 'closed'.*'qp', 'paper'"):
        optimize_gait(V, "flat-foot", distribution="closed")


# -- solutions without solving ------------------------------------------------------------------


@pytest.fixture(scope="module", params=["flat-foot", "heel-toe"])
def guess_solution(request):
    problem = cached_problem(None, request.param, None)
    x = initial_guess(problem, V)
    return make_solution(problem, x, V, "failed", "built-in guess", math.nan,
                         {"iterations": 0}, n=300)


def test_solution_has_dense_samples_in_the_documented_layout(guess_solution):
    sol = guess_solution
    n = sol.t.size
    assert n >= 200
    assert sol.q.shape == sol.v.shape == sol.a.shape == (n, 9)
    assert sol.tau.shape == (n, 6)
    assert set(sol.foot_wrench) == {"left", "right"}
    assert np.all(np.diff(sol.t) >= 0) and sol.t[0] == 0.0
    assert sol.t[-1] == pytest.approx(sol.duration, abs=1e-12)
    assert sol.duration == pytest.approx(sol.step_length / sol.speed, rel=1e-12)
    ss = sol.phase == "single support"
    assert np.all(sol.foot_wrench["right"][ss] == 0.0)  # the swing foot carries nothing
    assert np.all(sol.foot_wrench["left"][ss][:, 1] != 0.0)


def test_save_load_round_trip_is_exact(guess_solution, tmp_path):
    sol = guess_solution
    back = load_solution(sol.save(tmp_path / "sol.npz"))
    for f in dataclasses.fields(GaitSolution):
        if f.name in ("robot", "report", "warm", "motion", "nlp_samples"):
            continue
        a, b = getattr(sol, f.name), getattr(back, f.name)
        if isinstance(a, np.ndarray):
            np.testing.assert_array_equal(a, b)
        elif isinstance(a, dict) and a and isinstance(next(iter(a.values())), np.ndarray):
            assert a.keys() == b.keys()
            for k in a:
                np.testing.assert_array_equal(a[k], b[k])
        elif f.name == "impulses":
            assert len(a) == len(b)
            for ia, ib in zip(a, b, strict=True):
                assert ia["time"] == ib["time"] and ia["label"] == ib["label"]
                np.testing.assert_array_equal(ia["left"], ib["left"])
        elif isinstance(a, float) and math.isnan(a):
            assert math.isnan(b)
        else:
            assert a == b, f.name
    assert back.robot.total_mass == pytest.approx(44.8)
    for name in ("d", "T_ds", "T"):
        assert getattr(back.motion, name) == getattr(sol.motion, name)
    for a, b in zip(sol.motion.params, back.motion.params, strict=True):
        np.testing.assert_array_equal(a, b)
    assert [s.key for s in back.nlp_samples] == [s.key for s in sol.nlp_samples]
    for a, b in zip(sol.nlp_samples, back.nlp_samples, strict=True):
        for name in a.FIELDS:
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    # the reloaded solution re-evaluates to the same motion
    np.testing.assert_allclose(back.sample(300)["q"], sol.q, atol=1e-12)


def test_save_load_keeps_the_multipliers(guess_solution, tmp_path):
    from bipedopt.solution import WarmStart

    sol = dataclasses.replace(guess_solution, warm=WarmStart(
        np.linspace(-1, 1, guess_solution.x.size), np.arange(7.0)))
    back = load_solution(sol.save(tmp_path / "sol.npz"))
    np.testing.assert_array_equal(back.lam_x, sol.lam_x)
    np.testing.assert_array_equal(back.lam_g, sol.lam_g)


def test_save_load_keeps_the_limit_scale_point_without_cost_multipliers(guess_solution,
                                                                       tmp_path):
    """An infeasible gait (the gait at λ*) has no cost multipliers but its λ* point:
    the file keeps the point alone."""
    from bipedopt.solution import ScalePoint, WarmStart

    n = guess_solution.x.size
    point = ScalePoint(guess_solution.x + 1.0, np.linspace(0, 1, n), np.arange(5.0), 1.25)
    sol = dataclasses.replace(guess_solution, warm=WarmStart(scale_point=point))
    back = load_solution(sol.save(tmp_path / "sol.npz"))
    assert back.lam_x is None and back.lam_g is None
    for name in ("x", "lam_x", "lam_g"):
        np.testing.assert_array_equal(getattr(back.warm.scale_point, name), getattr(point, name))
    assert back.warm.scale_point.scale == 1.25


def test_carry_to_a_problem_with_added_samples_keeps_every_labelled_row():
    """Certification re-solves with added samples: every old variable and row keeps its
    label, so the carried point gives the same values on the old rows and the carried
    multipliers sit on the same rows (zero on the new ones)."""
    from bipedopt.optimize.refine import carry, transfer_vector

    source = cached_problem(None, "heel-toe", None)
    target = cached_problem(None, "heel-toe", None, options=dataclasses.replace(
        source.options, extra_samples=(("ss", 0.5), ("ds", 0.3))))
    assert target.ng > source.ng
    x = source.complete(initial_guess(source, V), V)
    lam_g = np.random.default_rng(0).normal(size=source.ng)
    x_t, _, lam_t = carry(source, target, x, lam_g=lam_g,
                          x_default=transfer_vector(source, x, target, V))
    g_s = np.array(source.functions["g"](x, [V, 1.0])).ravel()
    g_t = np.array(target.functions["g"](x_t, [V, 1.0])).ravel()
    new = {(r.family, r.label) for r in target.rows} - {(r.family, r.label) for r in source.rows}
    assert new and all("[" in label for _, label in new)
    by_label = {(r.family, r.label): r for r in target.rows}
    for r in source.rows:
        t = by_label[(r.family, r.label)]
        np.testing.assert_allclose(g_t[t.start:t.start + t.size], g_s[r.start:r.start + r.size],
                                   atol=1e-9, err_msg=f"{r.family} {r.label}")
        np.testing.assert_array_equal(lam_t[t.start:t.start + t.size],
                                      lam_g[r.start:r.start + r.size])
    for key in new:
        t = by_label[key]
        assert np.all(lam_t[t.start:t.start + t.size] == 0.0)


def test_added_samples_are_snapped_to_the_grid_and_not_repeated():
    from bipedopt.optimize.solve import SAMPLE_GRID, _snap

    out = _snap({("ss", 0.3011), ("ss", 0.30105), ("ds", 0.5), ("ss", 0.7)}, {("ss", 0.7)})
    assert out == (("ds", 0.5), ("ss", 0.302))
    assert all(abs(t / SAMPLE_GRID - round(t / SAMPLE_GRID)) < 1e-9 for _, t in out)
    # a violation the grid cannot separate from a sample gets the finer grid
    assert _snap({("ds", 0.5008)}, {("ds", 0.5)}) == (("ds", 0.5008),)
    assert _snap({("ds", 0.50001)}, {("ds", 0.5)}) == ()


def test_load_rejects_a_file_that_is_not_a_solution(tmp_path):
    bad = tmp_path / "x.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(SolutionFileError, match=r"x.npz: is not a readable .npz archive.*"
                                                r"saved by GaitSolution.save"):
        load_solution(bad)
    with pytest.raises(ParameterError, match=r"an existing file"):
        load_solution(tmp_path / "missing.npz")


@pytest.mark.parametrize("gait", ["flat-foot", "heel-toe"])
def test_paper_and_qp_modes_agree_where_no_double_support_inequality_is_active(gait):
    """Same motion, per double-support sample: the QP mode's torques (wrenches from the
    ProxSuite QP) equal the closed form r2 = K^+ M where no inequality is active, and
    cost no less where one is (the closed form is the unconstrained minimum)."""
    qp, paper = cached_problem(None, gait, None, "qp"), cached_problem(None, gait, None, "paper")
    x = initial_guess(paper, V)
    x_qp = fill_wrenches(qp, np.r_[x, np.zeros(qp.nx - paper.nx)], V)
    out_qp = qp.functions["samples"](x_qp, [V, 1.0])
    out_paper = paper.functions["samples"](x, [V, 1.0])
    q, v, a, tau_qp = (np.array(out_qp[k]) for k in range(4))
    tau_paper = np.array(out_paper[3])
    dists = distribute_batch(qp.robot, q, v, a, qp.phases[0].contacts)
    inactive = np.array([dd.status == "ok" and min(m.min(initial=np.inf)
                                                    for m in dd.margins.values()) > 1e-6
                         for dd in dists])
    assert inactive.any() and (~inactive).any()  # the guess exercises both cases
    np.testing.assert_allclose(tau_qp[inactive], tau_paper[inactive], rtol=1e-7, atol=1e-7)
    c_qp, c_paper = np.sum(tau_qp**2, axis=1), np.sum(tau_paper**2, axis=1)
    assert np.all(c_qp[~inactive] >= c_paper[~inactive] - 1e-8)


# -- a solved gait (slow) ----------------------------------------------------------------------


@pytest.fixture(scope="module")
def solved():
    return optimize_gait(V, "heel-toe", atlas=False)  # (the cold path)


@pytest.mark.slow
def test_heel_toe_at_0p9_is_optimal_and_certified(solved):
    assert solved.status == "optimal", solved.message
    assert solved.limit_scale <= 1.0
    problem = problem_of(solved)[0]  # the certified NLP, with any samples certification added
    assert (solved.stats["nx"], solved.stats["ng"]) == (problem.nx, problem.ng)
    assert solved.x.size == problem.nx
    report = verify(solved, n=3000)  # an independent, finer grid than optimize_gait's
    assert report.passed, str(report)


def test_the_report_of_a_feasible_gait_judges_the_limit_scale_it_returns():
    """A feasible gait is certified before its λ* is solved; the report's λ* row is the
    one an independent :func:`verify` of the returned solution gives (it judged λ* nan:
    the value before the λ* solve)."""
    sol = optimize_gait(0.3, "flat-foot")  # (from the atlas: about a second)
    assert sol.status == "optimal" and 0.0 < sol.limit_scale <= 1.0
    row = sol.report.checks["stored scale"]
    assert f"λ* {sol.limit_scale:.6g} of an optimal gait" in row.where
    assert row == verify(sol).checks["stored scale"]


@pytest.mark.slow
def test_reported_cost_equals_an_independent_quadrature(solved):
    """Criterion (8) by the trapezoidal rule on 2000 samples per phase, torques from
    Pinocchio and ProxSuite. Single support: the torques are unique, so the NLP's share
    of the cost must match to 0.1 %. Double support: between the NLP's samples the
    distribution is the QP's; without the actuator rows it is the unconstrained minimum,
    so the NLP's share cannot be lower."""
    from bipedopt.optimize.evaluate import phase_motion, phase_numbers

    problem = problem_of(solved)[0]
    robot = problem.robot
    d, T_ds, T, _ = phase_numbers(problem, solved.x, V)
    out = problem.functions["samples"](solved.x, [V, 1.0])
    for i, (lay, Ti) in enumerate(zip(problem.phases, (T_ds, T - T_ds), strict=True)):
        tau_nlp = np.array(out[5 * i + 3])
        nlp_share = Ti * lay.quadrature_w @ np.sum(tau_nlp**2, axis=1) / d
        tau_grid = np.linspace(0.0, 1.0, 2001)
        q, v, a = phase_motion(problem, solved.x, V, i, tau_grid)
        tau = np.array([dd.tau for dd in distribute_batch(robot, q, v, a, lay.contacts)])
        dense_share = np.trapezoid(np.sum(tau**2, axis=1), Ti * tau_grid) / d
        if len(lay.contacts) == 1:
            assert nlp_share == pytest.approx(dense_share, rel=1e-3)
        else:
            assert nlp_share >= dense_share * (1 - 1e-3)


@pytest.mark.slow
def test_grid_contact_and_torque_checks_match_the_proxsuite_qp(solved):
    """verify's grid: one-foot wrenches from the base rows, two feet from the batch QP.

    Reference: :func:`distribute` (ProxSuite, one sample at a time) on the same grid;
    the worst contact margin and torque ratio must agree.
    """
    from bipedopt.dynamics.distribution import distribute, distribution_constraints

    n = 300
    report = verify(solved, n=n)
    motion = solved.motion
    robot = motion.robot
    limits = (robot.torque_limit, robot.power_limit)
    contact, torque = -np.inf, -np.inf
    for i, Ti in enumerate(motion.durations):
        grid = np.linspace(0.0, 1.0, max(20, int(round(n * Ti / motion.T))))
        contacts = motion.contacts(i)
        C = distribution_constraints(robot, contacts)[0]
        for q, v, a in zip(*motion.phase_motion(i, grid), strict=True):
            dd = distribute(robot, q, v, a, contacts, limits=limits)
            contact = max(contact, -(C @ dd.lam).min())
            torque = max(torque, (np.abs(dd.tau) / robot.torque_limit).max() - 1.0)
    worst_contact = max(report.checks[f].value for f in ("unilateral", "friction", "cop"))
    assert worst_contact == pytest.approx(contact, abs=1e-6)
    assert report.checks["torque"].value == pytest.approx(torque, abs=1e-6)


@pytest.mark.slow
def test_corrupted_wrenches_fail_the_dynamics_check(solved):
    samples = tuple(dataclasses.replace(s, wrench=1.05 * s.wrench) if s.key == "ds" else s
                    for s in solved.nlp_samples)
    report = verify(dataclasses.replace(solved, nlp_samples=samples), n=500)
    assert not report.checks["dynamics"].passed
    assert report.checks["closure"].passed  # the motion itself is untouched


@pytest.mark.slow
def test_another_distribution_of_the_same_motion_fails_the_distribution_check(solved):
    """Wrenches moved along the null space of the base rows: dynamics hold, the QP differs.

    At every double-support sample lambda moves by the unit null vector of J_b^T (which
    leaves eq. (11) satisfied) and the torques by -J_a^T of that move, scaled to change
    them by ~0.05 N.m -- 50 times the check's tolerance, far below any limit.
    """
    from scipy.linalg import null_space

    from bipedopt.dynamics.contact import contact_jacobian

    robot = solved.robot
    samples = []
    for i, s in enumerate(solved.nlp_samples):
        contacts = solved.motion.contacts(i)
        if len(contacts) < 2:
            samples.append(s)
            continue
        wrench, torque = s.wrench.copy(), s.torque.copy()
        for k, q in enumerate(s.q):
            J = contact_jacobian(robot, q, contacts)
            n = null_space(J[:, robot.base_v].T)[:, 0]
            step = 0.05 / np.abs(J[:, robot.actuated_v].T @ n).max()
            wrench[k] += step * n
            torque[k] -= J[:, robot.actuated_v].T @ (step * n)
        samples.append(dataclasses.replace(s, wrench=wrench, torque=torque))
    report = verify(dataclasses.replace(solved, nlp_samples=tuple(samples)), n=500)
    assert report.checks["dynamics"].passed  # the NLP's torques follow its wrenches
    assert not report.checks["distribution"].passed
    assert 0.02 < report.checks["distribution"].value < 0.1


@pytest.mark.slow
def test_swing_foot_pushed_into_the_ground_fails_the_clearance_check(solved):
    motion = solved.motion
    ss = [p.key for p in motion.gait.phases].index("ss")
    names = motion.gait.phases[ss].configuration.independent()
    params = motion.params[ss].copy()
    for name in ("q3", "q4"):  # straighten the swing leg at the mid-swing knots
        params[names.index(name), 1:motion.knots.ss - 1] = 0.0
    bad = dataclasses.replace(motion, params=tuple(params if i == ss else p
                                                   for i, p in enumerate(motion.params)))
    report = verify(dataclasses.replace(solved, motion=bad), n=500)
    assert not report.checks["clearance"].passed
    assert report.checks["closure"].passed


@pytest.mark.slow
def test_a_cost_solve_stops_at_its_iteration_cap(monkeypatch):
    """IPOPT's options are fixed per solver; the per-call cap is an iteration callback,
    called every CALLBACK_STEP iterations: a cap is met exactly at a multiple of it and
    otherwise at the next one (this solve needs more than 100 iterations)."""
    from bipedopt.optimize import ipopt

    problem = cached_problem(None, "heel-toe", None)
    x0 = initial_guess(problem, V)
    step = ipopt.CALLBACK_STEP
    for cap, stop in ((2 * step, 2 * step), (2 * step + 1, 3 * step)):
        monkeypatch.setattr(ipopt, "COST_ITERATIONS", cap)
        res = ipopt.Solvers(problem, {}).solve_cost(x0, V, 1.0)
        assert res.stats["return_status"] == "User_Requested_Stop" and not res.success
        assert res.stats["iter_count"] == stop
    monkeypatch.setattr(ipopt, "COST_ITERATIONS", 10**6)  # the same solver, uncapped
    res = ipopt.Solvers(problem, {}).solve_cost(x0, V, 1.0)
    assert res.stats["iter_count"] > 3


def test_casadis_openblas_runs_one_thread_unless_the_user_chose(monkeypatch):
    """Reference: OpenBLAS's own count (``openblas_get_num_threads``), after the limit and
    after a solver was built (the library IPOPT's plugin loads is the one limited)."""
    import ctypes
    import os

    import casadi as ca

    from bipedopt.optimize import ipopt

    blas = ctypes.CDLL(os.path.join(os.path.dirname(ca.__file__), "libcasadi-tp-openblas.so.0"))
    monkeypatch.setattr(ipopt, "_BLAS_LIMITED", [])
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "2")
    blas.openblas_set_num_threads(2)
    ipopt._limit_blas_threads()
    assert blas.openblas_get_num_threads() == 2  # the user's choice is kept
    monkeypatch.setattr(ipopt, "_BLAS_LIMITED", [])
    monkeypatch.delenv("OPENBLAS_NUM_THREADS")
    problem = cached_problem(None, "heel-toe", None)
    ipopt.Solvers(problem, {"ipopt.max_iter": 999})._get("cold")  # a new solver
    assert blas.openblas_get_num_threads() == ipopt.BLAS_THREADS == 1


def test_a_further_solver_of_a_problem_takes_the_iterates_of_one_built_on_its_expressions(
        monkeypatch):
    """Solvers after the first of a problem evaluate f and g through one SX Function of
    it (an MX oracle); reference: nlpsol on the NLP's expressions with the same options
    and derivative Functions, 40 iterations from the built-in guess, to the last bit."""
    import casadi as ca

    from bipedopt.optimize import ipopt

    problem = cached_problem(None, "heel-toe", None)
    x0 = initial_guess(problem, V)
    solvers = ipopt.Solvers(problem, {})
    solvers._get("cold")  # the first: generates the derivatives from the expressions
    monkeypatch.setattr(ipopt, "COST_ITERATIONS", 40)
    res = solvers.solve_cost(x0, V, 1.0, kind="feasible")
    assert isinstance(problem._solvers["oracle"], ca.Function)
    assert res.stats["iter_count"] == 40
    nlp = problem.nlp
    v, s = nlp["p"][0], nlp["p"][1]
    w = ca.SX.sym("w", 2)
    reference = ca.nlpsol("reference", "ipopt", {
        "x": ca.vertcat(nlp["x"], s), "p": ca.vertcat(v, w), "f": w[0] * nlp["f"] + w[1] * s,
        "g": nlp["g"]}, {**ipopt.DEFAULT_IPOPT, **ipopt.SOLVER_KINDS["feasible"],
                         **problem._solvers["derivatives"], "ipopt.max_iter": 40})
    out = reference(x0=np.r_[x0, 1.0], lbx=np.r_[problem.lbx, 1.0],
                    ubx=np.r_[problem.ubx, 1.0], lbg=problem.lbg, ubg=problem.ubg,
                    p=[V, 1.0, 0.0])
    assert reference.stats()["iter_count"] == 40
    np.testing.assert_array_equal(np.array(out["x"]).ravel()[:-1], res.x)
    np.testing.assert_array_equal(np.array(out["lam_g"]).ravel(), res.lam_g)


@pytest.mark.slow
def test_near_the_limits_the_limit_scale_comes_first(solved, monkeypatch):
    """From a neighbour near its limits, λ* is solved first (warm from the neighbour's
    companion); past the range end no cost solve runs. Reference: the rows of the NLP at
    scale λ* (all within their bounds) and, at a feasible speed, the cost-first path."""
    from bipedopt.optimize import solve

    monkeypatch.setattr(solve, "NEAR_LIMIT", 1.0)
    cost_first = optimize_gait(0.91, "heel-toe", initial_guess=solved)
    assert [s["stage"] for s in cost_first.stats["stages"]][0] == "cost@1 warm"
    monkeypatch.setattr(solve, "NEAR_LIMIT", 0.9)  # the 0.9 m/s gait has λ* ≈ 0.96
    scale_first = optimize_gait(0.91, "heel-toe", initial_guess=solved)
    assert [s["stage"] for s in scale_first.stats["stages"]][0] == "limit scale warm"
    assert scale_first.status == cost_first.status == "optimal"
    assert scale_first.cost == pytest.approx(cost_first.cost, rel=1e-6)
    assert scale_first.limit_scale == pytest.approx(cost_first.limit_scale, rel=1e-6)

    past = optimize_gait(0.97, "heel-toe", initial_guess=scale_first)
    assert past.status == "infeasible" and past.limit_scale > 1.0
    stages = [s["stage"] for s in past.stats["stages"]]  # (then λ* certified, if need be)
    assert stages[0] == "limit scale warm"
    assert all(s.startswith("limit scale +") for s in stages[1:]), stages
    problem = problem_of(past)[0]
    g = np.array(problem.functions["g"](past.x, [0.97, past.limit_scale])).ravel()
    assert np.all(g >= problem.lbg - 1e-6) and np.all(g <= problem.ubg + 1e-6)
    g1 = np.array(problem.functions["g"](past.x, [0.97, 1.0])).ravel()
    assert np.any(g1 > problem.ubg + 1e-6) or np.any(g1 < problem.lbg - 1e-6)


@pytest.mark.slow
def test_scale_first_from_the_builtin_guess_skips_the_cost_past_the_range():
    """``SolveOptions(scale_first=True)`` also applies to a cold start: at an infeasible
    speed only the λ* stage runs. Reference: the NLP's rows, all within their bounds at
    the λ* found and not all at the printed limits; the default path (cost first) finds
    the speed infeasible too. Their λ* need not agree: the λ* problem has local minima
    (from the cost stage's last iterate IPOPT reaches 1.492, from the guess 1.509)."""
    v = 1.1
    scale_first = optimize_gait(v, "flat-foot", options=SolveOptions(scale_first=True),
                                atlas=False)
    stages = [s["stage"] for s in scale_first.stats["stages"]]  # (then λ* certified)
    assert stages[0] == "limit scale"
    assert all(s.startswith("limit scale +") for s in stages[1:]), stages
    default = optimize_gait(v, "flat-foot", atlas=False)
    assert [s["stage"] for s in default.stats["stages"]][0] == "cost@1"
    for sol in (scale_first, default):
        assert sol.status == "infeasible" and sol.limit_scale > 1.0
        problem = problem_of(sol)[0]
        g = np.array(problem.functions["g"](sol.x, [v, sol.limit_scale])).ravel()
        assert np.all(g >= problem.lbg - 1e-6) and np.all(g <= problem.ubg + 1e-6)
        g1 = np.array(problem.functions["g"](sol.x, [v, 1.0])).ravel()
        assert np.any(g1 > problem.ubg + 1e-6) or np.any(g1 < problem.lbg - 1e-6)


def test_grid_tolerances_of_unmargined_rows_are_the_nlps_constraint_tolerance():
    """Rows the NLP imposes without a margin (the URDF joint-angle limits, in rad) cannot
    be certified tighter than IPOPT meets them; margined ones (torque, velocity, power:
    1 % kept free) are checked against the printed limits at that same relative level."""
    from bipedopt.constraints import family
    from bipedopt.constraints.distribution import ROW_TOLERANCE
    from bipedopt.optimize.problem import ProblemOptions
    from bipedopt.optimize.solve import DEFAULT_IPOPT

    assert ROW_TOLERANCE == DEFAULT_IPOPT["ipopt.constr_viol_tol"]
    assert family("position").tolerance >= DEFAULT_IPOPT["ipopt.constr_viol_tol"]
    assert ProblemOptions().limit_margin > 100 * ROW_TOLERANCE


@pytest.mark.slow
def test_a_failed_certification_re_solve_is_told_infeasible_by_its_limit_scale():
    """Flat-foot 0.73 m/s, λ* first from the built-in guess: λ* = 0.996 <= 1 on the NLP,
    but the optimum overshoots the knee torque limit by 8.6 % between samples, and after
    certification added samples there the cost re-solve fails. λ* on that refined NLP
    (> 1) says why: the speed is infeasible once the torques hold between the samples.
    Reference: the sweep's bisection finds 0.73 infeasible (λ* 1.005) and 0.725 optimal
    (λ* 0.999)."""
    sol = optimize_gait(0.73, "flat-foot", options=SolveOptions(homotopy=(), scale_first=True),
                        atlas=False)
    assert sol.status == "infeasible", sol.message
    assert 1.0 < sol.limit_scale < 1.02
    assert "with the samples certification added" in sol.message
    refined = problem_of(sol)[0]
    assert refined.options.extra_samples  # λ* and the gait are those of the refined NLP
    assert sol.companion[0] is refined and sol.companion[1].scale == sol.limit_scale
    assert "torque" in sol.violated  # at the printed limits


@pytest.mark.slow
def test_cold_fallback_finds_the_feasible_gait_at_0p38():
    """Heel-toe 0.38 m/s from the built-in guess: the cost solve stops at its iteration
    cap; λ* from where it stopped (not from the guess, which ended at a local λ* of 2.35
    and reported the speed infeasible) is below 1, and the certified optimum follows.
    Reference: the sweep's neighbours 0.37-0.39 m/s are optimal with λ* ≈ 0.70-0.75."""
    sol = optimize_gait(0.38, "heel-toe", atlas=False)
    assert sol.status == "optimal", sol.message
    assert sol.report.passed and sol.limit_scale < 1.0


@pytest.mark.slow
def test_a_sweeps_warm_solve_on_the_lifted_dynamics_finds_the_same_optimum(solved):
    """The sweep's default solver solves warm starts on the lifted dynamics. Reference:
    the same warm start on the default transcription (the same NLP, so the same local
    optimum to IPOPT's tolerance), and the independent certification."""
    from bipedopt.optimize.sweep import solve_gait

    base = optimize_gait(0.89, "heel-toe", initial_guess=solved)
    lifted = solve_gait(0.89, "heel-toe", initial_guess=solved)
    assert not base.problem_options.lift_dynamics
    assert lifted.problem_options.lift_dynamics
    assert base.status == lifted.status == "optimal", lifted.message
    assert verify(lifted).passed
    # both converge to IPOPT's tolerance, 1e-8 on the scaled KKT conditions (measured:
    # the costs agree to 2e-11, the λ* to 5e-11)
    assert lifted.cost == pytest.approx(base.cost, rel=1e-7)
    assert lifted.limit_scale == pytest.approx(base.limit_scale, rel=1e-7)
    assert lifted.step_length == pytest.approx(base.step_length, abs=1e-7)


@pytest.mark.slow
def test_a_saved_solution_starts_the_next_lambda_star_warm_from_its_own(solved, tmp_path):
    """λ* of an optimum is saved with it (its :class:`ScalePoint`): a later process's
    neighbouring speed starts its λ* solve warm from that point. References: the λ* the
    in-process solution carries (the same numbers after the round trip), the λ* of the
    neighbour solved warm from the in-process solution (the same local minimum), and
    the λ* solve's own KKT point (it converges where it starts: few iterations)."""
    from bipedopt.optimize.cache import companion_of

    assert solved.warm.scale_point is not None
    assert solved.warm.scale_point.scale == solved.limit_scale
    back = load_solution(solved.save(tmp_path / "sol.npz"))
    point = back.warm.scale_point
    np.testing.assert_array_equal(point.x, solved.warm.scale_point.x)
    np.testing.assert_array_equal(point.lam_g, solved.warm.scale_point.lam_g)
    problem, res = companion_of(back)  # rebuilt on the file's NLP
    assert (problem.nx, problem.ng) == (point.x.size, point.lam_g.size)
    here = optimize_gait(0.895, "heel-toe", initial_guess=solved)
    later = optimize_gait(0.895, "heel-toe", initial_guess=back)
    stages = [s["stage"] for s in later.stats["stages"]]
    assert "limit scale warm" in stages, stages
    assert later.limit_scale == pytest.approx(here.limit_scale, rel=1e-6)
    assert later.cost == pytest.approx(here.cost, rel=1e-7)
