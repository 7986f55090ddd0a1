"""Experiment ``ch8-vdp``: the Phi^6 Van der Pol oscillator with RFPT + tuning + VS-type
stabilization (thesis ch. 8.2, Figs. 8.1-8.4).

Plant (3.8) with ``mu = 0.4, w0^2 = 0.46, alpha = 1, lam = 0.1, m = 1``; the rough model (8.2)
``Q = m^ x'' + k^ x`` with ``m^ = 2, k^ = 3 w0^2``; nominal (8.3) ``x_N = 1.5 sin(3t) tanh(3t)
+ 1``; PID (8.1) with ``Lambda = 12/s``.  ``dt_cycle = 1 ms`` (the thesis's max step).

==== =================================================================================
C1   PID through the rough inverse model (no RFPT)
C2   RFPT type 1 (G1, eq. 4.6) with the fuzzy-like tuning of ch. 7.1 and the VS-type
     stabilization of ch. 8.1: ``K = 7000, K_vssm = 700, B = -1, A_i = 10^(-3 + 0.05 i)``,
     ``i = 0..2``, ``Delta = 0.05``, ``varsigma = 1``, ``zeta0 = 1``
==== =================================================================================

Choices where the thesis is open (see ``docs/ch8-vdp.md``): ``v_zeta = 1/s``, ``beta = 0.5``,
``eps = 0.01``, ``sigma_VS = tanh``; initial state on the nominal, ``(x, x') = (1, 0)``;
20 s, metrics over ``[1 s, 20 s]`` (the first second holds the start-up transient).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from rfpt_jax import controllers as ctl
from rfpt_jax import kinematic, plotting, rfpt, tuning, vs
from rfpt_jax.experiments.base import Claim, Experiment, Reading, Settings, simulate_controller
from rfpt_jax.params import as_arrays
from rfpt_jax.plants.vdp6 import MODEL_PARAMS, NOMINAL_PARAMS, TRUE_PARAMS, VanDerPol6, nominal

PLANT = VanDerPol6()
N_A = 3  # number of A_i (static)

G1 = {
    "B": -1.0,
    "K": 7000.0,
    "K_vssm": 700.0,
    "logA0": -3.0,
    "dlogA": 0.05,
    "Delta": 0.05,
    "varsigma": 1.0,
    "zeta0": 1.0,
    "v_zeta": 1.0,
    # zeta is free (ch. 8's opening: the function "gets far from values log10 A_i")
    "zeta_ends": tuning.ZETA_FREE,
    "beta": 0.5,
    "eps": 0.01,
    # the ζ schedule that `rfpt tune` optimises (off: the sign rule of ch. 7.1 moves ζ)
    "zeta_schedule": 0.0,
    "zeta_knots": [1.0] * 21,
    "zeta_t1": 20.0,
}

PARAMS: dict[str, Any] = {
    "plant": dict(TRUE_PARAMS),
    "model": dict(MODEL_PARAMS),
    "nominal": dict(NOMINAL_PARAMS),
    "kinematic": {"Lambda": 12.0},
    "rfpt": {"G1": G1},
    "initial_state": {"x": 1.0, "x_d": 0.0},
}

SETTINGS = Settings(dt_cycle=1e-3, horizon=20.0, window_start=1.0, substeps=2)


def tracking(meas: ctl.Measurement, params: Mapping[str, Any]) -> kinematic.Tracking:
    x_n, x_d_n, x_dd_n = nominal(meas.t, params["nominal"])
    return kinematic.Tracking(
        q_n=jnp.reshape(x_n, (1,)),
        q_d_n=jnp.reshape(x_d_n, (1,)),
        q_dd_n=jnp.reshape(x_dd_n, (1,)),
        q=meas.x[0:1],
        q_d=meas.x[1:2],
    )


def initial_state(params: Mapping[str, Any]):
    s = params["initial_state"]
    return jnp.stack([s["x"], s["x_d"]])


def error_fn(t, x, params):
    """``e = x_N - x``, ``e' = x_N' - x'``."""
    x_n, x_d_n, _ = nominal(t, params["nominal"])
    return jnp.stack([x_n - x[0], x_d_n - x[1]])


#: the two forms of the fixed-point map (:func:`make_experiment`)
FORMS: dict[str, Callable[[], rfpt.Transform]] = {"vector": rfpt.vector, "scalar": rfpt.g1}


def transform(dt: float = SETTINGS.dt_cycle, form: str = "vector") -> rfpt.Transform:
    """G1 in the given ``form`` with the fuzzy-like tuning (3 A_i) and the VS-type
    stabilization."""
    return vs.stabilized(tuning.tuned(FORMS[form](), N_A, dt))


def controllers(form: str = "vector") -> dict[str, Callable[[], ctl.Controller]]:
    """C1 (PID) and C2 (G1 in ``form`` + tuning + VS)."""
    return {
        "C1": lambda: ctl.inverse_dynamics(PLANT, kinematic.pid, tracking),
        "C2": lambda: ctl.force_rfpt(
            PLANT, kinematic.pid, tracking, transform(form=form), key="G1"
        ),
    }


LABELS = {"C1": "PID (rough model)", "C2": "RFPT G1 + tuning + VS"}
CONTROLLERS = controllers()  # the default (vector) form

#: an episode must end within this time for the "stopped within a short time" claim
#: a quarter of the nominal trajectory's period (8.3), omega = 3: 'in very short time'
SHORT_S = round(2 * math.pi / 3 / 4, 4)


def _rms(m, c):
    v = m[c]
    if v["diverged"]:
        return float("inf")
    return float("nan") if v["rms_e"] is None else v["rms_e"]


def _chatter(m, c):
    return m[c].get("chattering") or {"episodes": 0, "longest_s": 0.0}


def _longest(m):
    ch = _chatter(m, "C2")
    return ch["longest_s"] if ch["episodes"] >= 1 else math.nan


_FIG82 = "In the lower figures chattering occurs three times and stopped in short time."
_SHORT_PERIODS = (
    "Although, in this chapter, it is shown that though RFPT can make the controllers unstable "
    "for very short periods, it can still improve a controller's results."
)
_REDUCES = (
    "As a result, stability of the RFPT-based controllers is achieved and though, function H "
    "is not always convergent, RFPT can reduce the tracking error achieved by the original "
    "controller significantly."
)

CLAIMS = (
    Claim(
        "the trajectory tracking is much better with C2: RMS of x_N - x, C2/C1",
        lambda m: _rms(m, "C2") / _rms(m, "C1"),
        quote="The trajectory tracking is much better when using C_2 .",
        source="ch. 8.2, Fig. 8.1 (caption)",
        words="far / much better",
        lhs="C2/C1",
    ),
    Claim(
        "with C2 chattering occurs three times (number of episodes)",
        lambda m: _chatter(m, "C2")["episodes"],
        quote="As it can be seen, with controller C_2 chattering occurs three times however it "
        "is relaxed in very short time.",
        source="ch. 8.2, Fig. 8.2",
        words="N times (a count)",
        n=3,
        lhs="episodes",
        miss="one chattering episode here (the detector's beta and epsilon, and v_zeta, are "
        "not given: docs/ch8-vdp.md).",
    ),
    Claim(
        "every C2 chattering episode is relaxed in very short time: the longest, s, against a "
        "quarter of the nominal period 2 pi / omega (omega = 3)",
        lambda m: _longest(m),
        quote="As it can be seen, with controller C_2 chattering occurs three times however it "
        "is relaxed in very short time.",
        source="ch. 8.2, Fig. 8.2",
        words="in (very) short time",
        n=SHORT_S,
        lhs="longest episode (s)",
    ),
    Claim(
        "though chattering affects the system, C2's tracking error is significantly smaller "
        "(Fig. 8.4): RMS of x_N - x, C2/C1",
        lambda m: _rms(m, "C2") / _rms(m, "C1"),
        quote="As it can be seen, though chattering affects the system, the tracking error "
        "achieved by C_2 is significantly smaller.",
        source="ch. 8.2, Fig. 8.4",
        words="significantly / considerably / obvious (better, smaller, shorter)",
        lhs="C2/C1",
    ),
    Claim(
        "with C2 the tracking error is significantly smaller, even with the chattering (Fig. "
        "8.4 caption): RMS of x_N - x, C2/C1",
        lambda m: _rms(m, "C2") / _rms(m, "C1"),
        quote="With C_2 the tracking error is significantly smaller (even with the chattering "
        "effect).",
        source="ch. 8.2, Fig. 8.4 (caption)",
        words="significantly / considerably / obvious (better, smaller, shorter)",
        lhs="C2/C1",
    ),
    Claim(
        "with C2 chattering occurs three times (Fig. 8.2 caption): number of episodes",
        lambda m: _chatter(m, "C2")["episodes"],
        quote=_FIG82,
        source="ch. 8.2, Fig. 8.2 (caption)",
        words="N times (a count)",
        n=3,
        lhs="episodes",
        miss="one chattering episode here (as claim #1).",
    ),
    Claim(
        "... and stopped in short time (Fig. 8.2 caption): the longest C2 chattering episode, "
        "s, against a quarter of the nominal period",
        lambda m: _longest(m),
        quote=_FIG82,
        source="ch. 8.2, Fig. 8.2 (caption)",
        words="in (very) short time",
        n=SHORT_S,
        lhs="longest episode (s)",
    ),
    Claim(
        "the algorithm relaxes and stops the chattering in short time (Fig. 8.3 caption): the "
        "longest C2 chattering episode, s, against a quarter of the nominal period",
        lambda m: _longest(m),
        quote="Chattering occurs, but the proposed algorithm relaxes and stops it in short time.",
        source="ch. 8.2, Fig. 8.3 (caption)",
        words="in (very) short time",
        n=SHORT_S,
        lhs="longest episode (s)",
    ),
    Claim(
        "with C2 the trajectories run together (Fig. 8.1), against C1's imprecise tracking: "
        "RMS of x_N - x, C2/C1",
        lambda m: _rms(m, "C2") / _rms(m, "C1"),
        quote="With C_2 the trajectories run together.",
        source="ch. 8.2, Fig. 8.1",
        words="almost one (single) line",
        lhs="C2/C1",
    ),
    Claim(
        "RFPT makes the controller unstable only for very short periods (ch. 8.3): the longest "
        "C2 chattering episode, s, against a quarter of the nominal period",
        lambda m: _longest(m),
        quote=_SHORT_PERIODS,
        source="ch. 8.3, Figs. 8.2-8.3",
        words="in (very) short time",
        n=SHORT_S,
        lhs="longest episode (s)",
    ),
    Claim(
        "... it can still improve the controller's results (ch. 8.3): RMS of x_N - x, C2/C1",
        lambda m: _rms(m, "C2") / _rms(m, "C1"),
        quote=_SHORT_PERIODS,
        source="ch. 8.3, Fig. 8.4",
        words="better / more accurate / improves / reduces / shorter",
        lhs="C2/C1",
    ),
    Claim(
        "stability of the RFPT-based controller is achieved (ch. 8.3): 1 when C2 does not "
        "diverge, else 0",
        lambda m: 0.0 if m["C2"]["diverged"] else 1.0,
        quote=_REDUCES,
        source="ch. 8.3, Fig. 8.4",
        words="is (not) achieved",
        n=1.0,
        lhs="C2 stable (1/0)",
    ),
    Claim(
        "... and RFPT reduces the original controller's tracking error significantly (ch. "
        "8.3): RMS of x_N - x, C2/C1",
        lambda m: _rms(m, "C2") / _rms(m, "C1"),
        quote=_REDUCES,
        source="ch. 8.3, Fig. 8.4",
        words="significantly / considerably / obvious (better, smaller, shorter)",
        lhs="C2/C1",
    ),
)


def _torques(result, params):
    """Approximate ``Q^d_appr``, realized ``Q`` and recalculated ``h(Q)`` torques (Fig. 8.2)."""
    tr = result.trajectory
    x = np.asarray(tr.states)[:, 0]
    mdl = params["model"]
    m_hat, k_hat = float(mdl["m"]), float(mdl["k"])
    q_appr = m_hat * np.asarray(tr.r_d)[:, 0] + k_hat * x
    h = m_hat * np.asarray(tr.r_obs)[:, 0] + k_hat * x
    return q_appr, np.asarray(tr.u)[:, 0], h


def _extend(
    exp: Experiment,
    out_dir: Path,
    summary: dict[str, Any],
    params: Mapping[str, Any],
    settings: Settings,
):
    """Figs. 8.1-8.4: phase plots, torques with the chattering episodes, tracking errors, and
    (C2) the weights, ``zeta``, the detector buffer and the shift of ``log10 A_i``."""

    runs = {c: simulate_controller(exp, c, params, settings) for c in exp.controllers}
    p = as_arrays(params)
    out = Path(out_dir)
    # Fig. 8.1: phase plots
    fig, axes = plotting.subplots(2, 1, figsize=(7, 8), sharex=True)
    for ax, (c, run) in zip(axes, runs.items(), strict=True):
        tr = run.result.trajectory
        xn, xdn, _ = jax.vmap(lambda t: nominal(t, p["nominal"]))(tr.t)
        ax.plot(xn, xdn, "k", lw=1.0, label="nominal")
        ax.plot(tr.states[:, 0], tr.states[:, 1], "b", lw=0.6, label="realized")
        ax.set_title(f"{c}: {LABELS[c]}")
        ax.set_ylabel("x' [1/s]")
        ax.legend(loc="upper right")
    axes[-1].set_xlabel("x")
    fig.tight_layout()
    fig.savefig(out / "ch8-vdp_phase.png", dpi=110)
    plotting.close(fig)
    # Fig. 8.2/8.3: torques, with the chattering episodes shaded
    fig, axes = plotting.subplots(3, 1, figsize=(9, 10))
    episodes = summary["controllers"]["C2"].get("chattering", {}).get("list", [])
    for ax, c, zoom in ((axes[0], "C1", None), (axes[1], "C2", None), (axes[2], "C2", "zoom")):
        tr = runs[c].result.trajectory
        t = np.asarray(tr.t)
        q_appr, q, h = _torques(runs[c].result, params)
        ax.plot(t, q_appr, "b", lw=0.7, label="approximate $Q^d_{appr}$")
        ax.plot(t, q, "k", lw=0.5, label="realized $Q$")
        ax.plot(t, h, "r", lw=0.5, label="recalculated $h(Q)$")
        if c == "C2":
            for s, e, _ in episodes:
                ax.axvspan(s, e + settings.dt_cycle, color="orange", alpha=0.3)
        if zoom:
            ax.set_ylim(-3 * np.max(np.abs(q_appr[t > 1.0])), 3 * np.max(np.abs(q_appr[t > 1.0])))
            ax.set_title("C2 zoomed (episodes shaded)")
        else:
            ax.set_title(f"{c}: {LABELS[c]}" + (f", {len(episodes)} episodes" if c == "C2" else ""))
        ax.set_ylabel("Q [N]")
        ax.legend(loc="upper right", fontsize=7)
    axes[-1].set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(out / "ch8-vdp_torques.png", dpi=110)
    plotting.close(fig)
    # Fig. 8.4: tracking errors
    fig, axes = plotting.subplots(2, 1, figsize=(9, 6), sharex=True)
    for ax, (c, run) in zip(axes, runs.items(), strict=True):
        tr = run.result.trajectory
        e = jax.vmap(lambda t, x: error_fn(t, x, p))(tr.t, tr.states)
        ax.plot(tr.t, e[:, 0], "b", lw=0.7)
        ax.set_yscale("symlog", linthresh=1e-5)
        ax.set_ylabel("e = x_N - x")
        ax.set_title(f"{c}: {LABELS[c]}")
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(out / "ch8-vdp_errors.png", dpi=110)
    plotting.close(fig)
    # tuning diagnostics of C2: weights, zeta, buffer, log10 A shift
    a = np.asarray(runs["C2"].result.trajectory.aux)
    t = np.asarray(runs["C2"].result.trajectory.t)
    fig, axes = plotting.subplots(3, 1, figsize=(9, 8), sharex=True)
    for i in range(N_A):
        axes[0].plot(t, a[:, i], lw=0.8, label=f"w_{i}")
    axes[0].set_ylabel("weights")
    axes[0].legend(fontsize=7)
    axes[1].plot(t, a[:, N_A], "k", lw=0.8, label="zeta")
    axes[1].plot(t, -a[:, N_A + 2], "r", lw=0.8, label="-shift of log10 A_i")
    axes[1].legend(fontsize=7)
    axes[2].plot(t, a[:, N_A + 1], "b", lw=0.6)
    axes[2].set_yscale("symlog", linthresh=1.0)
    axes[2].set_ylabel("buffer u^Buf")
    axes[2].set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(out / "ch8-vdp_tuning.png", dpi=110)
    plotting.close(fig)
    summary["C2_final"] = {
        "weights": a[-1, :N_A].tolist(),
        "zeta": float(a[-1, N_A]),
        "log10_A_shift": float(a[-1, N_A + 2]),
    }


def make_experiment(form: str = "vector") -> Experiment:
    """ch8-vdp with C2's fixed-point map in ``form``: ``"vector"`` (the default) or
    ``"scalar"``.

    Ch. 7.2 introduces the vector form ``G = (1 + B~) u + B~ K e`` and says it is used "from
    this point", i.e. in ch. 8 too; ch. 8.1 writes its stabilization for G1 (4.6) "as an
    example".  In one dimension the two differ only when ``h < 0``, by ``2 B sigma(A|h|) u``
    (:func:`rfpt_jax.rfpt.vector_rfpt_map`), small next to the ``K`` term.  ``"scalar"`` is the
    reading :data:`EXPERIMENT_SCALAR`.
    """
    if form not in FORMS:
        raise ValueError(f"unknown form {form!r}: one of {', '.join(FORMS)}")
    label = {"vector": "vector form", "scalar": "scalar form"}[form]

    def extend(out_dir, summary, params, settings):
        _extend(exp, out_dir, summary, params, settings)

    exp = Experiment(
        name="ch8-vdp",
        description=(
            "Phi^6 Van der Pol: PID vs RFPT G1 + fuzzy-like tuning + VS stabilization (ch. 8)"
        ),
        plant=PLANT,
        params=PARAMS,
        settings=SETTINGS,
        controllers=controllers(form),
        initial_state=initial_state,
        error_fn=error_fn,
        error_names=("e", "e_d"),
        class_errors=("e",),  # the tracked coordinate; e_d is its rate
        claims=CLAIMS,
        labels=LABELS | {"C2": f"{LABELS['C2']} ({label})"},
        extend=extend,
        readings=READINGS if form == "vector" else (),
    )
    return exp


READINGS = (
    Reading(
        name="scalar-form",
        description=(
            "G1 in the scalar form (4.6) instead of ch. 7.2's vector form ('from this point')"
        ),
        experiment="rfpt_jax.experiments.ch8_vdp:EXPERIMENT_SCALAR",
        quote="To save computational time a different form of the function is used from this point",
    ),
    Reading(
        name="v-zeta-10",
        description="the tuning's speed v_zeta = 10/s instead of 1/s (the thesis gives none)",
        overrides={"rfpt.G1.v_zeta": 10.0},
        quote="The velocity of function ϑ can be determined as $\\dot{\\zeta} = \\pm v_{\\zeta}$ "
        "where $v_{\\zeta} > 0$ is constant.",
    ),
    Reading(
        name="beta-0.9",
        description="the chattering detector's forgetting beta = 0.9 instead of 0.5",
        overrides={"rfpt.G1.beta": 0.9},
        quote="where $\\beta \\in (0, 1)$ is a free parameter",
    ),
    Reading(
        name="eps-0.003",
        description="the push-down of the A_i per chattering cycle eps = 0.003 instead of 0.01 "
        "(A_i := 10^-eps A_i)",
        overrides={"rfpt.G1.eps": 0.003},
        quote="where $\\epsilon \\in \\mathbb{R}$ and $\\epsilon > 0$",
    ),
    Reading(
        name="zeta-saturates",
        description="zeta held on the grid i Delta in [0, 0.1] (saturating), not free",
        overrides={"rfpt.G1.zeta_ends": tuning.ZETA_SATURATE},
        quote="$\\Delta = 0.05$, $\\zeta = 1$, and $\\zeta = 1$",
    ),
)

EXPERIMENT = make_experiment()
#: the reading "scalar form" (:func:`make_experiment`)
EXPERIMENT_SCALAR = make_experiment("scalar")
