"""The sampled-data closed loop: one ``lax.scan`` over controller cycles.

One cycle of length ``dt_cycle`` starting at ``t_n = t0 + n dt``:

1. the controller measures ``x_n`` and ``r_obs_n`` (the realized response to ``u_{n-1}``);
2. it computes ``u_n`` (kinematic law, RFPT, approximate inverse model);
3. ``u_n`` is held constant while the plant is integrated over ``[t_n, t_n + dt]`` with diffrax
   (``args = u_n``: a zero-order hold that never looks the input up by time);
4. the realized response to ``u_n`` at the end of the cycle is what cycle ``n+1`` sees.

Integration is a fixed number of substeps per cycle by default (:class:`FixedStep`, diffrax's
own ``solver.init``/``solver.step``; vmapped sweeps then all cost the same), or an adaptive
``diffeqsolve`` per cycle with ``throw=False`` (:class:`Adaptive`), whose result code is kept
as a failure mask.

A point whose state leaves ``bound`` or turns non-finite is marked diverged: its state,
controller state and control are frozen at the last good values, so it neither poisons a
vmapped batch nor puts NaNs into gradients.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Collection, Mapping
from typing import Any, NamedTuple

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Bool, Float, Int

from rfpt_jax.controllers import Controller, Measurement
from rfpt_jax.plant import AbstractPlant, exogenous_indices
from rfpt_jax.precision import require_x64
from rfpt_jax.signals import vector


class FixedStep(eqx.Module):
    """``substeps`` equal steps of ``solver`` per controller cycle."""

    solver: diffrax.AbstractSolver = diffrax.Tsit5()
    substeps: int = eqx.field(static=True, default=4)


class Adaptive(eqx.Module):
    """Adaptive ``diffeqsolve`` per cycle (``throw=False``), for accuracy checks."""

    solver: diffrax.AbstractSolver = diffrax.Tsit5()
    rtol: float = 1e-9
    atol: float = 1e-12
    max_steps: int = eqx.field(static=True, default=4096)


Integrator = FixedStep | Adaptive


class Trajectory(NamedTuple):
    """Every ``save_every``-th cycle: values at the cycle start ``t_n``.

    ``r_obs`` is the realized response to ``u_n`` (observed at ``t_n + dt``), so ``r_d - r_obs``
    is the thesis's response error ``e_p`` of cycle ``n``.
    """

    t: Float[Array, " T"]
    states: Float[Array, "T nx"]
    u: Float[Array, "T nu"]
    r_d: Float[Array, "T nr"]
    r: Float[Array, "T nr"]
    r_obs: Float[Array, "T nr"]
    dG: Float[Array, " T"]
    #: the controller's diagnostics (``ControlInfo.aux``, e.g. tuning weights and ``zeta``);
    #: shape ``(T, 0)`` when the controller has none
    aux: Float[Array, "T na"] | None = None


class Metrics(NamedTuple):
    """Running metrics over the window, accumulated inside the scan.

    ``sum_sq``/``max_abs``/``count``: the tracking errors.  ``max_abs_dG``: the largest
    ``|G'|`` of the controller's fixed-point iteration (NaN without one; for a vector
    iteration the induced 2-norm of its Jacobian, sufficient for contraction where below 1);
    ``noncontractive``: window cycles with ``|G'| >= 1``.  ``max_rho_dG`` and
    ``rho_noncontractive``: the same with the spectral radius of the Jacobian (the local
    convergence condition of a fixed-point iteration; :attr:`ControlInfo.rho`), equal to
    the first two for a scalar iteration.  ``chatter``: window cycles in which the ch. 8.1
    detector ``buf_n = beta buf_{n-1} + <u_{n-1}, u_n>`` is negative (the control sign
    alternating from cycle to cycle).  ``gap_final``: distance of the transformed quantity from
    the false fixed point ``-K`` at the last good cycle, relative to ``|K|``.  ``max_abs_u``:
    the largest control component.  ``sum_sq_u``: the window sum of ``|u_n|^2`` (control
    effort); ``sum_reversal``: the window sum of ``max(0, -<u_{n-1}, u_n>)``, a smooth measure
    of the cycle-to-cycle sign reversals the chattering detector counts (both are the penalties
    of :mod:`rfpt_jax.tune`).
    """

    sum_sq: Float[Array, " ne"]
    max_abs: Float[Array, " ne"]
    count: Int[Array, ""]
    diverged: Bool[Array, ""]
    diverged_at: Float[Array, ""]
    solver_failures: Int[Array, ""]
    max_abs_dG: Float[Array, ""]
    noncontractive: Int[Array, ""]
    max_rho_dG: Float[Array, ""]
    rho_noncontractive: Int[Array, ""]
    chatter: Int[Array, ""]
    gap_final: Float[Array, ""]
    max_abs_u: Float[Array, ""]
    sum_sq_u: Float[Array, ""]
    sum_reversal: Float[Array, ""]

    @property
    def rms(self) -> Float[Array, "*batch ne"]:
        """RMS of each tracking error over the window: ``inf`` for a run that diverged (the
        window's samples before it say nothing about the run), ``NaN`` for one without window
        samples; never a misleading 0.  Works on vmapped metrics (any leading batch shape)."""
        return window_rms(self.sum_sq, self.count, self.diverged)


def window_rms(sum_sq, count, diverged, xp: Any = jnp):
    """:attr:`Metrics.rms` from its three fields, in the array namespace ``xp`` (``numpy`` for
    metrics already on the host: no XLA kernels to compile)."""
    n = xp.maximum(count, 1).astype(sum_sq.dtype)
    rms = xp.sqrt(sum_sq / n[..., None])
    rms = xp.where((count == 0)[..., None], xp.nan, rms)
    return xp.where(diverged[..., None], xp.inf, rms)


#: every metric :func:`simulate` can accumulate (the default); ``sum_sq``, ``count``,
#: ``diverged``, ``diverged_at`` and ``solver_failures`` are always kept
ALL_METRICS: frozenset[str] = frozenset(Metrics._fields)
#: the metrics that are always accumulated, whatever ``metrics=`` selects
BASE_METRICS: frozenset[str] = frozenset(
    {"sum_sq", "count", "diverged", "diverged_at", "solver_failures"}
)
#: the metrics a cycle outside the window leaves unchanged (every update is gated by it)
WINDOW_METRICS: frozenset[str] = frozenset(
    {
        "sum_sq",
        "max_abs",
        "count",
        "max_abs_dG",
        "noncontractive",
        "max_rho_dG",
        "rho_noncontractive",
        "chatter",
        "max_abs_u",
        "sum_sq_u",
        "sum_reversal",
    }
)


class SimResult(NamedTuple):
    trajectory: Trajectory | None
    metrics: Metrics
    final_state: Array


ErrorFn = Callable[[Array, Array, Mapping[str, Any]], Array]


#: states up to this size are integrated component by component (see :func:`_explicit_rk`)
SPLIT_MAX = 16


def _explicit_rk(tableau, f, t0, h, n, y, exo=None):
    """``n`` steps of an explicit Runge-Kutta tableau from diffrax (e.g. ``Tsit5.tableau``).

    The stages are written out so that XLA fuses them: under ``vmap`` this is several times
    faster than calling ``solver.step`` (which also builds dense output and error estimates a
    fixed-step cycle does not use).  For an FSAL tableau the last stage is the next step's
    first, as in diffrax.

    ``exo = (indices, f_exo)`` (a tuple state only): the derivatives of those components come
    from ``f_exo(t, z)`` of those components alone instead of from ``f``, whose rows for them
    XLA then drops; under ``vmap`` they stay unbatched when ``z`` and what ``f_exo`` reads are
    (:attr:`rfpt_jax.plant.AbstractPlant.exogenous_states`).  The same tableau, so the same
    steps as integrating ``f`` whole.
    """
    a_rows = [tuple(float(v) for v in row) for row in tableau.a_lower]
    c = [float(v) for v in tableau.c]
    b = [float(v) for v in tableau.b_sol]
    fsal = bool(tableau.fsal)
    split = isinstance(y, tuple)
    if split:
        nx = len(y)
        pack = jnp.stack
        unpack = lambda v: tuple(v[i] for i in range(nx))  # noqa: E731
    else:
        pack = unpack = lambda v: v  # noqa: E731

    def fc(t, yc):
        if exo is None:
            return unpack(f(t, pack(yc)))
        idx, f_exo = exo
        z = jax.lax.optimization_barrier(tuple(yc[i] for i in idx))
        k = unpack(f(t, pack(_with(yc, idx, z))))
        dz = f_exo(t, jnp.stack(z))
        dz = jax.lax.optimization_barrier(tuple(dz[j] for j in range(len(idx))))
        return _with(k, idx, dz)

    def lin(y, terms):  # y + h * sum(a * k), componentwise on tuples
        terms = [(a, k) for a, k in terms if a != 0.0]
        if not terms:
            return y

        def one(yi, *ki):
            acc = None
            for (a, _), kk in zip(terms, ki, strict=True):
                acc = a * kk if acc is None else acc + a * kk
            return yi + h * acc

        if split:
            return tuple(one(y[i], *(k[i] for _, k in terms)) for i in range(len(y)))
        return one(y, *(k for _, k in terms))

    def step(i, carry):
        y, k0 = carry
        t = t0 + jnp.asarray(i, dtype=h.dtype) * h
        ks = [k0]
        for ci, row in zip(c, a_rows, strict=True):
            ks.append(fc(t + ci * h, lin(y, zip(row, ks, strict=False))))
        if fsal:  # y_{n+1} is the last stage's argument and f(y_{n+1}) its value
            return lin(y, zip(a_rows[-1], ks[:-1], strict=False)), ks[-1]
        y_new = lin(y, zip(b, ks, strict=False))
        return y_new, fc(t + h, y_new)

    carry = (y, fc(t0, y))
    # a loop, not a Python unroll: unrolled, XLA's CPU backend copies the whole stage chain
    # into every reader of the end state (the metrics, the guard), several times slower
    carry = jax.lax.fori_loop(0, n, step, carry)
    return carry[0]


def _unpack(x):
    """A small 1-D state as a tuple of its components, for the loop's carry.

    Under ``vmap`` a ``(batch, nx)`` carry is strided per component, which XLA's CPU backend
    does not vectorise; ``nx`` contiguous ``(batch,)`` arrays it does (and ``jnp.stack`` of
    them followed by the readers' ``x[i]`` cancels).
    """
    if x.ndim == 1 and x.shape[0] <= SPLIT_MAX:
        return tuple(x[i] for i in range(x.shape[0]))
    return x


def _all_in_bound(xs, bound):
    """Every component finite and below ``bound`` in magnitude (componentwise on a tuple, so
    no stacked copy of the state is built)."""
    parts = xs if isinstance(xs, tuple) else (xs,)
    ok = None
    for p in parts:
        good = jnp.all(jnp.isfinite(p) & (jnp.abs(p) < bound))
        ok = good if ok is None else ok & good
    return ok


def _pack(xs):
    return jnp.stack(xs) if isinstance(xs, tuple) else xs


def _with(xs, idx, values):
    """The tuple ``xs`` with its components ``idx`` replaced by ``values`` (in that order)."""
    out = list(xs)
    for i, v in zip(idx, values, strict=True):
        out[i] = v
    return tuple(out)


def _integrate_cycle(plant, integrator, params, t0, dt, xs, u, exo_idx=()):
    """The end state of one held-input cycle (in the carry's form, see :func:`_unpack`) and
    whether the solver succeeded.  ``exo_idx``: the exogenous components of a tuple state,
    integrated with ``plant.exogenous_field`` (an explicit fixed-step tableau only; any other
    integrator takes ``vector_field`` whole, which agrees with it)."""

    def f(t, y):
        return plant.vector_field(t, y, u, params["plant"])

    def f_exo(t, z):
        dz = plant.exogenous_field(t, z, params["plant"])
        return vector(dz, "plant.exogenous_field(t, z, params)", len(exo_idx))

    if isinstance(integrator, FixedStep) and isinstance(integrator.solver, diffrax.AbstractERK):
        h = dt / integrator.substeps
        exo = (exo_idx, f_exo) if exo_idx else None
        y = _explicit_rk(integrator.solver.tableau, f, t0, h, integrator.substeps, xs, exo)
        return y, jnp.asarray(True)
    y, ok = _integrate_packed(plant, integrator, params, t0, dt, _pack(xs), u)
    return (_unpack(y) if isinstance(xs, tuple) else y), ok


def _integrate_packed(plant, integrator, params, t0, dt, x, u):
    if isinstance(integrator, FixedStep):
        h = dt / integrator.substeps
        solver = integrator.solver
        term = diffrax.ODETerm(lambda t, y, args: plant.vector_field(t, y, args, params["plant"]))
        state = solver.init(term, t0, t0 + h, x, u)

        def substep(k, carry):
            y, s, ok = carry
            ta = t0 + jnp.asarray(k, dtype=h.dtype) * h
            y, _, _, s, res = solver.step(term, ta, ta + h, y, u, s, made_jump=False)
            return y, s, ok & (res == diffrax.RESULTS.successful)

        y, _, ok = jax.lax.fori_loop(0, integrator.substeps, substep, (x, state, jnp.asarray(True)))
        return y, ok
    term = diffrax.ODETerm(lambda t, y, args: plant.vector_field(t, y, args, params["plant"]))
    sol = diffrax.diffeqsolve(
        term,
        integrator.solver,
        t0,
        t0 + dt,
        dt / 16,
        x,
        args=u,
        saveat=diffrax.SaveAt(t1=True),
        stepsize_controller=diffrax.PIDController(rtol=integrator.rtol, atol=integrator.atol),
        max_steps=integrator.max_steps,
        throw=False,
    )
    return sol.ys[-1], sol.result == diffrax.RESULTS.successful


def _select(pred, a, b):
    """``jnp.where(pred, a, b)`` for a scalar ``pred`` as one ``lax.select``: ``jnp.where`` is a
    jitted wrapper, and tracing it about 20 times per loop body adds ~20 ms to every sweep's
    start-up (a cached sweep's whole start-up is ~0.5 s)."""
    a, b = jnp.asarray(a), jnp.asarray(b)
    dtype = jnp.result_type(a, b)
    shape = jnp.broadcast_shapes(a.shape, b.shape)
    a, b = (jnp.broadcast_to(v.astype(dtype), shape) for v in (a, b))
    return jax.lax.select(jnp.broadcast_to(pred, shape), a, b)


def _zero_non_finite(tree):
    return jax.tree.map(lambda g: jnp.where(jnp.isfinite(g), g, jnp.zeros_like(g)), tree)


def _cycle_step(plant, integrator, nan_safe_vjp=True, exo_idx=()):
    """One held-input cycle plus the observed response: ``step(params, t, dt, x, u) ->
    (x_new, r_obs, ok)``, with NaN-safe reverse mode unless ``nan_safe_vjp`` is false.

    When a point diverges inside a cycle its overflowed result is discarded by the guard's
    select, but the backward pass still multiplies a zero cotangent by the infinite Jacobian
    of that cycle (``0 * inf = nan``).  The custom VJP zeroes non-finite input cotangents, so a
    diverged point contributes nothing instead of NaN.  The forward computation is the same
    either way.  A ``custom_vjp`` has no forward mode: forward-mode sensitivities
    (:mod:`rfpt_jax.tune.gradient`) run with ``nan_safe_vjp=False`` and need no guard, as the
    guard's ``lax.select`` discards a diverged cycle's tangents along with its values.
    """

    def step(params, t, dt, x, u):
        x_new, ok = _integrate_cycle(plant, integrator, params, t, dt, x, u, exo_idx)
        r_obs = vector(plant.response(t + dt, _pack(x_new), u, params["plant"]), "plant.response")
        return (x_new, r_obs), ok

    def plain(params, t, dt, x, u):
        (x_new, r_obs), ok = step(params, t, dt, x, u)
        return x_new, r_obs, ok

    if not nan_safe_vjp:
        return plain
    guarded = jax.custom_vjp(plain)

    def fwd(params, t, dt, x, u):
        (x_new, r_obs), vjp, ok = jax.vjp(step, params, t, dt, x, u, has_aux=True)
        return (x_new, r_obs, ok), vjp

    def bwd(vjp, cts):
        return _zero_non_finite(vjp(cts[:2]))

    guarded.defvjp(fwd, bwd)
    return guarded


def simulate(
    plant: AbstractPlant,
    controller: Controller,
    params: Mapping[str, Any],
    initial_state: ArrayLike,
    *,
    dt_cycle: float,
    n_cycles: int,
    error_fn: ErrorFn,
    t0: float = 0.0,
    integrator: Integrator | None = None,
    window: tuple[float, float] | None = None,
    save_every: int = 1,
    save: bool = True,
    bound: float = 1e8,
    chatter_beta: float = 0.5,
    checkpoint: int = 0,
    metrics: Collection[str] | None = None,
    unroll: int = 1,
    split_state: bool = False,
    nan_safe_vjp: bool = True,
    split_window: bool = False,
    carry_from_params: bool = False,
) -> SimResult:
    """Run the closed loop for ``n_cycles`` cycles of ``dt_cycle`` seconds.

    ``params`` is the parameter pytree (``params["plant"]`` are the true plant parameters; the
    controller reads its own entries).  ``error_fn(t, x, params)`` gives the tracking errors
    whose RMS and maximum over ``window = (t_start, t_end)`` are accumulated (default: the whole
    run).  ``chatter_beta`` is the forgetting factor of the chattering detector (ch. 8.1 leaves
    it open).  With ``save=False`` only metrics are returned (a sweep's memory stays O(1) in time).
    Everything numeric may be traced; ``n_cycles``, ``save_every`` and the structure are static.

    ``checkpoint = B > 0`` (with ``save=False``) runs the cycles as a scan over segments of ``B``
    cycles, each under ``jax.checkpoint``: reverse mode then stores one carry per segment and
    recomputes a segment's cycles during the backward pass, so the memory of a gradient is
    ``O(n_cycles / B + B)`` cycles instead of ``O(n_cycles)``, for about one extra forward run
    (``B ~ sqrt(n_cycles)`` minimises it; see :func:`rfpt_jax.tune.default_checkpoint`).

    Shapes: ``initial_state`` is ``(nx,)`` with ``nx = len(plant.state_names)``; the
    controller's control is ``(nu,)`` (``nu = len(plant.input_names)``; a scalar when
    ``nu = 1``), its desired and deformed responses and ``plant.response`` are ``(nr,)`` or
    scalars; ``error_fn`` returns ``(ne,)`` or a scalar.  Scalars become shape ``(1,)``; any
    other shape raises :class:`rfpt_jax.signals.ShapeError` naming the signal.  The result's
    trajectory is ``t (T,)``, ``states (T, nx)``, ``u (T, nu)``, ``r_d, r, r_obs (T, nr)``
    with ``T = n_cycles / save_every``; ``metrics.rms`` is ``(ne,)``.

    ``metrics``: the :class:`Metrics` fields to accumulate (default: all of them); the others
    keep their initial values (``NaN`` for ``max_abs_dG``/``max_rho_dG``/``gap_final``, zeros
    otherwise) and
    cost nothing.  :data:`BASE_METRICS` (error sums, count, divergence, solver failures) are
    always kept.  ``unroll``: cycles per iteration of the cycle loop (XLA's ``unroll``; the
    results do not depend on it).  ``split_state``: carry and integrate a small state (up to
    :data:`SPLIT_MAX` components) component by component, which is faster under a wide
    ``vmap`` (contiguous batch arrays, see :func:`_unpack`) and slower for a single run or a
    narrow batch (four scalar operations for one vector one).  The arithmetic is the same but
    XLA fuses it differently, so results agree to rounding, not to the last bit (on a
    chattering or unstable point rounding differences grow, as between any two builds).  In
    this layout, with a fixed-step explicit Runge-Kutta solver, the plant's
    ``exogenous_states`` are integrated with its ``exogenous_field`` alone, so under ``vmap``
    they are one trajectory for the batch unless their initial state or a parameter they read
    is batched; each point keeps its own copy of them, which stops where the point diverges, so
    ``final_state`` and what the controller sees are the same as in the vector layout (other
    integrators take ``vector_field`` whole).
    ``split_window`` (with ``save=False`` and ``checkpoint=0``; what sweeps run): when the
    window's start, ``t0`` and ``dt_cycle`` are numbers, the cycles that start certainly
    before the window run in a loop of their own that updates none of the window's metrics
    (:data:`WINDOW_METRICS`: their updates there change nothing): the same numbers, bit for
    bit, with fewer per-point arrays written per cycle, for a second copy of the loop body to
    compile (``docs/engine.md``, issue 26).  A controller whose spectral radius is its
    ``|G'|`` (a scalar iteration) has ``max_rho_dG``/``rho_noncontractive`` copied from
    ``max_abs_dG``/``noncontractive`` after the loop instead of accumulated twice (the same
    numbers).
    ``nan_safe_vjp``: each cycle's integration carries a custom VJP that zeroes non-finite
    cotangents, so a gradient through a batch with a diverging point is not NaN
    (:func:`_cycle_step`).  The forward computation is the same without it (bit for bit), and
    under ``vmap`` it costs ~0.15 s of tracing, so the sweep, which never differentiates,
    turns it off; a gradient through ``nan_safe_vjp=False`` may be NaN where a point diverges.
    ``carry_from_params``: start every component of the loop's carry as if it were computed
    from the traced parameters (:func:`_carry_from_params`: the same values, bit for bit), so
    that ``vmap`` and ``jvp`` of the loop trace its body once per transformation instead of
    once per round of their fixpoint (what the tune's gradient passes; ``docs/engine.md``,
    issue 26).  Off by default: under a sweep's ``vmap`` a component that the fixpoint leaves
    unbatched (a flag, an exogenous trajectory) would become one more per-point array.
    """
    require_x64()
    if n_cycles <= 0 or save_every <= 0 or n_cycles % save_every:
        raise ValueError("n_cycles and save_every must be positive and save_every | n_cycles")
    if checkpoint < 0:
        raise ValueError(f"checkpoint must be a non-negative number of cycles, got {checkpoint}")
    integrator = FixedStep() if integrator is None else integrator
    nx, nu = len(plant.state_names), len(plant.input_names)
    want = ALL_METRICS if metrics is None else frozenset(metrics) | BASE_METRICS
    unknown = sorted(want - ALL_METRICS)
    if unknown:
        raise ValueError(f"unknown metrics {unknown}; known: {sorted(ALL_METRICS)}")
    if unroll < 1:
        raise ValueError(f"unroll must be a positive number of cycles, got {unroll}")
    x0 = vector(jnp.asarray(initial_state, dtype=float), "initial_state", nx)
    xs0 = _unpack(x0) if split_state else x0
    # exogenous states (per-component layout): integrated from their own field, unfrozen (see
    # below); ``xe`` is their per-point copy that freezes with the point
    exo_idx = exogenous_indices(plant) if isinstance(xs0, tuple) else ()
    step = _cycle_step(plant, integrator, nan_safe_vjp, exo_idx)
    dt = jnp.asarray(dt_cycle, dtype=float)
    t_start, t_end = (-jnp.inf, jnp.inf) if window is None else window
    u_zero = jnp.zeros(nu)
    r_obs0 = vector(plant.response(t0, x0, u_zero, params["plant"]), "plant.response(t, x, u)")
    meas0 = Measurement(jnp.asarray(t0, dtype=float), x0, r_obs0, jnp.asarray(False))
    c_state0 = controller.init(params, meas0)
    e0 = vector(error_fn(meas0.t, x0, params), "error_fn(t, x, params)")
    names = ", ".join(plant.input_names)
    metrics0 = Metrics(
        sum_sq=jnp.zeros_like(e0),
        max_abs=jnp.zeros_like(e0),
        count=jnp.asarray(0),
        diverged=jnp.asarray(False),
        diverged_at=jnp.asarray(jnp.inf),
        solver_failures=jnp.asarray(0),
        max_abs_dG=jnp.asarray(jnp.nan),
        noncontractive=jnp.asarray(0),
        max_rho_dG=jnp.asarray(jnp.nan),
        rho_noncontractive=jnp.asarray(0),
        chatter=jnp.asarray(0),
        gap_final=jnp.asarray(jnp.nan),
        max_abs_u=jnp.asarray(0.0),
        sum_sq_u=jnp.asarray(0.0),
        sum_reversal=jnp.asarray(0.0),
    )

    def frozen(xs, xe):  # the state a point has (its exogenous part frozen with it)
        return _pack(_with(xs, exo_idx, xe))

    # set while the cycle is traced: whether the controller's spectral radius is its |G'| (a
    # scalar iteration, or no radius given), so that ``max_rho_dG``/``rho_noncontractive`` are
    # copies of ``max_abs_dG``/``noncontractive`` after the loop instead of two more per-point
    # arrays the cycle writes (:func:`_copy_rho`)
    same_rho: dict[str, bool] = {}

    def cycle(n, carry, windowed=True):
        xs, xe, c_state, r_obs, started, u_prev, buf, m = carry
        x = frozen(xs, xe)
        t = t0 + jnp.asarray(n, dtype=dt.dtype) * dt
        meas = Measurement(t, x, r_obs, started)
        info, c_new = controller.update(c_state, meas, params, dt)
        info = info._replace(
            u=vector(info.u, f"the controller's control u (plant inputs: {names})", nu),
            r_d=vector(info.r_d, "the controller's desired response r_d"),
            r=vector(info.r, "the controller's response r"),
        )
        xs_new, r_obs_new, ok = step(params, t, dt, xs, info.u)
        finite = (
            _all_in_bound(xs_new, bound)
            & jnp.all(jnp.isfinite(info.u))
            & jnp.all(jnp.isfinite(r_obs_new))
        )
        alive = ~m.diverged & finite
        keep = lambda new, old: jax.tree.map(lambda a, b: _select(alive, a, b), new, old)  # noqa: E731
        xs_next, c_next, r_obs_next, u_applied = keep(
            (xs_new, c_new, r_obs_new, info.u), (xs, c_state, r_obs, u_prev)
        )
        if exo_idx:
            # the exogenous trajectory runs on for every point (a select would batch it); each
            # point's copy ``xe`` stops where the point does, so the point sees the same state
            # as in any other layout
            xe = keep(tuple(xs_new[i] for i in exo_idx), xe)
            xs_next = _with(xs_next, exo_idx, (xs_new[i] for i in exo_idx))
        e = vector(error_fn(t, x, params), "error_fn(t, x, params)", e0.shape[0])
        in_window = (t >= t_start) & (t <= t_end) & ~m.diverged
        newly_diverged = ~m.diverged & ~finite
        dG = jnp.asarray(info.dG, dtype=x.dtype)
        # a controller that gives no spectral radius: its dG (exact for a scalar iteration)
        rho = dG if info.rho is None else jnp.asarray(info.rho, dtype=x.dtype)
        if "chatter" in want:
            buf_next = _select(
                alive & started, chatter_beta * buf + jnp.sum(u_prev * u_applied), buf
            )
        else:  # the detector's buffer is only read by the chattering count
            buf_next = buf
        upd = {
            "sum_sq": lambda: m.sum_sq + _select(in_window, e * e, 0.0),
            "max_abs": lambda: _select(in_window, jnp.maximum(m.max_abs, jnp.abs(e)), m.max_abs),
            "count": lambda: m.count + in_window.astype(int),
            "diverged": lambda: m.diverged | ~finite,
            "diverged_at": lambda: _select(newly_diverged, t, m.diverged_at),
            "solver_failures": lambda: m.solver_failures + (~ok).astype(int),
            "max_abs_dG": lambda: _select(in_window, jnp.fmax(m.max_abs_dG, dG), m.max_abs_dG),
            "noncontractive": lambda: m.noncontractive + (in_window & (dG >= 1.0)).astype(int),
            "max_rho_dG": lambda: _select(in_window, jnp.fmax(m.max_rho_dG, rho), m.max_rho_dG),
            "rho_noncontractive": lambda: (
                m.rho_noncontractive + (in_window & (rho >= 1.0)).astype(int)
            ),
            "chatter": lambda: m.chatter + (in_window & (buf_next < 0.0)).astype(int),
            "gap_final": lambda: _select(alive, jnp.asarray(info.gap, dtype=x.dtype), m.gap_final),
            "max_abs_u": lambda: _select(
                in_window, jnp.maximum(m.max_abs_u, jnp.max(jnp.abs(u_applied))), m.max_abs_u
            ),
            "sum_sq_u": lambda: (
                m.sum_sq_u + _select(in_window, jnp.sum(u_applied * u_applied), 0.0)
            ),
            "sum_reversal": lambda: (
                m.sum_reversal
                + _select(in_window & started, jax.nn.relu(-jnp.sum(u_prev * u_applied)), 0.0)
            ),
        }
        # an unselected metric is carried unchanged (XLA drops it from the loop); a cycle before
        # the window (``windowed=False``) leaves the window's metrics as they are, which is
        # what their updates would do there, bit for bit (every one is gated by ``in_window``)
        active = want if windowed else want - WINDOW_METRICS
        same_rho["v"] = info.rho is None or info.rho is info.dG
        if same_rho["v"]:
            active = active - {k for k, v in RHO_COPIES.items() if v in want}
        m = Metrics(**{k: upd[k]() if k in active else getattr(m, k) for k in Metrics._fields})
        aux = jnp.zeros((0,), dtype=x.dtype) if info.aux is None else info.aux
        record = (t, x, u_applied, info.r_d, info.r, r_obs_next, dG, aux)
        carry = (xs_next, xe, c_next, r_obs_next, jnp.asarray(True), u_applied, buf_next, m)
        return carry, record

    def fix(m):
        return _copy_rho(m, want) if same_rho.get("v") else m

    xe0 = tuple(xs0[i] for i in exo_idx)
    carry0 = (xs0, xe0, c_state0, r_obs0, jnp.asarray(False), u_zero, jnp.asarray(0.0), metrics0)
    if carry_from_params:
        carry0 = _carry_from_params(carry0, params)

    if not save:
        body = lambda n, c: cycle(n, c)[0]  # noqa: E731
        if 0 < checkpoint < n_cycles:
            n_seg, rest = divmod(n_cycles, checkpoint)

            @jax.checkpoint
            def segment(c, s):
                n0 = s * checkpoint
                return _cycle_loop(0, checkpoint, lambda k, c: body(n0 + k, c), c, unroll), None

            carry, _ = jax.lax.scan(segment, carry0, jnp.arange(n_seg))
            n0 = n_seg * checkpoint
            carry = _cycle_loop(0, rest, lambda k, c: body(n0 + k, c), carry)
            return SimResult(None, fix(carry[-1]), frozen(carry[0], carry[1]))
        else:
            # the cycles certainly before the window run in a loop of their own that writes
            # none of the window's metrics (issue 26: fewer per-point arrays per cycle)
            n_pre = _cycles_before_window(t0, dt_cycle, window, n_cycles) if split_window else 0
            carry = _cycle_loop(
                0, n_pre, lambda n, c: cycle(n, c, windowed=False)[0], carry0, unroll
            )
            carry = _cycle_loop(n_pre, n_cycles, body, carry, unroll)
        return SimResult(None, fix(carry[-1]), frozen(carry[0], carry[1]))

    def block(carry, b):
        n0 = b * save_every
        carry, record = cycle(n0, carry)  # then the block's other save_every - 1 cycles
        return _cycle_loop(0, save_every - 1, lambda k, c: cycle(n0 + 1 + k, c)[0], carry), record

    carry, rec = jax.lax.scan(block, carry0, jnp.arange(n_cycles // save_every))
    traj = Trajectory(*rec)
    return SimResult(traj, fix(carry[-1]), frozen(carry[0], carry[1]))


def _cycle_loop(lower: int, upper: int, body: Callable, carry: Any, unroll: int = 1) -> Any:
    """``lax.fori_loop(lower, upper, body, carry)`` over the cycles ``lower .. upper - 1``, with
    ``unroll`` capped at their number, and no loop at all when there are none: JAX traces and
    lowers the body of a loop of no iterations all the same, and reverse mode transposes it, a
    whole extra copy of the cycle in the program (``docs/engine.md``, round 7 of issue 26).
    The bounds are static: reverse mode cannot go through a ``fori_loop`` with traced ones."""
    n = upper - lower
    if n <= 0:
        return carry
    return jax.lax.fori_loop(lower, upper, body, carry, unroll=min(unroll, n))


def _carry_from_params(carry: Any, params: Mapping[str, Any]) -> Any:
    """``carry`` with every leaf ``c`` replaced by ``select(True, c, s)``, ``s`` the sum of the
    traced floating-point leaves of ``params`` (cast to ``c``'s dtype): the value is ``c``, bit
    for bit, but ``c`` now depends on everything the parameters depend on.

    ``vmap`` and ``jvp`` of a ``scan``/``fori_loop`` decide which carry components are batched
    (have a non-zero tangent) by a fixpoint: trace the body with the initial pattern, promote
    every component whose output is batched (non-zero), and trace again until nothing changes,
    nested loops once per round of the outer one.  The closed loop's initial state, metrics
    and control do not depend on the tuned parameters, so each transformation of the tune's
    ``vmap(starts) . vmap(tangents) . jvp . vmap(scenarios)`` needed two or three rounds; with
    every component batched and differentiable from the start each needs one (the ch6 tune's
    step traced in 0.85 s of CPU instead of 1.5 s; ``docs/engine.md``, issue 26).  A
    component that is never batched (the ``started`` flag) is carried batched; unread tangents
    are dropped by XLA.  Nothing changes without traced parameters."""
    leaves = [
        v
        for v in jax.tree.leaves(params)
        if isinstance(v, jax.core.Tracer) and jnp.issubdtype(v.dtype, jnp.inexact)
    ]
    if not leaves:
        return carry
    seed = leaves[0].sum()
    for v in leaves[1:]:
        seed = seed + v.sum()
    return jax.tree.map(lambda c: _select(True, c, seed.astype(jnp.asarray(c).dtype)), carry)


def _cycles_before_window(t0, dt_cycle, window, n_cycles: int) -> int:
    """How many leading cycles start certainly before the window opens: ``floor((t_start -
    t0) / dt) - 1``, so the last of them starts at least one cycle before ``t_start`` (far
    beyond the rounding of ``t_n = t0 + n dt``); 0 without a window, or when ``t0``,
    ``dt_cycle`` or the window's start is traced, not finite, or ``dt`` is too small beside
    them for that margin to be safe.  Those cycles are outside the window whatever the
    point, so their window metrics' updates are no-ops."""
    if window is None:
        return 0
    values = (t0, dt_cycle, window[0])
    if any(isinstance(v, jax.core.Tracer) for v in values):
        return 0
    t0f, dtf, tsf = (float(v) for v in values)
    if not all(math.isfinite(v) for v in values) or dtf <= 1e-9 * max(abs(t0f), abs(tsf), 1.0):
        return 0
    return max(0, min(n_cycles, math.floor((tsf - t0f) / dtf) - 1))


#: the metrics a scalar iteration's cycle need not write: its spectral radius is its |G'|
#: (:func:`rfpt_jax.rfpt.contraction_measures`), so they equal these, bit for bit
RHO_COPIES: dict[str, str] = {"max_rho_dG": "max_abs_dG", "rho_noncontractive": "noncontractive"}


def _copy_rho(m: Metrics, want: frozenset[str]) -> Metrics:
    """``m`` with each selected :data:`RHO_COPIES` metric set to its twin (the same updates
    from the same initial value, so the same number), where the twin was accumulated."""
    return m._replace(
        **{k: getattr(m, v) for k, v in RHO_COPIES.items() if k in want and v in want}
    )
