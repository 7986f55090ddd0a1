"""The shapes of an experiment, checked once at the edge before anything is compiled.

:func:`check_shapes` evaluates, in one :func:`jax.eval_shape` trace (abstract values only:
nothing is computed and nothing compiled), every function of a user's experiment a run
traces:

* ``initial_state(params)``: ``(nx,)``, ``nx = len(plant.state_names)``;
* ``plant.vector_field(t, x, u, params)``: ``(nx,)`` for ``u`` of shape ``(nu,)``,
  ``nu = len(plant.input_names)``;
* ``plant.response(t, x, u, params)``: ``(nr,)``, or a scalar for one response, where ``nr`` is
  the number of coordinates the controller's tracking function gives (``Tracking.q``), the
  dimension of the desired response ``r_d`` it is compared with;
* ``error_fn(t, x, params)``: ``(len(error_names),)``, or a scalar for one error name;
* for every controller: ``tracking(meas, params)`` (every coordinate of ``q``'s shape),
  ``plant.inverse(t, x, r, model)`` for ``r`` of shape ``(nr,)``: ``(nu,)``, or a scalar for
  one input, and one cycle of ``controller.init``/``controller.update`` (which is where a
  scalar transform given a vector signal is refused, :func:`rfpt_jax.rfpt.g2`): its control
  ``(nu,)`` and desired response ``(nr,)``.

A mismatch is one :class:`~rfpt_jax.signals.ShapeError` naming the function, the shape
expected and the shape it returned (one line; ``rfpt`` prints it with exit code 2).  The
registry's :func:`~rfpt_jax.experiments.registry.resolve`, through which every job (``rfpt
run``, ``rfpt sweep``, ``rfpt tune``, :func:`~rfpt_jax.run_experiment`) gets its experiment,
runs it once per experiment object and process.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

import jax
import jax.numpy as jnp

from rfpt_jax.controllers import Controller, Measurement, _tracked, model_params
from rfpt_jax.errors import ShapeError
from rfpt_jax.experiments.base import Experiment
from rfpt_jax.params import as_arrays
from rfpt_jax.usercode import traced

#: experiments already checked in this process (by id; the object is kept so the id stays its)
_CHECKED: dict[int, Experiment] = {}


def _shape(value: Any) -> tuple[int, ...]:
    return tuple(value.shape)


def _want(shape: tuple[int, ...], scalar_ok: bool) -> str:
    return f"shape {shape}" + (" or a scalar" if scalar_ok else "")


def _check(what: str, got: Any, shape: tuple[int, ...], why: str = "") -> None:
    """``got`` (an abstract value) must have ``shape``, or be a scalar where ``shape == (1,)``."""
    if not hasattr(got, "shape"):
        raise ShapeError(f"{what} returned a {type(got).__name__}; expected an array of {shape}")
    actual = _shape(got)
    if actual == shape or (shape == (1,) and actual == ()):
        return
    why = f" ({why})" if why else ""
    raise ShapeError(f"{what} has shape {actual}; expected {_want(shape, shape == (1,))}{why}")


def _eval(fn: Callable[..., Any], *args: Any) -> Any:
    """``fn(*args)`` inside the one trace, its outputs made arrays as :func:`jax.eval_shape`
    makes them (a Python scalar has shape ``()``; a value that is not a JAX type is refused)."""
    return jax.tree.map(_array, fn(*args))


def _array(v: Any) -> jax.Array:
    return v if isinstance(v, jax.Array) else jnp.asarray(v)


def _arg(shape: tuple[int, ...], dtype: Any) -> jax.Array:
    """An argument of ``shape`` inside the one trace of :func:`check_shapes`: a traced value
    like any input (its zeros are never read; only shapes are evaluated)."""
    return jnp.zeros(shape, dtype)


def check_shapes(exp: Experiment, params: Mapping[str, Any] | None = None) -> None:
    """Raise :class:`~rfpt_jax.signals.ShapeError` unless every function of ``exp`` returns
    the shape the loop needs (module docstring); ``params`` default to ``exp.params``.

    Every check runs in one :func:`jax.eval_shape` trace (one call instead of one per function:
    issue 26), in the order listed in the module docstring, so the first mismatch is the one
    reported.  Shapes: ``params`` is the experiment's parameter tree; nothing is returned.
    """
    if not exp.controllers:  # chapter analysis only (plants-gallery): no loop to check
        return
    p = as_arrays(exp.params if params is None else params)
    jax.eval_shape(lambda p: _check_all(exp, p), p)


def _check_all(exp: Experiment, p: Mapping[str, Any]) -> None:
    """The checks of :func:`check_shapes`, traced once with abstract parameters ``p``."""
    plant = exp.plant
    name = type(plant).__name__
    nx, nu, ne = len(plant.state_names), len(plant.input_names), len(exp.error_names)
    f64 = jnp.result_type(float)
    t = _arg((), f64)
    u = _arg((nu,), f64)

    x = _eval(exp.initial_state, p)
    _check("initial_state(params)", x, (nx,), f"one value per state of {name}.state_names")
    x = _arg((nx,), f64)
    dx = _eval(plant.vector_field, t, x, u, p["plant"])
    _check(f"{name}.vector_field(t, x, u, params)", dx, (nx,), "one derivative per state")
    r = _eval(plant.response, t, x, u, p["plant"])
    if not hasattr(r, "shape") or len(_shape(r)) > 1:
        got = _shape(r) if hasattr(r, "shape") else type(r).__name__
        raise ShapeError(
            f"{name}.response(t, x, u, params) has shape {got}; expected 1-D (nr,) or a scalar"
        )
    nr_response = math.prod(_shape(r))
    e = _eval(exp.error_fn, t, x, p)
    names = ", ".join(exp.error_names)
    _check("error_fn(t, x, params)", e, (ne,), f"one per error name: {names}")

    if "model" not in p:  # no approximate model: nothing to invert; what needs one says so
        return
    for cname in exp.controllers:
        _check_controller(exp, cname, exp.controllers[cname](), p, x, r, nr_response)


def _check_controller(
    exp: Experiment, cname: str, controller: Controller, p, x, r, nr_response: int
) -> None:
    plant = exp.plant
    name = type(plant).__name__
    nu = len(plant.input_names)
    f64 = jnp.result_type(float)
    t = _arg((), f64)
    r_obs = _arg((nr_response,), f64)
    meas = Measurement(t, x, r_obs, _arg((), jnp.bool_))
    where = f"controller {cname}"
    nr = nr_response
    if controller.tracking is not None:
        tr = _eval(_tracked, controller.tracking, meas, p)
        nr = _shape(tr.q)[0]
        _check(
            f"{name}.response(t, x, u, params)",
            r,
            (nr,),
            f"one per coordinate of the tracking function's q, {where}",
        )
        model = model_params(plant, p)
        v = _eval(plant.inverse, t, x, _arg((nr,), f64), model)
        _check(
            f"{name}.inverse(t, x, r, model)",
            v,
            (nu,),
            f"one per input {', '.join(plant.input_names)}, for r of shape ({nr},), {where}",
        )
    state = _eval(controller.init, p, meas)
    info, _ = _eval(controller.update, state, meas, p, _arg((), f64))
    _check(f"the control u of {where}", info.u, (nu,), f"inputs {', '.join(plant.input_names)}")
    _check(
        f"the desired response r_d of {where}",
        info.r_d,
        (nr_response,),
        f"{name}.response(t, x, u, params) has {nr_response}",
    )


def checked(exp: Experiment) -> Experiment:
    """``exp`` after :func:`check_shapes` (once per experiment object and process)."""
    if _CHECKED.get(id(exp)) is not exp:
        with traced(f"experiment {exp.name!r}"):  # the user's functions run here first
            check_shapes(exp)
        _CHECKED[id(exp)] = exp
    return exp
