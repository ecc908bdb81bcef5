"""Batched tasks and the store behind them: several runs per dask task, each failing alone;
batch entries packed on the worker with HDF5's own chunk bytes; sweeps that grow."""

import re
import json
import pickle
import os
import subprocess
import time
import zlib

import h5py
import netCDF4
import numpy as np
import pytest
import xarray as xr
from sweep_helpers import TIMINGS, command, kill_sweep, tiny_spec

from drumsweep.orchestrator import OutputError, SpecError, load_spec, spec_of, sweep
from drumsweep.orchestrator import chunks
from drumsweep.orchestrator import store as store_module
from drumsweep.orchestrator.engine import (Batches, choose_batch_size, run_batch,
                                           run_point)
from drumsweep.orchestrator.spec import growth_map
from drumsweep.orchestrator.store import (COMPLEVEL, Store, _read_batch, _row_digest,
                                          unpack_fraction,
                                          batch_name, pack_batch)

FAILING = tiny_spec(params={"n_x": 32, "n_theta": 128, "dt_policy": "fixed"},
                    axes={"dt_fixed": [0.001, 0.04], "fill": [0.4, 0.5, 0.6]})


# ------------------------------------------------------------------ chunk bytes
@pytest.mark.parametrize("dtype,shape", [("f4", (20, 30)), ("f8", (501,)), ("i4", (77,)),
                                         ("f8", (3,))])
def test_encoded_chunks_inflate_to_the_bytes_hdf5_stores(tmp_path, dtype, shape):
    rng = np.random.default_rng(1)
    values = (rng.random(shape) * 1000).astype(dtype)
    if values.dtype.kind == "f":
        values.flat[::7] = np.nan
    path = str(tmp_path / "c.nc")
    with netCDF4.Dataset(path, "w") as nc:  # the file's own variable definition
        nc.createDimension("run", 2)
        dims = []
        for k, n in enumerate(shape):
            nc.createDimension(f"d{k}", n)
            dims.append(f"d{k}")
        v = nc.createVariable("v", dtype, ("run", *dims), zlib=True, complevel=COMPLEVEL,
                              shuffle=True, fletcher32=True, chunksizes=(1, *shape))
        v[0] = values
    with h5py.File(path, "r+") as f:
        _, stored = f["v"].id.read_direct_chunk((0,) * (len(shape) + 1))
        # zlib-ng deflates differently from HDF5's zlib: the same bytes once inflated
        assert zlib.decompress(stored) == zlib.decompress(chunks.encode(values, COMPLEVEL))
        f["v"].id.write_direct_chunk((1,) + (0,) * len(shape), chunks.encode(values + 1, COMPLEVEL))
    with netCDF4.Dataset(path) as nc:  # read back through netCDF-4, checksum checked
        back = np.asarray(nc["v"][1].filled(np.nan) if np.ma.isMA(nc["v"][1]) else nc["v"][1])
    assert np.array_equal(back, values + 1, equal_nan=True)
    assert np.array_equal(chunks.decode(chunks.encode(values, 1), dtype, shape), values,
                          equal_nan=True)


def test_a_damaged_chunk_fails_its_checksum():
    values = np.arange(100.0)
    blob = bytearray(chunks.encode(values, COMPLEVEL))
    raw = bytearray(zlib.decompress(bytes(blob)))
    raw[10] ^= 0x01
    with pytest.raises(ValueError, match="checksum"):
        chunks.decode(zlib.compress(bytes(raw)), "f8", (100,))


# ---------------------------------------------------------------- batch entries
def test_a_batch_entry_holds_its_runs_and_their_checksums(tmp_path):
    spec = load_spec(FAILING)  # runs 0-2 ok, 3-5 fail
    kw = spec.run_kwargs()
    idx = [1, 2, 3, 4]  # with 2 runs per chunk: chunk 1 (runs 2, 3) is complete, 0 and 2 not
    res = run_batch(idx, [spec.params(i) for i in idx], kw, spec.defect_tolerance, "sid",
                    spec.hash, chunk_runs=2, n_runs=spec.n_runs)
    assert res.indices == idx and res.statuses == ["ok", "ok", "error", "error"]
    path = tmp_path / batch_name(res.indices)
    path.write_bytes(res.blob)
    recs, chunks_ = _read_batch(str(path), "sid", spec.hash, 1, 4, spec.n_runs)
    direct = {i: run_point(i, spec.params(i), kw, spec.defect_tolerance) for i in (1, 2)}
    arrays = [n for n, (_, v, _) in direct[1].variables.items() if np.ndim(v) and n not in TIMINGS]
    assert {c.first for c in chunks_} == {2} and {c.name for c in chunks_} == set(arrays)
    for ch in chunks_:  # run 2's row, then the failed run 3's fill
        rows = chunks.decode(ch.blob, ch.dtype, (2,) + ch.shape)
        assert np.array_equal(rows[0], direct[2].variables[ch.name][1], equal_nan=True), ch.name
        if ch.dtype.kind == "f":
            assert np.isnan(rows[1]).all()
    for name in arrays:  # run 1's arrays are rows: its chunk is not complete here
        assert np.array_equal(np.asarray(recs[0].variables[name][1]),
                              np.asarray(direct[1].variables[name][1]), equal_nan=True), name
        assert name not in recs[1].variables
    for k, i in enumerate(idx[:2]):
        d = direct[i]
        assert recs[k].digest == _row_digest(d.status, d.message,
                                             {n: v[1] for n, v in d.variables.items()})
    assert recs[3].status == "error" and "RunError" in recs[3].message and not recs[3].has_data
    with pytest.raises(Exception, match="another sweep"):
        _read_batch(str(path), "other", spec.hash, 1, 4, spec.n_runs)
    with pytest.raises(Exception, match="outside"):
        _read_batch(str(path), "sid", spec.hash, 1, 3, spec.n_runs)


def test_a_batch_entry_is_no_pickle_and_its_checksum_covers_every_byte(tmp_path):
    spec = load_spec(FAILING)
    rec = run_point(0, spec.params(0), spec.run_kwargs(), 1e-3)
    blob = pack_batch([rec], "s", spec.hash)
    assert blob.startswith(b"DRUMSWEEP-BATCH\n") and not blob.startswith(b"PK")
    text, arrays = store_module._unpack_arrays(blob)
    assert json.loads(text)["format"] == store_module.BATCH_FORMAT == "drumsweep-journal-batch-3"
    assert arrays and all(a.dtype.kind in "biufU" for a in arrays)
    assert all(a.flags.aligned for a in arrays)  # each from a multiple of 8
    path = tmp_path / batch_name([0])
    path.write_bytes(blob)
    recs, _ = _read_batch(str(path), "s", spec.hash, 0, 0, spec.n_runs)
    assert recs[0].status == rec.status and recs[0].message == rec.message
    for k in (len(blob) // 2, len(blob) - 1):  # one byte changed anywhere after the header
        bad = bytearray(blob)
        bad[k] ^= 1
        path.write_bytes(bytes(bad))
        with pytest.raises(Exception, match="checksum mismatch"):
            _read_batch(str(path), "s", spec.hash, 0, 0, spec.n_runs)
    path.write_bytes(pickle.dumps({"format": "drumsweep-journal-batch-3"}))
    with pytest.raises(Exception, match="not a drumsweep batch entry"):  # refused unread
        _read_batch(str(path), "s", spec.hash, 0, 0, spec.n_runs)
    with pytest.raises(TypeError, match="no object array"):
        store_module._pack_arrays("{}", [np.array([{}], dtype=object)])


def test_a_batch_entry_of_the_earlier_npz_format_is_still_read(tmp_path):
    # a journal left by the version before: the same JSON text and arrays in an .npz
    spec = load_spec(FAILING)
    kw = spec.run_kwargs()
    records = [run_point(i, spec.params(i), kw, 1e-3) for i in range(2)]
    text, arrays = store_module._unpack_arrays(pack_batch(records, "s", spec.hash))
    old = text.replace('"drumsweep-journal-batch-3"', '"drumsweep-journal-batch-2"')
    path = tmp_path / batch_name([0, 1])
    with open(path, "wb") as fh:
        np.savez(fh, meta=np.array(old), sha256=np.array(store_module._digest(old, arrays)),
                 **{f"a{k}": a for k, a in enumerate(arrays)})
    new = tmp_path / "new.npz"
    new.write_bytes(pack_batch(records, "s", spec.hash))
    was, _ = _read_batch(str(path), "s", spec.hash, 0, 1, spec.n_runs)
    now, _ = _read_batch(str(new), "s", spec.hash, 0, 1, spec.n_runs)
    for a, b in zip(was, now):
        assert (a.index, a.status, a.message, a.digest) == (b.index, b.status, b.message, b.digest)
        assert a.variables.keys() == b.variables.keys()
        for name in a.variables:
            x, y = np.asarray(a.variables[name][1]), np.asarray(b.variables[name][1])
            assert x.dtype == y.dtype and np.array_equal(x, y, equal_nan=x.dtype.kind == "f")


def test_batch_size_follows_run_time_and_load_balance():
    assert choose_batch_size(0.25, 10_000, 8) == 20         # about 5 s of work per task
    assert choose_batch_size(0.05, 100_000, 8) == 100
    assert choose_batch_size(0.001, 10**6, 2) == 256        # capped
    assert choose_batch_size(0.01, 400, 2) == 10            # at least 20 tasks per thread
    assert choose_batch_size(0.25, 32, 2) == 1              # a small sweep: one run per task
    assert choose_batch_size(30.0, 100, 2) == 1
    assert choose_batch_size(0.25, 10_000, 8, chunk_runs=12) == 12  # whole chunks
    assert choose_batch_size(0.05, 100_000, 8, chunk_runs=12) == 96
    assert choose_batch_size(0.25, 400, 8, chunk_runs=12) == 2  # balance first


def make_batches(todo, batch_size, chunk_runs):
    """Every batch of a fixed size, as a sweep hands them out."""
    return list(iter(Batches(todo, chunk_runs, batch_size=batch_size).next, None))


def test_guided_batches_shrink_to_the_balance_size_and_never_split_a_chunk():
    todo = [i for i in range(2000) if i % 7]  # a resumed sweep: some runs done
    queue = Batches(todo, chunk_runs=12, threads=4, seconds_per_run=0.1)
    assert queue.smallest == choose_batch_size(0.1, len(todo), 4, 12) == 12  # by balance
    sizes, lefts, batches = [], [], []
    while True:
        lefts.append(queue.left)
        b = queue.next()
        if b is None:
            break
        batches.append(b)
        sizes.append(len(b))
        if len(batches) == 3:
            queue.observe(36, 36 * 0.025)  # measured: 25 ms per run, 200 runs in 5 s
    assert sum(batches, []) == todo  # every run once, in order
    for b in batches:  # whole chunks only
        for c in {i // 12 for i in b}:
            assert [i for i in todo if i // 12 == c] == [i for i in b if i // 12 == c]
    over = 11  # whole chunks: a batch may pass its size by less than a chunk
    assert all(48 <= s <= 48 + over for s in sizes[:3])  # the estimate: 50 runs in 5 s
    assert 150 <= sizes[3] <= 256 + over  # measured: about 200
    for s, left in zip(sizes, lefts):  # at most 1/(2 x 4 threads) of what is left, in chunks
        assert s <= max(-(-left // 8), 12) + 6 + over, (s, left)
    assert all(b <= a + over for a, b in zip(sizes[3:], sizes[4:]))  # they shrink
    assert all(s <= 12 + over for s in sizes[-6:])  # and end at the balance size
    assert len(batches) < len(make_batches(todo, 12, 12)) / 2


def test_batches_never_split_a_chunk():
    todo = [0, 1, 2, 5, 6, 7, 8, 9, 10, 11, 13]
    assert make_batches(todo, 3, 4)[:2] == [[0, 1, 2], [5, 6, 7]]  # smaller than a chunk
    batches = make_batches(todo, 4, 4)
    assert sum(batches, []) == todo
    for b in batches:
        for c in {i // 4 for i in b}:
            assert [i for i in todo if i // 4 == c] == [i for i in b if i // 4 == c]


# ------------------------------------------------------------------ real sweeps
def test_failures_inside_a_batch_fail_alone(tmp_path):
    calls = []
    with sweep(FAILING, tmp_path / "f.nc", workers=1, progress=False, batch_size=4,
               callback=lambda i, s: calls.append((i, s))) as ds:
        assert list(ds["status"].values) == ["ok"] * 3 + ["error"] * 3
        assert np.isfinite(ds["q_mid"].values[:3]).all() and np.isnan(ds["q_mid"].values[3:]).all()
        assert ds.attrs["session_batch_size"] == 4
        ref = load_spec(FAILING)
        one = run_point(1, ref.params(1), ref.run_kwargs(), ref.defect_tolerance)
        assert np.array_equal(ds["bed"].values[1], unpack_fraction(one.variables["bed"][1]),
                              equal_nan=True)
    assert sorted(calls) == [(0, "ok"), (1, "ok"), (2, "ok"), (3, "error"), (4, "error"),
                             (5, "error")]


def test_batched_file_equals_unbatched(tmp_path):
    spec = tiny_spec()
    with sweep(spec, tmp_path / "a.nc", workers=1, progress=False, batch_size=1) as a, \
            sweep(spec, tmp_path / "b.nc", workers=2, progress=False, batch_size=3) as b:
        for name in a.data_vars:
            if name in TIMINGS:
                continue
            assert np.array_equal(a[name].values, b[name].values,
                                  equal_nan=a[name].dtype.kind == "f"), name


def test_growing_a_sweep_runs_only_the_new_points(tmp_path):
    out = tmp_path / "g.nc"
    small = tiny_spec(axes={"omega_rpm": [0.75, 1.5], "fill": [0.4, 0.6]})
    with sweep(small, out, workers=1, progress=False) as ds:
        before = ds.load()
    big = tiny_spec(axes={"omega_rpm": [0.75, 1.0, 1.5], "fill": [0.4, 0.6],
                          "delta_m": [0.01, 0.02]})  # delta_m's default is 0.01
    ran = []
    with sweep(big, out, workers=1, progress=False, callback=lambda i, s: ran.append(i)) as ds:
        assert ds.sizes["run"] == 12 and (ds["status"].values == "ok").all()
        where = growth_map(load_spec(small), load_spec(big))
        assert sorted(set(range(12)) - set(ran)) == sorted(where.tolist())
        for name in ("q_mid", "bed", "task_time"):  # stored runs kept as they were
            assert np.array_equal(ds[name].values[where], before[name].values, equal_nan=True)
        assert (ds["delta_m"].values[where] == 0.01).all()
    pts = spec_of(out).with_points({"omega_rpm": [0.9], "fill": [0.5], "delta_m": [0.015]})
    ran.clear()
    with sweep(pts, out, workers=1, progress=False, callback=lambda i, s: ran.append(i)) as ds:
        assert ran == [12]
        assert list(ds["on_grid"].values) == [1] * 12 + [0]
        assert float(ds["fill"][12]) == 0.5
        import drumsweep

        assert drumsweep.grid(ds).sizes["omega_rpm"] == 3  # the point is not on the grid
        assert drumsweep.orchestrator.scattered(ds).sizes["run"] == 1


@pytest.mark.parametrize("change,reason", [
    ({"params": {"n_x": 16, "n_theta": 128}}, "n_x (the resolution) is 32 in the stored sweep"),
    ({"scene": "mixed"}, "scene is 'core' in the stored sweep and 'mixed' here"),
    ({"axes": {"omega_rpm": [0.75], "fill": [0.4, 0.6]}}, "stored run 2 (omega_rpm=1.5"),
    ({"revolutions": 0.25}, "revolutions is 0.5 in the stored sweep"),
])
def test_growth_that_would_make_stored_runs_wrong_is_refused(change, reason):
    with pytest.raises(SpecError, match=re.escape(reason)):
        growth_map(load_spec(tiny_spec()), load_spec(tiny_spec(**change)))


def test_points_are_checked():
    spec = load_spec(tiny_spec())
    with pytest.raises(SpecError, match="missing fill"):
        spec.with_points({"omega_rpm": [0.8]})
    with pytest.raises(SpecError, match="is a run of the grid"):
        spec.with_points({"omega_rpm": [0.75], "fill": [0.4]})
    with pytest.raises(SpecError, match="points.fill.*allowed a finite number"):
        spec.with_points({"omega_rpm": [0.8], "fill": ["x"]})
    with pytest.raises(SpecError, match="fill"):  # Params refuses the value
        spec.with_points({"omega_rpm": [0.8], "fill": [1.5]})


@pytest.mark.slow
def test_growing_after_a_sigkill(tmp_path):
    small = tiny_spec(revolutions=2.0, params={"n_x": 64, "n_theta": 256},
                      axes={"omega_rpm": [0.75, 1.5], "fill": [0.4, 0.6]})
    big = dict(small, axes={"omega_rpm": [0.75, 1.0, 1.25, 1.5],
                            "fill": [0.35, 0.4, 0.45, 0.5, 0.55, 0.6]})
    out = tmp_path / "g.nc"
    sweep(small, out, workers=1, progress=False).close()
    big_file = tmp_path / "big.json"
    big_file.write_text(json.dumps(big))
    # the CLI reads TOML; write the big spec as TOML through the dict's JSON form
    toml = tmp_path / "big.toml"
    toml.write_text(_toml(big))
    with open(tmp_path / "log", "w") as log:
        proc = subprocess.Popen(command("sweep", toml, "-o", out, "--workers", "1", "--quiet",
                                        "--batch-size", "2"),
                                start_new_session=True, stdout=log, stderr=log)
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            journal = f"{out}.journal"
            if os.path.isdir(journal) and sum(n.startswith("batch-") for n in os.listdir(journal)) >= 2:
                break
            time.sleep(0.02)
        kill_sweep(proc)
    ran = []
    with sweep(load_spec(toml), out, workers=1, progress=False,
               callback=lambda i, s: ran.append(i)) as ds:
        assert ds.sizes["run"] == 24 and (ds["status"].values == "ok").all()
        assert 0 < len(ran) <= 24 - 4 - 4  # the 4 stored runs and 2 batches were not redone
        ref = load_spec(toml)
        for i in (0, 23, sorted(set(range(24)) - set(ran))[-1]):
            one = run_point(i, ref.params(i), ref.run_kwargs(), ref.defect_tolerance)
            assert np.array_equal(ds["q_mid"].values[i], one.variables["q_mid"][1]), i


def _toml(spec: dict) -> str:
    lines = []
    for key, value in spec.items():
        if not isinstance(value, dict):
            lines.append(f"{key} = {json.dumps(value)}")
    for key, value in spec.items():
        if isinstance(value, dict):
            lines.append(f"[{key}]")
            lines += [f"{k} = {json.dumps(v)}" for k, v in value.items()]
    return "\n".join(lines) + "\n"


def test_a_grown_file_is_refused_by_the_old_spec(tmp_path):
    out = tmp_path / "g.nc"
    small = tiny_spec(axes={"omega_rpm": [0.75], "fill": [0.4]})
    sweep(small, out, workers=1, progress=False).close()
    sweep(tiny_spec(axes={"omega_rpm": [0.75], "fill": [0.4, 0.6]}), out, workers=1,
          progress=False).close()
    with pytest.raises(OutputError, match="cannot resume or grow: stored run 1"):
        Store.open(out, load_spec(small))
    with xr.open_dataset(out) as ds:
        assert ds.sizes["run"] == 2
