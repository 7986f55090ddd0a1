"""The thesis plants (FitzHugh-Nagumo 3.2, Matsumoto-Chua 3.3-3.5, Phi^6 Van der Pol 3.8,
cart-pendulum 3.9-3.10, cart plus double pendulum 3.15) against SciPy and by hand.

Every plant runs open loop in :func:`rfpt_jax.simulate` under a fixed input sequence (held per
cycle) and is compared with an independent NumPy right-hand side integrated by
``scipy.integrate.solve_ivp`` (DOP853, ``rtol = 1e-11``) cycle by cycle, over a window where
it is not chaotic; the observed responses are compared with hand-written formulas.
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import rfpt_jax
from rfpt_jax.controllers import ControlInfo, Controller
from rfpt_jax.plants import cart_pendulum as cp
from rfpt_jax.plants import chua, double_pendulum_cart, fhn, vdp6


def f64(tree):
    return jax.tree.map(lambda v: jnp.asarray(v, dtype=float), dict(tree))


def playback() -> Controller:
    """An open-loop controller that applies ``params["inputs"][n]`` in cycle ``n``."""

    def init(params, meas):
        return jnp.asarray(0)

    def update(n, meas, params, dt):
        return ControlInfo(u=params["inputs"][n], r_d=meas.r_obs, r=meas.r_obs), n + 1

    return Controller(init, update)


@functools.cache
def _open_loop_fn(plant, n_cycles, dt, integrator):
    def run(p, inputs, x0):
        return rfpt_jax.simulate(
            plant,
            playback(),
            {"plant": p, "inputs": inputs},
            x0,
            dt_cycle=dt,
            n_cycles=n_cycles,
            error_fn=lambda t, x, p: x[:1],
            integrator=integrator,
        )

    return jax.jit(run)


def open_loop(plant, params, x0, inputs, dt, integrator):
    fn = _open_loop_fn(plant, len(inputs), dt, integrator)
    res = fn(f64(params), jnp.asarray(inputs, dtype=float), jnp.asarray(x0, dtype=float))
    assert not bool(res.metrics.diverged)
    return res


def scipy_open_loop(field, x0, inputs, dt):
    """States at the cycle starts and after the last cycle, input held per cycle."""
    x = np.asarray(x0, dtype=float)
    out = [x]
    for n, u in enumerate(inputs):
        sol = solve_ivp(
            lambda t, y, u=u: field(t, y, u),
            (n * dt, (n + 1) * dt),
            x,
            method="DOP853",
            rtol=1e-11,
            atol=1e-13,
        )
        assert sol.success
        x = sol.y[:, -1]
        out.append(x)
    return np.array(out)


def check_against_scipy(plant, params, x0, inputs, dt, field, integrator, response=None):
    res = open_loop(plant, params, x0, inputs, dt, integrator)
    ref = scipy_open_loop(field, x0, inputs[:, 0], dt)
    np.testing.assert_allclose(res.trajectory.states, ref[:-1], rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(res.final_state, ref[-1], rtol=1e-7, atol=1e-9)
    if response is not None:  # r_obs of cycle n: the response at t_{n+1} to u_n
        want = [response((n + 1) * dt, ref[n + 1], inputs[n, 0]) for n in range(len(inputs))]
        np.testing.assert_allclose(res.trajectory.r_obs[:, 0], want, rtol=1e-7, atol=1e-8)
    return res, ref


FINE = rfpt_jax.FixedStep(substeps=16)
ADAPTIVE = rfpt_jax.Adaptive(rtol=1e-12, atol=1e-13, max_steps=20_000)


# --------------------------------------------------------------------------- FitzHugh-Nagumo

FHN = fhn.FitzHughNagumo()
FHN_P = {**fhn.TRUE_PARAMS, "disturbance": 1.0}  # the disturbances on, to test them too


def _np_fhn_parts(t, x, p):
    x1, x2, y1, y2, u = x
    w, w1, w2 = 2 * math.pi * p["f_exct"], 2 * math.pi * p["f1"], 2 * math.pi * p["f2"]
    s = p["disturbance"]
    drive, drive_d = p["A_exct"] * math.sin(w * t), p["A_exct"] * w * math.cos(w * t)
    d1, d1_d = s * p["D1"] * math.sin(w1 * t), s * p["D1"] * w1 * math.cos(w1 * t)
    d2, d2_d = s * p["D2"] * math.sin(w2 * t), s * p["D2"] * w2 * math.cos(w2 * t)
    x1_d = x1 * (x1 - 1) * (1 - p["a1"] * x1) - x2 - p["gc"] * (x1 - y1) + drive + d1
    y1_d = y1 * (y1 - 1) * (1 - p["a2"] * y1) - y2 - p["gc"] * (y1 - x1) + drive + u + d2
    return x1_d, y1_d, drive_d, d1_d, d2_d


def _np_fhn(t, x, v, p=FHN_P):
    x1_d, y1_d, *_ = _np_fhn_parts(t, x, p)
    return [x1_d, p["b1"] * x[0], y1_d, p["b2"] * x[2], v]


def _np_fhn_y1_dd(t, x, v, p=FHN_P):
    """y1'' by central differences of y1' along the exact flow would be circular; by hand:
    d/dt [y1 (y1-1)(1-a y1)] = (-3 a y1^2 + 2 (1+a) y1 - 1) y1'."""
    x1_d, y1_d, drive_d, _, d2_d = _np_fhn_parts(t, x, p)
    a, y1 = p["a2"], x[2]
    dphi = -3 * a * y1**2 + 2 * (1 + a) * y1 - 1
    return dphi * y1_d - p["b2"] * y1 - p["gc"] * (y1_d - x1_d) + drive_d + d2_d + v


def test_fhn_open_loop_matches_scipy():
    dt, n = 2e-3, 750  # 1.5 s, the neurons are not yet chaotic
    inputs = (0.4 * np.sin(3.0 * dt * np.arange(n)))[:, None]
    x0 = [fhn.INITIAL_STATE[k] for k in FHN.state_names]
    res, ref = check_against_scipy(
        FHN, FHN_P, x0, inputs, dt, _np_fhn, FINE, response=_np_fhn_y1_dd
    )
    assert np.ptp(ref[:, 0]) > 0.05 and np.ptp(ref[:, 4]) > 0.1  # it really moves


def test_fhn_hand_values_and_derivatives():
    p = f64(FHN_P)
    # phi(z) = z (z - 1)(1 - a z): roots 0, 1, 1/a; phi(0.5) at a = 10: 0.5 * -0.5 * -4 = 1
    assert float(fhn.phi(0.5, 10.0)) == pytest.approx(1.0)
    np.testing.assert_allclose(fhn.phi(jnp.array([0.0, 1.0, 0.1]), 10.0), 0.0, atol=1e-15)
    assert float(fhn.phi_prime(0.0, 10.0)) == pytest.approx(-1.0)
    x = jnp.array([0.03, -0.01, 0.05, 0.02, 0.1])
    t, v = 0.37, jnp.array([0.7])
    np.testing.assert_allclose(FHN.vector_field(t, x, v, p), _np_fhn(t, np.asarray(x), 0.7))
    # the response is d/dt of y1' along the flow, and x1'' of the signals d/dt of x1'
    f = FHN.vector_field(t, x, v, p)
    s = FHN.signals(t, x, p)

    def vel(tt, xx):
        return jnp.stack(FHN._velocities(tt, xx, p))

    _, dvel = jax.jvp(vel, (jnp.asarray(t), x), (jnp.asarray(1.0), f))
    assert float(FHN.response(t, x, v, p)[0]) == pytest.approx(float(dvel[1]), rel=1e-12)
    assert float(s[2]) == pytest.approx(float(dvel[0]), rel=1e-12)
    np.testing.assert_allclose(np.asarray(s)[[0, 1, 3, 4]], [x[0], f[0], x[2], f[2]], rtol=1e-14)
    # the response has unit gain in v: relative degree 2 in v = u'
    dr = FHN.response(t, x, v + 1.0, p) - FHN.response(t, x, v, p)
    assert float(dr[0]) == pytest.approx(1.0, rel=1e-12)


def test_fhn_inverse_exact_with_true_model_and_approximate_with_thesis_model():
    p = f64(FHN_P)
    p_clean = {**p, "disturbance": jnp.asarray(0.0)}
    exact = f64(
        {"a": FHN_P["a2"], "b": FHN_P["b2"], "gc": FHN_P["gc"], "A_exct": 0.5, "f_exct": 1.271}
    )
    rng = np.random.default_rng(1)
    for _ in range(10):
        x = jnp.asarray(rng.normal(scale=0.1, size=5))
        t = float(rng.uniform(0, 10))
        r = jnp.asarray(rng.normal(scale=5.0, size=1))
        s = FHN.signals(t, x, p_clean)
        v = FHN.inverse(t, s, r, exact)
        np.testing.assert_allclose(FHN.response(t, x, v, p_clean), r, rtol=1e-12, atol=1e-12)
    # thesis model (a^ = 12, b^ = 1.5, gc^ = 0.5) at y1 = 0, y1' = 0.1, x1' = 0: the model's
    # free part is -0.1 (phi' = -1) + 0.5 * 0.1 + I'(0); the plant's -0.1 - 0.02 * 0.1 + I'(0)
    model = f64(fhn.MODEL_PARAMS)
    s = jnp.array([0.0, 0.0, 0.0, 0.0, 0.1])
    v = FHN.inverse(0.0, s, jnp.array([0.0]), model)
    i_d = 0.5 * 2 * math.pi * 1.271
    assert float(v[0]) == pytest.approx(-(-0.1 - 0.5 * 0.1 + i_d), rel=1e-12)


# --------------------------------------------------------------------------- Matsumoto-Chua

CHUA = chua.MatsumotoChua()


def _np_diode(v, Ss, Sb):
    if v <= -1:
        return -Sb + Ss * (v + 1)
    if v >= 1:
        return Sb + Ss * (v - 1)
    return Sb * v


def _np_circuit(x3, i_u, C1, C2, L, G, Ss, Sb):
    iL, v1, v2 = x3
    return [
        -v2 / L,
        G / C1 * (v2 - v1) - _np_diode(v1, Ss, Sb) / C1,
        -G / C2 * (v2 - v1) + (iL - i_u) / C2,
    ]


def _np_chua(t, x, i_u, p=chua.TRUE_PARAMS):
    m = [p[k] for k in ("C1", "C2", "L", "G", "Ss", "Sb")]
    s = [p[k] for k in ("C1s", "C2s", "Ls", "Gs", "Sss", "Sbs")]
    return _np_circuit(x[:3], 0.0, *m) + _np_circuit(x[3:], i_u, *s)


def test_chua_parameters_are_the_thesis_values():
    p = chua.TRUE_PARAMS
    assert (p["C1"], p["C2"], p["L"], p["G"], p["Ss"], p["Sb"]) == (0.1, 2.0, 1 / 7, 0.7, -0.1, -4)
    assert p["C1s"] == pytest.approx(0.09) and p["C2s"] == pytest.approx(1.6)
    assert p["Ls"] == pytest.approx(0.1) and p["Gs"] == pytest.approx(0.63)
    assert (p["Sss"], p["Sbs"]) == (-0.05, -3.5)
    assert chua.MODEL_PARAMS == {
        "C1": 0.1,
        "C2": 2.0,
        "L": 1 / 7,
        "G": 0.7,
        "Ss": -0.05,
        "Sb": -3.5,
    }


def test_chua_diode_is_piecewise_linear_and_continuous():
    v = jnp.array([-3.0, -1.0, -0.5, 0.0, 0.5, 1.0, 3.0])
    got = chua.diode(v, -0.1, -4.0)
    np.testing.assert_allclose(got, [4.2, 4.0, 2.0, 0.0, -2.0, -4.0, -4.2], rtol=1e-15)
    for edge in (-1.0, 1.0):
        left, right = chua.diode(edge - 1e-9, -0.1, -4.0), chua.diode(edge + 1e-9, -0.1, -4.0)
        assert abs(float(left - right)) < 1e-8


def test_chua_open_loop_matches_scipy():
    dt, n = 1e-2, 150  # 1.5 s from inside the unstable inner segment of the diode
    inputs = (2.0 * np.cos(2.0 * dt * np.arange(n)))[:, None]
    x0 = [0.0, 0.5, 0.2, 0.1, -0.5, -0.3]

    def response(t, x, u):
        return _np_chua(t, x, u)[5]

    _, ref = check_against_scipy(
        CHUA, chua.TRUE_PARAMS, x0, inputs, dt, _np_chua, ADAPTIVE, response=response
    )
    for v1 in (ref[:, 1], ref[:, 4]):  # master and slave both leave the inner segment
        assert np.min(np.abs(v1)) < 1.0 < np.max(np.abs(v1))


def test_chua_inverse():
    p = f64(chua.TRUE_PARAMS)
    x = jnp.array([0.1, 0.5, -2.0, -0.3, 1.5, -1.0])
    r = jnp.array([0.8])
    exact = f64({k: chua.TRUE_PARAMS[k + "s"] for k in ("C1", "C2", "L", "G")})
    u = CHUA.inverse(0.0, x, r, exact)
    np.testing.assert_allclose(CHUA.response(0.0, x, u, p), r, rtol=1e-13)
    # thesis model: i_u = iL~ - C2^ r - G^ (v2~ - v1~) = -0.3 - 1.6 + 1.75 = -0.15
    u = CHUA.inverse(0.0, x, r, f64(chua.MODEL_PARAMS))
    assert float(u[0]) == pytest.approx(-0.15, rel=1e-12)
    # realized: -0.63/1.6 (-2.5) + (-0.3 + 0.15)/1.6 = 0.890625
    assert float(CHUA.response(0.0, x, u, p)[0]) == pytest.approx(0.890625, rel=1e-12)


# --------------------------------------------------------------------------- Phi^6 Van der Pol

VDP = vdp6.VanDerPol6()


def _np_vdp(t, x, Q, p=vdp6.TRUE_PARAMS):
    q, qd = x
    acc = Q + p["mu"] * (1 - q * q) * qd - p["w0sq"] * q - p["alpha"] * q**3 - p["lam"] * q**5
    return [qd, acc / p["m"]]


def test_vdp_open_loop_matches_scipy():
    dt, n = 1e-2, 400
    inputs = (1.5 * np.sin(1.3 * dt * np.arange(n)))[:, None]
    check_against_scipy(
        VDP,
        vdp6.TRUE_PARAMS,
        [1.0, 0.0],
        inputs,
        dt,
        _np_vdp,
        FINE,
        response=lambda t, x, u: _np_vdp(t, x, u)[1],
    )


def test_vdp_hand_values_model_and_nominal():
    p = f64(vdp6.TRUE_PARAMS)
    # x = 1, x' = 2, Q = 3: x'' = 3 + 0 - 0.46 - 1 - 0.1 = 1.44
    assert float(VDP.response(0.0, jnp.array([1.0, 2.0]), jnp.array([3.0]), p)[0]) == (
        pytest.approx(1.44, rel=1e-14)
    )
    # (8.2): Q = m^ r + k^ x = 2 * 0.5 + 1.38 * 2
    model = f64(vdp6.MODEL_PARAMS)
    got = VDP.inverse(0.0, jnp.array([2.0, 0.0]), jnp.array([0.5]), model)
    assert float(got[0]) == pytest.approx(1.0 + 2.76, rel=1e-14)
    nom = f64(vdp6.NOMINAL_PARAMS)
    ts = jnp.array([0.0, 0.2, 1.7, 5.0])
    _, x_d, x_dd = vdp6.nominal(ts, nom)
    g1 = jax.vmap(jax.grad(lambda s: vdp6.nominal(s, nom)[0]))(ts)
    g2 = jax.vmap(jax.grad(jax.grad(lambda s: vdp6.nominal(s, nom)[0])))(ts)
    np.testing.assert_allclose(x_d, g1, rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(x_dd, g2, rtol=1e-12, atol=1e-13)
    x, _, _ = vdp6.nominal(1.0, nom)
    assert float(x) == pytest.approx(1.5 * math.sin(3.0) * math.tanh(3.0) + 1.0, rel=1e-14)


# --------------------------------------------------------------------------- cart-pendulum

CART = cp.CartPendulum()


def _np_cart(t, x, F, p=cp.TRUE_PARAMS):
    """(3.9)-(3.10) solved numerically as a 2x2 linear system."""
    _, xd, th, thd = x
    m, L = p["m"], p["L"]
    A = np.array([[p["M"] + m, m * L * math.cos(th)], [math.cos(th), L]])
    b = np.array([F - p["b"] * xd + m * L * thd**2 * math.sin(th), p["g"] * math.sin(th)])
    xdd, thdd = np.linalg.solve(A, b)
    return [xd, xdd, thd, thdd]


def test_cart_pendulum_accelerations_satisfy_3_9_and_3_10():
    p = f64(cp.TRUE_PARAMS)
    rng = np.random.default_rng(2)
    for _ in range(20):
        x = jnp.asarray(rng.normal(scale=[1, 1, 1.5, 3]))
        F = float(rng.normal(scale=5.0))
        xdd, thdd = cp.accelerations(x, F, p)
        np.testing.assert_allclose(cp.residuals(x, F, xdd, thdd, p), 0.0, atol=1e-12)
        # the printed (3.11)-(3.12) do not satisfy them (they flip the gravity terms)
        pxdd, pthdd = cp.printed_accelerations(x, F, p)
        assert float(jnp.max(jnp.abs(cp.residuals(x, F, pxdd, pthdd, p)))) > 1e-3
        # ... and the difference is exactly the gravity terms
        D = p["M"] + p["m"] * jnp.sin(x[2]) ** 2
        s, c = jnp.sin(x[2]), jnp.cos(x[2])
        assert float(pxdd - xdd) == pytest.approx(float(2 * p["m"] * p["g"] * s * c / D), abs=1e-12)
        want = -2 * (p["M"] + p["m"]) * p["g"] * s / (p["L"] * D)
        assert float(pthdd - thdd) == pytest.approx(float(want), rel=1e-10, abs=1e-10)
    # upright is unstable: a small tilt accelerates away from theta = 0
    _, thdd = cp.accelerations(jnp.array([0.0, 0.0, 0.01, 0.0]), 0.0, p)
    assert float(thdd) > 0.0


def test_cart_pendulum_open_loop_matches_scipy_and_conserves_energy():
    dt, n = 1e-2, 50  # 0.5 s from 15 degrees, before the pendulum falls over
    inputs = (0.5 * np.sin(5.0 * dt * np.arange(n)))[:, None]
    x0 = [cp.INITIAL_STATE[k] for k in CART.state_names]
    check_against_scipy(
        CART,
        cp.TRUE_PARAMS,
        x0,
        inputs,
        dt,
        _np_cart,
        FINE,
        response=lambda t, x, u: _np_cart(t, x, u)[1],
    )
    # without friction and force, (3.9)-(3.10) conserve the energy
    p0 = {**cp.TRUE_PARAMS, "b": 0.0}
    res = open_loop(CART, p0, [0.0, 0.0, 0.1, 0.0], np.zeros((n, 1)), dt, FINE)
    e = jax.vmap(lambda x: CART.energy(x, f64(p0)))(res.trajectory.states)
    assert float(jnp.ptp(e)) < 1e-9 * float(jnp.abs(e[0]))
    assert float(jnp.ptp(res.trajectory.states[:, 2])) > 0.5  # it falls


def test_cart_pendulum_inverse_and_double_model():
    p = f64(cp.TRUE_PARAMS)
    rng = np.random.default_rng(3)
    for _ in range(10):
        x = jnp.asarray(rng.normal(scale=[1, 1, 1, 2]))
        r = jnp.asarray(rng.normal(size=1))
        F = CART.inverse(0.0, x, r, p)  # model = plant
        np.testing.assert_allclose(CART.response(0.0, x, F, p), r, rtol=1e-11, atol=1e-12)
        np.testing.assert_allclose(CART.model_acceleration(x, F[0], p), r, rtol=1e-11)
    model = f64(cp.MODEL_PARAMS)
    x = jnp.array([0.0, 0.0, 0.0, 0.0])
    # at rest upright the model's force for x'' = 1 is its cart-plus-nothing mass 1.2
    assert float(CART.inverse(0.0, x, jnp.array([1.0]), model)[0]) == pytest.approx(1.2)


# --------------------------------------------------------------------------- cart + double pendulum

DP = double_pendulum_cart.DoublePendulumCart()


def _np_dp(t, x, F3, p=double_pendulum_cart.TRUE_PARAMS):
    th1, th2, _, w1, w2, _ = x
    a1, a2 = p["m1"] * p["L1"], p["m2"] * p["L2"]
    H = np.array(
        [
            [a1 * p["L1"], 0, -a1 * math.sin(th1)],
            [0, a2 * p["L2"], -a2 * math.sin(th2)],
            [-a1 * math.sin(th1), -a2 * math.sin(th2), p["M"] + p["m1"] + p["m2"]],
        ]
    )
    h = np.array(
        [
            a1 * p["g"] * math.cos(th1),
            a2 * p["g"] * math.cos(th2),
            -a1 * math.cos(th1) * w1**2 - a2 * math.cos(th2) * w2**2,
        ]
    )
    qdd = np.linalg.solve(H, np.array([0.0, 0.0, F3]) - h)
    return [w1, w2, x[5], *qdd]


def test_double_pendulum_open_loop_matches_scipy_and_conserves_energy():
    dt, n = 1e-2, 120
    inputs = (50.0 * np.sin(2.0 * dt * np.arange(n)))[:, None]
    x0 = [-math.pi / 2 + 0.3, -math.pi / 2 - 0.2, 0.0, 0.0, 0.5, 0.0]
    check_against_scipy(
        DP,
        double_pendulum_cart.TRUE_PARAMS,
        x0,
        inputs,
        dt,
        _np_dp,
        FINE,
        response=lambda t, x, u: _np_dp(t, x, u)[5],
    )
    p = double_pendulum_cart.TRUE_PARAMS
    res = open_loop(DP, p, x0, np.zeros((n, 1)), dt, FINE)
    e = jax.vmap(lambda x: DP.energy(x, f64(p)))(res.trajectory.states)
    assert float(jnp.ptp(e)) < 1e-9 * float(jnp.max(jnp.abs(e)))
    assert float(jnp.ptp(res.trajectory.states[:, 2])) > 0.01  # the free pendulums move the cart


def test_double_pendulum_inverse_gives_the_desired_cart_acceleration():
    """With the model equal to the plant, the force the underactuated inverse returns produces
    the desired cart acceleration in the true equations (3.15) with free pendulums."""
    p = f64(double_pendulum_cart.TRUE_PARAMS)
    rng = np.random.default_rng(4)
    for _ in range(20):
        x = jnp.asarray(rng.normal(scale=[2, 2, 1, 2, 2, 1]))
        r = jnp.asarray(rng.normal(scale=3.0, size=1))
        F3 = DP.inverse(0.0, x, r, p)
        np.testing.assert_allclose(DP.response(0.0, x, F3, p), r, rtol=1e-11, atol=1e-11)
        np.testing.assert_allclose(_np_dp(0.0, np.asarray(x), float(F3[0]))[5], r, rtol=1e-11)
    # and with the thesis's approximate model it misses: at rest, pendulums horizontal
    # (theta = 0: cos = 1, sin = 0), F3 = (M^ + m1^ + m2^) r = 20 for r = 1, true x'' = 20/36
    model = f64(double_pendulum_cart.MODEL_PARAMS)
    x = jnp.zeros(6)
    F3 = DP.inverse(0.0, x, jnp.array([1.0]), model)
    assert float(F3[0]) == pytest.approx(20.0, rel=1e-14)
    xdd = DP.response(0.0, x, F3, p)[0]
    # true: the pendulum rows give theta_i'' = -g/L_i, the cart row (M+m1+m2) x'' = F3
    assert float(xdd) == pytest.approx(20.0 / 36.0, rel=1e-12)
