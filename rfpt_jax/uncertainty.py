"""Parameter uncertainty shared by sweeps and tuning: the distributions of an
``[uncertainty]`` section, their draws, and the Wilson interval of a sampled probability.

A section names ``samples = N``, ``seed = S`` and one distribution per dotted parameter path:
``{ normal = [mean, sd] }``, ``{ uniform = [lo, hi] }``, ``{ lognormal = [mu, sigma] }``
(``exp(N(mu, sigma))``) or ``{ relative = r }`` (uniform within ``v (1 -+ r)`` of the
experiment's value ``v``), each optionally with ``truncate = [lo, hi]`` (rejection sampling).
What else a section may hold is its user's: a sweep's ``keep_samples`` and ``level``
(:mod:`rfpt_jax.sweep.uncertainty`), a tune's ``resample`` and held-out draws
(:mod:`rfpt_jax.tune.robust`).  Draws are numpy PCG64 streams, each path's ``N`` values in
the section's path order.  This module imports neither JAX nor xarray.
"""

from __future__ import annotations

from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from rfpt_jax.config import ConfigError, number
from rfpt_jax.params import get_path

KINDS = ("normal", "uniform", "lognormal", "relative")
#: the normal quantile of a two-sided 95 % interval, ``scipy.stats.norm.ppf(0.975)``
Z95 = 1.959963984540054
MAX_SAMPLES = 10**6
#: the quantiles of each error's RMS reported over the samples that did not diverge
QUANTILES = (0.05, 0.5, 0.95)
#: rounds of rejection sampling a ``truncate`` may take before it is refused
TRUNCATE_ROUNDS = 100


@dataclass(frozen=True)
class Distribution:
    """One path's distribution: ``kind`` in :data:`KINDS`, its two parameters ``a, b``
    (``relative``: the bounds ``v (1 -+ r)`` of the experiment's value ``v``, resolved at
    parse time, so it is a uniform), and an optional ``truncate = (lo, hi)``."""

    path: str
    kind: str
    a: float
    b: float
    truncate: tuple[float, float] | None = None

    def _raw(self, rng: np.random.Generator, n: int) -> np.ndarray:
        if self.kind == "normal":
            return rng.normal(self.a, self.b, n)
        if self.kind == "lognormal":
            return rng.lognormal(self.a, self.b, n)
        return rng.uniform(self.a, self.b, n)  # uniform, relative

    def draw(self, rng: np.random.Generator, n: int, error: type[ConfigError]) -> np.ndarray:
        """``n`` draws; with ``truncate``, rejection sampling (resampling what falls out)."""
        out = self._raw(rng, n)
        if self.truncate is None:
            return out
        lo, hi = self.truncate
        for _ in range(TRUNCATE_ROUNDS):
            bad = (out < lo) | (out > hi)
            if not bad.any():
                return out
            out[bad] = self._raw(rng, int(bad.sum()))
        raise error(
            f"uncertainty.{self.path!r}.truncate: [{lo}, {hi}] keeps too little of the "
            f"{self.kind} distribution to draw {n} samples"
        )

    def describe(self) -> str:
        """``kind(a, b)``, with the truncation: what a stored draw records of its origin."""
        text = f"{self.kind}({self.a:.17g}, {self.b:.17g})"
        if self.truncate is None:
            return text
        return f"{text} truncated to [{self.truncate[0]}, {self.truncate[1]}]"


def _pair(value: Any, where: str, error: type[ConfigError]) -> tuple[float, float]:
    if not isinstance(value, list) or len(value) != 2:
        raise error(f"{where}: expected two numbers [a, b], got {value!r}")
    a, b = (number(v, where, error) for v in value)
    return a, b


def _distribution(path: str, spec: Any, value: float, error: type[ConfigError]) -> Distribution:
    where = f"uncertainty.{path!r}"
    if not isinstance(spec, Mapping):
        raise error(f"{where}: expected a table such as {{ relative = 0.3 }}")
    extra = sorted(set(spec) - set(KINDS) - {"truncate"})
    if extra:
        raise error(f"{where}.{extra[0]}: unknown key; known: {', '.join(KINDS)}, truncate")
    kinds = [k for k in KINDS if k in spec]
    if len(kinds) != 1:
        raise error(f"{where}: expected exactly one of {', '.join(KINDS)}")
    (kind,) = kinds
    arg = spec[kind]
    if kind == "relative":
        r = number(arg, f"{where}.relative", error)
        if r <= 0:
            raise error(f"{where}.relative: must be positive, got {r}")
        a, b = sorted((value * (1 - r), value * (1 + r)))
        if a == b:
            raise error(f"{where}.relative: the experiment's value is 0; give uniform bounds")
    else:
        a, b = _pair(arg, f"{where}.{kind}", error)
        if kind == "uniform" and not a < b:
            raise error(f"{where}.uniform: expected lo < hi, got [{a}, {b}]")
        if kind in ("normal", "lognormal") and b < 0:
            raise error(f"{where}.{kind}: the spread must be >= 0, got {b}")
    truncate = None
    if "truncate" in spec:
        truncate = _pair(spec["truncate"], f"{where}.truncate", error)
        if not truncate[0] < truncate[1]:
            raise error(f"{where}.truncate: expected lo < hi, got {list(truncate)}")
    return Distribution(path, kind, a, b, truncate)


def count(value: Any, key: str, error: type[ConfigError]) -> int:
    """A sample count: a positive integer up to :data:`MAX_SAMPLES`."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise error(f"{key}: expected a positive integer, got {value!r}")
    if value > MAX_SAMPLES:
        raise error(f"{key}: {value} is more than {MAX_SAMPLES}")
    return value


def seed_of(value: Any, key: str, error: type[ConfigError]) -> int:
    """A PCG64 seed: an integer >= 0."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise error(f"{key}: expected an integer >= 0, got {value!r}")
    return value


def parse_section(
    section: Any,
    params: Mapping[str, Any],
    resolve: Any,
    taken: Sequence[str],
    error: type[ConfigError],
    options: Collection[str],
    clash: str = "is set by the config too",
) -> tuple[int, int, tuple[Distribution, ...]]:
    """``(samples, seed, distributions)`` of an ``[uncertainty]`` table (not ``None``);
    every key but ``options`` (the caller's own, which it validates) names a path.

    ``resolve(name, where) -> path``: the config's own path resolution (short ``rfpt.*``
    names); ``taken``: the paths the config sets otherwise (a grid axis, a tuned parameter),
    which may not be sampled as well (``clash`` says why, after the path).  A ``relative``
    spread is of the value in ``params``."""
    if not isinstance(section, Mapping):
        raise error("uncertainty: expected an [uncertainty] table with samples = N")
    samples = count(section.get("samples"), "uncertainty.samples", error)
    seed = seed_of(section.get("seed", 0), "uncertainty.seed", error)
    dists: list[Distribution] = []
    for name, spec in section.items():
        if name in options:
            continue
        where = f"uncertainty.{name!r}"
        path = resolve(name, where)
        if path in taken:
            raise error(f"{where}: {path} {clash}")
        if path in (d.path for d in dists):
            raise error(f"{where}: samples {path} a second time")
        value = get_path(params, path)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise error(f"{where}: {path} is not a scalar parameter")
        dists.append(_distribution(path, spec, float(value), error))
    if not dists:
        raise error('uncertainty: names no parameter to sample (e.g. "plant.m" = ...)')
    return samples, seed, tuple(dists)


def draw(
    dists: Sequence[Distribution], samples: int, rng: np.random.Generator, error: type[ConfigError]
) -> np.ndarray:
    """``(samples, len(dists))`` draws from ``rng``: each path's ``samples`` values in turn."""
    return np.stack([d.draw(rng, samples, error) for d in dists], axis=1)


def generator(seed: int) -> np.random.Generator:
    """The numpy PCG64 stream of ``seed`` every ``[uncertainty]`` draws from."""
    return np.random.Generator(np.random.PCG64(seed))


def wilson(k: np.ndarray, n: int, z: float = Z95) -> tuple[np.ndarray, np.ndarray]:
    """The Wilson score interval ``(lo, hi)`` of a binomial proportion ``k / n`` (no
    continuity correction): ``(p + z²/2n ± z sqrt(p(1-p)/n + z²/4n²)) / (1 + z²/n)``."""
    k = np.asarray(k, dtype=float)
    p = k / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return np.clip(centre - half, 0.0, 1.0), np.clip(centre + half, 0.0, 1.0)
