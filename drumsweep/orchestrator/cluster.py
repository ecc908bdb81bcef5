"""The dask cluster of a sweep: a local one for this user, or an existing one.

:func:`connect` gives a ``distributed.Client``: the one given, one for a
scheduler address or file, or a new local cluster of single-threaded worker
processes on 127.0.0.1 with drumsweep's lean dask settings (:data:`LEAN_DASK`)
and its worker preload (:func:`dask_setup`). :func:`unguarded_main_call` finds a
script that would start a sweep again in every spawned worker.
"""

from __future__ import annotations

import ast
import importlib.util
import json
import logging
import os
import signal
import socket
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any
from urllib.parse import urlsplit

from .errors import SweepError, check_count, one_line

#: workers that may die in a row, without a run finishing in between, before the sweep stops
MAX_WORKER_LOSSES = 10
#: seconds a batch cluster may take to start its first worker before the sweep stops
QUEUE_TIMEOUT = 3600.0


def check_target(client: Any, scheduler: str | None, workers: int | None,
                  start_cluster: Any = None) -> None:
    if sum(x is not None for x in (client, scheduler, workers, start_cluster)) > 1:
        raise ValueError("give at most one of client, scheduler, workers and start_cluster")
    check_count("workers", workers, none_ok=True)


def _is_main_test(node: ast.expr) -> bool:
    """True for the test ``__name__ == "__main__"`` (either way round)."""
    if not (isinstance(node, ast.Compare) and len(node.ops) == 1
            and isinstance(node.ops[0], ast.Eq)):
        return False
    sides = [node.left, node.comparators[0]]
    return (any(isinstance(s, ast.Name) and s.id == "__name__" for s in sides)
            and any(isinstance(s, ast.Constant) and s.value == "__main__" for s in sides))


#: drumsweep calls that are cheap enough to repeat in every worker at a script's top level
CHEAP_CALLS = frozenset({"Params", "load_spec", "replace", "from_text"})


def unguarded_main_call() -> str | None:
    """Where the ``__main__`` script does drumsweep work outside ``if __name__ == "__main__":``.

    Dask starts local workers with ``spawn``, which runs the main script again in every
    worker. Returns ``"script.py, line N"`` for the calling line when it is at the top
    level, else for the first top-level statement that calls drumsweep (other than
    :data:`CHEAP_CALLS`); None when there is none, for a package's ``__main__`` (which
    spawn does not run again), an interactive session or a ``fork`` start method.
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
    guarded = any(isinstance(node, ast.If) and _is_main_test(node.test)
                  and node.lineno <= line <= (node.end_lineno or node.lineno)
                  for node in ast.walk(tree))
    if not guarded:
        return f"{path}, line {line}"
    work = _top_level_work(tree)
    return None if work is None else f"{path}, line {work}"


def _top_level_work(tree: ast.Module) -> int | None:
    """The line of the first top-level statement outside the ``__main__`` guard that calls
    drumsweep (a name imported from it, or an attribute of the imported package)."""
    modules, names = set(), {}
    for node in tree.body:
        if isinstance(node, ast.Import):
            modules.update(a.asname or a.name for a in node.names
                           if a.name.split(".")[0] == "drumsweep")
        elif isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] == "drumsweep":
            names.update((a.asname or a.name, a.name) for a in node.names)
    for node in tree.body:
        if isinstance(node, (ast.Import, ast.ImportFrom, ast.FunctionDef, ast.AsyncFunctionDef,
                             ast.ClassDef)) or (isinstance(node, ast.If)
                                                and _is_main_test(node.test)):
            continue
        for call in (c for c in ast.walk(node) if isinstance(c, ast.Call)):
            f, last = call.func, None
            while isinstance(f, ast.Attribute):
                last = last or f.attr
                f = f.value
            if not isinstance(f, ast.Name):
                continue
            if (f.id in names and (last or names[f.id]) not in CHEAP_CALLS) or \
                    (f.id in modules and last not in CHEAP_CALLS):
                return node.lineno
    return None


def require_main_guard(what: str) -> None:
    """Raise :class:`SweepError` when the ``__main__`` script calls ``what`` (e.g.
    ``drumsweep.sweep``), or other drumsweep work, outside its ``if __name__ ==
    "__main__":`` guard."""
    where = unguarded_main_call()
    if where:
        raise SweepError(f"{what} starts dask workers, which run this script again, and "
                         f"{where} does drumsweep work at the top level of the script, outside "
                         "`if __name__ == \"__main__\":`: every worker would do it again; "
                         "put that work under the guard")


def _listening(address: str) -> None:
    """Refuse at once an address whose port is out of range or where nothing listens (dask
    would retry for its whole connect timeout)."""
    try:
        parts = urlsplit(address if "://" in address else f"tcp://{address}")
        host, port = parts.hostname, parts.port
    except ValueError as exc:
        raise ValueError(f"scheduler={address!r} is invalid: {exc}; allowed tcp://HOST:PORT, "
                         "tls://HOST:PORT (PORT 1 to 65535) or a scheduler file") from None
    if not host or port is None or not 0 < port < 65536:
        raise ValueError(f"scheduler={address!r} is invalid: allowed tcp://HOST:PORT, "
                         "tls://HOST:PORT (PORT 1 to 65535) or a scheduler file")
    try:
        socket.create_connection((host, port), timeout=2.0).close()
    except OSError as exc:
        raise SweepError(f"cannot connect to the dask scheduler {address!r}: nothing answers "
                         f"at {host}:{port} ({exc.strerror or type(exc).__name__})") from None


def scheduler_address(scheduler: str) -> str:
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
                         f"{one_line(f'{type(exc).__name__}: {exc}')}") from None
    return address


@contextmanager
def connect(client: Any = None, scheduler: str | None = None, workers: int | None = None,
            secure: bool = True, worker_ttl: float | None = None) -> Iterator[Any]:
    """A dask client: the one given, one for ``scheduler`` (an address or a
    scheduler file), or a new ``LocalCluster`` of ``workers`` single-threaded
    processes (default: one per core) on 127.0.0.1 only, closed on exit.

    The local cluster talks TLS with temporary credentials that only this process
    holds (``secure``, the default), so that another user of the machine cannot connect
    to it and run code as this one; ``secure=False`` for a machine of trusted users.
    Its scheduler removes a worker that has not answered for ``worker_ttl`` seconds
    (a frozen process), and its runs go to the other workers.

    Raises
    ------
    SweepError
        When the cluster does not start or the scheduler does not answer (one line).
    ValueError
        When ``scheduler`` is a file that is not a scheduler file or no address.
    """
    check_target(client, scheduler, workers)
    if client is not None:
        yield client
        return
    from distributed import Client, LocalCluster

    if scheduler is not None:
        import dask

        address = scheduler_address(scheduler)
        _listening(address)
        try:  # the connect timeout of dask's configuration (30 s by default)
            remote = Client(address, timeout=dask.config.get("distributed.comm.timeouts.connect"))
        except Exception as exc:  # refused, timed out, a TLS mismatch, ...
            raise SweepError(f"cannot connect to the dask scheduler {address!r}: "
                             f"{one_line(f'{type(exc).__name__}: {exc}')}") from None
        try:
            yield remote
        finally:
            remote.close()
        return
    import dask

    n = workers or os.cpu_count() or 1
    # this module's dask_setup runs in every worker, before the configured preloads
    preload = [__name__, *dask.config.get("distributed.worker.preload", [])]
    ttl = {} if worker_ttl is None else {"distributed.scheduler.worker-ttl": f"{worker_ttl}s"}
    with lean_dask_config(), dask.config.set(ttl):
        # CRITICAL: at shutdown workers log heartbeat errors to a scheduler that closed first
        try:
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                   host="127.0.0.1", dashboard_address="127.0.0.1:0",
                                   # not None: distributed 2023.1 then serves the
                                   # worker's HTTP routes on every interface
                                   worker_dashboard_address="127.0.0.1:0",
                                   silence_logs=logging.CRITICAL, preload=preload,
                                   security=True if secure else None)
        except Exception as exc:  # e.g. a worker killed while it started: "Nanny failed to start"
            raise SweepError("the local dask cluster did not start: "
                             f"{one_line(f'{type(exc).__name__}: {exc}')}") from None
        try:
            local = Client(cluster)
        except Exception as exc:
            cluster.close()
            raise SweepError(f"cannot connect to the local dask cluster: "
                             f"{one_line(f'{type(exc).__name__}: {exc}')}") from None
        try:
            yield local
        finally:
            _settle(local, n)
            local.close()
            cluster.close()


def silence_limit(stall_timeout: float | None) -> float | None:
    """How long the local scheduler waits for a silent worker before replacing it: a quarter
    of the stall timeout (at least 5 s), so that dask gives up a frozen worker (it notices
    at about 1.6 times that) and its runs finish elsewhere before the sweep would stop."""
    return None if stall_timeout is None else max(5.0, stall_timeout / 4)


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
#: watchdog and system monitor (every 20 ms and 500 ms by default): an idle cluster's
#: ticks are taken from the runs (docs/benchmarks.md, sweep_throughput)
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
    """Worker preload of the local cluster: the workers ignore the terminal's Ctrl-C (the
    parent commits what finished and closes the cluster), and their own dask logs are
    silenced (``silence_logs`` reaches only the nanny's logger, so a restarted worker
    logged its start and stop to the terminal); they import the run code (numba) while
    the cluster starts, not on their first task."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    logging.getLogger("distributed").setLevel(logging.CRITICAL)
    importlib.import_module(".worker", __package__)


def dashboard_link(client: Any) -> str | None:
    """The dask dashboard's address, or None when the scheduler serves none (without bokeh
    dask serves only machine endpoints there)."""
    if "dashboard" not in client.scheduler_info().get("services", {}):
        return None
    try:
        has_bokeh = client.run_on_scheduler(importlib.util.find_spec, "bokeh") is not None
    except Exception:  # an old or restricted scheduler: do not guess
        return None
    return client.dashboard_link if has_bokeh else None


