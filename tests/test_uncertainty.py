"""Sweeps under parameter uncertainty (issue #27): draws, stored samples rerun through
``rfpt run --set``, probabilities against a fine sweep, the Wilson interval against SciPy,
and every config mistake as one line with exit 2."""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from scipy.stats import binomtest

from rfpt_jax import cli, sweep
from rfpt_jax.experiments import get
from rfpt_jax.experiments.runner import run_experiment
from rfpt_jax.params import get_path
from rfpt_jax.stability import CLASSES
from rfpt_jax.sweep.uncertainty import SAMPLE, sample_sets, wilson

EXP = get("ch6-duffing")

# A x K of C6 on 5 s under +-30 % on the slave's alpha2, beta2, delta2; window [2, 5] s.
# A = 2.5e-2 lies at the edge of contraction (|G'| near 1 for some sampled slaves).
BASE = """
experiment = "ch6-duffing"
controller = "C6"
horizon = 5.0
window = [2.0, 5.0]
[grid]
"rfpt.A" = { values = [1e-2, 2.5e-2] }
"rfpt.K" = { values = [-100.0, -60.0] }
"""
UNC = """
[uncertainty]
samples = 8
seed = 7
keep_samples = true
"plant.alpha2" = { relative = 0.3 }
"plant.beta2" = { relative = 0.3 }
"plant.delta2" = { relative = 0.3 }
"""


def _write(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


@pytest.fixture(scope="module")
def duffing(tmp_path_factory):
    d = tmp_path_factory.mktemp("unc")
    cfg = sweep.load_config(_write(d, BASE + UNC))
    plan = sweep.run_sweep(cfg, d / "out", chunk=64)
    return cfg, plan, xr.open_zarr(plan.result).load()


def test_draws_are_stored_and_common_to_every_point(duffing):
    cfg, plan, ds = duffing
    unc = cfg.uncertainty
    assert ds.sizes[SAMPLE] == 8 and ds.attrs["complete"] and ds.attrs["samples"] == 8
    for j, path in enumerate(("plant.alpha2", "plant.beta2", "plant.delta2")):
        v = ds.coords[path].values
        nominal = get_path(EXP.params, path)
        np.testing.assert_array_equal(v, unc.draws[:, j])
        lo, hi = sorted((0.7 * nominal, 1.3 * nominal))
        assert np.all((v >= lo) & (v <= hi)) and np.unique(v).size == 8
    # the same seed draws the same plants; another seed other plants
    again = sweep.load_config(_write(plan.out.parent, BASE + UNC, "again.toml"))
    np.testing.assert_array_equal(again.uncertainty.draws, unc.draws)
    other = sweep.load_config(_write(plan.out.parent, BASE + UNC.replace("7", "8"), "o.toml"))
    assert not np.array_equal(other.uncertainty.draws, unc.draws)
    assert other.digest() != cfg.digest()  # the section is part of the sweep's identity


def test_probabilities_and_intervals_are_the_sample_counts(duffing):
    _, _, ds = duffing
    cls = ds["stability"].values  # kept samples: (A, K, sample)
    for c in CLASSES:
        k = (cls == c).sum(axis=-1)
        np.testing.assert_array_equal(ds[f"p_{c}"].values, k / 8)
        lo, hi = wilson(k, 8)
        np.testing.assert_array_equal(ds[f"p_{c}_lo"].values, lo)
        np.testing.assert_array_equal(ds[f"p_{c}_hi"].values, hi)
    total = sum(ds[f"p_{c}"].values for c in CLASSES)
    np.testing.assert_allclose(total, 1.0, rtol=0, atol=1e-15)
    assert 0 < ds["p_converged"].values.sum() < ds["p_converged"].size  # classes vary
    for e in EXP.error_names:
        rms = np.where(cls == "diverged", np.nan, ds[f"rms_{e}"].values)
        for q, name in ((0.05, "q05"), (0.5, "q50"), (0.95, "q95")):
            np.testing.assert_array_equal(
                ds[f"rms_{e}_{name}"].values, np.nanquantile(rms, q, axis=-1)
            )


def test_each_stored_sample_reruns_with_set(duffing):
    """Three samples at one grid point, rerun through the run path with the stored draws
    (and the grid point's coordinates) as ``--set``: the same class and RMS to 1e-9."""
    _, _, ds = duffing
    i, k = 0, 0  # A = 1e-2, K = -100: the thesis point (chattering ones are rounding-decided)
    point = {
        ds.coords[d].attrs["path"]: float(ds.coords[d].values[n])
        for d, n in (("rfpt.A", i), ("rfpt.K", k))
    }
    for j in (0, 3, 6):
        sets = [f"{p}={v!r}" for p, v in point.items()] + sample_sets(ds, j)
        sets += ["sim.horizon=5.0", "sim.window_start=2.0"]
        summary = run_experiment(
            "ch6-duffing", sets=sets, controllers="C6", trajectories=False, log=None
        )
        m = summary["controllers"]["C6"]
        assert m["stability"] == ds["stability"].values[i, k, j]
        for e in EXP.error_names:
            stored = float(ds[f"rms_{e}"].values[i, k, j])
            assert abs(m[f"rms_{e}"] - stored) <= 1e-9 * max(1.0, abs(stored))


def test_wilson_equals_scipy():
    n = 37
    k = np.arange(n + 1)
    lo, hi = wilson(k, n)
    for kk in k:
        ci = binomtest(int(kk), n).proportion_ci(confidence_level=0.95, method="wilson")
        assert abs(lo[kk] - ci.low) < 1e-12 and abs(hi[kk] - ci.high) < 1e-12
    lo1, hi1 = wilson(np.array([0, 1]), 1)
    ci = binomtest(0, 1).proportion_ci(method="wilson")
    assert abs(lo1[0] - ci.low) < 1e-12 and abs(hi1[0] - ci.high) < 1e-12


BAD = [
    ('samples = 0\n"plant.alpha2" = { relative = 0.3 }', "uncertainty.samples"),
    ('samples = -3\n"plant.alpha2" = { relative = 0.3 }', "uncertainty.samples"),
    ('samples = 2.5\n"plant.alpha2" = { relative = 0.3 }', "uncertainty.samples"),
    ('"plant.alpha2" = { relative = 0.3 }', "uncertainty.samples"),
    ('samples = 4\n"plant.nope" = { relative = 0.3 }', "nope"),
    ('samples = 4\n"plant.alpha2" = { gamma = [1, 2] }', "gamma: unknown key"),
    ('samples = 4\n"plant.alpha2" = { }', "exactly one of"),
    ('samples = 4\n"plant.alpha2" = { normal = [1, 0.1], uniform = [0, 1] }', "exactly one"),
    ('samples = 4\n"plant.alpha2" = { normal = [1.0, -0.1] }', "spread must be >= 0"),
    ('samples = 4\n"plant.alpha2" = { lognormal = [0.0, -1] }', "spread must be >= 0"),
    ('samples = 4\n"plant.alpha2" = { uniform = [2.0, 1.0] }', "lo < hi"),
    ('samples = 4\n"plant.alpha2" = { uniform = [1.0, 1.0] }', "lo < hi"),
    ('samples = 4\n"plant.alpha2" = { uniform = [nan, 1.0] }', "plant.alpha2"),
    ('samples = 4\n"plant.alpha2" = { normal = [1.0, inf] }', "plant.alpha2"),
    ('samples = 4\n"plant.alpha2" = { relative = -0.3 }', "must be positive"),
    ('samples = 4\n"plant.alpha2" = { relative = nan }', "relative"),
    ('samples = 4\n"plant.alpha2" = { normal = [1, 1], truncate = [3, 2] }', "truncate"),
    ('samples = 4\n"plant.alpha2" = { normal = [0, 1e-3], truncate = [5, 6] }', "too little"),
    ('samples = 4\n"plant.alpha2" = { uniform = [0, 1] }\nseed = -1', "uncertainty.seed"),
    ('samples = 4\nkeep_samples = 1\n"plant.alpha2" = { relative = 0.3 }', "keep_samples"),
    ("samples = 4", "names no parameter"),
    ('samples = 4\n"rfpt.A" = { relative = 0.3 }', "[grid] axis too"),
    ('samples = 4\n"mismatch" = { relative = 0.3 }', "not a parameter path"),
    ('samples = 4\n"plant" = { relative = 0.3 }', "plant"),
]


@pytest.mark.parametrize("body,needle", BAD)
def test_config_mistakes_are_one_line_exit_2(tmp_path, capsys, body, needle):
    cfg = _write(tmp_path, BASE + "[uncertainty]\n" + body + "\n")
    out = tmp_path / "never"
    assert cli.main(["sweep", str(cfg), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("rfpt: error: ") and needle in err, err
    assert not out.exists()


def test_uncertainty_section_not_a_table(tmp_path, capsys):
    cfg = _write(tmp_path, BASE.replace("[grid]", "uncertainty = 3\n[grid]"))
    assert cli.main(["sweep", str(cfg), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "uncertainty: expected an [uncertainty] table" in err


def test_a_controllers_own_transform_is_not_sampled_with_several(tmp_path, capsys):
    """With ``controllers = [...]`` every controller sees the same draws of the same paths, so
    ``rfpt.A`` (each controller's own transform) is refused in one line."""
    text = BASE.replace('controller = "C6"', 'controllers = ["C5", "C6"]')
    text = text.replace('"rfpt.A" = { values = [1e-2, 2.5e-2] }\n', "")
    cfg = _write(tmp_path, text + UNC + '"rfpt.A" = { relative = 0.1 }\n')
    assert cli.main(["sweep", str(cfg), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "each controller's own transform" in err, err


# One uniform parameter: at the thesis point the RMS of e1 falls monotonically with the
# slave's alpha2 (1.5e-4 at 0.2, 1.2e-4 at 1.8), so tolerance = 1.3e-4 converges on part of
# the range only.
ONE = """
experiment = "ch6-duffing"
controller = "C6"
horizon = 5.0
window = [2.0, 5.0]
tolerance = 1.3e-4
[grid]
"rfpt.A" = { values = [1e-2] }
"rfpt.K" = { values = [-100.0] }
"""


def test_probability_against_a_fine_sweep(tmp_path):
    """``p_converged`` of 48 uniform draws of alpha2 in [0.2, 1.8] against the converged
    fraction of a fine 1-D sweep over the same range: within the Wilson interval; and every
    sample whose draw lies between two fine points of one class has that class."""
    unc = "[uncertainty]\nsamples = 48\nseed = 11\nkeep_samples = true\n"
    unc += '"plant.alpha2" = { uniform = [0.2, 1.8] }\n'
    cfg = sweep.load_config(_write(tmp_path, ONE + unc, "u.toml"))
    ds = xr.open_zarr(sweep.run_sweep(cfg, tmp_path / "u", chunk=64).result).load()
    fine_text = ONE + '"plant.alpha2" = { linspace = [0.2, 1.8, 161] }\n'
    fine_plan = sweep.run_sweep(sweep.load_config(_write(tmp_path, fine_text)), tmp_path / "f")
    fine = xr.open_zarr(fine_plan.store).load()
    grid = fine["plant.alpha2"].values
    fcls = fine["stability"].values[0, 0]
    conv = fcls == "converged"
    assert 0.2 < conv.mean() < 0.8  # the range straddles the tolerance
    # the uniform measure of the converged set, by the trapezoid rule on the fine grid
    fraction = np.trapezoid(conv.astype(float), grid) / (grid[-1] - grid[0])
    p = float(ds["p_converged"].values[0, 0])
    lo, hi = float(ds["p_converged_lo"].values[0, 0]), float(ds["p_converged_hi"].values[0, 0])
    assert lo <= fraction <= hi and lo < p < hi
    draws = ds.coords["plant.alpha2"].values
    scls = ds["stability"].values[0, 0]
    idx = np.searchsorted(grid, draws)
    sure = (
        (idx > 0)
        & (idx < grid.size)
        & (fcls[np.clip(idx - 1, 0, None)] == fcls[np.clip(idx, None, grid.size - 1)])
    )
    assert sure.sum() >= 40
    np.testing.assert_array_equal(scls[sure], fcls[idx[sure]])
    # the probability is the share of the draws the fine sweep classes converged
    expected = np.mean(np.interp(draws, grid, conv.astype(float)) > 0.5)
    assert abs(p - expected) <= (~sure).sum() / draws.size


def test_resume_recomputes_nothing_and_report(duffing, capsys):
    """A second run over the same DIR computes nothing and writes the same result; the report
    draws p_converged and the robust area."""
    from rfpt_jax.sweep import report as sweep_report

    cfg, plan, ds = duffing
    before = ds.copy(deep=True)
    again = sweep.run_sweep(cfg, plan.out, chunk=64)
    assert list(again.pending()) == []
    after = xr.open_zarr(again.result).load()
    for v in before.data_vars:
        np.testing.assert_array_equal(after[v].values, before[v].values)
    index = sweep_report.write_report(plan.out)
    text = index.read_text()
    assert "probability of convergence" in text and "plant.delta2" in text
    for name in ("p_converged.png", "robust_area.png"):
        assert (plan.out / name).read_bytes()[:4] == b"\x89PNG"
    ns, share = sweep_report.robust_area(after, 0.95)
    conv = after["stability"].values == "converged"
    assert list(ns) == [1, 2, 4, 8]
    assert share[-1] == np.mean(conv.mean(axis=-1) >= 0.95)


def test_report_verifies_the_samples_store(duffing, tmp_path, capsys):
    """Issue 25 case 8: the blocks of samples.zarr are verified against their markers; a
    deleted RMS chunk is one line, exit 2, nothing drawn."""
    import shutil

    from rfpt_jax import cli

    _, plan, _ = duffing
    s = tmp_path / "s"
    shutil.copytree(plan.out, s, ignore=shutil.ignore_patterns("*.png", "index.html"))
    next(p for p in (s / "samples.zarr" / "rms_e1").iterdir() if p.name[0] != ".").unlink()
    assert cli.main(["report", str(s)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "samples.zarr" in err and "rms_e1 differs" in err, err
    assert not list(s.glob("*.png")) and not (s / "index.html").exists()


def test_mismatch_moves_the_model_relative_to_each_sampled_plant(tmp_path):
    """``mismatch = 0`` is the true model of each sampled slave: a sweep point equals a run
    whose plant and model are both set to the sample's draws."""
    text = BASE.replace(
        '"rfpt.K" = { values = [-100.0, -60.0] }', '"mismatch" = { values = [0.0] }'
    )
    text = text.replace("horizon = 5.0", "horizon = 2.0").replace("[2.0, 5.0]", "[1.0, 2.0]")
    cfg = sweep.load_config(_write(tmp_path, text + UNC.replace("samples = 8", "samples = 2")))
    assert [a.name for a in cfg.axes] == ["rfpt.A", "mismatch", SAMPLE]
    assert dict(cfg.mismatch_pairs) == {"alpha": "alpha2", "beta": "beta2", "delta": "delta2"}
    ds = xr.open_zarr(sweep.run_sweep(cfg, tmp_path / "o", chunk=8).result).load()
    j = 1
    sets = sample_sets(ds, j)
    sets += [s.replace("plant.", "model.").replace("2=", "=") for s in sets]
    sets += ["rfpt.G2.A=0.01", "sim.horizon=2.0", "sim.window_start=1.0"]
    m = run_experiment("ch6-duffing", sets=sets, controllers="C6", trajectories=False, log=None)
    stored = float(ds["rms_e1"].values[0, 0, j])
    assert abs(m["controllers"]["C6"]["rms_e1"] - stored) <= 1e-9 * max(1.0, stored)
    nominal = run_experiment(
        "ch6-duffing", sets=sets[:3] + sets[6:], controllers="C6", trajectories=False, log=None
    )  # the experiment's model instead: another RMS
    assert abs(nominal["controllers"]["C6"]["rms_e1"] - stored) > 1e-6 * stored


def test_shipped_config_parses():
    path = Path(__file__).resolve().parents[1] / "sweeps" / "ch6-duffing-uncertainty.toml"
    cfg = sweep.load_config(path)
    assert cfg.shape == (13, 4, 64) and cfg.uncertainty.keep_samples
    assert cfg.uncertainty.paths == ("plant.alpha2", "plant.beta2", "plant.delta2")
