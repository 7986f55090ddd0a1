"""The names of a sweep store's special dimensions, beside the swept parameter paths, and the
settings that may be axes; in a module that imports nothing, so that ``rfpt report`` reads a
store without the sweep's engine."""

#: the parameter path of the model-error axis (:mod:`rfpt_jax.sweep.mismatch`)
MISMATCH = "mismatch"
#: the dimension of an ``[uncertainty]`` sweep's draws (and of its index axis in the engine's
#: grid)
SAMPLE = "sample"
#: the dimension of a sweep over several controllers
CONTROLLER_DIM = "controller"
#: the settings a sweep may take as grid axes (issue 27): each value changes the scan's shape,
#: so each runs as a part of its own (:mod:`rfpt_jax.sweep.atlas`); the axis name is the
#: ``rfpt run --set`` path, mapped to the setting it sets and its coordinate's units
SETTING_AXES: dict[str, tuple[str, str]] = {
    "sim.dt_cycle": ("dt_cycle", "s"),
    "sim.substeps": ("substeps", "1"),
}
