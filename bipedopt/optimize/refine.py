"""Move a solution between problems: nested knot refinement, other distribution modes.

A clamped cubic spline on n uniform knots is exactly a clamped spline on 2 n - 1
knots (:func:`bipedopt.gait.splines.refine_parameters`); more generally the target
knot values are the source spline evaluated at the target knots, with the same
end states. The double-support wrench variables of the target are filled with the
ProxSuite distribution of the transferred motion.
"""

from __future__ import annotations

import numpy as np

from bipedopt.dynamics.distribution import distribute_batch
from bipedopt.exceptions import ParameterError
from bipedopt.gait.splines import basis
from bipedopt.optimize.interrupts import evaluate


def transfer(solution, problem) -> np.ndarray:
    """Decision vector of ``problem`` representing ``solution``'s motion."""
    if solution.gait != problem.gait.name:
        raise ParameterError("initial_guess", f"a {solution.gait} solution",
                             f"a solution of the same gait ({problem.gait.name})")
    from bipedopt.optimize.cache import problem_of

    source, x_src = problem_of(solution)
    return transfer_vector(source, x_src, problem, solution.speed)


def transfer_vector(source, x_src: np.ndarray, target, v: float) -> np.ndarray:
    """Map decision vector ``x_src`` of ``source`` to ``target`` (same gait)."""
    x = np.zeros(target.nx)
    params = evaluate(source.functions["phase_params"], x_src, [v, 1.0])
    for name in ("d", "T_ds", "landing.q"):
        x[target.block(name).slice] = x_src[source.block(name).slice]
    for i, lay in enumerate(target.phases):
        Pm = np.array(params[3 + i])  # rows: coordinates; cols: knots..., T*slopes
        n_src = source.phases[i].n_knots
        key = lay.key
        x[target.block(f"{key}.end_velocity").slice] = \
            x_src[source.block(f"{key}.end_velocity").slice]
        if target.has_block(f"{key}.end"):
            x[target.block(f"{key}.end").slice] = x_src[source.block(f"{key}.end").slice]
        if target.has_block(f"{key}.knots"):
            tau = np.linspace(0.0, 1.0, lay.n_knots)[1:-1]
            E0, _, _ = basis(n_src, tau)
            x[target.block(f"{key}.knots").slice] = (Pm @ E0.T).T.ravel()
    return fill_wrenches(target, target.complete(x, v), v)


WRENCH_DIGITS = 12
"""Decimals of m g kept of the QP wrenches of a start (1e-12 m g = 4.4e-10 N; the QPs are
solved to 1e-10 N). ProxSuite's vectorised arithmetic gives results whose last bits
depend on where its arrays lie in memory (differences of order 1e-17 m g), and IPOPT's
path from a start depends on those bits: rounded, a start and so its solve are the same
from call to call."""


def fill_wrenches(problem, x: np.ndarray, v: float) -> np.ndarray:
    """Set the DS wrench variables of ``x`` to the distribution QP of its motion.

    The lifted blocks are completed before (the samples' motion) and after (the
    torques depend on the wrenches). The wrenches are rounded to :data:`WRENCH_DIGITS`
    decimals of m g, so that a start has the same bits in every process.
    """
    x = problem.complete(x, v)
    blocks = [b for b in problem.blocks if b.name.endswith(".wrench")]
    if not blocks:
        return x
    out = evaluate(problem.functions["samples"], x, [v, 1.0])
    weight = problem.robot.total_mass * 9.81
    for i, lay in enumerate(problem.phases):
        name = f"{lay.key}.wrench"
        if not problem.has_block(name):
            continue
        q, qd, qdd = (np.array(out[5 * i + k]) for k in range(3))
        dists = distribute_batch(problem.robot, q, qd, qdd, lay.contacts)
        lam = np.round(np.concatenate([dd.lam for dd in dists]) / weight, WRENCH_DIGITS)
        blk = problem.block(name)
        x[blk.slice] = np.clip(lam, problem.lbx[blk.slice], problem.ubx[blk.slice])
    return problem.complete(x, v)



def _x_labels(problem) -> dict[tuple[str, str], int]:
    return {(b.name, lab): b.start + k for b in problem.blocks for k, lab in enumerate(b.labels)}


def _g_labels(problem) -> dict[tuple[str, str, int], int]:
    return {(r.family, r.label, k): r.start + k for r in problem.rows for k in range(r.size)}


def carry(source, target, x=None, lam_x=None, lam_g=None, x_default=None):
    """Copy values of ``source``'s variables and rows to the same-labelled ones of ``target``.

    For a ``target`` that only adds constraint samples to ``source`` (certification),
    every old variable and row keeps its label. Variables without a match take
    ``x_default`` (e.g. :func:`transfer_vector`'s consistent point), multipliers 0.

    Returns:
        ``(x, lam_x, lam_g)`` of ``target`` (None where the input is None).
    """
    xs, xt = _x_labels(source), _x_labels(target)
    common = [(xt[k], i) for k, i in xs.items() if k in xt]
    dst_x, src_x = (np.array([c[0] for c in common], dtype=int),
                    np.array([c[1] for c in common], dtype=int))
    out_x = out_lx = out_lg = None
    if x is not None:
        out_x = np.zeros(target.nx) if x_default is None else np.array(x_default, dtype=float)
        out_x[dst_x] = np.asarray(x)[src_x]
    if lam_x is not None:
        out_lx = np.zeros(target.nx)
        out_lx[dst_x] = np.asarray(lam_x)[src_x]
    if lam_g is not None:
        gs, gt = _g_labels(source), _g_labels(target)
        out_lg = np.zeros(target.ng)
        pairs = [(gt[k], i) for k, i in gs.items() if k in gt]
        out_lg[[p[0] for p in pairs]] = np.asarray(lam_g)[[p[1] for p in pairs]]
    return out_x, out_lx, out_lg


def warm_point(source, x, lam_x, lam_g, target, v: float):
    """Primal point and multipliers of ``target`` from a solution of ``source``.

    The same problem: the solution itself. Otherwise the motion is transferred
    (:func:`transfer_vector`) and every same-labelled variable and row is carried over
    (:func:`carry`). Returns ``(x, dual)``, dual = ``(lam_x, lam_g)`` or None when the
    solution has no multipliers.
    """
    if source is target:
        return np.array(x, dtype=float), (None if lam_g is None else (lam_x, lam_g))
    x_default = transfer_vector(source, np.asarray(x), target, v)
    if lam_g is None:
        return x_default, None
    x_t, lx, lg = carry(source, target, x, lam_x, lam_g, x_default)
    return x_t, (lx, lg)
