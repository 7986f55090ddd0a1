"""Experiment ``ch5-chua``: synchronizing two Matsumoto-Chua circuits with RFPT G2 (ch. 5.3).

Plant (3.3)-(3.5) (:mod:`rfpt_jax.plants.chua`): the slave's ``vC2~`` follows the master's ``vC2``
by the control current ``i_u``; response ``vC2~'``; approximate model with the master's ``C1, C2, L,
G`` and ``Ss^ = -0.05, Sb^ = -3.5``.  Kinematic law (ch. 5.3, called "PI" in the thesis,
proportional in fact) ``vC2'_d = vC2'_nom + Lambda (vC2_nom - vC2~)`` with the master as the nominal
(its ``vC2'`` is sensed); tracking error ``e = vC2 - vC2~`` (Fig. 5.6).  G2 (eq. 4.8) with ``B = 1,
K = -1e4, A = 1e-4``; ``dt_cycle = 10 ms`` (the thesis's maximum step); both circuits start at ``vC1
= 1.45305, vC2 = -4.36956, iL = -0.15034``.

Cases: ``Lambda=2`` (C1 plain law through the inverse model, C2 RFPT) and ``Lambda=10`` (C1, the
thesis's Fig. 5.8; C2 is added for reference).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import jax.numpy as jnp

from rfpt_jax import controllers as ctl
from rfpt_jax import kinematic, rfpt
from rfpt_jax.experiments.base import Case, Claim, Experiment, Settings, claim_metric
from rfpt_jax.plants.chua import INITIAL_STATE, MODEL_PARAMS, TRUE_PARAMS, MatsumotoChua

PLANT = MatsumotoChua()

PARAMS: dict[str, Any] = {
    "plant": dict(TRUE_PARAMS),
    "model": dict(MODEL_PARAMS),
    "kinematic": {"Lambda": 2.0},
    "rfpt": {"G2": {"A": 1e-4, "B": 1.0, "K": -1e4}},
    "initial_state": dict(INITIAL_STATE),
}


def tracking(meas: ctl.Measurement, params: Mapping[str, Any]) -> kinematic.Tracking:
    """Master ``vC2`` (nominal, with its sensed derivative) and slave ``vC2~`` (realized);
    the first-order law uses neither ``q_dd_n`` nor ``q_d``."""
    x = meas.x
    v2_d = PLANT.master_field(x, params["plant"])[2:3]
    return kinematic.Tracking(
        q_n=x[2:3], q_d_n=v2_d, q_dd_n=jnp.zeros(1), q=x[5:6], q_d=jnp.zeros(1)
    )


def initial_state(params: Mapping[str, Any]):
    s = params["initial_state"]
    return jnp.stack([s[k] for k in PLANT.state_names])


def error_fn(t, x, params):
    """``e = vC2 - vC2~`` (Fig. 5.6) and, for information, ``vC1 - vC1~``, ``iL - iL~``."""
    return jnp.stack([x[2] - x[5], x[1] - x[4], x[0] - x[3]])


CONTROLLERS = {
    "C1": lambda: ctl.inverse_dynamics(PLANT, kinematic.p, tracking),
    "C2": lambda: ctl.response_rfpt(PLANT, kinematic.p, tracking, rfpt.g2(), key="G2"),
}
LABELS = {"C1": "P law through the model", "C2": "RFPT-based (G2)"}

CASES = (
    Case("Lambda=2", "Lambda = 2/s", {"kinematic.Lambda": 2.0}),
    Case("Lambda=10", "Lambda = 10/s", {"kinematic.Lambda": 10.0}),
)


def _rms(m, c, case, key="rms_e_vC2"):
    return claim_metric(m, c, key, case)


CLAIMS = (
    Claim(
        "C2 (RFPT, Lambda = 2) is far better than C1 (Lambda = 2): RMS vC2 - vC2~ C2/C1",
        lambda m: _rms(m, "C2", "Lambda=2") / _rms(m, "C1", "Lambda=2"),
        quote="According to the simulations the performance of controller C_2 is far better "
        "than that of controller C_1 with small exponent $\\Lambda = 2/s$.",
        source="ch. 5.3, Figs. 5.5-5.6",
        words="far / much better",
        lhs="C2/C1",
    ),
    Claim(
        "raising Lambda to 10 improves C1 (RMS C1 Lambda=10 / C1 Lambda=2)",
        lambda m: _rms(m, "C1", "Lambda=10") / _rms(m, "C1", "Lambda=2"),
        quote="If Λ is increased then better results can be gained",
        source="ch. 5.3, Fig. 5.8",
        words="better / more accurate / improves / reduces / shorter",
        lhs="C1(10)/C1(2)",
    ),
    Claim(
        "C1 with Lambda = 10 does not reach a performance similar to C2 with Lambda = 2 "
        "(RMS C1 Lambda=10 / C2 Lambda=2)",
        lambda m: _rms(m, "C1", "Lambda=10") / _rms(m, "C2", "Lambda=2"),
        quote="Similar performance to controller C_2 with small exponent cannot be achieved.",
        source="ch. 5.3, Fig. 5.8 (caption)",
        words="not similar / cannot reach",
        lhs="C1(10)/C2(2)",
    ),
    Claim(
        "with C2 the realized vC2~' is almost one line with the desired one, against C1's "
        "significant difference (Fig. 5.5): RMS response errors C2/C1 at Lambda = 2",
        lambda m: (
            _rms(m, "C2", "Lambda=2", "rms_response_error")
            / _rms(m, "C1", "Lambda=2", "rms_response_error")
        ),
        quote="With controller C_2 the figure shows almost one straight line, but with C_1 "
        "there is a significant difference between the system responses.",
        source="ch. 5.3, Fig. 5.5 (caption)",
        words="almost one (single) line",
        lhs="C2/C1",
    ),
    *(
        Claim(
            f"with C2 the {what} reduced considerably against C1's (Figs. 5.5-5.6): RMS {how} "
            "C2/C1 at Lambda = 2",
            lambda m, key=key: _rms(m, "C2", "Lambda=2", key) / _rms(m, "C1", "Lambda=2", key),
            quote="The figures well reveal the improvement achieved by RFPT: with controller "
            "C_1 the system responses differ from each other significantly, but with controller "
            "C_2 the differences and the tracking error are reduced considerably.",
            source="ch. 5.3, Figs. 5.5-5.6",
            words="significantly / considerably / obvious (better, smaller, shorter)",
            lhs="C2/C1",
        )
        for what, how, key in (
            ("differences of the responses are", "response error", "rms_response_error"),
            ("tracking error is", "vC2 - vC2~", "rms_e_vC2"),
        )
    ),
    Claim(
        "the tracking error is reduced significantly with RFPT (Fig. 5.6 caption): RMS vC2 - "
        "vC2~ C2/C1 at Lambda = 2",
        lambda m: _rms(m, "C2", "Lambda=2", "rms_e_vC2") / _rms(m, "C1", "Lambda=2", "rms_e_vC2"),
        quote="The tracking error is reduced significantly with RFPT.",
        source="ch. 5.3, Fig. 5.6 (caption)",
        words="significantly / considerably / obvious (better, smaller, shorter)",
        lhs="C2/C1",
    ),
    Claim(
        "without G2, C1 with a larger Lambda (10) does not reach the results of C2 with the "
        "small Lambda (2): RMS vC2 - vC2~ C1 Lambda=10 / C2 Lambda=2",
        lambda m: _rms(m, "C1", "Lambda=10") / _rms(m, "C2", "Lambda=2"),
        quote="If Λ is increased then better results can be gained, but without the extension "
        "of function G_2 it does not reach the results of the RFPT-based controller with small "
        "Λ .",
        source="ch. 5.3, Fig. 5.8",
        words="not similar / cannot reach",
        lhs="C1(10)/C2(2)",
    ),
    Claim(
        "even a poorly adjusted controller combined with RFPT (C2, Lambda = 2) outperforms a "
        "well set controller (C1, Lambda = 10) (ch. 5.4): RMS vC2 - vC2~ C2 Lambda=2 / C1 "
        "Lambda=10",
        lambda m: _rms(m, "C2", "Lambda=2") / _rms(m, "C1", "Lambda=10"),
        quote="The results prove that the performance of the original controllers can "
        "significantly be increased with RFPT, and that even a poorly adjusted controller "
        "combined with RFPT outperforms a well set controller.",
        source="ch. 5.4, Fig. 5.8",
        words="better / more accurate / improves / reduces / shorter",
        lhs="C2(2)/C1(10)",
    ),
)

EXPERIMENT = Experiment(
    name="ch5-chua",
    description="Two Matsumoto-Chua circuits synchronized by a P law and RFPT G2, "
    "Lambda = 2 and 10 (ch. 5.3)",
    plant=PLANT,
    params=PARAMS,
    settings=Settings(dt_cycle=1e-2, horizon=50.0, window_start=5.0, substeps=4),
    controllers=CONTROLLERS,
    initial_state=initial_state,
    error_fn=error_fn,
    error_names=("e_vC2", "e_vC1", "e_iL"),
    class_errors=("e_vC2",),  # the tracked output (Fig. 5.6); the others are for information
    claims=CLAIMS,
    labels=LABELS,
    cases=CASES,
    figures=("tracking", "response", "scatter", "control"),
)
