"""Test-wide JAX configuration: float64 and strict dtype promotion, set at import.

Strict promotion makes any implicit mixing of strongly typed dtypes (``int64 * float64``,
``float32 + float64``) an error, so the library code under test cannot silently change dtype
or lose precision.  Python scalars stay weakly typed and mix freely.  The whole suite runs under
it; no module falls back to ``"standard"``.
"""

from __future__ import annotations

import os

import jax

# the suite never reads or writes a user's persistent compilation cache (rfpt_jax.compile_cache):
# results and compile counts must not depend on what an earlier run left there
os.environ["RFPT_JAX_CACHE_DIR"] = "off"

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_dtype_promotion", "strict")
