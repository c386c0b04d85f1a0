"""Gait catalog (paper §4.2) and closed-chain parametrization.

References are independent of the code under test: the paper's lists of
independent coordinates, Pinocchio forward kinematics of the returned
configurations (footholds, link directions, knee side), finite differences along
a smooth path, and the model layer's contact Jacobians and drifts.
"""

import numpy as np
import pinocchio as pin
import pytest

from bipedopt.dynamics.contact import contact_drift, contact_jacobian, contact_set
from bipedopt.exceptions import ChoiceError
from bipedopt.gait.catalog import FLAT_FOOT, GAITS, HEEL_TOE, Foothold, Gait, get_gait
from bipedopt.gait.parametrization import REACH_LIMIT, ChainKinematics

SIDES = ("left", "right")
LEG = {"left": ("qf1", "q1", "q2"), "right": ("qf2", "q4", "q3")}  # foot, shin, thigh (App. A)
PAPER = ("qf1", "qf2", "q1", "q2", "q3", "q4", "q5", "x", "y")

# (gait, configuration) pairs: both phases and the landing instant.
CONFIGURATIONS = {
    "gait1 DS": (FLAT_FOOT, FLAT_FOOT.phases[0].configuration),
    "gait1 SS": (FLAT_FOOT, FLAT_FOOT.phases[1].configuration),
    "gait1 landing": (FLAT_FOOT, FLAT_FOOT.landing.at),
    "gait2 DS": (HEEL_TOE, HEEL_TOE.phases[0].configuration),
    "gait2 SS": (HEEL_TOE, HEEL_TOE.phases[1].configuration),
    "gait2 landing": (HEEL_TOE, HEEL_TOE.landing.at),
}


# -- catalog ---------------------------------------------------------------------------


@pytest.mark.parametrize(("name", "canonical"), [
    ("flat-foot", "flat-foot"), ("heel-toe", "heel-toe"), ("gait1", "flat-foot"),
    ("gait2", "heel-toe"), ("GAIT1", "flat-foot"), ("Heel-Toe", "heel-toe"),
    ("flat_foot", "flat-foot"), ("HEEL_TOE", "heel-toe"), ("gait 1", "flat-foot"),
    ("Gait 2", "heel-toe"),  # (the paper's names)
])
def test_get_gait_names_and_aliases(name, canonical):
    gait = get_gait(name)
    assert isinstance(gait, Gait)
    assert gait.name == canonical
    assert gait is GAITS[canonical]
    assert get_gait(gait) is gait


@pytest.mark.parametrize("bad", ["gait3", "walk", "", 3, None])
def test_get_gait_unknown_lists_valid_choices(bad):
    with pytest.raises(ChoiceError, match=r"unknown gait .*valid choices: 'flat-foot', "
                       r"'heel-toe', 'gait1', 'gait2'") as err:
        get_gait(bad)
    assert {"flat-foot", "heel-toe", "gait1", "gait2"} <= set(err.value.choices)


def test_unknown_gait_suggests_close_name():
    with pytest.raises(ChoiceError, match=r"Did you mean 'heel-toe'\?"):
        get_gait("heel-to")


def test_foothold_rejects_unknown_point():
    with pytest.raises(ChoiceError, match=r"unknown foothold point 'ankle'.*'sole', 'heel', 'toe'"):
        Foothold("ankle", 0)


@pytest.mark.parametrize(("key", "expected"), [
    # paper §4.2.1: single support on foot 1 (both gaits)
    ("gait1 SS", ("qf2", "q1", "q2", "q3", "q4", "q5")),
    ("gait2 SS", ("qf2", "q1", "q2", "q3", "q4", "q5")),
    # §4.2.2: gait 1 front flat, rear toe; gait 2 front heel, rear toe
    ("gait1 DS", ("qf2", "q1", "q2", "q5")),
    ("gait2 DS", ("qf1", "qf2", "q1", "q2", "q5")),
    # §4.2.1, end of single support: flat-foot landing (q5, x, y; d is separate) and
    # heel landing (the front foot angle added)
    ("gait1 landing", ("q5", "x", "y")),
    ("gait2 landing", ("qf2", "q5", "x", "y")),
])
def test_independent_coordinates_are_the_papers(key, expected):
    _, conf = CONFIGURATIONS[key]
    assert conf.independent() == expected


def test_phases_contacts_and_impacts():
    """Contact kinds of each phase and impact (eqs. (4)-(6)) as in the paper's §3.3."""
    assert [p.configuration.contacts() for p in FLAT_FOOT.phases] == [
        {"left": "flat", "right": "toe"}, {"left": "flat"}]
    assert [p.configuration.contacts() for p in HEEL_TOE.phases] == [
        {"left": "heel", "right": "toe"}, {"left": "flat"}]
    assert FLAT_FOOT.transitions[0].impact is None  # rear toe take-off without impact
    assert FLAT_FOOT.landing.impact == {"right": "flat", "left": "toe"}  # eq. (4)
    assert HEEL_TOE.transitions[0].impact == {"left": "flat"}  # eq. (6)
    assert HEEL_TOE.landing.impact == {"right": "heel", "left": "toe"}  # eq. (5)
    assert HEEL_TOE.phases[0].end == {"qf1": 0.0}  # front foot flat when its toe lands
    for gait in GAITS.values():
        assert gait.landing.swap and not any(t.swap for t in gait.transitions[:-1])
    assert FLAT_FOOT.default_knots == {"ss": 4, "ds": 2}  # §4.2.3
    assert HEEL_TOE.default_knots == {"ss": 3, "ds": 3}


# -- parametrization ---------------------------------------------------------------------


@pytest.fixture(scope="module")
def kin(hydroid):
    return ChainKinematics(hydroid)


def _sample(kin, conf, rng, max_reach=0.98):
    """Random independent coordinates and step length with every closed-chain leg reachable."""
    names = conf.independent()
    pk = kin.phase(conf)
    for _ in range(1000):
        theta = np.array([rng.uniform(-0.2, 0.5) if n == "x" else rng.uniform(0.6, 0.85)
                          if n == "y" else rng.uniform(-0.4, 0.3) if n.startswith("qf")
                          else rng.uniform(-0.5, 0.5) for n in names])
        d = rng.uniform(0.2, 0.6)  # [m]
        reach = np.array(pk.reach(theta, d)).ravel()
        if np.all(reach < max_reach):
            return theta, d
    raise AssertionError("no reachable sample")


def _q(pk, theta, d):
    """Pinocchio configuration (finite: NaN would slip through assert_allclose)."""
    q = np.array(pk.motion(theta, 0 * theta, 0 * theta, d)[0]).ravel()
    assert np.all(np.isfinite(q))
    return q


def _expected_x(hydroid, hold, d):
    """World x of a foothold point: sole point at step * d, heel l_f behind, toe L_f - l_f ahead."""
    f = hydroid.foot
    return hold.step * d + {"sole": 0.0, "heel": -f.heel, "toe": f.toe}[hold.point]


def _fk(hydroid, q):
    data = hydroid.model.createData()
    pin.framesForwardKinematics(hydroid.model, data, q)
    return data


def _frame(hydroid, data, side, point):
    return data.oMf[hydroid.frame_ids[side][point]].translation[[0, 2]]


@pytest.mark.parametrize("key", list(CONFIGURATIONS))
def test_configuration_puts_feet_on_their_footholds(key, kin, hydroid, rng):
    _, conf = CONFIGURATIONS[key]
    pk = kin.phase(conf)
    assert pk.independent == conf.independent()
    for _ in range(10):
        theta, d = _sample(kin, conf, rng)
        q = _q(pk, theta, d)
        data = _fk(hydroid, q)
        q_paper = hydroid.to_paper(q)
        # the independent coordinates come back unchanged
        np.testing.assert_allclose(q_paper[[PAPER.index(n) for n in pk.independent]], theta,
                                   atol=1e-14)
        for side, hold in conf.support.items():
            np.testing.assert_allclose(_frame(hydroid, data, side, hold.point),
                                       [_expected_x(hydroid, hold, d), 0.0], atol=1e-12)
            heel, toe = _frame(hydroid, data, side, "heel"), _frame(hydroid, data, side, "toe")
            pitch = np.arctan2(*(toe - heel)[::-1])  # foot angle, CCW from +x (paper)
            if hold.point == "sole":
                assert abs(pitch) < 1e-12  # flat: the whole sole on the ground
                assert abs(heel[1]) < 1e-12 and abs(toe[1]) < 1e-12
            else:
                assert abs(pitch - q_paper[PAPER.index(LEG[side][0])]) < 1e-12


def test_gait1_double_support_footholds(kin, hydroid, rng):
    """Gait-1 DS: left sole flat at (0, 0), right toe at (-d + L_f - l_f, 0)."""
    conf = FLAT_FOOT.phases[0].configuration
    theta, d = _sample(kin, conf, rng)
    data = _fk(hydroid, _q(kin.phase(conf), theta, d))
    f = hydroid.foot
    np.testing.assert_allclose(_frame(hydroid, data, "left", "sole"), [0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(_frame(hydroid, data, "right", "toe"),
                               [-d + f.length - f.heel, 0.0], atol=1e-12)


def test_gait2_double_support_and_landing_footholds(kin, hydroid, rng):
    """Gait-2 DS: left heel at (-l_f, 0); landing: left sole at 0, right heel at d - l_f."""
    f = hydroid.foot
    conf = HEEL_TOE.phases[0].configuration
    theta, d = _sample(kin, conf, rng)
    data = _fk(hydroid, _q(kin.phase(conf), theta, d))
    np.testing.assert_allclose(_frame(hydroid, data, "left", "heel"), [-f.heel, 0.0], atol=1e-12)
    conf = HEEL_TOE.landing.at
    theta, d = _sample(kin, conf, rng)
    data = _fk(hydroid, _q(kin.phase(conf), theta, d))
    np.testing.assert_allclose(_frame(hydroid, data, "left", "sole"), [0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(_frame(hydroid, data, "right", "heel"), [d - f.heel, 0.0],
                               atol=1e-12)


@pytest.mark.parametrize("key", list(CONFIGURATIONS))
def test_paper_angles_are_the_link_directions(key, kin, hydroid, rng):
    """Absolute angles: ankle - knee = l1 (sin q_shin, -cos q_shin), knee - hip likewise."""
    _, conf = CONFIGURATIONS[key]
    pk = kin.phase(conf)
    theta, d = _sample(kin, conf, rng)
    q = _q(pk, theta, d)
    q_paper = hydroid.to_paper(q)
    data = _fk(hydroid, q)
    for side in SIDES:
        hip, knee, ankle = (data.oMi[j].translation[[0, 2]] for j in hydroid.joint_ids[side])
        _, shin, thigh = (q_paper[PAPER.index(n)] for n in LEG[side])
        np.testing.assert_allclose(ankle - knee, hydroid.shin_length
                                   * np.array([np.sin(shin), -np.cos(shin)]), atol=1e-12)
        np.testing.assert_allclose(knee - hip, hydroid.thigh_length
                                   * np.array([np.sin(thigh), -np.cos(thigh)]), atol=1e-12)
    np.testing.assert_allclose(data.oMi[hydroid.joint_ids["left"][0]].translation[[0, 2]],
                               q_paper[[PAPER.index("x"), PAPER.index("y")]], atol=1e-12)


@pytest.mark.parametrize("key", ["gait1 DS", "gait2 DS", "gait1 landing", "gait2 landing"])
def test_closed_chain_legs_flex_their_knee_forward(key, kin, hydroid, rng):
    _, conf = CONFIGURATIONS[key]
    pk = kin.phase(conf)
    ik_sides = [s for s in conf.support if s != conf.hip_leg]
    assert ik_sides
    for _ in range(20):
        theta, d = _sample(kin, conf, rng)
        q = _q(pk, theta, d)
        data = _fk(hydroid, q)
        for side in ik_sides:
            knee_q = q[hydroid.model.joints[hydroid.joint_ids[side][1]].idx_q]
            assert knee_q >= 0.0
            hip, knee, ankle = (data.oMi[j].translation[[0, 2]] for j in hydroid.joint_ids[side])
            D, K = ankle - hip, knee - hip
            assert D[0] * K[1] - D[1] * K[0] > 0.0  # knee in front of the hip-ankle line


@pytest.mark.parametrize("key", ["gait1 DS", "gait2 landing"])
def test_reach_ratio_is_hip_ankle_distance(key, kin, hydroid, rng):
    _, conf = CONFIGURATIONS[key]
    pk = kin.phase(conf)
    theta, d = _sample(kin, conf, rng)
    q = _q(pk, theta, d)
    data = _fk(hydroid, q)
    ik_sides = [s for s in ("left", "right") if s in conf.support and s != conf.hip_leg]
    expected = [np.linalg.norm(data.oMi[hydroid.joint_ids[s][2]].translation
                               - data.oMi[hydroid.joint_ids[s][0]].translation)
                / (hydroid.shin_length + hydroid.thigh_length) for s in ik_sides]
    np.testing.assert_allclose(np.array(pk.reach(theta, d)).ravel(), expected, atol=1e-12)
    assert REACH_LIMIT < 1.0


def _path(theta0, rng):
    """A smooth path theta(t) near theta0 and its exact derivatives."""
    amp = rng.uniform(0.02, 0.06, theta0.size)
    w = rng.uniform(1.0, 4.0, theta0.size)  # [rad/s]
    phi = rng.uniform(0.0, 2 * np.pi, theta0.size)

    def at(t):
        s = w * t + phi
        return theta0 + amp * np.sin(s), amp * w * np.cos(s), -amp * w**2 * np.sin(s)

    return at


@pytest.mark.parametrize("key", list(CONFIGURATIONS))
def test_motion_velocity_and_acceleration_are_time_derivatives(key, kin, rng):
    _, conf = CONFIGURATIONS[key]
    motion = kin.phase(conf).motion
    theta0, d = _sample(kin, conf, rng, max_reach=0.9)  # the path stays reachable
    path = _path(theta0, rng)

    def state(t):
        out = [np.array(o).ravel() for o in motion(*path(t), d)]
        assert all(np.all(np.isfinite(o)) for o in out)
        return out

    for t in rng.uniform(0.0, 1.0, 3):
        _, v, a = state(t)
        h = 1e-5
        (qp, vp, _), (qm, vm, _) = state(t + h), state(t - h)
        np.testing.assert_allclose(v, (qp - qm) / (2 * h), rtol=0, atol=1e-8)
        np.testing.assert_allclose(a, (vp - vm) / (2 * h), rtol=0, atol=1e-7)
        h = 1e-4
        (qp, _, _), (q0, _, _), (qm, _, _) = state(t + h), state(t), state(t - h)
        np.testing.assert_allclose(a, (qp - 2 * q0 + qm) / h**2, rtol=0, atol=1e-6)


@pytest.mark.parametrize("key", list(CONFIGURATIONS))
def test_contact_points_stay_on_the_ground(key, kin, hydroid, rng):
    """J v = 0 and J a + drift = 0 for the configuration's contact set, any theta rates."""
    _, conf = CONFIGURATIONS[key]
    motion = kin.phase(conf).motion
    contacts = contact_set(conf.contacts())
    for _ in range(5):
        theta, d = _sample(kin, conf, rng)
        dtheta, ddtheta = rng.normal(size=theta.size), rng.normal(size=theta.size) * 3
        q, v, a = (np.array(o).ravel() for o in motion(theta, dtheta, ddtheta, d))
        assert np.all(np.isfinite(np.r_[q, v, a]))
        J = contact_jacobian(hydroid, q, contacts)
        assert J.shape[0] == sum(c.dim for c in contacts)
        assert np.abs(J @ v).max() < 1e-9
        assert np.abs(J @ a + contact_drift(hydroid, q, v, contacts)).max() < 1e-9
        # and the motion is not trivially zero
        assert np.abs(v).max() > 1e-3


def test_phase_functions_are_cached(kin):
    conf = HEEL_TOE.phases[0].configuration
    assert kin.phase(conf) is kin.phase(conf)


def test_independent_of_selects_from_paper_configuration(kin, rng):
    conf = HEEL_TOE.landing.at
    q_paper = rng.normal(size=9)
    np.testing.assert_array_equal(kin.independent_of(conf, q_paper),
                                  q_paper[[PAPER.index(n) for n in ("qf2", "q5", "x", "y")]])
