"""The closed loop :func:`rfpt_jax.simulate` against an independent numpy/scipy re-implementation,
and its transformation properties (vmap, no retrace, gradients, divergence masking, saving)."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import textwrap
from functools import cache

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import rfpt_jax
from rfpt_jax.experiments import get

EXP = get("ch6-duffing")
DT = 1e-3


def f64(v):
    """A strong float64 array (``jnp.asarray(0.5)`` is weakly typed and would retrace)."""
    return jnp.asarray(v, dtype=float)


def _arrays(tree):
    return jax.tree.map(lambda v: f64(v), tree)


PARAMS = _arrays(EXP.params)


def with_g2(params, **kw):
    """A copy of ``params`` with some of ``rfpt.G2``'s entries replaced."""
    return {**params, "rfpt": {**params["rfpt"], "G2": {**params["rfpt"]["G2"], **kw}}}


def run_fn(name, n_cycles, **kw):
    """``params -> SimResult`` for controller ``name`` of ch6 (not jitted)."""
    controller = EXP.controllers[name]()
    kw = {"error_fn": EXP.error_fn} | kw

    def run(p):
        return rfpt_jax.simulate(
            EXP.plant,
            controller,
            p,
            EXP.initial_state(p),
            dt_cycle=DT,
            n_cycles=n_cycles,
            **kw,
        )

    return run


# ---------------------------------------------------------------------------------------------
# An independent numpy/scipy implementation of the ch. 6 cycle


def _np_reference(name, n_cycles, p=EXP.params):
    pl, mo = p["plant"], p["model"]
    lam = p["kinematic"]["Lambda"]

    def drive(t):
        return pl["a"] * math.cos(pl["omega"] * t)

    def field(t, x, u):
        x1, x2, y1, y2 = x
        return [
            x2,
            -pl["delta1"] * x2 + pl["alpha1"] * x1 - pl["beta1"] * x1**3 + drive(t) + pl["d1"],
            y2,
            -pl["delta2"] * y2 + pl["alpha2"] * y1 - pl["beta2"] * y1**3 + drive(t) + u + pl["d2"],
        ]

    def inverse(t, x, r):  # the approximate model of ch. 6.2
        y1, y2 = x[2], x[3]
        free = -mo["delta"] * y2 + mo["alpha"] * y1 - mo["beta"] * y1**3
        return r - (free + drive(t))  # the excitation is known: the plant's a, omega

    def rfpt_step(prev, target, observed, g):  # eqs. (4.6), (4.8) as printed
        return (prev + g["K"]) * (1.0 + g["B"] * math.tanh(g["A"] * (observed - target))) - g["K"]

    s = p["initial_state"]
    x = np.array([s["x1"], s["x2"], s["y1"], s["y2"]], dtype=float)
    r_obs = field(0.0, x, 0.0)[3]
    prev = None
    out = {k: [] for k in ("t", "states", "u", "r_d", "r", "r_obs")}
    for n in range(n_cycles):
        t = n * DT
        # PD law (6.6) with the master's acceleration as feed-forward
        x_dd = field(t, x, 0.0)[1]
        r_d = x_dd + 2.0 * lam * (x[1] - x[3]) + lam**2 * (x[0] - x[2])
        if name == "C3":
            r = r_d
            u = inverse(t, x, r)
        elif name == "C6":
            r = r_d if prev is None else rfpt_step(prev, r_d, r_obs, p["rfpt"]["G2"])
            prev = r
            u = inverse(t, x, r)
        elif name == "C5":
            r = r_d
            u_appr, h = inverse(t, x, r_d), inverse(t, x, r_obs)
            u = u_appr if prev is None else rfpt_step(prev, u_appr, h, p["rfpt"]["G1"])
            prev = u
        else:
            raise ValueError(name)
        sol = solve_ivp(
            lambda tt, xx, u=u: field(tt, xx, u),
            (t, t + DT),
            x,
            method="DOP853",
            rtol=1e-12,
            atol=1e-13,
        )
        assert sol.success
        x_new = sol.y[:, -1]
        r_obs_new = field(t + DT, x_new, u)[3]  # y2' at the end of the cycle under this u
        for k, v in zip(out, (t, x, [u], [r_d], [r], [r_obs_new]), strict=True):
            out[k].append(np.asarray(v, dtype=float))
        x, r_obs = x_new, r_obs_new
    return {k: np.array(v) for k, v in out.items()}


N_REF = 300  # 0.3 s


@cache
def np_reference(name):
    return _np_reference(name, N_REF)


INTEGRATORS = {
    "adaptive": rfpt_jax.Adaptive(rtol=1e-12, atol=1e-13),
    "fixed20": rfpt_jax.FixedStep(substeps=20),
}


@pytest.mark.parametrize("integrator", ["adaptive", "fixed20"])
@pytest.mark.parametrize("name", ["C3", "C5", "C6"])
def test_loop_matches_numpy_reference(name, integrator):
    ref = np_reference(name)
    res = jax.jit(run_fn(name, N_REF, integrator=INTEGRATORS[integrator]))(PARAMS)
    tr = res.trajectory
    np.testing.assert_allclose(tr.t, ref["t"], rtol=1e-14, atol=1e-15)
    # observed agreement is 1e-13 (fixed20) to 1e-14 (adaptive); tolerances leave 100x margin
    np.testing.assert_allclose(tr.states, ref["states"], rtol=1e-10, atol=1e-11)
    u_scale = np.max(np.abs(ref["u"]))
    for key in ("u", "r_d", "r", "r_obs"):
        np.testing.assert_allclose(
            getattr(tr, key), ref[key], rtol=1e-10, atol=1e-11 * u_scale, err_msg=key
        )
    assert not bool(res.metrics.diverged)
    assert int(res.metrics.solver_failures) == 0
    # metrics over the whole run equal the numpy RMS / max of e = (x1 - y1, x2 - y2)
    e = ref["states"][:, [0, 1]] - ref["states"][:, [2, 3]]
    np.testing.assert_allclose(res.metrics.rms, np.sqrt(np.mean(e**2, axis=0)), rtol=1e-9)
    np.testing.assert_allclose(res.metrics.max_abs, np.max(np.abs(e), axis=0), rtol=1e-9)
    assert int(res.metrics.count) == N_REF
    # the RFPT controllers really deform: r (C6) or u (C5) differ from their undeformed values
    if name == "C6":
        assert np.max(np.abs(ref["r"] - ref["r_d"])) > 1.0
    np.testing.assert_array_equal(tr.r[0], tr.r_d[0])  # first cycle undeformed


def test_reference_controllers_differ():
    """Sanity of the reference itself: the three controllers give different closed loops."""
    u = {n: np_reference(n)["u"][:, 0] for n in ("C3", "C5", "C6")}
    assert u["C3"][0] == u["C5"][0] == u["C6"][0]  # same first cycle
    assert np.max(np.abs(u["C6"] - u["C3"])) > 1.0
    assert np.max(np.abs(u["C5"] - u["C3"])) > 1.0


# ---------------------------------------------------------------------------------------------
# vmap, retracing


N_SHORT = 300


@cache
def c6_run():
    return run_fn("C6", N_SHORT, window=(0.1, 0.3))


def test_vmap_over_g2_A_equals_loop():
    run = c6_run()
    # all inside the contraction region (q = -100 A f', f' ~ 1): with A >~ 2e-2 the loop is
    # chaotic and batched vs unbatched rounding differences grow to O(1)
    As = jnp.array([2e-3, 5e-3, 1e-2, 1.5e-2])

    def f(A):
        return run(with_g2(PARAMS, A=A))

    batch = jax.jit(jax.vmap(f))(As)
    single = jax.jit(f)
    for i, A in enumerate(As):
        one = single(A)
        for a, b in zip(jax.tree.leaves(one), jax.tree.leaves(batch), strict=True):
            np.testing.assert_allclose(b[i], a, rtol=1e-12, atol=1e-14)
    # and the sweep is not degenerate
    assert np.all(np.diff(np.asarray(batch.metrics.rms[:, 0])) != 0.0)


def test_new_parameter_values_do_not_retrace():
    traces = []
    run = c6_run()

    @jax.jit
    def f(p):
        traces.append(None)
        return run(p)

    r1 = f(PARAMS)
    p2 = with_g2(PARAMS, A=f64(2e-2), K=f64(-150.0))
    p2 = {**p2, "kinematic": {"Lambda": f64(6.0)}}
    p2 = {**p2, "plant": {**p2["plant"], "alpha2": f64(0.9)}}
    r2 = f(p2)
    assert len(traces) == 1
    assert float(r1.metrics.sum_sq[0]) != float(r2.metrics.sum_sq[0])


# ---------------------------------------------------------------------------------------------
# gradients


def _rms_e1_fn(n_cycles=500, window=(0.2, 0.5)):
    # metrics only, as a tuning job would run it
    run = run_fn("C6", n_cycles, window=window, save=False)

    def rms_e1(A, lam):
        p = with_g2(PARAMS, A=A)
        p = {**p, "kinematic": {"Lambda": lam}}
        return run(p).metrics.rms[0]

    return rms_e1


def test_gradient_matches_finite_differences():
    rms_e1 = _rms_e1_fn()
    A0, lam0 = f64(1e-2), f64(5.0)
    val, (gA, gL) = jax.jit(jax.value_and_grad(rms_e1, argnums=(0, 1)))(A0, lam0)
    f = jax.jit(rms_e1)
    hA, hL = 1e-4 * float(A0), 1e-4 * float(lam0)  # FD error ~1e-8 here
    fdA = (float(f(A0 + hA, lam0)) - float(f(A0 - hA, lam0))) / (2 * hA)
    fdL = (float(f(A0, lam0 + hL)) - float(f(A0, lam0 - hL))) / (2 * hL)
    assert float(val) > 0.0
    assert abs(fdA) > 1e-3 and abs(fdL) > 1e-6  # both derivatives are really there
    assert float(gA) == pytest.approx(fdA, rel=1e-6)
    assert float(gL) == pytest.approx(fdL, rel=1e-6)


# ---------------------------------------------------------------------------------------------
# divergence


def test_diverging_point_is_masked_in_batch():
    # middle point: G2 with B = -1 is anti-contractive (q > 0) and K = -1e12 makes the
    # deformed response astronomically large: the integration of cycle n = 1 (the first
    # deformed one) overflows to non-finite values
    run = run_fn("C6", N_SHORT, window=(0.0, 0.3))
    Bs = jnp.array([1.0, -1.0, 1.0])
    Ks = jnp.array([-100.0, -1e12, -150.0])

    def f(B, K):
        return run(with_g2(PARAMS, B=B, K=K))

    batch = jax.jit(jax.vmap(f))(Bs, Ks)
    m = batch.metrics
    np.testing.assert_array_equal(m.diverged, [False, True, False])
    assert float(m.diverged_at[1]) == pytest.approx(DT)  # cycle n = 1 diverges
    assert np.all(np.isinf(np.asarray(m.diverged_at)[[0, 2]]))
    # nothing non-finite leaks out: trajectory, final state, sums
    for leaf in (*batch.trajectory, batch.final_state, m.sum_sq, m.max_abs):
        assert bool(jnp.all(jnp.isfinite(leaf)))
    # frozen at the last good state (the one reached after cycle 0)
    states = np.asarray(batch.trajectory.states[1])
    np.testing.assert_array_equal(states[2:], np.broadcast_to(states[1], states[2:].shape))
    np.testing.assert_array_equal(batch.final_state[1], states[1])
    assert int(m.count[1]) == 2  # cycles 0 and 1 counted, nothing after
    # the neighbours are exactly what they are alone
    single = jax.jit(f)
    for i in (0, 2):
        one = single(Bs[i], Ks[i])
        for a, b in zip(jax.tree.leaves(one), jax.tree.leaves(batch), strict=True):
            np.testing.assert_allclose(b[i], a, rtol=1e-12, atol=1e-14)
        assert float(one.metrics.rms[0]) < 1.0


def test_bound_marks_divergence_and_freezes():
    # B = -1, K = -100: anti-contractive; the slave velocity runs off (~1e3 within 20 ms)
    run = jax.jit(run_fn("C6", N_SHORT, bound=1e3))
    res = run(with_g2(PARAMS, B=f64(-1.0)))
    m = res.metrics
    assert bool(m.diverged)
    t_div = float(m.diverged_at)
    assert 0.002 < t_div < 0.1
    n_div = int(round(t_div / DT))
    states = np.asarray(res.trajectory.states)
    assert np.all(np.abs(states) < 1e3)
    # the state is frozen from the diverging cycle on
    np.testing.assert_array_equal(
        states[n_div + 1 :], np.broadcast_to(states[n_div], (299 - n_div, 4))
    )
    assert int(m.count) == n_div + 1
    # with the default bound the same run is not marked (it stays bounded, just bad)
    assert not bool(jax.jit(run_fn("C6", N_SHORT))(with_g2(PARAMS, B=f64(-1.0))).metrics.diverged)


# ---------------------------------------------------------------------------------------------
# saving


def test_save_false_same_metrics_and_save_every():
    run_all = jax.jit(run_fn("C6", N_SHORT, window=(0.1, 0.3)))(PARAMS)
    run_none = jax.jit(run_fn("C6", N_SHORT, window=(0.1, 0.3), save=False))(PARAMS)
    run_k = jax.jit(run_fn("C6", N_SHORT, window=(0.1, 0.3), save_every=5))(PARAMS)
    assert run_none.trajectory is None
    for other in (run_none, run_k):
        for a, b in zip(other.metrics, run_all.metrics, strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-13, atol=0)
        np.testing.assert_allclose(other.final_state, run_all.final_state, rtol=1e-13)
    assert int(run_all.metrics.count) == 200  # t_n = 0.1 ... 0.299
    assert run_k.trajectory.t.shape == (60,)
    for a, b in zip(run_k.trajectory, run_all.trajectory, strict=True):
        np.testing.assert_allclose(a, b[::5], rtol=1e-13, atol=0)


def test_saving_and_checkpointed_loops_trace_the_cycle_once():
    """With ``save_every = 1`` (``rfpt run``'s default) the saving loop traces the cycle as
    often as the metrics-only loop: no loop of zero further cycles (which JAX would trace and
    lower, a second copy of the whole cycle) follows the recorded one.  Nor does one follow
    checkpointed segments that divide the run (the tune's default, ``default_checkpoint``)."""
    calls = []

    def counted(t, x, p):
        calls.append(1)
        return EXP.error_fn(t, x, p)

    counts = {}
    layouts = {"saving": {}, "metrics only": {"save": False}, "every 5": {"save_every": 5},
               "segments of 5": {"save": False, "checkpoint": 5},
               "segments of 3": {"save": False, "checkpoint": 3}}  # fmt: skip
    for label, kw in layouts.items():
        calls.clear()
        jax.make_jaxpr(run_fn("C6", 10, **(kw | {"error_fn": counted})))(PARAMS)
        counts[label] = len(calls)
    assert counts["saving"] == counts["metrics only"] == counts["segments of 5"], counts
    assert counts["every 5"] > counts["saving"], counts  # the recorded cycle and the other four
    assert counts["segments of 3"] > counts["segments of 5"], counts  # and the 10th cycle


def test_bad_save_every_rejected():
    with pytest.raises(ValueError):
        run_fn("C6", 10, save_every=3)(PARAMS)
    with pytest.raises(ValueError):
        run_fn("C6", 0)(PARAMS)


def test_float64_in_any_import_order_and_guard_when_turned_off():
    # importing any part of rfpt_jax first turns float64 on (nothing is built at import time,
    # so ch. 10's network is float64 too); turning it off afterwards makes simulate refuse
    code = textwrap.dedent(
        """
        import jax
        assert not jax.config.read("jax_enable_x64")
        from rfpt_jax.experiments import ch10_nn_pendulum as ch10   # a chapter module first
        import jax.numpy as jnp
        assert jnp.zeros(1).dtype == jnp.float64
        assert ch10._network().layers[0].weight.dtype == jnp.float64
        import rfpt_jax
        exp = rfpt_jax.get("ch6-duffing")
        jax.config.update("jax_enable_x64", False)
        try:
            rfpt_jax.simulate(exp.plant, exp.controllers["C6"](), exp.params,
                              [2.0, 2.0, 3.0, 3.0], dt_cycle=1e-3, n_cycles=10,
                              error_fn=exp.error_fn)
        except rfpt_jax.PrecisionError as e:
            print("PrecisionError:", e)
        else:
            raise SystemExit("no PrecisionError")
        """
    )
    env = {**os.environ, "JAX_ENABLE_X64": "0", "JAX_PLATFORMS": "cpu"}
    # (rfpt_jax and rfpt_jax.experiments import no JAX: float64 is set for when JAX comes)
    for first in ("rfpt_jax.plants.duffing", "rfpt_jax.experiments", "rfpt_jax"):
        head = f"import {first}\nimport jax.numpy as jnp\nassert jnp.ones(2).dtype == jnp.float64\n"
        proc = subprocess.run(
            [sys.executable, "-c", head], env=env, capture_output=True, text=True, timeout=120
        )
        assert proc.returncode == 0, (first, proc.stderr)
    proc = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr
    assert "PrecisionError" in proc.stdout and "float64" in proc.stdout


# ---------------------------------------------------------------------------------------------
# Regressions of bugs found while writing this suite.


def test_grad_through_save_true_equals_save_false():
    # save=True once used a fori_loop with traced bounds, which has no reverse mode
    saved, bare = run_fn("C6", 8, save_every=2), run_fn("C6", 8, save=False)
    # jitted: the same reverse mode, one compile each instead of op-by-op scans (21 -> 13 s CPU)
    g_saved = jax.jit(jax.grad(lambda A: saved(with_g2(PARAMS, A=A)).metrics.sum_sq[0]))(f64(1e-2))
    g_bare = jax.jit(jax.grad(lambda A: bare(with_g2(PARAMS, A=A)).metrics.sum_sq[0]))(f64(1e-2))
    assert float(g_bare) != 0.0
    assert float(g_saved) == pytest.approx(float(g_bare), rel=1e-12)


def test_gradient_finite_at_diverged_point():
    # the frozen state hides the overflow; the backward pass must not see 0 * inf either
    run = run_fn("C6", 3, save=False)

    def loss(A):
        return run(with_g2(PARAMS, A=A, B=f64(-1.0), K=f64(-1e12))).metrics.sum_sq[0]

    assert bool(run(with_g2(PARAMS, A=f64(1e-2), B=f64(-1.0), K=f64(-1e12))).metrics.diverged)
    g = jax.jit(jax.grad(loss))(f64(1e-2))
    assert bool(jnp.isfinite(g))


def test_without_the_nan_safe_vjp_the_forward_run_is_the_same_and_its_gradient_nan():
    # the sweep turns the custom VJP off (it never differentiates): the forward computation is
    # bit for bit the same, and the gradient through the diverging cycle shows what it is for
    safe, plain = run_fn("C6", 3, save=False), run_fn("C6", 3, save=False, nan_safe_vjp=False)
    Bs, Ks = jnp.array([1.0, -1.0]), jnp.array([-100.0, -1e12])  # the second point diverges
    batch = [
        jax.jit(jax.vmap(lambda B, K, r=r: r(with_g2(PARAMS, A=f64(1e-2), B=B, K=K)).metrics))(
            Bs, Ks
        )
        for r in (safe, plain)
    ]
    for a, b in zip(*batch, strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert np.asarray(batch[0].diverged).tolist() == [False, True]

    def loss(run, A):
        return run(with_g2(PARAMS, A=A, B=f64(-1.0), K=f64(-1e12))).metrics.sum_sq[0]

    assert bool(jnp.isfinite(jax.jit(jax.grad(lambda A: loss(safe, A)))(f64(1e-2))))
    assert not bool(jnp.isfinite(jax.jit(jax.grad(lambda A: loss(plain, A)))(f64(1e-2))))


def test_metrics_rms_of_vmapped_result():
    # each batch member is divided by its own count; the diverged member's RMS is inf, not the
    # RMS of its few samples before the divergence (nor 0)
    run = run_fn("C6", 6, save=False)
    batch = jax.jit(jax.vmap(lambda B, K: run(with_g2(PARAMS, A=f64(1e-2), B=B, K=K))))(
        jnp.array([1.0, -1.0, 1.0]), jnp.array([-100.0, -1e12, -100.0])
    )
    counts = np.asarray(batch.metrics.count)
    assert counts[0] != counts[1]
    assert np.asarray(batch.metrics.diverged).tolist() == [False, True, False]
    rms = np.asarray(batch.metrics.rms)
    assert rms.shape == (3, 2)
    expected = np.sqrt(np.asarray(batch.metrics.sum_sq) / counts[:, None])
    np.testing.assert_allclose(rms[[0, 2]], expected[[0, 2]], rtol=1e-14)
    assert np.all(np.isposinf(rms[1]))


def test_metrics_rms_without_window_samples_is_nan():
    exp = get("ch6-duffing")
    res = rfpt_jax.simulate(
        exp.plant,
        exp.controllers["C6"](),
        PARAMS,
        exp.initial_state(PARAMS),
        dt_cycle=1e-3,
        n_cycles=5,
        error_fn=exp.error_fn,
        window=(1.0, 2.0),  # after the horizon: no samples
        save=False,
    )
    assert int(res.metrics.count) == 0 and not bool(res.metrics.diverged)
    assert np.all(np.isnan(np.asarray(res.metrics.rms)))


# ---------------------------------------------------------------------------------------------
# exogenous states (a master integrated once per batch)


def _exogenous_plants():
    from rfpt_jax.experiments import get as get_exp

    return [get_exp("ch6-duffing"), get_exp("ch5-chua")]


@pytest.mark.parametrize("exp", _exogenous_plants(), ids=lambda e: e.name)
def test_exogenous_field_equals_the_vector_field_rows(exp):
    """Whatever the control and the other states: the rows of the exogenous states."""
    plant = exp.plant
    idx = rfpt_jax.plant.exogenous_indices(plant)
    assert 0 < len(idx) < len(plant.state_names)
    p = _arrays(exp.params["plant"])
    rng = np.random.default_rng(3)
    for _ in range(20):
        t = f64(rng.uniform(0, 10))
        x = f64(rng.normal(scale=2.0, size=len(plant.state_names)))
        u = f64(rng.normal(scale=5.0, size=len(plant.input_names)))
        full = np.asarray(plant.vector_field(t, x, u, p))
        own = np.asarray(plant.exogenous_field(t, x[jnp.asarray(idx)], p))
        np.testing.assert_allclose(own, full[list(idx)], rtol=1e-15, atol=0)


def _loop_carry_shapes(jaxpr):
    """The output shapes of every loop (``while``, or ``scan``: a ``fori_loop`` with static
    bounds) in a jaxpr, nested ones included."""
    out = []
    for eqn in jaxpr.eqns:
        if eqn.primitive.name in ("while", "scan"):
            out.append([tuple(v.aval.shape) for v in eqn.outvars])
        for v in eqn.params.values():
            inner = getattr(v, "jaxpr", None)
            if inner is not None and hasattr(inner, "eqns"):
                out += _loop_carry_shapes(inner)
    return out


def test_exogenous_states_are_integrated_once_per_batch():
    """Under ``vmap`` over RFPT's ``A`` the per-component layout carries the master's ``x1, x2``
    through the Runge-Kutta loop as scalars (one trajectory for the batch) and the slave's
    ``y1, y2`` per point; the vector layout carries the whole state per point."""
    run_split = run_fn("C6", 20, save=False, split_state=True)
    run_vec = run_fn("C6", 20, save=False)
    A = jnp.linspace(1e-3, 1e-2, 5)

    def shapes(run):
        jaxpr = jax.make_jaxpr(jax.vmap(lambda a: run(with_g2(PARAMS, A=a))))(A).jaxpr
        return _loop_carry_shapes(jaxpr)

    # the substep loop carries a counter, the state and the FSAL stage (its derivative)
    master, slave = [(), ()], [(5,), (5,)]
    assert [(), *master, *slave, *master, *slave] in shapes(run_split)
    assert [(), (5, 4), (5, 4)] in shapes(run_vec)


def test_exogenous_layout_agrees_with_the_vector_layout_and_freezes_the_master():
    """Same metrics to rounding on a contractive point; a diverging point keeps the state it
    had when it diverged, master included, as in the vector layout."""
    As = jnp.array([1e-2, 1e-2])
    Bs = jnp.array([1.0, -1.0])
    Ks = jnp.array([-100.0, -1e12])

    def batch(split):
        run = run_fn("C6", N_SHORT, window=(0.1, 0.3), save=False, split_state=split)
        return jax.jit(jax.vmap(lambda a, b, k: run(with_g2(PARAMS, A=a, B=b, K=k))))(As, Bs, Ks)

    split, vec = batch(True), batch(False)
    np.testing.assert_array_equal(split.metrics.diverged, [False, True])
    np.testing.assert_array_equal(split.metrics.diverged_at, vec.metrics.diverged_at)
    np.testing.assert_allclose(split.metrics.rms[0], vec.metrics.rms[0], rtol=1e-10)
    np.testing.assert_allclose(split.final_state, vec.final_state, rtol=1e-12, atol=1e-14)
    # the diverged point's master stopped at cycle 1, the live one's ran on to t = 0.3 s
    assert float(jnp.abs(split.final_state[1, 0] - split.final_state[0, 0])) > 1e-3


def test_exogenous_states_must_be_state_names_with_a_field():
    from rfpt_jax.plants.duffing import Duffing

    class NoField(Duffing):
        exogenous_states = ("x1", "x2")
        exogenous_field = rfpt_jax.AbstractPlant.exogenous_field

    class Stray(Duffing):
        exogenous_states = ("x1", "z")

    class Twice(Duffing):
        exogenous_states = ("x1", "x1")

    class NoComma(Duffing):
        exogenous_states = "x1"

    cases = [
        (NoField, "does not implement exogenous_field"),
        (Stray, r"names \['z'\], not in state_names"),
        (Twice, r"names \['x1'\] more than once"),
        (NoComma, "trailing comma"),
    ]
    for cls, needle in cases:
        with pytest.raises(TypeError, match=needle):
            cls()


def _coupled_field(self, t, x, u, params):
    """Duffing's vector field with the master pulled towards the slave (not exogenous then)."""
    from rfpt_jax.plants.duffing import Duffing

    return Duffing.vector_field(self, t, x, u, params).at[1].add(-5.0 * (x[0] - x[2]))


def test_a_subclass_that_changes_the_vector_field_must_confirm_or_redo_the_exogenous_field():
    """Overriding ``vector_field`` while inheriting ``exogenous_field`` is refused at
    construction; confirming the inherited field (wrongly, here) is caught by
    :func:`rfpt_jax.check_exogenous`, which passes on the thesis plants."""
    from rfpt_jax.params import as_arrays
    from rfpt_jax.plants.duffing import Duffing

    Coupled = type("Coupled", (Duffing,), {"vector_field": _coupled_field})
    with pytest.raises(TypeError, match="overrides vector_field but inherits exogenous_field"):
        Coupled()
    Confirmed = type("Confirmed", (Coupled,), {"exogenous_field": Duffing.exogenous_field})
    Unlinked = type("Unlinked", (Coupled,), {"exogenous_states": ()})
    base = as_arrays(EXP.params)
    x0 = EXP.initial_state(base)
    with pytest.raises(ValueError, match="gives dx2/dt = -5.2000000000000002 but vector_field"):
        rfpt_jax.check_exogenous(Confirmed(), 0.0, x0, base["plant"])
    # nothing declared: nothing to check
    rfpt_jax.check_exogenous(Unlinked(), 0.0, x0, base["plant"])
    for exp in _exogenous_plants():
        p = as_arrays(exp.params)
        rfpt_jax.check_exogenous(exp.plant, 0.0, exp.initial_state(p), p["plant"])
