"""Experiment ch11-traffic: schedules, the closed loop with C1/C2, summary and figures.

CI runs 0.67 h (one Ex1 level of ``q0``) with a constant nominal, where the expected numbers
are sharp: C1-exact's error is the fit's bias, C1-approx's the model's, and C2's decays at
the rate G2's linearization predicts.  The full 6 h case matrix and its claims are ``slow``.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import logging
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rfpt_jax import cli
from rfpt_jax.experiments import EXPERIMENTS, get, register, registry
from rfpt_jax.experiments import ch11_traffic as ch
from rfpt_jax.experiments.ch11_traffic import stationary as ts
from rfpt_jax.params import as_arrays
from rfpt_jax.plants.traffic import R2_MAX, TRUE_PARAMS

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
CONSTANT = {**ch.PARAMS, "nominal": {**ch.PARAMS["nominal"], "amp": 0.0}}
SHORT_CASES = (
    ch.matrix_case(1, "exact", "C1", ch.DT_SLOW),
    ch.matrix_case(1, "approx", "C1", ch.DT_SLOW),
    ch.matrix_case(1, "approx", "C2", ch.DT_FAST),
)


@pytest.fixture(scope="module")
def short():
    return ch.run_cases(CONSTANT, SHORT_CASES, horizon=0.672, window=(0.1, 0.672))


def test_registered():
    exp = get("ch11-traffic")
    assert set(exp.controllers) == {"C1-exact", "C2-exact", "C1-approx", "C2-approx"}
    assert exp.settings.dt_cycle == 0.028 and exp.settings.substeps == 50
    assert exp.settings.n_cycles == 215  # 215 x 100.8 s = 6.02 h
    assert ch.HORIZON[ch.DT_FAST] == pytest.approx(6.0)
    assert exp.params["rfpt"]["G2"] == {"A": 5e-12, "B": 1.0, "K": -1e10}
    assert len(ch.ALL_CASES) == 16 and len({c.name for c in ch.ALL_CASES}) == 16


def test_schedules():
    p = {"scenario": jnp.asarray(1.0)}
    q = [float(ch.inflow(t, p)) for t in (0.0, 0.699, 0.7, 1.4, 5.99, 6.3, 9.0)]
    assert q == [400.0, 400.0, 500.0, 300.0, 450.0, 350.0, 350.0]
    # on both cycle grids the steps fall on a cycle start (t = 25 x 100.8 s = 252 x 10 s)
    assert float(ch.inflow(25 * ch.DT_SLOW, p)) == 500.0
    assert float(ch.inflow(252 * ch.DT_FAST, p)) == 500.0
    p2 = {"scenario": jnp.asarray(2.0)}
    assert float(ch.inflow(0.0, p2)) == pytest.approx(300.0)
    assert float(ch.inflow(3.0, p2)) == pytest.approx(500.0)
    assert float(ch.inflow(1.5, p2)) == pytest.approx(400.0)
    par = {**ch.PARAMS, "plant": {**ch.PARAMS["plant"], "scenario": 1.0}}
    assert float(ch.nominal_emission(0.75, par)) == pytest.approx(8.8e6)
    par2 = {**par, "plant": {**par["plant"], "scenario": 2.0}}
    assert float(ch.nominal_emission(1.5, par2)) == pytest.approx(7.2e6)


def test_nominal_is_reachable_by_the_plant_but_the_thesis_range_is_not():
    """E_f^d must lie between E_f(q0, 0) and E_f(q0, 522) of the true road at every t."""
    P = {k: jnp.asarray(v, dtype=float) for k, v in TRUE_PARAMS.items()}
    coef = ts.emission_fit(P)
    t = np.linspace(0.0, 6.02, 400)
    for ex in (1, 2):
        par = as_arrays(ch.case_params(ch.PARAMS, ex, "exact"))
        q0 = np.asarray(ch.inflow(t, par["plant"]))
        Ed = np.asarray(ch.nominal_emission(t, par))
        lo = np.asarray(ts.eval_fit(coef, q0, 0.0))
        hi = np.asarray(ts.eval_fit(coef, q0, R2_MAX))
        assert (Ed - lo).min() > 7e5 and (hi - Ed).min() > 7e5, ex
    # the thesis's 1.1e7-1.3e7 (Fig. 11.9) is out of reach at q0 = 300 on the printed road ...
    assert float(ts.eval_fit(coef, 300.0, R2_MAX)) < 1.0e7
    # ... and within reach on the x1.2 road (the other reading, PLANT_SCALED_PARAMS)
    scaled = ch.PLANT_SCALED_PARAMS["plant"]
    pa = {k: jnp.asarray(scaled[k], dtype=float) for k in TRUE_PARAMS}
    ca = ts.emission_fit(pa)
    assert float(ts.eval_fit(ca, 300.0, R2_MAX)) > 1.4e7
    assert float(ts.eval_fit(ca, 500.0, 0.0)) < 1.0e7


def test_a_runs_signals_are_one_program_per_length(short, caplog):
    """``E_f^d``, ``E_f`` and ``q0`` along a run (``runs._signals``) are one compiled program
    per run length, not a kernel per operation (issue 26), with the values of the op-by-op
    functions."""
    from rfpt_jax.experiments.ch11_traffic import runs
    from rfpt_jax.plants.traffic import emission_factor

    recs = list(short.values())
    for rec in recs:
        pa = as_arrays(rec["params"])
        np.testing.assert_allclose(rec["E_f_d"], ch.nominal_emission(rec["t"], pa), rtol=1e-13)
        E = np.asarray(emission_factor(jnp.asarray(rec["states"])))
        np.testing.assert_allclose(rec["error"], rec["E_f_d"] - E, rtol=1e-12, atol=1e-6)
        np.testing.assert_array_equal(rec["q0"], np.asarray(ch.inflow(rec["t"], pa["plant"])))
    n = 11  # a run length no other test compiles
    with caplog.at_level(logging.WARNING), jax.log_compiles(True):
        for rec in recs:
            runs._signals(rec["t"][:n], rec["states"][:n], as_arrays(rec["params"]))
    compiled = [r.getMessage() for r in caplog.records if "Compiling" in r.getMessage()]
    assert len(compiled) == 1 and "jit(_signals)" in compiled[0], compiled


def test_short_runs_are_physical(short):
    for name, rec in short.items():
        assert not rec["diverged"] and rec["solver_failures"] == 0, name
        assert rec["min_density"] > 2.0 and rec["min_speed"] > 100.0, name
        assert rec["r2"].min() >= 0.0 and rec["r2"].max() <= R2_MAX, name
        assert np.all(rec["q0"] == 400.0)
        assert rec["error"].shape == rec["t"].shape
        assert rec["error_dense"].shape == (50 * len(rec["t"]),)


def test_c1_exact_error_is_the_fit_bias(short):
    rec = short["Ex1/C1-exact/100.8s"]
    e = rec["error"][rec["t"] >= 0.1]
    # settled: the error is constant, positive, 1.3e3 (0.017% of E_f^d): the cubic fit's bias
    assert np.ptp(e) < 1.0
    assert float(e.mean()) == pytest.approx(1330.8, abs=1.0)
    assert rec["sampled"]["share_one_sign"] == 1.0
    # the same number from the stationary map: E_f^d minus the true E_f at C1's ramp flow
    P = {k: jnp.asarray(v, dtype=float) for k, v in TRUE_PARAMS.items()}
    x = ts.stationary_point(400.0, rec["r2"][-1], P).state
    assert 8.0e6 - float(x[2] * x[6] ** 3) == pytest.approx(float(e[-1]), rel=1e-6)


def test_c1_approx_is_biased_by_the_model(short):
    rec = short["Ex1/C1-approx/100.8s"]
    st = rec["sampled"]
    # the x1.2 model predicts E_f ~1.5x too high, so C1 lets too few cars in: E_f ~ 31% low
    assert st["mean"] == pytest.approx(2.4909e6, rel=1e-3)
    assert st["share_one_sign"] == 1.0
    assert st["mean"] / abs(short["Ex1/C1-exact/100.8s"]["sampled"]["mean"]) > 1000.0
    assert rec["r2"][-1] == pytest.approx(29.29, abs=0.05)  # exact C1 uses 251.5 veh/h
    assert short["Ex1/C1-exact/100.8s"]["r2"][-1] == pytest.approx(251.49, abs=0.02)


def test_c2_converges_at_the_rate_of_g2(short):
    rec = short["Ex1/C2-approx/10s"]
    e = rec["error"]
    assert e[0] == pytest.approx(short["Ex1/C1-approx/100.8s"]["error"][0], rel=1e-12)
    assert abs(e[-1]) < 1e-3 * abs(e[1])  # 2.8e6 -> 6e2 in 0.67 h
    ratio = e[150:200] / e[149:199]
    assert np.ptp(ratio) < 1e-3
    # linearized G2 (4.8): 1 + (r + K) A B f', f' = true / fitted dE_f/dr2 at the operating r2
    P = {k: jnp.asarray(v, dtype=float) for k, v in TRUE_PARAMS.items()}
    r2 = float(rec["r2"][-1])
    x = ts.stationary_point(400.0, r2, P).state
    dx = ts.dstate_dr2(x, 400.0, r2, P)
    dE_true = float(dx[2] * x[6] ** 3 + 3.0 * x[2] * x[6] ** 2 * dx[6])
    model = {k: jnp.asarray(v, dtype=float) for k, v in ch.PARAMS["model"].items()}
    coef = ts.emission_fit(model)
    dE_fit = float(jax.grad(lambda r: ts.eval_fit(coef, 400.0, r))(r2))
    r = float(rec["r"][-1, 0])
    predicted = 1.0 + (r - 1e10) * 5e-12 * dE_true / dE_fit
    assert predicted == pytest.approx(0.9685, abs=1e-3)
    assert float(ratio.mean()) == pytest.approx(predicted, abs=5e-3)  # measured 0.9658
    # it converges to the fixed point: the true E_f equals E_f^d, r2 ~ exact C1's ramp flow
    assert r2 == pytest.approx(short["Ex1/C1-exact/100.8s"]["r2"][-1], abs=0.5)


def test_error_stats_and_claims_logic():
    t = np.linspace(0.0, 6.0, 601)
    st = ch.error_stats(t, np.where(t < 3.0, 2.0, -1.0), (0.5, 6.0))
    # t = 0.50 ... 6.00 in steps of 0.01: 551 samples, 250 of them before t = 3
    assert st["samples"] == 551
    assert st["share_positive"] == pytest.approx(250 / 551)
    assert st["share_one_sign"] == pytest.approx(301 / 551)
    assert st["mean"] == pytest.approx((250 * 2.0 - 301) / 551)

    def rec(ex, model, c, dt, e):
        return {"case": ch.matrix_case(ex, model, c, dt), "dense": ch.error_stats(t, e)}

    s, f = ch.DT_SLOW, ch.DT_FAST
    biased = 1e3 + np.sin(t)
    osc = 1e4 * np.sin(3 * t)
    recs = {
        r["case"].name: r
        for r in (
            rec(1, "exact", "C1", s, biased),
            rec(1, "approx", "C1", s, 10 * biased),
            rec(1, "exact", "C2", s, osc),
            rec(1, "approx", "C2", s, 1.5 * osc),
            rec(1, "approx", "C2", f, 0.1 * osc),
        )
    }
    got = {c["claim"].split(" (")[0].split(";")[0]: c for c in ch.case_claims(recs)}
    sign = got["Ex1, exact: C1's error keeps one sign the great majority of the time"]
    assert (sign["holds"], sign["measured"], sign["kind"]) == (True, 1.0, "thesis")
    assert got["Ex1, exact: C2's error oscillates around zero"]["holds"]
    ratio = got["Ex1: approximate parameters make C1 ten times worse"]  # Ex1 C1-approx: a check
    assert ratio["holds"] and ratio["measured"] == pytest.approx(10.0)
    assert ratio["kind"] == "check" and ratio["rule"] == "7.5 ≤ C1-approx/C1-exact ≤ 13.33"
    c2 = got["Ex1, approx: 10 s sampling reduces C2's error significantly"]
    assert c2["holds"] and c2["measured"] == pytest.approx(0.1 / 1.5)
    assert c2["kind"] == "check"  # the thesis samples at 10 s only in Ex2
    # Fig. 11.7's caption: C1's "permanent error component" (the sign share) and "a slight
    # increase" from the approximation (1 < C2-approx/C2-exact <= 4/3: 1.5 is more than slight)
    shifted = got["Ex1: with C1 there is a permanent error component, strongly shifted"]
    assert (shifted["holds"], shifted["measured"], shifted["kind"]) == (True, 1.0, "thesis")
    slight = got["Ex1: the parameter approximation results in a slight increase in C2's error"]
    assert slight["measured"] == pytest.approx(1.5) and not slight["holds"]
    assert slight["rule"] == "1 < C2-approx/C2-exact ≤ 1.333"


def test_cli_run_and_extend_outputs(short, tmp_path, capsys, monkeypatch):
    # `rfpt run` calls the experiment's extend hook; here with the short case records
    exp = EXPERIMENTS["ch11-traffic"]
    assert exp.extend is not None and exp.time_unit == "h"
    quick = functools.partial(ch.extend_outputs, records=short, sweep=False, plant_scaled=False)
    monkeypatch.setattr(registry, "_REGISTERED", dict(registry._REGISTERED))  # undone after
    register(dataclasses.replace(exp, extend=quick), replace=True)
    out = tmp_path / "run"
    argv = ["run", "ch11-traffic", "--out", str(out), "--horizon", "0.28", "--controllers"]
    assert cli.main([*argv, "C1-exact", "--set", "sim.window_start=0.1"]) == 0
    assert "dt_cycle=0.028 h" in capsys.readouterr().out
    summary = json.loads((out / "summary.json").read_text())
    m = summary["controllers"]["C1-exact"]
    assert not m["diverged"] and m["window_samples"] == 6  # t_n = 0.112 ... 0.252 h
    assert m["rms_e_Ef"] < 1e5  # the sine's one-cycle lag and the fit bias, ~3e4
    assert (out / "ch11_eigenvalues.png").exists()  # written by the hook into the run's dir
    st = summary["stationary"]
    assert len(st["q0"]) == 16 and len(st["r2"]) == 30
    assert np.asarray(st["state"]).shape == (16, 30, 7)
    for key in ("E_f", "residual", "max_real_eig", "rho5", "physical"):
        assert np.asarray(st[key]).shape == (16, 30), key
    assert max(map(max, st["residual"])) < 1e-9
    assert summary["stability"]["max_real_eig_per_h"] == pytest.approx(-78.095, abs=1e-2)
    jac = summary["jacobian_11_28"]
    assert jac["max_rel_diff_printed_entries_as_intended"] < 1e-12
    assert [e["entry"] for e in jac["marked_in_11_27_but_not_given_in_11_28"]] == [
        "A26",
        "A72",
        "A74",
        "A77",
    ]
    assert jac["printed_entries"]["A52"]["max_rel_diff_literal_tau2"] > 200.0
    fits = summary["fits"]["errors"]
    assert fits["E_f"]["two_stage_off_grid"]["max_rel"] < 5e-3
    assert summary["inverse"]["fit_is_increasing"]
    assert summary["inverse"]["round_trip_max_abs_veh_per_h"] < 1e-8
    assert set(summary["cases"]) == {c.name for c in SHORT_CASES}
    claims = {c["claim"]: c for c in summary["claims"]}
    assert any(k.startswith("all stationary solutions") and v["holds"] for k, v in claims.items())
    json.dumps(summary, allow_nan=False)  # JSON-clean
    for name in ("ch11_fits", "ch11_coefficients", "ch11_eigenvalues", "ch11_ex1_errors"):
        assert (out / f"{name}.png").read_bytes()[:8] == PNG_MAGIC, name
    assert math.isfinite(summary["cases"]["Ex1/C1-exact/100.8s"]["dense"]["rms"])


@pytest.mark.slow
def test_full_case_matrix_claims():
    """The 6 h matrix; measured values as of this implementation (docs/ch11-traffic.md)."""
    recs = ch.run_cases()
    claims = {c["claim"].split(" (")[0].split(";")[0]: c for c in ch.case_claims(recs)}
    for ex in (1, 2):
        sign = f"Ex{ex}, {{}}: C1's error keeps one sign the great majority of the time"
        assert not claims[sign.format("exact")]["holds"]
        assert claims[sign.format("approx")]["holds"]
        for model in ("exact", "approx"):
            assert claims[f"Ex{ex}, {model}: C2's error oscillates around zero"]["holds"]
            assert claims[f"Ex{ex}, {model}: 10 s sampling reduces C2's error significantly"][
                "holds"
            ]
        c1 = claims[f"Ex{ex}: approximate parameters make C1 ten times worse"]
        assert not c1["holds"] and 40.0 < c1["measured"] < 70.0
        c2 = claims[f"Ex{ex}: approximate parameters increase C2's error, but not significantly"]
        assert c2["holds"]
    for rec in recs.values():
        assert not rec["diverged"] and rec["min_density"] > 0.0 and rec["min_speed"] > 0.0
