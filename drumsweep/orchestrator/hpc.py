"""Sweeps on batch systems (SLURM, PBS, SGE, LSF) through dask-jobqueue.

The scheduler runs in this process; every job runs one single-threaded worker
process per core it asks for (``processes = cores``), as on the local cluster.
What is not given comes from the user's dask configuration (``jobqueue.<kind>.*``).
The cluster is scaled once to ``jobs`` and closed (its jobs cancelled) when the
sweep ends, also on error or Ctrl-C. ``docs/hpc.md`` is the user's guide;
dask-jobqueue is an optional dependency: ``pip install 'drumsweep[hpc]'``.
"""

from __future__ import annotations

import importlib
import inspect
import re
import shutil
from collections.abc import Iterable, Iterator, Mapping
from contextlib import contextmanager
from typing import Any

import yaml

from .cluster import dask_variable, lean_dask_config, lean_settings
from .errors import check_count

#: ``kind`` -> the dask-jobqueue cluster class
KINDS = {"slurm": "SLURMCluster", "pbs": "PBSCluster", "sge": "SGECluster", "lsf": "LSFCluster"}
#: the keyword of each kind that takes ``account`` (``-A`` in SLURM and PBS, ``-P`` in SGE and LSF)
ACCOUNT_KEYWORD = {"slurm": "account", "pbs": "account", "sge": "project", "lsf": "project"}
INSTALL_HINT = "pip install 'drumsweep[hpc]'"
#: keywords drumsweep sets itself: one single-threaded process per core, jobs through ``jobs``
_FIXED = {"processes": "drumsweep runs one single-threaded worker process per core: set cores",
          "n_workers": "give the number of jobs as jobs (--jobs)"}
#: keywords of the classes that are theirs to set, or set through another keyword
_INTERNAL = {"scheduler", "name", "loop", "asynchronous", "job_cls", "worker", "workers",
             "scheduler_cls", "shutdown_on_close", "shutdown_scheduler",
             "scheduler_sync_interval", "quiet", "host", "dashboard_address"}
#: keywords dask-jobqueue 0.8 renamed (still taken, not offered)
_RENAMED = {"extra", "env_extra", "header_skip", "job_extra"}
#: ``[D-]H[:M[:S]]``: what SLURM, PBS, SGE and LSF accept between them
_WALLTIME = re.compile(r"^(\d+-)?\d+(:\d+){0,2}$")
_KEY = re.compile(r"^[A-Za-z_][A-Za-z0-9_-]*$")


class ClusterError(RuntimeError):
    """The batch cluster could not be made (its scheduler did not start, or dask-jobqueue
    refused an option); the message is one line."""


def _jobqueue() -> Any:
    try:
        return importlib.import_module("dask_jobqueue")
    except ImportError:
        raise ImportError(f"a batch cluster needs dask-jobqueue, which is not installed: "
                          f"{INSTALL_HINT}") from None


def cluster_class(kind: str) -> type:
    """The dask-jobqueue class of ``kind`` (``slurm``, ``pbs``, ``sge``, ``lsf``)."""
    if kind not in KINDS:
        raise ValueError(f"cluster={kind!r} is invalid: allowed {', '.join(KINDS)}")
    return getattr(_jobqueue(), KINDS[kind])


def _keywords(cls: type) -> set[str]:
    """Every keyword the cluster class and its job class take (through their bases)."""
    names: set[str] = set()
    for klass in (*cls.__mro__, *getattr(cls, "job_cls", type).__mro__):
        init = klass.__dict__.get("__init__")
        if init is None:
            continue
        for p in inspect.signature(init).parameters.values():
            if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY) and p.name != "self":
                names.add(p.name)
    return names


# --------------------------------------------------------------- checks
def check_cores(value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"{value!r} is invalid: allowed an integer >= 1")
    return value


def check_memory(value: Any) -> str:
    """A size dask reads (``4GB``, ``500MiB``, ``16 GiB``), as given."""
    from dask.utils import parse_bytes

    try:
        ok = isinstance(value, str) and parse_bytes(value) > 0
    except (ValueError, TypeError):
        ok = False
    if not ok:
        raise ValueError(f"{value!r} is invalid: allowed a size such as 4GB, 500MiB or 16 GiB")
    return value


def check_walltime(value: Any) -> str:
    if not (isinstance(value, str) and _WALLTIME.match(value.strip())):
        raise ValueError(f"{value!r} is invalid: allowed a time [D-]HH[:MM[:SS]] such as "
                         "02:00:00 or 1-12:00:00")
    return value.strip()


def _check_name(value: Any) -> str:
    if not (isinstance(value, str) and value.strip() and not any(c.isspace() for c in value)):
        raise ValueError(f"{value!r} is invalid: allowed a name without spaces")
    return value


def _check_lines(value: Any) -> list[str]:
    if isinstance(value, str) or not isinstance(value, Iterable):
        raise ValueError(f"{value!r} is invalid: allowed a list of strings")
    lines = list(value)
    if not all(isinstance(v, str) and v.strip() and "\n" not in v for v in lines):
        raise ValueError(f"{lines!r} is invalid: allowed non-empty one-line strings")
    return lines


def parse_option(text: str) -> tuple[str, Any]:
    """``KEY=VALUE`` -> ``(key, value)``; the value is read as YAML (``true``, ``60``,
    ``[a, b]``, or else a string), the way dask reads its configuration."""
    key, sep, raw = text.partition("=")
    key = key.strip().replace("-", "_")
    if not sep or not _KEY.match(key):
        raise ValueError(f"{text!r} is invalid: allowed KEY=VALUE, KEY a keyword of the "
                         "dask-jobqueue cluster such as local_directory or interface")
    try:
        value = yaml.safe_load(raw) if raw.strip() else ""
    except yaml.YAMLError:
        value = raw
    return key, value


# -------------------------------------------------------------- options
def cluster_options(kind: str, *, cores: int | None = None, memory: str | None = None,
                    walltime: str | None = None, queue: str | None = None,
                    account: str | None = None, job_extra: Iterable[str] = (),
                    prologue: Iterable[str] = (),
                    options: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The keywords of the ``kind`` cluster class for these resources (per job).

    ``cores`` (worker processes of a job), ``memory`` (``"16GB"``, shared by them),
    ``walltime``, ``queue`` and ``account`` (SLURM, PBS: ``-A``; SGE, LSF: ``-P``);
    ``job_extra`` and ``prologue`` are dask-jobqueue's ``job_extra_directives`` and
    ``job_script_prologue``, ``options`` any other keyword of its class. What is left
    unset comes from the dask configuration (``jobqueue.<kind>.cores`` ...); ``processes``
    is always ``cores``. An ImportError says how to install dask-jobqueue; a ValueError
    names the keyword, the value and what is allowed.
    """
    import dask

    cls = cluster_class(kind)
    kw: dict[str, Any] = {}
    allowed = _keywords(cls) - _INTERNAL - set(_FIXED)
    for key, value in dict(options or {}).items():
        key = str(key).replace("-", "_")
        if key in _FIXED:
            raise ValueError(f"option {key}={value!r} is not allowed: {_FIXED[key]}")
        if key not in allowed:
            raise ValueError(f"option {key}={value!r} is invalid: {KINDS[kind]} has no keyword "
                             f"{key!r} (host and dashboard_address go in scheduler_options); allowed "
                             f"{', '.join(sorted(allowed - _RENAMED))}")
        kw[key] = value
    given = {"cores": cores, "memory": memory, "walltime": walltime, "queue": queue,
             ACCOUNT_KEYWORD[kind]: account}
    checks = {"cores": check_cores, "memory": check_memory, "walltime": check_walltime,
              "queue": _check_name, ACCOUNT_KEYWORD[kind]: _check_name}
    for key, value in given.items():
        if value is None:
            continue
        if key in kw:
            raise ValueError(f"{key} is given twice: as {key}={value!r} and as option "
                             f"{key}={kw[key]!r}")
        kw[key] = value
    for key, lines, name in (("job_extra_directives", job_extra, "job_extra"),
                             ("job_script_prologue", prologue, "prologue")):
        try:
            lines = _check_lines(lines)
        except ValueError as exc:
            raise ValueError(f"{name}={exc}") from None
        if lines:
            kw[key] = [*_check_lines(kw.get(key, [])), *lines]
    lean = lean_exports()
    if lean:  # after the user's lines, so that a module load cannot undo them
        kw["job_script_prologue"] = [*_check_lines(kw.get("job_script_prologue", [])), *lean]
    config = kw.get("config_name", kind)
    for key in ("cores", "memory"):  # required by dask-jobqueue: given or configured
        if kw.get(key) is None:
            kw[key] = dask.config.get(f"jobqueue.{config}.{key}", None)
        if kw[key] is None:
            raise ValueError(f"{key} is not set: give it (--{key}) or set jobqueue.{config}.{key} "
                             "in the dask configuration (~/.config/dask/jobqueue.yaml)")
    for key, check in checks.items():
        if kw.get(key) is not None:
            try:
                kw[key] = check(kw[key])
            except ValueError as exc:
                raise ValueError(f"{key}={exc}") from None
    kw["processes"] = kw["cores"]  # single-threaded workers, one per core
    return kw


def lean_exports() -> list[str]:
    """``export DASK_...=...`` lines that give a job's workers drumsweep's lean dask
    settings (``cluster.LEAN_DASK``), for each one the user did not set
    (``cluster.lean_settings``)."""
    return [f"export {dask_variable(key)}={value}" for key, value in lean_settings().items()]


# -------------------------------------------------------------- clusters
def make_cluster(kind: str, jobs: int | None = None, **options: Any) -> Any:
    """A dask-jobqueue cluster of ``kind`` with the keywords ``options`` of
    :func:`cluster_options`, its scheduler in this process; scaled to ``jobs`` jobs when
    given (jobs are submitted on scaling only)."""
    if jobs is not None:
        check_count("jobs", jobs)
    cls = cluster_class(kind)
    # the scheduler's web server on any free port unless set (the sweep prints its link):
    # two sweeps on one login node would otherwise meet on dask's 8787
    options["scheduler_options"] = {"dashboard_address": ":0",
                                    **(options.get("scheduler_options") or {})}
    try:
        with lean_dask_config():  # the scheduler runs here: its ticks as the local cluster's
            cluster = cls(**options)
    except Exception as exc:  # dask-jobqueue's own checks, a scheduler that did not start
        raise ClusterError(f"the {kind} cluster did not start: "
                           f"{' '.join(f'{type(exc).__name__}: {exc}'.split())}") from None
    if jobs is not None:
        try:
            cluster.scale(jobs=jobs)
        except BaseException:
            cluster.close()
            raise
    return cluster


def _submitted(cluster: Any, submit: str) -> None:
    """Wait until the jobs of ``cluster`` are submitted; raise :class:`ClusterError` with
    the batch system's stderr in one line when it refused one (a refused job stays
    "created", its error logged in the background: awaiting it submits it again)."""
    from distributed.core import Status

    def refusal(exc: Exception) -> ClusterError:
        said = " ".join(str(exc).split("stderr:", 1)[-1].split()) or type(exc).__name__
        return ClusterError(f"{submit} refused the job: {said}")

    try:  # older distributed raises the job's error here, newer only logs it
        cluster.sync(cluster._correct_state)
    except Exception as exc:
        raise refusal(exc) from None
    refused = [job for job in cluster.workers.values()
               if getattr(job, "status", None) == Status.created]

    async def again() -> None:
        for job in refused:
            await job

    if refused:
        try:
            cluster.sync(again)
        except Exception as exc:
            raise refusal(exc) from None


def job_script(kind: str, **options: Any) -> str:
    """The batch script each job would run (nothing is submitted; the scheduler starts for
    a moment, as its address is in the worker command)."""
    cluster = make_cluster(kind, None, **options)
    try:
        return cluster.job_script()
    finally:
        cluster.close()


@contextmanager
def cluster_client(kind: str, jobs: int, **options: Any) -> Iterator[Any]:
    """A ``distributed.Client`` of a new ``kind`` cluster of ``jobs`` jobs; on exit (normal,
    error or Ctrl-C) dask-jobqueue cancels every job, queued or running."""
    from distributed import Client

    check_count("jobs", jobs)
    submit = cluster_class(kind).job_cls.submit_command.split()[0]
    if shutil.which(submit) is None:
        raise ClusterError(f"the {kind} cluster cannot submit jobs: {submit!r} is not on this "
                           "machine's PATH (run the sweep on a login node of the batch system, "
                           "or without --cluster)")
    cluster = make_cluster(kind, None, **options)
    client = None
    try:
        cluster.scale(jobs=jobs)
        _submitted(cluster, submit)
        client = Client(cluster)
        yield client
    finally:
        try:
            if client is not None:
                client.close()
        finally:
            try:
                cluster.close()
            except Exception:  # noqa: S110 (a job that was never submitted fails dask's close)
                pass
