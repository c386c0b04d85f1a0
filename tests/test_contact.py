"""Contact Jacobians, drifts and impact maps (paper §3.2, §3.3, Appendix A).

References are independent of the code under test: finite differences of Pinocchio
frame placements and velocities, Pinocchio's centroidal momentum and kinetic energy.
"""

import numpy as np
import pinocchio as pin
import pytest
from states import consistent_motion, double_support_posture

from bipedopt.dynamics.contact import (
    KINDS,
    Contact,
    contact_drift,
    contact_drift_function,
    contact_jacobian,
    contact_jacobian_function,
    contact_motion,
    contact_set,
    impact,
    impact_function,
)
from bipedopt.dynamics.symbolic import SymbolicModel
from bipedopt.exceptions import ChoiceError, DimensionError, ParameterError

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
GAIT1_LANDING = {"left": "flat", "right": "toe"}  # eq. (4)
GAIT2_LANDING = {"left": "heel", "right": "toe"}  # eq. (5)
GAIT2_TOE_IMPACT = {"left": "flat"}  # eq. (6)
SINGLE_CONTACTS = [{side: kind} for side in ("left", "right") for kind in KINDS]


@pytest.fixture(scope="module")
def sym(hydroid):
    return SymbolicModel(hydroid)


def _constrained_coordinates(robot, q, contacts):
    """Stacked (x, z[, pitch]) of the constrained points, from Pinocchio placements."""
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    out = []
    for c in contact_set(contacts):
        M = data.oMf[robot.frame_ids[c.side][c.role]]
        out += [M.translation[0], M.translation[2]]
        if c.kind == "flat":
            out.append(np.arctan2(M.rotation[0, 2], M.rotation[0, 0]))  # angle about +y
    return np.array(out)


def _constrained_velocities(robot, q, v, contacts):
    """Stacked (v_x, v_z[, omega_y]) from Pinocchio frame velocities (world-aligned)."""
    data = robot.model.createData()
    pin.forwardKinematics(robot.model, data, q, v)
    pin.updateFramePlacements(robot.model, data)
    out = []
    for c in contact_set(contacts):
        nu = pin.getFrameVelocity(robot.model, data, robot.frame_ids[c.side][c.role], LWA)
        out += [nu.linear[0], nu.linear[2]] + ([nu.angular[1]] if c.kind == "flat" else [])
    return np.array(out)


# -- contact sets -------------------------------------------------------------------------


def test_contact_set_forms_agree():
    expected = (Contact("left", "flat"), Contact("right", "toe"))
    assert contact_set(GAIT1_LANDING) == expected
    assert contact_set("left:flat, right:toe") == expected
    assert contact_set([("left", "flat"), ("right", "toe")]) == expected
    assert contact_set(list(expected)) == expected
    assert contact_set({"left": "heel", "right": None}) == (Contact("left", "heel"),)
    assert contact_set({}) == ()
    assert [c.dim for c in expected] == [3, 2]


def test_contact_set_rejects_bad_input():
    with pytest.raises(ChoiceError, match="unknown contact kind 'ball'.*'flat', 'heel', 'toe'"):
        contact_set({"left": "ball"})
    with pytest.raises(ChoiceError, match="unknown foot side 'middle'"):
        Contact("middle", "flat")
    with pytest.raises(ParameterError, match="at most one contact per foot"):
        contact_set([("left", "heel"), ("left", "toe")])
    with pytest.raises(ParameterError, match="of the form"):
        contact_set("left-flat")


# -- Jacobians and drifts -----------------------------------------------------------------


@pytest.mark.parametrize("contacts", SINGLE_CONTACTS + [GAIT1_LANDING, GAIT2_LANDING],
                         ids=str)
def test_jacobian_matches_finite_differences(hydroid, rng, contacts):
    eps, worst = 1e-6, 0.0
    for _ in range(5):
        q = rng.uniform(-1.0, 1.0, hydroid.model.nq)
        J = contact_jacobian(hydroid, q, contacts)
        J_fd = np.column_stack([
            (_constrained_coordinates(hydroid, q + eps * e, contacts)
             - _constrained_coordinates(hydroid, q - eps * e, contacts)) / (2 * eps)
            for e in np.eye(hydroid.model.nq)])  # q_dot = v for one-DoF joints
        worst = max(worst, np.max(np.abs(J - J_fd)) / max(1.0, np.max(np.abs(J))))
    assert worst < 1e-6


@pytest.mark.parametrize("contacts", SINGLE_CONTACTS + [GAIT1_LANDING, GAIT2_LANDING],
                         ids=str)
def test_drift_matches_finite_differences(hydroid, rng, contacts):
    """J̇ v = d/dt [velocity of the points] along q(t) = q + t v at a = 0."""
    eps, worst = 1e-6, 0.0
    for _ in range(5):
        q = rng.uniform(-1.0, 1.0, hydroid.model.nq)
        v = rng.standard_normal(hydroid.model.nv)
        drift = contact_drift(hydroid, q, v, contacts)
        fd = (_constrained_velocities(hydroid, q + eps * v, v, contacts)
              - _constrained_velocities(hydroid, q - eps * v, v, contacts)) / (2 * eps)
        worst = max(worst, np.max(np.abs(drift - fd)) / max(1.0, np.max(np.abs(drift))))
    assert worst < 1e-6


@pytest.mark.parametrize("contacts", SINGLE_CONTACTS + [GAIT1_LANDING, GAIT2_LANDING],
                         ids=str)
def test_contact_motion_matches_finite_differences(hydroid, rng, contacts):
    """(J v, J a + J̇ v): the points' velocity and its time derivative along (q, v, a)."""
    eps, worst = 1e-6, 0.0
    data = hydroid.model.createData()
    for _ in range(5):
        q = rng.uniform(-1.0, 1.0, hydroid.model.nq)
        v, a = rng.standard_normal(hydroid.model.nv), rng.standard_normal(hydroid.model.nv)
        vel, acc = contact_motion(hydroid, data, q, v, a, contacts)
        np.testing.assert_allclose(vel, _constrained_velocities(hydroid, q, v, contacts),
                                   rtol=0, atol=1e-12)
        fd = (_constrained_velocities(hydroid, q + eps * v + eps**2 / 2 * a, v + eps * a,
                                      contacts)
              - _constrained_velocities(hydroid, q - eps * v + eps**2 / 2 * a, v - eps * a,
                                        contacts)) / (2 * eps)
        worst = max(worst, np.max(np.abs(acc - fd)) / max(1.0, np.max(np.abs(acc))))
    assert worst < 1e-6


@pytest.mark.parametrize("contacts", [GAIT1_LANDING, GAIT2_LANDING], ids=str)
def test_the_certifications_grid_pass_is_contact_motion(hydroid, rng, contacts):
    """``verify``'s grid loop (contact rows resolved once) gives contact_motion's values
    and the frame placements, to the last bit."""
    from bipedopt.verify import _grid_kinematics

    n = 6
    q = rng.uniform(-1.0, 1.0, (n, hydroid.model.nq))
    v, a = rng.standard_normal((n, hydroid.model.nv)), rng.standard_normal((n, hydroid.model.nv))
    frames = [hydroid.frame_ids["left"]["toe"], hydroid.frame_ids["right"]["heel"]]
    vel, acc, pos = _grid_kinematics(hydroid, hydroid.model.createData(), q, v, a,
                                     contact_set(contacts), frames)
    data = hydroid.model.createData()
    for k in range(n):
        ref_vel, ref_acc = contact_motion(hydroid, data, q[k], v[k], a[k], contacts)
        np.testing.assert_array_equal(vel[k], ref_vel)
        np.testing.assert_array_equal(acc[k], ref_acc)
        for fid in frames:
            np.testing.assert_array_equal(pos[fid][k], data.oMf[fid].translation)


def test_jacobian_velocity_rows(hydroid, rng):
    """J v equals the Pinocchio frame velocities (same rows)."""
    q, v = rng.uniform(-1, 1, 9), rng.standard_normal(9)
    for contacts in SINGLE_CONTACTS + [GAIT1_LANDING]:
        np.testing.assert_allclose(contact_jacobian(hydroid, q, contacts) @ v,
                                   _constrained_velocities(hydroid, q, v, contacts),
                                   rtol=0, atol=1e-12)


@pytest.mark.parametrize("contacts", [GAIT1_LANDING, GAIT2_LANDING, GAIT2_TOE_IMPACT,
                                      {"right": "heel"}], ids=str)
def test_symbolic_matches_numeric(hydroid, sym, rng, contacts):
    J_fun = contact_jacobian_function(hydroid, contacts, sym)
    drift_fun = contact_drift_function(hydroid, contacts, sym)
    for _ in range(10):
        q, v = rng.uniform(-1, 1, 9), rng.standard_normal(9)
        np.testing.assert_allclose(np.array(J_fun(q)), contact_jacobian(hydroid, q, contacts),
                                   rtol=0, atol=1e-10)
        np.testing.assert_allclose(np.array(drift_fun(q, v)).ravel(),
                                   contact_drift(hydroid, q, v, contacts), rtol=0, atol=1e-10)


def test_bad_dimensions(hydroid):
    with pytest.raises(DimensionError, match=r"q has shape \(8,\), expected \(9,\)"):
        contact_jacobian(hydroid, np.zeros(8), GAIT1_LANDING)
    with pytest.raises(DimensionError, match=r"v has shape \(3,\)"):
        contact_drift(hydroid, np.zeros(9), np.zeros(3), GAIT1_LANDING)
    with pytest.raises(DimensionError, match=r"v_minus has shape \(10,\)"):
        impact(hydroid, np.zeros(9), np.zeros(10), GAIT1_LANDING)


# -- impacts ------------------------------------------------------------------------------


def _mass_matrix(robot, q):
    M = pin.crba(robot.model, robot.model.createData(), q)
    return np.triu(M) + np.triu(M, 1).T


def _impact_states(robot, rng, n=10):
    """Landing postures of both gaits and random pre-impact velocities."""
    postures = [double_support_posture(robot, "flat"),
                double_support_posture(robot, "heel", step=0.35, q1=0.1, q2=0.45, qf2=-0.5)]
    for k in range(n):
        q = postures[k % 2] + 0.02 * rng.standard_normal(9)
        yield q, rng.standard_normal(9)


@pytest.mark.parametrize("contacts", [GAIT1_LANDING, GAIT2_LANDING, GAIT2_TOE_IMPACT], ids=str)
def test_impact_invariants(hydroid, rng, contacts):
    for q, v_minus in _impact_states(hydroid, rng):
        res = impact(hydroid, q, v_minus, contacts)
        J = contact_jacobian(hydroid, q, contacts)
        M = _mass_matrix(hydroid, q)
        np.testing.assert_allclose(J @ res.v_plus, 0.0, atol=1e-10)  # inelastic, no slip
        np.testing.assert_allclose(M @ (res.v_plus - res.v_minus), J.T @ res.impulse,
                                   rtol=0, atol=1e-9)  # eq. (3)
        data = hydroid.model.createData()
        T_minus = pin.computeKineticEnergy(hydroid.model, data, q, v_minus)
        T_plus = pin.computeKineticEnergy(hydroid.model, data, q, res.v_plus)
        assert T_plus <= T_minus + 1e-9
        assert res.energy_loss == pytest.approx(T_minus - T_plus, abs=1e-9)


@pytest.mark.parametrize("contacts", [GAIT1_LANDING, GAIT2_LANDING], ids=str)
def test_impact_linear_momentum(hydroid, rng, contacts):
    """The total impulse is the jump of the linear momentum m v_G."""
    for q, v_minus in _impact_states(hydroid, rng, n=4):
        res = impact(hydroid, q, v_minus, contacts)
        data = hydroid.model.createData()
        p_minus = pin.computeCentroidalMomentum(hydroid.model, data, q, v_minus).linear.copy()
        p_plus = pin.computeCentroidalMomentum(hydroid.model, data, q, res.v_plus).linear.copy()
        total = sum(w[:2] for w in res.wrenches.values())
        np.testing.assert_allclose((p_plus - p_minus)[[0, 2]], total, rtol=0, atol=1e-9)


@pytest.mark.parametrize("contacts", [{"left": "heel"}, {"left": "toe"}, {"right": "heel"},
                                      {"right": "toe"}], ids=str)
def test_single_point_impact_conserves_angular_momentum(hydroid, rng, contacts):
    """About the impact point P: h_P = h_G + (c - p) x m v_G is conserved."""
    (c,) = contact_set(contacts)
    model = hydroid.model
    for q, v_minus in _impact_states(hydroid, rng, n=6):
        res = impact(hydroid, q, v_minus, contacts)
        p = hydroid.frame_position(q, f"{c.side}_{c.kind}")

        def momentum_about_p(v, q=q, p=p):
            data = model.createData()
            hg = pin.computeCentroidalMomentum(model, data, q, v)
            return (hg.angular + np.cross(data.com[0] - p, hg.linear))[1]

        assert momentum_about_p(res.v_plus) == pytest.approx(momentum_about_p(v_minus), abs=1e-9)


@pytest.mark.parametrize("contacts", [GAIT1_LANDING, GAIT2_LANDING], ids=str)
def test_impulse_wrench_at_sole_is_equivalent(hydroid, rng, contacts):
    """A heel/toe impulse moved to the sole frame gives the same generalized impulse."""
    for q, v_minus in _impact_states(hydroid, rng, n=4):
        res = impact(hydroid, q, v_minus, contacts)
        for c in contact_set(contacts):
            J_point = contact_jacobian(hydroid, q, [c])
            J_sole = contact_jacobian(hydroid, q, [Contact(c.side, "flat")])
            np.testing.assert_allclose(J_sole.T @ res.wrenches[c.side],
                                       J_point.T @ res.impulses[c.side], rtol=0, atol=1e-9)
        for side in set(("left", "right")) - {c.side for c in contact_set(contacts)}:
            np.testing.assert_array_equal(res.wrenches[side], 0.0)


@pytest.mark.parametrize("contacts", [GAIT1_LANDING, GAIT2_LANDING, GAIT2_TOE_IMPACT], ids=str)
def test_symbolic_impact_matches_numeric(hydroid, sym, rng, contacts):
    fun = impact_function(hydroid, contacts, sym)
    for q, v_minus in _impact_states(hydroid, rng, n=6):
        res = impact(hydroid, q, v_minus, contacts)
        v_plus, imp = fun(q, v_minus)
        # 1e-10 relative to the largest entry: the KKT matrix is ill-conditioned by the
        # light feet (SX QR vs LAPACK LU differ at ~1e-11 relative).
        scale = 1.0 + np.max(np.abs(res.v_plus))
        np.testing.assert_allclose(np.array(v_plus).ravel(), res.v_plus, rtol=0,
                                   atol=1e-10 * scale)
        np.testing.assert_allclose(np.array(imp).ravel(), res.impulse, rtol=0,
                                   atol=1e-10 * (1.0 + np.max(np.abs(res.impulse))))


def test_impact_of_consistent_motion_is_null(hydroid, rng):
    """A velocity that already satisfies the contacts is unchanged, with zero impulse."""
    q = double_support_posture(hydroid, "flat")
    v, _ = consistent_motion(hydroid, q, GAIT1_LANDING, rng)
    res = impact(hydroid, q, v, GAIT1_LANDING)
    np.testing.assert_allclose(res.v_plus, v, atol=1e-12)
    np.testing.assert_allclose(res.impulse, 0.0, atol=1e-10)
