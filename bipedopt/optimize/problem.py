"""Build the parametric optimization problem of one gait (paper §4, eqs. (8), (27)-(32)).

:func:`build_problem` returns a :class:`GaitProblem`: the CasADi NLP (motion
variables of Tables II/III, plus the double-support contact wrenches), its
variable layout, its constraint rows by family, and the Functions needed to
re-evaluate a solution. The walking speed v and the limit scale are NLP
*parameters*, so one built problem serves a whole sweep.

Per step (t = 0 just after the landing impact, :mod:`bipedopt.gait.catalog`):

* each phase's independent coordinates are clamped cubic splines on uniform
  knots (start state from the previous transition, end positions and velocities,
  intermediate knot positions are variables);
* the closed chain is eliminated by 2-link IK (:mod:`bipedopt.gait.parametrization`);
* impacts (eqs. 3-6) and the leg swap (eq. 7) connect the phases, so
  periodicity holds by construction;
* constraints are imposed at the composite Gauss-Lobatto nodes of each knot
  interval, which are also the quadrature nodes of the cost (8).
"""

from __future__ import annotations

import time
import weakref
from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np

from bipedopt.constraints import LIMITS, NAMES, family
from bipedopt.constraints.base import CrossingExpressions, SampleExpressions
from bipedopt.dynamics.contact import contact_jacobian_function, contact_set, impact_function
from bipedopt.dynamics.distribution import distribution_constraints, distribution_terms
from bipedopt.dynamics.symbolic import SymbolicModel
from bipedopt.exceptions import ChoiceError
from bipedopt.gait.catalog import (
    LEG_COORDINATES,
    LEG_SWAP,
    PAPER_ORDER,
    Configuration,
    Gait,
    Phase,
    Transition,
    get_gait,
)
from bipedopt.gait.parametrization import ChainKinematics, PhaseKinematics
from bipedopt.gait.splines import basis, lobatto
from bipedopt.gait.transcription import DISTRIBUTIONS, Knots, ProblemOptions
from bipedopt.optimize.interrupts import evaluate

FAMILIES = LIMITS
"""The NLP's inequality families (:data:`bipedopt.constraints.LIMITS`)."""
TIES = ("spline", "continuity", "actuation")
"""Rows tying a lifted variable block to its definition: the transcription's, not constraints."""
LIFTED_FAMILIES = ("dynamics", "closure", "impact", *TIES)
"""The NLP's equality rows: eqs. (11)/(28), the closed chain, the lifted impacts, the ties."""
SAMPLE_ROWS = ("unilateral", "friction", "cop", "torque", "velocity", "power", "position",
               "knee", "reach", "clearance")
"""The constraint families written at every NLP sample, in the order of their rows in g."""
BEFORE_IMPACT = ("touchdown",)
AFTER_IMPACT = ("impulse", "takeoff")
"""The families written at a transition, before and after its impact map."""
LIFTED_BLOCKS = (".start", ".start_velocity", ".end_lifted", ".samples", ".dependent",
                 ".reaction", ".torque", ".impact")
"""Name endings of the lifted variable blocks (functions of the other variables)."""


@dataclass
class Block:
    """A named slice of the decision vector.

    Attributes:
        name: e.g. ``"ss.knots"``.
        start, size: position in x.
        labels: one label per entry.
    """

    name: str
    start: int
    size: int
    labels: list[str]

    @property
    def slice(self) -> slice:
        """The block's slice of x."""
        return slice(self.start, self.start + self.size)


@dataclass
class PhaseLayout:
    """Where a phase's spline parameters come from.

    Attributes:
        name, key: phase name and knot key.
        configuration: its closed-chain structure.
        independent: names of its independent coordinates.
        n_knots: knot count.
        quadrature_tau, quadrature_w: sample times on [0, 1] and their quadrature weights:
            the Lobatto nodes, then any extra constraint-only samples (weight 0).
        contacts: contact set of the phase.
    """

    name: str
    key: str
    configuration: Configuration
    independent: tuple[str, ...]
    n_knots: int
    quadrature_tau: np.ndarray
    quadrature_w: np.ndarray
    contacts: tuple


@dataclass
class Row:
    """A group of constraint rows ``lb <= g <= ub`` with one family and label."""

    family: str
    label: str
    start: int
    size: int
    lb: np.ndarray
    ub: np.ndarray


@dataclass
class GaitProblem:
    """An inspectable, solvable NLP for one (robot, gait, knots, options).

    Attributes:
        robot, gait, knots, options: what it was built for.
        blocks: decision-vector blocks, in order.
        n_motion: number of motion variables (Tables II/III).
        nx: total number of variables (motion + contact wrenches).
        rows: constraint groups (family, label, slice, bounds).
        lbx, ubx: variable bounds.
        phases: per-phase layout.
        nlp: dict ``{x, p, f, g}`` of SX expressions; p = [v, limit_scale].
        functions: CasADi Functions of (x, p): ``cost``, ``g``, ``phase_params``.
        build_seconds: time spent building.
        cost_terms: per sample label, its quadrature weight and its term e of the cost
            (8), ``cost = sum(w * e)`` (the structure :mod:`bipedopt.optimize.kernels`
            differentiates sample by sample).
    """

    robot: object
    gait: Gait
    knots: Knots
    options: ProblemOptions
    blocks: list[Block]
    n_motion: int
    nx: int
    rows: list[Row]
    lbx: np.ndarray
    ubx: np.ndarray
    phases: list[PhaseLayout]
    nlp: dict
    functions: dict[str, ca.Function]
    build_seconds: float
    kinematics: ChainKinematics = field(repr=False)
    cost_terms: dict = field(default_factory=dict, repr=False)
    _solvers: dict = field(default_factory=dict, repr=False)

    def complete(self, x: np.ndarray, v: float) -> np.ndarray:
        """Set the lifted blocks of ``x`` to their definitions (see ``options.lifted``)."""
        x = np.array(x, dtype=float)
        if "lift" not in self.functions:
            return x
        values = np.array(evaluate(self.functions["lift"], x, [v, 1.0])).ravel()
        start = 0
        for blk in self.lifted_blocks:
            x[blk.slice] = values[start:start + blk.size]
            start += blk.size
        return x

    @property
    def n_lifted(self) -> int:
        """Number of lifted (auxiliary) variables."""
        return sum(b.size for b in self.lifted_blocks)

    @property
    def lifted_blocks(self) -> list[Block]:
        """Blocks of lifted variables, in definition order."""
        return [b for b in self.blocks if b.name.endswith(LIFTED_BLOCKS)]

    @property
    def ng(self) -> int:
        """Number of constraint rows."""
        return sum(r.size for r in self.rows)

    @property
    def lbg(self) -> np.ndarray:
        """Lower bounds of g."""
        return np.concatenate([r.lb for r in self.rows])

    @property
    def ubg(self) -> np.ndarray:
        """Upper bounds of g."""
        return np.concatenate([r.ub for r in self.rows])

    def has_block(self, name: str) -> bool:
        """Whether the decision vector has a block called ``name``."""
        return any(b.name == name for b in self.blocks)

    def block(self, name: str) -> Block:
        """The block called ``name``."""
        for b in self.blocks:
            if b.name == name:
                return b
        raise ChoiceError("variable block", name, [b.name for b in self.blocks])

    def families(self) -> list[str]:
        """Constraint families present, in :data:`bipedopt.constraints.FAMILIES` order."""
        present = {r.family for r in self.rows}
        return [f for f in (*NAMES, *TIES) if f in present]

    def margins(self, g: np.ndarray) -> dict[str, tuple[float, str]]:
        """Smallest margin per family (> 0 satisfied) and the label where it occurs."""
        out: dict[str, tuple[float, str]] = {}
        for r in self.rows:
            vals = g[r.start:r.start + r.size]
            if np.all(r.lb == r.ub):  # equality rows
                m = -np.abs(vals - r.lb)
            else:
                lo = np.where(np.isfinite(r.lb), vals - r.lb, np.inf)
                hi = np.where(np.isfinite(r.ub), r.ub - vals, np.inf)
                m = np.minimum(lo, hi)
            k = int(np.argmin(m))
            if r.family not in out or m[k] < out[r.family][0]:
                out[r.family] = (float(m[k]), f"{r.label}[{k}]")
        return out


# -- building ---------------------------------------------------------------------------


_SYMBOLIC: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _symbolic_model(robot) -> SymbolicModel:
    """The robot's :class:`SymbolicModel`, transcribed once per robot.

    The problems of one robot share it (a sweep builds one per set of added samples).
    """
    sym = _SYMBOLIC.get(robot)
    if sym is None:
        sym = _SYMBOLIC[robot] = SymbolicModel(robot)
    return sym


class _Builder:
    """Assemble variables, expressions and constraints (internal)."""

    def __init__(self, robot, gait: Gait, knots: Knots, options: ProblemOptions):
        self.robot, self.gait, self.knots, self.options = robot, gait, knots, options
        self.sym = _symbolic_model(robot)
        self.kin = ChainKinematics(robot)
        self.blocks: list[Block] = []
        self.xs: list[ca.SX] = []
        self.lbx: list[float] = []
        self.ubx: list[float] = []
        self.g: list[ca.SX] = []
        self.rows: list[Row] = []
        self.ng = 0
        self.v = ca.SX.sym("v")
        self.scale = ca.SX.sym("limit_scale")
        self._jac_cache: dict = {}
        self.lifted: list[tuple[Block, ca.SX]] = []
        self._impact_cache: dict = {}
        self.cost_terms: dict[str, tuple[float, ca.SX]] = {}

    # variables
    def var(self, name: str, labels: list[str], lb, ub) -> ca.SX:
        x = ca.SX.sym(name, len(labels))
        start = sum(b.size for b in self.blocks)
        self.blocks.append(Block(name, start, len(labels), labels))
        self.xs.append(x)
        self.lbx.extend(np.broadcast_to(lb, len(labels)).tolist())
        self.ubx.extend(np.broadcast_to(ub, len(labels)).tolist())
        return x

    def lift(self, name: str, labels: list[str], expr, bound, tie: bool = True) -> ca.SX:
        """A lifted variable block equal to ``expr`` (``tie``: add the equality here)."""
        x = self.var(name, labels, -np.asarray(bound, dtype=float),
                     np.asarray(bound, dtype=float))
        self.lifted.append((self.blocks[-1], ca.vec(expr)))
        if tie:
            self.add("continuity", name, x - expr, 0.0, 0.0)
        return x

    # constraints
    def add(self, family: str, label: str, expr, lb=0.0, ub=np.inf) -> None:
        expr = ca.vec(ca.SX(expr))
        n = expr.shape[0]
        if n == 0:
            return
        self.g.append(expr)
        self.rows.append(Row(family, label, self.ng, n, np.broadcast_to(lb, n).astype(float),
                             np.broadcast_to(ub, n).astype(float)))
        self.ng += n

    def block(self, name: str) -> Block:
        """The block called ``name``."""
        return next(blk for blk in self.blocks if blk.name == name)

    def jacobian(self, contacts):
        key = tuple(contacts)
        if key not in self._jac_cache:
            self._jac_cache[key] = contact_jacobian_function(self.robot, contacts, self.sym)
        return self._jac_cache[key]

    def impact(self, contacts):
        key = tuple(contacts)
        if key not in self._impact_cache:
            self._impact_cache[key] = impact_function(self.robot, contacts, self.sym)
        return self._impact_cache[key]

    def impact_map(self, contacts, q, v_minus, name: str):
        """Post-impact velocity and impulse (eqs. (3)-(6)) at ``(q, v_minus)``.

        Lifted (``options.lifted``): a variable block ``name`` tied by the impact
        equations ``M (v+ - v-) = J^T i``, ``J v+ = 0`` (family ``"impact"``), whose
        Hessian is far cheaper than that of the symbolically solved KKT system.
        """
        if not (self.options.lifted and self.options.lift_dynamics):
            return self.impact(contacts)(q, v_minus)
        v_plus, imp = self.impact(contacts)(q, v_minus)
        nv, ni = v_plus.shape[0], imp.shape[0]
        labels = [f"dq{j}+" for j in range(nv)] + [f"i{j}" for j in range(ni)]
        z = self.lift(name, labels, ca.vertcat(v_plus, imp),
                      np.r_[np.full(nv, 60.0), np.full(ni, 1e3)], tie=False)
        v_plus, imp = z[:nv], z[nv:]
        J = self.jacobian(contact_set(contacts))(q)
        M = self.sym.mass_matrix(q)
        self.add("impact", name, ca.vertcat(M @ (v_plus - v_minus) - J.T @ imp, J @ v_plus),
                 0.0, 0.0)
        return v_plus, imp

    def point_height(self, side: str, point: str, q):
        name = self.robot.model.frames[self.robot.frame_ids[side][point]].name
        return self.sym.frame_position(name)(q)[2]

    def point_velocity(self, side: str, point: str, q, v):
        name = self.robot.model.frames[self.robot.frame_ids[side][point]].name
        return self.sym.frame_velocity(name)(q, v)[0]


def _swap_matrix() -> np.ndarray:
    """Eq. (7) in paper coordinates: exchange leg 1 and leg 2."""
    A = np.zeros((9, 9))
    for new, old in LEG_SWAP.items():
        A[PAPER_ORDER.index(new), PAPER_ORDER.index(old)] = 1.0
    return A


# -- per-phase models: chosen once per phase, applied at every sample ---------------------


def _sample_block(names, m: int) -> tuple[list[str], np.ndarray]:
    """Labels and bounds of ``(value, rate, acceleration)`` of ``names`` at ``m`` samples."""
    n = len(names)
    labels = [f"{w}{nm}[{k}]" for k in range(m) for w in ("", "d", "dd") for nm in names]
    return labels, np.tile(np.r_[np.full(n, 3.0), np.full(n, 60.0), np.full(n, 5000.0)], m)


@dataclass
class _SplineParameters:
    """A phase's clamped cubic splines: boundary states, inner knots and duration."""

    start: ca.SX
    start_velocity: ca.SX
    inner: ca.SX
    end: ca.SX
    end_velocity: ca.SX
    duration: ca.SX

    def matrix(self) -> ca.SX:
        """Rows = coordinates, columns = ``[knots..., T slope(0), T slope(1)]``."""
        T = self.duration
        return ca.horzcat(self.start, self.inner, self.end, T * self.start_velocity,
                          T * self.end_velocity)


class _DirectSamples:
    """A phase's spline values at its samples, as expressions of the spline parameters."""

    def __init__(self, params: ca.SX, spline_basis, duration):
        self.params, self.basis, self.duration = params, spline_basis, duration

    def values(self, k: int) -> tuple[ca.SX, ca.SX, ca.SX]:
        """``(theta, dtheta, ddtheta)`` at sample ``k`` (time derivatives)."""
        E0, E1, E2 = self.basis
        Pm, Ti = self.params, self.duration
        return Pm @ ca.DM(E0[k]), Pm @ ca.DM(E1[k]) / Ti, Pm @ ca.DM(E2[k]) / Ti**2


class _LiftedSamples:
    """A phase's spline values at its samples as variables (block ``<key>.samples``).

    Each sample's values are tied to the (lifted) spline parameters by a ``"spline"``
    row group, multiplied through by the powers of the duration so that it is bilinear.
    """

    def __init__(self, b: _Builder, key: str, names, exact: _DirectSamples, params: ca.SX):
        self.n = len(names)
        m = len(exact.basis[0])
        labels, bound = _sample_block(names, m)
        self.Z = b.lift(f"{key}.samples", labels,
                        ca.vertcat(*(ca.vertcat(*exact.values(k)) for k in range(m))), bound,
                        tie=False)
        (E0, E1, E2), Ti = exact.basis, exact.duration
        for k in range(m):
            th, dth, ddth = self.values(k)
            b.add("spline", f"{key}[{k}]", ca.vertcat(
                th - params @ ca.DM(E0[k]), Ti * dth - params @ ca.DM(E1[k]),
                Ti**2 * ddth - params @ ca.DM(E2[k])), 0.0, 0.0)

    def values(self, k: int) -> tuple[ca.SX, ca.SX, ca.SX]:
        """``(theta, dtheta, ddtheta)`` at sample ``k``: slices of the lifted block."""
        n = self.n
        zk = self.Z[3 * n * k:3 * n * (k + 1)]
        return zk[:n], zk[n:2 * n], zk[2 * n:]


class _OpenChain:
    """Every coordinate in closed form of the independent ones.

    An open chain, or a closed one through the 2-link IK of
    :mod:`bipedopt.gait.parametrization` (``options.lifted`` off).
    """

    closed_legs: tuple[str, ...] = ()
    end_state = None  # the phase's end state comes from the spline's end

    def __init__(self, kin: PhaseKinematics, d):
        self.kin, self.d = kin, d

    def motion(self, k: int, label: str, th, dth, ddth, tau: float):
        """Model ``(q, v, a)`` at sample ``k``."""
        return self.kin.motion(th, dth, ddth, self.d)


class _LiftedClosedChain:
    """The closed-chain legs' angles of every sample as variables (``<key>.dependent``).

    They are tied by the holonomic closure at position, velocity and acceleration
    level (``"closure"`` rows): the differentiated closed form (4th derivatives of
    acos/atan2 compositions in the Hessian) is replaced by a few trigonometric rows.
    """

    def __init__(self, b: _Builder, key: str, kin: PhaseKinematics, samples, m: int, d,
                 closed_legs: tuple[str, ...]):
        self.b, self.kin, self.d, self.closed_legs = b, kin, d, closed_legs
        self.n = len(kin.dependent)
        labels, bound = _sample_block(kin.dependent, m)
        self.phi = b.lift(f"{key}.dependent", labels, ca.vertcat(*(
            ca.vertcat(*kin.dependent_motion(*samples.values(k), d)) for k in range(m))),
            bound, tie=False)
        self.end_state = None  # (q, v) at the first sample at tau = 1

    def motion(self, k: int, label: str, th, dth, ddth, tau: float):
        """Model ``(q, v, a)`` at sample ``k``, and its closure rows."""
        n = self.n
        phi = self.phi[3 * n * k:3 * n * (k + 1)]
        q, v, a, closure = self.kin.closed_motion(th, dth, ddth, phi[:n], phi[n:2 * n],
                                                  phi[2 * n:], self.d)
        self.b.add("closure", label, closure, 0.0, 0.0)
        if tau == 1.0 and self.end_state is None:
            self.end_state = (q, v)  # = the closed form at (th1, end_vel)
        return q, v, a


class _WrenchModel:
    """How a phase obtains the contact wrench of each sample (chosen once per phase).

    :meth:`wrench` maps the terms ``(H, g, A, b)`` of the base equations
    (:func:`~bipedopt.dynamics.distribution.distribution_terms`) to the wrench and
    adds the model's rows; :meth:`finish` registers lifted definitions after the last
    sample.
    """

    def wrench(self, k: int, label: str, terms) -> ca.SX:
        """The wrench of sample ``k``."""
        raise NotImplementedError

    def finish(self) -> None:
        """Register what the model lifted (nothing by default)."""


class _UniqueWrench(_WrenchModel):
    """Single support: the unique wrench solved from the base equations, eq. (28)."""

    def wrench(self, k: int, label: str, terms) -> ca.SX:
        """``A^-1 b``."""
        _, _, Aeq, beq = terms
        return ca.solve(Aeq, beq)


class _PaperWrench(_WrenchModel):
    """Double support, ``distribution="paper"``: the closed form of the distribution.

    ``min Gamma^T Gamma`` subject to the base equations, eqs. (19), (26), solved
    through its KKT system inside the NLP.
    """

    def wrench(self, k: int, label: str, terms) -> ca.SX:
        """The primal part of the KKT solution."""
        H, g_, Aeq, beq = terms
        m = Aeq.shape[0]
        K = ca.blockcat([[H, Aeq.T], [Aeq, ca.SX.zeros(m, m)]])
        return ca.solve(K, ca.vertcat(-g_, beq))[:H.shape[0]]


class _WrenchVariables(_WrenchModel):
    """Wrenches as variables in units of m g, tied by the base equations (``"dynamics"``).

    Double support (``distribution="qp"``, block ``<key>.wrench``): eq. (11); at the
    optimum each sample's wrench solves the distribution QP.
    """

    suffix = ".wrench"

    def __init__(self, b: _Builder, layout: PhaseLayout, weight: float):
        self.b, self.weight = b, weight
        contacts = layout.contacts
        self.nc = sum(c.dim for c in contacts)
        self.name = f"{layout.key}{self.suffix}"
        self.lam = b.var(self.name, [f"{c}.{comp}[{k}]" for k in range(len(layout.quadrature_tau))
                                     for c in contacts for comp in c.components], -5.0, 5.0)

    def wrench(self, k: int, label: str, terms) -> ca.SX:
        """The variables of sample ``k`` [N, N.m] and their base-equation rows."""
        _, _, Aeq, beq = terms
        lam = self.weight * self.lam[k * self.nc:(k + 1) * self.nc]
        self.b.add("dynamics", label, (Aeq @ lam - beq) / self.weight, 0.0, 0.0)
        return lam


class _LiftedReaction(_WrenchVariables):
    """Single support with ``lift_dynamics``: the unique wrench (eq. (28)) as variables.

    Block ``<key>.reaction``, tied by the base equations: no symbolic solve inside
    every row and the cost.
    """

    suffix = ".reaction"

    def __init__(self, b: _Builder, layout: PhaseLayout, weight: float):
        super().__init__(b, layout, weight)
        self.definitions = []

    def wrench(self, k: int, label: str, terms) -> ca.SX:
        """The variables of sample ``k``; their definition is eq. (28)."""
        lam = super().wrench(k, label, terms)
        _, _, Aeq, beq = terms
        self.definitions.append(ca.solve(Aeq, beq) / self.weight)
        return lam

    def finish(self) -> None:
        """Register the block's definitions."""
        self.b.lifted.append((self.b.block(self.name), ca.vertcat(*self.definitions)))


class _Torques:
    """Joint torques as expressions of the motion and the wrench, eq. (12)."""

    def torque(self, k: int, label: str, tau) -> ca.SX:
        """The torques of sample ``k`` [N.m]."""
        return tau

    def finish(self) -> None:
        """Nothing is lifted."""


class _LiftedTorques(_Torques):
    """Joint torques as variables in units of their Table IV limits (``<key>.torque``).

    Tied by ``"actuation"`` rows: the cost and the torque rows become quadratic and
    linear in them.
    """

    def __init__(self, b: _Builder, layout: PhaseLayout, robot):
        self.b, self.unit = b, ca.DM(robot.torque_limit)
        self.name = f"{layout.key}.torque"
        self.tau = b.var(self.name, [f"tau_{robot.model.names[int(j)]}[{k}]"
                                     for k in range(len(layout.quadrature_tau))
                                     for j in robot.actuated_joint_ids], -100.0, 100.0)
        self.na = len(robot.actuated_v)
        self.definitions = []

    def torque(self, k: int, label: str, tau) -> ca.SX:
        """The variables of sample ``k`` [N.m] and their rows."""
        na = self.na
        self.definitions.append(tau / self.unit)
        self.b.add("actuation", label, tau / self.unit - self.tau[k * na:(k + 1) * na], 0.0, 0.0)
        return self.unit * self.tau[k * na:(k + 1) * na]

    def finish(self) -> None:
        """Register the block's definitions."""
        self.b.lifted.append((self.b.block(self.name), ca.vertcat(*self.definitions)))


@dataclass
class _Phase:
    """What the samples and the closing transition of one phase share (internal)."""

    index: int
    phase: Phase
    transition: Transition
    layout: PhaseLayout
    kin: PhaseKinematics
    duration: ca.SX
    end: tuple[ca.SX, ca.SX]  # spline end position and velocity
    samples: _DirectSamples | _LiftedSamples
    jacobian: ca.Function
    cone: np.ndarray  # C of eqs. (29), (31): rows C lam >= 0
    chain: _OpenChain | _LiftedClosedChain
    wrench: _WrenchModel
    torques: _Torques
    record: dict  # per-sample q, v, a, tau, lam for the "samples" Function


# -- the stages of build_problem ----------------------------------------------------------


class _Transcription:
    """The stages that write one gait's NLP into a :class:`_Builder` (internal).

    :func:`build_problem` calls them in order: :meth:`motion_variables`,
    :meth:`landing`, :meth:`timing`, :meth:`phase` for each phase (each
    :meth:`sample`, then the :meth:`transition` that ends it) and :meth:`problem`.
    Each stage appends its variable blocks and rows, so the order of the calls is the
    order of x and g.
    """

    def __init__(self, robot, gait: Gait, knots: Knots, options: ProblemOptions):
        self.robot, self.gait, self.knots, self.options = robot, gait, knots, options
        self.b = _Builder(robot, gait, knots, options)
        self.kin = self.b.kin
        self.weight = robot.total_mass * 9.81  # [N], scale of the wrench variables
        self.act = [int(j) for j in robot.actuated_v]
        self.cost = 0
        self.phase_params: list[ca.SX] = []
        self.records: list[dict] = []

    # -- motion variables (Tables II and III) ----------------------------------------
    def motion_variables(self) -> None:
        """d, T_DS, the landing configuration, then each phase's spline variables."""
        b, options = self.b, self.options
        self.d = b.var("d", ["d"], 0.05, 1.5)
        self.T_ds = b.var("T_ds", ["T_ds"], options.min_ds_duration, options.max_ds_duration)
        names = self.gait.landing.at.independent()
        self.land = b.var("landing.q", [f"{n}(T)" for n in names],
                          [-0.5 if n == "x" else (0.3 if n == "y" else -1.5) for n in names],
                          [1.5 if n == "x" else (1.2 if n == "y" else 1.5) for n in names])
        self.layouts = [self._layout(phase) for phase in self.gait.phases]
        self.phase_vars = [self._phase_variables(phase, lay)
                           for phase, lay in zip(self.gait.phases, self.layouts, strict=True)]
        self.n_motion = sum(blk.size for blk in b.blocks)

    def _layout(self, phase: Phase) -> PhaseLayout:
        """The phase's samples: the Lobatto nodes, then its extra samples (weight 0)."""
        options, n = self.options, self.knots[phase.key]
        quad = lobatto(n, options.ds_nodes_per_interval if phase.key == "ds"
                       else options.nodes_per_interval)
        # in the given order: samples added later get later indices (stable labels)
        extra = list(dict.fromkeys(t for key, t in options.extra_samples if key == phase.key))
        return PhaseLayout(phase.name, phase.key, phase.configuration,
                           phase.configuration.independent(), n, np.r_[quad.tau, extra],
                           np.r_[quad.weights, np.zeros(len(extra))],
                           contact_set(phase.configuration.contacts()))

    def _phase_variables(self, phase: Phase, lay: PhaseLayout) -> tuple:
        """End velocities, free end positions and inner knots of ``phase``.

        The last phase has no end positions: they follow from the landing configuration.
        """
        b, key, names, n = self.b, lay.key, lay.independent, lay.n_knots
        end_vel = b.var(f"{key}.end_velocity", [f"d{nm}({key} end)" for nm in names], -30.0, 30.0)
        if phase is self.gait.phases[-1]:
            end_pos = None
        else:
            free = [nm for nm in names if nm not in phase.end]
            end_pos = b.var(f"{key}.end", [f"{nm}({key} end)" for nm in free], -1.5, 1.5)
        inner = b.var(f"{key}.knots", [f"{nm}[{k}]" for k in range(1, n - 1) for nm in names],
                      -1.5, 1.5) if n > 2 else ca.SX(0, 1)
        return end_pos, end_vel, inner

    # -- landing ---------------------------------------------------------------------
    def landing(self) -> None:
        """State at t = T, the landing impact (eq. (4) or (5)), then the leg swap (eq. (7)).

        Sets the start state of the first phase and the points on the ground at t = 0.
        """
        b, d, transition = self.b, self.d, self.gait.landing
        P, Pinv, A = self.robot.paper_to_model, self.robot.model_to_paper, _swap_matrix()
        land_kin = self.kin.phase(transition.at)
        q_land_p = land_kin.configuration(self.land, d)
        family("reach").rows(b, land_kin, self.land, d, "landing")
        last = self.layouts[-1]
        self.theta_T = ca.vertcat(*(q_land_p[PAPER_ORDER.index(nm)] for nm in last.independent))
        _, v_T_pin, _ = self.kin.phase(last.configuration).motion(
            self.theta_T, self.phase_vars[-1][1], ca.SX.zeros(len(last.independent)), d)
        q_T_pin = ca.DM(P) @ q_land_p
        contacts = contact_set(transition.impact)
        crossing = CrossingExpressions("landing", len(self.gait.phases) - 1, transition, q_T_pin,
                                       v_T_pin, contacts)
        _rows(BEFORE_IMPACT, b, crossing)
        v_plus, imp = b.impact_map(contacts, q_T_pin, v_T_pin, "landing.impact")
        _rows(AFTER_IMPACT, b, replace(crossing, v_plus=v_plus, impulse=imp))
        shift = ca.DM.zeros(9)
        shift[PAPER_ORDER.index("x")] = 1.0
        self.q_start_p = ca.DM(A) @ q_land_p - d * shift
        self.v_start_p = ca.DM(A) @ (ca.DM(Pinv) @ v_plus)

    def timing(self) -> None:
        """Phase durations from T_DS and the step duration T = d / v (eq. (9))."""
        self.T_total = self.d / self.b.v
        self.durations = self.gait.durations(self.T_ds, self.T_total)
        family("duration").rows(self.b, self.gait, self.durations)

    # -- phases ----------------------------------------------------------------------
    def phase(self, i: int) -> None:
        """Phase ``i``: its models, each sample, then the transition that ends it."""
        ph = self._phase_models(i)
        for k in range(len(ph.layout.quadrature_tau)):
            self.sample(ph, k)
        ph.wrench.finish()
        ph.torques.finish()
        if i < len(self.gait.phases) - 1:  # the landing is handled by landing()
            self.transition(ph)

    def _spline(self, i: int) -> tuple[_DirectSamples | _LiftedSamples, ca.SX, ca.SX]:
        """Phase ``i``'s splines from the current start state; its samples and end position."""
        phase, lay, Ti = self.gait.phases[i], self.layouts[i], self.durations[i]
        names, n, key = lay.independent, lay.n_knots, lay.key
        idx = [PAPER_ORDER.index(nm) for nm in names]
        end_pos, end_vel, inner = self.phase_vars[i]
        if end_pos is None:
            th1 = self.theta_T
        else:
            free = iter(ca.vertsplit(end_pos))
            th1 = ca.vertcat(*(ca.SX(phase.end[nm]) if nm in phase.end else next(free)
                               for nm in names))
        spline = _SplineParameters(
            ca.vertcat(*(self.q_start_p[k] for k in idx)),
            ca.vertcat(*(self.v_start_p[k] for k in idx)),
            ca.reshape(inner, len(names), n - 2) if n > 2 else ca.SX(len(names), 0),
            th1, end_vel, Ti)
        exact = _DirectSamples(spline.matrix(), basis(n, lay.quadrature_tau), Ti)
        if not self.options.lifted:
            self.phase_params.append(exact.params)
            return exact, th1, end_vel
        # Lift the phase's boundary states and every sample's (theta, dtheta, ddtheta)
        # into variables tied by equalities: each sample's nonlinear rows then depend
        # on a few variables only, and the exact Hessian stays small and sparse.
        params = self._lift_boundary(key, names, spline, end_pos is None).matrix()
        self.phase_params.append(params)
        return _LiftedSamples(self.b, key, names, exact, params), th1, end_vel

    def _lift_boundary(self, key: str, names, spline: _SplineParameters,
                       lift_end: bool) -> _SplineParameters:
        """The spline with its start state (and with ``lift_end`` its end) lifted."""
        b = self.b
        return replace(
            spline,
            start=b.lift(f"{key}.start", [f"{nm}({key} start)" for nm in names],
                         spline.start, 3.0),
            start_velocity=b.lift(f"{key}.start_velocity",
                                  [f"d{nm}({key} start)" for nm in names],
                                  spline.start_velocity, 60.0),
            end=b.lift(f"{key}.end_lifted", [f"{nm}({key} end)" for nm in names], spline.end,
                       3.0) if lift_end else spline.end)

    def _phase_models(self, i: int) -> _Phase:
        """Phase ``i``'s splines and its chain, wrench and torque models."""
        phase, lay, transition = self.gait.phases[i], self.layouts[i], self.gait.transitions[i]
        kin = self.kin.phase(phase.configuration)
        samples, th1, end_vel = self._spline(i)
        jacobian = self.b.jacobian(lay.contacts)
        # blocks after the spline's: wrench (if variables), closed-chain angles, torques
        wrench = self._wrench_model(lay)
        cone, _, _ = distribution_constraints(self.robot, lay.contacts)
        record = {"q": [], "v": [], "a": [], "tau": [], "lam": []}
        self.records.append(record)
        if self.options.lifted and kin.closed_motion is not None:
            chain = _LiftedClosedChain(self.b, lay.key, kin, samples, len(lay.quadrature_tau),
                                       self.d, tuple(self.kin.closed_legs(phase.configuration)))
        else:
            chain = _OpenChain(kin, self.d)
        lift_torques = self.options.lifted and self.options.lift_dynamics
        torques = _LiftedTorques(self.b, lay, self.robot) if lift_torques else _Torques()
        return _Phase(i, phase, transition, lay, kin, self.durations[i], (th1, end_vel), samples,
                      jacobian, cone, chain, wrench, torques, record=record)

    def _wrench_model(self, lay: PhaseLayout) -> _WrenchModel:
        """Eq. (28) in single support; eq. (11) or eqs. (19)/(26) in double support."""
        options = self.options
        if len(lay.contacts) <= 1:
            if options.lifted and options.lift_dynamics:
                return _LiftedReaction(self.b, lay, self.weight)
            return _UniqueWrench()
        if options.distribution == "qp":
            return _WrenchVariables(self.b, lay, self.weight)
        return _PaperWrench()

    def sample(self, ph: _Phase, k: int) -> None:
        """Sample ``k``: motion, wrench, torques (eq. (12)), cost term (8) and rows."""
        b, lay, d = self.b, ph.layout, self.d
        tau_k, label = lay.quadrature_tau[k], f"{lay.key}[{k}]"
        th, dth, ddth = ph.samples.values(k)
        q, v, a = ph.chain.motion(k, label, th, dth, ddth, tau_k)
        h = b.sym.rnea(q, v, a)
        J = ph.jacobian(q)
        lam = ph.wrench.wrench(k, label, distribution_terms(self.robot, J, h))
        tau = ph.torques.torque(k, label, h[self.act] - J[:, self.act].T @ lam)  # eq. (12)
        self.cost += ph.duration * lay.quadrature_w[k] * ca.sumsqr(tau)
        b.cost_terms[label] = (lay.quadrature_w[k], ph.duration * ca.sumsqr(tau) / d)
        for name, value in (("q", q), ("v", v), ("a", a), ("tau", tau), ("lam", lam)):
            ph.record[name].append(value.T)
        _, row_families, _ = distribution_constraints(self.robot, lay.contacts)
        absolute = self.options.limited_speeds == "absolute"
        expressions = SampleExpressions(
            label, tau_k, q, v, tau, v[self.act], ca.DM(ph.cone) @ lam, tuple(row_families),
            ph.chain.closed_legs, ph.kin, th, d, self.gait.grounded(ph.index, tau_k),
            ca.DM(self.robot.link_rate_matrix()) @ v if absolute else None)
        _rows(SAMPLE_ROWS, b, expressions)

    def transition(self, ph: _Phase) -> None:
        """The impact (eqs. (3)-(6)) and take-off ending ``ph``: the next start state."""
        b, key, transition = self.b, ph.layout.key, ph.transition
        P, Pinv = self.robot.paper_to_model, self.robot.model_to_paper
        if ph.chain.end_state is not None:  # the last sample is the phase end (spline rows)
            q_end, v_end = ph.chain.end_state
            q_end_p = ca.DM(Pinv) @ q_end
        else:
            th1, end_vel = ph.end
            q_end_p = ph.kin.configuration(th1, self.d)
            _, v_end, _ = ph.kin.motion(th1, end_vel, ca.SX.zeros(len(ph.layout.independent)),
                                        self.d)
        # (each use of the configuration is its own product P q: the expressions' graph,
        # and so the compiled kernels' cache keys, stay as they are)
        crossing = CrossingExpressions(f"{key} end", ph.index, transition, None, v_end)
        if transition.impact is not None:
            contacts = contact_set(transition.impact)
            crossing = replace(crossing, q=ca.DM(P) @ q_end_p, contacts=contacts)
            _rows(BEFORE_IMPACT, b, crossing)
            v_end, imp = b.impact_map(contacts, ca.DM(P) @ q_end_p, v_end, f"{key}.impact")
            crossing = replace(crossing, impulse=imp)
            _rows(("impulse",), b, crossing)
        _rows(("takeoff",), b, replace(crossing, q=ca.DM(P) @ q_end_p, v_plus=v_end))
        self.q_start_p, self.v_start_p = q_end_p, ca.DM(Pinv) @ v_end

    # -- functions -------------------------------------------------------------------
    def problem(self) -> GaitProblem:
        """The :class:`GaitProblem` of everything written so far."""
        b = self.b
        cost = self.cost / self.d  # criterion (8)
        x, p, g = ca.vertcat(*b.xs), ca.vertcat(b.v, b.scale), ca.vertcat(*b.g)
        return GaitProblem(
            robot=self.robot, gait=self.gait, knots=self.knots, options=self.options,
            blocks=b.blocks, n_motion=self.n_motion, nx=x.shape[0], rows=b.rows,
            lbx=np.array(b.lbx), ubx=np.array(b.ubx), phases=self.layouts,
            nlp={"x": x, "p": p, "f": cost, "g": g}, functions=self.functions(x, p, cost, g),
            build_seconds=0.0, kinematics=self.kin, cost_terms=b.cost_terms)

    def functions(self, x, p, cost, g) -> dict[str, ca.Function]:
        """``cost``, ``g``, ``phase_params``, ``samples`` and, if any, ``lift`` of (x, p)."""
        params_out = [self.d, self.T_ds, self.T_total] + self.phase_params
        functions = {
            "cost": ca.Function("cost", [x, p], [cost], ["x", "p"], ["cost"]),
            "g": ca.Function("g", [x, p], [g], ["x", "p"], ["g"]),
            "phase_params": ca.Function("phase_params", [x, p], params_out),
            "samples": ca.Function("samples", [x, p], [ca.vertcat(*rec[k]) for rec in self.records
                                                       for k in ("q", "v", "a", "tau", "lam")]),
        }
        if self.b.lifted:
            functions["lift"] = ca.Function("lift", [x, p], [self.lifted_values(x)])
        return functions

    def lifted_values(self, x) -> ca.SX:
        """The lifted blocks as functions of the other variables.

        A definition may use earlier lifted blocks: substitute the definitions in order.
        """
        lifted = self.b.lifted
        # GaitProblem.complete fills the lifted blocks in their order in x
        assert [blk.name for blk, _ in lifted] == [blk.name for blk in self.b.blocks
                                                   if blk.name.endswith(LIFTED_BLOCKS)]
        syms = [x[blk.slice] for blk, _ in lifted]
        values = []
        for j, (_, expr) in enumerate(lifted):
            values.append(ca.substitute([expr], syms[:j], values)[0] if j else expr)
        return ca.vertcat(*values)


def build_problem(gait="heel-toe", *, robot=None, knots=None, options: ProblemOptions | None = None,
                  distribution: str | None = None) -> GaitProblem:
    """Build the NLP of ``gait`` for ``robot``.

    Args:
        gait: catalog name or alias (``"flat-foot"``/``"gait1"``, ``"heel-toe"``/``"gait2"``)
            or a :class:`~bipedopt.gait.catalog.Gait`.
        robot: a :class:`bipedopt.Biped` (default: the Hydroid).
        knots: knot counts (default: the paper's).
        options: transcription options.
        distribution: shortcut for ``options.distribution``.

    Returns:
        The :class:`GaitProblem`.
    """
    from bipedopt.robot.biped import Biped

    t_start = time.perf_counter()
    gait = get_gait(gait)
    robot = robot or Biped.hydroid()
    knots = Knots.parse(knots, gait)
    options = options or ProblemOptions()
    if distribution is not None:
        options = ProblemOptions(**{**options.__dict__, "distribution": distribution})
    nlp = _Transcription(robot, gait, knots, options)
    nlp.motion_variables()  # Tables II and III
    nlp.landing()  # state at t = T, landing impact and leg swap: the state at t = 0
    nlp.timing()
    for i in range(len(gait.phases)):
        nlp.phase(i)  # its samples, then the transition to the next phase
    problem = nlp.problem()
    problem.build_seconds = time.perf_counter() - t_start
    return problem


def _rows(families, nlp: _Builder, expressions) -> None:
    """Write the rows of the named constraint ``families``, in this order."""
    for name in families:
        fam = family(name)
        if isinstance(expressions, SampleExpressions):
            fam.sample_rows(nlp, expressions)
        else:
            fam.crossing_rows(nlp, expressions)


__all__ = ["build_problem", "GaitProblem", "Knots", "ProblemOptions", "DISTRIBUTIONS", "FAMILIES",
           "LEG_COORDINATES"]
