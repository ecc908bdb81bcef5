"""Faults a sweep must survive without hanging or losing finished runs: a damaged output,
an output deleted or replaced under the sweep, failures while the cluster starts, workers
that keep dying, a cluster without workers, lost runs and Ctrl-C."""

import ast
import os
import re
import signal
import subprocess
import sys
import time

import netCDF4
import numpy as np
import pytest
import xarray as xr
from sweep_helpers import (
    command,
    data_vars_equal,
    killer_env,
    main,
    merge,
    records,
    run_command,
    tiny_spec,
)

from drumsweep.orchestrator import (
    OutputChanged,
    OutputError,
    SweepError,
    SweepWarning,
    load_spec,
    sweep,
)
from drumsweep.orchestrator import schema as schema_mod
from drumsweep.orchestrator.schema import stack
from drumsweep.orchestrator.storage import SweepStore

SPEC = tiny_spec(axes={"fill": [0.4, 0.5, 0.6]})
SPEC_TOML = ('scene = "core"\nrevolutions = 0.5\nrecord_every_rev = 0.03125\n[params]\n'
             'n_x = 32\nn_theta = 128\n[axes]\nfill = [0.35, 0.4, 0.45, 0.5, 0.55, 0.6]\n')
# runs whose data, not the file's metadata, make most of the file
DATA_SPEC = tiny_spec(revolutions=2.0, record_every_rev=0.00390625,
                      params={"n_x": 128, "n_theta": 512},
                      axes={"fill": [0.35, 0.4, 0.45, 0.5, 0.55, 0.6]})


def _flipped(data, offset, n=4096):
    """``data`` with ``n`` bytes from ``offset`` inverted."""
    out = bytearray(data)
    out[offset:offset + n] = bytes(b ^ 0xFF for b in out[offset:offset + n])
    return bytes(out)


def _rows(path, n):
    """{run: {variable: values}} of the first ``n`` runs; a run is left out when one of its
    variables does not read; None when the file does not open."""
    try:
        nc = netCDF4.Dataset(path)
    except Exception:  # not netCDF, or an HDF error in the header
        return None
    with nc:
        nc.set_auto_mask(False)
        rows = {}
        for i in range(n):
            try:
                rows[i] = {name: np.array(var[i]) for name, var in nc.variables.items()
                           if var.dimensions[:1] == ("run",)}
            except Exception:  # a damaged chunk (checksum, zlib or HDF error)
                continue
    return rows


def _intact_runs(path, pristine, n):
    """Runs among the first ``n`` whose every per-run variable reads as in ``pristine``."""
    got, ref = _rows(path, n), _rows(pristine, n)
    if got is None:
        return None
    return [i for i in got if all(np.array_equal(got[i][k], v, equal_nan=v.dtype.kind == "f")
                                  for k, v in ref[i].items())]


def _crash(store):
    """Drop a store's lock without anything a clean exit does (as a SIGKILL would)."""
    os.close(store._lock_fd)
    store._lock_fd = -1


def _add(store, record):
    index, values = record
    store.add([index], stack(store.layout.variables, store.layout.sizes, [values]))


def _spec_file(tmp_path, text=SPEC_TOML):
    path = tmp_path / "s.toml"
    path.write_text(text)
    return path


# ------------------------------------------------------------------ damaged output
def test_a_damaged_output_keeps_its_readable_runs(tmp_path, monkeypatch):
    # two runs per HDF5 chunk (a bed of 64 x 512 int16 is 66 kB): damage loses a chunk
    monkeypatch.setattr(schema_mod, "CHUNK_BYTES", 150_000)
    spec = load_spec(DATA_SPEC)
    recs = records(spec, range(6))
    out = tmp_path / "d.nc"
    st = SweepStore.open(out, spec)
    for rec in recs[:5]:
        _add(st, rec)
    st.consolidate()
    st.release()
    pristine = out.read_bytes()
    copy = tmp_path / "pristine.nc"
    copy.write_bytes(pristine)
    import h5py

    with h5py.File(copy, "r") as h5:  # where the bed chunk of runs 2 and 3 lies in the file
        info = h5["bed"].id.get_chunk_info_by_coord((2, 0, 0))
    out.write_bytes(_flipped(pristine, info.byte_offset, min(64, info.size)))
    good = _intact_runs(out, copy, 5)
    assert good and len(good) < 5, good
    os.remove(copy)
    damaged = out.read_bytes()
    with pytest.warns(SweepWarning, match=f"{len(good)} finished runs recovered, "
                                          f"{5 - len(good)} could not be read and run again"):
        st = SweepStore.open(out, spec)
    assert sorted(st.done) == good
    assert st.todo() == sorted(set(range(6)) - set(good))
    assert (tmp_path / "d.nc.damaged").read_bytes() == damaged  # kept, not deleted
    for rec in records(spec, st.todo()):
        _add(st, rec)
    st.consolidate()
    st.release()
    assert (tmp_path / "d.nc.damaged").read_bytes() == damaged
    ref = merge(str(tmp_path / "ref.nc"), spec, recs, range(6), False)
    with xr.open_dataset(out) as a, xr.open_dataset(ref) as b:
        assert (a["status"].values == "ok").all()
        bad = data_vars_equal(a, b)
        assert bad == []
    assert not os.path.exists(f"{out}.parts")


def test_an_own_output_that_no_longer_opens_is_set_aside(tmp_path):
    spec = load_spec(SPEC)
    a, b, c = records(spec, [0, 1, 2])
    out = tmp_path / "h.nc"
    st = SweepStore.open(out, spec)
    _add(st, a)
    _add(st, b)
    st.consolidate()
    _add(st, c)
    _crash(st)  # killed with run 2 in a part
    out.write_bytes(_flipped(out.read_bytes(), 0))  # the HDF5 superblock
    with pytest.warns(SweepWarning, match="0 finished runs recovered, the file does not open"):
        st = SweepStore.open(out, spec)
    assert st.todo() == [0, 1] and st.done == {2: "ok"}
    st.release()
    assert (tmp_path / "h.nc.damaged").exists()


def test_refusals_say_what_overwrite_deletes(tmp_path):
    spec = load_spec(SPEC)
    out = tmp_path / "r.nc"
    merge(str(out), spec, records(spec, [0, 1, 2]), [0, 1, 2], False)
    with pytest.raises(OutputError, match=r"--overwrite \(overwrite=True\), which deletes its 3 "
                                          "finished runs"):
        SweepStore.open(out, load_spec(tiny_spec(revolutions=0.25)))
    text = tmp_path / "t.nc"
    text.write_text("notes")
    with pytest.raises(OutputError, match="which deletes it"):
        SweepStore.open(text, spec)
    plain = tmp_path / "p.nc"
    xr.Dataset({"a": ("x", [1.0])}).to_netcdf(plain)
    with pytest.raises(OutputError, match="which deletes it"):
        SweepStore.open(plain, spec)
    assert text.read_text() == "notes" and sorted(os.listdir(tmp_path)) == ["p.nc", "r.nc",
                                                                            "t.nc"]


# ------------------------------------------------------- the output changes under it
def _one_run_merged(tmp_path):
    """(spec, an open store whose output holds run 0, the output, the record of run 1)."""
    spec = load_spec(SPEC)
    a, b = records(spec, [0, 1])
    out = tmp_path / "x.nc"
    st = SweepStore.open(out, spec)
    _add(st, a)
    st.consolidate()
    return spec, st, out, b


def test_an_output_deleted_during_the_sweep_is_restored(tmp_path):
    _, st, out, b = _one_run_merged(tmp_path)
    os.remove(out)
    _add(st, b)
    with pytest.warns(SweepWarning, match="was deleted while the sweep was writing it; restored"):
        st.consolidate()
    st.release()
    with xr.open_dataset(out) as ds:
        assert list(ds["status"].values) == ["ok", "ok", "pending"]


def test_an_output_replaced_during_the_sweep_stops_it_and_loses_nothing(tmp_path):
    spec, st, out, b = _one_run_merged(tmp_path)
    other = tmp_path / "other.nc"
    xr.Dataset({"a": ("x", [1.0])}).to_netcdf(other)
    blob = other.read_bytes()
    os.replace(other, out)  # what another program's atomic write does
    _add(st, b)
    with pytest.raises(OutputChanged, match="replaced or modified by another process"):
        st.consolidate()
    st.release()
    assert out.read_bytes() == blob  # the other program's file is untouched
    with pytest.raises(OutputError, match="finished runs are kept in .*merged.nc"):
        SweepStore.open(out, spec)
    os.rename(out, tmp_path / "moved.nc")
    with pytest.warns(SweepWarning, match="restored from its parts folder"):
        st = SweepStore.open(out, spec)
    assert st.todo() == [2]  # run 0 from merged.nc, run 1 from its part
    st.release()


def test_run_overwrite_onto_a_running_sweep_is_refused(tmp_path, capsys):
    _, st, out, _ = _one_run_merged(tmp_path)
    before = out.read_bytes()
    code = main(["run", "--scene", "core", "--revolutions", "0.25", "--n-x", "32",
                 "--record-every-rev", "0.0078125",
                 "--n-theta", "128", "--quiet", "-o", str(out), "--overwrite"])
    st.release()
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "being written by a running sweep" in err
    assert out.read_bytes() == before


# --------------------------------------------------------------- starting the cluster
def test_a_scheduler_file_that_is_not_json_is_one_line(tmp_path, capsys):
    bad = tmp_path / "sched.json"
    bad.write_text("{not json")
    out = tmp_path / "o.nc"
    assert main(["sweep", str(_spec_file(tmp_path)), "-o", str(out), "--scheduler", str(bad),
                 "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not a dask scheduler file" in err
    assert sorted(os.listdir(tmp_path)) == ["s.toml", "sched.json"]


def test_an_unreachable_scheduler_is_one_line_and_leaves_nothing(tmp_path, capsys):
    import dask

    out = tmp_path / "o.nc"
    with dask.config.set({"distributed.comm.timeouts.connect": "1s"}):
        code = main(["sweep", str(_spec_file(tmp_path)), "-o", str(out), "--scheduler",
                     "tcp://127.0.0.1:1", "--quiet"])
    err = capsys.readouterr().err
    assert code == 1 and err.count("\n") == 1
    assert err.startswith("drumsweep: error: cannot connect to the dask scheduler")
    assert sorted(os.listdir(tmp_path)) == ["s.toml"]  # nothing left blocks the next try


def test_a_script_without_the_main_guard_is_told_so(tmp_path):
    script = tmp_path / "my_sweep.py"
    script.write_text("import drumsweep\n\n"
                      f"ds = drumsweep.sweep({str(_spec_file(tmp_path))!r}, 'regime.nc', "
                      "workers=1)\n")
    result = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True,
                            text=True, timeout=300, check=False)
    assert result.returncode != 0
    last = result.stderr.strip().splitlines()[-1]
    assert "SweepError" in last and 'if __name__ == "__main__":' in last
    assert f"{script}, line 3" in last and "Nanny" not in result.stderr
    assert sorted(os.listdir(tmp_path)) == ["my_sweep.py", "s.toml"]
    readme = open(os.path.join(os.path.dirname(__file__), "..", "README.md")).read()
    snippet = readme.split("Sweeps from Python:", 1)[1].split("```", 2)[1]
    assert 'if __name__ == "__main__":' in snippet and "drumsweep.sweep(" in snippet


#: a run at the top level of a script beside a guarded sweep (the README's two Python blocks
#: pasted into one script, before the first kept its run under the guard too)
TOP_LEVEL_RUN = """import drumsweep

ds = drumsweep.run(drumsweep.Params(model="moving", omega_rpm=0.75), "core", revolutions=0.01)
print(drumsweep.analysis.dataset_metrics(ds))

if __name__ == "__main__":
    ds = drumsweep.sweep(None, "regime.nc")
"""


def test_top_level_work_beside_a_guarded_sweep_is_told_so(tmp_path):
    """The run at the top level would run again in every worker (dask said "Nanny failed to
    start"); the README's Python blocks pasted into one script do no such work."""
    from drumsweep.orchestrator.cluster import _top_level_work

    readme = open(os.path.join(os.path.dirname(__file__), "..", "README.md")).read()
    blocks = [b.split("\n", 1)[1].split("```", 1)[0] for b in readme.split("```python")[1:]]
    assert len(blocks) >= 2 and _top_level_work(ast.parse("".join(blocks))) is None
    code, run_line = TOP_LEVEL_RUN, 3
    assert _top_level_work(ast.parse(code)) == run_line
    cheap = ("import drumsweep\nfrom drumsweep import Params as P, run\n"
             "p = P(n_x=50).replace(fill=0.4)\nspec = drumsweep.load_spec('s.toml')\n"
             "def f():\n    return run(p, 'pure', 1)\n"
             "if __name__ == '__main__':\n    run(p, 'pure', 1)\n")
    assert _top_level_work(ast.parse(cheap)) is None
    assert _top_level_work(ast.parse(cheap + "for k in range(2):\n    run(p, 'pure', 1)\n")) == 9
    script = tmp_path / "both.py"
    script.write_text(code.replace('drumsweep.sweep(None, "regime.nc")',
                                   f'drumsweep.sweep({str(_spec_file(tmp_path))!r}, "regime.nc", '
                                   'workers=1)'))
    result = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True,
                            text=True, timeout=300, check=False)
    last = result.stderr.strip().splitlines()[-1]
    assert result.returncode != 0 and "Nanny" not in result.stderr
    assert "SweepError" in last and f"{script}, line {run_line} does drumsweep work" in last
    assert "regime.nc" not in os.listdir(tmp_path)


@pytest.mark.slow
def test_a_worker_killed_while_the_cluster_starts_is_one_line(tmp_path):
    die = tmp_path / "die.py"
    die.write_text("import os\nos._exit(3)\n")
    env = {**os.environ, "DASK_DISTRIBUTED__WORKER__PRELOAD": repr([str(die)])}
    result = run_command("sweep", _spec_file(tmp_path), "-o", tmp_path / "o.nc", "--workers",
                         "1", "--quiet", env=env, cwd=tmp_path)
    assert result.returncode == 1
    assert result.stderr.count("\n") == 1, result.stderr
    assert result.stderr.startswith("drumsweep: error: the local dask cluster did not start")
    assert sorted(os.listdir(tmp_path)) == ["die.py", "s.toml"]


# ---------------------------------------------------------------- failing clusters
def test_a_cluster_without_workers_stops_the_sweep(tmp_path):
    from distributed import Client, LocalCluster

    out = tmp_path / "o.nc"
    with LocalCluster(n_workers=0, processes=False, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        t0 = time.monotonic()
        with pytest.raises(SweepError, match=r"no dask worker ran a run of the sweep for 1.5 s "
                                             r"\(0 workers connected\); no run had finished"):
            sweep(SPEC, out, client=client, progress=False, stall_timeout=1.5)
        assert time.monotonic() - t0 < 30
    assert sorted(os.listdir(tmp_path)) == []  # lock released, nothing left behind


@pytest.mark.slow
def test_workers_that_keep_dying_stop_the_sweep(tmp_path, monkeypatch):
    import dask

    killer_env(str(tmp_path), "all")  # writes killer.py
    monkeypatch.setenv("DRUMSWEEP_TEST_KILL_RUNS", "all")
    preload = [os.path.join(str(tmp_path), "killer.py")]
    out = tmp_path / "o.nc"
    spec = tiny_spec(axes={"fill": [round(0.3 + 0.03 * k, 2) for k in range(16)]})
    t0 = time.monotonic()
    with dask.config.set({"distributed.worker.preload": preload}), \
            pytest.raises(SweepError) as stop:
        sweep(spec, out, workers=2, progress=False, max_worker_losses=3, stall_timeout=10)
    # the workers die, or their nanny gives up restarting them: either way the sweep stops
    assert re.fullmatch(r"stopped: ([34] dask workers died without a run finishing in between "
                        r"\(max_worker_losses = 3\)|no dask worker ran a run of the sweep for "
                        r"10 s \(\d workers connected\)); no run had finished; run the same "
                        r"command to start again", str(stop.value)), str(stop.value)
    assert time.monotonic() - t0 < 240
    st = SweepStore.open(out, load_spec(spec))  # the lock is free
    assert len(st.todo()) == 16
    st.release()


@pytest.mark.slow
def test_lost_runs_are_counted_and_the_exit_status_says_so(tmp_path):
    spec_file = _spec_file(tmp_path)
    out = tmp_path / "l.nc"
    # one run per task, and no task waiting on a worker beside the one it runs (dask
    # counts those as suspects too when the worker dies): only run 3 can be lost
    env = {**killer_env(str(tmp_path), "3"),
           "DASK_DISTRIBUTED__SCHEDULER__WORKER_SATURATION": "1.0"}
    result = run_command("sweep", spec_file, "-o", out, "--workers", "2", "--quiet",
                         "--batch-size", "1", env=env)
    assert result.returncode == 1, result.stderr
    assert "5 ok, 1 lost (run 3)" in result.stdout
    assert result.stderr.strip().splitlines() == [
        ("drumsweep: error: 1 of 6 runs did not finish (their workers died); run the same "
         "command to run them again")]
    again = run_command("sweep", spec_file, "-o", out, "--workers", "1")
    assert again.returncode == 0 and "6 ok, none failed" in again.stdout
    with xr.open_dataset(out) as ds:
        assert ds.attrs["session_runs"] == 1


@pytest.mark.slow
def test_ctrl_c_commits_what_is_done_and_stops_at_once(tmp_path):
    # 20,000 tiny runs: a grid that used to be submitted whole before anything was committed
    spec_file = _spec_file(tmp_path, SPEC_TOML.replace(
        "fill = [0.35, 0.4, 0.45, 0.5, 0.55, 0.6]",
        "fill = {start = 0.2, stop = 0.8, num = 200}\n"
        "omega_rpm = {start = 0.5, stop = 3.0, num = 100}"))
    out = tmp_path / "big.nc"
    parts = f"{out}.parts"
    proc = subprocess.Popen(command("sweep", spec_file, "-o", out, "--workers", "1", "--quiet"),
                            start_new_session=True, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 180
    seen = 0
    while time.monotonic() < deadline and seen < 3:
        if os.path.isdir(parts):
            seen = 0
            for n in os.listdir(parts):
                if n.startswith("part-") and n.endswith(".nc"):
                    with netCDF4.Dataset(os.path.join(parts, n)) as nc:
                        seen += int((nc["status"][:] == "ok").sum())
        time.sleep(0.05)
    assert seen >= 3, "no run was committed"
    t0 = time.monotonic()
    os.killpg(proc.pid, signal.SIGINT)  # what Ctrl-C in a terminal sends
    _, err = proc.communicate(timeout=60)
    stopped = time.monotonic() - t0
    assert proc.returncode == 130 and stopped < 15, (stopped, err)
    assert err.strip().splitlines()[-1].startswith("drumsweep: interrupted: ")
    assert "Traceback" not in err
    st = SweepStore.open(out, load_spec(spec_file))  # the lock was released
    assert len(st.done) >= seen
    st.release()


# ---------------------------------------------------------------- a frozen worker
def test_a_frozen_worker_is_removed_and_its_runs_run_elsewhere(tmp_path):
    """SIGSTOP of a worker during a sweep: the scheduler gives it up after the stall
    timeout (``worker-ttl``: its nanny replaces it, or it is dropped), its runs go to the
    other worker and the sweep ends complete, the frozen process never resumed."""
    psutil = pytest.importorskip("psutil")
    spec = tiny_spec(revolutions=2.0, params={"n_x": 64, "n_theta": 256},
                     axes={"fill": [round(0.3 + 0.025 * k, 3) for k in range(16)]})
    frozen, stopped_at = [], []

    def freeze_one(index, status):
        if frozen:
            return
        workers = [p for p in psutil.Process().children(recursive=True)
                   if "spawn_main" in " ".join(p.cmdline())]
        workers[0].suspend()  # busy or not, the scheduler sends it runs until it drops it
        frozen.append(workers[0])
        stopped_at.append(time.monotonic())

    try:
        with sweep(spec, tmp_path / "f.nc", workers=2, progress=False, batch_size=1,
                   stall_timeout=20, callback=freeze_one) as ds:
            ended = time.monotonic()
            assert (ds["status"].values == "ok").all()
            assert frozen and (not frozen[0].is_running()  # killed and replaced, or
                               or frozen[0].status() == psutil.STATUS_STOPPED)  # dropped
            assert ended - stopped_at[0] < 90
            for i, values in records(load_spec(spec), [0, 7]):
                assert np.array_equal(ds["q_mid"].values[i], values["q_mid"])
    finally:
        for p in frozen:
            if p.is_running():
                p.resume()


def test_a_scheduler_address_with_nothing_behind_it_is_refused_at_once(tmp_path, capsys):
    out = tmp_path / "o.nc"
    for address, words in (("tcp://127.0.0.1:1", "nothing answers at 127.0.0.1:1"),
                           ("tcp://127.0.0.1:99999", "PORT 1 to 65535"),
                           ("tcp://:8786", "allowed tcp://HOST:PORT")):
        t0 = time.monotonic()
        code = main(["sweep", str(_spec_file(tmp_path)), "-o", str(out), "--scheduler", address,
                     "--quiet"])
        err = capsys.readouterr().err
        assert code in (1, 2) and err.count("\n") == 1 and words in err, err
        assert time.monotonic() - t0 < 5
    assert sorted(os.listdir(tmp_path)) == ["s.toml"]
