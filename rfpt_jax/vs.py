"""VS-type stabilization of RFPT (thesis ch. 8.1) as a wrapper around any transform.

With ``H`` the wrapped transform's output (a plain G or the fuzzy-tuned blend of
:mod:`rfpt_jax.tuning`), one cycle is:

1. chattering detector: ``buf_n = beta buf_{n-1} + <u_{n-1}, u_{n-2}>`` (ch. 8.1,
   ``u^Buf_{t+1} = beta u^Buf_t + u_{t-2} u_{t-1}``); ``buf < 0`` means the sign of the output
   has been alternating from cycle to cycle;
2. while ``buf_n < 0`` the tuning is frozen (``v_zeta`` is handed to the inner transform as 0)
   and every ``A_i`` is pushed down, ``A_i := 10^(-eps) A_i`` per cycle (the wrapper keeps the
   accumulated ``log10`` shift ``s`` and hands the inner transform ``A 10^(-s)``, or
   ``logA_shift = s`` for the tuned grid); all ``A_i`` stay positive.  After the chattering
   has stopped the ``A_i`` keep their reduced values, as in the thesis;
3. saturation: ``u_n = K_vssm sigma_VS(H / K_vssm)`` with ``K >> K_vssm > 0``; the next cycle's
   iteration starts from the saturated ``u_n`` (it is the applied control), so the false fixed
   point ``-K`` lies outside the reachable range ``|u| < K_vssm``.

Choices the thesis leaves open, exposed as traced parameters of the transform's group:
``beta = 0.5`` (the detector's forgetting factor: a single sign change of a smooth control
does not make ``buf`` negative, three alternating cycles do), ``eps = 0.01`` (``A_i`` fall by
10x in 100 cycles, 0.1 s at 1 ms), and ``sigma_VS = tanh`` (``sigma(0) = 0, sigma'(0) = 1``;
static).  ``K_vssm`` is the parameter ``K_vssm``.  Without chattering (``buf >= 0`` throughout)
the wrapper differs from the inner transform only by the saturation, which is the identity to
first order for ``|H| << K_vssm``; with ``K_vssm = inf`` it is exactly the identity.

Diagnostics (:attr:`Transform.aux`): the inner transform's (if any) followed by
``(buf, s, H)``: the buffer, the accumulated shift of ``log10 A_i`` and the unsaturated output.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, NamedTuple

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike

from rfpt_jax.rfpt import Sigmoid, Transform, tanh

DEFAULTS: dict[str, float] = {"beta": 0.5, "eps": 0.01}


class VSState(NamedTuple):
    inner: Any
    prev: Array  # u_{n-1} (the applied, saturated output)
    prev2: Array  # u_{n-2}
    buf: Array
    shift: Array  # accumulated log10 shift of the A_i
    started: Array
    raw: Array  # H of the last cycle (before saturation)


def inner_params(params: Mapping[str, ArrayLike], shift: ArrayLike, frozen: ArrayLike) -> dict:
    """The inner transform's parameters with the ``A_i`` pushed down by ``10^(-shift)`` and the
    tuning frozen where ``frozen``."""
    p = dict(params)
    if "A" in p:
        p["A"] = p["A"] * 10.0 ** (-shift)
    if "logA0" in p:
        p["logA_shift"] = p.get("logA_shift", 0.0) + shift
    if "v_zeta" in p:
        p["v_zeta"] = jnp.where(frozen, 0.0, p["v_zeta"])
    return p


def stabilized(inner: Transform, sigma_vs: Sigmoid = tanh) -> Transform:
    """``inner`` wrapped by the VS-type stabilization of ch. 8.1 (see the module docstring).

    Shapes: as ``inner``; the output ``K_vssm sigma_VS(H / K_vssm)`` has the shape of ``H``.
    """

    def saturate(H, params):
        Kv = params["K_vssm"]
        finite = jnp.isfinite(Kv)
        Kf = jnp.where(finite, Kv, 1.0)
        return jnp.where(finite, Kf * sigma_vs(H / Kf), H)

    def param(params, name):
        return params.get(name, DEFAULTS[name])

    def init(shape: tuple[int, ...] = ()) -> VSState:
        z = jnp.zeros(shape)
        return VSState(
            inner.init(shape), z, z, jnp.asarray(0.0), jnp.asarray(0.0), jnp.asarray(False), z
        )

    def update(state: VSState, target, observed, params):
        buf = param(params, "beta") * state.buf + jnp.sum(state.prev * state.prev2)
        chattering = buf < 0.0
        shift = state.shift + jnp.where(chattering, param(params, "eps"), 0.0)
        p = inner_params(params, shift, chattering)
        inner_state = state.inner._replace(prev=state.prev)
        H, inner_state = inner.update(inner_state, target, observed, p)
        u = saturate(H, params)
        inner_state = inner_state._replace(prev=u)
        new = VSState(inner_state, u, state.prev, buf, shift, jnp.asarray(True), H)
        return u, new

    def step(prev, target, observed, params, state: VSState | None = None):
        """The saturated inner map with the ``A_i`` pushed down by the shift ``state`` had
        reached (none without a state) and the inner transform at its own state."""
        if state is None:
            return saturate(inner.step(prev, target, observed, params), params)
        p = inner_params(params, state.shift, jnp.asarray(True))
        return saturate(inner.step(prev, target, observed, p, state=state.inner), params)

    def aux(state: VSState) -> Array:
        own = jnp.stack([state.buf, state.shift, jnp.sum(state.raw)])
        if inner.aux is None:
            return own
        return jnp.concatenate([inner.aux(state.inner), own])

    return Transform(init, update, step, inner.gap, aux)


def detector(u: ArrayLike, beta: float = DEFAULTS["beta"]) -> Array:
    """The buffer ``buf_n`` of a whole control sequence ``u`` (shape ``(T,)`` or ``(T, nu)``),
    as :func:`stabilized` computes it before cycle ``n`` (``buf_0 = buf_1 = 0``)."""
    u = jnp.reshape(jnp.asarray(u, dtype=float), (len(u), -1))
    prods = jnp.concatenate([jnp.zeros(2), jnp.sum(u[1:-1] * u[:-2], axis=1)])
    out = []
    b = jnp.asarray(0.0)
    for n in range(len(u)):
        b = beta * b + prods[n]
        out.append(b)
    return jnp.stack(out)
