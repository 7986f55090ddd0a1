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

from collections.abc import Mapping
from typing import Any

import jax.numpy as jnp

from rfpt_jax import controllers as ctl
from rfpt_jax import kinematic, rfpt
from rfpt_jax.experiments.base import Claim, Experiment, Settings, claim_metric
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
    "initial_state": dict(INITIAL_STATE),
}

SETTINGS = Settings(dt_cycle=1e-3, horizon=50.0, window_start=5.0, substeps=2)


def tracking(meas: ctl.Measurement, params: Mapping[str, Any]) -> kinematic.Tracking:
    """Master (nominal) and slave (realized) coordinates; the master's acceleration is sensed."""
    x = meas.x
    x_dd = PLANT.master_acceleration(meas.t, x, params["plant"])
    return kinematic.Tracking(
        q_n=x[0:1], q_d_n=x[1:2], q_dd_n=jnp.reshape(x_dd, (1,)), q=x[2:3], q_d=x[3:4]
    )


def initial_state(params: Mapping[str, Any]):
    s = params["initial_state"]
    return jnp.stack([s["x1"], s["x2"], s["y1"], s["y2"]])


def error_fn(t, x, params):
    """``e1 = x1 - y1``, ``e2 = x2 - y2``."""
    return jnp.stack([x[0] - x[2], x[1] - x[3]])


CONTROLLERS = {
    "C1": lambda: ctl.recalculated(PLANT, kinematic.pd, tracking),
    "C2": lambda: ctl.fixed_point_mrac(PLANT, kinematic.pd, tracking),
    "C3": lambda: ctl.inverse_dynamics(PLANT, kinematic.pd, tracking),
    "C4": lambda: ctl.recalculated(PLANT, kinematic.pd, tracking, rfpt.g3(), key="G3"),
    "C5": lambda: ctl.force_rfpt(PLANT, kinematic.pd, tracking, rfpt.g1(), key="G1"),
    "C6": lambda: ctl.response_rfpt(PLANT, kinematic.pd, tracking, rfpt.g2(), key="G2"),
}

LABELS = {
    "C1": "double PD (recalculated, no RFPT)",
    "C2": "MRAC without RFPT",
    "C3": "PD",
    "C4": "recalculated RFPT (G3)",
    "C5": "RFPT-based MRAC (G1)",
    "C6": "RFPT-based PD (G2)",
}


def _rms(m, c):
    return claim_metric(m, c, "rms_e1")


CLAIMS = (
    Claim(
        "C6 cuts the RMS of x1-y1 by more than 100x against C3 (ratio C3/C6)",
        lambda m: _rms(m, "C3") / _rms(m, "C6"),
        lambda v, m: v > 100.0,
    ),
    Claim(
        "C5 works and lands within 3x of C6 (ratio C5/C6)",
        lambda m: _rms(m, "C5") / _rms(m, "C6"),
        lambda v, m: 1.0 / 3.0 <= v <= 3.0,
    ),
    Claim(
        "C4 is about 50% better than C6 (ratio C4/C6, holds if <= 0.67)",
        lambda m: _rms(m, "C4") / _rms(m, "C6"),
        lambda v, m: v <= 0.67,
    ),
    Claim(
        "C2 fails: it diverges or tracks worse than plain PD C3 (ratio C2/C3)",
        lambda m: _rms(m, "C2") / _rms(m, "C3"),
        lambda v, m: m["C2"]["diverged"] or v > 1.0,
    ),
    Claim(
        "C1 tracks better than C3 (ratio C1/C3)",
        lambda m: _rms(m, "C1") / _rms(m, "C3"),
        lambda v, m: v < 1.0,
    ),
)

EXPERIMENT = Experiment(
    name="ch6-duffing",
    description="Two Duffing systems synchronized by PD, MRAC and the three RFPT types (ch. 6)",
    plant=PLANT,
    params=PARAMS,
    settings=SETTINGS,
    controllers=CONTROLLERS,
    initial_state=initial_state,
    error_fn=error_fn,
    error_names=("e1", "e2"),
    claims=CLAIMS,
    labels=LABELS,
)
