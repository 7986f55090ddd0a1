"""Experiments by name or by reference, resolved once at the edge (gymnax's ``make``/``register``).

A *reference* names an :class:`~rfpt_jax.experiments.base.Experiment` (or a function of no
arguments that returns one) in one of three ways:

``ch6-duffing``
    a registered name: the thesis's experiments, :func:`register` ed ones, and those installed
    packages declare in the entry-point group ``rfpt_jax.experiments``
    (``[project.entry-points."rfpt_jax.experiments"] my-arm = "my_pkg.arm:EXPERIMENT"``);
``package.module:ATTR``
    an importable module and one of its attributes;
``path/to/file.py:ATTR``
    a Python file, relative to ``relative_to`` (a config file's directory) or else the current
    directory.  The file is imported once per process under a private module name; its
    directory is appended to ``sys.path`` so it can import its neighbours.

Nothing is imported until an experiment is asked for, so importing :mod:`rfpt_jax` builds no
experiment, and this module imports no JAX: the thesis's experiments are described by static
metadata (:data:`BUILTIN_INFO`, :func:`info`: name, description, errors, the sweep report's
labels and extra heatmaps; ``tests/test_imports.py`` checks it against the experiments), so
``rfpt list`` and ``rfpt report`` read them without importing a chapter.
:func:`canonical` turns a reference into one another process can resolve (a
file reference becomes absolute): what Dask workers receive.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import os
import sys
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import TYPE_CHECKING

from rfpt_jax import lazy

if TYPE_CHECKING:
    from rfpt_jax.experiments.base import Experiment

#: the Experiment type's module, imported when an experiment is first resolved
base = lazy.load("rfpt_jax.experiments.base")
#: the edge check of :func:`resolve` (JAX), imported on first use
shapes = lazy.load("rfpt_jax.experiments.shapes")

#: entry-point group through which installed packages register experiments
ENTRY_POINT_GROUP = "rfpt_jax.experiments"

_PKG = "rfpt_jax.experiments"


@dataclass(frozen=True)
class ExperimentInfo:
    """What ``rfpt list`` and ``rfpt report`` need of an experiment, without building it: its
    ``description``, ``error_names`` (the first is the sweep's primary error), the sweep
    report's ``axis_labels`` and extra ``sweep_heatmaps`` (the :class:`Experiment` fields of
    the same names)."""

    description: str
    error_names: tuple[str, ...]
    axis_labels: Mapping[str, Mapping[float, str]] = field(default_factory=dict)
    sweep_heatmaps: tuple[str, ...] = ()

    @classmethod
    def of(cls, exp: Experiment) -> ExperimentInfo:
        """The info of a built experiment."""
        labels = {k: dict(v) for k, v in exp.axis_labels.items()}
        return cls(exp.description, tuple(exp.error_names), labels, tuple(exp.sweep_heatmaps))


def _builtin(description: str, *errors: str, **more) -> ExperimentInfo:
    return ExperimentInfo(description, errors, **more)


#: the thesis's experiments: reference (imported on first use) and static info, in the
#: thesis's order
BUILTIN_INFO: dict[str, tuple[str, ExperimentInfo]] = {
    "plants-gallery": (f"{_PKG}.plants_gallery:EXPERIMENT", _builtin(
        "Uncontrolled FitzHugh-Nagumo, Matsumoto-Chua and Duffing pairs (Figs. 3.1-3.9)", "e1")),
    "ch5-fhn": (f"{_PKG}.ch5_fhn:EXPERIMENT", _builtin(
        "Two FitzHugh-Nagumo neurons synchronized by PD and RFPT G2, without and with "
        "disturbance (ch. 5.2)", "e1")),
    "ch5-fhn-noise": (f"{_PKG}.ch5_fhn:EXPERIMENT_NOISE", _builtin(
        "FitzHugh-Nagumo synchronization with noisy sensors, backward differences and the "
        "forgetting filter (ch. 5.2.1)", "e1")),
    "ch5-chua": (f"{_PKG}.ch5_chua:EXPERIMENT", _builtin(
        "Two Matsumoto-Chua circuits synchronized by a P law and RFPT G2, Lambda = 2 and 10 "
        "(ch. 5.3)", "e_vC2", "e_vC1", "e_iL")),
    "ch6-duffing": (f"{_PKG}.ch6_duffing:EXPERIMENT", _builtin(
        "Two Duffing systems synchronized by PD, MRAC and the three RFPT types (ch. 6)",
        "e1", "e2")),
    "ch6-duffing-disturbed": (f"{_PKG}.ch6_duffing:EXPERIMENT_DISTURBED", _builtin(
        "ch. 6's Duffing synchronization by the RFPT-based C4-C6 without and with the "
        "sine-wave disturbance forces of Fig. 6.2 (ch. 6.2)", "e1", "e2")),
    "ch7-double-pendulum": (f"{_PKG}.ch7_double_pendulum:EXPERIMENT", _builtin(
        "Cart + double pendulum on a spline: PID, RFPT (A fixed), RFPT + tuning (ch. 7)",
        "e", "e_d")),
    "ch8-vdp": (f"{_PKG}.ch8_vdp:EXPERIMENT", _builtin(
        "Phi^6 Van der Pol: PID vs RFPT G1 + fuzzy-like tuning + VS stabilization (ch. 8)",
        "e", "e_d")),
    "ch9-flc-pendulum": (f"{_PKG}.ch9_flc_pendulum:EXPERIMENT", _builtin(
        "Cart-pendulum balanced by a Mamdani FLC without (C1) and with RFPT G1, as printed (C2) "
        "and with K = +1e5 (C3), ch. 9.3 (G1 form: scalar)", "theta", "xc")),
    "ch10-nn-pendulum": (f"{_PKG}.ch10_nn_pendulum:EXPERIMENT", _builtin(
        "Cart-pendulum tracking with an MLP kinematic law (PD-taught) without (C1) and with "
        "RFPT G2 (C2), ch. 10.3", "x", "theta")),
    "ch11-traffic": (f"{_PKG}.ch11_traffic:EXPERIMENT", _builtin(
        "Freeway emission factor by ramp metering: fit inverse and RFPT G2 (ch. 11)", "e_Ef")),
    "ch12-abs": (f"{_PKG}.ch12_abs:EXPERIMENT", _builtin(
        "Anti-lock braking: the thesis's rule, RFPT extension, locked and ideal-slip baselines "
        "on the Burckhardt tire (ch. 12)", "mu_deficit", "slip_error",
        axis_labels={"plant.road": {0.0: "dry", 1.0: "wet", 2.0: "snowy"}},
        sweep_heatmaps=("ratio_to_limit", "stop_distance_m"))),
}  # fmt: skip

#: the thesis's experiments, by reference (imported on first use)
BUILTIN: dict[str, str] = {name: ref for name, (ref, _) in BUILTIN_INFO.items()}

#: the thesis's experiment names, in the thesis's order
BUILTIN_NAMES: tuple[str, ...] = tuple(BUILTIN)

#: name -> Experiment (registered in this process) or reference string
_REGISTERED: dict[str, Experiment | str] = {}
#: resolved references, so that one reference is one Experiment object per process
_LOADED: dict[str, Experiment] = {}
#: what each resolved reference was built from (:func:`source_of`), recorded when it loaded
_SOURCES: dict[str, dict[str, str]] = {}


class ExperimentError(ValueError):
    """An experiment name or reference that does not resolve; the message is one line."""


def _entry_points() -> dict[str, str]:
    return {ep.name: ep.value for ep in metadata.entry_points(group=ENTRY_POINT_GROUP)}


def register(experiment: Experiment | str, name: str | None = None, *, replace: bool = False):
    """Make ``experiment`` (an :class:`Experiment`, or a reference string resolved on first
    use) available by ``name`` (default: ``experiment.name``); returns the name.

    A name already taken (by the thesis, an entry point or an earlier call) raises
    :class:`ExperimentError` unless ``replace``.  A name registered with an object is known to
    this process only; register a reference string for Dask workers to find it too.
    """
    if name is None:
        if not isinstance(experiment, base.Experiment):
            raise ExperimentError("register: a reference string needs a name")
        name = experiment.name
    if not isinstance(name, str) or not name or ":" in name:
        raise ExperimentError(f"register: {name!r} is not a valid experiment name")
    if not isinstance(experiment, base.Experiment | str):
        raise ExperimentError(f"register {name!r}: expected an Experiment or a reference string")
    if not replace and name in names():
        raise ExperimentError(f"experiment {name!r} is already registered (use replace=True)")
    _REGISTERED[name] = experiment
    return name


def names() -> list[str]:
    """Every registered name: the thesis's, this process's, the entry points' (that order)."""
    return list(dict.fromkeys([*BUILTIN, *_REGISTERED, *_entry_points()]))


def _named(name: str) -> Experiment | str | None:
    if name in _REGISTERED:
        return _REGISTERED[name]
    if name in BUILTIN:
        return BUILTIN[name]
    return _entry_points().get(name)


def get(ref: str | Experiment, *, relative_to: str | os.PathLike | None = None) -> Experiment:
    """The experiment ``ref`` names (see the module docstring); an :class:`Experiment` is
    returned as is.  Anything that does not resolve raises :class:`ExperimentError`.

    Shapes: none here; the experiment's own docstring (:class:`Experiment`) says what shapes
    its plant, tracking and error functions take.
    """
    if not isinstance(ref, str):
        if isinstance(ref, base.Experiment):
            return ref
        raise ExperimentError(f"expected an experiment name or reference, got {ref!r}")
    if not ref.strip():
        raise ExperimentError(f"expected an experiment name or reference, got {ref!r}")
    if ":" not in ref:
        target = _named(ref)
        if target is None:
            raise ExperimentError(
                f"unknown experiment {ref!r}; known: {', '.join(names())} (or a reference "
                "'package.module:ATTR' or 'path/to/file.py:ATTR')"
            )
        return target if not isinstance(target, str) else _load(target, None, ref)
    return _load(ref, relative_to, ref)


def resolve(ref: str | Experiment, *, relative_to: str | os.PathLike | None = None) -> Experiment:
    """:func:`get`, and the experiment's shapes checked before anything is compiled
    (:func:`rfpt_jax.experiments.shapes.check_shapes`, once per experiment and process): what
    every job (``rfpt run``, ``sweep``, ``tune``, :func:`~rfpt_jax.run_experiment`) calls.
    A wrong shape raises :class:`~rfpt_jax.signals.ShapeError` (one line).

    Shapes: as :func:`get`.
    """
    return shapes.checked(get(ref, relative_to=relative_to))


def info(ref: str | Experiment, *, relative_to: str | os.PathLike | None = None) -> ExperimentInfo:
    """The :class:`ExperimentInfo` of ``ref``: static for a thesis experiment's name (nothing
    is imported), else that of :func:`get` ``(ref)``; raises :class:`ExperimentError` like it."""
    if isinstance(ref, str) and ref in BUILTIN_INFO and ref not in _REGISTERED:
        return BUILTIN_INFO[ref][1]
    return ExperimentInfo.of(get(ref, relative_to=relative_to))


def canonical(ref: str | Experiment, *, relative_to: str | os.PathLike | None = None) -> str:
    """A reference that resolves to the same experiment in another process (an absolute file
    path; a name registered with an object in this process has none: :class:`ExperimentError`)."""
    if not isinstance(ref, str):
        for name, target in _REGISTERED.items():
            if target is ref:
                return canonical(name)
        for key, exp in _LOADED.items():
            if exp is ref:
                return key
        raise ExperimentError(f"experiment {ref.name!r} has no reference another process can load")
    if ":" not in ref:
        target = _named(ref)
        if target is not None and not isinstance(target, str):
            raise ExperimentError(
                f"experiment {ref!r} was registered in this process only; other processes (Dask "
                "workers) need a reference 'package.module:ATTR' or 'path/to/file.py:ATTR'"
            )
        if target is None:
            get(ref)  # raises the unknown-name error
        return ref
    target, attr = _split(ref)
    if _is_file(target):
        return f"{_file_path(target, relative_to, ref)}:{attr}"
    return ref


def source_of(ref: str, *, relative_to: str | os.PathLike | None = None) -> dict[str, str]:
    """What the experiment ``ref`` resolves to was built from, as recorded when it loaded:

    * a file reference: ``{"file": absolute path, "sha256": digest of the bytes imported}``;
    * a module reference, a built-in or an entry point: ``{"module", "package", "version",
      "sha256"}``, the distribution that provides the module, its version, and the digest of
      the module file's bytes (``"version": "unknown"`` where no installed distribution
      provides it);
    * a name registered with an object in this process: ``{"registered": name}``.

    Only that file or module is read: a neighbour it imports is covered by the package's
    version (a module) or not at all (a user's file)."""
    if ":" not in ref:
        target = _named(ref)
        if target is None:
            get(ref)  # raises the unknown-name error
        if isinstance(target, base.Experiment):
            return {"registered": ref}
        return source_of(target, relative_to=relative_to)
    get(ref, relative_to=relative_to)
    target, attr = _split(ref)
    key = f"{_file_path(target, relative_to, ref)}:{attr}" if _is_file(target) else ref
    return dict(_SOURCES[key])


def _distributions_of(top: str) -> list[str]:
    """The installed distributions that provide the top-level package ``top``: first the one
    named like it whose ``top_level.txt`` lists it (one metadata read, as for ``rfpt_jax``),
    else :func:`importlib.metadata.packages_distributions`, which reads every installed
    distribution's file list (0.16 s of a ``rfpt run`` on a quiet machine)."""
    try:
        dist = metadata.distribution(top)
        if top in (dist.read_text("top_level.txt") or "").split():
            return [dist.metadata["Name"]]
    except metadata.PackageNotFoundError:
        pass
    return list(metadata.packages_distributions().get(top, []))


def _module_source(module) -> dict[str, str]:
    top = module.__name__.partition(".")[0]
    dists = _distributions_of(top)
    version = "unknown"
    if dists:
        try:
            version = metadata.version(dists[0])
        except metadata.PackageNotFoundError:  # pragma: no cover - a broken installation
            pass
    file = getattr(module, "__file__", None)
    try:
        sha = hashlib.sha256(Path(file).read_bytes()).hexdigest() if file else "unknown"
    except OSError:
        sha = "unknown"
    return {"module": module.__name__, "package": dists[0] if dists else top,
            "version": version, "sha256": sha}  # fmt: skip


def _split(ref: str) -> tuple[str, str]:
    target, _, attr = ref.rpartition(":")
    if not target or not attr.isidentifier():
        raise ExperimentError(
            f"experiment reference {ref!r}: expected 'package.module:ATTR' or "
            "'path/to/file.py:ATTR'"
        )
    return target, attr


def _is_file(target: str) -> bool:
    return target.endswith(".py") or "/" in target or os.sep in target


def _file_path(target: str, relative_to, ref: str) -> Path:
    base = Path.cwd() if relative_to is None else Path(relative_to)
    path = (base / Path(target).expanduser()).resolve()
    if not path.is_file():
        raise ExperimentError(f"experiment reference {ref!r}: no file {str(path)!r}")
    return path


def _load(ref: str, relative_to, shown: str) -> Experiment:
    target, attr = _split(ref)
    if _is_file(target):
        path = _file_path(target, relative_to, shown)
        key = f"{path}:{attr}"
        if key not in _LOADED:
            module = _import_file(path, shown)
            obj = _attribute(module, attr, shown, f"{path}")
            _LOADED[key] = _unshadowed(_experiment(obj, attr, shown), key, shown)
            _SOURCES[key] = {
                "file": str(path),
                "sha256": getattr(module, "__rfpt_sha256__", "unknown"),
            }
        return _LOADED[key]
    if ref not in _LOADED:
        try:
            module = _contained(lambda: importlib.import_module(target), f"importing {target}",
                                shown)  # fmt: skip
        except ModuleNotFoundError as e:
            raise ExperimentError(f"experiment reference {shown!r}: {e}") from None
        obj = _attribute(module, attr, shown, target)
        _LOADED[ref] = _unshadowed(_experiment(obj, attr, shown), ref, shown)
        _SOURCES[ref] = _module_source(module)
    return _LOADED[ref]


def _first_line(e: BaseException) -> str:
    text = str(e).strip()
    return text.splitlines()[0] if text else ""


def _contained(call, what: str, shown: str):
    """``call()``, the user's code (importing their module, calling their factory), with
    whatever it raises turned into one :class:`ExperimentError` line: any exception,
    ``SystemExit`` (``sys.exit`` at import must not end ``rfpt`` with its code) and every other
    ``BaseException``; only ``KeyboardInterrupt`` passes (Ctrl-C stays exit 130), and a missing
    module itself (``ModuleNotFoundError`` naming ``what``'s module) is left to the caller."""
    try:
        return call()
    except KeyboardInterrupt:
        raise
    except ExperimentError as e:  # a reference inside the user's code that does not resolve
        raise ExperimentError(f"experiment reference {shown!r}: {what} failed: {e}") from None
    except ModuleNotFoundError as e:
        if what == f"importing {e.name}":
            raise
        raise ExperimentError(f"experiment reference {shown!r}: {what} failed: {_say(e)}") from None
    except SystemExit as e:
        raise ExperimentError(
            f"experiment reference {shown!r}: {what} called sys.exit({e.code!r})"
        ) from None
    except BaseException as e:  # noqa: BLE001 - the user's code failed: say so in one line
        raise ExperimentError(f"experiment reference {shown!r}: {what} failed: {_say(e)}") from None


def _say(e: BaseException) -> str:
    text = _first_line(e)
    return f"{type(e).__name__}: {text}" if text else type(e).__name__


def _attribute(module, attr: str, shown: str, where: str):
    """``module.attr``; ``where`` names the module as the user wrote it (a file's path, not
    the private module name it is imported under)."""
    missing = object()
    obj = _contained(lambda: getattr(module, attr, missing), f"reading {attr}", shown)
    if obj is missing:
        raise ExperimentError(f"experiment reference {shown!r}: {where} has no {attr!r}")
    return obj


def _import_file(path: Path, shown: str):
    digest = hashlib.sha1(str(path).encode()).hexdigest()[:10]
    name = f"_rfpt_user_{path.stem.replace('-', '_')}_{digest}"
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise ExperimentError(f"experiment reference {shown!r}: {path} is not a Python file")
    module = importlib.util.module_from_spec(spec)
    if str(path.parent) not in sys.path:
        sys.path.append(str(path.parent))  # its neighbours, after everything installed
    sys.modules[name] = module  # dataclasses and pickling look the module up by name
    try:
        # what a sweep's identity records (the bytes the loader reads right after)
        module.__rfpt_sha256__ = hashlib.sha256(path.read_bytes()).hexdigest()
        _contained(lambda: spec.loader.exec_module(module), f"importing {path}", shown)
    except BaseException:
        del sys.modules[name]
        raise
    return module


def _experiment(obj, attr: str, shown: str) -> Experiment:
    if not isinstance(obj, base.Experiment) and callable(obj):
        obj = _contained(obj, f"calling {attr}()", shown)
    if not isinstance(obj, base.Experiment):
        raise ExperimentError(
            f"experiment reference {shown!r}: got a {type(obj).__name__}, not an "
            "rfpt_jax.Experiment (or a function returning one)"
        )
    return obj


def _unshadowed(exp: Experiment, key: str, shown: str) -> Experiment:
    """``exp`` loaded by reference ``key``, unless its name is registered for another
    experiment (a file experiment called ``ch6-duffing``): its results would be taken for,
    and its ``runs/NAME`` would replace, the registered one's.  A variant defined in the
    registered experiment's own module (``ch6_duffing:EXPERIMENT_C2_PREDICTED``, one of the
    chapter's readings) keeps the name."""
    target = _named(exp.name)
    if target is None or target is exp:
        return exp
    if isinstance(target, str):
        if canonical(target) == key:
            return exp
        if canonical(target).split(":")[0] == key.split(":")[0]:
            return exp  # a variant beside the registered one in its module (a chapter's reading)
        try:
            if get(exp.name) is exp:  # the same object by another path (a factory)
                return exp
        except ExperimentError:
            pass
    raise ExperimentError(
        f"experiment reference {shown!r}: its name {exp.name!r} is already taken by a "
        "registered experiment (rfpt list); give it another name"
    )


class Experiments(Mapping[str, "Experiment"]):
    """A read-only view of the registered experiments by name, loaded on access."""

    def __getitem__(self, name: str) -> Experiment:
        if not isinstance(name, str) or ":" in name or _named(name) is None:
            raise KeyError(name)
        return get(name)

    def __iter__(self) -> Iterator[str]:
        return iter(names())

    def __len__(self) -> int:
        return len(names())

    def __contains__(self, name: object) -> bool:
        return isinstance(name, str) and ":" not in name and _named(name) is not None


#: every registered experiment by name (loaded on access)
EXPERIMENTS = Experiments()

__all__ = [
    "BUILTIN",
    "BUILTIN_INFO",
    "BUILTIN_NAMES",
    "ENTRY_POINT_GROUP",
    "EXPERIMENTS",
    "ExperimentError",
    "ExperimentInfo",
    "canonical",
    "get",
    "info",
    "names",
    "register",
    "resolve",
]
