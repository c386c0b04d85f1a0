"""The Hydroid planar biped of Hobon et al. (2021): Table I and Table IV as a URDF.

The URDF is generated from :class:`HydroidParameters`; the default file is
checked in as ``urdf/hydroid_planar.urdf`` (a test regenerates and compares it).

Structure (x forward, z up, every joint about +y)::

    world -base_x (prismatic x)-> base_x_link -base_z (prismatic z)-> base_z_link
          -base_pitch (revolute y)-> trunk            (trunk frame at the hip)
    trunk -left_hip-> left_thigh -left_knee-> left_shin -left_ankle-> left_foot
          (same for right_)
    <side>_foot carries fixed frames <side>_heel, <side>_toe, <side>_sole.

The base is three separate joints, not a ``JointModelComposite``, because
Pinocchio's derivatives of composite joints are wrong (see docs/model.md).
The legs are offset laterally by ``hip_half_width`` for display only: the
planar (x-z) dynamics do not depend on it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path


@dataclass(frozen=True)
class JointLimits:
    """Actuator limits of one joint (Table IV).

    Attributes:
        torque: maximum |torque| [N.m].
        velocity: maximum |relative joint speed| [rad/s].
        power: maximum |torque * joint speed| [W].
    """

    torque: float
    velocity: float
    power: float


@dataclass(frozen=True)
class HydroidParameters:
    """Physical parameters of the planar Hydroid (Table I) and its actuator limits (Table IV).

    Lengths in [m], masses in [kg], moments of inertia about the link's centre of mass
    and about the pitch axis in [kg.m^2].

    Attributes:
        foot_mass: m_f.
        foot_length: L_f, heel to toe.
        foot_heel: l_f, heel to the projection of the ankle on the sole.
        foot_height: H_f, ankle to sole.
        foot_inertia: foot moment of inertia.
        foot_com_forward: s_fx, foot CoM forward of the ankle.
        foot_com_down: s_fy, foot CoM below the ankle.
        shin_mass, shin_length, shin_inertia, shin_com: shin (l1, s1 below the knee).
        thigh_mass, thigh_length, thigh_inertia, thigh_com: thigh (l2, s2 below the hip).
        trunk_mass, trunk_length, trunk_inertia, trunk_com: trunk (l_t, s5 above the hip).
        hip, knee, ankle: Table IV limits.
        friction: Coulomb friction coefficient mu_f of the ground.
        hip_half_width: lateral offset of each hip, for display only.
    """

    foot_mass: float = 0.7
    foot_length: float = 0.21
    foot_heel: float = 0.07
    foot_height: float = 0.07
    foot_inertia: float = 0.002
    foot_com_forward: float = 0.01
    foot_com_down: float = 0.03
    shin_mass: float = 2.2
    shin_length: float = 0.4
    shin_inertia: float = 0.03
    shin_com: float = 0.17
    thigh_mass: float = 5.0
    thigh_length: float = 0.4
    thigh_inertia: float = 0.07
    thigh_com: float = 0.17
    trunk_mass: float = 29.0
    trunk_length: float = 0.4
    trunk_inertia: float = 0.8
    trunk_com: float = 0.2
    hip: JointLimits = field(default_factory=lambda: JointLimits(30.0, 6.0, 180.0))
    knee: JointLimits = field(default_factory=lambda: JointLimits(10.0, 10.0, 100.0))
    ankle: JointLimits = field(default_factory=lambda: JointLimits(20.0, 20.0, 300.0))
    friction: float = 0.7
    hip_half_width: float = 0.08

    @property
    def total_mass(self) -> float:
        """Total mass [kg]: trunk plus two legs."""
        return self.trunk_mass + 2 * (self.thigh_mass + self.shin_mass + self.foot_mass)

    def replace(self, **changes) -> HydroidParameters:
        """Return a copy with some fields changed (e.g. longer legs)."""
        return dataclasses.replace(self, **changes)


_COLOURS = {
    "left": ("left_blue", "0.20 0.40 0.85 1"),
    "right": ("right_red", "0.85 0.25 0.20 1"),
    "trunk": ("trunk_grey", "0.55 0.55 0.55 1"),
}


def _f(x: float) -> str:
    """Format a float for the URDF (shortest repr that round-trips)."""
    return repr(float(x))


def _inertial(mass: float, com: tuple[float, float, float], iyy: float) -> str:
    # Only Iyy matters for the planar dynamics; Ixx = Izz = Iyy keeps the 3D tensor valid.
    x, y, z = com
    i = _f(iyy)
    return (
        "    <inertial>\n"
        f'      <origin xyz="{_f(x)} {_f(y)} {_f(z)}" rpy="0 0 0"/>\n'
        f'      <mass value="{_f(mass)}"/>\n'
        f'      <inertia ixx="{i}" ixy="0" ixz="0" iyy="{i}" iyz="0" izz="{i}"/>\n'
        "    </inertial>\n"
    )


def _visual(geometry: str, xyz: tuple[float, float, float], colour: str) -> str:
    name, _ = _COLOURS[colour]
    x, y, z = xyz
    return (
        "    <visual>\n"
        f'      <origin xyz="{_f(x)} {_f(y)} {_f(z)}" rpy="0 0 0"/>\n'
        f"      <geometry>{geometry}</geometry>\n"
        f'      <material name="{name}"/>\n'
        "    </visual>\n"
    )


def _joint(name, kind, parent, child, xyz=(0.0, 0.0, 0.0), axis=None, limits=None) -> str:
    x, y, z = xyz
    s = f'  <joint name="{name}" type="{kind}">\n'
    s += f'    <parent link="{parent}"/>\n    <child link="{child}"/>\n'
    s += f'    <origin xyz="{_f(x)} {_f(y)} {_f(z)}" rpy="0 0 0"/>\n'
    if axis is not None:
        s += f'    <axis xyz="{axis}"/>\n'
    if limits is not None:
        lower, upper, effort, velocity = limits
        s += (
            f'    <limit lower="{_f(lower)}" upper="{_f(upper)}" '
            f'effort="{_f(effort)}" velocity="{_f(velocity)}"/>\n'
        )
    s += "  </joint>\n"
    return s


def hydroid_urdf(params: HydroidParameters | None = None, *, name: str = "hydroid_planar") -> str:
    """Return the URDF text of the planar Hydroid (or of a variant of it).

    Args:
        params: physical parameters; defaults to Table I / Table IV. Other values give
            other planar bipeds of the same structure, e.g. longer legs and feet:
            ``HydroidParameters(thigh_length=0.45, shin_length=0.42, foot_length=0.24)``.
        name: the robot name in the URDF.

    Returns:
        The URDF document as a string.
    """
    p = params or HydroidParameters()
    big = 1000.0  # [m] or [N] -- the planar base is not limited
    out = ['<?xml version="1.0"?>\n', f'<robot name="{name}">\n']
    out.append("  <!-- Generated by bipedopt.robot.hydroid from Table I and Table IV of\n")
    out.append("       Hobon et al. (2021). Do not edit: regenerate with\n")
    out.append("       python -m bipedopt.robot.hydroid urdf/hydroid_planar.urdf -->\n")
    for name, rgba in _COLOURS.values():
        out.append(f'  <material name="{name}"><color rgba="{rgba}"/></material>\n')
    out.append('  <link name="world"/>\n  <link name="base_x_link"/>\n'
               '  <link name="base_z_link"/>\n')
    out.append(_joint("base_x", "prismatic", "world", "base_x_link", axis="1 0 0",
                      limits=(-big, big, big, big)))
    out.append(_joint("base_z", "prismatic", "base_x_link", "base_z_link", axis="0 0 1",
                      limits=(-big, big, big, big)))
    out.append(_joint("base_pitch", "revolute", "base_z_link", "trunk", axis="0 1 0",
                      limits=(-3.2, 3.2, big, big)))
    # Trunk: frame at the hip, CoM s5 above it.
    out.append('  <link name="trunk">\n')
    out.append(_inertial(p.trunk_mass, (0.0, 0.0, p.trunk_com), p.trunk_inertia))
    out.append(_visual(f'<box size="0.12 {_f(2 * p.hip_half_width + 0.06)} {_f(p.trunk_length)}"/>',
                       (0.0, 0.0, p.trunk_length / 2), "trunk"))
    out.append("  </link>\n")
    for side, sign in (("left", 1.0), ("right", -1.0)):
        w = sign * p.hip_half_width
        out.append(_joint(f"{side}_hip", "revolute", "trunk", f"{side}_thigh", (0.0, w, 0.0),
                          "0 1 0", (-2.0, 2.0, p.hip.torque, p.hip.velocity)))
        out.append(f'  <link name="{side}_thigh">\n')
        out.append(_inertial(p.thigh_mass, (0.0, 0.0, -p.thigh_com), p.thigh_inertia))
        out.append(_visual(f'<cylinder radius="0.035" length="{_f(p.thigh_length)}"/>',
                           (0.0, 0.0, -p.thigh_length / 2), side))
        out.append("  </link>\n")
        # Knee: positive = flexion (shin rotates backward); counter-flexion is forbidden.
        out.append(_joint(f"{side}_knee", "revolute", f"{side}_thigh", f"{side}_shin",
                          (0.0, 0.0, -p.thigh_length), "0 1 0",
                          (0.0, 2.6, p.knee.torque, p.knee.velocity)))
        out.append(f'  <link name="{side}_shin">\n')
        out.append(_inertial(p.shin_mass, (0.0, 0.0, -p.shin_com), p.shin_inertia))
        out.append(_visual(f'<cylinder radius="0.03" length="{_f(p.shin_length)}"/>',
                           (0.0, 0.0, -p.shin_length / 2), side))
        out.append("  </link>\n")
        out.append(_joint(f"{side}_ankle", "revolute", f"{side}_shin", f"{side}_foot",
                          (0.0, 0.0, -p.shin_length), "0 1 0",
                          (-1.6, 1.6, p.ankle.torque, p.ankle.velocity)))
        toe = p.foot_length - p.foot_heel
        out.append(f'  <link name="{side}_foot">\n')
        out.append(_inertial(p.foot_mass, (p.foot_com_forward, 0.0, -p.foot_com_down),
                             p.foot_inertia))
        out.append(_visual(f'<box size="{_f(p.foot_length)} 0.08 {_f(p.foot_height / 2)}"/>',
                           (toe - p.foot_length / 2, 0.0, -0.75 * p.foot_height), side))
        out.append("  </link>\n")
        for point, x in (("heel", -p.foot_heel), ("toe", toe), ("sole", 0.0)):
            out.append(f'  <link name="{side}_{point}"/>\n')
            out.append(_joint(f"{side}_{point}_joint", "fixed", f"{side}_foot",
                              f"{side}_{point}", (x, 0.0, -p.foot_height)))
    out.append("</robot>\n")
    return "".join(out)


def write_hydroid_urdf(path: str | Path, params: HydroidParameters | None = None, *,
                       name: str = "hydroid_planar") -> Path:
    """Write the planar Hydroid URDF (see :func:`hydroid_urdf`) to ``path`` and return the path."""
    path = Path(path)
    path.write_text(hydroid_urdf(params, name=name))
    return path


if __name__ == "__main__":  # pragma: no cover - regeneration helper
    import sys

    target = sys.argv[1] if len(sys.argv) > 1 else "urdf/hydroid_planar.urdf"
    print(write_hydroid_urdf(target))
