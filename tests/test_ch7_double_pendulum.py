"""ch7-double-pendulum: the spline, and the three controllers on a short horizon."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from rfpt_jax.experiments.base import simulate_controller
from rfpt_jax.experiments.ch7_double_pendulum import (
    EXPERIMENT,
    KNOTS_T,
    KNOTS_X,
    N_A,
    nominal,
    zeta_end_shares,
)
from rfpt_jax.params import set_path


def test_nominal_is_the_clamped_c2_spline_through_the_waypoints():
    """ch. 7.2's "third order spline": C² through the waypoints, at rest at both ends (the
    old piecewise smoothstep stopped at every knot, with acceleration jumps up to 0.48 m/s²);
    against SciPy's clamped cubic spline."""
    ref = CubicSpline(KNOTS_T, KNOTS_X, bc_type=((1, 0.0), (1, 0.0)))
    ts = np.linspace(0.0, 30.0, 3001)
    got = jax.vmap(nominal)(jnp.asarray(ts))
    for d in range(3):
        np.testing.assert_allclose(np.asarray(got[d]), ref(ts, d), rtol=1e-10, atol=1e-10)
    for tk in KNOTS_T[1:-1]:  # no acceleration jump at an interior knot
        lo, hi = nominal(jnp.asarray(tk - 1e-9)), nominal(jnp.asarray(tk + 1e-9))
        assert float(hi[2] - lo[2]) == pytest.approx(0.0, abs=1e-6)
    assert float(nominal(jnp.asarray(0.0))[1]) == pytest.approx(0.0, abs=1e-12)
    assert float(nominal(jnp.asarray(30.0))[1]) == pytest.approx(0.0, abs=1e-12)
    # the cart passes the interior waypoints moving (velocity at t = 5 s)
    assert abs(float(nominal(jnp.asarray(5.0))[1])) > 0.1


SHORT = dataclasses.replace(EXPERIMENT.settings, horizon=4.0)


@pytest.fixture(scope="module")
def runs():
    return {
        c: simulate_controller(EXPERIMENT, c, EXPERIMENT.params, SHORT) for c in ("C1", "C2", "C3")
    }


def test_c3_with_zeta_on_the_grid(runs):
    """Regression numbers, 4 s.  With ζ saturating on the grid ``[0, 7.2]`` (issue 15: a free
    ζ ran to -12...1020 over 30 s, the weights went uniform) and the C² spline, C3 no longer
    beats C2: measured C3 RMS 1.02e-3 vs C2 2.85e-4, C1 4.56e-3 (before, free ζ on the
    smoothstep path: C3 < C2 < C1).  The thesis's "C3 tracks best" holds only with a free ζ,
    i.e. with an almost uniform blend of the ten A_i (see ``test_c3_free_zeta_reading``)."""
    m = {c: r.metrics for c, r in runs.items()}
    assert not any(v["diverged"] for v in m.values())
    assert m["C1"]["rms_e"] == pytest.approx(4.564e-3, rel=2e-3)
    assert m["C2"]["rms_e"] == pytest.approx(2.847e-4, rel=2e-3)
    assert m["C3"]["rms_e"] == pytest.approx(1.024e-3, rel=2e-3)
    assert m["C2"]["rms_e"] < m["C3"]["rms_e"] < m["C1"]["rms_e"]
    assert m["C2"]["band_share"] == 1.0 and m["C1"]["band_share"] < 0.2
    # zeta sits at the low end (A_0 = 1e-8) for a third of the time
    assert m["C3"]["zeta_share_low"] == pytest.approx(0.327, abs=0.005)
    assert m["C3"]["zeta_share_high"] == pytest.approx(0.0125, abs=0.005)
    assert m["C1"]["zeta_share_low"] is None


def test_c3_free_zeta_reading():
    """The "free ζ" reading (``zeta_ends = 0``): ζ leaves the grid for good (94% of the 4 s
    past 7.2) and C3 tracks best, 3.5e-5 RMS."""
    p = set_path(EXPERIMENT.params, "rfpt.G2tuned.zeta_ends", 0.0)
    m = simulate_controller(EXPERIMENT, "C3", p, SHORT).metrics
    assert m["rms_e"] == pytest.approx(3.540e-5, rel=5e-3)
    assert m["zeta_share_high"] > 0.9


def test_weights_in_trajectory(runs):
    aux = np.asarray(runs["C3"].result.trajectory.aux)
    assert aux.shape == (SHORT.n_cycles, N_A + 1)
    np.testing.assert_allclose(aux[:, :N_A].sum(axis=1), 1.0, rtol=1e-12)
    zeta = aux[:, N_A]
    assert zeta[0] == pytest.approx(4.0)
    assert np.all((zeta >= 0.0) & (zeta <= 7.2 + 1e-12))  # saturated on the grid
    step = np.abs(np.diff(zeta))
    moving = step > 1e-12
    # |zeta'| dt = 200 * 1e-3 while it moves; it only stands still at an end
    np.testing.assert_allclose(step[moving], 0.2, rtol=1e-6)
    at_end = (zeta[1:] <= 1e-9) | (zeta[1:] >= 7.2 - 1e-9)
    assert np.all(at_end[~moving])
    shares = zeta_end_shares(aux, np.ones(len(aux), bool))
    assert shares["zeta_share_low"] == pytest.approx(np.mean(zeta <= 1e-9))
