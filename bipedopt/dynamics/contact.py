"""Ground contacts of a planar biped: Jacobians, drifts and impact maps.

A foot touches the ground in one of three ways (paper §3.2, Appendix A):

* ``"flat"``: the whole sole; 3 constraints -- the sole point's x and z velocity and
  the foot's angular velocity about y (eqs. (A9)-(A12));
* ``"heel"``: 2 constraints -- the heel point's x and z velocity (eqs. (A1)-(A4));
* ``"toe"``: 2 constraints -- the toe point's x and z velocity (eqs. (A5)-(A8)).

All rows are in world axes (Pinocchio ``LOCAL_WORLD_ALIGNED``). The matching contact
wrench ``lambda`` is ``(f_x, f_z, m_y)`` for a flat foot -- force [N] at the sole point
and moment [N.m] about +y -- and ``(f_x, f_z)`` [N] at the heel or toe point. Rows (and
wrench components) are stacked contact by contact in the order of the contact set.

Pinocchio's +y points *into* the paper's figures (x forward, z up), so the paper's
moment ``M`` about its z_0 axis is ``-m_y`` and its angles are ``-pitch``.

Numeric functions use Pinocchio; the ``*_function`` variants return CasADi Functions
built from a :class:`bipedopt.dynamics.symbolic.SymbolicModel`.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import casadi as ca
import numpy as np
import pinocchio as pin

from bipedopt.exceptions import ChoiceError, DimensionError, ParameterError
from bipedopt.robot.biped import SIDES, Biped

KINDS = ("flat", "heel", "toe")
_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_ROWS = {"flat": (0, 2, 4), "heel": (0, 2), "toe": (0, 2)}  # rows of a 6 x nv frame Jacobian
_COMPONENTS = {"flat": ("fx", "fz", "my"), "heel": ("fx", "fz"), "toe": ("fx", "fz")}


@dataclass(frozen=True)
class Contact:
    """One foot's contact with the ground.

    Attributes:
        side: ``"left"`` or ``"right"``.
        kind: ``"flat"``, ``"heel"`` or ``"toe"``.
    """

    side: str
    kind: str

    def __post_init__(self):
        if self.side not in SIDES:
            raise ChoiceError("foot side", self.side, SIDES)
        if self.kind not in KINDS:
            raise ChoiceError("contact kind", self.kind, KINDS)

    @property
    def dim(self) -> int:
        """Number of constraints (and wrench components): 3 flat, 2 heel/toe."""
        return len(_ROWS[self.kind])

    @property
    def role(self) -> str:
        """Foot frame role whose motion is constrained: ``"sole"``, ``"heel"`` or ``"toe"``."""
        return "sole" if self.kind == "flat" else self.kind

    @property
    def components(self) -> tuple[str, ...]:
        """Names of the wrench components: ``("fx", "fz", "my")`` or ``("fx", "fz")``."""
        return _COMPONENTS[self.kind]

    def __str__(self) -> str:
        return f"{self.side}:{self.kind}"


ContactSet = tuple[Contact, ...]
"""Contacts in row order; at most one per foot."""


def contact_set(contacts) -> ContactSet:
    """Normalize a description of the feet on the ground into a :data:`ContactSet`.

    Args:
        contacts: a :class:`Contact`, a mapping ``{side: kind}`` (a kind of ``None``
            means that foot is off the ground; e.g. ``{"left": "flat", "right": "toe"}``),
            a string ``"left:flat,right:toe"`` or an iterable of :class:`Contact` or
            ``(side, kind)`` pairs. An empty set is a flight phase.

    Returns:
        The contacts, in the order given.

    Raises:
        ChoiceError: unknown side or contact kind.
        ParameterError: a foot appears twice.
    """
    if isinstance(contacts, Contact):
        items: list[Contact] = [contacts]
    elif isinstance(contacts, Mapping):
        items = [Contact(side, kind) for side, kind in contacts.items() if kind is not None]
    elif isinstance(contacts, str):
        items = []
        for part in filter(None, (p.strip() for p in contacts.split(","))):
            side, sep, kind = part.partition(":")
            if not sep:
                raise ParameterError("contacts", contacts, "of the form 'left:flat,right:toe'")
            items.append(Contact(side.strip(), kind.strip()))
    elif isinstance(contacts, Iterable):
        items = [c if isinstance(c, Contact) else Contact(*c) for c in contacts]
    else:
        raise ParameterError("contacts", contacts, "a Contact, {side: kind}, 'side:kind,...' "
                             "or a sequence of Contacts")
    sides = [c.side for c in items]
    if len(set(sides)) != len(sides):
        raise ParameterError("contacts", [str(c) for c in items], "at most one contact per foot",
                             "A foot with heel and toe on the ground is a 'flat' contact.")
    return tuple(items)


def contact_dim(contacts) -> int:
    """Total number of contact constraints nc of a contact set."""
    return sum(c.dim for c in contact_set(contacts))


def contact_slices(contacts) -> dict[str, slice]:
    """Slice of each foot's rows (side -> slice) in the stacked constraints."""
    out, start = {}, 0
    for c in contact_set(contacts):
        out[c.side] = slice(start, start + c.dim)
        start += c.dim
    return out


def contact_frame(robot: Biped, contact: Contact) -> int:
    """Pinocchio frame id of the point constrained by ``contact``."""
    return robot.frame_ids[contact.side][contact.role]


def check_vector(robot: Biped, x, what: str) -> np.ndarray:
    """Return ``x`` as a float array of length nv, or raise :class:`DimensionError`."""
    arr = np.asarray(x, dtype=float)
    if arr.shape != (robot.model.nv,):
        raise DimensionError(what, (robot.model.nv,), arr.shape,
                             f"{what} is a generalized velocity/acceleration of {robot.name} "
                             f"(Pinocchio order {robot.coordinate_names}).")
    return arr


# -- numeric (Pinocchio) ----------------------------------------------------------------


def contact_jacobian(robot: Biped, q, contacts) -> np.ndarray:
    """Contact Jacobian J (nc x nv) in world axes, rows per contact in set order.

    A flat foot contributes the sole point's (v_x, v_z) and the foot's omega_y rows
    (eq. (A11)); a heel or toe contact the (v_x, v_z) rows of that point
    (eqs. (A3), (A7)).

    Args:
        robot: the biped.
        q: configuration (nq,) [m, rad].
        contacts: contact set (see :func:`contact_set`).

    Returns:
        J such that J v stacks the constrained velocities [m/s, rad/s].
    """
    contacts = contact_set(contacts)
    q = robot.check_q(q)
    data = robot.model.createData()
    pin.computeJointJacobians(robot.model, data, q)
    pin.updateFramePlacements(robot.model, data)
    return jacobian_from_data(robot, data, contacts)


def jacobian_from_data(robot: Biped, data: pin.Data, contacts: ContactSet) -> np.ndarray:
    """J from ``data`` after computeJointJacobians + updateFramePlacements."""
    rows = [pin.getFrameJacobian(robot.model, data, contact_frame(robot, c), _LWA)
            [list(_ROWS[c.kind])] for c in contacts]
    return np.vstack(rows) if rows else np.zeros((0, robot.model.nv))


def jacobian_rows(robot: Biped, contacts: ContactSet) -> list[tuple[int, slice, slice]]:
    """Per contact: its frame id, the rows of that frame's Jacobian it constrains, its slice.

    The Jacobian is the 6 x nv frame Jacobian in world axes (``LOCAL_WORLD_ALIGNED``);
    the slice is that contact's rows of J as :func:`jacobian_from_data` stacks them.
    """
    out, start = [], 0
    for c in contacts:
        rows = _ROWS[c.kind]  # evenly spaced: a basic slice (a view; a list index copies)
        step = rows[1] - rows[0] if len(rows) > 1 else 1
        assert rows == tuple(range(rows[0], rows[-1] + 1, step))
        out.append((contact_frame(robot, c), slice(rows[0], rows[-1] + 1, step),
                    slice(start, start + c.dim)))
        start += c.dim
    return out


def sole_levers(robot: Biped, data: pin.Data, contacts) -> dict[str, np.ndarray]:
    """World vectors (side -> (3,)) from the ``<side>_sole`` frame to the contact point [m].

    ``data`` must hold the frame placements (e.g. after ``framesForwardKinematics``).
    """
    out = {}
    for c in contact_set(contacts):
        out[c.side] = (data.oMf[contact_frame(robot, c)].translation
                       - data.oMf[robot.frame_ids[c.side]["sole"]].translation).copy()
    return out


def contact_drift(robot: Biped, q, v, contacts) -> np.ndarray:
    """Contact drift J̇ v (nc,): constrained accelerations at zero joint acceleration.

    The contact constraint in acceleration is ``J a + J̇ v = 0`` (eq. (2); the
    velocity-product terms of eqs. (A4), (A8), (A12)).

    Args:
        robot: the biped.
        q: configuration (nq,).
        v: velocity (nv,).
        contacts: contact set.

    Returns:
        Classical accelerations [m/s^2, rad/s^2] of the constrained points at a = 0.
    """
    contacts = contact_set(contacts)
    q = robot.check_q(q)
    v = check_vector(robot, v, "v")
    model, data = robot.model, robot.model.createData()
    pin.forwardKinematics(model, data, q, v, np.zeros(model.nv))
    pin.updateFramePlacements(model, data)
    out = []
    for c in contacts:
        acc = pin.getFrameClassicalAcceleration(model, data, contact_frame(robot, c), _LWA)
        out.append(acc.vector[list(_ROWS[c.kind])])
    return np.concatenate(out) if out else np.zeros(0)


def contact_motion(robot: Biped, data: pin.Data, q, v, a, contacts):
    """Constrained velocities J v and accelerations J a + J̇ v (nc,) each, in one pass.

    Runs ``forwardKinematics(q, v, a)`` and ``updateFramePlacements`` on ``data`` (so
    ``data.oMf`` holds the frame placements afterwards). Both vanish for a motion that
    keeps the contacts (eqs. (2), (A4), (A8), (A12)).

    Returns:
        ``(velocity, acceleration)`` [m/s, rad/s; m/s^2, rad/s^2], rows per contact in
        set order as in :func:`contact_jacobian`.
    """
    model = robot.model
    pin.forwardKinematics(model, data, q, v, a)
    pin.updateFramePlacements(model, data)
    vel, acc = [], []
    for c in contact_set(contacts):
        fid, rows = contact_frame(robot, c), list(_ROWS[c.kind])
        vel.append(pin.getFrameVelocity(model, data, fid, _LWA).vector[rows])
        acc.append(pin.getFrameClassicalAcceleration(model, data, fid, _LWA).vector[rows])
    empty = np.zeros(0)
    return (np.concatenate(vel) if vel else empty), (np.concatenate(acc) if acc else empty)


def transfer_to_sole(robot: Biped, q, contacts, lam) -> dict[str, np.ndarray]:
    """Each foot's wrench ``(f_x, f_z, m_y)`` at its ``<side>_sole`` frame, world axes.

    A heel or toe force f applied at point p is moved to the sole point s:
    ``m_y = ((p - s) x f)_y = (p_z - s_z) f_x - (p_x - s_x) f_z``.

    Args:
        robot: the biped.
        q: configuration (nq,).
        contacts: contact set.
        lam: stacked contact wrenches (nc,) (forces [N] / impulses [N.s]).

    Returns:
        side -> (3,) array for both sides (zeros for a foot not in ``contacts``).
    """
    contacts = contact_set(contacts)
    lam = np.asarray(lam, dtype=float)
    if lam.shape != (contact_dim(contacts),):
        raise DimensionError("lambda", (contact_dim(contacts),), lam.shape,
                             f"one wrench component per row of {[str(c) for c in contacts]}.")
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, robot.check_q(q))
    return transfer_with_levers(contacts, lam, sole_levers(robot, data, contacts))


def transfer_with_levers(contacts, lam, levers: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """:func:`transfer_to_sole` given the levers of :func:`sole_levers`."""
    out = {side: np.zeros(3) for side in SIDES}
    for c, sl in zip(contacts, contact_slices(contacts).values(), strict=True):
        w = lam[sl]
        if c.kind == "flat":
            out[c.side] = w.copy()
        else:
            r = levers[c.side]  # m_y = ((p - s) x f)_y
            out[c.side] = np.array([w[0], w[1], r[2] * w[0] - r[0] * w[1]])
    return out


def split_by_foot(contacts, lam) -> dict[str, np.ndarray]:
    """Split a stacked vector (nc,) into side -> that foot's components (contact coordinates)."""
    lam = np.asarray(lam, dtype=float)
    return {side: lam[sl].copy() for side, sl in contact_slices(contacts).items()}


def _mass_matrix(robot: Biped, q: np.ndarray) -> np.ndarray:
    M = pin.crba(robot.model, robot.model.createData(), q)
    return np.triu(M) + np.triu(M, 1).T  # pin.crba fills the upper triangle only


@dataclass(frozen=True)
class ImpactResult:
    """Outcome of an inelastic impact (eqs. (3)-(6)).

    Attributes:
        contacts: the contact set after the impact.
        v_minus: velocity before the impact (nv,).
        v_plus: velocity after the impact (nv,).
        impulse: stacked impulses (nc,) in contact coordinates [N.s, N.m.s].
        impulses: side -> that foot's impulse in contact coordinates.
        wrenches: side -> impulse ``(i_x, i_z, i_my)`` at the ``<side>_sole`` frame, world
            axes (zeros for a foot without impulse), comparable across contact kinds.
        energy_loss: kinetic energy lost, ``T(v-) - T(v+) >= 0`` [J].
    """

    contacts: ContactSet
    v_minus: np.ndarray
    v_plus: np.ndarray
    impulse: np.ndarray
    impulses: dict[str, np.ndarray]
    wrenches: dict[str, np.ndarray]
    energy_loss: float


def impact(robot: Biped, q, v_minus, contacts) -> ImpactResult:
    r"""Inelastic impact map: velocity after impact and impulses.

    Solves eq. (3) with the post-impact contact condition (eqs. (4)-(6)):

    .. math::

        \begin{bmatrix} M & -J^\top \\ J & 0 \end{bmatrix}
        \begin{bmatrix} v^+ \\ i \end{bmatrix} =
        \begin{bmatrix} M v^- \\ 0 \end{bmatrix}

    Args:
        robot: the biped.
        q: configuration at the impact (nq,) [m, rad].
        v_minus: velocity just before (nv,).
        contacts: feet on the ground just after the impact, e.g. ``{"left": "flat",
            "right": "toe"}`` for gait 1's landing (eq. (4)).

    Returns:
        The :class:`ImpactResult`.
    """
    contacts = contact_set(contacts)
    q = robot.check_q(q)
    v_minus = check_vector(robot, v_minus, "v_minus")
    nv = robot.model.nv
    M = _mass_matrix(robot, q)
    J = contact_jacobian(robot, q, contacts)
    nc = J.shape[0]
    K = np.block([[M, -J.T], [J, np.zeros((nc, nc))]])  # eq. (3) + J v+ = 0
    sol = np.linalg.solve(K, np.concatenate([M @ v_minus, np.zeros(nc)]))
    v_plus, imp = sol[:nv], sol[nv:]
    loss = 0.5 * (v_minus @ M @ v_minus - v_plus @ M @ v_plus)
    return ImpactResult(contacts, v_minus.copy(), v_plus, imp, split_by_foot(contacts, imp),
                        transfer_to_sole(robot, q, contacts, imp), float(loss))


# -- symbolic (CasADi) ------------------------------------------------------------------


def _symbolic(robot: Biped, sym):
    if sym is None:
        from bipedopt.dynamics.symbolic import SymbolicModel

        sym = SymbolicModel(robot)
    return sym


def _frame_name(robot: Biped, contact: Contact) -> str:
    return robot.model.frames[contact_frame(robot, contact)].name


def _stack(parts, nv: int) -> ca.SX:
    return ca.vertcat(*parts) if parts else ca.SX(0, nv)


def contact_jacobian_function(robot: Biped, contacts, sym=None) -> ca.Function:
    """CasADi Function ``[q] -> [J]`` (nc x nv), the symbolic :func:`contact_jacobian`.

    Args:
        robot: the biped.
        contacts: contact set.
        sym: a :class:`~bipedopt.dynamics.symbolic.SymbolicModel` of ``robot`` (built if
            omitted; pass one to share its expression graph).
    """
    contacts = contact_set(contacts)
    sym = _symbolic(robot, sym)
    q = ca.SX.sym("q", sym.nq)
    parts = [sym.frame_jacobian(_frame_name(robot, c))(q)[list(_ROWS[c.kind]), :]
             for c in contacts]
    return ca.Function("contact_jacobian", [q], [_stack(parts, sym.nv)], ["q"], ["J"])


def contact_drift_function(robot: Biped, contacts, sym=None) -> ca.Function:
    """CasADi Function ``[q, v] -> [drift]`` (nc,), the symbolic :func:`contact_drift`."""
    contacts = contact_set(contacts)
    sym = _symbolic(robot, sym)
    q, v = ca.SX.sym("q", sym.nq), ca.SX.sym("v", sym.nv)
    parts = []
    for c in contacts:
        lin, ang = sym.frame_acceleration(_frame_name(robot, c))(q, v, ca.SX.zeros(sym.nv))
        parts.append(ca.vertcat(lin, ang)[list(_ROWS[c.kind])])
    drift = ca.vertcat(*parts) if parts else ca.SX(0, 1)
    return ca.Function("contact_drift", [q, v], [drift], ["q", "v"], ["drift"])


def impact_function(robot: Biped, contacts, sym=None) -> ca.Function:
    """CasADi Function ``[q, v_minus] -> [v_plus, impulse]``, the symbolic :func:`impact`.

    The KKT system of eq. (3) is solved with ``ca.solve`` on SX expressions.
    """
    contacts = contact_set(contacts)
    sym = _symbolic(robot, sym)
    nv = sym.nv
    q, vm = ca.SX.sym("q", sym.nq), ca.SX.sym("v_minus", nv)
    M = sym.mass_matrix(q)
    J = contact_jacobian_function(robot, contacts, sym)(q)
    nc = J.shape[0]
    K = ca.blockcat([[M, -J.T], [J, ca.SX.zeros(nc, nc)]])  # eqs. (3)-(6)
    sol = ca.solve(K, ca.vertcat(M @ vm, ca.SX.zeros(nc)))
    return ca.Function("impact", [q, vm], [sol[:nv], sol[nv:]], ["q", "v_minus"],
                       ["v_plus", "impulse"])
