"""Robust tuning (issue 27): ``[uncertainty]`` in tune configs.  The sampled objective is the
mean of the per-plant objectives (against separate runs), both gradient modes match central
differences of it on fixed draws, the draws follow the recorded seeds, held-out results are
the counts of their classes, a held-out sample reruns with ``rfpt run --set``, and every
config mistake is one line with exit 2."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import jax
import numpy as np
import pytest

from rfpt_jax import cli, tune
from rfpt_jax.experiments.base import run_loop
from rfpt_jax.params import as_arrays, set_path
from rfpt_jax.tune.config import TuneConfigError
from rfpt_jax.uncertainty import generator, wilson

ROOT = Path(__file__).resolve().parents[1]
ARM = str(ROOT / "examples" / "robot_arm.py") + ":EXPERIMENT"
SRC = {
    "experiment": ARM,
    "controller": "RFPT",
    "horizon": 0.4,
    "window": [0.1, 0.4],
    "params": {
        "rfpt.A": {"init": 2e-5, "bounds": [1e-6, 5e-4]},
        "kinematic.Lambda": {"init": 6.0, "bounds": [1.0, 20.0]},
    },
    "uncertainty": {
        "samples": 3,
        "seed": 5,
        "resample": False,
        "plant.J": {"relative": 0.4},
        "plant.mgl": {"uniform": [5.0, 11.0]},
    },
}


@pytest.fixture(scope="module")
def problems():
    cfg = tune.parse_config(SRC)
    fwd = tune.build_problem(dataclasses.replace(cfg, gradient="forward"))
    rev = tune.build_problem(dataclasses.replace(cfg, gradient="reverse", checkpoint=0))
    return fwd, rev


def test_draws_follow_the_recorded_seeds():
    """Step k's draws are the k-th block of the PCG64 stream of ``seed`` (each path's N values
    in turn); without ``resample`` every step gets the first; held-out draws come from the
    stream of ``holdout_seed`` (default seed + 1)."""
    unc = tune.parse_config(SRC | {"uncertainty": SRC["uncertainty"] | {"resample": True}})
    unc = unc.uncertainty
    rng = generator(5)
    blocks = []
    for _ in range(3):
        j = rng.uniform(1.2 * 0.6, 1.2 * 1.4, 3)
        m = rng.uniform(5.0, 11.0, 3)
        blocks.append(np.stack([j, m], axis=1))
    stream = unc.training()
    for b in blocks:
        np.testing.assert_array_equal(next(stream), b)
    assert not np.array_equal(blocks[0], blocks[1])
    fixed = dataclasses.replace(unc, resample=False).training()
    np.testing.assert_array_equal(next(fixed), blocks[0])
    np.testing.assert_array_equal(next(fixed), blocks[0])
    assert unc.holdout == 256 and unc.holdout_seed == 6
    h = generator(6)
    np.testing.assert_array_equal(unc.held_out()[:, 0], h.uniform(0.72, 1.68, 256))
    rec = unc.record()
    assert rec["seed"] == 5 and rec["holdout_seed"] == 6 and rec["resample"] is True
    assert rec["distributions"]["plant.J"].startswith("relative(0.71999")


def test_sampled_objective_is_the_mean_over_the_sampled_plants(problems):
    """J under [uncertainty] equals the mean over the draws of the window's mean e^2 of plain
    loops (``run_loop``, one per draw, the draw set in the parameters)."""
    fwd, _ = problems
    cfg = fwd.config
    exp = cfg.run.experiment
    ctl = exp.controllers["RFPT"]()
    value = float(jax.jit(fwd.objective)(fwd.theta0))

    def plain(p):
        m = run_loop(exp, ctl, p, dt_cycle=cfg.run.dt_cycle, n_cycles=cfg.n_cycles,
                     substeps=cfg.run.substeps, window=cfg.run.window).metrics  # fmt: skip
        return m.sum_sq[0] / m.count.astype(float)

    plain = jax.jit(plain)
    singles = []
    for row in fwd.draws0:
        p = as_arrays(fwd.tuned_params(fwd.theta0))
        p = set_path(set_path(p, "plant.J", float(row[0])), "plant.mgl", float(row[1]))
        singles.append(float(plain(as_arrays(p))))
    assert value == pytest.approx(np.mean(singles), rel=1e-12)
    assert np.ptp(singles) > 1e-3 * np.mean(singles)  # the draws are different plants


def test_both_modes_match_central_differences_on_fixed_draws(problems):
    """d J / d z of A and Lambda, J the mean over three fixed sampled arms: forward and reverse
    mode agree, and each matches central differences of the averaged objective to 1e-5."""
    fwd, rev = problems
    assert (fwd.gradient, rev.gradient) == ("forward", "reverse")
    th = fwd.theta0
    d = fwd.draws0
    vf, gf = jax.jit(fwd.value_and_grad)(th, 1.0, d)
    vr, gr = jax.jit(rev.value_and_grad)(th, 1.0, d)
    assert float(vf) == pytest.approx(float(vr), rel=1e-12)
    f = jax.jit(fwd.sampled_objective)
    h = 1e-5
    for name in th:
        assert float(gf[name]) == pytest.approx(float(gr[name]), rel=1e-8)
        plus = dict(th) | {name: th[name] + h}
        minus = dict(th) | {name: th[name] - h}
        fd = (float(f(plus, d)) - float(f(minus, d))) / (2 * h)
        assert float(gf[name]) == pytest.approx(fd, rel=1e-5)
        assert abs(float(gf[name])) > 1e-3 * abs(float(vf))
    # other draws, another objective: the draws are an argument, not a constant
    assert float(f(th, d * np.array([1.3, 0.8]))) != pytest.approx(float(vf), rel=1e-3)


def test_a_diverging_sample_makes_the_objective_infinite(problems):
    """One sampled arm whose run diverges (J = 0: the state turns non-finite at once) makes the
    mean inf, as a diverged scenario does (docs/tune.md): a diverged plant never looks good;
    the same draws with that arm replaced are finite."""
    fwd, _ = problems
    f = jax.jit(fwd.sampled_objective)
    assert math.isinf(float(f(fwd.theta0, np.array([[0.0, 8.0], [1.2, 8.0]]))))
    assert math.isfinite(float(f(fwd.theta0, np.array([[1.6, 8.0], [1.2, 8.0]]))))


def test_robust_tune_writes_held_out_results_that_rerun(tmp_path, capsys):
    """``rfpt tune`` under [uncertainty]: tuned.json records where the draws came from and the
    held-out summaries of the initial, robust and nominal controllers; p_converged and its
    interval are the counts of holdout.json's classes; a held-out draw reruns through
    ``rfpt run run.toml --set`` with the stored RMS (1e-9)."""
    text = (
        f'experiment = "{ARM}"\ncontroller = "RFPT"\nhorizon = 0.6\nwindow = [0.2, 0.6]\n'
        '[params]\n"rfpt.A" = { init = 2e-5, bounds = [1e-6, 5e-4] }\n'
        '[optimizer]\nname = "rmsprop"\nlearning_rate = 0.1\nsteps = 2\n'
        "[uncertainty]\nsamples = 2\nseed = 3\nholdout = 12\nholdout_seed = 40\n"
        'tolerance = 2e-3\n"plant.J" = { relative = 0.4 }\n"plant.mgl" = { relative = 0.4 }\n'
    )
    cfg = tmp_path / "t.toml"
    cfg.write_text(text)
    out = tmp_path / "out"
    assert cli.main(["tune", str(cfg), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "held-out: 12 draws, seed 40" in printed and "p_converged" in printed
    d = json.loads((out / "tuned.json").read_text())
    u = d["uncertainty"]
    assert (u["seed"], u["resample"], u["holdout"], u["holdout_seed"]) == (3, True, 12, 40)
    assert set(u["holdout_results"]) == {"initial", "robust", "nominal"}
    detail = json.loads((out / "holdout.json").read_text())
    assert detail["seed"] == 40 and len(detail["draws"]["plant.J"]) == 12
    for label, by in detail["runs"].items():
        cls = np.asarray(by["base"]["class"])
        res = u["holdout_results"][label]["base"]
        k = int(np.sum(cls == "converged"))
        assert res["p_converged"] == k / 12
        lo, hi = wilson(k, 12)
        assert (res["p_converged_lo"], res["p_converged_hi"]) == (float(lo), float(hi))
        rms = np.asarray(by["base"]["rms_e"], dtype=float)
        kept = rms[cls != "diverged"]
        assert res["rms_e_q95"] == pytest.approx(np.quantile(kept, 0.95), rel=1e-12)
    assert (out / "holdout.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    j = 7
    sets = [f"plant.{p}={detail['draws']['plant.' + p][j]!r}" for p in ("J", "mgl")]
    run = tmp_path / "run"
    argv = ["run", str(out / "run.toml"), "--out", str(run)]
    assert cli.main(argv + [a for s in sets for a in ("--set", s)]) == 0
    summary = json.loads((run / "summary.json").read_text())
    got = summary["controllers"]["RFPT"]["rms_e"]
    assert got == pytest.approx(detail["runs"]["robust"]["base"]["rms_e"][j], rel=1e-9)


@pytest.mark.parametrize(
    "patch, message",
    [
        ({"samples": 0}, "uncertainty.samples: expected a positive integer"),
        ({"samples": 2.5}, "uncertainty.samples"),
        ({"holdout": 0}, "uncertainty.holdout: expected a positive integer"),
        ({"holdout_seed": 5}, "holdout_seed: 5 is the training seed"),
        ({"seed": -1}, "uncertainty.seed"),
        ({"resample": "yes"}, "uncertainty.resample: expected true or false"),
        ({"nominal": 1}, "uncertainty.nominal: expected true or false"),
        ({"tolerance": -1.0}, "uncertainty.tolerance: must be positive"),
        ({"tolerance": float("nan")}, "uncertainty.tolerance"),
        ({"rfpt.A": {"relative": 0.1}}, "is tuned"),
        ({"plant.Q": {"relative": 0.1}}, "unknown parameter path"),
        ({"plant.J": {"relative": 0.0}}, "relative: must be positive"),
        ({"plant.J": {"gamma": [1, 2]}}, "unknown key"),
        ({"plant.J": {"uniform": [2.0, 1.0]}}, "lo < hi"),
    ],
)
def test_config_mistakes_are_one_line_exit_2(tmp_path, capsys, patch, message):
    src = SRC | {"uncertainty": SRC["uncertainty"] | patch}
    with pytest.raises(TuneConfigError, match=message):
        tune.parse_config(src)
    lines = []
    for k, v in src["uncertainty"].items():
        if isinstance(v, dict):
            inner = ", ".join(f"{a} = {json.dumps(b)}" for a, b in v.items())
            lines.append(f'"{k}" = {{ {inner} }}')
        elif isinstance(v, float) and math.isnan(v):
            lines.append(f"{k} = nan")
        else:
            lines.append(f"{k} = {json.dumps(v)}")
    path = tmp_path / "bad.toml"
    path.write_text(
        f'experiment = "{ARM}"\ncontroller = "RFPT"\n[params]\n"rfpt.A" = {{ init = 2e-5 }}\n'
        "[uncertainty]\n" + "\n".join(lines) + "\n"
    )
    assert cli.main(["tune", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "uncertainty" in err[0]
    assert not (tmp_path / "o").exists()


def test_a_scenario_setting_a_sampled_path_is_refused():
    src = SRC | {"scenarios": [{"name": "heavy", "set": {"plant.J": 2.0}}]}
    with pytest.raises(TuneConfigError, match="set by a scenario"):
        tune.parse_config(src)


def test_shipped_config_is_the_done_when_case():
    """sweeps/tune-robot-arm-robust.toml: the robot arm's RFPT controller, J and mgl uniform
    within +-40 % of the true arm's, 256 held-out draws of another seed, against the nominal."""
    cfg = tune.load_config(ROOT / "sweeps" / "tune-robot-arm-robust.toml")
    unc = cfg.uncertainty
    assert cfg.run.experiment.name == "robot-arm" and cfg.run.controller == "RFPT"
    assert unc.paths == ("plant.J", "plant.mgl") and unc.nominal and unc.resample
    assert [(d.kind, d.a, d.b) for d in unc.distributions] == [
        ("relative", pytest.approx(0.72), pytest.approx(1.68)),
        ("relative", pytest.approx(4.8), pytest.approx(11.2)),
    ]
    assert unc.holdout == 256 and unc.holdout_seed != unc.seed
