"""Symbolic (CasADi SX) kinematics and dynamics transcribed from a Pinocchio model.

PyPI's ``pin`` wheel has no ``pinocchio.casadi`` (upstream issue
stack-of-tasks/pinocchio#2759), so this module transcribes the Pinocchio model
itself -- its joints, parents, joint placements, inertias and frames -- into
CasADi expressions: forward kinematics, frame Jacobians, velocities and
classical accelerations, the recursive Newton-Euler algorithm and the mass
matrix. Nothing about the robot is typed twice. When ``pinocchio.casadi`` is
importable, ``backend="auto"`` uses it for RNEA instead.

Supported joints: revolute and prismatic about/along any axis (``RX``, ``RY``,
``RZ``, ``RevoluteUnaligned``, ``PX``, ``PY``, ``PZ``, ``PrismaticUnaligned``),
i.e. every one-DoF joint with nq = nv = 1, and fixed frames. Spatial vectors
follow Pinocchio's ordering: linear part first, angular second.
"""

from __future__ import annotations

from functools import cache

import casadi as ca
import numpy as np
import pinocchio as pin

from bipedopt.exceptions import FrameNotFoundError, ModelStructureError

_AXES = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}


def _joint_axis(joint: pin.JointModel, name: str) -> tuple[str, np.ndarray]:
    """Return (``"revolute"`` | ``"prismatic"``, unit axis) of a one-DoF joint."""
    short = joint.shortname()
    for kind, prefix in (("revolute", "JointModelR"), ("prismatic", "JointModelP")):
        if short in (prefix + "X", prefix + "Y", prefix + "Z"):
            return kind, np.array(_AXES[short[-1]])
    if short == "JointModelRevoluteUnaligned":
        return "revolute", np.asarray(joint.extract().axis, dtype=float).ravel()
    if short == "JointModelPrismaticUnaligned":
        return "prismatic", np.asarray(joint.extract().axis, dtype=float).ravel()
    raise ModelStructureError(
        name, f"joint type {short} is not supported by the symbolic model",
        "Use one-DoF revolute or prismatic joints (lock the others with "
        "pinocchio.buildReducedModel).",
    )


def _skew(w) -> ca.SX:
    return ca.vertcat(
        ca.horzcat(0, -w[2], w[1]),
        ca.horzcat(w[2], 0, -w[0]),
        ca.horzcat(-w[1], w[0], 0),
    )


def _rotation(axis: np.ndarray, angle) -> ca.SX:
    """Rodrigues' formula: rotation of ``angle`` about the unit ``axis``."""
    K = ca.SX(_skew(ca.DM(axis)))
    return ca.SX.eye(3) + ca.sin(angle) * K + (1 - ca.cos(angle)) * (K @ K)


class _SE3:
    """A rigid transform (R, p) acting on points as x -> R x + p (child to parent)."""

    __slots__ = ("R", "p")

    def __init__(self, R, p):
        self.R = R
        self.p = p

    @classmethod
    def from_pin(cls, M: pin.SE3) -> _SE3:
        return cls(ca.SX(ca.DM(M.rotation)), ca.SX(ca.DM(M.translation)))

    def __mul__(self, other: _SE3) -> _SE3:
        return _SE3(self.R @ other.R, self.R @ other.p + self.p)

    def act_motion(self, lin, ang):
        """Motion vector expressed in the child frame -> parent frame."""
        ang_p = self.R @ ang
        return self.R @ lin + ca.cross(self.p, ang_p), ang_p

    def act_inv_motion(self, lin, ang):
        """Motion vector expressed in the parent frame -> child frame."""
        return self.R.T @ (lin - ca.cross(self.p, ang)), self.R.T @ ang

    def act_force(self, f, n):
        """Force vector expressed in the child frame -> parent frame."""
        f_p = self.R @ f
        return f_p, self.R @ n + ca.cross(self.p, f_p)


def _motion_cross(v_lin, v_ang, m_lin, m_ang):
    """Spatial cross product v x m of two motion vectors."""
    return ca.cross(v_ang, m_lin) + ca.cross(v_lin, m_ang), ca.cross(v_ang, m_ang)


def _force_cross(v_lin, v_ang, f, n):
    """Spatial cross product v x* f of a motion and a force vector."""
    return ca.cross(v_ang, f), ca.cross(v_ang, n) + ca.cross(v_lin, f)


class SymbolicModel:
    """CasADi Functions of a Pinocchio model's kinematics and dynamics.

    Args:
        robot: a :class:`bipedopt.Biped` or a bare ``pinocchio.Model``.
        backend: ``"transcription"`` (this module's own RNEA), ``"pinocchio"``
            (``pinocchio.casadi``; raises if missing) or ``"auto"`` (the latter
            when importable).

    Attributes:
        model: the Pinocchio model.
        nq, nv: dimensions.
        q, v, a: the SX symbols the Functions are built on.
        rnea: Function ``[q, v, a] -> [tau]`` (inverse dynamics with gravity).
        mass_matrix: Function ``[q] -> [M]`` (symmetric, full).
        nonlinear_effects: Function ``[q, v] -> [h]`` = C(q, v) v + g(q).
        com: Function ``[q] -> [c]``, centre of mass in the world [m].
        backend: the backend used for ``rnea``.
    """

    def __init__(self, robot, backend: str = "auto"):
        model = getattr(robot, "model", robot)
        self.model = model
        self.nq, self.nv = model.nq, model.nv
        self._joints = []
        for j in range(1, model.njoints):
            joint = model.joints[j]
            if joint.nq != 1 or joint.nv != 1:
                raise ModelStructureError(
                    model.names[j], f"has nq={joint.nq}, nv={joint.nv}; only one-DoF joints are "
                    "supported", "Use separate prismatic/revolute joints for a floating base.")
            kind, axis = _joint_axis(joint, model.names[j])
            self._joints.append((j, kind, axis, joint.idx_q, joint.idx_v))
        self.q = ca.SX.sym("q", self.nq)
        self.v = ca.SX.sym("v", self.nv)
        self.a = ca.SX.sym("a", self.nv)
        self._placements = self._forward_kinematics(self.q)
        gravity = np.asarray(model.gravity.linear, dtype=float)
        if backend == "auto":
            backend = "pinocchio" if _has_pinocchio_casadi() else "transcription"
        if backend == "pinocchio":
            tau = _pinocchio_casadi_rnea(model, self.q, self.v, self.a)
        elif backend == "transcription":
            tau = self._rnea(self.q, self.v, self.a, gravity)
        else:
            raise ModelStructureError("backend", f"unknown backend {backend!r}",
                                      "Use 'auto', 'transcription' or 'pinocchio'.")
        self.backend = backend
        self.rnea = ca.Function("rnea", [self.q, self.v, self.a], [tau], ["q", "v", "a"], ["tau"])
        zero = ca.SX.zeros(self.nv)
        M = ca.jacobian(self._rnea(self.q, zero, self.a, np.zeros(3)), self.a)
        self.mass_matrix = ca.Function("mass_matrix", [self.q], [ca.simplify(M)], ["q"], ["M"])
        h = self._rnea(self.q, self.v, zero, gravity)
        self.nonlinear_effects = ca.Function("nonlinear_effects", [self.q, self.v], [h],
                                             ["q", "v"], ["h"])
        self.com = ca.Function("com", [self.q], [self._com()], ["q"], ["com"])
        self._frame_cache: dict[str, dict[str, ca.Function]] = {}

    # -- transcription ------------------------------------------------------------------

    def _parent_to_joint(self, j: int, kind: str, axis: np.ndarray, qi) -> _SE3:
        """liMi: joint placement times the joint's own motion at coordinate ``qi``."""
        if kind == "revolute":
            motion = _SE3(_rotation(axis, qi), ca.SX.zeros(3))
        else:
            motion = _SE3(ca.SX.eye(3), ca.SX(ca.DM(axis)) * qi)
        return _SE3.from_pin(self.model.jointPlacements[j]) * motion

    def _motion_subspace(self, kind: str, axis: np.ndarray):
        a = ca.SX(ca.DM(axis))
        return (ca.SX.zeros(3), a) if kind == "revolute" else (a, ca.SX.zeros(3))

    def _forward_kinematics(self, q) -> list[_SE3]:
        """World placements oMi of every joint frame (index 0 = universe)."""
        model = self.model
        oMi = [_SE3(ca.SX.eye(3), ca.SX.zeros(3))]
        for j, kind, axis, iq, _ in self._joints:
            oMi.append(oMi[model.parents[j]] * self._parent_to_joint(j, kind, axis, q[iq]))
        return oMi

    def _rnea(self, q, v, a, gravity: np.ndarray) -> ca.SX:
        """Recursive Newton-Euler in local joint frames (Featherstone, Pinocchio's layout)."""
        model = self.model
        n = model.njoints
        vel = [(ca.SX.zeros(3), ca.SX.zeros(3))] * n
        acc = [(ca.SX(ca.DM(-gravity)), ca.SX.zeros(3))] * n  # a_0 = -g
        frc: list = [None] * n
        liMis: list = [None] * n
        for j, kind, axis, iq, iv in self._joints:
            liMis[j] = liMi = self._parent_to_joint(j, kind, axis, q[iq])
            S_lin, S_ang = self._motion_subspace(kind, axis)
            p = model.parents[j]
            vl, va = liMi.act_inv_motion(*vel[p])
            vJ_lin, vJ_ang = S_lin * v[iv], S_ang * v[iv]
            vl, va = vl + vJ_lin, va + vJ_ang
            al, aa = liMi.act_inv_motion(*acc[p])
            cl, cang = _motion_cross(vl, va, vJ_lin, vJ_ang)
            al, aa = al + S_lin * a[iv] + cl, aa + S_ang * a[iv] + cang
            vel[j], acc[j] = (vl, va), (al, aa)
            inertia = model.inertias[j]
            m = float(inertia.mass)
            c = ca.SX(ca.DM(np.asarray(inertia.lever)))
            Ic = ca.SX(ca.DM(np.asarray(inertia.inertia)))

            def apply(lin, ang, m=m, c=c, Ic=Ic):
                f = m * (lin - ca.cross(c, ang))
                return f, Ic @ ang + ca.cross(c, f)

            f, nn = apply(al, aa)
            hf, hn = apply(vl, va)
            xf, xn = _force_cross(vl, va, hf, hn)
            frc[j] = (f + xf, nn + xn)
        tau = ca.SX.zeros(self.nv)
        for j, kind, axis, _, iv in reversed(self._joints):
            S_lin, S_ang = self._motion_subspace(kind, axis)
            f, nn = frc[j]
            tau[iv] = ca.dot(S_lin, f) + ca.dot(S_ang, nn)
            p = model.parents[j]
            if p > 0:
                pf, pn = liMis[j].act_force(f, nn)
                frc[p] = (frc[p][0] + pf, frc[p][1] + pn)
        return tau

    def _com(self) -> ca.SX:
        model = self.model
        total = 0.0
        weighted = ca.SX.zeros(3)
        for j in range(1, model.njoints):
            inertia = model.inertias[j]
            oMi = self._placements[j]
            weighted += inertia.mass * (oMi.R @ ca.DM(np.asarray(inertia.lever)) + oMi.p)
            total += inertia.mass
        return weighted / total

    # -- frames -------------------------------------------------------------------------

    def _frame_placement(self, name: str) -> _SE3:
        if not self.model.existFrame(name):
            raise FrameNotFoundError(name, [f.name for f in self.model.frames])
        frame = self.model.frames[self.model.getFrameId(name)]
        return self._placements[frame.parentJoint] * _SE3.from_pin(frame.placement)

    def _ancestors(self, joint_id: int) -> set[int]:
        out = set()
        while joint_id > 0:
            out.add(joint_id)
            joint_id = self.model.parents[joint_id]
        return out

    def _frame_functions(self, name: str) -> dict[str, ca.Function]:
        if name in self._frame_cache:
            return self._frame_cache[name]
        oMf = self._frame_placement(name)
        frame = self.model.frames[self.model.getFrameId(name)]
        chain = self._ancestors(frame.parentJoint)
        J_lin = ca.jacobian(oMf.p, self.q)  # q_dot = v for one-DoF joints
        J_ang = ca.SX.zeros(3, self.nv)
        for j, kind, axis, _, iv in self._joints:
            if j in chain and kind == "revolute":
                J_ang[:, iv] = self._placements[j].R @ ca.DM(axis)
        J = ca.vertcat(J_lin, J_ang)
        vel = J @ self.v
        dJv = ca.jacobian(vel, self.q) @ self.v
        acc = J @ self.a + dJv
        q, v, a = self.q, self.v, self.a
        fns = {
            "position": ca.Function(f"{name}_position", [q], [oMf.p], ["q"], ["p"]),
            "rotation": ca.Function(f"{name}_rotation", [q], [oMf.R], ["q"], ["R"]),
            "jacobian": ca.Function(f"{name}_jacobian", [q], [J], ["q"], ["J"]),
            "velocity": ca.Function(f"{name}_velocity", [q, v], [vel[:3], vel[3:]],
                                    ["q", "v"], ["linear", "angular"]),
            "acceleration": ca.Function(f"{name}_acceleration", [q, v, a], [acc[:3], acc[3:]],
                                        ["q", "v", "a"], ["linear", "angular"]),
            "drift": ca.Function(f"{name}_drift", [q, v], [dJv[:3], dJv[3:]],
                                 ["q", "v"], ["linear", "angular"]),
        }
        self._frame_cache[name] = fns
        return fns

    def frame_position(self, name: str) -> ca.Function:
        """Function ``[q] -> [p]``: world position of frame ``name`` [m]."""
        return self._frame_functions(name)["position"]

    def frame_rotation(self, name: str) -> ca.Function:
        """Function ``[q] -> [R]``: world orientation (3 x 3) of frame ``name``."""
        return self._frame_functions(name)["rotation"]

    def frame_jacobian(self, name: str) -> ca.Function:
        """Function ``[q] -> [J]`` (6 x nv), linear rows then angular, world-aligned axes.

        Equals ``pin.getFrameJacobian(..., pin.LOCAL_WORLD_ALIGNED)``.
        """
        return self._frame_functions(name)["jacobian"]

    def frame_velocity(self, name: str) -> ca.Function:
        """Function ``[q, v] -> [linear, angular]``: velocity, world-aligned [m/s, rad/s]."""
        return self._frame_functions(name)["velocity"]

    def frame_acceleration(self, name: str) -> ca.Function:
        """Function ``[q, v, a] -> [linear, angular]``: classical acceleration, world-aligned.

        The linear part is the second time derivative of the frame origin's world
        position (``pin.getFrameClassicalAcceleration``), [m/s^2, rad/s^2].
        """
        return self._frame_functions(name)["acceleration"]

    def frame_drift(self, name: str) -> ca.Function:
        """Function ``[q, v] -> [linear, angular]`` = J̇ v (classical acceleration at a = 0)."""
        return self._frame_functions(name)["drift"]


@cache
def _has_pinocchio_casadi() -> bool:
    try:
        import pinocchio.casadi  # noqa: F401
    except ImportError:
        return False
    return True


def _pinocchio_casadi_rnea(model: pin.Model, q, v, a) -> ca.SX:  # pragma: no cover - no wheel
    """RNEA by ``pinocchio.casadi`` (conda/source builds only)."""
    import pinocchio.casadi as cpin

    cmodel = cpin.Model(model)
    cdata = cmodel.createData()
    return cpin.rnea(cmodel, cdata, q, v, a)
