"""``sim.dt_cycle`` and ``sim.substeps`` as sweep axes (issue #27 item 4): each value runs as
a part of its own over the same horizon in seconds; every stored point reruns through
``rfpt run --set sim.dt_cycle=...`` with the same class and RMS, and every bad value is one
line with exit 2."""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from rfpt_jax import cli, sweep
from rfpt_jax.experiments import get
from rfpt_jax.experiments.runner import run_experiment
from rfpt_jax.sweep.report import write_report

EXP = get("ch6-duffing")

# C6 on 5 s (window [2, 5] s) at the thesis's K = -100: A = 1e-2 is the thesis point; the RMS
# of e1 grows about linearly with the cycle (docs/sweeps.md), so each dt_cycle stores its own.
BASE = """
experiment = "ch6-duffing"
controller = "C6"
horizon = 5.0
window = [2.0, 5.0]
[grid]
"rfpt.A" = { values = [3e-3, 1e-2] }
"sim.dt_cycle" = { values = [1e-3, 5e-3] }
"""


def _write(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


@pytest.fixture(scope="module")
def dt_sweep(tmp_path_factory):
    d = tmp_path_factory.mktemp("dt")
    cfg = sweep.load_config(_write(d, BASE))
    plan = sweep.run_sweep(cfg, d / "out", chunk=64)
    return cfg, plan, xr.open_zarr(plan.store).load()


def test_each_point_reruns_with_set_sim_dt_cycle(dt_sweep):
    """At every (A, dt_cycle) the stored class and RMS are those of ``rfpt run --set
    sim.dt_cycle=...`` to 1e-9; the cycle changes the result (a sweep that ignored the axis
    would store one column twice)."""
    _, _, ds = dt_sweep
    assert ds.stability.dims == ("rfpt.A", "sim.dt_cycle")
    for i, a in enumerate(ds["rfpt.A"].values):
        for k, dt in enumerate(ds["sim.dt_cycle"].values):
            sets = [f"rfpt.G2.A={float(a)!r}", f"sim.dt_cycle={float(dt)!r}", "sim.horizon=5.0",
                    "sim.window_start=2.0"]  # fmt: skip
            m = run_experiment(
                "ch6-duffing", sets=sets, controllers="C6", trajectories=False, log=None
            )["controllers"]["C6"]
            assert m["stability"] == ds.stability.values[i, k], (a, dt)
            for e in EXP.error_names:
                stored = float(ds[f"rms_{e}"].values[i, k])
                assert abs(m[f"rms_{e}"] - stored) <= 1e-9 * max(1.0, abs(stored)), (a, dt, e)
    rms = ds["rms_e1"].values
    assert not np.allclose(rms[:, 0], rms[:, 1], rtol=1e-3)


def test_the_axis_is_a_coordinate_in_seconds_and_each_part_records_its_cycle(dt_sweep):
    cfg, plan, ds = dt_sweep
    coord = ds["sim.dt_cycle"]
    np.testing.assert_array_equal(coord.values, [1e-3, 5e-3])
    assert coord.attrs == {"path": "sim.dt_cycle", "units": "s"}
    assert ds.attrs["dt_cycle"] == [1e-3, 5e-3] and ds.attrs["complete"]
    assert cfg.identity["settings"]["dt_cycle"] == [1e-3, 5e-3]
    parts = sorted(p.name for p in (plan.out / "parts").iterdir())
    assert parts == ["C6,sim.dt_cycle=0.001", "C6,sim.dt_cycle=0.005"]
    digests = set()
    for name, dt in zip(parts, (1e-3, 5e-3), strict=True):
        meta = json.loads((plan.out / "parts" / name / "sweep.json").read_text())
        assert meta["identity"]["settings"]["dt_cycle"] == dt
        digests.add(meta["digest"])
        part = xr.open_zarr(plan.out / "parts" / name / "results.zarr")
        assert part.attrs["dt_cycle"] == dt and "sim.dt_cycle" not in part.dims
    assert len(digests) == 2  # each part is its own computation
    timings = json.loads(ds.attrs["timings"])["parts"]
    for name, n_cycles in zip(parts, (5000, 1000), strict=True):
        (level,) = timings[name]["levels"]
        cps = level["trajectory_cycles_per_s"]
        assert cps == pytest.approx(level["points_computed"] * n_cycles / level["run_s"])


def test_resume_verify_and_report(dt_sweep, tmp_path, capsys):
    cfg, plan, ds = dt_sweep
    again = sweep.run_sweep(cfg, plan.out, chunk=64)  # everything verified, nothing computed
    xr.testing.assert_identical(xr.open_zarr(again.store).load(), ds)
    page = write_report(plan.out).read_text()
    assert "Stable area against sim.dt_cycle" in page and "swept: 0.001, 0.005" in page
    assert (plan.out / "stable_area_dt_cycle.png").exists()
    # another list of cycles is another sweep: refused, naming the setting
    other = _write(tmp_path, BASE.replace("5e-3]", "2e-3]"))
    assert cli.main(["sweep", str(other), "--out", str(plan.out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "setting dt_cycle" in err, err


def test_substeps_axis_with_several_controllers(tmp_path):
    """``sim.substeps`` beside ``controllers`` and an ``rfpt.*`` axis: dimensions in the
    config's order, controller last, each point the run path's."""
    src = BASE.replace('controller = "C6"', 'controllers = ["C3", "C6"]').replace(
        '"sim.dt_cycle" = { values = [1e-3, 5e-3] }', '"sim.substeps" = { values = [1, 3] }'
    )
    src = src.replace("horizon = 5.0\nwindow = [2.0, 5.0]", "horizon = 2.0\nwindow = [1.0, 2.0]")
    plan = sweep.run_sweep(sweep.load_config(_write(tmp_path, src)), tmp_path / "o", chunk=64)
    ds = xr.open_zarr(plan.store).load()
    assert ds.stability.dims == ("rfpt.A", "sim.substeps", "controller")
    assert ds["sim.substeps"].values.tolist() == [1, 3]
    assert ds["sim.substeps"].attrs["units"] == "1"
    sets = ["sim.substeps=3", "sim.horizon=2.0", "sim.window_start=1.0"]
    m = run_experiment("ch6-duffing", sets=sets, controllers="C3", trajectories=False, log=None)
    for a in (3e-3, 1e-2):  # C3 has no transform: the A axis leaves it unchanged
        point = ds.sel({"rfpt.A": a, "controller": "C3", "sim.substeps": 3})
        assert str(point.stability.values) == m["controllers"]["C3"]["stability"]
        stored = float(point.rms_e1.values)
        assert abs(m["controllers"]["C3"]["rms_e1"] - stored) <= 1e-9 * max(1.0, stored)
    c6 = ds.rms_e1.sel({"rfpt.A": 1e-2, "controller": "C6"}).values
    assert c6[0] != c6[1]  # the substeps change the integration


BAD = [
    ('"sim.dt_cycle" = { values = [1e-3, 0.0] }', "dt_cycle must be positive"),
    ('"sim.dt_cycle" = { values = [-1e-3] }', "dt_cycle must be positive"),
    ('"sim.dt_cycle" = { values = [nan] }', "not finite"),
    ('"sim.dt_cycle" = { values = [3e-3] }', "not a whole number of cycles"),
    ('"sim.dt_cycle" = { values = [1e-3, 1e-3] }', "names a value twice"),
    ('"sim.dt_cycle" = { values = [5.0] }', "holds no cycle"),
    ('"sim.dt_cycle" = { logspace = [-3, -2, 3], negate = true }', "negate does not apply"),
    ('"sim.substeps" = { values = [1.5] }', "positive integers"),
    ('"sim.substeps" = { values = [0] }', "positive integers"),
    ('"sim.horizon" = { values = [1.0] }', "sim.horizon"),
]


@pytest.mark.parametrize("axis,needle", BAD)
def test_bad_axis_values_are_one_line_exit_2(tmp_path, capsys, axis, needle):
    text = BASE.replace('"sim.dt_cycle" = { values = [1e-3, 5e-3] }', axis)
    cfg = _write(tmp_path, text)
    out = tmp_path / "never"
    assert cli.main(["sweep", str(cfg), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("rfpt: error: ") and needle in err, err
    assert not out.exists()


HEAD = BASE.partition("[grid]")[0]
GRID = (
    '[grid]\n"sim.dt_cycle" = { values = [1e-3, 5e-3] }\n"rfpt.A" = { linspace = [0.01, 0.5, 2] }\n'
)


@pytest.mark.parametrize(
    "head,tail,needle",
    [
        ("dt_cycle = 2e-3\n", "", "the config sets dt_cycle too"),
        ("", "[refine]\nlevels = 1\n", "cannot be refined"),
    ],
)
def test_setting_axis_conflicts_are_one_line_exit_2(tmp_path, capsys, head, tail, needle):
    cfg = _write(tmp_path, HEAD + head + GRID + tail)
    assert cli.main(["sweep", str(cfg), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and needle in err, err


def test_a_setting_axis_alone_is_one_line_exit_2(tmp_path, capsys):
    cfg = _write(tmp_path, HEAD + '[grid]\n"sim.dt_cycle" = { values = [1e-3, 5e-3] }\n')
    assert cli.main(["sweep", str(cfg), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "needs a parameter axis beside it" in err, err


UNC = """
[uncertainty]
samples = 4
seed = 3
keep_samples = true
"plant.alpha2" = { relative = 0.3 }
"""


def test_dt_cycle_axis_under_uncertainty_equals_a_sweep_at_that_cycle(tmp_path):
    """``[uncertainty]`` beside a dt_cycle axis: each cycle's part is reduced on its own, and
    its slice of the result equals the ``[uncertainty]`` sweep run at that cycle, bit for bit
    (the same draws at every part)."""
    head = HEAD.replace("horizon = 5.0\nwindow = [2.0, 5.0]", "horizon = 1.0\nwindow = [0.5, 1.0]")
    axes = '[grid]\n"rfpt.A" = { values = [3e-3, 1e-2] }\n'
    both = sweep.load_config(_write(tmp_path, head + axes + '"sim.dt_cycle" = { values = '
                                    "[1e-3, 2e-3] }\n" + UNC, "both.toml"))  # fmt: skip
    one = sweep.load_config(_write(tmp_path, head + "dt_cycle = 2e-3\n" + axes + UNC, "one.toml"))
    a = xr.open_zarr(sweep.run_sweep(both, tmp_path / "both", chunk=64).store).load()
    b = xr.open_zarr(sweep.run_sweep(one, tmp_path / "one", chunk=64).result).load()
    assert a.p_converged.dims == ("rfpt.A", "sim.dt_cycle")
    assert a.stability.dims == ("rfpt.A", "sim.dt_cycle", "sample")
    at = a.sel({"sim.dt_cycle": 2e-3})
    for v in ("p_converged", "p_converged_lo", "p_bounded", "rms_e1_q50", "rms_e1", "stability"):
        np.testing.assert_array_equal(at[v].values, b[v].values)
    np.testing.assert_array_equal(a["plant.alpha2"].values, b["plant.alpha2"].values)
    write_report(tmp_path / "both")  # verifies every part and the reduced assembly
