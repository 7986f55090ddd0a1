"""The controller variants behind ch. 6's readings (C2 and the C1/C4 cascade)."""

from __future__ import annotations

import dataclasses
import math

import jax.numpy as jnp
import numpy as np
import pytest

from rfpt_jax import controllers as ctl
from rfpt_jax import kinematic, rfpt
from rfpt_jax.experiments import base, get
from rfpt_jax.experiments import ch6_duffing as ch6
from rfpt_jax.params import as_arrays, set_path

EXP = ch6.EXPERIMENT
SHORT = dataclasses.replace(EXP.settings, horizon=4.0, window_start=2.0)
P = as_arrays(EXP.params)
DT = 1e-3
X = jnp.asarray([0.7, -0.4, 1.1, 0.3])


def _meas(t, r_obs, started=True, x=X):
    return ctl.Measurement(
        t=jnp.asarray(t), x=x, r_obs=jnp.asarray([r_obs]), started=jnp.asarray(started)
    )


def _pd(meas, params):
    """The first (and second) PD law (6.6) by hand."""
    lam = params["kinematic"]["Lambda"]
    x = meas.x
    acc = ch6.PLANT.master_acceleration(meas.t, x, params["plant"])
    return acc + 2 * lam * (x[1] - x[3]) + lam**2 * (x[0] - x[2])


def test_every_reading_resolves_and_names_its_claims():
    names = [r.name for r in EXP.readings]
    assert len(set(names)) == len(names)
    for r in EXP.readings:
        exp = get(r.experiment) if r.experiment else EXP
        assert exp.name == "ch6-duffing"
        assert all(0 <= i < len(EXP.claims) for i in r.claims)  # empty: every claim
        assert r.quote, r.name  # the words that allow it
        for path in r.overrides:
            set_path(EXP.params, path, 1.0)  # a known path
    with pytest.raises(ValueError, match="unknown C2 form"):
        ch6.make_experiment(c2="adaptive")


def test_c2_on_the_predicted_response_is_a_filter_of_c3():
    """h_n = u_{n-1}: with gamma = 1 it is C3 exactly; gamma = 0.5 halves each step."""
    exp = ch6.EXPERIMENT_C2_PREDICTED
    c3 = base.simulate_controller(EXP, "C3", EXP.params, SHORT).result.trajectory
    c2 = base.simulate_controller(exp, "C2", EXP.params, SHORT).result.trajectory
    np.testing.assert_allclose(np.asarray(c2.u), np.asarray(c3.u), rtol=1e-12, atol=1e-12)
    ctrl = ctl.fixed_point_mrac(ch6.PLANT, kinematic.pd, ch6.tracking, predicted=True)
    p = set_path(P, "mrac.gain", 0.5)
    m0 = _meas(0.0, 0.0, started=False)
    s = ctrl.init(p, m0)
    info0, s = ctrl.update(s, m0, p, DT)
    m1 = _meas(DT, 5.0)
    info1, _ = ctrl.update(s, m1, p, DT)
    u_appr = ch6.PLANT.inverse(m1.t, X, _pd(m1, p), ctl.model_params(ch6.PLANT, p))
    want = info0.u + 0.5 * (u_appr - info0.u)
    np.testing.assert_allclose(np.asarray(info1.u), np.asarray(want), rtol=1e-13)
    assert float(info1.dG) == pytest.approx(0.5)  # |1 - gamma|


def test_reference_model_mrac_ignores_the_plant():
    """With the slave's own parameters as the model the reference model is the plant and
    the loop tracks; with the thesis's rough model the plant, which never
    feeds back, drifts far from the master (worse than plain PD C3)."""
    exp = ch6.EXPERIMENT_C2_REFERENCE_MODEL
    exact = EXP.params
    for path, v in (("model.alpha", 0.8), ("model.beta", 1.5), ("model.delta", 0.3)):
        exact = set_path(exact, path, v)
    good = base.simulate_controller(exp, "C2", exact, SHORT).metrics
    bad = base.simulate_controller(exp, "C2", EXP.params, SHORT).metrics
    c3 = base.simulate_controller(EXP, "C3", EXP.params, SHORT).metrics
    assert good["rms_e1"] < 1e-2  # measured 3.0e-3 (the model's ZOH step, open loop)
    assert bad["diverged"] or bad["rms_e1"] > 10 * c3["rms_e1"]  # measured 3.5 vs 0.19
    # the control is the model's: at the model's state, not the plant's
    ctrl = ctl.reference_model_mrac(ch6.PLANT, kinematic.pd, ch6.tracking, ch6.with_model_state)
    m0 = _meas(0.0, 0.0, started=False)
    s = ctrl.init(P, m0)
    _, s = ctrl.update(s, m0, P, DT)
    x1 = jnp.asarray([0.7, -0.4, 5.0, 5.0])  # the plant has gone elsewhere
    m1 = _meas(DT, 3.0, x=x1)
    info, _ = ctrl.update(s, m1, P, DT)
    x_m = ch6.with_model_state(x1, s.q, s.q_d)
    r_d = _pd(m1._replace(x=x_m), P)
    u = ch6.PLANT.inverse(m1.t, x_m, r_d, ctl.model_params(ch6.PLANT, P))
    np.testing.assert_allclose(np.asarray(info.u), np.asarray(u), rtol=1e-13)


def test_second_law_on_the_response_error():
    """r^d_2 = r^d + kP (r^d_{n-1} - r_obs) + kD (e_n - e_{n-1}) / dt, checked by hand."""
    ctrl = ctl.recalculated(ch6.PLANT, kinematic.pd, ch6.tracking, second_on="response")
    p = set_path(set_path(P, "recalc.kP", 0.7), "recalc.kD", 2e-3)
    m0 = _meas(0.0, 0.0, started=False)
    s = ctrl.init(p, m0)
    i0, s = ctrl.update(s, m0, p, DT)
    assert float(i0.r[0]) == pytest.approx(float(_pd(m0, p)))  # no error yet
    m1 = _meas(DT, 2.0)
    i1, s = ctrl.update(s, m1, p, DT)
    e1 = float(i0.r_d[0]) - 2.0
    assert float(i1.r[0]) == pytest.approx(float(_pd(m1, p)) + 0.7 * e1, rel=1e-12)  # no D yet
    m2 = _meas(2 * DT, -1.0)
    i2, _ = ctrl.update(s, m2, p, DT)
    e2 = float(i1.r_d[0]) + 1.0
    want = float(_pd(m2, p)) + 0.7 * e2 + 2e-3 * (e2 - e1) / DT
    assert float(i2.r[0]) == pytest.approx(want, rel=1e-12)


def test_g3_on_the_second_law_output():
    """(6.4) read literally: r^d_2 = (PD_2(r^d) + K)(1 + B tanh(A (r_obs - r^d))) - K, the
    second law's output deformed afresh each cycle; C1's r^d_2 is PD_2(r^d)."""
    c4 = ctl.recalculated(ch6.PLANT, kinematic.pd, ch6.tracking, rfpt.g3(), "G3", g3_on="output")
    c1 = ctl.recalculated(ch6.PLANT, kinematic.pd, ch6.tracking)
    g = P["rfpt"]["G3"]
    m0 = _meas(0.0, 0.0, started=False)
    s4, s1 = c4.init(P, m0), c1.init(P, m0)
    i4, s4 = c4.update(s4, m0, P, DT)
    i1, s1 = c1.update(s1, m0, P, DT)
    np.testing.assert_allclose(np.asarray(i4.u), np.asarray(i1.u), rtol=1e-14)  # no response
    m1 = _meas(DT, 7.0)
    i4, _ = c4.update(s4, m1, P, DT)
    i1, _ = c1.update(s1, m1, P, DT)
    pd2, rd = float(i1.r[0]), float(i1.r_d[0])
    A, B, K = float(g["A"]), float(g["B"]), float(g["K"])
    want = (pd2 + K) * (1 + B * math.tanh(A * (7.0 - rd))) - K
    assert float(i4.r[0]) == pytest.approx(want, rel=1e-12)


def test_disturbed_duffing_adds_fig_6_2s_waves():
    """``DisturbedDuffing``: ``dist = 0`` is the plain pair; ``dist = 1`` adds 0.4 sin(2 pi t /
    1.5708) to the master's x2' (and to what the master's sensor reports) and 0.5 sin(2 pi t /
    2.3271) to the slave's y2', nothing else."""
    exp = get("ch6-duffing-disturbed")
    p = dict(exp.params["plant"])
    x, u, t = jnp.array([0.3, -1.2, 0.7, 2.1]), jnp.array([0.8]), 0.9
    plain = ch6.PLANT.vector_field(t, x, u, ch6.PARAMS["plant"])
    np.testing.assert_allclose(exp.plant.vector_field(t, x, u, p | {"dist": 0.0}), plain)
    wm, ws = 0.4 * math.sin(2 * math.pi * t / 1.5708), 0.5 * math.sin(2 * math.pi * t / 2.3271)
    np.testing.assert_allclose(
        exp.plant.vector_field(t, x, u, p | {"dist": 1.0}) - plain, [0, wm, 0, ws], atol=1e-14
    )
    np.testing.assert_allclose(
        exp.plant.master_acceleration(t, x, p | {"dist": 1.0})
        - ch6.PLANT.master_acceleration(t, x, ch6.PARAMS["plant"]),
        wm,
        atol=1e-14,
    )
    assert tuple(exp.controllers) == ch6.RFPT_BASED
    assert [c.name for c in exp.cases] == ["clean", "disturbed"]


def test_disturbed_claim_is_the_worst_ratio():
    """§6.2's claim measures the largest disturbed/clean RMS ratio among C4-C6 (inf if one
    diverged) against 'does not increase the order of magnitude' (< 10)."""

    def run(clean, disturbed, diverged=False):
        return {
            "cases": {
                "clean": {"rms_e1": clean, "diverged": False},
                "disturbed": {"rms_e1": disturbed, "diverged": diverged},
            }
        }

    m = {"C4": run(1e-3, 2e-3), "C5": run(1e-4, 9e-4), "C6": run(2e-4, 1e-4)}
    (claim,) = get("ch6-duffing-disturbed").claims
    assert claim.measure(m) == pytest.approx(9.0) and claim.holds(claim.measure(m))
    m["C6"] = run(1e-4, 1e-3)
    assert claim.measure(m) == pytest.approx(10.0) and not claim.holds(claim.measure(m))
    m["C6"] = run(1e-4, 1e-3, diverged=True)
    assert claim.measure(m) == math.inf
