"""Run a sweep: warm the numba cache, fan the runs out over dask, commit each finished batch.

Workers run :func:`~.worker.run_batch` and send back the runs' values; this
process writes every file (:class:`~.storage.SweepStore`): a part per finished
batch, and the output from those at the end. A run depends on its parameters
alone and lands in a fixed row, so the file does not depend on how many
workers there are or in which order they finish.
"""

from __future__ import annotations

import os
import queue as queue_module
import tempfile
import time
import uuid
import warnings
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import ExitStack, contextmanager
from functools import partial
from typing import Any

import numpy as np
import xarray as xr

from ..analysis import bed_metrics
from ..kernels.config import compile_watch, say_compiling
from ..kernels.warm import compile_split
from ..output import VARIABLES
from ..params import Params
from ..progress import echo, messages_on, progress_bar
from ..runner import run
from .cluster import (
    MAX_WORKER_LOSSES,
    QUEUE_TIMEOUT,
    check_target,
    connect,
    dashboard_link,
    require_main_guard,
    scheduler_address,
    silence_limit,
)
from .errors import OutputError, SweepError, SweepInterrupted, check_count, one_line, runs_text
from .schedule import MAX_BATCH, Batches
from .schema import layout_of, output_bytes, stack
from .spec import DRY_RUN_CHECKS, MAX_RUNS, SweepSpec, checked_runs, load_spec, param_table
from .storage import STATUSES, SweepStore, crash_point
from .worker import BatchResult, run_batch, run_point

#: seconds a local cluster may go without a finished batch, while batches are out, before
#: the sweep stops (at least 10 times the measured time of the largest batch out)
LOCAL_STALL_TIMEOUT = 60.0
#: seconds between checks of the cluster and the output file
POLL_INTERVAL = 1.0
#: seconds to wait for the data of a finished batch before looking at the cluster again
GATHER_TIMEOUT = 10.0
_WAIT = 0.01


def summarize(status: Any, message: Any) -> str:
    """One line on the outcome of a sweep's runs (``status`` and ``message`` per run), e.g.
    ``"46 ok (2 with warnings: runs 3, 17), 1 error (run 8), 1 lost (run 9)"``; a warning
    is an ``ok`` run with a message."""
    status = [str(s) for s in np.asarray(status).ravel()]
    message = [str(m) for m in np.asarray(message).ravel()]
    runs = {s: [i for i, x in enumerate(status) if x == s] for s in STATUSES}
    warned = [i for i in runs["ok"] if message[i]]
    text = f"{len(runs['ok'])} ok"
    if warned:
        text += f" ({len(warned)} with warnings: {runs_text(warned)})"
    others = [f"{len(ix)} {s} ({runs_text(ix)})" for s, ix in runs.items() if s != "ok" and ix]
    return text + ", " + (", ".join(others) if others else "none failed")


def estimated_run_seconds(spec: SweepSpec, todo: list[int], samples: int = 16) -> float:
    """Mean estimated time of a run (``SweepSpec.plan``) over a few of ``todo``."""
    picks = todo[:: max(1, len(todo) // samples)][:samples]
    return float(np.mean([spec.plan(i).seconds for i in picks]))


def warm_up(spec: SweepSpec, notify: bool = False) -> tuple[float, float]:
    """Compile (or load from the cache) every kernel the sweep uses, in this process.

    One tiny run per interface model of the sweep, before any worker starts,
    so that workers load compiled code instead of compiling side by side; with
    ``notify`` a line on stderr says when numba compiles. The tiny runs' own
    warnings (a coarse grid may clip) are not the sweep's and are dropped.
    Returns the time taken and the part of it spent compiling [s].
    """
    t0 = time.perf_counter()
    const, varying = param_table(spec)
    models = sorted(set(varying["model"])) if "model" in varying else [const["model"]]
    with compile_watch(say_compiling if notify else None) as compiling, \
            warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        bed = np.zeros((4, 8))
        bed[:2] = 1.0  # a core and an annulus: coarse-graining and streak tips compiled
        metrics = partial(bed_metrics, bed, (np.arange(4) + 0.5) / 4,
                          (np.arange(8) + 0.5) * np.pi / 4, 0.3)
        compile_split(metrics, compiling)  # an empty cache: two processes compile
        metrics()
        for model in models:
            run(Params(model=model, n_x=16, n_theta=64), spec.scene, 4 / 64,
                record_every_rev=1 / 64, snapshot_every_rev=2 / 64, progress=False,
                **spec.scene_options)
    return time.perf_counter() - t0, compiling.seconds


class _Watch:
    """The cluster as the parent sees it, polled every :data:`POLL_INTERVAL` seconds: raises
    :class:`SweepError` when ``max_losses`` workers died since the last finished batch, or
    no batch finished for the stall timeout (at least 10 times the largest batch out)."""

    def __init__(self, client: Any, max_losses: int | None, stall_timeout: float | None,
                 queue_timeout: float | None = None) -> None:
        self.client = client
        self.max_losses = max_losses
        self.stall_timeout = stall_timeout
        self.queue_timeout = queue_timeout
        self.started = time.monotonic()
        threads = client.nthreads()
        self.workers: set[str] = set(threads)
        self.threads = sum(threads.values())
        self.losses = 0
        self.last_result = time.monotonic()
        self.next_poll = 0.0

    def capacity(self) -> int:
        """How many batches to keep submitted: enough that no worker waits for the parent."""
        return max(4, 2 * self.threads + 2)

    def finished(self) -> None:
        self.losses = 0
        self.last_result = time.monotonic()

    def due(self) -> bool:
        return time.monotonic() >= self.next_poll

    def poll(self, expected: float) -> None:
        """Look at the cluster; raise :class:`SweepError` when the sweep cannot go on.
        ``expected``: the measured time of the largest batch out [s]."""
        now = time.monotonic()
        self.next_poll = now + POLL_INTERVAL
        threads = self.client.nthreads()
        self.losses += len(self.workers - set(threads))
        self.workers = set(threads)
        self.threads = sum(threads.values())
        if self.threads:
            self.queue_timeout = None  # a worker came: the jobs left the queue
        elif self.queue_timeout is not None and now - self.started > self.queue_timeout:
            raise SweepError(f"stopped: no worker connected within {self.queue_timeout:g} s "
                             "(the jobs may still wait in the batch system's queue; "
                             "--queue-timeout sets how long to wait)")
        self._check(now, expected)

    def killed(self) -> None:
        """dask gave up a task because the workers that ran it died (``KilledWorker``)."""
        self.losses += 1
        self._check(time.monotonic(), 0.0)

    def _check(self, now: float, expected: float) -> None:
        if self.max_losses is not None and self.losses >= self.max_losses:
            raise SweepError(f"stopped: {self.losses} dask workers died without a run finishing "
                             f"in between (max_worker_losses = {self.max_losses})")
        if self.stall_timeout is None:
            return
        limit = max(self.stall_timeout, 10.0 * expected)
        if now - self.last_result > limit:
            raise SweepError(f"stopped: no dask worker ran a run of the sweep for {limit:g} s "
                             f"({len(self.workers)} workers connected)")


def sweep(spec_or_path: Any = None, out: str | os.PathLike = "drumsweep-regime.nc",
          client: Any = None, *, workers: int | None = None, scheduler: str | None = None,
          overwrite: bool = False, progress: bool | None = None,
          callback: Callable[[int, str], None] | None = None,
          max_runs: int | None = MAX_RUNS, max_worker_losses: int | None = MAX_WORKER_LOSSES,
          stall_timeout: float | None = None, batch_size: int | None = None,
          start_cluster: Callable[[], Any] | None = None, secure: bool = True,
          queue_timeout: float | None = QUEUE_TIMEOUT) -> xr.Dataset:
    """Run every point of a sweep and store them in one netCDF file; resumes.

    Parameters
    ----------
    spec_or_path : a TOML file, a dict of the same structure, a ``SweepSpec``, or
        None for the embedded default regime sweep (``docs/sweeps.md``).
    out : the netCDF file. If it exists (or its parts folder ``OUT.nc.parts/``) and
        was written for the same spec, finished runs are kept and only the
        others run; for another spec it is refused unless ``overwrite`` (or grown,
        when the spec extends the stored one). A symbolic link is followed.
    client : a ``distributed.Client`` to use (it is not closed).
    workers : worker processes of the local cluster (default: one per core).
    scheduler : address (``tcp://host:port``, ``tls://host:port``) or scheduler
        file of an existing dask cluster, used instead of a local one.
    overwrite : discard an existing output and its parts (their finished runs).
    progress : progress and messages on stderr (None: when it is a terminal or a
        notebook): a bar on a terminal or in a notebook, a line at least every 10 %
        of the runs or 30 s in a log.
    callback : called in this process as ``callback(run_index, status)`` after
        each run is committed.
    max_runs : refuse a sweep of more runs (None: no limit; :data:`~.spec.MAX_RUNS`).
    max_worker_losses : stop when this many workers died in a row without a
        run finishing in between (None: never).
    stall_timeout : stop when no batch finished for this many seconds while
        batches were out (at least 10 times the measured time of the largest one);
        None: :data:`LOCAL_STALL_TIMEOUT` on a local cluster, no limit on a given
        client or scheduler (whose workers may still be queued).
    batch_size : runs per dask task; None chooses it batch by batch
        (``drumsweep.orchestrator.schedule``). Each run of a batch still fails alone.
    start_cluster : instead of ``client``, a function of no arguments that returns a
        context manager giving a ``distributed.Client`` (closed on exit); it is
        called only when runs remain, after the output is opened and checked, so
        a batch cluster submits no job for a sweep that is refused or done.
    queue_timeout : with ``start_cluster``, stop when no worker connected for this many
        seconds (jobs that never leave the batch system's queue); None: wait for ever.
    secure : the local cluster talks TLS with credentials that only this process holds,
        so that no other user of the machine can connect to it (False: plain TCP, for
        a machine of trusted users; ``--insecure``).

    Returns
    -------
    The output opened with ``xarray.open_dataset`` (lazy; close it when done).

    Raises
    ------
    SweepError
        The sweep stopped (the cluster did not start, workers kept dying or
        stopped answering, the output changed under it, or the script lacks its
        ``__main__`` guard); the one-line message says why and how many runs are
        done.
    SweepInterrupted
        On Ctrl-C (a ``KeyboardInterrupt``), after committing what finished.
    OutputError, SpecError
        When the output or the spec is refused before anything runs.
    """
    spec = load_spec(spec_or_path, max_runs=max_runs)
    check_target(client, scheduler, workers, start_cluster)
    check_count("batch_size", batch_size, none_ok=True, most=MAX_BATCH)
    local = client is None and scheduler is None and start_cluster is None
    if local:
        require_main_guard("drumsweep.sweep")
    if local and stall_timeout is None:
        stall_timeout = LOCAL_STALL_TIMEOUT
    if scheduler is not None:
        scheduler = scheduler_address(scheduler)
    out = os.fspath(out)
    if os.path.isfile(spec.source) and os.path.exists(out) and os.path.samefile(spec.source, out):
        raise OutputError(f"output {out!r} is the sweep's specification {spec.source!r}: "
                          "choose another output file (-o)")
    show = messages_on(progress)
    t_start = time.perf_counter()
    store = SweepStore.open(out, spec, overwrite=overwrite)
    try:
        todo = store.todo()
        n_done = spec.n_runs - len(todo)
        if store.grown:
            echo(show, f"{out}: the stored sweep of {store.grown[0]} runs grows to "
                        f"{store.grown[1]}: {n_done} finished runs kept")
        if not todo:
            echo(show, f"{out}: all {spec.n_runs} runs already done")
            store.consolidate()
        else:
            if n_done:
                echo(show, f"resuming {out}: {n_done} of {spec.n_runs} runs already done, "
                            f"{len(todo)} to run")
            cluster = (start_cluster() if start_cluster is not None
                       else connect(client, scheduler, workers, secure=secure,
                                    worker_ttl=silence_limit(stall_timeout) if local else None))
            with _beside(cluster, partial(warm_up, spec, notify=show)) as (
                    cl, (t_warm, t_compile), t_cluster):
                link = dashboard_link(cl)
                if link:
                    echo(show, f"dask dashboard: {link}")
                watch = _Watch(cl, max_worker_losses, stall_timeout,
                               queue_timeout if start_cluster is not None else None)
                n_workers = len(watch.workers)
                seconds = estimated_run_seconds(spec, todo) if batch_size is None else 1.0
                queue = Batches(todo, watch.threads, seconds, batch_size)
                _fan_out(cl, spec, store, progress, callback, watch, queue)
            wall = time.perf_counter() - t_start
            store.consolidate(attrs={
                "session_runs": len(todo), "session_workers": n_workers,
                "session_batch_size": queue.largest, "session_batches": queue.count,
                "session_wall_time": wall, "session_warmup_time": t_warm,
                "session_compile_time": t_compile, "session_cluster_time": t_cluster,
                "session_commit_time": store.commit_time,
            })
            compiled = f" (compiling the kernels {t_compile:.0f} s)" if t_compile else ""
            echo(show, f"{out}: {len(todo)} runs ran in {wall:.1f} s on {n_workers} workers"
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


@contextmanager
def _beside(cluster: Any, work: Callable[[], Any]) -> Iterator[tuple[Any, Any, float]]:
    """Enter the context manager ``cluster`` in a thread while ``work()`` runs here (the
    workers start while the kernels compile); yield its value, ``work``'s result and the
    seconds the cluster took to start. It is left however this ends."""
    def start() -> tuple[Any, float]:
        t0 = time.perf_counter()
        return cluster.__enter__(), time.perf_counter() - t0

    with ExitStack() as stack, ThreadPoolExecutor(1) as pool:
        starting = pool.submit(start)
        try:
            result = work()
        finally:  # a cluster that started is left even when the work failed
            if starting.exception() is None:
                stack.push(cluster)
        value, seconds = starting.result()
        yield value, result, seconds


def _commit(store: SweepStore) -> None:
    """Consolidate what finished; the parts keep it if this fails too."""
    try:
        store.consolidate()
    except Exception:  # noqa: S110 (the parts hold every finished run: nothing is lost)
        pass


def _where_runs_are(store: SweepStore, out: str) -> str:
    done = len(store.done)
    if not done:
        return "no run had finished; run the same command to start again"
    return (f"{done} of {store.spec.n_runs} runs are done (in {out}); "
            "run the same command to resume")


def _fan_out(client: Any, spec: SweepSpec, store: SweepStore, progress: bool | None,
             callback: Callable[[int, str], None] | None, watch: _Watch,
             queue: Batches) -> None:
    """Stream the runs to the cluster in the batches ``queue`` hands out, at most
    ``watch.capacity()`` at a time, and commit each batch as it arrives; every
    :data:`POLL_INTERVAL` look at the cluster and the output file."""
    from distributed import as_completed

    prefix = f"drumsweep-run-{uuid.uuid4().hex[:8]}-"
    kwargs = spec.run_kwargs()
    names, sizes = store.layout.variables, store.layout.sizes
    in_flight: dict[Any, list[int]] = {}
    stream = as_completed()
    bar = progress_bar(spec.n_runs, spec.name, "runs", progress, spec.n_runs - queue.left)
    failed = sum(s != "ok" for s in store.done.values())
    try:
        while True:
            while len(in_flight) < watch.capacity():
                batch = queue.next()
                if batch is None:
                    break
                fut = client.submit(run_batch, batch, [spec.params(i) for i in batch], kwargs,
                                    names, sizes, key=f"{prefix}{batch[0]:06d}-{len(batch)}")
                in_flight[fut] = batch
                stream.add(fut)
            if not in_flight:
                break
            if watch.due():
                watch.poll(max(len(b) for b in in_flight.values()) * queue.measured)
                store.check_output()
            done = stream.next_batch(block=False)
            if not done:  # wait for a result, at most until the next look at the cluster
                try:
                    done = [stream.queue.get(timeout=max(_WAIT, watch.next_poll - time.monotonic()))]
                except queue_module.Empty:
                    continue
                done += stream.next_batch(block=False)
            for fut in done:
                try:  # a result lost with its worker is computed again: never wait for it here
                    res: BatchResult = fut.result(timeout=GATHER_TIMEOUT)
                except TimeoutError:
                    stream.add(fut)
                    continue
                except Exception as exc:  # the task, not a run, failed (workers died, cancelled)
                    res = exc
                batch = in_flight.pop(fut)
                if isinstance(res, Exception):
                    exc = res
                    _mark_lost(store, batch, one_line(f"{type(exc).__name__}: {exc}"))
                    statuses = ["lost"] * len(batch)
                    if type(exc).__name__ == "KilledWorker":
                        watch.killed()  # raises past max_losses
                else:
                    crash_point("run_finished")
                    store.add(res.runs, res.values)
                    statuses = res.statuses
                    queue.observe(len(batch), res.seconds)
                    watch.finished()
                fut.release()
                failed += sum(st != "ok" for st in statuses)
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
            except Exception:  # noqa: S110 (the cluster is going away anyway)
                pass


def _mark_lost(store: SweepStore, runs: list[int], why: str) -> None:
    """Record ``runs`` as lost (they run again on resume)."""
    rows = [{"status": "lost", "message": why}] * len(runs)
    store.add(sorted(runs), stack(store.layout.variables, store.layout.sizes, rows))


# ----------------------------------------------------------------- dry run
def estimate(spec_or_path: Any = None, workers: int | None = None,
             samples: int = 8) -> dict[str, Any]:
    """Number of runs, time and disk of a sweep, from a few sample runs in this process:
    a dict of ``n_runs``, ``sample_runs`` (indices), ``seconds_per_run``, ``workers``,
    ``seconds`` (on that many workers, without start-up), ``bytes`` (the output file),
    ``bytes_raw`` (its values uncompressed) and ``sample_failures`` (``{index: message}``).
    A spec read here has the plans of :data:`~.spec.DRY_RUN_CHECKS` of its runs checked at most.
    """
    spec = load_spec(spec_or_path, check_runs=DRY_RUN_CHECKS)
    workers = workers or os.cpu_count() or 1
    warm_up(spec)  # compilation is not run time: it is measured after this
    picks = list(checked_runs(spec.n_runs, samples))  # not evenly spaced: those share axes
    rows = [run_point(spec.params(i), spec.run_kwargs()) for i in picks]
    per_run = float(np.mean([r["task_time"] for r in rows]))
    layout = layout_of(spec)
    values = stack(layout.variables, layout.sizes, rows)
    raw = sum(a.nbytes // (2 if VARIABLES[k].packed else 1) for k, a in values.items()
              if a.dtype != object)
    n = len(rows)
    with tempfile.TemporaryDirectory() as tmp:  # the output holding no, one and every sample
        size = {k: output_bytes(os.path.join(tmp, f"{k}.nc"), layout,
                                {name: a[:k] for name, a in values.items()}) for k in {0, 1, n}}
    # the first row written allocates every variable's storage; each further row adds its data
    row_bytes = (size[n] - size[1]) / (n - 1) if n > 1 else size[1] - size[0]
    return {
        "n_runs": spec.n_runs,
        "sample_runs": picks,
        "seconds_per_run": per_run,
        "workers": workers,
        "seconds": spec.n_runs * per_run / workers,
        "bytes": int(size[1] + (spec.n_runs - 1) * row_bytes),
        "bytes_raw": int(spec.n_runs * raw / n),
        "sample_failures": {i: f"{r['status']}: {r['message']}" for i, r in zip(picks, rows)
                            if r["status"] != "ok"},
    }
