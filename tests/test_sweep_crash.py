"""Crash safety and distributed set-ups: SIGKILL of the sweep process, crashes at
each step of a commit, and an external ``dask scheduler`` / ``dask worker`` pair."""

import json
import os
import random
import signal
import subprocess
import sys
import time

import netCDF4
import numpy as np
import pytest
import xarray as xr
from sweep_helpers import (as_stored, command, data_vars_equal, kill_sweep, main, merge, records, run_command,
                           tiny_spec)

from drumsweep import run
from drumsweep.orchestrator import load_spec, sweep
from drumsweep.orchestrator import store as store_mod
from drumsweep.orchestrator.store import RunRecord, Store, _unpack_arrays

# 24 runs of 0.1-0.2 s each: a sweep on one worker lasts a few seconds
SLOW_TOML = """\
name = "slow"
scene = "core"
revolutions = 2.0
record_every_rev = 0.03125

[params]
n_x = 64
n_theta = 256

[axes]
omega_rpm = [0.75, 1.0, 1.5, 2.0]
fill = [0.35, 0.4, 0.45, 0.5, 0.55, 0.6]
"""
N_SLOW = 24


def _committed(out):
    """(ok rows in the file, run indices in the journal); the file must open whenever it exists."""
    rows = set()
    if os.path.exists(out):
        with netCDF4.Dataset(out) as nc:
            rows = {i for i, s in enumerate(nc["status"][:]) if s == "ok"}
    journal = f"{out}.journal"
    entries = set()
    if os.path.isdir(journal):
        for n in os.listdir(journal):
            if n.startswith("run-") and n.endswith(".npz"):
                entries.add(int(n[4:-4]))
            elif n.startswith("batch-") and n.endswith(".batch"):
                try:
                    with open(os.path.join(journal, n), "rb") as fh:
                        text, _ = _unpack_arrays(fh.read())
                    entries |= {r[0] for r in json.loads(text)["runs"]}
                except OSError:  # removed by a merge meanwhile
                    pass
    return rows, entries


def _start(spec_file, out, log):
    return subprocess.Popen(command("sweep", spec_file, "-o", out, "--workers", "1", "--quiet"),
                            start_new_session=True, stdout=log, stderr=log)


def _kill(proc):
    kill_sweep(proc)


def _check_against_run(out, spec_file, indices):
    spec = load_spec(spec_file)
    with xr.open_dataset(out) as ds:
        for i in indices:
            ref = run(spec.params(i), progress=False, **spec.run_kwargs())
            for name in ("q_mid", "bed", "delta"):
                assert np.array_equal(ds[name].values[i], as_stored(name, ref[name].values),
                                      equal_nan=True)


@pytest.fixture
def slow_spec(tmp_path):
    path = tmp_path / "slow.toml"
    path.write_text(SLOW_TOML)
    return path


def test_sigkill_mid_sweep_then_resume(slow_spec, tmp_path):
    out = tmp_path / "slow.nc"
    with open(tmp_path / "log", "w") as log:
        proc = _start(slow_spec, out, log)
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            rows, entries = _committed(out)
            if len(rows) >= 1 and len(rows | entries) >= 6:
                break
            time.sleep(0.02)
        _kill(proc)
    assert proc.returncode == -signal.SIGKILL
    rows, entries = _committed(out)
    done = rows | entries
    assert rows and len(done) < N_SLOW, "the kill came too late to be mid-sweep"
    with xr.open_dataset(out) as ds:  # opens: never a half-written file
        status = ds["status"].values
        assert set(np.nonzero(status == "ok")[0]) == rows
        assert set(status[status != "ok"]) == {"pending"}
        task_time = ds["task_time"].values.copy()
    result = run_command("sweep", slow_spec, "-o", out, "--workers", "1")
    assert result.returncode == 0, result.stderr
    assert f"resuming {out}: {len(done)} of {N_SLOW} runs already done" in result.stderr
    with xr.open_dataset(out) as ds:
        assert (ds["status"].values == "ok").all()
        assert ds.attrs["session_runs"] == N_SLOW - len(done)  # nothing was recomputed
        kept = sorted(rows)
        assert np.array_equal(ds["task_time"].values[kept], task_time[kept])
    assert not os.path.exists(f"{out}.journal")
    new = sorted(set(range(N_SLOW)) - done)
    _check_against_run(out, slow_spec, [min(rows), min(entries - rows, default=min(rows)), new[-1]])


@pytest.mark.slow
def test_sigkill_at_random_moments(slow_spec, tmp_path):
    out = tmp_path / "slow.nc"
    rng = random.Random(4)
    kills = 0
    with open(tmp_path / "log", "w") as log:
        for _ in range(6):
            proc = _start(slow_spec, out, log)
            time.sleep(rng.uniform(0.5, 6.0))
            if proc.poll() is not None:
                break
            _kill(proc)
            kills += 1
            _committed(out)  # the file, if any, opens
    result = run_command("sweep", slow_spec, "-o", out, "--workers", "1")
    assert result.returncode == 0, result.stderr
    assert kills >= 1
    ref = tmp_path / "ref.nc"
    with sweep(slow_spec, ref, workers=2, progress=False) as a, xr.open_dataset(out) as b:
        assert (b["status"].values == "ok").all()
        assert data_vars_equal(a, b) == []


def test_file_does_not_depend_on_arrival_order(tmp_path):
    # the fills differ, so the runs' xi = x/L differ in the last bits
    spec = load_spec(tiny_spec(axes={"fill": [0.35, 0.45, 0.55, 0.65]}))
    recs = records(spec, range(4))
    files = [merge(str(tmp_path / f"{name}.nc"), spec, recs, order, flush_each)
             for name, order, flush_each in (("fwd", [0, 1, 2, 3], False),
                                             ("rev", [3, 1, 2, 0], True))]
    with xr.open_dataset(files[0]) as a, xr.open_dataset(files[1]) as b:
        assert data_vars_equal(a, b) == []
        assert a.attrs["sweep_coords_run"] == b.attrs["sweep_coords_run"] == 0


def test_file_of_failed_runs_gains_data_on_resume(tmp_path):
    spec = load_spec(tiny_spec(axes={"fill": [0.4, 0.5, 0.6]}))
    out = str(tmp_path / "f.nc")
    st = Store.open(out, spec)
    st.add(RunRecord(0, "error", "boom", {"task_time": ((), np.float64(1.5), {"units": "s"})}))
    st.add(RunRecord(1, "lost", "KilledWorker"))
    assert not st.flush()  # no run with data yet: no file until the end
    st.flush(final=True)
    st.release()
    with xr.open_dataset(out) as ds:
        assert list(ds["status"].values) == ["error", "lost", "pending"]
        assert "time" not in ds.dims and float(ds["task_time"][0]) == 1.5
    st = Store.open(out, spec)
    assert st.todo() == [1, 2]  # lost runs run again
    for rec in records(spec, [1, 2]):
        st.add(rec)
    st.flush(final=True)
    st.release()
    with xr.open_dataset(out) as ds:
        assert list(ds["status"].values) == ["error", "ok", "ok"]
        assert float(ds["task_time"][0]) == 1.5 and str(ds["message"].values[0]) == "boom"
        assert np.isnan(ds["q_mid"].values[0]).all() and np.isfinite(ds["q_mid"].values[1:]).all()
    assert not os.path.exists(f"{out}.journal")


def test_crash_at_each_step_of_a_commit(tmp_path, monkeypatch):
    spec = load_spec(tiny_spec())
    out = str(tmp_path / "c.nc")
    a, b, c = records(spec, [0, 1, 2])
    st = Store.open(out, spec)
    st.add(a)
    assert st.flush()
    st.add(b)
    # killed while renaming the new file into place: the old file stays, the journal keeps b
    monkeypatch.setattr(store_mod.os, "replace", _fail_on_output(os.replace))
    with pytest.raises(OSError, match="simulated crash"):
        st.flush()
    monkeypatch.undo()
    st.release()
    with open(f"{out}.journal/run-000003.npz.tmp", "wb") as fh:  # a half-written entry
        fh.write(b"PK\x03\x04 truncated")
    with xr.open_dataset(out) as ds:
        assert list(ds["status"].values) == ["ok", "pending", "pending", "pending"]
    st = Store.open(out, spec)  # resume: cleans the temporaries, finds a and b
    assert st.todo() == [2, 3]
    assert sorted(os.listdir(f"{out}.journal")) == ["lock", "merged.nc", "run-000001.npz",
                                                    "spec.json"]
    st.add(c)
    st.flush()
    st.release()
    with xr.open_dataset(out) as ds:
        assert list(ds["status"].values) == ["ok", "ok", "ok", "pending"]
    # everything committed is in the file: the journal held nothing more and is gone
    assert not os.path.exists(f"{out}.journal")
    st = Store.open(out, spec)
    assert st.todo() == [3]
    st.release()


def _fail_on_output(real):
    def replace(src, dst):
        if str(dst).endswith(".nc"):
            raise OSError("simulated crash")
        return real(src, dst)
    return replace


def test_external_scheduler_and_workers(tmp_path):
    dask = os.path.join(os.path.dirname(sys.executable), "dask")
    sched_file = tmp_path / "scheduler.json"
    spec = tmp_path / "s.toml"
    spec.write_text('scene = "core"\nrevolutions = 0.5\n[params]\nn_x = 32\nn_theta = 128\n'
                    '[axes]\nfill = [0.4, 0.5, 0.6]\n')
    procs = []
    with open(tmp_path / "dask.log", "w") as logs:
        try:
            procs.append(subprocess.Popen(
                [dask, "scheduler", "--scheduler-file", str(sched_file), "--host", "127.0.0.1",
                 "--port", "0", "--no-dashboard"], stdout=logs, stderr=logs))
            deadline = time.monotonic() + 60
            while not sched_file.exists() and time.monotonic() < deadline:
                time.sleep(0.1)
            procs.append(subprocess.Popen(
                [dask, "worker", "--scheduler-file", str(sched_file), "--nworkers", "1",
                 "--nthreads", "1", "--no-dashboard"], stdout=logs, stderr=logs))
            from distributed import Client

            with Client(scheduler_file=str(sched_file), timeout="30s") as c:
                c.wait_for_workers(1, timeout=60)
            address = json.loads(sched_file.read_text())["address"]
            assert address.startswith("tcp://127.0.0.1:")
            for out, where in ((tmp_path / "file.nc", str(sched_file)),
                               (tmp_path / "tcp.nc", address)):
                assert main(["sweep", str(spec), "-o", str(out), "--scheduler", where,
                             "--quiet"]) == 0
        finally:
            for p in reversed(procs):
                p.terminate()
            for p in reversed(procs):
                p.wait(timeout=30)
    with xr.open_dataset(tmp_path / "file.nc") as a, xr.open_dataset(tmp_path / "tcp.nc") as b:
        assert (a["status"].values == "ok").all() and a.attrs["session_workers"] == 1
        assert data_vars_equal(a, b) == []
