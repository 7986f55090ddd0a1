"""Throughput of the ch. 6 Duffing loop with C6 (PD + G2), three ways, as ratios in one run.

All three run the same closed loop (thesis eqs. 3.6-3.7 plant, PD law 6.6, G2 eq. 4.8 with the
first cycle undeformed, the approximate inverse model of ch. 6.2, the realized response ``y2'``
observed at the end of each 1 ms cycle) on the same ``A x K`` grid around the thesis point
``A = 1e-2, K = -100``:

* ``project``  the product path: a sweep config (TOML) through :func:`rfpt_jax.sweep.run_sweep`
               into a zarr store (``jit(vmap(simulate))`` in blocks, Tsit5 with the
               experiment's 2 fixed substeps per cycle, all the sweep's metrics);
* ``numpy``    a numpy program vectorised over the grid (arrays of shape ``(n_points,)``) with
               the *same* fixed-step integrator (Tsit5, diffrax's tableau, FSAL) and the same
               in-loop metrics, so its ``rms_e1`` agrees with the sweep's to rounding;
* ``fused``    a minimal hand-written JAX loop of the same computation (:func:`fused_c6`: the
               same Tsit5 x2 substeps, the same controller, the window RMS of ``e1`` and
               nothing else), vmapped and split over the same devices: the honest measure of
               the engine's overhead (``ratio_fused`` = project / fused).  Its master
               (``x1, x2``) depends on no swept value, so under ``vmap`` it stays one
               unbatched trajectory, integrated once per batch instead of once per point;
               ``fused/pt`` (``fused_per_point``, ``ratio_fused_per_point``) is the same loop
               with the master carried per point (the engine does the same as ``fused`` since
               the Duffing plant declares its master ``exogenous_states``);
* ``scipy``    the way it is done by hand: a Python loop over cycles, one point at a time, one
               ``scipy.integrate.solve_ivp`` (RK45, ``max_step = dt/2``) per cycle, on a small
               sample of points; its rate per point is extrapolated to the grid (a loop over
               points does not get faster per point).

Throughput is trajectory-cycles per second (points x cycles / seconds); the project's excludes
compilation (reported separately) and includes writing the zarr store.  ``peak_rss_mb`` is the
process's ``ru_maxrss``; ``peak_rss_after_sweep_mb`` the same when the sweep ended (it runs
first), which is the sweep's own peak.

Correctness: ``max_abs_diff_rms_e1`` is the largest ``|rms_e1|`` difference between the
sweep's store and the numpy program over the grid points where the loop contracts (the sweep's
``contractive``: ``|G'| < 1`` all through the window).  There the last-bit differences of the
two implementations die out (~1e-14).  Where the loop chatters or runs to the false fixed
point, rounding differences grow cycle by cycle, as between any two runs of an unstable loop,
so ``max_abs_diff_rms_e1_all_points`` is large there and means nothing.

    python scripts/bench.py [--quick] [--points N] --out DIR
    python scripts/bench.py --sizes 256,1024,4096,16384 [--repeats 3] --out DIR
    python scripts/bench.py --platform gpu [--sizes ...] --out DIR
    python scripts/bench.py --widths 1989,2048 [--repeats 3] [--horizon 2] --out DIR
    python scripts/bench.py --uncertainty 32x32 [--repeats 3] [--horizon 5] --out DIR

``--sizes`` measures the project's sweep (``run_sweep`` into a zarr store, its default
4096-point blocks) against the fused loops at each batch size, interleaved and repeated
(``--repeats``, the fastest of each kept), and writes the table to ``DIR/bench.json``
(``sizes``), with ``engine_cycles_per_s``: the sweep's compiled batch function alone, so that
``storage_share`` is the part of the sweep's ``run_s`` spent storing and verifying blocks.
The same table in process CPU time (``ratio_fused_cpu``, ``ratio_fused_per_point_cpu``,
``engine_ratio_fused_cpu``, ``storage_share_cpu``; the project's blocks, the fused loops' and
the engine's calls, each the fastest of its runs) is the steadier one on a machine shared with
other work.
``--platform gpu`` runs that table on the GPU in float64 (default sizes up to
10**6 points); without a GPU it says so in one line and exits 2.

``--widths 1989,2048`` measures the per-point rate of the sweep's compiled batch function on
one block of each width (interleaved, the fastest of ``--repeats`` after a warm-up; default
horizon 2 s), padded as the sweep pads (``padded_size``: ``LANES`` points per device) and by
the old rule (rounded to the device count only), each relative to the last width
(``DIR/bench.json``, ``widths``): the odd-width cliff of ``docs/engine.md``.

``--uncertainty GxS`` measures the cost of ``[uncertainty]`` (issue #27): a sweep of ``G``
grid points (``A x K``) under ``S`` sampled slaves (``alpha2``, ``beta2``, ``delta2`` within
+-30 %) against two plain sweeps of as many (``M = G x S``) closed loops: ``plain``, ``A x K``
alone (the slave's parameters are constants of the compiled loop), and ``plain_plant``, the
same ``G`` points of ``A x K`` times a grid of the three parameters over the same ranges (the
same batched plant, without the sampling).  All run through :func:`rfpt_jax.sweep.run_sweep`
into their stores, interleaved, the fastest ``run_s`` of ``--repeats`` kept (compilation
excluded), in trajectory-cycles per second per point (per grid point x sample):
``ratio_<baseline>`` is uncertainty / baseline of the fastest runs,
``ratio_<baseline>_median_of_rounds`` the median of each round's ratio (its sweeps ran back
to back, under the same load).  The same grids as one block each through the compiled batch
function alone give ``engine_wall_ratio_<baseline>`` and ``engine_cpu_ratio_<baseline>``
(process CPU time: the steadiest on a machine shared with other work).  Setup and the
reduction into ``results.zarr`` (quantiles, intervals) run outside ``run_s`` and are reported
apart (``reduce_and_setup_s``).  ``DIR/bench.json``: ``uncertainty``.

``--points N`` sweeps an ``N``-point grid (a scale test: short horizon, chunked, bounded
memory); the numpy program then runs on a sample of the grid.  ``DIR/bench.json`` gets the
numbers, ``DIR/sweep`` the project's result store.
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import platform
import resource
import shutil
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp

import rfpt_jax
import rfpt_jax.compile_cache
from rfpt_jax.sweep import use_all_cpu_cores

rfpt_jax.enable_x64()
use_all_cpu_cores()  # as `rfpt sweep` does: one host device per core
rfpt_jax.compile_cache.enable_compilation_cache()  # as the CLI does (repeats skip compiling)

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

from rfpt_jax.experiments import get  # noqa: E402

# ---------------------------------------------------------------------------------- Tsit5
# Tsitouras' 5(4) pair, coefficients as in diffrax/_solver/tsit5.py (b_sol[6] = 0: FSAL).
TSIT5_A = (
    (0.161,),
    (-0.008480655492356989, 0.335480655492357),
    (2.8971530571054935, -6.359448489975075, 4.3622954328695815),
    (5.325864828439257, -11.748883564062828, 7.4955393428898365, -0.09249506636175525),
    (
        5.86145544294642,
        -12.92096931784711,
        8.159367898576159,
        -0.071584973281401,
        -0.028269050394068383,
    ),
    (
        0.09646076681806523,
        0.01,
        0.4798896504144996,
        1.379008574103742,
        -3.290069515436081,
        2.324710524099774,
    ),
)
TSIT5_B = TSIT5_A[5]
TSIT5_C = (0.161, 0.327, 0.9, 0.9800255409045097, 1.0, 1.0)


# ---------------------------------------------------------------------------------- numpy


def numpy_c6(
    params: dict[str, Any],
    *,
    n_cycles: int,
    dt: float,
    substeps: int,
    window: tuple[float, float] | None = None,
    bound: float = 1e8,
    chatter_beta: float = 0.5,
) -> dict[str, np.ndarray]:
    """The C6 loop of :func:`rfpt_jax.simulate` in numpy, vectorised over points.

    ``params`` is the experiment's parameter tree whose leaves are floats or arrays of shape
    ``(n,)`` (one entry per point).  Same cycle as ``simulate``: measure, PD + G2 + inverse,
    ``substeps`` Tsit5 steps with the control held, realized ``y2'`` at the cycle end, then the
    divergence guard (a point whose state leaves ``bound`` or turns non-finite is frozen) and
    the window metrics.  Returns the sweep's metric arrays (``rms_e1``, ``max_abs_e1``, ...).
    """
    p, m = params["plant"], params["model"]
    lam = params["kinematic"]["Lambda"]
    A, B, K = (params["rfpt"]["G2"][k] for k in ("A", "B", "K"))
    s = params["initial_state"]
    leaves = [np.asarray(v, dtype=float) for v in jax.tree.leaves(params)]
    n = max([v.size for v in leaves] + [1])
    a1, b1, d1, a2, b2, d2 = (
        p[k] for k in ("alpha1", "beta1", "delta1", "alpha2", "beta2", "delta2")
    )
    am, bm, dm = m["alpha"], m["beta"], m["delta"]
    t_start, t_end = (-np.inf, np.inf) if window is None else window
    h = dt / substeps

    x = np.empty((4, n))
    for i, name in enumerate(("x1", "x2", "y1", "y2")):
        x[i] = s[name]

    def master_acc(t, x):
        return (
            -d1 * x[1]
            + a1 * x[0]
            - b1 * (x[0] * x[0] * x[0])
            + p["a"] * np.cos(p["omega"] * t)
            + p["d1"]
        )

    def slave_free(t, x):  # true slave acceleration without the control
        return (
            -d2 * x[3]
            + a2 * x[2]
            - b2 * (x[2] * x[2] * x[2])
            + p["a"] * np.cos(p["omega"] * t)
            + p["d2"]
        )

    def model_free(t, x):
        return -dm * x[3] + am * x[2] - bm * (x[2] * x[2] * x[2]) + p["a"] * np.cos(p["omega"] * t)

    def vf(t, y, u, out):  # out <- f(t, y, u), shape (4, n)
        out[0] = y[1]
        out[1] = master_acc(t, y)
        out[2] = y[3]
        out[3] = slave_free(t, y) + u

    ks = np.empty((7, 4, n))
    tmp = np.empty((4, n))
    f_first = np.empty((4, n))

    def integrate(t0, x0, u):
        """``substeps`` Tsit5 steps over ``[t0, t0 + dt]``; returns the end state and f there."""
        vf(t0, x0, u, f_first)
        f = f_first
        y = x0
        for k in range(substeps):
            ta = t0 + k * h
            np.multiply(f, h, out=ks[0])
            for i, (row, c) in enumerate(zip(TSIT5_A, TSIT5_C, strict=True)):
                # y + sum_j a_ij k_j, elementwise (a BLAS tensordot is no faster on one
                # thread and collapses when OpenBLAS's threads share the cores)
                yi = ks[0] * row[0]
                for j in range(1, i + 1):
                    np.multiply(ks[j], row[j], out=tmp)
                    yi += tmp
                yi += y
                ti = ta + h if c == 1.0 else ta + c * h
                vf(ti, yi, u, ks[i + 1])
                if i < 5:
                    ks[i + 1] *= h
            f = ks[6].copy()  # first-same-as-last: f(t1, y1), unscaled
            y = yi  # the 6th stage sits at y1 (its row is b_sol)
        return y, f

    # initial measurement: no control has acted yet
    r_obs = slave_free(0.0, x)
    r_prev = np.zeros(n)
    u_prev = np.zeros(n)
    buf = np.zeros(n)
    sum_sq = np.zeros((2, n))
    max_abs = np.zeros((2, n))
    count = np.zeros(n, dtype=np.int64)
    diverged = np.zeros(n, dtype=bool)
    diverged_at = np.full(n, np.inf)
    max_abs_dG = np.full(n, np.nan)
    noncontractive = np.zeros(n, dtype=np.int64)
    chatter = np.zeros(n, dtype=np.int64)
    gap_final = np.full(n, np.nan)
    max_abs_u = np.zeros(n)

    with np.errstate(all="ignore"):
        for c in range(n_cycles):
            t = c * dt
            started = c > 0
            # PD law (6.6) on the master's sensed acceleration
            r_d = master_acc(t, x) + 2.0 * lam * (x[1] - x[3]) + lam**2 * (x[0] - x[2])
            # G2 (4.8): undeformed on the first cycle
            if started:
                r = r_prev + B * np.tanh(A * (r_obs - r_d)) * (r_prev + K)
            else:
                r = r_d
            u = r - model_free(t, x)
            # |G'| of the iteration along the trajectory: f(r) = slave_free + u(r), f' = 1
            th = np.tanh(A * (slave_free(t, x) + u - r_d))
            dG = np.abs(1.0 + B * th + B * A * (1.0 - th * th) * (r + K))
            gap = np.abs(r + K) / np.abs(K)

            x_new, f_end = integrate(t, x, u)
            r_obs_new = f_end[3]
            finite = (
                np.all(np.isfinite(x_new), axis=0)
                & np.all(np.abs(x_new) < bound, axis=0)
                & np.isfinite(u)
                & np.isfinite(r_obs_new)
            )
            alive = ~diverged & finite
            u_applied = np.where(alive, u, u_prev)
            e = np.stack([x[0] - x[2], x[1] - x[3]])
            in_window = (t >= t_start) & (t <= t_end) & ~diverged
            newly = ~diverged & ~finite
            if started:
                buf = np.where(alive, chatter_beta * buf + u_prev * u_applied, buf)
            sum_sq += np.where(in_window, e * e, 0.0)
            max_abs = np.where(in_window, np.maximum(max_abs, np.abs(e)), max_abs)
            count += in_window
            diverged_at = np.where(newly, t, diverged_at)
            diverged |= ~finite
            max_abs_dG = np.where(in_window, np.fmax(max_abs_dG, dG), max_abs_dG)
            noncontractive += in_window & (dG >= 1.0)
            chatter += in_window & (buf < 0.0)
            gap_final = np.where(alive, gap, gap_final)
            max_abs_u = np.where(in_window, np.maximum(max_abs_u, np.abs(u_applied)), max_abs_u)

            x = np.where(alive, x_new, x)
            r_prev = np.where(alive, r, r_prev)
            r_obs = np.where(alive, r_obs_new, r_obs)
            u_prev = u_applied

    has = count > 0
    safe = np.maximum(count, 1)
    rms = np.where(has, np.sqrt(sum_sq / safe), np.nan)
    rms = np.where(diverged, np.inf, rms)  # as Metrics.rms: a diverged point has no RMS
    return {
        "rms_e1": rms[0],
        "rms_e2": rms[1],
        "max_abs_e1": np.where(has, max_abs[0], np.nan),
        "max_abs_e2": np.where(has, max_abs[1], np.nan),
        "diverged": diverged,
        "diverged_at": np.where(diverged, diverged_at, np.nan),
        "max_abs_dG": max_abs_dG,
        "noncontractive_fraction": np.where(has, noncontractive / safe, np.nan),
        "chatter_fraction": np.where(has, chatter / safe, np.nan),
        "gap_final": gap_final,
        "max_abs_u": np.where(has, max_abs_u, np.nan),
        "final_state": x,
    }


def grid_params(base: dict[str, Any], A: np.ndarray, K: np.ndarray) -> dict[str, Any]:
    """``base`` with G2's ``A`` and ``K`` replaced by per-point arrays."""
    params = copy.deepcopy(dict(base))
    params["rfpt"]["G2"]["A"] = np.asarray(A, dtype=float)
    params["rfpt"]["G2"]["K"] = np.asarray(K, dtype=float)
    return params


# ---------------------------------------------------------------------------------- scipy


def scipy_loop(params: dict[str, Any], n_cycles: int, dt: float) -> float:
    """Hand-written loop for one point: numpy PD + G2 + ``solve_ivp`` per cycle; rms of e1.

    The error is taken at each cycle start over all cycles (``simulate`` without a window).
    """
    p, m = params["plant"], params["model"]
    lam = params["kinematic"]["Lambda"]
    g = params["rfpt"]["G2"]
    s = params["initial_state"]
    x = np.array([s["x1"], s["x2"], s["y1"], s["y2"]], dtype=float)

    def acc(t, q, qd, al, be, de):
        return -de * qd + al * q - be * q**3 + p["a"] * np.cos(p["omega"] * t)

    def f(t, x, u):
        return [
            x[1],
            acc(t, x[0], x[1], p["alpha1"], p["beta1"], p["delta1"]) + p["d1"],
            x[3],
            acc(t, x[2], x[3], p["alpha2"], p["beta2"], p["delta2"]) + p["d2"] + u,
        ]

    r_prev, r_obs, sq = None, f(0.0, x, 0.0)[3], 0.0
    for n in range(n_cycles):
        t = n * dt
        sq += (x[0] - x[2]) ** 2
        x_dd = f(t, x, 0.0)[1]
        r_d = x_dd + 2 * lam * (x[1] - x[3]) + lam**2 * (x[0] - x[2])
        if r_prev is None:
            r = r_d
        else:
            r = r_prev + g["B"] * np.tanh(g["A"] * (r_obs - r_d)) * (r_prev + g["K"])
        u = r - (-m["delta"] * x[3] + m["alpha"] * x[2] - m["beta"] * x[2] ** 3)
        u -= p["a"] * np.cos(p["omega"] * t)
        sol = solve_ivp(f, (t, t + dt), x, args=(u,), max_step=dt / 2, rtol=1e-8, atol=1e-10)
        x = sol.y[:, -1]
        r_obs = f(t + dt, x, u)[3]
        r_prev = r
    return float(np.sqrt(sq / n_cycles))


# ---------------------------------------------------------------------------------- fused


def fused_c6(
    params: dict[str, Any],
    *,
    n_cycles: int,
    dt: float,
    substeps: int,
    window: tuple[float, float],
    devices: list[Any] | None = None,
    shared_master: bool = True,
):
    """A minimal hand-written JAX loop of the same C6 computation, ``f(A, K) -> rms_e1``.

    The honest measure of the engine's overhead: the same cycle as :func:`rfpt_jax.simulate`
    with C6 (PD law 6.6 on the master's acceleration, G2 (4.8) undeformed on the first cycle,
    the approximate inverse model, ``substeps`` Tsit5 steps with the control held, the realized
    ``y2'`` at the cycle end) and the window RMS of ``e1``, nothing else: no divergence guard,
    no other metrics, every constant but ``A`` and ``K`` folded in.  Vmapped over points and,
    with several ``devices``, split over them.  Returns the jitted function.

    ``shared_master``: the master's state starts unbatched (``jnp.zeros_like(A)`` under
    ``vmap`` is one constant, not a batch), and nothing batched reaches it, so XLA integrates
    it once per batch; ``False`` starts it from ``0 * A``, one master per point.
    """
    p = {k: float(v) for k, v in params["plant"].items()}
    m = {k: float(v) for k, v in params["model"].items()}
    lam = float(params["kinematic"]["Lambda"])
    B = float(params["rfpt"]["G2"]["B"])
    s = params["initial_state"]
    x0 = tuple(float(s[k]) for k in ("x1", "x2", "y1", "y2"))
    t_start, t_end = window
    h = dt / substeps

    def acc(t, q, qd, al, be, de):
        return -de * qd + al * q - be * (q * q * q) + p["a"] * jnp.cos(p["omega"] * t)

    def master(t, x):
        return acc(t, x[0], x[1], p["alpha1"], p["beta1"], p["delta1"]) + p["d1"]

    def slave(t, x, u):
        return acc(t, x[2], x[3], p["alpha2"], p["beta2"], p["delta2"]) + p["d2"] + u

    def f(t, x, u):
        return (x[1], master(t, x), x[3], slave(t, x, u))

    def axpy(y, coeffs, ks):
        return tuple(
            y[i] + h * sum(a * k[i] for a, k in zip(coeffs, ks, strict=False) if a != 0.0)
            for i in range(4)
        )

    def tsit5(t0, x, u):
        k = f(t0, x, u)
        for j in range(substeps):
            ta = t0 + j * h
            ks = [k]
            for row, c in zip(TSIT5_A, TSIT5_C, strict=True):
                ks.append(f(ta + c * h, axpy(x, row, ks), u))
            x, k = axpy(x, TSIT5_B, ks[:-1]), ks[-1]  # FSAL: the last stage sits at y1
        return x, k[3]

    def one(A, K):
        def cycle(n, c):
            x, r_prev, r_obs, sq, cnt = c
            t = n * dt
            r_d = master(t, x) + 2.0 * lam * (x[1] - x[3]) + lam * lam * (x[0] - x[2])
            r = jnp.where(n > 0, r_prev + B * jnp.tanh(A * (r_obs - r_d)) * (r_prev + K), r_d)
            u = r - (
                -m["delta"] * x[3] + m["alpha"] * x[2] - m["beta"] * (x[2] * x[2] * x[2])
                + p["a"] * jnp.cos(p["omega"] * t)
            )  # fmt: skip
            x_new, r_obs_new = tsit5(t, x, u)
            e = x[0] - x[2]
            w = (t >= t_start) & (t <= t_end)
            return x_new, r, r_obs_new, sq + jnp.where(w, e * e, 0.0), cnt + w.astype(cnt.dtype)

        zero = jnp.zeros_like(A) if shared_master else 0.0 * A
        x = tuple(zero + v for v in x0)
        c0 = (x, zero, slave(0.0, x, 0.0), zero, zero)
        _, _, _, sq, cnt = jax.lax.fori_loop(0, n_cycles, cycle, c0)
        return jnp.sqrt(sq / jnp.maximum(cnt, 1.0))

    batched = jax.vmap(one)
    if devices is not None and len(devices) > 1:
        from jax.sharding import Mesh, NamedSharding, PartitionSpec

        sharding = NamedSharding(Mesh(np.asarray(devices), ("points",)), PartitionSpec("points"))
        return jax.jit(batched, in_shardings=(sharding, sharding))
    return jax.jit(batched)


# ---------------------------------------------------------------------------------- project


def sweep_source(a_values, k_values, horizon: float, window: tuple[float, float]) -> str:
    """The sweep config (TOML) of the benchmark grid."""

    def floats(v):
        return "[" + ", ".join(repr(float(x)) for x in v) + "]"

    return "\n".join(
        [
            "# written by scripts/bench.py: the benchmark grid around Table 6.1's C6 point",
            'experiment = "ch6-duffing"',
            'controller = "C6"',
            f"horizon = {horizon!r}",
            f"window = {floats(window)}",
            "",
            "[grid]",
            f'"rfpt.A" = {{ values = {floats(a_values)} }}',
            f'"rfpt.K" = {{ values = {floats(k_values)} }}',
            "",
        ]
    )


@contextmanager
def blocks_cpu_time() -> Iterator[list[float]]:
    """Process CPU seconds (every thread) spent in the sweep's ``compute_block`` while the
    context is open: what ``run_s`` times (compute, convert, store and verify each block),
    counted only while this process ran, so a loaded machine disturbs it less than the wall.
    The sweep runner's ``compute_block`` is wrapped for that time (the bench's measurement;
    the store's ``timings`` stay as they are)."""
    from rfpt_jax.sweep import run as sweep_run

    spent = [0.0]
    plain = sweep_run.compute_block

    def timed(*args: Any, **kwargs: Any) -> None:
        c0 = time.process_time()
        try:
            plain(*args, **kwargs)
        finally:
            spent[0] += time.process_time() - c0

    sweep_run.compute_block = timed
    try:
        yield spent
    finally:
        sweep_run.compute_block = plain


def run_project(
    toml_path: Path, out: Path, chunk: int, devices: list[Any] | None = None
) -> dict[str, Any]:
    """``run_sweep`` of the config into ``out`` (the product path); timings (with
    ``run_cpu_s``, :func:`blocks_cpu_time`) and flat results."""
    import xarray as xr

    from rfpt_jax.sweep import load_config, run_sweep

    cfg = load_config(toml_path)
    t0 = time.perf_counter()
    with blocks_cpu_time() as cpu:
        plan = run_sweep(cfg, out, chunk=chunk, devices=devices or jax.devices())
    wall = time.perf_counter() - t0
    rss = peak_rss_mb()  # before the results are read back
    ds = xr.open_zarr(plan.store)
    flat = {v: np.asarray(ds[v].values).ravel() for v in ("rms_e1", "stability", "contractive")}
    return {
        "timings": json.loads(ds.attrs["timings"]),
        "run_cpu_s": cpu[0],
        "wall_s": wall,
        "peak_rss_mb": rss,
        "n_blocks": len(plan.blocks),
        "complete": bool(ds.attrs.get("complete")),
        **flat,
    }


def run_engine(
    toml_path: Path, chunk: int, devices: list[Any], repeats: int
) -> tuple[float, float]:
    """Seconds of the sweep's compiled batch function alone (``sweep.batch_function``: the
    same blocks, padded the same way), without the store: the fastest of ``repeats``, in wall
    and in process CPU time.  The project's ``run_s`` minus this is what storing and
    verifying the blocks costs."""
    from rfpt_jax.sweep import batch_function, block_columns, load_config
    from rfpt_jax.sweep.geometry import padded_size

    cfg = load_config(toml_path)
    n = int(np.prod(cfg.shape))
    step = min(chunk, n)
    size = padded_size((step,), len(devices))
    flat = np.arange(n)
    blocks = [
        [jnp.asarray(c) for c in block_columns(cfg, (slice(i, i + step),), size, points=flat)]
        for i in range(0, n, step)
    ]
    fn = batch_function(cfg, devices).lower(blocks[0]).compile()
    best, best_cpu = np.inf, np.inf
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        for cols in blocks:
            jax.block_until_ready(fn(cols))
        best_cpu = min(best_cpu, time.process_time() - c0)
        best = min(best, time.perf_counter() - t0)
    return best, best_cpu


def run_fused(
    exp,
    A: np.ndarray,
    K: np.ndarray,
    *,
    n_cycles,
    window,
    chunk,
    devices,
    repeats: int = 1,
    shared_master: bool = True,
) -> dict[str, Any]:
    """:func:`fused_c6` on the points ``(A, K)`` in blocks of ``chunk`` (padded like the
    sweep's, :func:`rfpt_jax.sweep.geometry.padded_size`); the fastest of ``repeats`` runs, and
    ``rms_e1``; ``cpu_s`` the fastest in process CPU time."""
    from rfpt_jax.sweep.geometry import padded_size

    dt, substeps = exp.settings.dt_cycle, exp.settings.substeps
    n = A.size
    step = min(chunk, n)
    size = padded_size((step,), len(devices))
    fn = fused_c6(exp.params, n_cycles=n_cycles, dt=dt, substeps=substeps, window=window,
                  devices=devices, shared_master=shared_master)  # fmt: skip
    blocks = []
    for i in range(0, n, step):
        a, k = A[i : i + step], K[i : i + step]
        pad = size - a.size
        blocks.append((jnp.asarray(np.pad(a, (0, pad), mode="edge")),
                       jnp.asarray(np.pad(k, (0, pad), mode="edge")), a.size))  # fmt: skip
    t0 = time.perf_counter()
    fn = fn.lower(blocks[0][0], blocks[0][1]).compile()
    compile_s = time.perf_counter() - t0
    best, best_cpu, rms = np.inf, np.inf, None
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        outs = [(jax.block_until_ready(fn(a, k)), m) for a, k, m in blocks]
        best_cpu = min(best_cpu, time.process_time() - c0)
        best = min(best, time.perf_counter() - t0)
        rms = np.concatenate([np.asarray(o)[:m] for o, m in outs])
    return {"run_s": best, "cpu_s": best_cpu, "compile_s": compile_s, "rms_e1": rms,
            "cycles_per_s": n * n_cycles / best}  # fmt: skip


def device_rounded_size(block, n_devices: int) -> int:
    """The batch width of the rule before ``LANES`` padding (rounded up to the device count
    only): the width the odd-width cliff of ``docs/engine.md`` was measured at."""
    return -(-int(np.prod(block)) // n_devices) * n_devices


def width_rates(
    cfg, widths: list[int], devices: list[Any], *, repeats: int = 3, size_rule=None
) -> dict[int, float]:
    """Trajectory-cycles per second of the sweep's compiled batch function
    (``sweep.batch_function``) on one block of each width, counting the block's own points
    (not its padding): padded by ``size_rule`` (default the sweep's
    :func:`rfpt_jax.sweep.geometry.padded_size`).  Every width is compiled first, then the widths
    run interleaved, ``repeats`` times after one warm-up call each, and the fastest run of
    each is kept, so a load that comes and goes on the machine hits every width alike."""
    from rfpt_jax.sweep import batch_function, block_columns
    from rfpt_jax.sweep.geometry import padded_size

    rule = size_rule or padded_size
    n_cycles = int(round(cfg.horizon / cfg.dt_cycle))
    flat = np.arange(int(np.prod(cfg.shape)))
    compiled = {}
    for w in widths:
        size = rule((w,), len(devices))
        cols = [jnp.asarray(c) for c in block_columns(cfg, (slice(0, w),), size, points=flat)]
        compiled[w] = (batch_function(cfg, devices).lower(cols).compile(), cols)
        jax.block_until_ready(compiled[w][0](cols))
    best = dict.fromkeys(widths, np.inf)
    for _ in range(repeats):
        for w, (fn, cols) in compiled.items():
            t0 = time.perf_counter()
            jax.block_until_ready(fn(cols))
            best[w] = min(best[w], time.perf_counter() - t0)
    return {w: w * n_cycles / best[w] for w in widths}


def widths_table(
    widths: list[int], out: Path, *, horizon: float, repeats: int, devices
) -> list[dict[str, Any]]:
    """Per-point rate by batch width (one block each) with the sweep's padding and with the
    old device-count rounding, relative to the last width (e.g. ``1989,2048``)."""
    from rfpt_jax.sweep import load_config
    from rfpt_jax.sweep.geometry import padded_size

    n = max(widths)
    n_k = 32
    a_values, k_values = grid_axes(-(-n // n_k), n_k)
    toml_path = out / "widths.toml"
    toml_path.write_text(sweep_source(a_values, k_values, horizon, (horizon / 2, horizon)))
    cfg = load_config(toml_path)
    padded = width_rates(cfg, widths, devices, repeats=repeats)
    rounded = width_rates(cfg, widths, devices, repeats=repeats, size_rule=device_rounded_size)
    rows = []
    for w in widths:
        row = {
            "points": w,
            "batch": padded_size((w,), len(devices)),
            "batch_device_rounded": device_rounded_size((w,), len(devices)),
            "cycles_per_s": padded[w],
            "ratio_to_last": padded[w] / padded[widths[-1]],
            "device_rounded_cycles_per_s": rounded[w],
            "device_rounded_ratio_to_last": rounded[w] / rounded[widths[-1]],
        }
        print(
            f"{w:7d} points: batch {row['batch']:7d} {row['cycles_per_s']:10.3g} cycles/s "
            f"(ratio {row['ratio_to_last']:.3f}); old rule: batch "
            f"{row['batch_device_rounded']:7d} {row['device_rounded_cycles_per_s']:10.3g} "
            f"(ratio {row['device_rounded_ratio_to_last']:.3f})",
            flush=True,
        )
        rows.append(row)
    return rows


SAMPLED = ("alpha2", "beta2", "delta2")


def _three_factors(n: int) -> tuple[int, int, int]:
    """``n`` as a product of three factors, as even as they come (``32 -> (4, 4, 2)``)."""
    best = (n, 1, 1)
    for a in range(1, n + 1):
        for b in range(1, n // a + 1):
            if n % (a * b) == 0:
                c = n // (a * b)
                if max(a, b, c) < max(best):
                    best = (a, b, c)
    return best


def uncertainty_source(
    n_a: int,
    n_k: int,
    horizon: float,
    window: tuple[float, float],
    samples: int = 0,
    plant_grid: tuple[int, int, int] | None = None,
) -> str:
    """The bench's ``A x K`` sweep config; under ``samples`` sampled slaves (``alpha2``,
    ``beta2``, ``delta2`` within +-30 %) when positive; with ``plant_grid``, those three as
    plain linspace axes over the same ranges instead."""
    text = sweep_source(*grid_axes(n_a, n_k), horizon, window)
    if plant_grid is not None:
        plant = get("ch6-duffing").params["plant"]
        for path, n in zip(SAMPLED, plant_grid, strict=True):
            lo, hi = sorted((0.7 * float(plant[path]), 1.3 * float(plant[path])))
            text += f'"plant.{path}" = {{ linspace = [{lo!r}, {hi!r}, {n}] }}\n'
    if samples:
        text += f"\n[uncertainty]\nsamples = {samples}\nseed = 1\n" + "".join(
            f'"plant.{p}" = {{ relative = 0.3 }}\n' for p in SAMPLED
        )
    return text


#: the baselines of ``--uncertainty``: a plain A x K sweep, and a plain sweep that varies the
#: sampled parameters over a grid (the same batched plant, without the sampling)
BASELINES = ("plain", "plain_plant")


def uncertainty_table(
    grid: int, samples: int, out: Path, *, horizon: float, repeats: int, chunk: int, devices
) -> dict[str, Any]:
    """Per-point throughput of ``grid`` x ``samples`` sampled loops against plain sweeps of
    as many points (see the module's docstring); the sweeps run ``repeats`` times,
    interleaved, into fresh directories, and the fastest ``run_s`` of each is kept."""
    import xarray as xr

    from rfpt_jax.sweep import load_config, run_sweep

    m = grid * samples
    window = (horizon / 2, horizon)
    k_plain = max(d for d in range(1, 33) if m % d == 0)  # exact shapes: m and grid points
    k_grid = max(d for d in range(1, 9) if grid % d == 0)
    shapes = {
        "plain": (m // k_plain, k_plain, 0, None),
        "plain_plant": (grid // k_grid, k_grid, 0, _three_factors(samples)),
        "uncertainty": (grid // k_grid, k_grid, samples, None),
    }
    cfgs = {}
    for name, (n_a, nk, s, plant_grid) in shapes.items():
        path = out / f"{name}.toml"
        path.write_text(uncertainty_source(n_a, nk, horizon, window, s, plant_grid))
        cfgs[name] = load_config(path)
    n_cycles = int(round(horizon / cfgs["plain"].dt_cycle))
    runs: dict[str, list[float]] = {name: [] for name in cfgs}
    reduce_s = np.inf
    for r in range(repeats + 1):  # the first round compiles (or loads the cache): not kept
        for name, cfg in cfgs.items():
            d = out / f"{name}-sweep"
            if d.exists():
                shutil.rmtree(d)
            t0 = time.perf_counter()
            plan = run_sweep(cfg, d, chunk=chunk, devices=devices)
            wall = time.perf_counter() - t0
            t = json.loads(xr.open_zarr(plan.store).attrs["timings"])
            if r:
                runs[name].append(t["run_s"])
                if name == "uncertainty":
                    reduce_s = min(reduce_s, wall - t["run_s"] - t["compile_s"])
    engine = engine_times(cfgs, devices, repeats)
    points = {name: cfg.size for name, cfg in cfgs.items()}
    best = {name: min(v) for name, v in runs.items()}
    rates = {name: points[name] * n_cycles / best[name] for name in cfgs}
    row: dict[str, Any] = {
        "points": points,
        "grid_points": grid,
        "samples": samples,
        "plant_grid": list(_three_factors(samples)),
        "n_cycles": n_cycles,
        "run_s": runs,
        "cycles_per_s": rates,
        "reduce_and_setup_s": reduce_s,
        "engine": engine,
    }
    for b in BASELINES:
        # each round's sweeps ran back to back under the same load: their ratio, per round
        rounds = [p / u for p, u in zip(runs[b], runs["uncertainty"], strict=True)]
        row[f"ratio_{b}"] = rates["uncertainty"] / rates[b]
        row[f"ratio_{b}_median_of_rounds"] = float(np.median(rounds))
        row[f"engine_wall_ratio_{b}"] = min(engine[b]["wall"]) / min(engine["uncertainty"]["wall"])
        row[f"engine_cpu_ratio_{b}"] = min(engine[b]["cpu"]) / min(engine["uncertainty"]["cpu"])
    print(
        f"{m} points, {n_cycles} cycles: plain A x K {rates['plain']:.3g}, plain A x K x "
        f"{'x'.join(SAMPLED)} {rates['plain_plant']:.3g}, [uncertainty] {grid} grid points x "
        f"{samples} samples {rates['uncertainty']:.3g} cycles/s",
        flush=True,
    )
    for b in BASELINES:
        print(
            f"  [uncertainty] / {b}: sweep {row[f'ratio_{b}']:.3f} (fastest of each), "
            f"{row[f'ratio_{b}_median_of_rounds']:.3f} (median of rounds); compiled batch "
            f"alone {row[f'engine_wall_ratio_{b}']:.3f} wall, "
            f"{row[f'engine_cpu_ratio_{b}']:.3f} process CPU time",
            flush=True,
        )
    print(f"  setup and reduction outside run_s: {reduce_s:.2f} s", flush=True)
    return row


def engine_times(cfgs: dict[str, Any], devices, repeats: int) -> dict[str, dict[str, list]]:
    """Wall and process-CPU seconds of each config's compiled batch function
    (``sweep.batch_function``) on its whole grid as one block, interleaved, ``repeats`` calls
    each after a warm-up.  CPU time counts only the time this process was scheduled, so on a
    machine shared with other work it is the steadier measure of what a point costs."""
    from rfpt_jax.sweep import batch_function, block_columns
    from rfpt_jax.sweep.geometry import padded_size

    compiled = {}
    for name, cfg in cfgs.items():
        n = cfg.size
        size = padded_size((n,), len(devices))
        cols = [jnp.asarray(c) for c in block_columns(cfg, (slice(0, n),), size, np.arange(n))]
        fn = batch_function(cfg, devices).lower(cols).compile()
        jax.block_until_ready(fn(cols))
        compiled[name] = (fn, cols)
    times: dict[str, dict[str, list]] = {name: {"wall": [], "cpu": []} for name in cfgs}
    for _ in range(repeats):
        for name, (fn, cols) in compiled.items():
            t0, c0 = time.perf_counter(), time.process_time()
            jax.block_until_ready(fn(cols))
            times[name]["cpu"].append(time.process_time() - c0)
            times[name]["wall"].append(time.perf_counter() - t0)
    return times


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KB on Linux


def device_name() -> str:
    d = jax.devices()[0]
    return str(getattr(d, "device_kind", "") or d.platform)


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


# ---------------------------------------------------------------------------------- main

PRESETS = {
    # n_a x n_k grid, horizon and metric window start (s), scipy sample: points x cycles
    "quick": dict(n_a=32, n_k=32, horizon=2.0, window_start=1.0, scipy_points=2, scipy_cycles=1000),
    "default": dict(
        n_a=64, n_k=64, horizon=10.0, window_start=5.0, scipy_points=4, scipy_cycles=2000
    ),
    "scale": dict(n_k=32, horizon=0.05, window_start=0.0, scipy_points=2, scipy_cycles=300),
}
#: the numpy program runs on at most this many points of the grid (the first, in C order)
NUMPY_MAX_POINTS = 65536


def grid_axes(n_a: int, n_k: int) -> tuple[np.ndarray, np.ndarray]:
    """``A`` over two decades around 1e-2 and ``K`` over two around -100 (thesis point on it)."""
    a_values = np.logspace(-3.0, -1.0, n_a)
    k_values = -np.logspace(1.0, 3.0, n_k)
    return a_values, k_values


DEFAULT_SIZES = {"cpu": "256,1024,4096,16384", "gpu": "256,4096,65536,1048576"}


def select_platform(platform_name: str) -> list[Any] | None:
    """The devices of ``platform_name`` (before JAX's backends start), ``None`` if absent."""
    if platform_name == "cpu":
        jax.config.update("jax_platforms", "cpu")
        return jax.devices("cpu")
    try:
        return jax.devices(platform_name)
    except RuntimeError:
        return None


def sizes_table(
    sizes: list[int], out: Path, *, horizon: float, repeats: int, chunk: int, devices
) -> list[dict[str, Any]]:
    """Project (``run_sweep`` into a store) against the fused loop at each batch size, the two
    interleaved and each the fastest of ``repeats`` runs, in wall time (``ratio_fused``) and
    in process CPU time (``ratio_fused_cpu``: the project's blocks, :func:`blocks_cpu_time`,
    against the fused loop's calls; the steadier of the two on a machine shared with other
    work)."""
    exp = get("ch6-duffing")
    dt = exp.settings.dt_cycle
    n_cycles = int(round(horizon / dt))
    window = (horizon / 2, horizon)
    rows = []
    for n in sizes:
        n_k = min(32, n)
        n_a = -(-n // n_k)
        a_values, k_values = grid_axes(n_a, n_k)
        A, K = (g.ravel() for g in np.meshgrid(a_values, k_values, indexing="ij"))
        toml_path = out / f"sizes_{n}.toml"
        toml_path.write_text(sweep_source(a_values, k_values, horizon, window))
        proj_s, fused_s, per_point_s, compile_s, proj = np.inf, np.inf, np.inf, None, None
        proj_cpu, fused_cpu, per_point_cpu = np.inf, np.inf, np.inf
        for _ in range(repeats):
            sweep_dir = out / f"sizes_{n}_sweep"
            if sweep_dir.exists():
                shutil.rmtree(sweep_dir)
            proj = run_project(toml_path, sweep_dir, chunk, devices)
            proj_s = min(proj_s, proj["timings"]["run_s"])
            proj_cpu = min(proj_cpu, proj["run_cpu_s"])
            compile_s = proj["timings"]["compile_s"] if compile_s is None else compile_s
            fused = run_fused(exp, A, K, n_cycles=n_cycles, window=window, chunk=max(chunk, n),
                              devices=devices)  # fmt: skip
            fused_s = min(fused_s, fused["run_s"])
            fused_cpu = min(fused_cpu, fused["cpu_s"])
            per_point = run_fused(exp, A, K, n_cycles=n_cycles, window=window, devices=devices,
                                  chunk=max(chunk, n), shared_master=False)  # fmt: skip
            per_point_s = min(per_point_s, per_point["run_s"])
            per_point_cpu = min(per_point_cpu, per_point["cpu_s"])
        shutil.rmtree(out / f"sizes_{n}_sweep", ignore_errors=True)
        engine_s, engine_cpu = run_engine(toml_path, chunk, devices, repeats)
        points = A.size
        ok = proj["contractive"] & np.isfinite(proj["rms_e1"])
        diff = np.abs(proj["rms_e1"] - fused["rms_e1"])[ok]
        row = {
            "points": points,
            "cycles": n_cycles,
            "project_cycles_per_s": points * n_cycles / proj_s,
            "fused_cycles_per_s": points * n_cycles / fused_s,
            "ratio_fused": fused_s / proj_s,
            "fused_per_point_cycles_per_s": points * n_cycles / per_point_s,
            "ratio_fused_per_point": per_point_s / proj_s,
            "engine_cycles_per_s": points * n_cycles / engine_s,
            "storage_share": 1.0 - engine_s / proj_s,
            "ratio_fused_cpu": fused_cpu / proj_cpu,
            "ratio_fused_per_point_cpu": per_point_cpu / proj_cpu,
            "engine_ratio_fused_cpu": fused_cpu / engine_cpu,
            "storage_share_cpu": 1.0 - engine_cpu / proj_cpu,
            "project_run_s": proj_s,
            "fused_run_s": fused_s,
            "project_run_cpu_s": proj_cpu,
            "fused_run_cpu_s": fused_cpu,
            "engine_run_cpu_s": engine_cpu,
            "project_compile_s_first": compile_s,
            "max_abs_diff_rms_e1": float(diff.max()) if diff.size else None,
        }
        print(
            f"{points:9d} points: project {row['project_cycles_per_s']:10.3g}  fused "
            f"{row['fused_cycles_per_s']:10.3g}  ratio {row['ratio_fused']:.3f}  fused/pt "
            f"{row['fused_per_point_cycles_per_s']:10.3g}  "
            f"ratio {row['ratio_fused_per_point']:.3f}  engine alone "
            f"{row['engine_cycles_per_s']:10.3g}  (|rms_e1 diff| {_g(row['max_abs_diff_rms_e1'])})",
            flush=True,
        )
        print(
            f"{'':9s}  CPU time: project {proj_cpu:.4f} s  fused {fused_cpu:.4f} s  ratio "
            f"{row['ratio_fused_cpu']:.3f}  fused/pt ratio {row['ratio_fused_per_point_cpu']:.3f}"
            f"  engine alone {engine_cpu:.4f} s (fused / engine "
            f"{row['engine_ratio_fused_cpu']:.3f})",
            flush=True,
        )
        rows.append(row)
    return rows


def _positive_ints(ap: argparse.ArgumentParser, flag: str, text: str, repeats: int) -> list[int]:
    """``--widths``/``--sizes``: comma-separated positive integers (and ``--repeats`` >= 1),
    or the parser's one-line error."""
    try:
        values = [int(v) for v in text.split(",")]
    except ValueError:
        ap.error(f"{flag}: expected comma-separated integers, got {text!r}")
    if not values or min(values) < 1 or repeats < 1:
        ap.error(f"{flag} and --repeats must be positive")
    return values


def _start_table(out: Path, horizon: float, devices) -> tuple[float, ...] | None:
    """Create ``out``, print a table's header line (workload, devices, load) and return the
    load average it printed."""
    out.mkdir(parents=True, exist_ok=True)
    load = os.getloadavg() if hasattr(os, "getloadavg") else None
    where = f"{len(devices)} {devices[0].platform} device(s) ({device_name()})"
    print(f"ch6-duffing C6, {horizon} s of 1 ms cycles, on {where}; load {load}", flush=True)
    return load


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, type=Path, help="directory for bench.json")
    ap.add_argument("--quick", action="store_true", help="small grid and horizon (< 60 s)")
    ap.add_argument("--points", type=int, help="scale test: a grid of about N points")
    ap.add_argument("--horizon", type=float, help="seconds (default depends on the mode)")
    ap.add_argument("--chunk", type=int, default=None, help="points per sweep block (4096)")
    ap.add_argument("--sizes", help="comma-separated batch sizes: the project/fused table only")
    ap.add_argument("--repeats", type=int, default=3, help="runs per size in --sizes (3)")
    ap.add_argument(
        "--widths", help="comma-separated batch widths: the per-point rate by width only"
    )
    ap.add_argument(
        "--uncertainty",
        metavar="GxS",
        help="G grid points x S samples against a plain sweep of G*S points (e.g. 32x32)",
    )
    ap.add_argument("--platform", choices=("cpu", "gpu"), default="cpu")
    args = ap.parse_args(argv)

    devices = select_platform(args.platform)
    if devices is None:
        print(f"bench.py: no {args.platform.upper()} present; nothing was run", file=sys.stderr)
        sys.exit(2)
    if args.widths is not None:
        widths = _positive_ints(ap, "--widths", args.widths, args.repeats)
        horizon = args.horizon if args.horizon is not None else 2.0
        load = _start_table(args.out, horizon, devices)
        rows = widths_table(widths, args.out, horizon=horizon, repeats=args.repeats,
                            devices=devices)  # fmt: skip
        result = {"mode": "widths", "platform": devices[0].platform, "device": device_name(),
                  "n_devices": len(devices), "cpu": cpu_model(), "cpu_count": os.cpu_count(),
                  "horizon_s": horizon, "repeats": args.repeats, "load_before": load,
                  "widths": rows}  # fmt: skip
        (args.out / "bench.json").write_text(json.dumps(result, indent=2) + "\n")
        return result
    if args.uncertainty is not None:
        gs = _positive_ints(ap, "--uncertainty", args.uncertainty.replace("x", ","), args.repeats)
        if len(gs) != 2:
            ap.error(f"--uncertainty: expected GxS (e.g. 32x32), got {args.uncertainty!r}")
        grid, samples = gs
        horizon = args.horizon if args.horizon is not None else 5.0
        load = _start_table(args.out, horizon, devices)
        row = uncertainty_table(grid, samples, args.out, horizon=horizon, repeats=args.repeats,
                                chunk=args.chunk or 4096, devices=devices)  # fmt: skip
        result = {"mode": "uncertainty", "platform": devices[0].platform,
                  "device": device_name(), "n_devices": len(devices), "cpu": cpu_model(),
                  "cpu_count": os.cpu_count(), "horizon_s": horizon, "repeats": args.repeats,
                  "load_before": load, "load_after": os.getloadavg(),
                  "uncertainty": row}  # fmt: skip
        (args.out / "bench.json").write_text(json.dumps(result, indent=2) + "\n")
        return result
    if args.platform != "cpu" or args.sizes is not None:
        sizes = _positive_ints(
            ap, "--sizes", args.sizes or DEFAULT_SIZES[args.platform], args.repeats
        )
        horizon = args.horizon if args.horizon is not None else 10.0
        load = _start_table(args.out, horizon, devices)
        rows = sizes_table(sizes, args.out, horizon=horizon, repeats=args.repeats,
                           chunk=args.chunk or 4096, devices=devices)  # fmt: skip
        result = {
            "mode": "sizes",
            "platform": devices[0].platform,
            "device": device_name(),
            "n_devices": len(devices),
            "cpu": cpu_model(),
            "cpu_count": os.cpu_count(),
            "horizon_s": horizon,
            "repeats": args.repeats,
            "load_before": load,
            "load_after": os.getloadavg() if hasattr(os, "getloadavg") else None,
            "sizes": rows,
            "versions": {"jax": jax.__version__, "numpy": np.__version__},
        }
        (args.out / "bench.json").write_text(json.dumps(result, indent=2) + "\n")
        return result

    mode = "scale" if args.points is not None else ("quick" if args.quick else "default")
    pre = PRESETS[mode]
    if args.points is not None:
        if args.points < 1:
            ap.error("--points must be positive")
        n_k = min(pre["n_k"], args.points)
        n_a = -(-args.points // n_k)
    else:
        n_a, n_k = pre["n_a"], pre["n_k"]
    horizon = args.horizon if args.horizon is not None else pre["horizon"]
    window = (min(pre["window_start"], horizon / 2), horizon)
    exp = get("ch6-duffing")
    dt, substeps = exp.settings.dt_cycle, exp.settings.substeps
    n_cycles = int(round(horizon / dt))
    a_values, k_values = grid_axes(n_a, n_k)
    n_points = n_a * n_k
    chunk = args.chunk or 4096  # the sweep's default, also the fastest block here

    args.out.mkdir(parents=True, exist_ok=True)
    sweep_dir = args.out / "sweep"
    if sweep_dir.exists():
        shutil.rmtree(sweep_dir)  # always a fresh sweep: run_sweep would resume a finished one
    toml_path = args.out / "bench_sweep.toml"
    toml_path.write_text(sweep_source(a_values, k_values, horizon, window))

    # (a) the project's sweep, first, so that the peak RSS up to its end is the sweep's
    proj = run_project(toml_path, sweep_dir, chunk, devices)
    tm = proj["timings"]
    project_rate = n_points * n_cycles / tm["run_s"]

    # (a') the fused loop on the same grid and blocks
    A_all, K_all = (g.ravel() for g in np.meshgrid(a_values, k_values, indexing="ij"))
    fused = run_fused(exp, A_all, K_all, n_cycles=n_cycles, window=window, chunk=chunk,
                      devices=devices)  # fmt: skip
    per_point = run_fused(exp, A_all, K_all, n_cycles=n_cycles, window=window, chunk=chunk,
                          devices=devices, shared_master=False)  # fmt: skip
    fdiff = np.abs(proj["rms_e1"] - fused["rms_e1"])[
        proj["contractive"] & np.isfinite(proj["rms_e1"])
    ]

    # (b) numpy on the same grid (its first NUMPY_MAX_POINTS points in C order if bigger)
    A_grid, K_grid = (g.ravel() for g in np.meshgrid(a_values, k_values, indexing="ij"))
    n_np = min(n_points, NUMPY_MAX_POINTS)
    np_params = grid_params(exp.params, A_grid[:n_np], K_grid[:n_np])
    t0 = time.perf_counter()
    ref = numpy_c6(np_params, n_cycles=n_cycles, dt=dt, substeps=substeps, window=window)
    numpy_s = time.perf_counter() - t0
    numpy_rate = n_np * n_cycles / numpy_s
    ours, theirs = proj["rms_e1"][:n_np], ref["rms_e1"]
    diff = np.abs(ours - theirs)
    finite = np.isfinite(ours) & np.isfinite(theirs)
    contractive = proj["contractive"][:n_np] & finite

    # (c) scipy, one point at a time, on a sample: the thesis point, then points of the grid
    step = max(1, n_points // 8)
    sample = [(1e-2, -100.0), *zip(A_grid[step::step], K_grid[step::step], strict=True)]
    sample = sample[: pre["scipy_points"]]
    sc = pre["scipy_cycles"]  # its own length: the cost of a cycle does not depend on it
    t0 = time.perf_counter()
    scipy_rms = [scipy_loop(grid_params(exp.params, a, k), sc, dt) for a, k in sample]
    scipy_s = time.perf_counter() - t0
    scipy_rate = len(sample) * sc / scipy_s
    s_a, s_k = (np.asarray(v) for v in zip(*sample, strict=True))
    ref_s = numpy_c6(grid_params(exp.params, s_a, s_k), n_cycles=sc, dt=dt, substeps=substeps)

    def max_or_none(mask):
        return float(np.max(diff[mask])) if mask.any() else None

    classes, counts = np.unique(proj["stability"], return_counts=True)
    result = {
        "mode": mode,
        "experiment": "ch6-duffing",
        "controller": "C6",
        "device": device_name(),
        "platform": jax.devices()[0].platform,
        "n_devices": jax.device_count(),
        "cpu": cpu_model(),
        "cpu_count": os.cpu_count(),
        "grid": {
            "rfpt.A": {"from": float(a_values[0]), "to": float(a_values[-1]), "n": n_a},
            "rfpt.K": {"from": float(k_values[0]), "to": float(k_values[-1]), "n": n_k},
            "spacing": "logarithmic in A and in |K|",
        },
        "points": n_points,
        "horizon_s": horizon,
        "window": list(window),
        "dt_cycle": dt,
        "substeps": substeps,
        "cycles": n_cycles,
        "chunk": chunk,
        "blocks": proj["n_blocks"],
        "project_cycles_per_s": project_rate,
        "numpy_cycles_per_s": numpy_rate,
        "fused_cycles_per_s": fused["cycles_per_s"],
        "ratio_fused": project_rate / fused["cycles_per_s"],
        "fused_run_s": fused["run_s"],
        "fused_compile_s": fused["compile_s"],
        "fused_per_point_cycles_per_s": per_point["cycles_per_s"],
        "ratio_fused_per_point": project_rate / per_point["cycles_per_s"],
        "fused_per_point_run_s": per_point["run_s"],
        "fused_max_abs_diff_rms_e1": float(fdiff.max()) if fdiff.size else None,
        "scipy_cycles_per_s": scipy_rate,
        "ratio_numpy": project_rate / numpy_rate,
        "ratio_scipy": project_rate / scipy_rate,
        "compile_s": tm["compile_s"],
        "peak_rss_mb": peak_rss_mb(),
        "peak_rss_after_sweep_mb": proj["peak_rss_mb"],
        "project_run_s": tm["run_s"],
        "project_wall_s": proj["wall_s"],
        "numpy_points": n_np,
        "numpy_s": numpy_s,
        "scipy_points": len(sample),
        "scipy_cycles": sc,
        "scipy_s": scipy_s,
        # the loop contracts where |G'| < 1: there rounding differences die out, elsewhere
        # (chattering, false fixed point) they grow and the two runs part like any two
        # trajectories of an unstable loop
        "max_abs_diff_rms_e1": max_or_none(contractive),
        "points_compared": int(contractive.sum()),
        "max_abs_diff_rms_e1_all_points": max_or_none(finite),
        "nan_mismatch_rms_e1": int(np.sum(np.isnan(ours) != np.isnan(theirs))),
        "scipy_vs_numpy_max_abs_diff_rms_e1": float(
            np.max(np.abs(np.asarray(scipy_rms) - ref_s["rms_e1"]))
        ),
        "stability_counts": {str(c): int(k) for c, k in zip(classes, counts, strict=True)},
        "sweep_complete": proj["complete"],
        "versions": {
            "jax": jax.__version__,
            "numpy": np.__version__,
            "python": sys.version.split()[0],
        },
    }
    (args.out / "bench.json").write_text(json.dumps(result, indent=2) + "\n")
    print_table(result)
    return result


def _g(v: float | None) -> str:
    return "n/a" if v is None else f"{v:.3g}"


def print_table(r: dict[str, Any]) -> None:
    print(
        f"ch6-duffing C6 on {r['points']} points (A x K), {r['cycles']} cycles of "
        f"{r['dt_cycle']} s, Tsit5 x{r['substeps']} per cycle; device {r['device']} "
        f"({r['cpu']}, {r['cpu_count']} cores)"
    )
    print(f"{'':>8} {'traj-cycles/s':>14} {'project/x':>10} {'points':>8} {'seconds':>9}")
    rows = [
        ("project", r["project_cycles_per_s"], r["points"], r["project_run_s"]),
        ("fused", r["fused_cycles_per_s"], r["points"], r["fused_run_s"]),
        ("fused/pt", r["fused_per_point_cycles_per_s"], r["points"], r["fused_per_point_run_s"]),
        ("numpy", r["numpy_cycles_per_s"], r["numpy_points"], r["numpy_s"]),
        ("scipy", r["scipy_cycles_per_s"], r["scipy_points"], r["scipy_s"]),
    ]
    for name, rate, pts, secs in rows:
        ratio = r["project_cycles_per_s"] / rate
        print(f"{name:>8} {rate:14.4g} {ratio:10.4g} {pts:8d} {secs:9.2f}")
    print(
        f"compile {r['compile_s']:.2f} s; peak RSS {r['peak_rss_mb']:.0f} MB "
        f"({r['peak_rss_after_sweep_mb']:.0f} MB after the sweep); {r['blocks']} block(s) of "
        f"<= {r['chunk']} points"
    )
    print(
        f"max |rms_e1 project - numpy|: {_g(r['max_abs_diff_rms_e1'])} on the "
        f"{r['points_compared']} contractive points, {_g(r['max_abs_diff_rms_e1_all_points'])} "
        f"on all; scipy sample vs numpy {_g(r['scipy_vs_numpy_max_abs_diff_rms_e1'])}"
    )
    print(f"classes: {r['stability_counts']}")
    targets = [
        ("project >= 0.75x fused", r["ratio_fused"] >= 0.75),
        ("project >= 10x numpy", r["ratio_numpy"] >= 10),
        ("project >= 5000x scipy", r["ratio_scipy"] >= 5000),
        ("compile < 15 s", r["compile_s"] < 15),
    ]
    print("targets: " + "; ".join(f"{t} {'holds' if ok else 'MISSED'}" for t, ok in targets))


if __name__ == "__main__":
    main()
