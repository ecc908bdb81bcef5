"""Crash safety and distributed set-ups: SIGKILL of the sweep process at any moment, a
half-written part, and an external ``dask scheduler`` / ``dask worker`` pair
(tests/test_sweep_kill.py kills the sweep at each named step of a commit)."""

import os
import random
import signal
import subprocess
import time

import netCDF4
import numpy as np
import pytest
import xarray as xr
from sweep_helpers import (
    ExternalCluster,
    as_stored,
    command,
    data_vars_equal,
    kill_sweep,
    main,
    merge,
    records,
    run_command,
    tiny_spec,
)

from drumsweep import run
from drumsweep.orchestrator import load_spec, sweep
from drumsweep.orchestrator.schema import stack
from drumsweep.orchestrator.storage import SweepStore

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
    """(ok rows in the file, runs in the parts); the file must open whenever it exists."""
    rows = set()
    if os.path.exists(out):
        with netCDF4.Dataset(out) as nc:
            rows = {i for i, s in enumerate(nc["status"][:]) if s == "ok"}
    parts = f"{out}.parts"
    entries = set()
    if os.path.isdir(parts):
        for n in os.listdir(parts):
            if n.startswith("part-") and n.endswith(".nc"):
                try:
                    with netCDF4.Dataset(os.path.join(parts, n)) as nc:
                        entries |= {int(i) for i in nc["run"][:]}
                except OSError:  # removed by a consolidation meanwhile
                    pass
    return rows, entries


def _start(spec_file, out, log):
    return subprocess.Popen(command("sweep", spec_file, "-o", out, "--workers", "1", "--quiet",
                                    "--batch-size", "1"),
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
            if len(rows | entries) >= 6:
                break
            time.sleep(0.02)
        _kill(proc)
    assert proc.returncode == -signal.SIGKILL
    rows, entries = _committed(out)
    done = rows | entries
    assert done and len(done) < N_SLOW, "the kill came too late to be mid-sweep"
    import drumsweep

    with drumsweep.open(out) as ds:  # the finished runs, read from the parts
        status = ds["status"].values
        assert set(np.nonzero(status == "ok")[0]) == done
        assert set(status[status != "ok"]) == {"pending"}
        task_time = ds["task_time"].values.copy()
    result = run_command("sweep", slow_spec, "-o", out, "--workers", "1")
    assert result.returncode == 0, result.stderr
    assert f"resuming {out}: {len(done)} of {N_SLOW} runs already done" in result.stderr
    with xr.open_dataset(out) as ds:
        assert (ds["status"].values == "ok").all()
        assert ds.attrs["session_runs"] == N_SLOW - len(done)  # nothing was recomputed
        kept = sorted(done)
        assert np.array_equal(ds["task_time"].values[kept], task_time[kept])
    assert not os.path.exists(f"{out}.parts")
    new = sorted(set(range(N_SLOW)) - done)
    _check_against_run(out, slow_spec, [min(done), max(done), new[-1]])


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
    # the fills differ, so the runs' x = xi L differ; xi is the grid's, the same in every run
    spec = load_spec(tiny_spec(axes={"fill": [0.35, 0.45, 0.55, 0.65]}))
    recs = records(spec, range(4))
    files = [merge(str(tmp_path / f"{name}.nc"), spec, recs, order, each)
             for name, order, each in (("fwd", [0, 1, 2, 3], False), ("rev", [3, 1, 2, 0], True))]
    with xr.open_dataset(files[0]) as a, xr.open_dataset(files[1]) as b:
        assert data_vars_equal(a, b) == []
        assert np.array_equal(a["xi"].values, (np.arange(32) + 0.5) / 16 - 1)


def _commit(st, index, status, message="", **values):
    st.add([index], stack(st.layout.variables, st.layout.sizes,
                          [{"status": status, "message": message, **values}]))


def test_file_of_failed_runs_gains_data_on_resume(tmp_path):
    spec = load_spec(tiny_spec(axes={"fill": [0.4, 0.5, 0.6]}))
    out = str(tmp_path / "f.nc")
    st = SweepStore.open(out, spec)
    _commit(st, 0, "error", "boom", task_time=1.5)
    _commit(st, 1, "lost", "KilledWorker")
    st.consolidate()
    st.release()
    with xr.open_dataset(out) as ds:
        assert list(ds["status"].values) == ["error", "lost", "pending"]
        assert float(ds["task_time"][0]) == 1.5 and np.isnan(ds["q_mid"].values).all()
    st = SweepStore.open(out, spec)
    assert st.todo() == [1, 2]  # lost runs run again
    for index, values in records(spec, [1, 2]):
        st.add([index], stack(st.layout.variables, st.layout.sizes, [values]))
    st.consolidate()
    st.release()
    with xr.open_dataset(out) as ds:
        assert list(ds["status"].values) == ["error", "ok", "ok"]
        assert float(ds["task_time"][0]) == 1.5 and str(ds["message"].values[0]) == "boom"
        assert np.isnan(ds["q_mid"].values[0]).all() and np.isfinite(ds["q_mid"].values[1:]).all()
    assert not os.path.exists(f"{out}.parts")


def test_a_half_written_part_is_removed_and_its_runs_run_again(tmp_path):
    spec = load_spec(tiny_spec())
    out = str(tmp_path / "c.nc")
    (a, b) = records(spec, [0, 1])
    st = SweepStore.open(out, spec)
    st.add([a[0]], stack(st.layout.variables, st.layout.sizes, [a[1]]))
    st.release()  # killed: the part is kept, nothing consolidated
    with open(f"{out}.parts/part-000001-0123abcd.nc.tmp", "wb") as fh:  # a half-written part
        fh.write(b"\x89HDF\r\n\x1a\n truncated")
    st = SweepStore.open(out, spec)  # resume: removes the temporary, finds run 0
    assert st.todo() == [1, 2, 3]
    assert not [n for n in os.listdir(f"{out}.parts") if n.endswith(".tmp")]
    st.add([b[0]], stack(st.layout.variables, st.layout.sizes, [b[1]]))
    st.consolidate()
    st.release()
    with xr.open_dataset(out) as ds:
        assert list(ds["status"].values) == ["ok", "ok", "pending", "pending"]
    assert not os.path.exists(f"{out}.parts")  # the file holds everything: nothing left
    st = SweepStore.open(out, spec)
    assert st.todo() == [2, 3]
    st.release()


def test_external_scheduler_and_workers(tmp_path):
    spec = tmp_path / "s.toml"
    spec.write_text('scene = "core"\nrevolutions = 0.5\n[params]\nn_x = 32\nn_theta = 128\n'
                    '[axes]\nfill = [0.4, 0.5, 0.6]\n')
    with ExternalCluster(tmp_path, workers=1) as address:
        assert address.startswith("tcp://127.0.0.1:")
        for out, where in ((tmp_path / "file.nc", str(tmp_path / "scheduler.json")),
                           (tmp_path / "tcp.nc", address)):
            assert main(["sweep", str(spec), "-o", str(out), "--scheduler", where,
                         "--quiet"]) == 0
    with xr.open_dataset(tmp_path / "file.nc") as a, xr.open_dataset(tmp_path / "tcp.nc") as b:
        assert (a["status"].values == "ok").all() and a.attrs["session_workers"] == 1
        assert data_vars_equal(a, b) == []
