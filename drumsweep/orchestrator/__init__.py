"""Parameter sweeps: a TOML grid of runs fanned out over dask into one netCDF file.

Public API
----------
sweep       run (or resume, or grow) a sweep -> the output as an ``xarray.Dataset``
open_sweep  a sweep's output with the runs a running or stopped sweep has finished
grid        unstack a sweep's ``run`` dimension into its axes
single_run  one point of a sweep, shaped like the output of ``drumsweep.run``
load_spec   read and validate a sweep specification
spec_of     the specification a sweep file holds (to grow it: ``spec_of(out).with_points(...)``)
scattered   the scattered points of a sweep (runs not on its grid)
refine      add runs where a sweep's regime boundary is (docs/refine.md)
sobol_indices  Sobol sensitivity indices of a ``[sobol]`` sweep (``docs/sensitivity.md``)
estimate    number of runs, time and disk of a sweep (``--dry-run``)
summarize   one line on the outcome of a sweep's runs (warned and failed runs named)

Modules, in the order a sweep uses them: ``spec`` (specs; ``axes``, ``sobol``:
their axes and Saltelli designs), ``schedule`` (batches), ``cluster`` and ``hpc``
(dask), ``worker`` (a batch on a worker), ``schema`` and ``storage`` (the files),
``driver`` (the sweep itself); ``reading`` opens a running or stopped sweep, and
``refine`` adds runs to one. Reading a finished file on its axes is
``drumsweep.sweepfile``, its Sobol indices ``drumsweep.sensitivity``; what a sweep
raises and warns is in ``errors``.

See ``docs/sweeps.md``.
"""

from .._lazy import attach

__all__ = ["STATUSES", "TIMING_VARS", "OutputChanged", "OutputError", "SpecError", "SweepError",
           "SweepInterrupted", "SweepSpec", "SweepWarning", "estimate", "grid", "load_spec",
           "open_sweep", "refine", "scattered", "single_run", "sobol_indices", "spec_of",
           "summarize", "sweep", "sweep_axes"]

# each name imported when first used (drumsweep._lazy): the spec's modules load no dask
attach(__name__, {
    "sobol_indices": "..sensitivity:sobol_indices",
    **{name: f"..sweepfile:{name}" for name in ("grid", "scattered", "single_run", "sweep_axes")},
    **{name: f".driver:{name}" for name in ("estimate", "summarize", "sweep")},
    **{name: f".errors:{name}" for name in ("OutputChanged", "OutputError", "SweepError",
                                            "SweepInterrupted", "SweepWarning")},
    "open_sweep": ".reading:open_sweep", "refine": ".refine:refine",
    **{name: f".spec:{name}" for name in ("SpecError", "SweepSpec", "load_spec", "spec_of")},
    "STATUSES": ".storage:STATUSES", "TIMING_VARS": ".storage:TIMING_VARS",
})
