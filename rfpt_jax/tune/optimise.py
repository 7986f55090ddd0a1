"""Gradient descent through the loop: every start optimised at once (``vmap``), stopped
starts reported, and the cost of one gradient (:func:`gradient_cost`)."""

from __future__ import annotations

import resource
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax

from rfpt_jax.compile_cache import gc_paused
from rfpt_jax.tune.config import TuneConfig
from rfpt_jax.tune.problem import Problem
from rfpt_jax.usercode import traced

#: rounds of redrawing the random starts whose objective or gradient is not finite at the
#: drawn point (:func:`optimise`)
MAX_REDRAWS = 20


def initial_points(
    cfg: TuneConfig, theta0: Mapping[str, Any], rng: np.random.Generator | None = None
) -> dict[str, Any]:
    """``starts`` points stacked on a leading axis: ``theta0`` first, then random ones (from
    ``rng``, default ``numpy.random.default_rng(cfg.seed)``)."""
    rng = np.random.default_rng(cfg.seed) if rng is None else rng
    return _draw(cfg, theta0, cfg.starts - 1, rng, first=True)


def _draw(cfg: TuneConfig, theta0: Mapping[str, Any], k: int, rng, first: bool) -> dict:
    """``k`` random points (uniform in the box of ``z``, or ``theta0`` plus a normal of
    ``spread``), stacked, after ``theta0`` itself when ``first``."""
    out = {}
    for p in cfg.params:
        zb = p.z_bounds()

        def draw(z0, zb=zb):
            z0 = np.asarray(z0)
            rows = [z0] if first else []
            for _ in range(k):
                if zb is not None:
                    rows.append(rng.uniform(zb[0], zb[1], size=z0.shape))
                else:
                    rows.append(z0 + cfg.spread * rng.standard_normal(z0.shape))
            return np.stack(rows)  # host arrays: no XLA kernel to compile for them

        out[p.name] = jax.tree.map(draw, theta0[p.name])
    return out


def _redraw(cfg: TuneConfig, theta0: Mapping[str, Any], theta: Any, rows: list[int], rng) -> Any:
    """``theta`` (stacked) with the starts ``rows`` replaced by fresh random points."""
    fresh = _draw(cfg, theta0, len(rows), rng, first=False)
    idx = np.asarray(rows)

    def put(v, f):
        v = np.array(v)  # a copy, on the host
        v[idx] = f
        return v

    return jax.tree.map(put, dict(theta), fresh)


def make_optimizer(cfg: TuneConfig):

    opt = getattr(optax, cfg.optimizer)(cfg.learning_rate)
    if cfg.clip is not None:
        opt = optax.chain(optax.clip_by_global_norm(cfg.clip), opt)
    return opt


def project(cfg: TuneConfig, theta: Mapping[str, Any]) -> dict[str, Any]:
    """``theta`` clipped onto the box of each parameter's bounds (in ``z``)."""
    out = dict(theta)
    for p in cfg.params:
        zb = p.z_bounds()
        if zb is not None:
            out[p.name] = jax.tree.map(lambda z, zb=zb: jnp.clip(z, zb[0], zb[1]), out[p.name])
    return out


@dataclass
class TuneResult:
    """What :func:`optimise` found, per start (leading axis) and overall."""

    history: np.ndarray  # (steps + 1, starts): objective before each step, then the final one
    initial_theta: dict[str, Any]  # the starting points (stacked)
    best_theta: dict[str, Any]  # per start, the point with the lowest finite objective seen
    best_objective: np.ndarray  # (starts,)
    initial_objective: np.ndarray  # (starts,)
    status: list[str]
    stopped_at: list[int | None]
    step_s: float  # wall time of one optimisation step (value, gradient, update), all starts
    compile_s: float  # wall time of tracing, lowering and compiling the step (or loading it)
    compile_cpu_s: float | None = None  # the same in CPU time of the process (steadier)
    #: per start, how many times its random point was redrawn (non-finite objective or
    #: gradient there); always 0 for the config's ``init`` and for points passed in
    redraws: list[int] | None = None
    #: the compiled optimisation step and the arguments of its first call (the starts, their
    #: optimiser state), which :func:`gradient_cost` times instead of compiling the gradient
    #: a second time
    step_program: Any = field(default=None, repr=False, compare=False)
    step_args: tuple = field(default=(), repr=False, compare=False)
    #: the compiled :attr:`Problem.evaluate` (and heuristic) programs, by :func:`evaluator`
    programs: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)


def _finite_tree(tree) -> jax.Array:
    leaves = [jnp.all(jnp.isfinite(v), axis=tuple(range(1, v.ndim))) for v in jax.tree.leaves(tree)]
    return jnp.all(jnp.stack(leaves), axis=0)


def optimise(
    problem: Problem, log: Callable[[str], None] | None = None, theta: Any = None
) -> TuneResult:
    """Run the configured optimiser from every start (``vmap`` ped); ``theta`` (stacked
    starts in ``z``) defaults to :func:`initial_points`.

    A random start (not the config's ``init``, and only when ``theta`` is not given) whose
    objective or gradient is not finite at its drawn point is redrawn from the same
    distribution, up to :data:`MAX_REDRAWS` times: such a point (a diverging run, or
    sensitivities that overflow where the loop is barely stable) has no descent direction to
    follow, and a start is there to sample the basins of the optimum.  A start still
    non-finite after that is stopped at step 0 and reported.

    Under ``[uncertainty]`` step ``k`` averages over its own draws (:mod:`.sampling`); the
    probe at the starts and the final evaluation use the draws of step 0.  With fixed draws
    each start keeps the point of its lowest objective, as without; with ``resample`` the
    objective of different steps is of different plants, so a low one may be a lucky draw:
    each start keeps its last point whose objective and gradient were finite, and its
    ``best_objective`` is re-evaluated there on the draws of step 0.
    """
    cfg = problem.config
    opt = make_optimizer(cfg)
    rng = np.random.default_rng(cfg.seed)
    drawn = theta is None
    theta = initial_points(cfg, problem.theta0, rng) if theta is None else theta
    n = jax.tree.leaves(theta)[0].shape[0]
    init_state = jax.jit(jax.vmap(opt.init))  # one small program, not one per operation
    state = init_state(theta)
    # each start's objective is divided by its value at the start, so that step sizes do not
    # depend on the error's units (Adam's eps = 1e-8 would otherwise swamp a J ~ 1e-10)
    value_and_grad = jax.vmap(problem.value_and_grad, in_axes=(0, 0, None))
    unc = cfg.uncertainty
    stream = None if unc is None else unc.training()
    draws0 = None if stream is None else jnp.asarray(next(stream))
    resampling = unc is not None and unc.resample

    def step(theta, state, active, scale, draws):

        value, grad = value_and_grad(theta, scale, draws)
        value = value * scale
        ok = jnp.isfinite(value) & _finite_tree(grad)
        with jax.numpy_dtype_promotion("standard"):  # optax's int32 step counters
            upd, new_state = jax.vmap(opt.update)(grad, state, theta)
        new_theta = project(cfg, optax.apply_updates(theta, upd))
        go = active & ok

        def pick(new, old):
            shape = (-1,) + (1,) * (new.ndim - 1)
            return jnp.where(jnp.reshape(go, shape), new, old)

        theta_out = jax.tree.map(pick, new_theta, theta)
        state_out = jax.tree.map(pick, new_state, state)
        return value, ok, theta_out, state_out

    t0 = time.perf_counter()
    active = np.ones((n,), dtype=bool)
    unit = np.ones((n,))
    # one program for everything: the first evaluation (scale 1) gives J at the starts, the
    # last one J at the final points (its update is discarded)
    c0 = time.process_time()
    # the user's plant and functions are traced here; the collector paused, as in rfpt run
    with traced("tuning objective"), gc_paused():
        step_c = jax.jit(step).lower(theta, state, active, unit, draws0).compile()
    compile_s = time.perf_counter() - t0
    compile_cpu_s = time.process_time() - c0

    def probe(theta):
        value, ok, _, _ = step_c(theta, state, active, unit, draws0)
        return np.asarray(value), np.asarray(ok)

    j0, ok0 = probe(theta)
    redraws = [0] * n
    for _ in range(MAX_REDRAWS if drawn else 0):
        bad = [s for s in range(1, n) if not ok0[s]]
        if not bad:
            break
        theta = _redraw(cfg, problem.theta0, theta, bad, rng)
        for s in bad:
            redraws[s] += 1
        j0, ok0 = probe(theta)
    if log is not None:
        for s in range(n):
            if redraws[s]:
                log(f"start {s}: redrawn {redraws[s]} time(s) (non-finite objective or gradient)")
    state = init_state(theta)
    theta_init = jax.tree.map(np.asarray, theta)
    scale = np.where(np.isfinite(j0) & (j0 > 0), j0, 1.0)
    first_call = (theta, state, active, scale, draws0)  # the draws of step 0 under [uncertainty]

    history = np.full((cfg.steps + 1, n), np.nan)
    best_obj = np.full(n, np.inf)
    best_theta = jax.tree.map(np.asarray, theta)
    status = ["running"] * n
    stopped: list[int | None] = [None] * n
    t_steps = 0.0
    for k in range(cfg.steps):
        draws = draws0 if stream is None or k == 0 else jnp.asarray(next(stream))
        t1 = time.perf_counter()
        value, ok, new_theta, state = jax.block_until_ready(
            step_c(theta, state, active, scale, draws)
        )
        t_steps += time.perf_counter() - t1
        value, ok = np.asarray(value), np.asarray(ok)
        ran = np.asarray(active)  # the starts this step moved (the others stopped before it)
        history[k] = np.where(ran, value, np.nan)
        # a finite objective counts even where its gradient is not (the start stops there);
        # resampling: the last point with a finite objective and gradient (the iterate)
        if resampling:
            improved = ran & ok
        else:
            improved = ran & np.isfinite(value) & (value < best_obj)
        best_obj = np.where(improved, value, best_obj)
        best_theta = _where_rows(improved, theta, best_theta)
        for s in range(n):
            if status[s] == "running" and not ok[s]:
                status[s] = "diverged" if not np.isfinite(value[s]) else "non-finite gradient"
                stopped[s] = k
        active = active & ok
        theta = new_theta
        if log is not None and (k % max(1, cfg.steps // 10) == 0 or k == cfg.steps - 1):
            log(f"step {k:4d}: objective " + _objectives(history[k], ran))
        if not bool(np.any(np.asarray(active))):
            break
    final = np.asarray(step_c(theta, state, active, scale, draws0)[0])
    history[cfg.steps] = np.where(np.asarray(active), final, np.nan)
    if resampling:  # the final iterate where finite, each start's J on the draws of step 0
        fin = np.asarray(active) & np.isfinite(final)
        best_theta = _where_rows(fin, theta, best_theta)
        best_obj = probe(jax.tree.map(jnp.asarray, best_theta))[0]
        best_obj = np.where(np.isfinite(best_obj), best_obj, np.inf)
    else:
        fin = np.asarray(active) & np.isfinite(final) & (final < best_obj)
        best_obj = np.where(fin, final, best_obj)
        best_theta = _where_rows(fin, theta, best_theta)
    status = ["finished" if s == "running" else s for s in status]
    steps_run = max(1, int(np.sum(np.any(np.isfinite(history[:-1]), axis=1))))
    return TuneResult(
        history=history,
        initial_theta=theta_init,
        best_theta=best_theta,
        best_objective=best_obj,
        initial_objective=history[0].copy(),
        status=status,
        stopped_at=stopped,
        step_s=t_steps / steps_run,
        compile_s=compile_s,
        compile_cpu_s=compile_cpu_s,
        redraws=redraws,
        step_program=step_c,
        step_args=first_call,
    )


def _where_rows(mask: np.ndarray, new: Any, old: Any) -> Any:
    """Per start (leading axis): ``new`` where ``mask``, else ``old`` (numpy)."""
    return jax.tree.map(
        lambda n, o: np.where(mask.reshape((-1,) + (1,) * (o.ndim - 1)), np.asarray(n), o),
        new,
        old,
    )


def start(theta: Mapping[str, Any], s: int) -> dict[str, Any]:
    """Start ``s`` of a stacked ``theta``."""
    return jax.tree.map(lambda v: np.asarray(v)[s], dict(theta))


# ------------------------------------------------------------------------- evaluation


def evaluator(problem: Problem, result: TuneResult, heuristic: bool = False) -> Any:
    """The compiled :attr:`Problem.evaluate` (``heuristic``: :attr:`Problem.heuristic_evaluate`)
    for stacked points of the tune's shape (as many as its starts), compiled on first use and
    kept in ``result.programs``: the forward run :func:`gradient_cost` times, and every ``J``
    and RMS table the report gives, are this one program."""
    key = "heuristic" if heuristic else "evaluate"
    program = result.programs.get(key)
    if program is None:
        fn = problem.heuristic_evaluate if heuristic else problem.evaluate
        if fn is None:
            raise ValueError(f"this problem has no {key} program (it has [uncertainty])")
        theta = dict(result.initial_theta)  # host arrays (stacked starts)
        with traced("tuning objective"), gc_paused():
            program = jax.jit(fn).lower(theta).compile()
        result.programs[key] = program
    return program


def evaluate_points(
    problem: Problem, result: TuneResult, points: list[Mapping[str, Any]], heuristic: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """``(J (k,), RMS (k, scenarios, errors))`` at ``k`` single points (unstacked ``theta``),
    through :func:`evaluator`'s program, as many points per call as the tune has starts."""
    program = evaluator(problem, result, heuristic)
    n = jax.tree.leaves(dict(result.initial_theta))[0].shape[0]
    js, rms = [], []
    for i in range(0, len(points), n):
        chunk = list(points[i : i + n])
        rows = chunk + [chunk[0]] * (n - len(chunk))  # padded with a repeat, then dropped
        stacked = jax.tree.map(lambda *v: np.stack([np.asarray(x) for x in v]), *rows)
        j, r = program(stacked)
        js.append(np.asarray(j)[: len(chunk)])
        rms.append(np.asarray(r)[: len(chunk)])
    return np.concatenate(js), np.concatenate(rms)


# ------------------------------------------------------------------------------ cost


def gradient_cost(
    problem: Problem, repeats: int = 3, result: TuneResult | None = None
) -> dict[str, Any]:
    """Wall time of one gradient (value and gradient, in the problem's mode) relative to one
    forward run of the objective (the plain loop: no checkpointing, no custom VJP), and XLA's
    temporary memory of each, with the checkpoint segment used.

    Without ``result``: one start (``theta0``), all scenarios, each program compiled here.
    With the ``result`` of :func:`optimise`: its own compiled step (value, gradient and
    optimiser update of every start; the update is a few vector operations) against a forward
    run of the same starts, so the tune compiles its gradient once (issue 26); times are per
    start (``starts_timed``), temporary memory that of the whole programs (every start)."""
    if result is None or result.step_program is None:
        theta, n = problem.theta0, 1
        fwd = jax.jit(problem.forward_objective).lower(theta).compile()
        grad = jax.jit(problem.value_and_grad).lower(theta, 1.0).compile()
        grad_args: tuple = (theta, 1.0)
    else:
        grad, grad_args = result.step_program, result.step_args
        theta = grad_args[0]
        n = jax.tree.leaves(theta)[0].shape[0]
        if problem.evaluate is not None:  # J and the RMS table: the report's program too
            fwd = evaluator(problem, result)
        else:
            fwd = jax.jit(jax.vmap(problem.forward_objective)).lower(theta).compile()

    def best(f, *args):
        jax.block_until_ready(f(*args))
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            jax.block_until_ready(f(*args))
            times.append(time.perf_counter() - t0)
        return min(times) / n

    tf, tg = best(fwd, theta), best(grad, *grad_args)
    return {
        "gradient_mode": problem.gradient,
        "forward_s": tf,
        "gradient_s": tg,
        "gradient_over_forward": tg / tf,
        "forward_temp_bytes": _temp_bytes(fwd),
        "gradient_temp_bytes": _temp_bytes(grad),
        "starts_timed": n,
        "checkpoint_cycles": problem.config.checkpoint if problem.gradient == "reverse" else 0,
        "n_cycles": problem.config.n_cycles,
        "n_params": problem.config.n_params,
        "scenarios": len(problem.config.scenarios),
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }


def _temp_bytes(compiled) -> int | None:
    try:
        m = compiled.memory_analysis()
    except Exception:  # noqa: BLE001 - not every backend reports it
        return None
    return None if m is None else int(m.temp_size_in_bytes)


def _objectives(values: np.ndarray, ran: np.ndarray) -> str:
    """One step's objective per start for the log: ``stopped`` for a start that stopped at an
    earlier step (its history holds NaN there), the number otherwise (``nan`` only for a start
    whose objective diverged at this step).  Shapes: ``values`` and ``ran`` ``(starts,)``."""
    return " ".join(
        f"{v:.4e}" if r else f"{'stopped':>10}" for v, r in zip(values, ran, strict=True)
    )
