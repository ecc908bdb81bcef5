"""Sweep files for analysis: many runs per chunk, several files as one
(drumsweep.combine; docs/sweeps.md)."""

from __future__ import annotations

import netCDF4
import numpy as np
import pytest
import xarray as xr
from output_helpers import run_file, sweep_file, sweep_spec, written_the_old_way
from sweep_helpers import main

import drumsweep
from drumsweep.orchestrator import schema
from drumsweep.output import current_names


@pytest.fixture(scope="module")
def two_files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("combine")
    return [sweep_file(folder / "low.nc", sweep_spec(fill=0.4), consolidate_each=True),
            sweep_file(folder / "high.nc", sweep_spec(fill=0.6))]


def test_a_finished_file_has_many_runs_per_chunk(two_files):
    with netCDF4.Dataset(two_files[0]) as nc:
        for name in ("q_mid", "delta", "bed", "bed_snapshots", "x"):
            var = nc[name]
            row = int(np.prod(var.shape[1:])) * var.dtype.itemsize
            assert var.chunking() == [min(4, schema.CHUNK_BYTES // row)] + list(var.shape[1:])
        assert nc["q_mid"].chunking()[0] == 4  # a 4-run sweep: every run in one chunk
    with xr.open_dataset(two_files[0], chunks={}) as ds:
        assert ds["q_mid"].data.numblocks == (1, 1) and ds["bed"].data.numblocks == (1, 1, 1)


def test_combine_numbers_runs_anew_and_keeps_each_files_attributes(two_files):
    with xr.open_dataset(two_files[0]) as low, xr.open_dataset(two_files[1]) as high, \
            drumsweep.combine(two_files) as ds:
        assert list(ds["run"].values) == list(range(8))
        assert list(ds["file_index"].values) == [0] * 4 + [1] * 4
        assert list(ds["file_run"].values) == [0, 1, 2, 3] * 2
        assert list(ds["file"].values) == [str(p) for p in two_files]
        # the fill fixed in each file is a coordinate of the runs
        assert list(ds["fill"].values) == [0.4] * 4 + [0.6] * 4
        assert ds["fill"].attrs["long_name"] == "fill fraction"
        assert "param_fill" not in ds.attrs and ds.attrs["param_n_x"] == 32
        # the attributes that differ are kept per file
        assert list(ds["file_sweep_spec_hash"].values) == [low.attrs["sweep_spec_hash"],
                                                           high.attrs["sweep_spec_hash"]]
        assert list(ds["file_history"].values) == [low.attrs["history"], high.attrs["history"]]
        assert np.array_equal(ds["q_mid"].isel(run=5).values, high["q_mid"].isel(run=1).values)
        assert np.array_equal(ds["bed"].isel(run=2).values, low["bed"].isel(run=2).values,
                              equal_nan=True)
        assert list(ds["omega_rpm"].values) == list(low["omega_rpm"].values) * 2
        g = drumsweep.grid(ds.isel(run=slice(4, 8)))
        assert float(g["fill"].values[0, 0]) == 0.6


def test_open_mfdataset_repeats_run_indexes_where_combine_does_not(two_files):
    with xr.open_mfdataset(two_files, combine="nested", concat_dim="run") as ds:
        assert list(ds["run"].values) == [0, 1, 2, 3] * 2
    with drumsweep.combine(two_files, chunks={}) as ds:
        assert ds["run"].to_index().is_unique
        assert ds["q_mid"].data.numblocks == (2, 1)  # one chunk per file


def test_combine_refuses_files_on_other_grids(two_files, tmp_path):
    other = sweep_file(tmp_path / "coarse.nc", sweep_spec(n_x=16))
    with pytest.raises(ValueError, match=r"coarse.nc' cannot be combined with .*: coordinate xi"):
        drumsweep.combine([two_files[0], other])
    with pytest.raises(ValueError, match=r"paths=\[\] is invalid"):
        drumsweep.combine([])
    run_only = tmp_path / "run.nc"
    xr.Dataset({"a": ("t", [1.0])}).to_netcdf(run_only)
    with pytest.raises(ValueError, match="is not a drumsweep sweep file"):
        drumsweep.combine([run_only])


def test_files_with_the_time_coordinate_of_release_0_1_are_read_with_rev(two_files, tmp_path):
    """drumsweep 0.1.0 named the coordinate in revolutions ``time``: drumsweep.open,
    combine and the plot commands read its files under today's name, ``rev``."""
    old = written_the_old_way(two_files[1], tmp_path / "old.nc")
    with xr.open_dataset(old) as raw:
        assert raw["q_mid"].dims == ("run", "time") and "rev" not in raw.variables
    with drumsweep.open(old) as ds, xr.open_dataset(two_files[1]) as new:
        assert ds["q_mid"].dims == ("run", "rev") and "time" not in ds.variables
        assert ds["rev"].attrs == new["rev"].attrs
        assert np.array_equal(ds["rev"].values, new["rev"].values)
        assert np.array_equal(ds["q_mid"].values, new["q_mid"].values)
    with drumsweep.combine([two_files[0], old]) as ds:
        assert ds["q_mid"].dims == ("run", "rev") and ds.sizes["run"] == 8
    run_path = tmp_path / "run.nc"
    run_file(run_path)
    old_run = written_the_old_way(run_path, tmp_path / "old_run.nc")
    with drumsweep.open(old_run) as ds:
        assert ds["q_mid"].dims == ("rev",) and "time" not in ds.variables
    assert main(["plot", "series", str(old_run), "-o", str(tmp_path / "series.png")]) == 0
    assert (tmp_path / "series.png").stat().st_size > 0


def test_a_cf_time_coordinate_of_another_file_keeps_its_name():
    ds = xr.Dataset(coords={"time": ("time", [0.0, 1.0], {"units": "days since 2000-01-01"})})
    assert current_names(ds) is ds
