"""Shared pieces of the sweep tests (tests/test_sweep_*.py).

Tiny runs (n_x = 32, n_theta = 128, 0.5 rev) keep every sweep to a few seconds,
most of it dask start-up.
"""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np

import drumsweep.orchestrator
from drumsweep import cli

TINY = {"n_x": 32, "n_theta": 128}
TIMINGS = drumsweep.orchestrator.TIMING_VARS

TINY_TOML = """\
name = "tiny"
scene = "core"
revolutions = 0.5
record_every_rev = 0.03125

[params]
n_x = 32
n_theta = 128

[axes]
omega_rpm = [0.75, 1.5]
fill = [0.35, 0.5, 0.6]
size_ratio = [0.3333333333333333, 0.6666666666666666]

[plot]
x = "omega_rpm"
y = "fill"
facet = "size_ratio"
"""


def tiny_spec(**changes):
    """A dict spec of 2 x 2 tiny runs; ``changes`` replace top-level keys."""
    spec = {"scene": "core", "revolutions": 0.5, "record_every_rev": 0.03125,
            "params": dict(TINY), "axes": {"omega_rpm": [0.75, 1.5], "fill": [0.4, 0.6]}}
    spec.update(changes)
    return spec


def main(argv):
    """``drumsweep.cli.main`` (exit status, one-line errors)."""
    return cli.main(argv)


def command(*args):
    """argv of a subprocess running ``drumsweep`` on this Python."""
    return [sys.executable, "-m", "drumsweep.cli", *map(str, args)]


def kill_sweep(proc):
    """SIGKILL a sweep process started with ``start_new_session=True``, then its orphaned
    dask workers (same session)."""
    import signal

    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass


def run_command(*args, timeout=300, **kw):
    return subprocess.run(command(*args), capture_output=True, text=True, timeout=timeout,
                          check=False, **kw)


def merge(path, spec, records, order, consolidate_each):
    """Commit ``records`` (:func:`records`) to a new sweep file at ``path`` in ``order``, one
    part per run, consolidating after each part (``consolidate_each``) or once at the end;
    returns the file's path."""
    from drumsweep.orchestrator.schema import stack
    from drumsweep.orchestrator.storage import SweepStore

    store = SweepStore.open(path, spec)
    for i in order:
        index, values = records[i]
        store.add([index], stack(store.layout.variables, store.layout.sizes, [values]))
        if consolidate_each:
            store.consolidate()
    store.consolidate()
    store.release()
    return path


def as_stored(name, values):
    """``values`` of a run's variable ``name`` as a sweep file gives them back (fraction
    images packed to steps of 1/32767, docs/sweeps.md): written to and read from netCDF."""
    import tempfile

    import netCDF4
    import xarray as xr

    from drumsweep.orchestrator.schema import PACKED_FILL, PACKED_SCALE
    from drumsweep.output import VARIABLES

    if not VARIABLES[name].packed:
        return values
    a = np.asarray(values, dtype=np.float32)
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "v.nc")
        with netCDF4.Dataset(path, "w") as nc:
            dims = [f"d{k}" for k in range(a.ndim)]
            for d, n in zip(dims, a.shape):
                nc.createDimension(d, n)
            v = nc.createVariable(name, "i2", dims, fill_value=PACKED_FILL)
            v.scale_factor = PACKED_SCALE
            a = np.clip(a, 0.0, 1.0)
            v[:] = np.ma.masked_array(np.nan_to_num(a), mask=np.isnan(a))
        with xr.open_dataset(path) as ds:
            return ds[name].values


def data_vars_equal(a, b, skip=TIMINGS):
    """Names of the variables (data and coordinates) that differ bitwise."""
    names = (set(a.variables) | set(b.variables)) - set(skip)
    bad = []
    for n in sorted(names):
        if n not in a.variables or n not in b.variables:
            bad.append(n)
            continue
        x, y = np.asarray(a[n].values), np.asarray(b[n].values)
        if x.dtype != y.dtype or x.shape != y.shape:
            bad.append(n)
        elif x.dtype.kind in "fc":
            if not np.array_equal(x, y, equal_nan=True):
                bad.append(n)
        elif not np.array_equal(x, y):
            bad.append(n)
    return bad


_SHARED: dict[str, str] = {}


def shared_sweep(tmp_path_factory):
    """Path of one tiny 12-run sweep (TINY_TOML, 2 workers), made once per test session."""
    if "path" not in _SHARED:
        from drumsweep.orchestrator import sweep

        folder = tmp_path_factory.mktemp("shared_sweep")
        spec = folder / "tiny.toml"
        spec.write_text(TINY_TOML)
        out = folder / "tiny.nc"
        sweep(spec, out, workers=2, progress=False).close()
        _SHARED["path"] = str(out)
    return _SHARED["path"]


def records(spec, indices):
    """``(index, stored values)`` of the runs ``indices``, computed in this process as a
    worker would."""
    from drumsweep.orchestrator.worker import run_point

    return [(i, run_point(spec.params(i), spec.run_kwargs())) for i in indices]


#: a dask worker preload: the worker process dies (os._exit) when it starts a batch with one
#: of the runs listed in $DRUMSWEEP_TEST_KILL_RUNS ("3,5", or "all")
KILLER = """\
import os

import drumsweep.orchestrator.worker as worker

_real = getattr(worker.run_batch, "__wrapped__", worker.run_batch)
_kill = os.environ.get("DRUMSWEEP_TEST_KILL_RUNS", "")


def run_batch(runs, *args, **kwargs):
    if _kill == "all" or any(str(i) in _kill.split(",") for i in runs):
        os._exit(1)
    return _real(runs, *args, **kwargs)


run_batch.__wrapped__ = _real
worker.run_batch = run_batch
"""


def killer_env(folder, runs):
    """Environment of a ``drumsweep`` subprocess whose dask workers die on ``runs``."""
    path = os.path.join(folder, "killer.py")
    with open(path, "w") as fh:
        fh.write(KILLER)
    return {**os.environ, "DRUMSWEEP_TEST_KILL_RUNS": runs,
            "DASK_DISTRIBUTED__WORKER__PRELOAD": repr([path])}


class ExternalCluster:
    """A ``dask scheduler`` and ``dask worker`` processes on 127.0.0.1, started by a test
    and stopped by it (``with ExternalCluster(folder, workers=1) as address: ...``)."""

    def __init__(self, folder, workers=1):
        self.folder = str(folder)
        self.workers = workers
        self.procs = []

    def __enter__(self):
        import json
        import time

        dask = os.path.join(os.path.dirname(sys.executable), "dask")
        sched_file = os.path.join(self.folder, "scheduler.json")
        self.log = open(os.path.join(self.folder, "dask.log"), "w")
        try:
            self.procs.append(subprocess.Popen(
                [dask, "scheduler", "--scheduler-file", sched_file, "--host", "127.0.0.1",
                 "--port", "0", "--no-dashboard"], stdout=self.log, stderr=self.log))
            deadline = time.monotonic() + 60
            while not os.path.exists(sched_file) and time.monotonic() < deadline:
                time.sleep(0.1)
            self.procs.append(subprocess.Popen(
                [dask, "worker", "--scheduler-file", sched_file, "--nworkers", str(self.workers),
                 "--nthreads", "1", "--no-dashboard"], stdout=self.log, stderr=self.log))
            from distributed import Client

            with Client(scheduler_file=sched_file, timeout="30s") as c:
                c.wait_for_workers(self.workers, timeout=60)
            with open(sched_file) as fh:
                self.address = json.load(fh)["address"]
        except BaseException:
            self.__exit__(None, None, None)
            raise
        return self.address

    def __exit__(self, *exc):
        for p in reversed(self.procs):
            p.terminate()
        for p in reversed(self.procs):
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
        self.log.close()
