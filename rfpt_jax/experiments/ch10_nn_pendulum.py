"""Experiment ``ch10-nn-pendulum``: cart-pendulum tracking with a neural-network kinematic law,
without (C1) and with (C2) RFPT G2 (thesis ch. 10.3, Figs. 10.3-10.6).

Plant (3.9)-(3.10), ``M=1.5, m=0.5, L=0.1, g=9.8, b=0.1``; model ``1.2, 0.8, 0.09, 10, b^=0``;
start ``x = 0, theta = pi/10``.  Nominal ``theta_N = 0`` and ``x_N`` a trapezoidal wave of
amplitude 0.1 m and period 12 s (:func:`x_nominal`: ramps of 2 s between the levels ``+-0.1``,
starting at 0 rising; its acceleration is zero almost everywhere, so ``q''_N = 0``).

Kinematic law: the MLP 4 -> 10 -> 2 of :mod:`rfpt_jax.neural`, taught (10.1) with
``lambda_x = 1/s`` (cart) and ``lambda_theta = 8/s`` (pendulum), gives ``(x''_d, theta''_d)``
from ``(e_theta, e_theta', e_x, e_x')``.  Its fitted weights are stored in
``ch10_nn_weights.json`` (``python -m rfpt_jax.experiments.ch10_nn_pendulum`` refits them).

**One force, two desired accelerations** (open in the thesis; :func:`realize`, swappable):
the force realizes the *pendulum* response ``theta''`` with the target
``rho = theta''_d + c x''_d``, ``c = lambda_theta^2 / g^``.  With the fast pendulum loop the
angle settles quasi-statically at ``theta ~ c x''_d / lambda_theta^2`` and the cart then
accelerates at ``x'' ~ g theta ~ x''_d``: the cart follows its own PD through the pendulum's
lean (the classical cascade for the underactuated cart-pole).

* C1: ``F = phi_appr^{-1}(rho)`` with the model's ``theta''`` equation;
* C2: RFPT G2 (eq. 4.8) on the response ``theta''``: ``B = 1, A = 5e-6, K = -1e5`` (open;
  ``B A K = -0.5``, so ``G' ~ 0.5`` near the solution).

Cases: ``clean`` and ``disturbed`` (sinusoids added to ``x''`` and ``theta''`` with periods
1.5708 s and 2.3271 s, amplitudes 0.4 m/s^2 and 0.5 rad/s^2, as ch. 9's).
"""

from __future__ import annotations

import functools
import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

from rfpt_jax import neural, plotting, rfpt
from rfpt_jax.controllers import ControlInfo, Controller, Measurement, plant_state
from rfpt_jax.experiments.base import (
    Case,
    Claim,
    Experiment,
    Reading,
    Settings,
    case_params,
    run_loop,
    simulate_controller,
)
from rfpt_jax.experiments.ch9_flc_pendulum import ThetaPendulum
from rfpt_jax.params import as_arrays
from rfpt_jax.plants.cart_pendulum import accelerations
from rfpt_jax.rfpt import local_contraction

WEIGHTS = Path(__file__).with_name("ch10_nn_weights.json")
LAMBDA = (1.0, 8.0)  # (lambda_x, lambda_theta)


PLANT = ThetaPendulum()

TRUE = {"M": 1.5, "m": 0.5, "L": 0.1, "g": 9.8, "b": 0.1}
MODEL = {"M": 1.2, "m": 0.8, "L": 0.09, "g": 10.0, "b": 0.0}
G2 = {"A": 5e-6, "B": 1.0, "K": -1e5}


@functools.cache
def _network() -> eqx.nn.MLP:
    """The network's structure (its weights come from ``params["nn"]``), built on first use:
    nothing is built when the module is imported."""
    return neural.mlp(jax.random.PRNGKey(0))


def _weights() -> dict:
    if WEIGHTS.exists():
        return json.loads(WEIGHTS.read_text())["weights"]
    return neural.to_tree(_network())


PARAMS: dict[str, Any] = {
    "plant": TRUE
    | {
        "dist": 0.0,
        "dist_dyn": 1.0,
        "dist_x": 0.4,
        "dist_th": 0.5,
        "f_x": 1 / 1.5708,
        "f_th": 1 / 2.3271,
    },
    "model": dict(MODEL),
    "kinematic": {"Lambda": 0.0},  # unused: the network is the law
    "realize": {"c": LAMBDA[1] ** 2 / MODEL["g"]},
    "nn": _weights(),
    "nominal": {"amplitude": 0.1, "period": 12.0, "ramp": 2.0},
    "rfpt": {"G2": dict(G2)},
    "initial_state": {"xc": 0.0, "xc_d": 0.0, "theta": math.pi / 10, "theta_d": 0.0},
}


def x_nominal(t, p) -> jax.Array:
    """Trapezoidal wave: 0 at t = 0 rising, levels ``+-amplitude``, ramps of ``ramp`` s."""
    P, R, A = p["period"], p["ramp"], p["amplitude"]
    s = jnp.mod(t + 0.25 * P, P)  # s = P/4 at t = 0 (the middle of the rising ramp)
    h = 0.5 * P
    up = jnp.clip((s - (0.25 * P - 0.5 * R)) / R, 0.0, 1.0)
    down = jnp.clip((s - (0.25 * P + h - 0.5 * R)) / R, 0.0, 1.0)
    return A * (2.0 * (up - down) - 1.0)


def _nominal(t, params):
    p = params["nominal"]
    xn, vn = jax.jvp(lambda tt: x_nominal(tt, p), (t,), (jnp.ones_like(t),))
    return xn, vn


def realize(x_dd_d, th_dd_d, params):
    """The one response the force realizes: ``rho = theta''_d + c x''_d`` (module docstring)."""
    return th_dd_d + params["realize"]["c"] * x_dd_d


def desired(meas: Measurement, params: Mapping[str, Any]) -> jax.Array:
    """``(x''_d, theta''_d)`` from the network (nominal acceleration zero a.e.)."""
    x = meas.x
    xn, vn = _nominal(meas.t, params)
    e = jnp.stack([-x[2], -x[3], xn - x[0], vn - x[1]])
    net = neural.from_tree(_network(), params["nn"])
    return neural.apply(net, e, LAMBDA)


class VectorPendulum(ThetaPendulum):
    """The disturbed cart-pendulum whose observed response is the vector ``q'' = [xc'',
    theta'']`` of Fig. 10.1 (reading ``G2-on-vector``)."""

    def response(self, t, x, u, params):
        xc_dd, th_dd = accelerations(x, u[0], params)
        dx, dth = self._disturbance(t, params)
        return jnp.stack([xc_dd + dx, th_dd + dth])


#: the plant of reading ``G2-on-vector``
VECTOR_PLANT = VectorPendulum()


def nn_controller(
    transform: rfpt.Transform | None = None, key: str = "G2", *, vector: bool = False
) -> Controller:
    """C1 (``transform=None``) or C2.  The force realizes ``rho`` (:func:`realize`); by default
    the response is ``rho`` itself (``theta''`` plus ``c x''`` of the desired, shape ``(1,)``);
    ``vector=True`` takes the whole ``q''^d = (x''_d, theta''_d)`` as the desired response
    (shape ``(2,)``, the plant :data:`VECTOR_PLANT`), ``transform`` deforms that vector and
    the force realizes ``rho`` of the deformed one."""
    plant = VECTOR_PLANT if vector else PLANT
    n = 2 if vector else 1

    def force(t, x, v, params):
        rho = realize(v[0], v[1], params) if vector else v[0]
        return jnp.reshape(plant.inverse(t, x, rho, params["model"]), (1,))

    def init(params, meas):
        return None if transform is None else transform.init((n,))

    def update(state, meas, params, dt):
        q_dd = desired(meas, params)
        r_d = q_dd if vector else jnp.reshape(realize(q_dd[0], q_dd[1], params), (1,))
        if transform is None:
            u = force(meas.t, meas.x, r_d, params)
            return ControlInfo(u=u, r_d=r_d, r=r_d), state
        g = params["rfpt"][key]
        r, state = transform.update(state, r_d, meas.r_obs, g)
        u = force(meas.t, meas.x, r, params)

        def f(v):
            uu = force(meas.t, meas.x, v, params)
            return plant.response(meas.t, plant_state(meas), uu, params["plant"])

        dG = local_contraction(lambda v: transform.step(v, r_d, f(v), g), r)
        return ControlInfo(u=u, r_d=r_d, r=r, dG=dG, gap=transform.gap(r, g)), state

    return Controller(init, update, None if transform is None else key)


def initial_state(params):
    s = params["initial_state"]
    return jnp.stack([s["xc"], s["xc_d"], s["theta"], s["theta_d"]])


def error_fn(t, x, params):
    """``e_x = x_N - x`` and ``e_theta = -theta``."""
    xn, _ = _nominal(t, params)
    return jnp.stack([xn - x[0], -x[2]])


def _rms(m, c, case, key):
    v = m[c]["cases"][case]
    return math.inf if v["diverged"] or v[key] is None else v[key]


_AROUND_100 = (
    "The improvement is around two orders of magnitude compared to the angles achieved with "
    "the traditional NN controller."
)
_WHY_THETA = (
    "RFPT cuts the theta'' response error 29x, but the tracking errors are set by the "
    "network's PD-taught kinematic law (its lag on the trapezoid and the cascade's steady "
    "offset), not by the model error RFPT removes: C1/C2 stays 1.1-1.8 under every "
    "disturbance amplitude and form tried."
)

CLAIMS = (
    Claim(
        "with disturbances the angle improvement of RFPT is around two orders of magnitude "
        "(Fig. 10.6): RMS theta C1/C2, disturbed",
        lambda m: _rms(m, "C1", "disturbed", "rms_theta") / _rms(m, "C2", "disturbed", "rms_theta"),
        quote=_AROUND_100,
        source="ch. 10.3, Fig. 10.6 (caption)",
        words="around two orders of magnitude",
        lhs="C1/C2",
        miss=_WHY_THETA,
    ),
    Claim(
        "with disturbance the improvement of RFPT on the cart error is obvious (Fig. 10.4): "
        "RMS x error C2/C1, disturbed",
        lambda m: _rms(m, "C2", "disturbed", "rms_x") / _rms(m, "C1", "disturbed", "rms_x"),
        quote="With disturbance the improvement of RFPT is obvious.",
        source="ch. 10.3, Fig. 10.4 (caption)",
        words="significantly / considerably / obvious (better, smaller, shorter)",
        lhs="C2/C1",
        miss="the cart error is the kinematic law's lag and the cascade's 0.03 m offset, which "
        "RFPT acting on theta'' does not remove: C1/C2 stays 1.1-1.2 under every disturbance "
        "tried.",
    ),
    Claim(
        "without disturbances the angle improvement of RFPT is around two orders of magnitude "
        "too (Fig. 10.6, upper): RMS theta C1/C2, clean",
        lambda m: _rms(m, "C1", "clean", "rms_theta") / _rms(m, "C2", "clean", "rms_theta"),
        quote=_AROUND_100,
        source="ch. 10.3, Fig. 10.6 (caption)",
        words="around two orders of magnitude",
        lhs="C1/C2",
        miss=_WHY_THETA,
    ),
    Claim(
        "without disturbance no significant difference in the cart error (Fig. 10.4): RMS x "
        "error C2/C1, clean",
        lambda m: _rms(m, "C2", "clean", "rms_x") / _rms(m, "C1", "clean", "rms_x"),
        quote="Without disturbance no significant difference can be seen, without RFPT the "
        "trajectories are a bit more shifted than with RFPT.",
        source="ch. 10.3, Fig. 10.4 (caption)",
        words="no significant difference",
        lhs="C2/C1",
    ),
)

_VISIBLE = (
    "When disturbances affect the system, the increased tracking error is visible only when "
    "RFPT is not used.",
    "ch. 10.3, Fig. 10.3",
)
_OBSERVABLE = (
    "The effect of the disturbance is observable only when RFPT is not applied.",
    "ch. 10.3, Fig. 10.4",
)


def _increase(m, c: str) -> float:
    """How much the disturbance raises ``c``'s cart error: RMS x disturbed over clean."""
    return _rms(m, c, "disturbed", "rms_x") / _rms(m, c, "clean", "rms_x")


def _only_without(quote: str, source: str, what: str) -> tuple[Claim, Claim]:
    """'the disturbance's effect is visible only without RFPT' as its two statements: C1's
    cart error rises visibly, C2's does not."""
    return (
        Claim(
            f"the disturbance's effect on the cart error is {what} without RFPT ({source[9:]}): "
            "RMS x disturbed/clean of C1",
            lambda m: _increase(m, "C1"),
            quote=quote,
            source=source,
            words="visible / observable (an effect)",
            lhs="C1 disturbed/clean",
        ),
        Claim(
            f"... and {what} only then: with RFPT the disturbance's effect on the cart error "
            f"stays below visible ({source[9:]}): RMS x disturbed/clean of C2",
            lambda m: _increase(m, "C2"),
            quote=quote,
            source=source,
            words="only when (not elsewhere)",
            lhs="C2 disturbed/clean",
        ),
    )


#: the two sentences of Figs. 10.3 and 10.4 that the disturbance shows only without RFPT
ONLY_WITHOUT_CLAIMS = (
    *_only_without(*_VISIBLE, "visible"),
    *_only_without(*_OBSERVABLE, "observable"),
)


def _caused(m, c: str) -> float:
    """The cart error the disturbance causes in ``c``: RMS x disturbed less clean (m)."""
    return _rms(m, c, "disturbed", "rms_x") - _rms(m, c, "clean", "rms_x")


def _caused_ratio(m) -> float:
    """The disturbance-caused cart error with RFPT over that without: C2's over C1's (the
    robustness the text speaks of; nan where C1's is not positive)."""
    c1 = _caused(m, "C1")
    return _caused(m, "C2") / c1 if c1 > 0 else math.nan


def _theta_ratio(m, case: str) -> float:
    return _rms(m, "C2", case, "rms_theta") / _rms(m, "C1", case, "rms_theta")


_DISTURBED_SUMMARY = (
    "The results show that if disturbance forces affect the system, the robustness of the "
    "controller is significantly increased by the use of RFPT and the tracking errors are "
    "decreased by orders of magnitude."
)
_CAUSED = (
    "the disturbance-caused cart error with RFPT over that without: (RMS x disturbed - clean) "
    "of C2 over C1's"
)
#: ch. 10's further statements: the chapter's introduction and summary, the text of ch. 10.3
#: beside the captions, and the Fig. 10.4 caption's second statement
MORE_CLAIMS = (
    Claim(
        "without disturbance the trajectories are a bit more shifted without RFPT than with it "
        "(Fig. 10.4 caption): RMS x error C2/C1, clean",
        lambda m: _rms(m, "C2", "clean", "rms_x") / _rms(m, "C1", "clean", "rms_x"),
        quote="Without disturbance no significant difference can be seen, without RFPT the "
        "trajectories are a bit more shifted than with RFPT.",
        source="ch. 10.3, Fig. 10.4 (caption)",
        words="a little (better)",
        lhs="C2/C1",
    ),
    Claim(
        "with disturbance the improvement seems obvious (ch. 10.3, Fig. 10.4): RMS x error "
        "C2/C1, disturbed",
        lambda m: _rms(m, "C2", "disturbed", "rms_x") / _rms(m, "C1", "disturbed", "rms_x"),
        quote="With disturbance the improvement seems obvious since without RFPT",
        source="ch. 10.3, Fig. 10.4",
        words="significantly / considerably / obvious (better, smaller, shorter)",
        lhs="C2/C1",
        miss="as claim #1: RFPT acting on theta'' does not remove the kinematic law's lag and "
        "the cascade's offset that set the cart error.",
    ),
    Claim(
        "... since without RFPT there is a well observable fluctuation in the cart error that "
        "depends on the disturbance (ch. 10.3, Fig. 10.4): RMS x disturbed/clean of C1",
        lambda m: _increase(m, "C1"),
        quote="there is a well observable fluctuation in the tracking error of x_c which "
        "depends on the disturbance.",
        source="ch. 10.3, Fig. 10.4",
        words="visible / observable (an effect)",
        lhs="C1 disturbed/clean",
    ),
    Claim(
        "without RFPT the disturbance strongly affects the angle (ch. 10.3, Fig. 10.5): RMS "
        "theta disturbed/clean of C1",
        lambda m: _rms(m, "C1", "disturbed", "rms_theta") / _rms(m, "C1", "clean", "rms_theta"),
        quote="Without RFPT the errors can easily be seen and the disturbance strongly affect "
        "the angle.",
        source="ch. 10.3, Fig. 10.5",
        words="visible / observable (an effect)",
        lhs="C1 disturbed/clean",
    ),
    Claim(
        "with RFPT the angles remain almost zero (ch. 10.3 and Fig. 10.5's caption, one "
        "sentence): the larger of RMS theta C2/C1, clean and disturbed",
        lambda m: max(_theta_ratio(m, "clean"), _theta_ratio(m, "disturbed")),
        quote="With RFPT the angles remain almost zero.",
        source="ch. 10.3, Fig. 10.5",
        words="almost zero (against the other's)",
        lhs="max C2/C1",
        miss=_WHY_THETA,
    ),
    Claim(
        "with disturbance the robustness is significantly increased by RFPT (ch. 10.4): " + _CAUSED,
        _caused_ratio,
        quote=_DISTURBED_SUMMARY,
        source="ch. 10.4, Figs. 10.3-10.6",
        words="significantly / considerably / obvious (better, smaller, shorter)",
        lhs="C2/C1 caused",
        miss="the disturbance adds 0.70 as much to C2's cart error as to C1's (RMS x "
        "disturbed/clean x1.18 against x1.24, #4, #5): less, but not half.",
    ),
    Claim(
        "... and the tracking errors are decreased by orders of magnitude (ch. 10.4): the "
        "smaller of RMS x and RMS theta C1/C2, disturbed",
        lambda m: min(
            _rms(m, "C1", "disturbed", "rms_x") / _rms(m, "C2", "disturbed", "rms_x"),
            _rms(m, "C1", "disturbed", "rms_theta") / _rms(m, "C2", "disturbed", "rms_theta"),
        ),
        quote=_DISTURBED_SUMMARY,
        source="ch. 10.4, Figs. 10.4-10.6",
        words="orders of magnitude",
        lhs="min C1/C2",
        miss=_WHY_THETA,
    ),
    Claim(
        "in the ideal environment (no disturbance) the RFPT extension does not bring great "
        "improvement (ch. 10.4): RMS x error C2/C1, clean",
        lambda m: _rms(m, "C2", "clean", "rms_x") / _rms(m, "C1", "clean", "rms_x"),
        quote="Though in ideal environment the RFPT extension does not bring great improvement "
        "it cannot be assumed that real systems are not effected by external unknown forces.",
        source="ch. 10.4, Fig. 10.4",
        words="does not bring great improvement",
        lhs="C2/C1",
    ),
    Claim(
        "RFPT significantly increases the robustness of the NN controller (ch. 10 "
        "introduction): " + _CAUSED,
        _caused_ratio,
        quote="The results show that RFPT can significantly increase the robustness of the NN "
        "controller.",
        source="ch. 10 (introduction), Figs. 10.3-10.6",
        words="significantly / considerably / obvious (better, smaller, shorter)",
        lhs="C2/C1 caused",
        miss="the disturbance adds 0.70 as much to C2's cart error as to C1's (RMS x "
        "disturbed/clean x1.18 against x1.24, #4, #5): less, but not half.",
    ),
    Claim(
        "RFPT reduces the error caused by the disturbing forces (ch. 10.1): " + _CAUSED,
        _caused_ratio,
        quote="The results show that a simple pre-trained (inaccurate) feedforward neural "
        "network controller can have difficulties when it faces disturbances, but RFPT can "
        "reduce the error caused by the disturbing forces.",
        source="ch. 10.1, Figs. 10.3-10.4",
        words="better / more accurate / improves / reduces / shorter",
        lhs="C2/C1 caused",
    ),
)

CASES = (
    Case("clean", "no disturbance", {"plant.dist": 0.0}),
    Case("disturbed", "sinusoidal disturbances on x'' and theta''", {"plant.dist": 1.0}),
)

LABELS = {"C1": "NN", "C2": "NN + RFPT G2"}


def plot_paths(out: Path, summary: dict, params: Mapping[str, Any], settings: Settings):
    """Figs. 10.3-10.6: cart position against its nominal, and the angle, per case."""

    fig, axes = plotting.subplots(len(CASES), 2, figsize=(12, 3.2 * len(CASES)), squeeze=False)
    for row, case in enumerate(CASES):
        p = case_params(params, case)
        for name, color in (("C1", "C0"), ("C2", "C3")):
            tr = simulate_controller(EXPERIMENT, name, p, settings).result.trajectory
            t, x = np.asarray(tr.t), np.asarray(tr.states)
            axes[row, 0].plot(t, x[:, 0], color=color, lw=0.8, label=f"{name} {LABELS[name]}")
            axes[row, 1].plot(t, x[:, 2], color=color, lw=0.8, label=name)
        nom = {k: float(v) for k, v in params["nominal"].items()}
        axes[row, 0].plot(t, [float(x_nominal(tt, nom)) for tt in t], "k--", lw=0.7, label="x_N")
        axes[row, 0].set_ylabel("x [m]")
        axes[row, 0].set_title(f"{case.name}: {case.label}", fontsize=9)
        axes[row, 1].set_ylabel("theta [rad]")
        axes[row, 0].legend(fontsize=7)
        axes[row, 1].legend(fontsize=7)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.suptitle("ch10-nn-pendulum: cart position (dashed: nominal) and pendulum angle")
    fig.tight_layout()
    fig.savefig(Path(out) / "ch10-nn-pendulum_paths.png", dpi=110)
    plotting.close(fig)


#: readings of ch. 10's open choices: the response G2 deforms (Fig. 10.1's vector), and the
#: disturbance (amplitudes and form not given; 0.4 m/s^2 on x'' and 0.5 rad/s^2 on theta'' by
#: default, ch. 9's values)
READINGS = (
    Reading(
        "G2-on-vector",
        "G2, in the vector form of ch. 7.2, deforms the whole desired response q''^d = "
        "[xc''_d, theta''_d] against the observed [xc'', theta''] (the force realizes rho of "
        "the deformed vector) instead of the one realized rho",
        experiment="rfpt_jax.experiments.ch10_nn_pendulum:EXPERIMENT_VECTOR",
        quote="The block scheme of the RFPT-based Neural Network controller, where $\\ddot{q} = "
        "[\\ddot{x}_c, \\ddot{\\theta}].$",
    ),
    Reading(
        "disturbance-x4",
        "disturbance amplitudes x4 (1.6 m/s^2 on x'', 2.0 rad/s^2 on theta'')",
        overrides={"plant.dist_x": 1.6, "plant.dist_th": 2.0},
        claims=(0, 1),
        quote="Non disturbed control is also compared to the case with disturbances (which are "
        "sinusoidal waves, effecting \\ddot{x}_c and $\\ddot{\\theta}$, see Fig. 10.2).",
    ),
    Reading(
        "disturbance-x0.25",
        "disturbance amplitudes x0.25 (0.1 m/s^2 on x'', 0.125 rad/s^2 on theta'')",
        overrides={"plant.dist_x": 0.1, "plant.dist_th": 0.125},
        claims=(0, 1),
        quote="Non disturbed control is also compared to the case with disturbances (which are "
        "sinusoidal waves, effecting \\ddot{x}_c and $\\ddot{\\theta}$, see Fig. 10.2).",
    ),
    Reading(
        "disturbance-theta-only",
        "the sinusoid on theta'' only (none on x'')",
        overrides={"plant.dist_x": 0.0},
        claims=(0, 1),
        quote="Non disturbed control is also compared to the case with disturbances (which are "
        "sinusoidal waves, effecting \\ddot{x}_c and $\\ddot{\\theta}$, see Fig. 10.2).",
    ),
)


def make_experiment(vector: bool = False) -> Experiment:
    """ch. 10's experiment; ``vector=True`` is the reading ``G2-on-vector``: the response G2
    deforms is Fig. 10.1's ``q'' = [xc'', theta'']`` in the vector form of ch. 7.2 (used "from
    this point" on for more than one component), not the one realized ``rho``."""
    return Experiment(
        name="ch10-nn-pendulum",
        description="Cart-pendulum tracking with an MLP kinematic law (PD-taught) without (C1) "
        "and with RFPT G2 (C2), ch. 10.3"
        + (" (G2 in vector form on [xc'', theta''])" if vector else ""),
        plant=VECTOR_PLANT if vector else PLANT,
        params=PARAMS,
        settings=Settings(dt_cycle=1e-3, horizon=36.0, window_start=2.0, substeps=2, save_every=5),
        controllers={
            "C1": lambda: nn_controller(vector=vector),
            "C2": lambda: nn_controller(rfpt.vector() if vector else rfpt.g2(), vector=vector),
        },
        initial_state=initial_state,
        error_fn=error_fn,
        error_names=("x", "theta"),
        class_errors=("x",),  # the controlled (tracked) coordinate of ch. 10
        claims=CLAIMS + ONLY_WITHOUT_CLAIMS + MORE_CLAIMS,
        labels=LABELS,
        cases=CASES,
        figures=("tracking", "response", "control"),
        extend=None if vector else plot_paths,
        readings=() if vector else READINGS,
    )


EXPERIMENT = make_experiment()
#: reading ``G2-on-vector``: G2 (vector form) on Fig. 10.1's ``[xc'', theta'']``
EXPERIMENT_VECTOR = make_experiment(vector=True)


def refit(epochs: int = 100, seed: int = 0) -> dict:
    """Fit the network to the teacher and store the weights (``ch10_nn_weights.json``)."""
    data = neural.teacher_data(LAMBDA, seed=seed)
    net, err = neural.fit(neural.mlp(jax.random.PRNGKey(seed)), data, LAMBDA, epochs=epochs)
    out = {"lambda": list(LAMBDA), "epochs": epochs, "errors": err, "weights": neural.to_tree(net)}
    WEIGHTS.write_text(json.dumps(out))
    return err


if __name__ == "__main__":
    jax.config.update("jax_enable_x64", True)
    print(refit())


def loop_loss(horizon: float = 6.0, case: str = "disturbed", controller: str = "C1"):
    """``weights -> RMS of (e_x, e_theta/0.1)`` over a closed-loop run of ``horizon`` s: the
    tracking metric of :func:`rfpt_jax.loop.simulate`, differentiable in the network weights."""
    s = EXPERIMENT.settings
    base = as_arrays(case_params(EXPERIMENT.params, EXPERIMENT.case(case)))
    ctrl = EXPERIMENT.controllers[controller]()

    def loss(weights):
        p = dict(base) | {"nn": weights}
        res = run_loop(
            EXPERIMENT,
            ctrl,
            p,
            dt_cycle=s.dt_cycle,
            n_cycles=int(round(horizon / s.dt_cycle)),
            substeps=s.substeps,
            window=(s.window_start, horizon),
        )
        rms = res.metrics.rms
        return jnp.sqrt(rms[0] ** 2 + (rms[1] / 0.1) ** 2)

    return loss, base["nn"]


def train_through_loop(steps: int = 10, lr: float = 2e-3, horizon: float = 6.0):
    """Adam on the weights against :func:`loop_loss`, from the teacher-fitted network."""

    loss, w0 = loop_loss(horizon)
    opt = optax.adam(lr)
    state = opt.init(w0)
    step = jax.jit(jax.value_and_grad(loss))
    w, hist = w0, []
    for _ in range(steps):
        v, g = step(w)
        hist.append(float(v))
        with jax.numpy_dtype_promotion("standard"):  # optax's int32 step count
            upd, state = opt.update(g, state, w)
        w = optax.apply_updates(w, upd)
    hist.append(float(loss(w)))
    return w, hist
