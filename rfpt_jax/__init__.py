"""rfpt_jax: a JAX differentiable batch simulator for RFPT-based adaptive control.

The public API is this flat namespace (diffrax-style: modules behind it, every name
re-exported), loaded on first use (:mod:`rfpt_jax.lazy`, a module ``__getattr__`` over an
explicit table): ``import rfpt_jax`` imports no JAX, ``rfpt_jax.simulate`` imports the loop.
Importing any part of rfpt_jax switches JAX to float64 first, in any import order: before JAX
is imported (``JAX_ENABLE_X64=1``, which JAX reads when it is first imported) or, if it
already is, on it.  RFPT's large ``K`` and small ``A`` cancel catastrophically in float32.

* the loop: :func:`simulate`, :class:`FixedStep`, :class:`Adaptive`, :class:`SimResult`,
  :class:`Metrics`, :class:`Trajectory`;
* plants: :class:`AbstractPlant` (``vector_field``, ``response``, ``inverse``, optionally
  ``exogenous_states``/``exogenous_field``) and :func:`check_exogenous`;
* kinematic laws: :class:`Tracking`, :data:`pd`, :data:`pid`, :data:`pi`, :data:`p`;
* RFPT transforms: :func:`g1`, :func:`g2`, :func:`g3`, :func:`vector_form`; wrappers
  :func:`tuned` (fuzzy-like tuning of ``A``, ch. 7.1) and :func:`stabilized` (VS-type, ch. 8.1);
* controller builders: :func:`inverse_dynamics`, :func:`response_rfpt`, :func:`force_rfpt`,
  :func:`fixed_point_mrac`, :func:`recalculated`, and :func:`sensed` (noisy sensors);
* experiments: :class:`Experiment`, :class:`Settings`, :class:`Case`, :class:`Claim`,
  :class:`Reading`, :func:`get` (by name or reference), :func:`register`;
* the jobs: :func:`run_experiment` (``rfpt run``), :func:`run_sweep` (``rfpt sweep``),
  :func:`tune` (``rfpt tune``; the subpackage :mod:`rfpt_jax.tune`, which is callable).

See ``docs/api.md``.
"""

import os
import sys

from rfpt_jax import lazy

if "jax" in sys.modules:  # JAX first: switch it now, before an rfpt_jax array exists
    sys.modules["jax"].config.update("jax_enable_x64", True)
else:  # rfpt_jax first: JAX reads this when it is first imported (and so do child processes)
    os.environ["JAX_ENABLE_X64"] = "1"

__getattr__, __dir__, __all__ = lazy.attach(
    __name__,
    {
        "ConfigError": "rfpt_jax.errors",
        "ControlInfo": "rfpt_jax.controllers",
        "Controller": "rfpt_jax.controllers",
        "Measurement": "rfpt_jax.controllers",
        "fixed_point_mrac": "rfpt_jax.controllers",
        "force_rfpt": "rfpt_jax.controllers",
        "inverse_dynamics": "rfpt_jax.controllers",
        "recalculated": "rfpt_jax.controllers",
        "response_rfpt": "rfpt_jax.controllers",
        "Case": "rfpt_jax.experiments.base",
        "Claim": "rfpt_jax.experiments.base",
        "Experiment": "rfpt_jax.experiments.base",
        "Reading": "rfpt_jax.experiments.base",
        "Settings": "rfpt_jax.experiments.base",
        "ExperimentError": "rfpt_jax.experiments.registry",
        "get": "rfpt_jax.experiments.registry",
        "register": "rfpt_jax.experiments.registry",
        "run_experiment": "rfpt_jax.experiments.runner",
        "Law": "rfpt_jax.kinematic",
        "Tracking": "rfpt_jax.kinematic",
        "p": "rfpt_jax.kinematic",
        "pd": "rfpt_jax.kinematic",
        "pi": "rfpt_jax.kinematic",
        "pid": "rfpt_jax.kinematic",
        "Adaptive": "rfpt_jax.loop",
        "FixedStep": "rfpt_jax.loop",
        "Metrics": "rfpt_jax.loop",
        "SimResult": "rfpt_jax.loop",
        "Trajectory": "rfpt_jax.loop",
        "simulate": "rfpt_jax.loop",
        "AbstractPlant": "rfpt_jax.plant",
        "check_exogenous": "rfpt_jax.plant",
        "PrecisionError": "rfpt_jax.precision",
        "enable_x64": "rfpt_jax.precision",
        "require_x64": "rfpt_jax.precision",
        "Transform": "rfpt_jax.rfpt",
        "algebraic": "rfpt_jax.rfpt",
        "g1": "rfpt_jax.rfpt",
        "g2": "rfpt_jax.rfpt",
        "g3": "rfpt_jax.rfpt",
        "tanh": "rfpt_jax.rfpt",
        "vector_form": "rfpt_jax.rfpt",
        "Sensor": "rfpt_jax.sensing",
        "differencing": "rfpt_jax.sensing",
        "exact": "rfpt_jax.sensing",
        "sensed": "rfpt_jax.sensing",
        "ShapeError": "rfpt_jax.errors",
        "run_sweep": "rfpt_jax.sweep",
        "tuned": "rfpt_jax.tuning",
        "stabilized": "rfpt_jax.vs",
    },
    submodules=(
        "chatter",
        "cli",
        "compile_cache",
        "config",
        "controllers",
        "drawpool",
        "errors",
        "experiments",
        "fuzzy",
        "interrupts",
        "kinematic",
        "lazy",
        "loop",
        "neural",
        "outputs",
        "params",
        "plant",
        "plants",
        "plotting",
        "precision",
        "report",
        "resources",
        "rfpt",
        "run_figures",
        "sensing",
        "signals",
        "spline",
        "stability",
        "sweep",
        "tune",
        "tuning",
        "uncertainty",
        "usercode",
        "vs",
    ),
)
__all__ += ["tune"]

__version__ = "0.1.0"
