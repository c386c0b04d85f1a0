"""Ready-made bipeds from other robots: ``load_example("talos")``.

Talos (PAL Robotics, from the ``example-robot-data`` package) reduced to its sagittal
plane by :func:`bipedopt.robot.sagittal.sagittal`:

- **kept** per leg: hip pitch ``leg_*_3_joint``, knee ``leg_*_4_joint``, ankle pitch
  ``leg_*_5_joint``; the planar base turns about the mid-point of the two hip pitch
  joints (0.27105 m below and 0.02 m behind ``base_link``'s origin).
- **locked**: hip yaw/roll (``leg_*_1``, ``leg_*_2``) and ankle roll (``leg_*_6``) at 0,
  so the legs hang straight down with flat feet; the torso (``torso_1``, ``torso_2``)
  at 0, upright; arms, grippers and head at the ``half_sitting`` posture of
  ``talos.srdf`` (elbows bent). The 9-DoF model has nq = nv = 9; the arms' masses
  are merged into the trunk.
- **feet**: the sole frames ``left_sole_link`` / ``right_sole_link`` of the URDF (0.107 m
  below the ankle); heel and toe frames are added 0.105 m behind and ahead of the
  sole point: the foot contact box of ``talos_full_v2_box.urdf`` is 0.21 x 0.13 x 0.02 m
  centred under the ankle (the visual mesh spans -0.116 .. +0.105 m).
- **limits**: torque and velocity from the URDF ``<limit>`` tags (hip pitch and ankle
  pitch 160 N.m, 5.8 rad/s; knee 300 N.m, 7 rad/s). Talos has no published power
  limits: we *assume* P_max = torque limit x velocity limit / 4 (232 W hip and ankle,
  525 W knee), the peak power of a motor with a linear torque-speed line.
- friction 0.7 (as the paper).
"""

from __future__ import annotations

import sys
import xml.etree.ElementTree as ET
from pathlib import Path

from bipedopt.exceptions import ChoiceError, URDFError
from bipedopt.robot.biped import Biped, BipedSpec, FootSpec, LegSpec
from bipedopt.robot.sagittal import PlanarBase, sagittal

EXAMPLES = ("talos",)

TALOS_FOOT = FootSpec(heel=0.105, toe=0.105, height=0.107)  # [m], see the module docstring
POWER_FRACTION = 0.25  # assumed P_max / (torque limit x velocity limit)


def example_robot_data_dir() -> Path:
    """The ``robots`` folder of the installed ``example-robot-data`` (cmeel) package.

    Raises:
        URDFError: the package is not installed.
    """
    prefixes = [Path(sys.prefix)]
    for p in map(Path, sys.path):
        if p.name == "site-packages":
            prefixes.append(p)
    for base in prefixes:
        for share in [*base.glob("lib/python3*/site-packages/cmeel.prefix/share"),
                      base / "cmeel.prefix" / "share"]:
            robots = share / "example-robot-data" / "robots"
            if robots.is_dir():
                return robots
    raise URDFError("example-robot-data", "the package is not installed (pip install "
                    "example-robot-data)")


def talos_urdf() -> Path:
    """Path of ``talos_reduced.urdf`` (Talos without finger joints)."""
    return example_robot_data_dir() / "talos_data" / "robots" / "talos_reduced.urdf"


def _srdf_posture(path: Path, state: str) -> dict[str, float]:
    root = ET.parse(path).getroot()
    for group in root.iter("group_state"):
        if group.get("name") == state:
            out = {}
            for joint in group.iter("joint"):
                values = joint.get("value", "").split()
                if len(values) == 1:
                    out[joint.get("name")] = float(values[0])
            return out
    raise URDFError(str(path), f"no group_state {state!r}")


def talos_reference() -> dict[str, float]:
    """Locked-joint posture of the sagittal Talos: SRDF half_sitting arms and head, rest 0."""
    srdf = example_robot_data_dir() / "talos_data" / "srdf" / "talos.srdf"
    posture = _srdf_posture(srdf, "half_sitting")
    return {name: value for name, value in posture.items()
            if name.startswith(("arm_", "gripper_", "head_"))}


def talos_spec(torque: dict[str, float], velocity: dict[str, float]) -> BipedSpec:
    """The :class:`BipedSpec` of the sagittal Talos, power limits from the given limits."""
    legs = {side: LegSpec(hip=f"leg_{side}_3_joint", knee=f"leg_{side}_4_joint",
                          ankle=f"leg_{side}_5_joint", heel=f"{side}_heel", toe=f"{side}_toe",
                          sole=f"{side}_sole_link") for side in ("left", "right")}
    power = {name: POWER_FRACTION * torque[name] * velocity[name] for name in torque}
    return BipedSpec(left=legs["left"], right=legs["right"], friction=0.7, power_limits=power,
                     foot=TALOS_FOOT)


def talos() -> Biped:
    """Talos reduced to its sagittal plane (see the module docstring)."""
    path = talos_urdf()
    keep = [f"leg_{side}_{k}_joint" for side in ("left", "right") for k in (3, 4, 5)]
    robots = example_robot_data_dir()
    reduced = sagittal(path, keep, talos_reference(), [robots.parent.parent, robots],
                       base=PlanarBase(at=("leg_left_3_joint", "leg_right_3_joint")))
    model = reduced.model
    torque = {n: float(model.effortLimit[model.joints[model.getJointId(n)].idx_v]) for n in keep}
    velocity = {n: float(model.velocityLimit[model.joints[model.getJointId(n)].idx_v])
                for n in keep}
    return Biped(model, talos_spec(torque, velocity), reduced.visual_model, name="talos_sagittal")


def load_example(name: str) -> Biped:
    """A ready :class:`~bipedopt.robot.biped.Biped` of another robot.

    Args:
        name: one of :data:`EXAMPLES` (``"talos"``).

    Raises:
        ChoiceError: unknown name.
        URDFError: example-robot-data is not installed.
    """
    if name == "talos":
        robot = talos()
        robot.example = "talos"  # saved solutions reload it from example-robot-data
        return robot
    raise ChoiceError("example robot", name, EXAMPLES)
