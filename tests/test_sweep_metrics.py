"""The sweep's in-loop metrics after issue 26's cheaper loop (``docs/engine.md``, "Cheaper
in-loop metrics"): the same numbers as the plain per-cycle loop, and as a reduction in numpy
over the stored per-cycle trajectories of the same points."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rfpt_jax import sweep
from rfpt_jax.experiments import get
from rfpt_jax.experiments.base import run_loop
from rfpt_jax.loop import _cycles_before_window
from rfpt_jax.params import as_arrays, replace_leaf
from rfpt_jax.sweep.engine import SWEEP_METRICS

EXP = get("ch6-duffing")
# one point of each class (tests/test_sweep.py's SMALL grid and window): A = 1e-4 bounded,
# 1e-2 converged, 2.5e-2 chattering, 1 false fixed point; K = 1e10 diverges
A = [1e-4, 1e-2, 2.5e-2, 1.0]
K = [-100.0, 1e10]
EXPECTED = ["bounded", "diverged", "converged", "diverged", "chattering", "diverged",
            "false_fixed_point", "diverged"]  # fmt: skip
HORIZON, WINDOW = 5.0, (2.0, 5.0)
STORED = SWEEP_METRICS | {"sum_sq", "count", "diverged", "diverged_at", "solver_failures"}


@pytest.fixture(scope="module")
def runs():
    """The sweep's batch function on the 8 points, and two plain runs of the same per-cycle
    loop (per-component layout, as the sweep): one without ``split_window`` (every cycle runs
    the whole update) and one saving every cycle."""
    cfg = sweep.parse_config(
        {
            "experiment": "ch6-duffing", "controller": "C6", "horizon": HORIZON,
            "window": list(WINDOW), "grid": {"rfpt.A": {"values": A}, "rfpt.K": {"values": K}},
        }
    )  # fmt: skip
    cols = [jnp.asarray(c) for c in sweep.block_columns(cfg, (slice(0, 4), slice(0, 2)), 8)]
    lean, _ = sweep.batch_function(cfg)(cols)
    controller = EXP.controllers["C6"]()
    base = as_arrays(EXP.params)
    n = int(round(HORIZON / cfg.dt_cycle))

    def plain(a, k, save):
        p = replace_leaf(replace_leaf(base, "rfpt.G2.A", a), "rfpt.G2.K", k)
        return run_loop(EXP, controller, p, dt_cycle=cfg.dt_cycle, n_cycles=n,
                        substeps=cfg.substeps, window=WINDOW, save=save,
                        metrics=SWEEP_METRICS, split_state=True, nan_safe_vjp=False)  # fmt: skip

    whole = jax.jit(jax.vmap(lambda a, k: plain(a, k, False).metrics))(*cols)
    saved = jax.jit(jax.vmap(lambda a, k: plain(a, k, True)))(*cols)
    return cfg, lean, whole, saved


def _np(m):
    return {f: np.asarray(v) for f, v in zip(m._fields, m, strict=True)}


def test_the_sweeps_metrics_equal_the_plain_loops_bit_for_bit(runs):
    """Splitting off the cycles before the window, copying a scalar iteration's spectral
    radius from |G'| and computing the divergence check once per cycle change no stored
    number: every metric equals the plain loop's (whole update every cycle) to the bit, and
    the classes are one of each."""
    cfg, lean, whole, _ = runs
    lean, whole = _np(lean), _np(whole)
    for name in sorted(STORED):
        np.testing.assert_array_equal(lean[name], whole[name], err_msg=name)
    arrays = sweep.metrics_to_arrays(runs[1], cfg, EXP.error_names)
    assert list(arrays["stability"]) == EXPECTED
    assert np.all(arrays["max_rho_dG"][np.isfinite(arrays["max_abs_dG"])] > 0)


def test_the_sweeps_metrics_equal_a_reduction_of_the_saved_cycles(runs):
    """The window metrics recomputed in numpy from every saved cycle (errors from the states,
    |G'|, the applied control and the ch. 8.1 detector run over it) against the sweep's."""
    _, lean, _, saved = runs
    m = _np(lean)
    tr = saved.trajectory
    t, x, u, dG = (np.asarray(v) for v in (tr.t, tr.states, tr.u, tr.dG))
    names = EXP.plant.state_names
    e = np.stack([x[..., names.index("x1")] - x[..., names.index("y1")],
                  x[..., names.index("x2")] - x[..., names.index("y2")]], axis=-1)  # fmt: skip
    div_at = np.asarray(saved.metrics.diverged_at)
    np.testing.assert_array_equal(div_at, m["diverged_at"])
    assert m["diverged"].tolist() == [False, True] * 4
    # the cycles that count: in the window, up to and including the one that diverged
    w = (t >= WINDOW[0]) & (t <= WINDOW[1]) & (t <= div_at[:, None])
    alive = t < div_at[:, None]
    np.testing.assert_array_equal(m["count"], w.sum(axis=1))
    ww = w[..., None]
    np.testing.assert_allclose(m["sum_sq"], np.sum(np.where(ww, e * e, 0.0), 1), rtol=1e-12)
    np.testing.assert_allclose(m["max_abs"], np.max(np.where(ww, np.abs(e), 0.0), 1), rtol=1e-12)
    dG_w = np.where(w, dG, np.nan)
    for name in ("max_abs_dG", "max_rho_dG"):
        np.testing.assert_allclose(m[name], np.fmax.reduce(dG_w, axis=1), rtol=1e-12, err_msg=name)
    for name in ("noncontractive", "rho_noncontractive"):
        np.testing.assert_array_equal(m[name], np.sum(w & (dG >= 1.0), axis=1), err_msg=name)
    np.testing.assert_allclose(m["max_abs_u"], np.max(np.where(w, np.abs(u[..., 0]), 0.0), 1),
                               rtol=1e-12)  # fmt: skip
    # the detector buf_n = beta buf_{n-1} + <u_{n-1}, u_n> (beta = 0.5), from the second cycle
    buf = np.zeros(t.shape[0])
    chatter = np.zeros(t.shape[0], dtype=int)
    for n in range(t.shape[1]):
        if n:
            step = alive[:, n]
            buf = np.where(step, 0.5 * buf + np.sum(u[:, n - 1] * u[:, n], axis=-1), buf)
        chatter += w[:, n] & (buf < 0.0)
    np.testing.assert_array_equal(m["chatter"], chatter)
    assert chatter[4] > 0.25 * w[4].sum()  # the chattering point does chatter
    assert m["noncontractive"][4] > 0 and m["noncontractive"][2] == 0


@pytest.mark.parametrize(
    ("t0", "dt", "window", "n", "expected"),
    [
        (0.0, 1e-3, (5.0, 20.0), 20000, 4999),
        (0.0, 1e-3, (0.0, 1.0), 1000, 0),
        (0.0, 1e-3, None, 1000, 0),
        (0.0, 1e-3, (-np.inf, 1.0), 1000, 0),
        (0.0, 1e-3, (50.0, 60.0), 1000, 1000),  # a window after the horizon: every cycle
        (2.0, 0.1, (2.35, 3.0), 10, 2),
    ],
)
def test_cycles_split_off_before_the_window_start_before_it(t0, dt, window, n, expected):
    got = _cycles_before_window(t0, dt, window, n)
    assert got == expected
    if got:
        t_last = t0 + (got - 1) * dt
        assert t_last < window[0] - 0.5 * dt  # a cycle's margin, far beyond rounding


def test_no_split_when_the_window_is_traced():
    assert jax.jit(lambda s: _cycles_before_window(0.0, 1e-3, (s, 2.0), 10) + s)(1.0) == 1.0
