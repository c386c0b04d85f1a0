"""SymbolicModel (CasADi transcription) against Pinocchio's numeric algorithms.

References: pin.rnea, pin.crba (upper triangle symmetrised), pin.computeFrameJacobian /
getFrameJacobian (LOCAL_WORLD_ALIGNED), getFrameVelocity, getFrameClassicalAcceleration,
pin.centerOfMass. Tolerance 1e-9 everywhere (measured errors are ~1e-14).
"""

import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from bipedopt.dynamics.symbolic import SymbolicModel
from bipedopt.exceptions import FrameNotFoundError, ModelStructureError

TOL = 1e-9
LWA = pin.LOCAL_WORLD_ALIGNED


def talos_path() -> Path:
    share = Path(sys.prefix).glob("lib/python3*/site-packages/cmeel.prefix/share")
    for s in share:
        p = s / "example-robot-data/robots/talos_data/robots/talos_reduced.urdf"
        if p.is_file():
            return p
    raise FileNotFoundError("example-robot-data's talos_reduced.urdf is not installed")


def talos_legs_model() -> pin.Model:
    """Talos (3D, fixed base) reduced to its 12 leg joints and 2 torso joints."""
    full = pin.buildModelFromUrdf(str(talos_path()))
    keep = [n for n in full.names[1:] if n.startswith(("leg_", "torso_"))]
    lock = [full.getJointId(n) for n in full.names[1:] if n not in keep]
    return pin.buildReducedModel(full, lock, pin.neutral(full))


def unaligned_model() -> pin.Model:
    """A small chain with unaligned revolute and prismatic axes and a fixed frame."""
    model = pin.Model()
    rng = np.random.default_rng(3)
    parent = 0
    joints = [
        pin.JointModelPrismaticUnaligned(np.array([0.6, 0.0, 0.8])),
        pin.JointModelRevoluteUnaligned(np.array([0.0, 0.6, -0.8])),
        pin.JointModelRZ(),
        pin.JointModelRevoluteUnaligned(np.array([1.0, 2.0, 2.0]) / 3.0),
    ]
    for k, joint in enumerate(joints):
        placement = pin.SE3(pin.exp3(rng.normal(size=3)), rng.normal(size=3) * 0.3)
        parent = model.addJoint(parent, joint, placement, f"j{k}")
        inertia = pin.Inertia.Random()
        model.appendBodyToJoint(parent, inertia, pin.SE3.Identity())
    model.addFrame(pin.Frame("tip", parent, pin.SE3(np.eye(3), np.array([0.1, 0.2, 0.3])),
                             pin.FrameType.OP_FRAME))
    return model


def models():
    from bipedopt.robot.biped import Biped

    return {
        "hydroid": (Biped.hydroid().model, ["left_heel", "right_toe", "left_sole", "trunk"]),
        "talos_legs": (talos_legs_model(), ["left_sole_link", "right_sole_link", "torso_2_link"]),
        "unaligned": (unaligned_model(), ["tip"]),
    }


MODELS = models()


def random_state(model, rng):
    q = rng.uniform(-1.2, 1.2, model.nq)
    return q, rng.normal(size=model.nv), rng.normal(size=model.nv)


@pytest.fixture(scope="module", params=list(MODELS))
def case(request):
    model, frames = MODELS[request.param]
    return model, frames, SymbolicModel(model)


def num(x) -> np.ndarray:
    return np.array(ca.DM(x)).squeeze()


def test_rnea_and_mass_matrix_match_pinocchio(case):
    model, _, sym = case
    data = model.createData()
    rng = np.random.default_rng(11)
    for _ in range(20):
        q, v, a = random_state(model, rng)
        assert np.abs(num(sym.rnea(q, v, a)) - pin.rnea(model, data, q, v, a)).max() < TOL
        M = pin.crba(model, data, q).copy()
        M = np.triu(M) + np.triu(M, 1).T
        assert np.abs(num(sym.mass_matrix(q)) - M).max() < TOL
        h = pin.nonLinearEffects(model, data, q, v)
        assert np.abs(num(sym.nonlinear_effects(q, v)) - h).max() < TOL
        assert np.abs(num(sym.com(q)) - pin.centerOfMass(model, data, q)).max() < TOL


def test_frame_kinematics_match_pinocchio(case):
    model, frames, sym = case
    data = model.createData()
    rng = np.random.default_rng(12)
    for _ in range(10):
        q, v, a = random_state(model, rng)
        pin.forwardKinematics(model, data, q, v, a)
        pin.updateFramePlacements(model, data)
        pin.computeJointJacobians(model, data, q)
        for name in frames:
            fid = model.getFrameId(name)
            oMf = data.oMf[fid]
            assert np.abs(num(sym.frame_position(name)(q)) - oMf.translation).max() < TOL
            assert np.abs(num(sym.frame_rotation(name)(q)) - oMf.rotation).max() < TOL
            J = pin.computeFrameJacobian(model, data, q, fid, LWA)
            assert np.abs(num(sym.frame_jacobian(name)(q)) - J).max() < TOL
            vel = pin.getFrameVelocity(model, data, fid, LWA)
            lin, ang = sym.frame_velocity(name)(q, v)
            assert np.abs(np.r_[num(lin), num(ang)] - vel.vector).max() < TOL
            acc = pin.getFrameClassicalAcceleration(model, data, fid, LWA)
            lin, ang = sym.frame_acceleration(name)(q, v, a)
            assert np.abs(np.r_[num(lin), num(ang)] - acc.vector).max() < TOL
            lin, ang = sym.frame_drift(name)(q, v)
            J_a = J @ a
            assert np.abs(np.r_[num(lin), num(ang)] + J_a - acc.vector).max() < TOL


def test_ad_jacobian_of_rnea_matches_finite_differences():
    model, _, = MODELS["hydroid"][:1] + (None,)
    sym = SymbolicModel(model)
    data = model.createData()
    q_s = ca.SX.sym("q", model.nq)
    rng = np.random.default_rng(13)
    q, v, a = random_state(model, rng)
    dtau_dq = ca.Function("d", [q_s], [ca.jacobian(sym.rnea(q_s, v, a), q_s)])
    J = num(dtau_dq(q))
    eps = 1e-6
    fd = np.column_stack([
        (pin.rnea(model, data, q + eps * e, v, a) - pin.rnea(model, data, q - eps * e, v, a))
        / (2 * eps)
        for e in np.eye(model.nq)
    ])
    assert np.abs(J - fd).max() < 1e-6 * max(1.0, np.abs(fd).max())


def test_unknown_frame_names_near_match():
    sym = SymbolicModel(MODELS["hydroid"][0])
    with pytest.raises(FrameNotFoundError, match="left_heal.*Did you mean 'left_heel'"):
        sym.frame_position("left_heal")


def test_unsupported_joint_is_a_clear_error():
    model = pin.Model()
    model.addJoint(0, pin.JointModelSpherical(), pin.SE3.Identity(), "ball")
    with pytest.raises(ModelStructureError, match="ball.*one-DoF"):
        SymbolicModel(model)
