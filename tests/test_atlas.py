"""The stability atlas (issue #16): negative log axes, model error as an axis, several
controllers, the contraction band of ch. 4.2 and adaptive refinement (short horizons)."""

from __future__ import annotations

import dataclasses
import json
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from rfpt_jax import cli, sweep
from rfpt_jax.experiments import get
from rfpt_jax.experiments.base import run_loop
from rfpt_jax.experiments.registry import register
from rfpt_jax.params import as_arrays, replace_leaf
from rfpt_jax.sweep import refine
from rfpt_jax.sweep import report as sweep_report
from rfpt_jax.sweep.mismatch import apply_mismatch, model_pairs
from rfpt_jax.sweep.theory import band_shares

DUFFING = get("ch6-duffing")


def _write(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


def _cfg(grid: dict, **extra):
    src = {"experiment": "ch6-duffing", "controller": "C6", "horizon": 1.0,
           "window": [0.5, 1.0], "grid": grid, **extra}  # fmt: skip
    return sweep.parse_config(src)


# ------------------------------------------------------------------------------ config


def test_negated_log_axis():
    cfg = _cfg({"rfpt.A": {"values": [1e-2]}, "rfpt.K": {"logspace": [1, 4, 4], "negate": True}})
    np.testing.assert_allclose(cfg.axes[1].values, [-10.0, -100.0, -1000.0, -1e4], rtol=1e-12)


def test_refined_axes_are_the_finest_grid():
    cfg = _cfg(
        {"rfpt.A": {"logspace": [-4, 0, 5]}, "rfpt.K": {"linspace": [-300, -100, 3]}},
        refine={"levels": 2},
    )
    assert cfg.shape == (17, 9)  # (n - 1) 2^L + 1
    np.testing.assert_allclose(cfg.axes[0].values[::4], np.logspace(-4, 0, 5), rtol=1e-12)
    np.testing.assert_allclose(cfg.axes[1].values, np.linspace(-300, -100, 9), rtol=1e-12)


@pytest.mark.parametrize(
    ("grid", "extra", "needle"),
    [
        ({"rfpt.A": {"logspace": [-4, 0, 5]}, "rfpt.K": {"logspace": [1, 4, 3]}},
         {"refine": {"levels": -1}}, "refine.levels"),
        ({"rfpt.A": {"logspace": [-4, 0, 5]}, "rfpt.K": {"values": [-100.0, -10.0]}},
         {"refine": {"levels": 1}}, "must be linspace or logspace"),
        ({"rfpt.A": {"logspace": [-4, 0, 5]}}, {"refine": {"levels": 1}}, "two [grid] axes"),
        ({"rfpt.A": {"logspace": [-4, 0, 5]}, "rfpt.K": {"logspace": [1, 4, 3]}},
         {"refine": {"levels": 1, "depth": 3}}, "refine.depth"),
        ({"rfpt.K": {"linspace": [1, 4, 3], "negate": True}}, {}, "negate applies to a logspace"),
        ({"rfpt.K": {"values": [1.0], "negate": True}}, {}, "negate applies to a logspace"),
        ({"rfpt.K": {"logspace": [1, 4, 3], "negate": "yes"}}, {}, "negate: expected true"),
        ({"mismatch": {"values": [0.0, 1.0]}}, {"controllers": ["C3", "C9"]}, "C9"),
        ({"rfpt.A": {"values": [1.0]}}, {"controllers": "C6"}, "controllers: expected"),
        ({"rfpt.A": {"values": [1.0]}}, {"theory": 1}, "theory: expected true"),
    ],
)  # fmt: skip
def test_atlas_config_errors_are_one_line_exit_2(tmp_path, capsys, grid, extra, needle):
    src = {"experiment": "ch6-duffing", "horizon": 1.0, "grid": grid, **extra}
    if "controllers" not in extra:
        src["controller"] = "C6"
    with pytest.raises(sweep.SweepConfigError, match=None) as e:
        sweep.parse_config(src)
    assert needle in str(e.value)
    lines = [f"{k} = {json.dumps(v)}" for k, v in src.items() if k not in ("grid", "refine")]
    toml = "\n".join(lines) + "\n[grid]\n"
    toml += "\n".join(f'"{k}" = {_inline(v)}' for k, v in grid.items()) + "\n"
    if "refine" in extra:
        toml += "[refine]\n" + "\n".join(f"{k} = {v}" for k, v in extra["refine"].items())
    f = tmp_path / "bad.toml"
    f.write_text(toml + "\n")
    assert cli.main(["sweep", str(f), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("rfpt: error: ") and needle in err and "\n" not in err
    assert not (tmp_path / "o").exists()


def _inline(spec: dict) -> str:
    parts = [f"{k} = {json.dumps(v)}" for k, v in spec.items()]
    return "{ " + ", ".join(parts) + " }"


def test_mismatch_needs_an_approximate_model(tmp_path, capsys):
    params = {k: v for k, v in DUFFING.params.items() if k != "model"}
    register(dataclasses.replace(DUFFING, name="duffing-no-model", params=params), replace=True)
    with pytest.raises(sweep.SweepConfigError, match="no approximate-model parameter"):
        sweep.parse_config({"experiment": "duffing-no-model", "controller": "C3",
                            "grid": {"mismatch": {"values": [0.0]}}})  # fmt: skip
    f = _write(tmp_path, """
        experiment = "duffing-no-model"
        controller = "C3"
        [grid]
        "mismatch" = { values = [0.0, 1.0] }
        """)  # fmt: skip
    assert cli.main(["sweep", str(f), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert "no approximate-model parameter" in err and "\n" not in err
    assert not (tmp_path / "o").exists()


def test_single_controller_keeps_todays_layout():
    cfg = _cfg({"rfpt.A": {"values": [1e-2]}})
    assert cfg.controllers is None and not cfg.composite and cfg.result_shape == (1,)


# ------------------------------------------------------------------------------ mismatch


def test_mismatch_pairs_per_plant():
    """Duffing: the model describes the slave (alpha2, beta2, delta2); a and omega are equal
    in both and left alone.  Chua: the model's C1, C2, L, G against the slave's (its Ss, Sb
    already are the slave's)."""
    assert model_pairs(DUFFING) == (("alpha", "alpha2"), ("beta", "beta2"), ("delta", "delta2"))
    chua = dict(model_pairs(get("ch5-chua")))
    assert chua == {"C1": "C1s", "C2": "C2s", "L": "Ls", "G": "Gs"}
    assert dict(model_pairs(get("ch7-double-pendulum"))) == {"M": "M", "m1": "m1", "m2": "m2"}
    assert dict(model_pairs(get("ch5-fhn"))) == {"a": "a2", "b": "b2", "gc": "gc"}


def test_mismatch_zero_gives_the_true_model_and_one_the_default():
    p = as_arrays(DUFFING.params)
    pairs = model_pairs(DUFFING)
    true = apply_mismatch(p, pairs, 0.0)["model"]
    for mk, pk in pairs:
        assert float(true[mk]) == DUFFING.params["plant"][pk]
    same = apply_mismatch(p, pairs, 1.0)["model"]
    for mk in DUFFING.params["model"]:
        assert float(same[mk]) == pytest.approx(DUFFING.params["model"][mk], rel=1e-15)
    twice = apply_mismatch(p, pairs, 2.0)["model"]
    assert float(twice["alpha"]) == pytest.approx(0.8 + 2 * (1.5 - 0.8), rel=1e-15)


def _run_point(exp, name, params, horizon=1.0):
    n = int(round(horizon / 1e-3))
    res = run_loop(exp, exp.controllers[name](), as_arrays(params), dt_cycle=1e-3,
                   n_cycles=n, substeps=2, window=(0.5, horizon))  # fmt: skip
    return float(np.asarray(res.metrics.rms)[0])


@pytest.fixture(scope="module")
def mismatch_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("mm")
    cfg = sweep.parse_config(
        {"experiment": "ch6-duffing", "controllers": ["C3", "C6"], "horizon": 1.0,
         "window": [0.5, 1.0], "theory": True,
         "grid": {"rfpt.A": {"values": [1e-2, 3e-2]}, "mismatch": {"values": [0.0, 1.0, 2.0]}}}
    )  # fmt: skip
    plan = sweep.run_sweep(cfg, d / "out", chunk=4)
    return cfg, xr.open_zarr(plan.store).load(), d / "out"


def test_mismatch_axis_reproduces_the_default_and_the_true_model(mismatch_run):
    _, ds, _ = mismatch_run
    assert ds.stability.dims == ("rfpt.A", "mismatch", "controller")
    for c in ("C3", "C6"):
        p = dict(DUFFING.params)
        p["rfpt"] = {**p["rfpt"], "G2": {**p["rfpt"]["G2"], "A": 1e-2}}
        default = _run_point(DUFFING, c, p)
        got = float(ds.rms_e1.sel({"rfpt.A": 1e-2, "mismatch": 1.0, "controller": c}))
        assert got == pytest.approx(default, rel=1e-9)
        true_model = {**p["model"], "alpha": 0.8, "beta": 1.5, "delta": 0.3}
        exact = _run_point(DUFFING, c, {**p, "model": true_model})
        got0 = float(ds.rms_e1.sel({"rfpt.A": 1e-2, "mismatch": 0.0, "controller": c}))
        assert got0 == pytest.approx(exact, rel=1e-9)
    # plain PD (C3) has nothing but the model: its error grows with the model error (on 1 s
    # the true model's error is still the PD's own transient, 0.169 against 0.261 and 0.455)
    c3 = ds.rms_e1.sel({"rfpt.A": 1e-2, "controller": "C3"}).values
    assert c3[0] < 0.7 * c3[1] and c3[1] < 0.7 * c3[2]


def test_rfpt_axis_leaves_a_controller_without_transform_unchanged(mismatch_run):
    _, ds, _ = mismatch_run
    c3 = ds.rms_e1.sel(controller="C3")
    np.testing.assert_array_equal(c3.isel({"rfpt.A": 0}).values, c3.isel({"rfpt.A": 1}).values)
    c6 = ds.rms_e1.sel(controller="C6")
    assert not np.array_equal(c6.isel({"rfpt.A": 0}).values, c6.isel({"rfpt.A": 1}).values)
    assert np.isnan(ds.theory_max_abs_dG.sel(controller="C3").values).all()
    assert json.loads(ds.attrs["theory"])["C3"]["band_points"] == 0


# ------------------------------------------------------------------------------ theory


def test_theory_band_is_the_linearized_derivative_along_the_run():
    """ch5-chua G2 (K = -1e4, inside the band A |K| f' < 2): f' = C2^ / C2~ exactly (the
    response is linear in the current), so the stored estimate is the max over the window of
    |1 + A B (r + K) C2^/C2~| along the saved run."""
    exp = get("ch5-chua")
    cfg = sweep.parse_config(
        {"experiment": "ch5-chua", "controller": "C2", "horizon": 0.5, "window": [0.25, 0.5],
         "theory": True, "grid": {"rfpt.A": {"values": [5e-5, 1e-4]}}}
    )  # fmt: skip
    fn = sweep.batch_function(cfg)
    metrics, finals = fn([np.array([5e-5, 1e-4])])
    fprime = exp.params["model"]["C2"] / exp.params["plant"]["C2s"]
    for i, A in enumerate((5e-5, 1e-4)):
        p = replace_leaf(as_arrays(exp.params), "rfpt.G2.A", A)
        n = int(round(0.5 / cfg.dt_cycle))
        res = run_loop(exp, exp.controllers["C2"](), p, dt_cycle=cfg.dt_cycle, n_cycles=n,
                       substeps=cfg.substeps, window=cfg.window, save=True)  # fmt: skip
        t = np.asarray(res.trajectory.t)
        r = np.asarray(res.trajectory.r)[:, 0]
        g = exp.params["rfpt"]["G2"]
        lin = np.abs(1 + A * g["B"] * (r + g["K"]) * fprime)
        expect = lin[(t >= 0.25) & (t <= 0.5)].max()
        assert float(finals["theory_max_abs_dG"][i]) == pytest.approx(expect, rel=1e-9)
        assert abs(expect - 1.0) > 0.5  # not trivially 1: 1 - A |K| f' is 0.375 and 0.25
        # near the fixed point the linearization is the measured |G'| (to the sigmoid's terms)
        assert float(finals["theory_max_abs_dG"][i]) == pytest.approx(
            float(metrics.max_abs_dG[i]), abs=1e-3
        )


def test_band_shares():
    stab = np.array(["converged", "converged", "bounded", "converged", "diverged"])
    band = np.array([True, False, True, True, False])
    s = band_shares(stab, band)
    assert s["converged_in_band"] == pytest.approx(2 / 3) and s["band_converged"] == pytest.approx(
        2 / 3
    )
    assert band_shares(stab, np.zeros(5, bool))["band_converged"] is None


# ------------------------------------------------------------------------------ refinement


def test_refinement_rule_on_a_synthetic_map():
    """A disk of class "in" on 33 x 33 refined from 5 x 5 (levels 3): every cell the boundary
    crosses is split down to the finest grid, cells inside and outside are not."""
    levels, shape = 3, (33, 33, 2)
    i, j = np.meshgrid(np.arange(33), np.arange(33), indexing="ij")
    truth = np.where((i - 16) ** 2 + (j - 16) ** 2 < 100, "in", "out")
    truth = np.stack([truth, np.full_like(truth, "out")], axis=-1)  # the second facet: uniform
    lrms = np.zeros(shape)
    known = np.zeros(shape, bool)
    known.flat[refine.base_points(shape, levels)] = True
    splits, active = [], np.ones((4, 4, 2), bool)
    for level in range(1, levels + 1):
        step = refine.level_step(levels, level)
        stab = np.where(known, truth, "?")
        split = refine.split_cells(stab, lrms, active, step, 1.0)
        splits.append(split)
        known.flat[refine.new_points(split, step, known)] = True
        active = refine.children(split)
    assert not splits[0][..., 1].any()  # the uniform facet computes its base grid only
    assert known[..., 1].sum() == 25
    src = refine.fill_source(shape, levels, splits, known)
    filled = truth.ravel()[src]
    assert refine.agreement(filled[..., 0], truth[..., 0]) > 0.97
    assert known[..., 0].mean() < 0.6
    assert (filled[known] == truth[known]).all()


SMALL_REFINED = """
experiment = "ch6-duffing"
controller = "C6"
horizon = 3.0
window = [1.5, 3.0]
[grid]
"rfpt.A" = { logspace = [-4, 0, 5] }
"rfpt.K" = { logspace = [1, 4, 3], negate = true }
[refine]
levels = 2
"""


@pytest.fixture(scope="module")
def refined_pair(tmp_path_factory):
    d = tmp_path_factory.mktemp("refined")
    cfg = sweep.load_config(_write(d, SMALL_REFINED))
    plan = sweep.run_sweep(cfg, d / "R", chunk=16)
    dense_src = textwrap.dedent(SMALL_REFINED).split("[refine]")[0]
    dense_src = dense_src.replace("[-4, 0, 5]", "[-4, 0, 17]").replace("[1, 4, 3]", "[1, 4, 9]")
    dense = sweep.run_sweep(sweep.load_config(_write(d, dense_src, "d.toml")), d / "D", chunk=64)
    return d, xr.open_zarr(plan.store).load(), xr.open_zarr(dense.store).load()


def test_refined_map_agrees_with_the_dense_one(refined_pair):
    """17 x 9 from 5 x 9... from 5 x 3 with levels = 2: the same classes as the dense sweep on
    nearly every point, from a fraction of the points (the property of the issue's 65 x 33
    acceptance check, scripts/atlas_check.py, at a size a test affords)."""
    _, ref, dense = refined_pair
    assert ref.stability.shape == dense.stability.shape == (17, 9)
    np.testing.assert_allclose(ref["rfpt.A"].values, dense["rfpt.A"].values, rtol=1e-12)
    np.testing.assert_allclose(ref["rfpt.K"].values, dense["rfpt.K"].values, rtol=1e-12)
    comp = ref.computed.values
    frac = float(ref.attrs["computed_fraction"])
    assert frac == pytest.approx(comp.mean())
    # computed points are the dense sweep's: the same class, and the same RMS to rounding
    # where the loop contracts (another batch width fuses differently; chattering and
    # false-fixed-point points amplify that rounding, see batch_function)
    np.testing.assert_array_equal(ref.stability.values[comp], dense.stability.values[comp])
    calm = (
        comp & dense.contractive.values & np.isin(dense.stability.values, ["converged", "bounded"])
    )
    assert calm.sum() >= 10
    np.testing.assert_allclose(ref.rms_e1.values[calm], dense.rms_e1.values[calm], rtol=1e-9)
    assert len(set(dense.stability.values.ravel())) >= 3
    assert refine.agreement(ref.stability.values, dense.stability.values) >= AGREE
    assert frac <= FRACTION


#: measured on this size (see the report of issue #16): the thresholds the test holds
AGREE, FRACTION = 0.95, 0.75


def test_killed_refined_sweep_resumes_to_the_identical_result(tmp_path):
    """Killed (-9) in its second level's blocks, the resumed sweep equals an undisturbed one
    run the same way (the CLI, all CPU cores as devices) to the bit."""
    cfg = _write(tmp_path, SMALL_REFINED)
    undisturbed = ["sweep", str(cfg), "--out", str(tmp_path / "U"), "--chunk", "16"]
    assert cli.main(undisturbed) == 0
    ref = xr.open_zarr(tmp_path / "U" / "results.zarr").load()
    prelude = textwrap.dedent(
        """
        import os, signal
        from rfpt_jax.sweep import run
        _n, _f = [], run.write_block
        def write_block(*a, **k):
            _n.append(1)
            if len(_n) == 4:
                os.kill(os.getpid(), signal.SIGKILL)
            return _f(*a, **k)
        run.write_block = write_block
        """
    )
    argv = ["sweep", str(cfg), "--out", str(tmp_path / "R"), "--chunk", "16"]
    code = prelude + f"\nfrom rfpt_jax import cli\nraise SystemExit(cli.main({argv!r}))\n"
    r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                       text=True, timeout=300)  # fmt: skip
    assert r.returncode == -signal.SIGKILL, r.stderr
    assert not (tmp_path / "R" / "results.zarr").exists()
    assert list((tmp_path / "R" / "parts" / "C6" / "levels").iterdir())  # killed in a level
    assert cli.main(argv) == 0
    again = xr.open_zarr(tmp_path / "R" / "results.zarr").load()
    assert again.attrs["complete"]
    for v in ("stability", "rms_e1", "computed", "max_abs_dG"):
        np.testing.assert_array_equal(again[v].values, ref[v].values)
    # a re-run of the complete sweep computes nothing and keeps the timings
    timings = again.attrs["timings"]
    assert cli.main(argv) == 0
    assert xr.open_zarr(tmp_path / "R" / "results.zarr").attrs["timings"] == timings


def test_report_of_an_atlas(mismatch_run, refined_pair):
    """stable_area.png with the converged share per controller and mismatch; the theory
    band's shares on the page; a refined sweep's page names its computed fraction."""
    _, ds, out = mismatch_run
    page = sweep_report.write_report(out).read_text()
    assert (out / "stable_area.png").stat().st_size > 10_000
    areas = sweep_report.stable_area(ds)
    for c in ("C3", "C6"):
        conv = ds.stability.sel(controller=c).values == "converged"  # (A, mismatch)
        np.testing.assert_allclose(areas[c], conv.mean(axis=0))
    assert "Theory band" in page and "Stable area against model mismatch" in page
    d, ref, _ = refined_pair
    page = sweep_report.write_report(d / "R").read_text()
    assert f"{100 * ref.attrs['computed_fraction']:.1f} % of the points computed" in page
    assert not (d / "R" / "stable_area.png").exists()


def _chunk(store: Path, var: str) -> Path:
    return next(p for p in sorted((store / var).iterdir()) if not p.name.startswith("."))


def test_report_verifies_the_assembly_and_every_part(mismatch_run, refined_pair, tmp_path, capsys):
    """Issue 25 case 8 for composite sweeps: a chunk deleted from the assembled results.zarr
    (one marker over the whole store) or from a part's or a refinement level's store is
    refused in one line, before anything is drawn."""
    import shutil

    _, _, out = mismatch_run
    d, _, _ = refined_pair
    cases = [(out, "results.zarr"), (out, "parts/C6/results.zarr"), (d / "R", "results.zarr"),
             (d / "R", "parts/C6/levels/L1/results.zarr")]  # fmt: skip
    for k, (src, rel) in enumerate(cases):
        s = tmp_path / f"s{k}"
        shutil.copytree(src, s, ignore=shutil.ignore_patterns("*.png", "index.html"))
        _chunk(s / rel, "rms_e1").unlink()
        assert cli.main(["report", str(s)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and str(s / rel) in err and "rms_e1 differs" in err, err
        assert not list(s.glob("*.png")) and not (s / "index.html").exists()


def test_report_names_the_experiments_primary_error(tmp_path):
    """The store's variables read back in alphabetical order; the report's RMS map and page
    still use the experiment's first error (ch5-chua: e_vC2, not e_iL)."""
    cfg = sweep.parse_config(
        {"experiment": "ch5-chua", "controller": "C2", "horizon": 0.5, "window": [0.25, 0.5],
         "grid": {"rfpt.A": {"values": [5e-5, 1e-4]}}}
    )  # fmt: skip
    plan = sweep.run_sweep(cfg, tmp_path / "c", chunk=2)
    page = sweep_report.write_report(plan.store.parent).read_text()
    assert "of e_vC2 &le;" in page and "e_iL &le;" not in page


def test_refined_multi_controller_sweep_on_a_dask_cluster(tmp_path):
    """Every part's blocks as Dask tasks (the worker rebuilds the part from the config, the
    controller, the ``sim.dt_cycle`` value, 2 ms and not the default 1 ms, and the level's
    points): the same classes and computed points as in-process."""
    distributed = pytest.importorskip("distributed")
    src = {"experiment": "ch6-duffing", "controllers": ["C3", "C6"], "horizon": 1.0,
           "window": [0.5, 1.0],
           "grid": {"rfpt.A": {"logspace": [-4, 0, 3]}, "rfpt.K": {"logspace": [1, 4, 2],
                    "negate": True}, "sim.dt_cycle": {"values": [2e-3]}},
           "refine": {"levels": 1}}  # fmt: skip
    local = xr.open_zarr(sweep.run_sweep(sweep.parse_config(src), tmp_path / "L", chunk=8).store)
    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        plan = sweep.run_sweep_dask(sweep.parse_config(src), tmp_path / "D", client, chunk=8)
    out = xr.open_zarr(plan.store).load()
    assert out.stability.dims == ("rfpt.A", "rfpt.K", "sim.dt_cycle", "controller")
    assert out["sim.dt_cycle"].values.tolist() == [2e-3]
    np.testing.assert_array_equal(out.stability.values, local.stability.values)
    np.testing.assert_array_equal(out.computed.values, local.computed.values)
    np.testing.assert_allclose(out.rms_e1.values, local.rms_e1.values, rtol=1e-6)
