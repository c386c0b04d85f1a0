"""Speed sweeps: each gait's feasible speed range and why it ends there (paper Fig. 8).

:func:`sweep_speeds` solves a gait over a list of speeds by *continuation*: the list
is cut into contiguous segments of at most ``chain_length`` speeds; each segment is one
work unit that solves its middle speed cold (built-in guess), then walks up and down
from it, warm-starting every speed from its neighbour's optimum (warm solves use the
lifted dynamics, :func:`solve_gait`). A speed that fails
from its neighbour is retried from the built-in guess before it is declared
infeasible. Then every boundary between a feasible and an infeasible speed is
bisected to ``resolution`` (one work unit per boundary). The decomposition depends on
the speed list only, so the result is the same whatever ``executor`` runs the units, to
the last bit (the built-in guess's wrenches are rounded, ``refine.WRENCH_DIGITS``: a cold
start's IPOPT path changes with their last bits). A local pool (``jobs``) runs the
bisections before the chains still waiting (:class:`_PriorityPool`).

With ``out=``, every finished point is appended to that CSV file as soon as it is
solved (and its solution saved beside it, in ``<out>.solutions/``); re-running with
the same ``out`` skips the speeds already there and warm-starts from their solutions.
"""

from __future__ import annotations

import csv
import fcntl
import heapq
import json
import math
import sys
import threading
import time
from concurrent.futures import (
    BrokenExecutor,
    CancelledError,
    Executor,
    Future,
    ProcessPoolExecutor,
)
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from bipedopt.exceptions import BipedOptError, ParameterError
from bipedopt.gait.catalog import get_gait

COLUMNS = ("speed", "status", "cost", "step_length", "ds_duration", "limit_scale",
           "binding", "source", "seconds", "iterations")
LIMIT_FAMILIES = ("torque", "velocity", "power", "unilateral", "friction", "cop", "clearance",
                  "touchdown",
                  "position",
                  "impulse", "takeoff", "knee", "reach", "duration")


class SweepWorkerError(BipedOptError):
    """A sweep worker process died (e.g. killed for lack of memory).

    The points finished so far are kept in ``out``; re-running the same sweep with the
    same ``out`` resumes from them.
    """

    def __init__(self, reason: str):
        super().__init__(f"a sweep worker died ({reason}); the finished points are kept in "
                         "the sweep's out= file: re-run the same command to resume (fewer "
                         "--jobs if memory is short)")


@dataclass
class SweepPoint:
    """One solved speed.

    Attributes:
        speed: [m/s].
        status: ``"optimal"``, ``"infeasible"`` or ``"failed"``.
        cost: criterion (8) (at λ* for an infeasible speed).
        step_length, ds_duration: d and T_DS [m, s].
        limit_scale: λ* (<= 1 feasible).
        binding: the constraint families that bind (optimal: margin ~ 0) or stay
            violated (infeasible), most relevant first.
        source: how it was solved (``"seed"``, ``"up"``, ``"down"``, ``"bisect"``;
            ``"retry"``: warm from the walk's last optimal gait, ``"restart"``: from
            the built-in guess; ``" (retry tried)"`` or ``" (restart tried)"``
            appended when those found nothing better).
        seconds, iterations: solve effort (every attempt: warm and restart).
    """

    speed: float
    status: str
    cost: float
    step_length: float
    ds_duration: float
    limit_scale: float
    binding: list[str]
    source: str
    seconds: float
    iterations: int

    def row(self) -> dict:
        """The CSV row."""
        out = asdict(self)
        out["binding"] = ";".join(self.binding)
        return out

    @classmethod
    def from_row(cls, row: dict) -> SweepPoint:
        """Parse a CSV row."""
        return cls(speed=float(row["speed"]), status=row["status"], cost=float(row["cost"]),
                   step_length=float(row["step_length"]), ds_duration=float(row["ds_duration"]),
                   limit_scale=float(row["limit_scale"]),
                   binding=[b for b in row["binding"].split(";") if b], source=row["source"],
                   seconds=float(row["seconds"]), iterations=int(float(row["iterations"])))


def _binding(sol) -> list[str]:
    """Families that bind (optimal) or stay violated (infeasible), by margin."""
    if sol.status == "infeasible" and sol.violated:
        return [f for f in LIMIT_FAMILIES if f in sol.violated]
    tight = []
    for family, (margin, _) in sorted(sol.margins.items(), key=lambda kv: kv[1][0]):
        if family in LIMIT_FAMILIES and margin < 1e-4:
            tight.append(family)
    return tight


@dataclass
class SweepResult:
    """All the points of a sweep of one gait, sorted by speed.

    Attributes:
        gait: gait name.
        knots: knot counts.
        points: the solved speeds.
        missing: speeds that were asked for but not solved (interrupted sweep).
    """

    gait: str
    knots: dict | None
    points: list[SweepPoint] = field(default_factory=list)
    missing: list[float] = field(default_factory=list)

    def __post_init__(self):
        self.points = sorted(_unique(self.points), key=lambda p: p.speed)

    def _array(self, name: str) -> np.ndarray:
        return np.array([getattr(p, name) for p in self.points])

    @property
    def speeds(self) -> np.ndarray:
        """Speeds [m/s]."""
        return self._array("speed")

    @property
    def status(self) -> np.ndarray:
        """Status per speed."""
        return self._array("status")

    @property
    def cost(self) -> np.ndarray:
        """Criterion (8) per speed."""
        return self._array("cost")

    @property
    def step_length(self) -> np.ndarray:
        """Step length d per speed [m]."""
        return self._array("step_length")

    @property
    def ds_duration(self) -> np.ndarray:
        """T_DS per speed [s]."""
        return self._array("ds_duration")

    @property
    def limit_scale(self) -> np.ndarray:
        """λ* per speed."""
        return self._array("limit_scale")

    def feasible_intervals(self) -> list[tuple[float, float]]:
        """Maximal runs of consecutive optimal speeds, as (lowest, highest) [m/s]."""
        out, start, last = [], None, None
        for p in self.points:
            if p.status == "optimal":
                start = p.speed if start is None else start
                last = p.speed
            elif start is not None:
                out.append((start, last))
                start = None
        if start is not None:
            out.append((start, last))
        return out

    def binding_at_ends(self) -> list[dict]:
        """For each end of each feasible interval, the families that stop it.

        Taken from the first *infeasible* speed beyond that end (its violated
        families); speeds in between whose solve or certification failed are listed
        as ``"failed"``. When no infeasible speed follows (the end of the swept list,
        or only failures), the end point's own binding families are given. Each
        entry: ``{"speed", "end": "low"|"high", "families", "beyond", "failed"}``.
        """
        speeds = list(self.speeds)
        out = []
        for lo, hi in self.feasible_intervals():
            for end, speed, step in (("low", lo, -1), ("high", hi, 1)):
                j = speeds.index(speed) + step
                failed, beyond = [], None
                while 0 <= j < len(self.points) and self.points[j].status != "optimal":
                    if self.points[j].status == "infeasible":
                        beyond = self.points[j]
                        break
                    failed.append(self.points[j].speed)
                    j += step
                families = beyond.binding if beyond is not None else \
                    self.points[speeds.index(speed)].binding
                out.append({"speed": speed, "end": end, "families": list(families),
                            "beyond": beyond.speed if beyond is not None else None,
                            "failed": failed})
        return out

    # -- persistence --------------------------------------------------------------------

    def to_csv(self, path) -> Path:
        """Write all points (with a header) to ``path``."""
        path = Path(path)
        with path.open("w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=["gait", *COLUMNS])
            writer.writeheader()
            for p in self.points:
                writer.writerow({"gait": self.gait, **p.row()})
        return path

    def to_json(self, path) -> Path:
        """Write the result (points, intervals, binding ends) as JSON."""
        path = Path(path)
        path.write_text(json.dumps({
            "gait": self.gait, "knots": self.knots, "points": [p.row() for p in self.points],
            "missing": self.missing, "feasible_intervals": self.feasible_intervals(),
            "binding_at_ends": self.binding_at_ends()}, indent=1))
        return path

    @classmethod
    def load(cls, path, gait: str | None = None) -> SweepResult:
        """Read a CSV written by :meth:`to_csv` or by a sweep's ``out=`` (or a JSON)."""
        path = Path(path)
        if not path.is_file():
            raise ParameterError("path", str(path), "an existing sweep CSV or JSON file")
        if path.suffix == ".json":
            data = json.loads(path.read_text())
            return cls(data["gait"], data.get("knots"),
                       [SweepPoint.from_row(r) for r in data["points"]], data.get("missing", []))
        rows = _read_rows(path)
        gaits = sorted({r["gait"] for r in rows})
        if gait is None and len(gaits) > 1:
            raise ParameterError("gait", None, f"one of {gaits} (the file holds several gaits)")
        name = gait or (gaits[0] if gaits else "")
        return cls(name, None, [SweepPoint.from_row(r) for r in rows if r["gait"] == name])

    def plot(self, ax=None, label: str | None = None, color=None):
        """Cost (8) against speed, feasible points filled, the others hollow."""
        import matplotlib.pyplot as plt

        if ax is None:
            _, ax = plt.subplots(figsize=(6, 4))
        ok = self.status == "optimal"
        line = ax.plot(self.speeds[ok], self.cost[ok], "-o", ms=3, color=color,
                       label=label or self.gait)[0]
        if (~ok).any():
            ax.plot(self.speeds[~ok], self.cost[~ok], "o", mfc="none", ms=3,
                    color=line.get_color(), alpha=0.5)
        for lo, hi in self.feasible_intervals():
            ax.axvspan(lo, hi, color=line.get_color(), alpha=0.08)
        ax.set_xlabel("walking speed v [m/s]")
        ax.set_ylabel("criterion (8) [N²·m·s]")
        return ax


def plot_sweeps(results, ax=None, path=None):
    """Fig. 8: the criterion against speed for several gaits, feasible ranges shaded."""
    import matplotlib.pyplot as plt

    fig = None
    if ax is None:
        fig, ax = plt.subplots(figsize=(7, 4.5))
    colours = {"flat-foot": "tab:green", "heel-toe": "tab:red"}
    for r in results:
        r.plot(ax, color=colours.get(r.gait))
    ax.legend()
    ax.set_title("criterion (8) against walking speed (hollow: infeasible, at λ*)")
    ax.grid(alpha=0.3)
    fig = fig or ax.figure
    if path is not None:
        fig.savefig(path, dpi=120, bbox_inches="tight")
    return fig


# -- running ------------------------------------------------------------------------------


def _read_rows(path: Path) -> list[dict]:
    with path.open(newline="") as f:
        return [r for r in csv.DictReader(f) if r.get("speed")]


class _Store:
    """The ``out`` CSV (appended under a lock) and the solutions directory."""

    def __init__(self, out, gait: str):
        self.gait = gait
        self.path = Path(out) if out is not None else None
        self.dir = self.path.with_name(self.path.name + ".solutions") if self.path else None
        if self.path is not None:
            self.dir.mkdir(parents=True, exist_ok=True)
            if not self.path.exists() or self.path.stat().st_size == 0:
                with self.path.open("w", newline="") as f:
                    csv.DictWriter(f, fieldnames=["gait", *COLUMNS]).writeheader()

    def done(self) -> dict[float, SweepPoint]:
        if self.path is None:
            return {}
        points = _unique([SweepPoint.from_row(r) for r in _read_rows(self.path)
                          if r["gait"] == self.gait])
        return {round(p.speed, 9): p for p in points}

    def sources(self, prefix: str) -> dict[float, str]:
        """Speed -> source of the rows whose source starts with ``prefix``."""
        if self.path is None:
            return {}
        return {round(float(r["speed"]), 9): r["source"] for r in _read_rows(self.path)
                if r["gait"] == self.gait and r["source"].startswith(prefix)}

    def solution_path(self, speed: float, tag: str = "") -> Path | None:
        return None if self.dir is None else self.dir / f"{self.gait}_{speed:.6f}{tag}.npz"

    def append(self, point: SweepPoint, sol, tag: str = "") -> None:
        if self.path is None:
            return
        if sol is not None:
            sol.save(self.solution_path(point.speed, tag))
        with self.path.open("a", newline="") as f:
            fcntl.flock(f, fcntl.LOCK_EX)
            csv.DictWriter(f, fieldnames=["gait", *COLUMNS]).writerow({"gait": self.gait,
                                                                       **point.row()})
            f.flush()
            fcntl.flock(f, fcntl.LOCK_UN)

    def load_solution(self, speed: float, tag: str = ""):
        from bipedopt.solution import load_solution

        path = self.solution_path(speed, tag)
        return load_solution(path) if path is not None and path.exists() else None


def _solve_point(gait, speed, guess, knots, robot, source, solver, options=None):
    t = time.perf_counter()
    kw = {} if options is None else {"options": options}
    sol = solver(speed, gait, robot=robot, knots=knots, initial_guess=guess, **kw)
    point = SweepPoint(speed=float(speed), status=sol.status, cost=float(sol.cost),
                       step_length=float(sol.step_length), ds_duration=float(sol.ds_duration),
                       limit_scale=float(sol.limit_scale), binding=_binding(sol), source=source,
                       seconds=time.perf_counter() - t, iterations=int(sol.stats["iterations"]))
    return point, sol


RESTART_SCALE = 1.1
"""A warm-started speed found infeasible with λ* <= this (or failed) is restarted from
the built-in guess before it is declared infeasible; beyond it (λ* well above 1, deep
in an infeasible range) the continuation's answer stands."""


RESTART_TRIED = " (restart tried)"
"""Appended to the source of a record whose cold restart found nothing better."""
RETRY_TRIED = " (retry tried)"
"""Appended to the source of a record whose retry from the walk's last optimal gait (and
no cold restart) found nothing better."""


def _wants_restart(point: SweepPoint) -> bool:
    """A warm result that is not optimal and not deep in an infeasible range."""
    near = point.status == "failed" or not point.limit_scale > RESTART_SCALE
    return point.status != "optimal" and near


RESTART_GAIN = 0.03
"""After a failed cold restart, a walk restarts cold again only at a speed whose warm λ*
is lower by more than this (about the spread of λ* between runs, 0.04)."""


@dataclass
class _Walk:
    """State of one continuation direction of a chain, for its restarts.

    ``optimal``: the walk's last optimal solution (a second warm start when the
    neighbour's fails); ``failed_below``: the smallest λ* of an infeasible speed since
    then whose cold restart found nothing -- an infeasible speed whose λ* is not lower
    by :data:`RESTART_GAIN` is not restarted cold (a failed one always is). In the
    step-0.01 benchmark sweep, cold restarts of every near-infeasible speed (13 s each)
    found nothing both where λ* rose away from a range end (heel-toe 0.93-0.99 m/s,
    from 1.009) and where it fell toward one by about 0.01 per speed (flat-foot
    0.80-0.74 m/s, 1.096 to 1.008). Rebuilt from the stored records on resumption.
    """

    optimal: object = None
    failed_below: float = math.inf

    def cold_allowed(self, point: SweepPoint) -> bool:
        # a failed solve says nothing about how far from feasible the speed is (λ* <= 1
        # there means feasible): always restarted (step 0.04: heel-toe 0.22, 0.50 and
        # 0.54 m/s failed warm with λ* 0.65-0.74 and were left so when this rule ranked
        # them by λ*)
        return point.status == "failed" or not point.limit_scale >= \
            self.failed_below - RESTART_GAIN

    def update(self, point: SweepPoint, sol) -> None:
        if point.status == "optimal":
            self.optimal, self.failed_below = sol, math.inf
        elif point.status == "infeasible" and point.source.endswith(RESTART_TRIED):
            self.failed_below = min(self.failed_below, point.limit_scale)


COLD_RESTARTS = {"walk": ("scale",), "bisect": ("cost", "scale")}
"""The cold restarts from the built-in guess, in order: ``"scale"`` solves λ* first
(the cost only if λ* <= 1), ``"cost"`` the cost at the printed limits. Neither finds
every feasible speed the other does, and at infeasible speeds they take about as long
(from the seven restarts of the 271 s benchmark sweep: 6.4-9.0 s and 4.9-11.7 s): at
heel-toe 0.93 m/s only λ* first found the optimum (1252.6, λ* 0.993), at 0.925 only
the cost first. A walk's restart asks whether a speed its warm attempt found infeasible
is feasible from another start -- λ* answers that; a bisection places a range end and
tries both."""


def _solve_with_restarts(gait, speed, guess, knots, robot, source, solver, store, walk=None):
    """Solve warm from ``guess``; if that is not optimal, try again before giving up.

    Unless the warm result is deep in an infeasible range (λ* > :data:`RESTART_SCALE`)
    or the first solve was already cold: first warm from the walk's last optimal gait
    (``walk``, a :class:`_Walk`; λ* first, see :class:`SolveOptions`), then cold from
    the built-in guess (in a walk, only below a failed restart's λ*): in a walk λ*
    first; in a bisection, which places a range end, the cost first and, if that finds
    nothing, λ* first (:data:`COLD_RESTARTS`). The record's seconds and iterations
    count every attempt. Returns ``(point, sol)``.
    """
    from bipedopt.optimize.solve import SolveOptions

    point, sol = _solve_point(gait, speed, guess, knots, robot, source, solver)
    first, attempts = point, [point]
    if guess is not None and _wants_restart(point):
        tries = []
        if walk is not None and walk.optimal is not None and walk.optimal is not guess:
            tries.append(("retry", walk.optimal, SolveOptions(scale_first=True)))
        if walk is None or walk.cold_allowed(point):
            # never optimize_gait's fallback homotopy (up to 60 s); the cost-first restart
            # falls back to λ* only when the warm attempt did not give it
            restarts = {"cost": SolveOptions(homotopy=(),
                                             fallback=not math.isfinite(point.limit_scale)),
                        "scale": SolveOptions(homotopy=(), scale_first=True)}
            tries += [("restart", None, restarts[kind])
                      for kind in COLD_RESTARTS["walk" if walk is not None else "bisect"]]
        for src, start, options in tries:
            p2, s2 = _solve_point(gait, speed, start, knots, robot, src, solver, options)
            attempts.append(p2)
            if p2.status == "optimal" or (point.status == "failed" and p2.status == "infeasible"):
                point, sol = p2, s2
            if point.status == "optimal":
                break
        if point is first and tries:
            point.source += RESTART_TRIED if tries[-1][0] == "restart" else RETRY_TRIED
        point.seconds = sum(p.seconds for p in attempts)
        point.iterations = sum(p.iterations for p in attempts)
    store.append(point, sol)
    return point, sol


_CONTINUE = ("optimal", "infeasible")
"""Statuses whose solution warm-starts the next speed of a chain (an infeasible one
carries its gait at λ*, from which the next λ* is found quickly)."""


SEED_RETRY = "seed retry"
"""Source of the records of a failed chain seed solved again, warm from the first
speeds its walks solved."""


def _run_chain(gait, speeds, knots, robot, out, solver):
    """Work unit: the segment ``speeds``, cold at its middle, warm up and down from it.

    A seed whose cold solve failed is solved again at the end, warm from the optimal
    first speeds of its walks (flat-foot 0.25 m/s: the cold solve fails, 0.24 and 0.26
    are optimal).
    """
    store = _Store(out, gait)
    done = store.done()
    points = []
    mid = len(speeds) // 2
    order = [("seed", [speeds[mid]]), ("up", speeds[mid + 1:]), ("down", speeds[:mid][::-1])]
    seed_sol = None
    neighbours = []  # the optimal solutions of each walk's first speed
    for direction, run in order:
        last = seed_sol if direction != "seed" else None
        walk = _Walk(optimal=seed_sol if getattr(seed_sol, "status", "") == "optimal"
                     else None)
        for i, v in enumerate(run):
            key = round(float(v), 9)
            if key in done:
                point = done[key]
                sol = store.load_solution(float(v)) if point.status in _CONTINUE else None
                if sol is not None:
                    last = sol
            else:
                point, sol = _solve_with_restarts(gait, float(v), last, knots, robot,
                                                  direction, solver, store, walk)
                if point.status in _CONTINUE:
                    last = sol
            points.append(point)
            walk.update(point, sol)
            if direction == "seed":
                seed_sol = last
            elif i == 0 and point.status == "optimal" and sol is not None:
                neighbours.append(sol)
    v_seed = float(speeds[mid])
    if points[0].status == "failed" and round(v_seed, 9) not in store.sources(SEED_RETRY):
        seconds, iterations = 0.0, 0
        for start in neighbours:
            point, sol = _solve_point(gait, v_seed, start, knots, robot, SEED_RETRY, solver)
            seconds, iterations = seconds + point.seconds, iterations + point.iterations
            if point.status == "optimal" or start is neighbours[-1]:
                point.seconds, point.iterations = seconds, iterations
                points.append(point)
                store.append(point, sol)  # (a failed last try too: not redone on resuming)
                break
    return points


NO_GAIN, PASSED, BACK, BACK_NO_GAIN = (" (no gain)", " (failed, passed)", " (back)",
                                       " (back, no gain)")
"""Suffixes of polish records: not cheaper (the walk ends there); failed (not certified)
and passed: the next speed is solved warm from that failed gait, and if it is cheaper the
failed speed is solved again from it (:data:`BACK` if that is cheaper, else
:data:`BACK_NO_GAIN`). A certification failure can be local: in an earlier step-0.01
docs sweep the walk from heel-toe 0.69 m/s reached 0.74 at 733.1 (the chain: 813.3),
failed certification there (a tolerance since fixed) and stopped, leaving 0.74-0.78 m/s
on the costlier branch."""


def _run_polish(gait, start, speeds, costs, knots, robot, out, solver, round_=1):
    """Work unit: continue from ``start`` into the neighbouring chain while it pays.

    From the chain-phase solution at ``start``, solve ``speeds`` (walking away from
    ``start``) warm, one after the other, while that finds cheaper optimal gaits than
    the previous round did (``costs``: its cost per speed, NaN if not optimal). One
    failed speed is passed (see :data:`PASSED`); a second failure in a row, an
    infeasible or a costlier result ends the walk. Rows are marked ``"polish<round>
    <start>"`` (cheaper), ``"... (no gain)"`` or as :data:`PASSED` says; solutions are
    saved under a name of their own (``.polish<round>-<start>``), so that the units of a
    round never read each other's results (the same result on any executor); between
    rounds :func:`_adopt_polish` makes the best ones the speeds' solutions.
    """
    store = _Store(out, gait)
    source, tag = f"polish{round_} {start:.6f}", f".polish{round_}-{start:.6f}"
    done = store.sources(source)
    last = store.load_solution(start)
    points = []

    def cheaper(point, cost):
        return point.status == "optimal" and not point.cost >= cost - 1e-6 * abs(cost)

    passed = None  # (speed, cost) of a passed failure, solved again from the next gain
    for v, cost in zip(speeds, costs, strict=True):
        if last is None:
            break
        key = round(float(v), 9)
        if key in done:  # resumption: this unit solved v before (its last record)
            kind = done[key][len(source):]
            if kind not in ("", PASSED, BACK, BACK_NO_GAIN):
                break
            last = store.load_solution(float(v), tag)
            if kind == PASSED:
                passed = (float(v), cost)
            elif kind in (BACK, BACK_NO_GAIN):
                passed = None
            gained = kind == ""
        else:
            point, sol = _solve_point(gait, float(v), last, knots, robot, source, solver)
            gained = cheaper(point, cost)
            if not gained:
                if point.status != "failed" or passed is not None:
                    point.source = source + NO_GAIN
                    store.append(point, None, tag)
                    points.append(point)
                    break
                point.source += PASSED
                passed = (float(v), cost)
            store.append(point, sol, tag)
            points.append(point)
            last = sol
        if gained and passed is not None:
            back, sol = _solve_point(gait, passed[0], last, knots, robot, source, solver)
            ok = cheaper(back, passed[1])
            back.source += BACK if ok else BACK_NO_GAIN
            store.append(back, sol if ok else None, tag)
            points.append(back)
            passed = None
    return points


def _adopt_polish(store: _Store, points: list[SweepPoint]) -> None:
    """Where a polish unit found a speed's best gait, make it that speed's solution file."""
    import shutil

    for p in points:
        if p.source.startswith("polish") and p.status == "optimal" \
                and not p.source.endswith((NO_GAIN, BACK_NO_GAIN)):
            which, start = p.source.split()[:2]
            src = store.solution_path(p.speed, f".{which}-{start}")
            if src is not None and src.exists():
                shutil.copyfile(src, store.solution_path(p.speed))


POLISH_ROUNDS = 5
"""Polish rounds at most (a round crosses each chain boundary once each way; the first
also walks both ways from each restart's gait)."""


def _polish_units(g, points, chains, knots, robot, out, solver, round_):
    """The polish walks of a round, as work units.

    Across each chain boundary, both ways, and (in the first round) both ways from each
    optimal gait that a cold restart found inside a walk. A restart can land on another
    branch than the walk's: heel-toe 0.93 m/s, restarted cold at 1252.6 where the walk up
    had reached 0.92 at 1391.5 (λ* 0.999); warm from it, 0.92, 0.91 and 0.90 m/s cost
    1117.1, 1047.7 and 1003.2 instead of 1391.5, 1184.5 and 1104.0.
    """
    by_speed = {round(p.speed, 9): p for p in points}
    speeds = [float(v) for chain in chains for v in chain]
    index = {round(v, 9): i for i, v in enumerate(speeds)}

    def cost(v):
        p = by_speed.get(round(float(v), 9))
        return p.cost if p is not None and p.status == "optimal" else math.nan

    walks = [walk for lower, upper in zip(chains, chains[1:], strict=False)
             for walk in ((lower[-1], list(upper)), (upper[0], list(lower[::-1])))]
    if round_ == 1:
        for p in points:
            k = index.get(round(p.speed, 9))  # (None: a bisection's speed)
            if p.status == "optimal" and p.source == "restart" and k is not None:
                walks += [(speeds[k], speeds[k + 1:]), (speeds[k], speeds[:k][::-1])]
    units, seen = [], set()
    for start, run in walks:
        p = by_speed.get(round(float(start), 9))
        key = (round(float(start), 9), round(float(run[0]), 9) if run else None)
        if run and p is not None and p.status in _CONTINUE and key not in seen:
            seen.add(key)
            units.append((_run_polish, (g, float(start), [float(v) for v in run],
                                        [cost(v) for v in run], knots, robot, out,
                                        solver, round_)))
    return units


def _bisection_units(g, points, chains, finished, started, resolution, knots, robot, out,
                     solver) -> list:
    """Bisection units of the range ends found so far that ``started`` does not hold yet.

    Range ends are between an optimal and an infeasible speed; a "failed" speed (solver
    or certification failure) is a hole, not an end: it is skipped. ``points`` are the
    chains' records (and a polish's, not a bisection's), and an end counts once every
    chain holding a speed from one side to the other is ``finished`` (indices into
    ``chains``).
    """
    done = {round(float(v), 9) for i in finished for v in chains[i]}
    ordered = sorted((p for p in points if p.status != "failed"), key=lambda p: p.speed)
    units = []
    for a, b in zip(ordered, ordered[1:], strict=False):
        if (a.status == "optimal") == (b.status == "optimal") or (a.speed, b.speed) in started:
            continue
        between = [v for c in chains for v in c if a.speed - 1e-9 <= v <= b.speed + 1e-9]
        if all(round(float(v), 9) in done for v in between):
            started.add((a.speed, b.speed))
            units.append((_run_bisection, (g, a.speed, b.speed, a.status == "optimal",
                                           resolution, knots, robot, out, solver)))
    return units


def _run_bisection(gait, lo, hi, lo_ok, resolution, knots, robot, out, solver):
    """Work unit: bisect the boundary between ``lo`` and ``hi`` (``lo_ok``: lo feasible)."""
    store = _Store(out, gait)
    points = []
    good = store.load_solution(lo if lo_ok else hi)
    while hi - lo > resolution + 1e-12:
        mid = round(0.5 * (lo + hi), 9)
        point, sol = _solve_with_restarts(gait, mid, good, knots, robot, "bisect", solver,
                                          store)
        points.append(point)
        if (point.status == "optimal") == lo_ok:
            lo = mid
            if lo_ok:
                good = sol
        else:
            hi = mid
            if not lo_ok:
                good = sol
    return points


def _default_solver():
    return solve_gait


def solve_gait(v, gait, *, initial_guess=None, options=None, **kwargs):
    """The sweep's default solver: :func:`bipedopt.optimize_gait`, warm starts lifted.

    A warm start (``initial_guess`` given) is solved on the lifted dynamics.
    ``ProblemOptions(lift_dynamics=True)`` is the same NLP with each sample's torques,
    single-support wrench and the impacts as variables: an exact Hessian ~3x cheaper
    (0.4 M instead of 1.2 M instructions, heel-toe). From a neighbour's optimum it
    converges as well (the step-0.01 benchmark sweep: every status and range end the
    same, every cost within 0.1 %, 0.2 % lower at heel-toe 0.36-0.37 m/s; 212-222 s and
    411-416 core-s of solves instead of 244 s and 459 the same day); from the built-in
    guess it is less reliable (heel-toe 0.5 m/s: an optimum 16 % costlier), so cold
    solves keep the default transcription.
    Multipliers are carried between the two by row labels (the lifted rows start at 0).
    """
    from bipedopt.optimize.solve import SolveOptions, optimize_gait

    if initial_guess is not None:
        options = options or SolveOptions()
        options = replace(options, problem=replace(options.problem, lift_dynamics=True))
    kw = {} if options is None else {"options": options}
    return optimize_gait(v, gait, initial_guess=initial_guess, **kw, **kwargs)


class _Progress:
    def __init__(self, total: int, enabled: bool, gait: str):
        self.total, self.enabled, self.gait = total, enabled, gait
        self.start = time.perf_counter()

    def show(self, points: list[SweepPoint]) -> None:
        if not self.enabled:
            return
        n = len(points)
        feasible = sum(p.status == "optimal" for p in points)
        elapsed = time.perf_counter() - self.start
        eta = elapsed / n * max(self.total - n, 0) if n else math.nan
        print(f"\r{self.gait}: {n}/{self.total} points, {feasible} feasible, "
              f"{elapsed:.0f} s elapsed, ETA {eta:.0f} s   ", end="", file=sys.stderr,
              flush=True)


def sweep_speeds(gait: str, speeds=None, *, robot=None, knots=None, resolution: float = 0.005,
                 executor: Executor | None = None, out=None, progress: bool = True,
                 chain_length: int = 30, jobs: int | None = None, solver=None,
                 polish: bool = False) -> SweepResult:
    """Solve ``gait`` over ``speeds`` and find its feasible ranges (paper Fig. 8).

    Args:
        gait: catalog name or alias.
        speeds: speeds [m/s] (default 0.10 to 1.20 step 0.05); sorted, duplicates dropped.
        robot: a :class:`bipedopt.Biped` (default: the Hydroid). It must be picklable
            for a process executor (the Hydroid is rebuilt in each worker when None).
        knots: knot counts (default: the paper's).
        resolution: bisection of each range end stops at this width [m/s]; None or
            0 disables the bisection.
        executor: any ``concurrent.futures.Executor`` (e.g. a ``ProcessPoolExecutor``
            or ``dask.distributed.Client(...).get_executor()``); default: run here, or
            a local ``ProcessPoolExecutor`` with ``jobs`` workers when ``jobs > 1``.
        out: CSV file: every finished point is appended as it finishes; a re-run
            with the same file skips them (resumption).
        progress: print a progress line on stderr.
        chain_length: speeds per continuation chain (work unit). Each chain starts
            cold once (10-40 s) and then warm (1-2 s per speed): the default gives
            0.10-1.20 m/s at step 0.01 four chains per gait. Fewer, longer chains are
            faster but explore fewer local optima (the problem is multi-modal: one chain
            per gait put heel-toe 0.31-0.77 m/s on a branch 15-20 % costlier).
        jobs: number of local worker processes when no executor is given.
        solver: the single-speed solver (default :func:`solve_gait`:
            :func:`bipedopt.optimize_gait`, warm starts on the lifted dynamics; tests
            inject a cheap one), called as ``solver(v, gait, robot=, knots=,
            initial_guess=)``; restarts also pass ``options=`` (a
            :class:`~bipedopt.optimize.solve.SolveOptions` without the fallback homotopy).
        polish: after the chains, continue across every chain boundary, and from every
            optimal gait a cold restart found inside a walk, both ways while that finds
            cheaper optimal gaits (chains are seeded independently, a restart may land on
            another branch, and continuation follows one local branch); each speed keeps
            its best record.

    Returns:
        The :class:`SweepResult`; on Ctrl-C the finished points are kept (in ``out``)
        and the result lists the ``missing`` speeds.

    Raises:
        ParameterError: empty or non-positive speeds, bad resolution.
        ChoiceError: unknown gait.
    """
    g = get_gait(gait).name
    if speeds is None:
        speeds = np.round(np.arange(0.10, 1.20 + 1e-9, 0.05), 6)
    speeds = np.asarray(speeds, dtype=float).ravel()
    if speeds.size == 0:
        raise ParameterError("speeds", [], "a non-empty list of speeds [m/s]")
    if not np.all(np.isfinite(speeds)) or np.any(speeds <= 0):
        bad = speeds[~np.isfinite(speeds) | (speeds <= 0)]
        raise ParameterError("speeds", bad.tolist(), "finite speeds > 0 [m/s]")
    if resolution is not None and (not math.isfinite(resolution) or resolution < 0):
        raise ParameterError("resolution", resolution, "a width >= 0 [m/s]")
    speeds = np.unique(np.round(speeds, 9))
    solver = solver or _default_solver()
    tmp = None
    if out is None:  # a private store: bisections warm-start from the saved solutions
        import tempfile

        tmp = tempfile.TemporaryDirectory(prefix="bipedopt-sweep-")
        out = Path(tmp.name) / "sweep.csv"
    own = None
    if executor is None and jobs and jobs > 1:
        executor = own = _local_pool(jobs)
    chains = [list(speeds[i:i + chain_length]) for i in range(0, len(speeds), chain_length)]
    bar = _Progress(len(speeds), progress, g)
    points: list[SweepPoint] = []
    store = _Store(out, g)

    def tick():
        bar.show(_unique(points + list(store.done().values())))

    started: set = set()  # the range ends whose bisection was submitted
    chain_points: list[SweepPoint] = []  # the chains' records (not the bisections')
    finished: set[int] = set()  # the chains done
    taken = 0  # the points already sorted into chain_points

    def bisections(records, done) -> list:
        return _bisection_units(g, records, chains, done, started, resolution, knots,
                                robot, out, solver)

    def follow(i):
        # (called after each unit, once its points are in ``points``)
        nonlocal taken
        new, taken = points[taken:], len(points)
        if i < len(chains):
            finished.add(i)
            chain_points.extend(new)
        # without polish the chains' records are final: a range end is bisected as soon
        # as the chains around it have finished, while the others still run
        return bisections(chain_points, finished) if resolution and not polish else []

    try:
        units = [(_run_chain, (g, c, knots, robot, out, solver)) for c in chains]
        for batch in _run_units(executor, units, tick if progress else None, follow=follow):
            points.extend(batch)
            bar.show(points)
        for round_ in range(1, POLISH_ROUNDS + 1) if polish else ():
            units = _polish_units(g, _unique(points), chains, knots, robot, out, solver, round_)
            for batch in _run_units(executor, units, tick if progress else None):
                points = _unique(points + batch)
                bar.show(points)
            points = _unique(points + list(store.done().values()))
            _adopt_polish(store, points)
            gains = [src for src in store.sources(f"polish{round_} ").values()
                     if not src.endswith((NO_GAIN, PASSED, BACK_NO_GAIN))]
            if not gains:
                break
        points = _unique(points)
        if resolution:  # the range ends not bisected yet (all of them after a polish)
            units = bisections(points if polish else chain_points, set(range(len(chains))))
            for batch in _run_units(executor, units, tick if progress else None):
                points.extend(batch)
                bar.show(points)
    except KeyboardInterrupt:
        done = _Store(out, g).done()
        points = _unique(points + list(done.values()))
        solved = set(done) | {round(p.speed, 9) for p in points}
        missing = [float(v) for v in speeds if round(float(v), 9) not in solved]
        print(f"\ninterrupted: {len(missing)} speeds missing: {missing}", file=sys.stderr)
        result = SweepResult(g, _knots_dict(knots), points, missing)
        return result
    finally:
        if own is not None:
            own.shutdown(cancel_futures=True)
        if tmp is not None:
            tmp.cleanup()
        if progress:
            print(file=sys.stderr)
    return SweepResult(g, _knots_dict(knots), points)


def sweep_gaits(gaits, speeds=None, *, jobs: int | None = None, **kwargs) -> list[SweepResult]:
    """:func:`sweep_speeds` for several gaits; with ``jobs > 1`` they share one pool.

    Each gait's sweep runs in a thread that submits its work units to one local
    ``ProcessPoolExecutor`` of ``jobs`` workers, so that no worker idles while one gait
    finishes; the points equal those of sequential sweeps. ``kwargs`` go to
    :func:`sweep_speeds` (not ``executor``: pass one to :func:`sweep_speeds` per gait).

    Returns:
        One :class:`SweepResult` per gait, in the order of ``gaits``.
    """
    gaits = list(gaits)
    if not (jobs and jobs > 1 and len(gaits) > 1):
        return [sweep_speeds(gait, speeds, jobs=jobs, **kwargs) for gait in gaits]
    from concurrent.futures import ThreadPoolExecutor

    with _local_pool(jobs) as pool, ThreadPoolExecutor(max_workers=len(gaits)) as threads:
        futures = [threads.submit(sweep_speeds, gait, speeds, executor=pool, **kwargs)
                   for gait in gaits]
        return [f.result() for f in futures]


def _rank(p: SweepPoint) -> tuple[int, float]:
    """Preference among records of one speed (smaller first).

    Optimal (lower cost first), then infeasible (lower λ* first), then failed.
    """
    if p.status == "optimal":
        return 0, p.cost
    if p.status == "infeasible":
        return 1, p.limit_scale if math.isfinite(p.limit_scale) else math.inf
    return 2, 0.0


def _unique(points: list[SweepPoint]) -> list[SweepPoint]:
    """One record per speed: the best (see :func:`_rank`; the earlier one on a tie)."""
    by_speed: dict[float, SweepPoint] = {}
    for p in points:
        key = round(p.speed, 9)
        if key not in by_speed or _rank(p) < _rank(by_speed[key]):
            by_speed[key] = p
    return list(by_speed.values())


def _knots_dict(knots):
    if knots is None:
        return None
    if isinstance(knots, dict):
        return dict(knots)
    ss, ds = (knots.ss, knots.ds) if hasattr(knots, "ss") else knots
    return {"ss": int(ss), "ds": int(ds)}


class _PriorityPool(Executor):
    """An executor that feeds ``pool`` at most ``slots`` units at a time, by priority.

    ``priority(fn)``: smaller runs first. A bisection (priority 0) becomes ready only
    when the chains around its range end have finished, and it is on the path to the
    sweep's result; queued behind every chain submitted at the start
    (``ProcessPoolExecutor`` runs its queue in order), the last range end of the
    step-0.01 benchmark sweep started when the last chain did and ran alone for 15 s.
    Ties go by each gait's own submission count (a unit's first argument is its gait),
    then by submission order: the gaits of :func:`sweep_gaits`, whose threads submit
    their chains at the same time, take turns (one gait's thread used to queue all its
    chains before the other's second, and that gait's range end waited for them). The
    futures are this executor's own (``pool`` sees a unit only when a slot is free), so
    that a pending unit can still be overtaken or cancelled.
    """

    def __init__(self, pool: Executor, slots: int, priority):
        self.pool, self.slots, self.priority = pool, max(1, int(slots)), priority
        self._heap: list = []
        self._lock, self._running, self._count = threading.Lock(), 0, 0
        self._turns: dict = {}  # units submitted per gait (the unit's first argument)

    def submit(self, fn, /, *args, **kwargs) -> Future:
        fut: Future = Future()
        group = args[0] if args and isinstance(args[0], str) else None
        with self._lock:
            turn = self._turns[group] = self._turns.get(group, -1) + 1
            heapq.heappush(self._heap, (self.priority(fn), turn, self._count, fut, fn, args,
                                        kwargs))
            self._count += 1
        self._dispatch()
        return fut

    def _dispatch(self) -> None:
        while True:
            with self._lock:
                if self._running >= self.slots or not self._heap:
                    return
                *_, fut, fn, args, kwargs = heapq.heappop(self._heap)
                if not fut.set_running_or_notify_cancel():
                    continue  # (cancelled while it waited)
                self._running += 1
            try:
                inner = self.pool.submit(fn, *args, **kwargs)
            except BaseException as err:  # (e.g. a broken or shut-down pool)
                self._finished(fut, None, err)
                continue
            inner.add_done_callback(lambda f, fut=fut: self._finished(fut, f))

    def _finished(self, fut: Future, inner: Future | None, err: BaseException | None = None):
        with self._lock:
            self._running -= 1
        if inner is not None:
            err = inner.exception() if not inner.cancelled() else CancelledError()
        if err is None:
            fut.set_result(inner.result())
        else:
            fut.set_exception(err)
        self._dispatch()

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        if cancel_futures:
            with self._lock:
                pending, self._heap = self._heap, []
            for item in pending:
                item[-4].cancel()
        self.pool.shutdown(wait=wait, cancel_futures=cancel_futures)


def _unit_priority(fn) -> int:
    """Bisections before chains and polish walks (see :class:`_PriorityPool`)."""
    return 0 if getattr(fn, "__name__", "") == "_run_bisection" else 1


def _local_pool(jobs: int) -> _PriorityPool:
    return _PriorityPool(ProcessPoolExecutor(max_workers=jobs), jobs, _unit_priority)


def _run_units(executor: Executor | None, units, tick=None, every: float = 2.0, follow=None):
    """Run work units here or on ``executor``; yield each unit's points as it finishes.

    ``tick()`` is called every ``every`` seconds while units run on the executor (the
    progress line counts the points already appended to the store). ``follow(i)``, called
    after the caller has taken the points of unit ``i`` (units numbered in submission
    order), returns further units to run (none by default).
    """
    units = list(units)
    if executor is None:
        i = 0
        while i < len(units):
            fn, args = units[i]
            yield fn(*args)
            units += follow(i) if follow is not None else []
            i += 1
        return
    from concurrent.futures import FIRST_COMPLETED, wait

    futures: dict[Future, int] = {executor.submit(fn, *args): i
                                  for i, (fn, args) in enumerate(units)}
    try:
        pending = set(futures)
        while pending:
            done, pending = wait(pending, timeout=every, return_when=FIRST_COMPLETED)
            for fut in done:
                yield fut.result()
                for fn, args in follow(futures[fut]) if follow is not None else []:
                    new = executor.submit(fn, *args)
                    futures[new] = len(futures)
                    pending.add(new)
            if not done and tick is not None:
                tick()
    except KeyboardInterrupt:
        for fut in futures:
            fut.cancel()
        raise
    except BrokenExecutor as err:
        for fut in futures:
            fut.cancel()
        raise SweepWorkerError(str(err)) from err
