"""The case matrix of ch. 11.2 as :class:`~rfpt_jax.experiments.base.Case` s.

One run of the matrix is a scenario (Ex1 or Ex2, ``plant.scenario``), one of the experiment's
controllers (``C1-exact``, ``C2-approx``, ...: the fit inverse of the true or the approximate
parameters, without or with G2) and a cycle time (the case's ``settings``).  :func:`entry`
reads those four back.
"""

from __future__ import annotations

from typing import NamedTuple

from rfpt_jax.experiments.base import Case

HOUR_S = 3600.0
#: 0.028 h = 100.8 s (ch. 11.2) and 10 s
DT_SLOW = 0.028
DT_FAST = 10.0 / HOUR_S
#: horizons that are whole numbers of cycles and cover 6 h: 215 x 100.8 s, 2160 x 10 s
HORIZON = {DT_SLOW: 215 * DT_SLOW, DT_FAST: 2160 * DT_FAST}


def dt_label(dt: float) -> str:
    return f"{dt * HOUR_S:g}s"


class Entry(NamedTuple):
    example: int  # 1 or 2
    model: str  # "exact" or "approx"
    controller: str  # "C1" or "C2"
    dt: float  # hours


def matrix_case(example: int, model: str, controller: str, dt: float) -> Case:
    """The run ``Ex<example>/<controller>-<model>/<dt>`` of the matrix."""
    return Case(
        name=f"Ex{example}/{controller}-{model}/{dt_label(dt)}",
        label=f"Ex{example}, {controller}, {model} parameters, dt = {dt * HOUR_S:g} s",
        overrides={"plant.scenario": float(example)},
        controllers=(f"{controller}-{model}",),
        settings={"dt_cycle": dt, "horizon": HORIZON.get(dt, 6.0)},
    )


def entry(case: Case) -> Entry:
    """Scenario, model, controller and cycle time of a matrix case."""
    controller, model = case.controllers[0].split("-")
    return Entry(
        int(case.overrides["plant.scenario"]), model, controller, float(case.settings["dt_cycle"])
    )


ALL_CASES: tuple[Case, ...] = tuple(
    matrix_case(ex, model, c, dt)
    for ex in (1, 2)
    for dt in (DT_SLOW, DT_FAST)
    for model in ("exact", "approx")
    for c in ("C1", "C2")
)
