"""Experiment ``ch6-duffing``: synchronizing two Duffing systems with C1-C6 (thesis ch. 6).

Plant (3.6)-(3.7), approximate model and PD law (6.6) with ``Lambda = 5/s``; the PD's
feed-forward is the *master's* acceleration ``x2'`` (6.6 prints ``y2'``, which would make the
law depend on the response it is computing; ch. 5 uses the master's, as here).

Controllers (exact updates in :mod:`rfpt_jax.controllers`):

==== ===================================================================================
C1   "double PD": the recalculated cascade without RFPT
C2   MRAC without RFPT: ``u_n = u_{n-1} + gamma (u^d_appr - h_n)``, ``gamma = 1``
C3   plain PD through the approximate inverse model
C4   recalculated RFPT, G3 between the two PD laws (Table 6.1: A=1e-2, B=1, K=-100)
C5   RFPT-based MRAC, G1 (Table 6.1: A=2e-5, B=-1, K=7e4)
C6   RFPT-based PD, G2 (Table 6.1: A=1e-2, B=1, K=-100)
==== ===================================================================================

``dt_cycle = 1 ms`` (the thesis's max step), 50 s, metrics over ``[5 s, 50 s]``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import jax
import jax.numpy as jnp
from jaxtyping import ArrayLike

from rfpt_jax import controllers as ctl
from rfpt_jax import kinematic, rfpt
from rfpt_jax.experiments.base import Case, Claim, Experiment, Reading, Settings, claim_metric
from rfpt_jax.plants.duffing import INITIAL_STATE, MODEL_PARAMS, TRUE_PARAMS, Duffing

PLANT = Duffing()

PARAMS: dict[str, Any] = {
    "plant": dict(TRUE_PARAMS),
    "model": dict(MODEL_PARAMS),
    "kinematic": {"Lambda": 5.0},
    "rfpt": {
        "G1": {"A": 2e-5, "B": -1.0, "K": 7e4},
        "G2": {"A": 1e-2, "B": 1.0, "K": -100.0},
        "G3": {"A": 1e-2, "B": 1.0, "K": -100.0},
    },
    "mrac": {"gain": 1.0},
    # the second law of the "response error" reading of C1/C4 (controllers.recalculated):
    # with the one-cycle delay the response error obeys e_(n+1) ~ -kP e_n - k (e_n - e_(n-1))
    # (k = kD/dt), poles z^2 + (kP + k) z - k = 0: kP = 1 puts one at -1; (kP, kD) = (0.5,
    # 1 ms) and (1, 0.1 ms) diverged (10 s runs), as those poles predict; the reading is a P
    # law (kD = 0) with kP = 0.5
    "recalc": {"kP": 0.5, "kD": 0.0},
    "initial_state": dict(INITIAL_STATE),
}

SETTINGS = Settings(dt_cycle=1e-3, horizon=50.0, window_start=5.0, substeps=2)


class DisturbedDuffing(Duffing):
    """The Duffing pair with the sine-wave disturbance forces of Fig. 6.2 (§6.2: "The
    disturbing sine waves are presented in Fig. 10.2"): ``dist * dist_m sin(2 pi t / T_m)``
    on the master (3.6), Fig. 10.2's upper wave (``0.4``, ``T = 1.5708 s``), and
    ``dist * dist_s sin(2 pi t / T_s)`` on the slave (3.7), its lower one (``0.5``,
    ``T = 2.3271 s``); ``dist = 0`` is the plain pair.  The controller does not know them."""

    def master_acceleration(self, t: ArrayLike, x: jax.Array, params) -> jax.Array:
        p = params
        wave = p["dist"] * p["dist_m"] * jnp.sin(2.0 * math.pi * t / p["T_m"])
        return super().master_acceleration(t, x, params) + wave

    #: the master alone, through the disturbed :meth:`master_acceleration`
    exogenous_field = Duffing.exogenous_field

    def vector_field(self, t: ArrayLike, x: jax.Array, u: jax.Array, params) -> jax.Array:
        p = params
        wave = p["dist"] * p["dist_s"] * jnp.sin(2.0 * math.pi * t / p["T_s"])
        return super().vector_field(t, x, u, params).at[3].add(wave)


def tracking_of(plant: Duffing) -> Any:
    """The tracking of ``plant``: master (nominal) and slave (realized) coordinates, the
    master's acceleration sensed (with whatever disturbs it)."""

    def tracking(meas: ctl.Measurement, params: Mapping[str, Any]) -> kinematic.Tracking:
        x = meas.x
        x_dd = plant.master_acceleration(meas.t, x, params["plant"])
        return kinematic.Tracking(
            q_n=x[0:1], q_d_n=x[1:2], q_dd_n=jnp.reshape(x_dd, (1,)), q=x[2:3], q_d=x[3:4]
        )

    return tracking


#: master (nominal) and slave (realized) coordinates of :data:`PLANT`
tracking = tracking_of(PLANT)


def initial_state(params: Mapping[str, Any]):
    s = params["initial_state"]
    return jnp.stack([s["x1"], s["x2"], s["y1"], s["y2"]])


def error_fn(t, x, params):
    """``e1 = x1 - y1``, ``e2 = x2 - y2``."""
    return jnp.stack([x[0] - x[2], x[1] - x[3]])


def with_model_state(x: jax.Array, q: jax.Array, q_d: jax.Array) -> jax.Array:
    """The state with the slave's coordinate ``(y1, y2)`` replaced by a reference model's."""
    return x.at[2].set(q[0]).at[3].set(q_d[0])


#: the forms of C2 (:func:`make_experiment`)
C2_FORMS = ("measured", "predicted", "reference-model")


def controllers(
    c2: str = "measured",
    second_on: str = "reference",
    g3_on: str = "input",
    plant: Duffing = PLANT,
) -> dict[str, Any]:
    """C1-C6 on ``plant``; ``c2``, ``second_on`` and ``g3_on`` pick the readings of C2 and of
    C1/C4 (:func:`make_experiment`)."""
    track = tracking_of(plant)

    def c2_controller():
        if c2 == "reference-model":
            return ctl.reference_model_mrac(plant, kinematic.pd, track, with_model_state)
        return ctl.fixed_point_mrac(plant, kinematic.pd, track, predicted=c2 == "predicted")

    return {
        "C1": lambda: ctl.recalculated(plant, kinematic.pd, track, second_on=second_on),
        "C2": c2_controller,
        "C3": lambda: ctl.inverse_dynamics(plant, kinematic.pd, track),
        "C4": lambda: ctl.recalculated(
            plant, kinematic.pd, track, rfpt.g3(), "G3", second_on=second_on, g3_on=g3_on
        ),
        "C5": lambda: ctl.force_rfpt(plant, kinematic.pd, track, rfpt.g1(), key="G1"),
        "C6": lambda: ctl.response_rfpt(plant, kinematic.pd, track, rfpt.g2(), key="G2"),
    }


CONTROLLERS = controllers()

LABELS = {
    "C1": "double PD (recalculated, no RFPT)",
    "C2": "MRAC without RFPT",
    "C3": "PD",
    "C4": "recalculated RFPT (G3)",
    "C5": "RFPT-based MRAC (G1)",
    "C6": "RFPT-based PD (G2)",
}


def _rms(m, c, key="rms_e1"):
    return claim_metric(m, c, key)


def _resp(m, c):
    return claim_metric(m, c, "rms_response_error")


_STATED = "a stated number (one third, bisects, twice, ten times, x %, 2°)"
_ALL_REDUCE = (
    "they all reduce the tracking error by more than two orders of magnitude, but the {} "
    "controller C_4 gives 50% better result because of the second PD controller."
)

# claim indices (READINGS): 0 C3/C6, 1 C5/C6, 2 C4/others, 3 C2/C3, 4 C1/C3, then the
# claims of Figs. 6.5-6.8 (5-11), then the captions of Figs. 6.3 and 6.8 (12, 13), Fig. 6.5's
# caption (14), the introduction's and the summary's C4 claims (15, 16)
CLAIMS = (
    Claim(
        "C6 lowers the RMS of x1-y1 by more than two orders of magnitude against the "
        "traditional PD C3 (ratio C3/C6)",
        lambda m: _rms(m, "C3") / _rms(m, "C6"),
        quote="The figures reveal that the RFPT-based traditional PD controller (C_6) lowers "
        "the tracking error by more than two orders of magnitude.",
        source="ch. 6.2, Figs. 6.6-6.7",
        words="more than two orders of magnitude",
        lhs="C3/C6",
    ),
    Claim(
        "C5 succeeds and generates a tracking error similar to C6's (RMS x1-y1 C5/C6)",
        lambda m: _rms(m, "C5") / _rms(m, "C6"),
        quote="The RFPT-based MRAC (C_5) now succeeds and generates similar tracking error "
        "than C_6 .",
        source="ch. 6.2, Figs. 6.6-6.7",
        words="similar / does not differ",
        lhs="C5/C6",
        miss="C5 (G1) beats C6 (G2) by a factor 2 (C5/C6 = 0.52): the ranking 'C5 similar to "
        "C6, C4 best' is not this run's.",
    ),
    Claim(
        "C4 lowers the error with an additional 50 % compared to the other methods: RMS x1-y1 "
        "of C4 over the better of C5 and C6",
        lambda m: _rms(m, "C4") / min(_rms(m, "C5"), _rms(m, "C6")),
        quote='The proposed "recalculated" controller (C_4) lowers the error with an '
        "additional 50% compared to the other methods.",
        source="ch. 6.2, Figs. 6.6-6.7",
        words=_STATED,
        n=0.5,
        lhs="C4/best of C5, C6",
        miss="C4 (G3 deforming the second PD's input, the placement of (6.3)) reaches about "
        "C6's error and C5 does better than both; G3 on the second PD's output as (6.4) writes "
        "it and the second law on the response error make C4 worse, so no reading tried gives "
        "the additional 50 %.",
    ),
    Claim(
        "C2 (MRAC of Section 4.3) fails: it diverges or tracks worse than plain PD C3 "
        "(RMS x1-y1 C2/C3)",
        lambda m: _rms(m, "C2") / _rms(m, "C3"),
        quote="The figures reveal that synchronization cannot be achieved by simply using a "
        "Model Reference Adaptive Controller with model approximation (C_2) described in "
        "Section 4.3.",
        source="ch. 6.2, Figs. 6.3-6.4",
        words="fails / cannot be achieved",
        lhs="C2/C3",
        miss="C2 of Section 4.3 without RFPT (the fixed-point step on the measured response, "
        "the plant's output in its law as §2.2.3 has it) synchronizes: C2/C3 = 6e-4; only the "
        "open-loop reference-model variant, which feeds back nothing of the plant, fails.",
    ),
    Claim(
        "the recalculated structure C1 gives more accurate results than C3 (RMS x1-y1 C1/C3)",
        lambda m: _rms(m, "C1") / _rms(m, "C3"),
        quote='the proposed new "recalculated" structure C_1 gives more accurate results '
        "than C_3 (thanks to the second controller).",
        source="ch. 6.2, Figs. 6.3-6.4",
        words="better / more accurate / improves / reduces / shorter",
        lhs="C1/C3",
    ),
    Claim(
        "C4 and C5 too reduce the RMS of x1-y1 by more than two orders of magnitude against "
        "their controllers without RFPT (Fig. 6.6): the smaller of C1/C4 and C2/C5",
        lambda m: min(_rms(m, "C1") / _rms(m, "C4"), _rms(m, "C2") / _rms(m, "C5")),
        quote=_ALL_REDUCE.format("introduced"),
        source="ch. 6.2, Fig. 6.6 (caption)",
        words="more than two orders of magnitude",
        lhs="min(C1/C4, C2/C5)",
        miss="C1 and C2 already synchronize closely here (C1/C3 = 0.17, C2/C3 = 6e-4), so "
        "their RFPT versions cannot improve on them by a factor 100.",
    ),
    Claim(
        "C4, C5 and C6 reduce the RMS of x2-y2 by more than two orders of magnitude against "
        "their controllers without RFPT (Fig. 6.7): the smallest of C1/C4, C2/C5, C3/C6",
        lambda m: min(
            _rms(m, "C1", "rms_e2") / _rms(m, "C4", "rms_e2"),
            _rms(m, "C2", "rms_e2") / _rms(m, "C5", "rms_e2"),
            _rms(m, "C3", "rms_e2") / _rms(m, "C6", "rms_e2"),
        ),
        quote=_ALL_REDUCE.format("proposed"),
        source="ch. 6.2, Fig. 6.7 (caption)",
        words="more than two orders of magnitude",
        lhs="min(C1/C4, C2/C5, C3/C6)",
        miss="as for x1-y1 (claim 5): C1 and C2 leave little for RFPT to improve.",
    ),
    Claim(
        "C4 gives a 50 % better x2-y2 than the others (Fig. 6.7): RMS x2-y2 of C4 over the "
        "better of C5 and C6",
        lambda m: _rms(m, "C4", "rms_e2") / min(_rms(m, "C5", "rms_e2"), _rms(m, "C6", "rms_e2")),
        quote=_ALL_REDUCE.format("proposed"),
        source="ch. 6.2, Fig. 6.7 (caption)",
        words=_STATED,
        n=0.5,
        lhs="C4/best of C5, C6",
        miss="as for x1-y1 (claim 2).",
    ),
    Claim(
        "without RFPT the recalculated structure C1 achieves the most accurate response "
        "(Fig. 6.5): RMS response error of C1 over the better of C2 and C3",
        lambda m: _resp(m, "C1") / min(_resp(m, "C2"), _resp(m, "C3")),
        quote='The "recalculated" structure achieves the most accurate results again.',
        source="ch. 6.2, Fig. 6.5",
        words="the best / the most accurate / only with",
        lhs="C1/best of C2, C3",
    ),
    Claim(
        "C5 and C6 result in similar response errors (Fig. 6.8): RMS response error C5/C6",
        lambda m: _resp(m, "C5") / _resp(m, "C6"),
        quote="C_5 and C_6 result in similar errors.",
        source="ch. 6.2, Fig. 6.8",
        words="similar / does not differ",
        lhs="C5/C6",
    ),
    Claim(
        "C4's response error is one third of the others' (Fig. 6.8): RMS response error of "
        "C4 over the better of C5 and C6",
        lambda m: _resp(m, "C4") / min(_resp(m, "C5"), _resp(m, "C6")),
        quote='The error achieved by the proposed "recalculated" controller C_4 is one '
        "third of the others because of the integrated second controller.",
        source="ch. 6.2, Fig. 6.8 (caption)",
        words=_STATED,
        n=1 / 3,
        lhs="C4/best of C5, C6",
    ),
    Claim(
        "C4 bisects the response error (Fig. 6.8, text): RMS response error of C4 over the "
        "better of C5 and C6",
        lambda m: _resp(m, "C4") / min(_resp(m, "C5"), _resp(m, "C6")),
        quote='The proposed "recalculated" controller C_4 bisects the error here, too.',
        source="ch. 6.2, Fig. 6.8",
        words=_STATED,
        n=0.5,
        lhs="C4/best of C5, C6",
    ),
    Claim(
        "C3 might succeed but does not accomplish as well as the recalculated C1 (Fig. 6.3 "
        "caption): RMS x1-y1 C1/C3",
        lambda m: _rms(m, "C1") / _rms(m, "C3"),
        quote="C_3 might succeed, but does not accomplish as well as C_1 which has two PD "
        "controllers.",
        source="ch. 6.2, Fig. 6.3 (caption)",
        words="better / more accurate / improves / reduces / shorter",
        lhs="C1/C3",
    ),
    Claim(
        "C5 and C6 generate similar response errors (Fig. 6.8 caption): RMS response error C5/C6",
        lambda m: _resp(m, "C5") / _resp(m, "C6"),
        quote="As it can be seen C_5 and C_6 generate similar results.",
        source="ch. 6.2, Fig. 6.8 (caption)",
        words="similar / does not differ",
        lhs="C5/C6",
    ),
    Claim(
        "C3 might succeed but not as well as the recalculated C1 (Fig. 6.5 caption): RMS "
        "response error C1/C3",
        lambda m: _resp(m, "C1") / _resp(m, "C3"),
        quote="C_3 might succeed, but not as well as C_1 which has two PD controllers.",
        source="ch. 6.2, Fig. 6.5 (caption)",
        words="better / more accurate / improves / reduces / shorter",
        lhs="C1/C3",
    ),
    Claim(
        "the extra (second) controller gains additional tracking error reduction compared to "
        "the original two RFPT versions (ch. 6 introduction): RMS x1-y1 of C4 over the better "
        "of C5 and C6",
        lambda m: _rms(m, "C4") / min(_rms(m, "C5"), _rms(m, "C6")),
        quote="The extra controller gains additional tracking error reduction compared to the "
        "original two versions.",
        source="ch. 6 (introduction), Figs. 6.6-6.7",
        words="better / more accurate / improves / reduces / shorter",
        lhs="C4/best of C5, C6",
        miss="as for claim 2: C4 reaches about C6's error and C5 does better than both.",
    ),
    Claim(
        "with the second controller the recalculated RFPT controller considerably decreases "
        "the tracking error (ch. 6.3): RMS x1-y1 of C4 over the better of C5 and C6",
        lambda m: _rms(m, "C4") / min(_rms(m, "C5"), _rms(m, "C6")),
        quote="The great advantage of the second controller is that with the help of it the "
        'proposed new RFPT-based "recalculated" controller considerably decreases the tracking '
        "error",
        source="ch. 6.3, Figs. 6.6-6.7",
        words="significantly / considerably / obvious (better, smaller, shorter)",
        lhs="C4/best of C5, C6",
        miss="as for claim 2: C4 reaches about C6's error and C5 does better than both.",
    ),
)


def make_experiment(
    c2: str = "measured", second_on: str = "reference", g3_on: str = "input"
) -> Experiment:
    """ch6-duffing under a reading of its open controller structures (defaults: today's).

    * ``c2``: ``"measured"`` the plain fixed-point step on the measured response (default);
      ``"predicted"`` the step on the approximate model's prediction; ``"reference-model"``
      the classic reference-model MRAC of ch. 2.2.3 / Fig. 2.2
      (:func:`rfpt_jax.controllers.fixed_point_mrac`,
      :func:`rfpt_jax.controllers.reference_model_mrac`);
    * ``second_on``: the second law of C1/C4 on the virtual reference (default) or on the
      response error; ``g3_on``: G3 on the second law's input (6.3, default) or output (6.4)
      (:func:`rfpt_jax.controllers.recalculated`).
    """
    if c2 not in C2_FORMS:
        raise ValueError(f"unknown C2 form {c2!r}: one of {', '.join(C2_FORMS)}")
    default = (c2, second_on, g3_on) == ("measured", "reference", "input")
    return Experiment(
        name="ch6-duffing",
        description="Two Duffing systems synchronized by PD, MRAC and the three RFPT types (ch. 6)",
        plant=PLANT,
        params=PARAMS,
        settings=SETTINGS,
        controllers=controllers(c2, second_on, g3_on),
        initial_state=initial_state,
        error_fn=error_fn,
        error_names=("e1", "e2"),
        class_errors=("e1",),  # the tracking error of Figs. 6.3/6.6; e2 is its rate
        claims=CLAIMS,
        labels=LABELS,
        readings=READINGS if default else (),
    )


_REF = "rfpt_jax.experiments.ch6_duffing:"
#: the classic reference-model MRAC (``EXPERIMENT_C2_REFERENCE_MODEL``) is no reading: it
#: feeds back nothing of the plant's response, while the thesis's C2 is "described in Section
#: 4.3" and §2.2.3's MRAC computes its control "by the difference of the model's and the
#: system's output"; the variant experiment stays for comparison, out of the ledger
READINGS = (
    Reading(
        name="omega-d-2Hz",
        description="the excitation at omega_d = 2 Hz = 4 pi rad/s, as the text writes it "
        '("$\\omega_d = 2Hz$"), instead of 2 rad/s',
        overrides={"plant.omega": 4.0 * math.pi},
        quote="$\\omega_d = 2Hz$",
    ),
    Reading(
        name="c2-predicted-response",
        description="C2's fixed-point step on the approximate model's prediction of the "
        "response instead of the measured one",
        experiment=_REF + "EXPERIMENT_C2_PREDICTED",
        claims=(3,),
        quote="The figures reveal that synchronization cannot be achieved by simply using a "
        "Model Reference Adaptive Controller with model approximation (C_2) described in "
        "Section 4.3.",
    ),
    *(
        Reading(
            name=f"c2-gamma-{g:g}",
            description=f"C2's fixed-point gain gamma = {g:g} instead of 1 (the text gives "
            'no gain for "a Model Reference Adaptive Controller with model approximation")',
            overrides={"mrac.gain": g},
            claims=(3,),
            quote="The figures reveal that synchronization cannot be achieved by simply using a "
            "Model Reference Adaptive Controller with model approximation (C_2) described in "
            "Section 4.3.",
        )
        for g in (0.5, 1.5, 2.0)
    ),
    *(
        Reading(
            name=f"recalculated-response-error-kP-{kp:g}",
            description="C1/C4's second law on the response error r^d_(n-1) - r_obs,n "
            f"(kP = {kp:g}, kD = 0) instead of on the virtual reference",
            overrides={"recalc.kP": kp},
            experiment=_REF + "EXPERIMENT_RESPONSE_ERROR",
            claims=(2, 4),
            quote="The approach is based on the idea of integrating a second controller into "
            "the system.",
        )
        for kp in (0.5, 0.2, 1.0)
    ),
    Reading(
        name="g3-on-second-pd-output",
        description="G3 on the second PD's output, G3(PD(r), r^d) as (6.4) writes it, instead "
        "of on its input (the placement of (6.3))",
        experiment=_REF + "EXPERIMENT_G3_ON_OUTPUT",
        claims=(2,),
        quote='The RFPT-based "recalculated" PD Controller',
    ),
)

EXPERIMENT = make_experiment()

#: the plant of ``ch6-duffing-disturbed``
DISTURBED_PLANT = DisturbedDuffing()
#: the RFPT-based controllers, the ones §6.2's disturbance sentence is about
RFPT_BASED = ("C4", "C5", "C6")


def _disturbed_ratio(m: Mapping[str, Any]) -> float:
    """The largest RMS of x1-y1 disturbed over undisturbed among C4-C6 (inf: one diverged)."""
    return max(
        claim_metric(m, c, "rms_e1", "disturbed") / claim_metric(m, c, "rms_e1", "clean")
        for c in RFPT_BASED
    )


#: §6.2's disturbed case: C4-C6 without and with the disturbance forces of Fig. 6.2
EXPERIMENT_DISTURBED = Experiment(
    name="ch6-duffing-disturbed",
    description="ch. 6's Duffing synchronization by the RFPT-based C4-C6 without and with the "
    "sine-wave disturbance forces of Fig. 6.2 (ch. 6.2)",
    plant=DISTURBED_PLANT,
    params=PARAMS
    | {
        "plant": dict(PARAMS["plant"])
        | {"dist": 0.0, "dist_m": 0.4, "T_m": 1.5708, "dist_s": 0.5, "T_s": 2.3271}
    },
    settings=SETTINGS,
    controllers={k: v for k, v in controllers(plant=DISTURBED_PLANT).items() if k in RFPT_BASED},
    initial_state=initial_state,
    error_fn=error_fn,
    error_names=("e1", "e2"),
    class_errors=("e1",),
    cases=(
        Case("clean", "without disturbance", {"plant.dist": 0.0}),
        Case("disturbed", "with the sine-wave forces of Fig. 6.2", {"plant.dist": 1.0}),
    ),
    claims=(
        Claim(
            "the disturbances do not increase the tracking errors' order of magnitude in the "
            "RFPT-based simulations: the largest RMS of x1-y1 disturbed over undisturbed among "
            "C4, C5 and C6",
            _disturbed_ratio,
            quote="The tanh() function makes the RFPT-based controllers very robust, so the "
            "disturbances do not increase the tracking errors' order of magnitude in the "
            "RFPT-based simulations.",
            source="ch. 6.2, Fig. 6.2",
            words="does not increase the order of magnitude",
            lhs="max disturbed/undisturbed",
        ),
    ),
    labels={k: v for k, v in LABELS.items() if k in RFPT_BASED},
)
EXPERIMENT_C2_REFERENCE_MODEL = make_experiment(c2="reference-model")
EXPERIMENT_C2_PREDICTED = make_experiment(c2="predicted")
EXPERIMENT_RESPONSE_ERROR = make_experiment(second_on="response")
EXPERIMENT_G3_ON_OUTPUT = make_experiment(g3_on="output")
