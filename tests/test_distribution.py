"""Double-support force distribution (paper §4.3): ProxSuite QP vs closed forms and qrqp."""

from dataclasses import replace

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest
from states import (
    consistent_motion,
    double_support_posture,
    motion_with_base_acceleration,
    single_support_posture,
)

from bipedopt.dynamics.contact import contact_jacobian, contact_jacobian_function
from bipedopt.dynamics.distribution import (
    FAMILIES,
    INTERIOR,
    MAX_ITER,
    MAX_ITER_IN,
    distribute,
    distribute_batch,
    distribution_qp,
    distribution_terms,
    paper_distribution,
)
from bipedopt.dynamics.symbolic import SymbolicModel
from bipedopt.exceptions import ChoiceError, DimensionError, ParameterError

GAIT1 = {"left": "flat", "right": "toe"}
GAIT2 = {"left": "heel", "right": "toe"}
G = 9.81


def _posture(robot, contacts):
    if contacts == GAIT1:
        return double_support_posture(robot, "flat")
    return double_support_posture(robot, "heel", step=0.35, q1=0.1, q2=0.45, qf2=-0.5)


def _dynamics_residual(robot, q, v, a, d):
    """|rnea(q, v, a) - S^T Gamma - J^T lambda| (eq. (1))."""
    h = pin.rnea(robot.model, robot.model.createData(), q, v, a)
    J = contact_jacobian(robot, q, d.contacts)
    return np.max(np.abs(h - robot.S.T @ d.tau - J.T @ d.lam))


def _qrqp(qp):
    """Reference solution by CasADi's active-set qrqp (independent of ProxSuite)."""
    A = np.vstack([qp.A, qp.C])
    solver = ca.conic("ref", "qrqp", {"h": ca.DM(qp.H).sparsity(), "a": ca.DM(A).sparsity()},
                      {"print_iter": False, "print_header": False, "print_info": False,
                       "error_on_fail": False})
    sol = solver(h=qp.H, g=qp.g, a=A, lba=np.r_[qp.b, qp.l], uba=np.r_[qp.b, qp.u])
    assert solver.stats()["success"]
    return np.array(sol["x"]).ravel()


def _random_samples(robot, contacts, rng, n, **scales):
    q = _posture(robot, contacts)
    for _ in range(n):
        qk = q.copy()
        v, a = consistent_motion(robot, qk, contacts, rng, **scales)
        yield qk, v, a


# (a) no active inequality: the QP is the paper's closed form -----------------------------


@pytest.mark.parametrize("contacts", [GAIT1, GAIT2], ids=["gait1", "gait2"])
def test_qp_equals_closed_form_when_no_inequality_is_active(hydroid, rng, contacts):
    q = _posture(hydroid, contacts)
    samples = [(np.zeros(9), np.zeros(9))]  # at rest
    samples += [consistent_motion(hydroid, q, contacts, rng, v_scale=0.2, a_scale=0.2)
                for _ in range(20)]
    worst = 0.0
    for v, a in samples:
        d = distribute(hydroid, q, v, a, contacts)
        p = paper_distribution(hydroid, q, v, a, contacts)
        assert d.status == "ok" and p.status == "ok"
        assert d.min_margin() > 1.0  # [N], [N.m]: every inequality strictly inactive
        worst = max(worst, np.max(np.abs(d.lam - p.lam)), np.max(np.abs(d.tau - p.tau)))
        assert _dynamics_residual(hydroid, q, v, a, d) < 1e-8
    assert worst < 1e-8


@pytest.mark.parametrize("contacts", [GAIT1, GAIT2], ids=["gait1", "gait2"])
def test_interior_samples_skip_proxsuite_with_its_answer(hydroid, rng, contacts):
    """Where no row is active, the KKT solution under the equalities is the QP's optimum.

    Those samples are not given to ProxSuite (solver ``INTERIOR``); ProxSuite's answer to
    the same QP agrees to its accuracy, and the others are still ProxSuite's.
    """
    samples = list(_random_samples(hydroid, contacts, rng, 100, v_scale=1.0, a_scale=4.0))
    qs, vs, accs = (np.array(x) for x in zip(*samples, strict=True))
    batch = distribute_batch(hydroid, qs, vs, accs, contacts)
    solvers = {d.solver.split(":")[0] for d in batch}
    assert {"closed-form", "proxqp"} <= solvers  # both paths are exercised
    for (q, v, a), b in zip(samples, batch, strict=True):
        qp = distribution_qp(hydroid, q, v, a, contacts)
        if b.solver == INTERIOR:
            assert b.status == "ok" and b.min_margin() >= 0.0
            np.testing.assert_allclose(b.lam, _proxsuite(qp), rtol=0, atol=1e-8)
            assert distribute(hydroid, q, v, a, contacts).solver == INTERIOR
        else:  # an active row: the equality-only optimum violates some row
            lam = np.linalg.lstsq(np.block([[qp.H, qp.A.T], [qp.A, np.zeros((3, 3))]]),
                                  np.r_[-qp.g, qp.b], rcond=None)[0][:qp.n]
            assert np.min(qp.C @ lam) < 0


def _proxsuite(qp):
    """ProxSuite's solution of ``qp`` (its default settings)."""
    import proxsuite

    solver = proxsuite.proxqp.dense.QP(qp.n, qp.A.shape[0], qp.C.shape[0])
    solver.settings.eps_abs = 1e-10
    solver.init(qp.H, qp.g, qp.A, qp.b, qp.C, qp.l, qp.u)
    solver.solve()
    assert solver.results.info.status == proxsuite.proxqp.PROXQP_SOLVED
    return np.array(solver.results.x)


def test_degenerate_limited_qp_ends_at_the_reference_point(hydroid):
    """A sample whose limits leave (almost) a single distribution: bounded inner iterations.

    From ``verify`` of heel-toe 0.92 m/s (the step-0.01 benchmark sweep): the NLP's
    torques are held at their limits, ProxSuite's inner loop does not converge, and with
    its default 1500 inner iterations per outer one this sample took 535,768 iterations
    and 5.3 s (now ~2,500: at most 50 inner iterations in each of
    MAX_ITER outer ones), with the same answer. It meets every row and the dynamics to
    1e-6 of the base load (the tolerance of an unconverged iterate).
    """
    q = np.array([-0.22066104475918852, 0.8550574829419033, 0.4385848757128503,
                  -0.7960596555156039, 0.20356710718293994, -0.09471077815327714,
                  -0.5589025165168833, 0.619387980601406, -0.21232703316822177])
    v = np.array([0.8379790508502445, 0.029573019330206785, 0.41535446428869677,
                  0.10716467329038265, 0.6192761248121501, 1.101763077040151,
                  -2.282490001402608, 4.6390580235867525, 2.9046241825248815])
    a = np.array([-1.3507573499555015, -2.058950146995617, 1.878483369937314,
                  -8.887314427713566, 9.734402958239643, 1.2106228569505388,
                  -8.645629277502808, -5.4012469996776415, 42.37978242924663])
    limits = (np.array([29.700000296980967, 9.900009899999999, 19.800000197997857,
                        29.700029699999995, 9.900009899999999, 19.800019799999998]),
              np.array([178.20017819999998, 99.00009899999999, 297.00029699999993,
                        178.20017819999998, 99.00009899999999, 297.00029699999993]))
    d = distribute(hydroid, q, v, a, GAIT2, limits=limits)
    qp = distribution_qp(hydroid, q, v, a, GAIT2, limits=limits)
    assert d.status == "ok"
    scale = 1e-6 * np.max(np.abs(qp.b))  # (the tolerance of an unconverged iterate)
    assert np.min(qp.C @ d.lam - qp.l) >= -scale and d.residual <= scale
    assert d.iterations <= MAX_ITER * MAX_ITER_IN
    # the QP is infeasible by 2.7e-5 N: its least-violation wrench, which CasADi's qrqp
    # (independent of ProxSuite) finds from the same phase-1 QP
    n, m = qp.n, qp.C.shape[0]
    eps = 1e-6 / max(1.0, float(np.max(np.abs(qp.H))))
    H = np.block([[eps * qp.H, np.zeros((n, m))], [np.zeros((m, n)), np.eye(m)]])
    phase1 = replace(qp, H=H, g=np.r_[eps * qp.g, np.zeros(m)],
                     A=np.hstack([qp.A, np.zeros((3, m))]), C=np.hstack([qp.C, np.eye(m)]))
    np.testing.assert_allclose(d.lam, _qrqp(phase1)[:n], rtol=0, atol=scale)


# (b) active inequalities: compare with an independent QP solver --------------------------


@pytest.mark.parametrize("contacts", [GAIT1, GAIT2], ids=["gait1", "gait2"])
def test_qp_with_active_constraints_matches_qrqp(hydroid, contacts):
    rng = np.random.default_rng(2)
    violated_by_paper = {f: 0 for f in FAMILIES}
    worst_x, worst_violation = 0.0, 0.0
    for q, v, a in _random_samples(hydroid, contacts, rng, 300, v_scale=1.0, a_scale=4.0):
        d = distribute(hydroid, q, v, a, contacts)
        p = paper_distribution(hydroid, q, v, a, contacts)
        if d.status != "ok" or p.status == "ok":
            continue
        for f in p.failing:
            violated_by_paper[f] += 1
            assert d.min_margin(f) < 1e-6  # the QP pushed that family onto its bound
        qp = distribution_qp(hydroid, q, v, a, contacts)
        worst_x = max(worst_x, np.max(np.abs(d.lam - _qrqp(qp))))
        worst_violation = max(worst_violation, -d.min_margin(), d.residual)
        assert d.cost >= p.cost - 1e-9  # the constrained optimum costs more
        assert _dynamics_residual(hydroid, q, v, a, d) < 1e-8
    assert violated_by_paper["friction"] >= 3
    if contacts == GAIT1:
        assert violated_by_paper["unilateral"] >= 3 and violated_by_paper["cop"] >= 3
    assert worst_x <= 1e-6
    assert worst_violation <= 1e-8


# (c) batch == loop -------------------------------------------------------------------------


@pytest.mark.parametrize("contacts", [GAIT1, GAIT2], ids=["gait1", "gait2"])
def test_batch_equals_loop(hydroid, rng, contacts):
    samples = list(_random_samples(hydroid, contacts, rng, 200, v_scale=1.0, a_scale=4.0))
    qs, vs, accs = (np.array(x) for x in zip(*samples, strict=True))
    batch = distribute_batch(hydroid, qs, vs, accs, contacts)
    loop = [distribute(hydroid, q, v, a, contacts) for q, v, a in samples]
    assert {d.status for d in loop} == {"ok", "infeasible"}  # both paths are exercised
    for b, s in zip(batch, loop, strict=True):
        assert (b.status, b.failing) == (s.status, s.failing)
        np.testing.assert_allclose(b.lam, s.lam, rtol=0, atol=1e-10)
        np.testing.assert_allclose(b.tau, s.tau, rtol=0, atol=1e-10)
        # the batch assembles its results on stacked arrays: every field as one sample's
        assert b.residual == pytest.approx(s.residual, abs=1e-9)
        for side in ("left", "right"):
            np.testing.assert_allclose(b.wrenches[side], s.wrenches[side], rtol=0, atol=1e-9)
            assert b.cop[side] == pytest.approx(s.cop[side], abs=1e-9, nan_ok=True)
        for family in b.margins:
            np.testing.assert_allclose(b.margins[family], s.margins[family], rtol=0, atol=1e-9)


@pytest.mark.parametrize("contacts", [GAIT1, GAIT2], ids=["gait1", "gait2"])
def test_batch_terms_are_pinocchios_per_sample(hydroid, rng, contacts):
    """The stacked h, J and sole levers of a batch, to the last bit, against Pinocchio
    called sample by sample (rnea, contact_jacobian, the frames' placements)."""
    from bipedopt.dynamics.contact import contact_frame, contact_set
    from bipedopt.dynamics.distribution import _batch_terms

    samples = list(_random_samples(hydroid, contacts, rng, 20, v_scale=1.0, a_scale=4.0))
    qs, vs, accs = (np.array(x) for x in zip(*samples, strict=True))
    cs = contact_set(contacts)
    terms = _batch_terms(hydroid, qs, vs, accs, cs)
    model, data = hydroid.model, hydroid.model.createData()
    for k, (q, v, a) in enumerate(samples):
        np.testing.assert_array_equal(terms.h[k], pin.rnea(model, data, q, v, a))
        np.testing.assert_array_equal(terms.J[k], contact_jacobian(hydroid, q, cs))
        pin.framesForwardKinematics(model, data, q)
        for c in cs:
            lever = data.oMf[contact_frame(hydroid, c)].translation \
                - data.oMf[hydroid.frame_ids[c.side]["sole"]].translation
            np.testing.assert_array_equal(terms.levers[c.side][k], lever)
    bad = qs.copy()
    bad[3, 2] = np.nan  # checked once for the batch, reported as for one sample
    with pytest.raises(ParameterError, match=r"q\[2\] .* = nan is invalid: it must be finite"):
        _batch_terms(hydroid, bad, vs, accs, cs)
    with pytest.raises(DimensionError, match=r"samples has shape \(19, 9\), expected \(20, 9\)"):
        _batch_terms(hydroid, qs, vs[:-1], accs, cs)


@pytest.mark.parametrize("contacts", [GAIT1, pytest.param(GAIT2, marks=pytest.mark.slow)],
                         ids=["gait1", "gait2"])
def test_batch_with_limits_equals_the_limited_qp(hydroid, rng, contacts):
    """Samples over a limit are re-solved with the limit rows: as the QP built with them.

    The limits are 90 % of the largest feasible minimum-torque |Gamma| per joint, so that
    some samples must move torque between the feet and some cannot.
    """
    samples = list(_random_samples(hydroid, contacts, rng, 200, v_scale=1.0, a_scale=4.0))
    qs, vs, accs = (np.array(x) for x in zip(*samples, strict=True))
    free = distribute_batch(hydroid, qs, vs, accs, contacts)
    taus = np.array([d.tau for d in free if d.status == "ok"])
    limits = (0.9 * np.abs(taus).max(axis=0), np.full(6, 1e6))
    batch = distribute_batch(hydroid, qs, vs, accs, contacts, limits=limits)
    loop = [distribute(hydroid, q, v, a, contacts, limits=limits) for q, v, a in samples]
    redistributed = 0
    for f, b, s in zip(free, batch, loop, strict=True):
        over = np.any(np.abs(f.tau) > limits[0])
        if not over:  # a sample within the limits keeps its limit-free answer
            assert b.solver == f.solver and np.array_equal(b.lam, f.lam)
        if s.status == "ok":
            assert b.status == "ok"
            np.testing.assert_allclose(b.tau, s.tau, rtol=0, atol=1e-6)
            assert np.all(np.abs(b.tau) <= limits[0] * (1 + 1e-6))
            redistributed += bool(over)
        else:
            assert b.status == "infeasible"
    assert redistributed >= 3 and sum(s.status == "infeasible" for s in loop) >= 3


@pytest.mark.parametrize("foot", ["flat", "heel", "toe"])
def test_batch_single_support_equals_qp(hydroid, rng, foot):
    """One foot: the batch takes lambda from the base rows; ProxSuite's QP agrees."""
    contacts = {"left": foot}
    q = single_support_posture(hydroid)
    samples = [(q, *consistent_motion(hydroid, q, contacts, rng, v_scale=s, a_scale=s))
               for s in (0.5, 0.5, 0.5, 8.0, 8.0, 8.0)]
    qs, vs, accs = (np.array(x) for x in zip(*samples, strict=True))
    batch = distribute_batch(hydroid, qs, vs, accs, contacts)
    loop = [distribute(hydroid, *sample, contacts) for sample in samples]
    # a flat foot meets or violates its rows; a point contact (2 components for 3 base
    # equations) in general cannot produce a random base motion at all
    expected = {"ok", "infeasible"} if foot == "flat" else {"infeasible"}
    assert {d.status for d in loop} == expected
    for b, s in zip(batch, loop, strict=True):
        assert (b.status, b.failing) == (s.status, s.failing)
        np.testing.assert_allclose(b.lam, s.lam, rtol=0, atol=1e-8)
        np.testing.assert_allclose(b.tau, s.tau, rtol=0, atol=1e-8)


# (d) single support: the unique solution ------------------------------------------------


def test_single_support_unique_solution(hydroid, rng):
    contacts = {"left": "flat"}
    q = single_support_posture(hydroid)
    statuses = set()
    for scale in (0.5, 0.5, 0.5, 8.0, 8.0, 8.0):
        v, a = consistent_motion(hydroid, q, contacts, rng, v_scale=scale, a_scale=scale)
        d = distribute(hydroid, q, v, a, contacts)
        h = pin.rnea(hydroid.model, hydroid.model.createData(), q, v, a)
        J = contact_jacobian(hydroid, q, contacts)
        base = hydroid.base_v
        lam = np.linalg.solve(J[:, base].T, h[base])  # eq. (28), base rows
        np.testing.assert_allclose(d.lam, lam, rtol=0, atol=1e-9)
        np.testing.assert_allclose(paper_distribution(hydroid, q, v, a, contacts).lam, lam,
                                   rtol=0, atol=1e-9)
        assert _dynamics_residual(hydroid, q, v, a, d) < 1e-8
        violated = tuple(f for f in FAMILIES if d.min_margin(f) < -1e-8)
        assert d.status == ("infeasible" if violated else "ok")
        assert d.failing == violated
        statuses.add(d.status)
    assert statuses == {"ok", "infeasible"}


def test_point_contact_cannot_drive_every_base_motion(hydroid, rng):
    """A single heel (2 wrench components) cannot balance 3 base equations in general."""
    q = single_support_posture(hydroid)
    v, a = rng.standard_normal(9), rng.standard_normal(9)
    d = distribute(hydroid, q, v, a, {"left": "heel"})
    assert d.status == "infeasible" and d.failing == ("dynamics",)
    assert d.residual > 1.0


# (e) pulling on the ground is infeasible ----------------------------------------------


@pytest.mark.parametrize("contacts", [GAIT1, GAIT2], ids=["gait1", "gait2"])
def test_downward_acceleration_beyond_gravity_is_infeasible(hydroid, contacts):
    q = _posture(hydroid, contacts)
    v = np.zeros(9)
    a = motion_with_base_acceleration(hydroid, q, v, contacts, [0.0, -2.0 * G, 0.0])
    qp = distribution_qp(hydroid, q, v, a, contacts)
    assert qp.b[1] < 0  # base z row: the total vertical ground force m (a_Gz + g) < 0
    d = distribute(hydroid, q, v, a, contacts)
    assert d.status == "infeasible"
    assert "unilateral" in d.failing
    assert d.residual < 1e-8  # the reported wrench still satisfies the dynamics
    assert d.min_margin("unilateral") < 0


def test_infeasible_names_only_failing_family(hydroid):
    """Forward acceleration of the whole robot above mu g: only friction fails."""
    contacts = GAIT1
    q = _posture(hydroid, contacts)
    v = np.zeros(9)
    a = motion_with_base_acceleration(hydroid, q, v, contacts, [-9.0, 0.0, 0.0])
    qp = distribution_qp(hydroid, q, v, a, contacts)
    assert abs(qp.b[0]) > qp.mu * qp.b[1] > 0  # |sum f_x| > mu sum f_z
    d = distribute(hydroid, q, v, a, contacts)
    assert d.status == "infeasible" and "friction" in d.failing


# (f) bad input ------------------------------------------------------------------------


def test_bad_input(hydroid):
    q = _posture(hydroid, GAIT1)
    z = np.zeros(9)
    with pytest.raises(ParameterError, match=r"mu = 0.0 is invalid: it must be a finite number"):
        distribute(hydroid, q, z, z, GAIT1, mu=0.0)
    with pytest.raises(ParameterError, match="mu = -0.5"):
        distribute(hydroid, q, z, z, GAIT1, mu=-0.5)
    with pytest.raises(ChoiceError, match="unknown contact kind 'sole'.*'flat', 'heel', 'toe'"):
        distribute(hydroid, q, z, z, {"left": "sole"})
    with pytest.raises(DimensionError, match=r"q has shape \(8,\), expected \(9,\)"):
        distribute(hydroid, q[:8], z, z, GAIT1)
    with pytest.raises(DimensionError, match=r"a has shape \(10,\)"):
        distribute(hydroid, q, z, np.zeros(10), GAIT1)
    with pytest.raises(ChoiceError, match="contact set for the paper's closed form"):
        paper_distribution(hydroid, q, z, z, {"left": "flat", "right": "flat"})
    qs, zs = np.tile(q, (3, 1)), np.zeros((3, 9))
    with pytest.raises(DimensionError, match=r"limits has shape \(\(5,\), \(6,\)\), expected "
                                             r"\(6,\) or \(3, 6\) each"):
        distribute_batch(hydroid, qs, zs, zs, GAIT1, limits=(np.ones(5), np.ones(6)))


# -- result fields and symbolic terms -------------------------------------------------------


def test_result_fields(hydroid):
    q = _posture(hydroid, GAIT2)
    d = distribute(hydroid, q, np.zeros(9), np.zeros(9), GAIT2)
    assert d.tau.shape == (6,) and d.lam.shape == (4,)
    assert d.cop == {"left": pytest.approx(-hydroid.foot.heel),
                     "right": pytest.approx(hydroid.foot.toe)}
    for side in ("left", "right"):
        np.testing.assert_allclose(d.wrenches[side][:2], d.forces[side], atol=0)
    # the moment at the sole frame reproduces the generalized force of the point force
    J_flat = contact_jacobian(hydroid, q, {"left": "flat", "right": "flat"})
    J = contact_jacobian(hydroid, q, GAIT2)
    np.testing.assert_allclose(J_flat.T @ np.r_[d.wrenches["left"], d.wrenches["right"]],
                               J.T @ d.lam, atol=1e-9)
    q = single_support_posture(hydroid)
    single = distribute(hydroid, q, np.zeros(9), np.zeros(9), {"left": "flat"})
    assert single.status == "ok"
    assert np.isnan(single.cop["right"]) and not single.wrenches["right"].any()
    # at rest the CoP is under the centre of mass (the left sole point is at x = 0)
    assert single.cop["left"] == pytest.approx(hydroid.com(q)[0], abs=1e-12)


def test_symbolic_terms_match_numeric(hydroid, rng):
    sym = SymbolicModel(hydroid)
    J_fun = contact_jacobian_function(hydroid, GAIT1, sym)
    qs, vs, as_ = ca.SX.sym("q", 9), ca.SX.sym("v", 9), ca.SX.sym("a", 9)
    terms = ca.Function("terms", [qs, vs, as_],
                        list(distribution_terms(hydroid, J_fun(qs), sym.rnea(qs, vs, as_))))
    q = _posture(hydroid, GAIT1)
    for _ in range(5):
        v, a = consistent_motion(hydroid, q, GAIT1, rng)
        qp = distribution_qp(hydroid, q, v, a, GAIT1)
        for got, ref in zip(terms(q, v, a), (qp.H, qp.g, qp.A, qp.b), strict=True):
            np.testing.assert_allclose(np.array(got).reshape(ref.shape), ref, rtol=0,
                                       atol=1e-10 * (1 + np.max(np.abs(ref))))
