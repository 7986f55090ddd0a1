"""The benchmark's numpy baseline is the same computation as ``rfpt_jax.simulate``.

``scripts/bench.py`` compares the project's sweep with a numpy program that re-implements the
C6 loop (PD + G2, Tsit5 with fixed substeps); the ratio means something only if both compute
the same thing.  Here the numpy program and a vmapped ``simulate`` run the same points and must
agree to rounding on every metric the sweep stores.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rfpt_jax.experiments import get
from rfpt_jax.loop import FixedStep, simulate

BENCH = Path(__file__).resolve().parents[1] / "scripts" / "bench.py"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("rfpt_bench", BENCH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _simulate(exp, A, K, *, n_cycles, window, bound):
    controller = exp.controllers["C6"]()
    base = jax.tree.map(lambda v: jnp.asarray(v, dtype=float), dict(exp.params))

    def one(a, k):
        p = dict(base)
        p["rfpt"] = {**base["rfpt"], "G2": {**base["rfpt"]["G2"], "A": a, "K": k}}
        res = simulate(
            exp.plant,
            controller,
            p,
            exp.initial_state(p),
            dt_cycle=exp.settings.dt_cycle,
            n_cycles=n_cycles,
            error_fn=exp.error_fn,
            integrator=FixedStep(substeps=exp.settings.substeps),
            window=window,
            save=False,
            bound=bound,
        )
        return res.metrics, res.final_state

    return jax.jit(jax.vmap(one))(jnp.asarray(A), jnp.asarray(K))


def test_tableau_is_diffrax_tsit5(bench):
    tab = diffrax.Tsit5.tableau
    for row, ref in zip(bench.TSIT5_A, tab.a_lower, strict=True):
        assert np.array_equal(np.asarray(row), np.asarray(ref, dtype=float))
    assert np.array_equal(np.asarray(bench.TSIT5_B), np.asarray(tab.b_sol, dtype=float)[:6])
    assert tab.b_sol[6] == 0.0
    assert np.array_equal(np.asarray(bench.TSIT5_C), np.asarray(tab.c, dtype=float))


def test_numpy_program_equals_simulate(bench):
    exp = get("ch6-duffing")
    # thesis point, two more contractive points, one at the false fixed point -K (K > 0),
    # which the low bound turns into a divergence at a known cycle
    A = np.array([1e-2, 3e-3, 2e-2, 1e-2])
    K = np.array([-100.0, -30.0, -60.0, 100.0])
    n_cycles, window, bound = 300, (0.05, 0.3), 20.0
    m, final = _simulate(exp, A, K, n_cycles=n_cycles, window=window, bound=bound)
    ref = bench.numpy_c6(
        bench.grid_params(exp.params, A, K),
        n_cycles=n_cycles,
        dt=exp.settings.dt_cycle,
        substeps=exp.settings.substeps,
        window=window,
        bound=bound,
    )
    count = np.asarray(m.count)
    rms, max_abs = np.asarray(m.rms), np.asarray(m.max_abs)
    close = dict(rtol=1e-11, atol=1e-12)
    np.testing.assert_allclose(ref["final_state"], np.asarray(final).T, **close)
    np.testing.assert_allclose(ref["rms_e1"], rms[:, 0], **close)
    np.testing.assert_allclose(ref["rms_e2"], rms[:, 1], **close)
    np.testing.assert_allclose(ref["max_abs_e1"], max_abs[:, 0], **close)
    np.testing.assert_allclose(ref["max_abs_e2"], max_abs[:, 1], **close)
    np.testing.assert_allclose(ref["max_abs_dG"], np.asarray(m.max_abs_dG), **close)
    np.testing.assert_allclose(ref["gap_final"], np.asarray(m.gap_final), **close)
    np.testing.assert_allclose(ref["max_abs_u"], np.asarray(m.max_abs_u), **close)
    np.testing.assert_array_equal(
        ref["noncontractive_fraction"], np.asarray(m.noncontractive) / count
    )
    np.testing.assert_array_equal(ref["chatter_fraction"], np.asarray(m.chatter) / count)
    diverged = np.asarray(m.diverged)
    np.testing.assert_array_equal(ref["diverged"], diverged)
    assert diverged.tolist() == [False, False, False, True]
    np.testing.assert_array_equal(ref["diverged_at"][3], np.asarray(m.diverged_at)[3])
    assert np.all(ref["rms_e1"][:3] < 2.0)


def test_scipy_loop_agrees(bench):
    """The hand-written solve_ivp loop is the same loop too (a different, accurate integrator)."""
    exp = get("ch6-duffing")
    n = 40
    rms = bench.scipy_loop(bench.grid_params(exp.params, 1e-2, -100.0), n, exp.settings.dt_cycle)
    ref = bench.numpy_c6(
        bench.grid_params(exp.params, np.array([1e-2]), np.array([-100.0])),
        n_cycles=n,
        dt=exp.settings.dt_cycle,
        substeps=exp.settings.substeps,
    )
    assert abs(rms - ref["rms_e1"][0]) < 1e-9


def test_fused_loop_equals_simulate(bench):
    """The fused baseline computes the same window RMS as the engine (contractive points)."""
    exp = get("ch6-duffing")
    A = np.array([1e-2, 3e-3, 2e-2, 5e-3])
    K = np.array([-100.0, -30.0, -60.0, -200.0])
    n_cycles, window = 300, (0.05, 0.3)
    m, _ = _simulate(exp, A, K, n_cycles=n_cycles, window=window, bound=1e8)
    fn = bench.fused_c6(
        exp.params,
        n_cycles=n_cycles,
        dt=exp.settings.dt_cycle,
        substeps=exp.settings.substeps,
        window=window,
    )
    rms = np.asarray(fn(jnp.asarray(A), jnp.asarray(K)))
    np.testing.assert_allclose(rms, np.asarray(m.rms)[:, 0], rtol=1e-11, atol=1e-13)
    assert np.all(rms < 2.0) and np.all(rms > 0.0)


def test_gpu_platform_without_gpu_exits_2(tmp_path):
    import subprocess
    import sys

    if any(d.platform == "gpu" for d in jax.devices()):
        pytest.skip("a GPU is present")
    env = {**__import__("os").environ, "JAX_PLATFORMS": ""}
    r = subprocess.run(
        [sys.executable, str(BENCH), "--platform", "gpu", "--out", str(tmp_path)],
        capture_output=True, text=True, env=env, timeout=300,
    )  # fmt: skip
    assert r.returncode == 2
    assert r.stderr.strip().splitlines()[-1] == "bench.py: no GPU present; nothing was run"
    assert not (tmp_path / "bench.json").exists()
