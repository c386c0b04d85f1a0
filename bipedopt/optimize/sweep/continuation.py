"""The sweep's strategy: continuation chains, restarts, relaxation and bisection of range ends.

:func:`sweep_speeds` cuts the speed list into chains (:func:`_run_chain`: the middle
speed cold from the built-in starts, then warm up and down from it, restarting a speed
that fails from its neighbour), relaxes the records to a fixed point by solving every
speed again from its optimal neighbours (:mod:`~bipedopt.optimize.sweep.relax`) and
bisects every boundary between a feasible and an infeasible speed
(:func:`_run_bisection`); then relaxes again with the bisected speeds among the others
and bisects the boundaries that moved, until neither changes anything
(:meth:`_Sweep.relax_with_bisections`). Each of these is a
work unit, a module-level function that a process pool pickles by reference; the units
depend on the speed list only, so the result is the same on any executor.
"""

from __future__ import annotations

import math
import numbers
import sys
import tempfile
import time
from concurrent.futures import Executor, ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from bipedopt.exceptions import ParameterError
from bipedopt.gait.catalog import get_gait
from bipedopt.optimize.solve import SolveOptions, check_speed
from bipedopt.optimize.starts import builtin_starts
from bipedopt.optimize.sweep.executor import _local_pool, _run_units
from bipedopt.optimize.sweep.relax import ANCHORS, relax_to_fixed_point
from bipedopt.optimize.sweep.result import (
    Origin,
    SweepPoint,
    SweepResult,
    _knots_dict,
    _solve_point,
    _unique,
)
from bipedopt.optimize.sweep.store import _Store

# -- one speed ------------------------------------------------------------------------------


CHAIN_LENGTH = 30
"""Speeds per continuation chain by default. Each chain is seeded cold at its middle
speed and walks warm up and down from it; the NLP is multi-modal, and a long walk
carries its seed's branch, and the branches it switches to on the way, across many
speeds, for relaxation to spread further. At step 0.01 m/s from 0.10 the seeds fall at
0.25, 0.55, 0.85 and 1.15 m/s."""

SEED_STARTS = 16
"""Built-in starts a chain's seed is solved from by default (the best is kept). A chain
carries its seed's branch across its speeds, and relaxation spreads only the branches
some solve reached; the cheapest branch at a speed is reached from a few of the sixteen
starts only, so a seed from one start can leave a whole chain, and after relaxation the
sweep, on a costlier branch. The seeds are few (one per chain), so sixteen starts each
cost the sweep little."""

RESTART_SCALE = 1.1
"""A warm-started speed found infeasible with λ* <= this (or failed) is restarted from
the built-in guess before it is declared infeasible; beyond it (λ* well above 1, deep
in an infeasible range) the continuation's answer stands."""


def _wants_restart(point: SweepPoint) -> bool:
    """A warm result that is not optimal and not deep in an infeasible range."""
    near = point.status == "failed" or not point.limit_scale > RESTART_SCALE
    return point.status != "optimal" and near


RESTART_GAIN = 0.03
"""After a failed cold restart, a walk restarts cold again only at a speed whose warm λ*
is lower by more than this (about the spread of λ* between solves of one speed from
different starts)."""


@dataclass
class _Walk:
    """State of one continuation direction of a chain, for its restarts.

    ``optimal``: the walk's last optimal solution (a second warm start when the
    neighbour's fails); ``failed_below``: the smallest λ* of an infeasible speed since
    then whose cold restart found nothing -- an infeasible speed whose λ* is not lower
    by :data:`RESTART_GAIN` is not restarted cold (a failed one always is). Near a range
    end λ* changes little from one speed to the next, whether it rises away from the end
    or falls toward it, so a speed no closer to feasible than one whose cold restart
    found nothing is not worth a cold solve (the cost of several warm ones). Rebuilt
    from the stored records on resumption.
    """

    optimal: object = None
    failed_below: float = math.inf

    def cold_allowed(self, point: SweepPoint) -> bool:
        """Whether ``point``, a warm result that wants a restart, may be restarted cold."""
        # a failed solve's λ* says nothing about how far from feasible the speed is
        # (λ* <= 1 there means feasible): a failed speed is always restarted
        return point.status == "failed" or not point.limit_scale >= \
            self.failed_below - RESTART_GAIN

    def update(self, point: SweepPoint, sol) -> None:
        """Take the walk's next record (and its solution).

        ``failed_below`` takes the λ* of an infeasible warm record (the continuation's
        own, :attr:`Origin.WARM`) whose cold restart found nothing better.
        """
        if point.status == "optimal":
            self.optimal, self.failed_below = sol, math.inf
        elif point.status == "infeasible" and point.origin is Origin.WARM and point.restarts:
            self.failed_below = min(self.failed_below, point.limit_scale)


COLD_RESTARTS = {"walk": ("scale",), "bisect": ("cost", "scale")}
"""The cold restarts from the built-in guess, in order: ``"scale"`` solves λ* first
(the cost only if λ* <= 1), ``"cost"`` the cost at the printed limits. Neither finds
every feasible speed the other does, and at infeasible speeds they cost about the same.
A walk's restart asks whether a speed its warm attempt found infeasible is feasible from
another start -- λ* answers that; a bisection places a range end and tries both."""


def _solve_with_restarts(gait, speed, guess, knots, robot, origin, solver, store, walk=None,
                         starts: int = 1):
    """Solve warm from ``guess``; if that is not optimal, try again before giving up.

    Unless the warm result is deep in an infeasible range (λ* > :data:`RESTART_SCALE`)
    or the first solve was already cold: first warm from the walk's last optimal gait
    (``walk``, a :class:`_Walk`; λ* first, see :class:`SolveOptions`), then cold from
    the built-in guess (in a walk, only below a failed restart's λ*): in a walk λ*
    first; in a bisection, which places a range end, the cost first and, if that finds
    nothing, λ* first (:data:`COLD_RESTARTS`). The record's seconds and iterations
    count every attempt; it is appended to ``store``. ``starts``: of a cold first solve,
    the built-in starts it is the best of (:func:`_solve_point`). Returns ``(point,
    sol)``: the stored ones when another unit recorded the speed first
    (:meth:`_Store.finished`).
    """
    with store.claim(speed):
        stored = store.finished(speed, origin)
        if stored is not None:
            return stored
        point, sol = _solve_point(gait, speed, guess, knots, robot, origin, solver,
                                  starts=1 if guess is not None else starts)
        if guess is not None and _wants_restart(point):
            tries = _restart_tries(point, guess, walk)
            point, sol = _try_again(gait, speed, point, sol, tries, knots, robot, solver)
        store.append(point, sol)
    return point, sol


def _restart_tries(point: SweepPoint, guess, walk: _Walk | None) -> list[tuple]:
    """The attempts after the warm ``point``, in order: ``(origin, start, options)``."""
    tries = []
    if walk is not None and walk.optimal is not None and walk.optimal is not guess:
        tries.append((Origin.RETRY, walk.optimal, SolveOptions(scale_first=True)))
    if walk is None or walk.cold_allowed(point):
        # never optimize_gait's fallback homotopy (the costliest path of a solve); the
        # cost-first restart falls back to λ* only when the warm attempt did not give it
        restarts = {"cost": SolveOptions(homotopy=(),
                                         fallback=not math.isfinite(point.limit_scale)),
                    "scale": SolveOptions(homotopy=(), scale_first=True)}
        tries += [(Origin.RESTART, None, restarts[kind])
                  for kind in COLD_RESTARTS["walk" if walk is not None else "bisect"]]
    return tries


def _try_again(gait, speed, point, sol, tries, knots, robot, solver):
    """Run ``tries`` after the warm ``(point, sol)`` until one is optimal.

    A try replaces the record if it is optimal, or infeasible where the warm solve
    failed. The kept record counts every attempt (its effort, how many, how many cold)
    and names the warm start's gait as its start (the neighbour the speed was tried from).
    """
    first, attempts = point, [point]
    for origin, start, options in tries:
        p2, s2 = _solve_point(gait, speed, start, knots, robot, origin, solver, options)
        attempts.append(p2)
        if p2.status == "optimal" or (point.status == "failed" and p2.status == "infeasible"):
            point, sol = p2, s2
        if point.status == "optimal":
            break
    point = replace(point, start=first.start, start_cost=first.start_cost,
                    attempts=len(attempts),
                    restarts=sum(p.origin is Origin.RESTART for p in attempts),
                    seconds=sum(p.seconds for p in attempts),
                    iterations=sum(p.iterations for p in attempts))
    return point, sol


# -- chains ---------------------------------------------------------------------------------

_CONTINUE = ("optimal", "infeasible")
"""Statuses whose solution warm-starts the next speed of a chain (an infeasible one
carries its gait at λ*, from which the next λ* is found quickly)."""


def _run_chain(gait, speeds, knots, robot, out, solver, seed_starts=1):
    """Work unit: the segment ``speeds``, cold at its middle, warm up and down from it.

    The seed is the best of the first ``seed_starts`` built-in starts
    (:data:`SEED_STARTS`). A seed whose cold solve failed is solved again at the end,
    warm from the optimal first speeds of its walks: a cold solve can fail where its
    neighbours' warm solves succeed.
    """
    chain = _Chain(gait, knots, robot, out, solver)
    mid = len(speeds) // 2
    points, _, seed_sol = chain.walk([speeds[mid]], Origin.SEED, None, starts=seed_starts)
    neighbours = []  # the optimal solutions of each walk's first speed
    for run in (speeds[mid + 1:], speeds[:mid][::-1]):
        walked, sols, _ = chain.walk(run, Origin.WARM, seed_sol)
        points += walked
        if walked and walked[0].status == "optimal" and sols[0] is not None:
            neighbours.append(sols[0])
    if points[0].status == "failed":
        points += chain.retry_seed(float(speeds[mid]), neighbours)
    return points


class _Chain:
    """The solves of one chain: its store, the records already there, the solver's inputs."""

    def __init__(self, gait, knots, robot, out, solver):
        self.gait, self.knots, self.robot, self.solver = gait, knots, robot, solver
        self.store = _Store(out, gait)
        self.done = self.store.done()

    def walk(self, run, origin: Origin, start, starts: int = 1
             ) -> tuple[list[SweepPoint], list, object]:
        """Solve the speeds ``run`` in order, the first warm from ``start``.

        A cold solve (``start`` None) is the best of ``starts`` built-in starts. Returns the
        records, their solutions (None where none continues) and the solution the walk
        ends on (its last that continues, see :data:`_CONTINUE`).
        """
        state = _Walk(optimal=start if getattr(start, "status", "") == "optimal" else None)
        last, points, sols = start, [], []
        for v in run:
            point, sol, last = self.step(float(v), last, origin, state, starts)
            points.append(point)
            sols.append(sol)
        return points, sols, last

    def step(self, v: float, last, origin: Origin, walk: _Walk, starts: int = 1) -> tuple:
        """One speed of a walk: its stored record if there is one, else solved from ``last``.

        ``last`` None: cold, the best of ``starts`` built-in starts. Returns ``(point, sol,
        last)``, ``last`` the solution the next speed starts from.
        """
        if round(v, 9) in self.done:
            point = self.done[round(v, 9)]
            sol = self.store.load_solution(v) if point.status in _CONTINUE else None
            if sol is not None:
                last = sol
        else:
            origin = origin if last is not None else Origin.SEED  # (after a failed seed)
            point, sol = _solve_with_restarts(self.gait, v, last, self.knots, self.robot,
                                              origin, self.solver, self.store, walk, starts)
            if point.status in _CONTINUE:
                last = sol
        walk.update(point, sol)
        return point, sol, last

    def retry_seed(self, v_seed: float, neighbours: list) -> list[SweepPoint]:
        """The failed seed solved warm from each of ``neighbours`` until one is optimal.

        The kept record (the optimal one, else the last try's) counts every try; none
        when the seed was retried before (resumption).
        """
        if any(p.origin is Origin.SEED_RETRY and round(p.speed, 9) == round(v_seed, 9)
               for p in self.store.records()):
            return []
        seconds, iterations = 0.0, 0
        for k, start in enumerate(neighbours, 1):
            point, sol = _solve_point(self.gait, v_seed, start, self.knots, self.robot,
                                      Origin.SEED_RETRY, self.solver)
            seconds, iterations = seconds + point.seconds, iterations + point.iterations
            if point.status == "optimal" or start is neighbours[-1]:
                point.seconds, point.iterations, point.attempts = seconds, iterations, k
                self.store.append(point, sol)  # (a failed last try too: not redone on resuming)
                return [point]
        return []


# -- bisection ------------------------------------------------------------------------------


def _bisection_units(g, points, chains, finished, started, resolution, knots, robot, out,
                     solver) -> list:
    """Bisection units of the range ends found so far that ``started`` does not hold yet.

    Range ends are between an optimal and an infeasible speed; a "failed" speed (solver
    or certification failure) is a hole, not an end: it is skipped. ``points`` are the
    chains' records (relaxed, or not, never a bisection's), and an end counts once every
    chain holding a speed from one side to the other is ``finished`` (indices into
    ``chains``). The ends returned are added to ``started``.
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
        point, sol = _solve_with_restarts(gait, mid, good, knots, robot, Origin.BISECTION, solver,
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


MAX_BISECTION_PASSES = 5
"""Passes of relaxation and bisection after the first bisection at most
(:meth:`_Sweep.relax_with_bisections`); a sweep that still changes after them is reported
as not at its fixed point."""


# -- the solver -----------------------------------------------------------------------------


def _default_solver():
    """The solver of a sweep given none (:func:`solve_gait`; tests replace this)."""
    return solve_gait


def solve_gait(v, gait, *, initial_guess=None, options=None, starts=1, **kwargs):
    """The sweep's default solver: :func:`bipedopt.optimize_gait`, warm starts lifted.

    ``starts`` > 1 (a cold solve): ``optimize_gait(starts=starts, atlas=False)``, the
    best of that many built-in starts (a sweep builds an atlas, it never starts from one).

    A warm start (``initial_guess`` given) is solved on the lifted dynamics.
    ``ProblemOptions(lift_dynamics=True)`` is the same NLP with each sample's torques,
    single-support wrench and the impacts as variables, whose exact Hessian is about
    three times cheaper to evaluate. From a neighbour's optimum it reaches the same
    statuses and range ends as the default transcription; from the built-in guess it is
    less reliable (it can end on a costlier local optimum), so cold solves keep the
    default transcription. Multipliers are carried between the two by row labels (the
    lifted rows start at 0).
    """
    from bipedopt.optimize.solve import solve_from
    from bipedopt.optimize.strategy import optimize_gait

    if starts != 1:
        if initial_guess is not None:
            raise ParameterError("starts", starts, "1 with an initial_guess (a warm solve "
                                 "has one start)")
        return optimize_gait(v, gait, starts=starts, atlas=False, options=options, **kwargs)
    if initial_guess is not None:
        options = options or SolveOptions()
        options = replace(options, problem=replace(options.problem, lift_dynamics=True))
    kw = {} if options is None else {"options": options}
    return solve_from(v, gait, initial_guess=initial_guess, **kw, **kwargs)


# -- the sweep ------------------------------------------------------------------------------


class _Progress:
    """The progress line on stderr: speeds done, feasible, the stage, elapsed, time left.

    It counts the speeds of the list (``speeds``), which the sweep solves whatever
    happens, out of their number; the speeds bisection adds between them are counted
    apart, as their number is known only when the range ends are.
    """

    def __init__(self, speeds, enabled: bool, gait: str):
        self.grid = {round(float(v), 9) for v in speeds}
        self.total, self.enabled, self.gait = len(self.grid), enabled, gait
        self.start = time.perf_counter()
        self.stage = ""  # e.g. "relaxation round 2" (the chains: none)

    def show(self, points: list[SweepPoint]) -> None:
        """Redraw the line for ``points`` (nothing if disabled)."""
        if not self.enabled:
            return
        on_grid = [p for p in points if round(p.speed, 9) in self.grid]
        n, extra = len(on_grid), len(points) - len(on_grid)
        feasible = sum(p.status == "optimal" for p in points)
        elapsed = time.perf_counter() - self.start
        # (the time left, from the time per speed so far: none before the first)
        eta = f", ETA {elapsed / n * max(self.total - n, 0):.0f} s" if n else ""
        stage = f", {self.stage}" if self.stage else ""
        bisected = f" (+{extra} bisection)" if extra else ""
        print(f"\r{self.gait}: {n}/{self.total} speeds{bisected}, {feasible} feasible{stage}, "
              f"{elapsed:.0f} s elapsed{eta}   ", end="", file=sys.stderr, flush=True)


@dataclass
class _Sweep:
    """One gait's sweep: the chains, the records so far, the range ends being bisected.

    The stages (:meth:`run`): the chains, the relaxation (with ``relax``), then the
    bisection of every range end not bisected yet. ``points`` holds every record the
    units returned; ``chain_points`` the chains' (without relaxation, the records the
    range ends are found in while the chains run).
    """

    gait: str
    chains: list[list[float]]
    resolution: float | None
    relax: bool
    executor: Executor | None
    bar: _Progress
    knots: object
    robot: object
    out: Path
    solver: object
    store: _Store = field(init=False)
    points: list[SweepPoint] = field(default_factory=list)
    chain_points: list[SweepPoint] = field(default_factory=list)
    started: set = field(default_factory=set)  # the range ends whose bisection was submitted
    finished: set[int] = field(default_factory=set)  # the chains done
    taken: int = 0  # the points already sorted into chain_points
    anchors: float | None = None  # the grid of the relaxation's anchors [m/s]
    seed_starts: int = 1  # the built-in starts each chain's seed is the best of
    rounds: int | None = None  # the relaxation rounds run
    fixed_point: bool | None = None  # whether the relaxation ended at its fixed point

    def __post_init__(self):
        self.store = _Store(self.out, self.gait)

    def run(self) -> SweepResult:
        """Every stage in turn; the result.

        The chains, the relaxation, the bisection, then relaxation and bisection over every
        solved speed until neither changes anything (:meth:`relax_with_bisections`).
        """
        self.run_chains()
        if self.relax:
            self.run_relaxation(self.grid())
        self.points = _unique(self.points)
        if self.resolution:  # the range ends not bisected yet (all of them after relaxing)
            self.bisect_remaining_ends()
            if self.relax:
                self.relax_with_bisections()
        return SweepResult(self.gait, _knots_dict(self.knots), self.points,
                           relaxation_rounds=self.rounds, relaxed_to_fixed_point=self.fixed_point)

    def run_chains(self) -> None:
        """Every chain; meanwhile the range ends whose chains are done (:meth:`follow`)."""
        units = [(_run_chain, (self.gait, c, self.knots, self.robot, self.out, self.solver,
                               self.seed_starts))
                 for c in self.chains]
        for batch in _run_units(self.executor, units, self._tick(), follow=self.follow):
            self.points.extend(batch)
            self.bar.show(self.points)

    def follow(self, i: int) -> list:
        """The units to run once unit ``i``'s points are in ``points``.

        Without relaxation the chains' records are final: a range end is bisected as soon
        as the chains around it have finished, while the others still run.
        """
        new, self.taken = self.points[self.taken:], len(self.points)
        if i < len(self.chains):
            self.finished.add(i)
            self.chain_points.extend(new)
        if self.resolution and not self.relax:
            return self.bisections(self.chain_points, self.finished)
        return []

    def grid(self) -> list[float]:
        """The speeds of the list, in order."""
        return [float(v) for chain in self.chains for v in chain]

    def run_relaxation(self, grid: list[float]) -> None:
        """Relax the records of ``grid`` to their fixed point (:func:`relax_to_fixed_point`).

        Its rounds are numbered after those run already.
        """
        args = (self.knots, self.robot, self.out, self.solver)
        best, self.rounds, fixed = relax_to_fixed_point(self.store, grid, args,
                                                        self.run_relax_round,
                                                        first_round=(self.rounds or 0) + 1,
                                                        anchors=self.anchors)
        self.fixed_point = fixed
        self.points = _unique(self.points + best)
        self.bar.stage = f"relaxed in {self.rounds} round{'' if self.rounds == 1 else 's'}" + \
            ("" if self.fixed_point else " (no fixed point)")
        self.bar.show(self.points)

    def run_relax_round(self, units: list, round_: int) -> None:
        """Run one relaxation round's walks, the progress line naming the round."""
        self.bar.stage = f"relaxation round {round_}"
        for _ in _run_units(self.executor, units, self._tick()):
            self.show_progress()

    def bisect_remaining_ends(self) -> None:
        """Bisect the range ends not bisected while the chains ran (on relaxed records)."""
        records = self.points if self.relax else self.chain_points
        units = self.bisections(records, set(range(len(self.chains))))
        for batch in _run_units(self.executor, units, self._tick()):
            self.points.extend(batch)
            self.bar.show(self.points)

    def relax_with_bisections(self) -> None:
        """Relax and bisect again, the bisected speeds among the grid, until nothing changes.

        A bisection's cold restart can land on a cheaper branch than the relaxed grid
        holds next to it (or make a speed optimal that its grid neighbour is not), and a
        relaxed speed beside a range end can move the end. So the fixed point is taken
        over every speed solved: the relaxation goes on (:meth:`run_relaxation`) with the
        bisected speeds as neighbours of the grid's, then the range ends between the
        relaxed records that no bisection has taken yet are bisected, in turn, until a
        pass adds no relaxation round and no bisected speed (at most
        :data:`MAX_BISECTION_PASSES` passes).
        """
        for _ in range(MAX_BISECTION_PASSES):
            self.points = _unique(self.points)
            solved_speeds = {round(p.speed, 9) for p in self.points}
            grid = sorted(solved_speeds | {round(v, 9) for v in self.grid()})
            rounds, solved = self.rounds, len(self.points)
            self.run_relaxation(grid)
            self.bisect_remaining_ends()
            self.points = _unique(self.points)
            if self.rounds == rounds and len(self.points) == solved:
                return
        self.fixed_point = False  # (the last pass changed something: not a fixed point)

    def bisections(self, records: list[SweepPoint], finished: set[int]) -> list:
        """The bisection units of the range ends in ``records`` that became ready."""
        return _bisection_units(self.gait, records, self.chains, finished, self.started,
                                self.resolution, self.knots, self.robot, self.out, self.solver)

    def interrupted(self, speeds, kept: bool) -> SweepResult:
        """The result after Ctrl-C: every finished point, the ``missing`` speeds named.

        ``kept``: the points are in the caller's ``out`` file, from which a re-run resumes.
        """
        done = self.store.done()
        points = _unique(self.points + list(done.values()))
        solved = set(done) | {round(p.speed, 9) for p in points}
        missing = [float(v) for v in speeds if round(float(v), 9) not in solved]
        resume = (f"kept in {self.out}: re-run the same command (same out=/--out) to resume"
                  if kept else "not kept (no out= file): pass --out FILE (out=) to resume "
                  "a sweep after an interrupt")
        print(f"\n{self.gait}: interrupted with {len(missing)} of {len(speeds)} speeds not "
              f"solved; {len(points)} finished points {resume}", file=sys.stderr)
        return SweepResult(self.gait, _knots_dict(self.knots), points, missing,
                           interrupted=True)

    def _tick(self):
        """What :func:`_run_units` calls while it waits: the progress line, if shown."""
        return self.show_progress if self.bar.enabled else None

    def show_progress(self) -> None:
        """The progress line, counting the points already in the store."""
        self.bar.show(_unique(self.points + list(self.store.done().values())))


def _checked_speeds(speeds, resolution) -> np.ndarray:
    """The speeds to sweep, sorted and distinct (default 0.10 to 1.20 m/s step 0.05).

    Raises:
        ParameterError: empty speeds, a speed that is not a number in (0, 10] m/s, bad
            resolution.
    """
    if speeds is None:
        speeds = np.round(np.arange(0.10, 1.20 + 1e-9, 0.05), 6)
    if isinstance(speeds, str | bytes) or not np.iterable(speeds):
        raise ParameterError("speeds", speeds, "a list of speeds [m/s]", "e.g. [0.5, 0.6].")
    speeds = np.ravel(np.asarray(speeds, dtype=object))
    if speeds.size == 0:
        raise ParameterError("speeds", [], "a non-empty list of speeds [m/s]")
    speeds = np.array([check_speed(v, f"speeds[{i}]") for i, v in enumerate(speeds)])
    if resolution is not None and not (
            isinstance(resolution, numbers.Real) and not isinstance(resolution, bool)
            and math.isfinite(resolution) and resolution >= 0):
        raise ParameterError("resolution", resolution, "None or a width >= 0 [m/s]")
    return np.unique(np.round(speeds, 9))


def _check_sweep_arguments(chain_length, jobs, executor, anchors=None,
                           seed_starts=SEED_STARTS) -> None:
    """Raise :class:`ParameterError` for a sweep argument no sweep can run with."""
    most = len(builtin_starts())
    if not (isinstance(seed_starts, numbers.Integral) and not isinstance(seed_starts, bool)
            and 1 <= seed_starts <= most):
        raise ParameterError("seed_starts", seed_starts, f"an integer in 1 .. {most} "
                             "(built-in starts of each chain's seed)")
    if anchors is not None and not (isinstance(anchors, numbers.Real)
                                    and not isinstance(anchors, bool)
                                    and math.isfinite(anchors) and anchors > 0):
        raise ParameterError("anchors", anchors, "None or a speed step > 0 [m/s] (the "
                             "coarser grid whose speeds every speed is also solved from)")
    if not (isinstance(chain_length, numbers.Integral) and not isinstance(chain_length, bool)
            and chain_length >= 1):
        raise ParameterError("chain_length", chain_length, "an integer >= 1 (speeds per chain)")
    if jobs is not None and not (isinstance(jobs, numbers.Integral)
                                 and not isinstance(jobs, bool) and jobs >= 0):
        raise ParameterError("jobs", jobs, "None or an integer >= 0 (worker processes; 0 "
                             "or 1: solve here)")
    if executor is not None and not isinstance(executor, Executor):
        raise ParameterError("executor", executor, "None or a concurrent.futures.Executor")


def sweep_speeds(gait: str, speeds=None, *, robot=None, knots=None, resolution: float = 0.005,
                 executor: Executor | None = None, out=None, progress: bool = True,
                 chain_length: int = CHAIN_LENGTH, jobs: int | None = None, solver=None,
                 relax: bool = True, anchors: float | None = ANCHORS,
                 seed_starts: int = SEED_STARTS) -> SweepResult:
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
        chain_length: speeds per continuation chain (work unit, default
            :data:`CHAIN_LENGTH`). Each chain starts cold once (its seed, from
            ``seed_starts`` built-in starts: the cost of many warm solves) and then
            warm. The problem is multi-modal and a chain follows the branch of its seed:
            fewer, longer chains are faster but explore fewer local optima.
        jobs: number of local worker processes when no executor is given.
        solver: the single-speed solver (default :func:`solve_gait`:
            :func:`bipedopt.optimize_gait`, warm starts on the lifted dynamics; tests
            inject a cheap one), called as ``solver(v, gait, robot=, knots=,
            initial_guess=)``; restarts also pass ``options=`` (a
            :class:`~bipedopt.optimize.solve.SolveOptions` without the fallback homotopy),
            and a chain's seed ``starts=`` (``seed_starts``, when above 1).
        relax: after the chains, solve every speed again warm from each optimal
            neighbour until no speed is improved so by more than 0.1 % (its fixed point,
            :mod:`~bipedopt.optimize.sweep.relax`; the result's ``relaxation_rounds``
            says how many rounds that took), then bisect the range ends between the
            relaxed records. Chains are seeded independently, a restart may land on
            another branch, and continuation follows one local branch; relaxation makes
            each speed's answer the best its neighbours lead to. False: the chains'
            records stand, and each range end is bisected as soon as its chains are done.
            Relaxed, the bisected speeds then join the relaxation as neighbours of the
            others (a bisection's cold restart can find a cheaper branch, or move the
            end), and the ends that move are bisected again, until nothing changes.
        anchors: the relaxation also solves each speed from the speeds of this coarser
            grid [m/s] nearest below and above it (default
            :data:`~bipedopt.optimize.sweep.relax.ANCHORS`, 0.05): a jump over the speeds
            between can land on a branch that steps to next neighbours miss, and an atlas
            built from the sweep on this grid starts the default
            :func:`bipedopt.optimize_gait` there, so that the sweep's answer is at least
            as good as the default call's. None: next neighbours only.
        seed_starts: each chain's seed is the best of the first this many built-in
            starts (1 .. 16, default :data:`SEED_STARTS`; the solver is called with
            ``starts=`` for it when above 1); 1: the built-in guess alone.

    Returns:
        The :class:`SweepResult`; on Ctrl-C the finished points are kept (in ``out``)
        and the result lists the ``missing`` speeds.

    Raises:
        ParameterError: empty speeds, a speed that is not a number in (0, 10] m/s, bad
            resolution, chain_length, jobs, executor, anchors or seed_starts.
        ChoiceError: unknown gait.
    """
    g = get_gait(gait).name
    speeds = _checked_speeds(speeds, resolution)
    _check_sweep_arguments(chain_length, jobs, executor, anchors, seed_starts)
    solver = solver or _default_solver()
    tmp = None
    if out is None:  # a private store: bisections warm-start from the saved solutions
        tmp = tempfile.TemporaryDirectory(prefix="bipedopt-sweep-")
        out = Path(tmp.name) / "sweep.csv"
    own = _local_pool(jobs) if executor is None and jobs and jobs > 1 else None
    chains = [list(speeds[i:i + chain_length]) for i in range(0, len(speeds), chain_length)]
    sweep = _Sweep(g, chains, resolution, relax, own if own is not None else executor,
                   _Progress(speeds, progress, g), knots, robot, out, solver, anchors=anchors,
                   seed_starts=int(seed_starts))
    try:
        return sweep.run()
    except KeyboardInterrupt:
        if own is not None:
            own.stop_workers()
        return sweep.interrupted(speeds, kept=tmp is None)
    finally:
        if own is not None:
            own.shutdown(cancel_futures=True)
        if tmp is not None:
            tmp.cleanup()
        if progress:
            print(file=sys.stderr)


def sweep_gaits(gaits, speeds=None, *, jobs: int | None = None, **kwargs) -> list[SweepResult]:
    """:func:`sweep_speeds` for several gaits; with ``jobs > 1`` they share one pool.

    Each gait's sweep runs in a thread that submits its work units to one local
    ``ProcessPoolExecutor`` of ``jobs`` workers, so that no worker idles while one gait
    finishes; the points equal those of sequential sweeps. ``kwargs`` go to
    :func:`sweep_speeds` (not ``executor``: pass one to :func:`sweep_speeds` per gait).

    Returns:
        One :class:`SweepResult` per gait, in the order of ``gaits``. On Ctrl-C every
        result is ``interrupted``; the gaits not begun yet have no points.
    """
    if isinstance(gaits, str) or not np.iterable(gaits):
        raise ParameterError("gaits", gaits, "a list of gait names",
                             f"e.g. sweep_gaits([{gaits!r}]) or sweep_speeds({gaits!r}).")
    gaits = list(gaits)
    for gait in gaits:  # (an unknown name: its error before any solve)
        get_gait(gait)
    _checked_speeds(speeds, kwargs.get("resolution"))
    _check_sweep_arguments(kwargs.get("chain_length", 1), jobs, kwargs.get("executor"),
                           kwargs.get("anchors"), kwargs.get("seed_starts", SEED_STARTS))
    if not (jobs and jobs > 1 and len(gaits) > 1):
        results = []
        for gait in gaits:
            stop = results and results[-1].interrupted
            results.append(SweepResult(
                get_gait(gait).name, _knots_dict(kwargs.get("knots")),
                missing=_checked_speeds(speeds, kwargs.get("resolution")).tolist(),
                interrupted=True) if stop else sweep_speeds(gait, speeds, jobs=jobs, **kwargs))
        return results
    with _local_pool(jobs) as pool, ThreadPoolExecutor(max_workers=len(gaits)) as threads:
        futures = [threads.submit(sweep_speeds, gait, speeds, executor=pool, **kwargs)
                   for gait in gaits]
        try:
            return [f.result() for f in futures]
        except KeyboardInterrupt:  # (the gaits' threads see the stopped pool as Ctrl-C)
            pool.stop_workers()
            return [f.result() for f in futures]
