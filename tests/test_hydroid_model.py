"""Biped.hydroid() against independent references: the paper's Appendix A, Table I, Table IV.

The references are typed here from the paper, not taken from the package:
positions are (A1) heel, (A5) toe, (A9) sole; Jacobians are the analytic
derivatives of those printed position equations (compared with (A3), (A7),
(A11) in the comments below).
"""

import dataclasses
import re
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import yourdfpy

from bipedopt.exceptions import (
    DimensionError,
    FrameNotFoundError,
    JointNotFoundError,
    ParameterError,
    URDFError,
)
from bipedopt.robot.biped import Biped, BipedSpec, LegSpec
from bipedopt.robot.hydroid import hydroid_urdf

REPO = Path(__file__).resolve().parents[1]
URDF_PATH = REPO / "urdf" / "hydroid_planar.urdf"

# Table I of the paper [m], [kg]
L1 = 0.4  # shin l1
L2 = 0.4  # thigh l2
LF = 0.21  # foot length L_f, heel to toe
lF = 0.07  # l_f, heel to the ankle's projection on the sole
HF = 0.07  # H_f, ankle to sole
S1 = 0.17  # shin CoM below the knee
S2 = 0.17  # thigh CoM below the hip
S5 = 0.20  # trunk CoM above the hip
SFX, SFY = 0.01, 0.03  # foot CoM forward of / below the ankle, in the foot frame
M_FOOT, M_SHIN, M_THIGH, M_TRUNK = 0.7, 2.2, 5.0, 29.0

N_POSTURES = 200
TOL = 1e-12

# Paper coordinates q_paper = [qf1, qf2, q1, q2, q3, q4, q5, x, y]
QF1, QF2, Q1, Q2, Q3, Q4, Q5, X, Y = range(9)
# Appendix A is written for leg 1; for leg 2 substitute q3 for q2, q4 for q1, qf2 for qf1.
LEG_INDICES = {"left": (QF1, Q1, Q2), "right": (QF2, Q4, Q3)}  # (foot, shin, thigh)


def random_paper_postures(rng, n=N_POSTURES):
    """Postures in paper coordinates; any angles, the formulas hold everywhere."""
    q = np.empty((n, 9))
    q[:, :7] = rng.uniform(-np.pi, np.pi, (n, 7))
    q[:, X] = rng.uniform(-1.0, 1.0, n)
    q[:, Y] = rng.uniform(0.3, 1.2, n)
    return q


def heel_A1(qp, side):
    """(A1): heel position (x, y)."""
    f, s, t = (qp[i] for i in LEG_INDICES[side])
    x, y = qp[X], qp[Y]
    return np.array([
        x + L2 * np.sin(t) + L1 * np.sin(s) - lF * np.cos(f) + HF * np.sin(f),
        y - L2 * np.cos(t) - L1 * np.cos(s) - lF * np.sin(f) - HF * np.cos(f),
    ])


def toe_A5(qp, side):
    """(A5): toe position (x, y)."""
    f, s, t = (qp[i] for i in LEG_INDICES[side])
    x, y = qp[X], qp[Y]
    return np.array([
        x + L2 * np.sin(t) + L1 * np.sin(s) + (LF - lF) * np.cos(f) + HF * np.sin(f),
        y - L2 * np.cos(t) - L1 * np.cos(s) + (LF - lF) * np.sin(f) - HF * np.cos(f),
    ])


def sole_A9(qp, side):
    """(A9): position (x, y) of the sole point under the ankle."""
    f, s, t = (qp[i] for i in LEG_INDICES[side])
    x, y = qp[X], qp[Y]
    return np.array([
        x + L2 * np.sin(t) + L1 * np.sin(s) + HF * np.sin(f),
        y - L2 * np.cos(t) - L1 * np.cos(s) - HF * np.cos(f),
    ])


def point_jacobian(qp, side, a):
    """d/dq_paper of the foot point at (a, -H_f) in the foot frame: (A1) a = -l_f,
    (A5) a = L_f - l_f, (A9) a = 0. Written by hand from the position formulas.

    Printed matrices, checked against this derivative:
    (A3) heel: row 1 [l_f sin qf1 + H_f cos qf1, 0, l1 cos q1, l2 cos q2, 0, 0, 0, 1, 0],
         row 2 [-l_f cos qf1 + H_f sin qf1, 0, l1 sin q1, l2 sin q2, 0, 0, 0, 0, 1]
         -- agrees; the printed row 2 has only 8 entries (one of the zeros before
         the final 1 is missing: a typo), the derivative puts 1 in the y column.
    (A7) toe: [-(L_f - l_f) sin qf1 + H_f cos qf1, ...], [(L_f - l_f) cos qf1 + H_f sin qf1, ...]
         -- agrees.
    (A11) flat: [H_f cos qf1, ...], [H_f sin qf1, ...], third row d(qf1)/dt -- agrees.
    """
    f, s, t = LEG_INDICES[side]
    J = np.zeros((2, 9))
    J[0, f] = -a * np.sin(qp[f]) + HF * np.cos(qp[f])
    J[1, f] = a * np.cos(qp[f]) + HF * np.sin(qp[f])
    J[0, s], J[1, s] = L1 * np.cos(qp[s]), L1 * np.sin(qp[s])
    J[0, t], J[1, t] = L2 * np.cos(qp[t]), L2 * np.sin(qp[t])
    J[0, X] = J[1, Y] = 1.0
    return J


FOOT_POINTS = {  # frame role -> (position reference, foot-frame abscissa a of the Jacobian)
    "heel": (heel_A1, -lF),
    "toe": (toe_A5, LF - lF),
    "sole": (sole_A9, 0.0),
}


def pinocchio_xz(b, data, side, role):
    return data.oMf[b.frame_ids[side][role]].translation[[0, 2]]


@pytest.mark.parametrize("role", ["heel", "toe", "sole"])
def test_foot_points_equal_appendix_A(hydroid, rng, role):
    b, data = hydroid, hydroid.model.createData()
    reference, _ = FOOT_POINTS[role]
    err = 0.0
    for qp in random_paper_postures(rng):
        pin.framesForwardKinematics(b.model, data, b.from_paper(qp))
        for side in ("left", "right"):
            err = max(err, np.abs(pinocchio_xz(b, data, side, role) - reference(qp, side)).max())
    print(f"{role} position max error {err:.2e} m")
    assert err < TOL


def test_reference_jacobians_are_derivatives_of_reference_positions(rng):
    # Guards the hand-written derivative: central differences, truncation error ~h^2.
    h = 1e-6
    err = 0.0
    for qp in random_paper_postures(rng, 20):
        for side in ("left", "right"):
            for reference, a in FOOT_POINTS.values():
                fd = np.column_stack([
                    (reference(qp + h * e, side) - reference(qp - h * e, side)) / (2 * h)
                    for e in np.eye(9)
                ])
                err = max(err, np.abs(fd - point_jacobian(qp, side, a)).max())
    print(f"finite-difference check of reference Jacobians {err:.2e}")
    assert err < 1e-8


@pytest.mark.parametrize("role", ["heel", "toe", "sole"])
def test_contact_jacobians_equal_appendix_A(hydroid, rng, role):
    # v = P v_paper, so the frame velocity J v = (J P) v_paper.
    b, data = hydroid, hydroid.model.createData()
    _, a = FOOT_POINTS[role]
    foot_angle = {"left": QF1, "right": QF2}
    err = 0.0
    for qp in random_paper_postures(rng):
        q = b.from_paper(qp)
        for side in ("left", "right"):
            J6 = pin.computeFrameJacobian(b.model, data, q, b.frame_ids[side][role],
                                          pin.LOCAL_WORLD_ALIGNED)
            J_paper = J6[[0, 2]] @ b.paper_to_model  # rows vx, vz
            err = max(err, np.abs(J_paper - point_jacobian(qp, side, a)).max())
            if role == "sole":
                # (A11) third row: d(qf)/dt. The foot turns CCW about -y: omega_y = -d(qf)/dt.
                omega_row = -J6[4] @ b.paper_to_model
                expected = np.zeros(9)
                expected[foot_angle[side]] = 1.0
                err = max(err, np.abs(omega_row - expected).max())
    print(f"{role} Jacobian max error {err:.2e}")
    assert err < TOL


def test_paper_map_joint_by_joint(hydroid, rng):
    # The map written out in docs/model.md: relative angle = parent - child (absolute, CCW).
    b = hydroid
    names = b.coordinate_names
    for qp in random_paper_postures(rng, 20):
        qf1, qf2, q1, q2, q3, q4, q5, x, y = qp
        expected = {
            "base_x": x, "base_z": y, "base_pitch": -q5,
            "left_hip": q5 - q2, "left_knee": q2 - q1, "left_ankle": q1 - qf1,
            "right_hip": q5 - q3, "right_knee": q3 - q4, "right_ankle": q4 - qf2,
        }
        q = b.from_paper(qp)
        for name, value in expected.items():
            assert q[names.index(name)] == pytest.approx(value, abs=1e-15)


def test_paper_map_round_trips(hydroid, rng):
    b = hydroid
    err = 0.0
    for qp in random_paper_postures(rng):
        err = max(err, np.abs(b.to_paper(b.from_paper(qp)) - qp).max())
        q = rng.uniform(-np.pi, np.pi, 9)  # Pinocchio coordinates
        err = max(err, np.abs(b.from_paper(b.to_paper(q)) - q).max())
    print(f"paper map round trip max error {err:.2e}")
    assert err < TOL


def test_total_mass(hydroid):
    assert abs(hydroid.total_mass - 44.8) < TOL
    assert abs(hydroid.total_mass - (M_TRUNK + 2 * (M_THIGH + M_SHIN + M_FOOT))) < TOL


def com_by_hand(qp):
    """Centre of mass (x, y) from Table I and the limb-CoM interpretation of docs/model.md."""
    x, y, q5 = qp[X], qp[Y], qp[Q5]
    hip = np.array([x, y])
    weighted = M_TRUNK * (hip + S5 * np.array([-np.sin(q5), np.cos(q5)]))  # up, CCW from vertical
    for side in ("left", "right"):
        qf, qs, qt = (qp[i] for i in LEG_INDICES[side])
        thigh = np.array([np.sin(qt), -np.cos(qt)])  # unit vectors pointing down the link
        shin = np.array([np.sin(qs), -np.cos(qs)])
        knee = hip + L2 * thigh
        ankle = knee + L1 * shin
        foot_com = ankle + np.array([SFX * np.cos(qf) + SFY * np.sin(qf),
                                     SFX * np.sin(qf) - SFY * np.cos(qf)])
        weighted += M_THIGH * (hip + S2 * thigh) + M_SHIN * (knee + S1 * shin) + M_FOOT * foot_com
    return weighted / (M_TRUNK + 2 * (M_THIGH + M_SHIN + M_FOOT))


def test_com_equals_table_I_by_hand(hydroid, rng):
    err = lateral = 0.0
    for qp in random_paper_postures(rng):
        c = hydroid.com(hydroid.from_paper(qp))
        err = max(err, np.abs(c[[0, 2]] - com_by_hand(qp)).max())
        lateral = max(lateral, abs(c[1]))  # legs offset by +-hip_half_width: cancels
    print(f"CoM max error {err:.2e} m, lateral {lateral:.2e} m")
    assert err < TOL
    assert lateral < TOL


def test_checked_in_urdf_is_regenerated_byte_for_byte():
    assert URDF_PATH.read_bytes() == hydroid_urdf().encode(), (
        "urdf/hydroid_planar.urdf is stale: regenerate with "
        "`python -m bipedopt.robot.hydroid urdf/hydroid_planar.urdf`")


def test_checked_in_urdf_validates_and_loads_as_the_same_biped(hydroid):
    robot = yourdfpy.URDF.load(str(URDF_PATH))
    assert robot.validate()
    assert set(hydroid.actuated_joint_names) <= set(robot.actuated_joint_names)
    b = Biped.from_urdf(URDF_PATH)
    assert b.total_mass == hydroid.total_mass
    np.testing.assert_array_equal(b.paper_to_model, hydroid.paper_to_model)
    assert b.visual_model is not None and b.visual_model.ngeoms == 7  # trunk + 2 x 3 links


def test_table_IV_limits_and_friction(hydroid):
    table_iv = {  # torque [N.m], velocity [rad/s], power [W]
        "hip": (30.0, 6.0, 180.0), "knee": (10.0, 10.0, 100.0), "ankle": (20.0, 20.0, 300.0)}
    b = hydroid
    assert len(b.actuated_joint_names) == 6
    for k, name in enumerate(b.actuated_joint_names):
        torque, velocity, power = table_iv[name.split("_", 1)[1]]
        limits = (b.torque_limit[k], b.velocity_limit[k], b.power_limit[k])
        assert limits == (torque, velocity, power), name
    assert b.friction == 0.7


def test_foot_geometry(hydroid):
    assert (hydroid.foot.length, hydroid.foot.heel, hydroid.foot.height) == pytest.approx(
        (LF, lF, HF), abs=1e-15)
    assert (hydroid.thigh_length, hydroid.shin_length) == pytest.approx((L2, L1), abs=1e-15)


# -- bad input ------------------------------------------------------------------------------


def test_broken_urdf_raises_urdf_error(tmp_path):
    path = tmp_path / "broken.urdf"
    path.write_text('<robot name="x"><link name="a"></robot>')
    with pytest.raises(URDFError, match="broken.urdf") as info:
        Biped.from_urdf(path)
    assert info.value.source == str(path)


def test_missing_urdf_raises_urdf_error(tmp_path):
    with pytest.raises(URDFError, match=r"missing\.urdf.*no such file"):
        Biped.from_urdf(tmp_path / "missing.urdf")


def test_misspelt_frame_suggests_the_right_name():
    spec = dataclasses.replace(BipedSpec.hydroid(),
                               left=dataclasses.replace(LegSpec.named("left"), heel="left_heal"))
    with pytest.raises(FrameNotFoundError, match="'left_heal'.*Did you mean 'left_heel'") as info:
        Biped.from_urdf(URDF_PATH, spec)
    assert info.value.name == "left_heal"
    assert info.value.suggestions[0] == "left_heel"


def test_misspelt_joint_suggests_the_right_name():
    spec = dataclasses.replace(BipedSpec.hydroid(),
                               right=dataclasses.replace(LegSpec.named("right"), knee="right_kne"))
    with pytest.raises(JointNotFoundError, match="'right_kne'.*Did you mean 'right_knee'") as info:
        Biped.from_urdf(URDF_PATH, spec)
    assert info.value.suggestions[0] == "right_knee"


@pytest.mark.parametrize("method, name", [("to_paper", "q"), ("from_paper", "q_paper"),
                                          ("com", "q")])
def test_wrong_length_q_raises_dimension_error(hydroid, method, name):
    for bad in (np.zeros(8), np.zeros(10), np.zeros((9, 1))):
        with pytest.raises(DimensionError, match=rf"^{name} has shape {re.escape(str(bad.shape))}"):
            getattr(hydroid, method)(bad)


@pytest.mark.parametrize("friction", [0, 0.0, -1])
def test_non_positive_friction_raises_parameter_error(friction):
    with pytest.raises(ParameterError, match=r"^friction = .* must be a finite number > 0"):
        BipedSpec(friction=friction)


@pytest.mark.parametrize("method, name", [("to_paper", r"q\[3\] \(left_hip\)"),
                                          ("from_paper", r"q_paper\[3\] \(q2\)"),
                                          ("com", r"q\[3\] \(left_hip\)")])
def test_nan_in_q_raises_parameter_error(hydroid, method, name):
    q = np.zeros(9)
    q[3] = np.nan
    with pytest.raises(ParameterError, match=rf"^{name} = nan .* finite"):
        getattr(hydroid, method)(q)
