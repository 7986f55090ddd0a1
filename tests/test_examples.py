"""examples/robot_arm.py end to end, as a user runs it: a copy outside the repository,
``rfpt run my_arm.py:EXPERIMENT``, a sweep config in another directory, the report, a tune."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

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
