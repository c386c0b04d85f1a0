"""Other robots: Biped.from_urdf with a spec, the sagittal reduction (Talos), URDF round trips.

Independent references:
- the Hydroid: ``Biped.hydroid()`` (generated URDF with base and foot frames) against the
  same robot rebuilt from a URDF *without* them (base and frames added from the spec);
- Talos: numbers read from the URDF XML here (masses, joint origins, <limit> tags, the
  foot contact box of ``talos_full_v2_box.urdf``), and the 3D Talos with a free-flyer
  root: the sagittal model's mass matrix must be J^T M_3D J with J the (finite-difference)
  Jacobian of the planar-to-3D configuration map, its gravity torques J^T g_3D and its
  centre of mass the 3D one.
"""

import dataclasses
import json
import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pytest

from bipedopt.exceptions import (
    ChoiceError,
    FrameNotFoundError,
    JointNotFoundError,
    LegChainError,
    MissingLimitError,
    ModelStructureError,
    ParameterError,
    SingularMassMatrixError,
    URDFError,
)
from bipedopt.robot import (
    Biped,
    BipedSpec,
    FootSpec,
    HydroidParameters,
    LegSpec,
    PlanarBase,
    hydroid_urdf,
    load_example,
    model_to_urdf,
    sagittal,
)
from bipedopt.robot.examples import TALOS_FOOT, example_robot_data_dir, talos_reference, talos_urdf

TOL = 1e-12
N_STATES = 20
HIPS = ("left_hip", "right_hip")


# -- helpers ---------------------------------------------------------------------------------


def random_states(rng, nq, n=N_STATES):
    for _ in range(n):
        yield rng.uniform(-1.2, 1.2, nq), rng.normal(size=nq), rng.normal(size=nq)


def dynamics_error(a: Biped, b: Biped, rng, frames=None) -> tuple[float, float]:
    """Max |rnea_a - rnea_b| [N, N.m] and max frame placement error [m] on random states."""
    da, db = a.model.createData(), b.model.createData()
    frames = frames or [f.name for f in a.model.frames if f.name != "universe"
                        and b.model.existFrame(f.name)]
    err_tau = err_frame = 0.0
    for q, v, acc in random_states(rng, a.model.nq):
        err_tau = max(err_tau, np.abs(pin.rnea(a.model, da, q, v, acc)
                                      - pin.rnea(b.model, db, q, v, acc)).max())
        pin.framesForwardKinematics(a.model, da, q)
        pin.framesForwardKinematics(b.model, db, q)
        for name in frames:
            Ma = da.oMf[a.model.getFrameId(name)]
            Mb = db.oMf[b.model.getFrameId(name)]
            err_frame = max(err_frame, np.abs(Ma.homogeneous - Mb.homogeneous).max())
    return err_tau, err_frame


def edit(xml: str, fn) -> str:
    robot = ET.fromstring(xml)
    fn(robot)
    return ET.tostring(robot, encoding="unicode")


def element(robot, tag, name):
    return next(e for e in robot.findall(tag) if e.get("name") == name)


def strip_base_and_feet(xml: str, pelvis_offset=None) -> str:
    """The Hydroid URDF without its planar base and foot frames (trunk as root link).

    With ``pelvis_offset``, a massless root link ``pelvis`` carries the trunk at that
    offset, so the root link's origin is not at the hips.
    """
    def fn(robot):
        drop_links = {"world", "base_x_link", "base_z_link"} | {
            f"{s}_{p}" for s in ("left", "right") for p in ("heel", "toe", "sole")}
        drop_joints = {"base_x", "base_z", "base_pitch"} | {
            f"{s}_{p}_joint" for s in ("left", "right") for p in ("heel", "toe", "sole")}
        for e in list(robot):
            if (e.tag == "link" and e.get("name") in drop_links) or (
                    e.tag == "joint" and e.get("name") in drop_joints):
                robot.remove(e)
        if pelvis_offset is not None:
            ET.SubElement(robot, "link", name="pelvis")
            joint = ET.SubElement(robot, "joint", name="pelvis_trunk", type="fixed")
            ET.SubElement(joint, "parent", link="pelvis")
            ET.SubElement(joint, "child", link="trunk")
            ET.SubElement(joint, "origin", xyz=" ".join(map(str, pelvis_offset)), rpy="0 0 0")
    return edit(xml, fn)


HYDROID_FOOT = FootSpec(heel=0.07, toe=0.14, height=0.07)  # Table I: l_f, L_f - l_f, H_f


def added_spec(**changes) -> BipedSpec:
    spec = dataclasses.replace(BipedSpec.hydroid(), add_base=PlanarBase(at=HIPS),
                               foot=HYDROID_FOOT)
    return dataclasses.replace(spec, **changes)


def write(tmp_path, xml: str, name="robot.urdf"):
    path = tmp_path / name
    path.write_text(xml)
    return path


# -- the Hydroid through from_urdf -----------------------------------------------------------


def test_checked_in_hydroid_urdf_has_the_dynamics_of_biped_hydroid(hydroid, rng):
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "urdf" / "hydroid_planar.urdf"
    b = Biped.from_urdf(path, BipedSpec.hydroid())
    err_tau, err_frame = dynamics_error(hydroid, b, rng)
    print(f"checked-in URDF: rnea {err_tau:.1e}, frames {err_frame:.1e}")
    assert err_tau < TOL and err_frame < TOL


@pytest.mark.parametrize("offset", [None, (0.05, 0.0, -0.2)])
def test_base_and_foot_frames_added_from_spec_give_biped_hydroid(hydroid, rng, tmp_path, offset):
    path = write(tmp_path, strip_base_and_feet(hydroid.urdf, offset))
    b = Biped.from_urdf(path, added_spec())
    frames = [f"{s}_{p}" for s in ("left", "right") for p in ("heel", "toe", "sole")] + [
        "left_foot", "right_thigh", "trunk"]
    err_tau, err_frame = dynamics_error(hydroid, b, rng, frames)
    print(f"pelvis offset {offset}: rnea {err_tau:.1e}, frames {err_frame:.1e}")
    assert err_tau < TOL and err_frame < TOL
    assert dataclasses.astuple(b.foot) == pytest.approx(dataclasses.astuple(hydroid.foot),
                                                        abs=1e-15)
    assert (b.thigh_length, b.shin_length) == pytest.approx(
        (hydroid.thigh_length, hydroid.shin_length), abs=1e-15)
    np.testing.assert_array_equal(b.paper_to_model, hydroid.paper_to_model)
    # The stored URDF rebuilds the same robot without add_base/foot (as a saved solution does).
    again = Biped.from_urdf_string(b.urdf, BipedSpec.hydroid())
    assert max(dynamics_error(b, again, rng, frames)) < TOL
    from_text = Biped.from_urdf_string(path.read_text(), added_spec())
    assert max(dynamics_error(b, from_text, rng, frames)) < TOL


def test_model_to_urdf_round_trips_the_hydroid(hydroid, rng):
    xml = model_to_urdf(hydroid.model, hydroid.visual_model)
    b = Biped.from_urdf_string(xml, BipedSpec.hydroid())
    err_tau, err_frame = dynamics_error(hydroid, b, rng)
    print(f"model_to_urdf(hydroid): rnea {err_tau:.1e}, frames {err_frame:.1e}")
    assert err_tau < TOL and err_frame < TOL
    assert b.visual_model.ngeoms == hydroid.visual_model.ngeoms
    for g, h in zip(b.visual_model.geometryObjects, hydroid.visual_model.geometryObjects,
                    strict=True):
        assert g.placement.isApprox(h.placement, 1e-12)
        np.testing.assert_allclose(g.meshColor, h.meshColor, atol=1e-7)


def without_foot_frames(xml: str) -> str:
    """The Hydroid URDF (with its base) without the heel, toe and sole frames."""
    def fn(robot):
        for side in ("left", "right"):
            for p in ("heel", "toe", "sole"):
                robot.remove(element(robot, "link", f"{side}_{p}"))
                robot.remove(element(robot, "joint", f"{side}_{p}_joint"))
    return edit(xml, fn)


def test_frames_added_to_a_model_are_kept_in_its_urdf(hydroid, rng):
    # Biped(model, spec) adds missing frames to a copy and writes a URDF that has them.
    bare = pin.buildModelFromXML(without_foot_frames(hydroid.urdf))
    spec = dataclasses.replace(BipedSpec.hydroid(), foot=HYDROID_FOOT)
    b = Biped(bare, spec, name="bare")
    assert not bare.existFrame("left_heel")  # the caller's model is not modified
    frames = [f"{s}_{p}" for s in ("left", "right") for p in ("heel", "toe", "sole")]
    err_tau, err_frame = dynamics_error(hydroid, b, rng, frames)
    assert err_tau < TOL and err_frame < TOL
    again = Biped.from_urdf_string(b.urdf, BipedSpec.hydroid())
    assert max(dynamics_error(b, again, rng, frames)) < TOL


# -- a second planar robot written by the package ----------------------------------------------

VARIANT = HydroidParameters(thigh_length=0.45, shin_length=0.42, foot_length=0.24,
                            foot_heel=0.08, foot_height=0.08, thigh_mass=6.0, shin_mass=2.5,
                            trunk_mass=32.0)


def test_variant_urdf_round_trips_through_from_urdf(tmp_path, rng):
    path = write(tmp_path, hydroid_urdf(VARIANT, name="hydroid_long"), "hydroid_long.urdf")
    b = Biped.from_urdf(path, BipedSpec.hydroid(VARIANT))
    p = VARIANT
    assert b.name == "hydroid_long"
    assert b.thigh_length == pytest.approx(p.thigh_length, abs=1e-15)
    assert b.shin_length == pytest.approx(p.shin_length, abs=1e-15)
    assert (b.foot.length, b.foot.heel, b.foot.height) == pytest.approx(
        (p.foot_length, p.foot_heel, p.foot_height), abs=1e-15)
    assert b.total_mass == pytest.approx(p.total_mass, abs=1e-12)
    assert b.total_mass == pytest.approx(32.0 + 2 * (6.0 + 2.5 + 0.7), abs=1e-12)
    np.testing.assert_array_equal(b.torque_limit, [30, 10, 20, 30, 10, 20])
    assert max(dynamics_error(Biped.hydroid(VARIANT), b, rng)) < TOL


def test_variant_nlp_builds_with_a_finite_guess(tmp_path):
    from bipedopt.optimize.guess import initial_guess
    from bipedopt.optimize.problem import build_problem

    b = Biped.from_urdf(write(tmp_path, hydroid_urdf(VARIANT)), BipedSpec.hydroid(VARIANT))
    pr = build_problem("flat-foot", robot=b)
    x = initial_guess(pr, 0.5)
    g = np.asarray(pr.functions["g"](x, [0.5, 1.0])).ravel()
    assert np.isfinite(x).all() and np.isfinite(g).all()


@pytest.mark.slow
def test_variant_optimizes_to_a_certified_result(tmp_path):
    """Issue 6: the second robot goes through optimize_gait like the Hydroid."""
    from bipedopt import optimize_gait, verify

    b = Biped.from_urdf(write(tmp_path, hydroid_urdf(VARIANT)), BipedSpec.hydroid(VARIANT))
    sol = optimize_gait(0.5, "flat-foot", robot=b)
    assert sol.status == "optimal", sol.message
    assert verify(sol, n=1000).passed
    assert sol.robot is b and sol.step_length > 0


# -- bad specs ----------------------------------------------------------------------------------


def test_missing_foot_frame_suggests_footspec(tmp_path, hydroid):
    path = write(tmp_path, strip_base_and_feet(hydroid.urdf))
    spec = added_spec(foot=None)
    with pytest.raises(FrameNotFoundError, match=r"frame 'left_heel' is not in the model\..*"
                       r"FootSpec\(heel, toe, height\)"):
        Biped.from_urdf(path, spec)


def test_misspelt_leg_joint_lists_near_matches(tmp_path, hydroid):
    path = write(tmp_path, strip_base_and_feet(hydroid.urdf))
    spec = added_spec(left=dataclasses.replace(LegSpec.named("left"), ankle="left_ankel"))
    with pytest.raises(JointNotFoundError, match=r"'left_ankel'.*Did you mean 'left_ankle'"):
        Biped.from_urdf(path, spec)


def test_legs_not_a_parent_chain(hydroid):
    spec = dataclasses.replace(BipedSpec.hydroid(), left=dataclasses.replace(
        LegSpec.named("left"), knee="left_ankle", ankle="left_knee"))
    with pytest.raises(LegChainError, match=r"^left knee 'left_ankle': has parent joint "
                       r"'left_knee', not the hip 'left_hip': the leg is not a chain") as info:
        Biped.from_urdf_string(hydroid.urdf, spec)
    assert info.value.side == "left"


def test_leg_joint_not_about_y(hydroid):
    xml = edit(hydroid.urdf, lambda r: element(r, "joint", "right_knee").find("axis").set(
        "xyz", "1 0 0"))
    with pytest.raises(LegChainError, match=r"right_knee: is a JointModelRX, not a revolute joint "
                       r"about the y \(pitch\) axis.*bipedopt\.robot\.sagittal"):
        Biped.from_urdf_string(xml, BipedSpec.hydroid())


def test_leg_joint_axis_tilted_by_its_origin(hydroid):
    xml = edit(hydroid.urdf, lambda r: element(r, "joint", "left_knee").find("origin").set(
        "rpy", "0.3 0 0"))
    with pytest.raises(LegChainError, match=r"left knee 'left_knee': does not rotate about the "
                       r"world y axis in the zero posture"):
        Biped.from_urdf_string(xml, BipedSpec.hydroid())


def test_leg_not_straight_in_the_zero_posture(hydroid):
    xml = edit(hydroid.urdf, lambda r: element(r, "joint", "left_ankle").find("origin").set(
        "xyz", "0.05 0 -0.4"))
    with pytest.raises(LegChainError, match=r"left ankle 'left_ankle': is not straight below the "
                       r"knee in the zero posture \(x-z offset \[0\.05, 0\.0\] m\)"):
        Biped.from_urdf_string(xml, BipedSpec.hydroid())


def test_base_not_at_the_hip(tmp_path, hydroid):
    path = write(tmp_path, strip_base_and_feet(hydroid.urdf, (0.05, 0.0, -0.2)))
    with pytest.raises(LegChainError, match=r"left hip 'left_hip': is not at the base pitch "
                       r"joint in x-z .*PlanarBase\(at=\(left hip, right hip\)\)"):
        Biped.from_urdf(path, added_spec(add_base=PlanarBase()))


def test_foot_frame_not_on_the_ankle(hydroid):
    spec = dataclasses.replace(BipedSpec.hydroid(), right=dataclasses.replace(
        LegSpec.named("right"), sole="right_shin"))
    with pytest.raises(LegChainError, match=r"right sole frame 'right_shin': is attached to joint "
                       r"'right_knee', not to the ankle 'right_ankle'"):
        Biped.from_urdf_string(hydroid.urdf, spec)


def test_foot_spec_disagreeing_with_existing_frames(tmp_path, hydroid):
    # heel and toe added 0.06 below the ankle, sole kept from the URDF (0.07 below)
    xml = edit(hydroid.urdf, lambda r: [r.remove(element(r, tag, f"left_{p}{suffix}"))
                                        for p in ("heel", "toe")
                                        for tag, suffix in (("link", ""), ("joint", "_joint"))])
    spec = dataclasses.replace(BipedSpec.hydroid(), foot=FootSpec(0.07, 0.14, 0.06))
    with pytest.raises(ModelStructureError, match=r"left foot: heel, toe and sole frames must lie "
                       r"on one horizontal sole line"):
        Biped.from_urdf(write(tmp_path, xml), spec)


@pytest.mark.parametrize("attr, kind", [("effort", "torque"), ("velocity", "velocity")])
def test_missing_urdf_limit(hydroid, attr, kind):
    xml = edit(hydroid.urdf, lambda r: element(r, "joint", "left_knee").find("limit").set(
        attr, "0"))
    with pytest.raises(MissingLimitError, match=rf"^left_knee: has no usable {kind} .*limit "
                       rf"\(got 0.0\)\. Add <limit {attr}=\.\.\.> to the URDF or override it in "
                       rf"BipedSpec\({kind}_limits=") as info:
        Biped.from_urdf_string(xml, BipedSpec.hydroid())
    assert info.value.kind.startswith(kind)
    # ... and the override fixes it
    override = {"torque": "torque_limits", "velocity": "velocity_limits"}[kind]
    b = Biped.from_urdf_string(xml, dataclasses.replace(BipedSpec.hydroid(),
                                                        **{override: {"left_knee": 10.0}}))
    assert 10.0 in getattr(b, f"{kind}_limit")


def test_missing_power_limit(hydroid):
    power = dict(BipedSpec.hydroid().power_limits)
    del power["right_ankle"]
    with pytest.raises(MissingLimitError, match=r"^right_ankle: has no usable power limit \(none "
                       r"given\)\. Power limits are not part of URDF"):
        Biped.from_urdf_string(hydroid.urdf, BipedSpec(power_limits=power))


@pytest.mark.parametrize("links, joint", [(("left_foot",), "left_ankle"),
                                          (("left_shin", "left_foot"), "left_knee")])
def test_massless_subtree_is_named(hydroid, links, joint):
    def fn(robot):
        for name in links:
            link = element(robot, "link", name)
            link.remove(link.find("inertial"))
    xml = edit(hydroid.urdf, fn)
    first = links[-1] if joint == "left_ankle" else links[0]
    with pytest.raises(SingularMassMatrixError, match=rf"^{joint}: its subtree \(links {first}"
                       r".*\) has no mass or no inertia about the joint axis, so the mass matrix "
                       r"is singular") as info:
        Biped.from_urdf_string(xml, BipedSpec.hydroid())
    assert info.value.joint == joint
    assert set(links) <= set(info.value.links)


def test_asymmetric_legs(hydroid):
    xml = edit(hydroid.urdf, lambda r: element(r, "link", "right_thigh").find(
        "inertial/mass").set("value", "5.5"))
    with pytest.raises(ModelStructureError,
                       match=r"^left_hip / right_hip: the legs' bodies differ"):
        Biped.from_urdf_string(xml, BipedSpec.hydroid())


def test_add_base_to_a_urdf_that_has_one():
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "urdf" / "hydroid_planar.urdf"
    with pytest.raises(ModelStructureError, match=r"base_x, base_z, base_pitch: already in the "
                       r"URDF\. The URDF already has a base\?"):
        Biped.from_urdf(path, added_spec())


def test_add_base_below_the_root(tmp_path, hydroid):
    path = write(tmp_path, strip_base_and_feet(hydroid.urdf, (0.0, 0.0, 0.0)))
    with pytest.raises(ModelStructureError, match=r"trunk: is not the root link of the URDF "
                       r"\(the root is 'pelvis'\)"):
        Biped.from_urdf(path, added_spec(add_base=PlanarBase(link="trunk", at=HIPS)))


@pytest.mark.parametrize("field_, value", [("heel", 0.0), ("toe", -0.1), ("height", float("nan"))])
def test_bad_foot_spec(field_, value):
    args = {"heel": 0.07, "toe": 0.14, "height": 0.07, field_: value}
    with pytest.raises(ParameterError, match=rf"^FootSpec\.{field_} = .* must be a finite number "
                       r"> 0"):
        FootSpec(**args)


@pytest.mark.parametrize("at", ["left_hip", (0.0, 1.0), ()])
def test_bad_planar_base(at):
    with pytest.raises(ParameterError, match=r"^PlanarBase\.at = .* is invalid"):
        PlanarBase(at=at)


# -- Talos ----------------------------------------------------------------------------------------

LEG = {"hip": 3, "knee": 4, "ankle": 5}


@pytest.fixture(scope="module")
def talos() -> Biped:
    return load_example("talos")


@pytest.fixture(scope="module")
def talos_xml() -> ET.Element:
    return ET.parse(talos_urdf()).getroot()


def urdf_joint(robot, name):
    joint = element(robot, "joint", name)
    xyz = np.array([float(x) for x in joint.find("origin").get("xyz").split()])
    return joint, xyz


def test_talos_mass_and_leg_lengths_against_the_urdf(talos, talos_xml):
    mass = sum(float(m.get("value")) for m in talos_xml.iter("mass"))
    _, knee = urdf_joint(talos_xml, "leg_left_4_joint")
    _, ankle = urdf_joint(talos_xml, "leg_left_5_joint")
    _, sole = urdf_joint(talos_xml, "leg_left_sole_fix_joint")
    print(f"Talos: mass {talos.total_mass:.6f} kg (URDF {mass:.6f}); thigh {talos.thigh_length} "
          f"m, shin {talos.shin_length} m, foot height {talos.foot.height} m")
    assert talos.total_mass == pytest.approx(mass, abs=1e-9)
    assert talos.thigh_length == pytest.approx(-knee[2], abs=1e-15)  # 0.38
    assert talos.shin_length == pytest.approx(-ankle[2], abs=1e-15)  # 0.325
    assert talos.foot.height == pytest.approx(-sole[2], abs=1e-15)  # 0.107
    assert knee[:2].tolist() == ankle[:2].tolist() == sole[:2].tolist() == [0.0, 0.0]
    for side in ("left", "right"):  # hips, knees and ankles aligned: x of the hip origin
        _, hip = urdf_joint(talos_xml, f"leg_{side}_1_joint")
        assert hip[0] == -0.02 and hip[2] == -0.27105


def test_talos_foot_is_the_contact_box(talos):
    box_urdf = example_robot_data_dir() / "talos_data" / "robots" / "talos_full_v2_box.urdf"
    foot = element(ET.parse(box_urdf).getroot(), "link", "leg_left_6_link")
    box = foot.find("collision")
    size = [float(x) for x in box.find("geometry/box").get("size").split()]
    centre = [float(x) for x in box.find("origin").get("xyz").split()]
    assert centre[0] == 0.0
    assert (talos.foot.heel, talos.foot.toe) == pytest.approx((size[0] / 2, size[0] / 2))
    assert TALOS_FOOT.height == pytest.approx(talos.foot.height)
    assert centre[2] - size[2] / 2 == pytest.approx(-0.11)  # box bottom 3 mm below the sole frame


def test_talos_limits_from_the_urdf(talos, talos_xml):
    for k, name in enumerate(talos.actuated_joint_names):
        limit = element(talos_xml, "joint", name).find("limit")
        effort, velocity = float(limit.get("effort")), float(limit.get("velocity"))
        assert talos.torque_limit[k] == effort
        assert talos.velocity_limit[k] == velocity
        assert talos.power_limit[k] == pytest.approx(effort * velocity / 4)
        assert talos.position_limit[k].tolist() == [float(limit.get("lower")),
                                                    float(limit.get("upper"))]
    assert sorted(talos.actuated_joint_names) == sorted(
        f"leg_{s}_{i}_joint" for s in ("left", "right") for i in (3, 4, 5))


def talos_3d_configuration(full, qp, hip_offset, reference):
    """Free-flyer configuration of the 3D Talos for a sagittal configuration ``qp``."""
    x, z, pitch = qp[:3]
    R = pin.utils.rotate("y", pitch)
    position = np.array([x, 0.0, z]) - R @ hip_offset  # base_link origin
    q = pin.neutral(full)
    q[:7] = pin.SE3ToXYZQUAT(pin.SE3(R, position))
    for name, value in reference.items():
        q[full.joints[full.getJointId(name)].idx_q] = value
    for k, name in enumerate(["leg_left_3_joint", "leg_left_4_joint", "leg_left_5_joint",
                              "leg_right_3_joint", "leg_right_4_joint", "leg_right_5_joint"]):
        q[full.joints[full.getJointId(name)].idx_q] = qp[3 + k]
    return q


def test_talos_sagittal_is_the_3d_robot_with_joints_locked(talos, talos_xml, rng):
    full = pin.buildModelFromUrdf(str(talos_urdf()), pin.JointModelFreeFlyer())
    data_3d, data = full.createData(), talos.model.createData()
    _, hip = urdf_joint(talos_xml, "leg_left_1_joint")
    hip_offset = np.array([hip[0], 0.0, hip[2]])  # the base turns about the hips' mid-point
    reference = talos_reference()
    assert talos.coordinate_names[3:] == ["leg_left_3_joint", "leg_left_4_joint",
                                          "leg_left_5_joint", "leg_right_3_joint",
                                          "leg_right_4_joint", "leg_right_5_joint"]
    h = 1e-6
    err_M = err_g = err_c = 0.0
    for _ in range(5):
        qp = rng.uniform(-1.0, 1.0, 9)
        q3 = talos_3d_configuration(full, qp, hip_offset, reference)
        J = np.column_stack([
            pin.difference(full, talos_3d_configuration(full, qp - h * e, hip_offset, reference),
                           talos_3d_configuration(full, qp + h * e, hip_offset, reference))
            / (2 * h) for e in np.eye(9)])
        M3 = pin.crba(full, data_3d, q3)
        M3 = np.triu(M3) + np.triu(M3, 1).T
        M = pin.crba(talos.model, data, qp)
        M = np.triu(M) + np.triu(M, 1).T
        err_M = max(err_M, np.abs(M - J.T @ M3 @ J).max())
        g3 = pin.computeGeneralizedGravity(full, data_3d, q3)
        err_g = max(err_g, np.abs(pin.computeGeneralizedGravity(talos.model, data, qp)
                                  - J.T @ g3).max())
        err_c = max(err_c, np.abs(pin.centerOfMass(talos.model, data, qp)
                                  - pin.centerOfMass(full, data_3d, q3)).max())
    print(f"Talos sagittal vs 3D: M {err_M:.1e} kg(.m^2), gravity {err_g:.1e} N(.m), "
          f"CoM {err_c:.1e} m")
    assert err_M < 1e-7  # finite-difference J, h = 1e-6
    assert err_g < 1e-6
    assert err_c < 1e-12


@pytest.mark.slow
def test_talos_planar_urdf_rebuilds_the_same_robot(talos, rng):
    # What a saved solution does (bipedopt.solution): JSON meta -> from_urdf_string.
    from bipedopt.solution import _robot_from_meta, _robot_meta

    meta = json.loads(json.dumps(_robot_meta(talos)))
    again = _robot_from_meta(meta)
    err_tau, err_frame = dynamics_error(talos, again, rng)
    scale = max(np.abs(pin.rnea(talos.model, talos.model.createData(), q, v, a)).max()
                for q, v, a in random_states(np.random.default_rng(1), 9, 5))
    print(f"Talos URDF round trip: rnea {err_tau:.1e} (of {scale:.0f}), frames {err_frame:.1e}")
    assert err_tau < TOL * scale and err_frame < TOL
    np.testing.assert_array_equal(again.power_limit, talos.power_limit)
    assert dataclasses.astuple(again.foot) == pytest.approx(dataclasses.astuple(talos.foot),
                                                            abs=1e-15)
    assert again.visual_model is not None
    assert again.visual_model.ngeoms == talos.visual_model.ngeoms > 40


@pytest.mark.slow
def test_talos_nlp_builds_with_a_finite_guess(talos):
    from bipedopt.optimize.guess import initial_guess
    from bipedopt.optimize.problem import build_problem

    pr = build_problem("flat-foot", robot=talos)
    x = initial_guess(pr, 0.5)
    g = np.asarray(pr.functions["g"](x, [0.5, 1.0])).ravel()
    assert np.isfinite(x).all() and np.isfinite(g).all()


def test_sagittal_keeping_a_roll_joint_fails():
    keep = ["leg_left_2_joint", "leg_left_3_joint"]
    with pytest.raises(LegChainError, match=r"^leg_left_2_joint: rotates about "
                       r"\[1\.0, 0\.0, 0\.0\] in the reference posture, not about the y "
                       r"\(pitch\) axis"):
        sagittal(talos_urdf(), keep, visuals=False)


def test_sagittal_locked_yaw_tilts_the_hip_axis():
    with pytest.raises(LegChainError, match=r"^leg_left_3_joint: rotates about "
                       r"\[-0\.2955, 0\.9553, 0\.0\]"):
        sagittal(talos_urdf(), ["leg_left_3_joint"], {"leg_left_1_joint": 0.3}, visuals=False)


def test_sagittal_bad_names(tmp_path):
    with pytest.raises(JointNotFoundError, match=r"'leg_left_3_jiont'.*Did you mean "
                       r"'leg_left_3_joint'"):
        sagittal(talos_urdf(), ["leg_left_3_jiont"])
    with pytest.raises(ParameterError, match=r"^reference = \['leg_left_3_joint'\] is invalid: "
                       r"it must be angles of locked joints only"):
        sagittal(talos_urdf(), ["leg_left_3_joint"], {"leg_left_3_joint": 0.1})
    with pytest.raises(URDFError, match=r"nothing\.urdf.*no such file"):
        sagittal(tmp_path / "nothing.urdf", [])


def test_talos_unreduced_is_rejected(talos):
    spec = dataclasses.replace(talos.spec, add_base=PlanarBase(
        at=("leg_left_3_joint", "leg_right_3_joint")))
    with pytest.raises(ModelStructureError, match=r"has nq=35, nv=35; a planar biped has 9.*"
                       r"bipedopt\.robot\.sagittal"):
        Biped.from_urdf(talos_urdf(), spec, package_dirs=["/nonexistent"])


def test_unknown_example():
    with pytest.raises(ChoiceError, match=r"unknown example robot 'talso'.*Did you mean 'talos'"):
        load_example("talso")


@pytest.mark.slow
def test_saved_talos_gait_reloads_and_passes_verify():
    """docs/data/talos_flat_foot_0.5.npz (examples/05_talos.py) re-certified from scratch."""
    from pathlib import Path

    from bipedopt import load_solution, verify

    path = Path(__file__).resolve().parent.parent / "docs/data/talos_flat_foot_0.5.npz"
    sol = load_solution(path)
    assert sol.robot.name == "talos_sagittal" and sol.status == "optimal"
    assert sol.robot.total_mass == pytest.approx(90.272192, abs=1e-6)
    report = verify(sol, n=1000)
    assert report.passed, str(report)


@pytest.mark.slow
def test_talos_example_full_run_gives_a_certified_flat_foot_gait(tmp_path):
    """``python examples/05_talos.py`` (full form): optimal flat-foot at 0.5 m/s, verified."""
    import subprocess
    import sys
    from pathlib import Path

    from bipedopt import load_solution, verify

    script = Path(__file__).resolve().parent.parent / "examples" / "05_talos.py"
    result = subprocess.run([sys.executable, str(script), "--out", "talos.npz", "--html",
                             "talos.html"], cwd=tmp_path, capture_output=True, text=True,
                            timeout=900, check=False)
    assert result.returncode == 0, result.stderr[-2000:]
    sol = load_solution(tmp_path / "talos.npz")
    print(sol, sol.stats["stages"])
    assert (sol.gait, sol.speed, sol.status) == ("flat-foot", 0.5, "optimal"), sol.message
    assert sol.robot.name == "talos_sagittal"
    report = verify(sol)
    assert report.passed, str(report)
    assert (tmp_path / "talos.html").is_file()
