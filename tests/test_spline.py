"""The clamped C² cubic spline of ch. 7.2's nominal path, against SciPy."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from rfpt_jax import spline

T = (0.0, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0)
X = (0.0, 2.0, -1.0, 1.5, -2.0, 1.0, 0.0)


@pytest.mark.parametrize(
    ("t", "x", "v0", "v1"),
    [(T, X, 0.0, 0.0), ((0.0, 1.0, 3.5, 4.0, 7.0), (1.0, -2.0, 0.5, 0.7, 3.0), 0.3, -1.2)],
)
def test_matches_scipy_clamped_cubic_spline(t, x, v0, v1):
    ref = CubicSpline(t, x, bc_type=((1, v0), (1, v1)))
    s = spline.clamped(t, x, v0, v1)
    ts = np.linspace(t[0], t[-1], 1237)
    got = jax.vmap(lambda tt: spline.evaluate(s, tt))(jnp.asarray(ts))
    for d in range(3):
        np.testing.assert_allclose(np.asarray(got[d]), ref(ts, d), rtol=1e-10, atol=1e-10)


def test_c2_at_the_knots_and_derivatives_are_consistent():
    s = spline.clamped(T, X)
    eps = 1e-7
    for k, tk in enumerate(T):
        x, x_d, x_dd = spline.evaluate(s, jnp.asarray(tk))
        assert float(x) == pytest.approx(X[k], abs=1e-12)
        if 0 < k < len(T) - 1:  # both sides agree up to the acceleration
            lo = spline.evaluate(s, jnp.asarray(tk - eps))
            hi = spline.evaluate(s, jnp.asarray(tk + eps))
            for d in range(3):
                assert float(hi[d] - lo[d]) == pytest.approx(0.0, abs=1e-5)
    assert float(spline.evaluate(s, 0.0)[1]) == pytest.approx(0.0, abs=1e-12)
    assert float(spline.evaluate(s, 30.0)[1]) == pytest.approx(0.0, abs=1e-12)
    t = jnp.asarray(7.3)
    x, x_d, x_dd = spline.evaluate(s, t)
    assert float(jax.grad(lambda u: spline.evaluate(s, u)[0])(t)) == pytest.approx(float(x_d))
    assert float(jax.grad(lambda u: spline.evaluate(s, u)[1])(t)) == pytest.approx(float(x_dd))
    # held at the ends outside the knots
    np.testing.assert_allclose([float(v) for v in spline.evaluate(s, 31.0)], 0.0, atol=1e-12)


def test_bad_knots():
    with pytest.raises(ValueError, match="increase"):
        spline.clamped((0.0, 1.0, 1.0), (0.0, 1.0, 2.0))
    with pytest.raises(ValueError, match="two knots"):
        spline.clamped((0.0,), (0.0,))
