"""Sweeps: configs, blocks, resume, classes, sharding, Dask, reports, and the CLI's bad input."""

from __future__ import annotations

import asyncio
import dataclasses
import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import fresh
import jax
import numpy as np
import pytest
import xarray as xr

from rfpt_jax import cli, compile_cache, sweep
from rfpt_jax.experiments import get
from rfpt_jax.experiments.base import simulate_controller
from rfpt_jax.params import set_path
from rfpt_jax.stability import classify
from rfpt_jax.sweep import report as sweep_report

EXP = get("ch6-duffing")
#: rms_e1 of the thesis point (A = 1e-2, K = -100, Lambda = 5) in sweeps/ch6-duffing-g2.toml
EXP_G2_THESIS_RMS_E1 = 6.472811623197804e-05

# 8 points, one of each class on 5 s (window [2, 5] s): A = 1e-4 bounded (contractive but
# slow), 1e-2 converged (the thesis point), 2.5e-2 chattering (|G'| > 1, sign flips each
# cycle), 1 false fixed point (r -> -K); K = 1e10 diverges (stiff blow-up of the slave).
SMALL = """
experiment = "ch6-duffing"
controller = "C6"
horizon = 5.0
window = [2.0, 5.0]
[grid]
"rfpt.A" = { values = [1e-4, 1e-2, 2.5e-2, 1.0] }
"rfpt.K" = { values = [-100.0, 1e10] }
"kinematic.Lambda" = { values = [5.0] }
"""
EXPECTED = np.array(
    [
        ["bounded", "diverged"],
        ["converged", "diverged"],
        ["chattering", "diverged"],
        ["false_fixed_point", "diverged"],
    ]
)


def _write(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("sweep")
    cfg = sweep.load_config(_write(d, SMALL))
    plan = sweep.run_sweep(cfg, d / "out", chunk=4)
    return cfg, plan, xr.open_zarr(plan.store).load()


def test_result_dataset_layout(small_run):
    cfg, plan, ds = small_run
    assert ds.stability.dims == ("rfpt.A", "rfpt.K", "kinematic.Lambda")
    np.testing.assert_array_equal(ds["rfpt.A"].values, [1e-4, 1e-2, 2.5e-2, 1.0])
    assert ds["rfpt.A"].attrs["path"] == "rfpt.G2.A"  # rfpt.A -> the controller's transform
    for v in ("rms_e1", "max_abs_e1", "rms_e2", "diverged", "solver_failed", "max_abs_dG"):
        assert v in ds
    assert ds.attrs["complete"] is True
    assert json.loads(ds.attrs["config"])["controller"] == "C6"
    assert "jax" in ds.attrs["versions"] and ds.attrs["git_revision"]
    timings = json.loads(ds.attrs["timings"])
    assert timings["points_computed"] == 8 and timings["trajectory_cycles_per_s"] > 0
    assert plan.block == (2, 2, 1) and len(plan.blocks) == 2


def test_every_class_is_named(small_run):
    _, _, ds = small_run
    np.testing.assert_array_equal(ds.stability.values[..., 0], EXPECTED)


def test_contraction_variable(small_run):
    _, _, ds = small_run
    dG = ds.max_abs_dG.values[..., 0]
    assert dG[1, 0] < 0.1  # the thesis point contracts strongly: G' = 1 + (r+K)A ~ r/100
    assert ds.contractive.values[1, 0, 0] and ds.contractive.values[0, 0, 0]
    assert dG[2, 0] > 1.0 and not ds.contractive.values[2, 0, 0]
    assert dG[3, 0] == pytest.approx(2.0, abs=1e-6)  # at -K: G' = 1 + B sigma -> 2
    assert np.isnan(dG[:, 1]).all()  # diverged at the first cycles: nothing measured


def test_sweep_point_equals_single_run(small_run):
    cfg, _, ds = small_run
    settings = dataclasses.replace(EXP.settings, horizon=5.0, window_start=2.0)
    params = set_path(set_path(EXP.params, "rfpt.G2.A", 1e-2), "rfpt.G2.K", -100.0)
    single = simulate_controller(EXP, "C6", params, settings, save=False).metrics
    point = ds.sel({"rfpt.A": 1e-2, "rfpt.K": -100.0, "kinematic.Lambda": 5.0})
    for key in ("rms_e1", "max_abs_e1", "rms_e2", "max_abs_e2"):
        assert float(point[key]) == pytest.approx(single[key], rel=1e-9, abs=0)
    assert str(point.stability.values) == "converged"


def test_diverging_point_does_not_poison_its_block(small_run):
    # block 0 holds A in {1e-4, 1e-2} x K in {-100, 1e10}: two diverge, two must be clean
    _, _, ds = small_run
    settings = dataclasses.replace(EXP.settings, horizon=5.0, window_start=2.0)
    params = set_path(EXP.params, "rfpt.G2.A", 1e-4)
    single = simulate_controller(EXP, "C6", params, settings, save=False).metrics
    assert float(ds.rms_e1.values[0, 0, 0]) == pytest.approx(single["rms_e1"], rel=1e-9)
    assert bool(ds.diverged.values[0, 1, 0]) and bool(ds.diverged.values[1, 1, 0])
    assert np.isfinite(ds.rms_e1.values[:, 0, 0]).all()


def test_resume_computes_only_missing_blocks(tmp_path, small_run):
    _, _, full = small_run
    cfg = sweep.load_config(_write(tmp_path, SMALL))
    out = tmp_path / "out"
    plan = sweep.prepare(cfg, out, 4)
    fn = sweep.batch_function(cfg)
    sweep.compute_block(plan, plan.blocks[0], fn, 4)  # "interrupted" after one block
    ds = xr.open_zarr(plan.store)
    assert ds.attrs["complete"] is False  # a half-written sweep does not look finished
    with pytest.raises(sweep_report.ReportError, match="incomplete"):
        sweep_report.write_report(out)
    seen = []
    sweep.run_sweep(cfg, out, chunk=4, progress=lambda d, n, s: seen.append((d, n)))
    assert seen == [(2, 2)]
    ds = xr.open_zarr(plan.store).load()
    assert json.loads(ds.attrs["timings"])["points_computed"] == 4
    xr.testing.assert_identical(ds.drop_attrs(), full.drop_attrs())


def test_sweep_inside_a_running_event_loop(tmp_path, small_run):
    """A block's store writes go through zarr's own I/O loop, so a sweep started where an
    event loop already runs in the thread (a notebook cell) writes, verifies and marks its
    blocks as anywhere else."""
    _, _, full = small_run
    cfg = sweep.load_config(_write(tmp_path, SMALL))

    async def in_a_loop():
        asyncio.get_running_loop()  # the loop a notebook runs cells in
        return sweep.run_sweep(cfg, tmp_path / "out", chunk=4)

    plan = asyncio.run(in_a_loop())
    ds = xr.open_zarr(plan.store).load()
    xr.testing.assert_identical(ds.drop_attrs(), full.drop_attrs())
    names = sweep.markers.var_names(EXP.error_names)
    assert sweep.damaged_blocks(plan.store, plan.marks, names) == []


def test_a_block_that_does_not_read_back_as_written_is_refused(tmp_path):
    """write_block compares what the store gives back with what it wrote, and a block that
    differs is an error, never marked done."""
    cfg = sweep.load_config(_write(tmp_path, SMALL))
    plan = sweep.prepare(cfg, tmp_path / "out", 4)
    arrays = plan.arrays()

    class Lossy:  # a store that keeps every value but the last point's (an RMS is >= 0)
        def __init__(self, inner):
            self.inner = inner

        async def setitem(self, sl, value):
            value = np.array(value)
            value.reshape(-1)[-1] = -1.0
            await self.inner.setitem(sl, value)

        async def getitem(self, sl):
            return await self.inner.getitem(sl)

    arrays["rms_e1"] = Lossy(arrays["rms_e1"])
    fn = sweep.batch_function(cfg)
    with pytest.raises(OSError, match="rms_e1 did not read back as written"):
        sweep.compute_block(plan, plan.blocks[0], fn, 4)
    assert not plan.done(plan.blocks[0])


def test_resume_refuses_a_different_sweep(tmp_path):
    cfg = sweep.load_config(_write(tmp_path, SMALL))
    sweep.prepare(cfg, tmp_path / "out", 4)
    other = sweep.load_config(_write(tmp_path, SMALL.replace("5.0]", "4.0]"), "o.toml"))
    with pytest.raises(sweep.SweepConfigError, match="different sweep"):
        sweep.prepare(other, tmp_path / "out", 4)
    with pytest.raises(sweep.SweepConfigError, match="same --chunk"):
        sweep.prepare(cfg, tmp_path / "out", 2)


@pytest.mark.parametrize(
    "shape,chunk",
    [
        ((25, 5, 3), 128),
        ((25, 5, 3), 7),
        ((4, 2, 1), 4),
        ((3,), 10),
        ((2, 3, 4, 5), 1),
        ((9, 7), 64),
    ],
)
def test_blocks_tile_the_grid_once(shape, chunk):
    block = sweep.block_shape(shape, chunk)
    assert np.prod(block) <= chunk
    hits = np.zeros(shape, dtype=int)
    for sl in sweep.blocks(shape, block):
        hits[sl] += 1
    assert (hits == 1).all()


def test_block_columns_are_the_grid_in_c_order():
    cfg = sweep.parse_config(
        {
            "experiment": "ch6-duffing",
            "controller": "C6",
            "horizon": 1.0,
            "grid": {"rfpt.A": {"values": [1.0, 2.0, 3.0]}, "rfpt.K": {"values": [-1.0, -2.0]}},
        }
    )
    cols = sweep.block_columns(cfg, (slice(1, 3), slice(0, 2)), 6)
    np.testing.assert_array_equal(cols[0], [2, 2, 3, 3, 3, 3])  # padded with the last point
    np.testing.assert_array_equal(cols[1], [-1, -2, -1, -2, -2, -2])


def test_classifier_precedence():
    got = classify(
        rms=[1e-4, 1e-2, 1e-4, 1e-4, 1e-4, np.nan],
        diverged=[False, False, False, False, True, True],
        solver_failed=[False, False, False, True, False, False],
        gap_final=[0.9, 0.9, 0.005, 0.9, 0.005, np.nan],
        chatter_fraction=[0.0, 0.0, 0.9, 0.0, 0.9, np.nan],
        tolerance=1e-3,
    )
    assert list(got) == [
        "converged",
        "bounded",
        "false_fixed_point",
        "diverged",
        "diverged",
        "diverged",
    ]
    assert classify([1e-4], [False], [False], [np.nan], [0.3], tolerance=1e-3)[0] == "chattering"


def test_sharding_over_two_host_devices_matches(tmp_path, small_run):
    _, _, ds = small_run
    cfg_path = _write(tmp_path, SMALL)
    code = textwrap.dedent(
        f"""
        import jax, rfpt_jax
        rfpt_jax.enable_x64()
        assert len(jax.devices()) == 2
        from rfpt_jax import sweep
        cfg = sweep.load_config({str(cfg_path)!r})
        sweep.run_sweep(cfg, {str(tmp_path / "sharded")!r}, chunk=4, devices=jax.devices())
        """
    )
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
    subprocess.run([sys.executable, "-c", code], check=True, env=env, timeout=300)
    sharded = xr.open_zarr(tmp_path / "sharded" / "results.zarr").load()
    assert json.loads(sharded.attrs["timings"])["devices"] == 2
    xr.testing.assert_allclose(sharded.drop_attrs(), ds.drop_attrs(), rtol=1e-12)


def test_dask_local_cluster_of_two_workers(tmp_path, small_run, monkeypatch):
    """Bit for bit the in-process sweep; the workers compile with the persistent cache as this
    process does, in the directory their environment names (here one of the test's own)."""
    distributed = pytest.importorskip("distributed")
    _, _, ds = small_run
    cfg = sweep.load_config(_write(tmp_path, SMALL))
    monkeypatch.setenv(compile_cache.ENV, str(tmp_path / "worker-cache"))  # the workers' only
    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        plan = sweep.run_sweep_dask(cfg, tmp_path / "dask", client, chunk=4)
    out = xr.open_zarr(plan.store).load()
    timings = json.loads(out.attrs["timings"])
    assert timings["workers"] == 2 and timings["points_computed"] == 8
    # bit for bit: a worker computes a block at the same padded width as this process
    # (sweep.geometry.padded_size), so every number and class is the local one (NaN where it is)
    xr.testing.assert_equal(out.drop_attrs(), ds.drop_attrs())
    assert list((tmp_path / "worker-cache").glob("jit_one-*-cache")), "workers compiled uncached"


def test_report_writes_heatmaps_and_index(tmp_path, small_run):
    _, plan, _ = small_run
    index = sweep_report.write_report(plan.out)
    for name in ("stability.png", "log10_rms.png"):
        data = (plan.out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    page = index.read_text()
    assert "stability.png" in page and "log10_rms.png" in page and "rfpt.A" in page
    assert "false_fixed_point" in page  # class counts table


def test_cli_sweep_and_report(tmp_path, capsys):
    cfg = _write(tmp_path, SMALL.replace("values = [1e-4, 1e-2, 2.5e-2, 1.0]", "values = [1e-2]"))
    out = tmp_path / "cli"
    assert cli.main(["sweep", str(cfg), "--out", str(out), "--chunk", "2"]) == 0
    assert cli.main(["report", str(out)]) == 0
    text = capsys.readouterr().out
    assert "converged 1" in text and "diverged 1" in text
    assert (out / "index.html").exists()


BAD = [
    ("experiment = \n", "malformed TOML"),
    (SMALL.replace('"ch6-duffing"', '"nope"'), "unknown experiment 'nope'"),
    (SMALL.replace('controller = "C6"', 'controller = "C9"'), "unknown controller 'C9'"),
    (SMALL.replace('"kinematic.Lambda"', '"kinematic.Lambada"'), "kinematic.Lambada"),
    (SMALL.replace("values = [5.0]", "values = []"), "non-empty list"),
    (SMALL.replace("values = [5.0]", 'logspace = ["a", 1, 3]'), "bounds"),
    (SMALL.replace("values = [5.0]", "logspace = [0, 1, 2.5]"), "positive integer"),
    (SMALL.replace("values = [5.0]", "values = [nan]"), "not finite"),
    (SMALL.replace("values = [5.0]", "values = [5.0], linspace = [1, 2, 3]"), "exactly one"),
    (SMALL.replace("horizon = 5.0", "horizon = -5.0"), "horizon: must be positive"),
    (SMALL.replace('controller = "C6"', 'controller = "C3"'), "no RFPT transform"),
    ("extra = 1\n" + SMALL, "unknown key 'extra'"),
    (SMALL + "extra = 1\n", "unknown parameter path 'extra'"),  # inside [grid]
]


@pytest.mark.parametrize("text,needle", BAD)
def test_cli_bad_sweep_input(tmp_path, capsys, text, needle):
    cfg = _write(tmp_path, text)
    out = tmp_path / "never"
    assert cli.main(["sweep", str(cfg), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("rfpt: error: ") and needle in err
    assert not out.exists()


@pytest.mark.parametrize(
    "args,needle",
    [
        (["--chunk", "0"], "--chunk"),
        (["--chunk", "10000000000"], "GiB"),
        (["--devices", "7"], "--devices 7"),
        (["--devices", "many"], "--devices"),
    ],
)
def test_cli_bad_sweep_options(tmp_path, capsys, args, needle):
    cfg = _write(tmp_path, SMALL)
    out = tmp_path / "never"
    assert cli.main(["sweep", str(cfg), "--out", str(out), *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith("rfpt: error: ") and needle in err and err.count("\n") == 1
    assert not out.exists()


def test_cli_missing_file_and_report_of_nothing(tmp_path, capsys):
    assert cli.main(["sweep", str(tmp_path / "none.toml"), "--out", str(tmp_path / "o")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert cli.main(["report", str(tmp_path)]) == 2
    assert "no results.zarr" in capsys.readouterr().err


def _g2_classes(raw: dict, *, split_state: bool, y1: float | None = None) -> np.ndarray:
    """Stability classes of a sweep config (dict), optionally with the slave's initial
    position ``y1`` moved (one extra axis of one value)."""
    import jax.numpy as jnp

    raw = {**raw, "grid": dict(raw["grid"])}
    if y1 is not None:
        raw["grid"]["initial_state.y1"] = {"values": [y1]}
    cfg = sweep.parse_config(raw)
    n = int(np.prod(cfg.shape))
    whole = tuple(slice(None) for _ in cfg.axes)
    cols = [jnp.asarray(c) for c in sweep.block_columns(cfg, whole, n)]
    m, _ = sweep.batch_function(cfg, split_state=split_state)(cols)
    return sweep.metrics_to_arrays(m, cfg, ["e1", "e2"])["stability"]


# The README's ch. 6 G2 sweep's classes, one row per A (logspace -4..0, 25 values), the columns
# K = -1e4, -1e3, -1e2, -1e1, 1e2, 1e10 each for Lambda = 2, 5, 10.  C converged, c chattering,
# b bounded, f false_fixed_point, d diverged.  Computed on an AVX-512 CPU; a few points on
# chaotic orbits are decided by rounding (see the test).
G2_CLASSES = (
    "CCC bbC bbb bbf fff ddd",
    "CCC bCC bbb bbf fff ddd",
    "bcc bCC bbb bbf fff ddd",
    "fbc bCC bbb bbf fff ddd",
    "fff CCC bbC bbf fff ddd",
    "fff CCC bbC bbf fff ddd",
    "fff CCC bbC bbb fff ddd",
    "fff CCC bCC bbb fff ddd",
    "fff ccc bCC bbb fff ffd",
    "fff bcc bCC bbb fff fff",
    "fff fbb CCC bbC fff ddd",
    "fff fff CCC bbf fff dfd",
    "fff fff CCC bbf fff ddd",
    "fff fff CCC bCf fff dff",
    "fff fff ccc bff fff ddd",
    "fff fff ccf fff fff fff",
    "fff fff bbf fff fff ddd",
    "fff fff bff fff fff ddd",
    "fff fff fff fff fff ddd",
    "fff fff fff fff fff ddd",
    "fff fff fff fff fff ddd",
    "fff fff fff fff fff ddd",
    "fff fff fff fff fff ddd",
    "fff fff fff fff fff ddd",
    "fff fff fff fff fff ddd",
)
G2_LETTERS = {"C": "converged", "c": "chattering", "b": "bounded", "f": "false_fixed_point",
              "d": "diverged"}  # fmt: skip


def test_ch6_g2_sweep_classes_regression(tmp_path):
    """The README's ch. 6 G2 sweep (450 points, 20 s): every point's class and the thesis
    point's RMS, in the sweep's per-component layout and in the vector layout (the engine
    before issue 14, whose results it keeps to the bit).

    Rounding decides a few points on chaotic orbits: XLA:CPU contracts multiply-adds into FMAs
    as its fusion and the CPU's vector width allow, and last bits grow there.  Which points
    those are is decided here, on the machine running the test: a point is rounding-decided
    when its class in either layout, or with the slave's initial position ``y1`` moved by one
    ulp either way, differs from the sweep's.  Every other point must have its pinned class,
    and there may be only a handful of rounding-decided points (checked with
    ``XLA_FLAGS=--xla_cpu_max_isa=AVX2`` and ``=SSE4_2``: the sweep moves 2 points there, both
    rounding-decided by this rule)."""
    import tomllib

    path = Path(__file__).resolve().parents[1] / "sweeps" / "ch6-duffing-g2.toml"
    cfg = sweep.load_config(path)
    plan = sweep.run_sweep(cfg, tmp_path / "g2", devices=None)
    ds = xr.open_zarr(plan.store)
    at = dict(zip([a.name for a in cfg.axes], (1e-2, -100.0, 5.0), strict=True))
    point = ds.sel(at, method="nearest")
    assert str(point.stability.values) == "converged"
    assert float(point.rms_e1) == pytest.approx(EXP_G2_THESIS_RMS_E1, rel=1e-9)

    pinned = np.array([G2_LETTERS[c] for c in "".join(G2_CLASSES).replace(" ", "")])
    assert pinned.size == int(np.prod(cfg.shape)) == 450
    split = np.asarray(ds.stability.values).ravel()
    raw = tomllib.loads(path.read_text())
    y1 = float(EXP.params["initial_state"]["y1"])
    others = [_g2_classes(raw, split_state=False)] + [
        _g2_classes(raw, split_state=layout, y1=np.nextafter(y1, s))
        for layout in (True, False) for s in (-np.inf, np.inf)
    ]  # fmt: skip
    rounding_decided = np.any([o != split for o in others], axis=0)
    assert rounding_decided.sum() <= 6, np.nonzero(rounding_decided)
    moved = split != pinned
    assert np.all(rounding_decided[moved]), np.nonzero(moved & ~rounding_decided)
    # The non-rounding-decided points pin every class, each with many points.
    steady = dict(zip(*np.unique(pinned[~rounding_decided], return_counts=True), strict=True))
    assert set(steady) == set(G2_LETTERS.values()) and min(steady.values()) >= 10, steady


def test_lean_sweep_metrics_equal_the_full_engine():
    """The sweep accumulates only the metrics it stores; each equals the full engine's to the
    bit (in the same, vector layout), and the sweep's per-component layout agrees to rounding
    on contractive points."""
    import jax.numpy as jnp

    from rfpt_jax.experiments.base import run_loop
    from rfpt_jax.params import as_arrays, replace_leaf
    from rfpt_jax.sweep.engine import SWEEP_METRICS

    cfg = sweep.parse_config(
        {
            "experiment": "ch6-duffing", "controller": "C6", "horizon": 1.0, "window": [0.5, 1.0],
            "grid": {"rfpt.A": {"values": [1e-4, 1e-2, 2.5e-2, 1.0]},
                     "rfpt.K": {"values": [-100.0, 1e10]}},
        }
    )  # fmt: skip
    cols = [jnp.asarray(c) for c in sweep.block_columns(cfg, (slice(0, 4), slice(0, 2)), 8)]
    lean, _ = sweep.batch_function(cfg, split_state=False)(cols)
    split, _ = sweep.batch_function(cfg)(cols)
    controller = EXP.controllers["C6"]()
    base = as_arrays(EXP.params)

    def full(a, k):
        p = replace_leaf(replace_leaf(base, "rfpt.G2.A", a), "rfpt.G2.K", k)
        return run_loop(EXP, controller, p, dt_cycle=cfg.dt_cycle, n_cycles=1000,
                        substeps=cfg.substeps, window=cfg.window).metrics  # fmt: skip

    ref = jax.jit(jax.vmap(full))(*cols)
    for name in SWEEP_METRICS | {"sum_sq", "count", "diverged", "diverged_at"}:
        np.testing.assert_array_equal(np.asarray(getattr(lean, name)),
                                      np.asarray(getattr(ref, name)), err_msg=name)  # fmt: skip
    assert np.all(np.asarray(lean.sum_sq_u) == 0.0)  # not accumulated by the sweep
    ok = np.asarray(ref.max_abs_dG) < 1.0
    assert ok.sum() >= 2
    np.testing.assert_allclose(np.asarray(split.rms)[ok], np.asarray(ref.rms)[ok], rtol=1e-12)
    np.testing.assert_array_equal(np.asarray(split.diverged), np.asarray(ref.diverged))


def test_use_all_cpu_cores_adds_only_the_flags_the_user_has_not_set(monkeypatch):
    monkeypatch.setenv("XLA_FLAGS", "--xla_force_host_platform_device_count=3 --xla_dump_to=x")
    sweep.use_all_cpu_cores()
    flags = os.environ["XLA_FLAGS"].split()
    assert flags[:2] == ["--xla_force_host_platform_device_count=3", "--xla_dump_to=x"]
    assert "--xla_cpu_copy_insertion_use_region_analysis=true" in flags
    assert len(flags) == len(sweep.xla_flags.cpu_flags()) + 1
    sweep.use_all_cpu_cores()  # idempotent
    assert os.environ["XLA_FLAGS"].split() == flags


def test_report_drawn_by_forked_workers_is_the_one_drawn_in_one_process(tmp_path, small_run):
    """``rfpt report`` hands heatmaps to forked workers (``drawpool.DrawPool``, issue 26): in
    a fresh process (this one has JAX imported, so its pools never fork) every PNG and
    ``index.html`` are byte for byte those drawn in one process, and workers drew some."""
    _, plan, _ = small_run
    here, there = tmp_path / "here", tmp_path / "there"
    shutil.copytree(plan.out, here)
    shutil.copytree(plan.out, there)
    sweep_report.write_report(here)
    code = (
        "from rfpt_jax import drawpool\n"
        "from rfpt_jax.sweep import report\n"
        "with drawpool.DrawPool(2) as pool:\n"
        "    assert pool.size == 2\n"
        f"    report.write_report({str(there)!r}, pool=pool)\n"
        "print('elsewhere', pool.elsewhere)\n"
    )
    proc = fresh.python(code)
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    assert int(proc.stdout.split()[-1]) >= 2
    names = sorted(p.name for p in here.iterdir() if p.suffix in (".png", ".html"))
    assert len(names) >= 4 and "index.html" in names, names
    for name in names:
        assert (there / name).read_bytes() == (here / name).read_bytes(), name
    assert not [p.name for p in there.iterdir() if ".tmp-" in p.name]


@pytest.mark.parametrize("delay", [0.3, 0.7, 1.1])
def test_ctrl_c_during_a_report_with_workers_is_one_line_and_leaves_no_temporary(
    tmp_path, small_run, delay
):
    """SIGINT to ``rfpt report`` while its workers draw: exit 130 with the one line (or 0 if
    it finished first), no traceback from the workers, no temporary file left, and no
    ``index.html`` unless it finished."""
    _, plan, _ = small_run
    d = tmp_path / "r"
    shutil.copytree(plan.out, d)
    for p in [*d.glob("*.png"), d / "index.html"]:
        p.unlink(missing_ok=True)
    proc = subprocess.Popen([sys.executable, "-m", "rfpt_jax.cli", "report", str(d)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    time.sleep(delay)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode in (0, 130), err
    assert "Traceback" not in err and "Traceback" not in out
    if proc.returncode == 130:
        assert err.strip().splitlines() == [
            "rfpt: interrupted; nothing half-written was left behind"
        ]
        assert not (d / "index.html").exists()
    assert not [p.name for p in d.iterdir() if ".tmp-" in p.name]
