"""Derivatives of a refined NLP composed from those of the NLP it refines.

Certification adds constraint-only samples (:attr:`ProblemOptions.extra_samples`), and
each new set of samples is a new NLP. Generating its exact Hessian of the Lagrangian
from scratch takes as long as for the first NLP (heel-toe: 1.6 s, 1.2 M SX
instructions). But the refined NLP keeps every variable and row of the one it refines
(its *root*) and only adds rows (and the lifted variables of the added samples) that do
not enter the cost. So

    H(x, lam) = E H_root(E^T x, R^T lam) E^T + H_added(x, lam_added)

with E and R the 0/1 embeddings of the root's variables and rows, and likewise the
constraint Jacobian and the cost gradient. Only the added rows are differentiated
symbolically (10 samples: 0.2 s); the composed Functions evaluate as fast as generated
ones (heel-toe: Hessian 6.0 vs 5.8 ms).
"""

from __future__ import annotations

import casadi as ca
import numpy as np


def _variables(problem) -> dict[tuple[str, str], int]:
    return {(blk.name, lab): blk.start + k for blk in problem.blocks
            for k, lab in enumerate(blk.labels)}


def _rows(problem) -> dict[tuple[str, str, int], int]:
    return {(row.family, row.label, k): row.start + k for row in problem.rows
            for k in range(row.size)}


def refines(problem, root) -> bool:
    """Whether ``problem`` is ``root`` with samples added after each phase's samples.

    The same robot, gait, knots and options except ``extra_samples``; each phase's
    samples of ``root`` are the first samples of that phase in ``problem`` (so that rows
    and variables with the same labels are the same functions); labels unique.
    """
    from dataclasses import replace

    if problem is root or problem.robot is not root.robot or problem.gait != root.gait:
        return False
    if problem.knots != root.knots or \
            replace(problem.options, extra_samples=()) != replace(root.options, extra_samples=()):
        return False
    for a, b in zip(problem.phases, root.phases, strict=True):
        if a.key != b.key or len(a.quadrature_tau) < len(b.quadrature_tau) or \
                not np.array_equal(a.quadrature_tau[:len(b.quadrature_tau)], b.quadrature_tau):
            return False
    return len(_variables(problem)) == problem.nx and len(_rows(problem)) == problem.ng \
        and len(_variables(root)) == root.nx and len(_rows(root)) == root.ng


def composed_derivatives(problem, root, derivatives: dict) -> dict[str, ca.Function]:
    """``hess_lag``, ``jac_g`` and ``grad_f`` of ``problem``'s IPOPT NLP from ``root``'s.

    ``derivatives`` are the root's Functions as an IPOPT solver of
    :class:`bipedopt.optimize.solve._Solvers` uses them: variables ``(x, s)``,
    parameters ``(v, w_cost, w_scale)``, objective ``w_cost cost + w_scale s``. Requires
    :func:`refines`.
    """
    var, row = _variables(problem), _rows(problem)
    ix = np.empty(root.nx, dtype=int)
    for key, i in _variables(root).items():
        ix[i] = var[key]
    ir = np.empty(root.ng, dtype=int)
    for key, i in _rows(root).items():
        ir[i] = row[key]
    added = np.setdiff1d(np.arange(problem.ng), ir)
    nx, ng = problem.nx, problem.ng

    # the added rows, differentiated symbolically (variables (x, s) as in _Solvers)
    nlp = problem.nlp
    v, s = nlp["p"][0], nlp["p"][1]
    w = ca.SX.sym("w", 2)
    xs, ps = ca.vertcat(nlp["x"], s), ca.vertcat(v, w)
    g_add = nlp["g"][added.tolist()]
    lam = ca.SX.sym("lam", added.size)
    h_add = ca.Function("hess_added", [xs, ps, lam],
                        [ca.triu(ca.hessian(ca.dot(lam, g_add), xs)[0])])
    j_add = ca.Function("jac_added", [xs, ps], [g_add, ca.jacobian(g_add, xs)])

    def embed(rows, cols, shape):
        return ca.DM(ca.Sparsity.triplet(*shape, list(rows), list(cols)), 1.0)

    E = embed([*ix.tolist(), nx], range(root.nx + 1), (nx + 1, root.nx + 1))  # (x, s)
    R = embed(ir, range(root.ng), (ng, root.ng))
    A = embed(added, range(added.size), (ng, added.size))
    X, P = ca.MX.sym("x", nx + 1), ca.MX.sym("p", 3)
    LF, LG = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", ng)
    x_root = ca.vertcat(X[ix.tolist()], X[nx])
    H = ca.mtimes([E, derivatives["hess_lag"](x_root, P, LF, LG[ir.tolist()]), E.T]) \
        + h_add(X, P, LG[added.tolist()])
    g_root, J_root = derivatives["jac_g"](x_root, P)
    g_new, J_new = j_add(X, P)
    f, grad = derivatives["grad_f"](x_root, P)
    return {
        "hess_lag": ca.Function("nlp_hess_l", [X, P, LF, LG], [ca.triu(H)],
                                ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"]),
        # (IPOPT's interface copies g and the gradient as dense vectors)
        "jac_g": ca.Function("nlp_jac_g", [X, P],
                             [ca.densify(ca.mtimes(R, g_root) + ca.mtimes(A, g_new)),
                              ca.mtimes([R, J_root, E.T]) + ca.mtimes(A, J_new)],
                             ["x", "p"], ["g", "jac_g_x"]),
        "grad_f": ca.Function("nlp_grad_f", [X, P], [f, ca.densify(ca.mtimes(E, grad))],
                              ["x", "p"], ["f", "grad_f_x"]),
    }
