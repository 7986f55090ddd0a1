"""Experiment ``ch12-abs``: anti-lock braking with the thesis's rule (ch. 12).

Plant (12.1) with the Burckhardt tire (3.27) and Table 3.1 (:mod:`rfpt_jax.plants.abs_brake`); the
true and the approximate parameters of ch. 12.3 (``J = 500 kg m^2`` as printed, ``m^ = 2000 kg``,
``Bv^ = 1``, ``Bw^ = 0.1``, ``tau^ = 1.5 ms``, ``g^ = 10``); the rule's ``Dv_max = 3 g``, ``Dw_max =
100 rad/s^3``, ``Lambda = 500/s``.  The car starts free rolling at 52 m/s.

Controllers (:mod:`rfpt_jax.braking`):

============ ==============================================================================
rule         (12.2)-(12.5), the thesis's rule, with the start-up brake application
rfpt         the rule with RFPT G2 (4.8) on the desired wheel jerk (``A = 5e-7, B = 1,
             K = -1e6``; ``A |K| = 0.5``)
locked       full pressure (``P_full = 1e7``, ``Tb = 1e6 N m``: even ``J = 500`` locks in 0.1 s;
             with ``J = 1`` a car's 4 kN m, ``P_full = 4e4``, locks in 0.07 s)
ideal-slip   oracle holding the slip at the true road's peak: the physical limit as a controller
============ ==============================================================================

Cases (:data:`CASES`): Ex1 (dry 0-5 s, wet 5-7 s, snowy 7-9 s, wet 9-11 s, dry from 11 s) and
Ex2 (dry) of ch. 12.3, each controller, with ``J = 500`` and with a realistic ``J = 1 kg m^2``
(``-realistic-J``).  ``python -m rfpt_jax.braking_runs run`` runs them all and writes the
``summary.json`` with the ``cases`` block, the figures and the trajectories.  The generic
``rfpt run ch12-abs`` runs the four controllers on the default parameters (Ex2, ``J = 500``)
and, through the ``extend`` hook, all the cases too.

Cycle 1 ms (the project's convention; the thesis ran a continuous Scilab/SCICOS model),
4 substeps, horizon 30 s (every case stops before it; Ex1's figures span 16 s).

The tracking errors of the generic metrics are ``1 - mu/mu*`` (the friction left unused) and
``lambda - lambda*`` (the slip's distance from the peak), both zero once the car has stopped.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import jax.numpy as jnp

from rfpt_jax import braking
from rfpt_jax.experiments.base import Claim, Experiment, Settings
from rfpt_jax.plants.abs_brake import (
    MODEL_PARAMS,
    TRUE_PARAMS,
    AbsBrake,
    free_rolling_state,
    params_copy,
    peak,
)

PLANT = AbsBrake()
G_THESIS = 9.81
REALISTIC_J = 1.0  # kg m^2: wheel, tyre, brake disc and half-shaft of a passenger car
REALISTIC_P_FULL = 4e4  # Kb P = 4 kN m, a passenger car's full brake torque per wheel

PARAMS: dict[str, Any] = {
    "plant": params_copy(TRUE_PARAMS),
    "model": dict(MODEL_PARAMS),
    "kinematic": {"Lambda": 500.0},
    "abs": {"Dv_max": 3.0 * G_THESIS, "Dw_max": 100.0, "apply_on_start": 1.0, "torque_euler": 0.0},
    "rfpt": {"G2": {"A": 5e-7, "B": 1.0, "K": -1e6}},
    "brake": {"P_full": 1e7},
    "ideal": {"gain": 200.0},
    "initial_state": {"v": 52.0},
}

SETTINGS = Settings(dt_cycle=1e-3, horizon=30.0, window_start=0.0, substeps=4)

CONTROLLERS = {
    "rule": braking.thesis_rule,
    "rfpt": braking.rfpt_rule,
    "locked": braking.locked_wheel,
    "ideal-slip": braking.ideal_slip,
}

LABELS = {
    "rule": "thesis rule (12.2)-(12.5)",
    "rfpt": "rule + RFPT G2 on the wheel jerk",
    "locked": "locked wheel (full pressure)",
    "ideal-slip": "ideal slip controller (oracle, physical limit)",
}


def initial_state(params: Mapping[str, Any]):
    """Free rolling at ``params["initial_state"]["v"]``."""
    return free_rolling_state(params["initial_state"]["v"], params["plant"])


def error_fn(t, x, params):
    """``(1 - mu/mu*, lambda - lambda*)`` while moving, zeros once stopped."""
    p = params["plant"]
    lam, mu = PLANT.friction(t, x, p)
    lam_star, mu_star = peak(PLANT.road(t, x, p), x[1], p["speed_on_slip"])
    e = jnp.stack([1.0 - mu / mu_star, lam - lam_star])
    return jnp.where(x[1] > p["v_stop"], e, jnp.zeros_like(e))


@dataclass(frozen=True)
class AbsCase:
    """One run of the chapter: a controller under parameter overrides (dotted paths)."""

    name: str
    controller: str
    label: str
    overrides: Mapping[str, float] = field(default_factory=dict)


EX1 = {"plant.schedule.on": 1.0}
REAL_J = {"plant.J": REALISTIC_J, "model.J": REALISTIC_J}

CASES: tuple[AbsCase, ...] = (
    AbsCase("ex1", "rule", "Ex1 (dry-wet-snowy-wet-dry), rule, J = 500", EX1),
    AbsCase("ex1-rfpt", "rfpt", "Ex1, rule + RFPT, J = 500", EX1),
    AbsCase("ex1-locked", "locked", "Ex1, locked wheel, J = 500", EX1),
    AbsCase("ex1-ideal-slip", "ideal-slip", "Ex1, ideal slip, J = 500", EX1),
    AbsCase("ex2", "rule", "Ex2 (dry), rule, J = 500"),
    AbsCase("ex2-rfpt", "rfpt", "Ex2, rule + RFPT, J = 500"),
    AbsCase("ex2-locked", "locked", "Ex2, locked wheel, J = 500"),
    AbsCase("ex2-ideal-slip", "ideal-slip", "Ex2, ideal slip, J = 500"),
    AbsCase(
        "ex2-literal-start",
        "rule",
        "Ex2, rule without the start-up application, J = 500",
        {"abs.apply_on_start": 0.0},
    ),
    AbsCase("ex1-realistic-J", "rule", "Ex1, rule, J = 1", {**EX1, **REAL_J}),
    AbsCase("ex1-realistic-J-rfpt", "rfpt", "Ex1, rule + RFPT, J = 1", {**EX1, **REAL_J}),
    AbsCase("ex2-realistic-J", "rule", "Ex2, rule, J = 1", REAL_J),
    AbsCase("ex2-realistic-J-rfpt", "rfpt", "Ex2, rule + RFPT, J = 1", REAL_J),
    AbsCase(
        "ex2-realistic-J-locked",
        "locked",
        "Ex2, locked wheel (Tb = 4 kN m), J = 1",
        {**REAL_J, "brake.P_full": REALISTIC_P_FULL},
    ),
    AbsCase("ex2-realistic-J-ideal-slip", "ideal-slip", "Ex2, ideal slip, J = 1", REAL_J),
)
#: the cases the issue's summary schema requires
REQUIRED_CASES = ("ex1", "ex2", "ex2-locked", "ex2-ideal-slip", "ex2-rfpt", "ex2-realistic-J")


def case(name: str) -> AbsCase:
    for c in CASES:
        if c.name == name:
            return c
    raise KeyError(f"unknown ch12-abs case {name!r}; known: {', '.join(c.name for c in CASES)}")


#: The chapter's claims need the cases' stops; they are evaluated by
#: :func:`rfpt_jax.braking_runs.claims` (and added to ``rfpt run``'s summary by :func:`extend`).
CLAIMS: tuple[Claim, ...] = ()


def extend(out_dir, summary: dict[str, Any], params: Mapping[str, Any], settings: Settings):
    """``rfpt run`` hook: run every case of :data:`CASES` on the run's parameters and
    settings, add ``cases``, their claims, the closing ``note`` and the Table 3.1 checks to
    ``summary`` and write the ch. 12 figures and ``ch12-abs_cases.npz`` into ``out_dir``."""
    from pathlib import Path

    import numpy as np

    from rfpt_jax import braking_figures, braking_runs

    runs = braking_runs.run_all(None, settings, base=params)
    chapter = braking_runs.summary(runs, settings, params)
    summary["cases"] = chapter["cases"]
    summary["claims"] = list(summary.get("claims", [])) + chapter["claims"]
    summary["note"] = chapter["note"]
    summary["mu_checks"] = chapter["mu_checks"]
    summary["case_timing_s"] = chapter["timing_s"]
    braking_figures.write_all(Path(out_dir), runs, chapter)
    arrays = {f"{n}/{k}": v for n, r in runs.items() for k, v in r.series.items()}
    np.savez_compressed(Path(out_dir) / "ch12-abs_cases.npz", **arrays)
    return summary


def final_metrics(final_state, params: Mapping[str, Any]) -> dict[str, Any]:
    """What a sweep stores per point: the stop read off the (frozen) final state and the
    physical limit of the same road schedule from the same speed."""
    stop = braking.stop_of_run(final_state, params, 0.0)
    lim = braking.limit_stop(params, params["initial_state"]["v"])
    dist = jnp.where(stop["stopped"], stop["stop_distance_m"], jnp.nan)
    return {
        "stop_distance_m": dist,
        "stop_time_s": jnp.where(stop["stopped"], stop["stop_time_s"], jnp.nan),
        "limit_distance_m": lim["stop_distance_m"],
        "ratio_to_limit": dist / lim["stop_distance_m"],
    }


EXPERIMENT = Experiment(
    name="ch12-abs",
    description="Anti-lock braking: the thesis's rule, RFPT extension, locked and ideal-slip "
    "baselines on the Burckhardt tire (ch. 12)",
    plant=PLANT,
    params=PARAMS,
    settings=SETTINGS,
    controllers=CONTROLLERS,
    initial_state=initial_state,
    error_fn=error_fn,
    error_names=("mu_deficit", "slip_error"),
    claims=CLAIMS,
    labels=LABELS,
    rfpt_keys={"rfpt": "G2"},
    # the loop's r_obs is the instantaneous jerk at the cycle's end, not the cycle's realized
    # jerk of Fig. 12.10 (ch12-abs_jerk.png): no generic response figure
    figures=("tracking",),
    extend=extend,
    final_metrics=final_metrics,
    final_metric_names=("stop_distance_m", "stop_time_s", "limit_distance_m", "ratio_to_limit"),
    sweep_heatmaps=("ratio_to_limit", "stop_distance_m"),
    axis_labels={"plant.road": {0.0: "dry", 1.0: "wet", 2.0: "snowy"}},
)
