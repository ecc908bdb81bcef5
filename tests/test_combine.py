"""Sweep files for analysis: many runs per chunk once finished, several files as one
(drumsweep.combine; docs/sweeps.md)."""

from __future__ import annotations

import netCDF4
import numpy as np
import pytest
import xarray as xr
from output_helpers import sweep_file, sweep_spec

import drumsweep
from drumsweep.orchestrator import store
from drumsweep.orchestrator.spec import load_spec
from drumsweep.orchestrator.store import Store


@pytest.fixture(scope="module")
def two_files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("combine")
    return [sweep_file(folder / "low.nc", sweep_spec(fill=0.4), flush_each=True),
            sweep_file(folder / "high.nc", sweep_spec(fill=0.6))]


def test_a_finished_file_has_many_runs_per_chunk(two_files):
    with netCDF4.Dataset(two_files[0]) as nc:
        for name in ("q_mid", "delta", "bed", "bed_snapshots", "x"):
            var = nc[name]
            row = int(np.prod(var.shape[1:])) * var.dtype.itemsize
            assert var.chunking() == [store.runs_per_chunk(4, row)] + list(var.shape[1:]), name
        assert nc["q_mid"].chunking()[0] == 4  # a 4-run sweep: every run in one chunk
    with xr.open_dataset(two_files[0], chunks={}) as ds:
        assert ds["q_mid"].data.numblocks == (1, 1) and ds["bed"].data.numblocks == (1, 1, 1)


def test_runs_per_chunk_fill_the_chunk_budget():
    assert store.runs_per_chunk(972, 100 * 800 * 4) == store.CHUNK_BYTES // 320_000
    assert store.runs_per_chunk(972, 808) == 972
    assert store.runs_per_chunk(3, 808) == 3
    assert store.runs_per_chunk(972, 10 * store.CHUNK_BYTES) == 1


@pytest.mark.parametrize("row_bytes", [store.ROW_CHUNK_BYTES, 1024])
def test_rechunking_keeps_every_value_and_attribute(tmp_path, monkeypatch, row_bytes):
    """With ``row_bytes`` 1024 the bed images count as large: their chunks are copied as
    stored, one run per chunk, byte for byte."""
    monkeypatch.setattr(store, "ROW_CHUNK_BYTES", row_bytes)
    spec = load_spec(sweep_spec())
    path = str(tmp_path / "part.nc")
    from drumsweep.orchestrator.engine import run_point

    with monkeypatch.context() as m:  # a file of one run per chunk, as earlier versions wrote
        m.setattr(store, "CHUNK_BYTES", 1)
        st = Store.open(path, spec)
    for i in (0, 2):  # two of four runs
        st.add(run_point(i, spec.params(i), spec.run_kwargs(), spec.defect_tolerance))
    st.flush()
    st.release()
    with netCDF4.Dataset(path) as nc:
        assert nc["bed"].chunking()[0] == 1
    copy = str(tmp_path / "copy.nc")
    with open(path, "rb") as src, open(copy, "wb") as dst:
        dst.write(src.read())
    store.rechunk(copy)
    with netCDF4.Dataset(path) as a, netCDF4.Dataset(copy) as b:
        assert a.__dict__ == b.__dict__ and list(a.variables) == list(b.variables)
        for name, va in a.variables.items():
            vb = b[name]
            va.set_auto_maskandscale(False)
            vb.set_auto_maskandscale(False)
            assert va.dtype == vb.dtype and va.dimensions == vb.dimensions, name
            assert va.__dict__.keys() == vb.__dict__.keys(), name
            for key, value in va.__dict__.items():
                other = vb.__dict__[key]
                assert type(value) is type(other), (name, key)
                assert value == other or (np.isnan(value) and np.isnan(other)), (name, key)
            x, y = va[:], vb[:]
            same = (np.array_equal(x, y, equal_nan=True) if np.dtype(va.dtype).kind == "f"
                    else np.array_equal(x, y))
            assert same, name  # unwritten rows (pending runs) read as the same fill values
        large = a["bed"].dtype.itemsize * int(np.prod(a["bed"].shape[1:])) >= row_bytes
        assert b["bed"].chunking()[0] == (1 if large else 4)
        assert b["q_mid"].chunking()[0] == 4
    if large:
        import h5py

        with h5py.File(path, "r") as a, h5py.File(copy, "r") as b:
            for name in ("bed", "bed_snapshots"):
                assert a[name].id.get_num_chunks() == b[name].id.get_num_chunks() == 2
                for i in (0, 2):
                    offset = (i,) + (0,) * (a[name].ndim - 1)
                    assert a[name].id.read_direct_chunk(offset) == \
                        b[name].id.read_direct_chunk(offset)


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
