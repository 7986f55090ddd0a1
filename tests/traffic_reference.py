"""Independent numpy version of the freeway model (3.16)-(3.22), (3.25) for the tests."""

from __future__ import annotations

import math

import numpy as np

from rfpt_jax.plants.traffic import TRUE_PARAMS


def np_V(rho, p=TRUE_PARAMS):
    return p["v_free"] * math.exp(-((max(rho, 0.0) / p["rho_cr"]) ** p["b"]) / p["b"])


def np_rhs(x, q0, r2, p=TRUE_PARAMS):
    """(3.16)-(3.22) written out term by term."""
    r1, r2_, r3, r4, v1, v2, v3 = x
    L, lam, tau, eta, k, d = p["L"], p["lanes"], p["tau"], p["eta"], p["kappa"], p["delta"]
    v0, v4 = p["v0"], p["v4"]
    rho0 = q0 / v0
    return np.array(
        [
            (q0 - r1 * v1) / (L * lam),
            (r1 * v1 - r2_ * v2 + r2) / (L * lam),
            (r2_ * v2 - r3 * v3) / (L * lam),
            (r3 * v3 - r4 * v4) / (L * lam),
            (np_V(r1) - v1) / tau
            + v1 * (v0 - v2) / (2 * L)
            - eta / (tau * 2 * L) * (r2_ - rho0) / (r1 + k),
            (np_V(r2_) - v2) / tau
            + v2 * (v1 - v3) / (2 * L)
            - eta / (tau * 2 * L) * (r3 - r1) / (r2_ + k)
            - d / L * r2 * v2 / (r2_ + k),
            (np_V(r3) - v3) / tau
            + v3 * (v2 - v4) / (2 * L)
            - eta / (tau * 2 * L) * (r4 - r2_) / (r3 + k),
        ]
    )
