"""The case matrix of ch. 11.2 simulated: one compile per controller and cycle time, ``vmap``
over the cases (:func:`run_cases`), the dense replay between sampling instants, the error
statistics and the RFPT ``A`` sweep.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping, Sequence
from typing import Any

import diffrax
import jax
import jax.numpy as jnp
import numpy as np

from rfpt_jax.experiments.base import Case, run_loop
from rfpt_jax.experiments.ch11_traffic import stationary as ts
from rfpt_jax.experiments.ch11_traffic.control import c1, c2
from rfpt_jax.experiments.ch11_traffic.experiment import BASE
from rfpt_jax.experiments.ch11_traffic.matrix import (
    ALL_CASES,
    DT_FAST,
    DT_SLOW,
    HORIZON,
    HOUR_S,
    dt_label,
    entry,
)
from rfpt_jax.experiments.ch11_traffic.scenarios import (
    PARAMS,
    PLANT,
    SUBSTEPS,
    WINDOW,
    inflow,
    nominal_emission,
)
from rfpt_jax.loop import SimResult
from rfpt_jax.params import as_arrays
from rfpt_jax.plants.traffic import TRUE_PARAMS, emission_factor


def case_params(base: Mapping[str, Any], example: int, model: str) -> dict[str, Any]:
    """``base`` with the scenario set and ``params["model"]`` = the controller's parameters
    (the true plant's for ``"exact"``, ``base["model"]`` for ``"approx"``)."""
    plant = {**base["plant"], "scenario": float(example)}
    physical = {k: plant[k] for k in TRUE_PARAMS}
    chosen = physical if model == "exact" else dict(base["model"])
    return {**base, "plant": plant, "model": chosen}


def with_fit(params: Mapping[str, Any]) -> dict[str, Any]:
    """``params`` plus ``"emission_fit"``: the E_f fit of ``params["model"]``, computed here."""
    model = as_arrays({k: params["model"][k] for k in TRUE_PARAMS})
    return {**params, "emission_fit": np.asarray(ts.emission_fit(model))}


def simulate_batch(
    controller: str,
    dt: float,
    params_list: Sequence[Mapping[str, Any]],
    *,
    horizon: float | None = None,
    window: tuple[float, float] = WINDOW,
    substeps: int = SUBSTEPS,
) -> SimResult:
    """One compile for ``controller`` at cycle ``dt``; ``vmap`` over the parameter trees
    (:func:`rfpt_jax.experiments.base.run_loop`, the loop of every run, sweep and tune).  The
    jitted loop is kept per (controller, cycle, horizon, substeps, window), so the ledger's
    readings of ch. 11, which change only parameter values, do not compile it again."""
    horizon = HORIZON.get(dt, 6.0) if horizon is None else horizon
    n_cycles = int(round(horizon / dt))
    run = _batch_loop(controller, float(dt), n_cycles, substeps, tuple(map(float, window)))
    stacked = jax.tree.map(lambda *a: jnp.stack(a), *[as_arrays(p) for p in params_list])
    return run(stacked)


@functools.cache
def _batch_loop(
    controller: str, dt: float, n_cycles: int, substeps: int, window: tuple[float, float]
) -> Any:
    """The jitted, vmapped loop of :func:`simulate_batch` (jax.jit caches by shapes)."""
    ctrl = {"C1": c1, "C2": c2}[controller]("model")

    def run(p):  # the loop every run, sweep and tune calls, vmapped over the cases
        return run_loop(
            BASE,
            ctrl,
            p,
            dt_cycle=dt,
            n_cycles=n_cycles,
            substeps=substeps,
            window=window,
            save=True,
        )

    return jax.jit(jax.vmap(run))


@functools.partial(jax.jit, static_argnames="substeps")
def _replay(p, t, states, u, dt, substeps: int):
    term = diffrax.ODETerm(lambda tt, y, args: PLANT.vector_field(tt, y, args, p))
    solver = diffrax.Tsit5()
    h = dt / substeps

    def one_cycle(t0, x0, u0):
        state = solver.init(term, t0, t0 + h, x0, u0)

        def sub(carry, k):
            y, s = carry
            ta = t0 + k * h
            y_new, _, _, s, _ = solver.step(term, ta, ta + h, y, u0, s, made_jump=False)
            return (y_new, s), y

        _, ys = jax.lax.scan(sub, (x0, state), jnp.arange(substeps, dtype=float))
        return ys

    return jax.vmap(one_cycle)(t, states, u)


def dense_states(traj_states, traj_u, t, params, dt: float, substeps: int = SUBSTEPS):
    """States at every integrator substep, replaying each cycle from its saved ``x_n, u_n``.

    Returns ``(t_dense, x_dense)`` of shapes ``(T*substeps,)`` and ``(T*substeps, 7)``: the
    error between sampling instants (what a continuous plot of Figs. 11.7/11.10 shows).  The
    replay uses the loop's own integrator (Tsit5, ``substeps`` equal steps per cycle), so its
    state at the end of cycle ``n`` is the loop's ``x_{n+1}``.
    """
    p = as_arrays(params)["plant"]
    xs = _replay(
        p, jnp.asarray(t), jnp.asarray(traj_states), jnp.asarray(traj_u), jnp.asarray(dt), substeps
    )
    td = (np.asarray(t)[:, None] + dt / substeps * np.arange(substeps)[None, :]).reshape(-1)
    return td, np.asarray(xs).reshape(-1, 7)


def error_stats(t: np.ndarray, e: np.ndarray, window: tuple[float, float] = WINDOW) -> dict:
    """RMS, mean (bias), max and sign shares of the error ``e`` over ``window``."""
    sel = (t >= window[0]) & (t <= window[1])
    w = e[sel]
    pos = float(np.mean(w > 0))
    neg = float(np.mean(w < 0))
    rms = float(np.sqrt(np.mean(w**2)))
    mean = float(np.mean(w))
    return {
        "rms": rms,
        "mean": mean,
        "max_abs": float(np.max(np.abs(w))),
        "share_positive": pos,
        "share_negative": neg,
        "share_one_sign": max(pos, neg),
        "bias_over_rms": mean / rms if rms > 0 else None,
        "samples": int(sel.sum()),
    }


def run_cases(
    base: Mapping[str, Any] = PARAMS,
    cases: Sequence[Case] = ALL_CASES,
    *,
    horizon: float | None = None,
    window: tuple[float, float] = WINDOW,
    dense: bool = True,
) -> dict[str, dict[str, Any]]:
    """Simulate ``cases`` (grouped by controller and cycle time, one compile each).

    Each result holds the saved trajectory (``t, states, u, r_d, r, r_obs``), the error at
    the sampling instants and, with ``dense``, at every integrator substep, and their
    statistics (:func:`error_stats`) plus ramp-flow and sanity figures.
    """
    out: dict[str, dict[str, Any]] = {}
    groups: dict[tuple[str, float], list[Case]] = {}
    for c in cases:
        groups.setdefault((entry(c).controller, entry(c).dt), []).append(c)
    for (controller, dt), group in groups.items():
        plist = [with_fit(case_params(base, entry(c).example, entry(c).model)) for c in group]
        res = simulate_batch(controller, dt, plist, horizon=horizon, window=window)
        # the batch to numpy once: a case is then a slice of host arrays, not a JAX slice
        # (one compiled kernel per array shape) per leaf
        trs, ms = jax.tree.map(np.asarray, res.trajectory), jax.tree.map(np.asarray, res.metrics)
        for i, (c, p) in enumerate(zip(group, plist, strict=True)):
            tr = jax.tree.map(lambda a, i=i: a[i], trs)
            m = jax.tree.map(lambda a, i=i: a[i], ms)
            pa = as_arrays(p)
            Ed, E, q0 = (np.asarray(v) for v in _signals(tr.t, tr.states, pa))
            e = Ed - E
            r2 = np.clip(tr.u[:, 0], 0.0, float(p["plant"]["r2_max"]))
            rec: dict[str, Any] = {
                "case": c,
                "params": p,
                "t": tr.t,
                "states": tr.states,
                "u": tr.u,
                "r_d": tr.r_d,
                "r": tr.r,
                "r_obs": tr.r_obs,
                "r2": r2,
                "q0": q0,
                "E_f_d": Ed,
                "error": e,
                "sampled": error_stats(tr.t, e, window),
                "diverged": bool(m.diverged),
                "solver_failures": int(m.solver_failures),
                "loop_rms": float(np.asarray(m.rms)[0]),
            }
            sel = (tr.t >= window[0]) & (tr.t <= window[1])
            top = float(p["plant"]["r2_max"])
            rec["ramp"] = {
                "mean": float(np.mean(r2[sel])),
                "min": float(np.min(r2[sel])),
                "max": float(np.max(r2[sel])),
                "share_at_0": float(np.mean(r2[sel] <= 0.0)),
                "share_at_max": float(np.mean(r2[sel] >= top)),
            }
            if dense:
                td, xd = dense_states(tr.states, tr.u, tr.t, p, dt)
                Edd, Ex, _ = (np.asarray(v) for v in _signals(td, xd, pa))
                ed = Edd - Ex
                rec.update(t_dense=td, error_dense=ed, dense=error_stats(td, ed, window))
                rec["min_density"] = float(xd[:, :4].min())
                rec["min_speed"] = float(xd[:, 4:].min())
            else:
                rec["min_density"] = float(tr.states[:, :4].min())
                rec["min_speed"] = float(tr.states[:, 4:].min())
            out[c.name] = rec
    return out


@jax.jit
def _signals(t, states, p) -> tuple[jax.Array, jax.Array, jax.Array]:
    """``E_f^d(t)``, ``E_f`` of the states and ``q0(t)`` along a run, one compiled function per
    run length (op by op each was a kernel per operation; issue 26)."""
    return nominal_emission(t, p), emission_factor(states), inflow(t, p["plant"])


def case_summary(rec: Mapping[str, Any]) -> dict[str, Any]:
    """The JSON-able part of one case."""
    c = entry(rec["case"])
    out = {
        "example": c.example,
        "model": c.model,
        "controller": c.controller,
        "dt_cycle_s": c.dt * HOUR_S,
        "sampled": rec["sampled"],
        "ramp_flow": rec["ramp"],
        "diverged": rec["diverged"],
        "solver_failures": rec["solver_failures"],
        "min_density": rec["min_density"],
        "min_speed": rec["min_speed"],
        "mean_E_f_d": float(np.mean(rec["E_f_d"])),
    }
    if "dense" in rec:
        out["dense"] = rec["dense"]
    return out


def rfpt_A_sweep(
    base: Mapping[str, Any] = PARAMS,
    A_values: Sequence[float] = tuple(np.geomspace(1e-12, 4e-10, 14)),
    *,
    example: int = 1,
    model: str = "approx",
    dts: Sequence[float] = (DT_SLOW, DT_FAST),
    horizon: float | None = None,
) -> dict[str, Any]:
    """RMS of C2's error (at the sampling instants) against ``A``, one vmapped batch per ``dt``.

    Near the solution G2 moves the deformed target by ``(r + K) A B f' ~ K A f'`` times the
    error each cycle, so ``|K| A = 0.05`` (the thesis's values) is a slow integrator.
    """
    p0 = with_fit(case_params(base, example, model))
    plist = [{**p0, "rfpt": {"G2": {**p0["rfpt"]["G2"], "A": float(a)}}} for a in A_values]
    rms: dict[str, list[float]] = {}
    diverged: dict[str, list[bool]] = {}
    for dt in dts:
        res = simulate_batch("C2", dt, plist, horizon=horizon)
        key = f"Ex{example}/C2-{model}/{dt_label(dt)}"
        div = np.asarray(res.metrics.diverged)
        r = np.asarray(res.metrics.rms)[:, 0]
        rms[key] = [float(v) if not d else float("nan") for v, d in zip(r, div, strict=True)]
        diverged[key] = [bool(d) for d in div]
    return {
        "A": [float(a) for a in A_values],
        "K": float(p0["rfpt"]["G2"]["K"]),
        "rms": rms,
        "diverged": diverged,
    }
