"""Grid sweeps: ``rfpt sweep CONFIG --out DIR`` and ``rfpt report DIR``.

* :mod:`.config`: the sweep config (experiment by reference, controller, grid, tolerance);
* :mod:`.geometry`: the grid cut into blocks (geometry, padding to the batch size);
* :mod:`.engine`: the vmapped batch of one block and its metrics as arrays;
* :mod:`.store`: the output directory, ``sweep.json``, the verified zarr store and its blocks;
* :mod:`.markers`: the blocks' done-markers and their verification (no JAX: the report's too);
* :mod:`.identity`: what a sweep's result depends on (config, parameters, experiment source);
* :mod:`.xla_flags`: XLA:CPU flags (every core a device);
* :mod:`.run`: the local runner, :func:`run_sweep`;
* :mod:`.scaleout`: the same blocks as tasks on a Dask cluster, :func:`run_sweep_dask`;
* :mod:`.report`: heatmaps and ``index.html`` (it imports no JAX);
* the stability atlas (issue #16): :mod:`.atlas` (several controllers and refinement levels as
  parts of one sweep), :mod:`.refine` (which points each level computes), :mod:`.mismatch`
  (model error as an axis), :mod:`.theory` (the contraction band of ch. 4.2);
* parameter uncertainty (issue #27): :mod:`.uncertainty` (the section and its draws),
  :mod:`.reduction` (the per-sample store reduced over its samples, the one xarray user),
  :mod:`.basin` (the basin picture of sampled initial states, no JAX);
* :mod:`.dims`: the names of the store's special dimensions.

The stability classes every point gets are :mod:`rfpt_jax.stability` (runs use them too).
The names below and the submodules are imported on first use (:mod:`rfpt_jax.lazy`).
"""

from __future__ import annotations

from rfpt_jax import lazy

__getattr__, __dir__, __all__ = lazy.attach(
    __name__,
    {
        "AtlasPlan": "rfpt_jax.sweep.store",
        "class_counts": "rfpt_jax.sweep.store",
        "read_attrs": "rfpt_jax.sweep.store",
        "run_sweep": "rfpt_jax.sweep.run",
        "run_sweep_dask": "rfpt_jax.sweep.scaleout",
        "MAX_POINTS": "rfpt_jax.sweep.config",
        "Axis": "rfpt_jax.sweep.config",
        "SweepConfig": "rfpt_jax.sweep.config",
        "SweepConfigError": "rfpt_jax.sweep.config",
        "load_config": "rfpt_jax.sweep.config",
        "parse_config": "rfpt_jax.sweep.config",
        "SweepPlan": "rfpt_jax.sweep.store",
        "batch_function": "rfpt_jax.sweep.engine",
        "block_columns": "rfpt_jax.sweep.engine",
        "block_record": "rfpt_jax.sweep.markers",
        "block_shape": "rfpt_jax.sweep.geometry",
        "blocks": "rfpt_jax.sweep.geometry",
        "check_chunk": "rfpt_jax.sweep.geometry",
        "damaged_blocks": "rfpt_jax.sweep.markers",
        "compute_block": "rfpt_jax.sweep.run",
        "metrics_to_arrays": "rfpt_jax.sweep.engine",
        "prepare": "rfpt_jax.sweep.store",
        "read_block": "rfpt_jax.sweep.markers",
        "sweep_directory": "rfpt_jax.sweep.store",
        "use_all_cpu_cores": "rfpt_jax.sweep.xla_flags",
    },
    submodules=(
        "arrays",
        "atlas",
        "basin",
        "config",
        "dims",
        "engine",
        "geometry",
        "identity",
        "markers",
        "mismatch",
        "reduction",
        "refine",
        "report",
        "run",
        "scaleout",
        "store",
        "theory",
        "uncertainty",
        "xla_flags",
    ),
)
