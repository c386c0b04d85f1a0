"""Which single change of the printed data or of an interpretation reproduces each claim.

Run: ``python docs/make_reconciliation.py [--jobs 2] [--only NAME ...]`` from the
repository root. It writes ``docs/data/reconciliation.csv``, one row per what-if
(:data:`VARIANTS`, the printed data first), and prints the table of
``docs/reconciliation.md``.

Every what-if is one :class:`Variant`: a change of the Hydroid's data
(:class:`~bipedopt.robot.hydroid.HydroidParameters`: μ, the foot, one joint's limit), of
the NLP's options (:class:`~bipedopt.gait.transcription.ProblemOptions`: clearance,
T_DS) or of the knots, applied the same way to every solve of its row. A row is measured
in one of three ways (its ``measured`` column):

* ``sweep``: both gaits swept over :data:`SPEEDS` with the range ends bisected to
  :data:`RESOLUTION` (:func:`bipedopt.optimize.sweep.sweep_speeds`); the probes (T_DS
  and the landing impulses at 0.9 m/s) are read off the sweep's own solutions.
* ``relabel``: the baseline sweep with its speed axis rescaled (the step-vs-stride
  reading of d, :data:`STRIDE`): exact, since v enters the NLP only through T = d / v.
* ``screen``: solves of flat-foot at :data:`CLAIM_SPEED` only (one joint limit): the
  limit is removed (x :data:`OPEN_FACTOR`); if the speed is then feasible the value
  needed is bisected to :data:`LIMIT_TOLERANCE`.
* ``probe``: solves at the :data:`PROBES` speeds only, each warm from the baseline
  sweep's solution there (the finer knots are nested: the coarse spline is one of theirs).
  The ends are bracketed by the probes.

Resumable: each sweep keeps its records and solutions in
``docs/data/reconciliation/<name>.<gait>.csv`` (re-running resumes it), and a finished
row is kept in the CSV and not measured again (``--redo NAME`` measures it again).
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from bipedopt.gait.transcription import Knots
from bipedopt.optimize.solve import SolveOptions
from bipedopt.optimize.sweep import SweepResult, solve_gait, sweep_speeds
from bipedopt.robot.biped import Biped
from bipedopt.robot.hydroid import HydroidParameters

HERE = Path(__file__).resolve().parent
CSV = HERE / "data" / "reconciliation.csv"
STORES = HERE / "data" / "reconciliation"
GAITS = ("flat-foot", "heel-toe")
RESOLUTION = 0.005  # [m/s] bisection of each range end
PROBE_SPEED = 0.9  # [m/s] where the paper details both gaits (T_DS, impulses)
CLAIM_SPEED = 1.0  # [m/s] the paper's gait-1 high end
OPEN_FACTOR = 100.0
"""A limit times this is no limit at the walking speeds (the screen of one joint limit)."""
LIMIT_TOLERANCE = 0.02  # relative width of the bisection of a needed limit value
PROBES = {"flat-foot": (0.16, 0.24, 0.36, 0.8, 0.9, 1.0), "heel-toe": (0.44, 0.52, 0.9)}
"""The speeds of a ``probe`` row [m/s], each on the sweep grid: below and above each
claimed low end (0.22, 0.5, beyond :data:`SPEED_TOLERANCE`), the gait-1 minimum (0.24
against 0.36), its high end (0.8 to 1.0), the details at 0.9 m/s."""
PROBES_HIGH = {"flat-foot": (0.8, 0.9, 1.0), "heel-toe": (0.9,)}
"""The probes of the gait-1 high end and the details at 0.9 m/s only (the low ends and
the minimum not measured)."""
STRIDE = 2.0
"""Steps per d in the stride reading: T = 2 d / v, the cost (8) per stride, 1 / (2 d)."""
SPEEDS = tuple(sorted({*np.round(np.arange(0.10, 1.20 + 1e-9, 0.02), 6),
                       PROBE_SPEED / STRIDE}))
"""The sweep grid [m/s]: 0.10 to 1.20 every 0.02 (0.22, 0.36, 0.5, 0.9, 0.94, 1.0 on it),
and 0.45, the stride reading's probe."""

# -- the paper's claims and when a row reproduces them --------------------------------------

CLAIMS = {
    "ff_high": "gait 1 feasible up to 1.0 m/s",
    "ff_low": "gait 1 infeasible below 0.22 m/s",
    "ff_larger": "gait 1's range larger than gait 2's",
    "ht_low": "gait 2 infeasible below 0.5 m/s",
    "ff_min": "gait-1 cost minimum ≈ 0.36 m/s",
    "ht_ds": "gait 2 T_DS ≈ 0.04 s at 0.9 m/s",
    "impulses": "positive landing impulses on both feet (0.9 m/s)",
}
"""The claims the package does not reproduce (docs/results.md), by key."""
AGREED = {"ht_high": 0.94, "crossover": 0.55}
"""The paper's values the printed data reproduce (reported per row, to see a change break them)."""
SPEED_TOLERANCE = 0.03  # [m/s] a range end or minimum within this of the paper's agrees
DS_TOLERANCE = 0.015  # [s] T_DS within this of 0.04 s agrees
IMPULSE_MIN = 1e-3  # [N.s] a normal landing impulse above this is positive


def verdicts(row: dict) -> dict[str, str]:
    """Per claim: ``"yes"`` (the row reproduces it), ``"no"`` or ``"n/m"`` (not measured).

    ``row`` holds the measured fields (NaN where not measured): the range ends
    ``ff_lo, ff_hi, ht_lo, ht_hi`` [m/s] (``*_lo`` at the grid's lowest speed means
    feasible down to there), ``ff_min_speed``, ``ht_ds_09`` [s] with ``ht_status_09``, the
    smallest normal landing impulse of either foot at 0.9 m/s over the optimal gaits
    ``landing_iz_min`` [N.s], and ``grid_low`` the lowest speed swept. A gait solved
    (its status at 0.9 m/s known) without any optimal speed has no range: *no*. A screen row
    (``needed``: the value of one limit that makes flat-foot optimal at 1.0 m/s, inf if
    none) answers the gait-1 high end only.
    """
    if not math.isnan(row.get("needed", math.nan)):
        return {k: ("n/m" if k != "ff_high" else "yes" if math.isfinite(row["needed"])
                    else "no") for k in CLAIMS}

    def near(value, target, tol):
        return "n/m" if not math.isfinite(value) else ("yes" if abs(value - target) <= tol
                                                       else "no")

    def low_end(value, target, grid_low, solved):
        if math.isnan(grid_low):  # no speed below the paper's end was solved
            return "n/m"
        if math.isnan(value) and solved:  # no speed of the gait is optimal: no range at all
            return "no"
        # feasible at the lowest speed swept: the end lies below it, where it is unknown
        if math.isfinite(value) and value <= grid_low + 1e-9:
            return "no" if value < target - SPEED_TOLERANCE else "n/m"
        return near(value, target, SPEED_TOLERANCE)

    ff_solved, ht_solved = bool(row.get("ff_status_09")), bool(row.get("ht_status_09"))
    ff_high = near(row["ff_hi"], 1.0, SPEED_TOLERANCE)
    out = {"ff_high": "no" if math.isnan(row["ff_hi"]) and ff_solved else ff_high,
           "ff_low": low_end(row["ff_lo"], 0.22, row["grid_low"], ff_solved),
           "ht_low": low_end(row["ht_lo"], 0.5, row.get("ht_grid_low", row["grid_low"]),
                             ht_solved),
           "ff_min": near(row["ff_min_speed"], 0.36, SPEED_TOLERANCE)}
    widths = [row["ff_hi"] - row["ff_lo"], row["ht_hi"] - row["ht_lo"]]
    out["ff_larger"] = ("n/m" if not all(map(math.isfinite, widths))
                        else "yes" if widths[0] > widths[1] else "no")
    ds = row["ht_ds_09"]
    out["ht_ds"] = ("n/m" if not math.isfinite(ds) else "yes" if (
        row["ht_status_09"] == "optimal" and abs(ds - 0.04) <= DS_TOLERANCE) else "no")
    iz = row["landing_iz_min"]
    out["impulses"] = "n/m" if not math.isfinite(iz) else ("yes" if iz > IMPULSE_MIN else "no")
    return out


# -- the what-ifs ------------------------------------------------------------------------------


@dataclass(frozen=True)
class Variant:
    """One what-if: a change of the robot's data, of the NLP's options or of the knots.

    Attributes:
        name: short identifier (file names, ``--only``).
        change: what is changed, for the table.
        robot: :class:`HydroidParameters` field changes (μ, the foot, a joint's limits).
        problem: :class:`ProblemOptions` field changes per gait (``{gait: {field: value}}``).
        refine_knots: solve on the nested refinement of the paper's knots
            (:meth:`Knots.refined`).
        measured: ``"sweep"``, ``"relabel"`` (the baseline, speeds times ``speed_factor``)
            or ``"screen"`` (flat-foot at :data:`CLAIM_SPEED`, the limit ``limit`` bisected).
        speed_factor: nominal speed / the hip's mean speed (``"relabel"``).
        cost_factor: the cost (8) of the reading / the package's (``"relabel"``).
        limit: ``(joint kind, field)`` of the screened limit (``"screen"``).
        probes: the speeds of a ``"probe"`` row by gait (None: :data:`PROBES`).
    """

    name: str
    change: str
    robot: dict = field(default_factory=dict)
    problem: dict = field(default_factory=dict)
    refine_knots: bool = False
    measured: str = "sweep"
    speed_factor: float = 1.0
    cost_factor: float = 1.0
    limit: tuple[str, str] | None = None
    probes: dict | None = None

    def parameters(self, **extra) -> HydroidParameters:
        """The Hydroid's data with this variant's changes (and ``extra`` ones)."""
        return HydroidParameters().replace(**{**self.robot, **extra})

    def biped(self) -> Biped | None:
        """The robot of this variant (None: the built-in Hydroid), built once per process."""
        if not self.robot:
            return None
        key = tuple(sorted(self.robot.items()))
        if key not in _ROBOTS:
            _ROBOTS[key] = Biped.hydroid(self.parameters())
        return _ROBOTS[key]

    def knots(self, gait: str) -> Knots | None:
        """The knots of ``gait`` (None: the paper's)."""
        from bipedopt.gait.catalog import get_gait

        return Knots.parse(None, get_gait(gait)).refined() if self.refine_knots else None

    def options(self, gait: str, options: SolveOptions | None) -> SolveOptions | None:
        """``options`` (None: the defaults) with this variant's problem changes for ``gait``."""
        changes = self.problem.get(gait, {})
        if not changes:
            return options
        options = options or SolveOptions()
        return replace(options, problem=replace(options.problem, **changes))


_ROBOTS: dict = {}


@dataclass(frozen=True)
class VariantSolver:
    """The sweep's solver (:func:`solve_gait`) with a variant's robot and options.

    Picklable (a sweep's process pool sends it to its workers); each worker builds the
    variant's robot once, so its NLPs are built once per worker too.
    """

    variant: Variant

    def __call__(self, v, gait, *, robot=None, knots=None, initial_guess=None, options=None,
                 starts=1):
        """Solve ``gait`` at ``v`` as :func:`solve_gait` does, on the variant."""
        robot = self.variant.biped() or robot
        return solve_gait(v, gait, robot=robot, knots=knots, initial_guess=initial_guess,
                          options=self.variant.options(gait, options), starts=starts)


def _joint_limit(kind: str, what: str, value: float) -> dict:
    """The robot change setting one Table IV limit of joint ``kind`` (both legs)."""
    printed = getattr(HydroidParameters(), kind)
    return {kind: replace(printed, **{what: value})}


def limit_variants() -> list[Variant]:
    """One screen per joint kind and limit family (9)."""
    units = {"torque": "N.m", "velocity": "rad/s", "power": "W"}
    out = []
    for kind in ("hip", "knee", "ankle"):
        for what, unit in units.items():
            printed = getattr(getattr(HydroidParameters(), kind), what)
            out.append(Variant(f"{kind}_{what}", f"{kind} {what} limit (printed {printed:g} "
                               f"{unit}): the value flat-foot at 1.0 m/s needs",
                               measured="screen", limit=(kind, what)))
    return out


PAPER_DS = {"flat-foot": 0.12, "heel-toe": 0.04}
"""T_DS at 0.9 m/s read off the paper's Figs. 12 and 13 [s]."""

VARIANTS = [
    Variant("printed", "none: the printed data and the package's choices (baseline)"),
    Variant("stride", "d read as a stride: T = 2 d / v, cost (8) per stride",
            measured="relabel", speed_factor=STRIDE, cost_factor=1.0 / STRIDE),
    *limit_variants(),
    Variant("tds_paper", "T_DS held at the paper's 0.12 s (gait 1) / 0.04 s (gait 2)",
            problem={g: {"min_ds_duration": t, "max_ds_duration": t}
                     for g, t in PAPER_DS.items()}, measured="probe"),
    Variant("mu_2.5", "μ = 2.5 (printed 0.7): above the rear-toe ratio i_x/i_z ≈ 2",
            robot={"friction": 2.5}, measured="probe"),
    Variant("speeds_absolute", "velocity limits on the links' absolute angle rates (the "
            "paper's q̇), not the relative joint speeds",
            problem={g: {"limited_speeds": "absolute"} for g in GAITS}, measured="probe",
            probes=PROBES_HIGH),
    Variant("knots_refined", "finer knots: every knot interval halved, (7, 3) / (5, 5)",
            refine_knots=True, measured="probe",
            probes=PROBES_HIGH),
    Variant("foot_height_0.21", "H_f = 0.21 m (printed 0.07): (L_f - l_f) / H_f = 0.67 < μ",
            robot={"foot_height": 0.21}, measured="probe",
            probes=PROBES_HIGH),
    Variant("clearance_0", "no clearance margin (package: 2 mm at mid-phase; paper: none)",
            problem={g: {"clearance_margin": 0.0} for g in GAITS}, measured="probe",
            probes=PROBES_HIGH),
]
"""Every what-if of the table, the baseline first."""


# -- measuring a row ---------------------------------------------------------------------------


def store(variant: Variant, gait: str) -> Path:
    """The sweep store of ``variant``'s ``gait`` (resumable)."""
    return STORES / f"{variant.name}.{gait}.csv"


def sweep(variant: Variant, jobs: int) -> dict[str, SweepResult]:
    """Both gaits swept on ``variant`` (resumed from its stores)."""
    STORES.mkdir(parents=True, exist_ok=True)
    return {g: sweep_speeds(g, SPEEDS, knots=variant.knots(g), resolution=RESOLUTION,
                            out=store(variant, g), jobs=jobs, solver=VariantSolver(variant))
            for g in GAITS}


def range_ends(res: SweepResult) -> tuple[float, float]:
    """The lowest and highest optimal speed of the longest feasible interval [m/s]."""
    intervals = res.feasible_intervals()
    if not intervals:
        return math.nan, math.nan
    return max(intervals, key=lambda iv: iv[1] - iv[0])


def minimum(res: SweepResult) -> tuple[float, float]:
    """Speed [m/s] and cost of the cheapest optimal record."""
    ok = res.status == "optimal"
    if not ok.any():
        return math.nan, math.nan
    k = int(np.argmin(np.where(ok, res.cost, np.inf)))
    return float(res.speeds[k]), float(res.cost[k])


def crossover(ff: SweepResult, ht: SweepResult) -> float:
    """The lowest common optimal speed from which gait 2 is the cheaper at every one [m/s]."""
    a = {round(float(v), 9): c for v, c, s in zip(ff.speeds, ff.cost, ff.status, strict=True)
         if s == "optimal"}
    b = {round(float(v), 9): c for v, c, s in zip(ht.speeds, ht.cost, ht.status, strict=True)
         if s == "optimal"}
    common = sorted(set(a) & set(b))
    cheaper = [b[v] < a[v] for v in common]
    if not cheaper or not cheaper[-1]:
        return math.nan
    k = len(cheaper)
    while k > 0 and cheaper[k - 1]:
        k -= 1
    return common[k]


def record(res: SweepResult, speed: float):
    """The record of ``res`` at ``speed`` (None if not swept)."""
    return next((p for p in res.points if abs(p.speed - speed) < 1e-9), None)


def landing_iz(variant: Variant, gait: str, speed: float) -> float:
    """The smaller normal landing impulse of the two feet [N.s] at ``speed`` (optimal only).

    Read off the sweep's saved solution; NaN when the speed is not optimal.
    """
    from bipedopt.optimize.sweep.store import _Store

    return _landing_iz(_Store(store(variant, gait), gait).load_solution(speed))


def _landing_iz(sol) -> float:
    """The smaller normal landing impulse of the two feet [N.s] (NaN unless optimal)."""
    if sol is None or sol.status != "optimal":
        return math.nan
    landing = next(e for e in sol.impulses if e["label"] == "landing")
    return float(min(landing["left"][1], landing["right"][1]))


def sweep_row(variant: Variant, results: dict[str, SweepResult]) -> dict:
    """The measured fields of a swept (or relabelled) variant."""
    ff, ht = results["flat-foot"], results["heel-toe"]
    k, c = variant.speed_factor, variant.cost_factor
    ff_lo, ff_hi = range_ends(ff)
    ht_lo, ht_hi = range_ends(ht)
    v_min, cost_min = minimum(ff)
    probe = PROBE_SPEED / k
    ht09, ff09 = record(ht, probe), record(ff, probe)
    iz = [landing_iz(variant if variant.measured == "sweep" else VARIANTS[0], g, probe)
          for g in GAITS]
    iz = [x for x in iz if math.isfinite(x)]
    return {"ff_lo": k * ff_lo, "ff_hi": k * ff_hi, "ht_lo": k * ht_lo, "ht_hi": k * ht_hi,
            "crossover": k * crossover(ff, ht), "ff_min_speed": k * v_min,
            "ff_min_cost": c * cost_min, "grid_low": k * SPEEDS[0],
            "ht_grid_low": k * SPEEDS[0],
            "ht_ds_09": ht09.ds_duration if ht09 else math.nan,
            "ht_status_09": ht09.status if ht09 else "",
            "ff_status_09": ff09.status if ff09 else "",
            "seconds": 0.0 if variant.measured == "relabel" else  # the solves' wall time
            sum(p.seconds for p in ff.points + ht.points),
            "ff_scale_09": ff09.limit_scale if ff09 else math.nan,
            "landing_iz_min": min(iz) if iz else math.nan}


def solve_flat_foot(params: HydroidParameters):
    """Flat-foot at :data:`CLAIM_SPEED` on the Hydroid with ``params`` (a cold solve)."""
    from bipedopt import optimize_gait

    return optimize_gait(CLAIM_SPEED, "flat-foot", robot=Biped.hydroid(params))


def needed_limit(variant: Variant, solve=solve_flat_foot) -> tuple[float, list]:
    """The value of ``variant.limit`` at which flat-foot is optimal at :data:`CLAIM_SPEED`.

    First the limit is opened (x :data:`OPEN_FACTOR`); if the speed is still not optimal,
    no value of that limit alone suffices (inf). Else the value is bisected geometrically
    between the printed one (not optimal: the baseline sweep) and the open one to a
    relative width of :data:`LIMIT_TOLERANCE`; the upper end of the last bracket is
    returned. ``solve`` maps robot data to a solution. Returns the value and the solves
    ``(value, status, λ*)``.
    """
    kind, what = variant.limit
    printed = getattr(getattr(HydroidParameters(), kind), what)
    tries = []

    def optimal(value):
        sol = solve(variant.parameters(**_joint_limit(kind, what, value)))
        tries.append((value, sol.status, float(sol.limit_scale)))
        return sol.status == "optimal"

    lo, hi = printed, printed * OPEN_FACTOR  # (printed: the baseline's 1.0 m/s is infeasible)
    if not optimal(hi):
        return math.inf, tries
    while hi / lo > 1.0 + LIMIT_TOLERANCE:
        mid = math.sqrt(lo * hi)
        lo, hi = (lo, mid) if optimal(mid) else (mid, hi)
    return hi, tries


def screen_row(variant: Variant, solve=solve_flat_foot) -> dict:
    """The measured fields of a screened limit: the value needed, the other fields NaN."""
    value, tries = needed_limit(variant, solve)
    row = {key: math.nan for key in ("ff_lo", "ht_lo", "ht_hi", "crossover", "ff_min_speed",
                                     "ff_min_cost", "grid_low", "ht_ds_09", "ff_scale_09",
                                     "landing_iz_min")}
    row.update(ff_hi=math.nan, needed=value, ht_status_09="", ff_status_09="",
               solves="; ".join(f"{v:.4g}: {s} (λ* {lam:.3f})" for v, s, lam in tries))
    return row


@dataclass(frozen=True)
class Probe:
    """What a probe row keeps of a solution (picklable: it comes back from a worker)."""

    status: str
    cost: float
    limit_scale: float
    ds_duration: float
    impulses: list

    @classmethod
    def of(cls, sol) -> Probe:
        """The probe of a :class:`~bipedopt.GaitSolution`."""
        return cls(sol.status, float(sol.cost), float(sol.limit_scale),
                   float(sol.ds_duration), [{k: e[k] for k in ("label", "left", "right")}
                                            for e in sol.impulses])


def probe_solve(variant: Variant, gait: str, v: float) -> Probe:
    """``variant``'s ``gait`` at ``v``, warm from the baseline sweep's solution there."""
    from bipedopt.optimize.cache import default_robot
    from bipedopt.optimize.sweep.store import _Store

    guess = _Store(store(VARIANTS[0], gait), gait).load_solution(v)
    if guess is not None:  # the baseline's robot is the built-in one: its NLP is built once
        guess = replace(guess, robot=default_robot())
    return Probe.of(VariantSolver(variant)(v, gait, knots=variant.knots(gait),
                                           initial_guess=guess))


def probe_row(variant: Variant, jobs: int = 1, solve=probe_solve) -> dict:
    """The measured fields of a probed variant (:data:`PROBES`), ``jobs`` solves at a time.

    The range ends are the lowest and highest optimal probe (the grid's lowest of each
    gait: ``*_grid_low``); the gait-1 minimum is the cheaper of 0.24 and 0.36 m/s.
    """
    probes = variant.probes or PROBES
    tasks = [(g, v) for g, speeds in probes.items() for v in speeds]
    if jobs > 1:
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(max_workers=jobs) as pool:
            done = list(pool.map(solve, [variant] * len(tasks), *zip(*tasks, strict=True)))
    else:
        done = [solve(variant, g, v) for g, v in tasks]
    sols = dict(zip(tasks, done, strict=True))
    optimal = {g: [v for v in probes[g] if sols[g, v].status == "optimal"] for g in GAITS}
    ff = {v: sols["flat-foot", v] for v in probes["flat-foot"]}
    # a low end is bracketed only by a probe below the paper's (else not measured)
    lows = {g: probes[g][0] if probes[g][0] < claim else math.nan
            for g, claim in (("flat-foot", 0.22), ("heel-toe", 0.5))}
    ht09, ff09 = sols["heel-toe", PROBE_SPEED], ff[PROBE_SPEED]
    both = {0.24, 0.36} <= set(optimal["flat-foot"])
    low = {g: min(optimal[g], default=math.nan) if math.isfinite(lows[g]) else math.nan
           for g in GAITS}
    iz = [x for x in (_landing_iz(ht09), _landing_iz(ff09)) if math.isfinite(x)]
    row = {key: math.nan for key in ("ht_hi", "crossover", "ff_min_cost")}
    row.update(ff_lo=low["flat-foot"], ff_hi=max(optimal["flat-foot"], default=math.nan),
               ht_lo=low["heel-toe"], grid_low=lows["flat-foot"], ht_grid_low=lows["heel-toe"],
               ff_min_speed=(math.nan if not both else
                             0.36 if ff[0.36].cost < ff[0.24].cost else 0.24),
               ht_ds_09=ht09.ds_duration, ht_status_09=ht09.status, ff_status_09=ff09.status,
               ff_scale_09=ff09.limit_scale, landing_iz_min=min(iz) if iz else math.nan,
               solves="; ".join(f"{g} {v:g}: {sol.status} cost {sol.cost:.1f} λ* "
                                f"{sol.limit_scale:.3f} T_DS {sol.ds_duration:.3f}"
                                for (g, v), sol in sols.items()))
    return row


def measure(variant: Variant, jobs: int, baseline: dict | None = None) -> dict:
    """Every field of ``variant``'s row."""
    t = time.perf_counter()
    if variant.measured == "screen":
        row = screen_row(variant)
    elif variant.measured == "probe":
        row = probe_row(variant, jobs)
    elif variant.measured == "relabel" or (variant is VARIANTS[0] and baseline):
        row = sweep_row(variant, baseline or sweep(VARIANTS[0], jobs))
    else:
        row = sweep_row(variant, sweep(variant, jobs))
    row = {"name": variant.name, "change": variant.change, "measured": variant.measured,
           **row}
    row.update({f"claim_{k}": v for k, v in verdicts(row).items()})
    row["seconds"] = round(row.get("seconds", time.perf_counter() - t), 1)
    return row


COLUMNS = ("name", "change", "measured", "ff_lo", "ff_hi", "ht_lo", "ht_hi", "crossover",
           "ff_min_speed", "ff_min_cost", "grid_low", "ht_grid_low", "ht_ds_09", "ht_status_09",
           "ff_status_09", "ff_scale_09", "landing_iz_min", "needed", "solves",
           *(f"claim_{k}" for k in CLAIMS), "seconds")
"""The columns of ``docs/data/reconciliation.csv``."""


TEXT_COLUMNS = ("name", "change", "measured", "ht_status_09", "ff_status_09", "solves")
"""The columns that are no numbers."""


def read_rows(path: Path = CSV) -> dict[str, dict]:
    """The finished rows of the CSV, by name (none if it does not exist).

    Numbers are read back as floats (an empty cell: NaN), and the verdicts are those of
    :func:`verdicts` on the row's measured fields.
    """
    if not path.exists():
        return {}
    with path.open(newline="") as f:
        rows = {r["name"]: _typed(r) for r in csv.DictReader(f)}
    for row in rows.values():
        row.update({f"claim_{k}": v for k, v in verdicts(row).items()})
    return rows


def _typed(row: dict) -> dict:
    out = {}
    for key, text in row.items():
        if key in TEXT_COLUMNS or key.startswith("claim_"):
            out[key] = text
        else:
            out[key] = float(text) if text not in ("", None) else math.nan
    return out


def write_rows(rows: dict[str, dict], path: Path = CSV) -> None:
    """Write ``rows`` in :data:`VARIANTS` order, whole (a temporary file, then renamed)."""
    order = {v.name: i for i, v in enumerate(VARIANTS)}
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    with tmp.open("w", newline="") as f:
        w = csv.DictWriter(f, COLUMNS, extrasaction="ignore")
        w.writeheader()
        for name in sorted(rows, key=lambda n: order.get(n, len(order))):
            w.writerow({k: _text(rows[name].get(k, "")) for k in COLUMNS})
    tmp.replace(path)


def _text(value) -> str:
    if isinstance(value, float):
        return "" if math.isnan(value) else f"{value:.6g}"
    return str(value)


def run(names=None, redo=(), jobs: int = 2, path: Path = CSV) -> dict[str, dict]:
    """Measure the rows not in the CSV yet (``names``: only those), keeping each as it ends.

    The rows in :data:`VARIANTS` order; the screens, independent single solves, ``jobs``
    at a time.
    """
    rows = read_rows(path)
    todo = [v for v in VARIANTS if (not names or v.name in names)
            and (v.name not in rows or v.name in redo)]
    baseline = None
    screens = [v for v in todo if v.measured == "screen"]
    for variant in todo:
        if variant.measured == "screen":
            if variant is screens[0]:
                for row in _screen_rows(screens, jobs):
                    rows[row["name"]] = row
                    write_rows(rows, path)
            continue
        print(f"{variant.name}: {variant.change}", file=sys.stderr)
        if (variant.measured == "relabel" or variant is VARIANTS[0]) and baseline is None:
            baseline = sweep(VARIANTS[0], jobs)
        rows[variant.name] = measure(variant, jobs, baseline)
        write_rows(rows, path)
    rows = read_rows(path) if path.exists() else rows  # (the verdicts recomputed)
    for v in VARIANTS:  # the change as the variant states it
        if v.name in rows:
            rows[v.name]["change"] = v.change
    write_rows(rows, path)
    return rows


def _screen_rows(screens: list[Variant], jobs: int):
    """The screens' rows as they finish (``jobs`` worker processes)."""
    from concurrent.futures import ProcessPoolExecutor, as_completed

    if jobs <= 1:
        yield from (measure(v, jobs) for v in screens)
        return
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        futures = [pool.submit(measure, v, 1) for v in screens]
        for f in as_completed(futures):
            row = f.result()
            print(f"{row['name']}: needed {row['needed']}", file=sys.stderr)
            yield row


def main(argv=None) -> None:
    """Command line: measure the missing rows, then print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=2, help="sweep worker processes")
    ap.add_argument("--only", nargs="*", help="measure only these rows (names)")
    ap.add_argument("--redo", nargs="*", default=(), help="measure these rows again")
    ap.add_argument("--out", type=Path, default=CSV, help="the rows' CSV")
    args = ap.parse_args(argv)
    rows = run(args.only, args.redo, args.jobs, args.out)
    print(table(rows))


def _cell(row: dict, key: str, fmt: str = "{:g}") -> str:
    value = row.get(key, math.nan)
    if isinstance(value, str):
        return value or "–"
    return "–" if math.isnan(value) else fmt.format(value)


def _range(row: dict, gait: str) -> str:
    """A swept range, ``≤`` where it reaches the lowest speed measured."""
    lo = row[f"{gait}_lo"]
    low = row.get("grid_low", math.nan) if gait == "ff" else row.get("ht_grid_low", math.nan)
    if math.isnan(low):
        low = row.get("grid_low", math.nan)
    bound = "≤ " if math.isfinite(lo) and lo <= low + 1e-9 else ""
    return f"[{bound}{_cell(row, f'{gait}_lo')}, {_cell(row, f'{gait}_hi')}]"


def _probed(row: dict, gait: str) -> str:
    """The probes of ``gait`` that are optimal and those that are not (a probe row)."""
    done = [part.split(": ") for part in row.get("solves", "").split("; ") if part]
    mine = [(text.split()[1], result.split()[0]) for text, result in done
            if text.split()[0] == gait]
    ok = [v for v, status in mine if status == "optimal"]
    not_ok = [v for v, status in mine if status != "optimal"]
    return (f"optimal at {', '.join(ok) or 'none'}" +
            (f"; not at {', '.join(not_ok)}" if not_ok else ""))


def table(rows: dict[str, dict]) -> str:
    """The markdown table of docs/reconciliation.md."""
    head = ("| what-if | measured | gait 1 range [m/s] | gait 2 range [m/s] | crossover "
            "| gait-1 minimum | gait 2 T_DS at 0.9 [s] | landing i_z at 0.9 [N·s] "
            "| reproduces |\n|---|---|---|---|---|---|---|---|---|")
    lines = [head]
    for v in VARIANTS:
        r = rows.get(v.name)
        if r is None:
            continue
        yes = [CLAIMS[k] for k in CLAIMS if r.get(f"claim_{k}") == "yes"]
        ds = f"{_cell(r, 'ht_ds_09', '{:.3f}')} ({r.get('ht_status_09', '')})"
        iz = _cell(r, "landing_iz_min", "{:.2g}")
        if r["measured"] == "screen":
            opened = r.get("solves", "").split("; ")[0].split("λ* ")[-1].rstrip(")")
            needed = r.get("needed", math.nan)
            rng = (f"1.0 optimal at {needed:.3g}" if math.isfinite(needed) else
                   f"1.0 not optimal at any value (opened × 100: λ* {opened})")
            cells = [rng, "–", "–", "–", "–", "–"]
        elif r["measured"] == "probe":
            minimum = {0.36: "0.36 cheaper than 0.24", 0.24: "0.24 cheaper than 0.36"}
            cells = [_probed(r, "flat-foot"), _probed(r, "heel-toe"), "–",
                     minimum.get(r.get("ff_min_speed"), "–"), ds, iz]
        else:
            cells = [_range(r, "ff"), _range(r, "ht"), _cell(r, "crossover"),
                     f"{_cell(r, 'ff_min_cost', '{:.0f}')} at {_cell(r, 'ff_min_speed')}",
                     ds, iz]
        lines.append(f"| {r['change']} | {r['measured']} | " + " | ".join(cells) +
                     f" | {'; '.join(yes) if yes else 'none'} |")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
