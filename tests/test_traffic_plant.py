"""The freeway model (thesis 3.16-3.23, 3.25, 11.8) against an independent numpy version."""

from __future__ import annotations

import math

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from traffic_reference import np_rhs, np_V

from rfpt_jax.plants.traffic import (
    R2_MAX,
    TRUE_PARAMS,
    Traffic,
    approximate_params,
    emission_factor,
    rho5,
    rhs,
    speed_law,
    speed_law_slope,
)

P = {k: jnp.asarray(v, dtype=float) for k, v in TRUE_PARAMS.items()}
X = np.array([3.5, 8.4, 8.6, 8.1, 112.3, 109.4, 107.2])  # a plausible road state


def test_speed_law_values_and_slope():
    # V(rho_cr) = v_free e^(-1/b) = 114 e^(-0.4); V(0) = v_free
    assert float(speed_law(26.0, P)) == pytest.approx(114.0 * math.exp(-0.4), rel=1e-15)
    assert float(speed_law(0.0, P)) == 114.0
    assert float(speed_law(-3.0, P)) == 114.0  # guarded: rho^2.5 is undefined below zero
    for rho in (0.5, 7.0, 26.0, 60.0):
        g = jax.grad(lambda r: speed_law(r, P))(jnp.asarray(rho))
        assert float(speed_law_slope(rho, P)) == pytest.approx(float(g), rel=1e-13)
    # the slope at rho_cr: -V(rho_cr)/rho_cr
    assert float(speed_law_slope(26.0, P)) == pytest.approx(-114.0 * math.exp(-0.4) / 26.0)


def test_rhs_matches_numpy():
    for q0, r2 in ((400.0, 261.0), (50.0, 0.0), (800.0, 522.0)):
        got = np.asarray(rhs(jnp.asarray(X), q0, r2, P))
        np.testing.assert_allclose(got, np_rhs(X, q0, r2), rtol=1e-13, atol=1e-9)


def test_rhs_hand_values():
    # uniform free flow, no ramp: every flow balances; v' = (V(rho) - 114)/tau + pressure only
    q0 = 400.0
    rho = q0 / 114.0
    x = jnp.array([rho, rho, rho, rho, 114.0, 114.0, 114.0])
    f = np.asarray(rhs(x, q0, 0.0, P))
    np.testing.assert_allclose(f[:4], 0.0, atol=1e-10)
    relax = (np_V(rho) - 114.0) / 0.0087
    np.testing.assert_allclose(f[4:], relax, rtol=1e-12)  # convection and pressure vanish
    # the ramp enters rho2' as r2/(L lam) and v2' as -delta r2 v2/(L (rho2 + kappa))
    g = np.asarray(rhs(x, q0, 100.0, P)) - f
    assert g[1] == pytest.approx(100.0 / 0.5)
    assert g[5] == pytest.approx(-0.05 / 0.5 * 100.0 * 114.0 / (rho + 20.77))
    np.testing.assert_allclose(np.delete(g, [1, 5]), 0.0, atol=1e-10)


def test_rho5_holds_v4_constant():
    """(11.8) is (3.23) with v4' = 0 solved for rho5."""
    r5 = float(rho5(jnp.asarray(X), P))
    p = TRUE_PARAMS
    v4, v5, L, tau, eta, k = p["v4"], p["v5"], p["L"], p["tau"], p["eta"], p["kappa"]
    r3, r4, v3 = X[2], X[3], X[6]
    v4_dot = (
        (np_V(r4) - v4) / tau
        + v4 * (v3 - v5) / (2 * L)
        - eta / (tau * 2 * L) * (r5 - r3) / (r4 + k)
    )
    assert abs(v4_dot) < 1e-9
    # V(rho4) < v4 and v3 < v5: holding v4 at the free speed needs a thinner road downstream;
    # at this (high) flow no non-negative rho5 does it
    assert r5 < 0.0 < r3


def test_plant_clips_ramp_and_observes_emission():
    plant = Traffic()
    params = {**P, "r2_max": jnp.asarray(R2_MAX), "q0": jnp.asarray(400.0)}
    x = jnp.asarray(X)

    def f(u):
        return np.asarray(plant.vector_field(0.0, x, jnp.array([u]), params))

    np.testing.assert_allclose(f(600.0), f(522.0), rtol=0, atol=0)
    np.testing.assert_allclose(f(-50.0), f(0.0), rtol=0, atol=0)
    np.testing.assert_allclose(f(300.0), np_rhs(X, 400.0, 300.0), rtol=1e-13, atol=1e-9)
    r = plant.response(0.0, x, jnp.array([300.0]), params)
    assert r.shape == (1,)
    assert float(r[0]) == pytest.approx(8.6 * 107.2**3, rel=1e-15)
    assert float(emission_factor(x)) == pytest.approx(8.6 * 107.2**3, rel=1e-15)


def test_approximate_parameters():
    a = approximate_params(TRUE_PARAMS)
    assert a["L"] == 0.5 and a["lanes"] == 1.0
    for k in ("rho_cr", "b", "tau", "eta", "kappa", "delta", "v_free", "v0", "v4", "v5"):
        assert a[k] == pytest.approx(1.2 * TRUE_PARAMS[k], rel=1e-15), k


def test_integration_matches_scipy():
    q0, r2 = 400.0, 300.0
    t1 = 0.05  # hours: 3 minutes, several time constants of the road
    ts = np.linspace(0.0, t1, 11)
    term = diffrax.ODETerm(lambda t, y, args: rhs(y, q0, args, P))
    sol = diffrax.diffeqsolve(
        term,
        diffrax.Tsit5(),
        0.0,
        t1,
        1e-5,
        jnp.asarray(X),
        args=jnp.asarray(r2),
        saveat=diffrax.SaveAt(ts=jnp.asarray(ts)),
        stepsize_controller=diffrax.PIDController(rtol=1e-11, atol=1e-11),
        max_steps=100_000,
    )
    ref = solve_ivp(
        lambda t, x: np_rhs(x, q0, r2), (0.0, t1), X, "DOP853", ts, rtol=1e-12, atol=1e-12
    )
    assert ref.success
    np.testing.assert_allclose(np.asarray(sol.ys), ref.y.T, rtol=1e-8, atol=1e-8)
    # the road relaxes: after 3 minutes segment 3 carries q0 + r2 within 1%
    end = ref.y[:, -1]
    assert end[2] * end[6] == pytest.approx(q0 + r2, rel=1e-2)
