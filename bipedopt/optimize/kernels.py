"""Exact derivatives of a gait NLP, assembled from per-sample kernels.

With the lifted transcription (:attr:`ProblemOptions.lifted`) every constraint sample's
rows and its term of the cost depend on a few variables only: that sample's spline
values, closed-chain angles and wrenches, and d. The samples of one phase are the same
function of their own variables (the row bounds carry what differs, such as the
clearance taper), so one *kernel* per phase and sample kind, differentiated once,
serves all of them:

    L(x, lam) = sum_k [lam_k^T g_k(P_k x) + w_k e_k(P_k x)] + lam_r^T g_r(x)

with P_k the 0/1 selection of sample k's variables, w_k its quadrature weight, e_k its
cost term (:attr:`GaitProblem.cost_terms`) and g_r the remaining rows (impacts,
boundaries, spline ties), differentiated as one expression. The Hessian, the constraint
Jacobian and the cost gradient are each kernel's, mapped over its samples
(``Function.map``) and scattered into the NLP's sparsity by one constant sparse matrix.

Kernels are recognised by their expression (two samples share one when their
Functions, with generic inputs, serialize alike), not by what the builder meant, and
kept in a process-wide cache: a refined NLP (certification's added samples) and every
problem of the same gait reuse them. Differentiating each kernel once is much cheaper
than differentiating the whole expression, and the values are those of CasADi's
derivatives of that expression to rounding (tested).

Each kernel is also compiled to machine code once per machine, in the background, and
kept on disk (:mod:`bipedopt.optimize.compiled`): with the compiled kernels an IPOPT
iteration evaluates machine code, and nothing is differentiated at all. The compiled
code computes the same bits.
"""

from __future__ import annotations

import re
import time
from collections import OrderedDict
from dataclasses import dataclass

import casadi as ca
import numpy as np

from bipedopt.optimize import compiled
from bipedopt.optimize.compiled import differentiate

SAMPLE_LABEL = re.compile(r"^(\w+\[\d+\])")
"""A row label that starts with a sample label, e.g. ``"ss[3] right toe"``."""

KERNELS_KEPT = 64
"""Differentiated kernels kept by the process (least recently used dropped first)."""

_KERNELS: OrderedDict[str, _Kernel] = OrderedDict()


@dataclass
class _Kernel:
    """The derivatives of one kernel ``out(xl, v)``: ``nr`` rows, then a cost term if any.

    ``hess``: (xl, v, lam) -> triu of the Hessian of lam^T out; ``jac``: (xl, v) ->
    (rows, d rows / d xl), None without rows; ``grad``: (xl, v) -> (term, d term / d xl),
    None without a cost term. Each is CasADi's SX Function, or the same compiled
    (:mod:`bipedopt.optimize.compiled`) once its library is in the cache.
    """

    nr: int
    hess: ca.Function
    jac: ca.Function | None
    grad: ca.Function | None
    name: str  # compiled.kernel_name of its signature
    signature: str
    compile: bool  # worth compiling (not the spline ties: each refined NLP has its own)
    compiled: bool = False  # its Functions are the compiled ones

    def upgrade(self) -> bool:
        """Use the compiled Functions if they are now in the cache; True if still missing."""
        if self.compiled or not (self.compile and compiled.enabled()):
            return False
        fns = compiled.load(self.name)
        if fns is None:
            return True
        for attr, fn in fns.items():
            if (fn is None) != (getattr(self, attr) is None) or fn is not None and \
                    fn.sparsity_out(fn.n_out() - 1) != getattr(self, attr).sparsity_out(
                        fn.n_out() - 1):
                return False  # (not this kernel's: kept on the virtual machine)
        self.hess, self.jac, self.grad = fns["hess"], fns["jac"], fns["grad"]
        self.compiled = True
        return False


@dataclass
class _Group:
    """Rows (and a cost term) that one kernel evaluates, with its variables."""

    rows: list[int]
    idx: list[int]  # the variables (x, s) it depends on, ascending
    weight: float | None  # the quadrature weight of its cost term (None: no term)
    function: ca.Function  # (xl, v) -> out, on the NLP's own symbols
    compile: bool = True  # worth compiling (see _Kernel)


def _kernel(group: _Group) -> tuple[str, _Kernel]:
    """The group's kernel, cached by its signature.

    The signature: the number of rows, whether a cost term follows, and its Function
    with generic inputs, serialized.
    """
    f, nr = group.function, len(group.rows)
    x, v = ca.SX.sym("x", f.size1_in(0)), ca.SX.sym("v")
    primal = ca.Function("kernel", [x, v], f.call([x, v]))
    signature = f"{nr} {'cost' if group.weight is not None else 'rows'} " + \
        primal.serialize()
    if signature in _KERNELS:
        _KERNELS.move_to_end(signature)
        return signature, _KERNELS[signature]
    name = compiled.kernel_name(signature)
    shape = (f.size1_in(0), nr, group.weight is not None)
    fns = compiled.load(name, shape) if group.compile else None
    kern = _Kernel(nr=nr, **(fns or differentiate(signature)), name=name,
                   signature=signature, compile=group.compile, compiled=fns is not None)
    _KERNELS[signature] = kern
    while len(_KERNELS) > KERNELS_KEPT:
        _KERNELS.popitem(last=False)
    return signature, kern


def _groups(problem, X: ca.SX) -> list[_Group]:
    """The NLP's rows and cost terms as groups: one per sample, the spline ties, the rest."""
    g, v = problem.nlp["g"], problem.nlp["p"][0]
    by_label: dict[str, list[int]] = {}
    spline, rest = [], []
    for r in problem.rows:
        m = SAMPLE_LABEL.match(r.label)
        rows = list(range(r.start, r.start + r.size))
        if r.family == "spline":  # (per-sample basis constants: no two alike)
            spline.extend(rows)
        elif m and m.group(1) in problem.cost_terms:
            by_label.setdefault(m.group(1), []).extend(rows)
        else:
            rest.extend(rows)
    sparsity = ca.jacobian_sparsity(g, X).T  # column j: the variables of row j
    colind, var = sparsity.colind(), sparsity.row()
    xs = ca.vertsplit(X)

    def group(rows, term=None, weight=None, compile=True) -> _Group:
        idx = {var[k] for j in rows for k in range(colind[j], colind[j + 1])}
        outs = [g[rows]] if rows else []
        if term is not None:
            idx |= set(ca.jacobian_sparsity(term, X).get_col())
            outs.append(term)
        idx = sorted(idx)
        xl = ca.vertcat(*(xs[i] for i in idx)) if idx else ca.SX(0, 1)
        return _Group(rows, idx, weight, ca.Function("group", [xl, v], [ca.vertcat(*outs)]),
                      compile)

    groups = [group(by_label.get(label, []), term, w)
              for label, (w, term) in problem.cost_terms.items()]
    if spline:
        groups.append(group(spline, compile=False))
    if rest:
        groups.append(group(rest))
    return groups


def _scatter(parts, shape) -> ca.MX:
    """Sum the nonzero vectors ``parts`` [(values, rows, cols, weights)] into one matrix."""
    R = np.concatenate([p[1] for p in parts]).astype(int)
    C = np.concatenate([p[2] for p in parts]).astype(int)
    W = np.concatenate([p[3] for p in parts])
    sp = ca.Sparsity.triplet(shape[0], shape[1], R.tolist(), C.tolist())
    # the position of each (row, col) among sp's nonzeros (column-major, rows ascending)
    colind, rows = np.array(sp.colind()), np.array(sp.row())
    lin = np.repeat(np.arange(shape[1]), np.diff(colind)) * shape[0] + rows
    pos = np.searchsorted(lin, C * shape[0] + R)
    S = ca.DM(ca.Sparsity.triplet(sp.nnz(), pos.size, pos.tolist(), list(range(pos.size))),
              W)
    return ca.MX(sp, ca.mtimes(S, ca.vertcat(*(ca.vec(p[0]) for p in parts))))


def _members(problem) -> dict[str, tuple[_Kernel, list[_Group]]]:
    """The problem's kernels by signature, each with the groups it evaluates, in order."""
    X = ca.vertcat(problem.nlp["x"], problem.nlp["p"][1])
    members: dict[str, tuple[_Kernel, list[_Group]]] = {}
    for grp in _groups(problem, X):
        key, kern = _kernel(grp)
        members.setdefault(key, (kern, []))[1].append(grp)
    return members


def _compile_missing(kernels: list[_Kernel], wait: bool = False) -> None:
    """Start compiling those of ``kernels`` not compiled yet (``wait``: and take them up)."""
    if compiled.compile_kernels([(k.name, k.signature) for k in kernels if k.upgrade()],
                                wait=wait):
        for kern in kernels:
            kern.upgrade()


def kernel_derivatives(problem, wait: bool = False) -> dict[str, ca.Function]:
    """``hess_lag``, ``jac_g`` and ``grad_f`` of ``problem``'s IPOPT NLP, from kernels.

    The NLP is that of :class:`bipedopt.optimize.solve._Solvers`: variables ``(x, s)``,
    parameters ``(v, w_cost, w_scale)``, objective ``w_cost cost + w_scale s`` (the
    cost as ``sum(w * e)`` over :attr:`GaitProblem.cost_terms`, which must cover it).
    Kernels compiled in the cache are used; those not yet compiled start compiling in
    the background (``wait``: this call waits for them, and uses them).
    """
    nlp = problem.nlp
    if not problem.cost_terms and ca.depends_on(nlp["f"], nlp["x"]):
        raise ValueError("the problem's cost has no cost_terms: its derivatives would miss "
                         "it (build the problem with build_problem)")
    nX, ng = nlp["x"].shape[0] + 1, nlp["g"].shape[0]  # (variables (x, s))
    members = _members(problem)
    _compile_missing([kern for kern, _ in members.values()], wait)

    Xm, Pm = ca.MX.sym("x", nX), ca.MX.sym("p", 3)
    LF, LG = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", ng)
    hess, jac, gval, grad, fval = [], [], [], [], []
    for kern, grps in members.values():
        N, nl, nr = len(grps), len(grps[0].idx), kern.nr
        XL = ca.reshape(Xm[[i for gr in grps for i in gr.idx]], nl, N)
        idx = np.array([gr.idx for gr in grps], dtype=int).reshape(N, nl)
        rows = np.array([gr.rows for gr in grps], dtype=int).reshape(N, nr)
        lam = [ca.reshape(LG[rows.ravel().tolist()], nr, N)] if nr else []
        if kern.grad is not None:
            w = np.array([gr.weight for gr in grps])
            lam.append(LF * Pm[1] * ca.DM(w).T)
        H = kern.hess.map(N)(XL, Pm[0], ca.vertcat(*lam))
        hr, hc = (np.array(a, dtype=int) for a in kern.hess.sparsity_out(0).get_triplet())
        hess.append((H.nz[:], idx[:, hr].ravel(), idx[:, hc].ravel(), np.ones(N * hr.size)))
        if kern.jac is not None:
            out, J = kern.jac.map(N)(XL, Pm[0])
            jr, jc = (np.array(a, dtype=int) for a in kern.jac.sparsity_out(1).get_triplet())
            jac.append((J.nz[:], rows[:, jr].ravel(), idx[:, jc].ravel(), np.ones(N * jr.size)))
            gval.append((ca.vec(out), rows.ravel(), np.zeros(N * nr), np.ones(N * nr)))
        if kern.grad is not None:
            e, G = kern.grad.map(N)(XL, Pm[0])
            gc = np.array(kern.grad.sparsity_out(1).get_triplet()[1], dtype=int)
            grad.append((G.nz[:], idx[:, gc].ravel(), np.zeros(N * gc.size),
                         np.repeat(w, gc.size)))
            fval.append(ca.mtimes(e, ca.DM(w)))
    f = Pm[2] * Xm[nX - 1] + (Pm[1] * ca.sum1(ca.vertcat(*fval)) if fval else 0)
    e_s = ca.DM(ca.Sparsity.triplet(nX, 1, [nX - 1], [0]), 1.0)
    gradient = Pm[2] * e_s + (Pm[1] * _scatter(grad, (nX, 1)) if grad else 0)
    g = _scatter(gval, (ng, 1)) if gval else ca.MX(ng, 1)
    return {
        "hess_lag": ca.Function("nlp_hess_l", [Xm, Pm, LF, LG], [_scatter(hess, (nX, nX))],
                                ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"]),
        # (IPOPT's interface copies g and the gradient as dense vectors)
        "jac_g": ca.Function("nlp_jac_g", [Xm, Pm], [ca.densify(g), _scatter(jac, (ng, nX))],
                             ["x", "p"], ["g", "jac_g_x"]),
        "grad_f": ca.Function("nlp_grad_f", [Xm, Pm], [f, ca.densify(gradient)],
                              ["x", "p"], ["f", "grad_f_x"]),
    }


def precompile(problems, wait: bool = True, timeout: float = 3600.0) -> dict[str, int]:
    """Compile the kernels of ``problems`` into the cache now (see :mod:`compiled`).

    One background process per problem whose kernels are missing (the NLPs compile side
    by side); ``wait``: until every missing kernel is compiled or has failed (or
    ``timeout`` [s]). Returns the counts ``{"kernels", "compiled", "missing"}`` at the
    end (``missing``: still on the virtual machine, e.g. without a C compiler).
    """
    kernels: dict[str, _Kernel] = {}
    for problem in problems:  # (one compiling process per problem: side by side)
        mine = {key: kern for key, (kern, _) in _members(problem).items() if kern.compile}
        kernels.update(mine)
        _compile_missing(list(mine.values()))
    t0 = time.monotonic()
    pending = [k for k in kernels.values() if k.upgrade()]
    while wait and pending and compiled.enabled() and compiled.compiler() is not None \
            and time.monotonic() - t0 < timeout:
        time.sleep(0.5)
        # (waited for: kernels a process still compiles -- not failed, nor left unstarted
        # by a cache fault)
        pending = [k for k in pending if k.upgrade() and compiled.compiling(k.name)]
    for kern in pending:  # (those that finished since their last look)
        kern.upgrade()
    missing = sum(not k.compiled for k in kernels.values())
    return {"kernels": len(kernels), "compiled": len(kernels) - missing, "missing": missing}
