"""Reduce a 3D robot to its sagittal (x-z) plane, and write planar models back as URDF.

:func:`sagittal` takes a 3D humanoid's URDF, gives it a planar base (three separate
one-DoF joints: prismatic x, prismatic z, revolute pitch -- not a
``JointModelComposite``, whose derivatives are wrong in Pinocchio, see
docs/model.md), keeps the named pitch joints and locks every other joint at a
reference posture with ``pinocchio.buildReducedModel``, which also reduces the
visual meshes. The masses and inertias of the locked links are merged into the
kept bodies, so the reduced model's dynamics are those of the 3D robot with those
joints rigid.

:func:`model_to_urdf` writes a model of one-DoF joints (such as a reduced one) as a
URDF whose Pinocchio model has the same dynamics and frames; it is what a saved
solution stores to rebuild its robot.

Conventions (docs/robots.md): x forward, z up, pitch about +y; the planar base moves
the *base link* in x and z and turns it about y, about the point ``PlanarBase.at``
(for a biped: the hip, the paper's (x, y)).
"""

from __future__ import annotations

import math
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from bipedopt.exceptions import (
    JointNotFoundError,
    LegChainError,
    ModelStructureError,
    ParameterError,
    URDFError,
)

BASE_JOINTS = ("base_x", "base_z", "base_pitch")
_BIG = 1000.0  # [m], [N], [rad/s]: limits of the added base joints (never active)


@dataclass(frozen=True)
class PlanarBase:
    """Where to add a planar base (prismatic x, prismatic z, revolute pitch) to a URDF.

    Attributes:
        link: the link the base carries; it must be the root of the URDF tree.
            ``None``: the URDF's root link.
        at: the point the base turns about, in ``link``'s frame: either its
            coordinates ``(x, y, z)`` [m] or the names of joints whose mean position
            in the reference (or zero) posture is used, e.g. the two hip pitch joints.
            ``None``: the link's origin.
    """

    link: str | None = None
    at: tuple[float, float, float] | tuple[str, ...] | None = None

    def __post_init__(self):
        at = self.at
        if at is None:
            return
        if isinstance(at, str) or not isinstance(at, Sequence) or len(at) == 0:
            raise ParameterError("PlanarBase.at", at, "None, (x, y, z) or a tuple of joint names")
        if all(isinstance(a, str) for a in at):
            object.__setattr__(self, "at", tuple(at))
            return
        if len(at) != 3 or not all(isinstance(a, int | float) and math.isfinite(a) for a in at):
            raise ParameterError("PlanarBase.at", at, "None, (x, y, z) [m] or a tuple of joint "
                                 "names")
        object.__setattr__(self, "at", tuple(float(a) for a in at))


@dataclass
class SagittalModel:
    """A 3D robot reduced to its sagittal plane (see :func:`sagittal`).

    Attributes:
        model: the reduced Pinocchio model (planar base + kept joints).
        visual_model: its reduced visual geometry (None if the meshes were not found).
        source: the 3D URDF file.
        kept: the kept joints (besides the base).
        locked: every locked joint and its angle [rad] (or position [m]).
        base_origin: where the base turns, in the base link's frame [m].
        base_link: the link carried by the base.
    """

    model: pin.Model
    visual_model: pin.GeometryModel | None
    source: Path
    kept: tuple[str, ...]
    locked: dict[str, float] = field(default_factory=dict)
    base_origin: np.ndarray = field(default_factory=lambda: np.zeros(3))
    base_link: str = ""

    @property
    def mass(self) -> float:
        """Total mass [kg] (every link of the 3D robot)."""
        return float(sum(inertia.mass for inertia in self.model.inertias))

    def urdf(self) -> str:
        """The reduced model as a planar URDF (:func:`model_to_urdf`)."""
        return model_to_urdf(self.model, self.visual_model)


# -- URDF text helpers -----------------------------------------------------------------------


def _parse(xml: str, source: str = "<string>") -> ET.Element:
    try:
        root = ET.fromstring(xml)
    except ET.ParseError as err:
        raise URDFError(source, str(err)) from err
    if root.tag != "robot":
        raise URDFError(source, f"the root element is <{root.tag}>, not <robot>")
    return root


def root_link(xml: str, source: str = "<string>") -> str:
    """Name of the root link of a URDF tree (the link that is no joint's child).

    Raises:
        URDFError: the text does not parse or has no single root.
    """
    robot = _parse(xml, source)
    links = [link.get("name") for link in robot.findall("link")]
    children = {j.find("child").get("link") for j in robot.findall("joint")
                if j.find("child") is not None}
    roots = [name for name in links if name not in children]
    if len(roots) != 1:
        raise URDFError(source, f"expected one root link, found {roots}")
    return roots[0]


def _fmt(x: float) -> str:
    return repr(float(x))


def _xyz(v) -> str:
    return " ".join(_fmt(x) for x in v)


def _sub(parent: ET.Element, tag: str, **attrib) -> ET.Element:
    return ET.SubElement(parent, tag, {k: str(v) for k, v in attrib.items()})


def _add_joint_element(robot, name, kind, parent, child, xyz=(0.0, 0.0, 0.0), rpy=(0.0, 0.0, 0.0),
                       axis=None, limit=None) -> None:
    joint = _sub(robot, "joint", name=name, type=kind)
    _sub(joint, "parent", link=parent)
    _sub(joint, "child", link=child)
    _sub(joint, "origin", xyz=_xyz(xyz), rpy=_xyz(rpy))
    if axis is not None:
        _sub(joint, "axis", xyz=_xyz(axis))
    if limit is not None:
        lower, upper, effort, velocity = limit
        _sub(joint, "limit", lower=_fmt(lower), upper=_fmt(upper), effort=_fmt(effort),
             velocity=_fmt(velocity))


def _tostring(robot: ET.Element) -> str:
    ET.indent(robot, space="  ")
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode") + "\n"


def add_planar_base(xml: str, link: str | None = None, origin=(0.0, 0.0, 0.0),
                    joints: Sequence[str] = BASE_JOINTS, *, source: str = "<string>") -> str:
    """Return ``xml`` with a planar base ``world -x-> -z-> -pitch-> link`` added.

    Args:
        xml: URDF text.
        link: the root link to carry (default: the URDF's root).
        origin: the point the base turns about, in ``link``'s frame [m].
        joints: names of the prismatic x, prismatic z and revolute pitch joints.
        source: file name for error messages.

    Raises:
        URDFError: the text does not parse.
        ModelStructureError: ``link`` is not the root link, or a name is taken.
    """
    robot = _parse(xml, source)
    root = root_link(xml, source)
    link = link or root
    if link != root:
        raise ModelStructureError(
            link, f"is not the root link of the URDF (the root is {root!r})",
            "A planar base can only carry the root link: use PlanarBase(link=None).")
    names = {e.get("name") for e in robot.findall("link")} | \
        {e.get("name") for e in robot.findall("joint")}
    joints = tuple(joints)
    taken = [n for n in joints if n in names]
    if taken:
        raise ModelStructureError(
            ", ".join(taken), "already in the URDF",
            "The URDF already has a base? Then drop BipedSpec(add_base=...) and name its "
            "joints in BipedSpec(base=...); else choose other base joint names.")
    world = next(w for w in ("world", "planar_world", "planar_base_world") if w not in names)
    lx, lz, lp = (f"{n}_link" for n in joints)
    for name in (world, lx, lz, lp):
        if name in names:
            raise ModelStructureError(name, "already in the URDF",
                                      "Choose other base joint names (BipedSpec.base).")
        _sub(robot, "link", name=name)
    x, z, pitch = joints
    _add_joint_element(robot, x, "prismatic", world, lx, axis=(1, 0, 0),
                       limit=(-_BIG, _BIG, _BIG, _BIG))
    _add_joint_element(robot, z, "prismatic", lx, lz, axis=(0, 0, 1),
                       limit=(-_BIG, _BIG, _BIG, _BIG))
    _add_joint_element(robot, pitch, "revolute", lz, lp, axis=(0, 1, 0),
                       limit=(-2 * math.pi, 2 * math.pi, _BIG, _BIG))
    _add_joint_element(robot, f"{pitch}_to_{link}", "fixed", lp, link,
                       xyz=-np.asarray(origin, dtype=float))
    return _tostring(robot)


def add_fixed_frames(xml: str, frames: Mapping[str, tuple[str, tuple[float, float, float]]],
                     *, source: str = "<string>") -> str:
    """Return ``xml`` with massless links ``name`` fixed to ``joint``'s child link.

    Args:
        xml: URDF text.
        frames: ``{frame name: (joint name, (x, y, z) in the joint frame [m])}``.
        source: file name for error messages.

    Raises:
        JointNotFoundError: a joint is not in the URDF.
    """
    robot = _parse(xml, source)
    by_name = {j.get("name"): j for j in robot.findall("joint")}
    for name, (joint, xyz) in frames.items():
        if joint not in by_name:
            raise JointNotFoundError(joint, list(by_name))
        child = by_name[joint].find("child").get("link")
        _sub(robot, "link", name=name)
        _add_joint_element(robot, f"{name}_frame_joint", "fixed", child, name, xyz=xyz)
    return _tostring(robot)


def default_package_dirs(urdf_path: str | Path) -> list[str]:
    """Directories searched for ``package://`` meshes: the URDF's folder and its ancestors."""
    path = Path(urdf_path).resolve()
    return [str(p) for p in path.parents]


# -- configurations --------------------------------------------------------------------------


def configuration(model: pin.Model, values: Mapping[str, float] | None) -> np.ndarray:
    """The neutral configuration of ``model`` with some one-DoF joints set by name.

    Unbounded revolute joints (nq = 2) take an angle and store (cos, sin).

    Raises:
        JointNotFoundError: a name is not a joint of ``model``.
        ParameterError: a value is not finite, or the joint has more than one DoF.
    """
    q = pin.neutral(model)
    for name, value in (values or {}).items():
        if not model.existJointName(name):
            raise JointNotFoundError(name, list(model.names)[1:])
        joint = model.joints[model.getJointId(name)]
        if not (isinstance(value, int | float) and math.isfinite(value)):
            raise ParameterError(f"reference[{name!r}]", value, "a finite angle [rad]")
        if joint.nq == 1:
            q[joint.idx_q] = value
        elif joint.nq == 2 and joint.nv == 1:
            q[joint.idx_q:joint.idx_q + 2] = math.cos(value), math.sin(value)
        else:
            raise ParameterError(f"reference[{name!r}]", value,
                                 f"for a one-DoF joint ({name} is a {joint.shortname()})")
    return q


def planar_base_origin(model: pin.Model, at, q: np.ndarray | None = None) -> np.ndarray:
    """The point ``PlanarBase.at`` in the root link's frame [m].

    Args:
        model: the fixed-base model (its world frame is the root link's).
        at: ``None`` (origin), ``(x, y, z)`` or joint names (their mean position).
        q: the posture for joint names (default: neutral).
    """
    if at is None:
        return np.zeros(3)
    if isinstance(at[0], str):
        data = model.createData()
        pin.forwardKinematics(model, data, pin.neutral(model) if q is None else q)
        points = []
        for name in at:
            if not model.existJointName(name):
                raise JointNotFoundError(name, list(model.names)[1:])
            points.append(data.oMi[model.getJointId(name)].translation)
        return np.mean(points, axis=0)
    return np.asarray(at, dtype=float)


# -- the reduction ---------------------------------------------------------------------------


def _world_axis(model: pin.Model, data: pin.Data, jid: int) -> np.ndarray | None:
    joint = model.joints[jid]
    short = joint.shortname()
    if short in ("JointModelRX", "JointModelRY", "JointModelRZ"):
        local = np.eye(3)["XYZ".index(short[-1])]
    elif short == "JointModelRevoluteUnaligned":
        local = np.asarray(joint.extract().axis, dtype=float).ravel()
    else:
        return None
    return data.oMi[jid].rotation @ local


def sagittal(urdf_path: str | Path, keep: Sequence[str], reference: Mapping[str, float] | None
             = None, package_dirs: Sequence[str | Path] | None = None, *,
             base: PlanarBase | None = None, base_joints: Sequence[str] = BASE_JOINTS,
             visuals: bool = True) -> SagittalModel:
    """Reduce a 3D robot to its sagittal plane.

    Adds a planar base (three separate joints ``base_joints``: prismatic x, prismatic z,
    revolute pitch) carrying the root link about ``base.at``, keeps the joints ``keep``
    and locks every other joint at ``reference`` with ``pinocchio.buildReducedModel``
    (which also reduces the visual model, keeping its meshes).

    Args:
        urdf_path: the 3D robot's URDF.
        keep: pitch joints to keep (for a biped: hip, knee, ankle per leg).
        reference: angles [rad] of locked joints by name; unnamed joints lock at 0. The
            posture must put the kept joints' axes along the world y axis.
        package_dirs: folders searched for ``package://`` meshes (default: the URDF's
            folder and its ancestors).
        base: where the base is (default: at the root link's origin).
        base_joints: names of the added base joints.
        visuals: load and reduce the visual meshes (a warning says when they are not
            found; ``visual_model`` is then None).

    Returns:
        The :class:`SagittalModel`.

    Raises:
        URDFError: the file does not exist or does not parse.
        JointNotFoundError: a name of ``keep``, ``reference`` or ``base.at`` is unknown.
        LegChainError: a kept joint does not rotate about the world y axis in the
            reference posture.
    """
    path = Path(urdf_path)
    xml, fixed = _read_urdf(path)
    keep, reference = _checked_keep(fixed, keep, reference)
    base = base or PlanarBase()
    origin = planar_base_origin(fixed, base.at, configuration(fixed, reference))
    planar_xml = add_planar_base(xml, base.link, origin, base_joints, source=str(path))
    model = pin.buildModelFromXML(planar_xml)
    visual = _visual_model(model, planar_xml, path, package_dirs) if visuals else None
    kept = set(keep) | set(base_joints)
    lock = [j for j in range(1, model.njoints) if model.names[j] not in kept]
    q_ref = configuration(model, reference)
    locked = _locked_values(model, lock, q_ref)
    if visual is not None:
        reduced, (visual,) = pin.buildReducedModel(model, [visual], lock, q_ref)
    else:
        reduced = pin.buildReducedModel(model, lock, q_ref)
    reduced.name = model.name
    _check_pitch_axes(reduced, keep)
    return SagittalModel(reduced, visual, path, keep, locked, origin,
                         base.link or root_link(xml, str(path)))


def read_urdf_text(path: Path) -> str:
    """The text of the URDF file ``path``.

    A URDF is XML, which is text: a file that is not UTF-8 is no URDF (a binary file,
    a mesh given by mistake), and saying so beats the decoder's byte offset.

    Raises:
        URDFError: the file does not exist, is a folder, cannot be read or is not text.
    """
    if not path.exists():
        raise URDFError(str(path), "no such file")
    if not path.is_file():
        raise URDFError(str(path), "not a file (a folder?)")
    try:
        return path.read_text(encoding="utf-8")
    except UnicodeDecodeError as err:
        raise URDFError(str(path), f"not a text file: byte {err.object[err.start]:#04x} at "
                        f"offset {err.start} is not UTF-8, and URDF is XML text") from err
    except OSError as err:
        raise URDFError(str(path), f"cannot be read ({err.strerror or err})") from err


def _read_urdf(path: Path) -> tuple[str, pin.Model]:
    """The URDF text of ``path`` and its fixed-base Pinocchio model.

    Raises:
        URDFError: the file does not exist, or Pinocchio cannot parse it.
    """
    xml = read_urdf_text(path)
    try:
        fixed = pin.buildModelFromXML(xml)
    except (ValueError, RuntimeError) as err:
        raise URDFError(str(path), str(err).splitlines()[0]) from err
    return xml, fixed


def _checked_keep(fixed: pin.Model, keep: Sequence[str], reference: Mapping[str, float] | None
                  ) -> tuple[tuple[str, ...], dict[str, float]]:
    """``keep`` as a tuple and ``reference`` as a dict, once every kept name is a joint.

    A kept joint is a coordinate of the reduced model, so it cannot also be locked at a
    reference angle.

    Raises:
        JointNotFoundError: a kept name is not a joint of ``fixed``.
        ParameterError: ``reference`` names a kept joint.
    """
    names = list(fixed.names)[1:]
    keep = tuple(keep)
    for name in keep:
        if name not in names:
            raise JointNotFoundError(name, names)
    reference = dict(reference or {})
    overlap = [n for n in keep if n in reference]
    if overlap:
        raise ParameterError("reference", overlap, "angles of locked joints only",
                             "Kept joints are coordinates, not locked: drop them from "
                             "reference.")
    return keep, reference


def _visual_model(model: pin.Model, planar_xml: str, path: Path,
                  package_dirs: Sequence[str | Path] | None) -> pin.GeometryModel | None:
    """The visual geometry of ``planar_xml``, or None (with a warning) if its meshes are missing.

    The warning points at the caller of :func:`sagittal` (``stacklevel=3``).
    """
    dirs = [str(d) for d in package_dirs] if package_dirs else default_package_dirs(path)
    try:
        return pin.buildGeomFromUrdfString(model, planar_xml, pin.GeometryType.VISUAL,
                                           package_dirs=dirs)
    except (ValueError, RuntimeError) as err:
        warnings.warn(f"{path}: visual meshes not loaded ({str(err).splitlines()[0]}); pass "
                      "package_dirs=[folder containing the package folder]", stacklevel=3)
    return None


def _locked_values(model: pin.Model, lock: Sequence[int], q_ref: np.ndarray) -> dict[str, float]:
    """The angle [rad] (or position [m]) of each locked joint in ``q_ref``, by name.

    A joint with nq = 2 is an unbounded revolute joint storing (cos, sin).
    """
    locked = {}
    for j in lock:
        joint = model.joints[j]
        if joint.nq == 1:
            locked[model.names[j]] = float(q_ref[joint.idx_q])
        elif joint.nq == 2:
            locked[model.names[j]] = math.atan2(q_ref[joint.idx_q + 1], q_ref[joint.idx_q])
    return locked


def _check_pitch_axes(reduced: pin.Model, keep: Sequence[str]) -> None:
    """Check that every kept joint is one-DoF revolute about the world y axis at q = neutral.

    The reduced model's neutral posture is the reference posture of the 3D robot, and the
    planar model is only the sagittal dynamics when every kept axis is along y there.

    Raises:
        LegChainError: a kept joint is not revolute, or its axis is not along y.
    """
    data = reduced.createData()
    pin.forwardKinematics(reduced, data, pin.neutral(reduced))
    for name in keep:
        jid = reduced.getJointId(name)
        axis = _world_axis(reduced, data, jid)
        if reduced.joints[jid].nq != 1 or axis is None:
            raise LegChainError("", name, f"is a {reduced.joints[jid].shortname()}, not a one-DoF "
                                "revolute joint", "Keep only pitch joints.")
        if not np.allclose(np.abs(axis), [0.0, 1.0, 0.0], atol=1e-9):
            raise LegChainError(
                "", name, f"rotates about {np.round(axis, 4).tolist()} in the reference "
                "posture, not about the y (pitch) axis",
                "Keep only pitch joints, and lock the others (yaw, roll) where the pitch axes "
                "are along y (usually 0).")


# -- writing a model as URDF -----------------------------------------------------------------


def _joint_urdf(joint: pin.JointModel, name: str) -> tuple[str, np.ndarray]:
    short = joint.shortname()
    if short in ("JointModelRX", "JointModelRY", "JointModelRZ"):
        return "revolute", np.eye(3)["XYZ".index(short[-1])]
    if short in ("JointModelPX", "JointModelPY", "JointModelPZ"):
        return "prismatic", np.eye(3)["XYZ".index(short[-1])]
    if short == "JointModelRevoluteUnaligned":
        return "revolute", np.asarray(joint.extract().axis, dtype=float).ravel()
    if short == "JointModelPrismaticUnaligned":
        return "prismatic", np.asarray(joint.extract().axis, dtype=float).ravel()
    raise ModelStructureError(name, f"joint type {short} cannot be written as a one-DoF URDF "
                              "joint", "Use one-DoF revolute or prismatic joints.")


def _origin(M: pin.SE3) -> dict:
    return {"xyz": M.translation, "rpy": pin.rpy.matrixToRpy(M.rotation)}


def _finite(x: float) -> float:
    return float(np.clip(x, -1e10, 1e10))


def _geometry_element(parent: ET.Element, g: pin.GeometryObject) -> bool:
    import coal

    shape = g.geometry
    geometry = ET.Element("geometry")
    if isinstance(shape, coal.Box):
        _sub(geometry, "box", size=_xyz(2 * np.asarray(shape.halfSide)))
    elif isinstance(shape, coal.Cylinder):
        _sub(geometry, "cylinder", radius=_fmt(shape.radius), length=_fmt(2 * shape.halfLength))
    elif isinstance(shape, coal.Sphere):
        _sub(geometry, "sphere", radius=_fmt(shape.radius))
    elif g.meshPath and Path(g.meshPath).is_file():
        _sub(geometry, "mesh", filename=str(Path(g.meshPath).resolve()), scale=_xyz(g.meshScale))
    else:
        return False
    parent.append(geometry)
    return True


def model_to_urdf(model: pin.Model, visual_model: pin.GeometryModel | None = None,
                  name: str | None = None) -> str:
    """Write a Pinocchio model of one-DoF joints as URDF text.

    Every body frame becomes a link, every joint frame a joint and every fixed-joint
    frame a fixed joint; operational frames become massless links on fixed joints. Each
    joint's (merged) inertia is put on its body, so Pinocchio's model of the text has
    the same dynamics and frame placements. Visual meshes are written with absolute
    paths, primitives (box, cylinder, sphere) as such.

    Args:
        model: the model (e.g. a :class:`SagittalModel`'s).
        visual_model: its visual geometry (optional).
        name: robot name (default: ``model.name``).

    Raises:
        ModelStructureError: a joint is not one-DoF revolute/prismatic.
    """
    writer = _URDFWriter(model, name)
    for i, frame in enumerate(model.frames):
        if i > 0:  # frame 0 is the universe
            writer.add_frame(i, frame)
    if visual_model is not None:
        writer.add_visuals(visual_model)
    return _tostring(writer.robot)


def _main_bodies(model: pin.Model) -> dict[int, int]:
    """For each joint, the index of its first body frame (where its body, and inertia, sit).

    Raises:
        ModelStructureError: the root (joint 0) has no body frame.
    """
    main_body: dict[int, int] = {}
    for i, f in enumerate(model.frames):
        if i == 0:
            continue
        if f.type == pin.FrameType.BODY and f.parentJoint not in main_body:
            main_body[f.parentJoint] = i
    if 0 not in main_body:
        raise ModelStructureError(model.name, "has no root body frame",
                                  "Build the model from a URDF.")
    return main_body


def _add_inertial(link: ET.Element, inertia: pin.Inertia) -> None:
    """Write ``inertia`` (expressed in the link frame) as the link's <inertial> element."""
    el = _sub(link, "inertial")
    _sub(el, "origin", xyz=_xyz(inertia.lever), rpy="0 0 0")
    _sub(el, "mass", value=_fmt(inertia.mass))
    I = inertia.inertia  # noqa: E741 -- about the CoM, in the link frame
    _sub(el, "inertia", ixx=_fmt(I[0, 0]), ixy=_fmt(I[0, 1]), ixz=_fmt(I[0, 2]),
         iyy=_fmt(I[1, 1]), iyz=_fmt(I[1, 2]), izz=_fmt(I[2, 2]))


class _URDFWriter:
    """Writes a model's frames, in their order, as URDF links and joints.

    Frames are visited in index order, so a frame's parent frame is written before it:
    ``link_of`` maps the frames already written as links to their link names.

    Attributes:
        model: the model written.
        robot: the <robot> element being filled.
        main_body: joint -> index of its body frame (:func:`_main_bodies`).
        link_of: frame index -> name of the URDF link it sits on.
        taken: names in use, for new link and joint names.
    """

    def __init__(self, model: pin.Model, name: str | None):
        self.model = model
        self.frames = model.frames
        self.robot = ET.Element("robot", name=name or model.name or "robot")
        self.taken = {f.name for f in self.frames} | set(model.names)
        self.main_body = _main_bodies(model)
        self.link_of: dict[int, str] = {}

    def body_placement(self, jid: int) -> pin.SE3:
        """Placement of joint ``jid``'s body frame in the joint frame."""
        return self.frames[self.main_body[jid]].placement

    def unique(self, base: str) -> str:
        """``base``, or ``base_1``, ``base_2``, ... if taken; the result is then taken."""
        out, k = base, 1
        while out in self.taken:
            out, k = f"{base}_{k}", k + 1
        self.taken.add(out)
        return out

    def add_frame(self, i: int, f: pin.Frame) -> None:
        """Write frame ``i`` by its type: body, joint (moving or fixed), or operational."""
        if f.type == pin.FrameType.BODY:
            self.add_body(i, f)
        elif f.type in (pin.FrameType.JOINT, pin.FrameType.FIXED_JOINT):
            self.add_joint(i, f)
        else:
            self.add_operational(i, f)

    def add_body(self, i: int, f: pin.Frame) -> None:
        """A body frame: a link (with the joint's inertia on its main body) fixed to its parent.

        A body right after a joint frame is that joint's child, written with the joint.
        """
        j = f.parentJoint
        link = _sub(self.robot, "link", name=f.name)
        self.link_of[i] = f.name
        if self.main_body[j] == i:
            inertia = f.placement.actInv(self.model.inertias[j])
            if inertia.mass > 0:
                _add_inertial(link, inertia)
        if f.parentFrame == 0 and j == 0:
            return  # the root link
        prev = self.frames[f.parentFrame]
        if prev.type == pin.FrameType.JOINT:
            return  # written with the joint
        if prev.type != pin.FrameType.FIXED_JOINT:  # e.g. a body frame on a body
            if f.parentFrame in self.link_of and f.parentFrame != i:
                parent, place = self.link_of[f.parentFrame], prev.placement
            else:
                parent, place = self.frames[self.main_body[j]].name, self.body_placement(j)
            _add_joint_element(self.robot, self.unique(f"{f.name}_joint"), "fixed", parent,
                               f.name, **_origin(place.actInv(f.placement)))

    def add_joint(self, i: int, f: pin.Frame) -> None:
        """A joint frame: a URDF joint (moving with its limits, or fixed) to its child link."""
        parent_link, parent_place = self.joint_parent(i, f)
        child = self.joint_child(i, f)
        if f.type == pin.FrameType.JOINT:
            model, j = self.model, f.parentJoint
            kind, axis = _joint_urdf(model.joints[j], model.names[j])
            idx_q, idx_v = model.joints[j].idx_q, model.joints[j].idx_v
            placement = parent_place.actInv(model.jointPlacements[j])
            _add_joint_element(self.robot, model.names[j], kind, parent_link, child,
                               **_origin(placement), axis=axis,
                               limit=(_finite(model.lowerPositionLimit[idx_q]),
                                      _finite(model.upperPositionLimit[idx_q]),
                                      _finite(model.effortLimit[idx_v]),
                                      _finite(model.velocityLimit[idx_v])))
        else:
            _add_joint_element(self.robot, f.name, "fixed", parent_link, child,
                               **_origin(parent_place.actInv(f.placement)))

    def joint_parent(self, i: int, f: pin.Frame) -> tuple[str, pin.SE3]:
        """The parent link of joint frame ``i`` and the placement of that link's frame.

        The parent is the frame before this one if it was written as a link, else the body
        of the parent joint (reduced models may point a locked joint at itself).
        """
        prev = self.frames[f.parentFrame]
        if f.parentFrame in self.link_of:
            return self.link_of[f.parentFrame], prev.placement
        j = f.parentJoint
        jp = prev.parentJoint if f.parentFrame != i else (
            self.model.parents[j] if f.type == pin.FrameType.JOINT else j)
        return self.frames[self.main_body[jp]].name, self.body_placement(jp)

    def joint_child(self, i: int, f: pin.Frame) -> str:
        """The child link of joint frame ``i``: its first body frame, else a new empty link."""
        children = [k for k, g in enumerate(self.frames)
                    if g.parentFrame == i and g.type == pin.FrameType.BODY and k != i]
        if children:
            return self.frames[children[0]].name
        child = self.unique(f"{f.name}_link")
        _sub(self.robot, "link", name=child)
        return child

    def add_operational(self, i: int, f: pin.Frame) -> None:
        """An operational or sensor frame: a massless link fixed to its joint's body."""
        j = f.parentJoint
        parent = self.frames[self.main_body[j]].name
        _sub(self.robot, "link", name=f.name)
        self.link_of[i] = f.name
        _add_joint_element(self.robot, self.unique(f"{f.name}_frame_joint"), "fixed", parent,
                           f.name, **_origin(self.body_placement(j).actInv(f.placement)))

    def add_visuals(self, visual_model: pin.GeometryModel) -> None:
        """Each visual object on the link of its joint's body; unwritable shapes are skipped."""
        links = {e.get("name"): e for e in self.robot.findall("link")}
        for k, g in enumerate(visual_model.geometryObjects):
            link = links[self.frames[self.main_body[g.parentJoint]].name]
            visual = ET.Element("visual", name=g.name)
            _sub(visual, "origin", **{key: _xyz(v) for key, v in _origin(
                self.body_placement(g.parentJoint).actInv(g.placement)).items()})
            if not _geometry_element(visual, g):
                continue
            material = _sub(visual, "material", name=f"material_{k}")
            _sub(material, "color", rgba=_xyz(g.meshColor))
            link.append(visual)
