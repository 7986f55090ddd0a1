"""Thesis ch. 6 (two Duffing systems, controllers C1-C6) claims as numbers.

CI runs a 10 s horizon with the window [5 s, 10 s]; the full 50 s reproduction of the thesis
setting is marked ``slow``.  Two thesis claims do not reproduce with this implementation:

* "C4 is about 50% better than C5/C6": measured C4/C6 ~ 1.0 (0.97 on 50 s);
* "C2 fails": C2 (MRAC without RFPT, gamma = 1) neither diverges nor tracks worse than C3; it is
  ~1000x better than C3.

For those the measured facts are asserted as regression numbers, not the thesis's claim.
"""

from __future__ import annotations

import dataclasses
import math

import pytest

from rfpt_jax import controllers as ctl
from rfpt_jax import kinematic
from rfpt_jax.experiments import base, get
from rfpt_jax.experiments import ch6_duffing as ch6
from rfpt_jax.params import set_path
from rfpt_jax.plants.duffing import Duffing

EXP = get("ch6-duffing")
NAMES = ("C1", "C2", "C3", "C4", "C5", "C6")
#: the first five claims of EXP.claims (C4 against the better of C5 and C6: "compared to the
#: other methods"); the claims of Figs. 6.5-6.8 follow
CLAIM_RATIOS = ("C3/C6", "C5/C6", "C4/C5|C6", "C2/C3", "C1/C3")


def _run_all(settings):
    runs = {n: base.simulate_controller(EXP, n, EXP.params, settings) for n in NAMES}
    return runs, base.summary(EXP, runs, settings)


def _ratio(metrics, pair):
    a, b = pair.split("/")
    return metrics[a]["rms_e1"] / min(metrics[c]["rms_e1"] for c in b.split("|"))


@pytest.fixture(scope="module")
def short():
    settings = dataclasses.replace(EXP.settings, horizon=10.0, window_start=5.0)
    return _run_all(settings)


def test_short_runs_are_healthy(short):
    _, summ = short
    assert summ["window"] == [5.0, 10.0]
    for name in NAMES:
        m = summ["controllers"][name]
        assert not m["diverged"], name
        assert m["diverged_at_s"] is None
        assert m["solver_failures"] == 0
        assert m["window_samples"] == 5000  # t_n = 5.000 ... 9.999
        assert math.isfinite(m["rms_e1"]) and m["rms_e1"] <= m["max_abs_e1"]


def test_c6_beats_c3_by_two_orders(short):
    m = short[1]["controllers"]
    assert _ratio(m, "C3/C6") > 100.0  # measured ~2.9e3 (10 s), ~2.1e3 (50 s)
    assert m["C6"]["rms_e1"] < 1e-3


def test_c5_close_to_c6(short):
    assert 1.0 / 3.0 <= _ratio(short[1]["controllers"], "C5/C6") <= 3.0  # ~0.85 (10 s)


def test_c1_better_than_c3(short):
    assert _ratio(short[1]["controllers"], "C1/C3") < 1.0  # ~0.21 (10 s), ~0.17 (50 s)


def test_c4_not_50_percent_better_than_c6(short):
    # Thesis: "C4 about 50% better than C5/C6".  Does NOT reproduce: C4 ~ C6 (1.01 on 10 s).
    assert 0.8 < _ratio(short[1]["controllers"], "C4/C6") < 1.2


def test_c2_does_not_fail(short):
    # Thesis: "C2 fails".  Does NOT reproduce: C2 stays bounded and beats C3 by ~1e3.
    m = short[1]["controllers"]
    assert not m["C2"]["diverged"]
    assert _ratio(m, "C2/C3") < 0.01  # ~7e-4 (10 s), ~6e-4 (50 s)


def test_summary_claims_match_metrics(short):
    summ = short[1]
    claims = summ["claims"]
    assert len(claims) == len(EXP.claims) == 17
    for c, pair in zip(claims, CLAIM_RATIOS, strict=False):
        assert c["measured"] == pytest.approx(_ratio(summ["controllers"], pair), rel=1e-12)
    # the thesis's words: C3/C6 >= 100 ("more than two orders"), 3/4 <= C5/C6 <= 4/3
    # ("similar"; ~0.85 on 10 s), C4 0.375..0.667 of the better other ("an additional 50%";
    # C4/C5 ~ 1.2), C2/C3 > 1 ("cannot be achieved"), C1/C3 < 1 ("more accurate")
    assert [c["holds"] for c in claims[:5]] == [True, True, False, False, True]
    assert all(c["kind"] == "thesis" for c in claims)
    # the captions of Figs. 6.3 and 6.8 (#12, #13): the text's claims #4 (C1/C3 on x1-y1) and
    # #9 (C5/C6 on the response error) measured again, each its own sentence and quote
    assert claims[12]["measured"] == pytest.approx(_ratio(summ["controllers"], "C1/C3"), rel=1e-12)
    assert claims[13]["measured"] == claims[9]["measured"]
    assert claims[12]["quote"] != claims[4]["quote"] and claims[13]["quote"] != claims[9]["quote"]
    assert (claims[12]["rule"], claims[13]["rule"]) == ("C1/C3 < 1", "0.75 ≤ C5/C6 ≤ 1.333")
    # Fig. 6.5's caption (#14): C1/C3 on the response error; the introduction's and ch. 6.3's
    # C4 claims (#15, #16): #2's ratio under "better" (< 1) and "considerably" (<= 1/2)
    resp = {c: summ["controllers"][c]["rms_response_error"] for c in ("C1", "C3")}
    assert claims[14]["measured"] == pytest.approx(resp["C1"] / resp["C3"], rel=1e-12)
    assert claims[15]["measured"] == claims[16]["measured"] == claims[2]["measured"]
    assert (claims[15]["rule"], claims[16]["rule"]) == (
        "C4/best of C5, C6 < 1",
        "C4/best of C5, C6 ≤ 0.5",
    )


@pytest.mark.slow
def test_full_50s_reproduction():
    runs, summ = _run_all(EXP.settings)
    assert summ["window"] == [5.0, 50.0]
    m = summ["controllers"]
    assert not any(m[n]["diverged"] for n in NAMES)
    measured = {pair: c["measured"] for pair, c in zip(CLAIM_RATIOS, summ["claims"], strict=False)}
    # thesis claims that reproduce ...
    assert 1000.0 < measured["C3/C6"] < 5000.0  # ~2113
    assert 0.3 < measured["C5/C6"] < 0.8  # ~0.52
    assert 0.1 < measured["C1/C3"] < 0.3  # ~0.17
    # ... and the two that do not (regression numbers)
    assert 1.5 < measured["C4/C5|C6"] < 2.2  # C4/C5 ~ 1.9; thesis: 0.375..0.667
    assert measured["C2/C3"] < 0.01  # ~6e-4; thesis: C2 fails
    # on 50 s C5 beats C6 by a factor 2: "similar" (3/4..4/3) misses
    assert [c["holds"] for c in summ["claims"][:5]] == [True, False, False, False, True]


@pytest.mark.parametrize("omega", [2.0, 4.0 * math.pi])
def test_one_omega_setting_drives_model_and_plant_alike(omega):
    """``plant.omega`` is the excitation of both the plant and the controller's model (the
    excitation is known, ``Duffing.known_params``).  With the model's own parameters set to the
    slave's, C3 is exact inverse dynamics: the PD error decays to the one-cycle-delay floor
    (~2e-4 over [2 s, 4 s]).  Were the model still driven at 2 rad/s while the plant runs at
    4 pi rad/s, the forcing mismatch 1.2 (cos 4 pi t - cos 2 t) would leave a larger error."""
    params = EXP.params
    for path, v in (
        ("plant.omega", omega),
        ("model.alpha", 0.8),
        ("model.beta", 1.5),
        ("model.delta", 0.3),
    ):
        params = set_path(params, path, v)
    assert "omega" not in params["model"]
    settings = dataclasses.replace(EXP.settings, horizon=4.0, window_start=2.0)
    m = base.simulate_controller(EXP, "C3", params, settings).metrics
    assert m["rms_e1"] < 1e-3, m["rms_e1"]
    # the same run with the model's excitation frozen at 2 rad/s misses by orders
    if omega != 2.0:
        stale = dataclasses.replace(
            EXP,
            controllers={
                "C3": lambda: ctl.inverse_dynamics(_OwnExcitation(), kinematic.pd, ch6.tracking)
            },
        )
        own = dict(params) | {"model": dict(params["model"]) | {"a": 1.2, "omega": 2.0}}
        bad = base.simulate_controller(stale, "C3", own, settings).metrics
        assert bad["rms_e1"] > 20 * m["rms_e1"], (bad["rms_e1"], m["rms_e1"])


class _OwnExcitation(Duffing):
    """The old Duffing model, which kept its own ``a, omega`` in ``params["model"]``."""

    known_params = ()
