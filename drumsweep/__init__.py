"""drumsweep: a continuum model of size segregation and streak formation in a
rotating drum (static and moving interface, docs/model.md), with compiled kernels
and parameter sweeps.

Public API
----------
Params      all physical and numerical parameters of a run
run         one run -> xarray.Dataset
make_scene  build a scene ("pure", "core", "core_streak", "mixed") with options
write_netcdf  write a run's dataset atomically
analysis    streak metrics of bed images (streak_count, streak_index, regime, ...)
plotting    figures of a run (bed, series)
sweep       run (or resume) a grid of runs over dask into one netCDF file
open        a sweep file as an ``xarray.Dataset``, with the runs a running sweep has finished
grid        unstack a sweep's ``run`` dimension into its swept axes
refine      add runs to a sweep where its regime boundary is (docs/refine.md)
combine     several sweep files as one dataset along ``run``
"""

from ._lazy import attach
from ._version import __version__

__all__ = ["Params", "Scene", "SCENE_NAMES", "make_scene", "run", "RunError", "write_netcdf",
           "analysis", "plotting", "sweep", "open", "grid", "refine", "combine", "__version__"]

# numba, xarray and dask load when a name that needs them is first used (drumsweep._lazy)
attach(__name__, {
    "Params": ".params:Params", "Scene": ".scenes:Scene", "SCENE_NAMES": ".scenes:SCENE_NAMES",
    "make_scene": ".scenes:make_scene", "run": ".runner:run", "RunError": ".errors:RunError",
    "write_netcdf": ".output:write_netcdf", "analysis": ".analysis", "plotting": ".plotting",
    "sweep": ".orchestrator.driver:sweep", "open": ".orchestrator.reading:open_sweep",
    "grid": ".sweepfile:grid", "refine": ".orchestrator.refine:refine",
    "combine": ".sweepfile:combine",
})
