"""Two coupled FitzHugh-Nagumo neurons, master and slave (thesis eq. 3.2, ch. 5.2).

State ``x = (x1, x2, y1, y2, u)``: master, slave and the slave's input current ``u``::

    x1' = phi_1(x1) - x2 - gc (x1 - y1) + I(t) + d1(t)                 (3.2)
    x2' = b1 x1
    y1' = phi_2(y1) - y2 - gc (y1 - x1) + I(t) + u + d2(t)
    y2' = b2 y1
    u'  = v                                  (the control, ch. 5.2: "properly setting u'")

with ``phi_i(z) = z (z - 1)(1 - a_i z)`` and ``I(t) = A_exct sin(2 pi f_exct t)``.  (3.1)
writes ``-I``; (3.2), used in ch. 5, writes ``+I``: ``+I`` is implemented.  The plant's input
is ``v = u'``, so the slave's first coordinate has relative degree 2 and the observed response
is its second derivative (the time derivative of ``y1'`` along the flow)::

    y1'' = phi_2'(y1) y1' - b2 y1 - gc (y1' - x1') + I'(t) + d2'(t) + v

**Disturbances** (ch. 5.2: "high-frequency periodic signals with half amplitude of the
external excitation I", frequency not given): ``d_i(t) = disturbance * D_i sin(2 pi f_i t)``
with ``D_1 = D_2 = A_exct / 2`` and the chosen ``f_1 = 10 Hz`` (master), ``f_2 = 15 Hz``
(slave), 8-12 times the excitation and incommensurate with it and with each other.
``disturbance`` is a 0/1 switch (0 by default) so the amplitudes stay one ``--set`` away.

**Sensing.** The controller works from sensed signals, not from the state (the slave's ``y2``
is not sensed; ch. 5.2.1: "simple sensors directly observing x1 and y1"), in the layout
:data:`SIGNAL_NAMES` ``= (x1, x1', x1'', y1, y1')``.  :meth:`FitzHughNagumo.signals` gives
their exact values (ideal sensors), :mod:`rfpt_jax.sensing` noisy, differentiated and filtered
estimates; the observed response ``y1''`` comes with them.

**Approximate inverse model** (ch. 5.2): the slave's structure with ``a^ = 12, b^ = 1.5,
gc^ = 0.5``, the known excitation, no disturbance, evaluated on the sensed signals::

    v = r - [phi^'(y1) y1' - b^ y1 - gc^ (y1' - x1') + I'(t)]

Only the sign of ``d y1'' / d v`` (+1, the same in plant and model) must be right for RFPT.
"""

from __future__ import annotations

import math
from typing import ClassVar

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike

from rfpt_jax.plant import AbstractPlant, Params

TRUE_PARAMS: dict[str, float] = {
    "a1": 10.0,
    "a2": 5.0,
    "b1": 1.0,
    "b2": 0.5,
    "gc": 0.02,
    "A_exct": 0.5,
    "f_exct": 1.271,
    "disturbance": 0.0,  # 0/1 switch of d1, d2
    "D1": 0.25,
    "f1": 10.0,
    "D2": 0.25,
    "f2": 15.0,
}
MODEL_PARAMS: dict[str, float] = {"a": 12.0, "b": 1.5, "gc": 0.5, "A_exct": 0.5, "f_exct": 1.271}
#: ch. 5.2 (Fig. 5.1) and ch. 5.2.1 (Fig. 5.3) initial states; ``u(0) = 0``
INITIAL_STATE: dict[str, float] = {"x1": 0.005, "x2": 0.005, "y1": -0.005, "y2": -0.005, "u": 0.0}
INITIAL_STATE_NOISE: dict[str, float] = {"x1": 0.0, "x2": 0.0, "y1": 0.005, "y2": 0.0, "u": 0.0}
SIGNAL_NAMES: tuple[str, ...] = ("x1", "x1_d", "x1_dd", "y1", "y1_d")

TWO_PI = 2.0 * math.pi


def phi(z: ArrayLike, a: ArrayLike) -> Array:
    """The cubic ``z (z - 1)(1 - a z)`` of (3.1)-(3.2)."""
    return z * (z - 1.0) * (1.0 - a * z)


def phi_prime(z: ArrayLike, a: ArrayLike) -> Array:
    """``d phi / dz = -3 a z^2 + 2 (1 + a) z - 1``."""
    return -3.0 * a * z**2 + 2.0 * (1.0 + a) * z - 1.0


def _sine(t, amp, freq):
    """``amp sin(2 pi f t)`` and its time derivative."""
    w = TWO_PI * freq
    return amp * jnp.sin(w * t), amp * w * jnp.cos(w * t)


class FitzHughNagumo(AbstractPlant):
    """Master/slave FHN pair (3.2); the control is the rate ``v = u'`` of the slave's input."""

    state_names: ClassVar[tuple[str, ...]] = ("x1", "x2", "y1", "y2", "u")
    input_names: ClassVar[tuple[str, ...]] = ("v",)
    signal_names: ClassVar[tuple[str, ...]] = SIGNAL_NAMES
    #: the model describes the slave neuron (3.2), phi_2 with a2 and y2' = b2 y1; the coupling
    #: gc and the excitation are shared
    model_parameters: ClassVar[dict[str, str]] = {
        "a": "a2",
        "b": "b2",
        "gc": "gc",
        "A_exct": "A_exct",
        "f_exct": "f_exct",
    }

    def excitation(self, t: ArrayLike, params: Params) -> tuple[Array, Array]:
        """``I(t)`` and ``I'(t)``."""
        return _sine(t, params["A_exct"], params["f_exct"])

    def disturbances(self, t: ArrayLike, params: Params) -> tuple[Array, Array, Array, Array]:
        """``d1, d1', d2, d2'`` (zero unless ``params["disturbance"]`` is 1)."""
        s = params["disturbance"]
        d1, d1_d = _sine(t, s * params["D1"], params["f1"])
        d2, d2_d = _sine(t, s * params["D2"], params["f2"])
        return d1, d1_d, d2, d2_d

    def _velocities(self, t, x, params):
        p = params
        x1, x2, y1, y2, u = x[0], x[1], x[2], x[3], x[4]
        drive, _ = self.excitation(t, p)
        d1, _, d2, _ = self.disturbances(t, p)
        x1_d = phi(x1, p["a1"]) - x2 - p["gc"] * (x1 - y1) + drive + d1
        y1_d = phi(y1, p["a2"]) - y2 - p["gc"] * (y1 - x1) + drive + u + d2
        return x1_d, y1_d

    def vector_field(self, t: ArrayLike, x: Array, u: Array, params: Params) -> Array:
        x1_d, y1_d = self._velocities(t, x, params)
        return jnp.stack([x1_d, params["b1"] * x[0], y1_d, params["b2"] * x[2], u[0]])

    def signals(self, t: ArrayLike, x: Array, params: Params) -> Array:
        """Exact sensed signals ``(x1, x1', x1'', y1, y1')`` (:data:`SIGNAL_NAMES`).

        ``x1''`` is the time derivative of ``x1'`` along (3.2); it does not depend on ``v``.
        """
        p = params
        x1, y1 = x[0], x[2]
        x1_d, y1_d = self._velocities(t, x, p)
        _, drive_d = self.excitation(t, p)
        _, d1_d, _, _ = self.disturbances(t, p)
        x1_dd = (
            phi_prime(x1, p["a1"]) * x1_d - p["b1"] * x1 - p["gc"] * (x1_d - y1_d) + drive_d + d1_d
        )
        return jnp.stack([x1, x1_d, x1_dd, y1, y1_d])

    def response(self, t: ArrayLike, x: Array, u: Array, params: Params) -> Array:
        """Realized ``y1''`` under the control ``v = u[0]``, shape ``(1,)``."""
        p = params
        y1 = x[2]
        x1_d, y1_d = self._velocities(t, x, p)
        _, drive_d = self.excitation(t, p)
        _, _, _, d2_d = self.disturbances(t, p)
        y1_dd = (
            phi_prime(y1, p["a2"]) * y1_d
            - p["b2"] * y1
            - p["gc"] * (y1_d - x1_d)
            + drive_d
            + d2_d
            + u[0]
        )
        return jnp.reshape(y1_dd, (1,))

    def inverse(self, t: ArrayLike, x: Array, r: Array, model: Params) -> Array:
        """Approximate inverse on the *sensed signals* ``x = (x1, x1', x1'', y1, y1')``:
        the ``v`` that gives ``y1'' = r`` in the model (slave structure, ``a^, b^, gc^``)."""
        m = model
        x1_d, y1, y1_d = x[1], x[3], x[4]
        _, drive_d = _sine(t, m["A_exct"], m["f_exct"])
        free = phi_prime(y1, m["a"]) * y1_d - m["b"] * y1 - m["gc"] * (y1_d - x1_d) + drive_d
        return r - free
