r"""Rigid-contact forward dynamics of the planar biped: time steps, impacts, contact events.

The ground touches each foot at its heel and toe points. A foot with both on the ground is
a ``"flat"`` contact, one with one of them a ``"heel"`` or ``"toe"`` contact -- the contact
sets and Jacobian rows of :mod:`bipedopt.dynamics.contact` (3 independent rows flat, 2
for a point), and their wrenches ``(f_x, f_z, m_y)`` at the sole point or ``(f_x, f_z)``
at the point.

**Time step** (semi-implicit Euler with the contacts at the velocity level): over a step
of length h with the torque held, the new velocity and the contact impulses solve the KKT
system

.. math::

    \begin{bmatrix} M & -B \\ G & 0 \end{bmatrix}
    \begin{bmatrix} v^+ \\ \Lambda \end{bmatrix} =
    \begin{bmatrix} M v + h (S^\top \Gamma - n(q, v)) \\ -h \dot G v \end{bmatrix},
    \qquad q^+ = q + h v^+,

with M, n = C v + g and the Jacobians at the step's start. The held rows' velocity is
set to ``-h Gdot v``, not 0: that is the first-order change of ``G`` over the step, so
the held points' velocity at the step's end, ``G(q^+) v^+``, is O(h^2) instead of
``h Gdot v`` (about 1 mm/s at walking speeds), and the contact acceleration
``G a + Gdot v`` is zero, as the controller's contact constraint (eq. (2)) asks. A held
point left moving at ``h Gdot v`` would need a pulling force in the next step to stop
it, or be released by the next impact as rising. The O(h^2) remainder (up to 1 mm/s
on a toe the foot rolls about) is what a held point has at the next step's start: it
is removed at the control rate, ``G v+ = -h Gdot v + (1 - h / dt) G v``
(:func:`_held_target`), so that a step cut short by a touch-down applies the forces the
controller planned for its rows ``G a + Gdot v = -G v / dt`` rather than the force of
stopping it within the cut step (``G v / h``: newtons over a fraction of a millisecond,
kilonewtons over microseconds). For a sticking contact
``G = J_c`` and ``B = J_c^T``; for a sliding one ``G`` is the contact's rows without the
tangential one and its tangential force is ``s mu f_z`` (``B = J_n^T + s mu J_t^T e_z^T``).
After the step, q+ is projected back onto the held contacts (:func:`project`), which the
update moves by O(h^2 |v|^2). The contact force of the step is ``lambda = Lambda / h``; so
``M a + n = S^T Gamma + J_c^T lambda`` holds for ``a = (v^+ - v) / h`` exactly:
Pinocchio's ``rnea(q, v, a)`` reproduces the recorded torques and wrenches.

**Contact events** within a step, by an active set on the solution:

* a normal force that would be negative opens the point (of a flat foot: the heel or
  toe whose share of ``(f_z, m_y)`` is negative; the most negative first, then re-solve);
* a sticking force outside the friction cone ``|f_x| <= mu f_z`` starts sliding (a
  ``slip`` event); a sliding contact whose velocity stops or reverses sticks again;
* a contact that could be held only sliding (its sticking force pulls or leaves the
  cone) and whose points, released, would rise lifts off instead
  (:func:`_lifting_off`): rigid Coulomb contact has two solutions there (Painleve's
  indeterminacy, a negative normal compliance of the sliding contact), and the
  sliding one exists only because its friction force presses the point into the
  ground; a point the torques lift has no load to slide under. (The flat-foot gait's
  rear toe at its planned lift-off: held sticking it would pull, released it rises,
  held sliding it would press 100 N into the ground.)

**Touch-down**: a heel or toe off the ground that ends a step below the ground is
localised by bisection on the fraction of the step (:data:`TOUCH_TOL`); the step is cut
there and an inelastic impact (eqs. (3)-(6), the KKT impulse form) closes the point.
The contacts after it are chosen over the impact and the control period after it
(:func:`solve_impact` with ``step``): a contact opens where both its impulse and its
impulse over that period (impact and forces together) would pull, so a loaded foot is
not released by a nearly impactless landing. A point that reaches
the ground slower than :data:`IMPACT_SPEED` is no impact: the step holds it among the
contacts chosen by complementarity (:func:`choose_points`), its approach stopped by the
step's impulse.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field, replace
from itertools import combinations

import numpy as np
import pinocchio as pin

from bipedopt.dynamics.contact import Contact
from bipedopt.gait.catalog import SIDES

POINTS = (("left", "heel"), ("left", "toe"), ("right", "heel"), ("right", "toe"))
"""The foot points that can touch the ground, in the order of the recorded flags."""
TOUCH_TOL = 1e-10
"""Height [m] to which bisection localises a touch-down (the impact happens at most this
far above the ground)."""
FORCE_TOL = 1e-6
"""Normal force [N] (or impulse [N.s]) below -FORCE_TOL opens a contact; friction is
checked to this margin. The plan's landings are nearly impactless (impulses of 1e-6 N.s
and less): numerically zero impulses must not decide which contacts hold."""
MAX_ACTIVE_SET = 12
"""Active-set passes per step (each changes one contact)."""

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@dataclass(frozen=True)
class FootContact:
    """One foot on the ground.

    Attributes:
        side: ``"left"`` or ``"right"``.
        points: the points on the ground, ``{"heel"}``, ``{"toe"}`` or both (flat).
        anchor: where the contact rows were when the contact closed: (x, z) of the point,
            or (x, z, pitch) of the sole for a flat foot [m, rad].
        slide: 0 sticking; +1 / -1 sliding, the friction force along +x / -x.
    """

    side: str
    points: frozenset
    anchor: np.ndarray
    slide: int = 0

    @functools.cached_property
    def kind(self) -> str:
        """``"flat"``, ``"heel"`` or ``"toe"``."""
        return "flat" if len(self.points) == 2 else next(iter(self.points))

    @property
    def contact(self) -> Contact:
        """The :class:`~bipedopt.dynamics.contact.Contact` of this foot."""
        return Contact(self.side, self.kind)

    @functools.cached_property
    def dim(self) -> int:
        """Wrench components: 3 flat, 2 point."""
        return 3 if self.kind == "flat" else 2

    @functools.cached_property
    def rows(self) -> int:
        """Constraint rows: the components less the tangential one when sliding."""
        return self.dim - (1 if self.slide else 0)

    @functools.cached_property
    def key(self) -> tuple:
        """(side, kind, slide): what the contact's KKT rows depend on (not the anchor)."""
        return self.side, self.kind, self.slide


@dataclass
class Kinematics:
    """Pinocchio's terms at one state (q, v): M, n = C v + g, frame placements and Jacobians.

    Attributes:
        q, v: the state.
        M: mass matrix (nv x nv), both triangles.
        nle: n(q, v) [N, N.m].
        frames: frame id -> (position (3,), pitch [rad], 6 x nv Jacobian in world axes).
        ground: the ground height [m] as a function of x [m].
        drift: frame id -> its classical acceleration at zero joint acceleration,
            ``Jdot v`` (6,) in world axes [m/s^2, rad/s^2].

    The terms derived from these (a foot's contact rows, the KKT matrix of a contact set)
    depend on the state alone; they are computed once per state, on first use, and kept
    in ``cache`` (the functions of this module read them there).
    """

    q: np.ndarray
    v: np.ndarray
    M: np.ndarray
    nle: np.ndarray
    frames: dict
    ground: object = None
    drift: dict = field(default_factory=dict)
    cache: dict = field(default_factory=dict, repr=False)


def symmetric(M: np.ndarray) -> np.ndarray:
    """The full matrix of pin.crba's upper triangle (a new array)."""
    return np.where(_lower(M.shape[0]), M.T, M)


@functools.cache
def _lower(n: int) -> np.ndarray:
    """The mask of the strict lower triangle of an n x n matrix."""
    return np.tril(np.ones((n, n), dtype=bool), -1)


def flat_ground(x: float) -> float:
    """The level ground, z = 0."""
    return 0.0


def kinematics(robot, data, q, v, ground=flat_ground) -> Kinematics:
    """The :class:`Kinematics` of (q, v) for the robot's foot frames over ``ground``."""
    model = robot.model
    pin.computeJointJacobians(model, data, q)
    M = symmetric(pin.crba(model, data, q))
    nle = pin.nonLinearEffects(model, data, q, v).copy()
    pin.forwardKinematics(model, data, q, v, _zeros(model.nv))
    frames, drift = {}, {}
    for side in SIDES:
        for fid in robot.frame_ids[side].values():
            position, pitch = _placement(model, data, fid)
            frames[fid] = (position, pitch, pin.getFrameJacobian(model, data, fid, _LWA))
            drift[fid] = pin.getFrameClassicalAcceleration(model, data, fid, _LWA).vector
    return Kinematics(q, v, M, nle, frames, ground, drift)


@functools.cache
def _zeros(n: int) -> np.ndarray:
    """A zero vector of length n (read only)."""
    out = np.zeros(n)
    out.flags.writeable = False
    return out


def _placement(model, data, fid: int) -> tuple[np.ndarray, float]:
    """A frame's position (3,) [m] and pitch [rad] from the joint placements in ``data``.

    The frame's placement is updated in ``data`` (``pin.updateFramePlacement``); its
    homogeneous matrix is read once (a new array).
    """
    H = pin.updateFramePlacement(model, data, fid).homogeneous
    return H[:3, 3].copy(), math.atan2(H[0, 2], H[0, 0])


def _point_frames(robot) -> list[int]:
    """The frame ids of :data:`POINTS`."""
    return [robot.frame_ids[side][point] for side, point in POINTS]


def heights(robot, data, q, ground) -> np.ndarray:
    """Height above the ground [m] of every point of :data:`POINTS` at q."""
    model = robot.model
    pin.forwardKinematics(model, data, q)
    out = np.empty(len(POINTS))
    for k, fid in enumerate(_point_frames(robot)):
        p = pin.updateFramePlacement(model, data, fid).translation
        out[k] = p[2] - ground(p[0])
    return out


def point_heights(robot, kin: Kinematics):
    """Heights [m] (4,) and Jacobian z rows (4 x nv) of :data:`POINTS` at ``kin``'s state.

    Computed once per state (the arrays are ``kin``'s: not to be written to).
    """
    out = kin.cache.get("points")
    if out is None:
        frames = [kin.frames[fid] for fid in _point_frames(robot)]
        out = kin.cache["points"] = (
            np.array([pos[2] - kin.ground(pos[0]) for pos, _, _ in frames]),
            np.array([J[2] for _, _, J in frames]))
    return out


def foot_rows(robot, kin: Kinematics, foot: FootContact):
    """A foot's contact rows: (Jacobian rows (dim x nv), their values (dim,)).

    Flat: the sole point's x, z and the foot's pitch; a point: its x, z. The arrays are
    ``kin``'s (computed once per state): not to be written to.
    """
    key = ("rows", foot.side, foot.kind)
    out = kin.cache.get(key)
    if out is None:
        pos, pitch, J = kin.frames[_row_frame(robot, foot)]
        if foot.kind == "flat":
            out = J[0:5:2], np.array([pos[0], pos[2], pitch])  # rows x, z, pitch
        else:
            out = J[0:3:2], np.array([pos[0], pos[2]])  # rows x, z
        kin.cache[key] = out
    return out


def _row_frame(robot, foot: FootContact) -> int:
    """The frame of a foot's contact rows: the sole point of a flat foot, else the point."""
    return robot.frame_ids[foot.side]["sole" if foot.kind == "flat" else foot.kind]


def project(robot, data, kin: Kinematics, feet, q) -> np.ndarray:
    r"""``q`` moved back onto the held contacts: one Gauss-Newton step in the mass metric.

    .. math::

        q \leftarrow q - M^{-1} G^\top (G M^{-1} G^\top)^{-1} \phi(q)

    with G the held rows at the step's start (``kin``) and phi their drift from the
    anchors at q (a sliding foot: its normal rows only). Semi-implicit Euler keeps
    ``G v = 0`` but moves a held point by O(h^2 |v|^2) per step (microns at walking
    speeds); one step takes that back to O(h |v|) of it.
    """
    if not feet:
        return q
    model = robot.model
    pin.forwardKinematics(model, data, q)
    drift = []
    for foot in feet:
        p, pitch = _placement(model, data, _row_frame(robot, foot))
        value = np.array([p[0], p[2], pitch] if foot.kind == "flat" else [p[0], p[2]])
        drift.append((value - foot.anchor)[1 if foot.slide else 0:])
    # [[M, -G^T], [G, 0]] [dq; y] = [0; phi] gives dq = M^-1 G^T (G M^-1 G^T)^-1 phi: the
    # step's KKT matrix without friction (mu = 0: B = G^T)
    K = _kkt_matrix(robot, kin, feet, 0.0)
    nv = kin.M.shape[0]
    rhs = np.zeros(K.shape[0])
    rhs[nv:] = np.concatenate(drift)
    return q - np.linalg.solve(K, rhs)[:nv]


def close_foot(robot, kin: Kinematics, side: str, points) -> FootContact | None:
    """The contact of ``side`` with ``points`` down (None: none).

    Anchored where it is along the ground, on the ground: a point at height
    ``max(z, ground)``, a flat sole at the ground with zero pitch (level ground under the
    foot), so a contact that closes a little low is lifted back by :func:`project`.
    """
    points = frozenset(points)
    if not points:
        return None
    foot = FootContact(side, points, np.zeros(3 if len(points) == 2 else 2))
    anchor = foot_rows(robot, kin, foot)[1].copy()
    ground = kin.ground(anchor[0])
    if foot.kind == "flat":
        anchor[1:] = ground, 0.0
    else:
        anchor[1] = max(anchor[1], ground)
    return FootContact(side, points, anchor)


@dataclass
class StepSolution:
    """The KKT solution of one time step (see the module docstring).

    Attributes:
        v_plus: velocity at the end [m/s, rad/s].
        forces: per foot (in contact order) its wrench in contact coordinates [N, N.m].
        feet: the contacts the solution holds (after the active set).
        events: (kind, side, point) of the contact changes the active set made:
            ``"liftoff"``, ``"slip"``, ``"stick"``.
    """

    v_plus: np.ndarray
    forces: list
    feet: list
    events: list = field(default_factory=list)


def _solve_kkt(robot, kin: Kinematics, feet, tau, h: float, mu: float,
               period: float | None = None):
    """v+ and the feet's wrenches of one step of length h with contacts ``feet`` held.

    ``period``: the control period [s] over which a held contact's velocity is removed
    (:func:`solve_step`); None: over the step.
    """
    rhs_v = kin.M @ kin.v + h * (robot.S.T @ tau - kin.nle)
    v_plus, impulses = _contact_kkt(robot, kin, feet, rhs_v, mu,
                                    _held_target(robot, kin, feet, h, period))
    return v_plus, [i / h for i in impulses]


def _held_target(robot, kin: Kinematics, feet, h: float, period: float | None):
    r"""The held rows' velocity at the end of a step of length h: ``G v+`` [m/s, rad/s].

    .. math::

        G v^+ = -h \dot G v + (1 - h / T) G v

    The contact acceleration ``G a + Gdot v = -G v / T`` of the controller's rows
    (:mod:`bipedopt.simulate.controller`), T the control period: the velocity a held
    contact has at the step's start (the O(h^2) end velocity of the step before) is
    removed at the control rate whatever the step's length, so a step cut short by a
    touch-down applies the forces the controller planned. ``period`` None (or h = T):
    ``G v+ = -h Gdot v``, all of it removed in this step.
    """
    target = -h * held_drift(robot, kin, feet)
    if period is None or h == period or not feet:
        return target
    return target + (1.0 - h / period) * held_velocity(robot, kin, feet)


def foot_drift(robot, kin: Kinematics, foot: FootContact) -> np.ndarray:
    """``Jdot v`` of a foot's contact rows (:func:`foot_rows`) [m/s^2, rad/s^2]."""
    acc = kin.drift[_row_frame(robot, foot)]
    return acc[0:5:2] if foot.kind == "flat" else acc[0:3:2]


def held_drift(robot, kin: Kinematics, feet) -> np.ndarray:
    """``Jdot v`` of the held rows of ``feet`` (a sliding foot: its normal rows), stacked."""
    if not feet:
        return np.zeros(0)
    return np.concatenate([foot_drift(robot, kin, f)[1 if f.slide else 0:] for f in feet])


def held_velocity(robot, kin: Kinematics, feet) -> np.ndarray:
    """``G v`` of the held rows of ``feet`` at ``kin``'s state (a sliding foot: normal rows)."""
    return np.concatenate([foot_rows(robot, kin, f)[0][1 if f.slide else 0:] @ kin.v
                           for f in feet])


def step_velocity_line(robot, kin: Kinematics, feet, tau, h: float, mu: float,
                       period: float | None = None):
    """(v0, v1): the end velocity of a step of length theta h with ``feet`` held is v0 + theta v1.

    The step's right side ``(M v + theta h (S^T Gamma - n), -theta h Jdot v + (1 -
    theta h / T) G v)`` (:func:`_held_target`, T = ``period``) is affine in theta and its
    KKT matrix does not depend on theta: two solves give the velocity at every fraction
    (the bisection of a touch-down evaluates some forty).
    """
    if period is None or not feet:
        v0, _ = _contact_kkt(robot, kin, feet, kin.M @ kin.v, mu)
        v1, _ = _contact_kkt(robot, kin, feet, h * (robot.S.T @ tau - kin.nle), mu,
                             -h * held_drift(robot, kin, feet))
        return v0, v1
    Gv = held_velocity(robot, kin, feet)
    v0, _ = _contact_kkt(robot, kin, feet, kin.M @ kin.v, mu, Gv)
    v1, _ = _contact_kkt(robot, kin, feet, h * (robot.S.T @ tau - kin.nle), mu,
                         -h * held_drift(robot, kin, feet) - (h / period) * Gv)
    return v0, v1


def sticking_impact_velocity(robot, kin: Kinematics, feet) -> np.ndarray:
    """The velocity after an impact (eq. (3)) at ``kin``'s state, ``feet`` held sticking.

    Every foot of ``feet`` sticks, whatever its friction state there.
    """
    return _impact_kkt(robot, kin, [replace(f, slide=0) for f in feet], 0.0)[0]


def _impact_kkt(robot, kin: Kinematics, feet, mu: float):
    """v+ and the feet's impulses of an impact (eq. (3)) with contacts ``feet``."""
    return _contact_kkt(robot, kin, feet, kin.M @ kin.v, mu)


def _contact_kkt(robot, kin: Kinematics, feet, rhs_v, mu: float, rhs_c=None):
    """Solve ``M v+ - B Lambda = rhs_v``, ``G v+ = rhs_c`` (module docstring; default 0).

    Returns v+ and per foot its impulse in contact coordinates (a sliding foot's
    tangential one is s mu times its normal one).
    """
    nv = kin.M.shape[0]
    if not feet:
        return np.linalg.solve(kin.M, rhs_v), []
    K = _kkt_matrix(robot, kin, feet, mu)
    rhs = np.zeros(K.shape[0])
    rhs[:nv] = rhs_v
    if rhs_c is not None:
        rhs[nv:] = rhs_c
    z = np.linalg.solve(K, rhs)
    out, start = [], nv
    for foot in feet:
        size = foot.rows
        part = z[start:start + size]
        start += size
        if foot.slide:  # (f_x, f_z[, m_y]) with f_x = s mu f_z
            part = np.concatenate([[foot.slide * mu * part[0]], part])
        out.append(part)
    return z[:nv], out


def _kkt_matrix(robot, kin: Kinematics, feet, mu: float) -> np.ndarray:
    """The KKT matrix ``[[M, -B], [G, 0]]`` of the contacts ``feet`` at ``kin``'s state.

    It depends on the feet's sides, points and sliding states only (not their anchors):
    it is made once per state and contact set (the step, the projection, the active
    set's trials and the bisection of a touch-down solve with the same one).
    """
    sliding = any(f.slide for f in feet)
    key = ("kkt", mu if sliding else None, *(f.key for f in feet))
    K = kin.cache.get(key)
    if K is not None:
        return K
    nv = kin.M.shape[0]
    m = sum(foot.rows for foot in feet)
    K = np.zeros((nv + m, nv + m))
    K[:nv, :nv] = kin.M
    start = nv
    for foot in feet:
        J, _ = foot_rows(robot, kin, foot)
        if foot.slide:  # B = J_n^T + s mu J_t^T e_z^T, G = J_n
            G = J[1:]
            B = G.T.copy()
            B[:, 0] += foot.slide * mu * J[0]
        else:
            G, B = J, J.T
        K[:nv, start:start + len(G)] = -B
        K[start:start + len(G), :nv] = G
        start += len(G)
    kin.cache[key] = K
    return K


def point_normals(robot, kin: Kinematics, foot: FootContact, force) -> dict[str, float]:
    """Each ground point's normal force [N] of a foot's wrench.

    A flat foot's ``(f_z, m_y)`` at the sole point splits between heel and toe (lever
    arms r along x from the sole point; the points lie on the sole line):
    ``f_h + f_t = f_z`` and ``-r_h f_h - r_t f_t = m_y``.
    """
    if foot.kind != "flat":
        return {foot.kind: float(force[1])}
    ids = robot.frame_ids[foot.side]
    sole = kin.frames[ids["sole"]][0]
    r_h = kin.frames[ids["heel"]][0][0] - sole[0]
    r_t = kin.frames[ids["toe"]][0][0] - sole[0]
    f_heel = (force[2] + r_t * force[1]) / (r_t - r_h)
    return {"heel": float(f_heel), "toe": float(force[1] - f_heel)}


def tangential_velocity(robot, kin: Kinematics, foot: FootContact, v) -> float:
    """Velocity along x [m/s] of a foot's contact row under velocity v."""
    return float(foot_rows(robot, kin, foot)[0][0] @ v)


def _opening(robot, kin, feet, forces, relief=None):
    """(index, point, force) of the most negative normal force, or None.

    ``relief``: per foot a second wrench (an impact's impulse over the step after it,
    :func:`solve_impact`); a point then opens only where both pull.
    """
    worst = None
    for i, (foot, force) in enumerate(zip(feet, forces, strict=True)):
        spare = ({} if relief is None or relief[i] is None
                 else point_normals(robot, kin, foot, relief[i]))
        for point, fn in point_normals(robot, kin, foot, force).items():
            if (fn < -FORCE_TOL and spare.get(point, -math.inf) < -FORCE_TOL
                    and (worst is None or fn < worst[2])):
                worst = (i, point, fn)
    return worst


def _outside_cone(wrench, mu: float, relief=None) -> bool:
    """Whether a wrench's ``|f_x| <= mu f_z`` fails (with ``relief``: both wrenches')."""
    return (abs(wrench[0]) > mu * wrench[1] + FORCE_TOL
            and (relief is None or abs(relief[0]) > mu * relief[1] + FORCE_TOL))


def _friction_change(robot, kin, feet, forces, v_plus, mu, slipped):
    """(index, new slide, event) of the first friction change, or None.

    A foot that started sliding in this step (``slipped``: its sides) does not stick
    again in the same step (the stick and slip tests cannot then alternate).
    """
    for i, (foot, force) in enumerate(zip(feet, forces, strict=True)):
        if not foot.slide and abs(force[0]) > mu * force[1] + FORCE_TOL:
            return i, int(np.sign(force[0])), "slip"
        if (foot.slide and foot.side not in slipped
                and foot.slide * tangential_velocity(robot, kin, foot, v_plus) >= 0.0):
            return i, 0, "stick"
    return None


def solve_step(robot, kin: Kinematics, feet, tau, h: float, mu: float,
               touching=(), period: float | None = None) -> StepSolution:
    """One time step of length h [s] from ``kin``'s state under torque ``tau`` (held).

    ``period``: the control period [s]; a held contact's velocity is removed at its rate
    (:func:`_held_target`). None: within the step.

    Where a normal force would be negative, or points off the ground rest on it
    (``touching``: at the ground without approaching velocity), the points held are
    chosen by :func:`choose_points` among the held and touching ones (the largest set
    whose forces push and whose released points do not sink); then sliding starts where
    the friction cone would be left and sliding contacts that stop stick again (module
    docstring).
    """
    feet, events, slipped = list(feet), [], set()

    def solve(fs):
        return _solve_kkt(robot, kin, fs, tau, h, mu, period)

    v_plus, forces = solve(feet)
    for _ in range(MAX_ACTIVE_SET):
        if touching or _opening(robot, kin, feet, forces) is not None:
            before, sliding = _points(feet), {f.side for f in feet if f.slide}
            feet, (v_plus, forces) = choose_points(robot, kin, feet, before | set(touching),
                                                   solve, mu, lift_first=True)
            after = _points(feet)
            slipped |= {f.side for f in feet if f.slide}  # (chosen sliding: no stick now)
            events += [("liftoff", side, point) for side, point in sorted(before - after)]
            events += [("touchdown", side, point) for side, point in sorted(after - before)]
            events += [("slip", f.side, f.kind) for f in feet
                       if f.slide and f.side not in sliding]
            touching = ()
        change = _friction_change(robot, kin, feet, forces, v_plus, mu, slipped)
        if change is None:
            break
        i, slide, event = change
        if event == "slip":
            lifted = _lifting_off(robot, kin, feet, [i], solve)
            if lifted is not None:
                events += [("liftoff", feet[i].side, p) for p in sorted(feet[i].points)]
                feet, (v_plus, forces) = lifted
                continue
            slipped.add(feet[i].side)
        feet[i] = replace(close_foot(robot, kin, feet[i].side, feet[i].points), slide=slide)
        events.append((event, feet[i].side, feet[i].kind))
        v_plus, forces = solve(feet)
    return StepSolution(v_plus, forces, feet, events)


def _lifting_off(robot, kin, feet, indices, solve, mu=None, released=()):
    """``feet`` without the feet at ``indices`` and solve's result, if their points rise.

    The rule for a sticking contact that could be held only sliding (module
    docstring): where releasing it leaves each of its points rising (normal velocity
    >= -VELOCITY_TOL) it lifts off rather than slides. With ``mu`` the rest must stay
    admissible (:func:`_admissible`, ``released`` the points already let go); None if
    the rule does not apply.
    """
    gone = {(feet[k].side, p) for k in indices for p in feet[k].points}
    trial = [f for k, f in enumerate(feet) if k not in indices]
    result = solve(trial)
    if mu is None:
        ok = _released_rise(robot, kin, gone, result[0])
    else:
        ok = _admissible(robot, kin, trial, result, set(released) | gone, mu)
    return (trial, result) if ok else None


def _points(feet) -> set:
    return {(f.side, p) for f in feet for p in f.points}


VELOCITY_TOL = 1e-9
"""A released point's normal velocity [m/s] below -VELOCITY_TOL sinks into the ground."""
IMPACT_SPEED = 1e-6
"""A point reaching the ground faster than this [m/s] impacts; slower, it comes to rest
on it under contact forces (``touching`` of :func:`solve_step`)."""


def choose_points(robot, kin: Kinematics, feet, candidates, solve, mu: float,
                  free=None, relief=None, lift_first: bool = False):
    """The contacts on a subset of ``candidates`` that meets the contact conditions.

    The rigid-contact complementarity, by enumeration (at most 4 points: 16 subsets):
    the held points' normal forces (or impulses) are >= 0 and every released point's
    normal velocity after the step is >= 0. The largest such subset is taken (of equal
    sizes, the first in :data:`POINTS` order), each subset tried sticking, then with the
    feet that leave the friction cone or pull sliding (friction against their velocity
    before, :func:`slide_direction`). A foot whose points do not change keeps its
    contact (anchor, sliding state). Where no subset qualifies, the points are released
    one at a time, the most negative force first.

    Args:
        robot: the biped.
        kin: the state's terms.
        feet: the contacts before.
        candidates: (side, point) pairs that may be held.
        solve: feet -> (v_plus, forces), the step or impact map.
        mu: friction coefficient.
        free: the sides whose friction is checked and that may slide (default: both);
            an impact keeps the feet that were on the ground sticking (eq. (3)).
        relief: feet -> per foot a second wrench (or None) that also admits a held
            point or a sticking foot (:func:`solve_impact`: the impulse over the
            impact and the step after it); a point is then released only where both
            pull, a foot slides only where both leave the cone.
        lift_first: a foot that would start sliding (its sticking force pulls or
            leaves the cone) is released instead where its points, released, rise and
            the rest stays admissible (the time step: :func:`_lifting_off`).

    Returns:
        (the feet held, solve's result for them).
    """
    candidates = [p for p in POINTS if p in set(candidates)]
    by_side = {f.side: f for f in feet}
    for size in range(len(candidates), -1, -1):
        for subset in combinations(candidates, size):
            released = set(candidates) - set(subset)
            trial = _feet_of(robot, kin, by_side, set(subset))
            result = solve(trial)
            spare = None if relief is None else relief(trial)
            if _admissible(robot, kin, trial, result, released, mu, free, spare):
                return trial, result
            trial = _sliding_where_needed(robot, kin, trial, result, mu, free, spare)
            if trial is not None:
                result = solve(trial)
                spare = None if relief is None else relief(trial)
                if _admissible(robot, kin, trial, result, released, mu, free, spare):
                    starting = [k for k, f in enumerate(trial) if f.slide
                                and not getattr(by_side.get(f.side), "slide", 0)]
                    lifted = (_lifting_off(robot, kin, trial, starting, solve, mu, released)
                              if lift_first and starting else None)
                    return (trial, result) if lifted is None else lifted
    trial = list(feet)
    result = solve(trial)
    while (worst := _opening(robot, kin, trial, result[1],
                             None if relief is None else relief(trial))) is not None:
        i, point, _ = worst
        new = close_foot(robot, kin, trial[i].side, trial[i].points - {point})
        trial[i:i + 1] = [] if new is None else [new]
        result = solve(trial)
    return trial, result


def _admissible(robot, kin, feet, result, released, mu, free=None, relief=None) -> bool:
    """Forces push, sticking forces lie in the cone (sides ``free``), released points rise.

    ``relief``: per foot a second wrench admitting a point or a cone where the first
    fails (:func:`choose_points`).
    """
    v_plus, forces = result
    if _opening(robot, kin, feet, forces, relief) is not None:
        return False
    if any(not f.slide and (free is None or f.side in free)
           and _outside_cone(w, mu, None if relief is None else relief[k])
           for k, (f, w) in enumerate(zip(feet, forces, strict=True))):
        return False
    return _released_rise(robot, kin, released, v_plus)


def slide_direction(robot, kin: Kinematics, foot: FootContact, force) -> int:
    """The friction force's sign on a foot that slides.

    Against the foot's velocity before, or (at rest) the sign of the force that sticking
    would need.
    """
    v_t = tangential_velocity(robot, kin, foot, kin.v)
    if abs(v_t) > VELOCITY_TOL:
        return -int(np.sign(v_t))
    return int(np.sign(force[0])) or 1


def _sliding_where_needed(robot, kin, feet, result, mu, free=None, relief=None):
    """``feet`` (of sides ``free``) that pull or leave the cone made sliding; None if none.

    ``relief``: per foot a second wrench; a foot is made sliding only where both fail.
    """
    out, changed = [], False
    for k, (f, w) in enumerate(zip(feet, result[1], strict=True)):
        spare = None if relief is None else relief[k]
        bad = (free is None or f.side in free) and (
            _opening(robot, kin, [f], [w], None if spare is None else [spare]) is not None
            or _outside_cone(w, mu, spare))
        if bad and not f.slide:
            f = replace(f, slide=slide_direction(robot, kin, f, w))
            changed = True
        out.append(f)
    return out if changed else None


def _feet_of(robot, kin, by_side, points: set) -> list:
    out = []
    for side in SIDES:
        held = frozenset(p for s, p in points if s == side)
        old = by_side.get(side)
        if old is not None and old.points == held:
            out.append(old)
        elif held:
            out.append(close_foot(robot, kin, side, held))
    return out


def _released_rise(robot, kin, released, v_plus) -> bool:
    """Whether every released point's normal velocity is >= -VELOCITY_TOL under v_plus."""
    for side, point in released:
        J = kin.frames[robot.frame_ids[side][point]][2]
        if J[2] @ v_plus < -VELOCITY_TOL:
            return False
    return True


@dataclass
class ImpactSolution:
    """An inelastic impact: the velocity after it and the impulses.

    Attributes:
        v_plus: velocity after [m/s, rad/s].
        feet: the contacts after the impact.
        impulses: per foot of ``feet`` its impulse in contact coordinates [N.s, N.m.s].
        events: (kind, side, point): ``"liftoff"`` of points whose impulse would pull,
            ``"slip"`` where an impulse leaves the friction cone (the impact is sticking).
    """

    v_plus: np.ndarray
    feet: list
    impulses: list
    events: list


def solve_impact(robot, kin: Kinematics, feet, mu: float, candidates=None,
                 step=None) -> ImpactSolution:
    r"""The impact map (eq. (3)) at ``kin``'s state, the contacts chosen by complementarity.

    .. math::

        \begin{bmatrix} M & -J^\top \\ J & 0 \end{bmatrix}
        \begin{bmatrix} v^+ \\ i \end{bmatrix} =
        \begin{bmatrix} M v^- \\ 0 \end{bmatrix}

    The contacts after it are the largest subset of ``candidates`` (default: the points
    of ``feet``) whose normal impulses are >= 0 and whose released points do not sink
    (:func:`choose_points`). Without ``step`` (a push): a landing foot whose sticking
    impulse would leave the friction cone (or pull) slides; the feet already on the
    ground stick, a ``slip`` event reporting an impulse of theirs outside the cone.

    With ``step = (tau, h)``, the torques held over a step of length h [s] after the
    impact (a touch-down), the forces of that step count too: the impulse over the
    impact and the step, ``Lambda = i + h lambda``, is one KKT solve from v- (the
    impact inside the step, as in Moreau's time-stepping). Where a foot's Lambda lies
    in its friction cone, a point of it is held where i or Lambda pushes, and the foot
    sticks: an impact releases a loaded point only if its pull exceeds the point's load
    over the step. A foot whose Lambda leaves the cone would have to slide to stay: the
    rigid impact's impulses decide for it, as without ``step``. The feet on the ground
    keep their friction state through the impact (a sticking one sticks, eq. (3); a
    sliding one slides, its impulse ``s mu i_n``), a ``slip`` event reporting a
    sticking one whose i leaves the cone (and Lambda, where it is used). Where the
    impulses dominate the forces (a hard landing) this is the rigid impact's own
    choice; at a nearly impactless landing (1e-3 N.s on a point carrying 100 N, 0.1
    N.s over a 1 ms step) an impulse that would pull a loaded foot off the ground for
    microseconds no longer does.
    """
    landing = {side for side, point in set(candidates or ()) - _points(feet)}
    relief = None
    if step is None:
        feet = [replace(f, slide=0) for f in feet]
    else:
        relief = functools.partial(_impulses_over_step, robot, kin, *step, mu)
    candidates = _points(feet) if candidates is None else set(candidates)
    feet, (v_plus, impulses) = choose_points(
        robot, kin, feet, candidates, lambda fs: _impact_kkt(robot, kin, fs, mu), mu,
        free=landing, relief=relief)
    over_step = [None] * len(feet) if relief is None else relief(feet)
    events = [("liftoff", side, point) for side, point in sorted(candidates - _points(feet))]
    events += [("slip", f.side, f.kind)
               for f, imp, spare in zip(feet, impulses, over_step, strict=True)
               if (f.slide and f.side in landing)
               or (not f.slide and _outside_cone(imp, mu, spare))]
    return ImpactSolution(v_plus, feet, impulses, events)


def _impulses_over_step(robot, kin: Kinematics, tau, h: float, mu: float, feet) -> list:
    """Per foot ``Lambda / h`` of an impact and the step of length h after it, or None.

    One KKT solve: the step from the velocity before the impact holding ``feet``, its
    impulse Lambda the impact's and the step's forces' together (:func:`solve_impact`).
    None for a foot whose Lambda leaves the friction cone (it would not stick).
    """
    return [None if _outside_cone(w, mu) else w
            for w in _solve_kkt(robot, kin, feet, tau, h, mu)[1]]


def sole_wrenches(robot, kin: Kinematics, feet, forces) -> dict[str, np.ndarray]:
    """Each foot's wrench ``(f_x, f_z, m_y)`` at its ``<side>_sole`` frame, world axes.

    A point force f at p moves to the sole point s with ``m_y = (p_z - s_z) f_x -
    (p_x - s_x) f_z`` (as :func:`bipedopt.dynamics.contact.transfer_with_levers`).
    """
    out = {side: np.zeros(3) for side in SIDES}
    for foot, f in zip(feet, forces, strict=True):
        if foot.kind == "flat":
            out[foot.side] = np.array(f, dtype=float)
            continue
        ids = robot.frame_ids[foot.side]
        r = kin.frames[ids[foot.kind]][0] - kin.frames[ids["sole"]][0]
        out[foot.side] = np.array([f[0], f[1], r[2] * f[0] - r[0] * f[1]])
    return out


__all__ = ["IMPACT_SPEED", "POINTS", "TOUCH_TOL", "FootContact", "Kinematics",
           "choose_points", "close_foot", "flat_ground", "heights", "kinematics", "project",
           "solve_impact", "solve_step", "sole_wrenches", "step_velocity_line",
           "sticking_impact_velocity"]
