"""Experiment ``ch9-flc-pendulum``: balancing the cart-pendulum with a fuzzy logic controller,
without (C1) and with (C2) RFPT G1 (thesis ch. 9.2-9.3, Figs. 9.6-9.12).

Plant (3.9)-(3.10) (:mod:`rfpt_jax.plants.cart_pendulum`), ``M=1.5, m=0.5, L=0.1, g=9.8, b=0.2``;
approximate model ``1.2, 0.8, 0.09, 10, 0.1``.

The FLC (:func:`rfpt_jax.fuzzy.ch9_controller`, rule base of Fig. 9.4) maps
``(theta, theta')`` to a force ``F_FLC``.  "Double model approximation" (ch. 9.2): the
approximate model turns ``F_FLC`` into a desired cart acceleration
``xc''^D = phi_appr(F_FLC)`` and the controller works on that response:

* C1 (FLC): ``u = phi_appr^{-1}(xc''^D) = F_FLC`` (the model round trip is the identity);
* C2 (FLC + RFPT G1, eq. 4.6, ``B=-1, A=9e-6, K=-1e5`` as printed; C3 the same with
  ``K = +1e5``: with ``h' = D^/D > 0`` the printed sign gives ``|G'| ~ 1.7``, an expanding
  iteration that runs to the false fixed point ``u = -K``):
  ``u_n = G1(u_{n-1}, phi_appr^{-1}(xc''^D), phi_appr^{-1}(xc''_obs))``, the
  :func:`rfpt_jax.controllers.force_rfpt` update with the FLC in place of the kinematic law:
  the force is deformed until the *true* cart acceleration is the one the model predicted for
  the FLC's force.

Cases (ch. 9.3): ``nominal`` (theta_0 = 15 deg); ``noise`` (the thesis's "measurement noise":
sinusoids "added to the real system", ``0.4 sin(2 pi 4 t)`` on ``xc''`` and
``0.5 sin(2 pi 2.7 t)`` on ``theta''``, so they enter the dynamics and the observed response);
``wide`` (theta_0 = 72 deg, ``b = b^ = 0``).

Metric: the balancing time (first time after which ``|theta|`` stays below ``BAND_DEG = 1``
deg until the horizon; ``None`` when it never does).  See ``docs/ch9-flc-pendulum.md``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike

from rfpt_jax import fuzzy, plotting, rfpt
from rfpt_jax.controllers import ControlInfo, Controller, Measurement, plant_state
from rfpt_jax.experiments.base import (
    Case,
    Claim,
    Experiment,
    Reading,
    Settings,
    case_params,
    simulate_controller,
)
from rfpt_jax.experiments.wording import thesis_rule
from rfpt_jax.plants.cart_pendulum import (
    MODEL_PARAMS,
    TRUE_PARAMS,
    CartPendulum,
    accelerations,
)
from rfpt_jax.rfpt import local_contraction

#: the balancing band: ``|theta| < BAND_DEG`` degrees from the balancing time on
BAND_DEG = 1.0
#: the cart's position is stabilized when it travels at most ``CART_BAND_M`` metres over the
#: last ``CART_WINDOW_S`` seconds of the horizon (its range there: a settled cart)
CART_BAND_M = 0.01
CART_WINDOW_S = 10.0


class DisturbedCartPendulum(CartPendulum):
    """The cart-pendulum with the ch. 9.3 sinusoids added to ``xc''`` and ``theta''``.

    ``params["dist"]`` scales both (0: the plain plant); amplitudes ``dist_x``, ``dist_th``
    (m/s^2, rad/s^2) and frequencies ``f_x``, ``f_th`` (Hz) are parameters too.
    ``params["dist_dyn"]`` scales their entry into the dynamics (1: the text's "added to the
    real system", the default; 0: the reading ``sensor-only-noise``, where they corrupt only
    the measured response, the thesis's "measurement noise").
    """

    def _disturbance(self, t: ArrayLike, p) -> tuple[Array, Array]:
        s = p["dist"]
        dx = s * p["dist_x"] * jnp.sin(2.0 * math.pi * p["f_x"] * t)
        dth = s * p["dist_th"] * jnp.sin(2.0 * math.pi * p["f_th"] * t)
        return dx, dth

    def vector_field(self, t, x, u, params):
        f = super().vector_field(t, x, u, params)
        dx, dth = self._disturbance(t, params)
        dx, dth = params["dist_dyn"] * dx, params["dist_dyn"] * dth
        return f + jnp.stack([jnp.zeros_like(dx), dx, jnp.zeros_like(dx), dth])

    def response(self, t, x, u, params):
        return super().response(t, x, u, params) + self._disturbance(t, params)[0]


PLANT = DisturbedCartPendulum()


class ThetaPendulum(DisturbedCartPendulum):
    """The disturbed cart-pendulum whose observed response is ``theta''`` (ch. 10; ch. 9's
    reading ``response-theta``)."""

    def response(self, t, x, u, params):
        th_dd = accelerations(x, u[0], params)[1] + self._disturbance(t, params)[1]
        return jnp.reshape(th_dd, (1,))

    def inverse(self, t, x, r, model):
        """The force giving ``theta'' = r`` in the model (``cos theta != 0``)."""
        m = model
        xc_d, th, th_d = x[1], x[2], x[3]
        s, c = jnp.sin(th), jnp.cos(th)
        D = m["M"] + m["m"] * s * s
        mu = ((m["M"] + m["m"]) * m["g"] * s - m["L"] * D * r) / c
        return mu - m["m"] * m["L"] * th_d**2 * s + m["b"] * xc_d

    def model_acceleration(self, x, F, model):
        """``theta''`` the approximate model predicts for force ``F``, shape ``(1,)``."""
        return jnp.reshape(accelerations(x, F, model)[1], (1,))


#: the plant of reading ``response-theta``: G1 sees ``theta''`` instead of ``xc''``
THETA_PLANT = ThetaPendulum()

FLC = fuzzy.ch9_controller()

G1 = {"A": 9e-6, "B": -1.0, "K": -1e5}
#: G1 with the sign of K flipped: ``G'(u) ~ 1 + B A K h'(u)`` with ``h' = D^/D > 0`` here, so
#: the printed ``B K > 0`` expands (``G' ~ 1.7``) and ``K = +1e5`` contracts (``G' ~ 0.3``)
G1_FLIPPED = {"A": 9e-6, "B": -1.0, "K": 1e5}

PARAMS: dict[str, Any] = {
    "plant": dict(TRUE_PARAMS)
    | {"dist": 0.0, "dist_dyn": 1.0, "dist_x": 0.4, "dist_th": 0.5, "f_x": 4.0, "f_th": 2.7},
    "model": dict(MODEL_PARAMS),
    "kinematic": {"Lambda": 0.0},  # unused: the FLC is the law
    "flc": fuzzy.as_tree(fuzzy.ch9_params()),
    "rfpt": {"G1": dict(G1), "G1s": dict(G1_FLIPPED)},
    "initial_state": {"xc": 0.0, "xc_d": 0.0, "theta_deg": 15.0, "theta_d": 0.0},
}


def flc_force(meas: Measurement, params: Mapping[str, Any]) -> Array:
    """``F_FLC(theta, theta')`` from the measured state (breakpoints ``params["flc"]``)."""
    x = meas.x
    return FLC(fuzzy.as_params(params["flc"]), x[2], x[3])


def flc_controller(
    force_fn=flc_force,
    transform: rfpt.Transform | None = None,
    key="G1",
    plant: DisturbedCartPendulum | None = None,
):
    """C1 (``transform=None``) or C2 (G1 on the force) around a force-giving soft controller.

    ``r_d = phi_appr(F)`` is the desired cart acceleration (double model approximation), or
    the desired ``theta''`` with ``plant=THETA_PLANT`` (whose response and inverse are
    ``theta''``'s); ``plant`` must be the experiment's plant (default :data:`PLANT`).
    """
    pl = PLANT if plant is None else plant

    def init(params, meas):
        return None if transform is None else transform.init((1,))

    def update(state, meas, params, dt):
        F = jnp.reshape(force_fn(meas, params), (1,))
        model = params["model"]
        r_d = pl.model_acceleration(meas.x, F[0], model)
        u_appr = pl.inverse(meas.t, meas.x, r_d, model)
        if transform is None:
            return ControlInfo(u=u_appr, r_d=r_d, r=r_d), state
        h = pl.inverse(meas.t, meas.x, meas.r_obs, model)
        g = params["rfpt"][key]
        u, state = transform.update(state, u_appr, h, g)

        def h_of(v):
            r_true = pl.response(meas.t, plant_state(meas), v, params["plant"])
            return pl.inverse(meas.t, meas.x, r_true, model)

        dG = local_contraction(lambda v: transform.step(v, u_appr, h_of(v), g), u)
        return ControlInfo(u=u, r_d=r_d, r=r_d, dG=dG, gap=transform.gap(u, g)), state

    return Controller(init, update, None if transform is None else key)


def initial_state(params: Mapping[str, Any]):
    s = params["initial_state"]
    return jnp.stack([s["xc"], s["xc_d"], jnp.deg2rad(s["theta_deg"]), s["theta_d"]])


def error_fn(t, x, params):
    """``theta`` (upright is the nominal) and the cart position ``xc``."""
    return jnp.stack([x[2], x[0]])


def balancing_time(t: np.ndarray, theta: np.ndarray, band_deg: float = BAND_DEG) -> float | None:
    """First saved time after which ``|theta|`` stays below ``band_deg`` to the end (``None``:
    it is outside the band at the last sample)."""
    out = np.abs(np.degrees(np.asarray(theta))) >= band_deg
    if out[-1]:
        return None
    idx = np.nonzero(out)[0]
    return float(t[0]) if idx.size == 0 else float(t[idx[-1] + 1])


def flc_metrics(result, settings):
    """Balancing time, first entry into the band, final ``|theta|``, cart drift and the cart's
    travel (range of ``xc``) over the last :data:`CART_WINDOW_S` s."""
    tr, m = result.trajectory, result.metrics
    t, x = np.asarray(tr.t), np.asarray(tr.states)
    if bool(m.diverged):
        return {
            "balancing_time_s": None,
            "first_in_band_s": None,
            "final_abs_theta_deg": None,
            "max_abs_theta_deg_last_10s": None,
            "final_xc": None,
            "xc_travel_last_10s_m": None,
        }
    inside = np.abs(np.degrees(x[:, 2])) < BAND_DEG
    first = float(t[np.argmax(inside)]) if inside.any() else None
    return {
        "balancing_time_s": balancing_time(t, x[:, 2]),
        "first_in_band_s": first,
        "final_abs_theta_deg": float(abs(np.degrees(x[-1, 2]))),
        "max_abs_theta_deg_last_10s": float(np.max(np.abs(np.degrees(x[t >= t[-1] - 10.0, 2])))),
        "final_xc": float(x[-1, 0]),
        "xc_travel_last_10s_m": float(np.ptp(x[t >= t[-1] - CART_WINDOW_S, 0])),
    }


def _bt(m, c, case):
    v = m[c]["cases"][case]["balancing_time_s"]
    return math.inf if v is None else v


def _ratio(m, case, c="C2"):
    return _bt(m, "C1", case) / _bt(m, c, case)


def cart_stabilized(m, c: str, case: str) -> bool:
    """Whether ``c``'s cart settles in ``case``: it travels at most :data:`CART_BAND_M` over
    the last :data:`CART_WINDOW_S` s (a diverged run does not)."""
    v = m[c]["cases"][case]["xc_travel_last_10s_m"]
    return v is not None and v <= CART_BAND_M


def _only_c2(m, case: str) -> float:
    """1 when C2's cart is stabilized and C1's is not, else 0."""
    return float(cart_stabilized(m, "C2", case) and not cart_stabilized(m, "C1", case))


def _either(m, case: str) -> float:
    """1 when C1's or C2's cart is stabilized, else 0 (0: "neither")."""
    return float(cart_stabilized(m, "C1", case) or cart_stabilized(m, "C2", case))


#: why the 15-degree speed-up claims miss over the thesis's 100 s (docs/ch9-flc-pendulum.md)
_NO_BALANCE = (
    "over the thesis's 100 s neither C1 nor {c} stays within 1 deg: the FLC has no cart "
    "feedback, the cart drifts (1e3 m) and the pendulum leans ({c}: 1.5 deg, 10.5 deg with "
    "noise, at 100 s) while C1 falls at about 60 s, so no balancing-time ratio exists"
)
_EXPANDS = (
    "G1 as printed (B K > 0) expands (|G'| ~ 1.7) and drives the force to the false fixed "
    "point u = -K within a second; "
)


_STATED = "a stated number (one third, bisects, twice, ten times, x %, 2°)"
_TWICE = {
    "nominal": (
        "As the results show, controller C_2 can stabilize the pendulum in twice shorter time "
        "than C_1 .",
        "ch. 9.3, Fig. 9.7",
    ),
    "noise": (
        "Figures 9.9 and 9.10 show that controller C_2 is twice better again and while it is "
        "able to slowly stabilize the position of the cart, controller C_1 cannot.",
        "ch. 9.3, Fig. 9.9",
    ),
}
_UNDER_60 = (
    "In contrast, controller C_2 can completely stabilize the pendulum in less than 60 seconds."
)


def _claims(c: str, what: str) -> tuple[Claim, ...]:
    """The speed-up and 72-degree claims of ``c``: the thesis's for C2, checks for C3 (the
    project's G1 with K = +1e5, which the thesis does not run)."""
    why = (_EXPANDS if c == "C2" else "") + _NO_BALANCE.format(c="C3") + "."
    thesis = c == "C2"

    def kw(words, n, lhs, rule_reason):
        if thesis:
            return {"words": words, "n": n, "lhs": lhs}
        return {"kind": "check", "lhs": lhs, "rule": thesis_rule(words, lhs, n)[0],
                "rule_reason": rule_reason}  # fmt: skip

    c3 = "C2's thesis rule applied to C3, the project's G1 with K = +1e5 (not in the thesis)"
    return (
        Claim(
            f"15 deg, no noise: {what} balances in twice shorter time than C1 (Fig. 9.7): "
            f"balancing-time ratio C1/{c} (inf: C1 never balances; 0: {c} never)",
            lambda m: _ratio(m, "nominal", c),
            quote=_TWICE["nominal"][0],
            source=_TWICE["nominal"][1],
            miss=why,
            **kw(_STATED, 2.0, f"C1/{c}", c3),
        ),
        Claim(
            f"15 deg with the sinusoidal noise: {what} is twice better again (Fig. 9.9): "
            f"balancing-time ratio C1/{c}",
            lambda m: _ratio(m, "noise", c),
            quote=_TWICE["noise"][0],
            source=_TWICE["noise"][1],
            miss=why,
            **kw(_STATED, 2.0, f"C1/{c}", c3),
        ),
        Claim(
            f"72 deg, frictionless: {what} balances in less than 60 s (Fig. 9.11): {c} "
            "balancing time in s",
            lambda m: _bt(m, c, "wide"),
            quote=_UNDER_60,
            source="ch. 9.3, Fig. 9.11",
            miss=(_EXPANDS if c == "C2" else "") + "C3 balances from 72 deg at 3.6 s.",
            **kw("less than / within / under N", 60.0, f"{c} time (s)", c3),
        ),
    )


CLAIMS = (
    *_claims("C2", "C2 (G1 as printed)"),
    *_claims("C3", "C3 (G1, K = +1e5)"),
    Claim(
        "72 deg, frictionless: C1 gains only 2 deg improvement in 100 s (Fig. 9.11): 72 deg "
        "less C1's largest |theta| over the last 10 s, in deg",
        lambda m: 72.0 - (m["C1"]["cases"]["wide"]["max_abs_theta_deg_last_10s"] or math.inf),
        quote="Controller C_1 gains only 2° improvement in 100 seconds.",
        source="ch. 9.3, Fig. 9.11",
        words=_STATED,
        n=2.0,
        lhs="C1 improvement (deg)",
        miss="with the default universes (F up to 30 N) this FLC swings the pendulum up from "
        "72 deg and balances it at 3.5 s (an improvement of 72 deg); the thesis's FLC, whose "
        "universes are only drawn, evidently could not.",
    ),
    Claim(
        "72 deg, frictionless: C2 succeeds in less than 55 s (Fig. 9.11 caption): C2 "
        "balancing time in s",
        lambda m: _bt(m, "C2", "wide"),
        quote="The improvement of θ achieved by C_1 is only 2° in 100 seconds, while C_2 "
        "succeeds in less than 55 seconds.",
        source="ch. 9.3, Fig. 9.11 (caption)",
        words="less than / within / under N",
        n=55.0,
        lhs="C2 time (s)",
        miss=_EXPANDS + "C3 balances from 72 deg at 3.6 s.",
    ),
)

#: why the cart claims miss: the FLC has no cart feedback (only theta, theta')
_CART_DRIFT = (
    "the FLC of Fig. 9.4 sees only theta and theta', so nothing drives the cart back: it "
    "drifts (C1 and C2 travel metres over the last 10 s) and no controller's cart settles."
)
_CART_RULE = "is (not) achieved"
_CART_LHS = "cart settled (1/0)"
CART_CLAIMS = (
    Claim(
        "15 deg with the sinusoidal noise: C2 (G1 as printed) slowly stabilizes the cart's "
        "position and C1 cannot (Fig. 9.10): 1 when C2's cart travels at most 1 cm over the "
        "last 10 s and C1's more, else 0",
        lambda m: _only_c2(m, "noise"),
        quote="while it is able to slowly stabilize the position of the cart, controller C_1 "
        "cannot.",
        source="ch. 9.3, Fig. 9.10",
        words=_CART_RULE,
        n=1.0,
        lhs=_CART_LHS,
        miss=_CART_DRIFT,
    ),
    Claim(
        "15 deg with the sinusoidal noise: the position stabilization is achieved only with C2 "
        "(Fig. 9.10 caption): 1 when C2's cart travels at most 1 cm over the last 10 s and "
        "C1's more, else 0",
        lambda m: _only_c2(m, "noise"),
        quote="The position stabilization is achieved only with C_2 .",
        source="ch. 9.3, Fig. 9.10 (caption)",
        words=_CART_RULE,
        n=1.0,
        lhs=_CART_LHS,
        miss=_CART_DRIFT,
    ),
    Claim(
        "72 deg, frictionless: the cart's position is not stabilized with C1 nor C2 (Fig. "
        "9.12): 1 when C1's or C2's cart travels at most 1 cm over the last 10 s, else 0",
        lambda m: _either(m, "wide"),
        quote="Because of the model approximation and that no friction is assumed, the "
        "position of the cart, shown in Fig. 9.12, is not stabilized in neither case.",
        source="ch. 9.3, Fig. 9.12",
        words=_CART_RULE,
        n=0.0,
        lhs=_CART_LHS,
    ),
    Claim(
        "72 deg, frictionless: neither C1's nor C2's cart is stabilized (Fig. 9.12 caption): "
        "1 when C1's or C2's cart travels at most 1 cm over the last 10 s, else 0",
        lambda m: _either(m, "wide"),
        quote="Neither of them is stabilized because no friction is assumed and the model is "
        "approximated.",
        source="ch. 9.3, Fig. 9.12 (caption)",
        words=_CART_RULE,
        n=0.0,
        lhs=_CART_LHS,
    ),
)


def _extreme_gain(m) -> float:
    """How much more C2 gains in the extreme case than in the simple one: the balancing-time
    ratio C1/C2 at 72 deg without friction over that at 15 deg (inf where C2 never balances at
    15 deg but C1 does at 72 deg; nan where a ratio does not exist or both are 0 or inf)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return float(np.divide(_ratio(m, "wide"), _ratio(m, "nominal")))


_EXTREME_TEXT = (
    "72 deg, frictionless against 15 deg: the more extreme the case, the bigger the difference "
    "between C1's and C2's balancing times ({where}): balancing-time ratio C1/C2 at 72 deg "
    "over that at 15 deg"
)
_EXTREME_LHS = "(C1/C2 at 72 deg)/(C1/C2 at 15 deg)"
#: the figure captions' speed-ups and the chapter's "more extreme, bigger difference" (its
#: introduction and its summary say it in two sentences: two claims)
CAPTION_CLAIMS = (
    Claim(
        "15 deg, no noise: with C2 (G1 as printed) the stabilization is achieved twice quicker "
        "(Fig. 9.7 caption): balancing-time ratio C1/C2",
        lambda m: _ratio(m, "nominal"),
        quote="With C_2 the stabilization is achieved twice quicker.",
        source="ch. 9.3, Fig. 9.7 (caption)",
        words=_STATED,
        n=2.0,
        lhs="C1/C2",
        miss=_EXPANDS + _NO_BALANCE.format(c="C3") + ".",
    ),
    Claim(
        "15 deg with the sinusoidal noise: with C2 (G1 as printed) the stabilization is "
        "achieved in twice shorter time (Fig. 9.9 caption): balancing-time ratio C1/C2",
        lambda m: _ratio(m, "noise"),
        quote="Using C_2 the stabilization is achieved in twice shorter time.",
        source="ch. 9.3, Fig. 9.9 (caption)",
        words=_STATED,
        n=2.0,
        lhs="C1/C2",
        miss=_EXPANDS + _NO_BALANCE.format(c="C3") + ".",
    ),
    Claim(
        _EXTREME_TEXT.format(where="ch. 9.1"),
        _extreme_gain,
        quote="The more extreme situation is chosen (e.g. if the initial angle of the pendulum "
        "is very high and no friction is assumed) the bigger difference is got between the "
        "balancing times of an RFPT-based and a traditional Fuzzy Logic Controller.",
        source="ch. 9.1, Figs. 9.7 and 9.11",
        words="more (an increase)",
        lhs=_EXTREME_LHS,
        miss=_EXPANDS + _NO_BALANCE.format(c="C3") + " at 15 deg.",
    ),
    Claim(
        _EXTREME_TEXT.format(where="ch. 9.4"),
        _extreme_gain,
        quote="Furthermore, the more extreme situation is chosen the bigger difference can be "
        "got between the balancing times of an RFPT-based and a traditional fuzzy logic "
        "controller.",
        source="ch. 9.4, Figs. 9.7 and 9.11",
        words="more (an increase)",
        lhs=_EXTREME_LHS,
        miss=_EXPANDS + _NO_BALANCE.format(c="C3") + " at 15 deg.",
    ),
)


def _c2_over_c1(m, case: str) -> float:
    """C2's balancing time over C1's in ``case`` (0: C1 never balances, C2 does; inf: C2
    never, C1 does; nan: neither)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return float(np.divide(_bt(m, "C2", case), _bt(m, "C1", case)))


#: the cases ch. 9.4 calls "simple": 15 deg, with and without the noise (not the "more
#: extreme" 72 deg without friction)
SIMPLE_CASES = ("nominal", "noise")


def _bisect_worst(m) -> float:
    """Of the simple cases' ratios C2/C1, the one farthest from one half on a log scale (so
    the band of 'bisects' holds only when it holds in every simple case; nan where a ratio
    does not exist)."""
    r = np.array([_c2_over_c1(m, c) for c in SIMPLE_CASES])
    if np.isnan(r).any():
        return math.nan
    with np.errstate(divide="ignore"):
        far = np.abs(np.log(r / 0.5))
    return float(r[int(np.argmax(far))])


def _worst_ratio(m) -> float:
    """The largest ratio C2/C1 of the balancing times over the three cases (nan where one
    does not exist)."""
    return float(np.max(np.array([_c2_over_c1(m, c.name) for c in CASES])))


_SUMMARY_MISS = (
    _EXPANDS + _NO_BALANCE.format(c="C3") + " at 15 deg, and C1 balances from 72 deg at 3.5 s."
)
_INTRO = (
    "According to the results, the RFPT-based FLC outperforms the traditional fuzzy logic "
    "controllers and significantly reduces the necessary balancing time."
)
#: the balancing-time statements of ch. 9.1 (one sentence, two claims) and ch. 9.4
SUMMARY_CLAIMS = (
    Claim(
        "every case: C2 (G1 as printed) outperforms the FLC C1 (ch. 9.1), on the balancing "
        "time: the largest balancing-time ratio C2/C1 over the three cases (0: C1 never "
        "balances, inf: C2 never)",
        _worst_ratio,
        quote=_INTRO,
        source="ch. 9.1, Figs. 9.7, 9.9 and 9.11",
        words="better / more accurate / improves / reduces / shorter",
        lhs="max C2/C1",
        miss=_SUMMARY_MISS,
    ),
    Claim(
        "every case: C2 (G1 as printed) significantly reduces the necessary balancing time "
        "(ch. 9.1): the largest balancing-time ratio C2/C1 over the three cases",
        _worst_ratio,
        quote=_INTRO,
        source="ch. 9.1, Figs. 9.7, 9.9 and 9.11",
        words="significantly / considerably / obvious (better, smaller, shorter)",
        lhs="max C2/C1",
        miss=_SUMMARY_MISS,
    ),
    Claim(
        "15 deg, with and without noise (the simple cases): RFPT (C2, G1 as printed) bisects "
        "the FLC's balancing time (ch. 9.4): of the two balancing-time ratios C2/C1, the one "
        "farthest from 1/2",
        _bisect_worst,
        quote="The results show that in simple cases the RFPT can bisect the balancing time "
        "of the FLC.",
        source="ch. 9.4, Figs. 9.7 and 9.9",
        words=_STATED,
        n=0.5,
        lhs="C2/C1",
        miss=_EXPANDS + _NO_BALANCE.format(c="C3") + ".",
    ),
)

CASES = (
    Case("nominal", "15 deg, no noise", {"plant.dist": 0.0}),
    Case("noise", "15 deg, sinusoidal noise on xc'' and theta''", {"plant.dist": 1.0}),
    Case(
        "wide",
        "72 deg, b = b^ = 0",
        {"initial_state.theta_deg": 72.0, "plant.b": 0.0, "model.b": 0.0},
    ),
)

SETTINGS = Settings(dt_cycle=1e-3, horizon=100.0, window_start=0.0, substeps=2, save_every=10)


def plot_angles(out: Path, summary: dict, params: Mapping[str, Any], settings: Settings):
    """Figs. 9.7-9.12: theta and xc over time, C1 and C2 per case (re-simulated, cached)."""

    fig, axes = plotting.subplots(len(CASES), 2, figsize=(12, 3.0 * len(CASES)), squeeze=False)
    for row, case in enumerate(CASES):
        p = case_params(params, case)
        for name, color in (("C1", "C0"), ("C2", "C3"), ("C3", "C2")):
            run = simulate_controller(EXPERIMENT, name, p, settings)
            tr = run.result.trajectory
            t, x = np.asarray(tr.t), np.asarray(tr.states)
            bt = run.metrics.get("balancing_time_s")
            lab = f"{name} {LABELS[name]} (balanced at {bt:.2f} s)" if bt else f"{name} (never)"
            axes[row, 0].plot(t, np.degrees(x[:, 2]), color=color, lw=0.8, label=lab)
            axes[row, 1].plot(t, x[:, 0], color=color, lw=0.8, label=name)
        axes[row, 0].axhspan(-BAND_DEG, BAND_DEG, color="0.85")
        axes[row, 0].set_ylim(-20.0, 80.0 if case.name == "wide" else 20.0)
        axes[row, 1].set_yscale("symlog", linthresh=1.0)
        axes[row, 0].set_ylabel("theta [deg]")
        axes[row, 0].set_title(f"{case.name}: {case.label}", fontsize=9)
        axes[row, 0].legend(fontsize=7)
        axes[row, 1].set_ylabel("xc [m]")
        axes[row, 1].legend(fontsize=7)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.suptitle("ch9-flc-pendulum: pendulum angle and cart position (grey: 1 deg band)")
    fig.tight_layout()
    fig.savefig(Path(out) / "ch9-flc-pendulum_angle.png", dpi=110)
    plotting.close(fig)


LABELS = {"C1": "FLC", "C2": "FLC + RFPT G1 (printed K=-1e5)", "C3": "FLC + RFPT G1 (K=+1e5)"}

#: the forms of G1 :func:`make_experiment` knows: ``scalar`` (4.6) and ``vector`` (ch. 7.2)
FORMS: dict[str, Any] = {"scalar": rfpt.g1, "vector": rfpt.vector}
#: the responses G1 may see (Fig. 9.6 draws ``q'' = [xc'', theta'']``): the plant that reports it
RESPONSES: dict[str, DisturbedCartPendulum] = {"xc": PLANT, "theta": THETA_PLANT}

#: the readings of ch. 9's open choices the claims ledger runs itself (the universe readings,
#: heavier, are run by ``scripts/readings.py``: :data:`SCRIPT_READINGS`)
READINGS = (
    Reading(
        "K-sign-flipped",
        "C2's G1 with K = +1e5 (B K < 0 contracts; the printed K = -1e5 expands, G' ~ 1.7)",
        overrides={"rfpt.G1.K": 1e5},
        claims=(0, 1, 2),
        quote="The parameters for the transforming function built in the RFPT (G_1) are set to "
        "B = -1, $A = 9 \\times 10^{-6}$, and $K = -10^5$.",
    ),
    Reading(
        "sensor-only-noise",
        "the sinusoids of the noise case corrupt only the measured response xc'' (the "
        "'measurement noise'), not the plant's dynamics",
        overrides={"plant.dist_dyn": 0.0},
        quote="In the second example, some kind of measurement noise is assumed which is "
        "represented by two sinusoidal waves added to the real system",
    ),
    Reading(
        "vector-form",
        "G1 in the vector form of ch. 7.2 (used 'from this point' on) instead of (4.6)",
        experiment="rfpt_jax.experiments.ch9_flc_pendulum:EXPERIMENT_VECTOR",
        quote="To save computational time a different form of the function is used from this point",
    ),
)


def make_experiment(
    form: str = "scalar",
    *,
    response: str = "xc",
    theta_max: float = fuzzy.CH9_THETA_MAX,
    omega_max: float = fuzzy.CH9_OMEGA_MAX,
    force_max: float = fuzzy.CH9_FORCE_MAX,
    name: str = "ch9-flc-pendulum",
) -> Experiment:
    """ch. 9's experiment with G1 in ``form`` (:data:`FORMS`) and the FLC's universes
    ``[-max, max]`` for theta (rad), theta' (rad/s) and F (N); ``response`` is what G1's
    ``h`` is computed from (:data:`RESPONSES`: the cart's ``xc''``, the text's "desired
    ``xc''^D``", by default; ``theta''`` as a reading).

    **The form.** Ch. 9.2 extends the FLC "with the first type RFPT (see Section 4.3)", the
    scalar (4.6), and its G1 transforms one signal (the force); ch. 7.2's vector form is
    introduced for functions "with multiple inputs".  So the default is ``scalar``; ``vector``
    is a reading (in one dimension the two differ by ``2 B sigma(A|h|) u`` for ``h < 0``,
    small next to ``B sigma K`` when ``|K| >> |u|``).  The default universes are
    ``docs/ch9-flc-pendulum.md``'s; a variant (another form or universes) draws no figures.
    """
    if form not in FORMS:
        raise ValueError(f"unknown G1 form {form!r}; known: {', '.join(FORMS)}")
    if response not in RESPONSES:
        raise ValueError(f"unknown response {response!r}; known: {', '.join(RESPONSES)}")
    plant = RESPONSES[response]
    transform = FORMS[form]
    default = (form, response, theta_max, omega_max, force_max) == (
        "scalar",
        "xc",
        fuzzy.CH9_THETA_MAX,
        fuzzy.CH9_OMEGA_MAX,
        fuzzy.CH9_FORCE_MAX,
    )
    params = dict(PARAMS) | {
        "flc": fuzzy.as_tree(fuzzy.ch9_params(theta_max, omega_max, force_max))
    }
    return Experiment(
        name=name,
        description="Cart-pendulum balanced by a Mamdani FLC without (C1) and with RFPT G1, "
        f"as printed (C2) and with K = +1e5 (C3), ch. 9.3 (G1 form: {form})",
        plant=plant,
        params=params,
        settings=SETTINGS,
        controllers={
            "C1": lambda: flc_controller(plant=plant),
            "C2": lambda: flc_controller(transform=transform(), plant=plant),
            "C3": lambda: flc_controller(transform=transform(), key="G1s", plant=plant),
        },
        initial_state=initial_state,
        error_fn=error_fn,
        error_names=("theta", "xc"),
        class_errors=("theta",),  # the controlled angle; the cart position is not tracked
        claims=CLAIMS + CART_CLAIMS + CAPTION_CLAIMS + SUMMARY_CLAIMS,
        labels=LABELS,
        cases=CASES,
        figures=("tracking", "response", "control"),
        extra_metrics=flc_metrics,
        extend=plot_angles if default else None,
        readings=READINGS if default else (),
    )


EXPERIMENT = make_experiment()
#: reading ``vector-form``: G1 in the vector form of ch. 7.2
EXPERIMENT_VECTOR = make_experiment("vector", name="ch9-flc-pendulum-vector")
#: reading ``response-theta``: G1 on the force, its ``h`` from ``theta''`` (model inverse)
EXPERIMENT_THETA = make_experiment(response="theta", name="ch9-flc-pendulum-theta")
#: readings of the FLC's universes (drawn only, Figs. 9.1-9.3): each scaled by 1/2 and 2
EXPERIMENT_F_HALF = make_experiment(force_max=fuzzy.CH9_FORCE_MAX / 2, name="ch9-flc-F-half")
EXPERIMENT_F_DOUBLE = make_experiment(force_max=fuzzy.CH9_FORCE_MAX * 2, name="ch9-flc-F-double")
EXPERIMENT_INPUTS_HALF = make_experiment(
    theta_max=fuzzy.CH9_THETA_MAX / 2, omega_max=fuzzy.CH9_OMEGA_MAX / 2, name="ch9-flc-in-half"
)

#: the readings ``scripts/readings.py`` runs (one 100 s run of every case each)
SCRIPT_READINGS = (
    Reading(
        "response-theta",
        "G1's h from the pendulum's theta'' (the model's theta'' for the FLC's force as the "
        "desired response) instead of the cart's xc''",
        experiment="rfpt_jax.experiments.ch9_flc_pendulum:EXPERIMENT_THETA",
        quote="The block scheme of the RFPT-based fuzzy logic controller, where $\\ddot{q} = "
        "\\begin{bmatrix} \\ddot{x}_c, \\ddot{\\theta} \\end{bmatrix}$.",
    ),
    Reading(
        "F-universe-half",
        "the FLC's force universe [-15, 15] N instead of [-30, 30] N",
        experiment="rfpt_jax.experiments.ch9_flc_pendulum:EXPERIMENT_F_HALF",
        quote="Membership functions for *F*.",
    ),
    Reading(
        "F-universe-double",
        "the FLC's force universe [-60, 60] N instead of [-30, 30] N",
        experiment="rfpt_jax.experiments.ch9_flc_pendulum:EXPERIMENT_F_DOUBLE",
        quote="Membership functions for *F*.",
    ),
    Reading(
        "input-universes-half",
        "the FLC's theta and theta' universes [-0.3, 0.3] rad, [-1.5, 1.5] rad/s",
        experiment="rfpt_jax.experiments.ch9_flc_pendulum:EXPERIMENT_INPUTS_HALF",
        quote="Membership functions for $\\dot{\\theta}$.",
    ),
)
