"""Derivatives of a refined NLP composed from its root's (bipedopt.optimize.compose).

Reference: the derivative Functions CasADi generates for the refined NLP itself (the
IPOPT solver's ``nlp_hess_l``, ``nlp_jac_g``, ``nlp_grad_f``), compared densely at a
random point with random multipliers.
"""

import casadi as ca
import numpy as np
import pytest

from bipedopt.optimize.compose import composed_derivatives, refines
from bipedopt.optimize.guess import initial_guess
from bipedopt.optimize.problem import ProblemOptions, build_problem
from bipedopt.optimize.solve import _Solvers

EXTRA = (("ds", 0.03), ("ss", 0.43), ("ds", 0.5), ("ss", 0.61))


def _native(problem):
    _Solvers(problem, {})._get("cold")
    return problem._solvers["derivatives"]


@pytest.mark.parametrize("gait", ["heel-toe", "flat-foot"])
def test_composed_derivatives_equal_the_generated_ones(gait, hydroid, rng):
    root = build_problem(gait, robot=hydroid, options=ProblemOptions(extra_samples=EXTRA[:1]))
    refined = build_problem(gait, robot=hydroid, options=ProblemOptions(extra_samples=EXTRA))
    assert refines(refined, root)
    composed = composed_derivatives(refined, root, _native(root))
    native = _native(refined)
    x = np.r_[initial_guess(refined, 0.6) + 0.01 * rng.standard_normal(refined.nx), 1.1]
    p = [0.6, 0.8, 0.3]  # v, cost weight, limit-scale weight
    lam_g = rng.standard_normal(refined.ng)
    for name, args in (("hess_lag", (x, p, 0.7, lam_g)), ("jac_g", (x, p)), ("grad_f", (x, p))):
        a, b = composed[name](*args), native[name](*args)
        for ai, bi in zip(a if isinstance(a, tuple) else [a], b if isinstance(b, tuple) else [b],
                          strict=True):
            A, B = np.array(ca.densify(ai)), np.array(ca.densify(bi))
            assert A.shape == B.shape
            np.testing.assert_allclose(A, B, rtol=0, atol=1e-12 * max(1.0, np.abs(B).max()))
    # IPOPT's interface copies g and the cost gradient as dense vectors
    assert composed["grad_f"].sparsity_out(1).is_dense()
    assert composed["jac_g"].sparsity_out(0).is_dense()


def test_only_true_refinements_are_composed(hydroid):
    def problem(extra, robot=hydroid, **kw):
        return build_problem("heel-toe", robot=robot,
                             options=ProblemOptions(extra_samples=extra, **kw))

    root = problem(EXTRA[:2])
    assert refines(problem(EXTRA), root)
    # a phase's samples in another order: rows with the same labels sit at other times
    assert not refines(problem((EXTRA[2], EXTRA[1], EXTRA[0], EXTRA[3])), root)
    assert not refines(problem(()), root)  # fewer samples
    assert not refines(root, root)
    assert not refines(problem(EXTRA, clearance_margin=0.01), root)
    assert not refines(problem(EXTRA, robot=hydroid.__class__.hydroid()), root)
