"""The JAX Mamdani controller against scikit-fuzzy, and its jit/vmap/grad safety."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rfpt_jax import fuzzy

skfuzzy = pytest.importorskip("skfuzzy")
from skfuzzy import control as skctrl  # noqa: E402


def _skfuzzy_system(flc: fuzzy.Mamdani, p: fuzzy.MamdaniParams, n_in: int = 121):
    """The same controller in scikit-fuzzy (breakpoints on the universes' grids)."""
    names = ("theta", "omega")
    ants = []
    for i, (lo, hi) in enumerate(flc.input_bounds):
        a = skctrl.Antecedent(np.linspace(lo, hi, n_in), names[i])
        for k, lab in enumerate(fuzzy.LABELS):
            a[lab] = skfuzzy.trapmf(a.universe, np.asarray(p.inputs[i][k]))
        ants.append(a)
    out = skctrl.Consequent(flc.output_universe(), "force", defuzzify_method="centroid")
    for k, lab in enumerate(fuzzy.LABELS):
        out[lab] = skfuzzy.trapmf(out.universe, np.asarray(p.output[k]))
    rules = [
        skctrl.Rule(
            ants[0][fuzzy.LABELS[i]] & ants[1][fuzzy.LABELS[j]],
            out[fuzzy.LABELS[int(flc.rules[i, j])]],
        )
        for i in range(7)
        for j in range(7)
    ]
    return skctrl.ControlSystemSimulation(skctrl.ControlSystem(rules))


def test_rule_table_is_fig_9_4():
    assert fuzzy.CH9_RULES.shape == (7, 7)
    # corners and centre of Fig. 9.4 (the table is not odd-symmetric: rows NM and PM differ)
    assert fuzzy.LABELS[fuzzy.CH9_RULES[0, 0]] == "NH"
    assert fuzzy.LABELS[fuzzy.CH9_RULES[6, 0]] == "PL"
    assert fuzzy.LABELS[fuzzy.CH9_RULES[1, 6]] == "ZR"
    assert fuzzy.LABELS[fuzzy.CH9_RULES[3, 3]] == "ZR"
    assert fuzzy.LABELS[fuzzy.CH9_RULES[5, 2]] == "PL"


def test_trapezoid_shapes():
    tri = jnp.array([0.0, 1.0, 1.0, 3.0])
    np.testing.assert_allclose(
        fuzzy.trapezoid(jnp.array([-1.0, 0.5, 1.0, 2.0, 4.0]), tri), [0.0, 0.5, 1.0, 0.5, 0.0]
    )
    shoulder = jnp.array([-1.0, -1.0, 0.0, 2.0])
    np.testing.assert_allclose(
        fuzzy.trapezoid(jnp.array([-1.0, 0.0, 1.0, 3.0]), shoulder), [1.0, 1.0, 0.5, 0.0]
    )


def test_equals_scikit_fuzzy_on_41x41_grid():
    flc = fuzzy.ch9_controller()
    p = fuzzy.ch9_params()
    sim = _skfuzzy_system(flc, p)
    th = np.linspace(-0.66, 0.66, 41)  # slightly beyond the universes: clipping too
    om = np.linspace(-3.3, 3.3, 41)
    T, O = np.meshgrid(th, om, indexing="ij")
    sim.input["theta"] = T.ravel()
    sim.input["omega"] = O.ravel()
    sim.compute()
    ref = np.asarray(sim.output["force"])
    got = np.asarray(jax.jit(jax.vmap(lambda a, b: flc(p, a, b)))(T.ravel(), O.ravel()))
    scale = np.maximum(np.abs(ref), 1.0)  # relative, with the force scale near F = 0
    assert np.max(np.abs(got - ref) / scale) < 1e-6
    # a wrong defuzzifier (plain weighted mean of the grid) would miss by far more
    assert np.ptp(ref) > 40.0 and np.max(np.abs(ref)) < 30.0


def test_mid_cell_value_by_hand():
    """theta = 0.1 (half ZR, half PL), omega = 0: rules ZR/ZR -> ZR (0.5), PL/ZR -> PL (0.5)."""
    flc = fuzzy.ch9_controller()
    p = fuzzy.ch9_params()
    np.testing.assert_allclose(flc.cuts(p, (0.1, 0.0)), [0, 0, 0, 0.5, 0.5, 0, 0])
    # union of two triangles (peaks 0, 10, feet +-10) cut at 0.5: symmetric about 5
    np.testing.assert_allclose(flc(p, 0.1, 0.0), 5.0, rtol=1e-12)


def test_grad_finite_and_matches_finite_difference():
    flc = fuzzy.ch9_controller()
    p = fuzzy.ch9_params()

    def f(scale, th, om):
        q = fuzzy.MamdaniParams(p.inputs, p.output * scale)
        return flc(q, th, om)

    # breakpoints exactly on the output grid are kinks of the discretized centroid (almost
    # everywhere differentiable): take them off the grid.  Everything jitted: one program per
    # function instead of one XLA kernel per operation (the same derivatives)
    S = 1.0137
    g = jax.jit(jax.grad(f, argnums=(0, 1, 2)))(S, 0.137, -0.71)
    assert all(np.isfinite(np.asarray(v)) for v in g)
    h = 1e-6
    fj = jax.jit(f)
    fds = (fj(S + h, 0.137, -0.71) - fj(S - h, 0.137, -0.71)) / (2 * h)
    np.testing.assert_allclose(g[0], fds, rtol=1e-5)
    fd = (fj(S, 0.137 + h, -0.71) - fj(S, 0.137 - h, -0.71)) / (2 * h)
    np.testing.assert_allclose(g[1], fd, rtol=1e-5)
    grads = jax.jit(jax.vmap(jax.grad(lambda th: f(1.0, th, 0.3))))(jnp.linspace(-0.5, 0.5, 101))
    assert np.all(np.isfinite(np.asarray(grads)))
    # gradient with respect to every breakpoint is finite
    gp = jax.jit(jax.grad(lambda q: flc(q, 0.137, -0.71)))(p)
    assert all(np.all(np.isfinite(np.asarray(x))) for x in jax.tree.leaves(gp))
