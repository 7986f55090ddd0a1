"""Experiment ``ch12-abs``: the required cases' stops against the physical limit, the
``summary.json`` schema and claims, figures, the initial-speed x road sweep, the generic loop.

One :class:`~rfpt_jax.experiments.ch12_abs.runs.Runner` (16 s horizon, one compile per
controller) runs the
six cases the summary must have; measured values (J = 500, 1 ms cycle) are in the comments.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import re
from collections import Counter

import jax
import numpy as np
import pytest

from rfpt_jax.experiments import base, get
from rfpt_jax.experiments import ch12_abs as ch
from rfpt_jax.experiments.ch12_abs import runs as R
from rfpt_jax.outputs import finite_or_none
from rfpt_jax.params import as_arrays

SETTINGS = dataclasses.replace(ch.SETTINGS, horizon=16.0)


@pytest.fixture(scope="module")
def runs():
    runner = R.Runner(SETTINGS)
    out = {name: runner.run(ch.case(name)) for name in ch.REQUIRED_CASES}
    return runner, out


@pytest.fixture(scope="module")
def summ(runs):
    return R.summary(runs[1], SETTINGS)


def test_every_required_case_stops_and_is_measured(summ):
    cases = summ["cases"]
    assert set(ch.REQUIRED_CASES) <= set(cases)
    for name in ch.REQUIRED_CASES:
        c = cases[name]
        assert c["stopped"] and not c["diverged"], name
        for key in ("stop_distance_m", "stop_time_s", "ratio_to_limit"):
            assert isinstance(c[key], float) and math.isfinite(c[key]), (name, key)
        assert c["ratio_to_limit"] == pytest.approx(c["stop_distance_m"] / c["limit_distance_m"])
        assert c["ratio_to_limit"] >= 0.999  # nothing beats the limit


def test_stops_against_the_limit(summ):
    c = summ["cases"]
    # the limit of dry asphalt from 52 m/s with e^{-B4 v}: 241.9 m in 7.95 s, twice the
    # closed form v0^2/(2 mu* g) = 117.8 m with mu* = 1.17
    assert c["ex2"]["limit_distance_m"] == pytest.approx(241.89, abs=0.05)
    assert c["ex2"]["limit_time_s"] == pytest.approx(7.954, abs=0.005)
    assert c["ex2"]["closed_form_m"] == pytest.approx(52.0**2 / (2 * 1.170020 * 9.81), rel=1e-6)
    assert c["ex1"]["limit_distance_m"] == pytest.approx(313.93, abs=0.05)
    assert c["ex1"]["closed_form_m"] is None  # no closed form for a schedule
    assert 1.0 <= c["ex2-ideal-slip"]["ratio_to_limit"] < 1.002  # oracle ~ limit
    assert c["ex2-locked"]["ratio_to_limit"] == pytest.approx(1.532, abs=0.005)
    assert c["ex2"]["stop_distance_m"] == pytest.approx(313.43, abs=0.5)  # 1.296x
    assert c["ex2"]["stop_time_s"] == pytest.approx(10.75, abs=0.02)
    assert c["ex1"]["stop_distance_m"] == pytest.approx(435.3, abs=0.5)  # 1.387x, 15.11 s
    assert c["ex2-rfpt"]["stop_distance_m"] == pytest.approx(306.56, abs=0.5)  # 1.267x
    assert c["ex2-realistic-J"]["stop_distance_m"] == pytest.approx(311.03, abs=0.5)  # 1.286x
    order = ("ex2-ideal-slip", "ex2-rfpt", "ex2", "ex2-locked")
    d = [c[n]["stop_distance_m"] for n in order]
    assert d == sorted(d)
    # the rule does not hold the peak: the wheel locks for a third of the braking
    assert c["ex2"]["mean_mu_over_peak"] == pytest.approx(0.740, abs=0.01)
    assert c["ex2"]["locked_fraction"] == pytest.approx(0.334, abs=0.01)
    assert c["ex2-ideal-slip"]["mean_mu_over_peak"] > 0.995
    assert c["ex2-locked"]["locked_fraction"] > 0.98


def test_summary_schema_claims_and_outputs(runs, summ, tmp_path):
    text = json.dumps(finite_or_none(summ), allow_nan=False)
    back = json.loads(text)
    assert back["experiment"] == "ch12-abs"
    assert len(back["claims"]) == 13  # ex1-rfpt was not run

    def claim(start):
        (c,) = [c for c in back["claims"] if c["claim"].startswith(start)]
        return c

    assert claim("Ex1 stops within the 16 s")["holds"]
    assert not claim("mu is kept high")["holds"]
    assert not claim("the rule comes close to the physical limit")["holds"]
    assert claim("the rule brakes shorter than locked")["holds"]
    assert claim("RFPT (future work 6) realizes")["measured"] < 1e-3  # median jerk error ratio
    assert "physical limit" in back["note"] and "RFPT" in back["note"]
    assert back["mu_checks"]["dry"]["peak_slip"] == pytest.approx(0.170, abs=1e-3)
    assert back["mu_checks"]["dry"]["peak_mu"] == pytest.approx(1.170, abs=1e-3)
    R.write_run(tmp_path / "out", runs[1], SETTINGS)
    names = sorted(p.name for p in (tmp_path / "out").iterdir())
    for f in ("ch12-abs_ex1.png", "ch12-abs_ex2.png", "ch12-abs_ex2_realistic-J.png",
              "ch12-abs_jerk.png", "ch12-abs_ratios.png", "ch12-abs_mu.png", "summary.json",
              "trajectories.npz"):  # fmt: skip
        assert f in names
    disk = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert disk["cases"]["ex2"]["stop_distance_m"] == summ["cases"]["ex2"]["stop_distance_m"]


COMPILING = re.compile(r"Compiling (jit\(\w+\))")


def test_a_cases_signals_are_one_program_per_cycle_count(runs, caplog):
    """A case's per-cycle signals (:func:`R.trajectory_series`) and its metrics
    (:func:`R.case_metrics`) compile one program for a new cycle count (the stop's, on the
    final state, is the fixture's), not a kernel per operation: computed op by op, they and
    the module's other post-processing were 164 compiles in every ``rfpt run ch12-abs``
    (issue 26).  The numbers are those of the fixture's run over the same cycles."""
    runner, out = runs
    run = out["ex2"]
    n = 1234  # a cycle count no other test compiles for
    head = jax.tree.map(lambda a: a[:n], run.result.trajectory)
    cut = run.result._replace(trajectory=head, final_state=run.result.trajectory.states[n])
    p = as_arrays(run.params)
    with caplog.at_level(logging.WARNING), jax.log_compiles(True):
        series = R.trajectory_series(cut, p, SETTINGS.dt_cycle)
        R.case_metrics(run.case, p, run.params, cut, series, SETTINGS, runner.limit(p))
    compiled = Counter(
        m.group(1) for r in caplog.records if (m := COMPILING.search(r.getMessage()))
    )
    assert compiled == {"jit(_plant_series)": 1}, compiled  # the stop's shapes are the fixture's
    assert set(series) == set(run.series)
    for k, v in series.items():
        np.testing.assert_allclose(v, run.series[k][:n], rtol=1e-12, atol=1e-12, err_msg=k)


def test_sweep_point_equals_single_run(runs, tmp_path):
    from rfpt_jax import sweep

    cfg = sweep.parse_config(
        {
            "experiment": "ch12-abs",
            "controller": "rule",
            "horizon": 6.0,
            "dt_cycle": 1e-3,
            "substeps": 4,
            "grid": {
                "initial_state.v": {"values": [8.0, 15.0]},
                "plant.road": {"values": [0.0, 1.0]},
            },
        }
    )
    import xarray as xr

    disk = xr.open_zarr(sweep.run_sweep(cfg, tmp_path / "sw", chunk=4).store).load()
    assert dict(disk.sizes) == {"initial_state.v": 2, "plant.road": 2}
    assert bool(disk["stop_distance_m"].notnull().all())  # every point stopped
    point = disk.sel({"initial_state.v": 15.0, "plant.road": 1.0})
    runner, _ = runs  # a 16 s run: the state is frozen at the stop, so the horizon does not matter
    single = runner.run(
        base.Case("x", "v0 = 15, wet", {"initial_state.v": 15.0, "plant.road": 1.0}, ("rule",))
    ).metrics
    assert float(point["stop_distance_m"]) == pytest.approx(single["stop_distance_m"], rel=1e-9)
    assert float(point["limit_distance_m"]) == pytest.approx(single["limit_distance_m"], rel=1e-9)
    assert float(point["ratio_to_limit"]) > 1.0


def test_sweep_configs_are_valid_for_rfpt_sweep():
    from pathlib import Path

    from rfpt_jax.sweep import load_config

    root = Path(__file__).parent.parent / "sweeps"
    for name in ("ch12-abs-v0-road.toml", "ch12-abs-v0-road-rfpt.toml"):
        cfg = load_config(root / name)
        assert [a.path for a in cfg.axes] == ["initial_state.v", "plant.road"]
        assert cfg.size == 21


def test_generic_loop_runs_the_experiment():
    exp = get("ch12-abs")
    settings = dataclasses.replace(exp.settings, horizon=0.2)
    run = base.simulate_controller(exp, "rule", exp.params, settings)
    m = run.metrics
    assert not m["diverged"] and m["window_samples"] == 200
    assert 0.0 < m["rms_mu_deficit"] <= 1.0  # the slip is still building up
    # 'brake more' for 0.2 s: Kb Pb = tau^ J Dw_max + J Dw_max t x 0.730 (the held-pressure
    # factor of the model torque, see test_abs_control)
    t = 0.199
    assert m["max_abs_u"] == pytest.approx((0.0015 * 5e4 + 5e4 * t * 0.730) / 0.1, rel=0.02)


def test_generic_sweep_stores_stopping_distance(tmp_path):
    # `rfpt sweep` on ch12 records the experiment's final-state metrics and reports them
    from rfpt_jax import sweep
    from rfpt_jax.sweep import report as sweep_report

    cfg = sweep.parse_config(
        {
            "experiment": "ch12-abs",
            "controller": "rule",
            "horizon": 12.0,
            "dt_cycle": 1e-3,
            "substeps": 4,
            "grid": {"initial_state.v": {"values": [10.0]}, "plant.road": {"values": [0.0]}},
        }
    )
    plan = sweep.run_sweep(cfg, tmp_path / "sw", chunk=4)
    import xarray as xr

    ds = xr.open_zarr(plan.store).load()
    ratio = float(ds.ratio_to_limit.values[0, 0])
    dist = float(ds.stop_distance_m.values[0, 0])
    assert 1.0 < ratio < 2.0  # the rule stops longer than the physical limit, not absurdly
    assert dist == pytest.approx(ratio * float(ds.limit_distance_m.values[0, 0]), rel=1e-12)
    assert 5.0 < dist < 15.0  # 10 m/s on dry: the limit is ~4-5 m, the rule ~8 m
    sweep_report.write_report(plan.out)
    assert (plan.out / "ratio_to_limit.png").exists()
