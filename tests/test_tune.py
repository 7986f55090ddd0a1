"""Gradient-based tuning (``rfpt_jax.tune``, ``rfpt tune``): gradients against finite
differences, an optimum the optimiser must find, non-finite starts, checkpointing, the ζ
schedule, config errors and the run config round trip."""

from __future__ import annotations

import dataclasses
import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rfpt_jax import cli, tune
from rfpt_jax.experiments import get
from rfpt_jax.experiments.base import simulate_controller
from rfpt_jax.loop import FixedStep, simulate
from rfpt_jax.params import as_arrays, set_path

DUFFING = {
    "experiment": "ch6-duffing",
    "controller": "C6",
    "horizon": 1.0,
    "window": [0.2, 1.0],
    "params": {
        "rfpt.A": {"init": 5e-3, "bounds": [1e-4, 5e-2]},
        "rfpt.K": {"init": -200.0, "bounds": [-1e4, -10.0]},
        "kinematic.Lambda": {"init": 4.0, "bounds": [1.0, 30.0]},
    },
}


@pytest.fixture(scope="module")
def duffing():
    """The DUFFING problem in reverse mode (its default checkpoint segment, 25 cycles of 1000)
    and its value-and-gradient, jitted once (one compile) for every test of this module that
    uses it; its value is the objective (finite differences take it too)."""
    pr = tune.build_problem(tune.parse_config(DUFFING | {"gradient": "reverse"}))
    assert pr.config.checkpoint == 25  # checkpoints are reverse mode's
    return pr, jax.jit(jax.value_and_grad(pr.objective))


def _central_fd(f, theta, name, h):
    out = []
    z = np.asarray(theta[name], dtype=float)
    for i in np.ndindex(z.shape):
        e = np.zeros_like(z)
        e[i] = h
        plus = dict(theta) | {name: jnp.asarray(z + e)}
        minus = dict(theta) | {name: jnp.asarray(z - e)}
        out.append((float(f(plus)) - float(f(minus))) / (2 * h))
    return np.asarray(out).reshape(z.shape)


def test_coordinates_follow_the_sign_of_the_bounds():
    cfg = tune.parse_config(DUFFING)
    spaces = {p.name: p.space for p in cfg.params}
    assert spaces == {"rfpt.A": "log", "rfpt.K": "neglog", "kinematic.Lambda": "log"}
    k = next(p for p in cfg.params if p.name == "rfpt.K")
    assert k.path == "rfpt.G2.K"
    assert float(k.from_z(k.to_z(jnp.asarray(-200.0)))) == pytest.approx(-200.0, rel=1e-15)
    assert k.z_bounds() == pytest.approx((math.log(10.0), math.log(1e4)))
    lin = tune.parse_config(
        DUFFING | {"params": {"kinematic.Lambda": {"init": 4.0, "log": False}}}
    ).params[0]
    assert lin.space == "linear"


def test_gradient_matches_central_differences(duffing):
    """d J / d z (A, K, Lambda in log coordinates), reverse mode through checkpointed segments
    of 32 cycles, against central differences: rel 1e-4 (forward mode:
    tests/test_tune_gradient.py)."""
    pr, value_and_grad = duffing
    g = value_and_grad(pr.theta0)[1]

    def f(theta):
        return value_and_grad(theta)[0]

    for name in pr.theta0:
        fd = _central_fd(f, pr.theta0, name, 1e-5)
        np.testing.assert_allclose(np.asarray(g[name]), fd, rtol=1e-4)
        assert abs(float(g[name])) > 1e-8  # a real dependence, not 0 == 0


def test_zeta_schedule_gradient_matches_central_differences():
    """The knots of a ζ schedule through G1 + tuning + VS (ch. 8), one directional derivative."""
    src = {
        "experiment": "ch8-vdp",
        "controller": "C2",
        "horizon": 0.4,
        "window": [0.05, 0.4],
        "set": {"rfpt.zeta_schedule": 1.0, "rfpt.zeta_t1": 0.4},
        "params": {"rfpt.zeta_knots": {"init": [0.5, 0.0, 1.0, 0.2, -0.5]}},
    }
    pr = tune.build_problem(tune.parse_config(src))
    theta = pr.theta0
    value_and_grad = jax.jit(jax.value_and_grad(pr.objective))  # one compile: J and dJ

    def f(th):
        return value_and_grad(th)[0]

    g = np.asarray(value_and_grad(theta)[1]["rfpt.zeta_knots"])
    d = np.asarray([0.3, -0.7, 0.2, 0.5, -0.4])
    h = 1e-4
    z = np.asarray(theta["rfpt.zeta_knots"])
    fd = (
        float(f({"rfpt.zeta_knots": jnp.asarray(z + h * d)}))
        - float(f({"rfpt.zeta_knots": jnp.asarray(z - h * d)}))
    ) / (2 * h)
    assert np.count_nonzero(g) == 5  # every knot lies inside the horizon and matters
    assert float(g @ d) == pytest.approx(fd, rel=1e-4)


def test_default_checkpoint_divides_the_cycles_where_it_can():
    """``min(ceil(sqrt(n)), 32)``, or the largest divisor of ``n`` down to half of it: then no
    remainder cycles run after the last segment (a second copy of the cycle to compile)."""
    got = {n: tune.default_checkpoint(n) for n in (99, 100, 101, 200, 1000, 1009, 6000, 10000)}
    assert got == {99: 0, 100: 10, 101: 11, 200: 10, 1000: 25, 1009: 32, 6000: 30, 10000: 25}
    for n in range(100, 3000):
        b = tune.default_checkpoint(n)
        target = min(math.isqrt(n - 1) + 1, 32)
        divisors = [d for d in range(-(-target // 2), target + 1) if n % d == 0]
        assert b == (max(divisors) if divisors else target), n


def test_checkpointing_changes_memory_not_numbers(duffing):
    ck, ck_value_and_grad = duffing  # checkpoint = 25
    plain = tune.build_problem(dataclasses.replace(ck.config, checkpoint=0))
    th = plain.theta0
    # the plain gradient compiled once, as tune.gradient_cost compiles it: its values and its
    # temporary memory (what gradient_cost(plain)["gradient_temp_bytes"] reports)
    plain_c = jax.jit(plain.value_and_grad).lower(th, 1.0).compile()
    v0, g0 = plain_c(th, 1.0)
    v1, g1 = ck_value_and_grad(th)
    assert float(v1) == pytest.approx(float(v0), rel=1e-13)
    for k in g0:
        assert float(g1[k]) == pytest.approx(float(g0[k]), rel=1e-10)
    c1 = tune.gradient_cost(ck, repeats=1)
    memory = plain_c.memory_analysis()  # XLA reports it on CPU
    if memory is not None and c1["gradient_temp_bytes"] is not None:
        assert c1["gradient_temp_bytes"] * 5 < memory.temp_size_in_bytes
    assert c1["gradient_over_forward"] > 1.0


def test_optimiser_finds_a_known_optimum():
    """C3 (PD through the approximate model) from the master's state: the error vanishes when
    the model's stiffness equals the slave's (alpha2 = 0.8); tune it from 1.5."""
    src = {
        "experiment": "ch6-duffing",
        "controller": "C3",
        "horizon": 1.0,
        "window": [0.0, 1.0],
        "set": {
            "initial_state.y1": 2.0,
            "initial_state.y2": 2.0,
            "model.beta": 1.5,
            "model.delta": 0.3,
        },
        "params": {"model.alpha": {"init": 1.5, "bounds": [0.1, 5.0]}},
        "optimizer": {"name": "adam", "learning_rate": 0.05, "steps": 60},
    }
    pr = tune.build_problem(tune.parse_config(src))
    r = tune.optimise(pr)
    alpha = float(pr.natural(tune.start(r.best_theta, 0))["model.alpha"])
    assert alpha == pytest.approx(0.8, rel=0.02)
    assert r.best_objective[0] < 1e-3 * r.initial_objective[0]
    assert r.status == ["finished"]


def test_non_finite_start_is_stopped_and_reported():
    """Start 1 sits where the objective is NaN: it is stopped at step 0 with its initial point,
    start 0 goes on to the optimum."""
    pr = tune.build_problem(tune.parse_config(DUFFING | {"optimizer": {"steps": 30}}))

    def objective(theta):  # (log A - log 1e-3)^2, NaN for A > 1e-2
        z = theta["rfpt.A"]
        return jnp.where(z > math.log(1e-2), jnp.nan, (z - math.log(1e-3)) ** 2)

    pr = dataclasses.replace(pr, objective=objective)
    theta = {
        "rfpt.A": jnp.log(jnp.asarray([3e-3, 2e-2])),
        "rfpt.K": jnp.log(jnp.asarray([200.0, 200.0])),
        "kinematic.Lambda": jnp.log(jnp.asarray([4.0, 4.0])),
    }
    lines: list[str] = []
    r = tune.optimise(pr, theta=theta, log=lines.append)
    assert r.status == ["finished", "diverged"]
    assert r.stopped_at == [None, 0]
    # the log: start 1's objective is NaN at step 0 (where it diverged), then "stopped"
    steps = [line.split() for line in lines if line.startswith("step")]
    assert steps[0][:3] == ["step", "0:", "objective"] and steps[0][4] == "nan", lines
    assert len(steps) > 2 and all(row[4] == "stopped" for row in steps[1:]), lines
    assert all(math.isfinite(float(row[3])) for row in steps), lines
    assert math.isinf(r.best_objective[1])
    assert float(r.best_theta["rfpt.A"][1]) == pytest.approx(math.log(2e-2))  # never moved
    assert float(np.exp(r.best_theta["rfpt.A"][0])) == pytest.approx(1e-3, rel=0.05)
    assert np.all(np.isnan(r.history[1:, 1]))


def test_diverging_loop_is_infinite_and_refused_by_the_cli(tmp_path, capsys):
    """A slave with a softening cubic (beta2 < 0) escapes in finite time: the objective is inf
    (not the small error of the cycles before), and `rfpt tune` refuses to tune from there."""
    src = DUFFING | {"set": {"plant.beta2": -3.0, "initial_state.y1": 6.0}, "controller": "C3"}
    src["params"] = {"kinematic.Lambda": {"init": 4.0, "bounds": [1.0, 30.0]}}
    pr = tune.build_problem(tune.parse_config(src))
    assert math.isinf(float(jax.jit(pr.objective)(pr.theta0)))
    path = tmp_path / "div.toml"
    path.write_text(
        'experiment = "ch6-duffing"\ncontroller = "C3"\nhorizon = 1.0\nwindow = [0.2, 1.0]\n'
        '[set]\n"plant.beta2" = -3.0\n"initial_state.y1" = 6.0\n'
        '[params]\n"kinematic.Lambda" = { init = 4.0, bounds = [1.0, 30.0] }\n'
        "[optimizer]\nsteps = 2\n"
    )
    out = tmp_path / "out"
    assert cli.main(["tune", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "non-finite at its initial point" in err[0]
    assert not out.exists()


def test_constant_schedule_equals_a_frozen_sign_rule():
    """ζ schedule with constant knots c == the sign rule with v_zeta = 0 and zeta0 = c."""
    exp = get("ch7-double-pendulum")
    s = dataclasses.replace(exp.settings, horizon=0.5)
    p = set_path(exp.params, "rfpt.G2tuned.v_zeta", 0.0)
    p = set_path(p, "rfpt.G2tuned.zeta0", 6.3)
    frozen = simulate_controller(exp, "C3", p, s).result
    q = set_path(exp.params, "rfpt.G2tuned.zeta_schedule", 1.0)
    q = set_path(q, "rfpt.G2tuned.zeta_knots", [6.3] * 7)
    sched = simulate_controller(exp, "C3", q, s).result
    np.testing.assert_array_equal(np.asarray(sched.trajectory.u), np.asarray(frozen.trajectory.u))
    zeta = np.asarray(sched.trajectory.aux)[:, -1]
    assert np.all(zeta == 6.3)


def test_schedule_interpolates_its_knots():
    from rfpt_jax.tuning import scheduled_zeta

    p = as_arrays({"zeta_knots": [0.0, 2.0, -1.0], "zeta_t1": 4.0})
    t = jnp.asarray([0.0, 1.0, 2.0, 3.0, 4.0, 9.0])
    np.testing.assert_allclose(np.asarray(scheduled_zeta(t, p)), [0, 1, 2, 0.5, -1, -1])


def test_heuristic_objective_is_the_sign_rule_run():
    src = {
        "experiment": "ch8-vdp",
        "controller": "C2",
        "horizon": 0.5,
        "window": [0.1, 0.5],
        "set": {"rfpt.zeta_schedule": 1.0, "rfpt.zeta_t1": 0.5},
        "params": {"rfpt.zeta_knots": {"init": 1.0, "size": 3}},
        "heuristic": {"rfpt.zeta_schedule": 0.0},
    }
    pr = tune.build_problem(tune.parse_config(src))
    exp = get("ch8-vdp")
    s = dataclasses.replace(exp.settings, horizon=0.5, window_start=0.1)
    m = simulate_controller(exp, "C2", exp.params, s, save=False).metrics
    heuristic = float(jax.jit(pr.heuristic_objective)(pr.theta0))
    assert heuristic == pytest.approx(m["rms_e"] ** 2, rel=1e-12)


def test_scenarios_are_averaged(duffing):
    """Two scenarios in one objective == the mean of the two single-scenario objectives."""
    sc = [{"name": "a"}, {"name": "b", "set": {"initial_state.y1": 2.5}}]
    both = tune.build_problem(tune.parse_config(DUFFING | {"scenarios": sc}))
    one_b = tune.build_problem(tune.parse_config(DUFFING | {"scenarios": sc[1:]}))
    # scenario a sets nothing: alone it is the default single-scenario problem (the fixture's)
    one_a, value_and_grad_a = duffing
    assert [(s.case, dict(s.overrides)) for s in one_a.config.scenarios] == [(None, {})]
    th = both.theta0
    # one jitted value-and-gradient per problem (one compile each)
    (ja, ga), (jb, gb), (jab, gab) = (
        value_and_grad_a(th),
        *(jax.jit(jax.value_and_grad(pr.objective))(th) for pr in (one_b, both)),
    )
    ja, jb = float(ja), float(jb)
    assert ja != pytest.approx(jb, rel=1e-3)
    assert float(jab) == pytest.approx((ja + jb) / 2, rel=1e-12)
    assert float(gab["rfpt.A"]) == pytest.approx(float(ga["rfpt.A"] + gb["rfpt.A"]) / 2, rel=1e-10)


def test_network_weights_are_a_group_parameter():
    """A group path (ch. 10's network) is one parameter in linear coordinates whose value is
    the whole weight tree; that the tune's gradient moves every leaf of it is checked where
    the tune runs (:func:`test_cli_tunes_a_network_group_and_runs_it`, one compile)."""
    src = {
        "experiment": "ch10-nn-pendulum",
        "controller": "C1",
        "horizon": 0.2,
        "window": [0.0, 0.2],
        "params": {"nn": {}},
    }
    cfg = tune.parse_config(src)
    assert [(p.name, p.space) for p in cfg.params] == [("nn", "linear")]
    pr = tune.build_problem(cfg)
    leaves = jax.tree.leaves(pr.theta0["nn"])
    assert len(leaves) > 1 and np.asarray(pr.theta0["nn"]["W1"]).shape == (10, 4)


def test_penalties_add_effort_and_reversal(duffing):
    exp = get("ch6-duffing")
    p = as_arrays(exp.params)
    res = simulate(
        exp.plant,
        exp.controllers["C6"](),
        p,
        exp.initial_state(p),
        dt_cycle=1e-3,
        n_cycles=300,
        error_fn=exp.error_fn,
        integrator=FixedStep(substeps=2),
        save=True,
    )
    u = np.asarray(res.trajectory.u)[:, 0]
    assert float(res.metrics.sum_sq_u) == pytest.approx(np.sum(u**2), rel=1e-12)
    rev = np.sum(np.maximum(0.0, -u[1:] * u[:-1]))
    assert float(res.metrics.sum_reversal) == pytest.approx(rev, rel=1e-12, abs=1e-300)
    base, base_value_and_grad = duffing
    pen = tune.build_problem(tune.parse_config(DUFFING | {"objective": {"effort": 1e-3}}))
    assert float(jax.jit(pen.objective)(base.theta0)) > float(base_value_and_grad(base.theta0)[0])


@pytest.mark.parametrize(
    "patch, message",
    [
        ({"experiment": "nope"}, "unknown experiment"),
        ({"params": {"rfpt.Q": {"init": 1.0}}}, "unknown parameter path"),
        ({"params": {"rfpt.A": {"init": 1.0, "bounds": [1e-4, 5e-2]}}}, "outside the bounds"),
        ({"params": {"rfpt.A": {"init": 1e-3, "bounds": [1.0, 0.1]}}}, "lower < upper"),
        ({"params": {"rfpt.A": {"init": float("nan")}}}, "finite"),
        ({"params": {}}, "[params]"),
        ({"optimizer": {"name": "newton"}}, "unknown optimizer"),
        ({"optimizer": {"learning_rate": -1.0}}, "must be positive"),
        ({"optimizer": {"steps": 0}}, "optimizer.steps"),
        ({"objective": {"errors": ["e9"]}}, "objective.errors"),
        ({"horizon": -1.0}, "horizon"),
        ({"steps": 3}, "unknown key 'steps'"),
        ({"heuristic": {"rfpt.A": 1e-3}}, "is tuned"),
        ({"scenarios": [{"case": "wet"}]}, "unknown case"),
    ],
)
def test_bad_configs_name_the_problem(patch, message):
    with pytest.raises(tune.TuneConfigError, match=message.replace("[", r"\[")):
        tune.parse_config(DUFFING | patch)


def test_knots_beyond_the_horizon_are_refused():
    src = {
        "experiment": "ch8-vdp",
        "controller": "C2",
        "horizon": 2.0,
        "params": {"rfpt.zeta_knots": {"init": 1.0}},
    }
    with pytest.raises(tune.TuneConfigError, match="zeta_t1"):
        tune.parse_config(src)


def test_cli_writes_outputs_and_a_run_config(tmp_path, capsys):
    cfg = tmp_path / "t.toml"
    cfg.write_text(
        'experiment = "ch6-duffing"\ncontroller = "C6"\nhorizon = 0.5\nwindow = [0.1, 0.5]\n'
        '[params]\n"rfpt.A" = { init = 5e-3, bounds = [1e-4, 5e-2] }\n'
        '"kinematic.Lambda" = { init = 4.0, bounds = [1.0, 30.0] }\n'
        "[optimizer]\nlearning_rate = 0.1\nsteps = 3\n[starts]\nn = 2\n"
    )
    out = tmp_path / "out"
    assert cli.main(["tune", str(cfg), "--out", str(out)]) == 0
    d = json.loads((out / "tuned.json").read_text())
    assert d["objective_final"] < d["objective_initial"]
    assert len(d["history"]) == 4 and len(d["starts"]) == 2
    for png in ("loss.png", "tracking.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    best = d["starts"][d["best_start"]]["final"]
    run = tmp_path / "run"
    capsys.readouterr()
    assert cli.main(["run", str(out / "run.toml"), "--out", str(run)]) == 0
    summary = json.loads((run / "summary.json").read_text())
    assert summary["params"]["rfpt"]["G2"]["A"] == pytest.approx(best["rfpt.A"], rel=1e-15)
    rms = summary["controllers"]["C6"]["rms_e1"]
    assert rms == pytest.approx(d["tracking_rms"]["final"]["base"]["rms_e1"], rel=1e-9)
    assert rms**2 == pytest.approx(d["objective_final"], rel=1e-9)
    assert list(summary["controllers"]) == ["C6"]


@pytest.mark.parametrize(
    "text, message",
    [
        ('experiment = "ch6-duffing"\n[set]\n"rfpt.G2.Q" = 1.0\n', "unknown parameter path"),
        ('experiment = "ch6-duffing"\n[set]\n"rfpt.G2.A" = nan\n', "not a finite number"),
        ('experiment = "ch6-duffing"\n[sim]\nhorizon = -1.0\n', "horizon"),
        ('experiment = "ch6-duffing"\nextra = 1\n', "unknown key"),
        ("experiment = [", "malformed TOML"),
    ],
)
def test_bad_run_files_are_one_line_exit_2(tmp_path, capsys, text, message):
    f = tmp_path / "run.toml"
    f.write_text(text)
    assert cli.main(["run", str(f), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]
    assert not (tmp_path / "o").exists()


def test_list_valued_parameter_takes_only_lists(tmp_path, capsys):
    code = cli.main(
        [
            "run",
            "ch8-vdp",
            "--horizon",
            "0.1",
            "--set",
            "rfpt.G1.zeta_knots=1.0",
            "--out",
            str(tmp_path / "o"),
        ]  # fmt: skip
    )
    assert code == 2
    assert "list of numbers" in capsys.readouterr().err


def test_starts_are_independent_optimisations():
    """Two starts optimised together (vmapped, one optax state each) follow exactly the paths
    each takes alone."""
    pr = tune.build_problem(tune.parse_config(DUFFING | {"optimizer": {"steps": 3}}))
    z = {k: np.asarray(v) for k, v in pr.theta0.items()}
    other = {"rfpt.A": math.log(2e-3), "rfpt.K": math.log(500.0), "kinematic.Lambda": 1.0}
    both = {k: jnp.asarray([z[k], other[k]]) for k in z}
    r2 = tune.optimise(pr, theta=both)
    for s, point in enumerate((z, other)):
        r1 = tune.optimise(pr, theta={k: jnp.asarray([point[k]]) for k in z})
        np.testing.assert_allclose(r2.history[:, s], r1.history[:, 0], rtol=1e-12)
        for k in z:
            assert float(r2.best_theta[k][s]) == pytest.approx(float(r1.best_theta[k][0]), 1e-12)
    assert r2.history[-1, 0] != pytest.approx(r2.history[-1, 1], rel=1e-3)


@pytest.mark.parametrize(
    "args, message",
    [
        (["missing.toml"], "does not exist"),
        (["CFG", "--steps", "-1"], "--steps"),
        (["CFG", "--steps", "two"], "--steps"),
    ],
)
def test_bad_tune_command_is_one_line_exit_2(tmp_path, capsys, args, message):
    cfg = tmp_path / "t.toml"
    cfg.write_text('experiment = "ch6-duffing"\ncontroller = "C6"\n[params]\n"rfpt.A" = {}\n')
    argv = ["tune", *[str(cfg) if a == "CFG" else str(tmp_path / a) if a.endswith(".toml")
                      else a for a in args], "--out", str(tmp_path / "o")]  # fmt: skip
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]
    assert not (tmp_path / "o").exists()


def test_cli_tunes_a_network_group_and_runs_it(tmp_path, capsys):
    """A group parameter (ch. 10's weights) through `rfpt tune` and back through `rfpt run`:
    every leaf of the weight tree moves in two Adam steps (its gradient is not zero) and keeps
    its shape, and run.toml holds the weight matrices as nested lists."""
    cfg = tmp_path / "nn.toml"
    cfg.write_text(
        'experiment = "ch10-nn-pendulum"\ncontroller = "C1"\nhorizon = 0.2\nwindow = [0.0, 0.2]\n'
        '[params]\n"nn" = {}\n[optimizer]\nlearning_rate = 1e-3\nsteps = 2\n'
    )
    out = tmp_path / "out"
    assert cli.main(["tune", str(cfg), "--out", str(out)]) == 0
    d = json.loads((out / "tuned.json").read_text())
    nn = d["parameters"]["nn"]
    assert set(nn["final"]) == set(nn["initial"]) and len(nn["final"]) > 1
    for leaf in nn["initial"]:
        before, after = np.asarray(nn["initial"][leaf]), np.asarray(nn["final"][leaf])
        assert after.shape == before.shape, leaf
        assert not np.allclose(after, before, rtol=0, atol=0), leaf
    w1 = np.asarray(nn["final"]["W1"])
    assert w1.shape == (10, 4)
    run = tmp_path / "run"
    assert cli.main(["run", str(out / "run.toml"), "--out", str(run)]) == 0
    summary = json.loads((run / "summary.json").read_text())
    np.testing.assert_array_equal(np.asarray(summary["params"]["nn"]["W1"]), w1)
    rms = summary["controllers"]["C1"]["cases"]["clean"]["rms_x"]
    assert math.isfinite(rms)
