"""Parameter sweeps: a TOML grid of runs fanned out over dask into one netCDF file.

Public API
----------
sweep       run (or resume) a sweep -> the output as an ``xarray.Dataset``
grid        unstack a sweep's ``run`` dimension into its axes
single_run  one point of a sweep, shaped like the output of ``drumsweep.run``
load_spec   read and validate a sweep specification
estimate    number of runs, time and disk of a sweep (``--dry-run``)
summarize   one line on the outcome of a sweep's runs (warned and failed runs named)

Exceptions and warnings: ``SpecError`` and ``OutputError`` (refused before
anything runs), ``SweepError`` (the sweep stopped: cluster, workers, output
changed; ``OutputChanged`` is one), ``SweepInterrupted`` (Ctrl-C, after
committing), ``SweepWarning`` (journal entries set aside, an output recovered
or restored).

See ``docs/sweeps.md``.
"""

from .engine import SweepInterrupted, estimate, summarize, sweep
from .grid import grid, single_run, sweep_axes
from .spec import SpecError, SweepSpec, load_spec
from .store import STATUSES, TIMING_VARS, OutputChanged, OutputError, SweepError, SweepWarning

__all__ = [
           "STATUSES",
           "TIMING_VARS",
           "OutputChanged",
           "OutputError",
           "SpecError",
           "SweepError",
           "SweepInterrupted",
           "SweepSpec",
           "SweepWarning",
           "estimate",
           "grid",
           "load_spec",
           "single_run",
           "summarize",
           "sweep",
           "sweep_axes",
]
