"""Building an Experiment from what is specific to the system: the initial state from
``params["initial_state"]``, the RFPT key declared once, SISO signals as scalars, one clear
error for a wrong shape, and each run's stability class in ``summary.json``."""

from __future__ import annotations

import dataclasses
import json

import jax.numpy as jnp
import numpy as np
import pytest

import rfpt_jax as rj
from rfpt_jax import cli, report
from rfpt_jax.experiments import base, ch6_duffing, get
from rfpt_jax.params import set_path


class Arm(rj.AbstractPlant):
    state_names = ("q", "q_d")
    input_names = ("u",)

    def vector_field(self, t, x, u, p):
        return jnp.stack([x[1], (u[0] - p["b"] * x[1] - p["mgl"] * jnp.sin(x[0])) / p["J"]])

    def response(self, t, x, u, p):
        return self.vector_field(t, x, u, p)[1]  # a scalar

    def inverse(self, t, x, r, m):
        return m["J"] * r + m["b"] * x[1] + m["mgl"] * jnp.sin(x[0])


PLANT = Arm()
WINDOW0 = ["--set", "sim.window_start=0"]
PARAMS = {
    "plant": {"J": 1.2, "b": 0.4, "mgl": 8.0},
    "model": {"J": 0.8, "b": 0.0, "mgl": 5.0},
    "kinematic": {"Lambda": 4.0},
    "rfpt": {"G2": {"A": 1e-4, "B": 1.0, "K": -1e4}},
    "initial_state": {"q_d": 0.25, "q": 0.1},  # any order: read in state_names order
}


def scalar_tracking(meas, params):
    s, c = jnp.sin(meas.t), jnp.cos(meas.t)
    return rj.Tracking(q_n=0.5 * s, q_d_n=0.5 * c, q_dd_n=-0.5 * s, q=meas.x[0], q_d=meas.x[1])


def vector_tracking(meas, params):
    return rj.Tracking(*(jnp.reshape(v, (1,)) for v in scalar_tracking(meas, params)))


def error_fn(t, x, params):
    return 0.5 * jnp.sin(t) - x[0]  # one error, a scalar


def arm(tracking=scalar_tracking, **kw):
    return rj.Experiment(
        name="arm",
        plant=PLANT,
        params=PARAMS,
        settings=rj.Settings(dt_cycle=1e-3, horizon=1.0, window_start=0.5),
        controllers={
            "PD": lambda: rj.inverse_dynamics(PLANT, rj.pd, tracking),
            "RFPT": rj.response_rfpt(PLANT, rj.pd, tracking, rj.g2(), key="G2"),
        },
        error_fn=error_fn,
        error_names=("e",),
        **kw,
    )


def test_initial_state_from_params_in_state_order():
    exp = arm()
    np.testing.assert_array_equal(exp.initial_state(PARAMS), [0.1, 0.25])
    bad = {**PARAMS, "initial_state": {"q": 0.0, "omega": 1.0}}
    with pytest.raises(ValueError, match="missing q_d; not states: omega"):
        dataclasses.replace(arm(), params=bad)


def test_rfpt_key_is_declared_once_by_the_builder():
    exp = arm()
    assert exp.rfpt_key("RFPT") == "G2" and exp.rfpt_key("PD") is None
    ch6 = get("ch6-duffing")
    assert [ch6.rfpt_key(c) for c in ch6.controllers] == [None, None, None, "G3", "G1", "G2"]
    assert ch6.rfpt_keys == {}  # nothing repeated in the experiment


def test_scalar_siso_signals_equal_shape_one_signals():
    runs = {}
    for name, tracking in (("scalar", scalar_tracking), ("vector", vector_tracking)):
        exp = arm(tracking)
        runs[name] = {
            c: base.simulate_controller(exp, c, exp.params, exp.settings) for c in ("PD", "RFPT")
        }
    for c in ("PD", "RFPT"):
        a, b = runs["scalar"][c], runs["vector"][c]
        assert a.result.trajectory.u.shape == (1000, 1)
        np.testing.assert_array_equal(a.result.trajectory.states, b.result.trajectory.states)
        assert a.metrics["rms_e"] == b.metrics["rms_e"]
    assert runs["scalar"]["RFPT"].metrics["rms_e"] < 0.5 * runs["scalar"]["PD"].metrics["rms_e"]


@pytest.mark.parametrize(
    ("what", "says"),
    [
        ("tracking", "tracking(meas, params).q_n has shape (3,), q has (1,)"),
        (
            "u",
            "plant.inverse(t, x, r, params) (plant inputs: u) has shape (2,); expected shape (1,)",
        ),
        ("error", "error_fn(t, x, params) has shape (2, 2); expected 1-D"),
        ("x0", "initial_state has shape (3,); expected shape (2,)"),
    ],
)
def test_a_wrong_shape_is_one_error_naming_it(what, says, tmp_path):
    exp = arm()
    p = PARAMS
    if what == "tracking":

        def bad_tracking(meas, params):
            return scalar_tracking(meas, params)._replace(q_n=jnp.zeros(3))

        exp = arm(bad_tracking)
    elif what == "u":

        class TwoTorques(Arm):
            def inverse(self, t, x, r, m):
                return jnp.concatenate([super().inverse(t, x, r, m), jnp.zeros(1)])

        two = TwoTorques()
        exp = dataclasses.replace(
            exp,
            plant=two,
            controllers={"PD": lambda: rj.inverse_dynamics(two, rj.pd, scalar_tracking)},
        )
    elif what == "error":
        exp = dataclasses.replace(exp, error_fn=lambda t, x, params: jnp.zeros((2, 2)))
    else:
        exp = dataclasses.replace(exp, initial_state=lambda params: jnp.zeros(3))
    with pytest.raises(rj.ShapeError) as e:
        base.simulate_controller(exp, "PD", p, exp.settings)
    assert str(e.value).startswith(says) and "\n" not in str(e.value)


def test_cli_shape_error_is_one_line_exit_2(tmp_path, capsys):
    (tmp_path / "bad.py").write_text(
        "import jax.numpy as jnp\n"
        "from test_experiment import arm\n"
        "EXPERIMENT = __import__('dataclasses').replace(\n"
        "    arm(), error_fn=lambda t, x, p: jnp.zeros((2, 2)))\n"
    )
    code = cli.main(["run", f"{tmp_path / 'bad.py'}:EXPERIMENT", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("rfpt: error: error_fn") and err.count("\n") == 1


def test_summary_stability_per_controller_and_per_case(tmp_path, capsys):
    out = tmp_path / "run"
    argv = ["run", "ch6-duffing", "--out", str(out), "--controllers", "C3,C6"]
    assert cli.main([*argv, "--horizon", "10"]) == 0
    table = capsys.readouterr().out
    c = json.loads((out / "summary.json").read_text())["controllers"]
    assert c["C3"]["stability"] == "bounded" and c["C6"]["stability"] == "converged"
    assert "stability" in table and "converged" in table
    out = tmp_path / "cases"
    assert cli.main(["run", "ch5-chua", "--out", str(out), "--horizon", "0.5", *WINDOW0]) == 0
    cases = json.loads((out / "summary.json").read_text())["controllers"]["C2"]["cases"]
    assert {v["stability"] for v in cases.values()} <= {"converged", "bounded"}


def test_diverged_run_has_no_finite_rms(tmp_path, capsys):
    out = tmp_path / "div"
    argv = ["run", "ch6-duffing", "--out", str(out), "--controllers", "C6"]
    assert cli.main([*argv, "--set", "rfpt.G2.K=1e10", "--horizon", "6"]) == 0
    row = [line for line in capsys.readouterr().out.splitlines() if line.startswith("C6")][0]
    assert row.split()[1] == "inf" and "diverged" in row.split()
    m = json.loads((out / "summary.json").read_text())["controllers"]["C6"]
    assert m["stability"] == "diverged" and m["diverged"] and m["rms_e1"] is None


def test_dask_without_distributed_is_one_line(monkeypatch, capsys):
    monkeypatch.setitem(__import__("sys").modules, "distributed", None)  # import fails
    argv = ["sweep", "sweeps/ch6-duffing-g1.toml", "--out", "unused", "--dask-workers", "2"]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "pip install 'rfpt_jax[dask]'" in err


def test_controller_objects_are_accepted():
    exp = arm()
    assert exp.controllers["RFPT"]().rfpt_key == "G2"  # given as a Controller, not a factory
    assert ch6_duffing.EXPERIMENT.tolerance == 1e-3


def test_run_experiment_without_out_writes_nothing(tmp_path, monkeypatch):
    """``out=None`` (the default) only returns the summary; ``DEFAULT_OUT`` is ``runs/NAME``."""
    monkeypatch.chdir(tmp_path)
    summ = rj.run_experiment(arm(), controllers="RFPT", log=None)
    assert list(tmp_path.iterdir()) == []
    assert summ["controllers"]["RFPT"]["rms_e"] > 0 and summ["experiment"] == "arm"
    from rfpt_jax.experiments.runner import DEFAULT_OUT

    again = rj.run_experiment(arm(), controllers="RFPT", out=DEFAULT_OUT, log=None)
    written = json.loads((tmp_path / "runs" / "arm" / "summary.json").read_text())
    assert written["controllers"]["RFPT"]["rms_e"] == summ["controllers"]["RFPT"]["rms_e"]
    assert again["controllers"] == summ["controllers"]


def test_simulate_controller_keeps_a_finished_run():
    """A second call with the same experiment, controller, settings and parameter values gets
    the kept run (nothing simulated: ``compile_s = run_s = 0``, the same arrays); another
    parameter value simulates again."""
    exp = get("ch5-fhn")
    s = dataclasses.replace(exp.settings, horizon=0.05, window_start=0.0)
    first = base.simulate_controller(exp, "C2", exp.params, s)
    again = base.simulate_controller(exp, "C2", exp.params, s)
    assert again.compile_s == again.run_s == 0.0
    assert again.result is first.result and again.metrics == first.metrics
    other = set_path(exp.params, "rfpt.G2.A", 0.9 * exp.params["rfpt"]["G2"]["A"])
    moved = base.simulate_controller(exp, "C2", other, s)
    assert moved.run_s > 0.0 and moved.result is not first.result
    assert not np.array_equal(
        np.asarray(moved.result.trajectory.states), np.asarray(first.result.trajectory.states)
    )


def test_compiled_run_gives_the_tracking_errors_and_rms_of_its_trajectory():
    """``ControllerRun.errors`` (``error_fn`` over the saved trajectory, inside the compiled run)
    equals ``error_fn`` evaluated afterwards, and the summary's window RMS equals the one
    computed from the run's metrics."""
    exp = get("ch5-fhn")
    s = dataclasses.replace(exp.settings, horizon=0.05, window_start=0.0)
    run = base.simulate_controller(exp, "C1", exp.params, s)
    tr = run.result.trajectory
    assert run.errors is not None and run.errors.shape == (len(tr.t), len(exp.error_names))
    after = report.tracking_errors(exp, tr.t, tr.states, exp.params)
    np.testing.assert_allclose(run.errors, after, rtol=1e-12, atol=1e-15)
    rms = np.asarray(run.result.metrics.rms)
    for i, en in enumerate(exp.error_names):
        np.testing.assert_allclose(run.metrics[f"rms_{en}"], rms[i], rtol=1e-12)
    assert base.controller_metrics(exp, run.result, s) == run.metrics


def test_controllers_run_on_threads_give_the_runs_one_after_another():
    """``simulate_controllers`` runs the compiled loops on worker threads: the metrics and the
    saved trajectories equal those of one run after another, bit for bit, in the jobs' order."""
    exp = get("ch6-duffing")
    s = base.Settings(dt_cycle=1e-3, horizon=0.3, window_start=0.0)
    jobs = [(c, exp.params, s) for c in ("C6", "C1", "C4")]
    base._RESULTS.clear()
    one = list(base.simulate_controllers(exp, jobs, workers=1))
    base._RESULTS.clear()
    three = list(base.simulate_controllers(exp, jobs, workers=3))
    for a, b_ in zip(one, three, strict=True):
        assert a.metrics == b_.metrics
        np.testing.assert_array_equal(a.result.trajectory.states, b_.result.trajectory.states)
        np.testing.assert_array_equal(a.errors, b_.errors)
    assert one[0].metrics != one[1].metrics  # the order is the jobs' (C6 is not C1)
