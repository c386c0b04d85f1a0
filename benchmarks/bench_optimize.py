"""Benchmark optimize_gait: cold, warm and a paper-style SQP baseline, both gaits.

Run:  python benchmarks/bench_optimize.py [--speed 0.9] [--neighbour 0.88]
          [--flat-foot-speed 0.6] [--flat-foot-neighbour 0.58] [--maxiter 300]
          [--time-limit 240]

* cold: build the NLP (caches cleared) and solve from the built-in guess, twice: with
  the derivative kernels on CasADi's virtual machine (``BIPEDOPT_COMPILE=0``: a first
  run on a new machine) and compiled (from the kernel cache: run ``bipedopt compile``
  first, or the line says how many were not compiled yet);
* warm: cached NLP, warm start from the solution at a neighbouring speed;
* baseline: the *same NLP as the warm solve* solved as the paper did -- SQP with
  finite-difference gradients (scipy SLSQP, forward differences of the numeric CasADi
  functions ``cost`` and ``g``; no CasADi derivative is used), started from the same
  warm start (the neighbour's solution through ``bipedopt.optimize.refine.transfer``).
  Warm includes the certification (verify), the baseline does not.

Speeds. Heel-toe is compared at --speed 0.9 (neighbour 0.88). Flat-foot is infeasible
at 0.9 under the printed limits (optimize_gait reports λ* ≈ 1.21, so there is no optimum
to race to), so it is compared at a feasible speed, --flat-foot-speed 0.6 (neighbour
0.58); pass ``--flat-foot-speed 0.9`` to see the infeasible case.

Which NLP the baseline solves (and why the earlier baseline failed). The earlier
baseline ran SLSQP on the paper's own transcription (``distribution="paper"``: the
closed-form double-support wrench r2 = K^+ M, eqs. (19), (26), 31/32 variables) and
stopped after 4-5 iterations ("Positive directional derivative for linesearch",
"Inequality constraints incompatible"). Diagnosis:

1. That NLP is *infeasible* at both benchmark points: the closed-form wrench ignores the
   friction and torque limits, and IPOPT on it (``optimize_gait(..., distribution=
   "paper")``) returns "infeasible" at heel-toe 0.9 (torques 14 % over the limits at
   λ*, friction violated by 20 N at the transferred start) and at flat-foot 0.6 too. No
   SQP can converge there; SLSQP's line search fails as soon as its merit function
   cannot reduce the infeasibility.
2. The rear-toe impulse cone (eq. (30), ``rear_toe_impulse="cone"``) has no interior,
   so the linearised constraints can be inconsistent ("Inequality constraints
   incompatible", flat-foot). Its equivalent equality form i = 0 (``"zero"``, the
   same feasible set, docs/results.md) is used here.
3. Scales: the cost is ~1e3 while SLSQP's ``ftol`` is absolute, the finite-difference
   step was the same 1.5e-8 for step lengths, durations, angles and velocities with
   bounds ±30, and the ~1000-1500 rows range from 1e-3 (impulses, takeoff speeds) to
   5e2 (unilateral forces in N). The baseline scales the cost by 1/|f(x0)|, each
   variable by max(|x0_i|, 5 % of its bound range), each row by 1/max|dg_i/dy| at the
   start (positive scalings: the same optimum), uses a forward-difference step of 1e-7
   in the scaled variables and ``ftol`` 1e-6 (relative to the starting cost), and
   evaluates g once per point for all rows (the old code evaluated it three times).

So the baseline solves our problem (``distribution="qp"``: the double-support wrenches
are variables, 76/100 variables, tied by the dynamics equalities; the same extra
constraint samples as the warm solve's start, the unlifted form -- lifting is an
IPOPT-side device with the same optimum). Its cost is compared with the warm solve's,
its constraint violation (max over lbg <= g <= ubg and bounds) is printed, and a check
starts SLSQP at the IPOPT optimum itself to see whether it recognises it. SLSQP is
local like IPOPT. The ratio baseline / warm is printed only when SLSQP converges
(its own test, max violation < 1e-5) to IPOPT's cost (within --cost-tol, 0.1 %). When
SLSQP's test passes at a feasible but costlier point (its stopping test fires on a small
change of the cost, and BFGS on ~100 variables progresses slowly: at ftol 1e-9 heel-toe
stalls at +4 % after 200 iterations, 150 s) the cost gap is printed instead of a ratio;
a run that does not converge prints "failed" and how far it got.

Time to solution (the ratio of the 100x target). Because SLSQP's own stopping test
fires far from the optimum, the last rows of each gait run it again from the same start
with no stopping test of its own (``ftol`` 1e-15, no iteration cap; restarted from
where it ends when its line search fails), until its first feasible iterate within
--cost-tol of the warm optimum, for at most --budget (100) times the warm time; the
ratio is that time over the warm time, or a lower bound (``>100``) when the budget runs
out first (see :func:`time_to_target`).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time

import numpy as np
from scipy.optimize import minimize
from scipy.optimize._numdiff import approx_derivative

from bipedopt import optimize_gait
from bipedopt.optimize import cache as cache_module
from bipedopt.optimize import compiled as compiled_module
from bipedopt.optimize import kernels as kernels_module
from bipedopt.optimize.refine import transfer


def baseline_problem(solution):
    """The unlifted NLP of ``solution``'s problem (qp distribution, its extra samples)."""
    options = dataclasses.replace(solution.problem_options, lifted=False,
                                  rear_toe_impulse="zero")
    return cache_module.cached_problem(None, solution.gait, None, options.distribution, options)


def same_point(solution, problem) -> np.ndarray:
    """``solution.x`` in ``problem``'s layout, block by block (no wrench re-distribution)."""
    source, x = cache_module.problem_of(solution)
    return np.concatenate([x[source.block(b.name).slice] for b in problem.blocks])


def violation(problem, x: np.ndarray, v: float, g: np.ndarray | None = None) -> float:
    """Largest violation of lbg <= g <= ubg and lbx <= x <= ubx (``g``: g(x), if known)."""
    if g is None:
        g = np.array(problem.functions["g"](x, [v, 1.0])).ravel()
    return float(max(0.0, np.max(problem.lbg - g), np.max(g - problem.ubg),
                     np.max(problem.lbx - x), np.max(x - problem.ubx)))


FEASIBLE = 1e-5
"""Largest constraint violation of an SLSQP iterate counted as feasible (IPOPT's own
tolerance is 1e-6 on the same rows)."""


def slsqp_baseline(problem, x0: np.ndarray, v: float, maxiter: int = 300,
                   time_limit: float = 240.0, ftol: float = 1e-6, step: float = 1e-7,
                   target: float | None = None, cost_tol: float = 1e-3) -> dict:
    """Paper-style solve: SLSQP with forward-difference gradients, lbg <= g <= ubg.

    Variables, rows and cost are scaled by positive constants fixed at the start (see
    the module docstring); every derivative is a forward difference of the numeric
    functions. With ``target`` (a cost), every iterate is checked: the run stops at the
    first one that is feasible (max violation < :data:`FEASIBLE`) and costs at most
    ``target (1 + cost_tol)``; ``reached`` is the time it took (None: not reached), and
    ``best`` the cheapest feasible iterate's cost.
    """
    p = [v, 1.0]
    f_fun, g_fun = problem.functions["cost"], problem.functions["g"]
    lbg, ubg, lbx, ubx = problem.lbg, problem.ubg, problem.lbx, problem.ubx
    x0 = np.clip(np.asarray(x0, dtype=float), lbx, ubx)
    t0 = time.perf_counter()
    D = np.maximum(np.abs(x0), 0.05 * (ubx - lbx))  # x = D y
    counts = {"g": 0, "f": 0}
    memo: dict = {}

    def g_of(y):  # one evaluation of all rows per point
        key = y.tobytes()
        if key not in memo:
            memo.clear()
            counts["g"] += 1
            memo[key] = np.array(g_fun(D * y, p)).ravel()
        return memo[key]

    y0 = x0 / D
    f0 = float(f_fun(x0, p))
    f_scale = 1.0 / max(abs(f0), 1e-8)

    def obj(y):
        counts["f"] += 1
        return f_scale * float(f_fun(D * y, p))

    eq = np.isfinite(lbg) & (lbg == ubg)
    lo, hi = np.isfinite(lbg) & ~eq, np.isfinite(ubg) & ~eq
    J0 = approx_derivative(g_of, y0, method="2-point", abs_step=step)
    r = 1.0 / np.maximum(np.abs(J0).max(axis=1), 1e-6)  # row scaling
    jac_memo: dict = {}

    def jac(y):
        key = y.tobytes()
        if key not in jac_memo:
            jac_memo.clear()
            jac_memo[key] = r[:, None] * approx_derivative(g_of, y, method="2-point",
                                                           abs_step=step, f0=g_of(y))
        return jac_memo[key]

    cons = [{"type": "ineq",
             "fun": lambda y: np.concatenate([r[lo] * (g_of(y)[lo] - lbg[lo]),
                                              r[hi] * (ubg[hi] - g_of(y)[hi])]),
             "jac": lambda y: np.vstack([jac(y)[lo], -jac(y)[hi]])}]
    if eq.any():
        cons.append({"type": "eq", "fun": lambda y: r[eq] * (g_of(y)[eq] - lbg[eq]),
                     "jac": lambda y: jac(y)[eq]})
    timed_out, reached, best = [], [], [np.inf]

    def callback(intermediate_result):
        if target is not None:
            y = intermediate_result.x
            x = D * y
            if violation(problem, x, v, g_of(y)) < FEASIBLE:
                best[0] = min(best[0], float(f_fun(x, p)))
                if best[0] <= target * (1.0 + cost_tol):
                    reached.append(time.perf_counter() - t0)
                    raise StopIteration
        if time.perf_counter() - t0 > time_limit:
            timed_out.append(True)
            raise StopIteration

    res = minimize(obj, y0, method="SLSQP",
                   jac=lambda y: approx_derivative(obj, y, method="2-point", abs_step=step),
                   bounds=list(zip(lbx / D, ubx / D, strict=True)), constraints=cons,
                   callback=callback, options={"maxiter": maxiter, "ftol": ftol})
    x = np.clip(D * res.x, lbx, ubx)
    return {"seconds": time.perf_counter() - t0, "x": x,
            "success": bool(res.success) and not timed_out,
            "cost": float(f_fun(x, p)), "iterations": int(res.nit),
            "message": f"time limit {time_limit:g} s" if timed_out else res.message,
            "violation": violation(problem, x, v), "g_evals": counts["g"],
            "f_evals": counts["f"], "reached": reached[0] if reached else None,
            "best": best[0]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--speed", type=float, default=0.9, help="heel-toe speed")
    parser.add_argument("--neighbour", type=float, default=0.88)
    parser.add_argument("--flat-foot-speed", type=float, default=0.6,
                        help="flat-foot speed (0.9 is infeasible under the printed limits)")
    parser.add_argument("--flat-foot-neighbour", type=float, default=0.58)
    parser.add_argument("--maxiter", type=int, default=300, help="SLSQP iteration limit")
    parser.add_argument("--time-limit", type=float, default=240.0,
                        help="SLSQP wall-clock limit per run [s]")
    parser.add_argument("--ftol", type=float, default=1e-6,
                        help="SLSQP ftol (on the cost relative to the starting cost)")
    parser.add_argument("--cost-tol", type=float, default=1e-3,
                        help="relative cost gap to IPOPT's optimum for a ratio")
    parser.add_argument("--budget", type=float, default=100.0,
                        help="time to target: SLSQP's budget in multiples of the warm time")
    args = parser.parse_args()
    t_all = time.perf_counter()
    print(f"{'gait':<10} {'case':<38} {'seconds':>8} {'iter':>6} {'status':<11} {'cost':>9}")
    for gait, v, vn in (("flat-foot", args.flat_foot_speed, args.flat_foot_neighbour),
                        ("heel-toe", args.speed, args.neighbour)):
        for mode in ("0", "1"):  # the virtual machine, then the compiled kernels
            os.environ["BIPEDOPT_COMPILE"] = mode
            cache_module._CACHE.clear()
            kernels_module._KERNELS.clear()
            compiled_module._LOADED.clear()
            t = time.perf_counter()
            cold = optimize_gait(v, gait, atlas=False)
            t_cold = time.perf_counter() - t
            kern = kernels_module._KERNELS.values()
            label = "virtual machine" if mode == "0" else \
                f"{sum(k.compiled for k in kern)}/{sum(k.compile for k in kern)} compiled"
            print(f"{gait:<10} {f'cold v={v} ({label})':<38} {t_cold:8.2f} "
                  f"{cold.stats['iterations']:6d} {cold.status:<11} {cold.cost:9.1f}")
        neighbour = optimize_gait(vn, gait, initial_guess=cold)
        t = time.perf_counter()
        warm = optimize_gait(v, gait, initial_guess=neighbour)
        t_warm = time.perf_counter() - t
        print(f"{gait:<10} {f'warm v={v} (from v={vn})':<38} {t_warm:8.2f} "
              f"{warm.stats['iterations']:6d} {warm.status:<11} {warm.cost:9.1f}")
        # the warm solve's starting NLP: the neighbour's problem (its extra samples)
        problem = baseline_problem(neighbour)
        x0 = transfer(neighbour, problem)
        base = slsqp_baseline(problem, x0, v, args.maxiter, args.time_limit, args.ftol)
        status = "ok" if base["success"] and base["violation"] < 1e-5 else "failed"
        print(f"{gait:<10} {'baseline SLSQP + finite differences':<38} {base['seconds']:8.2f} "
              f"{base['iterations']:6d} {status:<11} {base['cost']:9.1f}  ({base['message']}; "
              f"max violation {base['violation']:.1e}; {problem.nx} variables, "
              f"{problem.ng} rows; {base['g_evals']} g and {base['f_evals']} cost evaluations)")
        same = warm.problem_options.extra_samples == problem.options.extra_samples
        note = "" if same else " (warm's certification added samples: not the same NLP)"
        if warm.status == "optimal":
            print(f"{gait:<10} {'  cost: baseline vs warm IPOPT':<38} {'':8} {'':6} {'':<11} "
                  f"{base['cost']:9.1f}  vs {warm.cost:.1f} "
                  f"({100 * (base['cost'] / warm.cost - 1):+.2f} %){note}")
            if same:  # does SLSQP recognise the IPOPT optimum as one?
                check = slsqp_baseline(problem, same_point(warm, problem), v, args.maxiter,
                                       args.time_limit, args.ftol)
                print(f"{gait:<10} {'  check: SLSQP from the IPOPT optimum':<38} "
                      f"{check['seconds']:8.2f} {check['iterations']:6d} "
                      f"{('ok' if check['success'] else 'failed'):<11} {check['cost']:9.1f}  "
                      f"({check['message']}; max violation {check['violation']:.1e})")
        gap = base["cost"] / warm.cost - 1 if warm.status == "optimal" else float("nan")
        if status == "ok" and abs(gap) <= args.cost_tol:
            print(f"{gait:<10} {'ratio baseline / warm':<38} {base['seconds'] / t_warm:8.1f}")
        elif status == "ok":  # SLSQP's stopping test passed, but not at IPOPT's optimum
            print(f"{gait:<10} {'ratio baseline / warm':<38} {'-':>8}  (no ratio: SLSQP stopped "
                  f"at a feasible point costing {100 * gap:+.2f} % more than IPOPT's optimum; "
                  f"that took {base['seconds'] / t_warm:.1f} x the warm time)")
        else:
            print(f"{gait:<10} {'ratio baseline / warm':<38} {'-':>8}  (baseline failed after "
                  f"{base['iterations']} iterations, {base['seconds']:.1f} s, cost "
                  f"{base['cost']:.1f}, max violation {base['violation']:.1e})")
        if warm.status == "optimal":
            time_to_target(problem, x0, v, warm.cost, t_warm, gait, args)
    print(f"total {time.perf_counter() - t_all:.0f} s")


def time_to_target(problem, x0, v, target, t_warm, gait, args) -> None:
    """SLSQP (no stopping test of its own) until an iterate matches the warm optimum.

    The ratio's definition: the time SLSQP takes, from the same start, to its first
    feasible iterate within ``--cost-tol`` of IPOPT's certified optimum, over the warm
    time. SLSQP runs with ``ftol`` 1e-15 and no iteration cap for at most ``--budget``
    times the warm time. Where SLSQP ends sooner (its line search or QP fails), it is
    started again from where it ended (rescaled there), within the same budget, as one
    would rerun the paper's SQP. Not getting there within the budget shows that the
    ratio exceeds the budget factor (a lower bound); a restart that does not move gives
    no ratio.
    """
    budget = args.budget * t_warm
    t0, x, runs, best = time.perf_counter(), x0, [], np.inf
    while True:  # SLSQP again from where it ended (line search or QP failure), in budget
        left = budget - (time.perf_counter() - t0)
        run = slsqp_baseline(problem, x, v, maxiter=10**7, time_limit=left, ftol=1e-15,
                             target=target, cost_tol=args.cost_tol)
        runs.append(run)
        best = min(best, run["best"])
        moved = not np.allclose(run["x"], x, rtol=0.0, atol=1e-12)
        x = run["x"]
        if run["reached"] is not None or str(run["message"]).startswith("time limit") \
                or not moved:
            break
    elapsed = time.perf_counter() - t0
    run = {**run, "best": best, "iterations": sum(r["iterations"] for r in runs),
           "seconds": elapsed, "reached": None if run["reached"] is None else
           elapsed - run["seconds"] + run["reached"]}
    restarts = f"{len(runs) - 1} restarts after SLSQP ended" if len(runs) > 1 else "no restart"
    best_note = (f"cheapest feasible iterate {100 * (run['best'] / target - 1):+.2f} %"
                 if np.isfinite(run["best"]) else "no feasible iterate")
    if run["reached"] is not None:
        seconds, status, detail = run["reached"], "reached", restarts
        ratio = f"{run['reached'] / t_warm:8.1f}"
    elif str(run["message"]).startswith("time limit"):
        seconds, status = run["seconds"], "not reached"
        detail = f"budget {args.budget:g} x warm = {budget:.1f} s; {best_note}; {restarts}"
        ratio = (f"{'>' + f'{args.budget:g}':>8}  (a lower bound: SLSQP did not get there "
                 f"within {args.budget:g} x the warm time)")
    else:
        seconds, status = run["seconds"], "ended"
        detail = (f"{run['message']}, and a restart from there did not move; {best_note}; "
                  f"{restarts}")
        ratio = f"{'-':>8}  (SLSQP ended without getting there: no ratio)"
    label = f"  time to within {100 * args.cost_tol:g} % of warm's cost"
    print(f"{gait:<10} {label:<38} {seconds:8.2f} {run['iterations']:6d} {status:<11} "
          f"{run['best']:9.1f}  ({detail})")
    print(f"{gait:<10} {'ratio time to target / warm':<38} {ratio}")

if __name__ == "__main__":
    main()
