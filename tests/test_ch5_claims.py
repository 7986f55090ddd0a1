"""Thesis ch. 5 claims as numbers, on horizons short enough for CI (the full runs are in
``scripts/reproduce_thesis.py``; measured full-length values in ``docs/ch5-*.md``).

* ch5-chua (10 s, window [2, 10] s): every claim holds, as on 50 s.
* ch5-fhn (8 s, window [3, 8] s): on this short horizon PD (C1) is still in its slow transient
  and RFPT (C2) is at about 0.4 of it, the thesis's "one third".  On the full 30 s run with the
  window [5, 30] s C1 has settled and the steady-state ratio is 1.36 (clean) / 0.73
  (disturbed): the claim does not hold in steady state (C2's residual error is its one-cycle
  delay, proportional to dt_cycle).
* ch5-fhn-noise (3 s): C1 is unstable at Lambda = 0.2542 (it diverges at 8.35 s on the full
  run); filter F1 is best under noise; the unfiltered noisy run drifts away (a bias of the RFPT
  map under noise, growing as sigma^2) instead of converging.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rfpt_jax.experiments import base, get
from rfpt_jax.params import set_path


def _run(name, horizon, window_start):
    exp = get(name)
    settings = dataclasses.replace(exp.settings, horizon=horizon, window_start=window_start)
    flat = {
        (c, case): base.simulate_controller(
            exp, c, base.run_params(exp, exp.params, case), settings
        )
        for c, case in base.planned_runs(exp)
    }
    return flat, base.summary(exp, base.nest(exp, flat), settings)


def _m(summ, c, case):
    return summ["controllers"][c]["cases"][case]


def _claims(summ):
    return [(c["holds"], c["measured"]) for c in summ["claims"]]


# ------------------------------------------------------------------------------ ch5-chua


@pytest.fixture(scope="module")
def chua():
    return _run("ch5-chua", 10.0, 2.0)[1]


def test_chua_summary_schema(chua):
    assert set(chua["controllers"]) == {"C1", "C2"}
    for c in ("C1", "C2"):
        assert set(chua["controllers"][c]) == {"cases"}
        assert set(chua["controllers"][c]["cases"]) == {"Lambda=2", "Lambda=10"}
        for case in ("Lambda=2", "Lambda=10"):
            m = _m(chua, c, case)
            assert not m["diverged"] and m["window_samples"] == 800
            assert set(chua["timing_s"][c][case]) == {"compile", "run"}
    assert chua["cases"]["Lambda=10"]["overrides"] == {"kinematic.Lambda": 10.0}
    assert chua["cases"]["Lambda=2"]["controllers"] == ["C1", "C2"]


def test_chua_claims(chua):
    c1, c2 = _m(chua, "C1", "Lambda=2"), _m(chua, "C2", "Lambda=2")
    c1_10 = _m(chua, "C1", "Lambda=10")
    assert c1["rms_e_vC2"] / c2["rms_e_vC2"] > 10.0  # ~12.7 (10 s), ~12.0 (50 s)
    assert 0.1 < c1_10["rms_e_vC2"] / c1["rms_e_vC2"] < 0.5  # ~0.24: Lambda = 10 helps C1 ...
    assert 2.0 < c1_10["rms_e_vC2"] / c2["rms_e_vC2"] < 4.0  # ~3.0: ... but not to C2's level
    assert c2["rms_response_error"] / c1["rms_response_error"] < 0.05  # ~0.015
    # G2's contraction: |G'| = |1 + A K B f'| = |1 - 1e-4 * 1e4 * C2^/C2~| = 0.25
    assert c2["max_abs_dG"] == pytest.approx(0.25, abs=2e-3)
    # the thesis's words: "far better" (C2/C1 <= 1/10), "better" (< 1), "similar performance
    # ... cannot be achieved" (> 4/3), "almost one straight line" (<= 1/10), and the two
    # things "reduced considerably" says (<= 1/2): the responses' differences, the error
    # Fig. 5.6's caption "reduced significantly" (<= 1/2), "does not reach the results" of
    # ch. 5.3 (> 4/3) and ch. 5.4's "a poorly adjusted controller combined with RFPT
    # outperforms a well set controller" (C2(2)/C1(10) < 1)
    assert [h for h, _ in _claims(chua)] == [True] * 9
    measured = [v for _, v in _claims(chua)]
    assert measured[6] == measured[0] and measured[7] == measured[2]
    assert measured[8] == pytest.approx(1.0 / measured[2], rel=1e-12)
    assert measured[0] == pytest.approx(c2["rms_e_vC2"] / c1["rms_e_vC2"], rel=1e-12)
    assert measured[4] == pytest.approx(
        c2["rms_response_error"] / c1["rms_response_error"], rel=1e-12
    )
    assert measured[5] == measured[0]


# ------------------------------------------------------------------------------ ch5-fhn


@pytest.fixture(scope="module")
def fhn():
    return _run("ch5-fhn", 8.0, 3.0)[1]


def test_fhn_short_horizon_ratios(fhn):
    r = {
        case: _m(fhn, "C2", case)["rms_e1"] / _m(fhn, "C1", case)["rms_e1"]
        for case in ("clean", "disturbed")
    }
    assert 0.3 < r["clean"] < 0.55  # 0.43; full run, steady state: 1.36
    assert 0.3 < r["disturbed"] < 0.55  # 0.40; full run, steady state: 0.73
    # the realized y1'' follows the desired one about three times closer with RFPT
    for case in ("clean", "disturbed"):
        rr = _m(fhn, "C2", case)["rms_response_error"] / _m(fhn, "C1", case)["rms_response_error"]
        assert 0.2 < rr < 0.45  # 0.29 / 0.38
    # G2's contraction with f' = 1: |G'| = 1 - 5e-7 * 1e6 = 0.5
    assert _m(fhn, "C2", "clean")["max_abs_dG"] == pytest.approx(0.5, abs=1e-3)
    assert _m(fhn, "C2", "clean")["rms_e1_transient"] is not None
    holds = [h for h, _ in _claims(fhn)]
    # "to its one third" (1/4..4/9): 0.43 and 0.40 on this horizon; "almost one single line"
    # (<= 1/10) misses at 0.29; "better" (< 1) holds; #2, #3 are checks
    assert [holds[i] for i in (0, 1, 4, 5)] == [True, True, False, True]
    assert [c["kind"] for c in fhn["claims"]] == ["thesis"] * 2 + ["check"] * 2 + ["thesis"] * 4
    # "the error achieved by C1 is reduced when RFPT is used" (#6): the larger of the two
    # cases' C2/C1, so both must be below 1 (0.43 here; 1.36 without disturbance in full)
    assert fhn["claims"][6]["measured"] == pytest.approx(max(r.values()), rel=1e-12)
    assert holds[6] and fhn["claims"][6]["rule"] == "max C2/C1 < 1"
    # ch. 5.4's "significantly increased" (#7): the same ratio, <= 1/2 (0.43 on this horizon)
    assert fhn["claims"][7]["measured"] == fhn["claims"][6]["measured"]
    assert holds[7] and fhn["claims"][7]["rule"] == "max C2/C1 ≤ 0.5"


# ------------------------------------------------------------------------------ ch5-fhn-noise


@pytest.fixture(scope="module")
def noise():
    return _run("ch5-fhn-noise", 3.0, 0.0)


def test_fhn_noise_cases(noise):
    _, summ = noise
    m = {case: _m(summ, "C2", case) for case in ("clean", "noise", "F1", "noise-F1", "noise-F2")}
    assert not any(v["diverged"] for v in m.values())
    # F1 without noise leaves the tracking error unchanged (1e-4 relative) ...
    assert m["F1"]["rms_e1"] == pytest.approx(m["clean"]["rms_e1"], rel=1e-3)
    # ... but its lag makes the realized response miss the desired one far more (~160x)
    assert m["F1"]["rms_response_error"] > 50 * m["clean"]["rms_response_error"]
    # under noise: F1 < F2 < no filter, for the tracking and for the response error
    for key in ("rms_e1", "rms_response_error"):
        assert m["noise-F1"][key] < m["noise-F2"][key] < m["noise"][key], key
    assert m["noise-F1"]["rms_e1"] < 1.1 * m["clean"]["rms_e1"]  # F1 removes almost all of it
    assert m["noise"]["max_abs_e1"] > 10 * m["clean"]["max_abs_e1"]  # ~21x after 3 s
    # C1 (plain PD) is unstable at Lambda = 0.2542 with this model: its error grows
    c1 = _m(summ, "C1", "clean")
    assert c1["max_abs_e1"] > 10 * m["clean"]["max_abs_e1"]
    holds = [h for h, _ in _claims(summ)]
    # "very high (10000%)" (75..133x): ~21x after 3 s misses; "converges to zero" misses; "does
    # not differ" (F1's response error, 3/4..4/3) misses; F1 best, significantly better than
    # F2, best response, and "the filter improves the results in every case" hold
    assert {i: holds[i] for i in (1, 2, 4, 5, 6, 7, 9)} == {
        1: False, 2: False, 4: False, 5: True, 6: True, 7: True, 9: True
    }  # fmt: skip
    # Fig. 5.4's caption, "Controller C_2 brings the best results" (#10): C2's clean response
    # error against the best of C1's and every other panel of the figure
    key = "rms_response_error"
    others = [c1[key]] + [m[c][key] for c in ("noise", "F1", "noise-F1", "noise-F2")]
    best = summ["claims"][10]
    assert best["measured"] == pytest.approx(m["clean"][key] / min(others), rel=1e-12)
    assert best["rule"] == "C2 clean / best other < 1" and holds[10] == (best["measured"] < 1)


def test_fhn_noise_bias_grows_with_sigma_squared(noise):
    """The unfiltered noisy run drifts because the RFPT map ``r + tanh(A h)(r + K)`` multiplies
    two correlated noisy quantities: the drift of the error away from the clean run scales as
    ``sigma^2`` (a linear effect would average out)."""
    exp = get("ch5-fhn-noise")
    settings = dataclasses.replace(exp.settings, horizon=3.0, window_start=0.0)  # as compiled
    p = base.run_params(exp, exp.params, "noise")

    def final_error(sigma):
        q = set_path(p, "sensing.noise_std", sigma)
        x = np.asarray(base.simulate_controller(exp, "C2", q, settings).result.final_state)
        return x[0] - x[2]

    clean = final_error(0.0)
    d1, d2 = final_error(5e-7) - clean, final_error(1e-6) - clean
    assert abs(d2) > 1e-3
    assert d2 / d1 == pytest.approx(4.0, rel=0.25)
