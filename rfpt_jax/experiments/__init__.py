"""Experiments: the :class:`Experiment` type, its runner, the registry, one module per chapter.

``get(ref)`` resolves a name (``"ch6-duffing"``), a module reference
(``"package.module:ATTR"``) or a file reference (``"path/to/file.py:ATTR"``); see
:mod:`rfpt_jax.experiments.registry`.  The chapter modules are imported on first use only.
"""

from __future__ import annotations

from rfpt_jax.experiments.base import Case, Claim, Experiment, Reading, Settings
from rfpt_jax.experiments.registry import (
    BUILTIN_NAMES,
    ENTRY_POINT_GROUP,
    EXPERIMENTS,
    ExperimentError,
    canonical,
    get,
    names,
    register,
)

__all__ = [
    "BUILTIN_NAMES",
    "ENTRY_POINT_GROUP",
    "EXPERIMENTS",
    "Case",
    "Claim",
    "Reading",
    "Experiment",
    "ExperimentError",
    "Settings",
    "canonical",
    "get",
    "names",
    "register",
]
