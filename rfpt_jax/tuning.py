"""Fuzzy-like tuning of RFPT's parameter ``A`` (thesis ch. 7.1, eqs. 7.1-7.4).

Instead of one ``A`` the controller keeps ``m`` values ``A_i`` and computes every candidate
``x_i = G(x_{n-1}; A_i)`` from the *same* previous output ``x_{n-1}``; the output is the
centre-of-gravity blend (7.1)-(7.2)

    H = sum_i w_i x_i,   w~_i = 1 / (varsigma^2 + (i Delta - zeta)^2)   (7.3),
    w_i = w~_i / sum_j w~_j                                             (7.4).

The centre ``zeta`` moves every cycle with ``zeta' = +-v_zeta``.  The sign rule of ch. 7.1
("if a given zeta' causes the sum of the absolute response error to decrease within five
control steps it is kept, otherwise its sign is changed") is implemented block-wise: the
controller sums ``||observed - target||`` over blocks of ``window = 5`` cycles; at the end of a
block the sign is kept if the block's sum is below the previous block's, and flipped otherwise
(the first block only sets the reference).

Parameters (traced, under the transform's group in ``params["rfpt"]``): ``B``, ``K`` as for the
plain transform; ``logA0`` and ``dlogA`` give the grid ``A_i = 10^(logA0 + i dlogA)``
(ch. 7: ``10^(-8 + 0.4 i)``, ch. 8: ``10^(-3 + 0.05 i)``); ``Delta``, ``varsigma`` (``ς``),
``v_zeta`` (per second) and ``zeta0`` (the initial centre).  The number ``m`` of ``A_i`` and the
cycle time ``dt`` are static arguments of :func:`tuned`.  An optional ``logA_shift`` (default 0)
is subtracted from every ``log10 A_i``: it is how :mod:`rfpt_jax.vs` pushes the ``A_i`` down.

**ζ at the ends of the grid.**  The text lets ``zeta`` move freely (ch. 8's opening: the
function "gets far from values log10 A_i"), but once it is past the grid ``[0, (m-1) Delta]``
the weights (7.3) flatten towards uniform and the tuning no longer selects anything.  The traced
``zeta_ends`` says what happens at the ends: ``0`` (default) free, ``1`` saturate (``zeta`` is
clipped to the grid and waits there until the sign rule turns it back), ``2`` reflect (``zeta``
bounces back into the grid and its direction ``zeta'`` turns inwards).  A ζ schedule (below)
is clipped to the grid under both 1 and 2.  (A traced value cannot be checked at the edge:
below 0.5 reads as free, below 1.5 as saturate, anything else as reflect.)

**A ζ schedule instead of the sign rule.**  With ``zeta_schedule = 1`` (traced; default 0, the
sign rule) the centre follows a piecewise-linear trajectory: ``zeta_knots`` (a list of ``N``
values) at ``N`` equally spaced times from 0 to ``zeta_t1`` seconds, held at the last knot after
``zeta_t1``.  This is what :mod:`rfpt_jax.tune` optimises by gradient descent through the closed
loop (the sign rule has no useful gradient).  The schedule is followed regardless of the VS
wrapper's freeze (which only stops the sign rule).  Without ``zeta_knots`` in the group only the
sign rule exists.

The weights and ``zeta`` of each cycle are the transform's diagnostics (:attr:`Transform.aux`
gives ``(w_0, ..., w_{m-1}, zeta)``), which the controllers put into the trajectory.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike

from rfpt_jax.rfpt import Transform


class TunedState(NamedTuple):
    """State of the tuned transform.

    ``prev``/``started`` as in :class:`rfpt_jax.rfpt.RFPTState`; ``zeta`` the centre of the
    membership function, ``direction`` the sign of ``zeta'``; ``block_sum`` the error summed
    over the current block of ``count`` cycles, ``last_sum`` the previous block's (``inf``
    before the first); ``weights`` and ``zeta_used`` the weights and centre of the last output.
    """

    prev: Array
    started: Array
    zeta: Array
    direction: Array
    block_sum: Array
    last_sum: Array
    count: Array
    weights: Array
    zeta_used: Array
    cycle: Array  # cycles since the start (the time of the schedule is ``cycle * dt``)


def weights(zeta: ArrayLike, varsigma: ArrayLike, Delta: ArrayLike, m: int) -> Array:
    """Normalized weights (7.3)-(7.4) of the ``m`` candidates for centre ``zeta``."""
    i = jnp.arange(m).astype(jnp.result_type(float))
    w = 1.0 / (varsigma**2 + (i * Delta - zeta) ** 2)
    return w / jnp.sum(w)


def a_grid(params: Mapping[str, ArrayLike], m: int) -> Array:
    """``A_i = 10^(logA0 + i dlogA - logA_shift)``, ``i = 0..m-1``."""
    i = jnp.arange(m).astype(jnp.result_type(float))
    shift = params.get("logA_shift", 0.0)
    return 10.0 ** (params["logA0"] + i * params["dlogA"] - shift)


def scheduled_zeta(t: ArrayLike, params: Mapping[str, ArrayLike]) -> Array:
    """The ζ schedule at time ``t``: linear between ``zeta_knots`` placed at equal spacing on
    ``[0, zeta_t1]``, constant outside."""
    knots = jnp.atleast_1d(jnp.asarray(params["zeta_knots"], dtype=float))
    times = jnp.linspace(0.0, 1.0, knots.shape[0]) * params["zeta_t1"]
    return jnp.interp(t, times, knots)


ZETA_FREE, ZETA_SATURATE, ZETA_REFLECT = 0.0, 1.0, 2.0  # the values of ``zeta_ends``


def bounded_zeta(
    zeta: ArrayLike, direction: ArrayLike, params: Mapping[str, ArrayLike], m: int
) -> tuple[Array, Array]:
    """``(zeta, direction)`` after the ``zeta_ends`` rule on the grid ``[0, (m-1) Delta]``
    (module docstring): unchanged when free, clipped when saturating, mirrored back into the
    grid with the direction turned inwards when reflecting."""
    ends = params.get("zeta_ends", ZETA_FREE)
    hi = (m - 1) * params["Delta"]
    clipped = jnp.clip(zeta, 0.0, hi)
    mirrored = jnp.clip(jnp.where(zeta > hi, 2.0 * hi - zeta, jnp.abs(zeta)), 0.0, hi)
    outside = (zeta < 0.0) | (zeta > hi)
    reflect = ends > 1.5
    bounded = jnp.where(ends < 0.5, zeta, jnp.where(reflect, mirrored, clipped))
    inwards = jnp.where(zeta > hi, -1.0, 1.0)
    return bounded, jnp.where(reflect & outside, inwards, direction)


def tuned(inner: Transform, m: int, dt: float, window: int = 5) -> Transform:
    """The fuzzy-tuned version of ``inner`` (any of ``rfpt.g1/g2/g3/vector``) with ``m`` A_i.

    ``inner`` is used only through its stateless ``step`` and its ``gap``; with ``m = 1`` the
    output equals the plain transform's with ``A = 10^logA0`` (the single weight is 1).

    Shapes: as ``inner`` (a transformed quantity of shape ``(n,)``); ``aux`` of the state is
    ``(m + 1,)``: the ``m`` weights and ``zeta``.
    """
    if m < 1 or window < 1:
        raise ValueError("m and window must be positive")

    def candidates(prev, target, observed, params):
        A = a_grid(params, m)
        base = {"A": 0.0, "B": params["B"], "K": params["K"]}
        return jax.vmap(lambda a: inner.step(prev, target, observed, base | {"A": a}))(A)

    def blend(xs, w):
        return jnp.tensordot(w, xs, axes=1)

    def step(prev, target, observed, params, state: TunedState | None = None):
        """One step of the blend at the centre ``state`` used (for ``G'``; ``zeta0`` without a
        state or before the first output).  The ``A_i`` are those of ``params`` (the VS wrapper
        hands in its ``logA_shift``)."""
        zeta = params["zeta0"]
        if state is not None:
            zeta = jnp.where(jnp.isnan(state.zeta_used), zeta, state.zeta_used)
        w = weights(zeta, params["varsigma"], params["Delta"], m)
        return blend(candidates(prev, target, observed, params), w)

    def init(shape: tuple[int, ...] = ()) -> TunedState:
        return TunedState(
            prev=jnp.zeros(shape),
            started=jnp.asarray(False),
            zeta=jnp.asarray(jnp.nan),  # set from params on the first update
            direction=jnp.asarray(1.0),
            block_sum=jnp.asarray(0.0),
            last_sum=jnp.asarray(jnp.inf),
            count=jnp.asarray(0),
            weights=jnp.full((m,), 1.0 / m),
            zeta_used=jnp.asarray(jnp.nan),
            cycle=jnp.asarray(0.0),
        )

    def update(state: TunedState, target, observed, params):
        zeta = jnp.where(jnp.isnan(state.zeta), params["zeta0"], state.zeta)
        zeta_rule = zeta
        if "zeta_knots" in params:  # structural: the group carries a schedule
            on = params.get("zeta_schedule", 0.0) > 0.5
            sched = scheduled_zeta(state.cycle * dt, params)
            free = params.get("zeta_ends", ZETA_FREE) < 0.5
            sched = jnp.where(free, sched, jnp.clip(sched, 0.0, (m - 1) * params["Delta"]))
            zeta = jnp.where(on, sched, zeta)
        w = weights(zeta, params["varsigma"], params["Delta"], m)
        moved = blend(candidates(state.prev, target, observed, params), w)
        out = jnp.where(state.started, moved, target)
        # the five-step sign rule (only once a response to a transformed value exists)
        h = observed - target
        err = jnp.where(state.started, jnp.sqrt(jnp.sum(h * h) + 1e-300), 0.0)
        block_sum = state.block_sum + err
        count = state.count + state.started.astype(state.count.dtype)
        full = count >= window
        better = block_sum < state.last_sum
        direction = jnp.where(full & ~better, -state.direction, state.direction)
        last_sum = jnp.where(full, block_sum, state.last_sum)
        block_sum = jnp.where(full, 0.0, block_sum)
        count = jnp.where(full, 0, count)
        zeta_next, direction = bounded_zeta(
            zeta_rule + state.direction * params["v_zeta"] * dt, direction, params, m
        )
        new = TunedState(
            prev=out,
            started=jnp.asarray(True),
            zeta=zeta_next,
            direction=direction,
            block_sum=block_sum,
            last_sum=last_sum,
            count=count,
            weights=w,
            zeta_used=zeta,
            cycle=state.cycle + 1.0,
        )
        return out, new

    def aux(state: TunedState) -> Array:
        """``(w_0..w_{m-1}, zeta)`` of the last output (``zeta`` the centre it used)."""
        return jnp.concatenate([state.weights, jnp.reshape(state.zeta_used, (1,))])

    return Transform(init, update, step, inner.gap, aux)
