"""The NLP transcription (paper §4, Tables II/III, eqs. (8), (27)-(32)); no solver runs here.

References are independent of the code under test: the paper's variable counts,
fourth-order central finite differences of the NLP functions, Pinocchio inverse
dynamics (with the paper's closed-form force distribution, or the NLP's own wrench
variables) for the cost quadrature, the gait's description for the clearance rows,
and exact spline nesting for knot refinement.
"""

from functools import cache

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from bipedopt.dynamics.contact import contact_jacobian, impact
from bipedopt.dynamics.distribution import paper_distribution
from bipedopt.exceptions import ChoiceError, ParameterError
from bipedopt.optimize.evaluate import phase_motion, phase_numbers
from bipedopt.optimize.guess import initial_guess
from bipedopt.optimize.problem import (
    FAMILIES,
    LIFTED_FAMILIES,
    Knots,
    ProblemOptions,
    build_problem,
)
from bipedopt.optimize.refine import transfer_vector

GAITS = ("flat-foot", "heel-toe")
V = 0.9  # [m/s] speed of the built-in guess used throughout
PAPER = ("qf1", "qf2", "q1", "q2", "q3", "q4", "q5", "x", "y")


@cache
def _problem(gait, distribution="qp", knots=None, nodes=5, lifted=False, lift_dynamics=False):
    """The NLP without lifting (its structure is the paper's); the lifted NLP is checked
    against it in test_lifted_problem_is_the_same_nlp."""
    return build_problem(gait, knots=knots, distribution=distribution,
                         options=ProblemOptions(nodes_per_interval=nodes,
                                                ds_nodes_per_interval=nodes, lifted=lifted,
                                                lift_dynamics=lift_dynamics))


@cache
def _guess(gait, distribution="qp"):
    return initial_guess(_problem(gait, distribution), V)


def _cost(problem, x):
    return float(problem.functions["cost"](x, [V, 1.0]))


def _numeric_cost(problem, x, nodes_from=None):
    """Criterion (8) of ``x``'s motion by the Lobatto rule of ``nodes_from``, with torques
    from Pinocchio numerics and the paper's closed-form distribution."""
    nodes_from = nodes_from or problem
    d, T_ds, T, _ = phase_numbers(problem, x, V)
    total = 0.0
    for i, lay in enumerate(nodes_from.phases):
        q, v, a = phase_motion(problem, x, V, i, lay.quadrature_tau)
        tau = np.array([paper_distribution(problem.robot, *s, lay.contacts).tau
                        for s in zip(q, v, a, strict=True)])
        total += [T_ds, T - T_ds][i] * lay.quadrature_w @ np.sum(tau**2, axis=1)
    return total / d


# -- variables (Tables II and III) ---------------------------------------------------------


def test_problems_of_one_robot_share_its_transcription_with_the_same_bits(hydroid, rng):
    """The SymbolicModel is built once per robot; an NLP built on it evaluates g and the
    cost to the last bit as one built on a fresh transcription (at a random point)."""
    from bipedopt.optimize import problem as module

    first = build_problem("flat-foot", robot=hydroid)
    shared = module._SYMBOLIC[hydroid]
    again = build_problem("flat-foot", robot=hydroid)
    assert module._SYMBOLIC[hydroid] is shared
    module._SYMBOLIC.pop(hydroid)
    fresh = build_problem("flat-foot", robot=hydroid)
    assert module._SYMBOLIC[hydroid] is not shared
    x = rng.uniform(-0.3, 0.3, first.nx)
    for name in ("g", "cost"):
        ref = np.array(first.functions[name](x, [0.7, 1.0]))
        for pr in (again, fresh):
            np.testing.assert_array_equal(np.array(pr.functions[name](x, [0.7, 1.0])), ref)


def test_paper_variable_counts():
    assert _problem("flat-foot", "paper").n_motion == 31  # n_SS = 4, n_DS = 2
    assert _problem("heel-toe", "paper").n_motion == 32  # n_SS = 3, n_DS = 3
    assert _problem("flat-foot").knots == Knots(ss=4, ds=2)
    assert _problem("heel-toe").knots == Knots(ss=3, ds=3)


@pytest.mark.parametrize(("ss", "ds"), [(2, 2), pytest.param(3, 4, marks=pytest.mark.slow),
                                        pytest.param(5, 3, marks=pytest.mark.slow),
                                        pytest.param(7, 5, marks=pytest.mark.slow)])
def test_variable_counts_follow_tables_ii_and_iii(ss, ds):
    gait1 = build_problem("gait1", knots=(ss, ds), distribution="paper",
                          options=ProblemOptions(nodes_per_interval=2, ds_nodes_per_interval=2,
                                                 lifted=False))
    gait2 = build_problem("gait2", knots={"ss": ss, "ds": ds}, distribution="paper",
                          options=ProblemOptions(nodes_per_interval=2, ds_nodes_per_interval=2,
                                                 lifted=False))
    assert gait1.n_motion == 6 * ss + 4 * ds - 1  # Table II
    assert gait2.n_motion == 6 * ss + 5 * ds - 1  # Table III
    for problem in (gait1, gait2):
        # paper mode: no wrench variables, only the motion and its lifted samples
        assert problem.nx == problem.n_motion + problem.n_lifted
        assert problem.nlp["x"].shape == (problem.nx, 1)


@pytest.mark.parametrize("gait", GAITS)
def test_variable_blocks_are_the_tables_rows(gait):
    problem = _problem(gait, "paper")
    names = [b.name for b in problem.blocks]
    assert names[:3] == ["d", "T_ds", "landing.q"]

    def coords(block):
        return [label.split("(")[0] for label in problem.block(block).labels]

    ds = ["qf2", "q1", "q2", "q5"] if gait == "flat-foot" else ["qf1", "qf2", "q1", "q2", "q5"]
    assert coords("landing.q") == (["q5", "x", "y"] if gait == "flat-foot"
                                   else ["qf2", "q5", "x", "y"])
    assert coords("ds.end_velocity") == [f"d{n}" for n in ds]
    assert sorted(coords("ds.end")) == sorted(["qf2", "q1", "q2", "q5"])  # qf1(T_DS) = 0
    assert coords("ss.end_velocity") == [f"d{n}" for n in ("qf2", "q1", "q2", "q3", "q4", "q5")]
    assert problem.block("ss.knots").size == 6 * (problem.knots.ss - 2)
    if problem.knots.ds > 2:
        assert problem.block("ds.knots").size == len(ds) * (problem.knots.ds - 2)
    # blocks tile x in order
    starts = np.cumsum([0] + [b.size for b in problem.blocks])
    assert [b.start for b in problem.blocks] == list(starts[:-1])
    assert starts[-1] == problem.nx == problem.lbx.size == problem.ubx.size
    assert np.all(problem.lbx < problem.ubx)


@pytest.mark.parametrize("gait", GAITS)
def test_qp_mode_adds_one_wrench_per_double_support_sample(gait):
    problem = _problem(gait)
    lay = problem.phases[0]
    dim = sum(c.dim for c in lay.contacts)
    assert dim == (5 if gait == "flat-foot" else 4)  # flat + toe, heel + toe
    n_nodes = (lay.n_knots - 1) * (problem.options.ds_nodes_per_interval - 1) + 1
    assert problem.block("ds.wrench").size == n_nodes * dim
    assert problem.nx == problem.n_motion + n_nodes * dim
    assert not any(b.name.endswith(".wrench") for b in _problem(gait, "paper").blocks)


# -- errors -----------------------------------------------------------------------------


def test_unknown_gait_lists_valid_names():
    with pytest.raises(ChoiceError, match=r"unknown gait 'gait3'; valid choices: "
                       r"'flat-foot', 'heel-toe', 'gait1', 'gait2'"):
        build_problem("gait3")


@pytest.mark.parametrize("knots", [(1, 3), (4, 1), {"ss": 0}, (3.5, 2), {"ds": True}])
def test_bad_knots_raise_parameter_error(knots):
    with pytest.raises(ParameterError, match=r"knots\.(ss|ds) = .* must be an integer >= 2"):
        build_problem("heel-toe", knots=knots)


def test_knots_of_wrong_form():
    with pytest.raises(ParameterError, match=r"knots = 5 is invalid: it must be None, Knots"):
        build_problem("heel-toe", knots=5)
    with pytest.raises(ChoiceError, match=r"unknown knots key 'sss'; valid choices: 'ss', 'ds'"):
        build_problem("heel-toe", knots={"sss": 3})


def test_bad_distribution_mode():
    with pytest.raises(ChoiceError, match=r"unknown distribution 'closed'; valid choices: "
                       r"'qp', 'paper'"):
        build_problem("heel-toe", distribution="closed")
    with pytest.raises(ChoiceError, match=r"unknown distribution 'QP'"):
        ProblemOptions(distribution="QP")


def test_bad_options():
    with pytest.raises(ParameterError, match=r"nodes_per_interval = 1 .* integer >= 2"):
        build_problem("heel-toe", options=ProblemOptions(nodes_per_interval=1))
    with pytest.raises(ParameterError, match=r"limit_margin = 0.7 .* in \[0, 0.5\)"):
        ProblemOptions(limit_margin=0.7)
    with pytest.raises(ChoiceError, match=r"unknown rear_toe_impulse 'none'"):
        ProblemOptions(rear_toe_impulse="none")


# -- constraints --------------------------------------------------------------------------


@pytest.mark.parametrize("gait", GAITS)
@pytest.mark.parametrize("distribution", ["qp", "paper"])
def test_constraint_families_and_rows(gait, distribution):
    problem = _problem(gait, distribution)
    expected = set(FAMILIES) | ({"dynamics"} if distribution == "qp" else set())
    assert set(problem.families()) == expected
    starts = np.cumsum([0] + [r.size for r in problem.rows])
    assert [r.start for r in problem.rows] == list(starts[:-1])
    assert starts[-1] == problem.ng == problem.nlp["g"].shape[0]
    assert problem.lbg.shape == problem.ubg.shape == (problem.ng,)
    assert np.all(problem.lbg <= problem.ubg)
    for r in problem.rows:
        if r.family == "dynamics":  # eq. (11) as equalities
            assert np.all(r.lb == 0) and np.all(r.ub == 0)
    samples = {f"{lay.key}[{k}]" for lay in problem.phases
               for k in range(len(lay.quadrature_tau))}
    # Table IV limits, knee flexion and contact forces at every constraint sample
    for family in ("torque", "velocity", "power", "knee", "unilateral", "friction"):
        assert {r.label for r in problem.rows if r.family == family} == samples, family
    # leg reach where a leg closes the chain: double support and the landing
    reach = {r.label for r in problem.rows if r.family == "reach"}
    assert reach == {s for s in samples if s.startswith("ds[")} | {"landing"}
    for family in ("torque", "velocity", "power"):
        assert all(r.size >= 6 for r in problem.rows if r.family == family)  # 6 joints


def _expected_clearance(gait, n_ds, n_ss):
    """Heel/toe points off the ground at each sample, from the gait's description (§2):
    gait 1: front foot flat in DS, rear heel up; the rear toe takes off at the SS start and
    the swing foot lands flat. Gait 2: front toe up in DS until it lands at the DS end, rear
    heel up after t = 0 (flat at the landing instant); the swing foot lands on its heel."""
    swing = {"right heel", "right toe"}
    if gait == "flat-foot":
        ds = [set()] + [{"right heel"}] * (n_ds - 1)
        ss = [{"right heel"}] + [swing] * (n_ss - 2) + [set()]
    else:
        ds = [{"left toe"}] + [{"left toe", "right heel"}] * (n_ds - 2) + [{"right heel"}]
        ss = [{"right heel"}] + [swing] * (n_ss - 2) + [{"right toe"}]
    return {**{f"ds[{k}]": p for k, p in enumerate(ds)},
            **{f"ss[{k}]": p for k, p in enumerate(ss)}}


@pytest.mark.parametrize("gait", GAITS)
def test_clearance_rows_are_the_points_off_the_ground(gait):
    """Eq. (32) applies exactly to the heel and toe points that are off the ground."""
    problem = _problem(gait, "paper")
    found: dict[str, set] = {}
    for r in problem.rows:
        if r.family == "clearance":
            sample, side, point = r.label.split()
            found.setdefault(sample, set()).add(f"{side} {point}")
    expected = _expected_clearance(gait, *(len(lay.quadrature_tau) for lay in problem.phases))
    assert found == {k: v for k, v in expected.items() if v}


def test_clearance_rows_with_refined_knots():
    problem = build_problem("flat-foot", knots=Knots(4, 2).refined(), distribution="paper",
                            options=ProblemOptions(nodes_per_interval=2, ds_nodes_per_interval=2))
    found: dict[str, set] = {}
    for r in problem.rows:
        if r.family == "clearance":
            sample, side, point = r.label.split()
            found.setdefault(sample, set()).add(f"{side} {point}")
    expected = _expected_clearance("flat-foot",
                                   *(len(lay.quadrature_tau) for lay in problem.phases))
    assert found == {k: v for k, v in expected.items() if v}


# -- derivatives ------------------------------------------------------------------------


def _fd(f, x, h):
    """Fourth-order central differences of f (a CasADi Function of (x, p)) at x."""
    fm = f.map(4)
    cols = []
    for i in range(x.size):
        e = np.zeros(x.size)
        e[i] = h
        F = np.array(fm(np.column_stack([x + 2 * e, x + e, x - e, x - 2 * e]), [V, 1.0]))
        cols.append((-F[:, 0] + 8 * F[:, 1] - 8 * F[:, 2] + F[:, 3]) / (12 * h))
    return np.column_stack(cols)


@pytest.mark.parametrize("gait", [GAITS[0], pytest.param(GAITS[1], marks=pytest.mark.slow)])
@pytest.mark.parametrize(("distribution", "lifted", "lift_dynamics"),
                         [("qp", False, False),
                          pytest.param("paper", False, False, marks=pytest.mark.slow),
                          pytest.param("qp", True, False, marks=pytest.mark.slow),
                          pytest.param("qp", True, True, marks=pytest.mark.slow)])
def test_gradients_match_finite_differences(gait, distribution, lifted, lift_dynamics):
    problem = _problem(gait, distribution, lifted=lifted, lift_dynamics=lift_dynamics)
    x = _guess(gait, distribution)
    if lifted:
        x = transfer_vector(_problem(gait, distribution), x, problem, V)
    X, p = problem.nlp["x"], problem.nlp["p"]
    derivs = ca.Function("j", [X, p], [ca.jacobian(problem.nlp["g"], X),
                                       ca.gradient(problem.nlp["f"], X)])
    J, grad = (np.array(o) for o in derivs(x, [V, 1.0]))
    grad = grad.ravel()
    h = 1e-4
    # cost: relative 1e-5 on every entry above 1e-3 of the largest
    grad_fd = _fd(problem.functions["cost"], x, h).ravel()
    # lifted torques: the cost depends on them (and d, T_DS) only
    sel = np.r_[tuple(np.arange(problem.nx)[b.slice] for b in problem.lifted_blocks
                      if b.name.endswith(".torque"))] if lift_dynamics else np.arange(problem.nx)
    big = np.abs(grad) > 1e-3 * np.abs(grad[sel]).max()
    assert big.sum() > sel.size // (6 if lifted and not lift_dynamics else 2)
    assert (np.abs(grad - grad_fd)[big] / np.abs(grad[big])).max() < 1e-5
    # constraints: relative 1e-5, plus an absolute floor of 1e-6 x the row's largest entry
    # (at least 1e-6) for the finite-difference round-off of rows with large values
    J_fd = _fd(problem.functions["g"], x, h)
    floor = 1e-6 * np.maximum(np.abs(J).max(axis=1, keepdims=True), 1.0)
    ratio = np.abs(J - J_fd) / (1e-5 * np.abs(J) + floor)
    worst = np.unravel_index(np.argmax(ratio), J.shape)
    row = next(r for r in problem.rows if r.start <= worst[0] < r.start + r.size)
    assert ratio.max() < 1.0, f"{row.family} {row.label}: {J[worst]} vs {J_fd[worst]}"
    # the check is not vacuous (the lifted Jacobian is sparse: ~10 entries per column)
    assert (np.abs(J) > floor).sum() > (5 * J.shape[1] if lifted else 0.05 * J.size)


# -- cost quadrature ---------------------------------------------------------------------


@pytest.mark.parametrize("gait", GAITS)
def test_paper_mode_cost_is_the_quadrature_of_pinocchio_torques(gait):
    """Cost (8) equals sum_phases T_i sum_k w_k |Gamma_k|^2 / d with Gamma from Pinocchio
    numerics and the paper's closed-form distribution (eqs. (19), (26), (28))."""
    problem = _problem(gait, "paper")
    x = _guess(gait, "paper")
    assert abs(_cost(problem, x) / _numeric_cost(problem, x) - 1.0) < 1e-10


@pytest.mark.parametrize("gait", GAITS)
def test_qp_mode_torques_and_cost_from_the_wrench_variables(gait, hydroid):
    """QP mode: Gamma = S (rnea(q, v, a) - J^T lambda) (eq. (12)) with the NLP's wrenches,
    recomputed with Pinocchio, and the cost is their quadrature."""
    problem = _problem(gait)
    x = _guess(gait)
    out = problem.functions["samples"](x, [V, 1.0])
    d, T_ds, T, _ = phase_numbers(problem, x, V)
    data = hydroid.model.createData()
    total = 0.0
    for i, lay in enumerate(problem.phases):
        q, v, a, tau, lam = (np.array(out[5 * i + k]) for k in range(5))
        assert q.shape[0] == len(lay.quadrature_tau)
        tau_ref = []
        for k in range(q.shape[0]):
            h = pin.rnea(hydroid.model, data, q[k], v[k], a[k])
            J = contact_jacobian(hydroid, q[k], lay.contacts)
            tau_ref.append((h - J.T @ lam[k])[hydroid.actuated_v])
        tau_ref = np.array(tau_ref)
        np.testing.assert_allclose(tau, tau_ref, rtol=0, atol=1e-9 * np.abs(tau_ref).max())
        total += [T_ds, T - T_ds][i] * lay.quadrature_w @ np.sum(tau_ref**2, axis=1)
    assert abs(_cost(problem, x) * d / total - 1.0) < 1e-10


@pytest.mark.parametrize("gait", GAITS)
def test_cost_quadrature_converges(gait):
    """Doubling the Lobatto nodes per interval changes the cost by < 0.1 % (paper mode:
    the torques are a function of the motion alone)."""
    coarse, fine = _problem(gait, "paper"), _problem(gait, "paper", nodes=10)
    x = _guess(gait, "paper")
    x_fine = transfer_vector(coarse, x, fine, V)
    np.testing.assert_array_equal(x_fine, x)  # same knots: the same motion variables
    c5, c10 = _cost(coarse, x), _cost(fine, x_fine)
    assert abs(c5 - c10) / c10 < 1e-3
    assert abs(c5 - c10) / c10 > 1e-9  # the node count matters (the test can fail)


@pytest.mark.parametrize("gait", GAITS)
def test_nested_knot_transfer_keeps_the_motion(gait, rng):
    coarse = _problem(gait, "paper")
    fine = _problem(gait, "paper", knots=coarse.knots.refined())
    assert fine.knots == Knots(2 * coarse.knots.ss - 1, 2 * coarse.knots.ds - 1)
    x = _guess(gait, "paper")
    x_fine = transfer_vector(coarse, x, fine, V)
    assert x_fine.shape == (fine.nx,)
    tau = np.concatenate([[0.0, 1.0], rng.uniform(0.0, 1.0, 25)])
    for i in range(len(coarse.phases)):
        for a, b in zip(phase_motion(coarse, x, V, i, tau), phase_motion(fine, x_fine, V, i, tau),
                        strict=True):
            assert np.abs(a - b).max() < 1e-10 * max(1.0, np.abs(a).max())
    # the refined cost is the same motion's cost on the refined nodes (exact), and within
    # the quadrature error of the coarse cost
    c_coarse, c_fine = _cost(coarse, x), _cost(fine, x_fine)
    assert abs(c_fine / _numeric_cost(coarse, x, nodes_from=fine) - 1.0) < 1e-9
    assert abs(c_fine / c_coarse - 1.0) < 1e-3


@pytest.mark.parametrize("gait", GAITS)
def test_nested_knot_transfer_keeps_the_constraints_of_knot_samples(gait):
    """Samples at the coarse knots are samples of the fine problem too: same torques."""
    coarse = _problem(gait, "paper")
    fine = _problem(gait, "paper", knots=coarse.knots.refined())
    x = _guess(gait, "paper")
    x_fine = transfer_vector(coarse, x, fine, V)
    out_c = coarse.functions["samples"](x, [V, 1.0])
    out_f = fine.functions["samples"](x_fine, [V, 1.0])
    for i, lay in enumerate(coarse.phases):
        nodes = (coarse.options.ds_nodes_per_interval if lay.key == "ds"
                 else coarse.options.nodes_per_interval)
        m = nodes - 1
        tau_c, tau_f = np.array(out_c[5 * i + 3]), np.array(out_f[5 * i + 3])
        np.testing.assert_allclose(tau_f[:: 2 * m], tau_c[::m], rtol=1e-9, atol=1e-8)


# -- initial guess and step structure ------------------------------------------------------


@pytest.mark.parametrize("gait", GAITS)
def test_initial_guess_lies_strictly_inside_the_bounds(gait):
    for distribution in ("qp", "paper"):
        problem = _problem(gait, distribution)
        x = _guess(gait, distribution)
        assert x.shape == (problem.nx,)
        assert np.all(np.isfinite(x))
        # strictly: the guess is not the result of clipping
        assert np.all(problem.lbx < x) and np.all(x < problem.ubx)
    d = 0.30 + 0.25 * V  # documented step of the guess (guess.py)
    x = _guess(gait, "paper")
    problem = _problem(gait, "paper")
    assert x[problem.block("d").slice][0] == pytest.approx(d, rel=1e-12)
    share = 0.12 if gait == "flat-foot" else 0.08
    assert x[problem.block("T_ds").slice][0] == pytest.approx(share * d / V, rel=1e-12)


@pytest.mark.parametrize("gait", GAITS)
def test_initial_guess_is_the_same_to_the_last_bit_every_time(gait):
    """IPOPT's path from the guess depends on its last bits, and ProxSuite's batched QPs
    (the double-support wrenches) differ in theirs from call to call (up to 4e-17 m g,
    with where their arrays lie in memory; 2e-14 N with ProxSuite's equilibration): the
    guess rounds them (``refine.WRENCH_DIGITS``). Reference: the first call, after other
    problems were built and solved in this process (as in the suite)."""
    from bipedopt.optimize.guess import initial_guess
    from bipedopt.optimize.solve import cached_problem

    problem = cached_problem(None, gait, None)
    first = initial_guess(problem, 0.25)
    for v in (0.6, 0.25, 0.6, 0.25):
        x = initial_guess(problem, v)
        if v == 0.25:
            assert x.tobytes() == first.tobytes()


@pytest.mark.parametrize("gait", GAITS)
def test_initial_guess_satisfies_the_equalities(gait):
    """Closed chain by construction; with QP wrenches the DS base equations (11) hold."""
    problem = _problem(gait)
    g = np.array(problem.functions["g"](_guess(gait), [V, 1.0])).ravel()
    rows = [r for r in problem.rows if r.family == "dynamics"]
    assert rows
    assert max(np.abs(g[r.start:r.start + r.size]).max() for r in rows) < 1e-8
    assert np.all(np.isfinite(g))


def _swap(q_paper, d):
    """Eq. (7) by hand: exchange the legs (qf1 <-> qf2, q1 <-> q4, q2 <-> q3), x -= d."""
    i = {n: k for k, n in enumerate(PAPER)}
    out = q_paper.copy()
    for a, b in (("qf1", "qf2"), ("q1", "q4"), ("q2", "q3")):
        out[i[a]], out[i[b]] = q_paper[i[b]], q_paper[i[a]]
    out[i["x"]] -= d
    return out


@pytest.mark.parametrize("gait", GAITS)
def test_phases_connect_through_impacts_and_the_step_is_periodic(gait, hydroid):
    """Positions are continuous between phases; velocities jump by the numeric impact map
    (eqs. (4)-(6)); the step is periodic with the leg swap (eq. (7))."""
    problem = _problem(gait, "paper")
    x = _guess(gait, "paper")
    d = float(x[problem.block("d").slice][0])
    one, zero = np.array([1.0]), np.array([0.0])
    (q_ds_end,), (v_ds_end,), _ = phase_motion(problem, x, V, 0, one)
    (q_ss_start,), (v_ss_start,), _ = phase_motion(problem, x, V, 1, zero)
    np.testing.assert_allclose(q_ss_start, q_ds_end, atol=1e-12)
    if gait == "flat-foot":  # rear toe take-off without impact: velocity continuous
        np.testing.assert_allclose(v_ss_start, v_ds_end, atol=1e-10)
    else:  # front toe impact, eq. (6)
        v_plus = impact(hydroid, q_ds_end, v_ds_end, {"left": "flat"}).v_plus
        assert np.abs(v_plus - v_ds_end).max() > 1e-3  # a real jump
        np.testing.assert_allclose(v_ss_start, v_plus, atol=1e-9)
    (q_T,), (v_T,), _ = phase_motion(problem, x, V, 1, one)
    (q_0,), (v_0,), _ = phase_motion(problem, x, V, 0, zero)
    np.testing.assert_allclose(hydroid.to_paper(q_0), _swap(hydroid.to_paper(q_T), d),
                               atol=1e-12)
    v_plus = impact(hydroid, q_T, v_T, problem.gait.landing.impact).v_plus  # eq. (4) / (5)
    np.testing.assert_allclose(hydroid.to_paper(v_0), _swap(hydroid.to_paper(v_plus), 0.0),
                               atol=1e-9)
    # the swing foot lands on its footprint: sole point at x = d, flat (gait 1) or heel
    # at d - l_f (gait 2)
    data = hydroid.model.createData()
    pin.framesForwardKinematics(hydroid.model, data, q_T)
    point, offset = ("sole", 0.0) if gait == "flat-foot" else ("heel", -hydroid.foot.heel)
    np.testing.assert_allclose(data.oMf[hydroid.frame_ids["right"][point]].translation[[0, 2]],
                               [d + offset, 0.0], atol=1e-12)
    if gait == "heel-toe":  # qf1(T_DS) = 0: the front toe is on the ground at the DS end
        pin.framesForwardKinematics(hydroid.model, data, q_ds_end)
        np.testing.assert_allclose(data.oMf[hydroid.frame_ids["left"]["toe"]].translation[[0, 2]],
                                   [hydroid.foot.toe, 0.0], atol=1e-12)


def test_speed_is_a_parameter():
    """One built NLP serves every speed: T = d / v changes, the variables do not."""
    problem = _problem("heel-toe", "paper")
    x = _guess("heel-toe", "paper")
    _, _, T1, _ = phase_numbers(problem, x, 0.9)
    _, _, T2, _ = phase_numbers(problem, x, 0.6)
    d = float(x[problem.block("d").slice][0])
    assert T1 == pytest.approx(d / 0.9) and T2 == pytest.approx(d / 0.6)
    assert problem.nlp["p"].shape == (2, 1)


@pytest.mark.parametrize("gait", GAITS)
@pytest.mark.parametrize("lift_dynamics", [False, True])
def test_lifted_problem_is_the_same_nlp(gait, lift_dynamics):
    """Lifting adds variables and equality rows only: at a completed point the cost, the
    lifted equalities (zero) and every original row agree with the unlifted NLP."""
    flat = _problem(gait)
    lifted = _problem(gait, lifted=True, lift_dynamics=lift_dynamics)
    x_flat = _guess(gait)
    x = transfer_vector(flat, x_flat, lifted, V)  # motion copied, lifted blocks completed
    assert lifted.n_motion == flat.n_motion
    assert lifted.nx == flat.nx + lifted.n_lifted
    names = {b.name.split(".", 1)[1] for b in lifted.lifted_blocks}
    dynamics = {"reaction", "torque", "impact"}
    assert {"samples", "dependent"} | (dynamics if lift_dynamics else set()) <= names
    assert lift_dynamics or not names & dynamics
    assert _cost(lifted, x) == pytest.approx(_cost(flat, x_flat), rel=1e-8)
    g_flat = np.array(flat.functions["g"](x_flat, [V, 1.0])).ravel()
    g = np.array(lifted.functions["g"](x, [V, 1.0])).ravel()
    original = {(r.family, r.label): r for r in flat.rows}
    ties = [r for r in lifted.rows if (r.family, r.label) not in original]
    families = set(LIFTED_FAMILIES) - ({"dynamics", "actuation", "impact"}
                                       if not lift_dynamics else set())
    assert {r.family for r in ties} == families  # incl. single-support eq. (28)
    assert all(np.all(r.lb == 0) and np.all(r.ub == 0) for r in ties)
    assert max(np.abs(g[r.start:r.start + r.size]).max() for r in ties) < 1e-9
    for r in lifted.rows:
        if (r.family, r.label) not in original:
            continue
        o = original[(r.family, r.label)]
        np.testing.assert_allclose(g[r.start:r.start + r.size], g_flat[o.start:o.start + o.size],
                                   rtol=1e-7, atol=1e-7, err_msg=f"{r.family} {r.label}")
        np.testing.assert_array_equal(r.lb, o.lb)
        if r.family != "knee":  # the closed legs' knee rows also bound the flexion by pi
            np.testing.assert_array_equal(r.ub, o.ub)


@pytest.mark.parametrize("gait", GAITS)
def test_lifted_closure_keeps_the_ik_branch(gait, hydroid):
    """The closure rows of a lifted double-support sample have other solutions for the
    closed leg's (shin, thigh): the mirrored knee and 2 pi shifts. Each of them violates
    the knee rows or the variable bounds, so the lifted NLP's feasible set is the IK's."""
    problem = _problem(gait, lifted=True)
    x = transfer_vector(_problem(gait), _guess(gait), problem, V)
    blk = problem.block("ds.dependent")
    nd = 2  # one closed leg: (shin, thigh)
    assert [lb.split("[")[0] for lb in blk.labels[:3 * nd]] == \
        ["q4", "q3", "dq4", "dq3", "ddq4", "ddq3"]
    l1, l2 = hydroid.shin_length, hydroid.thigh_length
    rows = {(r.family, r.label): r for r in problem.rows}
    n_samples = blk.size // (3 * nd)
    assert n_samples == len(problem.phases[0].quadrature_tau)

    def rows_at(xx, k):
        g = np.array(problem.functions["g"](xx, [V, 1.0])).ravel()
        c, kn = rows["closure", f"ds[{k}]"], rows["knee", f"ds[{k}]"]
        knee = g[kn.start:kn.start + kn.size]
        ok = np.all(kn.lb <= knee) and np.all(knee <= kn.ub) and \
            np.all(problem.lbx <= xx) and np.all(xx <= problem.ubx)
        return g[c.start:c.start + 2], ok  # position-level closure, feasibility

    for k in (0, n_samples // 2, n_samples - 1):
        i = blk.start + 3 * nd * k
        shin, thigh = x[i], x[i + 1]
        res, ok = rows_at(x, k)
        assert np.abs(res).max() < 1e-12 and ok
        D = l1 * np.array([np.sin(shin), -np.cos(shin)]) + l2 * np.array([np.sin(thigh),
                                                                           -np.cos(thigh)])
        line = np.arctan2(D[0], -D[1])  # the knee mirrored about the hip-ankle line
        shifts = (-2 * np.pi, 0.0, 2 * np.pi)
        others = [(s + a, t + b) for s, t in ((shin, thigh), (2 * line - shin, 2 * line - thigh))
                  for a in shifts for b in shifts if (s, a, b) != (shin, 0.0, 0.0)]
        assert len(others) == 17
        for other in others:
            y = x.copy()
            y[i:i + 2] = other
            res, ok = rows_at(y, k)
            assert np.abs(res).max() < 1e-12  # another solution of the closure ...
            assert not ok, (k, other)  # ... that the NLP excludes
