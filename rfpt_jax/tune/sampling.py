"""``[uncertainty]`` in a tune config: robust tuning over sampled plants (issue 27).

::

    [uncertainty]
    samples = 16                  # N plants per gradient step (vmapped inside the objective)
    seed = 1                      # PCG64 seed of the training draws
    resample = true               # new N draws every step (default); false: the same N
    holdout = 256                 # held-out draws the tuned controllers are evaluated on
    holdout_seed = 2              # their seed (default seed + 1; must differ from seed)
    tolerance = 1e-3              # a held-out loop "converged": class RMS <= tolerance
    nominal = true                # also tune without [uncertainty] and compare (default)
    "plant.J" = { relative = 0.4 }
    "plant.mgl" = { relative = 0.4 }

The distributions are a sweep's (:mod:`rfpt_jax.uncertainty`, ``docs/uncertainty.md``), of
the values after ``[set]``.  A tuned path, or one a scenario or ``[heuristic]`` sets, may not
be sampled.  Training draws come from one PCG64 stream of ``seed``: step ``k`` uses its
``k``-th block of ``N`` draws (every step the first block with ``resample = false``); the
held-out draws come from the stream of ``holdout_seed``, which no step sees.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from rfpt_jax.config import ConfigError, number
from rfpt_jax.stability import DEFAULT_TOLERANCE
from rfpt_jax.uncertainty import Distribution, count, draw, generator, parse_section, seed_of

OPTIONS = ("samples", "seed", "resample", "holdout", "holdout_seed", "tolerance", "nominal")
#: the default number of held-out draws (the issue's comparison)
DEFAULT_HOLDOUT = 256


@dataclass(frozen=True)
class TuneUncertainty:
    """A validated tune ``[uncertainty]``."""

    samples: int
    seed: int
    distributions: tuple[Distribution, ...]
    resample: bool = True
    holdout: int = DEFAULT_HOLDOUT
    holdout_seed: int = 1
    tolerance: float = DEFAULT_TOLERANCE
    nominal: bool = True

    @property
    def paths(self) -> tuple[str, ...]:
        return tuple(d.path for d in self.distributions)

    def training(self, error: type[ConfigError] = ConfigError) -> Iterator[np.ndarray]:
        """The training draws of step 0, 1, 2, ...: ``(samples, len(paths))`` each, from
        the stream of ``seed`` (the same first block every step without ``resample``)."""
        rng = generator(self.seed)
        first = draw(self.distributions, self.samples, rng, error)
        yield first
        while True:
            yield draw(self.distributions, self.samples, rng, error) if self.resample else first

    def held_out(self, error: type[ConfigError] = ConfigError) -> np.ndarray:
        """``(holdout, len(paths))`` draws from the stream of ``holdout_seed``."""
        return draw(self.distributions, self.holdout, generator(self.holdout_seed), error)

    def record(self) -> dict[str, Any]:
        """What ``tuned.json`` records of where the draws came from."""
        return {
            "samples": self.samples,
            "seed": self.seed,
            "resample": self.resample,
            "rng": "numpy PCG64; step k uses the k-th block of samples draws"
            + ("" if self.resample else " (k = 0 at every step)"),
            "distributions": {d.path: d.describe() for d in self.distributions},
            "holdout": self.holdout,
            "holdout_seed": self.holdout_seed,
            "tolerance": self.tolerance,
        }


def parse_tune_uncertainty(
    section: Any,
    params: Mapping[str, Any],
    resolve: Any,
    taken: Sequence[str],
    error: type[ConfigError],
) -> TuneUncertainty | None:
    """A tune config's ``[uncertainty]`` (``None`` when absent); every mistake raises
    ``error`` in one line.  ``taken``: the paths the config tunes or a scenario sets."""
    if section is None:
        return None
    clash = "is tuned or set by a scenario or [heuristic]; it cannot be sampled too"
    samples, seed, dists = parse_section(section, params, resolve, taken, error, OPTIONS, clash)
    flags = {}
    for key, default in (("resample", True), ("nominal", True)):
        flags[key] = section.get(key, default)
        if not isinstance(flags[key], bool):
            raise error(f"uncertainty.{key}: expected true or false, got {flags[key]!r}")
    holdout = count(section.get("holdout", DEFAULT_HOLDOUT), "uncertainty.holdout", error)
    holdout_seed = seed_of(section.get("holdout_seed", seed + 1), "uncertainty.holdout_seed", error)
    if holdout_seed == seed:
        raise error(
            f"uncertainty.holdout_seed: {holdout_seed} is the training seed; held-out draws "
            "need another"
        )
    tol = number(section.get("tolerance", DEFAULT_TOLERANCE), "uncertainty.tolerance", error)
    if not tol > 0:
        raise error(f"uncertainty.tolerance: must be positive, got {tol}")
    return TuneUncertainty(
        samples, seed, dists, flags["resample"], holdout, holdout_seed, tol, flags["nominal"]
    )
