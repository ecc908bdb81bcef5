"""Small run and sweep files for the tests of what files contain (tests/test_cf.py,
tests/test_provenance.py, tests/test_combine.py).

Sweep files are made in this process (``run_point`` per run, committed and
consolidated as a sweep does it), without a dask cluster.
"""

from __future__ import annotations

import xarray as xr
from sweep_helpers import merge, records

import drumsweep
from drumsweep.orchestrator.spec import load_spec

#: a moving-interface run with every kind of variable (series, profiles, bed, snapshots)
RUN_PARAMS = {"model": "moving", "n_x": 32, "n_theta": 64}
RUN_REVOLUTIONS = 0.25


def run_file(path):
    """Write a 0.25-rev moving-interface run of scene core to ``path``; returns the dataset."""
    ds = drumsweep.run(drumsweep.Params(**RUN_PARAMS), "core", RUN_REVOLUTIONS,
                       record_every_rev=1 / 64, snapshot_every_rev=0.125, progress=False)
    drumsweep.write_netcdf(ds, path)
    return ds


def sweep_spec(**params):
    """A dict spec of 2 x 2 tiny moving-interface runs; ``params`` are fixed fields."""
    return {"name": "tiny", "scene": "core", "revolutions": 0.25, "record_every_rev": 1 / 64,
            "snapshot_every_rev": 0.125, "params": {**RUN_PARAMS, **params},
            "axes": {"omega_rpm": [0.75, 1.5], "size_ratio": [0.5, 0.6666666666666666]}}


def sweep_file(path, spec=None, consolidate_each=False):
    """Run every point of ``spec`` (default :func:`sweep_spec`) here and commit them to the
    sweep file ``path`` (consolidated after each run with ``consolidate_each``); returns
    the path."""
    spec = load_spec(sweep_spec() if spec is None else spec)
    return merge(path, spec, records(spec, range(spec.n_runs)), range(spec.n_runs),
                 consolidate_each)


def written_the_old_way(path, old):
    """Copy the run or sweep file ``path`` to ``old`` as drumsweep 0.1.0 wrote it: the
    coordinate ``rev`` named ``time``, a sweep file in format ``drumsweep-sweep-2``;
    returns ``old``. (xarray rewrites it: netCDF-C's renaming of a coordinate variable
    in place loses its values.)"""
    with xr.open_dataset(path) as ds:
        ds = ds.load().rename(rev="time")
    if "drumsweep_format" in ds.attrs:
        ds.attrs["drumsweep_format"] = "drumsweep-sweep-2"
    ds.to_netcdf(old)
    return old
