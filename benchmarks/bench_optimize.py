"""Benchmark optimize_gait: cold, warm and a paper-style SQP baseline, both gaits.

Run:  python benchmarks/bench_optimize.py [--speed 0.9] [--neighbour 0.88]

* cold: build the NLP (cache cleared) and solve from the built-in guess;
* warm: cached NLP, warm start from the solution at a neighbouring speed;
* baseline: the same problem solved as the paper did -- SQP with finite-difference
  gradients (scipy SLSQP on the same numeric CasADi functions of the
  ``distribution="paper"`` NLP with the paper's 31/32 variables, not lifted, started
  from the same warm start). Warm includes the certification (verify), the baseline
  does not.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.optimize import minimize

from bipedopt import ProblemOptions, optimize_gait
from bipedopt.optimize import solve as solve_module
from bipedopt.optimize.refine import transfer


def slsqp_baseline(problem, x0: np.ndarray, v: float, maxiter: int = 500) -> dict:
    """Paper-style solve: SLSQP, finite-difference gradients, constraints lbg <= g <= ubg."""
    p = [v, 1.0]
    f_fun, g_fun = problem.functions["cost"], problem.functions["g"]
    lbg, ubg = problem.lbg, problem.ubg
    lo, hi = np.isfinite(lbg), np.isfinite(ubg)
    eq = lo & hi & (lbg == ubg)
    lo &= ~eq
    hi &= ~eq

    def g_all(x):
        return np.array(g_fun(x, p)).ravel()

    cons = [{"type": "ineq", "fun": lambda x: np.concatenate(
        [g_all(x)[lo] - lbg[lo], ubg[hi] - g_all(x)[hi]])}]
    if eq.any():
        cons.append({"type": "eq", "fun": lambda x: g_all(x)[eq] - lbg[eq]})
    t = time.perf_counter()
    res = minimize(lambda x: float(f_fun(x, p)), x0, method="SLSQP",
                   bounds=list(zip(problem.lbx, problem.ubx, strict=True)), constraints=cons,
                   options={"maxiter": maxiter, "ftol": 1e-8})
    return {"seconds": time.perf_counter() - t, "success": bool(res.success),
            "cost": float(res.fun), "iterations": int(res.nit), "message": res.message}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--speed", type=float, default=0.9)
    parser.add_argument("--neighbour", type=float, default=0.88)
    args = parser.parse_args()
    print(f"{'gait':<10} {'case':<34} {'seconds':>8} {'iter':>6} {'status':<11} {'cost':>9}")
    for gait in ("flat-foot", "heel-toe"):
        solve_module._CACHE.clear()
        t = time.perf_counter()
        cold = optimize_gait(args.speed, gait)
        t_cold = time.perf_counter() - t
        print(f"{gait:<10} {'cold (build + solve)':<34} {t_cold:8.2f} "
              f"{cold.stats['iterations']:6d} {cold.status:<11} {cold.cost:9.1f}")
        neighbour = optimize_gait(args.neighbour, gait, initial_guess=cold)
        t = time.perf_counter()
        warm = optimize_gait(args.speed, gait, initial_guess=neighbour)
        t_warm = time.perf_counter() - t
        print(f"{gait:<10} {f'warm (from v={args.neighbour})':<34} {t_warm:8.2f} "
              f"{warm.stats['iterations']:6d} {warm.status:<11} {warm.cost:9.1f}")
        # the paper's problem: its 31/32 variables (not lifted), closed-form distribution
        paper = solve_module.cached_problem(None, gait, None, "paper",
                                            ProblemOptions(lifted=False))
        x0 = transfer(neighbour, paper)
        base = slsqp_baseline(paper, x0, args.speed)
        print(f"{gait:<10} {'baseline SLSQP + finite differences':<34} {base['seconds']:8.2f} "
              f"{base['iterations']:6d} {('ok' if base['success'] else 'failed'):<11} "
              f"{base['cost']:9.1f}  ({base['message']})")
        print(f"{gait:<10} {'ratio baseline / warm':<34} {base['seconds'] / t_warm:8.1f}")


if __name__ == "__main__":
    main()
