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
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from bipedopt.dynamics.contact import contact_jacobian_function, contact_set, impact_function
from bipedopt.dynamics.distribution import distribution_constraints, distribution_terms
from bipedopt.dynamics.symbolic import SymbolicModel
from bipedopt.exceptions import ChoiceError, ParameterError
from bipedopt.gait.catalog import (
    LEG_COORDINATES,
    LEG_SWAP,
    PAPER_ORDER,
    SIDES,
    Configuration,
    Gait,
    get_gait,
)
from bipedopt.gait.parametrization import REACH_LIMIT, ChainKinematics
from bipedopt.gait.splines import basis, lobatto

DISTRIBUTIONS = ("qp", "paper")
FAMILIES = ("torque", "velocity", "power", "unilateral", "friction", "cop", "impulse",
            "takeoff", "touchdown", "clearance", "knee", "position", "reach", "duration")
LIFTED_FAMILIES = ("dynamics", "spline", "continuity", "closure", "actuation", "impact")
"""Equality families of the NLP besides :data:`FAMILIES` (eq. (11) and the lifting ties)."""
LIFTED_BLOCKS = (".start", ".start_velocity", ".end_lifted", ".samples", ".dependent",
                 ".reaction", ".torque", ".impact")
"""Name endings of the lifted variable blocks (functions of the other variables)."""
_FOOT_POINTS = {"sole": ("heel", "sole", "toe"), "heel": ("heel",), "toe": ("toe",)}


@dataclass(frozen=True)
class Knots:
    """Number of spline knots per phase kind (>= 2 each).

    Attributes:
        ss: knots of the single-support phase (paper: 4 for gait 1, 3 for gait 2).
        ds: knots of the double-support phase (paper: 2 for gait 1, 3 for gait 2).
    """

    ss: int
    ds: int

    def __post_init__(self):
        for name in ("ss", "ds"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 2:
                raise ParameterError(f"knots.{name}", value, "an integer >= 2",
                                     "A clamped cubic spline needs at least its two end knots.")

    def __getitem__(self, key: str) -> int:
        return getattr(self, key)

    def refined(self) -> Knots:
        """Nested refinement: every knot interval halved (n -> 2 n - 1)."""
        return Knots(2 * self.ss - 1, 2 * self.ds - 1)

    @classmethod
    def parse(cls, knots, gait: Gait) -> Knots:
        """Knots from None (the paper's), a Knots, a dict or an (ss, ds) pair."""
        if knots is None:
            return cls(**gait.default_knots)
        if isinstance(knots, Knots):
            return knots
        if isinstance(knots, dict):
            unknown = set(knots) - {"ss", "ds"}
            if unknown:
                raise ChoiceError("knots key", sorted(unknown)[0], ("ss", "ds"))
            return cls(**{**gait.default_knots, **knots})
        try:
            ss, ds = knots
        except (TypeError, ValueError) as err:
            raise ParameterError("knots", knots, "None, Knots(ss, ds), {'ss': n, 'ds': m} "
                                 "or an (ss, ds) pair") from err
        return cls(ss, ds)


@dataclass(frozen=True)
class ProblemOptions:
    """Options of the NLP transcription.

    Attributes:
        nodes_per_interval: Gauss-Lobatto nodes per knot interval of the single support
            (constraint samples and quadrature nodes; 7 integrates degree 11 exactly).
        ds_nodes_per_interval: the same for the double support, where the torques vary
            fastest and the force redistribution has the least freedom.
        limit_margin: fraction of each Table IV limit kept free at the samples, to
            cover overshoot between samples (certification checks a dense grid).
        min_ds_duration: lower bound of T_DS [s].
        min_ss_duration: lower bound of T_SS [s].
        distribution: ``"qp"`` (DS wrenches are NLP variables; at the optimum each
            sample's wrench solves the distribution QP) or ``"paper"`` (closed form
            r2 = K^+ M, eqs. (19), (26), inside the NLP).
        clearance_margin: heel and toe height kept at mid-phase samples [m], tapered as
            4 tau (1 - tau) to zero at the phase ends where the foot touches down or
            lifts off (so eq. (32) holds between samples; certified densely).
        knee_margin: knee flexion kept at the samples [rad] (no counter-flexion).
        extra_samples: ``(phase key, tau)`` pairs of constraint-only samples (no cost
            weight), added where a certification found a violation between samples.
        lifted: lift each sample's spline values and each phase's boundary state into
            variables tied by equality rows (families ``"spline"``, ``"continuity"``),
            and the closed-chain legs' angles of the double-support samples, tied by the
            holonomic closure (family ``"closure"``): the same optimum, and since each
            sample's nonlinear rows then depend on a few variables only, a sparse exact
            Hessian far cheaper to evaluate than that of the nested closed forms.
        lift_dynamics: with ``lifted``, also lift each sample's joint torques (family
            ``"actuation"``), the single-support wrench (``"dynamics"``, eq. (28)) and the
            impacts' velocities and impulses (``"impact"``): the exact Hessian is cheaper
            still, but from the built-in guess IPOPT needs more iterations and may reach
            another local optimum, so it is off by default. From a neighbour's optimum it
            converges as well, each iteration cheaper: sweeps solve their warm starts with
            it (:func:`bipedopt.optimize.sweep.solve_gait`).
        rear_toe_impulse: ``"zero"`` imposes (30) on a rear toe that keeps contact at an
            impact as the equivalent i = 0 (the cone admits nothing else); ``"cone"``
            keeps the inequality form (degenerate: no interior).
    """

    nodes_per_interval: int = 7
    ds_nodes_per_interval: int = 9
    limit_margin: float = 0.01
    min_ds_duration: float = 0.01
    min_ss_duration: float = 0.1
    distribution: str = "qp"
    rear_toe_impulse: str = "cone"
    clearance_margin: float = 0.002
    knee_margin: float = 0.005
    extra_samples: tuple[tuple[str, float], ...] = ()
    lifted: bool = True
    lift_dynamics: bool = False

    def __post_init__(self):
        if self.rear_toe_impulse not in ("zero", "cone"):
            raise ChoiceError("rear_toe_impulse", self.rear_toe_impulse, ("zero", "cone"))
        if self.distribution not in DISTRIBUTIONS:
            raise ChoiceError("distribution", self.distribution, DISTRIBUTIONS)
        if not 0.0 <= self.limit_margin < 0.5:
            raise ParameterError("limit_margin", self.limit_margin, "in [0, 0.5)")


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
        values = np.array(self.functions["lift"](x, [v, 1.0])).ravel()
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
        """Constraint families present, in :data:`FAMILIES` order."""
        present = {r.family for r in self.rows}
        return [f for f in (*FAMILIES, *LIFTED_FAMILIES) if f in present]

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
        self.x0_hint: list[float] = []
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

    def limits(self, q, v, tau, label: str, closed: tuple[str, ...] = ()) -> None:
        """Table IV torque, velocity and power limits, scaled by the limit scale.

        Each is one two-sided row in units of its (scaled, margined) limit:
        ``-1 <= value / (s (1 - margin) limit) <= 1``. The knee rows of the ``closed``
        sides (lifted closed-chain legs) also keep the flexion below pi: with the lower
        bound this selects the IK's branch among the closure's solutions (the IK's
        flexion, pi minus the knee's interior angle, is always below pi).
        """
        r = self.robot
        keep = 1.0 - self.options.limit_margin
        qd = v[[int(i) for i in r.actuated_v]]
        for family, value, bound in (("torque", tau, r.torque_limit),
                                     ("velocity", qd, r.velocity_limit),
                                     ("power", tau * qd, r.power_limit)):
            self.add(family, label, value / (self.scale * keep * ca.DM(bound)), -1.0, 1.0)
        iq = [int(self.robot.model.joints[j].idx_q) for j in self.robot.actuated_joint_ids]
        lo, hi = self.robot.position_limit[:, 0], self.robot.position_limit[:, 1]
        finite = np.isfinite(lo) & np.isfinite(hi) & (hi - lo < 100.0)
        if finite.any():  # URDF joint-angle limits
            sel = [iq[k] for k in np.flatnonzero(finite)]
            self.add("position", label, q[sel], lo[finite], hi[finite])
        knee_ids = [self.robot.joint_ids[s][1] for s in SIDES]
        knees = [self.robot.model.joints[j].idx_q for j in knee_ids]
        sign = ca.DM([self.robot.joint_sign(j) for j in knee_ids])  # flexion > 0 about +y
        ub = [np.pi - self.options.knee_margin if s in closed else np.inf for s in SIDES]
        self.add("knee", label, sign * q[knees] - self.options.knee_margin, 0.0,
                 np.array(ub))  # no counter-flexion


def _swap_matrix() -> np.ndarray:
    """Eq. (7) in paper coordinates: exchange leg 1 and leg 2."""
    A = np.zeros((9, 9))
    for new, old in LEG_SWAP.items():
        A[PAPER_ORDER.index(new), PAPER_ORDER.index(old)] = 1.0
    return A


def _points_in_contact(support: dict) -> set[tuple[str, str]]:
    return {(side, p) for side, hold in support.items() for p in _FOOT_POINTS[hold.point]}


def _swapped(conf: Configuration) -> dict:
    other = {"left": "right", "right": "left"}
    return {other[s]: h for s, h in conf.support.items()}


def _impulse_rows(b: _Builder, contacts, imp, label: str) -> None:
    """Eq. (30) (non-strict: i_z >= 0) and the impulse CoP inside a flat sole (eq. (31)).

    A rear toe that keeps contact through the impact cannot take an impulse inside
    the friction cone (|i_x / i_z| ~ (L_f - l_f) / H_f = 2 > mu, see docs/results.md),
    so with ``rear_toe_impulse="zero"`` its cone rows -- which then admit only
    i = 0 and have no interior -- are replaced by the equivalent equality i = 0.
    """
    C, _, _ = distribution_constraints(b.robot, contacts)
    keep = np.ones(C.shape[0], dtype=bool)
    start, row = 0, 0
    for c in contacts:
        n_rows = 5 if c.kind == "flat" else 3
        if c.kind == "toe" and len(contacts) > 1 and b.options.rear_toe_impulse == "zero":
            b.add("impulse", f"{label} {c.side} toe = 0", imp[start:start + c.dim], 0.0, 0.0)
            keep[row:row + n_rows] = False
        start += c.dim
        row += n_rows
    b.add("impulse", label, ca.DM(C[keep]) @ imp)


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
    b = _Builder(robot, gait, knots, options)
    kin = b.kin
    P, Pinv, A = robot.paper_to_model, robot.model_to_paper, _swap_matrix()
    weight = robot.total_mass * 9.81  # [N], scale of the wrench variables

    # -- motion variables (Tables II and III) -------------------------------------------
    d = b.var("d", ["d"], 0.05, 1.5)
    T_ds = b.var("T_ds", ["T_ds"], options.min_ds_duration, 2.0)
    landing = gait.landing.at
    land_names = landing.independent()
    land = b.var("landing.q", [f"{n}(T)" for n in land_names],
                 [-0.5 if n == "x" else (0.3 if n == "y" else -1.5) for n in land_names],
                 [1.5 if n == "x" else (1.2 if n == "y" else 1.5) for n in land_names])
    layouts: list[PhaseLayout] = []
    phase_vars = []
    for phase in gait.phases:
        names = phase.configuration.independent()
        n = knots[phase.key]
        quad = lobatto(n, options.ds_nodes_per_interval if phase.key == "ds"
                       else options.nodes_per_interval)
        # in the given order: samples added later get later indices (stable labels)
        extra = list(dict.fromkeys(t for key, t in options.extra_samples if key == phase.key))
        layouts.append(PhaseLayout(phase.name, phase.key, phase.configuration, names, n,
                                   np.r_[quad.tau, extra],
                                   np.r_[quad.weights, np.zeros(len(extra))],
                                   contact_set(phase.configuration.contacts())))
        key = phase.key
        end_vel = b.var(f"{key}.end_velocity", [f"d{nm}({key} end)" for nm in names], -30.0, 30.0)
        if phase is gait.phases[-1]:
            end_pos = None  # from the landing configuration
        else:
            free = [nm for nm in names if nm not in phase.end]
            end_pos = b.var(f"{key}.end", [f"{nm}({key} end)" for nm in free], -1.5, 1.5)
        inner = b.var(f"{key}.knots", [f"{nm}[{k}]" for k in range(1, n - 1) for nm in names],
                      -1.5, 1.5) if n > 2 else ca.SX(0, 1)
        phase_vars.append((end_pos, end_vel, inner))
    n_motion = sum(blk.size for blk in b.blocks)

    # -- landing state at t = T (end of the last phase) ---------------------------------
    land_kin = kin.phase(landing)
    q_land_p = land_kin.configuration(land, d)
    b.add("reach", "landing", REACH_LIMIT - land_kin.reach(land, d))
    last = layouts[-1]
    last_kin = kin.phase(last.configuration)
    theta_T = ca.vertcat(*(q_land_p[PAPER_ORDER.index(nm)] for nm in last.independent))
    dtheta_T = phase_vars[-1][1]
    _, v_T_pin, _ = last_kin.motion(theta_T, dtheta_T, ca.SX.zeros(len(last.independent)), d)
    q_T_pin = ca.DM(P) @ q_land_p

    # landing impact (eq. (4) or (5)) then leg swap (eq. (7))
    land_contacts = contact_set(gait.landing.impact)
    _touchdown_rows(b, gait.landing, gait.phases[-1], q_T_pin, v_T_pin, "landing")
    v_plus, imp = b.impact_map(land_contacts, q_T_pin, v_T_pin, "landing.impact")
    _impulse_rows(b, land_contacts, imp, "landing impulse")
    for side, point in gait.landing.takeoff:
        b.add("takeoff", f"landing {side} {point}",
              b.point_velocity(side, point, q_T_pin, v_plus)[2])
    shift = ca.DM.zeros(9)
    shift[PAPER_ORDER.index("x")] = 1.0
    q0_p = ca.DM(A) @ q_land_p - d * shift
    v0_p = ca.DM(A) @ (ca.DM(Pinv) @ v_plus)

    # -- phases ----------------------------------------------------------------------
    T_total = d / b.v
    durations = gait.durations(T_ds, T_total)
    for phase, Ti in zip(gait.phases, durations, strict=True):
        if phase.key == "ss":
            b.add("duration", "T_ss", Ti - options.min_ss_duration)
    cost = 0
    q_start_p, v_start_p = q0_p, v0_p
    before = _points_in_contact(_swapped(landing))  # points on the ground at t = 0
    phase_params = []
    ds_wrenches = []
    samples: list[dict] = []
    for i, (phase, lay) in enumerate(zip(gait.phases, layouts, strict=True)):
        pk = kin.phase(phase.configuration)
        names, n, Ti = lay.independent, lay.n_knots, durations[i]
        idx = [PAPER_ORDER.index(nm) for nm in names]
        th0 = ca.vertcat(*(q_start_p[k] for k in idx))
        dth0 = ca.vertcat(*(v_start_p[k] for k in idx))
        end_pos, end_vel, inner = phase_vars[i]
        if end_pos is None:
            th1 = theta_T
        else:
            free = iter(ca.vertsplit(end_pos))
            th1 = ca.vertcat(*(ca.SX(phase.end[nm]) if nm in phase.end else next(free)
                               for nm in names))
        inner_m = ca.reshape(inner, len(names), n - 2) if n > 2 else ca.SX(len(names), 0)
        # spline parameter matrix: rows = coordinates, columns = [knots..., T*slope0, T*slope1]
        Pm_expr = ca.horzcat(th0, inner_m, th1, Ti * dth0, Ti * end_vel)
        E0, E1, E2 = basis(n, lay.quadrature_tau)
        key = lay.key
        if options.lifted:
            # Lift the phase's boundary states and every sample's (theta, dtheta, ddtheta)
            # into variables tied by equalities: each sample's nonlinear rows then depend
            # on a few variables only, and the exact Hessian stays small and sparse.
            th0 = b.lift(f"{key}.start", [f"{nm}({key} start)" for nm in names], th0, 3.0)
            dth0 = b.lift(f"{key}.start_velocity", [f"d{nm}({key} start)" for nm in names],
                          dth0, 60.0)
            if end_pos is None:
                th1 = b.lift(f"{key}.end_lifted", [f"{nm}({key} end)" for nm in names], th1,
                             3.0)
            Pm = ca.horzcat(th0, inner_m, th1, Ti * dth0, Ti * end_vel)
            m_s = len(lay.quadrature_tau)
            nn = len(names)
            Z_expr = ca.vertcat(*(ca.vertcat(Pm_expr @ ca.DM(E0[k]), Pm_expr @ ca.DM(E1[k]) / Ti,
                                             Pm_expr @ ca.DM(E2[k]) / Ti**2)
                                  for k in range(m_s)))
            Z = b.lift(f"{key}.samples", [f"{w}{nm}[{k}]" for k in range(m_s)
                                          for w in ("", "d", "dd") for nm in names],
                       Z_expr, np.tile(np.r_[np.full(nn, 3.0), np.full(nn, 60.0),
                                             np.full(nn, 5000.0)], m_s), tie=False)
            for k in range(m_s):
                zk = Z[3 * nn * k:3 * nn * (k + 1)]
                b.add("spline", f"{key}[{k}]", ca.vertcat(
                    zk[:nn] - Pm @ ca.DM(E0[k]), Ti * zk[nn:2 * nn] - Pm @ ca.DM(E1[k]),
                    Ti**2 * zk[2 * nn:] - Pm @ ca.DM(E2[k])), 0.0, 0.0)
        else:
            Pm = Pm_expr
        phase_params.append(Pm)
        transition = gait.transitions[i]
        after = (_points_in_contact(transition.at.support) if transition.at is not None else set())
        if transition.impact is not None:
            after |= _points_in_contact({s: _hold(k) for s, k in transition.impact.items()})
        on_ground = _points_in_contact(phase.configuration.support)
        contacts = lay.contacts
        Jf = b.jacobian(contacts)
        double = len(contacts) > 1
        if double and options.distribution == "qp":
            nc = sum(c.dim for c in contacts)
            lam_all = b.var(f"{lay.key}.wrench",
                            [f"{c}.{comp}[{k}]" for k in range(len(lay.quadrature_tau))
                             for c in contacts for comp in c.components], -5.0, 5.0)
            ds_wrenches.append(lam_all)
        C, _, _ = distribution_constraints(robot, contacts)
        rec = {"q": [], "v": [], "a": [], "tau": [], "lam": []}
        samples.append(rec)
        m_s = len(lay.quadrature_tau)
        closed = options.lifted and pk.closed_motion is not None
        if closed:
            # Lift the closed-chain legs' angles (the IK outputs) of every sample, tied by
            # the holonomic closure at position, velocity and acceleration level: the
            # differentiated closed form (4th derivatives of acos/atan2 compositions in
            # the Hessian) is replaced by a few trigonometric rows.
            nd = len(pk.dependent)
            Phi = b.lift(f"{key}.dependent", [f"{w}{nm}[{k}]" for k in range(m_s)
                                              for w in ("", "d", "dd") for nm in pk.dependent],
                         ca.vertcat(*(ca.vertcat(*pk.dependent_motion(
                             Z[3 * nn * k:3 * nn * k + nn], Z[3 * nn * k + nn:3 * nn * k + 2 * nn],
                             Z[3 * nn * k + 2 * nn:3 * nn * (k + 1)], d)) for k in range(m_s))),
                         np.tile(np.r_[np.full(nd, 3.0), np.full(nd, 60.0), np.full(nd, 5000.0)],
                                 m_s), tie=False)
        lift_tau = options.lifted and options.lift_dynamics
        reaction = lift_tau and not double
        if reaction:
            # single support: the unique wrench (eq. (28)) as variables tied by the base
            # equations, instead of a symbolic solve inside every row and the cost
            nc = sum(c.dim for c in contacts)
            lam_all = b.var(f"{key}.reaction", [f"{c}.{comp}[{k}]" for k in range(m_s)
                                                for c in contacts for comp in c.components],
                            -5.0, 5.0)
            reaction_defs = []
        act = [int(j) for j in robot.actuated_v]
        if lift_tau:
            # the joint torques (eq. (12)) as variables in units of their Table IV limits:
            # the cost and the torque rows become quadratic and linear in them
            tau_unit = ca.DM(robot.torque_limit)
            tau_all = b.var(f"{key}.torque", [f"tau_{robot.model.names[int(j)]}[{k}]"
                                              for k in range(m_s)
                                              for j in robot.actuated_joint_ids], -100.0, 100.0)
            torque_defs = []
        for k, tau_k in enumerate(lay.quadrature_tau):
            label = f"{lay.key}[{k}]"
            if options.lifted:
                zk = Z[3 * nn * k:3 * nn * (k + 1)]
                th, dth, ddth = zk[:nn], zk[nn:2 * nn], zk[2 * nn:]
            else:
                th = Pm @ ca.DM(E0[k])
                dth = Pm @ ca.DM(E1[k]) / Ti
                ddth = Pm @ ca.DM(E2[k]) / Ti**2
            if closed:
                pk_ = Phi[3 * nd * k:3 * nd * (k + 1)]
                q, v, a, closure = pk.closed_motion(th, dth, ddth, pk_[:nd], pk_[nd:2 * nd],
                                                    pk_[2 * nd:], d)
                b.add("closure", label, closure, 0.0, 0.0)
                if tau_k == 1.0 and "end_state" not in rec:
                    rec["end_state"] = (q, v)  # = the closed form at (th1, end_vel)
            else:
                q, v, a = pk.motion(th, dth, ddth, d)
            h = b.sym.rnea(q, v, a)
            J = Jf(q)
            H, g_, Aeq, beq = distribution_terms(robot, J, h)
            if reaction:
                lam = weight * lam_all[k * nc:(k + 1) * nc]
                reaction_defs.append(ca.solve(Aeq, beq) / weight)
                b.add("dynamics", label, (Aeq @ lam - beq) / weight, 0.0, 0.0)  # eq. (28)
            elif not double:
                lam = ca.solve(Aeq, beq)  # single support: unique wrench, eq. (28)
            elif options.distribution == "qp":
                lam = weight * lam_all[k * nc:(k + 1) * nc]  # variables in units of m g
                b.add("dynamics", label, (Aeq @ lam - beq) / weight, 0.0, 0.0)  # eq. (11)
            else:  # closed form of min Gamma^T Gamma s.t. base equations (eqs. (19), (26))
                m = Aeq.shape[0]
                K = ca.blockcat([[H, Aeq.T], [Aeq, ca.SX.zeros(m, m)]])
                lam = ca.solve(K, ca.vertcat(-g_, beq))[:H.shape[0]]
            tau = h[act] - J[:, act].T @ lam  # eq. (12)
            if lift_tau:
                na = len(act)
                torque_defs.append(tau / tau_unit)
                b.add("actuation", label, tau / tau_unit - tau_all[k * na:(k + 1) * na], 0.0, 0.0)
                tau = tau_unit * tau_all[k * na:(k + 1) * na]
            cost += Ti * lay.quadrature_w[k] * ca.sumsqr(tau)
            b.cost_terms[label] = (lay.quadrature_w[k], Ti * ca.sumsqr(tau) / d)
            for name, value in (("q", q), ("v", v), ("a", a), ("tau", tau), ("lam", lam)):
                rec[name].append(value.T)
            _contact_rows(b, contacts, C, lam, label)
            b.limits(q, v, tau, label, tuple(kin.closed_legs(phase.configuration))
                     if closed else ())
            b.add("reach", label, REACH_LIMIT - pk.reach(th, d))
            excluded = on_ground | (before if tau_k == 0.0 else set()) | \
                (after if tau_k == 1.0 else set())
            for side in SIDES:
                for point in ("heel", "toe"):
                    if (side, point) not in excluded:
                        b.add("clearance", f"{label} {side} {point}",
                              b.point_height(side, point, q),
                              options.clearance_margin * 4 * tau_k * (1 - tau_k))
        if reaction:
            b.lifted.append((b.block(f"{key}.reaction"), ca.vertcat(*reaction_defs)))
        if lift_tau:
            b.lifted.append((b.block(f"{key}.torque"), ca.vertcat(*torque_defs)))
        # transition at the end of this phase (the landing is handled above)
        if i < len(gait.phases) - 1:
            if "end_state" in rec:  # the last sample is the phase end (spline rows)
                q_end, v_end = rec.pop("end_state")
                q_end_p = ca.DM(Pinv) @ q_end
            else:
                q_end_p = pk.configuration(th1, d)
                _, v_end, _ = pk.motion(th1, end_vel, ca.SX.zeros(len(names)), d)
            if transition.impact is not None:
                ic = contact_set(transition.impact)
                _touchdown_rows(b, transition, phase, ca.DM(P) @ q_end_p, v_end,
                                f"{lay.key} end")
                v_end, imp_i = b.impact_map(ic, ca.DM(P) @ q_end_p, v_end, f"{lay.key}.impact")
                _impulse_rows(b, ic, imp_i, f"{lay.key} end impulse")
            for side, point in transition.takeoff:
                b.add("takeoff", f"{lay.key} end {side} {point}",
                      b.point_velocity(side, point, ca.DM(P) @ q_end_p, v_end)[2])
            q_start_p, v_start_p = q_end_p, ca.DM(Pinv) @ v_end
            before = on_ground | after
    cost = cost / d  # criterion (8)

    x = ca.vertcat(*b.xs)
    p = ca.vertcat(b.v, b.scale)
    g = ca.vertcat(*b.g)
    params_out = [d, T_ds, T_total] + phase_params
    functions = {
        "cost": ca.Function("cost", [x, p], [cost], ["x", "p"], ["cost"]),
        "g": ca.Function("g", [x, p], [g], ["x", "p"], ["g"]),
        "phase_params": ca.Function("phase_params", [x, p], params_out),
        "samples": ca.Function("samples", [x, p], [ca.vertcat(*rec[k]) for rec in samples
                                                   for k in ("q", "v", "a", "tau", "lam")]),
    }
    # lifted blocks as functions of the others: substitute the definitions in order
    defs = [expr for _, expr in b.lifted]
    syms = [x[blk.slice] for blk, _ in b.lifted]
    if defs:
        values = []
        for j, expr in enumerate(defs):
            if j:
                expr = ca.substitute([expr], syms[:j], values)[0]
            values.append(expr)
        functions["lift"] = ca.Function("lift", [x, p], [ca.vertcat(*values)])
    # GaitProblem.complete fills the lifted blocks in their order in x
    assert [blk.name for blk, _ in b.lifted] == [blk.name for blk in b.blocks
                                                 if blk.name.endswith(LIFTED_BLOCKS)]
    problem = GaitProblem(
        robot=robot, gait=gait, knots=knots, options=options, blocks=b.blocks,
        n_motion=n_motion, nx=x.shape[0], rows=b.rows, lbx=np.array(b.lbx),
        ubx=np.array(b.ubx), phases=layouts, nlp={"x": x, "p": p, "f": cost, "g": g},
        functions=functions, build_seconds=0.0, kinematics=kin, cost_terms=b.cost_terms)
    problem.build_seconds = time.perf_counter() - t_start
    return problem


def _hold(kind: str):
    from bipedopt.gait.catalog import Foothold

    return Foothold({"flat": "sole"}.get(kind, kind), 0)


def touchdown_points(transition, phase) -> list[tuple[str, str]]:
    """Heel/toe points that touch the ground at ``transition`` (not on it in ``phase``)."""
    new = _points_in_contact({s: _hold(k) for s, k in transition.impact.items()})
    if transition.at is not None:
        new |= _points_in_contact(transition.at.support)
    new -= _points_in_contact(phase.configuration.support)
    return sorted(p for p in new if p[1] in ("heel", "toe"))


def _touchdown_rows(b: _Builder, transition, phase, q, v_minus, label: str) -> None:
    """The landing points move down (or not at all) just before the impact.

    Without it an impactless landing can approach from below the ground between the
    last samples (h(1) = 0 with dh/dt(1) > 0).
    """
    for side, point in touchdown_points(transition, phase):
        b.add("touchdown", f"{label} {side} {point}", -b.point_velocity(side, point, q,
                                                                          v_minus)[2])


def _contact_rows(b: _Builder, contacts, C: np.ndarray, lam, label: str) -> None:
    """Eq. (29) unilateral and friction, eq. (31) CoP inside a flat sole."""
    _, families, _ = distribution_constraints(b.robot, contacts)
    rows = ca.DM(C) @ lam
    for family in ("unilateral", "friction", "cop"):
        sel = [i for i, f in enumerate(families) if f == family]
        if sel:
            b.add(family, label, rows[sel])


__all__ = ["build_problem", "GaitProblem", "Knots", "ProblemOptions", "FAMILIES",
           "LEG_COORDINATES"]
