"""What an experiment is, and how one is run into a summary.

An :class:`Experiment` bundles a plant, a default parameter tree (traced numbers), static
settings (cycle time, horizon, substeps), named controllers and the chapter's claims.
:func:`run_experiment` simulates every controller and returns the per-controller metrics and
trajectories; :func:`summary` turns them into the ``summary.json`` schema.

**Cases.**  A chapter often runs its controllers under several conditions (ch. 5: with and
without disturbance, with noise and filters; ch. 5.3: two feedback gains).  An experiment may
declare them as :class:`Case` s: a name, a label, parameter overrides (dotted paths) applied on
top of the run's parameters, and the controllers that run in that case.  Without cases an
experiment runs each controller once and the summary is ``controllers.<C>.<metric>``; with
cases every (controller, case) pair the cases name is run and the summary is
``controllers.<C>.cases.<case>.<metric>``, with the cases themselves under ``cases``.  A run's
key is ``C`` without cases and ``C/case`` with them (figure rows, ``trajectories.npz``).
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from collections.abc import Callable, Collection, Iterator, Mapping, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from rfpt_jax.chatter import summarize
from rfpt_jax.compile_cache import gc_paused
from rfpt_jax.controllers import Controller
from rfpt_jax.experiments.wording import parse_rule, rule_holds, thesis_rule
from rfpt_jax.loop import FixedStep, SimResult, simulate
from rfpt_jax.params import as_arrays, set_path
from rfpt_jax.plant import AbstractPlant
from rfpt_jax.stability import DEFAULT_TOLERANCE, class_rms, classify
from rfpt_jax.usercode import traced

#: the most cycles one trajectory may run (1e8 cycles are about 10 minutes of one jitted
#: trajectory on one CPU core); a longer horizon or a tinier cycle is almost always a typo
MAX_CYCLES = 10**8


@dataclass(frozen=True)
class Settings:
    """Static run settings (changing them recompiles)."""

    dt_cycle: float
    horizon: float
    window_start: float
    substeps: int = 2
    save_every: int = 1

    @property
    def n_cycles(self) -> int:
        return int(round(self.horizon / self.dt_cycle))

    @property
    def window(self) -> tuple[float, float]:
        return (self.window_start, self.horizon)

    def validate(self) -> None:
        for name in ("dt_cycle", "horizon"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number of seconds, got {v!r}")
        if not (math.isfinite(self.window_start) and self.window_start >= 0):
            raise ValueError(f"window_start must be a non-negative number, got {self.window_start}")
        if self.substeps < 1 or self.save_every < 1:
            raise ValueError("substeps and save_every must be positive integers")
        if self.horizon / self.dt_cycle > MAX_CYCLES:
            raise ValueError(
                f"horizon {self.horizon:g} s at dt_cycle {self.dt_cycle:g} s is "
                f"{self.horizon / self.dt_cycle:.3g} cycles, more than the limit of "
                f"{MAX_CYCLES:.0e} per trajectory"
            )
        if self.n_cycles < 1:
            raise ValueError(
                f"horizon {self.horizon} s is shorter than one cycle ({self.dt_cycle} s)"
            )
        if abs(self.n_cycles * self.dt_cycle - self.horizon) > 1e-9 * self.horizon:
            raise ValueError(
                f"horizon {self.horizon} s is not a whole number of cycles of {self.dt_cycle} s"
            )
        if self.n_cycles % self.save_every:
            raise ValueError(
                f"save_every {self.save_every} does not divide the {self.n_cycles} cycles"
            )
        if self.window_start >= self.horizon:
            raise ValueError(
                f"window_start {self.window_start} s must be before the horizon {self.horizon} s"
            )


@dataclass(frozen=True)
class Claim:
    """A claim evaluated on the measured metrics, with its source and its rule.

    ``measure(metrics)`` returns the measured number; the claim holds when that number
    satisfies ``rule`` (:func:`rfpt_jax.experiments.wording.rule_holds`), so that a stored
    number and its rule always give the same verdict.

    * ``kind``: ``"thesis"`` for a statement of the thesis, ``"check"`` for one of this
      project's own (reported apart, never counted in the reproduction numbers);
    * ``quote``: the thesis's own words (verbatim after whitespace normalization; a check
      quotes the words it checks around); ``source``: chapter and section, figure or equation;
    * a thesis claim names its ``words`` (a key of :data:`~rfpt_jax.experiments.wording.WORDINGS`),
      the stated number ``n`` where the words state one, and ``lhs``, the measured quantity:
      its ``rule`` and ``rule_reason`` come from the table, never by hand; a check gives
      ``rule`` and ``rule_reason`` itself;
    * for the claims ledger (:mod:`rfpt_jax.experiments.ledger`): ``misprint`` names the
      misprinted equations (``ledger.MISPRINTS`` keys, ``;``-separated) the claim is evaluated
      through, and ``miss`` is one sentence on why the claim does not reproduce where it does not.
    """

    claim: str
    measure: Callable[[Mapping[str, Mapping[str, Any]]], float]
    quote: str = ""
    source: str = ""
    kind: str = "thesis"
    words: str = ""
    n: float | None = None
    lhs: str = "x"
    rule: str = ""
    rule_reason: str = ""
    misprint: str = ""
    miss: str = ""

    def __post_init__(self) -> None:
        if self.kind not in ("thesis", "check"):
            raise ValueError(f"claim kind must be 'thesis' or 'check', got {self.kind!r}")
        if self.kind == "thesis":
            rule, reason = thesis_rule(self.words, self.lhs, self.n)
            if self.rule and self.rule != rule:
                raise ValueError(
                    f"{self.claim[:50]}: rule {self.rule!r} is not the table's {rule!r}"
                )
            object.__setattr__(self, "rule", rule)
            object.__setattr__(self, "rule_reason", reason)
        elif not (self.rule and self.rule_reason):
            raise ValueError(f"{self.claim[:50]}: a check states its rule and rule_reason")
        parse_rule(self.rule)

    def holds(self, value: float) -> bool:
        """Whether the measured ``value`` satisfies the claim's rule."""
        return rule_holds(self.rule, value)

    def meta(self) -> dict[str, Any]:
        """What a claim record carries besides its numbers."""
        return claim_meta(
            self.quote, self.source, self.kind, self.rule, self.rule_reason, self.words, self.n
        )


def claim_meta(
    quote: str,
    source: str,
    kind: str,
    rule: str,
    rule_reason: str,
    words: str = "",
    n: float | None = None,
) -> dict[str, Any]:
    """The source and rule fields of a claim record (``summary.json``, ``claims.json``)."""
    return {"kind": kind, "quote": quote, "source": source, "rule": rule,
            "rule_reason": rule_reason, "words": words, "stated": n}  # fmt: skip


def claim_entry(text: str, value: float, **meta: Any) -> dict[str, Any]:
    """A claim record of a chapter's own analysis (an ``extend`` step's claims): ``meta`` as
    :class:`Claim` takes it (``quote, source, kind, words, n, lhs`` or ``rule,
    rule_reason``, and ``miss``, ``misprint`` and any further keys as they are); the verdict
    is the rule's."""
    keys = {f.name for f in dataclasses.fields(Claim)} - {"claim", "measure"}
    c = Claim(text, lambda m: value, **{k: v for k, v in meta.items() if k in keys})
    extra = {k: v for k, v in meta.items() if k not in keys}
    return (
        claim_value(text, float(value), c.holds(float(value)))
        | c.meta()
        | extra
        | ({"miss": c.miss} if c.miss else {})
    )


def claim_value(text: str, value: float, holds: bool) -> dict[str, Any]:
    """``{"claim", "measured", "holds"}``, with ``measured`` ``None`` and ``nonfinite`` the
    value's name (``"inf"``, ``"-inf"``, ``"nan"``) where it is not finite, so that a stored
    record can be decided again by its rule."""
    v = float(value)
    if math.isfinite(v):
        return {"claim": text, "measured": v, "holds": bool(holds)}
    return {"claim": text, "measured": None, "nonfinite": str(v), "holds": bool(holds)}


@dataclass(frozen=True)
class Case:
    """A named variant of an experiment (e.g. "with disturbance", "noise + filter F1").

    ``overrides`` maps dotted parameter paths to values, applied on top of the run's
    parameters (after any ``--set``); ``controllers`` are the controllers run in this case
    (``None``: all of the experiment's); ``settings`` replaces run settings
    (``{"dt_cycle": ...}``, ch. 11's two cycle times).  The one case model of every chapter:
    ch. 12's cases have one controller each, ch. 11's matrix one controller and a cycle time.
    """

    name: str
    label: str = ""
    overrides: Mapping[str, float] = field(default_factory=dict)
    controllers: tuple[str, ...] | None = None
    settings: Mapping[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class Reading:
    """A named set of the choices the thesis leaves open, under which claims are measured again.

    A claim that does not hold under the experiment's defaults may hold under another reading
    of the text (a misprinted constant, an unstated integrator, a controller structure the text
    describes only in words).  A reading names those choices so that the claims ledger
    (``scripts/reproduce_thesis.py``) can run them and report each measured value:

    * ``overrides``: dotted parameter paths -> values, applied as ``--set`` would be;
    * ``settings``: run settings replaced (``{"horizon": 20.0}``);
    * ``experiment``: a reference (:mod:`rfpt_jax.experiments.registry`) to a variant
      experiment, for a structural choice (another controller form), ``None``: this one;
    * ``claims``: the indices into ``Experiment.claims`` the reading bears on (empty: all);
      the ledger measures every claim under every reading all the same (a full matrix), so
      that a reading which breaks another claim shows it;
    * ``quote``: the thesis's words that allow the reading (verbatim, whitespace normalized).
    """

    name: str
    description: str
    overrides: Mapping[str, float] = field(default_factory=dict)
    settings: Mapping[str, float] = field(default_factory=dict)
    experiment: str | None = None
    claims: tuple[int, ...] = ()
    quote: str = ""

    @property
    def text(self) -> str:
        """The description with the words that allow the reading."""
        return f'{self.description} (the text: "{self.quote}")' if self.quote else self.description


@dataclass(frozen=True, kw_only=True)
class Experiment:
    """A plant, its parameters and controllers, and how a run of it is measured.

    Only what is specific to the system is required: ``name``, ``plant``, ``params``,
    ``settings``, ``controllers``, ``error_fn`` and ``error_names``.

    * ``params``: the parameter tree (dotted paths for ``--set``, sweeps and tuning):
      ``params["plant"]`` the true plant's values, ``params["model"]`` the approximate
      model's, ``params["kinematic"]["Lambda"]``, ``params["rfpt"][key]`` the ``A, B, K`` of
      each transform, ``params["initial_state"]`` one value per state name;
    * ``controllers``: name -> a function of no arguments returning a
      :class:`~rfpt_jax.controllers.Controller` (or the controller itself); a controller built
      with an RFPT transform carries its parameter group (``Controller.rfpt_key``), so
      ``rfpt.A`` in a sweep means that controller's ``A``;
    * ``error_fn(t, x, params) -> e``: the tracking errors, shape ``(len(error_names),)`` (a
      scalar for one error), whose RMS over the window is the run's headline number;
    * ``initial_state(params) -> x0`` (shape ``(len(plant.state_names),)``): by default
      ``params["initial_state"]`` read in ``plant.state_names`` order.
    """

    name: str
    plant: AbstractPlant
    params: Mapping[str, Any]
    settings: Settings
    controllers: Mapping[str, Callable[[], Controller]]
    error_fn: Callable[[jax.Array, jax.Array, Mapping[str, Any]], jax.Array]
    error_names: tuple[str, ...]
    description: str = ""
    initial_state: Callable[[Mapping[str, Any]], jax.Array] | None = None
    claims: tuple[Claim, ...] = ()
    labels: Mapping[str, str] = field(default_factory=dict)
    #: controller -> its RFPT parameter group under ``params["rfpt"]``, only for a controller
    #: whose builder does not declare it (``Controller.rfpt_key``)
    rfpt_keys: Mapping[str, str] = field(default_factory=dict)
    #: the RMS up to which a bounded run counts as ``converged``
    #: (:func:`rfpt_jax.stability.classify`; the sweeps' default)
    tolerance: float = DEFAULT_TOLERANCE
    #: the errors the stability class is decided on (by the largest of their window RMS,
    #: :func:`rfpt_jax.stability.class_rms`); empty: every one of ``error_names``
    class_errors: tuple[str, ...] = ()
    #: the experiment's cases (empty: each controller runs once, the ch. 6 schema)
    cases: tuple[Case, ...] = ()
    #: figures ``rfpt run`` writes, by kind (see :func:`rfpt_jax.report.write_figures`)
    figures: tuple[str, ...] = ("tracking", "response")
    #: chapter-specific numbers from a saved trajectory, merged into each run's metrics
    #: (``extra_metrics(result, settings) -> {name: float | None}``; see :func:`segment`)
    extra_metrics: Callable[[SimResult, Settings], Mapping[str, float | None]] | None = None
    #: the unit of the loop's time (``"s"``; ch. 11 runs in hours)
    time_unit: str = "s"
    #: chapter analysis beyond the controllers, run by ``rfpt run`` into its output directory
    #: before ``summary.json`` is written: ``extend(out_dir, summary, params, settings)`` may add
    #: figures there and keys to ``summary`` (ch. 11's stationary map, fits, eigenvalues)
    extend: Callable[[Path, dict[str, Any], Mapping[str, Any], Settings], Any] | None = None
    #: per-point numbers a sweep stores besides the loop's metrics, from the final state:
    #: ``final_metrics(final_state, params) -> {name: scalar}`` (traced, vmapped), with
    #: ``final_metric_names`` the names it returns (ch. 12: stopping distance, its ratio)
    final_metrics: Callable[[Any, Mapping[str, Any]], Mapping[str, Any]] | None = None
    final_metric_names: tuple[str, ...] = ()
    #: further sweep variables ``rfpt report`` draws as heatmaps (besides class and error)
    sweep_heatmaps: tuple[str, ...] = ()
    #: labels of categorical sweep axes in reports: ``{"plant.road": {0.0: "dry", ...}}``
    axis_labels: Mapping[str, Mapping[float, str]] = field(default_factory=dict)
    #: the readings of the thesis's open choices the claims ledger runs (:class:`Reading`)
    readings: tuple[Reading, ...] = ()

    def __post_init__(self) -> None:
        controllers = {
            name: (lambda c=c: c) if isinstance(c, Controller) else c
            for name, c in self.controllers.items()
        }
        object.__setattr__(self, "controllers", controllers)
        object.__setattr__(self, "error_names", tuple(self.error_names))
        object.__setattr__(self, "class_errors", tuple(self.class_errors))
        unknown = [e for e in self.class_errors if e not in self.error_names]
        if unknown:
            raise ValueError(
                f"experiment {self.name!r}: class_errors {', '.join(map(repr, unknown))} are "
                f"not among its error_names {', '.join(self.error_names)}"
            )
        if self.initial_state is None or getattr(self.initial_state, "from_params", False):
            # (again after dataclasses.replace: the new params must give every state)
            object.__setattr__(self, "initial_state", _state_from_params(self))
        _check_declarations(self)

    def rfpt_key(self, controller: str) -> str | None:
        """The RFPT parameter group of ``controller`` (``"G2"``), ``None`` without one."""
        if controller in self.rfpt_keys:
            return self.rfpt_keys[controller]
        return self.controllers[controller]().rfpt_key

    @property
    def classified_on(self) -> tuple[str, ...]:
        """The errors the stability class is decided on (``class_errors``, else all)."""
        return self.class_errors or self.error_names

    def case(self, name: str) -> Case:
        for c in self.cases:
            if c.name == name:
                return c
        raise KeyError(name)

    def case_controllers(self, case: Case) -> tuple[str, ...]:
        return tuple(self.controllers) if case.controllers is None else case.controllers


def _check_declarations(exp: Experiment) -> None:
    """The plant's :attr:`~rfpt_jax.plant.AbstractPlant.known_params` (a tuple of names of
    ``params["plant"]``) and :attr:`~rfpt_jax.plant.AbstractPlant.model_parameters` (``None`` or
    a mapping ``{model name: plant name}``), checked once at construction so that a wrong one
    is one line here, not a ``KeyError`` inside the traced loop or a sweep's ``mismatch``
    (``known_params`` must be in ``params["plant"]`` when the experiment has controllers)."""
    plant = type(exp.plant).__name__
    where = f"experiment {exp.name!r}: {plant}"
    known = exp.plant.known_params
    if not isinstance(known, tuple) or not all(isinstance(k, str) for k in known):
        hint = " (a one-name tuple needs a trailing comma)" if isinstance(known, str) else ""
        raise ValueError(f"{where}.known_params must be a tuple of names, got {known!r}{hint}")
    group = exp.params.get("plant")
    given = set(group) if isinstance(group, Mapping) else set()
    missing = [k for k in known if k not in given]
    if missing and exp.controllers:  # (the controllers read them; plants-gallery has none)
        raise ValueError(
            f"{where}.known_params names {', '.join(map(repr, missing))}, not in "
            f"params['plant'] ({', '.join(sorted(given)) or 'none'})"
        )
    declared = exp.plant.model_parameters
    if declared is not None and not (
        isinstance(declared, Mapping)
        and all(isinstance(k, str) and isinstance(v, str) for k, v in declared.items())
    ):
        raise ValueError(
            f"{where}.model_parameters must be a mapping {{model name: plant name}} or None, "
            f"got a {type(declared).__name__}"
        )


def _state_from_params(exp: Experiment) -> Callable[[Mapping[str, Any]], jax.Array]:
    """``params["initial_state"]`` in ``plant.state_names`` order (checked once, here)."""
    names = tuple(exp.plant.state_names)
    given = exp.params.get("initial_state")
    if not isinstance(given, Mapping):
        raise ValueError(
            f"experiment {exp.name!r}: no initial_state function and no params['initial_state'] "
            f"table with the states {', '.join(names)}"
        )
    missing = [n for n in names if n not in given]
    extra = [n for n in given if n not in names]
    if missing or extra:
        raise ValueError(
            f"experiment {exp.name!r}: params['initial_state'] must give exactly the states "
            f"{', '.join(names)}"
            + (f"; missing {', '.join(missing)}" if missing else "")
            + (f"; not states: {', '.join(extra)}" if extra else "")
        )

    def initial_state(params: Mapping[str, Any]) -> jax.Array:
        s = params["initial_state"]
        return jnp.stack([jnp.asarray(s[n], dtype=float) for n in names])

    initial_state.from_params = True  # type: ignore[attr-defined]
    return initial_state


@dataclass
class ControllerRun:
    result: SimResult
    metrics: dict[str, Any]
    compile_s: float
    run_s: float
    #: ``exp.error_fn`` over the saved times and states, ``(T, n_errors)``, computed inside the
    #: compiled run (``None`` without a saved trajectory, or for a run made elsewhere: the
    #: figures then evaluate it, :func:`rfpt_jax.report.tracking_errors`)
    errors: np.ndarray | None = None


def simulate_controller(
    exp: Experiment, name: str, params: Mapping[str, Any], settings: Settings, *, save: bool = True
) -> ControllerRun:
    """Compile and run one controller; compile and run wall times are measured separately.

    The compiled loop is cached per (experiment, controller, settings, parameter structure), so
    the cases of an experiment, which differ only in parameter values, compile once; and the
    last :data:`RESULTS_KEPT` results are kept per (that key, every parameter value), so a
    chapter's figure code asking again for a run the table already made (ch. 9's angle plot)
    gets it without simulating twice (``compile_s = run_s = 0`` then: nothing ran).  The loop
    is a pure function of the parameters (noise from keys among them), so the kept result is
    the one a new run would give, bit for bit.
    """
    return next(simulate_controllers(exp, [(name, params, settings)], save=save, workers=1))


def simulate_controllers(
    exp: Experiment,
    jobs: Sequence[tuple[str, Mapping[str, Any], Settings]],
    *,
    save: bool = True,
    workers: int | None = None,
) -> Iterator[ControllerRun]:
    """:func:`simulate_controller` of each ``(controller, params, settings)`` of ``jobs``,
    yielded in order.  Each is compiled (traced) in this thread, then its compiled run starts
    on one of ``workers`` threads (default: one per CPU core, at most one per job) while the
    next compiles: XLA releases the GIL while it runs, so on ``n`` cores ``n`` runs proceed at
    once.  The runs are independent pure functions, so the results are those of running them
    one after another, bit for bit; ``run_s`` is each run's own wall time."""
    n = workers if workers is not None else min(len(jobs), os.cpu_count() or 1)
    with ThreadPoolExecutor(max(n, 1)) as pool:
        pending = [_start(exp, name, params, settings, save, pool) for name, params, settings
                   in jobs]  # fmt: skip
        for job in pending:
            yield _finish(exp, job)


class _Job(NamedTuple):
    """A job of :func:`simulate_controllers` under way: its run on a thread, or a kept one."""

    settings: Settings
    result_key: Any
    compile_s: float
    started: Future | ControllerRun


def _start(
    exp: Experiment,
    name: str,
    params: Mapping[str, Any],
    settings: Settings,
    save: bool,
    pool: ThreadPoolExecutor,
) -> _Job:
    """Compile (or find) the run of one job and submit it to ``pool``."""
    settings.validate()
    p = as_arrays(params)
    leaves = jax.tree.leaves(p)
    shapes = tuple(np.shape(v) for v in leaves)  # a longer ζ schedule recompiles
    cache_key = (id(exp), name, settings, save, jax.tree.structure(p), shapes)
    result_key = (cache_key, tuple(np.asarray(v).tobytes() for v in leaves))
    kept = _RESULTS.get(result_key)
    if kept is not None and kept[0] is exp:
        run = kept[1]
        return _Job(settings, result_key, 0.0,
                    ControllerRun(run.result, dict(run.metrics), 0.0, 0.0, run.errors))  # fmt: skip
    t0 = time.perf_counter()
    cached = _COMPILED.get(cache_key)
    if cached is None or cached[0] is not exp:
        with traced(f"controller {name}"):  # the user's plant and functions are traced here
            cached = (exp, _compile(exp, name, settings, save, p))  # exp kept: id stays unique
        _COMPILED[cache_key] = cached
    compile_s = time.perf_counter() - t0
    return _Job(settings, result_key, compile_s, pool.submit(_timed_run, cached[1], p))


def _timed_run(compiled: Any, p: Any) -> tuple[Any, float]:
    t0 = time.perf_counter()
    out = jax.block_until_ready(compiled(p))
    return out, time.perf_counter() - t0


def _finish(exp: Experiment, job: _Job) -> ControllerRun:
    """The job's :class:`ControllerRun` (its metrics on the host), kept for a later ask."""
    settings, result_key, compile_s, started = job
    if isinstance(started, ControllerRun):  # kept from an earlier run: nothing ran
        return started
    (result, rms, errors), run_s = started.result()
    metrics = controller_metrics(exp, result, settings, rms=np.asarray(rms))
    errors = None if errors is None else np.asarray(errors)
    run = ControllerRun(result, metrics, compile_s, run_s, errors)
    _RESULTS[result_key] = (exp, ControllerRun(result, dict(metrics), compile_s, run_s, errors))
    while len(_RESULTS) > RESULTS_KEPT:
        del _RESULTS[next(iter(_RESULTS))]  # the oldest first
    return run


_COMPILED: dict[Any, Any] = {}
#: how many finished runs :func:`simulate_controller` keeps (the runs of one experiment and
#: its figures: ch. 9 makes 9, ch. 6 six; each holds its saved trajectory)
RESULTS_KEPT = 16
_RESULTS: dict[Any, tuple[Experiment, ControllerRun]] = {}


def run_loop(
    exp: Experiment,
    controller: Controller,
    p: Mapping[str, Any],
    *,
    dt_cycle: float,
    n_cycles: int,
    substeps: int,
    window: tuple[float, float],
    save: bool = False,
    save_every: int = 1,
    checkpoint: int = 0,
    metrics: Collection[str] | None = None,
    split_state: bool = False,
    nan_safe_vjp: bool = True,
    split_window: bool = False,
    carry_from_params: bool = False,
) -> SimResult:
    """:func:`simulate` of ``controller`` on the experiment's plant, from its initial state,
    with its tracking errors and ``substeps`` fixed Tsit5 steps per cycle (traceable in ``p``:
    what runs, sweeps and tuning jobs all call)."""
    return simulate(
        exp.plant,
        controller,
        p,
        exp.initial_state(p),
        dt_cycle=dt_cycle,
        n_cycles=n_cycles,
        error_fn=exp.error_fn,
        integrator=FixedStep(substeps=substeps),
        window=window,
        save_every=save_every,
        save=save,
        checkpoint=checkpoint,
        metrics=metrics,
        split_state=split_state,
        nan_safe_vjp=nan_safe_vjp,
        split_window=split_window,
        carry_from_params=carry_from_params,
    )


def _compile(exp: Experiment, name: str, settings: Settings, save: bool, p: Any) -> Any:
    """The compiled run ``p -> (SimResult, errors)``; ``errors`` is ``exp.error_fn`` (eq. of
    the experiment's tracking errors) over the saved trajectory, ``(T, n_errors)``, in the same
    program (no eager kernels afterwards), or ``None`` when nothing is saved."""
    controller = exp.controllers[name]()

    def run(p):
        result = run_loop(
            exp,
            controller,
            p,
            dt_cycle=settings.dt_cycle,
            n_cycles=settings.n_cycles,
            substeps=settings.substeps,
            window=settings.window,
            save=save,
            save_every=settings.save_every,
        )
        tr = result.trajectory
        if tr is None:
            return result, result.metrics.rms, None
        errors = jax.vmap(exp.error_fn, in_axes=(0, 0, None))(tr.t, tr.states, p)
        return result, result.metrics.rms, errors.reshape(tr.t.shape[0], -1)

    with gc_paused():
        return jax.jit(run).lower(p).compile()


def controller_metrics(
    exp: Experiment, result: SimResult, settings: Settings, *, rms: np.ndarray | None = None
) -> dict[str, Any]:
    """The per-controller metric block of ``summary.json``.

    Metrics cover the cycles of the window before any divergence; a metric over no samples is
    ``None`` (JSON ``null``), never a misleading zero, and the RMS of a run that diverged is
    ``inf`` (``null`` in JSON; see :attr:`rfpt_jax.loop.Metrics.rms`).  ``stability`` is the
    class a sweep would give the run (:func:`rfpt_jax.stability.classify` with the
    experiment's ``tolerance``, on the largest window RMS of ``exp.classified_on``):
    ``converged``, ``bounded``, ``false_fixed_point``, ``chattering`` or ``diverged``.
    ``max_abs_dG``/``noncontractive_fraction``: the largest induced 2-norm of the iteration's
    Jacobian over the window and the share of window cycles where it is at least 1;
    ``max_rho_dG``/``rho_noncontractive_fraction``: the same for its spectral radius (both
    ``|G'|`` for a scalar iteration).  ``rms``: the window RMS of each error as the compiled
    run computed it (:func:`simulate_controller`); by default it is computed from
    ``result.metrics`` with the same XLA operations.
    """
    m = jax.device_get(result.metrics)  # one transfer; the rest is numpy (no XLA dispatches)
    diverged = bool(m.diverged)
    count = int(m.count)
    out: dict[str, Any] = {}
    if rms is None:  # XLA's arithmetic, as in the compiled run (its f64 division is not
        rms = np.asarray(result.metrics.rms)  # numpy's correctly rounded one in the last bit)
    mx = np.asarray(m.max_abs)
    for i, en in enumerate(exp.error_names):
        out[f"rms_{en}"] = float(rms[i]) if count or diverged else None
        out[f"max_abs_{en}"] = float(mx[i]) if count else None
    out["diverged"] = diverged
    out["diverged_at_s"] = float(m.diverged_at) if diverged else None
    out["solver_failures"] = int(m.solver_failures)
    out["window_samples"] = count
    dG = float(m.max_abs_dG)
    out["max_abs_dG"] = dG if math.isfinite(dG) else None
    out["noncontractive_fraction"] = int(m.noncontractive) / count if count else None
    rho = float(m.max_rho_dG)
    out["max_rho_dG"] = rho if math.isfinite(rho) else None
    out["rho_noncontractive_fraction"] = int(m.rho_noncontractive) / count if count else None
    out["chatter_fraction"] = int(m.chatter) / count if count else None
    gap = float(m.gap_final)
    out["gap_final"] = gap if math.isfinite(gap) else None
    out["max_abs_u"] = float(m.max_abs_u) if count else None
    out["stability"] = str(
        classify(
            class_rms(rms, [exp.error_names.index(e) for e in exp.classified_on]),
            diverged,
            out["solver_failures"] > 0,
            gap,
            np.nan if out["chatter_fraction"] is None else out["chatter_fraction"],
            tolerance=exp.tolerance,
        )
    )
    if result.trajectory is not None:
        tr = jax.device_get(result.trajectory)
        t = tr.t
        w0, w1 = settings.window
        sel = (t >= w0) & (t <= w1) & (t < float(m.diverged_at))
        e_p = (tr.r_d - tr.r_obs)[sel]
        out["rms_response_error"] = float(np.sqrt(np.mean(e_p**2))) if e_p.size else None
        if settings.save_every == 1:  # episodes need every cycle (see rfpt_jax.chatter)
            alive = t < float(m.diverged_at)
            out["chattering"] = summarize(t[alive], tr.u[alive], settings.dt_cycle)
        if exp.extra_metrics is not None:
            out.update(exp.extra_metrics(result, settings))
    return out


def claim_metric(
    metrics: Mapping[str, Any], controller: str, key: str, case: str | None = None
) -> float:
    """A run's metric as a claim uses it: infinite for a diverged run, NaN without samples."""
    v = metrics[controller] if case is None else metrics[controller]["cases"][case]
    if v["diverged"]:
        return math.inf
    return math.nan if v[key] is None else float(v[key])


def segment(
    t: np.ndarray, e: np.ndarray, t0: float, t1: float, diverged_at: float = math.inf
) -> tuple[float | None, float | None]:
    """RMS and maximum of ``|e|`` over the saved samples with ``t0 <= t < t1`` before
    ``diverged_at`` (``None``, ``None`` without samples): for :attr:`Experiment.extra_metrics`."""
    sel = (t >= t0) & (t < t1) & (t < diverged_at)
    if not sel.any():
        return None, None
    v = np.asarray(e)[sel]
    return float(np.sqrt(np.mean(v**2))), float(np.max(np.abs(v)))


def summary(
    exp: Experiment,
    runs: Mapping[str, Any],
    settings: Settings,
) -> dict[str, Any]:
    """``summary.json``: experiment, window, per-controller metrics, claims with measurements.

    ``runs`` is ``{C: ControllerRun}``, or ``{C: {case: ControllerRun}}`` for an experiment with
    cases; then the metrics are ``controllers.<C>.cases.<case>`` and the claims see that shape.
    """
    if exp.cases:
        metrics: dict[str, Any] = {
            name: {"cases": {case: r.metrics for case, r in by_case.items()}}
            for name, by_case in runs.items()
        }
        timing: dict[str, Any] = {
            name: {
                case: {"compile": round(r.compile_s, 3), "run": round(r.run_s, 3)}
                for case, r in by_case.items()
            }
            for name, by_case in runs.items()
        }
    else:
        metrics = {name: run.metrics for name, run in runs.items()}
        timing = {
            name: {"compile": round(r.compile_s, 3), "run": round(r.run_s, 3)}
            for name, r in runs.items()
        }
    claims = []
    for c in exp.claims:
        try:
            value = float(c.measure(metrics))
        except KeyError:  # a controller the claim needs was not run
            continue
        claims.append(claim_value(c.claim, value, c.holds(value)) | c.meta())
    return {
        "experiment": exp.name,
        "window": list(settings.window),
        "settings": {
            "dt_cycle": settings.dt_cycle,
            "horizon": settings.horizon,
            "substeps": settings.substeps,
            "window_start": settings.window_start,
            "save_every": settings.save_every,
        },
        "controllers": metrics,
        "stability_rule": stability_rule(exp.classified_on, exp.tolerance),
        "claims": claims,
        "timing_s": timing,
    } | ({"cases": _cases_summary(exp, runs)} if exp.cases else {})


def stability_rule(errors: tuple[str, ...] | list[str], tolerance: float) -> dict[str, Any]:
    """How ``stability`` was decided (``summary.json`` and the sweep store's attributes)."""
    errors = list(errors)
    return {
        "errors": errors,
        "norm": "max",
        "tolerance": tolerance,
        "converged": f"max RMS of ({', '.join(errors)}) over the window <= {tolerance:g}",
    }


def _cases_summary(exp: Experiment, runs: Mapping[str, Any]) -> dict[str, Any]:
    """The cases that were run: label, overrides and controllers."""
    ran = {case for by_case in runs.values() for case in by_case}
    return {
        c.name: {
            "label": c.label,
            "overrides": dict(c.overrides),
            "controllers": [n for n in exp.case_controllers(c) if c.name in runs.get(n, {})],
        }
        for c in exp.cases
        if c.name in ran
    }


# ------------------------------------------------------------------------------ cases


def case_params(params: Mapping[str, Any], case: Case) -> dict[str, Any]:
    """``params`` with the case's overrides applied (a new tree; ``params`` is not changed)."""
    out = dict(params)
    for path, value in case.overrides.items():
        out = set_path(out, path, float(value))
    return out


def run_key(controller: str, case: str | None) -> str:
    """``C`` without cases, ``C/case`` with them."""
    return controller if case is None else f"{controller}/{case}"


def planned_runs(
    exp: Experiment, controllers: tuple[str, ...] | None = None, cases: tuple[str, ...] = ()
) -> list[tuple[str, str | None]]:
    """The (controller, case) pairs a run of ``exp`` simulates, case by case.

    ``controllers`` restricts the controllers (default all), ``cases`` the cases (default all;
    ignored without cases).  Without cases the case is ``None``.
    """
    chosen = tuple(exp.controllers) if controllers is None else controllers
    if not exp.cases:
        return [(c, None) for c in chosen]
    names = cases or tuple(c.name for c in exp.cases)
    return [
        (c, name) for name in names for c in exp.case_controllers(exp.case(name)) if c in chosen
    ]


def case_settings(exp: Experiment, settings: Settings, case: str | None) -> Settings:
    """The settings of one run: ``settings``, with the case's setting overrides if any."""
    over = {} if case is None else dict(exp.case(case).settings)
    return dataclasses.replace(settings, **over) if over else settings


def run_params(exp: Experiment, params: Mapping[str, Any], case: str | None) -> dict[str, Any]:
    """The parameters of one run: ``params``, with the case's overrides when there is one."""
    return dict(params) if case is None else case_params(params, exp.case(case))


def nest(exp: Experiment, flat: Mapping[tuple[str, str | None], Any]) -> dict[str, Any]:
    """``{(C, case): v}`` as the summary's shape: ``{C: v}`` or ``{C: {case: v}}``."""
    out: dict[str, Any] = {}
    for (c, case), v in flat.items():
        if case is None:
            out[c] = v
        else:
            out.setdefault(c, {})[case] = v
    return out


def case_metric(metrics: Mapping[str, Any], controller: str, case: str, key: str) -> Any:
    """``metrics[controller]["cases"][case][key]`` (raises ``KeyError`` if it was not run)."""
    return metrics[controller]["cases"][case][key]
