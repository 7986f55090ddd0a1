"""Stationary solutions, stability and cubic fits of the freeway model (thesis ch. 11.1).

Everything here is a pure JAX function of the parameter dict of :mod:`rfpt_jax.plants.traffic`, so
the whole stationary map can be recomputed for the approximate model inside a controller, vmapped
and differentiated.  The entry points are ``jax.jit``-ed (one compile per process).  The fit's
evaluation and inversion (what the controller's inverse model uses) live with the plant,
:mod:`rfpt_jax.plants.traffic`.

* :func:`stationary_point` / :func:`stationary_grid`: the stationary states of (11.1)-(11.7)
  by Newton's method with the exact Jacobian from ``jax.jacfwd`` (the thesis used a GRG
  solver in a spreadsheet on the rearranged system (11.9)-(11.16)).  The grid solve is
  ``vmap`` over ``q0`` of a continuation (``lax.scan``) in ``r2``: each point starts from its
  left neighbour, the first from the free-flow guess, so every point lies on the free-flow
  branch connected to the empty road.  Each point carries its residual ``max |x'|``.
* :func:`jacobian` (11.27) by ``jax.jacfwd`` and :func:`jacobian_11_28`, the hand-derived
  entries of (11.28) as printed (read as intended, see :data:`PRINTED_11_28`), for comparison.
* :func:`fit_two_stage`: cubic polynomials in ``r2`` whose four coefficients are cubic
  polynomials in ``q0`` (ch. 11.1.1-11.1.2, Figs. 11.1-11.4), in the scaled variables
  ``s = r2/522`` and ``w = q0/800`` (the raw powers ``q0^3 r2^3 ~ 7e16`` would make the least
  squares ill-conditioned).  :func:`invert_emission` inverts the ``E_f`` fit for ``r2``.

Units: densities veh/km, speeds km/h, time h, so eigenvalues are in 1/h.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float

from rfpt_jax.plants.traffic import (  # the fit's evaluation and inverse, used with the map
    Q0_SCALE as Q0_SCALE,
)
from rfpt_jax.plants.traffic import (
    R2_MAX,
    _basis,
    emission_factor,
    rho5,
    rho5_as_printed,
    rhs,
    speed_law,
    speed_law_slope,
)
from rfpt_jax.plants.traffic import (
    R2_SCALE as R2_SCALE,
)
from rfpt_jax.plants.traffic import (
    eval_fit as eval_fit,
)
from rfpt_jax.plants.traffic import (
    invert_emission as invert_emission,
)

Params = Mapping[str, Any]

#: ch. 11.1.1: q0 in {50, 100, ..., 800} veh/h, r2 from 0 to 522 in 18 veh/h steps.
Q0_GRID = np.arange(50.0, 801.0, 50.0)
R2_GRID = np.arange(0.0, R2_MAX + 1.0, 18.0)
#: a Newton result with ``max |x'|`` below this (veh/(km h) and km/h^2; the terms of the
#: equations are ~1e3-1e4) counts as converged
RESIDUAL_TOL = 1e-6
NEWTON_ITERS = 40

#: names of the fitted stationary variables, in the order of :attr:`StationaryMap.fields`
FIT_NAMES: tuple[str, ...] = ("rho1", "rho2", "rho3", "rho4", "rho5", "v1", "v2", "v3", "E_f")


# --------------------------------------------------------------------------- root finding


def free_flow_guess(q0: ArrayLike, r2: ArrayLike, p: Params) -> Float[Array, " 7"]:
    """Every segment at the free speed with the stationary flows ``q0`` and ``q0 + r2``."""
    q0 = jnp.asarray(q0, dtype=float)
    q = q0 + r2
    v = p["v_free"]
    return jnp.stack([q0 / v, q / v, q / v, q / p["v4"], v, v, v])


def newton(
    q0: ArrayLike, r2: ArrayLike, p: Params, x0: Float[Array, " 7"], iters: int = NEWTON_ITERS
) -> tuple[Float[Array, " 7"], Array]:
    """Newton's method for ``rhs(x, q0, r2) = 0`` with ``J = jax.jacfwd(rhs)``.

    Steps are shortened so that no density or speed leaves ``(0, inf)`` in one step (at most
    90% of the way to zero), and a step that would produce a non-finite value is refused.
    Returns the last iterate and its residual ``max |rhs|``.
    """

    def F(x):
        return rhs(x, q0, r2, p)

    def body(_, x):
        f, J = F(x), jax.jacfwd(F)(x)
        dx = jnp.linalg.solve(J, -f)
        shrink = jnp.where(dx < 0.0, -0.9 * x / jnp.where(dx < 0.0, dx, -1.0), jnp.inf)
        alpha = jnp.minimum(1.0, jnp.min(shrink))
        new = x + alpha * dx
        ok = jnp.all(jnp.isfinite(new))
        return jnp.where(ok, new, x)

    x = jax.lax.fori_loop(0, iters, body, jnp.asarray(x0, dtype=float))
    return x, jnp.max(jnp.abs(F(x)))


class StationaryPoint(NamedTuple):
    state: Float[Array, "*batch 7"]
    residual: Float[Array, " *batch"]
    physical: Bool[Array, " *batch"]


def is_physical(x: Float[Array, " 7"], residual: Array, p: Params) -> Array:
    """Converged, with non-negative densities and positive speeds in segments 1-4.

    The downstream boundary density ``rho5`` (11.8) is not part of the state and is reported
    separately (:attr:`StationaryMap.boundary_ok`).
    """
    return (
        (residual < RESIDUAL_TOL)
        & jnp.all(x[:4] >= 0.0)
        & jnp.all(x[4:] > 0.0)
        & jnp.all(jnp.isfinite(x))
    )


@jax.jit
def stationary_point(
    q0: ArrayLike, r2: ArrayLike, p: Params, x0: Float[Array, " 7"] | None = None
) -> StationaryPoint:
    """The stationary state for constant ``q0, r2`` (11.1)-(11.7), Newton from ``x0``.

    ``x0`` defaults to the free-flow guess.  A point is ``physical`` when Newton converged to
    non-negative densities and positive speeds; where no such solution exists (an inflow beyond
    the road's capacity) it is reported as not physical, never silently returned as one.
    """
    start = free_flow_guess(q0, r2, p) if x0 is None else x0
    x, res = newton(q0, r2, p, start)
    return StationaryPoint(x, res, is_physical(x, res, p))


def rearranged_11_9(x: Float[Array, " 7"], q0: ArrayLike, r2: ArrayLike, p: Params) -> Array:
    """``f1 .. f7`` of (11.9)-(11.15): the stationary equations with the divisions removed.

    ``f1 .. f3`` are (11.5)-(11.7) times ``2 tau L (rho_i + kappa)`` (11.9 prints
    ``(rho1 kappa)``, read as ``(rho1 + kappa)``), ``f4 .. f7`` are (11.1)-(11.4) times
    ``L lam``.
    """
    rho1, rho2, rho3, rho4, v1, v2, v3 = (x[i] for i in range(7))
    L, tau, eta, kappa = p["L"], p["tau"], p["eta"], p["kappa"]
    v0, v4 = p["v0"], p["v4"]
    rho0 = q0 / v0

    def V(r):
        return speed_law(r, p)

    return jnp.stack(
        [
            2 * L * (rho1 + kappa) * (V(rho1) - v1)
            + tau * (rho1 + kappa) * v1 * (v0 - v2)
            - eta * (rho2 - rho0),
            2 * L * (rho2 + kappa) * (V(rho2) - v2)
            + tau * (rho2 + kappa) * v2 * (v1 - v3)
            - eta * (rho3 - rho1)
            - 2 * tau * p["delta"] * r2 * v2,
            2 * L * (rho3 + kappa) * (V(rho3) - v3)
            + tau * (rho3 + kappa) * v3 * (v2 - v4)
            - eta * (rho4 - rho2),
            q0 - rho1 * v1,
            rho1 * v1 - rho2 * v2 + r2,
            rho2 * v2 - rho3 * v3,
            rho3 * v3 - rho4 * v4,
        ]
    )


# --------------------------------------------------------------------------- Jacobians


def jacobian(x: Float[Array, " 7"], q0: ArrayLike, r2: ArrayLike, p: Params) -> Array:
    """``A = d rhs / d x`` (11.27) by ``jax.jacfwd``, in 1/h and (for mixed rows) their units."""
    return jax.jacfwd(lambda y: rhs(y, q0, r2, p))(x)


def max_real_eigenvalue(J: Float[Array, "7 7"]) -> Array:
    """Largest real part of the spectrum of ``J`` (1/h)."""
    return jnp.max(jnp.real(jnp.linalg.eigvals(J)))


def dstate_dr2(x: Float[Array, " 7"], q0: ArrayLike, r2: ArrayLike, p: Params) -> Array:
    """``dx*/dr2`` along the stationary branch by the implicit function theorem."""
    J = jacobian(x, q0, r2, p)
    f_r2 = jax.jacfwd(lambda r: rhs(x, q0, r, p))(jnp.asarray(r2, dtype=float))
    return jnp.linalg.solve(J, -f_r2)


def _entries_11_28(x, q0, r2, p, *, literal: bool):
    """The entries printed in (11.28).

    ``literal=False`` reads the printed ``tau^2 L_rs`` as ``tau 2 L_rs`` (= 2 tau L, as in
    (3.20)-(3.22), (11.5), (11.24), (11.26)) and the printed ``epsilon`` in ``A62, A66`` as the
    model's ``delta`` (as in (3.21)).  ``literal=True`` takes ``tau^2 L_rs`` as printed.
    """
    rho1, rho2, rho3, rho4, v1, v2, v3 = (x[i] for i in range(7))
    L, lam, tau, eta, kappa, delta = p["L"], p["lanes"], p["tau"], p["eta"], p["kappa"], p["delta"]
    v0, v4 = p["v0"], p["v4"]
    rho0 = q0 / v0
    Ll = L * lam
    tl = tau**2 * L if literal else 2.0 * tau * L  # the printed "tau^2 L_rs" / "tau 2 L_rs"

    def Vp(r):
        return speed_law_slope(r, p)

    return {
        (1, 1): -v1 / Ll,
        (1, 5): -rho1 / Ll,
        (2, 5): rho1 / Ll,
        (2, 1): v1 / Ll,
        (2, 2): -v2 / Ll,
        (3, 2): v2 / Ll,
        (3, 3): -v3 / Ll,
        (3, 6): rho2 / Ll,
        (3, 7): -rho3 / Ll,
        (4, 3): v3 / Ll,
        (4, 4): -v4 / Ll,
        (4, 7): rho3 / Ll,
        (5, 1): Vp(rho1) / tau + eta * (rho2 - rho0) / (tl * (rho1 + kappa) ** 2),
        (5, 2): -eta / (tl * (rho1 + kappa)),
        (5, 5): -1.0 / tau + (v0 - v2) / (2.0 * L),
        (5, 6): -v1 / (2.0 * L),
        (6, 2): Vp(rho2) / tau
        + eta * (rho3 - rho1) / (tl * (rho2 + kappa) ** 2)
        + delta * r2 * v2 / (L * (rho2 + kappa) ** 2),
        (6, 6): -1.0 / tau + (v1 - v3) / (2.0 * L) - delta * r2 / (L * (rho2 + kappa)),
        (6, 1): eta / (tl * (rho2 + kappa)),
        (6, 7): -v2 / (2.0 * L),
        (6, 3): -eta / (tl * (rho2 + kappa)),
        (6, 5): v2 / (2.0 * L),
        (7, 3): Vp(rho3) / tau + eta * (rho4 - rho2) / (tl * (rho3 + kappa) ** 2),
        (7, 6): v3 / (2.0 * L),
    }


#: the (row, column) pairs, 1-based as in the thesis, that (11.28) gives a formula for
PRINTED_11_28: tuple[tuple[int, int], ...] = (
    (1, 1), (1, 5), (2, 5), (2, 1), (2, 2), (3, 2), (3, 3), (3, 6), (3, 7), (4, 3), (4, 4),
    (4, 7), (5, 1), (5, 2), (5, 5), (5, 6), (6, 2), (6, 6), (6, 1), (6, 7), (6, 3), (6, 5),
    (7, 3), (7, 6),
)  # fmt: skip


def jacobian_11_28(
    x: Float[Array, " 7"], q0: ArrayLike, r2: ArrayLike, p: Params, *, literal: bool = False
) -> dict[tuple[int, int], Array]:
    """The hand-derived entries of (11.28) at ``x`` (1-based keys ``(row, column)``)."""
    return _entries_11_28(x, q0, r2, p, literal=literal)


def structure_11_27() -> np.ndarray:
    """The non-zero pattern marked in (11.27), as a boolean 7x7 array."""
    rows = {
        1: (1, 5),
        2: (1, 2, 5, 6),
        3: (2, 3, 6, 7),
        4: (3, 4, 7),
        5: (1, 2, 5, 6),
        6: (1, 2, 3, 5, 6, 7),
        7: (2, 3, 4, 6, 7),
    }
    s = np.zeros((7, 7), dtype=bool)
    for i, cols in rows.items():
        for j in cols:
            s[i - 1, j - 1] = True
    return s


# --------------------------------------------------------------------------- the grid


class StationaryMap(NamedTuple):
    """Stationary solutions on a ``q0 x r2`` grid (outer index ``q0``, inner ``r2``)."""

    q0: Float[Array, " nq"]
    r2: Float[Array, " nr"]
    state: Float[Array, "nq nr 7"]
    rho5: Float[Array, "nq nr"]  # from (11.8) with the sign corrected
    rho5_as_printed: Float[Array, "nq nr"]
    E_f: Float[Array, "nq nr"]
    residual: Float[Array, "nq nr"]
    physical: Bool[Array, "nq nr"]
    eigenvalues: Array  # complex, (nq, nr, 7), 1/h
    max_real_eig: Float[Array, "nq nr"]
    dEf_dr2: Float[Array, "nq nr"]

    @property
    def boundary_ok(self) -> Bool[Array, "nq nr"]:
        """Whether a non-negative ``rho5`` can hold ``v4' = 0`` (the boundary is realizable)."""
        return self.rho5 >= 0.0

    @property
    def fields(self) -> Float[Array, "nq nr 9"]:
        """``rho1..rho4, rho5, v1..v3, E_f`` stacked in the order of :data:`FIT_NAMES`."""
        s = self.state
        return jnp.concatenate(
            [s[..., :4], self.rho5[..., None], s[..., 4:], self.E_f[..., None]], -1
        )


@functools.partial(jax.jit, static_argnames="spectrum")
def stationary_grid(
    p: Params, q0s: ArrayLike = Q0_GRID, r2s: ArrayLike = R2_GRID, *, spectrum: bool = True
) -> StationaryMap:
    """Stationary map: ``vmap`` over ``q0`` of a continuation in ``r2`` (``lax.scan``).

    Each point starts Newton from its converged left neighbour (the first from the free-flow
    guess; a neighbour that did not converge is replaced by the free-flow guess).
    ``spectrum=False`` skips the eigenvalues (``NaN``), e.g. inside a controller.
    """
    q0s = jnp.asarray(q0s, dtype=float)
    r2s = jnp.asarray(r2s, dtype=float)

    def along_r2(q0):
        def step(x_prev, r2):
            start = jnp.where(jnp.all(jnp.isfinite(x_prev)), x_prev, free_flow_guess(q0, r2, p))
            x, res = newton(q0, r2, p, start)
            phys = is_physical(x, res, p)
            return jnp.where(phys, x, jnp.nan), (x, res, phys)

        _, out = jax.lax.scan(step, free_flow_guess(q0, r2s[0], p), r2s)
        return out

    xs, res, phys = jax.vmap(along_r2)(q0s)

    def point_info(x, q0, r2):
        if spectrum:
            ev = jnp.linalg.eigvals(jacobian(x, q0, r2, p))
        else:
            ev = jnp.full((7,), jnp.nan + 0j)
        dx = dstate_dr2(x, q0, r2, p)
        # d E_f / d r2 = d (rho3 v3^3) / d r2
        dE = dx[2] * x[6] ** 3 + 3.0 * x[2] * x[6] ** 2 * dx[6]
        return ev, dE

    grid = jax.vmap(jax.vmap(point_info, (0, None, 0)), (0, 0, None))
    ev, dE = grid(xs, q0s, r2s)
    return StationaryMap(
        q0=q0s,
        r2=r2s,
        state=xs,
        rho5=rho5(xs, p),
        rho5_as_printed=rho5_as_printed(xs, p),
        E_f=emission_factor(xs),
        residual=res,
        physical=phys,
        eigenvalues=ev,
        max_real_eig=jnp.max(jnp.real(ev), axis=-1),
        dEf_dr2=dE,
    )


# --------------------------------------------------------------------------- fits


class Fit(NamedTuple):
    """Two-stage cubic fit (ch. 11.1.1) of ``n`` variables.

    ``per_q0[i, k, n]``: coefficient of ``s^k`` (``s = r2/522``) of the cubic in ``r2`` fitted
    at the ``i``-th grid ``q0`` (Figs. 11.1, 11.4 upper).  ``coef[j, k, n]``: coefficient of
    ``w^j s^k`` (``w = q0/800``) after fitting each ``per_q0[:, k, n]`` by a cubic in ``q0``
    (Figs. 11.2-11.3, 11.4 lower).  Coefficients carry the units of the fitted variable.
    """

    per_q0: Float[Array, "nq 4 n"]
    coef: Float[Array, "4 4 n"]


def fit_two_stage(q0s: ArrayLike, r2s: ArrayLike, values: Float[Array, "nq nr n"]) -> Fit:
    """Least-squares cubic in ``r2`` per ``q0``, then cubic in ``q0`` of each coefficient.

    On a full grid this equals the least-squares fit with the tensor basis ``w^j s^k``.
    """
    Xr = _basis(jnp.asarray(r2s) / R2_SCALE)
    Xq = _basis(jnp.asarray(q0s) / Q0_SCALE)
    per_q0 = jnp.einsum("kr,qrn->qkn", jnp.linalg.pinv(Xr), values)
    coef = jnp.einsum("jq,qkn->jkn", jnp.linalg.pinv(Xq), per_q0)
    return Fit(per_q0, coef)


def eval_per_q0(per_q0: Float[Array, "nq 4 n"], r2: ArrayLike) -> Array:
    """The first-stage cubics at ``r2`` for every grid ``q0``: shape ``(nq, len(r2), n)``."""
    s = _basis(jnp.asarray(r2, dtype=float) / R2_SCALE)
    return jnp.einsum("rk,qkn->qrn", s, per_q0)


@jax.jit
def emission_fit(p: Params, q0s: ArrayLike = Q0_GRID, r2s: ArrayLike = R2_GRID) -> Array:
    """Coefficients ``coef[j, k]`` of the two-stage cubic fit of the stationary ``E_f``.

    This is what a controller built on model ``p`` knows (ch. 11.2, "the 3rd order polynomial
    fitting of E_f is directly calculated").  Points that are not physical are excluded by
    giving them no weight is not possible in a plain tensor fit, so they are an error upstream:
    on the thesis's grid every point is physical (see the tests).
    """
    m = stationary_grid(p, q0s, r2s, spectrum=False)
    return fit_two_stage(q0s, r2s, m.E_f[..., None]).coef[..., 0]
