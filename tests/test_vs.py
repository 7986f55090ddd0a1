"""VS-type stabilization (ch. 8.1) and the chattering-episode metric."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rfpt_jax import chatter, rfpt, tuning, vs

PG = {"A": 1e-3, "B": -1.0, "K": 7000.0}
PT = {
    "B": -1.0,
    "K": 7000.0,
    "logA0": -3.0,
    "dlogA": 0.05,
    "Delta": 0.05,
    "varsigma": 1.0,
    "zeta0": 1.0,
    "v_zeta": 1.0,
}
VS = {"K_vssm": 700.0, "beta": 0.5, "eps": 0.01}


def _p(d):
    return {k: jnp.asarray(v) for k, v in d.items()}


def _drive(tr, p, targets, observed_fn):
    state = tr.init()
    outs, states = [], []
    for tgt in targets:
        out, state = tr.update(state, jnp.asarray(tgt), observed_fn(state), p)
        outs.append(float(out))
        states.append(state)
    return np.array(outs), states


def test_identity_without_chattering_and_infinite_k_vssm():
    """Same-sign smooth outputs: the buffer stays >= 0, nothing is shifted, and with
    K_vssm = inf the wrapper equals the inner transform exactly."""
    p = _p(PG | VS | {"K_vssm": jnp.inf})
    targets = 20.0 + 5.0 * np.sin(0.05 * np.arange(40))
    obs = lambda s: 0.1 * s.prev + 3.0  # noqa: E731  (|G'| = |1 - 0.7| < 1)
    u_vs, states = _drive(vs.stabilized(rfpt.g1()), p, targets, obs)
    u_g, _ = _drive(rfpt.g1(), _p(PG), targets, obs)
    np.testing.assert_allclose(u_vs, u_g, rtol=1e-14)
    assert all(float(s.buf) >= 0.0 for s in states)
    assert float(states[-1].shift) == 0.0
    assert u_g[-1] == pytest.approx(10.0 * (targets[-1] - 3.0), rel=0.02)  # converged


def test_saturation_to_first_order():
    p = _p(PG | VS)
    tr = vs.stabilized(rfpt.g1())
    u, states = _drive(tr, p, [50.0, 60.0, 70.0], lambda s: 0.5 * s.prev)
    H = np.array([float(s.raw) for s in states])
    np.testing.assert_allclose(u, 700.0 * np.tanh(H / 700.0), rtol=1e-14)
    assert np.all(np.abs(u) < 700.0)


def test_constructed_chattering_turns_buffer_negative_and_shrinks_A():
    """A response that flips the sign of the output each cycle: once ``buf < 0`` every A_i
    falls by exactly 10^(-eps) per cycle and zeta stops."""
    p = _p(PT | VS)
    tr = vs.stabilized(tuning.tuned(rfpt.g1(), 3, 1e-3))
    state = tr.init()
    shifts, bufs, zetas = [], [], []
    for k in range(12):
        # observed far from the target, alternating sign: a chattering loop
        tgt = jnp.asarray(1.0)
        obs = jnp.asarray(1e4 * (-1.0) ** k)
        _, state = tr.update(state, tgt, obs, p)
        shifts.append(float(state.shift))
        bufs.append(float(state.buf))
        zetas.append(float(state.inner.zeta_used))
    bufs, shifts = np.array(bufs), np.array(shifts)
    # the buffer is the detector of the sequence of outputs
    assert np.any(bufs < 0)
    neg = bufs < 0
    np.testing.assert_allclose(np.diff(shifts), np.where(neg[1:], 0.01, 0.0), atol=1e-15)
    first = int(np.argmax(neg))
    # zeta is frozen while chattering (the zeta used from the cycle after the first negative)
    later = np.array(zetas[first:])
    assert np.ptp(later[1:]) == pytest.approx(0.0, abs=1e-15)
    # the A_i the inner transform sees are 10^(-shift) of the grid
    A = np.asarray(tuning.a_grid(vs.inner_params(p, shifts[-1], True), 3))
    np.testing.assert_allclose(A, 10.0 ** (-3.0 + 0.05 * np.arange(3) - shifts[-1]), rtol=1e-12)


def test_detector_matches_definition():
    u = np.array([1.0, -2.0, 3.0, -1.0, 2.0, 2.0])
    b = np.asarray(vs.detector(u, 0.5))
    # buf_n = 0.5 buf_{n-1} + u_{n-1} u_{n-2}
    expect = [0.0, 0.0, -2.0, -1.0 - 6.0, -3.5 - 3.0, -3.25 - 2.0]
    np.testing.assert_allclose(b, expect)


def test_vs_vmaps_and_differentiates():
    tr = vs.stabilized(tuning.tuned(rfpt.g1(), 3, 1e-3))

    def run(K_vssm, eps):
        p = _p(PT | VS) | {"K_vssm": K_vssm, "eps": eps}

        def body(s, k):
            out, s = tr.update(s, 10.0 * jnp.cos(0.2 * k), -1.5 * s.prev + 4.0, p)
            return s, out

        _, outs = jax.lax.scan(body, tr.init(), jnp.arange(60).astype(float))
        return jnp.sum(outs**2)

    v = jax.vmap(run)(jnp.array([700.0, 70.0]), jnp.array([0.01, 0.1]))
    assert np.all(np.isfinite(v))
    g = jax.grad(run, argnums=(0, 1))(jnp.asarray(700.0), jnp.asarray(0.01))
    assert all(np.isfinite(float(x)) for x in g)


def test_chattering_episodes():
    dt = 0.01
    t = np.arange(100) * dt
    u = np.sin(t * 2.0)  # smooth, one zero crossing: no episode
    u[20:30] = 5.0 * (-1.0) ** np.arange(10)  # alternates for 10 cycles
    u[60:62] = [-1.0, 1.0]  # two alternations only: not an episode
    s = chatter.summarize(t, u, dt)
    assert s["episodes"] == 1
    start, end, peak = s["list"][0]
    # alternation from cycle 19 (positive sin) to 20 (+5)? u[19] > 0 and u[20] = +5: no;
    # the run is cycles 20..30 (u[30] = sin(0.6) > 0 follows u[29] = -5)
    assert start == pytest.approx(0.20)
    assert end == pytest.approx(0.30)
    assert peak == pytest.approx(5.0)
    assert s["longest_s"] == pytest.approx(0.11)


def test_step_derivative_includes_the_accumulated_a_shift():
    """After the VS wrapper has pushed every ``A_i`` down by 100x (``shift = 2``), ``|G'|`` from
    ``step(..., state=)`` equals a finite difference of the cycle it actually applies; the
    unshifted map (``|G'| ~ 6`` for this response) would say non-contractive."""
    p = _p(PT | VS)
    tr = vs.stabilized(tuning.tuned(rfpt.g1(), 3, 1e-3))
    target = jnp.asarray([10.0])

    def h_of(u):  # what the model makes of the plant's response to force u
        return 1.0 * u + 2.0

    u0 = jnp.asarray([12.0])
    inner = tr.init((1,)).inner._replace(started=jnp.asarray(True), zeta=jnp.asarray(1.0))
    pre = tr.init((1,))._replace(
        inner=inner, prev2=u0, buf=jnp.asarray(1.0), shift=jnp.asarray(2.0), started=True
    )

    def applied(u):
        return tr.update(pre._replace(prev=u), target, h_of(u), p)[0]

    e = 1e-4
    fd = float((applied(u0 + e) - applied(u0 - e))[0] / (2 * e))
    post = tr.update(pre._replace(prev=u0), target, h_of(u0), p)[1]
    assert float(post.shift) == pytest.approx(2.0)  # no chattering: the shift is kept
    dG = float(rfpt.local_contraction(lambda u: tr.step(u, target, h_of(u), p, state=post), u0))
    assert dG == pytest.approx(abs(fd), rel=1e-6)
    assert dG < 1.0
    unshifted = float(rfpt.local_contraction(lambda u: tr.step(u, target, h_of(u), p), u0))
    assert unshifted > 3.0
