"""`optimize_gait`: solve the parametric optimization of one gait at one speed.

Strategy (each stage warm-starts the next; all use IPOPT with exact Hessians):

1. A warm start (a neighbouring solution) is solved at the printed limits (s = 1)
   directly. Otherwise (or if that fails), *homotopy on the limit scale* s: the
   Table IV limits are multiplied by s, an NLP parameter, and the cost (8) is
   minimised for s = 3, 2, 1.5, 1.2. Wide limits make the first solve easy.
2. *Limit scale* λ*: the companion problem "minimise s subject to every
   constraint" from the last solved stage gives the smallest feasible scale.
3. If λ* <= 1, the cost is minimised at s = 1 from the companion's (feasible)
   solution. If λ* > 1 the speed is infeasible: the result carries λ*, the gait
   found at s = λ* and the families violated under the printed limits.
4. The result is certified by :func:`bipedopt.verify`; only a passing report gives
   ``status == "optimal"``.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections import OrderedDict
from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np

from bipedopt.exceptions import ParameterError
from bipedopt.gait.catalog import get_gait
from bipedopt.optimize.evaluate import dense_samples
from bipedopt.optimize.guess import initial_guess as builtin_guess
from bipedopt.optimize.problem import GaitProblem, Knots, ProblemOptions, build_problem
from bipedopt.solution import GaitSolution

_CACHE: OrderedDict = OrderedDict()
CACHE_SIZE = 6
"""Built problems kept (least recently used first out): each holds its SX graph and IPOPT
solvers, a few hundred MB; a sweep's certification builds one per set of added samples."""
log = logging.getLogger("bipedopt")
DEFAULT_IPOPT = {
    "ipopt.print_level": 0,
    "print_time": False,
    "ipopt.max_iter": 1000,
    "ipopt.tol": 1e-8,
    "ipopt.mu_strategy": "adaptive",
    "ipopt.linear_solver": "mumps",
    "ipopt.sb": "yes",
}


@dataclass(frozen=True)
class SolveOptions:
    """Options of :func:`optimize_gait`.

    Attributes:
        problem: transcription options (:class:`ProblemOptions`).
        homotopy: limit scales of the cold-start continuation, ending at 1.
        limit_scale: compute λ* (one more solve) also for feasible speeds.
        verify_samples: grid size of the certification.
        ipopt: extra IPOPT options (merged over :data:`DEFAULT_IPOPT`).
        samples: number of dense samples stored in the solution.
        refine_rounds: certification rounds that add samples where a sampled constraint
            family fails between samples (0: certify once).
    """

    problem: ProblemOptions = field(default_factory=ProblemOptions)
    homotopy: tuple[float, ...] = (3.0, 2.0, 1.5, 1.2, 1.0)
    limit_scale: bool = True
    verify_samples: int = 2000
    ipopt: dict = field(default_factory=dict)
    samples: int = 400
    refine_rounds: int = 3


def cached_problem(robot, gait, knots, distribution="qp",
                   options: ProblemOptions | None = None) -> GaitProblem:
    """Build (once per robot, gait, knots and options) and return the problem."""
    robot = robot or _default_robot()
    gait = get_gait(gait)
    knots = Knots.parse(knots, gait)
    options = replace(options or ProblemOptions(), distribution=distribution)
    key = (id(robot), gait.name, knots, options)
    if key in _CACHE:
        _CACHE.move_to_end(key)
    else:
        _CACHE[key] = build_problem(gait, robot=robot, knots=knots, options=options)
        while len(_CACHE) > CACHE_SIZE:
            _CACHE.popitem(last=False)
    return _CACHE[key]


_DEFAULT_ROBOT: list = []


def _default_robot():
    from bipedopt.robot.biped import Biped

    if not _DEFAULT_ROBOT:
        _DEFAULT_ROBOT.append(Biped.hydroid())
    return _DEFAULT_ROBOT[0]


class _Solvers:
    """IPOPT solvers of a problem (cost problem and companion limit-scale problem).

    Built lazily (each ``nlpsol`` generates exact Hessians: about a second) and cached
    on the problem.
    """

    def __init__(self, problem: GaitProblem, ipopt: dict):
        self.problem = problem
        self.opts = {**DEFAULT_IPOPT, **ipopt}
        self.key = tuple(sorted(ipopt.items()))

    def _get(self, which: str):
        cache = self.problem._solvers
        if (which, self.key) not in cache:
            nlp = self.problem.nlp
            if which == "cost":
                cache[which, self.key] = ca.nlpsol("gait_cost", "ipopt", nlp, self.opts)
            else:
                s = nlp["p"][1]
                cache[which, self.key] = ca.nlpsol(
                    "gait_limit_scale", "ipopt",
                    {"x": ca.vertcat(nlp["x"], s), "p": nlp["p"][0], "f": s, "g": nlp["g"]},
                    self.opts)
        return cache[which, self.key]

    @property
    def cost(self):
        """The cost-minimisation solver."""
        return self._get("cost")

    @property
    def companion(self):
        """The limit-scale solver."""
        return self._get("companion")

    def solve_cost(self, x0, v, scale, lam_g=None):
        pr = self.problem
        kw = {"x0": x0, "lbx": pr.lbx, "ubx": pr.ubx, "lbg": pr.lbg, "ubg": pr.ubg,
              "p": [v, scale]}
        if lam_g is not None:
            kw["lam_g0"] = lam_g
        res = self.cost(**kw)
        st = self.cost.stats()
        return np.array(res["x"]).ravel(), float(res["f"]), st

    def solve_scale(self, x0, v, scale0):
        pr = self.problem
        res = self.companion(x0=np.r_[x0, scale0], lbx=np.r_[pr.lbx, 1e-3],
                             ubx=np.r_[pr.ubx, 1e3], lbg=pr.lbg, ubg=pr.ubg, p=v)
        st = self.companion.stats()
        x = np.array(res["x"]).ravel()
        return x[:-1], float(x[-1]), st


def _check_speed(v) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float | np.floating | np.integer):
        raise ParameterError("v", v, "a walking speed in m/s (a number > 0)")
    if not math.isfinite(v) or v <= 0:
        raise ParameterError("v", v, "finite and > 0 [m/s]",
                             "The built-in initial guess covers 0.2 to 1.0 m/s.")
    return float(v)


def optimize_gait(v: float, gait: str = "heel-toe", *, robot=None, knots=None,
                  initial_guess=None, distribution: str = "qp",
                  options: SolveOptions | None = None) -> GaitSolution:
    """Optimal periodic step of ``gait`` at walking speed ``v``.

    Args:
        v: walking speed, the hip's mean forward speed [m/s].
        gait: ``"heel-toe"`` (gait 2, alias ``"gait2"``) or ``"flat-foot"`` (gait 1,
            ``"gait1"``).
        robot: a :class:`bipedopt.Biped` (default: the planar Hydroid).
        knots: spline knots per phase: None (the paper's), ``Knots(ss, ds)``,
            ``{"ss": n, "ds": m}`` or ``(ss, ds)``.
        initial_guess: a :class:`GaitSolution` (e.g. at a neighbouring speed, same
            gait and knots, or coarser nested knots) or a decision vector; default:
            the built-in guess (:mod:`bipedopt.optimize.guess`).
        distribution: ``"qp"`` or ``"paper"`` (see :class:`ProblemOptions`).
        options: :class:`SolveOptions`.

    Returns:
        A :class:`GaitSolution`; an infeasible speed is a result with
        ``status == "infeasible"``, not an exception.

    Raises:
        ParameterError: v is not a finite positive number; bad knots.
        ChoiceError: unknown gait or distribution mode (the message lists the valid ones).
    """
    v = _check_speed(v)
    gait_ = get_gait(gait)
    options = options or SolveOptions()
    problem_options = replace(options.problem, distribution=distribution)
    robot = robot or _default_robot()
    knots_ = Knots.parse(knots, gait_)
    t0 = time.perf_counter()
    problem = cached_problem(robot, gait_, knots_, distribution, problem_options)
    build_seconds = time.perf_counter() - t0
    solvers = _Solvers(problem, options.ipopt)
    x0, warm = _start(problem, initial_guess, v)
    stages = []
    t_solve = time.perf_counter()

    def run_cost(x, s):
        x_new, f, st = solvers.solve_cost(x, v, s)
        stages.append({"stage": f"cost@{s:g}", "status": st["return_status"],
                       "iterations": st["iter_count"]})
        log.info("%s v=%.3f: cost at limit scale %g: %s after %d iterations (cost %.1f)",
                 gait_.name, v, s, st["return_status"], st["iter_count"], f)
        return x_new, f, st["success"]

    def run_scale(x, s0):
        x_new, scale, st = solvers.solve_scale(x, v, s0)
        stages.append({"stage": "limit scale", "status": st["return_status"],
                       "iterations": st["iter_count"]})
        log.info("%s v=%.3f: limit scale %.4f: %s after %d iterations", gait_.name, v,
                 scale, st["return_status"], st["iter_count"])
        return (x_new, scale) if st["success"] else (None, math.nan)

    x_ok, s_ok, solved = x0, None, False
    limit_scale, x_scale = math.nan, None
    if warm:  # a warm start is tried at the printed limits first, then for λ* directly
        x_new, _, solved = run_cost(x0, 1.0)
        if solved:
            x_ok, s_ok = x_new, 1.0
        else:
            s0 = getattr(initial_guess, "limit_scale", math.nan)
            x_scale, limit_scale = run_scale(x0, 1.05 * s0 if math.isfinite(s0) and s0 > 1
                                             else 1.5)
            if x_scale is not None:
                x_ok, s_ok = x_scale, max(limit_scale, 1.0)
    if not solved and x_scale is None:  # continuation on the limit scale, wide to narrow
        for s in (s for s in options.homotopy if s > 1.0):
            x_new, _, success = run_cost(x_ok, s)
            if success:
                x_ok, s_ok = x_new, s
    if x_scale is None and (options.limit_scale or not solved):
        x_scale, limit_scale = run_scale(x_ok, max(s_ok or 3.0, 1.0))
    if not solved and x_scale is not None and limit_scale <= 1.0:
        # the companion's gait is feasible at the printed limits: minimise the cost from it
        x_new, _, success = run_cost(x_scale, 1.0)
        if success:
            x_ok, solved = x_new, True
    solve_seconds = time.perf_counter() - t_solve
    if solved:
        x_final, status = x_ok, "optimal"
        message = "solved: " + ", ".join(f"{s['stage']} {s['status']}" for s in stages)
    elif x_scale is not None and limit_scale > 1.0:
        x_final, status = x_scale, "infeasible"
        message = (f"infeasible under the printed limits: the limits must be scaled by "
                   f"λ* = {limit_scale:.4f} (gait shown at that scale)")
    else:
        x_final, status = (x_scale if x_scale is not None else x_ok), "failed"
        message = "no solution found: " + ", ".join(f"{s['stage']} {s['status']}"
                                                    for s in stages)
    stats = {"iterations": int(sum(s["iterations"] for s in stages)), "stages": stages,
             "build_seconds": build_seconds, "solve_seconds": solve_seconds,
             "n_motion": problem.n_motion, "nx": problem.nx, "ng": problem.ng}
    sol = make_solution(problem, x_final, v, status, message, limit_scale, stats,
                        options.samples)
    if status == "optimal":
        t_cert = time.perf_counter()
        sol = _certify(sol, problem, robot, gait_, knots_, distribution, options, stats, v)
        stats["certify_seconds"] = time.perf_counter() - t_cert
    return sol


def _certify(sol: GaitSolution, problem: GaitProblem, robot, gait, knots, distribution,
             options: SolveOptions, stats: dict, v: float) -> GaitSolution:
    """Verify; where a sampled family fails between samples, add samples there and re-solve.

    Each round adds constraint-only samples at the worst violations found by the dense
    check (DESIGN: "certify on a fine grid ... add samples where the certification
    fails"), warm-starts from the current optimum and verifies again.
    """
    from bipedopt.optimize.refine import transfer_vector
    from bipedopt.verify import SAMPLED, verify

    for round_ in range(options.refine_rounds + 1):
        report = verify(sol, n=options.verify_samples)
        sol.report = report
        failing = [c.name for c in report.checks.values() if not c.passed]
        if not failing:
            return sol
        new = report.violation_samples()
        if round_ == options.refine_rounds or not set(failing) <= set(SAMPLED) or not new:
            break
        extra = tuple(sorted(set(problem.options.extra_samples) | new))
        log.info("%s v=%.3f: certification failed (%s); adding %d samples", gait.name, v,
                 ", ".join(failing), len(new))
        problem = cached_problem(robot, gait, knots, distribution,
                                 replace(problem.options, extra_samples=extra))
        x0 = transfer_vector(sol._problem(), sol.x, problem, v)
        x_new, _, st = _Solvers(problem, options.ipopt).solve_cost(x0, v, 1.0)
        stats["stages"].append({"stage": f"cost@1 +{len(new)} samples",
                                "status": st["return_status"], "iterations": st["iter_count"]})
        stats["iterations"] += st["iter_count"]
        if not st["success"]:
            break
        stats["extra_samples"] = len(extra)
        sol = make_solution(problem, x_new, v, "optimal", sol.message, sol.limit_scale, stats,
                            options.samples)
    sol.status = "failed"
    sol.message += "; certification failed: " + "; ".join(sol.report.failures())
    return sol


def _start(problem: GaitProblem, guess, v: float) -> tuple[np.ndarray, bool]:
    """Initial decision vector and whether it is a warm start."""
    if guess is None:
        return builtin_guess(problem, v), False
    if isinstance(guess, GaitSolution):
        from bipedopt.optimize.refine import transfer

        return np.clip(transfer(guess, problem), problem.lbx, problem.ubx), True
    x = np.asarray(guess, dtype=float).ravel()
    if x.shape != (problem.nx,):
        raise ParameterError("initial_guess", f"array of shape {x.shape}",
                             f"a GaitSolution or an array of {problem.nx} values")
    return x, True


def make_solution(problem: GaitProblem, x, v: float, status: str, message: str,
                  limit_scale: float, stats: dict, n: int = 400) -> GaitSolution:
    """Assemble a :class:`GaitSolution` from a decision vector."""
    p = [v, 1.0]
    g = np.array(problem.functions["g"](x, p)).ravel()
    margins = problem.margins(g)
    violated = [f for f, (m, _) in margins.items() if m < -1e-6]
    scale = limit_scale if status == "infeasible" and math.isfinite(limit_scale) else 1.0
    dense = dense_samples(problem, x, v, n, scale)
    d = float(x[problem.block("d").slice][0])
    T_ds = float(x[problem.block("T_ds").slice][0])
    impulses = [{"time": e["time"], "label": e["label"], "left": e["left"],
                 "right": e["right"]} for e in dense["impulses"]]
    return GaitSolution(
        gait=problem.gait.name, speed=v, status=status, message=message,
        cost=float(problem.functions["cost"](x, p)), step_length=d, duration=d / v,
        ds_duration=T_ds, limit_scale=float(limit_scale), violated=violated,
        t=dense["t"], q=dense["q"], v=dense["v"], a=dense["a"], tau=dense["tau"],
        phase=dense["phase"], foot_wrench=dense["foot_wrench"], impulses=impulses,
        margins=margins, stats=stats, knots={"ss": problem.knots.ss, "ds": problem.knots.ds},
        x=np.asarray(x, dtype=float), distribution=problem.options.distribution,
        problem_options=dataclasses.asdict(problem.options), robot=problem.robot,
        problem=problem)
