"""examples/robot_arm.py end to end, as a user runs it: a copy outside the repository,
``rfpt run my_arm.py:EXPERIMENT``, a sweep config in another directory, the report, a tune."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "robot_arm.py"


def rfpt(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    script = shutil.which("rfpt", path=os.path.dirname(sys.executable))
    cmd = [script] if script else [sys.executable, "-m", "rfpt_jax.cli"]
    env = {**os.environ, "JAX_PLATFORMS": "cpu"}
    env.pop("PYTHONPATH", None)
    return subprocess.run(
        [*cmd, *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=600
    )


@pytest.fixture(scope="module")
def user(tmp_path_factory):
    """A user's directory outside the repository with a copy of the example."""
    home = tmp_path_factory.mktemp("user")
    assert ROOT not in home.parents
    (home / "arm").mkdir()
    shutil.copy(EXAMPLE, home / "arm" / "my_arm.py")
    (home / "work").mkdir()
    return home


@pytest.fixture(scope="module")
def arm_run(user):
    proc = rfpt("run", "../arm/my_arm.py:EXPERIMENT", "--out", "run", cwd=user / "work")
    assert proc.returncode == 0, proc.stderr
    return json.loads((user / "work" / "run" / "summary.json").read_text()), proc.stdout


def test_rfpt_beats_pd_by_more_than_100x(arm_run):
    summary, table = arm_run
    assert summary["experiment"] == "robot-arm" and summary["window"] == [3.0, 6.0]
    pd, rf = summary["controllers"]["PD"], summary["controllers"]["RFPT"]
    assert pd["rms_e"] / rf["rms_e"] > 100.0  # measured: 5.723e-02 / 1.541e-05 = 3.7e3
    assert pd["rms_e"] == pytest.approx(5.723e-2, rel=1e-3)
    assert rf["stability"] == "converged" and pd["stability"] == "bounded"
    assert "RFPT" in table and "converged" in table


def test_a_too_large_A_is_reported_as_false_fixed_point(user):
    argv = ["run", "../arm/my_arm.py:EXPERIMENT", "--out", "ffp", "--controllers", "RFPT"]
    proc = rfpt(*argv, "--set", "rfpt.G2.A=1e-3", cwd=user / "work")
    assert proc.returncode == 0, proc.stderr
    m = json.loads((user / "work" / "ffp" / "summary.json").read_text())["controllers"]["RFPT"]
    assert m["stability"] == "false_fixed_point" and not m["diverged"]
    assert m["rms_e"] > 1e3  # stuck at r = -K: the arm spins away (4.2e4 rad)
    assert "false_fixed_point" in proc.stdout


@pytest.fixture(scope="module")
def arm_sweep(user):
    """The example's sweep config kept next to the arm (the reference is relative to it),
    run from another directory."""
    shutil.copy(ROOT / "examples" / "robot_arm-sweep.toml", user / "arm" / "sweep.toml")
    proc = rfpt("sweep", "../arm/sweep.toml", "--out", "sweep", "--chunk", "32", cwd=user / "work")
    assert proc.returncode == 0, proc.stderr
    return xr.open_zarr(user / "work" / "sweep" / "results.zarr").load(), proc.stdout


def test_sweep_point_equals_the_run(arm_run, arm_sweep):
    ds, out = arm_sweep
    assert ds.attrs["experiment"] == "robot-arm" and ds.attrs["complete"]
    assert ds.attrs["reference"].endswith("/arm/my_arm.py:EXPERIMENT")  # absolute, for workers
    assert ds.stability.shape == (9, 3) and "classes:" in out
    point = ds.sel({"rfpt.A": 1e-4, "rfpt.K": -1e4}, method="nearest")
    assert float(point["rfpt.A"]) == pytest.approx(1e-4, rel=1e-12)
    run = arm_run[0]["controllers"]["RFPT"]["rms_e"]
    assert float(point.rms_e) == pytest.approx(run, rel=1e-9)
    assert str(point.stability.values) == "converged"
    # too large an A leaves the solution: the false fixed point or divergence, never converged
    big = ds.sel({"rfpt.A": 1e-2})
    assert set(big.stability.values.tolist()) <= {"false_fixed_point", "diverged"}


def test_report_of_the_sweep(user, arm_sweep):
    proc = rfpt("report", "sweep", cwd=user / "work")
    assert proc.returncode == 0, proc.stderr
    for name in ("stability.png", "log10_rms.png", "index.html"):
        assert (user / "work" / "sweep" / name).stat().st_size > 1000


def test_dask_workers_receive_the_reference(user, arm_sweep):
    pytest.importorskip("distributed")
    argv = ["sweep", "../arm/sweep.toml", "--out", "sweep-dask", "--chunk", "9"]
    proc = rfpt(*argv, "--dask-workers", "2", cwd=user / "work")
    assert proc.returncode == 0, proc.stderr
    ds = xr.open_zarr(user / "work" / "sweep-dask" / "results.zarr").load()
    np.testing.assert_allclose(ds.rms_e.values, arm_sweep[0].rms_e.values, rtol=1e-12)
    assert (ds.stability.values == arm_sweep[0].stability.values).all()


def test_tune_then_run_the_tuned_controller(user):
    text = (ROOT / "examples" / "robot_arm-tune.toml").read_text()
    short = text.replace(
        'controller = "RFPT"', 'controller = "RFPT"\nhorizon = 2.0\nwindow = [1.0, 2.0]'
    )
    (user / "arm" / "tune.toml").write_text(short)
    proc = rfpt("tune", "../arm/tune.toml", "--out", "tune", "--steps", "3", cwd=user / "work")
    assert proc.returncode == 0, proc.stderr
    tuned = json.loads((user / "work" / "tune" / "tuned.json").read_text())
    assert tuned["experiment"] == "robot-arm"
    assert tuned["objective_final"] <= tuned["objective_initial"]
    elsewhere = user / "elsewhere"
    elsewhere.mkdir()
    proc = rfpt("run", "../work/tune/run.toml", "--out", "tuned", cwd=elsewhere)
    assert proc.returncode == 0, proc.stderr
    assert json.loads((elsewhere / "tuned" / "summary.json").read_text())["controllers"]["RFPT"]
