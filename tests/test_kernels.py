"""Exact derivatives assembled from per-sample kernels (bipedopt.optimize.kernels).

Reference: the derivative Functions CasADi generates from the whole NLP expression
(an IPOPT solver's ``nlp_hess_l``, ``nlp_jac_g``, ``nlp_grad_f``), compared densely at a
random point with random multipliers, to 1e-12 of the largest entry.
"""

from collections import OrderedDict

import casadi as ca
import numpy as np
import pytest

from bipedopt.optimize import kernels
from bipedopt.optimize.guess import initial_guess
from bipedopt.optimize.kernels import kernel_derivatives
from bipedopt.optimize.problem import ProblemOptions, build_problem

EXTRA = (("ds", 0.03), ("ss", 0.43), ("ds", 0.5), ("ss", 0.61))


def _generated(problem) -> dict[str, ca.Function]:
    """CasADi's derivatives of the NLP of ``_Solvers`` (variables (x, s), p (v, w))."""
    nlp = problem.nlp
    v, s = nlp["p"][0], nlp["p"][1]
    w = ca.SX.sym("w", 2)
    solver = ca.nlpsol("reference", "ipopt",
                       {"x": ca.vertcat(nlp["x"], s), "p": ca.vertcat(v, w),
                        "f": w[0] * nlp["f"] + w[1] * s, "g": nlp["g"]},
                       {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes"})
    return {name: solver.get_function(f"nlp_{fn}") for name, fn in
            (("hess_lag", "hess_l"), ("jac_g", "jac_g"), ("grad_f", "grad_f"))}


def _assert_equal_derivatives(problem, rng, v=0.6):
    ours, ref = kernel_derivatives(problem), _generated(problem)
    x = np.r_[initial_guess(problem, v) + 0.01 * rng.standard_normal(problem.nx), 1.1]
    p = [v, 0.8, 0.3]  # v, cost weight, limit-scale weight
    lam_g = rng.standard_normal(problem.ng)
    for name, args in (("hess_lag", (x, p, 0.7, lam_g)), ("jac_g", (x, p)), ("grad_f", (x, p))):
        a, b = ours[name](*args), ref[name](*args)
        for ai, bi in zip(a if isinstance(a, tuple) else [a], b if isinstance(b, tuple) else [b],
                          strict=True):
            A, B = np.array(ca.densify(ai)), np.array(ca.densify(bi))
            assert A.shape == B.shape
            np.testing.assert_allclose(A, B, rtol=0, atol=1e-12 * max(1.0, np.abs(B).max()),
                                       err_msg=name)
    # IPOPT's interface copies g and the cost gradient as dense vectors
    assert ours["grad_f"].sparsity_out(1).is_dense()
    assert ours["jac_g"].sparsity_out(0).is_dense()


@pytest.mark.parametrize("gait", [pytest.param("heel-toe", marks=pytest.mark.slow),
                                  "flat-foot"])
@pytest.mark.parametrize("options", [ProblemOptions(),
                                     pytest.param(ProblemOptions(lift_dynamics=True),
                                                  marks=pytest.mark.slow),
                                     pytest.param(ProblemOptions(extra_samples=EXTRA),
                                                  marks=pytest.mark.slow)],
                         ids=["default", "lifted dynamics", "added samples"])
def test_kernel_derivatives_equal_the_generated_ones(gait, options, hydroid, rng):
    _assert_equal_derivatives(build_problem(gait, robot=hydroid, options=options), rng)


@pytest.mark.slow
def test_kernel_derivatives_of_a_transcription_without_kernels(hydroid, rng):
    """Not lifted, each sample depends on its whole phase (no two samples alike): every
    group is its own kernel, and the derivatives are still the NLP's."""
    options = ProblemOptions(lifted=False, nodes_per_interval=2, ds_nodes_per_interval=2)
    _assert_equal_derivatives(build_problem("heel-toe", robot=hydroid, knots=(3, 3),
                                            options=options, distribution="paper"), rng)


@pytest.mark.parametrize("gait", ["heel-toe", "flat-foot"])
def test_the_cost_terms_sum_to_the_cost(gait, hydroid, rng):
    problem = build_problem(gait, robot=hydroid)
    x = initial_guess(problem, 0.7) + 0.01 * rng.standard_normal(problem.nx)
    terms = ca.Function("terms", [problem.nlp["x"], problem.nlp["p"]],
                        [ca.vertcat(*(e for _, e in problem.cost_terms.values()))])
    w = np.array([w for w, _ in problem.cost_terms.values()])
    cost = float(problem.functions["cost"](x, [0.7, 1.0]))
    assert w @ np.array(terms(x, [0.7, 1.0])).ravel() == pytest.approx(cost, rel=1e-13)
    n_samples = sum(len(lay.quadrature_tau) for lay in problem.phases)
    assert len(problem.cost_terms) == n_samples


@pytest.mark.slow
def test_samples_alike_share_a_kernel_and_refined_problems_reuse_them(monkeypatch, hydroid):
    """The heel-toe NLP's 30 samples are 6 kernels (each phase's first, last and inner
    samples), besides its spline ties and its other rows; an NLP with added samples
    differentiates only its own spline ties."""
    monkeypatch.setattr(kernels, "_KERNELS", OrderedDict())
    kernel_derivatives(build_problem("heel-toe", robot=hydroid))
    assert len(kernels._KERNELS) == 6 + 2
    kernel_derivatives(build_problem("heel-toe", robot=hydroid,
                                     options=ProblemOptions(extra_samples=EXTRA)))
    assert len(kernels._KERNELS) == 6 + 2 + 1


def test_a_cost_without_its_terms_is_refused(hydroid):
    from dataclasses import replace

    problem = replace(build_problem("heel-toe", robot=hydroid), cost_terms={})
    with pytest.raises(ValueError, match="cost_terms"):
        kernel_derivatives(problem)
