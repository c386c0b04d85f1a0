r"""Contact-wrench distribution in double support: the per-sample torque QP (paper §4.3).

In double support the biped is a closed chain and over-actuated: many torque vectors
Gamma produce the same motion (q, v, a). The paper picks, per sample, the one that
minimizes Gamma^T Gamma (eq. (17)). With ``h = rnea(q, v, a) = D a + N + Q`` split
into its actuated and base rows (``B = S^T``, ``B^+ = S``, ``B^perp`` = base rows),
eq. (1) reads

.. math::

    \Gamma = h_a - J_a^\top \lambda \quad \text{(eq. (12))}, \qquad
    J_b^\top \lambda = h_b \quad \text{(eq. (11))},

so the contact wrenches lambda are the only unknowns:

.. math::

    \min_\lambda \tfrac12 \| h_a - J_a^\top \lambda \|^2 \;\;
    \text{s.t.}\;\; J_b^\top \lambda = h_b,\;
    f_z \ge 0,\; |f_x| \le \mu f_z \;\text{(eq. (29))},\;
    -l_f f_z \le -m_y \le (L_f - l_f) f_z \;\text{(eq. (31))}.

The last (centre of pressure inside the sole) applies to flat feet, whose wrench
``(f_x, f_z, m_y)`` is taken at the sole point: the CoP lies ``-m_y / f_z`` ahead of it.

:func:`distribute` solves this with ProxSuite (dense ProxQP), :func:`distribute_batch`
solves many samples in parallel, :func:`distribution_qp` exposes the QP matrices and
:func:`paper_distribution` evaluates the paper's closed forms (eqs. (14)-(19) for gait 1,
(21)-(26) for gait 2), which ignore the inequalities. In single support the equality
has a unique solution (eq. (28)) and the same functions return it with its status.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np
import pinocchio as pin
import proxsuite

from bipedopt.dynamics.contact import (
    ContactSet,
    check_vector,
    contact_set,
    contact_slices,
    jacobian_rows,
    split_by_foot,
    transfer_with_levers,
)
from bipedopt.exceptions import ChoiceError, DimensionError, ParameterError
from bipedopt.robot.biped import SIDES, Biped

FAMILIES = ("unilateral", "friction", "cop", "torque", "power")
"""Inequality families: f_z >= 0; |f_x| <= mu f_z; CoP inside the sole (flat feet)."""

_dense = proxsuite.proxqp.dense
_SOLVED = proxsuite.proxqp.PROXQP_SOLVED
_EPS_ABS = 1e-10  # ProxQP absolute accuracy [N]


def _check_mu(robot: Biped, mu: float | None) -> float:
    mu = robot.friction if mu is None else mu
    if not (isinstance(mu, int | float | np.floating) and math.isfinite(mu) and mu > 0):
        raise ParameterError("mu", mu, "a finite number > 0",
                             "mu is the Coulomb friction coefficient (the paper uses 0.7).")
    return float(mu)


# -- the QP -------------------------------------------------------------------------------


def distribution_constraints(robot: Biped, contacts, mu: float | None = None):
    r"""Inequality rows ``C lambda >= 0`` of the distribution QP (constant in the state).

    Per contact, in set order: ``f_z`` (unilateral); ``mu f_z - f_x`` and ``mu f_z + f_x``
    (friction pyramid, eq. (29)); for a flat foot also ``l_f f_z - m_y`` and
    ``(L_f - l_f) f_z + m_y`` (CoP inside the sole, eq. (31)).

    Args:
        robot: the biped (foot geometry, default mu).
        contacts: contact set.
        mu: friction coefficient; defaults to ``robot.friction``.

    Returns:
        ``(C, families, sides)``: C (m x nc) and, for each row, its family and foot.
        The bounds are ``0 <= C lambda <= +inf``; every row is a margin (>= 0 when met)
        in [N] (unilateral, friction) or [N.m] (cop).
    """
    contacts = contact_set(contacts)
    mu = _check_mu(robot, mu)
    nc = sum(c.dim for c in contacts)
    rows, families, sides = [], [], []
    for c, sl in zip(contacts, contact_slices(contacts).values(), strict=True):
        ix, iz = sl.start, sl.start + 1

        def row(coeffs, family, c=c):
            r = np.zeros(nc)
            for i, value in coeffs:
                r[i] = value
            rows.append(r)
            families.append(family)
            sides.append(c.side)

        row([(iz, 1.0)], "unilateral")  # f_z >= 0, eq. (29)
        row([(iz, mu), (ix, -1.0)], "friction")  # f_x <= mu f_z
        row([(iz, mu), (ix, 1.0)], "friction")  # -f_x <= mu f_z
        if c.kind == "flat":
            im = sl.start + 2
            row([(iz, robot.foot.heel), (im, -1.0)], "cop")  # -l_f f_z <= -m_y, eq. (31)
            row([(iz, robot.foot.toe), (im, 1.0)], "cop")  # -m_y <= (L_f - l_f) f_z
    C = np.vstack(rows) if rows else np.zeros((0, nc))
    return C, tuple(families), tuple(sides)


def distribution_terms(robot: Biped, J, h):
    r"""Cost and equality terms of the distribution QP from J and h = rnea(q, v, a).

    Works on NumPy arrays and on CasADi expressions (for use inside an NLP):

    .. math::

        H = J_a J_a^\top,\quad g = -J_a h_a,\quad A = J_b^\top,\quad b = h_b,

    so that ``1/2 lambda^T H lambda + g^T lambda = 1/2 ||Gamma||^2 - 1/2 ||h_a||^2``.

    Args:
        robot: the biped (``actuated_v``, ``base_v``).
        J: contact Jacobian (nc x nv).
        h: inverse dynamics without contact forces (nv,) [N, N.m].

    Returns:
        ``(H, g, A, b)``.
    """
    act, base = [int(i) for i in robot.actuated_v], [int(i) for i in robot.base_v]
    if isinstance(J, ca.SX | ca.MX | ca.DM) or isinstance(h, ca.SX | ca.MX | ca.DM):
        Ja, Jb, ha, hb = J[:, act], J[:, base], h[act], h[base]
        return ca.mtimes(Ja, Ja.T), -ca.mtimes(Ja, ha), Jb.T, hb
    J, h = np.asarray(J, dtype=float), np.asarray(h, dtype=float)
    Ja, Jb = J[:, act], J[:, base]
    return Ja @ Ja.T, -Ja @ h[act], Jb.T.copy(), h[base].copy()


@dataclass(frozen=True)
class DistributionQP:
    r"""The per-sample QP ``min 1/2 x^T H x + g^T x  s.t.  A x = b,  l <= C x <= u``.

    The variable x is the stacked contact wrench lambda (nc,), laid out contact by
    contact (``slices``); each flat contact is ``(f_x, f_z, m_y)``, heel/toe ``(f_x, f_z)``.

    Attributes:
        H, g: cost (nc x nc, nc); ``1/2 x^T H x + g^T x = 1/2 Gamma^T Gamma + const``.
        A, b: base equations (3 x nc, 3), eq. (11).
        C, l, u: inequalities (m x nc, m, m), l = 0, u = +inf.
        contacts: the contact set.
        slices: side -> slice of that foot's components in x.
        row_families, row_sides: family and foot of each row of C.
        J: contact Jacobian (nc x nv); h: rnea(q, v, a) (nv,).
        mu: friction coefficient used.
        levers: side -> world vector from the sole frame to the contact point [m].
    """

    H: np.ndarray
    g: np.ndarray
    A: np.ndarray
    b: np.ndarray
    C: np.ndarray
    l: np.ndarray
    u: np.ndarray
    contacts: ContactSet
    slices: dict[str, slice]
    row_families: tuple[str, ...]
    row_sides: tuple[str, ...]
    J: np.ndarray
    h: np.ndarray
    mu: float
    levers: dict[str, np.ndarray] = field(repr=False)
    actuated_v: np.ndarray = field(repr=False)

    @property
    def n(self) -> int:
        """Number of variables nc."""
        return self.H.shape[0]

    def rows(self, family: str) -> np.ndarray:
        """Indices of the rows of C in ``family``."""
        return np.array([i for i, f in enumerate(self.row_families) if f == family], dtype=int)

    def torque(self, lam) -> np.ndarray:
        """Gamma = h_a - J_a^T lambda (eq. (12)) [N.m], in actuated-joint order."""
        return self.h[self.actuated_v] - self.J[:, self.actuated_v].T @ np.asarray(lam)


def distribution_qp(robot: Biped, q, v, a, contacts, mu: float | None = None, *,
                    limits: tuple | None = None) -> DistributionQP:
    """Build the distribution QP of one motion sample.

    Args:
        robot: the biped.
        q: configuration (nq,) [m, rad].
        v: velocity (nv,) [m/s, rad/s].
        a: acceleration (nv,) [m/s^2, rad/s^2]; (q, v, a) should satisfy the contact
            constraints (J v = 0, J a + J̇ v = 0), which this function does not check.
        contacts: contact set (see :func:`bipedopt.dynamics.contact.contact_set`).
        mu: friction coefficient; defaults to ``robot.friction``.
        limits: optional actuator limits ``(torque_max, power_max)`` (6,) each [N.m, W],
            added as rows of families ``"torque"`` and ``"power"`` (the optimizer's
            per-sample problem honours Table IV; the paper's eqs. (17)-(19) do not).

    Returns:
        The :class:`DistributionQP`.
    """
    contacts = contact_set(contacts)
    mu = _check_mu(robot, mu)
    q = robot.check_q(q)
    v, a = check_vector(robot, v, "v"), check_vector(robot, a, "a")
    terms = _batch_terms(robot, q[None], v[None], a[None], contacts)
    return _sample_qp(robot, terms, 0, v, contacts, mu,
                      distribution_constraints(robot, contacts, mu), limits)


def _assemble_qp(robot: Biped, h, J, levers, v, contacts: ContactSet, mu: float, constraints,
                 limits=None) -> DistributionQP:
    """The :class:`DistributionQP` of a sample from its h = rnea(q, v, a), J and levers."""
    H, g, A, b = distribution_terms(robot, J, h)
    C, families, sides = constraints
    l = np.zeros(C.shape[0])
    if limits is not None:
        C, l, families, sides = _limit_rows(robot, J, h, v, C, l, families, sides, limits)
    m = C.shape[0]
    return DistributionQP(H, g, A, b, C, l, np.full(m, np.inf), contacts,
                          contact_slices(contacts), families, sides, J, h, mu, levers,
                          np.asarray(robot.actuated_v))


def _limit_rows(robot: Biped, J, h, v, C, l, families, sides, limits):
    r"""Append actuator limits as rows ``C lambda >= l`` (Gamma = h_a - J_a^T lambda).

    .. math::

        |\Gamma_j| \le \Gamma_{max,j}, \qquad |\Gamma_j \dot q_j| \le P_{max,j}
        \iff |\Gamma_j| \le P_{max,j} / |\dot q_j|
    """
    C_all, l_all, fams = _batch_limit_rows(
        robot, _BatchTerms(np.asarray(h)[None], np.asarray(J)[None], {}),
        np.asarray(v)[None], (C, families, sides),
        *(np.asarray(x, dtype=float)[None] for x in limits))
    l_all[0, :len(l)] = l
    return C_all[0], l_all[0], fams, tuple(sides) + tuple(robot.actuated_joint_names) * 4


# -- the result ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Distribution:
    """Torques and contact wrenches of one motion sample.

    Attributes:
        contacts: the contact set.
        tau: Gamma (6,) [N.m], in ``robot.actuated_joint_names`` order.
        lam: stacked contact wrenches (nc,) in contact coordinates (``(f_x, f_z, m_y)``
            at the sole point for a flat foot, ``(f_x, f_z)`` at heel/toe) [N, N.m].
        wrenches: side -> ``(f_x, f_z, m_y)`` at the ``<side>_sole`` frame, world axes
            (a heel/toe force is transferred there; zeros off the ground) [N, N, N.m].
        cop: side -> centre of pressure, signed distance ahead of the sole point along
            the sole [m] (l_ZMP of eq. (31); ``-l_f`` for a heel and ``L_f - l_f`` for a
            toe contact; NaN off the ground or when a flat foot carries no load).
        status: ``"ok"`` (every constraint met) or ``"infeasible"``.
        failing: the families that cannot be met (empty when ``"ok"``): ``"dynamics"``
            (the contacts cannot produce the base's motion), ``"unilateral"``,
            ``"friction"``, ``"cop"``.
        margins: family -> margins of its rows (>= 0 when met; [N] unilateral and
            friction, [N.m] cop). See :func:`distribution_constraints` for the rows.
        residual: max |J_b^T lambda - h_b| [N, N.m] (base dynamics, eq. (11)).
        solver: how lambda was obtained (``"proxqp"``, ``"least-violation"``,
            ``"paper"``, ``"least-squares"``, ...), with the backend status.
        iterations: solver iterations (0 for closed forms).
    """

    contacts: ContactSet
    tau: np.ndarray
    lam: np.ndarray
    wrenches: dict[str, np.ndarray]
    cop: dict[str, float]
    status: str
    failing: tuple[str, ...]
    margins: dict[str, np.ndarray]
    residual: float
    solver: str
    iterations: int = 0

    @property
    def cost(self) -> float:
        """Gamma^T Gamma [N^2.m^2] (the integrand of criterion (8))."""
        return float(self.tau @ self.tau)

    @property
    def forces(self) -> dict[str, np.ndarray]:
        """Each foot's wrench (side -> array) in contact coordinates, feet on the ground only."""
        return split_by_foot(self.contacts, self.lam)

    def min_margin(self, family: str | None = None) -> float:
        """Smallest margin of ``family`` (or of all families); +inf if it has no rows."""
        if family is not None and family not in FAMILIES:
            raise ChoiceError("constraint family", family, FAMILIES)
        values = [self.margins[f] for f in ([family] if family else FAMILIES)]
        values = np.concatenate(values)
        return float(values.min()) if values.size else math.inf


def _centre_of_pressure(robot: Biped, contacts: ContactSet, lam: np.ndarray) -> dict[str, float]:
    cop = {side: math.nan for side in SIDES}
    for c, sl in zip(contacts, contact_slices(contacts).values(), strict=True):
        if c.kind == "heel":
            cop[c.side] = -robot.foot.heel
        elif c.kind == "toe":
            cop[c.side] = robot.foot.toe
        elif abs(lam[sl][1]) > 1e-9:
            cop[c.side] = -lam[sl][2] / lam[sl][1]  # eq. (31): l_ZMP = -m_y / f_z
    return cop


def _result(robot: Biped, qp: DistributionQP, lam, *, tol: float, solver: str,
            iterations: int = 0, failing: tuple[str, ...] | None = None) -> Distribution:
    lam = np.asarray(lam, dtype=float).ravel()
    margin_rows = qp.C @ lam - qp.l
    margins = {f: margin_rows[qp.rows(f)] for f in FAMILIES}
    residual = float(np.max(np.abs(qp.A @ lam - qp.b))) if qp.b.size else 0.0
    violated = tuple(f for f in FAMILIES if margins[f].size and margins[f].min() < -tol)
    if failing is None:
        failing = violated + (("dynamics",) if residual > tol * max(1.0, _inf(qp.b)) else ())
    status = "ok" if not failing and not violated else "infeasible"
    return Distribution(qp.contacts, qp.torque(lam), lam,
                        transfer_with_levers(qp.contacts, lam, qp.levers),
                        _centre_of_pressure(robot, qp.contacts, lam), status, tuple(failing),
                        margins, residual, solver, int(iterations))


def _inf(x: np.ndarray) -> float:
    return float(np.max(np.abs(x))) if x.size else 0.0


# -- solving ------------------------------------------------------------------------------


MAX_ITER_IN = 50
"""ProxSuite's inner (semismooth Newton) iterations per outer iteration (its default:
1500). Where a QP's feasible set is (almost) a point (the NLP's torques held at a limit)
the inner loop does not converge, and without a cap one QP costs seconds; capped, it
ends at the same point to within 1e-9 N at a small fraction of that cost. QPs that
converge need fewer than 20."""


MAX_ITER = 200
"""ProxSuite's outer iterations per QP. Nearly every QP that converges, or is found
infeasible, does so within a few tens of outer iterations; the cap bounds the time spent
on those that do not. An unconverged QP goes to the diagnosis (or, with the actuator
rows, its iterate is accepted if it meets every row to 1e-6 of the load)."""


def _configure(qp_solver, max_iter: int = MAX_ITER) -> None:
    s = qp_solver.settings
    s.eps_abs = _EPS_ABS
    s.eps_rel = 0.0
    s.max_iter = max_iter
    s.max_iter_in = MAX_ITER_IN
    s.verbose = False


def _init(qp_solver, H, g, A, b, C, l, u) -> None:
    """``init`` without ProxSuite's Ruiz equilibration.

    These QPs are small and already scaled (a few wrench components in N,
    H = J_a J_a^T): equilibration costs more time than it saves, and leaves every
    check's verdict unchanged.
    """
    has_in = C.shape[0] > 0
    qp_solver.init(H, g, A, b, C if has_in else None, l if has_in else None,
                   u if has_in else None, compute_preconditioner=False)


INTERIOR = "closed-form:interior"
"""Solver name of a distribution whose QP has no active inequality.

Where the minimiser under the equalities alone (:func:`_equality_optimum`) meets every
row of C, it is the QP's optimum (the KKT conditions hold with zero inequality
multipliers) and ProxSuite is not called. This holds for a large share of a
verification grid's double-support samples."""


def _equality_optimum(H, g, A, b) -> np.ndarray:
    """The minimiser of 1/2 x^T H x + g^T x s.t. A x = b, for N stacked QPs: x (N, n).

    Solves the KKT systems ``[[H, A^T], [A, 0]] [x; y] = [-g; b]``; a sample whose system
    is singular or is not met to :data:`_EPS_ABS` (relative to its largest right-hand
    side, at least 1) gets NaN.
    """
    n_s, n, m = H.shape[0], H.shape[1], A.shape[1]
    K = np.zeros((n_s, n + m, n + m))
    K[:, :n, :n], K[:, :n, n:], K[:, n:, :n] = H, np.swapaxes(A, 1, 2), A
    rhs = np.concatenate([-g, b], axis=1)
    try:
        z = np.linalg.solve(K, rhs[..., None])[..., 0]
    except np.linalg.LinAlgError:  # (one system is singular: each on its own)
        z = np.full((n_s, n + m), np.nan)
        for k in range(n_s):
            try:
                z[k] = np.linalg.solve(K[k], rhs[k])
            except np.linalg.LinAlgError:
                pass
    with np.errstate(invalid="ignore"):
        err = np.abs(np.einsum("kij,kj->ki", K, z) - rhs).max(axis=1)
    z[~(err <= _EPS_ABS * np.maximum(1.0, np.abs(rhs).max(axis=1)))] = np.nan
    return z[:, :n]


def _meets_rows(values, l, u) -> np.ndarray | bool:
    """Whether rows ``values`` (..., m) of C x lie in [l, u] (False where x is NaN)."""
    with np.errstate(invalid="ignore"):
        ok = np.all((values >= l) & (values <= u), axis=-1)
    return ok if np.ndim(ok) else bool(ok)


def _least_violation(qp: DistributionQP) -> tuple[np.ndarray, float]:
    """Phase-1 QP: the lambda that meets the dynamics with the least inequality violation.

    Variables (lambda, s): min 1/2 |s|^2 + eps (1/2 lambda^T H lambda + g^T lambda)
    s.t. A lambda = b, C lambda + s >= 0 -- always feasible when A lambda = b is; the
    small torque weight eps makes lambda unique. Returns lambda and the largest
    violation max(0, -C lambda).
    """
    n, m = qp.n, qp.C.shape[0]
    eps = 1e-6 / max(1.0, float(np.max(np.abs(qp.H))))
    H = np.zeros((n + m, n + m))
    H[:n, :n] = eps * qp.H
    H[n:, n:] = np.eye(m)
    g = np.concatenate([eps * qp.g, np.zeros(m)])
    A = np.hstack([qp.A, np.zeros((qp.A.shape[0], m))])
    C = np.hstack([qp.C, np.eye(m)])
    solver = _dense.QP(n + m, A.shape[0], m)
    _configure(solver)
    _init(solver, H, g, A, qp.b, C, qp.l, np.full(m, np.inf))
    solver.solve()
    lam = np.array(solver.results.x[:n])
    violation = float(np.max(np.maximum(0.0, qp.l - qp.C @ lam))) if m else 0.0
    return lam, violation


def _feasible(qp: DistributionQP, rows: np.ndarray, tol: float) -> bool:
    """Whether the dynamics and the inequality rows ``rows`` of C can be met together."""
    solver = _dense.QP(qp.n, qp.A.shape[0], len(rows))
    _configure(solver)
    _init(solver, qp.H, qp.g, qp.A, qp.b, qp.C[rows], qp.l[rows], qp.u[rows])
    solver.solve()
    if solver.results.info.status != _SOLVED:
        return False
    x = np.array(solver.results.x)
    scale = max(1.0, _inf(qp.b))
    return bool(_inf(qp.A @ x - qp.b) <= tol * scale
                and (not len(rows) or np.min(qp.C[rows] @ x - qp.l[rows]) >= -tol * scale))


def _diagnose(robot: Biped, qp: DistributionQP, tol: float, solver: str,
              iterations: int) -> Distribution:
    """The QP has no solution: find which families fail and the least-violating lambda.

    A family fails if it cannot be met together with the dynamics on its own; when
    each can, the families whose removal makes the QP feasible are named (all present
    families if none does). Feasibility is decided by ProxSuite on the QP restricted
    to those rows.
    """
    scale = max(1.0, _inf(qp.b))
    lam_ls = np.linalg.lstsq(qp.A, qp.b, rcond=None)[0]
    if _inf(qp.A @ lam_ls - qp.b) > tol * scale:  # eq. (11) has no solution at all
        return _result(robot, qp, lam_ls, tol=tol, solver="least-squares:" + solver,
                       iterations=iterations, failing=("dynamics",))
    lam, violation = _least_violation(qp)
    if violation <= 1e-6 * scale:  # the main QP failed on a feasible problem
        return _result(robot, qp, lam, tol=max(tol, 1e-6 * scale),
                       solver="least-violation:" + solver, iterations=iterations)
    all_rows = np.arange(qp.C.shape[0])
    present = [f for f in FAMILIES if qp.rows(f).size]
    failing = [f for f in present if not _feasible(qp, qp.rows(f), tol)]
    if not failing:
        failing = [f for f in present
                   if _feasible(qp, np.setdiff1d(all_rows, qp.rows(f)), tol)]
    return _result(robot, qp, lam, tol=tol, solver="least-violation:" + solver,
                   iterations=iterations, failing=tuple(failing or present))


def _unconstrained_contacts(robot: Biped, qp: DistributionQP, tol: float) -> Distribution:
    """Flight (no contact): Gamma = h_a, feasible iff h_b = 0."""
    return _result(robot, qp, np.zeros(0), tol=tol, solver="no-contact")


def solve_distribution(robot: Biped, qp: DistributionQP, *, tol: float = 1e-8) -> Distribution:
    """Solve a :class:`DistributionQP` (see :func:`distribution_qp`) with ProxSuite.

    Args:
        robot: the biped the QP was built for.
        qp: the QP.
        tol: constraint tolerance for ``status == "ok"`` [N, N.m].
    """
    if qp.n == 0:
        return _unconstrained_contacts(robot, qp, tol)
    lam = _equality_optimum(qp.H[None], qp.g[None], qp.A[None], qp.b[None])[0]
    if _meets_rows(lam @ qp.C.T, qp.l, qp.u):
        return _result(robot, qp, lam, tol=tol, solver=INTERIOR)
    solver = _dense.QP(qp.n, qp.A.shape[0], qp.C.shape[0])
    _configure(solver)
    _init(solver, qp.H, qp.g, qp.A, qp.b, qp.C, qp.l, qp.u)
    solver.solve()
    return _from_solver(robot, qp, solver, tol)


def _from_solver(robot: Biped, qp: DistributionQP, solver, tol: float) -> Distribution:
    info = solver.results.info
    name = f"proxqp:{info.status.name}"
    if info.status == _SOLVED:
        out = _result(robot, qp, np.array(solver.results.x), tol=tol, solver=name,
                      iterations=info.iter)
        if out.status == "ok":
            return out
    return _diagnose(robot, qp, tol, name, info.iter)


def distribute(robot: Biped, q, v, a, contacts, mu: float | None = None, *,
               tol: float = 1e-8, limits: tuple | None = None) -> Distribution:
    """Minimum-torque contact wrenches and torques of one motion sample (paper §4.3).

    Solves the QP of :func:`distribution_qp` with ProxSuite. When it has no solution
    the result has ``status == "infeasible"``, ``failing`` names the constraint
    families that cannot be met (each family is tested alone with the dynamics; if
    each alone is feasible, those whose removal restores feasibility are named) and
    lambda is the wrench that meets the dynamics with the least violation.

    Args:
        robot: the biped.
        q: configuration (nq,) [m, rad].
        v: velocity (nv,) [m/s, rad/s].
        a: acceleration (nv,) [m/s^2, rad/s^2], consistent with the contacts.
        contacts: contact set, e.g. ``{"left": "flat", "right": "toe"}``.
        mu: friction coefficient; defaults to ``robot.friction``.
        tol: constraint tolerance for ``status == "ok"`` [N, N.m].
        limits: optional actuator limits, as in :func:`distribution_qp`. Samples whose
            limit-free distribution exceeds them are re-solved with them; where that
            has no solution the least-violation wrench is returned (status
            ``"infeasible"``; no family diagnosis).

    Returns:
        The :class:`Distribution`.

    Raises:
        DimensionError: q, v or a has the wrong length.
        ChoiceError: unknown contact kind.
        ParameterError: mu <= 0.
    """
    qp = distribution_qp(robot, q, v, a, contacts, mu, limits=limits)
    return solve_distribution(robot, qp, tol=tol)


def distribute_batch(robot: Biped, qs, vs, accs, contacts, mu: float | None = None, *,
                     tol: float = 1e-8, num_threads: int | None = None,
                     limits: tuple | None = None) -> list[Distribution]:
    """:func:`distribute` for N samples of one phase, solved in parallel by ProxSuite.

    Uses ``proxsuite.proxqp.dense.BatchQP`` and ``solve_in_parallel``; samples whose QP
    has no solution are then diagnosed one by one as in :func:`distribute`.

    Args:
        robot: the biped.
        qs: (N, nq) configurations [m, rad].
        vs: (N, nv) velocities [m/s, rad/s].
        accs: (N, nv) accelerations [m/s^2, rad/s^2].
        contacts: the contact set shared by all samples.
        mu: friction coefficient; defaults to ``robot.friction``.
        tol: constraint tolerance for ``status == "ok"``.
        num_threads: OpenMP threads (ProxSuite's default: half the cores).
        limits: optional actuator limits, as in :func:`distribution_qp`, the same for
            every sample ((6,) each) or one row per sample ((N, 6) each).

    Returns:
        One :class:`Distribution` per sample.
    """
    qs, vs, accs = (np.atleast_2d(np.asarray(x, dtype=float)) for x in (qs, vs, accs))
    if not (qs.shape[0] == vs.shape[0] == accs.shape[0]):
        raise DimensionError("qs, vs, accs", (qs.shape[0],), (qs.shape[0], vs.shape[0],
                             accs.shape[0]), "Give the same number of samples (rows) in each.")
    contacts = contact_set(contacts)
    mu = _check_mu(robot, mu)
    constraints = distribution_constraints(robot, contacts, mu)
    if qs.shape[0] == 0:
        return []
    terms = _batch_terms(robot, qs, vs, accs, contacts)
    out = _solve_batch(robot, terms, vs, contacts, mu, constraints, tol, num_threads)
    if limits is None or sum(c.dim for c in contacts) <= len(robot.base_v):
        return out  # (one foot: the wrench is determined by the dynamics, nothing to share)
    # Solved without the actuator rows; re-solve with them only the samples whose
    # minimum-torque distribution exceeds a limit (infeasible QPs are slow).
    act = np.asarray(robot.actuated_v)
    try:
        torque_max, power_max = (np.broadcast_to(np.asarray(x, dtype=float),
                                                 (len(out), len(act))) for x in limits)
    except ValueError:
        raise DimensionError("limits", f"({len(act)},) or ({len(out)}, {len(act)}) each",
                             tuple(np.shape(x) for x in limits),
                             "Give (torque_max, power_max), per actuated joint "
                             f"({', '.join(robot.actuated_joint_names)}), the same for "
                             "every sample or one row per sample.") from None
    tau = np.array([dd.tau for dd in out])
    over = np.flatnonzero(np.any(np.abs(tau) > torque_max + tol, axis=1)
                          | np.any(np.abs(tau * vs[:, act]) > power_max + tol, axis=1))
    if over.size:
        out_over = _solve_limited(robot, terms, over, vs, contacts, mu, constraints,
                                  (torque_max, power_max), tol, num_threads)
        for i, dd in zip(over, out_over, strict=True):
            out[i] = dd
    return out


def _solve_limited(robot: Biped, terms: _BatchTerms, idx: np.ndarray, vs, contacts, mu: float,
                   constraints, limits, tol: float, num_threads) -> list[Distribution]:
    """The samples ``idx`` of a batch solved with the actuator-limit rows (in parallel).

    The same QPs as :func:`distribution_qp` with ``limits`` builds, to the last bit;
    their results are assembled on stacked arrays (:func:`_batch_results`), and only a
    sample with no distribution within the limits is built as a :class:`DistributionQP`
    for its least-violation wrench.
    """
    base = np.asarray(robot.base_v)
    sub = _BatchTerms(terms.h[idx], terms.J[idx], {s: r[idx] for s, r in terms.levers.items()})
    C, l, families = _batch_limit_rows(robot, sub, vs[idx], constraints,
                                       *(x[idx] for x in limits))
    u = np.full(C.shape[1], np.inf)
    # With limits the feasible set can shrink to (almost) a point, where ProxSuite's
    # infeasibility detection misfires: detect only at 1e-14 and accept an unconverged
    # iterate that meets every row to 1e-6 (scaled).
    batch = _dense.BatchQP(len(idx))
    for k in range(len(idx)):
        H, g, A, b = distribution_terms(robot, sub.J[k], sub.h[k])
        solver = batch.init_qp_in_place(H.shape[0], A.shape[0], C.shape[1])
        _configure(solver)
        solver.settings.eps_primal_inf = 1e-14
        solver.settings.eps_dual_inf = 1e-14
        _init(solver, H, g, A, b, C[k], l[k], u)
    _solve_in_parallel(batch, num_threads)
    results = [batch.get(k).results for k in range(len(idx))]
    b = sub.h[:, base]
    tols = np.maximum(tol, 1e-6 * np.maximum(1.0, np.abs(b).max(axis=1, initial=0.0)))
    out = _batch_results(robot, sub, np.array([res.x for res in results]), contacts,
                         (C, families, None), tols,
                         [f"proxqp:{res.info.status.name}" for res in results],
                         [res.info.iter for res in results], lower=l)
    for k, dd in enumerate(out):
        if dd.status != "ok":  # no distribution within the limits
            i = int(idx[k])
            qp = _sample_qp(robot, terms, i, vs[i], contacts, mu, constraints,
                            tuple(x[i] for x in limits))
            lam, _ = _least_violation(qp)
            out[k] = _result(robot, qp, lam, tol=tol,
                             solver="least-violation:" + results[k].info.status.name)
    return out


def _batch_limit_rows(robot: Biped, terms: _BatchTerms, vs, constraints, torque_max,
                      power_max):
    """The actuator-limit rows of every sample appended to C: C (N, m, nc), l (N, m), families.

    ``C lambda >= l`` with, after C's rows, Gamma <= bound and -Gamma <= bound for the
    torques, then for the powers (bound P_max / |qdot|); :func:`_limit_rows` is its
    one-sample case.
    """
    C0, families, _ = constraints
    act = np.asarray(robot.actuated_v)
    n = terms.J.shape[0]
    Ja_T, ha = np.swapaxes(terms.J[:, :, act], 1, 2), terms.h[:, act]
    rows, lows, fams = [np.broadcast_to(C0, (n, *C0.shape))], [np.zeros((n, C0.shape[0]))], []
    for family, bound in (("torque", torque_max),
                          ("power", power_max / np.maximum(np.abs(vs[:, act]), 1e-12))):
        rows += [Ja_T, -Ja_T]  # Gamma <= bound and -Gamma <= bound
        lows += [ha - bound, -ha - bound]
        fams += [family] * (2 * len(act))
    return (np.concatenate(rows, axis=1), np.concatenate(lows, axis=1),
            tuple(families) + tuple(fams))


@dataclass(frozen=True)
class _BatchTerms:
    """The Pinocchio terms of N samples of one contact set, stacked.

    ``h`` (N, nv): rnea(q, v, a); ``J`` (N, nc, nv): contact Jacobians; ``levers``
    side -> (N, 3): sole frame to contact point, world [m] (as
    :func:`~bipedopt.dynamics.contact.sole_levers`).
    """

    h: np.ndarray
    J: np.ndarray
    levers: dict[str, np.ndarray]


def _batch_terms(robot: Biped, qs, vs, accs, contacts: ContactSet) -> _BatchTerms:
    """rnea(q, v, a), the contact Jacobian and the sole levers of each sample (Pinocchio).

    The inputs are checked once for the whole batch (a bad sample is reported as
    ``robot.check_q`` and ``check_vector`` report it); the loop makes only Pinocchio's
    calls (the same as :func:`~bipedopt.dynamics.contact.jacobian_from_data` and
    :func:`~bipedopt.dynamics.contact.sole_levers`).
    """
    model = robot.model
    data = model.createData()
    qs, vs, accs = (np.asarray(x, dtype=float) for x in (qs, vs, accs))
    n, nc = qs.shape[0], sum(c.dim for c in contacts)
    for arr, size, check in ((qs, model.nq, robot.check_q),
                             (vs, model.nv, lambda x: check_vector(robot, x, "v")),
                             (accs, model.nv, lambda x: check_vector(robot, x, "a"))):
        if arr.shape != (n, size) or not np.isfinite(arr).all():
            for k in range(arr.shape[0]):
                check(arr[k])
            raise DimensionError("samples", (n, size), arr.shape,
                                 "Give q, v and a with one row per sample each.")
    h, J = np.empty((n, model.nv)), np.empty((n, nc, model.nv))
    rows = jacobian_rows(robot, contacts)
    ends = [(c.side, robot.frame_ids[c.side][c.role], robot.frame_ids[c.side]["sole"])
            for c in contacts]
    levers = {side: np.empty((n, 3)) for side, _, _ in ends}
    rnea, jacobians, placements = pin.rnea, pin.computeJointJacobians, pin.updateFramePlacements
    frame_jacobian, oMf = pin.getFrameJacobian, data.oMf
    world = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    for k in range(n):
        q = qs[k]
        h[k] = rnea(model, data, q, vs[k], accs[k])
        jacobians(model, data, q)
        placements(model, data)
        for fid, sel, sl in rows:
            J[k, sl] = frame_jacobian(model, data, fid, world)[sel]
        for side, point, sole in ends:
            levers[side][k] = oMf[point].translation - oMf[sole].translation
    return _BatchTerms(h, J, levers)


def _sample_qp(robot: Biped, terms: _BatchTerms, k: int, v, contacts: ContactSet, mu: float,
               constraints, limits=None) -> DistributionQP:
    """The :class:`DistributionQP` of sample ``k`` of a batch."""
    return _assemble_qp(robot, terms.h[k], terms.J[k],
                        {side: r[k].copy() for side, r in terms.levers.items()}, v, contacts,
                        mu, constraints, limits)


def _solve_batch(robot: Biped, terms: _BatchTerms, vs, contacts: ContactSet, mu: float,
                 constraints, tol: float, num_threads) -> list[Distribution]:
    """:func:`solve_distribution` of every sample, on stacked arrays.

    The same QPs, solved the same way (one foot: the base rows, when they fix lambda;
    otherwise ProxSuite, in parallel); only a sample whose answer is not ``"ok"`` is
    built as a :class:`DistributionQP` and diagnosed by :func:`_diagnose`.
    """
    act, base = np.asarray(robot.actuated_v), np.asarray(robot.base_v)
    Ja, A = terms.J[:, :, act], np.swapaxes(terms.J[:, :, base], 1, 2)
    ha, b = terms.h[:, act], terms.h[:, base]
    n_samples, nc = terms.J.shape[:2]
    if nc == 0:
        return _batch_results(robot, terms, np.zeros((n_samples, 0)), contacts, constraints,
                              tol, "no-contact")
    if nc <= len(base) and np.all(np.linalg.matrix_rank(A) == nc):
        # no redundancy (one foot: its wrench has no more components than the base has
        # degrees of freedom): the base dynamics A lambda = b alone fix lambda, and the
        # QP's feasible set is that point or empty -- no QP to solve (when A lambda = b
        # has no solution, "dynamics" fails, as in _diagnose)
        lam = np.einsum("kij,kj->ki", np.linalg.pinv(A), b)
        out = _batch_results(robot, terms, lam, contacts, constraints, tol, "determined")
        for k, dd in enumerate(out):
            if "dynamics" in dd.failing:
                out[k] = replace(dd, solver="least-squares:determined", failing=("dynamics",))
        return out
    H, g = Ja @ np.swapaxes(Ja, 1, 2), -np.einsum("kij,kj->ki", Ja, ha)
    C = constraints[0]
    m = C.shape[0]
    l, u = np.zeros(m), np.full(m, np.inf)
    lam = _equality_optimum(H, g, A, b)  # (the optimum where no row is active: INTERIOR)
    rest = np.flatnonzero(~_meets_rows(lam @ C.T, l, u))
    names, iterations = [INTERIOR] * n_samples, [0] * n_samples
    batch = _dense.BatchQP(len(rest))
    for k in rest:
        solver = batch.init_qp_in_place(nc, len(base), m)
        _configure(solver)
        _init(solver, H[k], g[k], A[k], b[k], C, l, u)
    if len(rest):
        _solve_in_parallel(batch, num_threads)
    results = [batch.get(j).results for j in range(len(rest))]
    for k, res in zip(rest, results, strict=True):
        lam[k] = res.x
        names[k], iterations[k] = f"proxqp:{res.info.status.name}", res.info.iter
    out = _batch_results(robot, terms, lam, contacts, constraints, tol, names, iterations)
    for k, res in zip(rest, results, strict=True):
        if res.info.status != _SOLVED or out[k].status != "ok":
            qp = _sample_qp(robot, terms, k, vs[k], contacts, mu, constraints)
            out[k] = _diagnose(robot, qp, tol, names[k], iterations[k])
    return out


def _solve_in_parallel(batch, num_threads: int | None) -> None:
    if num_threads is None:
        _dense.solve_in_parallel(batch)
    else:
        _dense.solve_in_parallel(batch, num_threads)


def _batch_results(robot: Biped, terms: _BatchTerms, lam: np.ndarray, contacts,
                   constraints, tol, solvers, iterations=None,
                   lower: np.ndarray | None = None) -> list[Distribution]:
    """:func:`_result` of every sample of a batch.

    ``lam`` (N, nc); ``constraints`` as :func:`distribution_constraints` gives them
    (rows ``C lambda >= 0``), or with one matrix per sample, C (N, m, nc), and the rows'
    lower bounds ``lower`` (N, m) (the QPs with actuator rows); ``tol``: one tolerance
    or one per sample; ``solvers``: one name per sample or one for all; ``iterations``
    likewise (default 0).
    """
    n_samples = lam.shape[0]
    C, families, _ = constraints
    act, base = np.asarray(robot.actuated_v), np.asarray(robot.base_v)
    J, h = terms.J, terms.h
    tau = h[:, act] - np.einsum("kij,ki->kj", J[:, :, act], lam)
    margin_rows = lam @ C.T if lower is None else np.einsum("kij,kj->ki", C, lam) - lower
    tol = np.broadcast_to(np.asarray(tol, dtype=float), (n_samples,))
    rows = {f: _family_rows(families, f) for f in FAMILIES}
    b = h[:, base]
    residual = np.abs(np.einsum("kij,ki->kj", J[:, :, base], lam) - b).max(axis=1)
    dynamics_fails = residual > tol * np.maximum(1.0, np.abs(b).max(axis=1))
    wrenches = {side: np.zeros((n_samples, 3)) for side in SIDES}
    cop = {side: np.full(n_samples, math.nan) for side in SIDES}
    for c, sl in zip(contacts, contact_slices(contacts).values(), strict=True):
        w = lam[:, sl]
        if c.kind == "flat":
            wrenches[c.side] = w
            loaded = np.abs(w[:, 1]) > 1e-9
            cop[c.side] = np.where(loaded, -w[:, 2] / np.where(loaded, w[:, 1], 1.0), math.nan)
        else:  # m_y = ((p - s) x f)_y, as transfer_with_levers
            r = terms.levers[c.side]
            wrenches[c.side] = np.column_stack([w[:, 0], w[:, 1],
                                                r[:, 2] * w[:, 0] - r[:, 0] * w[:, 1]])
            cop[c.side] = np.full(n_samples, -robot.foot.heel if c.kind == "heel"
                                  else robot.foot.toe)
    if isinstance(solvers, str):
        solvers = [solvers] * n_samples
    iterations = [0] * n_samples if iterations is None else iterations
    # per family its rows' margins (N, rows) and whether they fail, for all samples at once
    family_margins = {f: margin_rows[:, r] for f, r in rows.items()}
    fails = np.column_stack([m.min(axis=1) < -tol if m.shape[1] else np.zeros(n_samples, bool)
                             for m in family_margins.values()] + [dynamics_fails])
    names = (*family_margins, "dynamics")
    failing = [tuple(f for f, bad in zip(names, row, strict=True) if bad) if any(row) else ()
               for row in fails.tolist()]
    # one sample's arrays are rows of the stacked ones (each wrench row of a copy)
    cops = {side: cop[side].tolist() for side in SIDES}
    rows_of = {side: list(np.array(wrenches[side], dtype=float)) for side in SIDES}
    margins_of = {f: list(m) for f, m in family_margins.items()}
    taus, lams, residuals = list(tau), list(lam), residual.tolist()
    return [Distribution(contacts, taus[k], lams[k], {s: rows_of[s][k] for s in SIDES},
                         {s: cops[s][k] for s in SIDES}, "infeasible" if failing[k] else "ok",
                         failing[k], {f: m[k] for f, m in margins_of.items()}, residuals[k],
                         solvers[k], int(iterations[k]))
            for k in range(n_samples)]


@functools.cache
def _family_rows(families: tuple[str, ...], family: str) -> np.ndarray:
    return np.array([i for i, f in enumerate(families) if f == family], dtype=int)


# -- the paper's closed forms -------------------------------------------------------------


def paper_distribution(robot: Biped, q, v, a, contacts, mu: float | None = None, *,
                       tol: float = 1e-8) -> Distribution:
    r"""The paper's unconstrained minimum-torque distribution (eqs. (14)-(26), (28)).

    In Pinocchio coordinates ``B = S^T`` (9 x 6), ``B^+ = S`` and ``B^perp`` selects the
    3 base rows; ``h = D a + N + Q = rnea(q, v, a)``.

    * gait 1, one ``flat`` foot (r1) and one ``toe`` (r2):

      .. math::

          P = I - J_1^\top (B^\perp J_1^\top)^{-1} B^\perp,\;
          M = B^+ P h,\; K = B^+ P J_2^\top \;\text{(eq. (16))},\;
          r_2 = K^+ M \;\text{(eq. (19))},\;
          r_1 = (B^\perp J_1^\top)^{-1} B^\perp (h - J_2^\top r_2) \;\text{(eq. (14))}.

    * gait 2, one ``heel`` (r1) and one ``toe`` (r2 = (r2x, r2y)): the same with
      ``J_1' = [J_1^T, J_22^T]`` in place of ``J_1^T`` and ``J_21^T`` (the toe's x row)
      in place of ``J_2^T`` (eqs. (21)-(25)); ``r2x = K_1^+ M_1`` (eq. (26)).
    * single support on one ``flat`` foot: the unique solution of eq. (28).

    The inequalities are not imposed, only evaluated (``status``, ``margins``; here
    ``failing`` lists the families that the closed form violates).

    Args:
        robot: the biped.
        q: configuration (nq,) [m, rad].
        v: velocity (nv,) [m/s, rad/s].
        a: acceleration (nv,) [m/s^2, rad/s^2], consistent with the contacts.
        contacts: one of the contact sets above.
        mu: friction coefficient for the margins; defaults to ``robot.friction``.
        tol: constraint tolerance for ``status == "ok"`` [N, N.m].

    Returns:
        The :class:`Distribution` (``solver == "paper"``).

    Raises:
        ChoiceError: the contact set is none of the above.
    """
    qp = distribution_qp(robot, q, v, a, contacts, mu)
    kinds = sorted(c.kind for c in qp.contacts)
    h, J, S = qp.h, qp.J, robot.S
    base = np.asarray(robot.base_v)
    Bp = np.eye(robot.model.nv)[base]  # B^perp: base rows
    sl = list(qp.slices.values())

    def row_of(kind: str) -> slice:
        return sl[[c.kind for c in qp.contacts].index(kind)]

    lam = np.zeros(qp.n)
    if kinds == ["flat"]:
        lam = np.linalg.solve(Bp @ J.T, Bp @ h)  # eq. (28): B^perp (h - J_1^T r_1) = 0
    elif kinds in (["flat", "toe"], ["heel", "toe"]):
        i1, i2 = row_of("flat" if "flat" in kinds else "heel"), row_of("toe")
        if kinds == ["flat", "toe"]:  # gait 1: r_1 = (r1x, r1y, M), r_2 = (r2x, r2y)
            J1T = J[i1].T
            J2T = J[i2].T
            idx1 = np.r_[i1]
            idx2 = np.r_[i2]
        else:  # gait 2: unknowns (r1x, r1y, r2y) eliminated, r2x optimized
            J1T = np.column_stack([J[i1].T, J[i2.start + 1]])  # J_1' = [J_1^T J_22^T], eq. (21)
            J2T = J[i2.start][:, None]  # J_21^T
            idx1 = np.r_[i1, i2.start + 1]
            idx2 = np.r_[i2.start]
        G = np.linalg.inv(Bp @ J1T)  # (B^perp J_1^T)^{-1}, eq. (14) / (22)
        P = np.eye(robot.model.nv) - J1T @ G @ Bp
        M = S @ P @ h  # eq. (16) / (25)
        K = S @ P @ J2T
        r2 = np.linalg.lstsq(K, M, rcond=None)[0]  # r_2 = K^+ M, eq. (19) / (26)
        r1 = G @ Bp @ (h - J2T @ r2)  # eq. (14) / (22)
        lam[idx1] = r1
        lam[idx2] = r2
    else:
        raise ChoiceError("contact set for the paper's closed form",
                          "+".join(str(c) for c in qp.contacts),
                          ["flat + toe (gait 1)", "heel + toe (gait 2)", "flat (single support)"])
    return _result(robot, qp, lam, tol=tol, solver="paper")


__all__ = [
    "FAMILIES",
    "Distribution",
    "DistributionQP",
    "distribute",
    "distribute_batch",
    "distribution_constraints",
    "distribution_qp",
    "distribution_terms",
    "paper_distribution",
    "solve_distribution",
]
