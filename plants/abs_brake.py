"""Braking car with the Burckhardt tire (thesis eqs. 12.1 and 3.27, Table 3.1; ch. 12).

One wheel of a car with four alike wheels, each carrying ``Fz = m g / 4``::

    omega' = (r Fz mu(lambda, v) - Bw omega - Tb) / J                         (12.1a)
    v'     = (-4 Fz mu(lambda, v) - Bv v) / m                                  (12.1b)
    Tb'    = (-Tb + Kb Pb) / tau                                               (12.1c)
    mu     = e^{-B4 v} [B1 (1 - e^{-B2 lambda}) - B3 lambda]                   (3.27)
    lambda = (v - r omega) / v,   1/v ~ v / (a^2 + v^2),  a = 1e-3 m/s         (ch. 12.3)

The state is ``x = (omega, v, Tb, distance, moving_time)``: the thesis's three states plus
the travelled distance (``distance' = v``) and the time spent moving (``moving_time' = 1``),
so that the stopping distance and time can be read from the *final* state of a run that
stores nothing else (a sweep).  The input is the brake pressure ``Pb`` (arbitrary units, the
thesis's ``Kb = 0.1`` turns it into N m).

Three things (12.1) leaves open, as implemented:

* **The brake cannot turn the wheel backwards.**  (12.1a) with ``-Tb`` drives ``omega`` below
  zero whenever ``Tb > r Fz mu``.  A brake is a friction clamp: when the wheel stands
  (``omega <= 0``) and the net torque would turn it backwards, the wheel sticks,
  ``omega' = 0``.  A fixed integration step may overshoot zero by ``h |net| / J``; the slip
  and the bearing friction use ``max(omega, 0)``, so that overshoot is a locked wheel
  (``lambda = 1``), not a backwards one.
* **Negative slip** (the wheel faster than the road, possible after a release) uses the odd
  extension ``mu(-lambda) = -mu(lambda)``; (3.27) itself is a braking curve (``lambda >= 0``).
* **The stop.**  Below ``v_stop`` (default 0.5 m/s) every derivative is zero: the state
  freezes where the car reached ``v_stop``, inside the integration step that crossed it, not
  at the next controller cycle.  :func:`stop_from_state` adds the remaining
  ``v_stop^2 / (2 a)`` and ``v_stop / a`` at the deceleration ``a`` of the frozen state
  (below 0.5 m/s that is less than 3 cm on dry asphalt).  A threshold is needed: with the
  smooth ``1/v`` the slip, hence the friction, vanishes for ``v << a``, so ``v = 0`` is
  approached but never reached.

The friction's speed factor ``e^{-B4 v}`` is (3.27) as printed; ``speed_factor`` scales
``B4`` (1 as printed, 0 removes the speed dependence: used to check closed forms).
``speed_on_slip = 1`` switches to ``e^{-B4 lambda v}``, a variant in which the speed factor
acts on the sliding speed ``lambda v = v - r omega`` (a what-if, not the thesis's model; a
number, so it can be swept).

**Roads** (Table 3.1) are data: :data:`ROADS`, indexed by the number ``params["road"]``
(0 dry, 1 wet, 2 snowy; rounded to the nearest row, so a sweep can take it as an axis).
Burckhardt's table [72] reportedly has further rows (cobblestone, ice); they are not included
because no source for their values could be checked here.  A **schedule**
(``params["schedule"]``, used when ``on = 1``) replaces the road by ``r1 .. r4`` from the
break points ``t1 <= .. <= t4``, in seconds of time or, with ``by_distance = 1``, in metres
travelled: Ex1 of ch. 12.3 is dry 0-5 s, wet 5-7 s, snowy 7-9 s, wet 9-11 s, dry from 11 s.

The observed response is the wheel's angular jerk ``omega''`` (the quantity the ch. 12 rule
prescribes), by forward-mode differentiation of (12.1a) along the flow under the held input.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import ClassVar

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from rfpt_jax.plant import AbstractPlant, Params

#: Table 3.1 (Burckhardt via the thesis): B1, B2, B3 [-], B4 [s/m]
ROADS: dict[str, tuple[float, float, float, float]] = {
    "dry": (1.2801, 23.99, 0.52, 0.02),
    "wet": (0.857, 33.822, 0.347, 0.04),
    "snowy": (0.1946, 94.129, 0.0646, 0.04),
}
ROAD_NAMES: tuple[str, ...] = tuple(ROADS)
ROAD_INDEX: dict[str, int] = {name: i for i, name in enumerate(ROAD_NAMES)}
_TABLE = tuple(ROADS.values())
N_BREAKS = 4

#: ch. 12.3: the true vehicle (the thesis's J = 500 kg m^2 as printed; see docs/ch12-abs.md)
TRUE_PARAMS: dict[str, object] = {
    "m": 1600.0,  # kg
    "r": 0.25,  # m
    "J": 500.0,  # kg m^2 (sic); a real wheel is ~1 kg m^2
    "Bv": 0.5,  # N s/m
    "Bw": 0.05,  # N m s/rad
    "tau": 0.001,  # s
    "Kb": 0.1,  # N m per pressure unit
    "g": 9.81,  # m/s^2
    "a": 1e-3,  # m/s, smoothing of 1/v
    "v_stop": 0.5,  # m/s, the state freezes below this speed
    "speed_on_slip": 0.0,  # 0: e^{-B4 v} as (3.27); 1: e^{-B4 lambda v}
    "speed_factor": 1.0,  # multiplies B4 (0: no speed dependence, for checks and what-ifs)
    "road": 0.0,  # row of ROADS (0 dry, 1 wet, 2 snowy)
    "schedule": {
        "on": 0.0,
        "by_distance": 0.0,
        "t1": 5.0,
        "t2": 7.0,
        "t3": 9.0,
        "t4": 11.0,
        "r1": 1.0,
        "r2": 2.0,
        "r3": 1.0,
        "r4": 0.0,
    },
}
#: ch. 12.3: what the controller assumes (J, r, Kb are "precisely known")
MODEL_PARAMS: dict[str, float] = {
    "m": 2000.0,
    "r": 0.25,
    "J": 500.0,
    "Bv": 1.0,
    "Bw": 0.1,
    "tau": 0.0015,
    "Kb": 0.1,
    "g": 10.0,
}


def road_table() -> Float[Array, "3 4"]:
    return jnp.asarray(_TABLE, dtype=float)


def road_coefficients(index: ArrayLike) -> Float[Array, " 4"]:
    """``(B1, B2, B3, B4)`` of Table 3.1 row ``index`` (rounded, clipped to the table)."""
    i = jnp.clip(jnp.round(jnp.asarray(index, dtype=float)), 0, len(_TABLE) - 1)
    return road_table()[i.astype(int)]


def road_index(t: ArrayLike, distance: ArrayLike, params: Params) -> Array:
    """The road under the car at time ``t`` / after ``distance`` metres (Ex1 schedule)."""
    sch = params["schedule"]
    where = jnp.where(sch["by_distance"] > 0.5, distance, t)
    breaks = jnp.stack([sch[f"t{k}"] for k in range(1, N_BREAKS + 1)])
    roads = jnp.stack([params["road"]] + [sch[f"r{k}"] for k in range(1, N_BREAKS + 1)])
    seg = jnp.sum((where >= breaks).astype(int))
    return jnp.where(sch["on"] > 0.5, roads[seg], params["road"])


def burckhardt(
    lam: ArrayLike, v: ArrayLike, B: Float[Array, " 4"], speed_on_slip: ArrayLike = 0.0
) -> Array:
    """Friction coefficient (3.27), odd in the slip.

    ``mu = sign(lam) e^{-B4 v s} [B1 (1 - e^{-B2 |lam|}) - B3 |lam|]`` with ``s = 1`` as printed
    (``speed_on_slip = 0``) or ``s = |lam|`` (``speed_on_slip = 1``).
    """
    B1, B2, B3, B4 = B[0], B[1], B[2], B[3]
    lam = jnp.asarray(lam, dtype=float)
    al = jnp.abs(lam)
    core = B1 * (1.0 - jnp.exp(-B2 * al)) - B3 * al
    speed = 1.0 - speed_on_slip + speed_on_slip * al
    return jnp.sign(lam) * jnp.exp(-B4 * v * speed) * core


def peak(B: Float[Array, " 4"], v: ArrayLike = 0.0, speed_on_slip: ArrayLike = 0.0):
    """``(lambda*, mu*)``: the slip of the largest friction at speed ``v`` and that friction.

    For (3.27) as printed ``lambda* = ln(B1 B2 / B3) / B2`` whatever the speed (``e^{-B4 v}`` only
    scales the curve); with ``speed_on_slip`` it moves with ``v`` and is refined by Newton's
    method on ``d mu / d lambda = 0`` from that value.
    """
    B1, B2, B3 = B[0], B[1], B[2]
    lam0 = jnp.log(B1 * B2 / B3) / B2
    dmu = jax.grad(lambda lam: burckhardt(lam, v, B, speed_on_slip))
    d2mu = jax.grad(dmu)

    def newton(_, lam):
        return jnp.clip(lam - dmu(lam) / d2mu(lam), 1e-4, 1.0)

    lam = jax.lax.fori_loop(0, 8, newton, lam0)
    return lam, burckhardt(lam, v, B, speed_on_slip)


def slip(omega: ArrayLike, v: ArrayLike, r: ArrayLike, a: ArrayLike) -> Array:
    """``lambda = (v - r omega) / v`` with ``1/v ~ v / (a^2 + v^2)`` (ch. 12.3); a stopped
    (or backwards-overshot) wheel counts as ``omega = 0``."""
    return (v - r * jnp.maximum(omega, 0.0)) * v / (a * a + v * v)


def normal_force(p: Params) -> Array:
    return p["m"] * p["g"] / 4.0


class AbsBrake(AbstractPlant):
    """(12.1) with (3.27), a sticking brake, a road schedule and the frozen stop."""

    state_names: ClassVar[tuple[str, ...]] = ("omega", "v", "Tb", "distance", "moving_time")
    input_names: ClassVar[tuple[str, ...]] = ("Pb",)

    def road(self, t: ArrayLike, x: Array, params: Params) -> Float[Array, " 4"]:
        B = road_coefficients(road_index(t, x[3], params))
        return B.at[3].multiply(params["speed_factor"])

    def friction(self, t: ArrayLike, x: Array, params: Params) -> tuple[Array, Array]:
        """``(lambda, mu)`` at state ``x``."""
        p = params
        lam = slip(x[0], x[1], p["r"], p["a"])
        return lam, burckhardt(lam, x[1], self.road(t, x, p), p["speed_on_slip"])

    def free_derivatives(self, t: ArrayLike, x: Array, u: Array, params: Params) -> Array:
        """(12.1) without the stop gate (the deceleration a frozen state would have)."""
        p = params
        omega, v, Tb = x[0], x[1], x[2]
        _, mu = self.friction(t, x, p)
        Fz = normal_force(p)
        w = jnp.maximum(omega, 0.0)
        net = p["r"] * Fz * mu - p["Bw"] * w - Tb
        stuck = (omega <= 0.0) & (net < 0.0)
        d_omega = jnp.where(stuck, 0.0, net / p["J"])
        d_v = (-4.0 * Fz * mu - p["Bv"] * v) / p["m"]
        d_Tb = (-Tb + p["Kb"] * u[0]) / p["tau"]
        return jnp.stack([d_omega, d_v, d_Tb, v, jnp.ones_like(v)])

    def vector_field(self, t: ArrayLike, x: Array, u: Array, params: Params) -> Array:
        f = self.free_derivatives(t, x, u, params)
        return jnp.where(x[1] > params["v_stop"], f, jnp.zeros_like(f))

    def acceleration(self, t: ArrayLike, x: Array, params: Params) -> Array:
        """``v'`` (12.1b): what the accelerometer of ch. 12.2 reads (0 once stopped)."""
        return self.vector_field(t, x, jnp.zeros(1), params)[1]

    def wheel_acceleration(self, t: ArrayLike, x: Array, params: Params) -> Array:
        """``omega'`` (12.1a); it does not depend on the input."""
        return self.vector_field(t, x, jnp.zeros(1), params)[0]

    def response(self, t: ArrayLike, x: Array, u: Array, params: Params) -> Array:
        """Instantaneous ``omega''`` under the held pressure ``u``, shape ``(1,)``."""
        f = self.vector_field(t, x, u, params)
        _, jerk = jax.jvp(lambda y: self.vector_field(t, y, u, params)[0], (x,), (f,))
        return jnp.reshape(jerk, (1,))

    def inverse(self, t: ArrayLike, x: Array, r: Array, model: Params) -> Array:
        """Pressure for wheel jerk ``r`` from (12.4)-(12.5) with the model, the state's torque
        and no friction term (``theta' = 0``); the ch. 12 controllers add ``r theta'_est`` and
        use their own torque estimate (:mod:`rfpt_jax.experiments.ch12_abs.rule`)."""
        m = model
        w_dot = jnp.asarray(0.0)
        Tb_dot = -m["J"] * r[0] - m["Bw"] * w_dot
        return jnp.reshape(jnp.maximum(0.0, (m["tau"] * Tb_dot + x[2]) / m["Kb"]), (1,))


def free_rolling_state(v0: ArrayLike, params: Params) -> Float[Array, " 5"]:
    """Free rolling at ``v0`` (``v = r omega``, ``lambda = 0``), no brake torque, at the start."""
    v0 = jnp.asarray(v0, dtype=float)
    z = jnp.zeros_like(v0)
    return jnp.stack([v0 / params["r"], v0, z, z, z])


def stop_from_state(plant: AbsBrake, x: Array, params: Params, t0: ArrayLike = 0.0):
    """Stopping distance and time from a state frozen at ``v <= v_stop``.

    The remaining ``v^2 / (2 a)`` and ``v / a`` are added at the deceleration ``a`` (12.1b) the
    frozen state would have, on the road under it at ``t0 + moving_time``; ``stopped`` is false
    when the car is still moving (the values are then those at the end of the run, no tail).
    """
    v = x[1]
    stopped = v <= params["v_stop"]
    t = t0 + x[4]
    decel = -plant.free_derivatives(t, x, jnp.zeros(1), params)[1]
    decel = jnp.maximum(decel, 1e-9)
    tail_d = jnp.where(stopped, v * v / (2.0 * decel), 0.0)
    tail_t = jnp.where(stopped, v / decel, 0.0)
    return {
        "stopped": stopped,
        "stop_distance_m": x[3] + tail_d,
        "stop_time_s": t + tail_t,
    }


def road_name(index: float) -> str:
    return ROAD_NAMES[int(min(max(round(index), 0), len(ROAD_NAMES) - 1))]


def mu_peak_closed_form(name: str) -> tuple[float, float]:
    """``(lambda*, mu*)`` of the bracket of (3.27) (``v -> 0``), in plain floats."""
    B1, B2, B3, _ = ROADS[name]
    lam = math.log(B1 * B2 / B3) / B2
    return lam, B1 * (1.0 - math.exp(-B2 * lam)) - B3 * lam


def params_copy(params: Mapping[str, object]) -> dict[str, object]:
    """A nested copy (schedules are nested dicts)."""
    return {k: params_copy(v) if isinstance(v, Mapping) else v for k, v in params.items()}
