"""ch10-nn-pendulum: stored network, trapezoidal nominal, the force rule, RFPT, loop gradient."""

from __future__ import annotations

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rfpt_jax.experiments import base, get
from rfpt_jax.experiments import ch10_nn_pendulum as ch10
from rfpt_jax.plants.cart_pendulum import accelerations


def test_stored_weights_fit_the_teacher():
    stored = json.loads(ch10.WEIGHTS.read_text())
    assert stored["epochs"] == 100 and tuple(stored["lambda"]) == ch10.LAMBDA
    assert stored["errors"]["test_rmse"] < 0.01 * stored["errors"]["teacher_rms"]


def test_trapezoidal_nominal():
    p = {"amplitude": 0.1, "period": 12.0, "ramp": 2.0}
    t = jnp.array([0.0, 1.0, 3.0, 6.0, 7.0, 9.0, 12.0, 13.0])
    np.testing.assert_allclose(
        jax.vmap(lambda s: ch10.x_nominal(s, p))(t),
        [0, 0.1, 0.1, 0, -0.1, -0.1, 0, 0.1],
        atol=1e-12,
    )


def test_inverse_realizes_theta_dd_in_the_model():
    x = jnp.array([0.1, 0.3, 0.2, -0.5])
    F = ch10.PLANT.inverse(0.0, x, 3.7, ch10.MODEL)
    np.testing.assert_allclose(accelerations(x, F, ch10.MODEL)[1], 3.7, rtol=1e-10)


@pytest.fixture(scope="module")
def runs():
    exp = get("ch10-nn-pendulum")
    s = dataclasses.replace(exp.settings, horizon=8.0)
    return {
        (c, case): base.simulate_controller(
            exp, c, base.case_params(exp.params, exp.case(case)), s
        ).metrics
        for c in ("C1", "C2")
        for case in ("clean", "disturbed")
    }


def test_tracks_and_rfpt_cuts_response_error(runs):
    for v in runs.values():
        assert not v["diverged"] and v["rms_theta"] < 0.05 and v["rms_x"] < 0.15
    # RFPT makes the realized theta'' follow the desired one under the disturbance
    assert (
        runs["C2", "disturbed"]["rms_response_error"]
        < 0.1 * (runs["C1", "disturbed"]["rms_response_error"])
    )
    assert runs["C2", "disturbed"]["max_abs_dG"] < 1.0


def test_closed_loop_gradient_wrt_weights():
    loss, w = ch10.loop_loss(horizon=2.5)
    v, g = jax.jit(jax.value_and_grad(loss))(w)  # one program, not one kernel per operation
    assert np.isfinite(float(v))
    leaves = jax.tree.leaves(g)
    assert all(np.all(np.isfinite(np.asarray(x))) for x in leaves)
    assert max(float(jnp.max(jnp.abs(x))) for x in leaves) > 0.0


def test_vector_response_is_fig_10_1s_q_dd():
    """``VectorPendulum`` observes ``[xc'', theta'']`` with both disturbance waves; its C1
    applies the default C1's force, so the first cycle's force is the same."""
    p = dict(ch10.PARAMS["plant"]) | {"dist": 1.0}
    x, u, t = jnp.array([0.1, 0.3, 0.2, -0.5]), jnp.array([1.5]), 0.4
    xc_dd, th_dd = accelerations(x, u[0], p)
    dx = 0.4 * np.sin(2 * np.pi * p["f_x"] * t)
    dth = 0.5 * np.sin(2 * np.pi * p["f_th"] * t)
    np.testing.assert_allclose(
        ch10.VECTOR_PLANT.response(t, x, u, p), [xc_dd + dx, th_dd + dth], rtol=1e-12
    )
    np.testing.assert_allclose(
        ch10.VECTOR_PLANT.response(t, x, u, p)[1], ch10.PLANT.response(t, x, u, p)[0], rtol=1e-12
    )
    exp = ch10.EXPERIMENT_VECTOR
    assert exp.plant is ch10.VECTOR_PLANT and exp.readings == () and exp.extend is None
    assert [r.name for r in ch10.READINGS][0] == "G2-on-vector"


def test_vector_reading_c1_is_the_default_c1():
    """C1 under ``G2-on-vector`` realizes the same force as the default C1 (only the recorded
    desired response is the vector), so its trajectory is the default's, bit for bit."""
    s = dataclasses.replace(ch10.EXPERIMENT.settings, horizon=0.3, window_start=0.0)
    p = base.case_params(ch10.PARAMS, ch10.EXPERIMENT.case("disturbed"))
    a = base.simulate_controller(ch10.EXPERIMENT, "C1", p, s).result.trajectory
    b = base.simulate_controller(ch10.EXPERIMENT_VECTOR, "C1", p, s).result.trajectory
    np.testing.assert_array_equal(np.asarray(a.states), np.asarray(b.states))
    assert np.asarray(b.r_d).shape[-1] == 2 and np.asarray(a.r_d).shape[-1] == 1
