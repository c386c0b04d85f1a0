"""Quality of the answers: every path to a speed's answer against the best known.

Run:  python benchmarks/bench_quality.py [--jobs 2] [--sweep sweep.csv] [--quick]
          [--starts 1 4 16] [--derive 4] [--seeds 0 1 2]
          [--time-workers 0.55] [--no-robustness | --robustness-only]
          [--robust-step 0.01] [--store DIR]

At twelve speeds per gait it solves

* ``optimize_gait(v, gait)``: the default call (on the Hydroid: from the shipped atlas);
* ``optimize_gait(v, gait, starts=k, atlas=False)`` for each k of ``--starts``: the
  built-in starts alone (k = 1 is the single built-in guess); each k of ``--derive`` is
  read off the optima of the largest k solved (the first k starts' best: the starts'
  solves do not depend on each other), which saves its solves but not its time;

and reads the sweep's record at each speed (``--sweep``: a CSV of ``bipedopt sweep``;
default: the sweep is run here, both gaits at step 0.01 with its ends bisected). The best
known answer at a speed is the cheapest optimal gait any of these found (or, if none is
optimal, the smallest λ*); each path's *regret* is its cost over the best known, minus 1.
Printed: the regret of every path at every speed (at a speed infeasible on the path and
for the best known: its λ* over the smallest λ* found), every status that disagrees with
the best known, each path's median time, and the targets of the issue (sweep within 0.5 %,
default within 1 %, ``starts=16`` within 2 % at >= 90 % of the speeds).

The robustness run (``--seeds``) repeats the sweep with the built-in starts perturbed by
seeded noise (:meth:`bipedopt.optimize.starts.StartSpec.perturbed`) and compares the
statuses, range ends and costs of the perturbed sweeps with each other. ``--store DIR``
keeps each perturbed sweep's store (``DIR/perturbed_<seed>.csv`` and its solutions), from
which a re-run resumes and every record can be traced to its start; without it they are
temporary.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import statistics
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from bipedopt import optimize_gait
from bipedopt.optimize.sweep import SweepResult, solve_gait, sweep_gaits

SPEEDS = {
    "flat-foot": (0.15, 0.25, 0.35, 0.45, 0.5, 0.55, 0.6, 0.65, 0.7, 0.8, 0.95, 1.1),
    "heel-toe": (0.15, 0.25, 0.35, 0.45, 0.55, 0.65, 0.75, 0.85, 0.9, 0.95, 1.05, 1.15),
}
QUICK = {"flat-foot": (0.35, 0.6, 0.8), "heel-toe": (0.35, 0.75, 0.95)}
TARGETS = {"sweep": 0.005, "default": 0.01}
STARTS_TARGET = (16, 0.02, 0.9)  # starts=16 within 2 % at >= 90 % of the speeds


class PerturbedSolver:
    """The sweep's solver with its cold solves from perturbed built-in starts (picklable).

    A cold solve from ``starts=k`` (a chain's seed) is the best of the first k built-in
    starts, each perturbed with the same seed.
    """

    def __init__(self, seed: int, scale: float = 1.0):
        self.seed, self.scale = seed, scale

    def __call__(self, v, gait, *, initial_guess=None, options=None, starts=1, **kwargs):
        if initial_guess is not None:
            return solve_gait(v, gait, initial_guess=initial_guess, options=options, **kwargs)
        from bipedopt.optimize.starts import builtin_starts

        specs = [s.perturbed(self.seed, self.scale) for s in builtin_starts(starts)]
        kwargs.setdefault("atlas", False)
        return optimize_gait(v, gait, starts=specs, options=options, **kwargs)


def _answer(status: str, cost: float, scale: float, seconds: float) -> dict:
    return {"status": status, "cost": float(cost), "limit_scale": float(scale),
            "seconds": float(seconds)}


def run_calls(speeds, label: str, executor, derive=(), **kwargs) -> dict:
    """``optimize_gait(v, gait, **kwargs)`` at every speed: path label -> (gait, v) -> answer.

    Returns ``{label: answers}``; with ``starts=n`` and ``derive`` (counts k < n) also
    ``{"starts=k": answers}``, the answer ``optimize_gait(starts=k)`` gives, read off the
    optima of the n starts (:func:`derived_answer`; no time of its own).
    """
    out: dict[str, dict] = {label: {}, **{f"starts={k}": {} for k in derive}}
    for gait, vs in speeds.items():
        for v in vs:
            t = time.perf_counter()
            sol = optimize_gait(v, gait, executor=executor, **kwargs) if executor else \
                optimize_gait(v, gait, **kwargs)
            a = out[label][gait, v] = _answer(sol.status, sol.cost, sol.limit_scale,
                                              time.perf_counter() - t)
            print(f"  {label:<12} {gait:<10} {v:5.2f} {sol.status:<10} {sol.cost:9.1f} "
                  f"λ*={sol.limit_scale:6.3f} {a['seconds']:6.1f} s", flush=True)
            for k in derive:
                out[f"starts={k}"][gait, v] = derived_answer(sol, k)
    return out


def derived_answer(sol, k: int) -> dict:
    """The answer of the first ``k`` built-in starts, from a multi-start ``sol``'s optima.

    Each optimum lists the starts that reached it (``found_by``); the first k starts'
    best optimum (optimal before infeasible before failed, then cost or λ*) is what
    ``optimize_gait(starts=k)`` returns, as the starts' solves do not depend on each other.
    Its time is NaN (not measured).
    """
    from bipedopt.optimize.starts import builtin_starts

    names = {spec.name for spec in builtin_starts(k)}
    reached = [o for o in sol.optima if names.intersection(o.found_by)]
    order = {"optimal": 0, "infeasible": 1}
    best = min(reached, key=lambda o: (order.get(o.status, 2),
                                       o.cost if o.status == "optimal" else o.limit_scale))
    return _answer(best.status, best.cost, best.limit_scale, math.nan)


def run_sweep(jobs: int, solver=None, step: float = 0.01,
              out: Path | None = None) -> tuple[dict, list, float]:
    """The two-gait sweep at ``step``: (gait, v) -> answer, the results, and its wall time.

    ``out``: the sweep's store (resumed if it exists); None: a temporary one.
    """
    speeds = np.round(np.arange(0.10, 1.20 + 1e-9, step), 6)
    t = time.perf_counter()
    with contextlib.ExitStack() as stack:
        if out is None:
            out = Path(stack.enter_context(tempfile.TemporaryDirectory())) / "sweep.csv"
        results = sweep_gaits(["flat-foot", "heel-toe"], speeds, jobs=jobs, progress=False,
                              out=out, **({"solver": solver} if solver else {}))
    wall = time.perf_counter() - t
    return _records(results), results, wall


def _records(results) -> dict:
    return {(r.gait, round(p.speed, 6)): _answer(p.status, p.cost, p.limit_scale, p.seconds)
            for r in results for p in r.points}


def best_known(paths: dict) -> dict:
    """(gait, v) -> the best answer of any path: the cheapest optimal, else the smallest λ*."""
    best = {}
    for answers in paths.values():
        for key, a in answers.items():
            b = best.get(key)
            if b is None or _key(a) < _key(b):
                best[key] = a
    return best


def _key(a: dict) -> tuple:
    order = {"optimal": 0, "infeasible": 1}.get(a["status"], 2)
    return (order, a["cost"] if order == 0 else a["limit_scale"])


def regret(a: dict, b: dict) -> float:
    """Cost over the best known minus 1 (inf for another status; 0 for infeasible alike)."""
    if a["status"] != b["status"]:
        return math.inf
    if a["status"] != "optimal":
        return 0.0
    return a["cost"] / b["cost"] - 1.0


def scale_excess(a: dict, b: dict) -> float:
    """At a speed both find infeasible: λ* over the best known λ*, minus 1 (else NaN).

    The targets are on costs; this shows how far from the smallest λ* found a path's
    infeasible answer is (λ* is where the speed becomes feasible with every limit scaled).
    """
    if a["status"] != "infeasible" or b["status"] != "infeasible":
        return math.nan
    return a["limit_scale"] / b["limit_scale"] - 1.0


def report(paths: dict, speeds: dict) -> list[str]:
    """Print the regret table and return one line per missed target.

    A cell is the path's status and its regret; at a speed infeasible on the path and
    for the best known, its λ* over the smallest found instead (``λ+``).
    """
    best = best_known(paths)
    names = list(paths)
    print(f"\n{'gait':<10} {'v':>5} {'best':>10}  " + " ".join(f"{n:>11}" for n in names))
    missed = []
    for gait, vs in speeds.items():
        for v in vs:
            key = (gait, v)
            b = best[key]
            cells = []
            for n in names:
                a = paths[n].get(key)
                r = regret(a, b) if a else math.nan
                x = scale_excess(a, b) if a else math.nan
                if math.isfinite(x):
                    cells.append(f"inf λ+{100 * x:5.2f}%")
                elif a and math.isfinite(r):
                    cells.append(f"{a['status'][:3]} {100 * r:+6.2f}%")
                else:
                    cells.append(f"{(a or {}).get('status', '-'):>11}")
            label = f"{b['cost']:10.1f}" if b["status"] == "optimal" else \
                f"λ*{b['limit_scale']:8.3f}"
            print(f"{gait:<10} {v:5.2f} {label}  " + " ".join(cells))
    for n in names:
        rs = [regret(paths[n][k], best[k]) for k in best if k in paths[n]]
        if not rs:
            continue
        secs = [paths[n][k]["seconds"] for k in best if k in paths[n]
                if math.isfinite(paths[n][k]["seconds"])]
        worst = max(rs)
        median = f"{statistics.median(secs):.2f} s" if secs else "untimed"
        xs = [scale_excess(paths[n][k], best[k]) for k in best if k in paths[n]]
        xs = [x for x in xs if math.isfinite(x)]
        lam = f", λ* up to {100 * max(xs):.2f} % above the smallest" if xs else ""
        print(f"{n:<12} worst regret {100 * worst:+.2f} %, median {median}, "
              f"status disagreements {sum(not math.isfinite(r) for r in rs)}{lam}")
        if n in TARGETS and worst > TARGETS[n]:
            missed.append(f"{n}: worst regret {100 * worst:.2f} % > {100 * TARGETS[n]:.1f} %")
    k, tol, share = STARTS_TARGET
    name = f"starts={k}"
    if name in paths:
        rs = [regret(paths[name][key], best[key]) for key in best if key in paths[name]]
        good = sum(r <= tol for r in rs) / len(rs)
        print(f"{name}: within {100 * tol:.0f} % at {100 * good:.0f} % of the speeds")
        if good < share:
            missed.append(f"{name}: within {100 * tol:.0f} % at only {100 * good:.0f} %")
    return missed


def robustness(jobs: int, seeds, step: float = 0.01, store: Path | None = None) -> list[str]:
    """The sweep at ``step`` with perturbed built-in starts, once per seed: ends and costs.

    ``store``: a folder keeping each seed's sweep store (``perturbed_<seed>.csv``).
    """
    runs = []
    if store is not None:
        Path(store).mkdir(parents=True, exist_ok=True)
    for seed in seeds:
        out = None if store is None else Path(store) / f"perturbed_{seed}.csv"
        records, results, wall = run_sweep(jobs, PerturbedSolver(seed), step, out)
        ends = {r.gait: r.feasible_intervals() for r in results}
        print(f"seed {seed}: {wall:.0f} s, ranges {ends}", flush=True)
        runs.append((records, ends))
    if len(runs) < 2:  # (the targets compare the seeds' sweeps with each other)
        return [f"robustness not checked: {len(runs)} seed{'' if len(runs) == 1 else 's'} "
                "run, the comparison needs two or more"]
    missed = []
    base_records, base_ends = runs[0]
    for seed, (records, ends) in zip(seeds[1:], runs[1:], strict=True):
        for gait, intervals in ends.items():
            a, b = base_ends[gait], intervals
            gap = max((abs(x - y) for ia, ib in zip(a, b, strict=False)
                       for x, y in zip(ia, ib, strict=True)), default=0.0)
            if len(a) != len(b) or gap > 0.005 + 1e-9:
                missed.append(f"seed {seed} {gait}: ranges {b} vs {a}")
        for key, r in records.items():
            q = base_records.get(key)
            if q is None:
                continue
            if r["status"] != q["status"]:
                missed.append(f"seed {seed} {key}: {r['status']} vs {q['status']}")
            elif r["status"] == "optimal" and abs(r["cost"] / q["cost"] - 1) > 0.005:
                missed.append(f"seed {seed} {key}: cost {r['cost']:.1f} vs {q['cost']:.1f}")
    return missed


def time_workers(v: float, jobs: int, gait: str = "heel-toe") -> None:
    """``optimize_gait(v, starts=16, atlas=False)`` here (one worker) and on ``jobs`` workers."""
    for workers in (1, jobs):
        t = time.perf_counter()
        if workers == 1:
            sol = optimize_gait(v, gait, starts=16, atlas=False)
        else:
            with ProcessPoolExecutor(workers) as pool:
                sol = optimize_gait(v, gait, starts=16, atlas=False, executor=pool)
        print(f"starts=16 {gait} {v:.2f} on {workers} worker{'s' if workers > 1 else ''}: "
              f"{time.perf_counter() - t:.1f} s ({sol.status}, {sol.cost:.1f})", flush=True)


def print_missed(missed: list[str], t_all: float) -> None:
    """The run's time and every missed target, one line each."""
    print(f"\n{time.perf_counter() - t_all:.0f} s in all; "
          + ("every target met" if not missed else f"{len(missed)} targets missed:"))
    for line in missed:
        print("  " + line)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--sweep", help="a sweep CSV to read instead of sweeping here")
    parser.add_argument("--starts", type=int, nargs="*", default=[1, 4, 16])
    parser.add_argument("--derive", type=int, nargs="*", default=[4],
                        help="start counts read off the largest count's optima instead of "
                        "solved (untimed)")
    parser.add_argument("--seeds", type=int, nargs="*", default=[0, 1, 2])
    parser.add_argument("--time-workers", type=float, default=None, metavar="V",
                        help="also time starts=16 at heel-toe V m/s on one and on --jobs workers")
    parser.add_argument("--robust-step", type=float, default=0.01,
                        help="speed step of the perturbed sweeps [m/s]")
    parser.add_argument("--store", type=Path, default=None, metavar="DIR",
                        help="keep the perturbed sweeps' stores in DIR (resumable)")
    parser.add_argument("--robustness-only", action="store_true",
                        help="only the perturbed sweeps")
    parser.add_argument("--no-robustness", action="store_true")
    parser.add_argument("--quick", action="store_true", help="three speeds per gait")
    args = parser.parse_args()
    speeds = QUICK if args.quick else SPEEDS
    t_all = time.perf_counter()
    if args.robustness_only:
        print_missed(robustness(args.jobs, args.seeds, args.robust_step, args.store), t_all)
        return
    paths: dict[str, dict] = {}
    if args.sweep:
        results = [SweepResult.load(args.sweep, g) for g in speeds]
        paths["sweep"] = _records(results)
    else:
        records, _, wall = run_sweep(args.jobs)
        paths["sweep"] = records
        print(f"sweep (step 0.01, ends bisected, relaxed): {wall:.0f} s", flush=True)
    paths["sweep"] = {k: a for k, a in paths["sweep"].items()
                      if k[1] in speeds.get(k[0], ())}
    paths.update(run_calls(speeds, "default", None))
    timed = sorted(set(args.starts) - set(args.derive))
    with ProcessPoolExecutor(args.jobs) as pool:
        for k in timed:
            derive = [d for d in args.derive if d < k] if k == timed[-1] else []
            paths.update(run_calls(speeds, f"starts={k}", pool if k > 1 else None, derive,
                                   starts=k, atlas=False))
    missed = report(paths, speeds)
    if args.time_workers:
        time_workers(args.time_workers, args.jobs)
    if not args.no_robustness:
        missed += robustness(args.jobs, args.seeds, args.robust_step, args.store)
    print_missed(missed, t_all)


if __name__ == "__main__":
    main()
