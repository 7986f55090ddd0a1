"""A sweep's identity: everything its stored result depends on, so that a resume or a rerun
never mixes two computations (issue 25).

:func:`identity` of a :class:`~rfpt_jax.sweep.config.SweepConfig` is a JSON object of

* ``config``: the digest of the sweep config as written (grid, horizon, window, tolerance,
  controller or controllers, refinement, theory);
* ``settings``: the resolved controller, ``horizon``, ``window``, ``dt_cycle``, ``substeps``
  and ``tolerance`` (the experiment's defaults where the config gives none; a setting swept
  as an axis, ``sim.dt_cycle``: the list of its values);
* ``parameters``: the experiment's resolved parameter tree, leaf by leaf (the base every
  point's grid values replace leaves of);
* ``experiment``: its name, the reference workers resolve it by, and what it was built from
  (:func:`rfpt_jax.experiments.registry.source_of`): a file reference's bytes, or a module's
  (a built-in's, an entry point's) package version and bytes.

It is stored in ``sweep.json`` and in the result store's attributes; :func:`differences`
names, in one phrase, what changed between two identities (a parameter with both values, a
setting, the experiment's file or package version, the config).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from typing import Any

import numpy as np

from rfpt_jax.experiments.registry import ExperimentError, source_of
from rfpt_jax.params import get_path, leaf_paths
from rfpt_jax.sweep.dims import SETTING_AXES


def _plain(value: Any) -> Any:
    """A parameter leaf as JSON (a float, or nested lists of floats)."""
    arr = np.asarray(value, dtype=float)
    return arr.tolist()


def identity(cfg: Any) -> dict[str, Any]:
    """The identity of ``cfg``'s computation, a :class:`~rfpt_jax.sweep.config.SweepConfig`
    (typed ``Any`` here: the config module builds it with this one)."""
    exp = cfg.exp
    text = json.dumps(cfg.source, sort_keys=True, default=str)
    ref = cfg.reference
    try:
        source = source_of(ref) if ref is not None else {"registered": cfg.experiment}
    except ExperimentError:  # resolved a moment ago; a file removed since cannot be vouched for
        source = {"unavailable": str(ref)}
    settings = {
        "controller": cfg.controller,
        "controllers": list(cfg.controllers) if cfg.controllers else None,
        "horizon": cfg.horizon,
        "window": list(cfg.window),
        "dt_cycle": cfg.dt_cycle,
        "substeps": cfg.substeps,
        "tolerance": cfg.tolerance,
        "class_errors": list(getattr(cfg, "class_errors", ())),
    }
    for a in cfg.axes:  # a setting swept as an axis: its values (a part's: its own value)
        if a.path in SETTING_AXES:
            settings[SETTING_AXES[a.path][0]] = a.values.tolist()
    return {
        "config": hashlib.sha256(text.encode()).hexdigest()[:16],
        "settings": settings,
        "parameters": {p: _plain(get_path(exp.params, p)) for p in leaf_paths(exp.params)},
        "experiment": {"name": cfg.experiment, "reference": ref, "source": source},
    }


def digest(ident: Mapping[str, Any]) -> str:
    """A short digest of an identity (what ``sweep.json``'s ``digest`` holds)."""
    text = json.dumps(ident, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _changed(old: Mapping[str, Any], new: Mapping[str, Any], what: str) -> list[str]:
    keys = list(dict.fromkeys([*old, *new]))
    out = []
    for k in keys:
        if k not in old:
            out.append(f"{what} {k} added ({new[k]!r})")
        elif k not in new:
            out.append(f"{what} {k} removed (was {old[k]!r})")
        elif old[k] != new[k]:
            out.append(f"{what} {k} {old[k]!r} -> {new[k]!r}")
    return out


def differences(old: Mapping[str, Any] | None, new: Mapping[str, Any]) -> str:
    """What changed from identity ``old`` to ``new``, in one phrase (``""``: nothing)."""
    if not isinstance(old, Mapping) or "experiment" not in old:
        return "it was written by an earlier rfpt_jax that recorded no experiment identity"
    parts: list[str] = []
    oe, ne = old.get("experiment") or {}, new["experiment"]
    if oe.get("name") != ne["name"] or oe.get("reference") != ne["reference"]:
        parts.append(f"experiment {oe.get('reference') or oe.get('name')!r} -> "
                     f"{ne['reference'] or ne['name']!r}")  # fmt: skip
    parts += _changed(old.get("parameters") or {}, new["parameters"], "parameter")
    parts += _changed(old.get("settings") or {}, new["settings"], "setting")
    os_, ns = oe.get("source") or {}, ne["source"]
    if os_ != ns:
        if "file" in ns and os_.get("file") == ns["file"]:
            parts.append(f"the experiment's file {ns['file']!r} changed")
        elif "version" in ns and os_.get("version") != ns["version"]:
            parts.append(f"{ns['package']} {os_.get('version')} -> {ns['version']}")
        elif "module" in ns and os_.get("module") == ns["module"]:
            parts.append(f"module {ns['module']}'s source changed")
        else:
            parts.append("the experiment's source changed")
    if old.get("config") != new["config"]:
        parts.append("the sweep config changed")
    if len(parts) > 4:
        parts = [*parts[:3], f"and {len(parts) - 3} more"]
    return "; ".join(parts)
