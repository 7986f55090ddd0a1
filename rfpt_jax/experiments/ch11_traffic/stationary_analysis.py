"""The stationary analysis of ch. 11.1 as a report: the map and its stability, the fits and
their errors, the inverse of the ``E_f`` fit, and the Jacobian (11.27) against the hand-derived
entries (11.28).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from rfpt_jax.experiments.ch11_traffic import stationary as ts
from rfpt_jax.params import as_arrays
from rfpt_jax.plants.traffic import R2_MAX, TRUE_PARAMS


@jax.jit
def _fit_slopes(coef, r2, q0):
    """``d E_f / d r2`` of the fit ``coef`` on the grid ``q0 x r2`` (shape ``(len(q0),
    len(r2))``), one compiled function (op by op: a kernel per operation; issue 26)."""
    slope = jax.grad(lambda r, q: ts.eval_fit(coef, q, r))
    return jax.vmap(jax.vmap(slope, (0, None)), (None, 0))(r2, q0)


#: the Jacobians of :func:`jacobian_check`, each compiled once for its grid points
_jacobian = jax.jit(ts.jacobian)
_jacobian_11_28 = jax.jit(ts.jacobian_11_28, static_argnames="literal")


def stationary_report(p: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The stationary map, its stability, the fits, the inverse and the (11.28) check.

    Returns JSON-able data (``"stationary"`` in the schema of issue #7 plus extras) and, under
    ``"_arrays"``, numpy arrays for the figures.
    """
    p = as_arrays(dict(TRUE_PARAMS) if p is None else {k: p[k] for k in TRUE_PARAMS})
    m = ts.stationary_grid(p)
    fields = m.fields
    fit = ts.fit_two_stage(m.q0, m.r2, fields)
    pred2 = np.asarray(ts.eval_fit(fit.coef, m.q0[:, None], m.r2[None, :]))
    pred1 = np.asarray(ts.eval_per_q0(fit.per_q0, m.r2))
    F = np.asarray(fields)

    # off-grid check: midpoints of the grid, solved afresh
    q0_mid = (ts.Q0_GRID[:-1] + ts.Q0_GRID[1:]) / 2
    r2_mid = (ts.R2_GRID[:-1] + ts.R2_GRID[1:]) / 2
    mm = ts.stationary_grid(p, q0_mid, r2_mid, spectrum=False)
    Fm = np.asarray(mm.fields)
    predm = np.asarray(ts.eval_fit(fit.coef, q0_mid[:, None], r2_mid[None, :]))

    def errs(pred, ref):
        ab = np.abs(pred - ref)
        return {
            "max_abs": float(ab.max()),
            "rms": float(np.sqrt(np.mean(ab**2))),
            "max_rel": float((ab / np.abs(ref)).max()),
        }

    fit_errors = {
        n: {
            "cubic_in_r2_per_q0": errs(pred1[..., i], F[..., i]),
            "two_stage_on_grid": errs(pred2[..., i], F[..., i]),
            "two_stage_off_grid": errs(predm[..., i], Fm[..., i]),
        }
        for i, n in enumerate(ts.FIT_NAMES)
    }
    # E_f from the fitted rho3, v3 against the direct E_f fit (ch. 11.1.2)
    i3, iv3, iE = (ts.FIT_NAMES.index(n) for n in ("rho3", "v3", "E_f"))
    Ef_from_parts = predm[..., i3] * predm[..., iv3] ** 3
    fit_errors["E_f"]["from_rho3_v3_fits_off_grid"] = errs(Ef_from_parts, Fm[..., iE])

    # the inverse on the fit: round trip and against the true stationary r2 (off grid)
    coefE = fit.coef[..., iE]
    Q, R = np.meshgrid(q0_mid, r2_mid, indexing="ij")
    inv = jax.jit(jax.vmap(lambda q, e: ts.invert_emission(coefE, q, e)))
    r2_back = np.asarray(inv(jnp.asarray(Q.ravel()), jnp.asarray(Fm[..., iE].ravel()))).reshape(
        Q.shape
    )
    Efit_mid = np.asarray(ts.eval_fit(coefE, Q, R))
    r2_round = np.asarray(inv(jnp.asarray(Q.ravel()), jnp.asarray(Efit_mid.ravel()))).reshape(
        Q.shape
    )
    # monotonicity of the fit on a fine r2 grid
    r2_fine = np.linspace(0.0, R2_MAX, 523)
    slope_fit = np.asarray(
        _fit_slopes(coefE, jnp.asarray(r2_fine), jnp.asarray(np.linspace(50.0, 800.0, 151)))
    )
    inverse = {
        "r2_from_true_E_f_off_grid": {
            "max_abs_veh_per_h": float(np.abs(r2_back - R).max()),
            "rms_veh_per_h": float(np.sqrt(np.mean((r2_back - R) ** 2))),
        },
        "round_trip_max_abs_veh_per_h": float(np.abs(r2_round - R).max()),
        "fit_min_dE_dr2_on_q0_50_800": float(slope_fit.min()),
        "fit_is_increasing": bool(slope_fit.min() > 0),
    }

    jac = jacobian_check(p, m)
    maxre = np.asarray(m.max_real_eig)
    ev = np.asarray(m.eigenvalues)
    k = np.unravel_index(np.argmax(maxre), maxre.shape)
    stability = {
        "max_real_eig_per_h": float(maxre.max()),
        "at": {"q0": float(m.q0[k[0]]), "r2": float(m.r2[k[1]])},
        "min_real_eig_per_h": float(np.real(ev).min()),
        "all_stable": bool((maxre < 0).all()),
        "max_abs_imag_per_h": float(np.abs(ev.imag).max()),
        "share_points_with_complex_pair": float(np.mean(np.any(np.abs(ev.imag) > 1e-9, -1))),
    }
    dE = np.asarray(m.dEf_dr2)
    stationary = {
        "q0": [float(v) for v in m.q0],
        "r2": [float(v) for v in m.r2],
        "state_names": ["rho1", "rho2", "rho3", "rho4", "v1", "v2", "v3"],
        "state": np.asarray(m.state).tolist(),
        "rho5": np.asarray(m.rho5).tolist(),
        "rho5_as_printed_11_8": np.asarray(m.rho5_as_printed).tolist(),
        "boundary_realizable": np.asarray(m.boundary_ok).tolist(),
        "E_f": np.asarray(m.E_f).tolist(),
        "residual": np.asarray(m.residual).tolist(),
        "physical": np.asarray(m.physical).tolist(),
        "max_real_eig": maxre.tolist(),
        "dEf_dr2": dE.tolist(),
        "units": {
            "density": "veh/km",
            "speed": "km/h",
            "E_f": "veh km^2/h^3",
            "residual": "max |x'| in veh/(km h) and km/h^2",
            "eigenvalues": "1/h",
        },
        "max_residual": float(np.asarray(m.residual).max()),
        "all_physical": bool(np.asarray(m.physical).all()),
        "share_rho5_negative": float(np.mean(~np.asarray(m.boundary_ok))),
        "min_rho5": float(np.asarray(m.rho5).min()),
        "E_f_increasing_in_r2": bool(dE.min() > 0),
        "min_dEf_dr2": float(dE.min()),
    }
    return {
        "stationary": stationary,
        "stability": stability,
        "fits": {
            "variables": list(ts.FIT_NAMES),
            "scaling": {"w": "q0/800", "s": "r2/522"},
            "coef_w_j_s_k": np.asarray(fit.coef).transpose(2, 0, 1).tolist(),
            "errors": fit_errors,
        },
        "inverse": inverse,
        "jacobian_11_28": jac,
        "_arrays": {
            "map": m,
            "fit": fit,
            "pred2": pred2,
            "fields": F,
            "q0_mid": q0_mid,
            "r2_mid": r2_mid,
            "fields_mid": Fm,
            "pred_mid": predm,
        },
    }


def jacobian_check(p, m: ts.StationaryMap, points=((0, 0), (7, 14), (15, 29))) -> dict[str, Any]:
    """JAX Jacobian (11.27) against the hand-derived entries (11.28) at a few grid points.

    For each printed entry: the largest relative difference over ``points`` for the intended
    reading and for the literal ``tau^2 L_rs``; the entries (11.27) marks but (11.28) leaves
    out, with their JAX values; and the sparsity pattern check.
    """
    J_all, hand, literal = [], [], []
    where = []
    for i, j in points:
        x, q0, r2 = m.state[i, j], m.q0[i], m.r2[j]
        J_all.append(np.asarray(_jacobian(x, q0, r2, p)))
        hand.append({k: float(v) for k, v in _jacobian_11_28(x, q0, r2, p).items()})
        literal.append(
            {k: float(v) for k, v in _jacobian_11_28(x, q0, r2, p, literal=True).items()}
        )
        where.append({"q0": float(q0), "r2": float(r2)})
    entries = {}
    for key in ts.PRINTED_11_28:
        a, b = key[0] - 1, key[1] - 1
        rel = max(
            abs(h[key] - J[a, b]) / max(abs(J[a, b]), 1e-300)
            for h, J in zip(hand, J_all, strict=True)
        )
        rel_lit = max(
            abs(h[key] - J[a, b]) / max(abs(J[a, b]), 1e-300)
            for h, J in zip(literal, J_all, strict=True)
        )
        entries[f"A{key[0]}{key[1]}"] = {
            "jax": [float(J[a, b]) for J in J_all],
            "max_rel_diff_as_intended": rel,
            "max_rel_diff_literal_tau2": rel_lit,
        }
    pattern = np.any(np.stack([np.abs(J) > 0 for J in J_all]), 0)
    marked = ts.structure_11_27()
    printed = np.zeros((7, 7), bool)
    for i, j in ts.PRINTED_11_28:
        printed[i - 1, j - 1] = True
    missing = [
        {"entry": f"A{i + 1}{j + 1}", "jax": [float(J[i, j]) for J in J_all]}
        for i, j in zip(*np.nonzero(pattern & ~printed), strict=True)
    ]
    return {
        "points": where,
        "printed_entries": entries,
        "pattern_matches_11_27": bool((pattern == marked).all()),
        "marked_in_11_27_but_not_given_in_11_28": missing,
        "max_rel_diff_printed_entries_as_intended": max(
            e["max_rel_diff_as_intended"] for e in entries.values()
        ),
    }
