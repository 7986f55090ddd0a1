"""The plant interface every thesis plant (and a user's own) implements.

A plant is an ``eqx.Module`` with pure methods in python-control's argument order
``f(t, x, u, params)``:

* ``vector_field(t, x, u, params)``: the true dynamics ``dx/dt`` (``params`` = true values);
* ``response(t, x, u, params)``: the realized response the RFPT loop observes (e.g. the slave's
  acceleration), evaluated with the true dynamics;
* ``inverse(t, x, r, model)``: the *approximate* inverse model ``u = phi_appr^{-1}(r)`` that maps
  a desired response to a control, with the approximate parameters ``model``;
* ``state_names`` / ``input_names``: labels for ``.states`` and ``.inputs`` in results.

``params`` and ``model`` are mappings of traced arrays, so any of them can be swept or
differentiated without recompiling.
"""

from __future__ import annotations

import abc
from collections.abc import Mapping
from typing import ClassVar

import equinox as eqx
from jaxtyping import Array, ArrayLike

Params = Mapping[str, ArrayLike]


class AbstractPlant(eqx.Module):
    """Subclass it with ``state_names`` and ``input_names`` (plain class attributes) and the
    three methods; shapes: ``x`` is ``(len(state_names),)``, ``u`` is
    ``(len(input_names),)``, the response ``r`` is ``(nr,)`` or, for one response, a scalar."""

    state_names: ClassVar[tuple[str, ...]] = ()
    input_names: ClassVar[tuple[str, ...]] = ()
    #: true-plant parameters the controller knows exactly (a known excitation): the
    #: controllers hand them to ``inverse`` from ``params["plant"]``
    #: (:func:`rfpt_jax.controllers.model_params`), so ``params["model"]`` holds only what the
    #: model may get wrong and one setting moves plant and model alike
    known_params: ClassVar[tuple[str, ...]] = ()
    #: ``{model parameter: true-plant parameter}`` where the model's names differ from the
    #: plant's (the model of a master/slave pair describes the slave); ``None``: the same
    #: names.  What the sweeps' ``mismatch`` axis moves (:mod:`rfpt_jax.sweep.mismatch`)
    model_parameters: ClassVar[Mapping[str, str] | None] = None

    def __check_init__(self):
        if not self.state_names or not self.input_names:
            raise TypeError(f"{type(self).__name__} must set state_names and input_names")

    @abc.abstractmethod
    def vector_field(self, t: ArrayLike, x: Array, u: Array, params: Params) -> Array:
        """``dx/dt`` of the true plant, shape ``(nx,)``; ``u`` is held over the cycle."""

    @abc.abstractmethod
    def response(self, t: ArrayLike, x: Array, u: Array, params: Params) -> Array:
        """The response the controller observes (e.g. an acceleration), ``(nr,)`` or scalar."""

    @abc.abstractmethod
    def inverse(self, t: ArrayLike, x: Array, r: Array, model: Params) -> Array:
        """The approximate model's control for the desired response ``r`` (shape ``(nr,)``):
        ``(nu,)``, or a scalar for one input."""
