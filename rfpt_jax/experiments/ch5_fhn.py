"""Experiments ``ch5-fhn`` and ``ch5-fhn-noise``: synchronizing two FitzHugh-Nagumo neurons
with RFPT G2 (thesis ch. 5.2 and 5.2.1).

Plant (3.2) with the slave's input ``u`` as a state and its rate ``v = u'`` as the control
(:mod:`rfpt_jax.plants.fhn`); response ``y1''``; approximate model ``a^ = 12, b^ = 1.5, gc^ = 0.5``.
PD law (ch. 5.2) ``y1''_d = x1'' + 2 Lambda (x1' - y1') + Lambda^2 (x1 - y1)``; tracking error
``e1 = x1 - y1``.  G2 (eq. 4.8) with ``B = 1, A = 5e-7, K = -1e6``.

``ch5-fhn`` (Figs. 5.1-5.2): ``Lambda = 2/s``, ``dt_cycle = 2 ms``, initial ``x = (0.005,
0.005)``, ``y = (-0.005, -0.005)``; exact sensors (the controller gets ``x1, x1', x1'', y1,
y1'`` and the response ``y1''``).  Controllers C1 (PD) and C2 (RFPT G2), each in the cases
``clean`` (no disturbance) and ``disturbed`` (``d_i = A_exct/2 sin(2 pi f_i t)``,
``f_1 = 10 Hz``, ``f_2 = 15 Hz``: the frequency is open in the thesis).

``ch5-fhn-noise`` (Figs. 5.3-5.4): ``Lambda = 0.2 f_exct = 0.2542/s``, ``dt_cycle = 0.1 ms``,
initial ``x = (0, 0)``, ``y = (0.005, 0)``.  The controller senses only ``x1`` and ``y1``; their
first and second derivatives (and so the observed response ``y1''``) are backward differences
over ``dt_cycle``, filtered by the forgetting filter with ``beta`` (:mod:`rfpt_jax.sensing`).
The six cases of ch. 5.2.1: C1 and C2 without noise or filter (``clean``), and C2 with noise
(``noise``), with filter F1 (``F1``, ``beta = 0.9``, no noise), noise + F1 (``noise-F1``),
noise + F2 (``noise-F2``, ``beta = 0.5``).  Noise (open in the thesis): additive Gaussian
white noise, ``sigma = 1e-6`` per sample on each of ``x1, y1`` (5e-6 of their range of about
0.2; the second difference amplifies it by ``sqrt(6)/dt^2 = 2.4e8``, to ``sigma = 245`` in
``y1''``, 50 times the response itself).  With it the unfiltered error grows to about 100 times
its initial value, the thesis's "10000%".  See ``docs/ch5-fhn.md``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import jax.numpy as jnp
import numpy as np

from rfpt_jax import controllers as ctl
from rfpt_jax import kinematic, rfpt, sensing
from rfpt_jax.experiments.base import (
    Case,
    Claim,
    Experiment,
    Reading,
    Settings,
    case_metric,
    claim_metric,
    segment,
)
from rfpt_jax.plants.fhn import (
    INITIAL_STATE,
    INITIAL_STATE_NOISE,
    MODEL_PARAMS,
    TRUE_PARAMS,
    FitzHughNagumo,
)

PLANT = FitzHughNagumo()

G2 = {"A": 5e-7, "B": 1.0, "K": -1e6}

PARAMS: dict[str, Any] = {
    "plant": dict(TRUE_PARAMS),
    "model": dict(MODEL_PARAMS),
    "kinematic": {"Lambda": 2.0},
    "rfpt": {"G2": dict(G2)},
    "initial_state": dict(INITIAL_STATE),
}

LAMBDA_NOISE = 0.2 * TRUE_PARAMS["f_exct"]
NOISE_STD = 1e-6

PARAMS_NOISE: dict[str, Any] = {
    "plant": dict(TRUE_PARAMS),
    "model": dict(MODEL_PARAMS),
    "kinematic": {"Lambda": LAMBDA_NOISE},
    "rfpt": {"G2": dict(G2)},
    "sensing": {"noise_std": NOISE_STD, "noise": 0.0, "beta": 0.0, "seed": 0.0},
    "initial_state": dict(INITIAL_STATE_NOISE),
}


def tracking(meas: ctl.Measurement, params: Mapping[str, Any]) -> kinematic.Tracking:
    """Master (nominal) and slave (realized) from the sensed ``(x1, x1', x1'', y1, y1')``."""
    s = meas.x
    return kinematic.Tracking(q_n=s[0:1], q_d_n=s[1:2], q_dd_n=s[2:3], q=s[3:4], q_d=s[4:5])


def initial_state(params: Mapping[str, Any]):
    s = params["initial_state"]
    return jnp.stack([s["x1"], s["x2"], s["y1"], s["y2"], s["u"]])


def error_fn(t, x, params):
    """``e1 = x1 - y1`` (Figs. 5.1, 5.3)."""
    return jnp.stack([x[0] - x[2]])


def exact_sensor() -> sensing.Sensor:
    """Ideal sensors: exact ``x1, x1', x1'', y1, y1'`` and the true ``y1''``."""
    return sensing.exact(PLANT.signals)


def _positions(t, x):
    return jnp.stack([x[0], x[2]])


def _assemble(p, dp, ddp):
    """Noisy positions and (filtered) differences into ``(x1, x1', x1'', y1, y1')``, ``y1''``."""
    return jnp.stack([p[0], dp[0], ddp[0], p[1], dp[1]]), ddp[1:2]


def differencing_sensor() -> sensing.Sensor:
    """ch. 5.2.1: noisy ``x1, y1``, backward differences, forgetting filter."""
    return sensing.differencing(_positions, _assemble)


def _controllers(sensor):
    return {
        "C1": lambda: sensing.sensed(ctl.inverse_dynamics(PLANT, kinematic.pd, tracking), sensor()),
        "C2": lambda: sensing.sensed(
            ctl.response_rfpt(PLANT, kinematic.pd, tracking, rfpt.g2(), key="G2"), sensor()
        ),
    }


LABELS = {"C1": "PD", "C2": "RFPT-based PD (G2)"}


def _rms(m, c, case, key="rms_e1"):
    return claim_metric(m, c, key, case)


def _ratio(m, key, case, a="C2", b="C1"):
    return _rms(m, a, case, key) / _rms(m, b, case, key)


def transient_metrics(result, settings):
    """RMS and peak of ``e1`` before the metric window (the synchronization transient)."""
    tr, m = result.trajectory, result.metrics
    t, x = np.asarray(tr.t), np.asarray(tr.states)
    rms, mx = segment(t, x[:, 0] - x[:, 2], 0.0, settings.window_start, float(m.diverged_at))
    return {"rms_e1_transient": rms, "max_abs_e1_transient": mx}


_ONE_THIRD = "RFPT reduces the error every time to its one third."
#: ch. 5.4: two statements, one claim here and one in ch5-chua
_SUMMARY = (
    "The results prove that the performance of the original controllers can significantly be "
    "increased with RFPT, and that even a poorly adjusted controller combined with RFPT "
    "outperforms a well set controller."
)
_ONE_LINE = (
    "With controller C_2 without disturbances the figure shows almost one single line, but with "
    "controller C_1 there is a significant difference between the system responses."
)

CLAIMS = (
    Claim(
        "without disturbance, RFPT (C2) cuts the RMS of x1-y1 to its one third of PD (C1), "
        "steady state [window] (ratio C2/C1)",
        lambda m: _ratio(m, "rms_e1", "clean"),
        quote=_ONE_THIRD,
        source="ch. 5.2, Fig. 5.1 (caption)",
        words="a stated number (one third, bisects, twice, ten times, x %, 2°)",
        n=1 / 3,
        lhs="C2/C1",
        miss="after 5 s the two driven neurons are nearly synchronous even without control "
        "(RMS 1.5e-3, docs/ch5-fhn.md), C1 reaches 1.0e-3 and C2 stays at 1.4e-3, so 'one "
        "third' is a transient result (check #2 holds at 0.36), under every integration tried.",
    ),
    Claim(
        "with disturbance, RFPT (C2) cuts the RMS of x1-y1 to its one third of PD (C1), "
        "steady state [window] (ratio C2/C1)",
        lambda m: _ratio(m, "rms_e1", "disturbed"),
        quote=_ONE_THIRD,
        source="ch. 5.2, Fig. 5.1 (caption)",
        words="a stated number (one third, bisects, twice, ten times, x %, 2°)",
        n=1 / 3,
        lhs="C2/C1",
        miss="with the disturbance C2 halves C1's error (0.73 at the default 10/15 Hz, 0.52 at "
        "full amplitude): 'one third' needs the 3 Hz reading, which is no 'high-frequency' "
        "signal.",
    ),
    Claim(
        "without disturbance, C2/C1 RMS of x1-y1 during the synchronization transient "
        "[0, window start) (the one-third sentence measured a second way)",
        lambda m: _ratio(m, "rms_e1_transient", "clean"),
        quote=_ONE_THIRD,
        source="ch. 5.2, Fig. 5.1 (caption)",
        kind="check",
        lhs="C2/C1",
        rule="0.25 ≤ C2/C1 ≤ 0.4444",
        rule_reason="the thesis claim #0 measured over the transient instead of the window; "
        "a check, so that the sentence counts once",
    ),
    Claim(
        "with disturbance, C2/C1 RMS of x1-y1 during the synchronization transient "
        "[0, window start) (the one-third sentence measured a second way)",
        lambda m: _ratio(m, "rms_e1_transient", "disturbed"),
        quote=_ONE_THIRD,
        source="ch. 5.2, Fig. 5.1 (caption)",
        kind="check",
        lhs="C2/C1",
        rule="0.25 ≤ C2/C1 ≤ 0.4444",
        rule_reason="the thesis claim #1 measured over the transient instead of the window; "
        "a check, so that the sentence counts once",
    ),
    Claim(
        "without disturbance the realized y1'' is almost one line with the desired one with "
        "C2, against C1's significant difference (Fig. 5.2): RMS response errors C2/C1",
        lambda m: _ratio(m, "rms_response_error", "clean"),
        quote=_ONE_LINE,
        source="ch. 5.2, Fig. 5.2",
        words="almost one (single) line",
        lhs="C2/C1",
        miss="C2's response error is 0.31 of C1's, the same with 8 substeps and with the "
        "Scilab-like integrator, so the miss is not the integration's.",
    ),
    Claim(
        "with disturbance C2 still achieves better response tracking than C1 (Fig. 5.2): "
        "RMS response errors C2/C1",
        lambda m: _ratio(m, "rms_response_error", "disturbed"),
        quote="With disturbances the system responses are chaotic, but controller C_2 achieves "
        "better results.",
        source="ch. 5.2, Fig. 5.2",
        words="better / more accurate / improves / reduces / shorter",
        lhs="C2/C1",
    ),
    Claim(
        "the error achieved by C1 is reduced when RFPT is used, in both cases of Fig. 5.1: "
        "the larger of the RMS x1-y1 ratios C2/C1 without and with disturbance",
        lambda m: max(_ratio(m, "rms_e1", "clean"), _ratio(m, "rms_e1", "disturbed")),
        quote="It can be seen that the error achieved by controller C_1 is reduced when RFPT "
        "is used.",
        source="ch. 5.2, Fig. 5.1",
        words="better / more accurate / improves / reduces / shorter",
        lhs="max C2/C1",
        miss="without disturbance the driven neurons nearly synchronize without control and C2 "
        "ends above C1 over the window (as claim #0); with disturbance C2 does reduce C1's "
        "error.",
    ),
    Claim(
        "the performance of the original controller is significantly increased with RFPT "
        "(ch. 5.4, the chapter's summary; its other half, the poorly adjusted controller, is "
        "ch5-chua's): the larger of the RMS x1-y1 ratios C2/C1 without and with disturbance",
        lambda m: max(_ratio(m, "rms_e1", "clean"), _ratio(m, "rms_e1", "disturbed")),
        quote=_SUMMARY,
        source="ch. 5.4, Figs. 5.1 and 5.6",
        words="significantly / considerably / obvious (better, smaller, shorter)",
        lhs="max C2/C1",
        miss="as claim #6: without disturbance C2 ends above C1 over the window; with "
        "disturbance C2 reaches 0.73 of C1's error, not the factor 2 of 'significantly'.",
    ),
)

CASES = (
    Case("clean", "no disturbance", {"plant.disturbance": 0.0}),
    Case("disturbed", "with disturbance", {"plant.disturbance": 1.0}),
)

_DISTURBANCE_WORDS = (
    "The disturbance forces are assumed to be high-frequency periodic signals with half "
    "amplitude of the external excitation I."
)

#: readings of ch. 5.2's open choices: the disturbances' frequencies ("high-frequency periodic
#: signals with half amplitude of I", frequency not given: 10 and 15 Hz by default) and the
#: integration (the thesis used Scilab's adaptive solver; ``scripts/readings.py`` runs that
#: integrator, atol 1e-2, rtol 1e-3, as reading ``scilab-integrator``)
READINGS = (
    Reading(
        "disturbance-3Hz",
        "disturbance frequencies 3 and 4.5 Hz (about 2.5x the excitation's 1.271 Hz)",
        overrides={"plant.f1": 3.0, "plant.f2": 4.5},
        claims=(1, 3, 5),
        quote=_DISTURBANCE_WORDS,
    ),
    Reading(
        "disturbance-50Hz",
        "disturbance frequencies 50 and 75 Hz",
        overrides={"plant.f1": 50.0, "plant.f2": 75.0},
        claims=(1, 3, 5),
        quote=_DISTURBANCE_WORDS,
    ),
    Reading(
        "disturbance-full-amplitude",
        "disturbance amplitude 0.5, the excitation's own (reading 'half amplitude' as the "
        "peak-to-peak half of I's 2 x 0.5)",
        overrides={"plant.D1": 0.5, "plant.D2": 0.5},
        claims=(1, 3, 5),
        quote=_DISTURBANCE_WORDS,
    ),
    Reading(
        "substeps-8",
        "8 fixed Tsit5 substeps per 2 ms cycle instead of 2 (is a miss an integration artefact?)",
        settings={"substeps": 8},
        quote="The maximum step size of the integration is not limited, it is automatically set "
        "by SCICOS, too.",
    ),
)

EXPERIMENT = Experiment(
    name="ch5-fhn",
    description="Two FitzHugh-Nagumo neurons synchronized by PD and RFPT G2, "
    "without and with disturbance (ch. 5.2)",
    plant=PLANT,
    params=PARAMS,
    settings=Settings(dt_cycle=2e-3, horizon=30.0, window_start=5.0, substeps=2),
    controllers=_controllers(exact_sensor),
    initial_state=initial_state,
    error_fn=error_fn,
    error_names=("e1",),
    claims=CLAIMS,
    labels=LABELS,
    cases=CASES,
    figures=("tracking", "response", "scatter"),
    extra_metrics=transient_metrics,
    readings=READINGS,
)


# ------------------------------------------------------------------------------ ch. 5.2.1


CASES_NOISE = (
    Case("clean", "no noise, no filter", {"sensing.noise": 0.0, "sensing.beta": 0.0}),
    Case("noise", "noise, no filter", {"sensing.noise": 1.0, "sensing.beta": 0.0}, ("C2",)),
    Case(
        "F1", "no noise, filter F1 (beta 0.9)", {"sensing.noise": 0.0, "sensing.beta": 0.9}, ("C2",)
    ),
    Case(
        "noise-F1",
        "noise, filter F1 (beta 0.9)",
        {"sensing.noise": 1.0, "sensing.beta": 0.9},
        ("C2",),
    ),
    Case(
        "noise-F2",
        "noise, filter F2 (beta 0.5)",
        {"sensing.noise": 1.0, "sensing.beta": 0.5},
        ("C2",),
    ),
)


def final_metrics(result, settings):
    """RMS of ``e1`` over the last 5 s of the run (has the error come back down?)."""
    tr, m = result.trajectory, result.metrics
    t, x = np.asarray(tr.t), np.asarray(tr.states)
    h = settings.horizon
    rms, _ = segment(t, x[:, 0] - x[:, 2], h - 5.0, h + 1.0, float(m.diverged_at))
    return {"rms_e1_final": rms}


_F1_BEST = "$\\beta = 0.9$ (F_1) seems to be the best choice."


def _noise_rms(m, case, key="rms_e1"):
    return _rms(m, "C2", case, key)


CLAIMS_NOISE = (
    Claim(
        "without noise and filter C2 tracks a little bit better than C1 (RMS x1-y1 C2/C1, "
        "0 where C1 diverges)",
        lambda m: _ratio(m, "rms_e1", "clean"),
        quote="without noise and filtering C_2 can gain more smooth and a little bit better "
        "trajectory tracking",
        source="ch. 5.2.1, Fig. 5.3",
        words="a little (better)",
        lhs="C2/C1",
        miss="C1 (the PD through the approximate model, Lambda = 0.2 f_exct) diverges: with "
        "b^ - b2 = 1 the modelled damping is wrong by more than Lambda^2 = 0.065, so C2 is not "
        "'a little' but infinitely better; reading lambda-angular (Lambda^2 = 2.55 > 1) "
        "tests the other reading of Lambda = 0.2 f_exct.",
    ),
    Claim(
        "with noise and no filter the initial error is very high (10000 %): peak |x1-y1| over "
        "the peak of the clean run, whose peak is the initial error",
        lambda m: (
            case_metric(m, "C2", "noise", "max_abs_e1")
            / case_metric(m, "C2", "clean", "max_abs_e1")
        ),
        quote="With noise and without filter the initial error is very high (10000%) though "
        "later it converges to zero.",
        source="ch. 5.2.1, Fig. 5.3",
        words="a stated number (one third, bisects, twice, ten times, x %, 2°)",
        n=100.0,
        lhs="peak noise / peak clean",
    ),
    Claim(
        "... though later it converges to zero: RMS x1-y1 over the last 5 s against its peak, "
        "with noise and no filter",
        lambda m: _noise_rms(m, "noise", "rms_e1_final") / _noise_rms(m, "noise", "max_abs_e1"),
        quote="With noise and without filter the initial error is very high (10000%) though "
        "later it converges to zero.",
        source="ch. 5.2.1, Fig. 5.3",
        words="converges to zero",
        lhs="final RMS / peak",
        miss="the noise (sigma 1e-6 per sample, differenced twice over 0.1 ms) keeps the error "
        "at its peak level to the end; only a noise so small that the 10000 % no longer holds "
        "(sigma 1e-8) lets it settle, so no one sigma gives both halves of the sentence.",
    ),
    Claim(
        "filter F1 without noise does not increase the error (RMS x1-y1 F1/clean for C2)",
        lambda m: _noise_rms(m, "F1") / _noise_rms(m, "clean"),
        quote="The F_1 (without noise) does not increase the error, moreover it damps it a "
        "little bit.",
        source="ch. 5.2.1, Fig. 5.3",
        words="does not increase",
        lhs="F1/clean",
    ),
    Claim(
        "filter F1 without noise does not disturb RFPT's response tracking: the F1 panel of "
        "Fig. 5.4 does not differ from the clean one (RMS response errors F1/clean for C2)",
        lambda m: (
            _noise_rms(m, "F1", "rms_response_error") / _noise_rms(m, "clean", "rms_response_error")
        ),
        quote="The last non chaotic figure (without noise but with filtering) does not differ "
        'from the second one which means that the filter does not "disturb" the improved '
        "results of RFPT.",
        source="ch. 5.2.1, Fig. 5.4",
        words="similar / does not differ",
        lhs="F1/clean",
        miss="F1 (beta 0.9) filters every differenced signal here, the observed y1'' that G2 "
        "sees included, which lags the true one by about beta/(1-beta) = 9 cycles; G2 then "
        "deforms against a stale response and the true response error is 91x the clean run's "
        "under every reading tried (what the thesis filtered is not stated).",
    ),
    Claim(
        "under noise F1 is the best choice: RMS x1-y1 with noise+F1 over the better of noise "
        "without filter and noise+F2",
        lambda m: (
            _noise_rms(m, "noise-F1") / min(_noise_rms(m, "noise"), _noise_rms(m, "noise-F2"))
        ),
        quote=_F1_BEST,
        source="ch. 5.2.1, Fig. 5.3 (caption)",
        words="the best / the most accurate / only with",
        lhs="noise-F1 / best other",
    ),
    Claim(
        "F1 gives significantly better results than F2 under noise (RMS x1-y1 noise-F1/noise-F2)",
        lambda m: _noise_rms(m, "noise-F1") / _noise_rms(m, "noise-F2"),
        quote="F_1 gives significantly better results than the other filter.",
        source="ch. 5.2.1, Fig. 5.3",
        words="significantly / considerably / obvious (better, smaller, shorter)",
        lhs="noise-F1/noise-F2",
    ),
    Claim(
        "under noise F1 also gives the best response tracking (Fig. 5.4): RMS response error "
        "noise+F1 over the better of noise and noise+F2",
        lambda m: (
            _noise_rms(m, "noise-F1", "rms_response_error")
            / min(
                _noise_rms(m, "noise", "rms_response_error"),
                _noise_rms(m, "noise-F2", "rms_response_error"),
            )
        ),
        quote=_F1_BEST,
        source="ch. 5.2.1, Fig. 5.4 (caption)",
        words="the best / the most accurate / only with",
        lhs="noise-F1 / best other",
    ),
    Claim(
        "F1 without noise damps the error a little bit (RMS x1-y1 F1/clean for C2)",
        lambda m: _noise_rms(m, "F1") / _noise_rms(m, "clean"),
        quote="The F_1 (without noise) does not increase the error, moreover it damps it a "
        "little bit.",
        source="ch. 5.2.1, Fig. 5.3",
        words="a little (better)",
        lhs="F1/clean",
    ),
    Claim(
        "the filter improves the results in every case (Fig. 5.3): the larger of RMS x1-y1 "
        "noise+F1/noise and noise+F2/noise",
        lambda m: max(
            _noise_rms(m, "noise-F1") / _noise_rms(m, "noise"),
            _noise_rms(m, "noise-F2") / _noise_rms(m, "noise"),
        ),
        quote="The filter improves the results in every case and does not disturb RFPT.",
        source="ch. 5.2.1, Fig. 5.3 (caption)",
        words="better / more accurate / improves / reduces / shorter",
        lhs="worst filtered / unfiltered",
    ),
    Claim(
        "C2 without noise and filter brings the best response tracking of Fig. 5.4's panels: "
        "its RMS response error over the best of C1's and the other C2 cases'",
        lambda m: (
            _rms(m, "C2", "clean", "rms_response_error")
            / min(
                _rms(m, "C1", "clean", "rms_response_error"),
                *(
                    _noise_rms(m, c, "rms_response_error")
                    for c in ("noise", "F1", "noise-F1", "noise-F2")
                ),
            )
        ),
        quote="Controller C_2 brings the best results.",
        source="ch. 5.2.1, Fig. 5.4 (caption)",
        words="the best / the most accurate / only with",
        lhs="C2 clean / best other",
    ),
)

#: readings of ch. 5.2.1's open noise amplitude (sigma per sample on x1 and y1; 1e-6 by
#: default): the claims over a range of sigma (each a full 30 s run of the six cases)
READINGS_NOISE = tuple(
    Reading(
        f"noise-sigma-{sigma:.0e}",
        f"sensor noise sigma = {sigma:.0e} per sample on x1, y1 (default {NOISE_STD:.0e})",
        overrides={"sensing.noise_std": sigma},
        claims=(1, 2, 5, 6, 7),
        quote="The sensors have some observation noise that spreads through the numerical "
        "derivation with finite time-resolution Δt_{Cycle} .",
    )
    for sigma in (1e-8, 1e-7, 1e-5)
) + (
    Reading(
        "lambda-angular",
        "Lambda = 0.2 x 2 pi f_exct = 1.597/s (0.2 times the excitation's angular frequency) "
        "instead of 0.2 f_exct = 0.254/s",
        overrides={"kinematic.Lambda": 0.2 * 2 * 3.141592653589793 * 1.271},
        quote="in this section the same type of controller is applied with $\\Lambda = 0.2 "
        "f_{exct}$",
    ),
)

EXPERIMENT_NOISE = Experiment(
    name="ch5-fhn-noise",
    description="FitzHugh-Nagumo synchronization with noisy sensors, backward differences "
    "and the forgetting filter (ch. 5.2.1)",
    plant=PLANT,
    params=PARAMS_NOISE,
    settings=Settings(dt_cycle=1e-4, horizon=30.0, window_start=0.0, substeps=1, save_every=10),
    controllers=_controllers(differencing_sensor),
    initial_state=initial_state,
    error_fn=error_fn,
    error_names=("e1",),
    claims=CLAIMS_NOISE,
    labels=LABELS,
    cases=CASES_NOISE,
    figures=("tracking", "response", "scatter"),
    extra_metrics=final_metrics,
    readings=READINGS_NOISE,
)
