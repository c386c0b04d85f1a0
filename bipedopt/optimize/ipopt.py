"""IPOPT plumbing: options, the per-call iteration cap, BLAS threads, a problem's solvers.

The strategy that decides which solve runs when is :mod:`bipedopt.optimize.solve`;
this module only runs a solve and returns its primal-dual point (:class:`Result`).

An interrupt (SIGINT, or any signal whose Python handler raises ``KeyboardInterrupt``)
during a solve is deferred (:mod:`bipedopt.optimize.interrupts`): CasADi would swallow the
``KeyboardInterrupt`` and return a failed solve, after which the strategy would go on
with its fallbacks. The iteration callback stops IPOPT at its next call instead, and the
handler's ``KeyboardInterrupt`` is raised once the solver returns, so that nothing runs
after it; a second signal interrupts CasADi at once.
"""

from __future__ import annotations

import contextlib
import ctypes
import io
import logging
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass

import casadi as ca
import numpy as np

from bipedopt.exceptions import ParameterError, near_matches
from bipedopt.optimize.interrupts import _PENDING, _deferred_interrupts
from bipedopt.optimize.interrupts import INTERRUPT_SIGNALS as INTERRUPT_SIGNALS
from bipedopt.optimize.problem import GaitProblem

log = logging.getLogger("bipedopt")

DEFAULT_IPOPT = {
    "ipopt.print_level": 0,
    "print_time": False,
    "ipopt.max_iter": 1000,
    "ipopt.tol": 1e-8,
    # the rows are normalised (limits, weight): a gait IPOPT accepts violates none by more
    # than 1e-6 (at the acceptable level's default, 1e-2, it would accept 1 % torque
    # overshoots)
    "ipopt.constr_viol_tol": 1e-6,
    "ipopt.acceptable_constr_viol_tol": 1e-6,
    "ipopt.mu_strategy": "adaptive",
    # near the optimum the dual infeasibility stalls at ~1e-7 (rounding in the exact
    # Hessian); IPOPT's default then idles 15 iterations before accepting -- 3 suffice
    "ipopt.acceptable_iter": 3,
    "ipopt.linear_solver": "mumps",
    "ipopt.sb": "yes",
}

WARM_IPOPT = {
    "ipopt.warm_start_init_point": "yes",
    "ipopt.mu_init": 1e-5,
    "ipopt.warm_start_bound_push": 1e-6,
    "ipopt.warm_start_mult_bound_push": 1e-6,
    "ipopt.warm_start_slack_bound_push": 1e-6,
}
"""IPOPT options of a solve started from a neighbour's primal-dual solution.

The barrier parameter stays adaptive (:data:`DEFAULT_IPOPT`): from a neighbour's
primal-dual point the monotone rule needs about twice the iterations."""
FEASIBLE_IPOPT = {**WARM_IPOPT, "ipopt.mu_strategy": "monotone"}
"""IPOPT options of the λ* solve started from a feasible gait without multipliers (zero
duals): the monotone barrier keeps s near its start, where the adaptive one first moves
it away; also of the re-solve after certification added samples."""
SOLVER_KINDS = {"cold": {}, "warm": WARM_IPOPT, "feasible": FEASIBLE_IPOPT}

COST_ITERATIONS = 300
"""Iteration cap of a cost solve (IPOPT's own ``max_iter``, 1000, caps the λ* solve):
feasible speeds converge in fewer; at an infeasible speed the λ* companion takes over.
Counted in IPOPT's iterations, not in calls of the iteration callback (of which IPOPT's
restoration phase makes more)."""

CALLBACK_STEP = 10
"""IPOPT calls the iteration cap's callback every this many iterations: each call crosses
into Python (about 1 ms, 7 % of a warm iteration); a cap is honoured at the first
multiple of this at or past it (:data:`COST_ITERATIONS` is one)."""

BLAS_THREADS = 1
"""Threads of the OpenBLAS bundled with CasADi, which IPOPT's MUMPS calls; set before the
first solver (:func:`_limit_blas_threads`) unless ``OPENBLAS_NUM_THREADS`` is set. On
KKT systems of a few thousand rows threads do not pay, and they can cost many times the
iteration's time in the threads' spinning. A sweep's pool keeps every core busy with its
own process anyway."""
_BLAS_LIMITED: list[bool] = []


@dataclass
class Result:
    """One IPOPT solve: primal-dual point, objective and IPOPT's statistics."""

    x: np.ndarray
    scale: float
    f: float
    lam_x: np.ndarray
    lam_g: np.ndarray
    stats: dict

    @property
    def success(self) -> bool:
        """IPOPT converged (to the tolerance or the acceptable level)."""
        return bool(self.stats["success"])

    def stage(self, name: str) -> dict:
        """This solve's entry of a solution's ``stats["stages"]``."""
        return {"stage": name, "status": self.stats["return_status"],
                "iterations": self.stats["iter_count"]}


class _IterationLimit(ca.Callback):
    """IPOPT iteration callback that stops a solve after ``limit`` iterations.

    IPOPT's options are fixed when the solver is created; this sets a cap per call. It
    is called at iterations 0, :data:`CALLBACK_STEP`, 2 :data:`CALLBACK_STEP`, ... and
    takes no input (every argument empty: nothing is copied for it).
    """

    def __init__(self):
        ca.Callback.__init__(self)
        self.limit, self.count = 10**9, 0
        self.construct("iteration_limit", {})

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "stop"

    def get_sparsity_in(self, i):
        return ca.Sparsity(0, 0)

    def eval(self, arg):
        iteration = self.count * CALLBACK_STEP
        self.count += 1
        return [1 if iteration >= self.limit or _PENDING else 0]


def _limit_blas_threads() -> None:
    """Set CasADi's OpenBLAS to :data:`BLAS_THREADS` threads (once per process)."""
    if _BLAS_LIMITED:
        return
    _BLAS_LIMITED.append(True)
    if "OPENBLAS_NUM_THREADS" in os.environ:
        return  # (the user's choice)
    path = os.path.join(os.path.dirname(ca.__file__), "libcasadi-tp-openblas.so.0")
    try:  # (loaded here, it is the library IPOPT's plugin links to when it loads)
        ctypes.CDLL(path).openblas_set_num_threads(BLAS_THREADS)
    except (OSError, AttributeError):  # (another CasADi build: its own threading)
        log.debug("CasADi's OpenBLAS not found at %s: its threads left as they are", path)


_ACCEPTED: set[str] = set()
"""The option sets (as ``repr``) the linked IPOPT accepted: each is probed once."""


def check_ipopt_options(options) -> dict:
    """``options`` as a dict, once CasADi and the linked IPOPT accept them.

    Keys are CasADi ``nlpsol`` options (``"print_time"``) or IPOPT's prefixed with
    ``"ipopt."`` (``"ipopt.max_iter"``). The judge is the IPOPT that will solve: a solver of
    a one-variable NLP is built with the options over :data:`DEFAULT_IPOPT` (a few
    milliseconds, no solve), which checks names, types and values as a gait's solver
    would -- but at the call that set them, not at the first solve.

    Raises:
        ParameterError: not a dict with string keys, an unknown option (with close
            matches) or a value IPOPT refuses; naming the option.
    """
    if not isinstance(options, Mapping):
        raise ParameterError("SolveOptions.ipopt", options,
                             "a dict of IPOPT options, e.g. {'ipopt.max_iter': 500}")
    options = dict(options)
    for key in options:
        if not isinstance(key, str):
            raise ParameterError("a key of SolveOptions.ipopt", key, "an option name (a string)")
    if options and repr(sorted(options.items(), key=repr)) not in _ACCEPTED:
        for key, value in options.items():  # (one at a time: the error names the culprit)
            _probe_option(key, value)
        _probe({**DEFAULT_IPOPT, **options}, "SolveOptions.ipopt", options)
        _ACCEPTED.add(repr(sorted(options.items(), key=repr)))
    return options


def _probe(options: dict, name: str, value) -> None:
    """Build a tiny IPOPT solver with ``options``; a refusal is a :class:`ParameterError`."""
    refusal = _refusal_of(options)
    if refusal is not None:
        raise ParameterError(name, value, "options IPOPT accepts together",
                             f"CasADi/IPOPT: {refusal[1]}.") from refusal[0]


def _probe_option(key: str, value) -> None:
    """Probe one option; an unknown name is reported with the names that look like it."""
    refusal = _refusal_of({**DEFAULT_IPOPT, key: value})
    if refusal is None:
        return
    err, reason = refusal
    if "Unknown option" in str(err) or "No such IPOPT option" in str(err):
        close = _close_names(key, str(err))
        hint = (f"Did you mean {', '.join(map(repr, close))}?" if close else
                "IPOPT's options: https://coin-or.github.io/Ipopt/OPTIONS.html.")
        raise ParameterError("a key of SolveOptions.ipopt", key, "a CasADi nlpsol option "
                             "or an IPOPT option prefixed with 'ipopt.'", hint) from err
    raise ParameterError(f"SolveOptions.ipopt[{key!r}]", value,
                         "a value IPOPT accepts for that option",
                         f"CasADi/IPOPT: {reason}.") from err


def _refusal_of(options: dict) -> tuple[RuntimeError, str] | None:
    """None if an IPOPT solver builds with ``options``, else (CasADi's error, why).

    IPOPT prints why it refuses a value (the valid settings, the range) through CasADi's
    Python module, on ``sys.stdout``: that text is captured and becomes part of the
    reason.
    """
    x = ca.SX.sym("x")
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        try:
            ca.nlpsol("option_probe", "ipopt", {"x": x, "f": x * x}, options)
            return None
        except RuntimeError as err:
            error = err
    said = [line.strip() for line in printed.getvalue().splitlines() if line.strip()]
    lines = [line.strip() for line in str(error).splitlines() if line.strip()]
    reason = re.sub(r"^\.\.\./\S+:\d+: ", "", lines[-1] if lines else str(error))
    if said:
        reason = f"{reason.rstrip('.')}: " + " | ".join(said[:12])
    return error, reason.rstrip(".")


def _close_names(key: str, message: str) -> list[str]:
    """Option names ``key`` may be meant as: IPOPT's (prefixed ``ipopt.``) first, then CasADi's.

    CasADi's error lists its own close matches (``> "name"``); IPOPT's names come from
    :data:`~bipedopt.optimize.ipopt_names.IPOPT_OPTION_NAMES`.
    """
    from bipedopt.optimize.ipopt_names import IPOPT_OPTION_NAMES

    bare = key.removeprefix("ipopt.")
    first = [f"ipopt.{bare}"] if bare in IPOPT_OPTION_NAMES and bare != key else []
    ipopt = [f"ipopt.{n}" for n in near_matches(bare, IPOPT_OPTION_NAMES)]
    casadi = near_matches(key, {*ca.nlpsol_options("ipopt"),
                                *re.findall(r'^> "([A-Za-z0-9_.]+)"', message, flags=re.M)})
    return list(dict.fromkeys(first + ipopt + casadi))[:3]


class Solvers:
    """IPOPT solvers of a problem, cached on it.

    One NLP serves both problems: the limit scale s (an NLP parameter of the problem)
    becomes a variable and the objective is ``w_cost cost + w_scale s``. The cost
    problem fixes s by its bounds (IPOPT removes fixed variables) with weights (1, 0);
    the companion "minimise s" uses (0, 1). The solvers of the :data:`SOLVER_KINDS`
    (``"cold"``: the defaults; ``"warm"``: warm-started multipliers, small initial
    barrier; ``"feasible"``: the same, monotone barrier) are built lazily and share
    one set of derivative Functions (exact Hessian of the Lagrangian, constraint
    Jacobian, gradient), assembled from per-sample kernels
    (:func:`bipedopt.optimize.kernels.kernel_derivatives`, reused across the problems
    that share samples), and one oracle of f and g: a further solver costs little.
    """

    def __init__(self, problem: GaitProblem, ipopt: dict):
        self.problem = problem
        self.ipopt = dict(ipopt)
        self.key = tuple(sorted(ipopt.items()))

    def _get(self, kind: str):
        cache = self.problem._solvers
        if (kind, self.key) not in cache:
            _limit_blas_threads()
            if "derivatives" not in cache:
                from bipedopt.optimize.kernels import kernel_derivatives

                cache["derivatives"] = kernel_derivatives(self.problem)
            limit = _IterationLimit()
            opts = {**DEFAULT_IPOPT, **SOLVER_KINDS[kind], **self.ipopt,
                    "iteration_callback": limit,
                    "iteration_callback_step": CALLBACK_STEP, "calc_lam_p": False,
                    **cache["derivatives"]}
            if "oracle" not in cache:
                cache["oracle"] = self._oracle()
            solver = ca.nlpsol(f"gait_{kind}", "ipopt", cache["oracle"], opts)
            cache[kind, self.key] = (solver, limit)
        return cache[kind, self.key]

    def _oracle(self) -> ca.Function:
        """The oracle of f and g of the (x, s) NLP: one SX Function of the problem, in MX.

        IPOPT needs only f and g besides the derivatives; nlpsol on the expressions would
        build its oracle's SX Functions anew for every solver.
        """
        nlp = self.problem.nlp
        v, s = nlp["p"][0], nlp["p"][1]
        w = ca.SX.sym("w", 2)
        x, p = ca.vertcat(nlp["x"], s), ca.vertcat(v, w)
        fg = ca.Function("nlp_fg", [x, p], [w[0] * nlp["f"] + w[1] * s, nlp["g"]])
        X, P = ca.MX.sym("x", x.shape[0]), ca.MX.sym("p", p.shape[0])
        return ca.Function("nlp", [X, P], fg(X, P), ["x", "p"], ["f", "g"])

    def _solve(self, x0, v, weights, s_bounds, s0, dual=None, limit=None,
               kind=None) -> Result:
        pr = self.problem
        kw = {"x0": np.r_[x0, s0], "lbx": np.r_[pr.lbx, s_bounds[0]],
              "ubx": np.r_[pr.ubx, s_bounds[1]], "lbg": pr.lbg, "ubg": pr.ubg,
              "p": [v, *weights]}
        kind = kind or ("cold" if dual is None else "warm")
        if dual is not None:
            kw["lam_x0"], kw["lam_g0"] = np.r_[dual[0], 0.0], dual[1]
        solver, cap = self._get(kind)
        cap.limit, cap.count = (limit or 10**9), 0
        with _deferred_interrupts():
            res = solver(**kw)
        x = np.array(res["x"]).ravel()
        return Result(x[:-1], float(x[-1]), float(res["f"]),
                      np.array(res["lam_x"]).ravel()[:-1], np.array(res["lam_g"]).ravel(),
                      dict(solver.stats()))

    def solve_cost(self, x0, v, scale, dual=None, kind=None) -> Result:
        """Minimise the cost at limit scale ``scale`` (``dual``: warm-start multipliers)."""
        return self._solve(x0, v, (1.0, 0.0), (scale, scale), scale, dual, COST_ITERATIONS,
                           kind)

    def solve_scale(self, x0, v, scale0, dual=None, kind=None) -> Result:
        """The companion problem: the smallest limit scale (``result.scale``)."""
        return self._solve(x0, v, (0.0, 1.0), (1e-3, 1e3), scale0, dual, kind=kind)
