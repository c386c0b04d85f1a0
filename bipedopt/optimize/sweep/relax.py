"""Relaxation of a sweep to a fixed point: every speed solved again from its optimal neighbours.

Continuation follows one local branch of a multi-modal problem: a chain stays on the
branch its seed landed on, a cold restart can land on another, and a speed found
infeasible or failed from one side can be optimal from the other. After the chains,
relaxation solves every speed of the list warm from each neighbour (the next lower and
the next higher speed, and the *anchors*: the speeds of a coarser grid nearest below and
above it, :func:`_anchors`) whose record is optimal, and each speed keeps its best record
(:func:`~bipedopt.optimize.sweep.result._rank`: optimal before infeasible before failed,
then the lower cost, for an infeasible speed the lower λ*). An infeasible or failed
neighbour is no start: its gait breaks the limits, and the λ* of an infeasible speed is
found by continuation along the chain already.

The rule, in rounds:

1. A pair (speed, optimal neighbour) is *due* unless the speed was solved warm from that
   neighbour's record already, or from a gait of that neighbour that the record does
   not undercut by more than :data:`RELAX_TOLERANCE` (relative; :func:`_due_pairs`). A
   chain's walk step counts, so the first round does not repeat the chains' own
   continuation.
2. A round solves its due pairs as walks (:func:`_walks`, one work unit each): a run of
   due pairs in one direction -- ``(v1, v0), (v2, v1), ...`` -- is one walk, which
   solves its speeds in order, each from the better of its own result at the speed
   before and that speed's record (:class:`_RelaxWalk`), and past the run goes on while
   it *gains* (:func:`_gains`: a new optimum, or one cheaper by more than the
   tolerance), so that a cheaper branch crosses many speeds in one round. It stops
   before another walk's first pair: no two walks of a round solve one pair.
3. Between rounds the best records become the speeds' solutions (:func:`_adopt`).
4. The relaxation ends when no pair is due, which is after a round in which no speed
   became optimal and no optimal cost fell by more than the tolerance. Then every speed
   has been solved from each optimal neighbour's record (or a gait of it within the
   tolerance) and its record is at least as good as what that gave: the records are
   neighbour-consistent. :data:`MAX_ROUNDS` bounds the rounds; as a record is replaced
   only by a better one, they cannot cycle.

The anchors are where :func:`bipedopt.optimize_gait` starts: an atlas built from the
sweep on the anchors' grid (:meth:`~bipedopt.optimize.atlas.Atlas.from_store`) holds
their records, and the default call at a speed solves from the entries nearest below and
above it (:meth:`~bipedopt.optimize.atlas.Atlas.neighbours`), a jump over the speeds
between. With the anchors among the neighbours, the fixed point holds every record at
least as good as what those jumps give. A pair with an anchor that is not a next
neighbour is a walk of that one speed (a cheaper branch it finds spreads in the next
round).

A round's walks read only what the rounds before it left (the records, the adopted
solutions), so the result is the same on any executor; and each round is computed from
the stored records, so that a re-run with the same ``out`` replays the rounds from them,
solving only the pairs not stored yet.
"""

from __future__ import annotations

import warnings

from bipedopt.optimize.atlas import REACH, on_grid
from bipedopt.optimize.sweep.result import Origin, SweepPoint, _rank, _solve_point, _unique
from bipedopt.optimize.sweep.store import _Store

RELAX_TOLERANCE = 1e-3
"""A relative cost change below this is no gain: it starts no walk and ends a round."""

ANCHORS = 0.05
"""The anchors' grid by default [m/s] (:func:`_anchors`): a solve from a speed up to this
far away can land on a branch that steps of the list's own spacing do not reach, and it
is the grid of the coarsest atlas the package builds (``bipedopt atlas --grid``)."""

MAX_ROUNDS = 10
"""Rounds at most; a relaxation that has pairs due after them stops with a warning."""


def _key(v) -> float:
    return round(float(v), 9)


def _tag(round_: int, start: float) -> str:
    """The name under which a relaxation record's solution is saved beside the speed's."""
    return f".relax{round_}-{start:.6f}"


def _cheaper(cost: float, than: float) -> bool:
    """Whether ``cost`` is below ``than`` by more than :data:`RELAX_TOLERANCE` (relative)."""
    return cost < than - RELAX_TOLERANCE * abs(than)


def _gains(new: SweepPoint, old: SweepPoint) -> bool:
    """Whether ``new`` improves on ``old`` enough to spread a walk from it.

    It must be optimal, and ``old`` not optimal or costlier (:func:`_cheaper`).
    """
    if new.status != "optimal":
        return False
    return old.status != "optimal" or _cheaper(new.cost, old.cost)


def _tried(records: list[SweepPoint]) -> dict[tuple, list[float]]:
    """(speed, start speed) -> the costs of the optimal start gaits it was solved from."""
    out: dict[tuple, list[float]] = {}
    for p in records:
        if p.start is not None and p.start_cost is not None:
            out.setdefault((_key(p.speed), _key(p.start)), []).append(p.start_cost)
    return out


def _anchors(grid: list[float], best: dict, anchors: float | None) -> list[list[int]]:
    """Per speed of ``grid`` (sorted), the indices of its anchors that are not next neighbours.

    The anchors of ``v`` are the speeds of the list on the grid of ``anchors`` [m/s]
    whose record is optimal or infeasible (what an atlas keeps), the nearest at or below
    ``v`` and the nearest above it, within the atlas's reach: the entries
    :meth:`~bipedopt.optimize.atlas.Atlas.neighbours` gives the default call at ``v``.
    None: no anchors.
    """
    if not anchors:
        return [[] for _ in grid]
    entries = [i for i, v in enumerate(grid) if on_grid(v, anchors)
               and getattr(best.get(_key(v)), "status", None) in ("optimal", "infeasible")]
    out = []
    for k, v in enumerate(grid):
        below = [i for i in entries if grid[i] <= v and v - grid[i] <= REACH + 1e-9]
        above = [i for i in entries if grid[i] > v and grid[i] - v <= REACH + 1e-9]
        near = below[-1:] + above[:1]
        out.append([j for j in near if abs(j - k) > 1])
    return out


def _due_pairs(grid: list[float], best: dict, records: list[SweepPoint],
               anchors: float | None = None) -> list[tuple]:
    """The due pairs ``(speed, neighbour)`` (rule 1 of the module docstring), by speed.

    ``best``: the best record per rounded speed; ``records``: every record so far;
    ``anchors``: the grid of the anchors (:func:`_anchors`). A pair is due when the
    neighbour's record is optimal and cheaper (:func:`_cheaper`) than every optimal gait
    of that neighbour the speed was solved from.
    """
    tried = _tried(records)
    jumps = _anchors(grid, best, anchors)
    pairs = []
    for k, v in enumerate(grid):
        for j in (k - 1, k + 1, *jumps[k]):
            n = best.get(_key(grid[j])) if 0 <= j < len(grid) else None
            if n is None or n.status != "optimal" or _key(v) not in best:
                continue
            if all(_cheaper(n.cost, c) for c in tried.get((_key(v), _key(grid[j])), [])):
                pairs.append((float(v), float(grid[j])))
    return pairs


def _walks(grid: list[float], best: dict, pairs: list[tuple]) -> list[tuple]:
    """``(start, path, run)`` of each walk of a round (rule 2).

    A walk begins at each due pair ``(v, n)`` whose pair behind it (``n`` from the speed
    beyond ``n``) is not due. ``path``: the round's records at the speeds it may solve,
    in order -- its run of due pairs (the first ``run`` of them), then the speeds beyond
    up to the first pair of another walk in that direction or the end of the list.
    """
    index = {_key(v): k for k, v in enumerate(grid)}
    due = {(index[_key(v)], index[_key(n)]) for v, n in pairs}
    walks = []
    for k, j in sorted(due):
        if abs(k - j) > 1:  # (from an anchor: that speed alone)
            walks.append((float(grid[j]), [best[_key(grid[k])]], 1))
        elif (j, 2 * j - k) not in due:
            ks, run = _walk_speeds(k, k - j, due, [_key(v) in best for v in grid])
            walks.append((float(grid[j]), [best[_key(grid[i])] for i in ks], run))
    return walks


def _walk_speeds(k: int, step: int, due: set, solved: list[bool]) -> tuple[list[int], int]:
    """The indices a walk from the due pair ``(k, k - step)`` may solve, and its run length."""
    ks, run = [k], 1
    while 0 <= ks[-1] + step < len(solved) and solved[ks[-1] + step]:
        ahead = (ks[-1] + step, ks[-1]) in due
        if ahead and run < len(ks):
            break  # (the first pair of another walk)
        run += ahead and run == len(ks)
        ks.append(ks[-1] + step)
    return ks, run


def _run_relax(gait, start, path, run, round_, knots, robot, out, solver) -> list[SweepPoint]:
    """Work unit: from the gait at ``start``, solve the speeds of ``path`` in order.

    ``path``: the records the round started with at the speeds of the walk; the first
    ``run`` are solved in any case (due pairs), the next ones while the walk gains
    (:func:`_gains`). Returns the records it solved (or found stored: a re-run solves
    nothing twice).
    """
    walk = _RelaxWalk(gait, start, round_, knots, robot, out, solver)
    for i, base in enumerate(path):
        if not walk.step(base) or (i + 1 >= run and not _gains(walk.points[-1], base)):
            break
    return walk.points


class _RelaxWalk:
    """One walk: the gait it goes on from (loaded when a solve needs it) and its records.

    Each speed is solved from the better of the walk's result at the speed before and
    that speed's record (its saved solution): within a run, that is the due pair's
    start; beyond it, the walk's own gain.
    """

    def __init__(self, gait, start, round_, knots, robot, out, solver):
        self.gait, self.round, self.knots, self.robot = gait, round_, knots, robot
        self.solver, self.store = solver, _Store(out, gait)
        self.stored = {(_key(p.speed), _key(p.start)): p for p in self.store.records()
                       if p.origin is Origin.RELAX and p.relax_round == round_}
        self.at, self.tag, self.sol = float(start), "", None  # the gait the next speed starts from
        self.points: list[SweepPoint] = []

    def step(self, base: SweepPoint) -> bool:
        """Solve ``base``'s speed from the walk's gait; False if there was none to start from."""
        point = self.stored.get((_key(base.speed), _key(self.at)))
        sol = None  # (stored: its solution is loaded if the next speed needs a solve)
        if point is None:
            guess = self.sol or self.store.load_solution(self.at, self.tag)
            if guess is None:  # (no saved gait to start from: never a cold solve here)
                return False
            point, sol = self.solve(base, guess)
        self.points.append(point)
        better = _rank(point) < _rank(base)
        self.at, self.tag = point.speed, _tag(self.round, self.at) if better else ""
        self.sol = sol if better else None
        return True

    def solve(self, base: SweepPoint, guess) -> tuple:
        """Solve ``base``'s speed warm from ``guess``; store the record.

        Its solution is stored too if it beats ``base`` (:func:`_adopt` may make it the
        speed's solution, and the walk goes on from it). Under the pair's claim: the
        record another sweep on the store made meanwhile is taken instead.
        """
        tag = _tag(self.round, self.at)
        with self.store.claim(base.speed, tag):
            for p in self.store.records():
                if p.origin is Origin.RELAX and p.relax_round == self.round and \
                        (_key(p.speed), _key(p.start)) == (_key(base.speed), _key(self.at)):
                    return p, self.store.load_solution(p.speed, tag)
            point, sol = _solve_point(self.gait, base.speed, guess, self.knots, self.robot,
                                      Origin.RELAX, self.solver, relax_round=self.round)
            better = _rank(point) < _rank(base)
            self.store.append(point, sol if better else None, tag)
        return point, sol


def _adopt(store: _Store, best: dict, round_: int) -> None:
    """Make the solutions of round ``round_``'s best records their speeds' solutions."""
    for p in best.values():
        if p.origin is Origin.RELAX and p.relax_round == round_:
            src = store.solution_path(p.speed, _tag(round_, p.start))
            if src is not None and src.exists():
                store.copy_solution(src, store.solution_path(p.speed))


def relax_to_fixed_point(store: _Store, grid: list[float], unit_args: tuple,
                         run_round, first_round: int = 1,
                         anchors: float | None = None) -> tuple[list[SweepPoint], int, bool]:
    """Relax the records of the speeds ``grid`` in ``store`` to a fixed point.

    ``unit_args``: ``(knots, robot, out, solver)`` of the work units; ``run_round(units,
    round_)`` runs one round's units. ``first_round``: the number of the first round; a
    relaxation that goes on from an earlier one (on a grid with more speeds) numbers its
    rounds after that one's, so that every round reads only the records of the rounds
    before it. Returns the best record per speed, the number of the last round run and
    whether the rounds ended at a fixed point (else :data:`MAX_ROUNDS` rounds of this
    call stopped them, with a warning). ``anchors``: the grid of the anchors [m/s]
    (:func:`_anchors`), None for none.
    """
    keys = {_key(v) for v in grid}
    for round_ in range(first_round, first_round + MAX_ROUNDS + 1):
        records = [p for p in store.records() if p.relax_round < round_ and _key(p.speed) in keys]
        best = {_key(p.speed): p for p in _unique(records)}
        _adopt(store, best, round_ - 1)
        pairs = _due_pairs(grid, best, records, anchors)
        if not pairs or round_ >= first_round + MAX_ROUNDS:
            break
        units = [(_run_relax, (store.gait, start, path, run, round_, *unit_args))
                 for start, path, run in _walks(grid, best, pairs)]
        run_round(units, round_)
    if pairs:
        speeds = len({v for v, _ in pairs})
        warnings.warn(f"{store.gait}: the sweep's relaxation stopped after {MAX_ROUNDS} rounds, "
                      f"with {speeds} speeds still to solve again from a neighbour (no fixed "
                      "point)", RuntimeWarning, stacklevel=5)
    return list(best.values()), round_ - 1, not pairs
