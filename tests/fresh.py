"""Python code run in a fresh interpreter: no JAX imported and one thread, as at a command's
start, where a :class:`rfpt_jax.drawpool.DrawPool` forks (in the test process, which has JAX
imported, it never does)."""

from __future__ import annotations

import subprocess
import sys
from typing import Any


def python(code: str, *, timeout: float = 120, text: bool = True, **kwargs: Any):
    """``python -c code``: the completed process, its output captured (``text``: as str)."""
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=text,
                          timeout=timeout, check=False, **kwargs)  # fmt: skip
