"""Parameter pytrees addressed by dotted paths (``"rfpt.G2.A"``, ``"plant.alpha2"``).

A leaf is a number or a (nested) list of numbers: a vector-valued parameter such as the knots
of a ζ schedule (``rfpt.G1.zeta_knots``) or a network's weight matrix (``nn.W1``).
:func:`as_arrays` turns a tree into float arrays, one per leaf, the form the loop is traced with.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Iterator, Mapping
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np


class ParameterPathError(KeyError):
    """A dotted path that names no leaf of the parameter tree."""

    def __str__(self) -> str:  # KeyError quotes its message; keep it one readable line
        return str(self.args[0])


def leaf_paths(tree: Mapping[str, Any], prefix: str = "") -> Iterator[str]:
    """All dotted paths to leaves, in insertion order."""
    for k, v in tree.items():
        path = f"{prefix}{k}"
        if isinstance(v, Mapping):
            yield from leaf_paths(v, path + ".")
        else:
            yield path


def get_node(tree: Mapping[str, Any], path: str) -> Any:
    """The leaf or group at ``path``."""
    node: Any = tree
    for part in path.split("."):
        if not isinstance(node, Mapping) or part not in node:
            raise ParameterPathError(_unknown(tree, path))
        node = node[part]
    return node


def get_path(tree: Mapping[str, Any], path: str) -> Any:
    node = get_node(tree, path)
    if isinstance(node, Mapping):
        raise ParameterPathError(f"parameter path {path!r} names a group, not a value")
    return node


def as_arrays(tree: Mapping[str, Any]) -> dict[str, Any]:
    """``tree`` with every leaf a float array (lists become vectors/matrices, not sub-trees)."""
    return jax.tree.map(
        lambda v: jnp.asarray(v, dtype=float), dict(tree), is_leaf=lambda v: isinstance(v, list)
    )


def set_path(tree: Mapping[str, Any], path: str, value: Any) -> dict[str, Any]:
    """A deep copy of ``tree`` with the leaf at ``path`` replaced; the leaf must exist.

    A scalar leaf takes a finite number; a list leaf takes a list of finite numbers of the same
    nesting depth (its length may differ: a ζ schedule with more knots).
    """
    old = get_path(tree, path)
    if isinstance(old, list | tuple | np.ndarray):
        arr = np.asarray(value, dtype=float) if _is_numeric_list(value) else None
        if arr is None or arr.ndim != np.asarray(old, dtype=float).ndim or arr.size == 0:
            depth = np.asarray(old, dtype=float).ndim
            raise ValueError(f"parameter {path!r} is a {depth}-d list of numbers, got {value!r}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"parameter {path!r} must be finite, got {value!r}")
        value = arr.tolist()
    else:
        if isinstance(value, bool) or not isinstance(value, int | float | np.floating):
            raise ValueError(f"parameter {path!r} is a number, got {value!r}")
        if not math.isfinite(value):
            raise ValueError(f"parameter {path!r} must be finite, got {value!r}")
        value = float(value)
    new = copy.deepcopy(dict(tree))
    node = new
    parts = path.split(".")
    for part in parts[:-1]:
        node[part] = dict(node[part])
        node = node[part]
    node[parts[-1]] = value
    return new


def replace_leaf(tree: Mapping[str, Any], path: str, value: Any) -> dict[str, Any]:
    """``tree`` with the node at ``path`` replaced by ``value`` (any pytree, traced values
    allowed); only the mappings along the path are copied.  The path is not checked."""
    head, _, rest = path.partition(".")
    new = dict(tree)
    new[head] = replace_leaf(tree[head], rest, value) if rest else value
    return new


def _is_numeric_list(value: Any) -> bool:
    if isinstance(value, list | tuple | np.ndarray):
        return all(_is_numeric_list(v) for v in value)
    return isinstance(value, int | float | np.floating) and not isinstance(value, bool)


def _unknown(tree: Mapping[str, Any], path: str) -> str:
    known = list(leaf_paths(tree))
    head = path.split(".")[0]
    close = [p for p in known if p.startswith(head + ".")] or known
    return f"unknown parameter path {path!r}; known paths include: {', '.join(close[:12])}"
