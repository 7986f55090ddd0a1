"""The master/slave Duffing plant (thesis eqs. 3.6-3.7) against scipy and by hand."""

from __future__ import annotations

import math

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from rfpt_jax.plants.duffing import INITIAL_STATE, MODEL_PARAMS, TRUE_PARAMS, Duffing

PLANT = Duffing()
P = {k: jnp.asarray(v) for k, v in TRUE_PARAMS.items()}
X0 = np.array([INITIAL_STATE[k] for k in ("x1", "x2", "y1", "y2")])
U = 0.3


def _np_field(t, x, u, p=TRUE_PARAMS):
    x1, x2, y1, y2 = x
    drive = p["a"] * math.cos(p["omega"] * t)
    return [
        x2,
        -p["delta1"] * x2 + p["alpha1"] * x1 - p["beta1"] * x1**3 + drive + p["d1"],
        y2,
        -p["delta2"] * y2 + p["alpha2"] * y1 - p["beta2"] * y1**3 + drive + u + p["d2"],
    ]


def test_names():
    assert PLANT.state_names == ("x1", "x2", "y1", "y2")
    assert PLANT.input_names == ("u",)


def test_vector_field_hand_value():
    x = jnp.array([0.5, -1.0, 2.0, 0.3])
    t = 0.7
    got = PLANT.vector_field(t, x, jnp.array([U]), P)
    np.testing.assert_allclose(got, _np_field(t, np.asarray(x), U), rtol=1e-15)
    # at t = 0 from the initial state: x2' = -0.4 + 2 - 8 + 1.2, y2' = -0.9 + 2.4 - 40.5 + 1.2 + u
    got = PLANT.vector_field(0.0, jnp.asarray(X0), jnp.array([U]), P)
    np.testing.assert_allclose(got, [2.0, -5.2, 3.0, -37.8 + U], rtol=1e-14)
    assert float(PLANT.master_acceleration(0.0, jnp.asarray(X0), P)) == pytest.approx(-5.2)
    r = PLANT.response(0.0, jnp.asarray(X0), jnp.array([U]), P)
    assert r.shape == (1,)
    assert float(r[0]) == pytest.approx(-37.8 + U, rel=1e-14)
    # the constant disturbances enter where (3.6)-(3.7) say
    pd = {**P, "d1": jnp.asarray(0.25), "d2": jnp.asarray(-0.5)}
    diff = PLANT.vector_field(0.0, jnp.asarray(X0), jnp.array([U]), pd) - got
    np.testing.assert_allclose(diff, [0.0, 0.25, 0.0, -0.5], atol=1e-14)


def test_integration_matches_scipy():
    t1 = 2.0
    ts = np.linspace(0.0, t1, 21)
    term = diffrax.ODETerm(lambda t, y, args: PLANT.vector_field(t, y, args, P))

    @jax.jit
    def solve(y0, u):
        return diffrax.diffeqsolve(
            term,
            diffrax.Tsit5(),
            0.0,
            t1,
            1e-3,
            y0,
            args=u,
            saveat=diffrax.SaveAt(ts=jnp.asarray(ts)),
            stepsize_controller=diffrax.PIDController(rtol=1e-11, atol=1e-12),
            max_steps=100_000,
        ).ys

    ys = np.asarray(solve(jnp.asarray(X0), jnp.array([U])))
    ref = solve_ivp(
        lambda t, x: _np_field(t, x, U), (0.0, t1), X0, "DOP853", ts, rtol=1e-12, atol=1e-12
    )
    assert ref.success
    np.testing.assert_allclose(ys, ref.y.T, rtol=1e-8, atol=1e-9)
    # the input really acts: a different u moves the slave but not the master
    ys2 = np.asarray(solve(jnp.asarray(X0), jnp.array([U + 1.0])))
    np.testing.assert_allclose(ys2[:, :2], ys[:, :2], rtol=1e-10, atol=1e-12)
    assert np.max(np.abs(ys2[:, 2] - ys[:, 2])) > 0.1


def _exact_model(p):
    return {
        "alpha": p["alpha2"],
        "beta": p["beta2"],
        "delta": p["delta2"],
        "a": p["a"],
        "omega": p["omega"],
    }


def test_inverse_is_exact_with_true_params():
    model = _exact_model(P)
    rng = np.random.default_rng(0)
    for _ in range(20):
        x = jnp.asarray(rng.normal(scale=2.0, size=4))
        t = float(rng.uniform(0, 50))
        r = jnp.asarray(rng.normal(scale=20.0, size=1))
        u = PLANT.inverse(t, x, r, model)
        np.testing.assert_allclose(PLANT.response(t, x, u, P), r, rtol=1e-12, atol=1e-12)


def test_inverse_is_approximate_with_thesis_model():
    # the excitation is known to the controller: it comes from the plant's parameters
    assert MODEL_PARAMS == {"alpha": 1.5, "beta": 0.5, "delta": 0.1}
    assert Duffing.known_params == ("a", "omega")
    excitation = {k: TRUE_PARAMS[k] for k in Duffing.known_params}
    model = {k: jnp.asarray(v) for k, v in (MODEL_PARAMS | excitation).items()}
    x = jnp.asarray(X0)
    r = jnp.array([1.0])
    u = PLANT.inverse(0.0, x, r, model)
    # model free acceleration at y = (3, 3): -0.3 + 4.5 - 13.5 + 1.2 = -8.1
    assert float(u[0]) == pytest.approx(1.0 + 8.1, rel=1e-14)
    # true free acceleration -37.8: the realized response misses r by -29.7
    got = PLANT.response(0.0, x, u, P) - r
    assert float(got[0]) == pytest.approx(-29.7, rel=1e-12)
    # and the mismatch is state dependent, so no constant offset fixes it
    x2 = jnp.array([0.0, 0.0, 0.5, -1.0])
    got2 = PLANT.response(0.0, x2, PLANT.inverse(0.0, x2, r, model), P) - r
    want2 = (0.3 + 0.4 - 1.5 * 0.125) - (0.1 + 0.75 - 0.5 * 0.125)
    assert float(got2[0]) == pytest.approx(want2, rel=1e-12)
    assert abs(float(got2[0]) - float(got[0])) > 1.0
