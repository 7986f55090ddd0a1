"""Stationary solutions, Jacobians, stability and fits of the freeway model (thesis ch. 11.1)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import fsolve
from traffic_reference import np_rhs, np_V

from rfpt_jax.experiments.ch11_traffic import stationary as ts
from rfpt_jax.plants.traffic import (
    R2_MAX,
    TRUE_PARAMS,
    approximate_params,
    rho5,
    rho5_as_printed,
    rhs,
)

P = {k: jnp.asarray(v, dtype=float) for k, v in TRUE_PARAMS.items()}
Q0, R2 = 400.0, 270.0


@pytest.fixture(scope="module")
def grid():
    return ts.stationary_grid(P)


def test_point_matches_fsolve():
    guess = np.asarray(ts.free_flow_guess(Q0, R2, P))
    ref, info, ier, msg = fsolve(np_rhs, guess, args=(Q0, R2), full_output=True, xtol=1e-14)
    assert ier == 1, msg
    sp = ts.stationary_point(Q0, R2, P)
    assert bool(sp.physical)
    assert float(sp.residual) < 1e-9
    np.testing.assert_allclose(np.asarray(sp.state), ref, rtol=1e-10, atol=1e-8)
    # the flows of (11.1)-(11.4): rho1 v1 = q0, rho2 v2 = rho3 v3 = rho4 v4 = q0 + r2
    x = np.asarray(sp.state)
    assert x[0] * x[4] == pytest.approx(Q0, rel=1e-12)
    for i, j in ((1, 5), (2, 6)):
        assert x[i] * x[j] == pytest.approx(Q0 + R2, rel=1e-12)
    assert x[3] * 114.0 == pytest.approx(Q0 + R2, rel=1e-12)


def test_rearranged_system_11_9_has_the_same_roots():
    x = ts.stationary_point(Q0, R2, P).state
    f = np.asarray(ts.rearranged_11_9(x, Q0, R2, P))
    # f1..f3 are ~1e4 per term (km^2/h^2 veh/km), f4..f7 ~1e3 veh/h: all vanish at the root
    np.testing.assert_allclose(f, 0.0, atol=1e-8)
    # and equal the dynamic equations times 2 tau L (rho_i + kappa) resp. L lam elsewhere
    y = x + jnp.array([0.3, -0.2, 0.1, 0.4, -1.0, 2.0, 0.5])
    g = np.asarray(rhs(y, Q0, R2, P))
    scale = np.concatenate([np.asarray(2 * 0.0087 * 0.5 * (y[:3] + 20.77)), np.full(4, 0.5)])
    np.testing.assert_allclose(
        np.asarray(ts.rearranged_11_9(y, Q0, R2, P)), np.r_[g[4:], g[:4]] * scale, rtol=1e-12
    )


def test_jacobian_matches_central_differences():
    x = np.asarray(ts.stationary_point(Q0, R2, P).state)
    J = np.asarray(ts.jacobian(jnp.asarray(x), Q0, R2, P))
    fd = np.zeros((7, 7))
    for j in range(7):
        h = 1e-5 * max(1.0, abs(x[j]))
        e = np.zeros(7)
        e[j] = h
        fd[:, j] = (np_rhs(x + e, Q0, R2) - np_rhs(x - e, Q0, R2)) / (2 * h)
    scale = np.abs(J).max()
    np.testing.assert_allclose(J, fd, rtol=1e-6, atol=1e-7 * scale)
    # the pattern is the one marked in (11.27)
    np.testing.assert_array_equal(np.abs(J) > 0, ts.structure_11_27())


def test_hand_jacobian_11_28():
    x = ts.stationary_point(Q0, R2, P).state
    J = np.asarray(ts.jacobian(x, Q0, R2, P))
    hand = ts.jacobian_11_28(x, Q0, R2, P)
    literal = ts.jacobian_11_28(x, Q0, R2, P, literal=True)
    for (i, j), v in hand.items():
        assert float(v) == pytest.approx(J[i - 1, j - 1], rel=1e-12, abs=1e-9), (i, j)
    # read literally, "tau^2 L_rs" makes the pressure terms 2/tau ~ 230x too large
    for key in ((5, 2), (6, 1), (6, 3)):
        assert float(literal[key] / hand[key]) == pytest.approx(2.0 / 0.0087, rel=1e-12)
    # (11.27) marks A26, A72, A74, A77 but (11.28) gives no formula for them
    printed = set(ts.PRINTED_11_28)
    missing = {(i + 1, j + 1) for i, j in zip(*np.nonzero(J), strict=True)} - printed
    assert missing == {(2, 6), (7, 2), (7, 4), (7, 7)}
    assert J[1, 5] == pytest.approx(-float(x[1]) / 0.5, rel=1e-14)  # A26 = -rho2/(L lam)
    assert J[6, 6] == pytest.approx(-1 / 0.0087 + (float(x[5]) - 114.0) / 1.0, rel=1e-12)


def test_rho5_sign_of_11_8():
    x = ts.stationary_point(Q0, R2, P).state
    r5 = float(rho5(x, P))
    # (3.23) with this rho5 keeps v4 constant; the printed (11.8) does not
    v4_dot = _v4_dot(np.asarray(x), r5)
    assert abs(v4_dot) < 1e-8
    assert abs(_v4_dot(np.asarray(x), float(rho5_as_printed(x, P)))) > 100.0
    assert r5 + float(rho5_as_printed(x, P)) == pytest.approx(2 * float(x[2]), rel=1e-12)


def _v4_dot(x, r5, p=TRUE_PARAMS):
    L, tau, eta, k = p["L"], p["tau"], p["eta"], p["kappa"]
    return (
        (np_V(x[3]) - p["v4"]) / tau
        + p["v4"] * (x[6] - p["v5"]) / (2 * L)
        - eta / (tau * 2 * L) * (r5 - x[2]) / (x[3] + k)
    )


def test_grid_is_physical_converged_and_stable(grid):
    m = grid
    assert m.state.shape == (16, 30, 7)
    np.testing.assert_array_equal(np.asarray(m.q0), np.arange(50.0, 801.0, 50.0))
    assert float(m.r2[-1]) == R2_MAX and float(m.r2[1]) == 18.0
    assert bool(m.physical.all())
    assert float(m.residual.max()) < 1e-9
    # the thesis's claim, with the number: all stable, the largest real part -78.09 /h
    assert float(m.max_real_eig.max()) == pytest.approx(-78.095, abs=1e-2)
    assert float(m.max_real_eig.min()) == pytest.approx(-112.12, abs=1e-2)
    # "damped fluctuations": complex pairs
    assert float(np.abs(np.asarray(m.eigenvalues).imag).max()) > 100.0
    # E_f increases with r2 everywhere (ch. 11.1.2), and equals (q0 + r2) v3^2 (11.18)
    assert float(m.dEf_dr2.min()) > 4000.0
    Ef = np.asarray(m.E_f)
    v3 = np.asarray(m.state[..., 6])
    np.testing.assert_allclose(Ef, (m.q0[:, None] + m.r2[None, :]) * v3**2, rtol=1e-12)
    # at high flow the boundary v4 = 114 km/h needs rho5 < 0: 16% of the grid
    assert float(np.mean(~np.asarray(m.boundary_ok))) == pytest.approx(0.16, abs=0.01)
    assert bool(m.boundary_ok[0].all())  # q0 = 50 is realizable throughout


def test_grid_equals_single_points(grid):
    for i, j in ((0, 0), (5, 17), (15, 29)):
        sp = ts.stationary_point(grid.q0[i], grid.r2[j], P)
        np.testing.assert_allclose(np.asarray(sp.state), np.asarray(grid.state[i, j]), rtol=1e-11)
        J = ts.jacobian(sp.state, grid.q0[i], grid.r2[j], P)
        assert float(ts.max_real_eigenvalue(J)) == pytest.approx(
            float(grid.max_real_eig[i, j]), rel=1e-10
        )


def test_no_physical_solution_beyond_capacity():
    # 1800 + 522 veh/h is more than one lane carries (q_max = rho_cr V(rho_cr) ~ 1987 veh/h)
    sp = ts.stationary_point(1800.0, 522.0, P)
    assert not bool(sp.physical)
    assert float(sp.residual) > 1.0
    # below capacity the same solver does find one
    assert bool(ts.stationary_point(1200.0, 522.0, P).physical)


def test_implicit_derivative_matches_finite_differences():
    h = 1e-3
    d = np.asarray(ts.dstate_dr2(ts.stationary_point(Q0, R2, P).state, Q0, R2, P))
    up = np.asarray(ts.stationary_point(Q0, R2 + h, P).state)
    dn = np.asarray(ts.stationary_point(Q0, R2 - h, P).state)
    np.testing.assert_allclose(d, (up - dn) / (2 * h), rtol=1e-6, atol=1e-10)


def test_two_stage_fit_is_the_tensor_least_squares_fit(grid):
    fit = ts.fit_two_stage(grid.q0, grid.r2, grid.fields)
    w = np.asarray(grid.q0) / 800.0
    s = np.asarray(grid.r2) / 522.0
    X = np.kron(np.vander(w, 4, increasing=True), np.vander(s, 4, increasing=True))
    Y = np.asarray(grid.fields).reshape(-1, 9)
    ref = np.linalg.lstsq(X, Y, rcond=None)[0].reshape(4, 4, 9)
    np.testing.assert_allclose(np.asarray(fit.coef), ref, rtol=1e-8, atol=1e-8 * np.abs(ref).max())
    pred = np.asarray(ts.eval_fit(fit.coef, grid.q0[:, None], grid.r2[None, :]))
    F = np.asarray(grid.fields)
    rel = np.abs(pred - F) / np.abs(F)
    names = list(ts.FIT_NAMES)
    # rho4 = (q0 + r2)/v4 is bilinear: fitted exactly
    assert rel[..., names.index("rho4")].max() < 1e-12
    # speeds within 1e-4, E_f within 0.5% (measured 8.3e-5 and 0.31%)
    for n in ("v1", "v2", "v3"):
        assert rel[..., names.index(n)].max() < 1e-4, n
    assert 1e-3 < rel[..., names.index("E_f")].max() < 5e-3


def test_inverse_of_the_emission_fit(grid):
    coef = ts.emission_fit(P)
    q0 = 400.0
    for r2 in (10.0, 200.0, 500.0):
        E = ts.eval_fit(coef, q0, r2)
        assert float(ts.invert_emission(coef, q0, E)) == pytest.approx(r2, abs=1e-9)
    lo, hi = ts.eval_fit(coef, q0, 0.0), ts.eval_fit(coef, q0, R2_MAX)
    assert float(ts.invert_emission(coef, q0, 0.5 * lo)) == 0.0  # clipped at the ends
    assert float(ts.invert_emission(coef, q0, 2.0 * hi)) == R2_MAX
    # the inverse of the true stationary E_f lands within 1 veh/h of the true ramp flow
    i = 7  # q0 = 400
    back = jax.vmap(lambda e: ts.invert_emission(coef, grid.q0[i], e))(grid.E_f[i])
    assert float(jnp.max(jnp.abs(back - grid.r2))) < 1.5
    # derivatives through the bisection: dr2/dE = 1 / (dE_fit/dr2)
    E = ts.eval_fit(coef, q0, 250.0)
    g = jax.grad(lambda e: ts.invert_emission(coef, q0, e))(E)
    slope = jax.grad(lambda r: ts.eval_fit(coef, q0, r))(250.0)
    assert float(g) == pytest.approx(1.0 / float(slope), rel=1e-9)


def test_approximate_model_grid_is_also_stable():
    pa = {k: jnp.asarray(v, dtype=float) for k, v in approximate_params(TRUE_PARAMS).items()}
    m = ts.stationary_grid(pa)
    assert bool(m.physical.all()) and float(m.residual.max()) < 1e-9
    assert float(m.max_real_eig.max()) < -80.0
    # the approximate model overestimates E_f by 44-65% (speeds x1.2 -> E_f >= x1.44)
    ratio = np.asarray(m.E_f) / np.asarray(ts.stationary_grid(P).E_f)
    assert ratio.min() == pytest.approx(1.440, abs=1e-3)
    assert ratio.max() == pytest.approx(1.651, abs=1e-3)


def test_rhs_at_grid_is_zero(grid):
    f = jax.vmap(jax.vmap(lambda x, q, r: rhs(x, q, r, P), (0, None, 0)), (0, 0, None))(
        grid.state, grid.q0, grid.r2
    )
    np.testing.assert_allclose(np.asarray(f), 0.0, atol=1e-9)
