"""Test-wide JAX configuration: float64 and strict dtype promotion, set at import, and one
persistent compilation cache per test run.

Strict promotion makes any implicit mixing of strongly typed dtypes (``int64 * float64``,
``float32 + float64``) an error, so the library code under test cannot silently change dtype
or lose precision.  Python scalars stay weakly typed and mix freely.  The whole suite runs under
it; no module falls back to ``"standard"``.

The compilation cache (:mod:`rfpt_jax.compile_cache`) is a fresh temporary directory for each
test run, never a user's: a program that several tests compile (a chapter's loop, the CLI's
sweep in a subprocess) is compiled once per run and loaded from it afterwards, and nothing an
earlier run left behind is read.  The process that starts the run creates it and removes it at
the end; pytest-xdist's workers and the CLI processes the tests start inherit it through the
environment (``RFPT_JAX_CACHE_DIR``).
"""

from __future__ import annotations

import os
import shutil
import tempfile

import jax

from rfpt_jax import compile_cache

#: the run's cache directory, set by the process that created it (its workers inherit it)
SESSION_CACHE = "RFPT_JAX_TEST_SESSION_CACHE"
_OWNER = SESSION_CACHE not in os.environ
if _OWNER:
    os.environ[SESSION_CACHE] = tempfile.mkdtemp(prefix="rfpt-jax-test-cache-")
os.environ[compile_cache.ENV] = os.environ[SESSION_CACHE]
compile_cache.enable_compilation_cache()

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_dtype_promotion", "strict")


def pytest_unconfigure(config) -> None:
    if _OWNER:
        shutil.rmtree(os.environ[SESSION_CACHE], ignore_errors=True)
