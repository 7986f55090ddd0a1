"""ch8-vdp on a short horizon: RFPT + tuning + VS against PID, chattering stopped quickly."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rfpt_jax.experiments.base import simulate_controller
from rfpt_jax.experiments.ch8_vdp import (
    EXPERIMENT,
    EXPERIMENT_SCALAR,
    N_A,
    SHORT_S,
    make_experiment,
)

SHORT = dataclasses.replace(EXPERIMENT.settings, horizon=3.0, window_start=1.0)


@pytest.fixture(scope="module")
def runs():
    return {c: simulate_controller(EXPERIMENT, c, EXPERIMENT.params, SHORT) for c in ("C1", "C2")}


def test_c2_tracks_far_better_than_c1(runs):
    c1, c2 = runs["C1"].metrics, runs["C2"].metrics
    assert not c1["diverged"] and not c2["diverged"]
    assert c1["rms_e"] / c2["rms_e"] > 100.0  # measured about 700 over 20 s
    assert c1["rms_e"] > 5e-3  # the rough model alone is visibly off


def test_chattering_episode_stopped_quickly(runs):
    ch = runs["C2"].metrics["chattering"]
    assert ch["episodes"] >= 1
    assert ch["longest_s"] <= SHORT_S
    assert runs["C1"].metrics["chattering"]["episodes"] == 0
    # the control stays inside the VS saturation
    assert runs["C2"].metrics["max_abs_u"] < 700.0


def test_weights_zeta_and_shift_in_trajectory(runs):
    aux = np.asarray(runs["C2"].result.trajectory.aux)
    assert aux.shape == (SHORT.n_cycles, N_A + 4)  # w_0..w_2, zeta, buf, shift, H
    np.testing.assert_allclose(aux[:, :N_A].sum(axis=1), 1.0, rtol=1e-12)
    shift = aux[:, N_A + 2]
    assert np.all(np.diff(shift) >= 0.0)
    # the A_i were pushed down only while the buffer was negative, by eps = 0.01 per cycle
    steps = np.round(np.diff(shift) / 0.01).astype(int)
    assert set(steps.tolist()) <= {0, 1}
    assert shift[-1] > 0.0
    assert runs["C1"].result.trajectory.aux.shape == (SHORT.n_cycles, 0)


def test_c2_converges_contractive(runs):
    """|G'| is taken at the A the VS wrapper has pushed down and the ζ the tuning uses: C2
    converges, so its iteration contracts (before the fix, which took G' at the initial A,
    max |G'| was 14.9 and every cycle counted as non-contractive; now 0.62 and 0 over 20 s)."""
    m = runs["C2"].metrics
    assert m["stability"] == "converged"
    assert m["max_abs_dG"] < 1.0
    assert m["noncontractive_fraction"] == 0.0


def test_form_is_a_named_choice(runs):
    """Vector form by default (ch. 7.2: "from this point"); the scalar form is the reading
    ``EXPERIMENT_SCALAR``.  Over 3 s they differ (only where h < 0), both converge."""
    scalar = simulate_controller(EXPERIMENT_SCALAR, "C2", EXPERIMENT.params, SHORT).metrics
    vector = runs["C2"].metrics
    assert scalar["stability"] == vector["stability"] == "converged"
    assert scalar["rms_e"] != vector["rms_e"]
    assert scalar["rms_e"] == pytest.approx(vector["rms_e"], rel=0.2)
    with pytest.raises(ValueError, match="unknown form"):
        make_experiment("matrix")
    assert [r.name for r in EXPERIMENT.readings] == [
        "scalar-form", "v-zeta-10", "beta-0.9", "eps-0.003", "zeta-saturates"
    ]  # fmt: skip
    # the open choices' readings each move one parameter of G1's VS wrapper or tuning
    assert {k for r in EXPERIMENT.readings[1:4] for k in r.overrides} == {
        "rfpt.G1.v_zeta", "rfpt.G1.beta", "rfpt.G1.eps"
    }  # fmt: skip
