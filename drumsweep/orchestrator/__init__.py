"""Parameter sweeps: a TOML grid of runs fanned out over dask into one netCDF file.

Public API
----------
sweep       run (or resume) a sweep -> the output as an ``xarray.Dataset``
grid        unstack a sweep's ``run`` dimension into its axes
single_run  one point of a sweep, shaped like the output of ``drumsweep.run``
load_spec   read and validate a sweep specification
estimate    number of runs, time and disk of a sweep (``--dry-run``)

See ``docs/sweeps.md``.
"""

from .engine import estimate, sweep
from .grid import grid, single_run, sweep_axes
from .spec import SpecError, SweepSpec, load_spec
from .store import STATUSES, TIMING_VARS, OutputError

__all__ = [
           "STATUSES",
           "TIMING_VARS",
           "OutputError",
           "SpecError",
           "SweepSpec",
           "estimate",
           "grid",
           "load_spec",
           "single_run",
           "sweep",
           "sweep_axes",
]
