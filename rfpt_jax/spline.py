"""A C² cubic spline through waypoints with clamped end velocities (ch. 7.2's nominal path).

The thesis's cart follows "a third order spline function" (ch. 7.2) through unstated knots.
:func:`clamped` builds the interpolating cubic spline that is twice continuously
differentiable at every interior knot, with the first derivative prescribed at both ends
(zero by default: a rest-to-rest motion).  The coefficients are solved once, in NumPy, from
static knots (the classic tridiagonal system for the knot slopes); :func:`evaluate` is a
pure JAX function of time, differentiable and vmappable.  Outside ``[t_0, t_N]`` the path holds
its end value with zero velocity and acceleration (with the default clamped ends this is
continuous in position and velocity).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float


class Spline(NamedTuple):
    """Piecewise cubic ``x(t) = c0 + c1 s + c2 s^2 + c3 s^3``, ``s = t - t_k`` on segment k.

    Shapes: ``knots (N+1,)``; ``coeffs (N, 4)`` (``c0..c3`` of each segment).
    """

    knots: Float[Array, " n1"]
    coeffs: Float[Array, "n 4"]


def clamped(t: Sequence[float], x: Sequence[float], v0: float = 0.0, v1: float = 0.0) -> Spline:
    """The C² cubic spline through ``(t_k, x_k)`` with ``x'(t_0) = v0``, ``x'(t_N) = v1``.

    Same interpolant as ``scipy.interpolate.CubicSpline(t, x, bc_type=((1, v0), (1, v1)))``.
    """
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    if t.ndim != 1 or t.shape != x.shape or t.size < 2:
        raise ValueError("need at least two knots, t and x of the same length")
    if not np.all(np.diff(t) > 0):
        raise ValueError("knot times must increase strictly")
    n = t.size
    h = np.diff(t)
    slope = np.diff(x) / h
    # unknown slopes m_k at the knots; C² at interior knots:
    # h_k m_{k-1} + 2 (h_{k-1} + h_k) m_k + h_{k-1} m_{k+1} = 3 (h_k d_{k-1} + h_{k-1} d_k)
    a = np.zeros((n, n))
    b = np.zeros(n)
    a[0, 0], b[0] = 1.0, v0
    a[-1, -1], b[-1] = 1.0, v1
    for k in range(1, n - 1):
        a[k, k - 1] = h[k]
        a[k, k] = 2.0 * (h[k - 1] + h[k])
        a[k, k + 1] = h[k - 1]
        b[k] = 3.0 * (h[k] * slope[k - 1] + h[k - 1] * slope[k])
    m = np.linalg.solve(a, b)
    c2 = (3.0 * slope - 2.0 * m[:-1] - m[1:]) / h
    c3 = (m[:-1] + m[1:] - 2.0 * slope) / h**2
    coeffs = np.stack([x[:-1], m[:-1], c2, c3], axis=1)
    return Spline(jnp.asarray(t), jnp.asarray(coeffs))


def evaluate(spline: Spline, t: ArrayLike) -> tuple[Array, Array, Array]:
    """``x(t), x'(t), x''(t)`` (scalars for a scalar ``t``); held at the ends outside."""
    kt, c = spline.knots, spline.coeffs
    t = jnp.asarray(t, dtype=float)
    k = jnp.clip(jnp.searchsorted(kt, t, side="right") - 1, 0, kt.shape[0] - 2)
    inside = (t >= kt[0]) & (t <= kt[-1])
    s = jnp.clip(t, kt[0], kt[-1]) - kt[k]
    c0, c1, c2, c3 = c[k, 0], c[k, 1], c[k, 2], c[k, 3]
    x = c0 + s * (c1 + s * (c2 + s * c3))
    x_d = jnp.where(inside, c1 + s * (2.0 * c2 + 3.0 * s * c3), 0.0)
    x_dd = jnp.where(inside, 2.0 * c2 + 6.0 * s * c3, 0.0)
    return x, x_d, x_dd
