"""``[uncertainty]`` composed with what exists (issue #27 items 3 and 5): several controllers
in one sweep (common random numbers), ``[refine]`` on the corners' Wilson intervals, the
reduced store's done-marker (resume and ``rfpt report``), Dask, and the basin picture."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import xarray as xr

from rfpt_jax import cli, sweep
from rfpt_jax.stability import CLASSES
from rfpt_jax.sweep import basin, markers, refine
from rfpt_jax.sweep import report as sweep_report
from rfpt_jax.sweep.uncertainty import SAMPLE, wilson

# C6 near the thesis point on 5 s, window [2, 5] s, tolerance 1.3e-4, the slave's alpha2
# uniform in [0.2, 1.8]: p_converged runs from 0 (A = 6e-3) to 1 (A = 1.4e-2) over the grid
# (the RMS of e1 falls with alpha2 and with A), so cells differ and the 0.95 contour crosses.
HEAD = {"experiment": "ch6-duffing", "horizon": 5.0, "window": [2.0, 5.0], "tolerance": 1.3e-4}
UNC = {"samples": 16, "seed": 11, "keep_samples": True,
       "plant.alpha2": {"uniform": [0.2, 1.8]}}  # fmt: skip
DENSE_GRID = {"rfpt.A": {"linspace": [0.002, 0.010, 5]}, "rfpt.K": {"linspace": [-120, -80, 3]}}
BASE_GRID = {"rfpt.A": {"linspace": [0.002, 0.010, 3]}, "rfpt.K": {"linspace": [-120, -80, 2]}}
PER_GRID_POINT = [f"p_{c}{s}" for c in CLASSES for s in ("", "_lo", "_hi")] + [
    f"rms_{e}_q{q}" for e in ("e1", "e2") for q in ("05", "50", "95")
]


@pytest.fixture(scope="module")
def two(tmp_path_factory):
    """C5 and C6 over the dense 5 x 3 grid, 16 common draws each."""
    d = tmp_path_factory.mktemp("two")
    src = {**HEAD, "controllers": ["C5", "C6"], "grid": DENSE_GRID, "uncertainty": UNC}
    plan = sweep.run_sweep(sweep.parse_config(src), d / "o", chunk=256)
    return plan, xr.open_zarr(plan.store).load()


def test_controllers_see_the_same_draws_and_each_is_its_own_reduction(two):
    """One ``controller`` dimension over the reduced variables; every part's samples.zarr holds
    the config's draws; the assembly's slice of each controller is that part's own
    results.zarr (which is what a one-controller sweep writes, ``plan_digest`` aside)."""
    plan, ds = two
    cfg = plan.cfg
    assert ds.p_converged.dims == ("rfpt.A", "rfpt.K", "controller")
    assert ds.stability.dims == ("rfpt.A", "rfpt.K", SAMPLE, "controller")
    assert list(ds.controller.values) == ["C5", "C6"] and int(ds.n_samples) == 16
    draws = cfg.uncertainty.draws[:, 0]
    np.testing.assert_array_equal(ds.coords["plant.alpha2"].values, draws)
    for name in ("C5", "C6"):
        part = plan.out / "parts" / name
        samples = xr.open_zarr(part / "samples.zarr").load()
        np.testing.assert_array_equal(samples.coords["plant.alpha2"].values, draws)
        own = xr.open_zarr(part / "results.zarr").load()
        for v in PER_GRID_POINT:
            np.testing.assert_array_equal(ds[v].sel(controller=name).values, own[v].values)
        k = (samples.stability.values == "converged").sum(axis=-1)
        np.testing.assert_array_equal(own.p_converged.values, k / 16)
        np.testing.assert_allclose(own.p_converged_lo.values, wilson(k, 16)[0], rtol=1e-15)
    p6 = ds.p_converged.sel(controller="C6").values
    assert p6.min() == 0.0 and p6.max() == 1.0  # the case spans the range (see HEAD)


def test_report_facets_p_by_controller_and_gives_each_its_robust_area(two):
    plan, ds = two
    page = sweep_report.write_report(plan.out).read_text()
    for name in ("p_converged.png", "robust_area.png"):
        assert (plan.out / name).read_bytes()[:4] == b"\x89PNG"
    ns, shares = sweep_report.robust_areas(ds, 0.95)
    assert list(shares) == ["C5", "C6"] and list(ns) == [1, 2, 4, 8, 16]
    for name, share in shares.items():
        conv = ds.stability.sel(controller=name).values == "converged"
        assert share[-1] == np.mean(conv.mean(axis=-1) >= 0.95)
        assert f"{name}: {100 * share[-1]:.1f} %" in page
    assert "of 15 grid points" in page
    assert not (plan.out / "basin.png").exists()  # alpha2 is no initial state


def test_split_cells_p_on_the_intervals():
    """A cell splits when two corners' Wilson intervals are disjoint, or when the corners' p
    lie on both sides of the level; not when the intervals overlap on one side of it."""
    n = 16
    cases = {  # corner converged counts (2 x 2 corners of one cell) -> split
        (16, 16, 16, 16): False,  # all 1: [0.81, 1] overlap, none below the level
        (0, 1, 0, 2): False,  # [0, 0.19] .. [0.035, 0.36]: overlap, all below
        (0, 16, 0, 0): True,  # disjoint
        (16, 15, 16, 16): True,  # 0.9375 < 0.95 <= 1: the contour crosses the cell
        (8, 10, 8, 10): False,
    }
    for counts, expected in cases.items():
        k = np.array(counts).reshape(2, 2)
        lo, hi = wilson(k, n)
        split = refine.split_cells_p(k / n, lo, hi, np.ones((1, 1), bool), 1, 0.95)
        assert bool(split[0, 0]) is expected, counts


def test_refine_splits_on_the_corners_intervals_and_matches_the_dense_sweep(tmp_path, two):
    """``[refine] levels = 1`` over 3 x 2 base points: the cells it splits are those
    :func:`split_cells_p` names on the dense sweep's corners (one of the two, here); every
    computed point has the dense sweep's p and quantiles exactly; every filled point those of
    its cell's nearest corner."""
    _, dense = two
    dense = dense.sel(controller="C6")
    src = {**HEAD, "controller": "C6", "grid": BASE_GRID, "refine": {"levels": 1},
           "uncertainty": UNC}  # fmt: skip
    plan = sweep.run_sweep(sweep.parse_config(src), tmp_path / "r", chunk=256)
    ds = xr.open_zarr(plan.store).load()
    assert ds.p_converged.dims == ("rfpt.A", "rfpt.K") and ds.stability.dims[-1] == SAMPLE
    np.testing.assert_allclose(ds["rfpt.A"].values, dense["rfpt.A"].values, rtol=1e-15)
    k = np.rint(dense.p_converged.values * 16).astype(int)
    lo, hi = wilson(k, 16)
    split = refine.split_cells_p(k / 16, lo, hi, np.ones((2, 1), bool), 2, 0.95)
    assert split.tolist() == [[False], [True]]  # A in [2e-3, 6e-3] all p = 0; above, not
    expected = np.zeros((5, 3), bool)
    expected[::2, ::2] = True
    expected[2:, :] = True  # the split cell's nine points
    np.testing.assert_array_equal(ds.computed.values, expected)
    src_idx = refine.fill_source((5, 3), 1, [split], expected)
    for v in PER_GRID_POINT:
        want = dense[v].values.ravel()[src_idx]
        np.testing.assert_array_equal(ds[v].values, want, err_msg=v)
    page = sweep_report.write_report(plan.out).read_text()
    assert "probability of convergence" in page


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """One controller, 2 x 2 points x 4 draws on 1 s: the plain [uncertainty] store."""
    d = tmp_path_factory.mktemp("tiny")
    src = {"experiment": "ch6-duffing", "controller": "C6", "horizon": 1.0,
           "window": [0.5, 1.0], "grid": {"rfpt.A": {"values": [1e-2, 2.5e-2]},
           "rfpt.K": {"values": [-100.0, -60.0]}},
           "uncertainty": {"samples": 4, "seed": 3, "plant.alpha2": {"relative": 0.3}}}  # fmt: skip
    plan = sweep.run_sweep(sweep.parse_config(src), d / "o", chunk=8)
    return src, plan


def test_reduced_store_is_marked_and_verified(tiny, tmp_path, capsys):
    """``DIR/results_done.json`` records every array of the reduced store; ``rfpt report``
    refuses a changed or unmarked one in one line (exit 2, nothing drawn), and a resume
    reduces it again from the verified samples (a matching one is kept as it is)."""
    src, plan = tiny
    mark = plan.out / markers.SUMMARY_MARK
    record = json.loads(mark.read_text())
    assert "p_converged" in record["variables"] and "plant.alpha2" in record["variables"]
    assert markers.check_store(plan.result, mark) is None
    before = mark.stat().st_mtime_ns
    sweep.run_sweep(sweep.parse_config(src), plan.out, chunk=8)  # nothing to compute
    assert mark.stat().st_mtime_ns == before  # kept: it verified
    d = tmp_path / "d"
    shutil.copytree(plan.out, d)
    g = markers.zarr.open_group(str(d / "results.zarr"), mode="r+")
    g["p_converged_hi"][0, 0] = 0.5
    assert cli.main(["report", str(d)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "results.zarr" in err and "done-marker" in err, err
    assert not list(d.glob("*.png")) and not (d / "index.html").exists()
    sweep.run_sweep(sweep.parse_config(src), d, chunk=8)  # the resume reduces it again
    good = xr.open_zarr(plan.result).load()
    again = xr.open_zarr(d / "results.zarr").load()
    xr.testing.assert_identical(again.drop_attrs(), good.drop_attrs())
    (d / markers.SUMMARY_MARK).unlink()
    assert cli.main(["report", str(d)]) == 2
    assert "no done-marker" in capsys.readouterr().err
    sweep.run_sweep(sweep.parse_config(src), d, chunk=8)
    assert cli.main(["report", str(d)]) == 0


def test_dask_gives_the_local_probabilities_and_quantiles(tiny, tmp_path):
    """The blocks of samples.zarr as Dask tasks on two worker processes: the reduced store
    holds the local path's p_*, intervals, quantiles and draws, bit for bit."""
    distributed = pytest.importorskip("distributed")
    src, plan = tiny
    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        out = sweep.run_sweep_dask(sweep.parse_config(src), tmp_path / "D", client, chunk=8)
    assert json.loads(xr.open_zarr(out.store).attrs["timings"])["workers"] == 2
    got = xr.open_zarr(out.result).load()
    local = xr.open_zarr(plan.result).load()
    assert "p_converged" in got and "rms_e1_q95" in got
    xr.testing.assert_identical(got.drop_attrs(), local.drop_attrs())
    assert markers.check_store(out.result, tmp_path / "D" / markers.SUMMARY_MARK) is None


def test_basin_picture_of_two_initial_states(tmp_path):
    """Two sampled ``initial_state.*`` paths with kept samples: ``basin.png``, one facet per
    controller at the only grid point, each with that facet's p; a larger grid draws each
    controller's grid point of the largest p_converged."""
    src = {"experiment": "ch6-duffing", "controllers": ["C5", "C6"], "horizon": 1.0,
           "window": [0.5, 1.0], "grid": {"rfpt.A": {"values": [1e-2]}},
           "uncertainty": {"samples": 8, "seed": 5, "keep_samples": True,
                           "initial_state.y2": {"uniform": [2.0, 4.0]},
                           "initial_state.x2": {"uniform": [1.0, 3.0]}}}  # fmt: skip
    plan = sweep.run_sweep(sweep.parse_config(src), tmp_path / "b", chunk=16)
    ds = xr.open_zarr(plan.store).load()
    assert basin.basin_paths(ds) == ["initial_state.y2", "initial_state.x2"]  # config order
    assert basin.facets(ds) == [
        {"rfpt.A": 1e-2, "controller": "C5"},
        {"rfpt.A": 1e-2, "controller": "C6"},
    ]
    page = sweep_report.write_report(plan.out).read_text()
    assert (plan.out / "basin.png").read_bytes()[:4] == b"\x89PNG"
    assert "initial_state.y2 and initial_state.x2" in page
    big = ds.isel({"rfpt.A": [0] * 5}).assign_coords({"rfpt.A": np.arange(5.0)})
    p = np.zeros((5, 2))
    p[3, 0], p[1, 1] = 0.5, 0.25
    big["p_converged"] = (("rfpt.A", "controller"), p)
    assert basin.facets(big) == [
        {"rfpt.A": 3.0, "controller": "C5"},
        {"rfpt.A": 1.0, "controller": "C6"},
    ]
