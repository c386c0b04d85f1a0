"""Clamped cubic splines and the composite Gauss-Lobatto rule (paper §4.1.2).

References are independent of the code under test: scipy's ``CubicSpline`` with
clamped end slopes (a different algorithm: a banded solve for the second
derivatives) and exact integrals of polynomials.
"""

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from bipedopt.exceptions import ParameterError
from bipedopt.gait.splines import basis, evaluate, lobatto, refine_parameters

KNOTS = (2, 3, 4, 7)


def _reference(n, p, duration=1.0):
    """scipy clamped spline through the knot values, slopes given in d/dtau."""
    t = np.linspace(0.0, duration, n)
    return CubicSpline(t, p[:n], bc_type=((1, p[n] / duration), (1, p[n + 1] / duration)))


def _tau(rng, n):
    """Random times plus the knots and both ends (branch points of the basis)."""
    return np.concatenate([[0.0, 1.0], np.linspace(0.0, 1.0, n), rng.uniform(0.0, 1.0, 40)])


def _rel(a, b):
    return np.abs(np.asarray(a) - b).max() / max(np.abs(b).max(), 1e-300)


# -- basis / evaluate ----------------------------------------------------------------------


@pytest.mark.parametrize("n", KNOTS)
def test_basis_matches_scipy_clamped_spline(n, rng):
    tau = _tau(rng, n)
    for _ in range(5):
        p = rng.normal(size=n + 2) * rng.uniform(0.1, 10.0)
        ref = _reference(n, p)
        E0, E1, E2 = basis(n, tau)
        assert E0.shape == E1.shape == E2.shape == (tau.size, n + 2)
        for order, E in enumerate((E0, E1, E2)):
            assert _rel(E @ p, ref(tau, order)) < 1e-12, f"derivative {order}"


@pytest.mark.parametrize("n", KNOTS)
def test_spline_interpolates_knots_and_end_slopes(n, rng):
    p = rng.normal(size=n + 2)
    y, dy, _ = evaluate(n, p, np.linspace(0.0, 1.0, n))
    np.testing.assert_allclose(y, p[:n], rtol=0, atol=1e-14)
    np.testing.assert_allclose(dy[[0, -1]], p[n:], rtol=0, atol=1e-13)


@pytest.mark.parametrize("n", KNOTS)
def test_evaluate_time_scaling(n, rng):
    """With duration T the derivatives are d/dt of y(t / T) (slopes stored as T dy/dt)."""
    T = 0.37  # [s]
    tau = _tau(rng, n)
    p = rng.normal(size=n + 2)
    ref = _reference(n, p, duration=T)
    for order, value in enumerate(evaluate(n, p, tau, duration=T)):
        assert _rel(value, ref(T * tau, order)) < 1e-12, f"derivative {order}"


def test_evaluate_many_splines_at_once(rng):
    n, k = 4, 3
    P = rng.normal(size=(n + 2, k))
    tau = rng.uniform(0.0, 1.0, 10)
    y, dy, ddy = evaluate(n, P, tau, duration=2.0)
    assert y.shape == (10, k)
    for j in range(k):
        ref = _reference(n, P[:, j], duration=2.0)
        for order, value in enumerate((y, dy, ddy)):
            assert _rel(value[:, j], ref(2.0 * tau, order)) < 1e-12


@pytest.mark.parametrize("n", [1, 0, -3, 2.5])
def test_basis_rejects_bad_knot_count(n):
    with pytest.raises(ParameterError, match=r"knots = .* is invalid: it must be an integer >= 2"):
        basis(n, [0.5])
    with pytest.raises(ParameterError, match=r"knots = .* must be an integer >= 2"):
        evaluate(n, np.zeros(4), [0.5])


def test_basis_outside_unit_interval_extrapolates_or_raises(rng):
    n = 4
    p = rng.normal(size=n + 2)
    ref = _reference(n, p)
    try:
        E0, _, _ = basis(n, [-1e-3])
    except ParameterError:
        return
    assert _rel(E0 @ p, ref(-1e-3)) < 1e-12


# -- nested refinement ----------------------------------------------------------------------


@pytest.mark.parametrize("n", KNOTS)
def test_refine_parameters_keeps_the_function(n, rng):
    tau = _tau(rng, 4 * n)
    p = rng.normal(size=n + 2)
    fine = refine_parameters(n, p)
    assert fine.shape == (2 * n - 1 + 2,)
    coarse = evaluate(n, p, tau, duration=0.8)
    refined = evaluate(2 * n - 1, fine, tau, duration=0.8)
    assert _rel(refined[0], coarse[0]) < 1e-13
    for order in (1, 2):
        assert _rel(refined[order], coarse[order]) < 1e-12, f"derivative {order}"


@pytest.mark.parametrize("n", KNOTS)
def test_refining_twice_nests(n, rng):
    """n -> 2n-1 -> 4n-3: the knot values are the coarse spline at the finest knots."""
    p = rng.normal(size=n + 2)
    twice = refine_parameters(2 * n - 1, refine_parameters(n, p))
    m = 4 * n - 3
    assert twice.shape == (m + 2,)
    ref = _reference(n, p)
    np.testing.assert_allclose(twice[:m], ref(np.linspace(0.0, 1.0, m)), rtol=0, atol=1e-13)
    np.testing.assert_array_equal(twice[m:], p[n:])
    tau = _tau(rng, m)
    for order, value in enumerate(evaluate(m, twice, tau)):
        assert _rel(value, ref(tau, order)) < 1e-12, f"derivative {order}"


def test_refine_parameters_of_several_splines(rng):
    P = rng.normal(size=(5, 3))  # n = 3, three coordinates
    fine = refine_parameters(3, P)
    assert fine.shape == (7, 3)
    for j in range(3):
        np.testing.assert_allclose(fine[:, j], refine_parameters(3, P[:, j]), atol=1e-15)


# -- composite Gauss-Lobatto ----------------------------------------------------------------

LOBATTO = [(n, m) for n in (2, 3, 4, 5) for m in (2, 3, 4, 5, 8)]


def _poly_integral(coef):
    """Exact integral over [0, 1] of sum_k coef[k] t^k."""
    return sum(c / (k + 1) for k, c in enumerate(coef))


@pytest.mark.parametrize(("n", "m"), LOBATTO)
def test_lobatto_nodes_and_weights(n, m):
    quad = lobatto(n, m)
    assert quad.tau.shape == quad.weights.shape == ((n - 1) * (m - 1) + 1,)
    assert quad.tau[0] == 0.0 and quad.tau[-1] == 1.0
    assert np.all(np.diff(quad.tau) > 0)
    assert np.all(quad.weights > 0)
    assert abs(quad.weights.sum() - 1.0) < 1e-14
    knots = np.linspace(0.0, 1.0, n)  # the knots are nodes (constraint samples there)
    assert np.abs(quad.tau[:: m - 1] - knots).max() < 1e-15


@pytest.mark.parametrize(("n", "m"), LOBATTO)
def test_lobatto_exact_for_degree_2m_minus_3_per_interval(n, m, rng):
    """Exact for a global polynomial plus truncated powers (t - t_j)_+^p at the knots.

    The truncated powers differ on every knot interval, so this checks exactness
    interval by interval (p = 2 m - 3).
    """
    quad = lobatto(n, m)
    knots = np.linspace(0.0, 1.0, n)
    p = 2 * m - 3
    coef = rng.normal(size=p + 1)
    c = rng.normal(size=n - 1)
    f = np.polynomial.polynomial.polyval(quad.tau, coef)
    exact = _poly_integral(coef)
    for cj, tj in zip(c, knots[:-1], strict=True):
        f = f + cj * np.clip(quad.tau - tj, 0.0, None) ** p
        exact += cj * (1.0 - tj) ** (p + 1) / (p + 1)
    assert abs(quad.weights @ f - exact) / max(abs(exact), 1.0) < 1e-13


@pytest.mark.parametrize(("n", "m"), LOBATTO)
def test_lobatto_per_interval_degree_is_exactly_2m_minus_3(n, m):
    """((t - t_{n-2})_+ / h)^p on the last interval: exact for p = 2m-3, not for 2m-2."""
    quad = lobatto(n, m)
    h = 1.0 / (n - 1)
    s = np.clip(quad.tau - (1.0 - h), 0.0, None) / h
    for p, exact in ((2 * m - 3, True), (2 * m - 2, False)):
        error = abs(quad.weights @ s**p - h / (p + 1)) / h
        assert (error < 1e-13) if exact else (error > 1e-10), (p, error)


@pytest.mark.parametrize("m", [2, 3, 4, 5, 8])
def test_lobatto_monomials_on_one_interval(m):
    """t^k for k <= 2m-3 exact, t^(2m-2) not (the rule's degree is exactly 2m-3)."""
    quad = lobatto(2, m)
    for k in range(2 * m - 2):
        assert abs(quad.weights @ quad.tau**k - 1.0 / (k + 1)) < 1e-14, k
    k = 2 * m - 2
    assert abs(quad.weights @ quad.tau**k - 1.0 / (k + 1)) > 1e-10


@pytest.mark.parametrize("n", [7, 15])
def test_lobatto_last_node_is_exactly_one(n):
    assert lobatto(n, 5).tau[-1] == 1.0


@pytest.mark.parametrize("m", [1, 0])
def test_lobatto_rejects_too_few_nodes(m):
    with pytest.raises(ParameterError, match=r"nodes_per_interval = .* must be an integer >= 2"):
        lobatto(3, m)


def test_lobatto_rejects_one_knot():
    with pytest.raises(ParameterError, match=r"knots"):
        lobatto(1, 5)


def test_lobatto_rejects_non_integer_nodes():
    with pytest.raises(ParameterError, match=r"nodes_per_interval"):
        lobatto(3, 2.5)


def _scalar_basis(n, tau):
    """The basis sample by sample in Python floats (the loop :func:`basis` vectorizes)."""
    from bipedopt.gait.splines import _knot_slopes

    h = 1.0 / (n - 1)
    M = _knot_slopes(n)
    E = [np.zeros((len(tau), n + 2)) for _ in range(3)]
    for row, t in enumerate(tau):
        k = min(int(np.floor(t / h)), n - 2) if t < 1.0 else n - 2
        s = (t - k * h) / h
        h00, h10 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s
        h01, h11 = -2 * s**3 + 3 * s**2, s**3 - s**2
        d00, d10 = 6 * s**2 - 6 * s, 3 * s**2 - 4 * s + 1
        d01, d11 = -6 * s**2 + 6 * s, 3 * s**2 - 2 * s
        e00, e10, e01, e11 = 12 * s - 6, 6 * s - 4, -12 * s + 6, 6 * s - 2
        for E_, (b00, b10, b01, b11), scale in ((E[0], (h00, h10, h01, h11), 1.0),
                                                (E[1], (d00, d10, d01, d11), 1.0 / h),
                                                (E[2], (e00, e10, e01, e11), 1.0 / h**2)):
            E_[row, k] += scale * b00
            E_[row, k + 1] += scale * b01
            E_[row] += scale * h * (b10 * M[k] + b11 * M[k + 1])
    return E


@pytest.mark.parametrize("n", [2, 3, 4, 7])
def test_the_vectorized_basis_is_the_scalar_one_to_the_last_bit(rng, n):
    """The NLP's constant matrices must not move by a rounding (IPOPT's path would):
    Lobatto nodes, uniform grids, random times, the ends, and no sample at all."""
    taus = [lobatto(n, 7).tau, lobatto(n, 9).tau, np.linspace(0.0, 1.0, 333),
            rng.uniform(0.0, 1.0, 500), np.array([0.0, 1.0, 0.5, 1.0 - 1e-16, 1e-300]),
            np.zeros(0)]
    for tau in taus:
        for got, ref in zip(basis(n, tau), _scalar_basis(n, tau.tolist()), strict=True):
            np.testing.assert_array_equal(got, ref)
