"""Braking car (12.1) with the Burckhardt tire (3.27): Table 3.1 curves, the road schedule,
free rolling, locked wheels, the frozen stop against closed forms, and scipy.

One open-loop closed loop (a constant pressure ``params["brake"]["P_full"]``, 2 s at 1 ms) is
compiled once and reused for every physical check.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from rfpt_jax.controllers import ControlInfo, Controller
from rfpt_jax.experiments import ch12_abs as ch
from rfpt_jax.experiments.ch12_abs import rule as br
from rfpt_jax.loop import FixedStep, simulate
from rfpt_jax.plants import abs_brake as ab

P0 = jax.tree.map(lambda v: jnp.asarray(v, dtype=float), ch.PARAMS)
G = 9.81


def _with(p, **kw):
    """``_with(p, plant__J=1.0)``: a copy with ``p["plant"]["J"] = 1.0``."""
    out = dict(p)
    for key, v in kw.items():
        group, name = key.split("__")
        out[group] = {**out[group], name: jnp.asarray(v, dtype=float)}
    return out


def _constant_pressure() -> Controller:
    def update(state, meas, params, dt):
        z = jnp.zeros(1)
        return ControlInfo(u=jnp.reshape(params["brake"]["P_full"], (1,)), r_d=z, r=z), state

    return Controller(lambda params, meas: jnp.asarray(0.0), update)


_CONST = _constant_pressure()


@jax.jit
def _open_loop(p, x0):
    return simulate(
        br.PLANT,
        _CONST,
        p,
        x0,
        dt_cycle=1e-3,
        n_cycles=2000,
        error_fn=lambda t, x, q: jnp.zeros(1),
        integrator=FixedStep(substeps=4),
        save_every=10,
    )


def _mu_np(lam, B1, B2, B3, B4=0.0, v=0.0):
    return math.exp(-B4 * v) * (B1 * (1.0 - math.exp(-B2 * lam)) - B3 * lam)


# ------------------------------------------------------------------------------ Table 3.1


@pytest.mark.parametrize(
    ("road", "slip", "mu"),
    [("dry", 0.1700, 1.1700), ("wet", 0.1308, 0.8013), ("snowy", 0.0600, 0.1900)],
)
def test_peak_of_each_road(road, slip, mu):
    B = ab.road_coefficients(ab.ROAD_INDEX[road])
    lam, m = (float(x) for x in ab.peak(B, 0.0))
    assert lam == pytest.approx(slip, abs=5e-5)
    assert m == pytest.approx(mu, abs=5e-5)
    B1, B2, B3, _ = ab.ROADS[road]
    assert lam == pytest.approx(math.log(B1 * B2 / B3) / B2, rel=1e-12)
    # a maximum: both neighbours are lower
    for d in (-1e-3, 1e-3):
        assert _mu_np(lam + d, B1, B2, B3) < m


def test_mu_at_slips_and_speed_factor():
    B = ab.road_coefficients(ab.ROAD_INDEX["dry"])
    for lam, want in ((0.05, 0.86835), (0.1, 1.11186), (0.5, 1.02009), (1.0, 0.76010)):
        assert float(ab.burckhardt(lam, 0.0, B)) == pytest.approx(want, abs=5e-5)
        assert float(ab.burckhardt(lam, 0.0, B)) == pytest.approx(
            _mu_np(lam, *ab.ROADS["dry"][:3]), rel=1e-12
        )
    # e^{-B4 v} as printed: at 52 m/s on dry asphalt the peak is 1.170 e^{-1.04} = 0.4135
    lam52, mu52 = (float(x) for x in ab.peak(B, 52.0))
    assert lam52 == pytest.approx(0.1700, abs=5e-5)
    assert mu52 == pytest.approx(1.17002 * math.exp(-1.04), rel=1e-5)
    # odd extension for negative slip
    assert float(ab.burckhardt(-0.1, 10.0, B)) == pytest.approx(
        -float(ab.burckhardt(0.1, 10.0, B)), rel=1e-14
    )
    # e^{-B4 lambda v}: the peak moves to lower slip at speed (Newton on dmu/dlambda = 0)
    lam_s, mu_s = ab.peak(B, 52.0, 1.0)
    dmu = jax.grad(lambda x: ab.burckhardt(x, 52.0, B, 1.0))(lam_s)
    assert abs(float(dmu)) < 1e-9
    assert float(lam_s) == pytest.approx(0.12034, abs=5e-5)
    assert float(mu_s) == pytest.approx(1.01133, abs=5e-5)


def test_slip_smoothing_and_road_schedule():
    # 1/v ~ v/(a^2 + v^2): a locked wheel at v = a has lambda = 1/2, at 1 m/s ~1
    assert float(ab.slip(0.0, 1e-3, 0.25, 1e-3)) == pytest.approx(0.5, rel=1e-12)
    assert float(ab.slip(0.0, 1.0, 0.25, 1e-3)) == pytest.approx(1.0, abs=2e-6)
    assert float(ab.slip(-3.0, 10.0, 0.25, 1e-3)) == pytest.approx(1.0, abs=1e-7)  # stuck
    on = _with(P0, plant__road=0.0)["plant"]
    on = {**on, "schedule": {**on["schedule"], "on": jnp.asarray(1.0)}}
    times = (0.0, 4.99, 5.0, 6.99, 7.0, 8.5, 9.0, 10.99, 11.0, 30.0)
    got = [int(ab.road_index(t, 0.0, on)) for t in times]
    assert got == [0, 0, 1, 1, 2, 2, 1, 1, 0, 0]  # dry, wet 5-7, snowy 7-9, wet 9-11, dry
    by_d = {**on, "schedule": {**on["schedule"], "by_distance": jnp.asarray(1.0)}}
    assert int(ab.road_index(100.0, 7.5, by_d)) == 2  # metres now, not seconds
    off = _with(P0, plant__road=2.0)["plant"]
    assert int(ab.road_index(6.0, 0.0, off)) == 2


# ------------------------------------------------------------------------------ physics


def test_zero_pressure_rolls_freely():
    """P = 0: the slip stays below 1e-3 and the car decelerates at the free-rolling rate
    ``(r Bv v/4 + Bw v/r) / (J/r + r m/4)`` of (12.1) with ``omega' = v'/r``."""
    p = _with(P0, plant__J=1.0, brake__P_full=0.0)
    res = _open_loop(p, ab.free_rolling_state(52.0, p["plant"]))
    tr = res.trajectory
    fr = br.friction_along(tr.t, tr.states, p)
    assert 0.0 <= float(fr["slip"].min()) and float(fr["slip"].max()) < 1e-3
    k = 100  # t = 1 s
    v = float(tr.states[k, 1])
    want = -(0.25 * 0.5 * v / 4 + 0.05 * v / 0.25) / (1.0 / 0.25 + 0.25 * 1600 / 4)
    assert float(br.PLANT.acceleration(tr.t[k], tr.states[k], p["plant"])) == pytest.approx(
        want, rel=2e-3
    )
    assert float(tr.states[k, 3]) == pytest.approx(52.0 - 0.5 * 0.1153, rel=1e-4)  # distance
    # the thesis's J = 500: the wheel is a flywheel that pushes the car (slip below zero)
    p5 = _with(P0, brake__P_full=0.0)
    tr5 = _open_loop(p5, ab.free_rolling_state(52.0, p5["plant"])).trajectory
    s5 = br.friction_along(tr5.t, tr5.states, p5)["slip"]
    assert -2e-4 < float(s5.min()) < -5e-5 and float(s5.max()) == 0.0


def test_locked_wheel_decelerates_at_sliding_friction():
    p = _with(P0, plant__J=1.0, brake__P_full=4e4)  # Tb -> 4000 N m, a car's full brake
    tr = _open_loop(p, ab.free_rolling_state(30.0, p["plant"])).trajectory
    t, x = np.asarray(tr.t), np.asarray(tr.states)
    k = slice(20, 180)  # 0.2 s .. 1.8 s
    assert np.all(x[k, 0] <= 0.0)  # locked: the brake sticks ...
    # ... and overshoots zero by at most one substep, h (Tb - r Fz mu) / J
    assert np.all(x[k, 0] > -2.5e-4 * 4000.0)
    dv = (x[k.start + 1 : k.stop + 1, 1] - x[k.start - 1 : k.stop - 1, 1]) / (t[2] - t[0])
    v = x[k, 1]
    slide = 1.2801 * (1 - math.exp(-23.99)) - 0.52
    want = -(G * slide * np.exp(-0.02 * v) + 0.5 * v / 1600.0)
    np.testing.assert_allclose(dv, want, rtol=1e-6)


def test_stop_under_constant_deceleration_matches_closed_form():
    """Locked from the start, no drag, no speed factor: ``d = v0^2/(2 g mu(1))`` and
    ``t = v0/(g mu(1))``; the stop falls inside a cycle and is found there."""
    p = _with(P0, plant__J=1.0, plant__speed_factor=0.0, plant__Bv=0.0)
    v0 = 14.0
    res = _open_loop(p, jnp.array([0.0, v0, 1e6, 0.0, 0.0]))
    stop = br.stop_of_run(res.final_state, p)
    mu_l = 1.2801 * (1 - math.exp(-23.99)) - 0.52
    assert bool(stop["stopped"])
    assert float(stop["stop_distance_m"]) == pytest.approx(v0**2 / (2 * G * mu_l), rel=1e-7)
    assert abs(float(stop["stop_time_s"]) - v0 / (G * mu_l)) < 1e-6  # dt = 1e-3
    assert float(res.final_state[1]) <= 0.5  # frozen at v_stop
    # the limit of the same road is the closed form with the peak friction 1.170
    lim = br.limit_stop(p, v0)
    assert float(lim["stop_distance_m"]) == pytest.approx(
        br.closed_form_limit(v0, 1.170019928847359, G), rel=1e-6
    )


def test_vector_field_matches_scipy():
    """(12.1) under a held pressure, against solve_ivp written from the thesis's equations."""
    p = _with(P0, plant__J=1.0, brake__P_full=3000.0)  # Tb -> 300 N m: braking, not locking
    x0 = ab.free_rolling_state(40.0, p["plant"])
    res = _open_loop(p, x0)
    B1, B2, B3, B4 = ab.ROADS["dry"]
    m, r, J, Bv, Bw, tau, Kb, a = 1600.0, 0.25, 1.0, 0.5, 0.05, 1e-3, 0.1, 1e-3
    Fz = m * G / 4

    def f(t, y):
        w, v, Tb = y[:3]
        lam = (v - r * w) * v / (a * a + v * v)
        mu = math.exp(-B4 * v) * (B1 * (1 - math.exp(-B2 * lam)) - B3 * lam)
        return [(r * Fz * mu - Bw * w - Tb) / J, (-4 * Fz * mu - Bv * v) / m,
                (-Tb + Kb * 3000.0) / tau, v, 1.0]  # fmt: skip

    sol = solve_ivp(f, (0.0, 2.0), np.asarray(x0), method="LSODA", rtol=1e-11, atol=1e-11)
    np.testing.assert_allclose(np.asarray(res.final_state), sol.y[:, -1], rtol=2e-8, atol=1e-8)
    assert 0.01 < float(ab.slip(sol.y[0, -1], sol.y[1, -1], r, a)) < 0.1  # it braked


def test_sticking_brake():
    pl = _with(P0, plant__J=1.0)["plant"]
    stuck = jnp.array([0.0, 20.0, 5000.0, 0.0, 0.0])
    assert float(br.PLANT.vector_field(0.0, stuck, jnp.zeros(1), pl)[0]) == 0.0
    released = jnp.array([0.0, 20.0, 0.0, 0.0, 0.0])  # the road spins a free wheel up
    mu_l = float(ab.burckhardt(1.0, 20.0, ab.road_coefficients(0)))
    assert float(br.PLANT.vector_field(0.0, released, jnp.zeros(1), pl)[0]) == pytest.approx(
        0.25 * 1600 * G / 4 * mu_l,
        rel=1e-8,  # lambda = 1 - (a/v)^2
    )
    frozen = jnp.array([10.0, 0.4, 100.0, 50.0, 3.0])  # below v_stop: nothing moves
    assert not np.any(np.asarray(br.PLANT.vector_field(0.0, frozen, jnp.ones(1), pl)))
