"""ch9-flc-pendulum: the FLC balances the pendulum, the balancing-time metric, G1's sign."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from rfpt_jax.experiments import base, get
from rfpt_jax.experiments import ch9_flc_pendulum as ch9


def test_balancing_time_definition():
    t = np.arange(6.0)
    deg = np.radians
    # leaves the band for the last time at t = 2: balanced from t = 3 on
    assert ch9.balancing_time(t, deg(np.array([5, 0.5, 2, 0.5, 0.2, 0.1]))) == 3.0
    assert ch9.balancing_time(t, deg(np.array([0.5, 0.5, 0.2, 0.5, 0.2, 0.1]))) == 0.0
    assert ch9.balancing_time(t, deg(np.array([0.5, 0.5, 0.2, 0.5, 0.2, 1.5]))) is None


@pytest.fixture(scope="module")
def runs():
    exp = get("ch9-flc-pendulum")
    s = dataclasses.replace(exp.settings, horizon=4.0)
    out = {}
    for case in ("nominal", "noise"):
        p = base.case_params(exp.params, exp.case(case))
        for c in ("C1", "C2", "C3"):
            out[c, case] = base.simulate_controller(exp, c, p, s)
    return out


def test_flc_balances_15_degrees(runs):
    m = runs["C1", "nominal"].metrics
    # the pendulum leaves 15 deg and enters the 1 deg band after about 1.5 s
    assert m["balancing_time_s"] == pytest.approx(1.49, abs=0.05)
    x = np.asarray(runs["C1", "nominal"].result.trajectory.states)
    assert np.degrees(x[0, 2]) == pytest.approx(15.0)
    assert np.max(np.abs(np.degrees(x[:, 2]))) <= 15.0 + 1e-9  # no overshoot beyond the start


def test_printed_g1_expands_and_flipped_k_contracts(runs):
    """G'(u) ~ 1 + B A K h' with h' = D^/D > 0: printed K = -1e5 expands, K = +1e5 contracts."""
    c2 = runs["C2", "nominal"].metrics
    c3 = runs["C3", "nominal"].metrics
    assert c2["max_abs_dG"] > 1.5 and c2["balancing_time_s"] is None
    assert c3["max_abs_dG"] < 0.5
    assert c3["balancing_time_s"] == pytest.approx(1.38, abs=0.05)


def test_noise_case_changes_the_run(runs):
    a = np.asarray(runs["C3", "nominal"].result.trajectory.states)
    b = np.asarray(runs["C3", "noise"].result.trajectory.states)
    assert np.max(np.abs(a[:, 3] - b[:, 3])) > 1e-3
    r = runs["C3", "noise"].result.trajectory
    # RFPT makes the realized cart acceleration follow the model's prediction for the FLC force
    e = np.asarray(r.r_d - r.r_obs)[50:]
    r1 = runs["C1", "noise"].result.trajectory
    e1 = np.asarray(r1.r_d - r1.r_obs)[50:]
    assert np.sqrt(np.mean(e**2)) < 0.5 * np.sqrt(np.mean(e1**2))


def test_summary_schema(runs):
    exp = get("ch9-flc-pendulum")
    nested = base.nest(exp, {k: v for k, v in runs.items()})
    s = base.summary(exp, nested, dataclasses.replace(exp.settings, horizon=4.0))
    assert "balancing_time_s" in s["controllers"]["C1"]["cases"]["nominal"]


def test_g1_form_is_a_named_choice(runs):
    """``make_experiment(form=...)``: the default is the scalar (4.6); the vector form of ch. 7.2
    differs from it only by ``2 B sigma(A|h|) u`` for ``h < 0``, so C3 balances at nearly the
    same time but not along the identical path; an unknown form is refused."""
    assert ch9.EXPERIMENT.readings and {r.name for r in ch9.EXPERIMENT.readings} >= {
        "K-sign-flipped",
        "vector-form",
    }
    vec = get("rfpt_jax.experiments.ch9_flc_pendulum:EXPERIMENT_VECTOR")
    assert vec.controllers["C3"]().rfpt_key == "G1s" and vec.readings == ()
    s = dataclasses.replace(vec.settings, horizon=4.0)
    p = base.case_params(vec.params, vec.case("nominal"))
    run = base.simulate_controller(vec, "C3", p, s)
    a = np.asarray(runs["C3", "nominal"].result.trajectory.states)
    b = np.asarray(run.result.trajectory.states)
    assert 0.0 < np.max(np.abs(a[:, 2] - b[:, 2])) < 1e-2
    assert run.metrics["balancing_time_s"] == pytest.approx(1.38, abs=0.05)
    assert run.metrics["max_abs_dG"] < 0.5
    with pytest.raises(ValueError, match="unknown G1 form"):
        ch9.make_experiment("matrix")


def test_universe_reading_scales_the_flc():
    half = get("rfpt_jax.experiments.ch9_flc_pendulum:EXPERIMENT_F_HALF")
    out = np.asarray(half.params["flc"]["output"])
    assert out.min() == -15.0 and out.max() == 15.0
    assert np.asarray(ch9.EXPERIMENT.params["flc"]["output"]).max() == 30.0


def test_theta_response_reading(runs):
    """``response="theta"``: G1's h from theta''.  C1 applies the FLC's force either way (the
    model round trip is the identity), so its run is unchanged; C3's is not."""
    th = get("rfpt_jax.experiments.ch9_flc_pendulum:EXPERIMENT_THETA")
    assert th.plant is ch9.THETA_PLANT
    s = dataclasses.replace(th.settings, horizon=4.0)
    p = base.case_params(th.params, th.case("nominal"))
    c1 = base.simulate_controller(th, "C1", p, s)
    c3 = base.simulate_controller(th, "C3", p, s)
    a = np.asarray(runs["C1", "nominal"].result.trajectory.states)
    np.testing.assert_allclose(np.asarray(c1.result.trajectory.states), a, rtol=0, atol=1e-9)
    b = np.asarray(runs["C3", "nominal"].result.trajectory.states)
    assert np.max(np.abs(np.asarray(c3.result.trajectory.states)[:, 2] - b[:, 2])) > 1e-6
    # the observed response is theta'': the model's theta'' for the applied force, round trip
    x = np.array([0.0, 0.1, 0.2, -0.3])
    F = 3.0
    r = ch9.THETA_PLANT.model_acceleration(x, F, th.params["model"])
    assert float(ch9.THETA_PLANT.inverse(0.0, x, r, th.params["model"])[0]) == pytest.approx(F)
    with pytest.raises(ValueError, match="unknown response"):
        ch9.make_experiment(response="phi")


def test_cart_travel_metric_is_the_range_over_the_last_10s(runs):
    """``xc_travel_last_10s_m`` is the range of ``xc`` over the last ``CART_WINDOW_S`` (the
    whole 4 s run here), recomputed from the saved trajectory."""
    for run in runs.values():
        tr = run.result.trajectory
        t, x = np.asarray(tr.t), np.asarray(tr.states)[:, 0]
        last = x[t >= t[-1] - ch9.CART_WINDOW_S]
        assert run.metrics["xc_travel_last_10s_m"] == pytest.approx(last.max() - last.min())
    assert runs["C2", "noise"].metrics["xc_travel_last_10s_m"] > 1.0  # C2's cart drifts


def test_cart_claims_read_the_band():
    """The Fig. 9.10 claim is 1 only when C2's cart settles and C1's does not; the Fig. 9.12
    claim is 0 only when neither settles (a diverged run, ``None``, does not)."""

    def m(c1, c2, case):
        return {
            c: {"cases": {case: {"xc_travel_last_10s_m": v}}} for c, v in (("C1", c1), ("C2", c2))
        }

    band = ch9.CART_BAND_M
    assert ch9._only_c2(m(1.0, band, "noise"), "noise") == 1.0
    assert ch9._only_c2(m(band / 2, band / 2, "noise"), "noise") == 0.0
    assert ch9._only_c2(m(1.0, None, "noise"), "noise") == 0.0
    assert ch9._either(m(1.0, None, "wide"), "wide") == 0.0
    assert ch9._either(m(1.0, band, "wide"), "wide") == 1.0
    exp = get("ch9-flc-pendulum")
    texts = [c.claim for c in exp.claims]
    assert len(texts) == len(set(texts)) == 19
    assert [c.rule for c in exp.claims[8:12]] == ["cart settled (1/0) = 1"] * 2 + [
        "cart settled (1/0) = 0"
    ] * 2


def test_caption_and_extreme_claims_measure_the_balancing_times():
    """Figs. 9.7/9.9 captions: C1/C2 at 15 deg (clean, noise); "the more extreme ... the bigger
    difference" (ch. 9.1 and 9.4): C1/C2 at 72 deg over C1/C2 at 15 deg, nan when neither
    ratio exists (neither balances) and never a hold then."""

    def m(bt):
        return {
            c: {"cases": {k: {"balancing_time_s": v} for k, v in cases.items()}}
            for c, cases in bt.items()
        }

    exp = get("ch9-flc-pendulum")
    fig7, fig9, intro, summ = exp.claims[12:16]
    # 15 deg: C1 20 s, C2 10 s; noise: C1 30 s, C2 10 s; 72 deg: C1 never, C2 50 s
    x = m({"C1": {"nominal": 20.0, "noise": 30.0, "wide": None},
           "C2": {"nominal": 10.0, "noise": 10.0, "wide": 50.0}})  # fmt: skip
    assert (fig7.measure(x), fig9.measure(x)) == (2.0, 3.0)
    assert fig7.holds(2.0) and not fig9.holds(3.0)  # "twice": 1.5 ... 2.667
    assert intro.measure(x) == summ.measure(x) == math.inf and intro.holds(math.inf)
    # 72 deg: C1 100 s, C2 80 s: a smaller gain (1.25) than at 15 deg (2): no bigger difference
    y = m({"C1": {"nominal": 20.0, "wide": 100.0}, "C2": {"nominal": 10.0, "wide": 80.0}})
    assert intro.measure(y) == pytest.approx(0.625) and not intro.holds(intro.measure(y))
    z = m({"C1": {"nominal": None, "wide": None}, "C2": {"nominal": None, "wide": None}})
    assert math.isnan(intro.measure(z)) and not intro.holds(intro.measure(z))
    # C2 never balances at 15 deg (ratio 0) and C1 balances at 72 deg (ratio 0 too): 0/0
    w = m({"C1": {"nominal": 20.0, "wide": 5.0}, "C2": {"nominal": None, "wide": None}})
    assert math.isnan(intro.measure(w)) and not intro.holds(intro.measure(w))
    assert intro.quote != summ.quote and intro.rule == summ.rule == (
        "(C1/C2 at 72 deg)/(C1/C2 at 15 deg) > 1"
    )


def test_summary_claims_read_every_case_and_the_simple_ones():
    """Ch. 9.1 "outperforms ... and significantly reduces the necessary balancing time": the
    largest C2/C1 over the three cases, < 1 and <= 1/2; ch. 9.4 "in simple cases the RFPT can
    bisect the balancing time": of the two 15 deg cases' C2/C1 the one farthest from 1/2, in
    0.375 ... 0.667 only when both are."""

    def m(bt):
        return {
            c: {"cases": {k: {"balancing_time_s": v} for k, v in cases.items()}}
            for c, cases in bt.items()
        }

    outperforms, significantly, bisect = get("ch9-flc-pendulum").claims[16:]
    assert outperforms.quote == significantly.quote  # one sentence, two claims
    assert (outperforms.rule, significantly.rule, bisect.rule) == (
        "max C2/C1 < 1",
        "max C2/C1 ≤ 0.5",
        "0.375 ≤ C2/C1 ≤ 0.6667",
    )
    # C2 halves both 15 deg cases, and balances at 72 deg where C1 never does (ratio 0)
    x = m({"C1": {"nominal": 20.0, "noise": 30.0, "wide": None},
           "C2": {"nominal": 10.0, "noise": 14.0, "wide": 50.0}})  # fmt: skip
    assert significantly.measure(x) == pytest.approx(0.5)  # the nominal case
    assert outperforms.holds(outperforms.measure(x)) and significantly.holds(0.5)
    assert bisect.measure(x) == pytest.approx(14.0 / 30.0)  # the noise case, farther from 1/2
    assert bisect.holds(bisect.measure(x))
    # one simple case only 10 % faster: 'bisect' misses, 'outperforms' holds, 'significantly'
    # misses
    y = m({"C1": {"nominal": 20.0, "noise": 30.0, "wide": None},
           "C2": {"nominal": 10.0, "noise": 27.0, "wide": 50.0}})  # fmt: skip
    assert bisect.measure(y) == pytest.approx(0.9) and not bisect.holds(bisect.measure(y))
    assert outperforms.holds(outperforms.measure(y))
    assert not significantly.holds(significantly.measure(y))
    # C2 never balances at 15 deg: inf, a miss; neither balances: nan, a miss
    z = m({"C1": {"nominal": 20.0, "noise": None, "wide": 5.0},
           "C2": {"nominal": None, "noise": None, "wide": 5.0}})  # fmt: skip
    assert math.isnan(bisect.measure(z)) and not bisect.holds(bisect.measure(z))
    assert math.isnan(outperforms.measure(z)) and not outperforms.holds(outperforms.measure(z))
    w = m({"C1": {"nominal": 20.0, "noise": 30.0, "wide": 5.0},
           "C2": {"nominal": None, "noise": 14.0, "wide": 5.0}})  # fmt: skip
    assert bisect.measure(w) == math.inf and outperforms.measure(w) == math.inf


def test_sensor_only_noise_keeps_the_waves_out_of_the_dynamics():
    """``dist_dyn = 0``: the vector field is the undisturbed plant's and only the observed
    ``xc''`` carries the 0.4 sin(2 pi 4 t) wave; ``dist_dyn = 1`` adds both waves to it."""
    p = dict(ch9.PARAMS["plant"]) | {"dist": 1.0}
    x, u, t = np.array([0.1, -0.2, 0.3, 0.4]), np.array([2.0]), 0.37
    plain = ch9.PLANT.vector_field(t, x, u, p | {"dist": 0.0})
    wave_x, wave_th = 0.4 * np.sin(2 * np.pi * 4.0 * t), 0.5 * np.sin(2 * np.pi * 2.7 * t)
    sensed = ch9.PLANT.vector_field(t, x, u, p | {"dist_dyn": 0.0})
    np.testing.assert_allclose(sensed, plain, rtol=1e-14)
    np.testing.assert_allclose(
        ch9.PLANT.vector_field(t, x, u, p) - plain, [0, wave_x, 0, wave_th], atol=1e-14
    )
    r0 = ch9.PLANT.response(t, x, u, p | {"dist": 0.0})
    r = ch9.PLANT.response(t, x, u, p | {"dist_dyn": 0.0})
    np.testing.assert_allclose(r - r0, [wave_x], atol=1e-14)
    (reading,) = [r for r in ch9.READINGS if r.name == "sensor-only-noise"]
    assert dict(reading.overrides) == {"plant.dist_dyn": 0.0}
