"""Experiment ``ch7-double-pendulum``: a cart with two free pendulums following a spline, with
PID, RFPT with a fixed ``A`` and RFPT with the fuzzy-like tuning of ``A`` (thesis ch. 7.2,
Figs. 7.3-7.7).

Plant (3.15) with ``M = 20, m1 = m2 = 8, L1 = L2 = 2, g = 9.81``; the approximate model has the
same structure with ``M^ = 10, m1^ = 4, m2^ = 6`` (:mod:`rfpt_jax.plants.double_pendulum_cart`).
Only the cart is driven; the response is the cart acceleration ``xc''``.  PID (7.5) with
``Lambda = 5/s``; ``dt_cycle = 1 ms`` (the thesis's max step).

==== =================================================================================
C1   PID through the approximate inverse model (no RFPT)
C2   RFPT, vector form of ch. 7.2 (G2 on ``xc''``), fixed ``A = 1e-6``, ``B = 1, K = -3.2e4``
C3   the same with the fuzzy-like tuning: ``A_i = 10^(-8 + 0.4 i)``, ``i = 0..9``,
     ``varsigma = 0.4``, ``Delta = 2 varsigma``, ``|zeta'| = 200/s``
==== =================================================================================

Choices where the thesis is open (``docs/ch7-double-pendulum.md``):

* nominal path: the C² cubic spline ("a third order spline function", ch. 7.2) through the
  waypoints :data:`KNOTS_T` / :data:`KNOTS_X` (0 -> 2 -> -1 -> 1.5 -> -2 -> 1 -> 0 m, 5 s
  apart), clamped to zero velocity at both ends (a rest-to-rest motion;
  :func:`rfpt_jax.spline.clamped`): position, velocity and acceleration are continuous, the
  cart passes the interior waypoints without stopping;
* ``zeta0 = 4`` (the centre on ``i = 5``, ``A_5 = 1e-6``, the C2 value);
* ``zeta`` saturates at the ends of the grid ``i Delta in [0, 7.2]`` (``zeta_ends = 1``, see
  :mod:`rfpt_jax.tuning`): with ``|zeta'| = 200/s`` a free ``zeta`` leaves the grid within
  tens of milliseconds and the weights go uniform, while Figs. 7.5-7.7 show weights moving
  across the grid with "approximately stagnating periods" (a centre waiting at an end);
  the summary reports the share of cycles ``zeta`` sits at each end
  (``zeta_share_low``/``zeta_share_high``);
* start: cart at rest at 0, both pendulums hanging at rest (``theta = -pi/2``);
* metrics over the whole run ``[0, 30 s]``; the "band" is ``|xc_N - xc| <= 1 mm`` (the shares
  for 0.5 and 0.2 mm are reported too).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from rfpt_jax import controllers as ctl
from rfpt_jax import kinematic, plotting, rfpt, spline, tuning
from rfpt_jax.experiments.base import (
    Claim,
    Experiment,
    Reading,
    Settings,
    simulate_controller,
)
from rfpt_jax.plants.double_pendulum_cart import MODEL_PARAMS, TRUE_PARAMS, DoublePendulumCart

PLANT = DoublePendulumCart()
N_A = 10
KNOTS_T = (0.0, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0)
KNOTS_X = (0.0, 2.0, -1.0, 1.5, -2.0, 1.0, 0.0)
BAND = 1e-3  # m
EXTRA_BANDS = (5e-4, 2e-4)  # reported as band_share_<band>

PARAMS: dict[str, Any] = {
    "plant": dict(TRUE_PARAMS),
    "model": dict(MODEL_PARAMS),
    "kinematic": {"Lambda": 5.0},
    "rfpt": {
        "G2": {"A": 1e-6, "B": 1.0, "K": -3.2e4},
        "G2tuned": {
            "B": 1.0,
            "K": -3.2e4,
            "logA0": -8.0,
            "dlogA": 0.4,
            "Delta": 0.8,
            "varsigma": 0.4,
            "zeta0": 4.0,
            "v_zeta": 200.0,
            "zeta_ends": tuning.ZETA_SATURATE,
            # the ζ schedule that `rfpt tune` optimises (off: the sign rule moves ζ)
            "zeta_schedule": 0.0,
            "zeta_knots": [4.0] * 31,
            "zeta_t1": 30.0,
        },
    },
    "initial_state": {"theta1": -math.pi / 2, "theta2": -math.pi / 2, "xc": 0.0},
}

SETTINGS = Settings(dt_cycle=1e-3, horizon=30.0, window_start=0.0, substeps=2)


#: the nominal path: C² cubic spline through the waypoints, zero velocity at both ends
PATH = spline.clamped(KNOTS_T, KNOTS_X, v0=0.0, v1=0.0)


def nominal(t: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """The nominal cart path ``x_N, x_N', x_N''`` at ``t`` (:data:`PATH`)."""
    return spline.evaluate(PATH, t)


def tracking(meas: ctl.Measurement, params: Mapping[str, Any]) -> kinematic.Tracking:
    x_n, x_d_n, x_dd_n = nominal(meas.t)
    return kinematic.Tracking(
        q_n=jnp.reshape(x_n, (1,)),
        q_d_n=jnp.reshape(x_d_n, (1,)),
        q_dd_n=jnp.reshape(x_dd_n, (1,)),
        q=meas.x[2:3],
        q_d=meas.x[5:6],
    )


def initial_state(params: Mapping[str, Any]):
    s = params["initial_state"]
    z = jnp.zeros(())
    return jnp.stack([s["theta1"], s["theta2"], s["xc"], z, z, z])


def error_fn(t, x, params):
    """``e = xc_N - xc`` and ``e' = xc_N' - xc'``."""
    x_n, x_d_n, _ = nominal(t)
    return jnp.stack([x_n - x[2], x_d_n - x[5]])


CONTROLLERS = {
    "C1": lambda: ctl.inverse_dynamics(PLANT, kinematic.pid, tracking),
    "C2": lambda: ctl.response_rfpt(PLANT, kinematic.pid, tracking, rfpt.vector(), key="G2"),
    "C3": lambda: ctl.response_rfpt(
        PLANT,
        kinematic.pid,
        tracking,
        tuning.tuned(rfpt.vector(), N_A, SETTINGS.dt_cycle),
        key="G2tuned",
    ),
}

LABELS = {"C1": "PID", "C2": "RFPT, A = 1e-6", "C3": "RFPT + fuzzy-like tuning"}


#: the ends of the tuned transform's grid ``i Delta``, ``i = 0..N_A-1``
ZETA_LOW, ZETA_HIGH = 0.0, (N_A - 1) * PARAMS["rfpt"]["G2tuned"]["Delta"]


def zeta_end_shares(aux: np.ndarray, sel: np.ndarray) -> dict[str, float | None]:
    """Shares of the selected cycles with the tuned transform's ``zeta`` (``aux[:, N_A]``) at
    or beyond the low / high end of the grid (``None`` for a controller without tuning).
    The default grid (``Delta = 0.8``) is assumed; ``--set rfpt.G2tuned.Delta`` moves it."""
    if aux.shape[1] != N_A + 1 or not np.any(sel):
        return {"zeta_share_low": None, "zeta_share_high": None}
    z = aux[sel, N_A]
    tol = 1e-9
    return {
        "zeta_share_low": float(np.mean(z <= ZETA_LOW + tol)),
        "zeta_share_high": float(np.mean(z >= ZETA_HIGH - tol)),
    }


def band_share(result, settings: Settings) -> dict[str, float | None]:
    """Share of the saved samples (before any divergence) with ``|xc_N - xc| <= BAND`` (and
    the :data:`EXTRA_BANDS`), and the shares of ``zeta`` at the grid's ends
    (:func:`zeta_end_shares`)."""
    tr = result.trajectory
    t = np.asarray(tr.t)
    sel = t < float(result.metrics.diverged_at)
    xn = np.asarray(jax.vmap(lambda tt: nominal(tt)[0])(tr.t))
    e = np.abs(xn - np.asarray(tr.states)[:, 2])[sel]
    out = {"band_share": float(np.mean(e <= BAND)) if e.size else None}
    for b in EXTRA_BANDS:
        out[f"band_share_{b:g}"] = float(np.mean(e <= b)) if e.size else None
    return out | zeta_end_shares(np.asarray(tr.aux), sel)


def _get(m, c, key, bad):
    v = m[c]
    if v["diverged"] or v.get(key) is None:
        return bad
    return v[key]


def _vs_best(m, key, bad, c="C3", others=("C1", "C2")):
    """``c``'s value over the best (smallest) of ``others``'."""
    return _get(m, c, key, bad) / min(_get(m, o, key, bad) for o in others)


_TUNING_ONLY = (
    "RFPT improves the PID controller's results, but stable trajectory tracking is achieved "
    "only if the parameter tuning is switched on (C_3) ."
)

CLAIMS = (
    Claim(
        "stable tracking only with the parameter tuning: C3's RMS cart error over the best of "
        "C1 and C2",
        lambda m: _vs_best(m, "rms_e", math.inf),
        quote=_TUNING_ONLY,
        source="ch. 7.2, Fig. 7.3 (caption)",
        words="the best / the most accurate / only with",
        lhs="C3/best of C1, C2",
    ),
    Claim(
        "C3's max cart error over the best of C1 and C2 (the same sentence measured by the peak)",
        lambda m: _vs_best(m, "max_abs_e", math.inf),
        quote=_TUNING_ONLY,
        source="ch. 7.2, Fig. 7.3 (caption)",
        kind="check",
        lhs="C3/best of C1, C2",
        rule="C3/best of C1, C2 < 1",
        rule_reason="claim #0 by the peak error instead of the RMS: a check, so that the "
        "sentence counts once",
    ),
    Claim(
        f"C3 is within {BAND} m of the nominal for a larger share of time than C1 and C2 "
        "(C3's share over the best other's)",
        lambda m: (
            _get(m, "C3", "band_share", 0.0)
            / max(_get(m, c, "band_share", 0.0) for c in ("C1", "C2"))
        ),
        quote="With parameter tuning (C_3 ; lower) the trajectory tracking is well achieved.",
        source="ch. 7.2, Fig. 7.3",
        kind="check",
        lhs="C3 share / best other",
        rule="C3 share / best other > 1",
        rule_reason=f"the project's band of {BAND} m: the thesis states no band",
        miss="With zeta kept on the grid (the default) C3 is within 1 mm 51% of the time against "
        "C2's 100%; with zeta free (past the grid's end 99% of the time, a fixed blend led by "
        "the largest A) C3 and C2 are both within 1 mm all the time, a tie, and reflecting "
        "zeta at the ends gives 76%.",
    ),
    Claim(
        "RFPT improves the PID controller's results: RMS cart error C2/C1",
        lambda m: _get(m, "C2", "rms_e", math.inf) / _get(m, "C1", "rms_e", math.inf),
        quote=_TUNING_ONLY,
        source="ch. 7.2, Fig. 7.3 (caption)",
        words="better / more accurate / improves / reduces / shorter",
        lhs="C2/C1",
    ),
    Claim(
        f"with A fixed (C2) the tracking is somewhere accurate but somewhere very poor: C2's "
        f"share of time within {BAND} m of the nominal",
        lambda m: _get(m, "C2", "band_share", math.nan),
        quote="If parameter A is fixed at 10^{-6} (C_2 ; middle), then the trajectory tracking "
        "is somewhere accurate but somewhere very poor.",
        source="ch. 7.2, Fig. 7.3",
        words="somewhere accurate but somewhere very poor",
        lhs="C2 share",
        miss="C2 (A = 1e-6 fixed) stays within 1 mm of the nominal the whole run here.",
    ),
    Claim(
        "the proposed parameter tuning causes tracking error reduction (Fig. 7.4 caption): RMS "
        "cart error C3/C2 (tuning on over A fixed)",
        lambda m: _get(m, "C3", "rms_e", math.inf) / _get(m, "C2", "rms_e", math.inf),
        quote="The proposed parameter tuning causes tracking error reduction.",
        source="ch. 7.2, Fig. 7.4 (caption)",
        words="better / more accurate / improves / reduces / shorter",
        lhs="C3/C2",
    ),
    Claim(
        "RFPT with a fixed parameter ameliorates the controller's results (ch. 7.3): RMS cart "
        "error C2/C1",
        lambda m: _get(m, "C2", "rms_e", math.inf) / _get(m, "C1", "rms_e", math.inf),
        quote="The results show that though RFPT with fixed parameter can ameliorate the "
        "controllers' results in many cases, stable improvement is not always achievable.",
        source="ch. 7.3, Fig. 7.3",
        words="better / more accurate / improves / reduces / shorter",
        lhs="C2/C1",
    ),
    Claim(
        "the tuning helps the fixed parameter's deficiency (ch. 7.3): RMS cart error C3/C2",
        lambda m: _get(m, "C3", "rms_e", math.inf) / _get(m, "C2", "rms_e", math.inf),
        quote="The proposed tuning technique can help this deficiency and precise trajectory "
        "tracking can be achieved when the parameter tuning is switched on.",
        source="ch. 7.3, Fig. 7.3",
        words="better / more accurate / improves / reduces / shorter",
        lhs="C3/C2",
    ),
)


def extend(out_dir: Path, summary: dict[str, Any], params: Mapping[str, Any], settings: Settings):
    """Fig. 7.3 (phase plots of the three controllers), Fig. 7.4 (C3's tracking error) and
    Figs. 7.5-7.7 (C3's weights in three 10-s excerpts)."""

    runs = {c: simulate_controller(EXPERIMENT, c, params, settings) for c in CONTROLLERS}
    out = Path(out_dir)
    fig, axes = plotting.subplots(3, 1, figsize=(7, 10), sharex=True)
    for ax, (c, run) in zip(axes, runs.items(), strict=True):
        tr = run.result.trajectory
        xn, xdn, _ = jax.vmap(nominal)(tr.t)
        ax.plot(xn, xdn, "k", lw=1.0, label="nominal")
        ax.plot(tr.states[:, 2], tr.states[:, 5], "b", lw=0.6, label="realized")
        ax.set_title(f"{c}: {LABELS[c]}")
        ax.set_ylabel("xc' [m/s]")
        ax.legend(loc="upper right", fontsize=7)
    axes[-1].set_xlabel("xc [m]")
    fig.tight_layout()
    fig.savefig(out / "ch7-double-pendulum_phase.png", dpi=110)
    plotting.close(fig)
    fig, ax = plotting.subplots(figsize=(9, 4))
    for c, run in runs.items():
        tr = run.result.trajectory
        xn = jax.vmap(nominal)(tr.t)[0]
        ax.plot(tr.t, np.asarray(xn) - np.asarray(tr.states[:, 2]), lw=0.7, label=c)
    ax.axhspan(-BAND, BAND, color="grey", alpha=0.2)
    ax.set_yscale("symlog", linthresh=1e-3)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("xc_N - xc [m]")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "ch7-double-pendulum_errors.png", dpi=110)
    plotting.close(fig)
    a = np.asarray(runs["C3"].result.trajectory.aux)
    t = np.asarray(runs["C3"].result.trajectory.t)
    fig, axes = plotting.subplots(4, 1, figsize=(9, 11))
    for ax, (t0, t1) in zip(axes[:3], ((0, 10), (10, 20), (20, 30)), strict=True):
        sel = (t >= t0) & (t < t1)
        for i in range(N_A):
            ax.plot(t[sel], a[sel, i], lw=0.6, label=f"w_{i}")
        ax.set_ylabel("weights")
        ax.set_title(f"C3 weights, {t0}-{t1} s")
    axes[0].legend(ncol=5, fontsize=6)
    axes[3].plot(t, a[:, N_A], "k", lw=0.6)
    axes[3].set_ylabel("zeta")
    axes[3].set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(out / "ch7-double-pendulum_weights.png", dpi=110)
    plotting.close(fig)
    summary["C3_zeta"] = {"min": float(a[:, N_A].min()), "max": float(a[:, N_A].max())}


READINGS = (
    Reading(
        name="zeta-free",
        description="zeta free to leave the grid i Delta in [0, 7.2] (the behaviour before #15)",
        overrides={"rfpt.G2tuned.zeta_ends": tuning.ZETA_FREE},
        quote="Approximately stagnating periods can also be observed, as well as sessions when "
        "the function moves to negative direction.",
    ),
    Reading(
        name="zeta-reflect",
        description="zeta reflected at the ends of the grid, its direction turned inwards",
        overrides={"rfpt.G2tuned.zeta_ends": tuning.ZETA_REFLECT},
        quote="Approximately stagnating periods can also be observed, as well as sessions when "
        "the function moves to negative direction.",
    ),
)

EXPERIMENT = Experiment(
    name="ch7-double-pendulum",
    description="Cart + double pendulum on a spline: PID, RFPT (A fixed), RFPT + tuning (ch. 7)",
    plant=PLANT,
    params=PARAMS,
    settings=SETTINGS,
    controllers=CONTROLLERS,
    initial_state=initial_state,
    error_fn=error_fn,
    error_names=("e", "e_d"),
    class_errors=("e",),  # the tracked coordinate; e_d is its rate
    claims=CLAIMS,
    labels=LABELS,
    extra_metrics=band_share,
    extend=extend,
    readings=READINGS,
)
