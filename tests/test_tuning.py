"""Fuzzy-like tuning of A (ch. 7.1, eqs. 7.1-7.4)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rfpt_jax import rfpt, tuning

P = {
    "B": -1.0,
    "K": 7000.0,
    "logA0": -3.0,
    "dlogA": 0.05,
    "Delta": 0.05,
    "varsigma": 1.0,
    "zeta0": 1.0,
    "v_zeta": 1.0,
}
P7 = {  # ch. 7: A_i = 10^(-8 + 0.4 i), Delta = 2 varsigma
    "B": 1.0,
    "K": -3.2e4,
    "logA0": -8.0,
    "dlogA": 0.4,
    "Delta": 0.8,
    "varsigma": 0.4,
    "zeta0": 2.0,
    "v_zeta": 200.0,
}


def _p(d):
    return {k: jnp.asarray(v) for k, v in d.items()}


@pytest.mark.parametrize("zeta", [-1.0, 0.0, 0.35, 1.7, 3.99, 9.0])
def test_weights_sum_to_one_and_peak_nearest_zeta(zeta):
    w = np.asarray(tuning.weights(zeta, 0.4, 0.8, 10))
    assert w.sum() == pytest.approx(1.0, abs=1e-14)
    i = np.arange(10)
    assert int(np.argmax(w)) == int(np.argmin(np.abs(i * 0.8 - zeta)))
    # eq. 7.3 by hand, for one entry
    wt = 1.0 / (0.4**2 + (i * 0.8 - zeta) ** 2)
    np.testing.assert_allclose(w, wt / wt.sum(), rtol=1e-13)


def test_a_grid():
    A = np.asarray(tuning.a_grid(_p(P7), 10))
    np.testing.assert_allclose(A, 10.0 ** (-8.0 + 0.4 * np.arange(10)), rtol=1e-13)
    A = np.asarray(tuning.a_grid(_p(P7) | {"logA_shift": jnp.asarray(0.5)}, 10))
    np.testing.assert_allclose(A[0], 10.0**-8.5, rtol=1e-13)


def test_one_A_equals_plain_transform():
    plain, tuned = rfpt.g1(), tuning.tuned(rfpt.g1(), 1, 1e-3)
    pp = {"A": jnp.asarray(1e-3), "B": jnp.asarray(-1.0), "K": jnp.asarray(7000.0)}
    s_p, s_t = plain.init(), tuned.init()
    rng = np.random.default_rng(0)
    for _ in range(20):
        target, observed = (jnp.asarray(v) for v in rng.normal(0.0, 50.0, 2))
        y_p, s_p = plain.update(s_p, target, observed, pp)
        y_t, s_t = tuned.update(s_t, target, observed, _p(P))
        assert float(y_t) == pytest.approx(float(y_p), rel=1e-13)


def test_blend_is_weighted_sum_of_candidates_vector():
    tr = tuning.tuned(rfpt.vector(), 10, 1e-3)
    p = _p(P7)
    state = tr.init((1,))
    _, state = tr.update(state, jnp.array([0.3]), jnp.array([0.1]), p)  # first: target
    prev = state.prev
    out, state = tr.update(state, jnp.array([0.5]), jnp.array([-2.0]), p)
    A = tuning.a_grid(p, 10)
    w = tuning.weights(p["zeta0"] + 200.0 * 1e-3, 0.4, 0.8, 10)  # zeta moved one cycle
    xs = [
        rfpt.vector_rfpt_map(prev, jnp.array([0.5]), jnp.array([-2.0]), a, 1.0, -3.2e4) for a in A
    ]
    np.testing.assert_allclose(out, sum(wi * x for wi, x in zip(w, xs, strict=True)), rtol=1e-12)
    aux = np.asarray(tr.aux(state))
    np.testing.assert_allclose(aux[:10], w, rtol=1e-12)
    assert aux[10] == pytest.approx(2.2)


def test_sign_rule_keeps_direction_while_error_falls_and_flips_otherwise():
    tr = tuning.tuned(rfpt.g1(), 3, 0.1)
    p = _p(P)
    state = tr.init()
    zetas = []
    # errors |obs - target| fall for 11 cycles, then rise
    errs = [10.0 - k for k in range(11)] + [5.0 + 3.0 * k for k in range(10)]
    for e in errs:
        _, state = tr.update(state, jnp.asarray(0.0), jnp.asarray(e), p)
        zetas.append(float(state.zeta_used))
    dz = np.diff(zetas)
    # v_zeta dt = 0.1 per cycle; the first block sets the reference, the second (smaller sum)
    # keeps +, the third (rising errors) flips to -
    np.testing.assert_allclose(dz[:10], 0.1, atol=1e-12)
    assert np.all(np.isclose(np.abs(dz), 0.1))
    assert np.any(dz[10:] < 0)
    assert dz[-1] < 0


def test_vmap_and_grad_without_nan():
    tr = tuning.tuned(rfpt.g1(), 3, 1e-3)

    def run(logA0, zeta0):
        p = _p(P) | {"logA0": logA0, "zeta0": zeta0}
        state = tr.init()

        def body(s, k):
            tgt = 10.0 * jnp.sin(0.1 * k)
            out, s = tr.update(s, tgt, 0.9 * s.prev + 0.3, p)
            return s, out

        _, outs = jax.lax.scan(body, state, jnp.arange(50).astype(float))
        return jnp.sum(outs**2)

    vals = jax.vmap(run)(jnp.array([-3.0, -2.0, -4.0]), jnp.array([0.0, 1.0, 2.0]))
    assert np.all(np.isfinite(vals))
    g = jax.grad(run, argnums=(0, 1))(jnp.asarray(-3.0), jnp.asarray(1.0))
    assert all(np.isfinite(float(x)) for x in g)
    assert float(g[0]) != 0.0


def _fd(fn, x0, h=1e-4):
    """Central finite difference of a scalar map of a ``(1,)`` input."""
    e = jnp.asarray([h])
    return float((fn(x0 + e) - fn(x0 - e))[0] / (2 * h))


def test_step_derivative_is_taken_at_the_current_zeta():
    """``|G'|`` from ``step(..., state=)`` equals a finite difference of the cycle the tuned
    transform actually applied at a centre far from ``zeta0`` (ch. 7 grid: at ``zeta = 7.2``
    the blend is dominated by ``A_9 = 10^-4.4``, at ``zeta0 = 4`` by ``A_5 = 1e-6``)."""
    p = _p(
        {
            "B": 1.0,
            "K": -3.2e4,
            "logA0": -8.0,
            "dlogA": 0.4,
            "Delta": 0.8,
            "varsigma": 0.4,
            "zeta0": 4.0,
            "v_zeta": 200.0,
        }
    )
    tr = tuning.tuned(rfpt.g2(), 10, 1e-3)
    target = jnp.asarray([0.3])

    def f(x):  # the plant's response to the deformed desired response
        return 0.8 * x + 0.05

    pre = tr.init((1,))._replace(started=jnp.asarray(True), zeta=jnp.asarray(7.2))
    x0 = jnp.asarray([0.4])

    def applied(x):
        return tr.update(pre._replace(prev=x), target, f(x), p)[0]

    fd = _fd(applied, x0)
    post = tr.update(pre._replace(prev=x0), target, f(x0), p)[1]
    assert float(post.zeta_used) == pytest.approx(7.2)
    dG = float(rfpt.local_contraction(lambda x: tr.step(x, target, f(x), p, state=post), x0))
    assert dG == pytest.approx(abs(fd), rel=1e-6)
    stale = float(rfpt.local_contraction(lambda x: tr.step(x, target, f(x), p), x0))
    assert abs(stale - abs(fd)) > 0.3  # the initial centre's weights give another A


@pytest.mark.parametrize("ends", [0.0, 1.0, 2.0])
def test_zeta_ends_rule(ends):
    """``zeta_ends``: free (0) runs past the grid, saturate (1) waits at the end, reflect (2)
    mirrors back with the direction turned inwards; grid ``[0, 9 * 0.8] = [0, 7.2]``."""
    p = _p({"Delta": 0.8, "zeta_ends": ends})
    hi_z, hi_d = tuning.bounded_zeta(jnp.asarray(7.5), jnp.asarray(1.0), p, 10)
    lo_z, lo_d = tuning.bounded_zeta(jnp.asarray(-0.1), jnp.asarray(-1.0), p, 10)
    in_z, in_d = tuning.bounded_zeta(jnp.asarray(3.3), jnp.asarray(-1.0), p, 10)
    want = {0.0: (7.5, 1.0, -0.1, -1.0), 1.0: (7.2, 1.0, 0.0, -1.0), 2.0: (6.9, -1.0, 0.1, 1.0)}
    np.testing.assert_allclose(
        [float(v) for v in (hi_z, hi_d, lo_z, lo_d)], want[ends], rtol=0, atol=1e-12
    )
    assert (float(in_z), float(in_d)) == (pytest.approx(3.3), -1.0)


def test_saturated_zeta_stays_on_the_grid_in_a_loop():
    """With ``v_zeta dt = 0.2`` per cycle a free centre leaves ``[0, 7.2]`` in 18 cycles; the
    saturating one never does and keeps the weights peaked (the largest weight > 0.3)."""
    base = {
        "B": 1.0, "K": -3.2e4, "logA0": -8.0, "dlogA": 0.4, "Delta": 0.8,
        "varsigma": 0.4, "zeta0": 4.0, "v_zeta": 200.0,
    }  # fmt: skip
    tr = tuning.tuned(rfpt.g2(), 10, 1e-3)
    for ends, inside in ((0.0, False), (1.0, True)):
        p = _p(base | {"zeta_ends": ends})
        state = tr.init((1,))
        zs = []
        for n in range(200):  # the error keeps falling: the sign rule keeps the direction
            obs = jnp.asarray([1.0 / (n + 1)])
            _, state = tr.update(state, jnp.asarray([0.0]), obs, p)
            zs.append(float(state.zeta_used))
        zs = np.array(zs)
        assert (np.all((zs >= 0.0) & (zs <= 7.2 + 1e-12))) == inside
        if inside:
            assert float(jnp.max(state.weights)) > 0.3
