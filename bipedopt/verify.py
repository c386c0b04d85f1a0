"""Certification of a gait from the robot model alone.

:func:`verify` judges a :class:`~bipedopt.GaitSolution` by what it claims -- its motion
(:class:`~bipedopt.gait.motion.GaitMotion`: the splines of every phase) and, at the
optimizer's constraint samples, its torques and contact wrenches
(:class:`~bipedopt.gait.motion.PhaseSamples`) -- evaluated with Pinocchio numerics and
the ProxSuite distribution QP. It reads nothing of the optimizer (no NLP expression, no
decision vector): every constraint family of :data:`bipedopt.constraints.FAMILIES` with a
certification check is checked where it says,

* ``samples``: at the NLP's samples, the dynamics residual of the claimed torques and
  wrenches, and that the claimed double-support wrenches are the distribution QP's;
* ``grid``: on a grid much finer than the NLP's samples, with the wrenches recomputed
  (one foot: the base rows; two feet: the QP under the Table IV limits): the Table IV
  limits, the URDF joint limits, the contact rows, the closure of the chain, clearance and
  knee flexion;
* ``events``: at each impact, eqs. (3)-(6), the impulses (30)-(31), touch-down and
  take-off velocities, the next phase's start, and periodicity (eq. 7).

The Table IV limits (torque, velocity, power; in the distribution QP too) are those the
gait was solved under: the printed limits times a *limit scale* s -- 1 for an optimal
gait, λ* for an infeasible one (the gait at the smallest feasible scale). The report
records the scale it checked (:attr:`VerificationReport.limit_scale`).

Nothing a solution stores beside its motion and claims is trusted either (a file may
have been edited): the ``stored`` checks (:data:`STORED`, :func:`check_stored`)
recompute from the motion and the claims its dense samples (states, torques, foot
wrenches), its impulses, its step length and durations, its cost (8) and its λ*, and
fail where a stored value differs.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from bipedopt.constraints import FAMILIES, SAMPLED, ImpactEvent, PhaseGrid, family
from bipedopt.dynamics.contact import contact_set, jacobian_rows
from bipedopt.dynamics.distribution import distribution_constraints
from bipedopt.exceptions import ParameterError
from bipedopt.gait.catalog import SIDES
from bipedopt.robot.limits import LIMIT_ATTRIBUTES, distribution_limits, joint_kinds

MIN_SAMPLES = 20
"""Smallest grid of one phase."""
MIN_GRID = 100
"""Smallest ``n`` of :func:`verify`: a step's grid must be finer than the NLP's constraint
samples (some 40 per step) to judge the motion between them."""
STORED = {"stored motion": (1e-9, "(relative)"), "stored torque": (1e-6, "(relative)"),
          "stored impact": (1e-9, "(relative)"), "stored step": (1e-9, "(relative)"),
          "stored cost": (1e-9, "(relative)"), "stored scale": (1e-4, "(relative)")}
"""The checks of what a solution stores: name -> (tolerance, unit). Each value is the
largest |stored - recomputed| / (1 + |recomputed|). The torques and wrenches come from
the distribution QP solved again (ProxSuite's last bits vary), hence their looser
tolerance; λ* is an IPOPT result, compared with the limits its gait presses against."""
FOOT_POINTS = tuple((s, p) for s in SIDES for p in ("heel", "toe"))
"""The points whose height the clearance family checks, in :attr:`PhaseGrid.heights` order."""


@dataclass
class Check:
    """One certification check.

    Attributes:
        name: the constraint family.
        value: the worst value found (a violation: <= tol passes).
        tol: tolerance.
        where: where the worst value occurs.
        unit: unit of value.
    """

    name: str
    value: float
    tol: float
    where: str = ""
    unit: str = ""

    @property
    def passed(self) -> bool:
        """Whether value <= tol."""
        return bool(self.value <= self.tol)

    @property
    def margin(self) -> float:
        """``-value``: how far the worst sample is inside its bound, as the NLP's margins.

        >= 0 is satisfied; the check passes when it is >= ``-tol``.
        """
        return 0.0 - self.value  # (0.0 - 0.0 is +0.0, not -0.0)


@dataclass
class VerificationReport:
    """Result of :func:`verify`: one :class:`Check` per certified constraint family.

    Attributes:
        checks: family name -> its check.
        n: grid size asked for.
        grid_values: grid family -> its value at every grid sample (``grid_points`` order).
        grid_points: (phase key, tau) of every grid sample.
        limit_scale: the scale s of the Table IV limits checked (1: the printed limits).
        scaled_limits: the limit cells s multiplies (None: all; the others are checked at
            their printed values).
    """

    checks: dict[str, Check] = field(default_factory=dict)
    n: int = 0
    grid_values: dict[str, np.ndarray] = field(default_factory=dict, repr=False)
    grid_points: list[tuple[str, float]] = field(default_factory=list, repr=False)
    limit_scale: float = 1.0
    scaled_limits: tuple[str, ...] | None = None

    @property
    def violations(self) -> dict[str, list[tuple[str, float, float]]]:
        """Grid family -> (phase key, tau, value) of every grid sample past its tolerance."""
        return {name: [(*self.grid_points[j], float(values[j]))
                       for j in np.flatnonzero(values > self.checks[name].tol)]
                for name, values in self.grid_values.items()}

    def violation_samples(self, families=SAMPLED, per_phase: int = 4) -> set[tuple[str, float]]:
        """(phase key, tau) of the worst local violations of the failing sampled families.

        The families of one group (the contact rows of one wrench) are taken together, by
        their largest value at each grid sample.
        """
        out = set()
        for names in self._failing_groups(families).values():
            values = np.max([self.grid_values[n] for n in names], axis=0)
            tol = min(self.checks[n].tol for n in names)
            pts = sorted(((*self.grid_points[j], float(values[j]))
                          for j in np.flatnonzero(values > tol)), key=lambda p: -p[2])
            for key in {p[0] for p in pts}:
                out |= {(key, round(t, 6)) for t in _spread([p for p in pts if p[0] == key],
                                                            per_phase)}
        return out

    def _failing_groups(self, families) -> dict[str, list[str]]:
        groups: dict[str, list[str]] = {}
        for name in families:
            if name in self.checks and not self.checks[name].passed:
                groups.setdefault(family(name).group or name, []).append(name)
        return groups

    @property
    def passed(self) -> bool:
        """True when every check passes."""
        return all(c.passed for c in self.checks.values())

    def failures(self) -> list[str]:
        """One line per failing check."""
        return [f"{c.name}: {c.value:.3g} {c.unit} > {c.tol:.3g} at {c.where}"
                for c in self.checks.values() if not c.passed]

    def __str__(self) -> str:
        scaled = "" if self.limit_scale == 1.0 else f" at limit scale {self.limit_scale:.4f}"
        if scaled and self.scaled_limits is not None:
            scaled += f" of {', '.join(self.scaled_limits)}"
        lines = [f"verification on {self.n} samples{scaled}: "
                 f"{'PASSED' if self.passed else 'FAILED'}",
                 "  margin of each family at its worst sample (>= 0 satisfied; ok when "
                 ">= -tol, the family's tolerance):"]
        for c in self.checks.values():
            lines.append(f"  {'ok  ' if c.passed else 'FAIL'} {c.name:<13} {c.margin:+11.3e} "
                         f"(tol {c.tol:.1e} {c.unit}) {c.where}")
        return "\n".join(lines)


def _spread(points, count: int) -> list[float]:
    """Up to ``count`` times of ``points`` (worst first) at least 0.01 of the phase apart."""
    chosen: list[float] = []
    for _, tau, _ in points:
        if all(abs(tau - c) > 0.01 for c in chosen):
            chosen.append(tau)
        if len(chosen) == count:
            break
    return chosen


def verify(solution, n: int = 2000, limit_scale: float | None = None) -> VerificationReport:
    """Certify ``solution`` on a grid of about ``n`` samples per step.

    Args:
        solution: a :class:`~bipedopt.GaitSolution` (its ``motion``, ``nlp_samples`` and
            ``problem_options`` are read; ``status`` and ``limit_scale`` for the default
            scale).
        n: number of grid samples, at least :data:`MIN_GRID` (10 x the NLP's constraint
            samples is advised; the default is ~40 x the paper's).
        limit_scale: the scale s of the Table IV torque, velocity and power limits to
            check against (the limit families on the grid, the distribution QP on the grid
            and at the NLP's samples; every other family is unscaled) -- of the limits the
            solution's NLP scales (``problem_options.scaled_limits``; None: all), the
            others at their printed values. Default
            (:func:`judged_scale`): the scale the gait was solved at -- ``solution.limit_scale``
            (λ*) for an infeasible solution, 1 (the printed limits) otherwise.

    Returns:
        The :class:`VerificationReport`; ``report.passed`` tells whether all holds, and
        ``report.limit_scale`` at which scale.

    Raises:
        ParameterError: the solution carries no motion to certify, ``n`` is not an
            integer of at least :data:`MIN_GRID`, or ``limit_scale`` is not a positive
            number.
    """
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < MIN_GRID:
        raise ParameterError("n", n, f"an integer >= {MIN_GRID}", "(the grid samples of a "
                             "step; the default 2000 is ~40 x the NLP's samples)")
    motion = getattr(solution, "motion", None)
    if motion is None:
        raise ParameterError("solution", type(solution).__name__,
                             "a GaitSolution with its motion (from optimize_gait or "
                             "load_solution)")
    s = judged_scale(solution) if limit_scale is None else limit_scale
    numeric = isinstance(s, int | float | np.number) and not isinstance(s, bool)
    if not (numeric and np.isfinite(s) and s > 0):
        raise ParameterError("limit_scale", s, "a finite number > 0 (1: the printed limits)")
    s, options = float(s), solution.problem_options
    report = VerificationReport(n=n, limit_scale=s, scaled_limits=options.scaled_limits)
    check_samples(report, motion, solution.nlp_samples, options, s)
    speeds = speed_matrix(motion.robot, options)
    check_grid(report, [phase_grid(motion, i, n, options.distribution, s, options.scaled_limits,
                                   speeds)
                        for i in range(len(motion.gait.phases))])
    check_events(report, motion)
    check_stored(report, solution)
    return report


def judged_scale(solution) -> float:
    """The limit scale a solution is judged at by default: the one it was solved at.

    An infeasible solution is the gait at s = λ* (its ``limit_scale``, if finite); an
    optimal or failed one was solved under the printed limits (s = 1).
    """
    s = getattr(solution, "limit_scale", np.nan)
    if getattr(solution, "status", "") == "infeasible" and np.isfinite(s):
        return float(s)
    return 1.0


def _worst(report: VerificationReport, fam, values, where, tol: float) -> None:
    """Set the check of family ``fam`` to the worst of ``values``.

    ``where`` locates it: one label per value, or a function of the worst one's index.
    """
    values = np.asarray(values, dtype=float).ravel()
    if values.size == 0:
        report.checks[fam.name] = Check(fam.name, -np.inf, tol, "no samples", fam.unit)
        return
    k = int(np.argmax(values))
    label = where(k) if callable(where) else (where[k] if where else "")
    report.checks[fam.name] = Check(fam.name, float(values[k]), tol, label, fam.unit)


def check_samples(report: VerificationReport, motion, claims, options,
                  limit_scale: float = 1.0) -> None:
    """The families checked at the NLP's samples, on what the optimizer claims there.

    The families whose bounds are scaled Table IV limits (``family.scaled``) are judged at
    ``limit_scale``.
    """
    for fam in (f for f in FAMILIES if f.check == "samples"):
        scale = {"limit_scale": limit_scale} if fam.scaled else {}
        values, where = fam.sample_values(motion, claims, options, **scale)
        _worst(report, fam, values, where, fam.tol(motion.robot))


def speed_matrix(robot, options) -> np.ndarray | None:
    """What the velocity limits bound under ``options``.

    None: the relative joint speeds; the links' angle rate matrix when
    ``options.limited_speeds == "absolute"`` (:meth:`bipedopt.Biped.link_rate_matrix`).
    """
    return robot.link_rate_matrix() if options.limited_speeds == "absolute" else None


def phase_grid(motion, i: int, n: int, distribution: str = "qp",
               limit_scale: float = 1.0, scaled_limits: tuple[str, ...] | None = None,
               speeds: np.ndarray | None = None) -> PhaseGrid:
    """Phase ``i`` of ``motion`` on a grid of its share of ``n`` samples per step.

    The double-support wrenches are the distribution QP's under the Table IV torque and
    power limits times ``limit_scale`` (those of the limit cells ``scaled_limits``; None:
    all), as :meth:`GaitMotion.samples` computes them. ``speeds``: the
    :func:`speed_matrix` of the velocity limits (None: relative speeds).
    """
    robot = motion.robot
    phase = motion.gait.phases[i]
    m = max(MIN_SAMPLES, int(round(n * motion.durations[i] / motion.T)))
    tau = np.linspace(0.0, 1.0, m)
    q, v, a = motion.phase_motion(i, tau)
    contacts = motion.contacts(i)
    C, row_families, _ = distribution_constraints(robot, contacts)
    limits = distribution_limits(robot, limit_scale, scaled_limits)
    ds = motion.distributions(i, q, v, a, distribution, limits)
    lam = np.array([dd.lam for dd in ds]).reshape(m, C.shape[1])
    anchors = motion.anchors(i)
    feet = [robot.frame_ids[s][p] for s, p in FOOT_POINTS]
    vel, acc, pos = _grid_kinematics(robot, robot.model.createData(), q, v, a, contacts,
                                     [fid for fid, _ in anchors] + feet)
    pos_err = np.zeros(m)
    for fid, anchor in anchors:
        pos_err = np.maximum(pos_err, np.abs(pos[fid][:, [0, 2]] - anchor).max(axis=1))
    closure = np.maximum(np.abs(np.hstack([vel, acc])).max(axis=1, initial=0.0), pos_err)
    heights = np.column_stack([pos[fid][:, 2] for fid in feet])
    for sel, tau_k in ((slice(0, 1), 0.0), (slice(1, m - 1), 0.5), (slice(m - 1, m), 1.0)):
        on = motion.gait.grounded(i, tau_k)
        heights[sel, [j for j, pt in enumerate(FOOT_POINTS) if pt in on]] = np.inf
    times = motion.starts[i] + motion.durations[i] * tau
    return PhaseGrid(
        robot=robot, index=i, key=phase.key, name=phase.name, fraction=tau,
        labels=[f"{phase.name} t={t:.4f}s" for t in times], q=q, v=v, a=a,
        torque=np.array([dd.tau for dd in ds]), contact_rows=lam @ C.T,
        row_families=tuple(row_families), failing=[dd.failing for dd in ds], closure=closure,
        heights=heights, limit_scale=limit_scale, scaled_limits=scaled_limits,
        speed_matrix=speeds)


def check_grid(report: VerificationReport, grids: list[PhaseGrid]) -> None:
    """The families checked on the grid; each check located at its worst grid sample."""
    robot = grids[0].robot
    report.grid_points = [(g.key, float(t)) for g in grids for t in g.fraction]
    offsets = np.cumsum([0] + [len(g.fraction) for g in grids])
    for fam in (f for f in FAMILIES if f.check == "grid"):
        values = np.concatenate([fam.grid_values(g) for g in grids])
        tol = fam.tol(robot)

        def where(k, fam=fam):
            i = int(np.searchsorted(offsets, k, side="right")) - 1
            grid, j = grids[i], k - offsets[i]
            detail = fam.detail(grid, j)
            return f"{grid.labels[j]} {detail}" if detail else grid.labels[j]

        _worst(report, fam, values, where, tol)
        report.grid_values[fam.name] = values


def check_events(report: VerificationReport, motion) -> None:
    """The families checked at the impacts of the step."""
    robot = motion.robot
    model, data = robot.model, robot.model.createData()
    values: dict[str, list] = {}
    where: dict[str, list] = {}
    for entry in motion.impacts():
        pin.computeJointJacobians(model, data, entry["q"])
        event = ImpactEvent(robot, motion, entry["index"], entry, data)
        for fam in (f for f in FAMILIES if f.check == "events"):
            for label, value in fam.event_values(event).items():
                values.setdefault(fam.name, []).append(value)
                where.setdefault(fam.name, []).append(f"{entry['label']}: {label}")
    for fam in (f for f in FAMILIES if f.check == "events"):
        _worst(report, fam, values.get(fam.name, []), where.get(fam.name, []),
               fam.tol(robot))


def check_stored(report: VerificationReport, solution) -> None:
    """The :data:`STORED` checks: what ``solution`` stores against its recomputation.

    From the motion: the dense samples (at the stored times' phases and counts; the
    double-support wrenches from the distribution QP at the scale the solution was
    sampled at -- λ* if infeasible, else 1), the impulses, the step length and
    durations. From the claims at the NLP's samples (themselves checked against the
    model): the cost (8), the quadrature of their torques, and λ* -- an infeasible gait
    at λ* presses against the limits at its samples, kept ``limit_margin`` free (so its
    largest limit ratio is (1 - margin) λ*), and an optimal gait has λ* <= 1. A
    solution without dense samples (no ``t``) is not checked. The NLP's margins and the
    decision vector are not: they need the NLP, which certification does not build (the
    decision vector only warm-starts a later solve).
    """
    if getattr(solution, "t", None) is None:
        return
    motion = solution.motion
    counts = _phase_counts(motion, np.asarray(solution.phase))
    status = getattr(solution, "status", "")
    scale = solution.limit_scale if status == "infeasible" and \
        np.isfinite(solution.limit_scale) else 1.0
    dense = motion.samples(distribution=solution.problem_options.distribution,
                           limit_scale=scale, counts=counts,
                           scaled_limits=solution.problem_options.scaled_limits) \
        if counts else None
    found = {
        "stored motion": _differences(solution, dense, ("t", "q", "v", "a")),
        "stored torque": _differences(solution, dense, ("tau", "foot_wrench")),
        "stored impact": _impulse_differences(solution.impulses, motion.impacts()),
        "stored step": _relative({"step_length": (solution.step_length, motion.d),
                                  "ds_duration": (solution.ds_duration, motion.T_ds),
                                  "duration": (solution.duration, motion.T),
                                  "d / speed": (solution.duration,
                                                motion.d / solution.speed)}),
        "stored cost": _relative({"cost": (solution.cost, claimed_cost(
            motion, solution.nlp_samples))}),
    }
    for name, (value, where) in found.items():
        tol, unit = STORED[name]
        report.checks[name] = Check(name, value, tol, where, unit)
    check_stored_scale(report, solution)


def check_stored_scale(report: VerificationReport, solution) -> None:
    """The "stored scale" check of :func:`check_stored` alone, for ``solution``'s λ*.

    A feasible gait is certified before its λ* is solved (λ* is solved from the certified
    gait): the check is then made again for the λ* the solution ends with.
    """
    value, where = _scale_difference(solution, getattr(solution, "status", ""))
    tol, unit = STORED["stored scale"]
    report.checks["stored scale"] = Check("stored scale", value, tol, where, unit)


def _phase_counts(motion, phase: np.ndarray) -> list[int] | None:
    """The samples of each phase, read off the stored phase labels.

    None when the labels do not follow the gait's phases, two or more samples each.
    """
    names = [p.name for p in motion.gait.phases]
    counts, k = [], 0
    for name in names:
        m = k
        while m < len(phase) and phase[m] == name:
            m += 1
        counts.append(m - k)
        k = m
    return counts if k == len(phase) and min(counts) >= 2 else None


def _differences(solution, dense, names) -> tuple[float, str]:
    """The largest relative difference of the stored arrays ``names`` from ``dense``."""
    if dense is None:
        return np.inf, "the stored phase labels do not follow the gait's phases"
    worst, where = -np.inf, ""
    for name in names:
        stored, again = getattr(solution, name), dense[name]
        pairs = ([(f"{name} {s}", stored.get(s), w) for s, w in again.items()]
                 if isinstance(again, dict) else [(name, stored, again)])
        for label, a, b in pairs:
            value, at = _relative_array(a, b)
            if value > worst or not np.isfinite(value):
                worst, where = value, f"{label}{at}"
            if np.isnan(value):
                return np.inf, where
    return worst, where


def _relative_array(stored, again) -> tuple[float, str]:
    """The largest |stored - again| / (1 + |again|), and where (inf: a shape or a NaN)."""
    stored = np.asarray(stored, dtype=float) if stored is not None else None
    if stored is None or stored.shape != again.shape:
        return np.inf, f" has shape {None if stored is None else stored.shape}, " \
                       f"recomputed {again.shape}"
    diff = np.abs(stored - again) / (1.0 + np.abs(again))
    if diff.size == 0:
        return -np.inf, ""
    diff = np.where(np.isnan(diff), np.inf, diff)
    k = np.unravel_index(int(np.argmax(diff)), diff.shape)
    return float(diff[k]), f"[{', '.join(map(str, k))}] stored {stored[k]:.6g}, " \
                           f"recomputed {again[k]:.6g}"


def _relative(pairs: dict[str, tuple[float, float]]) -> tuple[float, str]:
    """The largest relative difference of (stored, recomputed) ``pairs``, and its name."""
    worst, where = -np.inf, ""
    for label, (stored, again) in pairs.items():
        value, _ = _relative_array(np.float64(stored), np.float64(again))
        if value > worst:
            worst, where = value, f"{label}: stored {stored:.10g}, recomputed {again:.10g}"
    return worst, where


def _impulse_differences(stored: list[dict], again: list[dict]) -> tuple[float, str]:
    """The largest relative difference of the stored impulses from the motion's."""
    if [s.get("label") for s in stored] != [a["label"] for a in again]:
        return np.inf, (f"impacts {[s.get('label') for s in stored]}, recomputed "
                        f"{[a['label'] for a in again]}")
    worst, where = -np.inf, ""
    for s, a in zip(stored, again, strict=True):
        for key in ("time", *SIDES):
            value, at = _relative_array(s.get(key), np.asarray(a[key], dtype=float))
            if value > worst:
                worst, where = value, f"{a['label']} {key}{at}"
    return worst, where


def claimed_cost(motion, claims) -> float:
    """Criterion (8) of the claims: (1/d) sum over phases of T_i sum_k w_k |Γ_k|^2."""
    return float(sum(Ti * np.sum(c.weights * np.sum(c.torque**2, axis=1))
                     for Ti, c in zip(motion.durations, claims, strict=True)) / motion.d)


def _scale_difference(solution, status: str) -> tuple[float, str]:
    """How far the stored λ* is from what the claims imply (see :func:`check_stored`)."""
    s = float(solution.limit_scale)
    if status == "optimal":
        return (max(s - 1.0, 0.0) if np.isfinite(s) else -np.inf,
                f"λ* {s:.6g} of an optimal gait (<= 1)")
    if status != "infeasible":
        return -np.inf, f"not judged for a {status} gait"
    if not (np.isfinite(s) and s > 1.0):
        return np.inf, f"λ* {s:.6g} of an infeasible gait (> 1)"
    robot, margin = solution.robot, solution.problem_options.limit_margin
    cells = solution.problem_options.scaled_limits
    speeds = speed_matrix(robot, solution.problem_options)
    ratio = max(max(_scaled_ratio(robot, "torque", np.abs(c.torque), cells),
                    _scaled_ratio(robot, "velocity",
                                  np.abs(c.v[:, robot.actuated_v] if speeds is None
                                         else c.v @ speeds.T), cells),
                    _scaled_ratio(robot, "power", np.abs(c.torque * c.v[:, robot.actuated_v]),
                                  cells))
                for c in solution.nlp_samples)
    implied = ratio / (1.0 - margin)
    return abs(s - implied) / (1.0 + implied), \
        f"λ* {s:.6g}, implied by the limits at the samples {implied:.6g}"


def _scaled_ratio(robot, name: str, values: np.ndarray, cells) -> float:
    """The largest ``values / limit`` of the ``name`` limits scaled by λ* (``cells``; None: all)."""
    ratios = values / getattr(robot, LIMIT_ATTRIBUTES[name])
    if cells is not None:
        ratios = ratios[:, [f"{name}.{k}" in cells for k in joint_kinds(robot)]]
    return np.max(ratios, initial=0.0)


def _grid_kinematics(robot, data, q, v, a, contacts, frames):
    """Contact velocities and accelerations (N, nc) and frame positions on a grid.

    One forward pass per sample, with the calls of
    :func:`~bipedopt.dynamics.contact.contact_motion` (the contacts' rows resolved once).

    Returns:
        ``(velocity, acceleration, positions)``: positions maps each id of ``frames``
        to its world translations (N, 3) [m].
    """
    model = robot.model
    n = len(q)
    nc = sum(c.dim for c in contacts)
    vel, acc = np.zeros((n, nc)), np.zeros((n, nc))
    pos = {fid: np.zeros((n, 3)) for fid in frames}
    rows = jacobian_rows(robot, contact_set(contacts))
    world, oMf = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED, data.oMf
    for k in range(n):
        pin.forwardKinematics(model, data, q[k], v[k], a[k])
        pin.updateFramePlacements(model, data)
        for fid, sel, sl in rows:
            vel[k, sl] = pin.getFrameVelocity(model, data, fid, world).vector[sel]
            acc[k, sl] = pin.getFrameClassicalAcceleration(model, data, fid, world).vector[sel]
        for fid, p in pos.items():
            p[k] = oMf[fid].translation
    return vel, acc, pos


__all__ = ["Check", "VerificationReport", "verify"]
