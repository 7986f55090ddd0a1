"""float64 guard.

RFPT multiplies huge ``K`` by tiny ``A`` and subtracts ``K`` again (eq. 4.6/4.8): with
``K = -1e6`` and ``A = 5e-7`` the result cancels catastrophically in float32.  The library
therefore runs in 64-bit mode: importing any part of :mod:`rfpt_jax` turns it on (the package's
``__init__`` calls :func:`enable_x64` before anything else), in any import order, before any
array is built.  A user who turns it off again afterwards gets :class:`PrecisionError` from
:func:`rfpt_jax.simulate` instead of float32 garbage.
"""

from __future__ import annotations

import jax


class PrecisionError(RuntimeError):
    """Raised when a simulation is requested while JAX runs in float32."""


def enable_x64() -> None:
    """Switch JAX to float64 (must happen before arrays are created)."""
    jax.config.update("jax_enable_x64", True)


def require_x64() -> None:
    """Raise :class:`PrecisionError` unless JAX's default float is float64."""
    if not jax.config.read("jax_enable_x64"):
        raise PrecisionError(
            "rfpt_jax needs float64: call rfpt_jax.enable_x64() (or set JAX_ENABLE_X64=1) "
            "before creating arrays; RFPT's large K and small A cancel in float32"
        )
