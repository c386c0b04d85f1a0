"""`Biped`: a Pinocchio model of a planar biped plus the roles of its joints and frames.

Conventions (docs/model.md): x forward, z up, joints about +y; Pinocchio
coordinates are *relative* joint angles. The paper's coordinates are absolute
link angles, counter-clockwise positive in the (x right, z up) view, i.e.
about -y::

    q_paper = [qf1, qf2, q1, q2, q3, q4, q5, x, y]
    leg 1 = left: qf1 foot, q1 shin, q2 thigh;  leg 2 = right: q3 thigh, q4 shin, qf2 foot
    q5 trunk;  (x, y) hip position

The map between the two is linear (:attr:`Biped.paper_to_model`).
"""

from __future__ import annotations

import math
import numbers
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from bipedopt.exceptions import (
    DimensionError,
    FrameNotFoundError,
    JointNotFoundError,
    LegChainError,
    MissingLimitError,
    ModelStructureError,
    ParameterError,
    SingularMassMatrixError,
    URDFError,
)
from bipedopt.robot.hydroid import HydroidParameters, hydroid_urdf
from bipedopt.robot.sagittal import (
    PlanarBase,
    add_fixed_frames,
    add_planar_base,
    default_package_dirs,
    model_to_urdf,
    planar_base_origin,
    read_urdf_text,
)

SIDES = ("left", "right")
LIMIT_UNITS = {"torque_limits": "N.m", "velocity_limits": "rad/s", "power_limits": "W"}
"""The actuator limit overrides of :class:`BipedSpec` and their units."""
PAPER_COORDINATES = ("qf1", "qf2", "q1", "q2", "q3", "q4", "q5", "x", "y")


@dataclass(frozen=True)
class LegSpec:
    """Names of one leg's joints and foot frames.

    Attributes:
        hip, knee, ankle: revolute pitch joints, from the trunk down.
        heel, toe, sole: frames on the foot at the back and front of the sole and
            at the sole point under the ankle.
    """

    hip: str
    knee: str
    ankle: str
    heel: str
    toe: str
    sole: str

    def __post_init__(self):
        for role in ("hip", "knee", "ankle", "heel", "toe", "sole"):
            _check_name(f"LegSpec.{role}", getattr(self, role))

    @classmethod
    def named(cls, side: str) -> LegSpec:
        """The default names ``<side>_hip`` ... ``<side>_sole``."""
        return cls(*(f"{side}_{role}" for role in ("hip", "knee", "ankle", "heel", "toe", "sole")))


def _check_name(what: str, name) -> None:
    """Raise :class:`ParameterError` unless ``name`` is a non-empty string (a joint or frame)."""
    if not (isinstance(name, str) and name):
        raise ParameterError(what, name, "the name of a joint or frame of the model (a string)")


def _positive(name: str, value) -> float:
    if not (isinstance(value, numbers.Real) and not isinstance(value, bool)
            and math.isfinite(value) and value > 0):
        raise ParameterError(name, value, "a finite number > 0")
    return float(value)


@dataclass(frozen=True)
class FootSpec:
    """Foot geometry relative to the ankle, from which missing foot frames are added [m].

    With the leg straight and the foot flat (zero posture), the frames are put on the
    ankle joint at ``heel = (-heel, 0, -height)``, ``toe = (toe, 0, -height)`` and
    ``sole = (0, 0, -height)`` in the ankle frame (x forward, z up). Frames the model
    already has are kept and must agree.

    Attributes:
        heel: l_f, from the sole point under the ankle back to the heel (> 0).
        toe: L_f - l_f, from the sole point forward to the toe (> 0).
        height: H_f, from the ankle down to the sole (> 0).
    """

    heel: float
    toe: float
    height: float

    def __post_init__(self):
        for name in ("heel", "toe", "height"):
            object.__setattr__(self, name, _positive(f"FootSpec.{name}", getattr(self, name)))

    def offsets(self) -> dict[str, tuple[float, float, float]]:
        """Position of each foot frame in the ankle frame, by role [m]."""
        return {"heel": (-self.heel, 0.0, -self.height), "toe": (self.toe, 0.0, -self.height),
                "sole": (0.0, 0.0, -self.height)}


@dataclass(frozen=True)
class BipedSpec:
    """Roles of a planar biped's joints and frames, and limits not carried by URDF.

    Attributes:
        left, right: the legs.
        base: the planar base joints (prismatic x, prismatic z, revolute pitch), in the
            model or -- with ``add_base`` -- to be added.
        friction: Coulomb friction coefficient mu of the ground (> 0).
        power_limits: maximum |torque * speed| per actuated joint [W].
        torque_limits, velocity_limits: overrides of the URDF ``<limit>`` tags
            per actuated joint ([N.m], [rad/s]); missing joints use the URDF.
        add_base: for a URDF without a planar base: add the joints ``base`` between the
            world and ``add_base.link`` (:meth:`Biped.from_urdf` only). The base turns
            about ``add_base.at``, which must be the hip: e.g.
            ``PlanarBase(at=(left.hip, right.hip))``.
        foot: foot geometry from which the heel, toe and sole frames are added when the
            model lacks them.
    """

    left: LegSpec = field(default_factory=lambda: LegSpec.named("left"))
    right: LegSpec = field(default_factory=lambda: LegSpec.named("right"))
    base: tuple[str, str, str] = ("base_x", "base_z", "base_pitch")
    friction: float = 0.7
    power_limits: dict[str, float] = field(default_factory=dict)
    torque_limits: dict[str, float] = field(default_factory=dict)
    velocity_limits: dict[str, float] = field(default_factory=dict)
    add_base: PlanarBase | None = None
    foot: FootSpec | None = None

    def __post_init__(self):
        mu = self.friction
        if not (isinstance(mu, numbers.Real) and not isinstance(mu, bool)
                and math.isfinite(mu) and mu > 0):
            raise ParameterError("friction", mu, "a finite number > 0",
                                 "Set BipedSpec(friction=...) to the ground's Coulomb coefficient.")
        if self.add_base is not None and not isinstance(self.add_base, PlanarBase):
            raise ParameterError("add_base", self.add_base, "a PlanarBase or None")
        if self.foot is not None and not isinstance(self.foot, FootSpec):
            raise ParameterError("foot", self.foot, "a FootSpec(heel, toe, height) or None")
        if not (isinstance(self.base, tuple | list) and len(self.base) == 3):
            raise ParameterError("base", self.base, "three joint names (x, z, pitch)")
        for name in self.base:
            _check_name("base", name)
        for what, unit in LIMIT_UNITS.items():
            object.__setattr__(self, what, self._checked_limits(what, unit))

    def _checked_limits(self, what: str, unit: str) -> dict[str, float]:
        """The limit overrides ``what`` as floats, once each is a finite number > 0.

        Whether each key is an actuated joint is checked by :class:`Biped`, which knows
        the model: a misspelt leg joint is then reported as such, not as a limit key.

        Raises:
            ParameterError: not a mapping, a key that is no name, or a value that is not
                a finite number > 0.
        """
        limits = getattr(self, what)
        if not isinstance(limits, Mapping):
            raise ParameterError(f"BipedSpec.{what}", limits,
                                 f"a dict {{joint name: limit [{unit}]}}")
        out = {}
        for name, value in limits.items():
            _check_name(f"a key of BipedSpec.{what}", name)
            if not (isinstance(value, numbers.Real) and not isinstance(value, bool)
                    and math.isfinite(value) and value > 0):
                raise ParameterError(f"BipedSpec.{what}[{name!r}]", value,
                                     f"a finite number > 0 [{unit}]",
                                     f"e.g. BipedSpec({what}={{{name!r}: 10.0}}).")
            out[name] = float(value)
        return out

    def leg(self, side: str) -> LegSpec:
        """The leg of ``side`` (``"left"`` or ``"right"``)."""
        return self.left if side == "left" else self.right

    @classmethod
    def hydroid(cls, params: HydroidParameters | None = None) -> BipedSpec:
        """The spec of the generated Hydroid URDF (Table IV power limits)."""
        p = params or HydroidParameters()
        power = {}
        for side in SIDES:
            power[f"{side}_hip"] = p.hip.power
            power[f"{side}_knee"] = p.knee.power
            power[f"{side}_ankle"] = p.ankle.power
        return cls(friction=p.friction, power_limits=power)


@dataclass(frozen=True)
class FootGeometry:
    """Foot dimensions derived from the model's frames [m].

    Attributes:
        heel: l_f, horizontal distance from the sole point back to the heel.
        toe: L_f - l_f, from the sole point forward to the toe.
        height: H_f, from the ankle down to the sole.
    """

    heel: float
    toe: float
    height: float

    @property
    def length(self) -> float:
        """L_f, heel to toe [m]."""
        return self.heel + self.toe


def _axis_sign(joint: pin.JointModel, joint_name: str) -> float:
    """+1 for a joint about +y (or along its axis), -1 about -y; error otherwise."""
    short = joint.shortname()
    if short == "JointModelRY":
        return 1.0
    if short == "JointModelRevoluteUnaligned":
        axis = np.asarray(joint.extract().axis).ravel()
        if np.allclose(np.abs(axis), [0.0, 1.0, 0.0], atol=1e-9):
            return float(np.sign(axis[1]))
    raise LegChainError(
        "", joint_name, f"is a {short}, not a revolute joint about the y (pitch) axis",
        "Every leg joint of a planar biped must rotate about y; reduce the model first "
        "(bipedopt.robot.sagittal).",
    )


_GEOMETRY_TOL = 1e-9  # [m] alignment of hips, knees, ankles and foot frames in the zero posture
_MASS_TOL = 1e-10  # relative: smallest / largest eigenvalue of the mass matrix
_SYMMETRY_TOL = 1e-9  # relative: left and right leg bodies (mass, CoM x-z, Iyy)


def _check_finite(arr: np.ndarray, what: str, names) -> None:
    """Raise :class:`ParameterError` naming the first NaN/inf entry of ``arr``."""
    bad = np.flatnonzero(~np.isfinite(arr))
    if bad.size:
        i = int(bad[0])
        raise ParameterError(f"{what}[{i}] ({names[i]})", float(arr[i]), "finite (no NaN or inf)",
                             f"{bad.size} non-finite entr{'y' if bad.size == 1 else 'ies'} "
                             f"in {what}.")


def _check_urdf_masses(xml: str, source: str) -> None:
    """Every ``<link><inertial><mass value=...>`` of ``xml`` is a finite number >= 0.

    The URDF parser drops an ``<inertial>`` whose mass does not parse (``nan``, a typo)
    with a message on stderr only, leaving a massless link; and a negative mass is
    merged into its joint's body with the links fixed to it. Read here, each is named.

    Raises:
        ModelStructureError: naming the link and its mass.
    """
    try:
        root = ET.fromstring(xml)
    except ET.ParseError:  # (the URDF parser says what is wrong)
        return
    for link in root.iter("link"):
        mass = link.find("inertial/mass")
        if mass is None:
            continue
        text = mass.get("value", "")
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not (math.isfinite(value) and value >= 0):
            raise ModelStructureError(
                f"link {link.get('name')!r} of {source}", f"has mass {text!r}; a mass must be a "
                "finite number >= 0 [kg]", "Fix its <inertial><mass value=...>.")


def _joint_id(model: pin.Model, name: str) -> int:
    """The id of joint ``name`` in ``model``.

    Raises:
        JointNotFoundError: ``model`` has no such joint.
    """
    if not model.existJointName(name):
        raise JointNotFoundError(name, list(model.names)[1:])
    return model.getJointId(name)


def _role_joint_ids(model: pin.Model, spec: BipedSpec) -> tuple[list[int], dict[str, list[int]]]:
    """The ids of the base joints and, per side, of the hip, knee and ankle of ``spec``."""
    base = [_joint_id(model, n) for n in spec.base]
    legs = {s: [_joint_id(model, getattr(spec.leg(s), r)) for r in ("hip", "knee", "ankle")]
            for s in SIDES}
    return base, legs


def _foot_frame_ids(model: pin.Model, spec: BipedSpec) -> dict[str, dict[str, int]]:
    """Per side, the frame ids of the heel, toe and sole of ``spec``.

    Raises:
        FrameNotFoundError: a frame is not in ``model`` (the hint says how ``spec.foot``
            adds it, when ``spec`` has no foot geometry).
    """
    hint = "" if spec.foot else ("Name an existing frame, or give BipedSpec(foot=FootSpec("
                                 "heel, toe, height)) to add the missing foot frames.")
    ids = {}
    for side in SIDES:
        ids[side] = {}
        for role in ("heel", "toe", "sole"):
            name = getattr(spec.leg(side), role)
            if not model.existFrame(name):
                raise FrameNotFoundError(name, [f.name for f in model.frames], hint)
            ids[side][role] = model.getFrameId(name)
    return ids


class Biped:
    """A planar biped with feet: Pinocchio model, leg/foot roles, actuator limits.

    Attributes:
        model: the Pinocchio model (nq = nv = 9 for the planar robots bipedopt handles).
        visual_model: Pinocchio geometry model for display (may be None).
        spec: the joint and frame roles.
        name: robot name.
        friction: mu.
        actuated_joint_names: joints whose torques form Gamma, in model order.
        torque_limit, velocity_limit, power_limit: arrays in that order.
        position_limit: (6, 2) array of the URDF's lower and upper joint angles [rad]
            (informative: the paper's NLP has no joint-angle limits besides the knee).
        foot: foot geometry (same for both feet; checked).
        thigh_length, shin_length: leg segment lengths [m].
        paper_to_model: 9 x 9 matrix P with q = P @ q_paper.
        urdf: URDF text of the model (what a saved solution stores to rebuild the robot);
            written by :func:`bipedopt.robot.sagittal.model_to_urdf` when not given or
            when frames were added to the model.

    Raises:
        JointNotFoundError, FrameNotFoundError: a name of ``spec`` is not in the model.
        LegChainError: a leg is not a planar chain hip -> knee -> ankle about y, straight
            down from the hip (the base's origin) in the zero posture, with its foot frames
            on the ankle on one horizontal line.
        MissingLimitError: an actuated joint has no torque, velocity or power limit.
        SingularMassMatrixError: a massless subtree makes the mass matrix singular.
        ModelStructureError: other structure problems (DoF count, base joint types,
            legs that differ).
    """

    def __init__(
        self,
        model: pin.Model,
        spec: BipedSpec,
        visual_model: pin.GeometryModel | None = None,
        name: str | None = None,
        urdf: str | None = None,
    ):
        base_joint_ids, joint_ids = _role_joint_ids(model, spec)
        added = self._add_foot_frames(model, spec, joint_ids)
        if added:
            model = added
        self.model = model
        self.visual_model = visual_model
        self.spec = spec
        self.name = name or model.name
        self.friction = float(spec.friction)  # validated by BipedSpec
        self.base_joint_ids = base_joint_ids
        self.joint_ids = joint_ids
        self.frame_ids = _foot_frame_ids(model, spec)
        self._check_dofs()
        self._check_base(spec)
        self._check_legs()
        self._index_actuators()
        self._set_limits(spec)
        self._check_inertias()
        self._check_mass_matrix()
        self._derive_geometry()
        self._check_symmetric_inertia()
        self.paper_to_model = self._paper_map()
        self.model_to_paper = np.linalg.inv(self.paper_to_model)
        # The stored URDF must describe this very model (it rebuilds saved solutions).
        self.urdf = urdf if (urdf is not None and not added) else model_to_urdf(
            model, visual_model, self.name)

    # -- construction -------------------------------------------------------------------

    @classmethod
    def hydroid(cls, params: HydroidParameters | None = None) -> Biped:
        """The planar Hydroid of Table I / Table IV (generated URDF, see urdf/hydroid_planar.urdf).

        Args:
            params: physical parameters; defaults to the paper's.
        """
        xml = hydroid_urdf(params)
        model = pin.buildModelFromXML(xml)
        visual = pin.buildGeomFromUrdfString(model, xml, pin.GeometryType.VISUAL)
        return cls(model, BipedSpec.hydroid(params), visual, name="hydroid_planar", urdf=xml)

    @classmethod
    def from_urdf(
        cls, path: str | Path, spec: BipedSpec | None = None, *, package_dirs=None
    ) -> Biped:
        """Load a planar biped from a URDF file whose roles are given by ``spec``.

        With ``spec.add_base`` the planar base joints ``spec.base`` are added above the
        root link; with ``spec.foot`` the heel, toe and sole frames the URDF lacks are
        added on the ankles. Torque and velocity limits come from the ``<limit>`` tags
        unless ``spec`` overrides them; power limits come from ``spec``. Leg lengths and
        foot geometry are derived from the model (docs/robots.md).

        Args:
            path: the URDF file.
            spec: joint/frame roles and limits; defaults to the Hydroid names.
            package_dirs: directories searched for ``package://`` meshes (default: the
                URDF's folder and its ancestors).

        Raises:
            URDFError: the file does not exist or does not parse.
            JointNotFoundError, FrameNotFoundError: a name of ``spec`` is not in the model.
            LegChainError, MissingLimitError, SingularMassMatrixError, ModelStructureError:
                see :class:`Biped`.
        """
        path = Path(path)
        text = read_urdf_text(path)
        spec = spec or BipedSpec.hydroid()
        _check_urdf_masses(text, str(path))
        xml = cls._complete_urdf(text, spec, str(path))
        try:
            model = pin.buildModelFromXML(xml)
        except (ValueError, RuntimeError) as err:
            raise URDFError(str(path), str(err).splitlines()[0]) from err
        dirs = [str(d) for d in package_dirs] if package_dirs else default_package_dirs(path)
        try:
            visual = pin.buildGeomFromUrdfString(model, xml, pin.GeometryType.VISUAL,
                                                 package_dirs=dirs)
        except (ValueError, RuntimeError):
            visual = None
        return cls(model, spec, visual, urdf=xml)

    @staticmethod
    def _complete_urdf(xml: str, spec: BipedSpec, source: str) -> str:
        """``xml`` with the planar base and foot frames of ``spec`` added (as URDF text)."""
        if spec.add_base is None and spec.foot is None:
            return xml
        try:
            fixed = pin.buildModelFromXML(xml)
        except (ValueError, RuntimeError) as err:
            raise URDFError(source, str(err).splitlines()[0]) from err
        if spec.foot is not None:
            frames = {}
            for side in SIDES:
                leg = spec.leg(side)
                if not fixed.existJointName(leg.ankle):
                    raise JointNotFoundError(leg.ankle, list(fixed.names)[1:])
                for role, xyz in spec.foot.offsets().items():
                    name = getattr(leg, role)
                    if not fixed.existFrame(name):
                        frames[name] = (leg.ankle, xyz)
            xml = add_fixed_frames(xml, frames, source=source)
        if spec.add_base is not None:
            origin = planar_base_origin(fixed, spec.add_base.at)
            xml = add_planar_base(xml, spec.add_base.link, origin, spec.base, source=source)
        return xml

    @classmethod
    def from_urdf_string(cls, xml: str, spec: BipedSpec | None = None, *,
                         name: str | None = None) -> Biped:
        """Load a planar biped from URDF text (e.g. one stored in a saved solution).

        ``spec.add_base`` and ``spec.foot`` act as in :meth:`from_urdf`. Meshes must have
        absolute paths (as :func:`~bipedopt.robot.sagittal.model_to_urdf` writes them).

        Raises:
            URDFError: the text does not parse.
        """
        spec = spec or BipedSpec.hydroid()
        _check_urdf_masses(xml, "<string>")
        xml = cls._complete_urdf(xml, spec, "<string>")
        try:
            model = pin.buildModelFromXML(xml)
        except (ValueError, RuntimeError) as err:
            raise URDFError("<string>", str(err).splitlines()[0]) from err
        try:
            visual = pin.buildGeomFromUrdfString(model, xml, pin.GeometryType.VISUAL)
        except (ValueError, RuntimeError):
            visual = None
        return cls(model, spec, visual, name=name, urdf=xml)

    @staticmethod
    def _add_foot_frames(model: pin.Model, spec: BipedSpec, joint_ids) -> pin.Model | None:
        """A copy of ``model`` with the foot frames ``spec.foot`` adds, or None if none."""
        if spec.foot is None:
            return None
        missing = [(side, role) for side in SIDES for role in ("heel", "toe", "sole")
                   if not model.existFrame(getattr(spec.leg(side), role))]
        if not missing:
            return None
        model = model.copy()
        for side, role in missing:
            ankle = joint_ids[side][2]
            body = next((i for i, f in enumerate(model.frames)
                         if f.parentJoint == ankle and f.type == pin.FrameType.BODY), 0)
            placement = pin.SE3(np.eye(3), np.array(spec.foot.offsets()[role]))
            model.addFrame(pin.Frame(getattr(spec.leg(side), role), ankle, body, placement,
                                     pin.FrameType.OP_FRAME))
        return model

    def _check_dofs(self) -> None:
        """Every base and leg joint has one DoF, and the model has the planar biped's nine."""
        model = self.model
        for jid in self.base_joint_ids + sum(self.joint_ids.values(), []):
            if model.joints[jid].nq != 1 or model.joints[jid].nv != 1:
                raise ModelStructureError(
                    model.names[jid], "has more than one degree of freedom",
                    "Use separate one-DoF joints (no composite/planar joint).")
        if model.nv != 9 or model.nq != 9:
            raise ModelStructureError(
                self.name, f"has nq={model.nq}, nv={model.nv}; a planar biped has 9 "
                "(3 base + 2 legs x 3 joints)", "Lock extra joints (bipedopt.robot.sagittal).")

    def _index_actuators(self) -> None:
        """The actuated joints (the legs', in model order), their v indices and S."""
        model = self.model
        self.actuated_joint_ids = sorted(sum(self.joint_ids.values(), []))
        self.actuated_joint_names = [model.names[j] for j in self.actuated_joint_ids]
        self.actuated_v = np.array([model.joints[j].idx_v for j in self.actuated_joint_ids])
        self.base_v = np.array([model.joints[j].idx_v for j in self.base_joint_ids])
        self.S = np.zeros((len(self.actuated_v), model.nv))  # tau = S^T Gamma
        self.S[np.arange(len(self.actuated_v)), self.actuated_v] = 1.0

    def _set_limits(self, spec: BipedSpec) -> None:
        """Torque and velocity limits (``spec`` over the URDF), joint angles, power (``spec``).

        Raises:
            JointNotFoundError: an override names a joint that is not actuated (it would
                be ignored).
        """
        model = self.model
        for what in LIMIT_UNITS:
            for name in getattr(spec, what):
                if name not in self.actuated_joint_names:
                    raise JointNotFoundError(
                        name, self.actuated_joint_names, f"BipedSpec.{what} takes the "
                        f"actuated joints (valid joint names: "
                        f"{', '.join(self.actuated_joint_names)}).")
        self.torque_limit = self._limits(spec.torque_limits, model.effortLimit, "torque (effort)")
        self.velocity_limit = self._limits(spec.velocity_limits, model.velocityLimit, "velocity")
        iq = [model.joints[j].idx_q for j in self.actuated_joint_ids]
        self.position_limit = np.column_stack([model.lowerPositionLimit[iq],
                                               model.upperPositionLimit[iq]])
        self.power_limit = self._power_limits(spec)

    def _power_limits(self, spec: BipedSpec) -> np.ndarray:
        """The power limit [W] of each actuated joint; URDF has none, so ``spec`` gives all."""
        missing = [n for n in self.actuated_joint_names if n not in spec.power_limits]
        if missing:
            raise MissingLimitError(
                ", ".join(missing), "power", None,
                "Power limits are not part of URDF: pass BipedSpec(power_limits={joint: watts}).")
        for n in self.actuated_joint_names:
            value = spec.power_limits[n]
            if not (isinstance(value, numbers.Real) and math.isfinite(value) and value > 0):
                raise MissingLimitError(n, "power", value, "Give a power limit > 0 [W] in "
                                        "BipedSpec(power_limits=...).")
        return np.array([float(spec.power_limits[n]) for n in self.actuated_joint_names])

    def _check_base(self, spec: BipedSpec) -> None:
        kinds = [self.model.joints[j].shortname() for j in self.base_joint_ids]
        expected = ("JointModelPX", "JointModelPZ", "JointModelRY")
        if tuple(kinds) != expected:
            raise ModelStructureError(
                "base " + ", ".join(spec.base),
                f"joint types are {kinds}, expected {list(expected)}",
                "The planar base is prismatic x, prismatic z, revolute y, in that order.")
        model, data = self.model, self.model.createData()
        pin.forwardKinematics(model, data, pin.neutral(model))
        parent = 0
        for jid, axis in zip(self.base_joint_ids, np.eye(3)[[0, 2, 1]], strict=True):
            name = model.names[jid]
            if model.parents[jid] != parent:
                raise LegChainError(
                    "base", name, f"has parent {model.names[model.parents[jid]]!r}, expected "
                    f"{model.names[parent]!r}", "The base is a chain world -> x -> z -> pitch.")
            if not np.allclose(data.oMi[jid].rotation @ axis, axis, atol=_GEOMETRY_TOL):
                raise LegChainError(
                    "base", name, f"is not along/about the world {'xzy'[int(np.argmax(axis))]} "
                    "axis in the zero posture", "Give the base joints identity origins (rpy 0).")
            parent = jid

    def _check_legs(self) -> None:
        """Each leg: a chain base pitch -> hip -> knee -> ankle about y, straight down."""
        model, data = self.model, self.model.createData()
        pin.forwardKinematics(model, data, pin.neutral(model))
        pitch = self.base_joint_ids[2]
        base_xz = data.oMi[pitch].translation[[0, 2]]
        y = np.array([0.0, 1.0, 0.0])
        for side in SIDES:
            leg = self.spec.leg(side)
            roles = ("hip", "knee", "ankle")
            ids = self.joint_ids[side]
            for k, (role, jid) in enumerate(zip(roles, ids, strict=True)):
                expected = pitch if k == 0 else ids[k - 1]
                if model.parents[jid] != expected:
                    raise LegChainError(
                        side, f"{role} {model.names[jid]!r}",
                        f"has parent joint {model.names[model.parents[jid]]!r}, not the "
                        f"{'base pitch' if k == 0 else roles[k - 1]} "
                        f"{model.names[expected]!r}: the leg is not a chain base -> hip -> "
                        "knee -> ankle", "Check the joint names of BipedSpec.left/right.")
                sign = _axis_sign(model.joints[jid], model.names[jid])
                if not np.allclose(data.oMi[jid].rotation @ (sign * y), y, atol=_GEOMETRY_TOL):
                    raise LegChainError(
                        side, f"{role} {model.names[jid]!r}", "does not rotate about the world "
                        "y axis in the zero posture (its origin rotates the axis)",
                        "Use joint origins with rpy about y only (or 0), or lock the joints "
                        "that tilt it (bipedopt.robot.sagittal).")
            hip, knee, ankle = (data.oMi[j].translation for j in ids)
            checks = (("hip", hip[[0, 2]] - base_xz, "is not at the base pitch joint in x-z",
                       "Put the planar base at the hip: PlanarBase(at=(left hip, right hip))."),
                      ("knee", [knee[0] - hip[0], min(hip[2] - knee[2], 0.0)],
                       "is not straight below the hip in the zero posture", ""),
                      ("ankle", [ankle[0] - knee[0], min(knee[2] - ankle[2], 0.0)],
                       "is not straight below the knee in the zero posture", ""))
            for role, offset, reason, hint in checks:
                offset = np.asarray(offset, dtype=float)
                if np.abs(offset).max() > _GEOMETRY_TOL:
                    raise LegChainError(
                        side, f"{role} {getattr(leg, role)!r}",
                        f"{reason} (x-z offset {np.round(offset, 6).tolist()} m)",
                        hint or "bipedopt needs legs straight down with the feet flat in the "
                        "zero posture (docs/robots.md): change the joint origins or the "
                        "reference posture of the reduction.")
            for role in ("heel", "toe", "sole"):
                f = model.frames[self.frame_ids[side][role]]
                if f.parentJoint != ids[2]:
                    raise LegChainError(
                        side, f"{role} frame {f.name!r}",
                        f"is attached to joint {model.names[f.parentJoint]!r}, not to the ankle "
                        f"{model.names[ids[2]]!r}", "Foot frames must be on the foot link.")

    def _check_inertias(self) -> None:
        """Every body has a finite mass >= 0 and a rotational inertia with no negative axis.

        A negative mass or inertia is a typo in the model, not a singular mass matrix:
        the eigenvalue test below would blame a whole subtree for it.

        Raises:
            ModelStructureError: naming the link (with the links fixed to it, whose
                inertias the body merges) and the value.
        """
        model = self.model
        for j in range(1, model.njoints):
            inertia = model.inertias[j]
            links = [f.name for f in model.frames
                     if f.type == pin.FrameType.BODY and f.parentJoint == j]
            item = f"link {links[0]!r}" if links else f"the body of joint {model.names[j]!r}"
            if len(links) > 1:
                item += f" (with the links fixed to it: {', '.join(links[1:])})"
            if not (math.isfinite(inertia.mass) and inertia.mass >= 0):
                raise ModelStructureError(
                    item, f"has mass {inertia.mass:g} kg; a mass must be finite and >= 0",
                    "Fix the <inertial><mass value=...> of the link in the URDF.")
            eig = np.linalg.eigvalsh(np.asarray(inertia.inertia))
            if not (np.all(np.isfinite(eig))
                    and eig[0] >= -_MASS_TOL * max(abs(eig[-1]), 1.0)):
                raise ModelStructureError(
                    item, f"has a rotational inertia with principal moments "
                    f"{np.round(eig, 6).tolist()} kg.m^2; they must be finite and >= 0",
                    "Fix the <inertial><inertia .../> of the link in the URDF.")

    def _check_mass_matrix(self) -> None:
        """The mass matrix is positive definite at a few postures, else name the culprit."""
        model, data = self.model, self.model.createData()
        rng = np.random.default_rng(0)
        postures = [pin.neutral(model)] + [rng.uniform(-1.0, 1.0, model.nq) for _ in range(3)]
        worst = np.inf
        for q in postures:
            M = pin.crba(model, data, q)
            M = np.triu(M) + np.triu(M, 1).T
            eig = np.linalg.eigvalsh(M)
            worst = min(worst, eig[0])
            if eig[0] > _MASS_TOL * max(eig[-1], 1e-300):
                continue
            scale = max(float(np.max(np.diag(M))), 1e-300)
            for j in range(1, model.njoints):
                iv = model.joints[j].idx_v
                if M[iv, iv] <= _MASS_TOL * scale:
                    subtree = set(model.subtrees[j])
                    links = [f.name for f in model.frames
                             if f.type == pin.FrameType.BODY and f.parentJoint in subtree]
                    raise SingularMassMatrixError(
                        model.names[j], links, float(eig[0]),
                        "Give those links their <inertial> mass and inertia (a foot needs one "
                        "too).")
            raise SingularMassMatrixError("", [], float(eig[0]),
                                          "Check the <inertial> tags of the links.")

    def _check_symmetric_inertia(self) -> None:
        """The legs' bodies agree in the sagittal plane (mass, CoM x-z, Iyy): eq. (7) swaps them."""
        for left, right in zip(self.joint_ids["left"], self.joint_ids["right"], strict=True):
            a, b = self.model.inertias[left], self.model.inertias[right]
            va = np.r_[a.mass, a.lever[[0, 2]], a.inertia[1, 1]]
            vb = np.r_[b.mass, b.lever[[0, 2]], b.inertia[1, 1]]
            if np.abs(va - vb).max() > _SYMMETRY_TOL * max(1.0, np.abs(va).max()):
                raise ModelStructureError(
                    f"{self.model.names[left]} / {self.model.names[right]}",
                    f"the legs' bodies differ in the sagittal plane (mass, CoM x, CoM z, Iyy: "
                    f"{np.round(va, 6).tolist()} vs {np.round(vb, 6).tolist()}); bipedopt "
                    "assumes a symmetric biped (periodic gait with leg swap, eq. 7)")

    def _limits(self, override: dict[str, float], urdf: np.ndarray, what: str) -> np.ndarray:
        out = []
        for jid, name in zip(self.actuated_joint_ids, self.actuated_joint_names, strict=True):
            value = override.get(name, urdf[self.model.joints[jid].idx_v])
            if not (math.isfinite(value) and value > 0):
                tag = what.split()[-1].strip("()")
                raise MissingLimitError(
                    name, what, value,
                    f"Add <limit {tag}=...> to the URDF or override it in "
                    f"BipedSpec({what.split()[0]}_limits={{{name!r}: ...}}).")
            out.append(float(value))
        return np.array(out)

    def _derive_geometry(self) -> None:
        model, data = self.model, self.model.createData()
        q0 = pin.neutral(model)
        pin.forwardKinematics(model, data, q0)
        pin.updateFramePlacements(model, data)
        feet, thighs, shins = [], [], []
        for side in SIDES:
            hip, knee, ankle = (data.oMi[j].translation for j in self.joint_ids[side])
            for name, jid in zip(("hip", "knee", "ankle"), self.joint_ids[side], strict=True):
                self.joint_sign(jid, name)
            thighs.append(np.hypot(*(knee - hip)[[0, 2]]))
            shins.append(np.hypot(*(ankle - knee)[[0, 2]]))
            f = {r: data.oMf[i].translation - ankle for r, i in self.frame_ids[side].items()}
            if abs(f["sole"][0]) > 1e-9 or abs(f["heel"][2] - f["sole"][2]) > 1e-9 \
                    or abs(f["toe"][2] - f["sole"][2]) > 1e-9:
                raise ModelStructureError(
                    f"{side} foot", "heel, toe and sole frames must lie on one horizontal sole "
                    "line with the sole frame under the ankle in the zero posture")
            feet.append(FootGeometry(heel=-f["heel"][0], toe=f["toe"][0], height=-f["sole"][2]))
        if not (np.allclose(thighs[0], thighs[1]) and np.allclose(shins[0], shins[1])
                and np.allclose(feet[0].heel, feet[1].heel)
                and np.allclose(feet[0].toe, feet[1].toe)
                and np.allclose(feet[0].height, feet[1].height)):
            raise ModelStructureError(self.name, "the two legs differ; bipedopt assumes a "
                                      "symmetric biped (periodic gait with leg swap)")
        if feet[0].heel <= 0 or feet[0].toe <= 0:
            raise ModelStructureError(f"{self.name} feet", "heel must be behind and toe ahead of "
                                      "the sole point")
        self.foot = feet[0]
        self.thigh_length = float(thighs[0])
        self.shin_length = float(shins[0])

    def joint_sign(self, jid: int, name: str = "") -> float:
        """+1 if joint ``jid`` rotates about +y, -1 about -y."""
        return _axis_sign(self.model.joints[jid], name or self.model.names[jid])

    def link_rate_matrix(self) -> np.ndarray:
        """A (na x nv) with A v the absolute angle rates of the links the joints drive [rad/s].

        Row j is the rate of the paper's absolute angle (Appendix A) of actuated joint j's
        child link: hip -> thigh (q2, q3), knee -> shin (q1, q4), ankle -> foot (qf1, qf2);
        the rows of :attr:`model_to_paper`. The relative joint speeds are ``S v``.
        """
        links = {"left": ("q2", "q1", "qf1"), "right": ("q3", "q4", "qf2")}
        child = {jid: link for side in SIDES
                 for jid, link in zip(self.joint_ids[side], links[side], strict=True)}
        rows = [PAPER_COORDINATES.index(child[jid]) for jid in self.actuated_joint_ids]
        return self.model_to_paper[rows, :]

    def _paper_map(self) -> np.ndarray:
        """P with q = P q_paper (absolute CCW angles -> relative Pinocchio angles)."""
        P = np.zeros((9, 9))
        idx = {n: i for i, n in enumerate(PAPER_COORDINATES)}
        bx, bz, bp = (self.model.joints[j].idx_q for j in self.base_joint_ids)
        P[bx, idx["x"]] = 1.0
        P[bz, idx["y"]] = 1.0
        # Pinocchio absolute pitch of a link = -(paper angle); relative = child - parent.
        P[bp, idx["q5"]] = -1.0 * self.joint_sign(self.base_joint_ids[2])
        chains = {"left": ("q5", "q2", "q1", "qf1"), "right": ("q5", "q3", "q4", "qf2")}
        for side in SIDES:
            links = chains[side]
            for k, jid in enumerate(self.joint_ids[side]):
                s = self.joint_sign(jid)
                iq = self.model.joints[jid].idx_q
                P[iq, idx[links[k + 1]]] += -s
                P[iq, idx[links[k]]] += s
        return P

    # -- coordinates --------------------------------------------------------------------

    def check_q(self, q, what: str = "q") -> np.ndarray:
        """Return ``q`` as a float array of length nq, or raise a clear error."""
        arr = np.asarray(q, dtype=float)
        if arr.shape != (self.model.nq,):
            raise DimensionError(what, (self.model.nq,), arr.shape,
                                 f"Pinocchio coordinates of {self.name}: {self.coordinate_names}.")
        if not np.isfinite(arr).all():
            _check_finite(arr, what, self.coordinate_names)
        return arr

    @property
    def coordinate_names(self) -> list[str]:
        """Names of the Pinocchio coordinates in q order."""
        names = [""] * self.model.nq
        for j in range(1, self.model.njoints):
            names[self.model.joints[j].idx_q] = self.model.names[j]
        return names

    def from_paper(self, q_paper) -> np.ndarray:
        """Pinocchio q (or v, a: the map is linear) from ``[qf1, qf2, q1, ..., q5, x, y]``."""
        arr = np.asarray(q_paper, dtype=float)
        if arr.shape != (9,):
            raise DimensionError("q_paper", (9,), arr.shape,
                                 f"Paper coordinates are {list(PAPER_COORDINATES)}.")
        _check_finite(arr, "q_paper", PAPER_COORDINATES)
        return self.paper_to_model @ arr

    def to_paper(self, q) -> np.ndarray:
        """Paper coordinates ``[qf1, qf2, q1, q2, q3, q4, q5, x, y]`` from Pinocchio q (or v, a)."""
        return self.model_to_paper @ self.check_q(q)

    # -- numeric helpers ----------------------------------------------------------------

    def inertia_table(self) -> list[list[float]]:
        """Every joint's body: mass, centre of mass (3) and rotational inertia (9).

        In joint order; [kg], [m], [kg.m^2] (the 3 x 3 inertia row by row). The
        dynamics of the model, which need not be its URDF's: a model whose masses were
        changed after loading (:func:`bipedopt.simulate.disturbances.scaled_robot`) keeps
        the URDF text of the original.
        """
        return [[float(i.mass), *i.lever.tolist(), *np.asarray(i.inertia).ravel().tolist()]
                for i in self.model.inertias]

    def set_inertias(self, table) -> None:
        """Put ``table`` (the layout of :meth:`inertia_table`) on the model.

        Raises:
            ParameterError: not one row of 13 finite numbers per joint.
            ModelStructureError: a negative mass or rotational inertia (naming the link).
        """
        rows = np.asarray(table, dtype=float)
        if rows.shape != (self.model.njoints, 13) or not np.isfinite(rows).all():
            raise ParameterError("inertias", f"an array of shape {rows.shape}",
                                 f"{self.model.njoints} rows (one per joint) of 13 finite "
                                 "numbers: mass, centre of mass (3), inertia (9)")
        for j, row in enumerate(rows):
            self.model.inertias[j] = pin.Inertia(row[0], row[1:4], row[4:].reshape(3, 3))
        self._check_inertias()

    @property
    def total_mass(self) -> float:
        """Total mass [kg]."""
        return float(sum(inertia.mass for inertia in self.model.inertias))

    def com(self, q) -> np.ndarray:
        """Centre of mass (x, y, z) [m] at configuration ``q``."""
        data = self.model.createData()
        return pin.centerOfMass(self.model, data, self.check_q(q)).copy()

    def frame_position(self, q, frame: str) -> np.ndarray:
        """World position [m] of ``frame`` at ``q``."""
        if not self.model.existFrame(frame):
            raise FrameNotFoundError(frame, [f.name for f in self.model.frames])
        data = self.model.createData()
        pin.framesForwardKinematics(self.model, data, self.check_q(q))
        return data.oMf[self.model.getFrameId(frame)].translation.copy()

    def info(self) -> str:
        """A human-readable summary: masses, lengths, limits, DoF."""
        width = max(12, *(len(n) for n in self.model.names[1:]))
        lines = [f"robot {self.name}: nq = {self.model.nq}, nv = {self.model.nv}, "
                 f"{len(self.actuated_joint_names)} actuated joints",
                 f"total mass {self.total_mass:.3f} kg; friction mu = {self.friction}",
                 f"thigh {self.thigh_length:.3f} m, shin {self.shin_length:.3f} m; foot "
                 f"L_f = {self.foot.length:.3f}, l_f = {self.foot.heel:.3f}, "
                 f"H_f = {self.foot.height:.3f} m",
                 "bodies (mass [kg], CoM in body frame [m], Iyy [kg.m^2]):"]
        for j in range(1, self.model.njoints):
            inertia = self.model.inertias[j]
            if inertia.mass > 0:
                c = inertia.lever
                lines.append(f"  {self.model.names[j]:<{width}} {inertia.mass:7.3f}  "
                             f"({c[0]:+.3f}, {c[2]:+.3f})  {inertia.inertia[1, 1]:.4f}")
        lines.append("actuator limits (torque [N.m], velocity [rad/s], power [W]):")
        for k, n in enumerate(self.actuated_joint_names):
            lines.append(f"  {n:<{width}} {self.torque_limit[k]:7.1f} "
                         f"{self.velocity_limit[k]:7.1f} "
                         f"{self.power_limit[k]:7.1f}")
        return "\n".join(lines)

    def __repr__(self) -> str:
        return f"Biped({self.name!r}, mass={self.total_mass:.2f} kg, nv={self.model.nv})"
