"""examples/robot_arm.py end to end, as a user runs it: a copy outside the repository,
``rfpt run my_arm.py:EXPERIMENT``, a sweep config in another directory, the report, a tune.

The first run of each example is the installed ``rfpt`` console script in a fresh process (the
user's command, exit code and all); the later commands call the same entry point,
:func:`rfpt_jax.cli.main`, in this process from the user's directory (:func:`rfpt_here`), so
that each does not import JAX and compile its loops again.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from scipy.integrate import solve_ivp

from rfpt_jax import cli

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


def rfpt_here(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    """``rfpt ARGS`` run from ``cwd`` in this process: :func:`rfpt_jax.cli.main` with its exit
    code and what it printed to stdout and stderr, as :func:`rfpt` returns them."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.chdir(cwd), contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = cli.main(list(args))
    return subprocess.CompletedProcess(["rfpt", *args], code, out.getvalue(), err.getvalue())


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
    assert not rf["diverged"] and pd["stability"] == "bounded"
    assert "RFPT" in table and "converged" in table


def test_a_too_large_A_is_reported_as_false_fixed_point(user):
    argv = ["run", "../arm/my_arm.py:EXPERIMENT", "--out", "ffp", "--controllers", "RFPT"]
    proc = rfpt_here(*argv, "--set", "rfpt.G2.A=1e-3", cwd=user / "work")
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
    proc = rfpt_here(
        "sweep", "../arm/sweep.toml", "--out", "sweep", "--chunk", "32", cwd=user / "work"
    )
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
    proc = rfpt_here("report", "sweep", cwd=user / "work")
    assert proc.returncode == 0, proc.stderr
    for name in ("stability.png", "log10_rms.png", "index.html"):
        assert (user / "work" / "sweep" / name).stat().st_size > 1000


def test_dask_workers_receive_the_reference(user, arm_sweep):
    pytest.importorskip("distributed")
    argv = ["sweep", "../arm/sweep.toml", "--out", "sweep-dask", "--chunk", "9"]
    proc = rfpt_here(*argv, "--dask-workers", "2", cwd=user / "work")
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
    proc = rfpt_here("tune", "../arm/tune.toml", "--out", "tune", "--steps", "3", cwd=user / "work")
    assert proc.returncode == 0, proc.stderr
    tuned = json.loads((user / "work" / "tune" / "tuned.json").read_text())
    assert tuned["experiment"] == "robot-arm"
    assert tuned["objective_final"] <= tuned["objective_initial"]
    elsewhere = user / "elsewhere"
    elsewhere.mkdir()
    proc = rfpt_here("run", "../work/tune/run.toml", "--out", "tuned", cwd=elsewhere)
    assert proc.returncode == 0, proc.stderr
    assert json.loads((elsewhere / "tuned" / "summary.json").read_text())["controllers"]["RFPT"]


# ------------------------------------------------------------------ the MIMO example

TWO_LINK = ROOT / "examples" / "two_link_arm.py"
#: a short run of the two-link arm for the tests (the example's own is 6 s, window [3, 6] s)
SHORT = ["--horizon", "2", "--set", "sim.window_start=1"]


def _two_link_numpy(p):
    """The two-link arm of examples/two_link_arm.py written again in plain numpy: ``M(q)``,
    the bias torques and ``q''``, for parameters ``p`` (a flat dict)."""

    def mass(q2):
        m1, m2, l1, l2 = p["m1"], p["m2"] + p["payload"], p["l1"], p["l2"]
        a = (m1 + m2) * l1**2 + m2 * l2**2 + 2.0 * m2 * l1 * l2 * np.cos(q2)
        b = m2 * l2**2 + m2 * l1 * l2 * np.cos(q2)
        return np.array([[a, b], [b, m2 * l2**2]])

    def bias(x):
        q1, q2, w1, w2 = x
        m1, m2, l1, l2, g = p["m1"], p["m2"] + p["payload"], p["l1"], p["l2"], p["g"]
        h = m2 * l1 * l2 * np.sin(q2)
        c12 = np.cos(q1 + q2)
        return np.array([
            -h * (2.0 * w1 * w2 + w2**2) + g * ((m1 + m2) * l1 * np.cos(q1) + m2 * l2 * c12)
            + p["b1"] * w1,
            h * w1**2 + g * m2 * l2 * c12 + p["b2"] * w2,
        ])  # fmt: skip

    def accel(x, u):
        return np.linalg.solve(mass(x[1]), u - bias(x))

    return mass, bias, accel


def scipy_two_link(params, rfpt: bool, horizon: float, window: tuple[float, float]):
    """RMS of ``(e1, e2)`` over ``window`` of the sampled-data loop, written plainly: each
    cycle the PD law (6.6) on both joints, the vector form of ch. 7.2 on the pair of desired
    accelerations (``G = r_d`` on the first cycle; ``h = r_obs - r_d``), the model's torques
    held over the cycle and integrated with solve_ivp (DOP853, rtol 1e-12, atol 1e-12)."""
    _, _, accel = _two_link_numpy(params["plant"])
    m_mass, m_bias, _ = _two_link_numpy(params["model"])
    lam = params["kinematic"]["Lambda"]
    A, B, K = (params["rfpt"]["G2"][k] for k in ("A", "B", "K"))
    nom = params["nominal"]
    amp, om = np.array([nom["a1"], nom["a2"]]), np.array([nom["w1"], nom["w2"]])
    dt = 1e-3
    x = np.zeros(4)
    r_obs = r_prev = None
    sum_sq, count = np.zeros(2), 0
    for n in range(int(round(horizon / dt))):
        t = 0.0 + n * dt
        q_n, q_d_n = amp * np.sin(om * t), amp * om * np.cos(om * t)
        q_dd_n = -amp * om**2 * np.sin(om * t)
        e = q_n - x[:2]
        r_d = q_dd_n + 2.0 * lam * (q_d_n - x[2:]) + lam**2 * e
        r = r_d
        if rfpt and n > 0:
            h = r_obs - r_d
            norm = np.sqrt(h @ h)
            if norm > 1e-12:
                b = B * np.tanh(A * norm)
                r = (1.0 + b) * r_prev + b * K * h / norm
            else:
                r = r_prev
        u = m_mass(x[1]) @ r + m_bias(x)
        if window[0] <= t <= window[1]:
            sum_sq, count = sum_sq + e * e, count + 1
        sol = solve_ivp(
            lambda _, y, u=u: np.concatenate([y[2:], accel(y, u)]),
            (t, t + dt), x, method="DOP853", rtol=1e-12, atol=1e-12,
        )  # fmt: skip
        x = sol.y[:, -1]
        r_obs, r_prev = accel(x, u), r
    return np.sqrt(sum_sq / count)


@pytest.fixture(scope="module")
def two_link(user):
    """The MIMO example copied into the user's directory, run there for 2 s."""
    shutil.copy(TWO_LINK, user / "arm" / "two_link_arm.py")
    proc = rfpt("run", "../arm/two_link_arm.py:EXPERIMENT", "--out", "two", *SHORT,
                cwd=user / "work")  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    return json.loads((user / "work" / "two" / "summary.json").read_text()), proc.stdout


def test_two_link_arm_agrees_with_a_scipy_loop(two_link):
    """Both controllers, every error, to 1e-8 relative in RMS over the window."""
    summary, _ = two_link
    params = summary["params"]
    assert summary["window"] == [1.0, 2.0]
    for name, rfpt_on in (("PD", False), ("RFPT", True)):
        ref = scipy_two_link(params, rfpt_on, 2.0, (1.0, 2.0))
        got = [summary["controllers"][name][f"rms_{e}"] for e in ("e1", "e2")]
        np.testing.assert_allclose(got, ref, rtol=1e-8, err_msg=name)
    pd, rf = summary["controllers"]["PD"], summary["controllers"]["RFPT"]
    for e in ("e1", "e2"):  # the vector form beats PD on both joints
        assert pd[f"rms_{e}"] / rf[f"rms_{e}"] > 10.0
    assert not rf["diverged"] and pd["stability"] == "bounded"


def test_two_link_arm_sweep_report_and_tune(user, two_link):
    """The example's sweep (a 2 x 2 corner of its grid, 1 s) and tune (2 steps, 0.5 s)
    configs from another directory; a sweep point equals the run with the same parameters."""
    sweep = (ROOT / "examples" / "two_link_arm-sweep.toml").read_text()
    assert 'experiment = "two_link_arm.py:EXPERIMENT"' in sweep
    grid = sweep.split("[grid]")[0] + "horizon = 2.0\nwindow = [1.0, 2.0]\n[grid]\n"
    grid += '"rfpt.A" = { values = [1e-4, 1e-2] }\n"rfpt.K" = { values = [-1e4, -1e3] }\n'
    (user / "arm" / "two-sweep.toml").write_text(grid)
    proc = rfpt_here("sweep", "../arm/two-sweep.toml", "--out", "two-sweep", cwd=user / "work")
    assert proc.returncode == 0, proc.stderr
    ds = xr.open_zarr(user / "work" / "two-sweep" / "results.zarr").load()
    point = ds.sel({"rfpt.A": 1e-4, "rfpt.K": -1e4})
    run = two_link[0]["controllers"]["RFPT"]
    for e in ("e1", "e2"):
        assert float(point[f"rms_{e}"]) == pytest.approx(run[f"rms_{e}"], rel=1e-9)
    assert str(point.stability.values) == run["stability"]
    # A |K| = 100: far outside the contraction of G' = 1 + A B K f' (docs/your-own-plant.md)
    assert str(ds.sel({"rfpt.A": 1e-2, "rfpt.K": -1e4}).stability.values) not in (
        "converged",
        "bounded",
    )
    proc = rfpt_here("report", "two-sweep", cwd=user / "work")
    assert proc.returncode == 0, proc.stderr
    assert (user / "work" / "two-sweep" / "log10_rms.png").stat().st_size > 1000

    text = (ROOT / "examples" / "two_link_arm-tune.toml").read_text()
    assert 'errors = ["e1", "e2"]' in text
    short = text.replace(
        'controller = "RFPT"', 'controller = "RFPT"\nhorizon = 0.5\nwindow = [0.25, 0.5]'
    )
    (user / "arm" / "two-tune.toml").write_text(short)
    proc = rfpt_here("tune", "../arm/two-tune.toml", "--out", "two-tune", "--steps", "2",
                cwd=user / "work")  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    tuned = json.loads((user / "work" / "two-tune" / "tuned.json").read_text())
    assert tuned["experiment"] == "two-link-arm"
    assert tuned["objective_final"] <= tuned["objective_initial"]
    rms = tuned["tracking_rms"]["initial"]["base"]
    assert set(rms) == {"rms_e1", "rms_e2"}  # both joints
    # the objective weighs both joints: J = mean(e1^2) + mean(e2^2) at the initial point
    j0 = rms["rms_e1"] ** 2 + rms["rms_e2"] ** 2
    assert tuned["objective_initial"] == pytest.approx(j0, rel=1e-9)
