"""Stability classes of a closed loop, from its in-loop metrics (what the sweep heatmaps show).

Decided in this order, the first that applies wins:

``diverged``
    the state or control turned non-finite or left the loop's ``bound``, or the ODE solver
    failed on some cycle.
``false_fixed_point``
    the transformed quantity ended within ``gap_tol`` (relative, default 1 %) of ``-K``, RFPT's
    second fixed point (ch. 4.3; escaping it is what ch. 8.1's stabilization is for).
``chattering``
    the ch. 8.1 detector ``buf_n = beta buf_{n-1} + <u_{n-1}, u_n>`` was negative on more than
    ``chatter_min`` (default 25 %) of the window's cycles: the control sign flips from cycle to
    cycle instead of following the plant.
``converged``
    bounded, and the window RMS of the errors the class is decided on is at most
    ``tolerance`` (default ``1e-3``, in the units of those errors; a sweep config sets its
    own).  Over several error components the norm is the largest of their RMS values (the
    worst component, :func:`class_rms`); which errors enter is the experiment's
    ``class_errors`` (default: all of them) or the sweep config's ``class_errors``.
``bounded``
    everything else: stays bounded but tracks worse than ``tolerance``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

CLASSES: tuple[str, ...] = ("converged", "bounded", "false_fixed_point", "chattering", "diverged")
DEFAULT_TOLERANCE = 1e-3
DEFAULT_GAP_TOL = 1e-2
DEFAULT_CHATTER_MIN = 0.25


def class_rms(rms: ArrayLike, indices: Sequence[int]) -> np.ndarray:
    """The RMS a class is decided on: the largest over the error components ``indices`` of
    ``rms`` (shape ``(*batch, n_errors)`` -> ``(*batch,)``).  ``inf`` where a point diverged
    (every component is), ``NaN`` where it has no window samples.  For one component it is
    that component's RMS, unchanged."""
    rms = np.asarray(rms, dtype=float)
    picked = rms[..., list(indices)]
    if picked.shape[-1] == 1:
        return picked[..., 0]
    return np.max(picked, axis=-1)


def classify(
    rms: ArrayLike,
    diverged: ArrayLike,
    solver_failed: ArrayLike,
    gap_final: ArrayLike,
    chatter_fraction: ArrayLike,
    *,
    tolerance: float = DEFAULT_TOLERANCE,
    gap_tol: float = DEFAULT_GAP_TOL,
    chatter_min: float = DEFAULT_CHATTER_MIN,
) -> np.ndarray:
    """Class name per point (any shape; NaN ``gap_final`` means "no RFPT transform")."""
    rms = np.asarray(rms, dtype=float)
    gap = np.asarray(gap_final, dtype=float)
    chatter = np.nan_to_num(np.asarray(chatter_fraction, dtype=float), nan=0.0)
    out = np.full(rms.shape, "bounded", dtype="<U17")
    out[rms <= tolerance] = "converged"
    out[chatter > chatter_min] = "chattering"
    out[np.nan_to_num(gap, nan=np.inf) < gap_tol] = "false_fixed_point"
    out[np.asarray(diverged, dtype=bool) | np.asarray(solver_failed, dtype=bool)] = "diverged"
    return out


def classify_metrics(
    m, rms: ArrayLike, error_names: Sequence[str], decided_on: Sequence[str], *,
    tolerance: float = DEFAULT_TOLERANCE,
) -> np.ndarray:  # fmt: skip
    """Class per point of a batch of loop metrics on the host (a :class:`rfpt_jax.loop.Metrics`
    of numpy arrays, shape ``(*batch,)`` per field) with window RMS ``rms`` (``(*batch,
    n_errors)``, :func:`rfpt_jax.loop.window_rms`): :func:`classify` on the largest RMS of the
    errors ``decided_on`` (:func:`class_rms`), the chattering share of the window's cycles, a
    solver failure as divergence.  The one rule of a sweep's points and a tune's held-out draws."""
    count = np.asarray(m.count)
    chatter = np.where(count > 0, np.asarray(m.chatter) / np.maximum(count, 1), np.nan)
    names = list(error_names)
    return classify(
        class_rms(rms, [names.index(e) for e in decided_on]),
        m.diverged,
        np.asarray(m.solver_failures) > 0,
        m.gap_final,
        chatter,
        tolerance=tolerance,
    )
