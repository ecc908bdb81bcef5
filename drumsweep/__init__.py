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
plotting    figures of a run (bed, series); imported on first use
sweep       run (or resume) a grid of runs over dask into one netCDF file
open        a sweep file as an ``xarray.Dataset``, with the runs a running sweep has finished
grid        unstack a sweep's ``run`` dimension into its swept axes
refine      add runs to a sweep where its regime boundary is (docs/refine.md)
combine     several sweep files as one dataset along ``run``
"""

import importlib

from . import analysis  # noqa: E402
from ._version import __version__  # noqa: E402
from .orchestrator import grid, refine, sweep  # noqa: E402
from .orchestrator import open_sweep as open  # noqa: E402
from .output import write_netcdf  # noqa: E402
from .params import Params  # noqa: E402
from .runner import run  # noqa: E402
from .scenes import SCENE_NAMES, Scene, make_scene  # noqa: E402
from .state import RunError  # noqa: E402
from .sweepfile import combine  # noqa: E402

__all__ = ["Params", "Scene", "SCENE_NAMES", "make_scene", "run", "RunError", "write_netcdf",
           "analysis", "plotting", "sweep", "open", "grid", "refine", "combine", "__version__"]


def __getattr__(name: str):
    # matplotlib is imported only by code that draws
    if name == "plotting":
        return importlib.import_module(".plotting", __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
