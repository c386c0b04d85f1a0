"""What it would take: limit scales by joint or family, and actuators sized for a speed.

Two questions a robot or exoskeleton designer asks of an infeasible speed:

* :func:`limit_scales` -- *which actuator holds this speed back?* For each group of
  Table IV limits (a joint kind: its torque, velocity and power limits; or a family: its
  limits on every joint), the smallest scale of that group's limits alone, the others at
  their printed values, under which the speed is feasible: λ* of the NLP whose limit
  scale multiplies that group's limits only
  (:attr:`~bipedopt.gait.transcription.ProblemOptions.scaled_limits`), solved and
  certified by the λ* machinery of :func:`~bipedopt.optimize_gait` (the gait at that
  scale passes :func:`~bipedopt.verify` judged at the group's scale, the other limits
  at 1). Infinite when no scale of that group suffices.
* :func:`size_actuators` -- *what motors would I need?* The smallest weighted set of
  per-joint torque, velocity and power limits under which every speed up to ``v_max``
  is feasible.

The limits are addressed as *limit cells* (:mod:`bipedopt.robot.limits`): one family
and joint kind, shared by both legs (``"torque.knee"``).
"""

from __future__ import annotations

import csv
import io
import json
import logging
import math
import numbers
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import casadi as ca
import numpy as np

from bipedopt.constraints import SAMPLED
from bipedopt.exceptions import ChoiceError, ParameterError
from bipedopt.gait.catalog import get_gait
from bipedopt.gait.transcription import Knots
from bipedopt.optimize.atlas import Atlas
from bipedopt.optimize.cache import cached_problem, default_robot, problem_of
from bipedopt.optimize.certify import phase_nodes, snap
from bipedopt.optimize.interrupts import _deferred_interrupts, evaluate
from bipedopt.optimize.ipopt import DEFAULT_IPOPT
from bipedopt.optimize.kernels import kernel_derivatives
from bipedopt.optimize.refine import transfer_vector
from bipedopt.optimize.solve import (
    SolveOptions,
    check_robot_and_options,
    check_speed,
    make_solution,
)
from bipedopt.optimize.strategy import optimize_gait
from bipedopt.robot.limits import (
    JOINT_KINDS,
    LIMIT_CELLS,
    LIMIT_FAMILIES,
    cell_limit,
    joint_kinds,
    limit_cells,
    with_limits,
)
from bipedopt.solution import GaitSolution, write_atomically
from bipedopt.verify import verify

log = logging.getLogger("bipedopt")

GROUPINGS = {"joint": JOINT_KINDS, "family": LIMIT_FAMILIES}
"""The groups of :func:`limit_scales`: by joint kind (its torque, velocity and power
limits) or by family (its limits on every joint)."""
NO_SCALE = 1e3 * (1.0 - 1e-6)
"""A companion solve that ends with s at its upper bound (1e3) found no scale that suffices."""
IPOPT_INFEASIBLE = "Infeasible_Problem_Detected"
"""IPOPT's status when it converges to a point of locally least infeasibility."""


@dataclass(frozen=True)
class GroupScale:
    """The smallest scale of one group's limits alone that makes a speed feasible.

    Attributes:
        group: the group's name (a joint kind or a family).
        cells: its limit cells (:data:`~bipedopt.robot.limits.LIMIT_CELLS`).
        scale: the scale; ``inf`` when no scale of this group alone suffices (the
            companion problem is locally infeasible), NaN when its solve failed
            otherwise. At or below 1 for a speed feasible under the printed limits (the
            headroom the group leaves, at the NLP's samples).
        solution: the gait at that scale (``status`` ``"infeasible"`` above 1,
            ``"optimal"`` at or below it, ``"failed"``), certified at that scale of the
            group's limits.
    """

    group: str
    cells: tuple[str, ...]
    scale: float
    solution: GaitSolution | None = field(default=None, repr=False, compare=False)

    @property
    def certified(self) -> bool:
        """The gait at :attr:`scale` passed certification at that scale of the group."""
        sol = self.solution
        return bool(sol is not None and sol.status in ("optimal", "infeasible")
                    and sol.report is not None and sol.report.passed)


@dataclass(frozen=True)
class LimitScales:
    """Result of :func:`limit_scales`: one :class:`GroupScale` per group.

    Attributes:
        gait: gait name.
        speed: walking speed [m/s].
        by: ``"joint"`` or ``"family"``.
        uniform: λ*, the smallest scale of every limit at once (the default solve's).
        groups: group name -> its :class:`GroupScale`, in :data:`GROUPINGS` order.
        base: the default solve at ``speed`` (its gait starts every group's solve).
    """

    gait: str
    speed: float
    by: str
    uniform: float
    groups: dict[str, GroupScale]
    base: GaitSolution | None = field(default=None, repr=False, compare=False)

    def __getitem__(self, group: str) -> float:
        return self.groups[group].scale

    @property
    def limiting(self) -> str:
        """The group whose scale alone suffices soonest (the smallest finite scale), or ""."""
        finite = {g: s.scale for g, s in self.groups.items() if math.isfinite(s.scale)}
        return min(finite, key=finite.get) if finite else ""

    def rows(self) -> list[dict]:
        """One row per group: name, cells, scale, status, certified (and λ* all at once)."""
        rows = [{"group": g, "cells": " ".join(s.cells), "scale": s.scale,
                 "status": s.solution.status if s.solution is not None else "",
                 "certified": s.certified} for g, s in self.groups.items()]
        rows.append({"group": "all", "cells": "every limit", "scale": self.uniform,
                     "status": self.base.status if self.base is not None else "",
                     "certified": bool(self.base is not None and self.base.report is not None
                                       and self.base.report.passed)})
        return rows

    def save(self, path) -> Path:
        """Write :meth:`rows` to ``path``: ``.csv`` (one row per group) or ``.json``."""
        return save_rows(path, self.rows(), {"gait": self.gait, "speed": self.speed,
                                             "by": self.by, "uniform": self.uniform})

    def table(self) -> str:
        """The scales as a text table."""
        lines = [f"{self.gait} at {self.speed:.3f} m/s: smallest scale of each {self.by}'s "
                 "limits alone (the others printed)",
                 f"  {'group':<9} {'scale':>9}  {'status':<11} certified"]
        for row in self.rows():
            lines.append(f"  {row['group']:<9} {row['scale']:>9.4f}  {row['status']:<11} "
                         f"{'yes' if row['certified'] else 'no'}")
        return "\n".join(lines)


def limit_scales(v: float, gait: str = "heel-toe", robot=None, by: str = "joint", *,
                 knots=None, base: GaitSolution | None = None,
                 options: SolveOptions | None = None) -> LimitScales:
    """The smallest scale of each joint's (or family's) limits alone that makes ``v`` feasible.

    For each group -- a joint kind (hip, knee, ankle: its torque, velocity and power
    limits, the legs sharing them) or a family (torque, velocity, power: on every
    joint) -- λ* of the problem whose limit scale multiplies that group's limits only,
    the others at their printed values
    (:attr:`~bipedopt.gait.transcription.ProblemOptions.scaled_limits`). Each is solved
    by :func:`~bipedopt.optimize_gait` from the default solve's gait at ``v`` and
    certified as λ* is (the gait at that scale passes :func:`~bipedopt.verify` judged at
    the group's scale, the other limits at 1).

    Args:
        v: walking speed [m/s].
        gait: gait name.
        robot: a :class:`bipedopt.Biped` (default: the Hydroid).
        by: ``"joint"`` or ``"family"``.
        knots: spline knots (default: the paper's).
        base: the default solve at ``v`` (of this gait, robot and knots), if at hand.
        options: :class:`~bipedopt.SolveOptions` of the solves (its ``problem`` is the
            transcription each group's variant starts from).

    Returns:
        The :class:`LimitScales`; a group whose limits alone cannot make ``v`` feasible
        has scale ``inf``.

    Raises:
        ParameterError: bad speed, robot or options.
        ChoiceError: unknown gait or ``by``.
    """
    v = check_speed(v)
    check_robot_and_options(robot, options)
    if by not in GROUPINGS:
        raise ChoiceError("grouping", by, GROUPINGS)
    g = get_gait(gait)
    if base is None:
        base = optimize_gait(v, g.name, robot=robot, knots=knots, options=options)
    groups = {group: group_scale(base, group, options) for group in GROUPINGS[by]}
    uniform = base.limit_scale
    return LimitScales(g.name, v, by, float(uniform), groups, base)


def group_scale(base: GaitSolution, group: str,
                options: SolveOptions | None = None) -> GroupScale:
    """λ* of ``group``'s limits alone at ``base``'s speed, solved from ``base``'s gait.

    The solve is :func:`~bipedopt.optimize_gait` on the variant of ``base``'s problem
    whose limit scale multiplies the group's limit cells only; its result is certified
    at that scale of the group's limits. It has no homotopy fallback: the companion
    starts from ``base``'s λ* solve, a few iterations from a group's scale when one
    exists (60-100 iterations); where none exists IPOPT ends locally infeasible (scale
    ``inf``; several hundred iterations), and a homotopy on s -- which scales this group
    only -- would only repeat that, at the cost of four more solves.
    """
    cells = limit_cells((group,))
    options = options or SolveOptions()
    variant = replace(options, problem=replace(base.problem_options, scaled_limits=cells),
                      homotopy=(1.0,))
    sol = optimize_gait(base.speed, base.gait, robot=base.robot, knots=base.knots,
                        initial_guess=base, distribution=base.distribution, options=variant)
    scale = _scale_of(sol)
    log.info("%s v=%.3f: scale of the %s limits alone: %.4f (%s)", base.gait, base.speed,
             group, scale, sol.status)
    return GroupScale(group, cells, scale, sol)


def _scale_of(sol: GaitSolution) -> float:
    """The group's scale a solve found: λ*, ``inf`` if none suffices, NaN if unknown."""
    s = sol.limit_scale
    if sol.status in ("optimal", "infeasible") and math.isfinite(s):
        return math.inf if s >= NO_SCALE else float(s)
    stages = sol.stats.get("stages", [])
    if any(st.get("status") == IPOPT_INFEASIBLE for st in stages if "scale" in st["stage"]):
        return math.inf
    return math.nan


# -- actuator sizing ----------------------------------------------------------------------

SIZE_MARGIN = 0.001
"""Fraction added to each sized limit: the sized robot's feasible set at the hardest speed
then has an interior for the solves that certify it (at the sizing optimum itself every
binding limit is active, and the set is as thin as IPOPT's tolerance). Small, because the
others' margins let one limit alone fall by several times as much (the gait shifts its
effort onto them) before the speed becomes infeasible."""
LOWERED = 0.02
"""Certification lowers each binding limit by this fraction: the speed must then fail."""
SCALE_BOUNDS = (1e-3, 1e3)
"""Bounds of each limit cell's scale in the sizing NLP."""
BINDS = 1e-4
"""A cell binds at a speed when its largest limit row there is within this of its scale."""
CHECK_STEP = 0.1
"""Spacing of the speeds below ``v_max`` a sizing is checked at by default [m/s]."""
ROUNDS = 3
"""Sizing rounds: each adds the hardest speed that failed on the sized robot."""
REFINE_ROUNDS = 3
"""Rounds of samples added where a sized gait fails between the NLP's samples."""
STATUS_ONLY = SolveOptions(limit_scale=False)
"""Options of the certification's solves at the checked speeds, which need the status only
(no λ* of a feasible speed)."""



@dataclass
class _Speed:
    """One speed of the sizing NLP: its gait's problem, start and limit rows.

    Attributes:
        v: walking speed [m/s].
        problem: the NLP (the default transcription with the samples its solve added).
        x0: the start (the default solve's gait: feasible at its uniform scale).
        rows: the limit rows of ``problem``'s g (one per sample, family and joint).
        cells: the index in ``cells`` of each row's limit cell.
    """

    v: float
    problem: object
    x0: np.ndarray
    rows: np.ndarray
    cells: np.ndarray


def _speed(solution: GaitSolution, cells: tuple[str, ...]) -> _Speed:
    """The :class:`_Speed` of a default solve's gait (its NLP and decision vector)."""
    problem, x = problem_of(solution)
    return _speed_on(problem, x, solution.speed, cells)


def _speed_on(problem, x, v: float, cells: tuple[str, ...]) -> _Speed:
    """The :class:`_Speed` of decision vector ``x`` of ``problem`` at ``v``."""
    kinds = joint_kinds(problem.robot)
    rows, index = [], []
    for r in problem.rows:
        if r.family in LIMIT_FAMILIES:
            for j in range(r.size):  # (one row per actuated joint, in their order)
                rows.append(r.start + j)
                index.append(cells.index(f"{r.family}.{kinds[j]}"))
    return _Speed(v, problem, np.asarray(x, dtype=float), np.array(rows), np.array(index))


class SizingNLP:
    r"""The limits as variables: every speed's gait feasible under them, their weighted sum least.

    .. math:: \min_{c, x_1 .. x_K} \sum_i w_i c_i \quad \text{s.t.} \quad
              |g_{k,r}(x_k)| \le c_{i(r)}, \; \text{the other rows of } g_k(x_k)

    with c_i the scale of limit cell i (its limit over the printed one), g_k the NLP of
    speed k at limit scale 1 (its limit rows are each limit's value over its margined
    printed limit) and r over its limit rows. Each speed's derivatives are its own
    problem's kernel derivatives (:func:`~bipedopt.optimize.kernels.kernel_derivatives`)
    with the limit rows' multipliers summed; the coupling rows are linear in c.
    """

    def __init__(self, speeds: list[_Speed], weights: np.ndarray, cell_bounds=None):
        self.speeds, self.weights = speeds, np.asarray(weights, dtype=float)
        self.nc = self.weights.size
        self.cell_bounds = np.tile(SCALE_BOUNDS, (self.nc, 1)) if cell_bounds is None \
            else np.asarray(cell_bounds, dtype=float)
        sizes = [sp.problem.nx + 1 for sp in speeds]  # (x, s) of each speed; s fixed to 1
        self.offsets = np.r_[0, np.cumsum(sizes)].astype(int)
        self.nz = int(self.offsets[-1]) + self.nc
        self.solver = ca.nlpsol("sizing", "ipopt", *self._functions())

    def _selections(self, sp: _Speed) -> tuple[ca.DM, ca.DM]:
        """``B`` (g rows x cells: each limit row's cell) and ``A`` (limit rows x cells)."""
        n, ng = len(sp.rows), sp.problem.ng
        B = ca.DM(ca.Sparsity.triplet(ng, self.nc, sp.rows.tolist(), sp.cells.tolist()), 1.0)
        A = ca.DM(ca.Sparsity.triplet(n, self.nc, list(range(n)), sp.cells.tolist()), 1.0)
        return B, A

    def _functions(self) -> tuple[ca.Function, dict]:
        """The oracle of f and g, and IPOPT's options with the assembled derivatives."""
        Z, P = ca.MX.sym("z", self.nz), ca.MX.sym("p", 0)
        LF, c = ca.MX.sym("lam_f"), Z[self.nz - self.nc:]
        g, values, jac, hess = [], [], [], []
        ng_all = sum(sp.problem.ng + len(sp.rows) for sp in self.speeds)
        LG = ca.MX.sym("lam_g", ng_all)
        start = 0
        for k, sp in enumerate(self.speeds):
            pr, nX = sp.problem, sp.problem.nx + 1
            X = Z[int(self.offsets[k]):int(self.offsets[k]) + nX]
            B, A = self._selections(sp)
            der = kernel_derivatives(pr)
            p = ca.vertcat(sp.v, 0.0, 0.0)  # (v, w_cost, w_scale): no objective of its own
            gk, Jk = der["jac_g"](X, p)
            values += [gk - ca.mtimes(B, c), gk[sp.rows.tolist()] + ca.mtimes(A, c)]
            # (the oracle's g from the problem's own Function: CasADi differentiates it)
            ge = pr.functions["g"](X[:pr.nx], ca.vertcat(sp.v, X[pr.nx]))
            g += [ge - ca.mtimes(B, c), ge[sp.rows.tolist()] + ca.mtimes(A, c)]
            before, after = int(self.offsets[k]), self.nz - self.nc - int(self.offsets[k]) - nX
            for J, sel in ((Jk, -B), (Jk[sp.rows.tolist(), :], A)):
                jac.append(ca.horzcat(ca.MX(J.shape[0], before), J,
                                      ca.MX(J.shape[0], after), ca.MX(sel)))
            n_rows = pr.ng + len(sp.rows)
            lam1, lam2 = LG[start:start + pr.ng], LG[start + pr.ng:start + n_rows]
            S = ca.DM(ca.Sparsity.triplet(pr.ng, len(sp.rows), sp.rows.tolist(),
                                          list(range(len(sp.rows)))), 1.0)
            hess.append(der["hess_lag"](X, p, LF, lam1 + ca.mtimes(S, lam2)))
            start += n_rows
        f = ca.dot(ca.DM(self.weights), c)
        G = ca.vertcat(*g)
        grad = ca.vertcat(ca.DM.zeros(self.nz - self.nc), ca.DM(self.weights))
        options = {**DEFAULT_IPOPT, "calc_lam_p": False,
                   "hess_lag": ca.Function("sizing_hess", [Z, P, LF, LG],
                                           [ca.diagcat(*hess, ca.MX(self.nc, self.nc))],
                                           ["x", "p", "lam_f", "lam_g"],
                                           ["triu_hess_gamma_x_x"]),
                   "jac_g": ca.Function("sizing_jac_g", [Z, P],
                                        [ca.densify(ca.vertcat(*values)), ca.vertcat(*jac)],
                                        ["x", "p"], ["g", "jac_g_x"]),
                   "grad_f": ca.Function("sizing_grad_f", [Z, P], [f, ca.densify(grad)],
                                         ["x", "p"], ["f", "grad_f_x"])}
        oracle = ca.Function("sizing", [Z, P], [f, G], ["x", "p"], ["f", "g"])
        return oracle, options

    def bounds(self) -> dict:
        """IPOPT's bounds: each speed's (s fixed to 1, its limit rows coupled to c), then c."""
        lbx, ubx, lbg, ubg = [], [], [], []
        for sp in self.speeds:
            pr = sp.problem
            lbx += [pr.lbx, [1.0]]
            ubx += [pr.ubx, [1.0]]
            lo, hi = pr.lbg.copy(), pr.ubg.copy()
            lo[sp.rows], hi[sp.rows] = -np.inf, 0.0  # g - c <= 0
            lbg += [lo, np.zeros(len(sp.rows))]  # g + c >= 0
            ubg += [hi, np.full(len(sp.rows), np.inf)]
        lbx.append(self.cell_bounds[:, 0])
        ubx.append(self.cell_bounds[:, 1])
        return {k: np.concatenate(v) for k, v in
                (("lbx", lbx), ("ubx", ubx), ("lbg", lbg), ("ubg", ubg))}

    def start(self) -> np.ndarray:
        """Each speed's gait, and each cell's scale the largest its rows need there (+0.1 %)."""
        c = np.full(self.nc, SCALE_BOUNDS[0])
        for sp in self.speeds:
            ratios = np.abs(self.limit_rows(sp, sp.x0))
            np.maximum.at(c, sp.cells, ratios)
        c = np.clip(1.001 * c, self.cell_bounds[:, 0], self.cell_bounds[:, 1])
        return np.concatenate([*(np.r_[sp.x0, 1.0] for sp in self.speeds), c])

    @staticmethod
    def limit_rows(sp: _Speed, x: np.ndarray) -> np.ndarray:
        """The limit rows of speed ``sp``'s g at ``x`` (value over margined printed limit)."""
        return np.array(evaluate(sp.problem.functions["g"], x, [sp.v, 1.0])).ravel()[sp.rows]

    def solve(self, z0=None) -> tuple[np.ndarray, list[np.ndarray], dict]:
        """Solve from ``z0`` (default :meth:`start`).

        Returns:
            The cells' scales, each speed's gait and IPOPT's statistics.
        """
        z0 = self.start() if z0 is None else z0
        with _deferred_interrupts():
            res = self.solver(x0=z0, **self.bounds())
        z = self.z = np.array(res["x"]).ravel()
        xs = [z[int(self.offsets[k]):int(self.offsets[k]) + sp.problem.nx]
              for k, sp in enumerate(self.speeds)]
        return z[self.nz - self.nc:], xs, dict(self.solver.stats())


@dataclass(frozen=True)
class ActuatorSizing:
    """Result of :func:`size_actuators`: limits under which every speed up to ``v_max`` walks.

    Attributes:
        gait: gait name.
        v_max: the target speed [m/s].
        status: ``"certified"`` (the checks below hold), ``"uncertified"`` (a check
            failed: see ``message``), ``"sized"`` (not certified: ``certify=False``),
            ``"infeasible"`` (no limits make ``v_max`` feasible: ``barred_by`` names the
            constraint families that bar it) or
            ``"failed"`` (the sizing NLP did not converge).
        message: what happened, in words.
        scales: limit cell -> its sized limit over the printed one (margin included).
        limits: limit cell -> its sized limit [N.m, rad/s, W].
        printed: limit cell -> the robot's own limit.
        binding: limit cell -> the speeds at which it binds in the sizing NLP.
        speeds: the speeds the sizing NLP holds (``v_max`` and the hardest that failed).
        weights: limit cell -> its weight in the objective (the sum of weighted scales).
        margin: the fraction added to each sized limit (:data:`SIZE_MARGIN`).
        checks: speed -> status of :func:`~bipedopt.optimize_gait` on :attr:`robot` there.
        lowered: binding cell -> at its binding speed with that limit :data:`LOWERED`
            lower: ``"infeasible (alone s)"`` with s the smallest scale of that limit alone
            (the others as sized) that suffices, which must exceed 1 - :data:`LOWERED`.
        barred_by: the constraint families violated at the least-infeasible point, when
            no limits suffice.
        robot: a :class:`~bipedopt.Biped` carrying the sized limits.
        gaits: speed -> the sizing optimum's gait there (a solution on the printed
            robot's NLP): a start for solves on :attr:`robot`.
        stats: IPOPT statistics and timings.
    """

    gait: str
    v_max: float
    status: str
    message: str
    scales: dict[str, float]
    limits: dict[str, float]
    printed: dict[str, float]
    binding: dict[str, tuple[float, ...]]
    speeds: tuple[float, ...]
    weights: dict[str, float]
    margin: float
    checks: dict[float, str] = field(default_factory=dict)
    lowered: dict[str, str] = field(default_factory=dict)
    barred_by: tuple[str, ...] = ()
    robot: object = field(default=None, repr=False, compare=False)
    gaits: dict = field(default_factory=dict, repr=False, compare=False)
    stats: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def certified(self) -> bool:
        """Whether every check held (:attr:`status` ``"certified"``)."""
        return self.status == "certified"

    def per_joint(self) -> dict[str, dict[str, float]]:
        """Joint kind -> family -> sized limit (the legs share them)."""
        return {kind: {fam: self.limits[f"{fam}.{kind}"] for fam in LIMIT_FAMILIES}
                for kind in JOINT_KINDS}

    def rows(self) -> list[dict]:
        """One row per limit cell: printed and sized limit, scale, binding speeds, check."""
        return [{"cell": cell, "printed": self.printed[cell], "sized": self.limits[cell],
                 "scale": self.scales[cell],
                 "binding": " ".join(f"{v:.3f}" for v in self.binding.get(cell, ())),
                 "lowered 2%": self.lowered.get(cell, "")} for cell in LIMIT_CELLS]

    def save(self, path) -> Path:
        """Write :meth:`rows` to ``path``: ``.csv`` (one row per limit cell) or ``.json``."""
        return save_rows(path, self.rows(), {
            "gait": self.gait, "v_max": self.v_max, "status": self.status,
            "message": self.message, "speeds": list(self.speeds), "margin": self.margin,
            "checks": {f"{v:.3f}": st for v, st in sorted(self.checks.items())},
            "barred_by": list(self.barred_by)})

    def table(self) -> str:
        """The sized limits as a text table."""
        lines = [f"{self.gait} up to {self.v_max:.3f} m/s: {self.status} ({self.message})",
                 f"  {'limit':<15} {'printed':>9} {'sized':>9} {'scale':>7}  "
                 f"{'binds at [m/s]':<15} lowered {LOWERED:.0%}"]
        for row in self.rows():
            lines.append(f"  {row['cell']:<15} {row['printed']:>9.3f} {row['sized']:>9.3f} "
                         f"{row['scale']:>7.4f}  {row['binding']:<15} {row['lowered 2%']}")
        if self.checks:
            lines.append("  checked on the sized robot: " + ", ".join(
                f"{v:.2f} {st}" for v, st in sorted(self.checks.items())))
        if self.barred_by:
            lines.append(f"  barred by: {', '.join(self.barred_by)}")
        return "\n".join(lines)


def size_actuators(gait: str, v_max: float, robot=None, weights=None, *, knots=None,
                   check_speeds=None, margin: float = SIZE_MARGIN,
                   certify: bool = True) -> ActuatorSizing:
    r"""The smallest weighted set of per-joint limits under which every speed up to ``v_max`` walks.

    The torque, velocity and power limit of each joint kind (both legs alike) are
    variables of one NLP (:class:`SizingNLP`): the gait at each of its speeds must meet
    every constraint of the walking problem under them, and the weighted sum of their
    scales (each limit over the printed one) is least,

    .. math:: \min \sum_i w_i\, c_i, \qquad \text{limit}_i = c_i\, \text{printed}_i .

    Its speeds start as ``v_max`` alone; the sized robot is then solved at the speeds
    ``check_speeds`` (default: every :data:`CHECK_STEP` below ``v_max``), and the
    hardest that is infeasible (largest λ*) joins the NLP, for up to :data:`ROUNDS`
    rounds; a solve that fails (no status) leaves the result uncertified, as limits
    cannot mend it.
    Where a speed's sized gait fails between the NLP's samples, samples are added there
    and the NLP solved again (:data:`REFINE_ROUNDS`). The limits returned are the sizing
    optimum plus ``margin``. Certification (``certify``, :func:`certify_sizing`):
    :func:`~bipedopt.optimize_gait` on :attr:`ActuatorSizing.robot` is optimal at
    ``v_max`` and at every checked speed, and with any one binding limit :data:`LOWERED`
    lower its binding speed is not.

    Args:
        gait: gait name.
        v_max: the target speed [m/s].
        robot: a :class:`bipedopt.Biped` (default: the Hydroid); its limits are the
            printed ones the scales refer to.
        weights: limit cell, family or joint kind -> weight > 0 of its scales (applied
            in the order given, later keys over earlier ones); default 1 each.
        knots: spline knots (default: the paper's).
        check_speeds: the speeds below ``v_max`` to check the sized robot at.
        margin: fraction added to each sized limit.
        certify: run the certification (the solves on the sized robot).

    Returns:
        The :class:`ActuatorSizing`.

    Raises:
        ParameterError: bad speed, robot, weights, check speeds or margin.
        ChoiceError: unknown gait or weight key.
    """
    v_max = check_speed(v_max, "v_max")
    check_robot_and_options(robot, None)
    g = get_gait(gait)
    robot = robot or default_robot()
    w = cell_weights(weights)
    checks = _check_speeds(check_speeds, v_max)
    margin = _margin(margin)
    t0 = time.perf_counter()
    solutions = [optimize_gait(v_max, g.name, robot=robot, knots=knots)]
    for _ in range(ROUNDS):
        sizing = _sized(g.name, robot, solutions, w, margin)
        if sizing.status != "sized" or not certify:
            break
        infeasible = [s for s in _failing_speeds(sizing, checks, knots)
                      if s.status == "infeasible"]
        if not infeasible:
            break
        hardest = max(infeasible, key=lambda s: s.limit_scale)
        log.info("%s: sized robot fails at %.3f m/s: sizing again with it", g.name,
                 hardest.speed)
        solutions.append(optimize_gait(hardest.speed, g.name, robot=robot, knots=knots))
    result = sizing.result(v_max, margin)
    if certify and result.status == "sized":
        result = certify_sizing(result, sizing, checks, knots)
    return replace(result, stats={**result.stats,
                                  "seconds": time.perf_counter() - t0})


@dataclass
class _Sizing:
    """One round of sizing: the NLP's speeds, its optimum and the sized robot.

    Attributes:
        gait: gait name.
        robot: the robot whose printed limits the scales refer to.
        speeds: the NLP's speeds (:class:`_Speed`).
        weights: weight of each limit cell.
        status: ``"sized"``, ``"infeasible"`` or ``"failed"``.
        message: what happened.
        scales: each cell's scale at the optimum (no margin).
        xs: each speed's gait at the optimum.
        sized: the robot with the sized limits (margin included).
        barred_by: families violated at the end when no limits suffice.
        checks: speed -> the sized robot's solve there (filled by the certification).
        stats: IPOPT's statistics.
    """

    gait: str
    robot: object
    speeds: list[_Speed]
    weights: np.ndarray
    status: str
    message: str
    scales: np.ndarray | None = None
    xs: list | None = None
    sized: object = None
    barred_by: tuple[str, ...] = ()
    checks: dict = field(default_factory=dict)
    stats: dict = field(default_factory=dict)

    def binding(self) -> dict[str, tuple[float, ...]]:
        """Limit cell -> the speeds at which its largest row reaches its scale."""
        out: dict[str, list[float]] = {}
        for sp, x in zip(self.speeds, self.xs, strict=True):
            ratios = np.abs(SizingNLP.limit_rows(sp, x))
            for i, cell in enumerate(LIMIT_CELLS):
                if ratios[sp.cells == i].max(initial=0.0) >= (1 - BINDS) * self.scales[i]:
                    out.setdefault(cell, []).append(sp.v)
        return {c: tuple(sorted(vs, reverse=True)) for c, vs in out.items()}

    def gait_at(self, v: float) -> GaitSolution:
        """The sizing optimum's gait at NLP speed ``v``, as a solution on the printed robot."""
        k = next(k for k, sp in enumerate(self.speeds) if sp.v == v)
        sp = self.speeds[k]
        return make_solution(sp.problem, self.xs[k], v, "optimal", "the sizing NLP's gait",
                             math.nan, {})

    def result(self, v_max: float, margin: float) -> ActuatorSizing:
        """The :class:`ActuatorSizing` of this round (before certification)."""
        printed = {c: cell_limit(self.robot, c) for c in LIMIT_CELLS}
        ok = self.scales is not None
        scales = {c: float(self.scales[i] * (1 + margin)) if ok else math.nan
                  for i, c in enumerate(LIMIT_CELLS)}
        return ActuatorSizing(
            gait=self.gait, v_max=v_max, status=self.status, message=self.message,
            scales=scales, limits={c: printed[c] * scales[c] for c in LIMIT_CELLS},
            printed=printed, binding=self.binding() if ok else {},
            speeds=tuple(sp.v for sp in self.speeds),
            weights=dict(zip(LIMIT_CELLS, self.weights.tolist(), strict=True)), margin=margin,
            barred_by=self.barred_by, robot=self.sized,
            gaits={sp.v: self.gait_at(sp.v) for sp in self.speeds} if ok else {},
            stats=self.stats)


def _sized(gait: str, robot, solutions: list[GaitSolution], weights: np.ndarray,
           margin: float) -> _Sizing:
    """Size the limits for the gaits of ``solutions`` (default solves, one per speed)."""
    unsolved = [s for s in solutions if not math.isfinite(s.limit_scale)]
    if unsolved:  # no scale of every limit makes this speed feasible: nor will any sizing
        sol = unsolved[0]
        barred = tuple(f for f in sol.violated if f not in LIMIT_FAMILIES)
        return _Sizing(gait, robot, [], weights, "infeasible",
                       f"no limit scale makes {sol.speed:.3f} m/s feasible ({sol.message})",
                       barred_by=barred)
    speeds = [_speed(s, LIMIT_CELLS) for s in solutions]
    t0 = time.perf_counter()
    nlp = SizingNLP(speeds, weights)
    scales, xs, stats = nlp.solve()
    iterations, rounds = stats["iter_count"], 0
    while _converged(stats) and rounds < REFINE_ROUNDS:
        refined = _refined(gait, robot, speeds, xs, scales)
        if refined is None:
            break
        speeds, rounds = refined, rounds + 1
        nlp = SizingNLP(speeds, weights)
        z0 = np.concatenate([*(np.r_[sp.x0, 1.0] for sp in speeds), scales])
        scales, xs, stats = nlp.solve(z0)
        iterations += stats["iter_count"]
    stats = {"return_status": stats["return_status"], "iterations": iterations,
             "sample_rounds": rounds, "sizing_seconds": time.perf_counter() - t0}
    log.info("%s: sizing NLP at %s m/s: %s after %d iterations", gait,
             ", ".join(f"{sp.v:.3f}" for sp in speeds), stats["return_status"],
             stats["iterations"])
    if not _converged(stats):
        infeasible = stats["return_status"] == IPOPT_INFEASIBLE
        barred = _violated(speeds, xs) if infeasible else ()
        return _Sizing(gait, robot, speeds, weights, "infeasible" if infeasible else "failed",
                       f"the sizing NLP ended with {stats['return_status']}",
                       barred_by=barred, stats=stats)
    limits = {c: cell_limit(robot, c) * scales[i] * (1 + margin)
              for i, c in enumerate(LIMIT_CELLS)}
    return _Sizing(gait, robot, speeds, weights, "sized", "sized", scales, xs,
                   with_limits(robot, limits, name=f"{robot.name} sized"), stats=stats)


def _converged(stats: dict) -> bool:
    """IPOPT converged (to its tolerance or its acceptable level)."""
    return stats["return_status"] in ("Solve_Succeeded", "Solved_To_Acceptable_Level")


def _refined(gait: str, robot, speeds: list[_Speed], xs, scales) -> list[_Speed] | None:
    """The speeds with samples added where their sized gait fails between samples.

    Each speed's gait at the optimum is certified (:func:`~bipedopt.verify`) on the robot
    with the sized limits exactly (no margin); where a family the NLP imposes at its
    samples fails between them, samples are added there, as certification adds them
    (:func:`~bipedopt.optimize.certify.samples_to_add`), and the gait is carried to the
    refined NLP. None when no speed needs any.
    """
    exact = with_limits(robot, {c: cell_limit(robot, c) * scales[i]
                                for i, c in enumerate(LIMIT_CELLS)})
    out, added = [], False
    for sp, x in zip(speeds, xs, strict=True):
        pr = sp.problem
        judged = cached_problem(exact, pr.gait, pr.knots, pr.options.distribution, pr.options)
        report = verify(make_solution(judged, x, sp.v, "optimal", "sizing", math.nan, {}))
        new = snap(report.violation_samples(per_phase=4),
                   {*pr.options.extra_samples, *phase_nodes(pr)}) \
            if any(not c.passed for n, c in report.checks.items() if n in SAMPLED) else ()
        if not new:
            out.append(replace(sp, x0=np.asarray(x)))
            continue
        added = True
        options = replace(pr.options, extra_samples=(*pr.options.extra_samples, *new))
        target = cached_problem(robot, pr.gait, pr.knots, options.distribution, options)
        log.info("%s v=%.3f: the sized gait fails between samples (%s): %d samples added",
                 gait, sp.v, ", ".join(report.failures()[:2]), len(new))
        out.append(_speed_on(target, transfer_vector(pr, x, target, sp.v), sp.v,
                             LIMIT_CELLS))
    return out if added else None


def _violated(speeds: list[_Speed], xs: list[np.ndarray]) -> tuple[str, ...]:
    """The non-limit families violated at the sizing NLP's last point (any speed)."""
    out = []
    for sp, x in zip(speeds, xs, strict=True):
        g = np.array(evaluate(sp.problem.functions["g"], x, [sp.v, 1.0])).ravel()
        out += [f for f, (m, _) in sp.problem.margins(g).items()
                if m < -1e-6 and f not in LIMIT_FAMILIES]
    return tuple(dict.fromkeys(out))


def _start_at(v: float, gait: str, robot, knots) -> GaitSolution:
    """A start at ``v`` on the sized robot: the printed robot's atlas entry, else its solve."""
    atlas = Atlas.builtin()
    near = atlas.neighbours(gait, v, robot, Knots.parse(knots, get_gait(gait))) \
        if atlas is not None else []
    near = sorted(near, key=lambda s: abs(s.speed - v))
    return near[0] if near else optimize_gait(v, gait, robot=robot, knots=knots)


def _failing_speeds(sizing: _Sizing, checks: tuple[float, ...], knots) -> list[GaitSolution]:
    """The sized robot's solves at the ``checks`` speeds that are not optimal."""
    for v in checks:
        if v not in sizing.checks:
            start = _start_at(v, sizing.gait, sizing.robot, knots)
            sizing.checks[v] = optimize_gait(v, sizing.gait, robot=sizing.sized, knots=knots,
                                             initial_guess=start, options=STATUS_ONLY)
            log.info("%s: sized robot at %.3f m/s: %s", sizing.gait, v,
                     sizing.checks[v].status)
    return [s for v, s in sizing.checks.items() if v in checks and s.status != "optimal"]


def certify_sizing(result: ActuatorSizing, sizing: _Sizing, checks: tuple[float, ...],
                   knots=None) -> ActuatorSizing:
    """Certify a sizing: optimal on the sized robot at every speed, not with a limit lowered.

    :func:`~bipedopt.optimize_gait` on the sized robot is optimal at ``v_max`` (from the
    sizing optimum's gait) and at each of ``checks``. Then, for each binding limit, the
    smallest scale of that limit alone (the others as sized) at which its binding speed
    is feasible -- :func:`group_scale` of that cell, from the sized robot's gait, certified
    as λ* is -- must exceed 1 - :data:`LOWERED`: with the limit :data:`LOWERED` lower the
    speed is infeasible. A scale at or below 1 is the NLP-sample value (certification
    adds samples only where the gait fails between them, which can only raise it): a
    lower bound, so the test errs on the safe side. :attr:`ActuatorSizing.lowered`
    records each scale.
    """
    v_max = result.v_max
    top = optimize_gait(v_max, result.gait, robot=result.robot, knots=knots,
                        initial_guess=sizing.gait_at(v_max))
    _failing_speeds(sizing, checks, knots)
    solves = {v_max: top, **sizing.checks}
    lowered = {}
    for cell, speeds in result.binding.items():
        at = solves.get(speeds[0])
        if at is None or at.status != "optimal":
            lowered[cell] = "not checked: no optimal gait at its binding speed"
            continue
        gs = group_scale(at, cell)
        ok = gs.certified and gs.scale > 1 - LOWERED
        lowered[cell] = f"{'infeasible' if ok else 'FEASIBLE'} (alone {gs.scale:.4f})"
        log.info("%s: %s alone at %.3f m/s needs %.4f of its sized value (%s)", result.gait,
                 cell, speeds[0], gs.scale, gs.solution.status)
    bad = [f"{v:.3f} m/s {sol.status} ({sol.message})" for v, sol in solves.items()
           if sol.status != "optimal"] + \
        [f"{c} {LOWERED:.0%} lower: {st}" for c, st in lowered.items()
         if not st.startswith("infeasible")]
    status = "uncertified" if bad else "certified"
    message = ("; ".join(bad) if bad else
               f"optimal on the sized robot at {len(solves)} speeds up to {v_max:.3f} m/s; "
               f"infeasible with any of {len(lowered)} binding limits {LOWERED:.0%} lower")
    return replace(result, status=status, message=message,
                   checks={v: sol.status for v, sol in solves.items()}, lowered=lowered)


def save_rows(path, rows: list[dict], meta: dict) -> Path:
    """Write ``rows`` to ``path`` whole or not at all: CSV (``.csv``) or JSON with ``meta``.

    Raises:
        ParameterError: ``path`` ends neither in ``.csv`` nor in ``.json``.
        SolutionFileError: it cannot be written.
    """
    path = check_out_path(path)
    if path.suffix == ".csv":
        text = io.StringIO()
        writer = csv.DictWriter(text, fieldnames=list(rows[0]), lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
        data = text.getvalue()
    else:
        data = json.dumps({**meta, "rows": rows}, indent=1) + "\n"
    write_atomically(path, lambda f: f.write(data.encode()))
    return path


def check_out_path(path) -> Path | None:
    """``path`` as a Path once it names a ``.csv`` or ``.json`` file (None passes).

    Raises:
        ParameterError: another suffix, or a folder that does not exist.
    """
    if path is None:
        return None
    path = Path(path)
    if path.suffix not in (".csv", ".json"):
        raise ParameterError("out", str(path), "a file name ending in .csv or .json")
    if not path.parent.is_dir():
        raise ParameterError("out", str(path), "a file in an existing folder")
    return path


def cell_weights(weights) -> np.ndarray:
    """The weight of each limit cell (:data:`LIMIT_CELLS` order) from :func:`size_actuators`'s.

    Raises:
        ParameterError: not a dict of finite weights > 0.
        ChoiceError: a key is no limit cell, family or joint kind.
    """
    w = dict.fromkeys(LIMIT_CELLS, 1.0)
    if weights is None:
        return np.array(list(w.values()))
    if not isinstance(weights, dict):
        raise ParameterError("weights", weights, "None or a dict {limit cell, family or joint "
                             "kind: weight > 0}, e.g. {'torque': 1.0, 'velocity': 0.1}")
    for key, value in weights.items():
        if isinstance(value, bool) or not isinstance(value, numbers.Real) or \
                not (math.isfinite(value) and value > 0):
            raise ParameterError(f"weights[{key!r}]", value, "a finite number > 0")
        for cell in limit_cells((key,)):
            w[cell] = float(value)
    return np.array(list(w.values()))


def _check_speeds(speeds, v_max: float) -> tuple[float, ...]:
    """The speeds below ``v_max`` a sizing is checked at (default: every :data:`CHECK_STEP`)."""
    if speeds is None:
        n = int(math.floor(v_max / CHECK_STEP - 1e-9))
        return tuple(round(CHECK_STEP * k, 6) for k in range(1, n + 1))
    try:
        out = tuple(sorted({check_speed(v, "check_speeds[]") for v in speeds}))
    except TypeError as err:
        raise ParameterError("check_speeds", speeds, "None or speeds [m/s]") from err
    if any(v >= v_max for v in out):
        raise ParameterError("check_speeds", speeds, f"speeds below v_max = {v_max:g} m/s")
    return out


def _margin(margin) -> float:
    """``margin`` once it is a number in [0, :data:`LOWERED`)."""
    if isinstance(margin, bool) or not isinstance(margin, numbers.Real) or \
            not 0 <= margin < LOWERED:
        raise ParameterError("margin", margin, f"a number in [0, {LOWERED:g})",
                             "A limit lowered by LOWERED must fall below the sizing optimum.")
    return float(margin)


@dataclass(frozen=True)
class TradeOff:
    """The least limit of one cell for each value of another, the other limits printed.

    Attributes:
        gait: gait name.
        speed: walking speed [m/s].
        x_cell, y_cell: the two limit cells.
        x, y: the limits [N.m, rad/s, W]: ``y[k]`` is the least ``y_cell`` limit with
            ``x_cell`` at ``x[k]`` (NaN where the NLP did not converge, inf where no
            limit suffices).
        status: IPOPT's return status of each point.
    """

    gait: str
    speed: float
    x_cell: str
    y_cell: str
    x: np.ndarray
    y: np.ndarray
    status: tuple[str, ...]


def trade_off(gait: str, v: float, x_scales, x_cell: str = "torque.knee",
              y_cell: str = "torque.hip", robot=None, knots=None) -> TradeOff:
    """The least ``y_cell`` limit at each scale of ``x_cell``'s, every other limit printed.

    One :class:`SizingNLP` at ``v`` whose only free cell is ``y_cell`` (weight 1), the
    ``x_cell`` scale fixed in turn to each of ``x_scales`` (each point warm from the
    previous one), the others at 1: the curve of limit pairs a designer trades between.

    Raises:
        ParameterError: bad speed or scales.
        ChoiceError: unknown gait or cell.
    """
    v = check_speed(v)
    for cell in (x_cell, y_cell):
        if cell not in LIMIT_CELLS:
            raise ChoiceError("limit cell", cell, LIMIT_CELLS)
    scales = [float(x) for x in x_scales]
    if not scales or not all(math.isfinite(x) and x > 0 for x in scales):
        raise ParameterError("x_scales", x_scales, "scales > 0")
    robot = robot or default_robot()
    base = optimize_gait(v, get_gait(gait).name, robot=robot, knots=knots)
    ix, iy = LIMIT_CELLS.index(x_cell), LIMIT_CELLS.index(y_cell)
    bounds = np.ones((len(LIMIT_CELLS), 2))
    bounds[iy] = SCALE_BOUNDS
    weights = np.zeros(len(LIMIT_CELLS))
    weights[iy] = 1.0
    nlp = SizingNLP([_speed(base, LIMIT_CELLS)], weights, bounds)
    ys, statuses, z = [], [], None
    for x in scales:
        nlp.cell_bounds[ix] = x
        c, _, stats = nlp.solve(z)
        ok = stats["return_status"] in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
        infeasible = stats["return_status"] == IPOPT_INFEASIBLE
        ys.append(c[iy] if ok else (math.inf if infeasible else math.nan))
        statuses.append(stats["return_status"])
        z = nlp.z if ok else z
        log.info("%s v=%.3f: %s x %.3f: least %s x %.4f (%s)", base.gait, v, x_cell, x,
                 y_cell, ys[-1], stats["return_status"])
    return TradeOff(base.gait, v, x_cell, y_cell,
                    np.array(scales) * cell_limit(robot, x_cell),
                    np.array(ys) * cell_limit(robot, y_cell), tuple(statuses))


__all__ = ["GROUPINGS", "ActuatorSizing", "TradeOff", "GroupScale", "LimitScales", "SizingNLP",
           "certify_sizing", "group_scale", "limit_scales", "size_actuators", "trade_off"]
