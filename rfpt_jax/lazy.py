"""Lazy loading, the one place where rfpt_jax imports a module on first use (issue 26).

A command pays only for what it uses: ``rfpt --help``, ``rfpt list`` and ``rfpt report`` never
import JAX, and ``rfpt run`` never imports the sweep or tune code (``docs/engine.md``).  Two
forms, after scientific Python's SPEC 1 (``lazy_loader``), without its dependency:

* :func:`attach` gives a package a module ``__getattr__`` (PEP 562) over an explicit table
  ``name -> module``: ``rfpt_jax.simulate`` imports :mod:`rfpt_jax.loop` when first read, and
  a submodule named in the table (``rfpt_jax.sweep``) is imported when first read;
* :func:`load` stands for a module, imported when one of its attributes is first read
  (``jax = lazy.load("jax")`` in the CLI); unlike ``importlib.util.LazyLoader`` it puts nothing
  into ``sys.modules`` before then, so "was JAX imported?" keeps its plain answer.

``tests/test_layout.py`` allows imports on first use here only; everywhere else an import
inside a function is an error, except optional extras.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterable, Mapping
from typing import Any


def attach(
    package: str, exports: Mapping[str, str], submodules: Iterable[str] = ()
) -> tuple[Callable[[str], Any], Callable[[], list[str]], list[str]]:
    """``(__getattr__, __dir__, __all__)`` for ``package``: each name of ``exports`` is read
    from the module it maps to (absolute, e.g. ``"rfpt_jax.loop"``); each of ``submodules`` is
    the submodule ``package.name``.  A name read once is cached in the package's namespace."""
    names = dict(exports)
    subs = frozenset(submodules)
    clash = subs & names.keys()
    if clash:
        raise ValueError(f"{package}: {sorted(clash)} both exported and submodules")

    def __getattr__(name: str) -> Any:
        if name in names:
            value = getattr(importlib.import_module(names[name]), name)
        elif name in subs:
            value = importlib.import_module(f"{package}.{name}")
        else:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        setattr(importlib.import_module(package), name, value)
        return value

    def __dir__() -> list[str]:
        return sorted({*names, *subs, *vars(importlib.import_module(package))})

    return __getattr__, __dir__, sorted(names)


class _Module:
    """Stands for the module ``name`` until an attribute is read (see :func:`load`)."""

    __slots__ = ("_name",)

    def __init__(self, name: str) -> None:
        self._name = name

    def __getattr__(self, attr: str) -> Any:
        return getattr(importlib.import_module(self._name), attr)

    def __repr__(self) -> str:
        return f"<lazy module {self._name!r}>"


def load(name: str) -> Any:
    """The module ``name``, imported when one of its attributes is first read."""
    return _Module(name)


def now(name: str) -> Any:
    """Import the module ``name`` at once, and the modules it names in a ``PRELOAD`` tuple (those
    it loads on first use with :func:`load`); return it.  A figure worker of
    :mod:`rfpt_jax.drawpool` imports what its figures need while the command's own process
    computes."""
    module = importlib.import_module(name)
    for other in getattr(module, "PRELOAD", ()):
        importlib.import_module(other)
    return module
