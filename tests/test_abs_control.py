"""The ch. 12 rule (12.2)-(12.5) cycle by cycle, and its RFPT extension's effect on the realized
wheel jerk (one compiled 1 s loop per controller)."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rfpt_jax.controllers import Measurement
from rfpt_jax.experiments import ch12_abs as ch
from rfpt_jax.experiments.ch12_abs import rule as br
from rfpt_jax.loop import FixedStep, simulate
from rfpt_jax.plants import abs_brake as ab
from rfpt_jax.rfpt import RFPTState

P0 = jax.tree.map(lambda v: jnp.asarray(v, dtype=float), ch.PARAMS)
DT = 1e-3


def _meas(t, x):
    return Measurement(jnp.asarray(t), x, jnp.zeros(1), jnp.asarray(t > 0))


def _state(**kw):
    z = jnp.asarray(0.0)
    base = dict(
        omega=z, theta=z, omega_dot=z, Tb_est=z, cycles=jnp.asarray(5), applying=jnp.asarray(False),
        free=jnp.asarray(5), rfpt=RFPTState(z, jnp.asarray(False)),
    )  # fmt: skip
    base.update({k: jnp.asarray(v) for k, v in kw.items()})
    return br.RuleState(**base)


def test_first_cycles_by_hand():
    """Cycle 0 has no differences (omega' = theta' = 0) and starts the brake application,
    ``omega''_d = -Dw_max``: Pb_0 = tau^ J Dw_max / Kb.  Cycle 1: Pb = (tau^ (J Dw_max +
    r theta' - Bw^ omega') + Tb_est)/Kb (12.4)-(12.5) with the model torque of cycle 0."""
    ctl = br.thesis_rule()
    p = P0
    x0 = ab.free_rolling_state(52.0, p["plant"])
    s = ctl.init(p, _meas(0.0, x0))
    info0, s = ctl.update(s, _meas(0.0, x0), p, DT)
    assert float(info0.r_d[0]) == -100.0
    assert float(info0.u[0]) == pytest.approx(0.0015 * 500.0 * 100.0 / 0.1, rel=1e-12)  # 750
    tb0 = 0.1 * 750.0 * (1 - math.exp(-DT / 0.0015))  # (12.1c) with tau^, exact over dt
    assert float(s.Tb_est) == pytest.approx(tb0, rel=1e-12)
    x1 = x0.at[0].add(-2e-5).at[1].add(-1.6e-5)  # a cycle later
    info1, s1 = ctl.update(s, _meas(DT, x1), p, DT)
    acc0 = float(br.PLANT.acceleration(0.0, x0, p["plant"]))
    acc1 = float(br.PLANT.acceleration(DT, x1, p["plant"]))
    th0 = -(2000.0 * acc0 + 1.0 * 52.0) / 4  # (12.2) with m^ = 2000, Bv^ = 1
    th1 = -(2000.0 * acc1 + 1.0 * float(x1[1])) / 4
    w_dot = -2e-5 / DT
    Tb_dot = 500.0 * 100.0 + 0.25 * (th1 - th0) / DT - 0.1 * w_dot
    assert float(info1.r_d[0]) == -100.0
    assert float(info1.u[0]) == pytest.approx((0.0015 * Tb_dot + tb0) / 0.1, rel=1e-12)
    kbp = 0.1 * float(info1.u[0])
    want = kbp + (tb0 - kbp) * math.exp(-DT / 0.0015)
    assert float(s1.Tb_est) == pytest.approx(want, rel=1e-12)
    # the literal rule has no start-up application: Pb_0 = 0
    lit = {**p, "abs": {**p["abs"], "apply_on_start": jnp.asarray(0.0)}}
    info_l, _ = ctl.update(ctl.init(lit, _meas(0.0, x0)), _meas(0.0, x0), lit, DT)
    assert float(info_l.u[0]) == 0.0


def test_two_branches_and_clipping():
    p = P0
    x = jnp.array([150.0, 45.0, 2e4, 0.0, 0.0])
    acc = br.PLANT.acceleration(0.0, x, p["plant"])
    theta = br.estimated_theta(acc, x[1], p["model"])
    # theta rose over the last cycle: brake more
    more = br.rule_signals(_state(omega=150.2, theta=theta - 1.0), _meas(1.0, x), p, DT)
    assert bool(more.brake_more) and float(more.jerk_desired) == -100.0
    assert float(more.omega_dot) == pytest.approx(-200.0, rel=1e-9)
    # theta fell: hold omega, omega''_d = -Lambda omega'
    hold = br.rule_signals(_state(omega=150.2, theta=theta + 1.0), _meas(1.0, x), p, DT)
    assert not bool(hold.brake_more)
    assert float(hold.jerk_desired) == pytest.approx(-500.0 * -200.0, rel=1e-9)
    # a strongly positive desired jerk asks for a negative pressure: clipped at 0 (12.5)
    P, _ = br.rule_pressure(hold.jerk_desired, hold, jnp.asarray(10.0), p["model"], DT)
    assert float(P) == 0.0
    # the body deceleration reached Dv_max = 3 g: no more braking even while theta rises
    p3 = {**p, "abs": {**p["abs"], "Dv_max": jnp.asarray(0.1)}}
    capped = br.rule_signals(_state(omega=150.2, theta=theta - 1.0), _meas(1.0, x), p3, DT)
    assert not bool(capped.brake_more)


def _loop(controller, p, seconds=1.0):
    return simulate(
        br.PLANT,
        controller,
        p,
        ch.initial_state(p),
        dt_cycle=DT,
        n_cycles=int(round(seconds / DT)),
        error_fn=ch.error_fn,
        integrator=FixedStep(substeps=4),
    )


@pytest.fixture(scope="module")
def first_second():
    """The first second of Ex2 (J = 500): the start-up 'brake more' phase."""
    out = {}
    rule = jax.jit(lambda q: _loop(br.thesis_rule(), q))
    for name, fn in (("rule", rule), ("rfpt", jax.jit(lambda q: _loop(br.rfpt_rule(), q)))):
        res = fn(P0)
        tr = res.trajectory
        wd = jax.vmap(lambda t, x: br.PLANT.wheel_acceleration(t, x, P0["plant"]))
        x_next = jnp.concatenate([tr.states[1:], res.final_state[None]])
        realized = (wd(tr.t + DT, x_next) - wd(tr.t, tr.states)) / DT
        out[name] = (tr, np.asarray(realized))
    literal = {**P0, "abs": {**P0["abs"], "apply_on_start": jnp.asarray(0.0)}}
    out["literal"] = rule(literal).trajectory  # same structure: no recompile
    return out


def test_rfpt_realizes_the_desired_jerk(first_second):
    """In 'brake more' (omega''_d = -100) the rule realizes tau^ (1 - e^{-dt/tau^}) / dt = 0.730
    of the desired jerk at a 1 ms cycle (the model torque under the held pressure); G2 on the
    jerk brings it to 1."""
    factor = 0.0015 * (1 - math.exp(-DT / 0.0015)) / DT
    for name, want, tol in (("rule", factor, 5e-3), ("rfpt", 1.0, 1e-3)):
        tr, realized = first_second[name]
        more = np.isclose(np.asarray(tr.r_d[:, 0]), -100.0)
        sel = more & (np.arange(len(realized)) > 20)  # after the first cycles
        assert sel.sum() > 900
        assert np.median(realized[sel]) / -100.0 == pytest.approx(want, abs=tol), name
    tr, _ = first_second["rfpt"]
    assert float(jnp.min(tr.r[:, 0])) < -130.0  # the deformed command asks for more


def test_literal_start_does_not_brake_with_the_flywheel(first_second):
    """Without the start-up application the J = 500 wheel (a flywheel pushing the car) gives
    theta' < 0 from free rolling, so (12.3) never selects 'brake more': Pb stays 0 for 1 s."""
    tr = first_second["literal"]
    assert float(jnp.max(tr.u)) == 0.0
    tr_rule, _ = first_second["rule"]
    assert float(jnp.max(tr_rule.u)) > 1e5
