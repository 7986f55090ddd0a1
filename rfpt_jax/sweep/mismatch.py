"""Model error as a sweep axis: the parameter path ``mismatch`` (issue #16).

``mismatch = m`` moves every approximate-model parameter from the true plant's value
(``m = 0``: the controller knows the plant exactly) through the experiment's model (``m = 1``:
the default experiment) and beyond::

    p_model = p_true + m * (p_model_default - p_true)

for each model parameter with a true counterpart (:func:`model_pairs`).  ``p_true`` is the
point's plant value and ``p_model_default`` the point's model value, both after the other axes
of the grid, so a ``plant.*`` or ``model.*`` axis combines with ``mismatch``.

Which plant parameter is the truth behind a model parameter: the plant's
:attr:`~rfpt_jax.plant.AbstractPlant.model_parameters` (``{model name: plant name}``, declared
by the thesis's master/slave plants, whose model describes the *slave*), else the parameter of
the same name.  A pair whose default values are equal is left alone: the model is exact there,
and a ``plant.*`` axis on it must not drag the model away from it.  What the controller knows
exactly (:attr:`~rfpt_jax.plant.AbstractPlant.known_params`, e.g. ch. 6's excitation) is not
in ``params["model"]`` at all.
``docs/atlas.md`` lists what ``mismatch`` moves for every experiment.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import jax.numpy as jnp

from rfpt_jax.experiments.base import Experiment


def _leaves(group: Any) -> bool:
    return isinstance(group, Mapping) and all(
        isinstance(v, int | float) and not isinstance(v, bool) for v in group.values()
    )


def model_pairs(exp: Experiment) -> tuple[tuple[str, str], ...]:
    """``((model parameter, plant parameter), ...)`` that ``mismatch`` moves, in the model's
    order: pairs with a true counterpart whose default values differ.  Empty when the
    experiment has no ``model`` or ``plant`` parameter group."""
    params = exp.params
    model, plant = params.get("model"), params.get("plant")
    if not (_leaves(model) and isinstance(plant, Mapping)):
        return ()
    declared = exp.plant.model_parameters
    if declared is None:
        declared = {k: k for k in model}
    pairs = []
    for mk, pk in declared.items():
        if mk not in model or pk not in plant:
            continue
        true = plant[pk]
        if isinstance(true, int | float) and not isinstance(true, bool) and true != model[mk]:
            pairs.append((mk, pk))
    return tuple(pairs)


def apply_mismatch(
    params: Mapping[str, Any], pairs: tuple[tuple[str, str], ...], m: Any
) -> dict[str, Any]:
    """``params`` with ``model[mk] = plant[pk] + m (model[mk] - plant[pk])`` for every pair
    (traceable in ``m``; shapes: scalars)."""
    model = dict(params["model"])
    plant = params["plant"]
    for mk, pk in pairs:
        true = jnp.asarray(plant[pk], dtype=float)
        model[mk] = true + m * (jnp.asarray(model[mk], dtype=float) - true)
    return {**params, "model": model}
