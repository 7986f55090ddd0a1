"""Hydrodynamic freeway model with an on-ramp (thesis ch. 3.7, eqs. 3.16-3.23, 3.25, 11.8).

Units throughout: densities in veh/km (per lane), speeds in km/h, flows in veh/h, time in
**hours**, lengths in km.  Segments 0 and 5 are boundaries; the state is

    x = (rho1, rho2, rho3, rho4, v1, v2, v3)

and the input is the on-ramp flow ``r2`` (veh/h) entering segment 2::

    rho1' = (q0 - rho1 v1) / (L lam)                                               (3.16)
    rho2' = (rho1 v1 - rho2 v2 + r2) / (L lam)                                     (3.17)
    rho3' = (rho2 v2 - rho3 v3) / (L lam)                                          (3.18)
    rho4' = (rho3 v3 - rho4 v4) / (L lam)                                          (3.19)
    vi'   = (V(rho_i) - v_i)/tau + v_i (v_{i-1} - v_{i+1})/(2L)
            - eta/(2 tau L) (rho_{i+1} - rho_{i-1})/(rho_i + kappa)   (i = 1, 2, 3)  (3.20-3.22)
            - [i = 2] delta/L  r2 v2/(rho2 + kappa)                                (3.21)
    V(rho) = v_free exp(-(1/b) (rho/rho_cr)^b)                         Papageorgiou (3.25)

Boundary conditions (ch. 3.7, 11.1.1): ``v0 = v4 = v5 = 114 km/h`` are held by road signs,
``q0 = rho0 v0`` is the inflow (so ``rho0 = q0/v0``), and ``rho5`` follows from (3.23) with
``v4' = 0``, eq. (11.8) (whose printed sign is wrong, see :func:`rho5`).  ``rho5`` does not
enter (3.16)-(3.22): it is the downstream density the boundary must hold, a derived output.

Physical guards: the ramp flow is clipped to ``[0, r2_max] = [0, 522] veh/h`` (the ramp's
maximal load, ch. 11.1.1) inside the plant, and ``V`` is evaluated at ``max(rho, 0)``
(``rho^b`` with ``b = 2.5`` is undefined below zero).

The inflow ``q0(t)`` is an exogenous boundary input given by the plant's ``inflow`` schedule
(static structure, numbers in ``params``).  The observed response is the emission factor of
segment 3, ``E_f = rho3 v3^3`` (11.17).  The approximate inverse used by the controllers is not
a closed form but the inverse of a cubic fit of the stationary ``E_f`` (:func:`eval_fit`,
:func:`invert_emission`; the fit itself is computed by
:mod:`rfpt_jax.experiments.ch11_traffic.stationary`): :meth:`Traffic.inverse` expects the fit
coefficients and the measured ``q0`` in ``model`` (see :mod:`rfpt_jax.experiments.ch11_traffic`).
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from rfpt_jax.plant import AbstractPlant, Params

#: ch. 11.1.1: rho_cr, b (3.25); tau, eta, kappa, delta (3.20-3.23); lanes, L; v_free; and
#: the boundary speeds v0 = v4 = v5 = v_free.
TRUE_PARAMS: dict[str, float] = {
    "rho_cr": 26.0,  # veh/km
    "b": 2.5,
    "tau": 0.0087,  # h
    "eta": 29.3505,  # km^2/h
    "kappa": 20.77,  # veh/km
    "delta": 0.05,
    "lanes": 1.0,
    "L": 0.5,  # km
    "v_free": 114.0,  # km/h
    "v0": 114.0,
    "v4": 114.0,
    "v5": 114.0,
}

#: Parameters the approximate model keeps exact (ch. 11.2: "L~ = L, lambda~ = lambda").
UNSCALED: tuple[str, ...] = ("L", "lanes")

#: Ramp capacity (veh/h): "0 to 522 (maximal load of the ramp)", ch. 11.1.1.
R2_MAX = 522.0

STATE_NAMES: tuple[str, ...] = ("rho1", "rho2", "rho3", "rho4", "v1", "v2", "v3")


def approximate_params(params: Mapping[str, float], factor: float = 1.2) -> dict[str, float]:
    """The approximate model of ch. 11.2: every parameter times ``factor`` except ``L``, lanes.

    "The not enumerated parameters' values are also increased by 20%": this includes the
    boundary speeds ``v0, v4, v5`` (the model's copy of the road-sign speeds).
    """
    return {k: (v if k in UNSCALED else factor * v) for k, v in params.items()}


def speed_law(rho: ArrayLike, p: Params) -> Array:
    """Papageorgiou's stationary speed-density law ``V(rho)``, eq. (3.25)."""
    r = jnp.maximum(jnp.asarray(rho), 0.0) / p["rho_cr"]
    return p["v_free"] * jnp.exp(-(r ** p["b"]) / p["b"])


def speed_law_slope(rho: ArrayLike, p: Params) -> Array:
    """``V'(rho) = -V(rho) (rho/rho_cr)^(b-1) / rho_cr`` (used by the hand Jacobian 11.28)."""
    r = jnp.maximum(jnp.asarray(rho), 0.0) / p["rho_cr"]
    return -speed_law(rho, p) * r ** (p["b"] - 1.0) / p["rho_cr"]


def rhs(x: Float[Array, " 7"], q0: ArrayLike, r2: ArrayLike, p: Params) -> Float[Array, " 7"]:
    """``dx/dt`` of (3.16)-(3.22) for the inflow ``q0`` and ramp flow ``r2`` (not clipped)."""
    rho1, rho2, rho3, rho4, v1, v2, v3 = (x[i] for i in range(7))
    L, lam, tau, eta, kappa = p["L"], p["lanes"], p["tau"], p["eta"], p["kappa"]
    v0, v4 = p["v0"], p["v4"]
    rho0 = q0 / v0
    Ll = L * lam
    press = eta / (2.0 * tau * L)

    def relax(rho, v):
        return (speed_law(rho, p) - v) / tau

    return jnp.stack(
        [
            (q0 - rho1 * v1) / Ll,
            (rho1 * v1 - rho2 * v2 + r2) / Ll,
            (rho2 * v2 - rho3 * v3) / Ll,
            (rho3 * v3 - rho4 * v4) / Ll,
            relax(rho1, v1) + v1 * (v0 - v2) / (2.0 * L) - press * (rho2 - rho0) / (rho1 + kappa),
            relax(rho2, v2)
            + v2 * (v1 - v3) / (2.0 * L)
            - press * (rho3 - rho1) / (rho2 + kappa)
            - p["delta"] / L * r2 * v2 / (rho2 + kappa),
            relax(rho3, v3) + v3 * (v2 - v4) / (2.0 * L) - press * (rho4 - rho2) / (rho3 + kappa),
        ]
    )


def _v4_bracket(x, p):
    rho4, v3 = x[..., 3], x[..., 6]
    L, tau, v4, v5 = p["L"], p["tau"], p["v4"], p["v5"]
    return (speed_law(rho4, p) - v4) / tau + v4 * (v3 - v5) / (2.0 * L)


def rho5(x: Float[Array, "... 7"], p: Params) -> Array:
    """Downstream boundary density that holds ``v4' = 0`` in (3.23) (eq. 11.8, corrected).

    Solving (3.23) for ``rho5`` gives ``rho5 = rho3 + 2 tau L (rho4 + kappa)/eta * [...]``;
    (11.8) prints ``rho3 - ...``, which does not satisfy (3.23) (see :func:`rho5_as_printed`
    and the tests).  With ``v4 = v5 = v_free`` the bracket is negative, so ``rho5 < rho3``:
    holding ``v4`` at the free speed needs a thinner road downstream, and at high flows no
    non-negative ``rho5`` does it.
    """
    rho3, rho4 = x[..., 2], x[..., 3]
    return rho3 + 2.0 * p["tau"] * p["L"] * (rho4 + p["kappa"]) / p["eta"] * _v4_bracket(x, p)


def rho5_as_printed(x: Float[Array, "... 7"], p: Params) -> Array:
    """(11.8) with the printed sign, ``rho3 - 2 tau L (rho4 + kappa)/eta * [...]``."""
    rho3, rho4 = x[..., 2], x[..., 3]
    return rho3 - 2.0 * p["tau"] * p["L"] * (rho4 + p["kappa"]) / p["eta"] * _v4_bracket(x, p)


def emission_factor(x: Float[Array, "... 7"]) -> Array:
    """``E_f = rho3 v3^3`` in segment 3, eq. (11.17) (veh km^2/h^3)."""
    return x[..., 2] * x[..., 6] ** 3


def clip_ramp(r2: ArrayLike, r2_max: ArrayLike = R2_MAX) -> Array:
    """The ramp delivers between 0 and its capacity ``r2_max``."""
    return jnp.clip(r2, 0.0, r2_max)


Inflow = Callable[[ArrayLike, Params], Array]


def constant_inflow(t: ArrayLike, params: Params) -> Array:
    """``q0(t) = params["q0"]`` (a constant boundary inflow)."""
    return jnp.asarray(params["q0"], dtype=float)


#: scales of the fit variables ``w = q0/Q0_SCALE`` and ``s = r2/R2_SCALE`` (ch. 11.1.1)
Q0_SCALE = 800.0
R2_SCALE = R2_MAX


def _basis(z: ArrayLike, degree: int = 3) -> Array:
    z = jnp.asarray(z, dtype=float)
    return jnp.stack([z**k for k in range(degree + 1)], axis=-1)


def eval_fit(coef: Float[Array, "4 4 ..."], q0: ArrayLike, r2: ArrayLike) -> Array:
    """``sum_jk coef[j, k] (q0/800)^j (r2/522)^k``: shape ``broadcast(q0, r2) + coef.shape[2:]``."""
    q0, r2 = jnp.broadcast_arrays(jnp.asarray(q0, dtype=float), jnp.asarray(r2, dtype=float))
    ws = _basis(q0 / Q0_SCALE)[..., :, None] * _basis(r2 / R2_SCALE)[..., None, :]
    return jnp.tensordot(ws, coef, axes=([-2, -1], [0, 1]))


@functools.partial(jax.jit, static_argnames="iters")
def invert_emission(
    coef: Float[Array, "4 4"],
    q0: ArrayLike,
    E_target: ArrayLike,
    r2_max: ArrayLike = R2_MAX,
    iters: int = 60,
) -> Array:
    """``r2 = E_f^{-1}(q0, E_target)`` on the fit, clipped to ``[0, r2_max]`` (ch. 11.2).

    The fitted ``E_f`` increases with ``r2`` (checked on the grid), so the root is bracketed by
    bisection on ``[0, r2_max]``; a target below ``E_f(q0, 0)`` gives 0, above
    ``E_f(q0, r2_max)`` gives ``r2_max``.  A final Newton step with the bisection result held
    constant gives the exact derivatives ``dr2/dE = 1/E_f'`` for reverse and forward mode.
    """
    q0 = jnp.asarray(q0, dtype=float)
    E_target = jnp.asarray(E_target, dtype=float)

    def E(r):
        return eval_fit(coef, q0, r)

    def body(_, lohi):
        lo, hi = lohi
        mid = 0.5 * (lo + hi)
        below = E(mid) < E_target
        return jnp.where(below, mid, lo), jnp.where(below, hi, mid)

    zero = jnp.zeros_like(E_target)
    lo, hi = jax.lax.fori_loop(0, iters, body, (zero, zero + r2_max))
    rb = jax.lax.stop_gradient(0.5 * (lo + hi))
    slope = jax.grad(lambda r: E(r))(rb)
    r = rb - (E(rb) - E_target) / slope
    r = jnp.where(E(0.0) >= E_target, 0.0, jnp.where(E(r2_max) <= E_target, r2_max, r))
    return jnp.clip(r, 0.0, r2_max)


class Traffic(AbstractPlant):
    """Four freeway segments with an on-ramp at segment 2, controlled by the ramp flow ``r2``.

    ``inflow(t, params)`` gives ``q0(t)`` in veh/h from the plant parameters (static
    structure).  Plant parameters: :data:`TRUE_PARAMS` plus ``r2_max`` and whatever the inflow
    schedule reads.
    """

    inflow: Inflow = eqx.field(static=True, default=constant_inflow)

    state_names: ClassVar[tuple[str, ...]] = STATE_NAMES
    input_names: ClassVar[tuple[str, ...]] = ("r2",)

    def ramp_flow(self, u: Array, params: Params) -> Array:
        return clip_ramp(u[0], params["r2_max"])

    def vector_field(self, t: ArrayLike, x: Array, u: Array, params: Params) -> Array:
        q0 = self.inflow(t, params)
        return rhs(x, q0, self.ramp_flow(u, params), params)

    def response(self, t: ArrayLike, x: Array, u: Array, params: Params) -> Array:
        """Measured emission factor ``E_f = rho3 v3^3`` (11.17), shape ``(1,)``."""
        return jnp.reshape(emission_factor(x), (1,))

    def inverse(self, t: ArrayLike, x: Array, r: Array, model: Params) -> Array:
        """Ramp flow the stationary fit predicts for emission factor ``r`` (ch. 11.2).

        ``model["fit"]`` are the coefficients of the cubic-in-``r2``, cubic-in-``q0`` fit of the
        stationary ``E_f`` and ``model["q0"]`` the measured inflow; the result lies in
        ``[0, model["r2_max"]]``.
        """
        r2 = invert_emission(model["fit"], model["q0"], r[0], model["r2_max"])
        return jnp.reshape(r2, (1,))
