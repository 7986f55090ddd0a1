"""Anti-lock braking (thesis ch. 12): the rule (12.2)-(12.5), its RFPT extension, baselines,
the physical limit and the stopping event.

Controllers (``(init, update)`` pairs for :func:`rfpt_jax.simulate`, input ``Pb``):

* :func:`thesis_rule`: (12.2)-(12.5) from what a car can measure: the wheel speed ``omega``,
  the body speed ``v`` and the accelerometer's ``v'``.  Each cycle ``n``::

      theta_n   = -(m^ v'_n + Bv^ v_n) / 4                                     (12.2)
      omega'_n  = (omega_n - omega_{n-1}) / dt,  theta'_n = (theta_n - theta_{n-1}) / dt
      omega''_d = -Dw_max          while theta'_n > 0 and -v'_n < Dv_max
                = -Lambda omega'_n otherwise                                   (12.3)
      Tb'_est   = -J omega''_d + r theta'_n - Bw^ omega'_n                      (12.4)
      Pb_n      = max(0, (tau^ Tb'_est + Tb_est,n) / Kb)                        (12.5)

  and ``Tb_est`` is the model's torque: (12.1c) with ``tau^`` integrated exactly over the
  cycle under the held ``Pb_n`` (or by one Euler step, ``abs.torque_euler = 1``).  On the first
  cycle there are no differences yet (both derivatives are 0).

  **Start-up application** (``abs.apply_on_start = 1``, the default): the rule starts in its
  'brake more' branch and stays there until ``theta'_est > 0`` is first seen ("at the beginning
  big negative omega' is needed until achieving the maximum of the friction", ch. 3.8).  The
  rule as printed (``apply_on_start = 0``) cannot start braking from free rolling with the
  thesis's ``J = 500 kg m^2``: the wheel is then a flywheel that pushes the car (slip slightly
  negative), ``theta'_est < 0``, and (12.3) selects 'hold' with ``Pb = 0`` until the slip has
  drifted positive (4.3 s).
* :func:`rfpt_rule`: the same rule with the desired jerk deformed by RFPT G2 (4.8) before the
  approximate inverse (12.4)-(12.5), ``r_n = G2(r_{n-1}, omega''_d, omega''_obs)``, where the
  realized jerk is the second backward difference of the measured wheel speed (see the module
  docs in ``docs/ch12-abs.md`` for why and what it changes).
* :func:`locked_wheel`: full pressure from the first cycle (``params["brake"]["P_full"]``).
* :func:`ideal_slip`: an oracle that knows the true road, friction curve and vehicle and holds
  the slip at the peak of the current road's curve: the physical limit made into a controller.

:func:`limit_stop` integrates the point-mass bound ``v' = -(4 Fz mu*(road, v) + Bv v) / m``,
the deceleration no controller can exceed, along the case's road schedule: the shortest
stopping distance there is.  Without the ``e^{-B4 v}`` factor and drag it is the closed form
``v0^2 / (2 mu* g)``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array

from rfpt_jax.controllers import ControlInfo, Controller, Measurement
from rfpt_jax.plants.abs_brake import (
    AbsBrake,
    burckhardt,
    normal_force,
    peak,
    road_coefficients,
    road_index,
    stop_from_state,
)
from rfpt_jax.rfpt import RFPTState, Transform, g2

PLANT = AbsBrake()


class RuleState(NamedTuple):
    """Previous measurements of the rule and its model torque ``Tb_est``."""

    omega: Array
    theta: Array
    omega_dot: Array
    Tb_est: Array
    cycles: Array  # cycles seen so far (the differences need 1 and 2 previous samples)
    applying: Array  # the start-up brake application is still on (see ``apply_on_start``)
    free: Array  # consecutive cycles with the wheel turning and the pressure not clipped at 0
    rfpt: RFPTState


class RuleSignals(NamedTuple):
    """What the rule computes from one measurement (for the controller and the figures)."""

    accel: Array  # v' from the accelerometer
    theta: Array
    omega_dot: Array
    theta_dot: Array
    omega_ddot_obs: Array  # second backward difference of omega
    brake_more: Array
    jerk_desired: Array


def estimated_theta(accel: Array, v: Array, model: Mapping[str, Any]) -> Array:
    """(12.2): ``theta^Est = -(m^ v' + Bv^ v) / 4``."""
    return -(model["m"] * accel + model["Bv"] * v) / 4.0


def rule_signals(state: RuleState, meas: Measurement, params, dt) -> RuleSignals:
    """Numerical derivatives and the two-branch desired jerk (12.3)."""
    model, rule = params["model"], params["abs"]
    omega, v = meas.x[0], meas.x[1]
    accel = PLANT.acceleration(meas.t, meas.x, params["plant"])
    theta = estimated_theta(accel, v, model)
    one = state.cycles >= 1
    two = state.cycles >= 2
    omega_dot = jnp.where(one, (omega - state.omega) / dt, 0.0)
    theta_dot = jnp.where(one, (theta - state.theta) / dt, 0.0)
    omega_ddot = jnp.where(two, (omega_dot - state.omega_dot) / dt, 0.0)
    below_max = -accel < rule["Dv_max"]
    brake_more = ((theta_dot > 0.0) | state.applying) & below_max
    jerk_d = jnp.where(brake_more, -rule["Dw_max"], -params["kinematic"]["Lambda"] * omega_dot)
    return RuleSignals(accel, theta, omega_dot, theta_dot, omega_ddot, brake_more, jerk_d)


def rule_pressure(jerk: Array, sig: RuleSignals, Tb_est: Array, model, dt, euler_torque=0.0):
    """(12.4)-(12.5) and the model torque at the end of the cycle: (12.1c) with ``tau^``
    integrated exactly under the held pressure, or (``euler_torque = 1``) by one Euler step,
    which makes ``Tb_est`` advance by exactly ``dt Tb'_est`` while the pressure is not
    clipped."""
    Tb_dot = -model["J"] * jerk + model["r"] * sig.theta_dot - model["Bw"] * sig.omega_dot
    P = jnp.maximum(0.0, (model["tau"] * Tb_dot + Tb_est) / model["Kb"])
    decay = jnp.exp(-dt / model["tau"])
    exact = model["Kb"] * P + (Tb_est - model["Kb"] * P) * decay
    euler = Tb_est + dt * (model["Kb"] * P - Tb_est) / model["tau"]
    return P, jnp.where(euler_torque > 0.5, euler, exact)


def _rule_init(params, meas: Measurement) -> RuleState:
    z = jnp.asarray(0.0)
    applying = jnp.asarray(params["abs"]["apply_on_start"] > 0.5)
    return RuleState(
        z, z, z, z, jnp.asarray(0), applying, jnp.asarray(0), RFPTState(z, jnp.asarray(False))
    )


def _advance(state: RuleState, meas: Measurement, sig: RuleSignals, P, Tb_next, g_state):
    free = (P > 0.0) & (meas.x[0] > 0.0)
    return RuleState(
        omega=meas.x[0],
        theta=sig.theta,
        omega_dot=sig.omega_dot,
        Tb_est=Tb_next,
        cycles=state.cycles + 1,
        applying=state.applying & ~(sig.theta_dot > 0.0),
        free=jnp.where(free, state.free + 1, 0),
        rfpt=g_state,
    )


def thesis_rule() -> Controller:
    """The ch. 12 rule (12.2)-(12.5); ``r_d = r = omega''_d``."""

    def update(state: RuleState, meas: Measurement, params, dt):
        sig = rule_signals(state, meas, params, dt)
        P, Tb_next = rule_pressure(
            sig.jerk_desired, sig, state.Tb_est, params["model"], dt, params["abs"]["torque_euler"]
        )
        r = jnp.reshape(sig.jerk_desired, (1,))
        info = ControlInfo(u=jnp.reshape(P, (1,)), r_d=r, r=r)
        return info, _advance(state, meas, sig, P, Tb_next, state.rfpt)

    return Controller(_rule_init, update)


def rfpt_rule(transform: Transform | None = None, key: str = "G2") -> Controller:
    """The rule with G2 (4.8) on the desired jerk: ``r_n = G2(r_{n-1}, omega''_d, omega''_obs)``.

    ``omega''_obs`` is the second backward difference of the measured wheel speed, the jerk
    realized over the last two cycles.  The iteration starts once two differences exist;
    before that (and on the first cycles) the rule's own ``omega''_d`` is used.
    """
    transform = g2() if transform is None else transform

    def update(state: RuleState, meas: Measurement, params, dt):
        sig = rule_signals(state, meas, params, dt)
        g = params["rfpt"][key]
        # the realized jerk answers the deformed one only while the wheel turns and the
        # pressure is not clipped (else f' = 0, G' = 1: the iteration winds up)
        ready = (state.cycles >= 2) & (state.free >= 2)
        g_prev = RFPTState(state.rfpt.prev, state.rfpt.started & ready)
        r, g_state = transform.update(g_prev, sig.jerk_desired, sig.omega_ddot_obs, g)
        r = jnp.where(ready, r, sig.jerk_desired)
        P, Tb_next = rule_pressure(
            r, sig, state.Tb_est, params["model"], dt, params["abs"]["torque_euler"]
        )
        gap = transform.gap(r, g)
        info = ControlInfo(
            u=jnp.reshape(P, (1,)),
            r_d=jnp.reshape(sig.jerk_desired, (1,)),
            r=jnp.reshape(r, (1,)),
            gap=gap,
        )
        g_state = RFPTState(r, ready)
        return info, _advance(state, meas, sig, P, Tb_next, g_state)

    return Controller(_rule_init, update, key)


def locked_wheel() -> Controller:
    """Full pressure ``params["brake"]["P_full"]`` from the first cycle on."""

    def init(params, meas):
        return jnp.asarray(0.0)

    def update(state, meas, params, dt):
        P = jnp.reshape(params["brake"]["P_full"], (1,))
        z = jnp.zeros(1)
        return ControlInfo(u=P, r_d=z, r=z), state

    return Controller(init, update)


def ideal_slip() -> Controller:
    """Oracle slip controller: holds ``lambda`` at the peak ``lambda*`` of the true road.

    Knowing the true plant, it asks for the wheel acceleration that follows the target
    ``omega* = v (1 - lambda*) / r``, ``omega'_d = v' (1 - lambda*) / r + k (omega* - omega)``
    (``k = params["ideal"]["gain"]``), takes the torque that gives it from (12.1a) and the
    pressure that brings the true actuator (12.1c) to that torque by the end of the cycle.
    """

    def init(params, meas):
        return jnp.asarray(0.0)

    def update(state, meas, params, dt):
        p = params["plant"]
        x, t = meas.x, meas.t
        B = PLANT.road(t, x, p)
        lam_star, _ = peak(B, x[1], p["speed_on_slip"])
        _, mu = PLANT.friction(t, x, p)
        accel = PLANT.acceleration(t, x, p)
        w_star = x[1] * (1.0 - lam_star) / p["r"]
        w_dot_d = accel * (1.0 - lam_star) / p["r"] + params["ideal"]["gain"] * (w_star - x[0])
        Tb_d = p["r"] * normal_force(p) * mu - p["Bw"] * jnp.maximum(x[0], 0.0) - p["J"] * w_dot_d
        decay = jnp.exp(-dt / p["tau"])
        P = jnp.maximum(0.0, (Tb_d - x[2] * decay) / (p["Kb"] * (1.0 - decay)))
        z = jnp.zeros(1)
        return ControlInfo(u=jnp.reshape(P, (1,)), r_d=z, r=z), state

    return Controller(init, update)


# ------------------------------------------------------------------------------ the limit


def _road(t, s, p):
    return road_coefficients(road_index(t, s, p)).at[3].multiply(p["speed_factor"])


def limit_stop(
    params: Mapping[str, Any], v0: Array, *, dt: float = 1e-3, n_steps: int = 400_000
) -> dict[str, Array]:
    """Shortest stop under the case's road schedule: ``v' = -(4 Fz mu*(road, v) + Bv v) / m``.

    Classical RK4 with step ``dt`` in time, frozen below ``v_stop`` (the tail at the frozen
    deceleration is added, as for a simulated run).  Deceleration at the largest friction at
    every instant gives the pointwise smallest ``v(t)`` (and ``v(x)``), hence the shortest
    distance, for a schedule in time or in distance alike.
    """
    p = params["plant"]
    Fz = normal_force(p)

    def f(t, y):
        v, s = y[0], y[1]
        B = _road(t, s, p)
        _, mu = peak(B, v, p["speed_on_slip"])
        dv = -(4.0 * Fz * mu + p["Bv"] * v) / p["m"]
        d = jnp.stack([dv, v, jnp.ones_like(v)])
        return jnp.where(v > p["v_stop"], d, jnp.zeros_like(d))

    h = jnp.asarray(dt, dtype=float)

    def step(k, y):
        t = jnp.asarray(k, dtype=float) * h
        k1 = f(t, y)
        k2 = f(t + h / 2, y + h / 2 * k1)
        k3 = f(t + h / 2, y + h / 2 * k2)
        k4 = f(t + h, y + h * k3)
        return y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

    def cond(carry):
        k, y = carry
        return (k < n_steps) & (y[0] > p["v_stop"])

    def body(carry):
        k, y = carry
        return k + 1, step(k, y)

    y0 = jnp.stack([jnp.asarray(v0, dtype=float), jnp.asarray(0.0), jnp.asarray(0.0)])
    _, y = jax.lax.while_loop(cond, body, (jnp.asarray(0), y0))
    v, s, t = y[0], y[1], y[2]
    B = _road(t, s, p)
    _, mu = peak(B, v, p["speed_on_slip"])
    decel = jnp.maximum((4.0 * Fz * mu + p["Bv"] * v) / p["m"], 1e-9)
    stopped = v <= p["v_stop"]
    return {
        "stopped": stopped,
        "stop_distance_m": s + jnp.where(stopped, v * v / (2.0 * decel), 0.0),
        "stop_time_s": t + jnp.where(stopped, v / decel, 0.0),
    }


def closed_form_limit(v0: float, mu_peak: float, g: float) -> float:
    """``v0^2 / (2 mu_peak g)``: constant friction ``mu_peak``, no drag, no speed factor."""
    return v0 * v0 / (2.0 * mu_peak * g)


def stop_of_run(final_state: Array, params: Mapping[str, Any], t0: float = 0.0) -> dict[str, Array]:
    """Stopping distance/time of a run started at ``t0`` from its final state (see
    :func:`rfpt_jax.plants.abs_brake.stop_from_state`)."""
    return stop_from_state(PLANT, final_state, params["plant"], t0)


def friction_along(t: Array, states: Array, params: Mapping[str, Any]) -> dict[str, Array]:
    """Slip, friction, the road's peak friction at that speed and the road index per sample."""
    p = params["plant"]

    def one(tt, x):
        lam, mu = PLANT.friction(tt, x, p)
        B = PLANT.road(tt, x, p)
        lam_star, mu_star = peak(B, x[1], p["speed_on_slip"])
        return lam, mu, lam_star, mu_star, road_index(tt, x[3], p)

    lam, mu, lam_star, mu_star, road = jax.vmap(one)(t, states)
    return {"slip": lam, "mu": mu, "slip_peak": lam_star, "mu_peak": mu_star, "road": road}


def burckhardt_curve(index: int, lam: Array, v: float = 0.0) -> Array:
    """``mu(lambda)`` of Table 3.1 row ``index`` at speed ``v`` (for figures and tests)."""
    return burckhardt(lam, v, road_coefficients(index))
