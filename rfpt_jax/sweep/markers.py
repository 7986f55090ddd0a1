"""Block done-markers of a sweep's store, and their verification (no JAX: ``rfpt report``
verifies a store with them, the sweep's resume does the same).

Every block written is read back and marked in ``DIR/blocks_done/<block id>`` with
:func:`block_record` of what was read: the number of points, how many have a finite primary
RMS and a class, the class counts and a SHA-256 of every variable's bytes in the store's
variable order (:func:`var_names`; since issue 25 recorded as ``variables`` in
``DIR/sweep.json``).  :func:`damaged_blocks` checks a whole store against its markers.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import zarr

from rfpt_jax.sweep.geometry import block_id, blocks

#: the directory of per-block done-markers inside a sweep's ``--out``
MARKS = "blocks_done"
#: the done-marker of a derived whole store (the reduced ``DIR/results.zarr`` of an
#: ``[uncertainty]`` sweep, :func:`store_record`)
SUMMARY_MARK = "results_done.json"

#: metric variables of a sweep result (float unless listed in ``BOOL_VARS``); ``max_abs_dG``,
#: ``noncontractive_fraction`` and ``contractive`` are on the induced 2-norm of the iteration's
#: Jacobian, ``max_rho_dG``, ``rho_noncontractive_fraction`` and ``rho_contractive`` on its
#: spectral radius (the same numbers for a scalar iteration; ``docs/sweeps.md``)
FLOAT_VARS = (
    "diverged_at",
    "max_abs_dG",
    "noncontractive_fraction",
    "max_rho_dG",
    "rho_noncontractive_fraction",
    "chatter_fraction",
    "gap_final",
    "max_abs_u",
)
BOOL_VARS = ("diverged", "solver_failed", "contractive", "rho_contractive")
#: the linearized contraction estimate of ch. 4.2 (``theory = true``, :mod:`.theory`)
THEORY_FLOAT_VARS = ("theory_max_abs_dG",)
THEORY_BOOL_VARS = ("theory_contractive",)


def var_names(
    error_names: Sequence[str], final_names: Sequence[str] = (), *, theory: bool = False
) -> list[str]:
    """The store's variables in the order the markers hash them."""
    errs = [f"{k}_{en}" for en in error_names for k in ("rms", "max_abs")]
    floats = list(FLOAT_VARS) + list(final_names) + list(THEORY_FLOAT_VARS if theory else ())
    bools = list(BOOL_VARS) + list(THEORY_BOOL_VARS if theory else ())
    return errs + floats + bools + ["stability"]


def is_bool_var(name: str) -> bool:
    return name in BOOL_VARS or name in THEORY_BOOL_VARS


def mark_path(marks: Path, sl: tuple[slice, ...]) -> Path:
    """The done-marker of block ``sl`` in the directory ``marks``."""
    return marks / block_id(sl)


def read_block(group, names: Sequence[str], sl: tuple[slice, ...]) -> dict[str, np.ndarray]:
    """The block's region of every result variable, as stored (``group``: a zarr group or the
    plan's :meth:`SweepPlan.arrays`)."""
    return {v: np.ascontiguousarray(group[v][sl]) for v in names}


def block_record(arrays: Mapping[str, np.ndarray]) -> dict[str, Any]:
    """What a block's done-marker records of its data as stored (``arrays`` from
    :func:`read_block`): the number of points, how many have a finite primary RMS and a class,
    the class counts, and a SHA-256 of every variable's bytes."""
    h = hashlib.sha256()
    for v, arr in arrays.items():
        h.update(v.encode())
        h.update(arr.dtype.str.encode())
        h.update(arr.tobytes())
    primary = next(v for v in arrays if v.startswith("rms_"))
    stability = arrays.get("stability", np.zeros(0, dtype="<U1"))  # a reduced store has none
    classes, counts = np.unique(stability, return_counts=True)
    return {
        "points": int(arrays[primary].size),
        "finite_rms": int(np.isfinite(arrays[primary]).sum()),
        "classified": int((stability != "").sum()),
        "classes": {str(c): int(n) for c, n in zip(classes, counts, strict=True)},
        "sha256": h.hexdigest(),
    }


def store_arrays(group) -> dict[str, np.ndarray]:
    """Every array of a zarr group (data and coordinates, the draws of an ``[uncertainty]``
    sweep among them), whole, by sorted name (``group``: or its arrays already read)."""
    names = group.keys() if isinstance(group, Mapping) else group.array_keys()
    return {str(v): np.ascontiguousarray(group[v][...]) for v in sorted(names)}


def store_record(group) -> dict[str, Any]:
    """The done-marker of a whole derived store (``DIR/results.zarr`` of an ``[uncertainty]``
    sweep): :func:`block_record` of every array (:func:`store_arrays`), with their names.
    ``group``: a zarr group, or its arrays already read whole (a mapping of name to array)."""
    arrays = store_arrays(group)
    return {"variables": list(arrays), **block_record(arrays)}


def check_store(
    store: Path, mark: Path, stored: Mapping[str, np.ndarray] | None = None
) -> str | None:
    """``None`` if the whole ``store`` matches its :func:`store_record` marker ``mark``, else
    what is wrong (a missing or unreadable marker or store, an array added, lost or changed).
    ``stored``: every array of ``store``, already read whole as stored (``rfpt report``'s one
    read, :func:`rfpt_jax.sweep.arrays.read_store`); default: read from ``store``."""
    try:
        recorded = json.loads(mark.read_text())
    except Exception as e:  # missing or unreadable marker
        return "no done-marker" if isinstance(e, FileNotFoundError) else "unreadable done-marker"
    try:
        found = store_record(
            stored if stored is not None else zarr.open_group(str(store), mode="r")
        )
    except Exception as e:  # a store, array or chunk that does not read (zarr, blosc, OS)
        return f"unreadable ({type(e).__name__})"
    if found == recorded:
        return None
    if not isinstance(recorded, dict):
        return "unreadable done-marker"
    if found["variables"] != recorded.get("variables"):
        return "its arrays differ from its marker"
    return "data differs from its marker"


def verify_block(mark: Path, group, names: Sequence[str], sl: tuple[slice, ...]) -> bool:
    """True if the block's marker ``mark`` matches the data that is in the store now (a
    deleted or corrupt chunk, or a marker without data, is False)."""
    return _check_block(mark, group, names, sl) is None


def _check_block(mark: Path, group, names: Sequence[str], sl: tuple[slice, ...]) -> str | None:
    """``None`` if block ``sl`` matches its marker, else what is wrong with it, naming the
    variable where the marker or the read tells which (``group``: a zarr group, or its arrays
    already read whole)."""
    try:
        recorded = json.loads(mark.read_text())
    except Exception as e:  # missing or unreadable marker
        return "no done-marker" if isinstance(e, FileNotFoundError) else "unreadable done-marker"
    data = {}
    for v in names:
        try:
            data[v] = np.ascontiguousarray(group[v][sl])
        except Exception:  # a corrupt chunk (blosc, zarr, OS)
            return f"{v} unreadable"
    found = block_record(data)
    if found == recorded:
        return None
    if not isinstance(recorded, dict):
        return "unreadable done-marker"
    primary = next(v for v in names if v.startswith("rms_"))
    if found["finite_rms"] != recorded.get("finite_rms"):
        return f"{primary} differs from its marker"
    if found["classified"] != recorded.get("classified") or found["classes"] != recorded.get(
        "classes"
    ):
        return "stability differs from its marker"
    return "data differs from its marker"


def damaged_blocks(
    store: Path,
    marks: Path,
    names: Sequence[str],
    block: Sequence[int] | None = None,
    *,
    group: Any = None,
    stored: Mapping[str, np.ndarray] | None = None,
) -> list[str]:
    """``"<block id> (<what>)"`` for every block of ``store`` (a zarr store of a sweep) that
    does not match its marker in ``marks``, in C order; empty if every one does.  ``block``:
    the block shape (default: the chunks of the store's first variable, which are the
    blocks).  ``group``: ``store`` already open; ``stored``: its arrays already read whole as
    stored (``rfpt report``'s one read, :func:`rfpt_jax.sweep.arrays.read_store`), each block
    then checked on its slice of them instead of read again."""
    group = group if group is not None else zarr.open_group(str(store), mode="r")
    shape = tuple(group[names[0]].shape)
    block = tuple(block) if block is not None else tuple(group[names[0]].chunks)
    source = stored if stored is not None else group
    out = []
    for sl in blocks(shape, block):
        what = _check_block(mark_path(marks, sl), source, names, sl)
        if what is not None:
            out.append(f"{block_id(sl)} ({what})")
    return out
