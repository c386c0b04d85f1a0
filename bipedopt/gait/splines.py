"""Clamped cubic splines on uniform knots, as linear maps of their parameters.

A phase's trajectory of one coordinate is a clamped cubic spline (paper §4.1.2)
on ``n`` uniform knots of normalised time tau = t / T in [0, 1], given by its
``n`` knot values and its two end slopes. In normalised time the spline is a
*constant* linear map of the parameter vector ::

    p = [y_0, ..., y_{n-1}, T * ydot(0), T * ydot(T)]

so the values and derivatives at fixed sample times are ``E0 @ p``,
``E1 @ p / T`` and ``E2 @ p / T**2`` with constant matrices (:func:`basis`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np

from bipedopt.exceptions import ParameterError


def _knot_slopes(n: int) -> np.ndarray:
    """Matrix mapping p (n + 2) to the n knot slopes dy/dtau of the clamped C2 spline."""
    h = 1.0 / (n - 1)
    A = np.zeros((n, n))
    B = np.zeros((n, n + 2))
    A[0, 0] = A[-1, -1] = 1.0
    B[0, n] = 1.0
    B[-1, n + 1] = 1.0
    # C2 continuity: m_{i-1} + 4 m_i + m_{i+1} = 3 (y_{i+1} - y_{i-1}) / h
    for i in range(1, n - 1):
        A[i, i - 1 : i + 2] = (1.0, 4.0, 1.0)
        B[i, i + 1] = 3.0 / h
        B[i, i - 1] = -3.0 / h
    return np.linalg.solve(A, B)


@cache
def _basis(n: int, tau: tuple[float, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    h = 1.0 / (n - 1)
    M = _knot_slopes(n)
    t = np.array(tau, dtype=float)
    rows = np.arange(len(tau))
    # the interval of each sample, and s in [0, 1] on it (as ``k h <= t``)
    k = np.where(t < 1.0, np.minimum(np.floor(t / h).astype(int), n - 2), n - 2)
    s = (t - k * h) / h
    # s**2 and s**3 by Python's own float power (libm pow), elementwise as before; the
    # rest is elementwise IEEE arithmetic in the scalar expressions' order (same bits)
    s2 = np.array([x**2 for x in s.tolist()])
    s3 = np.array([x**3 for x in s.tolist()])
    # Cubic Hermite basis on [k h, (k+1) h] in s in [0, 1].
    h00, h10 = 2 * s3 - 3 * s2 + 1, s3 - 2 * s2 + s
    h01, h11 = -2 * s3 + 3 * s2, s3 - s2
    d00, d10 = 6 * s2 - 6 * s, 3 * s2 - 4 * s + 1
    d01, d11 = -6 * s2 + 6 * s, 3 * s2 - 2 * s
    e00, e10, e01, e11 = 12 * s - 6, 6 * s - 4, -12 * s + 6, 6 * s - 2
    E = []
    for (b00, b10, b01, b11), scale in (
        ((h00, h10, h01, h11), 1.0),
        ((d00, d10, d01, d11), 1.0 / h),
        ((e00, e10, e01, e11), 1.0 / h**2),
    ):
        E_ = np.zeros((len(tau), n + 2))
        E_[rows, k] += scale * b00
        E_[rows, k + 1] += scale * b01
        E_ += scale * h * (b10[:, None] * M[k] + b11[:, None] * M[k + 1])
        E_.setflags(write=False)
        E.append(E_)
    return E[0], E[1], E[2]


def basis(n: int, tau) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Constant matrices giving spline value, d/dtau and d2/dtau2 at normalised times ``tau``.

    Args:
        n: number of knots (>= 2), uniform on [0, 1].
        tau: sample times in [0, 1].

    Returns:
        ``(E0, E1, E2)``, each ``len(tau) x (n + 2)``, acting on
        ``p = [y_0..y_{n-1}, dy/dtau(0), dy/dtau(1)]``.
    """
    _check_count("knots", n, 2)
    tau = np.asarray(tau, dtype=float).ravel()
    if tau.size and (tau.min() < 0.0 or tau.max() > 1.0 or not np.all(np.isfinite(tau))):
        raise ParameterError("tau", f"values in [{tau.min()}, {tau.max()}]",
                             "normalised times in [0, 1]")
    return _basis(int(n), tuple(float(t) for t in tau))


def evaluate(n: int, params: np.ndarray, tau, duration: float = 1.0):
    """Values, first and second time derivatives of splines at ``tau`` (numeric helper).

    Args:
        n: number of knots.
        params: ``(n + 2,)`` or ``(n + 2, k)`` parameters, slopes in d/dtau.
        tau: normalised sample times.
        duration: the phase duration T [s] (derivatives are returned in d/dt).
    """
    E0, E1, E2 = basis(n, tau)
    p = np.asarray(params, dtype=float)
    return E0 @ p, E1 @ p / duration, E2 @ p / duration**2


def refine_parameters(n: int, params: np.ndarray) -> np.ndarray:
    """Parameters of the same spline on ``2 n - 1`` knots (every interval halved).

    The coarse clamped spline is a C2 cubic on the fine knots too, so the fine
    clamped spline interpolating its values with the same end slopes is the
    same function: refinement can only improve an optimum.
    """
    p = np.asarray(params, dtype=float)
    fine = np.linspace(0.0, 1.0, 2 * n - 1)
    E0, _, _ = basis(n, fine)
    return np.concatenate([E0 @ p, p[n:]], axis=0)


@dataclass(frozen=True)
class Quadrature:
    """Composite Gauss-Lobatto rule on the knot intervals of [0, 1].

    Attributes:
        tau: the nodes (sorted, shared interval ends merged), including 0 and 1.
        weights: their weights (sum 1, all positive).
    """

    tau: np.ndarray
    weights: np.ndarray


@cache
def _lobatto(m: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Lobatto nodes and weights on [0, 1] with ``m`` >= 2 nodes."""
    if m == 2:
        return np.array([0.0, 1.0]), np.array([0.5, 0.5])
    P = np.polynomial.legendre.Legendre.basis(m - 1)
    inner = np.sort(P.deriv().roots().real)
    x = np.concatenate([[-1.0], inner, [1.0]])
    w = 2.0 / (m * (m - 1) * P(x) ** 2)
    return (x + 1) / 2, w / 2


def lobatto(n_knots: int, nodes_per_interval: int) -> Quadrature:
    """Composite Gauss-Lobatto quadrature with ``nodes_per_interval`` nodes per knot interval.

    Exact for polynomials of degree ``2 m - 3`` on each interval (m nodes). Every
    node has a positive weight, so the nodes double as constraint samples and
    each per-sample force distribution enters the cost.
    """
    _check_count("knots", n_knots, 2)
    _check_count("nodes_per_interval", nodes_per_interval, 2)
    x, w = _lobatto(int(nodes_per_interval))
    h = 1.0 / (n_knots - 1)
    tau, weights = [0.0], [0.0]
    for k in range(n_knots - 1):
        tau.extend((k + x[1:]) / (n_knots - 1))  # knots land exactly on k / (n - 1)
        weights[-1] += h * w[0]
        weights.extend(h * w[1:])
    tau = np.array(tau)
    tau[-1] = 1.0
    return Quadrature(tau, np.array(weights))


def _check_count(name: str, value, minimum: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int | np.integer | float) \
            or int(value) != value or value < minimum:
        raise ParameterError(name, value, f"an integer >= {minimum}")
