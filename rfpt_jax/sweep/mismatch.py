"""Model error as a sweep axis: the parameter path ``mismatch`` (issue #16).

``mismatch = m`` moves every approximate-model parameter from the true plant's value
(``m = 0``: the controller knows the plant exactly) through the experiment's model (``m = 1``:
the default experiment) and beyond::

    p_model = p_true + m * (p_model_default - p_true)

for each model parameter with a true counterpart (:func:`model_pairs`).  ``p_true`` is the
point's plant value and ``p_model_default`` the point's model value, both after the other axes
of the grid, so a ``plant.*`` or ``model.*`` axis combines with ``mismatch``.

Which plant parameter is the truth behind a model parameter: the plant's own
``model_parameters`` mapping (``{model name: plant name}``) where it declares one, else
:data:`MODEL_OF_PLANT` for the plants of the thesis whose names differ (the model describes the
*slave* of a master/slave pair), else the parameters of the same name.  A pair whose default
values are equal is left alone: the model is exact there, and a ``plant.*`` axis on it (e.g.
``plant.omega`` of ch. 6, which the model follows) must not drag the model away from it.
``docs/atlas.md`` lists what ``mismatch`` moves for every experiment.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import jax.numpy as jnp

from rfpt_jax.experiments.base import Experiment

#: ``{plant class: {model parameter: plant parameter}}`` where the names differ
MODEL_OF_PLANT: dict[str, dict[str, str]] = {
    # slave (3.7): y2' = -delta2 y2 + alpha2 y1 - beta2 y1^3 + a cos(omega t) + u
    "Duffing": {"alpha": "alpha2", "beta": "beta2", "delta": "delta2", "a": "a", "omega": "omega"},
    # slave neuron (3.2): phi_2 with a2, y2' = b2 y1; the coupling gc is shared
    "FitzHughNagumo": {"a": "a2", "b": "b2", "gc": "gc", "A_exct": "A_exct", "f_exct": "f_exct"},
    # slave circuit (3.5): the model names the master's parameters but models the slave
    "MatsumotoChua": {"C1": "C1s", "C2": "C2s", "L": "Ls", "G": "Gs", "Ss": "Sss", "Sb": "Sbs"},
}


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
    declared = getattr(exp.plant, "model_parameters", None)
    if declared is None:
        declared = MODEL_OF_PLANT.get(type(exp.plant).__name__)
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
