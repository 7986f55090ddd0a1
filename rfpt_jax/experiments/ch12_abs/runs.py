"""Runs of ch. 12 (anti-lock braking): every case, its stop against the physical limit, the
claims and the figures.

    python -m rfpt_jax.experiments.ch12_abs.runs run [--out runs/ch12-abs] [--cases ex1,ex2,...]

``run`` writes ``summary.json`` (``cases.<name>.stop_distance_m / stop_time_s /
ratio_to_limit`` and more, the claims, the closing ``note``, the Table 3.1 checks), the
figures of :mod:`.figures` and ``trajectories.npz``; ``rfpt run ch12-abs``
does the same through the experiment's ``extend`` hook.  The initial-speed x road sweep is the
generic ``rfpt sweep sweeps/ch12-abs-v0-road.toml``: the experiment's ``final_metrics`` read
each point's stop from its final state (the state freezes at the stop,
:mod:`rfpt_jax.plants.abs_brake`) and the physical limit of the same schedule.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from rfpt_jax.experiments.base import Case, Settings, case_params, claim_entry, simulate_controller
from rfpt_jax.experiments.ch12_abs import figures, rule
from rfpt_jax.experiments.ch12_abs.cases import BASE, CASES, LABELS, PARAMS, PLANT, SETTINGS, case
from rfpt_jax.loop import SimResult
from rfpt_jax.outputs import atomic_directory, write_json
from rfpt_jax.params import as_arrays
from rfpt_jax.plants.abs_brake import (
    ROAD_INDEX,
    ROADS,
    burckhardt,
    mu_peak_closed_form,
    peak,
    road_coefficients,
    road_name,
)
from rfpt_jax.precision import enable_x64

EX1_FIGURE_S = 16.0  # the time axis of Figs. 12.2-12.5


@dataclass
class CaseRun:
    case: Case
    params: dict[str, Any]
    result: SimResult
    metrics: dict[str, Any]
    series: dict[str, np.ndarray]
    compile_s: float
    run_s: float


class Runner:
    """Runs the cases with :func:`rfpt_jax.experiments.base.simulate_controller` (one compile
    per controller: all cases share the cycle count) and adds each case's stop and limit."""

    def __init__(self, settings: Settings | None = None, save: bool = True):
        self.settings = SETTINGS if settings is None else settings
        self.settings.validate()
        self.save = save
        self._limit = jax.jit(lambda q: rule.limit_stop(q, q["initial_state"]["v"]))

    def limit(self, p):
        return {k: float(v) for k, v in self._limit(p).items()}

    def run(self, case: Case, base: Mapping[str, Any] | None = None) -> CaseRun:
        params = case_params(PARAMS if base is None else base, case)
        (controller,) = BASE.case_controllers(case)
        run = simulate_controller(BASE, controller, params, self.settings, save=self.save)
        p = as_arrays(params)
        series = trajectory_series(run.result, p, self.settings.dt_cycle) if self.save else {}
        metrics = case_metrics(case, p, params, run.result, series, self.settings, self.limit(p))
        return CaseRun(case, params, run.result, metrics, series, run.compile_s, run.run_s)


# ------------------------------------------------------------------------------ metrics


def trajectory_series(result, p, dt: float) -> dict[str, np.ndarray]:
    """Per-cycle signals of a saved run: speeds, friction, slip, pressure, torque, the desired
    and the realized wheel jerk, the rule's ``theta'_est``, the road.  The signals computed
    from the plant are one compiled function (:func:`_plant_series`) for every case of a run
    with the same cycle count."""

    tr = result.trajectory
    derived = {
        k: np.asarray(v)
        for k, v in _plant_series(tr.t, tr.states, result.final_state, p, dt).items()
    }
    x = np.asarray(tr.states)
    r = float(p["plant"]["r"])
    out = {
        "t": np.asarray(tr.t),
        "omega": x[:, 0],
        "v": x[:, 1],
        "Tb": x[:, 2],
        "distance": x[:, 3],
        "wheel_speed": r * np.maximum(x[:, 0], 0.0),
        "slip_speed": x[:, 1] - r * np.maximum(x[:, 0], 0.0),
        "Pb": np.asarray(tr.u)[:, 0],
        "jerk_desired": np.asarray(tr.r_d)[:, 0],
        "jerk_commanded": np.asarray(tr.r)[:, 0],
    }
    out.update(derived)
    return out


@jax.jit
def _plant_series(t, states, final_state, p, dt) -> dict[str, jax.Array]:
    """The per-cycle signals that need the plant, in one compiled function: the realized wheel
    jerk (the difference of ``omega'`` over one cycle), ``theta'_est``, ``v'``, and
    :func:`rule.friction_along`'s slip, friction, peak and road.  Computed op by op, with this
    module's other post-processing, they were 164 compiles (27 of them loops) in every
    ``rfpt run ch12-abs``, each too quick to compile for the persistent cache (issue 26,
    ``docs/engine.md``)."""
    plant, pp = PLANT, p["plant"]
    t_next = jnp.concatenate([t[1:], t[-1:] + dt])
    x_next = jnp.concatenate([states[1:], final_state[None]], axis=0)
    wd = jax.vmap(lambda t, x: plant.wheel_acceleration(t, x, pp))
    accel = jax.vmap(lambda t, x: plant.acceleration(t, x, pp))(t, states)
    theta = rule.estimated_theta(accel, states[:, 1], p["model"])
    return {
        "jerk_realized": (wd(t_next, x_next) - wd(t, states)) / dt,
        "theta_dot_est": jnp.concatenate([jnp.zeros(1), jnp.diff(theta) / dt]),
        "accel": accel,
    } | rule.friction_along(t, states, p)


#: :func:`rule.stop_of_run` compiled once (a case's final state, its parameters, ``t0``)
_stop_of_run = jax.jit(rule.stop_of_run)


def _f(v) -> float | None:
    v = float(v)
    return v if math.isfinite(v) else None


def case_metrics(case, p, params, result, series, settings, limit) -> dict[str, Any]:
    """The ``cases.<name>`` block of ``summary.json``."""

    stop = {k: float(v) for k, v in _stop_of_run(result.final_state, p, 0.0).items()}
    stopped = bool(stop["stopped"])
    v0 = float(params["initial_state"]["v"])
    pl = params["plant"]
    scheduled = pl["schedule"]["on"] > 0.5
    out: dict[str, Any] = {
        "label": case.label,
        "controller": case.controllers[0],
        "overrides": dict(case.overrides),
        "road": "Ex1 schedule" if scheduled else road_name(pl["road"]),
        "J": pl["J"],
        "v0": v0,
        "stopped": stopped,
        "stop_distance_m": stop["stop_distance_m"] if stopped else None,
        "stop_time_s": stop["stop_time_s"] if stopped else None,
        "distance_at_horizon_m": None if stopped else stop["stop_distance_m"],
        "limit_distance_m": limit["stop_distance_m"],
        "limit_time_s": limit["stop_time_s"],
        "ratio_to_limit": stop["stop_distance_m"] / limit["stop_distance_m"] if stopped else None,
        "diverged": bool(result.metrics.diverged),
    }
    if not scheduled and pl["speed_on_slip"] == 0.0:
        _, mu_star = mu_peak_closed_form(road_name(pl["road"]))
        cf = rule.closed_form_limit(v0, mu_star, pl["g"])
        out["closed_form_m"] = cf
        out["ratio_to_closed_form"] = stop["stop_distance_m"] / cf if stopped else None
    else:
        out["closed_form_m"] = None
        out["ratio_to_closed_form"] = None
    if series:
        s = series
        moving = s["v"] > pl["v_stop"]
        n = max(int(moving.sum()), 1)
        locked = moving & (s["slip"] >= 0.99)
        out["mean_mu_over_peak"] = _f(np.sum(np.where(moving, s["mu"] / s["mu_peak"], 0)) / n)
        out["mean_slip"] = _f(np.sum(np.where(moving, s["slip"], 0.0)) / n)
        out["mean_slip_speed_m_s"] = _f(np.sum(np.where(moving, s["slip_speed"], 0.0)) / n)
        out["locked_fraction"] = _f(locked.sum() / n)
        first = np.flatnonzero(locked)
        out["first_lock_s"] = _f(s["t"][first[0]]) if first.size else None
        out["max_pressure"] = _f(np.max(s["Pb"]))
        out["max_torque_Nm"] = _f(np.max(s["Tb"]))
        out["mean_torque_Nm"] = _f(np.sum(np.where(moving, s["Tb"], 0.0)) / n)
        if case.controllers[0] in ("rule", "rfpt"):
            # cycles where the realized jerk can follow: wheel turning, pressure not clipped
            active = moving & (s["omega"] > 0.0) & (s["Pb"] > 0.0)
            err = (s["jerk_desired"] - s["jerk_realized"])[active]
            more = active & np.isclose(s["jerk_desired"], -float(params["abs"]["Dw_max"]))
            dw = -float(params["abs"]["Dw_max"])
            out["brake_more_fraction"] = _f(np.sum(moving & np.isclose(s["jerk_desired"], dw)) / n)
            out["rms_jerk_error"] = _f(np.sqrt(np.mean(err**2))) if err.size else None
            out["median_abs_jerk_error"] = _f(np.median(np.abs(err))) if err.size else None
            out["brake_more_jerk_realized_over_desired"] = (
                _f(np.median(s["jerk_realized"][more]) / -float(params["abs"]["Dw_max"]))
                if more.any()
                else None
            )
        t_d = np.asarray(s["t"])
        out["distance_at_16s_m"] = _f(np.interp(EX1_FIGURE_S, t_d, s["distance"]))
    return out


def mu_checks() -> dict[str, Any]:
    """Table 3.1 curves: peak slip and friction, friction at a few slips, speed factor."""

    out = {}
    for name in ROADS:
        lam0, mu0, mu52, at = (
            np.asarray(v) for v in _road_checks(road_coefficients(ROAD_INDEX[name]))
        )
        out[name] = {
            "B": list(ROADS[name]),
            "peak_slip": float(lam0),
            "peak_mu": float(mu0),
            "peak_mu_at_52_m_s": float(mu52),
            "mu_at_slip": {str(s): float(m) for s, m in zip(MU_CHECK_SLIPS, at, strict=True)},
        }
    return out


#: the slips at which :func:`mu_checks` gives each road's friction
MU_CHECK_SLIPS = (0.05, 0.1, 0.5, 1.0)


@jax.jit
def _road_checks(B):
    """One road's :func:`mu_checks` numbers, compiled once for every road (``B`` traced)."""
    lam0, mu0 = peak(B, 0.0)
    _, mu52 = peak(B, 52.0)
    at = jnp.stack([burckhardt(jnp.asarray(s), 0.0, B) for s in MU_CHECK_SLIPS])
    return lam0, mu0, mu52, at


# ------------------------------------------------------------------------------ claims


def _case(cases, name, key):
    v = cases[name][key]
    if v is None:
        raise KeyError(name)
    return v


#: why the rule does not keep mu near its peak (docs/ch12-abs.md, "Why the rule falls short")
_HILL_CLIMBER = (
    "the rule is a hill climber on theta in time: with the printed e^(-B4 v) friction also "
    "rises as the car slows at constant slip, so theta' > 0 keeps it braking harder past the "
    "peak until the wheel locks (7.1 s, a third of Ex2's braking)."
)


_FUTURE = (
    "Thus, a possible development could be restructuring and applying improver techniques, "
    "like RFPT, in this approach."
)
_MORE = (
    "Compared to the changing road conditions, Fig. 12.6 reveals that the friction coefficient "
    "is kept at relatively high value with even more braking (Fig. 12.7) and even more "
    "relative velocity (Fig. 12.8)."
)


def _check(quote, source, rule_, reason):
    return {"quote": quote, "source": source, "kind": "check", "rule": rule_,
            "rule_reason": reason}  # fmt: skip


_NOT_THESIS = "the thesis runs only the rule on Ex1 and Ex2: this case is the project's own"


def claims(cases: Mapping[str, Mapping[str, Any]]) -> list[dict[str, Any]]:
    """The chapter's claims, measured on the cases (a claim whose cases were not run is left
    out)."""
    specs = [
        (
            "Ex1 stops within the 16 s of Figs. 12.2-12.5 (stop time of ex1, s)",
            lambda c: _case(c, "ex1", "stop_time_s"),
            _check(
                "0-5s: dry, 5-7s: wet, 7-9s: snowy, 9-11s: wet, and 11-16s: dry.",
                "ch. 12.3, Fig. 12.2 (caption)",
                f"stop time (s) ≤ {EX1_FIGURE_S:g}",
                "the figures' time axis, not a statement",
            ),
        ),
        (
            "mu is kept high on dry asphalt (Fig. 12.6): mean mu/mu* over Ex2's braking",
            lambda c: _case(c, "ex2", "mean_mu_over_peak"),
            {
                "quote": "The velocity decrease smoothly and the friction coefficient is kept "
                "at high.",
                "source": "ch. 12.3, Fig. 12.6 (caption)",
                "words": "kept high (a fraction of its peak)",
                "lhs": "mean mu/mu*",
                "miss": _HILL_CLIMBER,
            },
        ),
        (
            "the slip speed v - r omega is kept high (Figs. 12.4, 12.8) without locking the "
            "wheel: fraction of Ex2's braking with the wheel locked",
            lambda c: _case(c, "ex2", "locked_fraction"),
            _check(
                "The relative velocity is kept high during the whole session.",
                "ch. 12.3, Fig. 12.8 (caption)",
                "locked fraction = 0",
                "an ABS does not lock the wheel: the thesis says so of no run",
            )
            | {"miss": _HILL_CLIMBER},
        ),
        (
            "dry asphalt brakes considerably shorter than the changing roads (Figs. 12.5, 12.9): "
            "distance ratio ex2/ex1",
            lambda c: _case(c, "ex2", "stop_distance_m") / _case(c, "ex1", "stop_distance_m"),
            {
                "quote": "The braking route becomes considerably shorter, too (see Fig. 12.9).",
                "source": "ch. 12.3, Fig. 12.9",
                "words": "significantly / considerably / obvious (better, smaller, shorter)",
                "lhs": "ex2/ex1",
                "miss": "the stop on dry asphalt is 0.72 of the changing roads': "
                "shorter, but not by the factor 2 'considerably' is read as here (docs/claims.md).",
            },
        ),
        (
            "Ex2 brakes even more than Ex1 (Fig. 12.7 against Fig. 12.3): mean braking torque "
            "over the braking, ex2/ex1",
            lambda c: _case(c, "ex2", "mean_torque_Nm") / _case(c, "ex1", "mean_torque_Nm"),
            {
                "quote": _MORE,
                "source": "ch. 12.3, Fig. 12.7",
                "words": "more (an increase)",
                "lhs": "ex2/ex1",
            },
        ),
        (
            "Ex2 has even more relative velocity than Ex1 (Fig. 12.8 against Fig. 12.4): mean "
            "v - r omega over the braking, ex2/ex1",
            lambda c: (
                _case(c, "ex2", "mean_slip_speed_m_s") / _case(c, "ex1", "mean_slip_speed_m_s")
            ),
            {
                "quote": _MORE,
                "source": "ch. 12.3, Fig. 12.8",
                "words": "more (an increase)",
                "lhs": "ex2/ex1",
            },
        ),
        (
            "the rule brakes shorter than locked wheels (a car without ABS, ch. 12.3): "
            "distance ratio ex2/ex2-locked",
            lambda c: (
                _case(c, "ex2", "stop_distance_m") / _case(c, "ex2-locked", "stop_distance_m")
            ),
            _check(
                "The braking distance is similar to a Lotus Elise S2's non official braking "
                "route which does not have ABS (see [66]).",
                "ch. 12.3",
                "ex2/ex2-locked < 1",
                _NOT_THESIS,
            ),
        ),
        (
            "the rule comes close to the physical limit on dry asphalt: ex2's ratio to the limit",
            lambda c: _case(c, "ex2", "ratio_to_limit"),
            _check(
                "The braking route becomes considerably shorter, too (see Fig. 12.9).",
                "ch. 12.3",
                "ex2/limit ≤ 1.1",
                "the project's benchmark: the thesis compares with no limit",
            )
            | {
                "miss": "the rule stops 1.3x the physical limit's distance: it climbs the "
                "friction curve in time, past the peak, and locks the wheel for a third of the "
                "braking (1.22x with the speed term on the slip, where it no longer locks)."
            },
        ),
        (
            "(not a thesis claim) the stop hardly depends on the wheel inertia: distance ratio "
            "ex2-realistic-J/ex2 (J = 1 vs the printed 500 kg m^2)",
            lambda c: (
                _case(c, "ex2-realistic-J", "stop_distance_m") / _case(c, "ex2", "stop_distance_m")
            ),
            _check(
                "$J = 500 kgm^2$",
                "ch. 12.3",
                "0.9 ≤ ex2-realistic-J/ex2 ≤ 1.1",
                "within 10 %: " + _NOT_THESIS,
            ),
        ),
        (
            "RFPT (future work 6) realizes the desired wheel jerk better: median |desired - "
            "realized omega''| ratio ex2-rfpt/ex2",
            lambda c: (
                _case(c, "ex2-rfpt", "median_abs_jerk_error")
                / _case(c, "ex2", "median_abs_jerk_error")
            ),
            _check(_FUTURE, "ch. 13.3", "ex2-rfpt/ex2 < 1", _NOT_THESIS),
        ),
        (
            "RFPT shortens the rule's stop on dry asphalt: distance ratio ex2-rfpt/ex2",
            lambda c: _case(c, "ex2-rfpt", "stop_distance_m") / _case(c, "ex2", "stop_distance_m"),
            _check(_FUTURE, "ch. 13.3", "ex2-rfpt/ex2 < 1", _NOT_THESIS),
        ),
        (
            "RFPT shortens the rule's stop on the changing roads: distance ratio ex1-rfpt/ex1",
            lambda c: _case(c, "ex1-rfpt", "stop_distance_m") / _case(c, "ex1", "stop_distance_m"),
            _check(_FUTURE, "ch. 13.3", "ex1-rfpt/ex1 < 1", _NOT_THESIS),
        ),
        (
            "the braking route on dry asphalt is decreased significantly against the changing "
            "roads (Fig. 12.9 caption): distance ratio ex2/ex1",
            lambda c: _case(c, "ex2", "stop_distance_m") / _case(c, "ex1", "stop_distance_m"),
            {
                "quote": "The braking route is decreased significantly compared to the changing "
                "road conditions (see Fig. 12.5).",
                "source": "ch. 12.3, Fig. 12.9 (caption)",
                "words": "significantly / considerably / obvious (better, smaller, shorter)",
                "lhs": "ex2/ex1",
                "miss": "as claim #3: the stop on dry asphalt is 0.72 of the changing roads'.",
            },
        ),
        (
            "compared to the changing roads the friction coefficient is kept at a relatively "
            "high value on dry asphalt (Fig. 12.6 against Fig. 12.2): mean mu/mu* over the "
            "braking, ex2/ex1",
            lambda c: _case(c, "ex2", "mean_mu_over_peak") / _case(c, "ex1", "mean_mu_over_peak"),
            {
                "quote": _MORE,
                "source": "ch. 12.3, Fig. 12.6",
                "words": "more (an increase)",
                "lhs": "ex2/ex1",
            },
        ),
    ]
    out = []
    for text, measure, meta in specs:
        try:
            value = float(measure(cases))
        except KeyError:
            continue
        out.append(claim_entry(text, value, **meta))
    return out


def closing_note(cases: Mapping[str, Mapping[str, Any]]) -> str:
    """How the thesis's rule compares with the limit and with the RFPT extension."""

    def get(name, key):
        return cases.get(name, {}).get(key)

    parts = []
    for ex, what in (("ex2", "dry asphalt (Ex2)"), ("ex1", "the changing roads (Ex1)")):
        r, lim = get(ex, "stop_distance_m"), get(ex, "limit_distance_m")
        if r is None or lim is None:
            continue
        text = (
            f"On {what} from 52 m/s the thesis's rule stops in {r:.1f} m, "
            f"{get(ex, 'ratio_to_limit'):.3f}x the physical limit of {lim:.1f} m"
        )
        lk, ideal = (
            get(f"{ex}-locked", "stop_distance_m"),
            get(f"{ex}-ideal-slip", "ratio_to_limit"),
        )
        if lk is not None:
            text += f" (locked wheels: {lk:.1f} m, {get(f'{ex}-locked', 'ratio_to_limit'):.3f}x"
            text += f"; the ideal slip controller: {ideal:.4f}x)" if ideal is not None else ")"
        rf = get(f"{ex}-rfpt", "stop_distance_m")
        if rf is not None:
            text += (
                f"; the RFPT extension stops in {rf:.1f} m "
                f"({get(f'{ex}-rfpt', 'ratio_to_limit'):.3f}x)"
            )
        parts.append(text + ".")
    lf, mu = get("ex2", "locked_fraction"), get("ex2", "mean_mu_over_peak")
    first = get("ex2", "first_lock_s")
    if lf is not None and mu is not None and first is not None:
        parts.append(
            f"The rule does not hold the peak: over Ex2 the friction averages {mu:.2f} of the "
            f"road's peak and the wheel is locked for {100 * lf:.0f}% of the braking (first lock "
            f"at {first:.2f} s): the e^(-B4 v) factor of (3.27) makes the "
            "friction rise as the car slows, so theta'_est > 0 keeps the rule in its "
            "'brake more' branch past the peak."
        )
    elif lf is not None and mu is not None:  # e.g. the speed term on the slip: no lock
        parts.append(
            f"Over Ex2 the friction averages {mu:.2f} of the road's peak and the wheel never locks."
        )
    j1, j500 = get("ex2-realistic-J", "stop_distance_m"), get("ex2", "stop_distance_m")
    if j1 is not None and j500 is not None:
        parts.append(
            f"With a realistic J = 1 kg m^2 the rule stops in {j1:.1f} m "
            f"({get('ex2-realistic-J', 'ratio_to_limit'):.3f}x): the rule prescribes wheel "
            "kinematics, so the inertia changes the torques, hardly the stop."
        )
    q_r = get("ex2", "brake_more_jerk_realized_over_desired")
    q_f = get("ex2-rfpt", "brake_more_jerk_realized_over_desired")
    if q_r is not None and q_f is not None:
        parts.append(
            f"In the 'brake more' branch the rule realizes {q_r:.2f} of the desired wheel jerk "
            f"at a 1 ms cycle (the model's tau^ and the held pressure), the RFPT extension "
            f"{q_f:.2f}; it cannot repair the rule's decision logic, so the stop changes by a "
            "few per cent only."
        )
    return " ".join(parts)


# ------------------------------------------------------------------------------ run


def run_all(
    names: Sequence[str] | None = None, settings=None, base: Mapping[str, Any] | None = None
) -> dict[str, CaseRun]:

    runner = Runner(settings)
    chosen = [c.name for c in CASES] if names is None else list(names)
    return {name: runner.run(case(name), base) for name in chosen}


def summary(runs: Mapping[str, CaseRun], settings, params=None) -> dict[str, Any]:
    """The chapter's summary: cases, claims, closing note, Table 3.1 checks, base params."""

    cases = {name: r.metrics for name, r in runs.items()}
    return {
        "experiment": BASE.name,
        "description": BASE.description,
        "settings": {
            "dt_cycle": settings.dt_cycle,
            "horizon": settings.horizon,
            "substeps": settings.substeps,
        },
        "cases": cases,
        "claims": claims(cases),
        "note": closing_note(cases),
        "mu_checks": mu_checks(),
        "params": PARAMS if params is None else params,
        "labels": dict(LABELS),
        "timing_s": {
            name: {"compile": round(r.compile_s, 3), "run": round(r.run_s, 3)}
            for name, r in runs.items()
        },
    }


def write_run(out: Path, runs: Mapping[str, CaseRun], settings) -> dict[str, Any]:
    """``summary.json``, figures and ``trajectories.npz`` into ``out`` (atomically)."""

    summ = summary(runs, settings)
    with atomic_directory(out) as tmp:
        write_json(tmp / "summary.json", summ)
        figures.write_all(tmp, runs, summ)
        arrays = {f"{name}/{k}": v for name, r in runs.items() for k, v in r.series.items()}
        np.savez_compressed(tmp / "trajectories.npz", **arrays)
    return summ


# ------------------------------------------------------------------------------ CLI


def main(argv: Sequence[str] | None = None) -> int:
    enable_x64()
    ap = argparse.ArgumentParser(
        prog="python -m rfpt_jax.experiments.ch12_abs.runs", description=__doc__
    )
    sub = ap.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="run the ch12-abs cases")
    r.add_argument("--out", default="runs/ch12-abs")
    r.add_argument("--cases", help="comma-separated case names (default: all)")
    r.add_argument("--horizon", type=float, help="seconds (default: the experiment's)")
    args = ap.parse_args(argv)

    names = None
    if args.cases:
        names = [n.strip() for n in args.cases.split(",") if n.strip()]
        try:
            for n in names:
                case(n)
        except KeyError as e:
            print(f"error: {e.args[0]}", file=sys.stderr)
            return 2
    settings = SETTINGS if args.horizon is None else replace(SETTINGS, horizon=args.horizon)
    runs = run_all(names, settings)
    summ = write_run(Path(args.out), runs, settings)
    w = max(len(n) for n in runs)
    print(f"{'case'.ljust(w)}  stop_m    stop_s  limit_m  ratio")
    for name, m in summ["cases"].items():
        d, t, lim, q = (m["stop_distance_m"], m["stop_time_s"], m["limit_distance_m"],
                        m["ratio_to_limit"])  # fmt: skip
        fmt = lambda v, f: "-" if v is None else format(v, f)  # noqa: E731
        print(f"{name.ljust(w)}  {fmt(d, '7.2f')}  {fmt(t, '6.2f')}  {lim:7.2f}  {fmt(q, '.3f')}")
    for c in summ["claims"]:
        print(f"[{'HOLDS' if c['holds'] else 'FAILS'}] {c['claim']}: {c['measured']:.4g}")
    print(summ["note"])
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
