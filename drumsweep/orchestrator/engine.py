"""Run a sweep: warm the numba cache, fan the runs out over dask, commit results as they arrive.

Workers run :func:`run_point` (``drumsweep.run`` unchanged, then the checks and
the streak metrics) and return an in-memory :class:`~.store.RunRecord`; only
this parent process writes files (:class:`~.store.Store`). A record depends on
its run alone and lands in a fixed row, so the data do not depend on how many
workers there are or in which order they finish.
"""

from __future__ import annotations

import ast
import collections
import importlib.util
import json
import logging
import os
import queue as queue_module
import random
import signal
import sys
import time
import uuid
import warnings
import zlib
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np
import xarray as xr

from ..output import RUN_ATTR_META, RunOutput
from ..params import Params
from .spec import SpecError, SweepSpec, load_spec
from .store import (
    COMPLEVEL,
    PACKED_FRACTIONS,
    STATUSES,
    RunRecord,
    Store,
    SweepError,
    crash_point,
    pack_fraction,
    packed_attrs,
    param_table,
    runs_text,
)

#: run attributes fixed by the scene: global attributes of the sweep, not per-run variables
SCENE_ATTRS = ("species", "has_bed")
#: the journal is merged into the file at most this often [s] (and at least 20 merge costs apart)
MIN_FLUSH_INTERVAL = 2.0
FLUSH_COST_FACTOR = 20.0
_TASK_TIME_ATTRS = {"units": "s",
                    "long_name": "wall time of the whole task on its worker (run, checks, metrics)"}


# ------------------------------------------------------------- on a worker
def classify(ds: xr.Dataset | RunOutput, defect_tolerance: float) -> tuple[str, str]:
    """Status and message of a finished run (its dataset, or its parts).

    ``"nonfinite"``: a NaN or inf anywhere but the NaN that marks "no bed" in
    bed images; ``"defect"``: the volume created by positivity clipping
    (``volume_defect`` or ``small_defect`` at the end) exceeds
    ``defect_tolerance`` times the bead volume; else ``"ok"``.
    """
    out = ds if isinstance(ds, RunOutput) else RunOutput.from_dataset(ds)
    bad = []
    for name, (dims, values, _) in out.data.items():
        values = np.asarray(values)
        if values.dtype.kind != "f":
            continue
        broken = np.isinf(values).any() if "r" in dims else not np.isfinite(values).all()
        if broken:
            bad.append(name)
    if bad:
        return "nonfinite", f"non-finite values in {', '.join(bad)}"
    defect, small = out.data.get("volume_defect"), out.data.get("small_defect")
    if defect is not None and small is not None and len(defect[1]):
        worst = max(abs(float(defect[1][-1])), abs(float(small[1][-1])))
        volume = float(out.attrs["initial_volume"])
        if worst > defect_tolerance * volume:
            return "defect", (f"positivity defect {worst:.3g} R^2 is {worst / volume:.3g} of "
                              f"the bead volume, above defect_tolerance = {defect_tolerance:g}")
    return "ok", ""


def _scalar(value: Any) -> np.ndarray | None:
    """A run attribute as a 0-d array of fixed dtype (int64, float64), None if not a number."""
    if isinstance(value, (bool, np.bool_, int, np.integer)):
        return np.asarray(value, dtype=np.int64)
    if isinstance(value, (float, np.floating)):
        return np.asarray(value, dtype=np.float64)
    return None


def record_from_run(index: int, ds: xr.Dataset | RunOutput, defect_tolerance: float) -> RunRecord:
    """The per-run variables of one run's output (dataset or parts), its status and its
    streak metrics."""
    from ..analysis import METRIC_ATTRS, bed_metrics

    out = ds if isinstance(ds, RunOutput) else RunOutput.from_dataset(ds)
    variables: dict[str, Any] = {n: (_dims(d), np.asarray(v), dict(a))
                                 for n, (d, v, a) in out.data.items()}
    dim_names = out.dims()
    coord_names = []
    coords = {}
    for name, (d, v, a) in out.coords.items():
        if name in dim_names:
            coords[name] = ((name,), np.asarray(v), dict(a))
        else:
            variables[name] = (_dims(d), np.asarray(v), dict(a))
            coord_names.append(name)
    for key, value in out.attrs.items():
        arr = _scalar(value)
        if key.startswith("param_") or key in SCENE_ATTRS or arr is None:
            continue
        attrs = RUN_ATTR_META.get(key, {"units": "1", "long_name": f"attribute {key} of a run"})
        variables[key] = ((), arr, dict(attrs))
    status, message = classify(out, defect_tolerance)
    if "bed" in out.data:
        try:
            metrics = bed_metrics(np.asarray(out.data["bed"][1]), np.asarray(out.coords["r"][1]),
                                  np.asarray(out.coords["theta"][1]), out.attrs.get("core_radius"))
        except Exception as exc:  # a metric failure is this run's failure, not the sweep's
            status, message = "error", f"streak metrics failed: {type(exc).__name__}: {exc}"
        else:
            for key, value in metrics.items():
                arr = np.asarray(value) if isinstance(value, str) else _scalar(value)
                variables[key] = ((), arr, dict(METRIC_ATTRS[key]))
    for name in PACKED_FRACTIONS:  # after the metrics, which see the run's own values
        if name in variables:
            dims, values, attrs = variables[name]
            variables[name] = (dims, pack_fraction(values), packed_attrs(attrs))
    return RunRecord(index, status, message, variables, coords, tuple(coord_names),
                     {k: int(out.attrs[k]) for k in SCENE_ATTRS if k in out.attrs})


def _dims(dims: Any) -> tuple[str, ...]:
    return (dims,) if isinstance(dims, str) else tuple(dims)


def _one_line(text: str) -> str:
    return " ".join(text.split())


def run_point(index: int, params: Params, run_kwargs: dict[str, Any],
              defect_tolerance: float) -> RunRecord:
    """One run of a sweep, on a worker; never raises for a failing run.

    Warnings the run raises go to its ``message`` (not to the worker's stderr).
    """
    from ..runner import run_output

    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            ds = run_output(params, progress=False, file_attrs=False, **run_kwargs)
        except Exception as exc:  # recorded with its message; the sweep goes on
            rec = RunRecord(index, "error", _one_line(f"{type(exc).__name__}: {exc}"))
        else:
            rec = record_from_run(index, ds, defect_tolerance)
    notes = list(dict.fromkeys(_one_line(f"{w.category.__name__}: {w.message}") for w in caught))
    rec.message = "; ".join(([rec.message] if rec.message else []) + notes)
    rec.variables["task_time"] = ((), np.float64(time.perf_counter() - t0), dict(_TASK_TIME_ATTRS))
    return rec


@dataclass
class BatchResult:
    """What a batch task sends back: its runs' indices and statuses, and the journal entry
    (:func:`~.store.pack_batch`) holding their data, packed on the worker."""

    indices: list[int]
    statuses: list[str]
    blob: bytes
    has_data: bool
    seconds: float


def run_batch(indices: list[int], params: list[Params], run_kwargs: dict[str, Any],
              defect_tolerance: float, sweep_id: str, spec_hash: str, chunk_runs: int = 1,
              n_runs: int | None = None) -> BatchResult:
    """Several runs of a sweep in one dask task, on a worker; never raises for a failing run.

    Each run is isolated as in :func:`run_point` (a run that raises is this
    run's "error", not its batch's); the records are packed into one journal
    entry here, the arrays of every complete HDF5 chunk of ``chunk_runs`` runs
    encoded as the file stores them (``store.pack_batch``), so the parent only
    writes bytes.
    """
    from .store import pack_batch

    t0 = time.perf_counter()
    records = [run_point(i, p, run_kwargs, defect_tolerance) for i, p in zip(indices, params)]
    blob = pack_batch(records, sweep_id, spec_hash, chunk_runs, n_runs)
    return BatchResult([r.index for r in records], [r.status for r in records], blob,
                       any(r.has_data for r in records), time.perf_counter() - t0)


#: the wall time a batch task aims at [s]: long beside dask's per-task cost (a few ms of
#: CPU over scheduler, worker and parent), short enough that a lost worker loses little;
#: the end of a sweep balances by shrinking batches (:class:`Batches`), not by this
BATCH_SECONDS = 5.0
#: tasks per worker thread at least, counted at the size of the last batches: a worker
#: idles for about half a batch at the end of a sweep, so this many keep that tail under
#: 1/40 of the sweep (a 32-run sweep on 2 workers lost 21 % of its time to batches of 4,
#: measured, docs/benchmarks.md)
BATCHES_PER_THREAD = 20
#: a batch holds at most 1/(this x worker threads) of the runs left (guided
#: self-scheduling): batches start large and shrink towards the end of the sweep
GUIDED_SHARE = 2
#: runs in one batch at most
MAX_BATCH = 256


def _whole_chunks(size: int, chunk_runs: int, nearest: bool = False) -> int:
    """``size`` rounded down (or to the ``nearest``) to whole HDF5 chunks of ``chunk_runs``
    runs, at least one, once it is at least half a chunk, so that workers can encode the
    chunks."""
    if chunk_runs > 1 and size >= chunk_runs // 2:
        whole = round(size / chunk_runs) if nearest else size // chunk_runs
        return max(chunk_runs, whole * chunk_runs)
    return size


def choose_batch_size(seconds_per_run: float, n_todo: int, threads: int,
                      chunk_runs: int = 1) -> int:
    """Runs per dask task at the end of a sweep: about :data:`BATCH_SECONDS` of work, but
    at least :data:`BATCHES_PER_THREAD` tasks of this size per worker thread (small sweeps
    run one run per task), between 1 and :data:`MAX_BATCH`; rounded to whole HDF5 chunks
    of ``chunk_runs`` runs where the load balance allows. Earlier batches are larger
    (:class:`Batches`)."""
    by_time = max(1, round(BATCH_SECONDS / max(seconds_per_run, 1e-4)))
    by_balance = max(1, n_todo // (BATCHES_PER_THREAD * max(1, threads)))
    return _whole_chunks(int(max(1, min(by_time, by_balance, MAX_BATCH))), chunk_runs)


class Batches:
    """The runs to do, handed out in batches that never split an HDF5 chunk of
    ``chunk_runs`` runs once a batch holds at least one.

    ``new_file``: the file does not exist yet, so its chunks can still be made as small
    as the smallest batch (:attr:`chunk_runs`). With a fixed ``batch_size`` every batch
    has that size. Without one
    (``batch_size=None``) the size is chosen batch by batch (guided
    self-scheduling): about :data:`BATCH_SECONDS` of work by the run time measured
    so far (:meth:`observe`; ``seconds_per_run``, the estimate, until a batch has
    reported), at most 1/(:data:`GUIDED_SHARE` x ``threads``) of the runs left,
    and never smaller than :func:`choose_batch_size`'s size for the whole sweep,
    which the last batches have. So a sweep of short runs costs few tasks and
    its workers still finish together.
    """

    def __init__(self, todo: list[int], chunk_runs: int = 1, threads: int = 1,
                 seconds_per_run: float = 1.0, batch_size: int | None = None,
                 new_file: bool = False) -> None:
        self.threads = max(1, int(threads))
        self.fixed = batch_size
        self.smallest = batch_size or choose_batch_size(seconds_per_run, len(todo),
                                                        self.threads, max(1, int(chunk_runs)))
        # a new file gets chunks no larger than the smallest batch, so workers encode them
        self.chunk_runs = max(1, min(chunk_runs, self.smallest) if new_file else int(chunk_runs))
        self.seconds_per_run = seconds_per_run
        self._measured = [0.0, 0]  # seconds and runs of the batches that reported
        self.left = len(todo)
        self.largest = 0
        self.count = 0
        groups: dict[int, list[int]] = {}
        for i in todo:
            groups.setdefault(i // self.chunk_runs, []).append(i)
        self._groups = collections.deque(groups[k] for k in sorted(groups))

    def observe(self, runs: int, seconds: float) -> None:
        """A batch of ``runs`` runs took ``seconds`` on its worker."""
        if runs > 0 and seconds > 0:
            self._measured[0] += seconds
            self._measured[1] += runs
            self.seconds_per_run = self._measured[0] / self._measured[1]

    def size(self) -> int:
        """The size of the next batch."""
        if self.fixed:
            return self.fixed
        by_time = round(BATCH_SECONDS / max(self.seconds_per_run, 1e-4))
        share = -(-self.left // (GUIDED_SHARE * self.threads))
        if by_time <= self.smallest or share <= self.smallest:
            return self.smallest
        return max(self.smallest, _whole_chunks(min(by_time, share, MAX_BATCH),
                                                self.chunk_runs, nearest=True))

    def next(self) -> list[int] | None:
        """The next batch, or None when every run is handed out."""
        if not self._groups:
            return None
        size = self.size()
        batch: list[int] = []
        while self._groups and len(batch) < size:
            group = self._groups[0]
            if size < self.chunk_runs:  # runs in order, across chunks
                take = group[:size - len(batch)]
                batch.extend(take)
                del group[:len(take)]
                if group:
                    continue
            else:  # whole chunks
                batch.extend(group)
            self._groups.popleft()
        self.left -= len(batch)
        self.largest = max(self.largest, len(batch))
        self.count += 1
        return batch


def estimated_run_seconds(spec: SweepSpec, todo: list[int], samples: int = 16) -> float:
    """Mean estimated time of a run (``drumsweep.runner.plan_run``) over a few of ``todo``."""
    from ..runner import plan_run

    kwargs = spec.run_kwargs()
    kwargs.pop("defect_tolerance")
    picks = todo[:: max(1, len(todo) // samples)][:samples]
    return float(np.mean([plan_run(spec.params(i), memory_limit=float("inf"), **kwargs).seconds
                          for i in picks]))


# -------------------------------------------------------------- the parent
#: runs a sweep may have without ``max_runs`` raised (``--max-runs``): a grid past it is
#: refused before anything starts (check it with ``--dry-run`` first)
MAX_RUNS = 100_000
#: workers that may die in a row, without a run finishing in between, before the sweep stops
MAX_WORKER_LOSSES = 10
#: seconds a local cluster may go without any worker running a run before the sweep stops
LOCAL_STALL_TIMEOUT = 60.0
#: seconds between checks of the cluster and the output file
POLL_INTERVAL = 1.0
#: seconds the parent waits for a result at least, when none is ready
_WAIT = 0.01


def warm_up(spec: SweepSpec, notify: bool = False) -> tuple[float, float]:
    """Compile (or load from the cache) every kernel the sweep uses, in this process.

    One tiny run per interface model of the sweep, before any worker starts,
    so that workers load compiled code instead of compiling side by side; with
    ``notify`` a line on stderr says when numba compiles. The tiny runs' own
    warnings (a coarse grid may clip) are not the sweep's and are dropped.
    Returns the time taken and the part of it spent compiling [s].
    """
    from ..kernels.config import compile_watch, say_compiling
    from ..runner import run

    t0 = time.perf_counter()
    const, varying = param_table(spec)
    models = sorted(set(varying["model"])) if "model" in varying else [const["model"]]
    with compile_watch(say_compiling if notify else None) as compiling, \
            warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        from ..analysis import bed_metrics
        from .chunks import encode
        from .store import pack_fraction

        encode(np.zeros(3), 1)  # the checksum and shuffle kernels of the batch entries
        bed = np.zeros((4, 8))
        bed[:2] = 1.0  # a core and an annulus: coarse-graining and streak tips compiled
        bed_metrics(bed, (np.arange(4) + 0.5) / 4, (np.arange(8) + 0.5) * np.pi / 4, 0.3)
        pack_fraction(np.zeros((2, 8), np.float32))  # the bed's packing
        for model in models:
            run(Params(model=model, n_x=16, n_theta=64), spec.scene, 4 / 64,
                record_every_rev=1 / 64, snapshot_every_rev=2 / 64, progress=False,
                **spec.scene_options)
    return time.perf_counter() - t0, compiling.seconds


def _check_target(client: Any, scheduler: str | None, workers: int | None,
                  start_cluster: Any = None) -> None:
    if sum(x is not None for x in (client, scheduler, workers, start_cluster)) > 1:
        raise ValueError("give at most one of client, scheduler, workers and start_cluster")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int)
                                or workers < 1):
        raise ValueError(f"workers={workers!r} is invalid: allowed an integer >= 1")


def check_size(spec: SweepSpec, max_runs: int | None) -> None:
    """Refuse a sweep of more than ``max_runs`` runs (None: no limit).

    Raises
    ------
    SpecError
        Naming the number of runs, the axes and how to run it anyway.
    """
    if max_runs is None or spec.n_runs <= max_runs:
        return
    axes = " x ".join(f"{len(g[0].values)} {'+'.join(a.name for a in g)}" for g in spec.groups)
    raise SpecError(f"{spec.source}: {spec.n_runs} runs ({axes}) are more than max_runs = "
                    f"{max_runs}: check the grid, its time and disk with --dry-run, then pass "
                    f"--max-runs {spec.n_runs} (max_runs={spec.n_runs}) to run it")


def _is_main_test(node: ast.expr) -> bool:
    """True for the test ``__name__ == "__main__"`` (either way round)."""
    if not (isinstance(node, ast.Compare) and len(node.ops) == 1
            and isinstance(node.ops[0], ast.Eq)):
        return False
    sides = [node.left, node.comparators[0]]
    return (any(isinstance(s, ast.Name) and s.id == "__name__" for s in sides)
            and any(isinstance(s, ast.Constant) and s.value == "__main__" for s in sides))


def unguarded_main_call() -> str | None:
    """Where the ``__main__`` script calls this sweep outside ``if __name__ == "__main__":``.

    Dask starts local workers with ``spawn``, which runs the main script again
    in every worker (as ``__mp_main__``), so a call at the top level of the
    script would start a sweep inside each worker. Returns ``"script.py, line
    N"`` for such a call, None for a guarded call, a package's ``__main__``
    (``python -m drumsweep``, which spawn does not run again), an interactive
    session or a ``fork`` start method.
    """
    import dask

    main = sys.modules.get("__main__")
    path = getattr(main, "__file__", None)
    spec = getattr(main, "__spec__", None)
    if (not path or (spec is not None and spec.name.endswith("__main__"))
            or dask.config.get("distributed.worker.multiprocessing-method", "spawn") == "fork"):
        return None
    frame = sys._getframe(1)
    while frame is not None and not (frame.f_code.co_name == "<module>"
                                     and frame.f_globals.get("__file__") == path):
        frame = frame.f_back
    if frame is None:
        return None
    try:
        with open(path, encoding="utf-8") as fh:
            tree = ast.parse(fh.read())
    except (OSError, SyntaxError, ValueError):
        return None
    line = frame.f_lineno
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and _is_main_test(node.test) and \
                node.lineno <= line <= (node.end_lineno or node.lineno):
            return None
    return f"{path}, line {line}"


def _scheduler_address(scheduler: str) -> str:
    """The address of ``--scheduler``: as given, or read from a scheduler file."""
    if not os.path.isfile(scheduler):
        return scheduler
    try:
        with open(scheduler, encoding="utf-8") as fh:
            info = json.load(fh)
        address = info["address"]
        if not isinstance(address, str):
            raise TypeError(f"address {address!r} is not a string")
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"scheduler={scheduler!r} is a file but not a dask scheduler file "
                         f"(JSON with an 'address', as `dask scheduler --scheduler-file` writes): "
                         f"{_one_line(f'{type(exc).__name__}: {exc}')}") from None
    return address


@contextmanager
def connect(client: Any = None, scheduler: str | None = None,
            workers: int | None = None) -> Iterator[Any]:
    """A dask client: the one given, one for ``scheduler`` (an address or a
    scheduler file), or a new ``LocalCluster`` of ``workers`` single-threaded
    processes (default: one per core) on 127.0.0.1 only, closed on exit.

    Raises
    ------
    SweepError
        When the cluster does not start or the scheduler does not answer (one line).
    ValueError
        When ``scheduler`` is a file that is not a scheduler file.
    """
    _check_target(client, scheduler, workers)
    if client is not None:
        yield client
        return
    from distributed import Client, LocalCluster

    if scheduler is not None:
        import dask

        address = _scheduler_address(scheduler)
        try:  # the connect timeout of dask's configuration (30 s by default)
            remote = Client(address, timeout=dask.config.get("distributed.comm.timeouts.connect"))
        except Exception as exc:  # refused, timed out, a TLS mismatch, ...
            raise SweepError(f"cannot connect to the dask scheduler {address!r}: "
                             f"{_one_line(f'{type(exc).__name__}: {exc}')}") from None
        try:
            yield remote
        finally:
            remote.close()
        return
    import dask

    n = workers or os.cpu_count() or 1
    # this module's dask_setup runs in every worker, before the configured preloads
    preload = [__name__, *dask.config.get("distributed.worker.preload", [])]
    with lean_dask_config():
        # CRITICAL: at shutdown workers log heartbeat errors to a scheduler that closed first
        try:
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                   host="127.0.0.1", dashboard_address="127.0.0.1:0",
                                   worker_dashboard_address="127.0.0.1:0",
                                   silence_logs=logging.CRITICAL, preload=preload)
        except Exception as exc:  # e.g. a worker killed while it started: "Nanny failed to start"
            raise SweepError("the local dask cluster did not start: "
                             f"{_one_line(f'{type(exc).__name__}: {exc}')}") from None
        try:
            local = Client(cluster)
        except Exception as exc:
            cluster.close()
            raise SweepError(f"cannot connect to the local dask cluster: "
                             f"{_one_line(f'{type(exc).__name__}: {exc}')}") from None
        try:
            yield local
        finally:
            _settle(local, n)
            local.close()
            cluster.close()


#: how long closing the local cluster waits for a worker that its nanny is restarting [s]
SETTLE_SECONDS = 5.0


def _settle(client: Any, n: int) -> None:
    """Wait (at most :data:`SETTLE_SECONDS`) until ``n`` workers are registered: a worker
    torn down while its nanny restarts it (after a crash) can fail in dask's own close
    and print a traceback to the terminal; one that has started closes cleanly."""
    try:  # returns at once when all n are there
        client.wait_for_workers(n, timeout=SETTLE_SECONDS)
    except Exception:  # still restarting, or the cluster is gone: close it as it is
        pass


#: dask settings of drumsweep's local cluster, where distributed's defaults are in force:
#: no statistical profiler in the workers (it samples every 10 ms) and a slower event-loop
#: watchdog and system monitor (every 20 ms and 500 ms by default). An idle 2-worker
#: cluster then burns 0.04 cores instead of 0.14 (measured, docs/benchmarks.md,
#: sweep_throughput): on a 2-core machine 5 % of the machine, taken from the runs
LEAN_DASK = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "5s",
}


def lean_settings() -> dict[str, Any]:
    """The settings of :data:`LEAN_DASK` the user did not make: one their dask
    configuration files or ``DASK_*`` variables hold, or that differs from distributed's
    default (``dask.config.set``), is left out."""
    import dask
    import distributed  # noqa: F401  (its defaults join dask's configuration)

    shipped = dask.config.merge(*dask.config.defaults)
    theirs = dask.config.collect()  # files and environment only
    missing = object()
    return {key: value for key, value in LEAN_DASK.items()
            if dask.config.get(key, missing, config=theirs) is missing
            and dask.config.get(key, None) == dask.config.get(key, None, config=shipped)}


def dask_variable(key: str) -> str:
    """The environment variable that sets the dask configuration ``key``
    (``distributed.admin.tick.interval`` -> ``DASK_DISTRIBUTED__ADMIN__TICK__INTERVAL``)."""
    return "DASK_" + key.upper().replace(".", "__").replace("-", "_")


@contextmanager
def lean_dask_config() -> Iterator[None]:
    """:func:`lean_settings` in force for the duration of the block."""
    import dask

    with dask.config.set(lean_settings()):
        yield


def dask_setup(worker: Any) -> None:
    """Worker preload of the local cluster: Ctrl-C in the terminal stops the parent only.

    The terminal sends SIGINT to every process of the sweep; the workers ignore
    it, and the parent commits what finished and closes the cluster. The worker's
    own dask logs are silenced here too: ``silence_logs`` reaches only the nanny's
    logger in the worker process, so a worker its nanny restarted after a crash
    logged its start and stop to the terminal.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    logging.getLogger("distributed").setLevel(logging.CRITICAL)


def dashboard_link(client: Any) -> str | None:
    """The dask dashboard's address, or None when the scheduler serves none.

    Without bokeh on the scheduler, dask serves only machine endpoints there.
    """
    if "dashboard" not in client.scheduler_info().get("services", {}):
        return None
    try:
        has_bokeh = client.run_on_scheduler(importlib.util.find_spec, "bokeh") is not None
    except Exception:  # an old or restricted scheduler: do not guess
        return None
    return client.dashboard_link if has_bokeh else None


def _show(progress: bool | None) -> bool:
    return sys.stderr.isatty() if progress is None else bool(progress)


def _echo(show: bool, text: str) -> None:
    if show:
        print(text, file=sys.stderr, flush=True)


def summarize(status: Any, message: Any) -> str:
    """One line on the outcome of a sweep's runs, naming the runs that warned or failed.

    ``status`` and ``message`` are per-run sequences (the file's variables),
    e.g. ``"46 ok (2 with warnings: runs 3, 17), 1 error (run 8), 1 lost (run 9)"``
    or ``"48 ok, none failed"``. A warning is an ``ok`` run with a message.
    """
    status = [str(s) for s in np.asarray(status).ravel()]
    message = [str(m) for m in np.asarray(message).ravel()]
    runs = {s: [i for i, x in enumerate(status) if x == s] for s in STATUSES}
    warned = [i for i in runs["ok"] if message[i]]
    text = f"{len(runs['ok'])} ok"
    if warned:
        text += f" ({len(warned)} with warnings: {runs_text(warned)})"
    others = [f"{len(ix)} {s} ({runs_text(ix)})" for s, ix in runs.items() if s != "ok" and ix]
    return text + ", " + (", ".join(others) if others else "none failed")


def sweep(spec_or_path: Any = None, out: str | os.PathLike = "drumsweep-regime.nc",
          client: Any = None, *, workers: int | None = None, scheduler: str | None = None,
          overwrite: bool = False, progress: bool | None = None,
          flush_interval: float | None = None,
          callback: Callable[[int, str], None] | None = None,
          max_runs: int | None = MAX_RUNS, max_worker_losses: int | None = MAX_WORKER_LOSSES,
          stall_timeout: float | None = None, batch_size: int | None = None,
          start_cluster: Callable[[], Any] | None = None) -> xr.Dataset:
    """Run every point of a sweep and store them in one netCDF file; resumes.

    Parameters
    ----------
    spec_or_path : a TOML file, a dict of the same structure, a ``SweepSpec``, or
        None for the embedded default regime sweep (``docs/sweeps.md``).
    out : the netCDF file. If it exists (or its journal ``OUT.journal/``) and
        was written for the same spec, finished runs are kept and only the
        others run; for another spec it is refused unless ``overwrite``. A
        symbolic link is followed (the lock is on the file it names).
    client : a ``distributed.Client`` to use (it is not closed).
    workers : worker processes of the local cluster (default: one per core).
    scheduler : address (``tcp://host:port``, ``tls://host:port``) or scheduler
        file of an existing dask cluster, used instead of a local one.
    overwrite : discard an existing output and its journal (their finished runs).
    progress : progress bar and messages on stderr (None: when it is a terminal).
    flush_interval : seconds between merges of the journal into ``out``; None
        adapts it (at least 2 s and 20 times the cost of the last merge).
    callback : called in this process as ``callback(run_index, status)`` after
        each run is committed.
    max_runs : refuse a sweep of more runs (None: no limit; :data:`MAX_RUNS`).
    max_worker_losses : stop when this many workers died in a row without a
        run finishing in between (None: never).
    stall_timeout : stop when no worker ran a run of the sweep for this many
        seconds; None: :data:`LOCAL_STALL_TIMEOUT` on a local cluster, no limit
        on a given client or scheduler (whose workers may still be queued).
    batch_size : runs per dask task; None chooses it batch by batch (:class:`Batches`):
        about 5 s of work by the run time measured so far, at most 1/(2 x worker
        threads) of the runs left, shrinking at the end to :func:`choose_batch_size`'s
        size (at least :data:`BATCHES_PER_THREAD` tasks of it per worker thread). Each
        run of a batch still fails alone.
    start_cluster : instead of ``client``, a function of no arguments that returns a
        context manager giving a ``distributed.Client`` (closed on exit); it is
        called only when runs remain, after the output is opened and checked, so
        a batch cluster submits no job for a sweep that is refused or done.

    Returns
    -------
    The output opened with ``xarray.open_dataset`` (lazy; close it when done).

    Raises
    ------
    SweepError
        The sweep stopped (the cluster did not start, workers kept dying, the
        output changed under it, or the script lacks its ``__main__`` guard);
        the one-line message says why and how many runs are done.
    SweepInterrupted
        On Ctrl-C (a ``KeyboardInterrupt``), after committing what finished.
    OutputError, SpecError
        When the output or the spec is refused before anything runs.

    Notes
    -----
    A script that calls this with a local cluster needs the
    ``if __name__ == "__main__":`` guard (dask starts workers by spawning,
    which runs the script again); without it this raises at once.
    Runs are submitted a few at a time (about two per worker thread in
    flight), so a grid of any size costs the parent memory for those only.
    """
    spec = load_spec(spec_or_path)
    _check_target(client, scheduler, workers, start_cluster)
    check_size(spec, max_runs)
    if batch_size is not None and (isinstance(batch_size, bool) or not isinstance(batch_size, int)
                                   or not 1 <= batch_size <= MAX_BATCH):
        raise ValueError(f"batch_size={batch_size!r} is invalid: allowed an integer from 1 to "
                         f"{MAX_BATCH}, or None to choose it from the run time")
    local = client is None and scheduler is None and start_cluster is None
    where = unguarded_main_call() if local else None
    if where:
        raise SweepError(f"drumsweep.sweep is called at the top level of {where}, outside "
                         "`if __name__ == \"__main__\":`; dask starts its local workers by "
                         "running the script again, so put the call under that guard")
    if local and stall_timeout is None:
        stall_timeout = LOCAL_STALL_TIMEOUT
    if scheduler is not None:
        scheduler = _scheduler_address(scheduler)
    out = os.fspath(out)
    show = _show(progress)
    t_start = time.perf_counter()
    store = Store.open(out, spec, overwrite=overwrite)
    try:
        todo = store.todo()
        n_done = spec.n_runs - len(todo)
        if store.grown:
            _echo(show, f"{out}: the stored sweep of {store.grown[0]} runs grows to "
                        f"{store.grown[1]}: {n_done} finished runs kept")
        if not todo:
            _echo(show, f"{out}: all {spec.n_runs} runs already done")
        else:
            if n_done:
                _echo(show, f"resuming {out}: {n_done} of {spec.n_runs} runs already done, "
                            f"{len(todo)} to run")
            t_warm, t_compile = warm_up(spec, notify=show)
            t0 = time.perf_counter()
            with (start_cluster() if start_cluster is not None
                  else connect(client, scheduler, workers)) as cl:
                t_cluster = time.perf_counter() - t0
                link = dashboard_link(cl)
                if link:
                    _echo(show, f"dask dashboard: {link}")
                watch = _Watch(cl, max_worker_losses, stall_timeout)
                n_workers = len(watch.workers)
                seconds = estimated_run_seconds(spec, todo) if batch_size is None else 1.0
                queue = Batches(todo, store.chunk_runs, watch.threads, seconds, batch_size,
                                new_file=not store.has_file())
                store.chunk_runs = queue.chunk_runs
                try:
                    _fan_out(cl, spec, store, show, flush_interval, callback, watch, queue)
                except BaseException:  # commit and unlock before the cluster closes (slow)
                    _commit(store)
                    store.release()
                    raise
            wall = time.perf_counter() - t_start
            store.flush(final=True, attrs={
                "session_runs": len(todo), "session_workers": n_workers,
                "session_batch_size": queue.largest, "session_batches": queue.count,
                "session_wall_time": wall, "session_warmup_time": t_warm,
                "session_compile_time": t_compile,
                "session_cluster_time": t_cluster, "session_commit_time": store.commit_time,
            })
            compiled = f" (compiling the kernels {t_compile:.0f} s)" if t_compile else ""
            _echo(show, f"{out}: {len(todo)} runs ran in {wall:.1f} s on {n_workers} workers"
                        f"{compiled}")
    except KeyboardInterrupt:
        _commit(store)
        raise SweepInterrupted(f"interrupted: {_where_runs_are(store, out)}") from None
    except SweepError as exc:
        _commit(store)
        raise type(exc)(f"{exc}; {_where_runs_are(store, out)}") from None
    except BaseException:
        _commit(store)
        raise
    finally:
        store.release()
    return xr.open_dataset(out)


class SweepInterrupted(KeyboardInterrupt):
    """Ctrl-C stopped the sweep; what had finished is committed (the message says where)."""


def _commit(store: Store) -> None:
    """Merge what finished; the journal keeps it if this fails too."""
    try:
        store.flush(final=True)
    except Exception:
        pass


def _where_runs_are(store: Store, out: str) -> str:
    done = len(store.done)
    if not done:
        return "no run had finished; run the same command to start again"
    return (f"{done} of {store.spec.n_runs} runs are done (in {out} and its journal); "
            "run the same command to resume")


class _Watch:
    """The cluster as the parent sees it, polled every :data:`POLL_INTERVAL` seconds.

    Counts the workers that left (died) since the last finished run and the
    time since any worker last had a run of the sweep, and raises
    :class:`SweepError` past ``max_losses`` or ``stall_timeout``.
    """

    def __init__(self, client: Any, max_losses: int | None, stall_timeout: float | None) -> None:
        self.client = client
        self.max_losses = max_losses
        self.stall_timeout = stall_timeout
        threads = client.nthreads()
        self.workers: set[str] = set(threads)
        self.threads = sum(threads.values())
        self.losses = 0
        self.last_busy = time.monotonic()
        self.next_poll = 0.0

    def capacity(self) -> int:
        """How many batches to keep submitted: enough that no worker waits for the parent."""
        return max(4, 2 * self.threads + 2)

    def finished(self) -> None:
        """A run finished: the cluster works."""
        self.losses = 0
        self.last_busy = time.monotonic()

    def due(self) -> bool:
        return time.monotonic() >= self.next_poll

    def poll(self, prefix: str) -> None:
        """Look at the cluster; raise :class:`SweepError` when the sweep cannot go on."""
        now = time.monotonic()
        self.next_poll = now + POLL_INTERVAL
        processing = self.client.processing()
        threads = self.client.nthreads()
        self.losses += len(self.workers - set(processing))
        self.workers = set(processing)
        self.threads = sum(threads.values())
        if any(str(k).startswith(prefix) for keys in processing.values() for k in keys):
            self.last_busy = now
        self._check(now)

    def killed(self) -> None:
        """dask gave up a task because the workers that ran it died (``KilledWorker``): at
        least one more loss, even if the dead workers' nannies restarted them between
        two polls (a small sweep's batches can all go that way before a poll sees them)."""
        self.losses += 1
        self._check(time.monotonic())

    def _check(self, now: float) -> None:
        if self.max_losses is not None and self.losses >= self.max_losses:
            raise SweepError(f"stopped: {self.losses} dask workers died without a run finishing "
                             f"in between (max_worker_losses = {self.max_losses})")
        if self.stall_timeout is not None and now - self.last_busy > self.stall_timeout:
            raise SweepError(f"stopped: no dask worker ran a run of the sweep for "
                             f"{self.stall_timeout:g} s ({len(self.workers)} workers connected)")


def _fan_out(client: Any, spec: SweepSpec, store: Store, show: bool,
             flush_interval: float | None, callback: Callable[[int, str], None] | None,
             watch: _Watch, queue: Batches) -> None:
    """Stream the runs to the cluster in the batches ``queue`` hands out and commit each
    batch as it arrives (its time on the worker sizes the batches that follow).

    At most ``watch.capacity()`` batches are submitted at a time; every
    :data:`POLL_INTERVAL` the cluster (worker losses, stall) and the output
    file (replaced or deleted by another process) are checked.
    """
    from distributed import as_completed

    prefix = f"drumsweep-run-{uuid.uuid4().hex[:8]}-"
    kwargs = spec.run_kwargs()
    in_flight: dict[Any, list[int]] = {}
    stream = as_completed()
    bar = None
    if show and sys.stderr.isatty():  # messages go to a log, a bar does not
        from tqdm.auto import tqdm

        bar = tqdm(total=spec.n_runs, initial=spec.n_runs - queue.left, unit="run",
                   desc=spec.name, file=sys.stderr, dynamic_ncols=True)
    failed = sum(s != "ok" for s in store.done.values())
    next_flush = 0.0  # merge as soon as the first run with data arrives: the file exists early
    try:
        while True:
            while len(in_flight) < watch.capacity():
                batch = queue.next()
                if batch is None:
                    break
                fut = client.submit(run_batch, batch, [spec.params(i) for i in batch], kwargs,
                                    spec.defect_tolerance, store.sweep_id, spec.hash,
                                    store.chunk_runs, spec.n_runs,
                                    key=f"{prefix}{batch[0]:06d}-{len(batch)}")
                in_flight[fut] = batch
                stream.add(fut)
            if not in_flight:
                break
            if watch.due():
                watch.poll(prefix)
                store.check_output()
            done = stream.next_batch(block=False)
            if not done:  # wait for a result, at most until the next look at the cluster
                try:
                    done = [stream.queue.get(timeout=max(_WAIT, watch.next_poll - time.monotonic()))]
                except queue_module.Empty:
                    continue
                done += stream.next_batch(block=False)
            for fut in done:
                batch = in_flight.pop(fut)
                try:
                    res = fut.result()
                except Exception as exc:  # the task, not a run, failed (workers died, cancelled)
                    why = _one_line(f"{type(exc).__name__}: {exc}")
                    for i in batch:
                        store.add(RunRecord(i, "lost", why))
                    statuses = ["lost"] * len(batch)
                    if type(exc).__name__ == "KilledWorker":
                        watch.killed()  # raises past max_losses
                else:
                    crash_point("run_finished")
                    store.add_batch(res.indices, res.statuses, res.blob, res.has_data)
                    statuses = res.statuses
                    queue.observe(len(batch), res.seconds)
                    watch.finished()
                fut.release()
                failed += sum(st != "ok" for st in statuses)
                if time.perf_counter() >= next_flush:
                    t0 = time.perf_counter()
                    if store.flush():
                        cost = time.perf_counter() - t0
                        wait = (max(MIN_FLUSH_INTERVAL, FLUSH_COST_FACTOR * cost)
                                if flush_interval is None else flush_interval)
                        next_flush = time.perf_counter() + wait
                if callback is not None:
                    for i, st in zip(batch, statuses):
                        callback(i, st)
                if bar is not None:
                    bar.set_postfix(failed=failed, refresh=False)
                    bar.update(len(batch))
    finally:
        if bar is not None:
            bar.close()
        if in_flight:
            try:
                client.cancel(list(in_flight))
            except Exception:  # the cluster is going away anyway
                pass


# ----------------------------------------------------------------- dry run
def _stored_bytes(rec: RunRecord) -> tuple[int, int]:
    """(compressed, raw) bytes of a record as the file stores it (shuffle + zlib)."""
    packed = raw = 0
    for _, values, _ in rec.variables.values():
        values = np.ascontiguousarray(values)
        if values.dtype.kind == "U":
            n = len(str(values))
            packed, raw = packed + n, raw + n
        elif values.ndim == 0:
            packed, raw = packed + values.itemsize, raw + values.itemsize
        else:
            shuffled = values.reshape(-1).view(np.uint8).reshape(-1, values.itemsize).T
            packed += len(zlib.compress(shuffled.tobytes(), COMPLEVEL))
            raw += values.nbytes
    return packed, raw


def estimate(spec_or_path: Any = None, workers: int | None = None,
             samples: int = 8) -> dict[str, Any]:
    """Number of runs, time and disk of a sweep, from a few sample runs in this process.

    Returns
    -------
    dict with ``n_runs``, ``sample_runs`` (indices), ``seconds_per_run``,
    ``workers``, ``seconds`` (on that many workers, without start-up),
    ``bytes`` (the file, compressed), ``bytes_raw`` and ``sample_failures``
    (``{index: message}``).
    """
    spec = load_spec(spec_or_path)
    workers = workers or os.cpu_count() or 1
    warm_up(spec)  # compilation is not run time: it is measured after this
    # a fixed random sample: evenly spaced indices would share the values of all but the
    # slowest axis
    picks = sorted(random.Random(0).sample(range(spec.n_runs), min(samples, spec.n_runs)))
    kwargs = spec.run_kwargs()
    recs = [run_point(i, spec.params(i), kwargs, spec.defect_tolerance) for i in picks]
    per_run = float(np.mean([float(r.variables["task_time"][1]) for r in recs]))
    sizes = [_stored_bytes(r) for r in recs if r.has_data] or [(0, 0)]
    return {
        "n_runs": spec.n_runs,
        "sample_runs": picks,
        "seconds_per_run": per_run,
        "workers": workers,
        "seconds": spec.n_runs * per_run / workers,
        "bytes": int(spec.n_runs * np.mean([s[0] for s in sizes])),
        "bytes_raw": int(spec.n_runs * np.mean([s[1] for s in sizes])),
        "sample_failures": {r.index: f"{r.status}: {r.message}" for r in recs if r.status != "ok"},
    }

