"""A sweep's files: the output, the parts of finished batches, resume and consolidation.

For ``-o OUT.nc``: ``OUT.nc`` (one row per run, only ever replaced whole by
``os.replace``) and, while the sweep is not complete, ``OUT.nc.parts/`` (mode
0700): ``sweep.json`` (format, spec, sweep id), ``lock``, ``merged.nc`` (a hard
link to the output this sweep last saw, so a deleted output loses nothing) and
one ``part-*.nc`` per finished batch, renamed into place complete. Files carry
the format :data:`FORMAT` and the sweep id; anything else in the folder is set
aside unread. Only the parent process writes files.
"""

from __future__ import annotations

import fcntl
import json
import os
import re
import shutil
import signal
import stat
import tempfile
import time
import uuid
import warnings
from typing import Any

import netCDF4
import numpy as np
import xarray as xr

from .._version import __version__
from ..output import netcdf_attr
from .errors import OutputChanged, OutputError, SweepWarning, runs_text
from .schema import (
    BLOCK_RUNS,
    COMPLEVEL,
    FORMAT,
    Source,
    copy_runs,
    define,
    layout_of,
    read_index,
    stack,
    var_chunk,
    write_part,
)
from .spec import SpecError, SweepSpec, from_text, growth_map, spec_of

#: per-run status values; the first four are final, "lost" and "pending" run again on resume
STATUSES = ("ok", "error", "nonfinite", "defect", "lost", "pending")
FINAL_STATUSES = STATUSES[:4]
#: per-run timings (they differ between runs of the same point; everything else is bitwise equal)
TIMING_VARS = ("wall_time", "init_time", "compile_time", "cpu_time", "task_time")
#: the steps of the commit protocol, in the order a finished batch passes them
CRASH_STEPS = ("run_finished", "part_written", "part_renamed", "merged", "output_replaced",
               "parts_removed")
_PART = re.compile(r"part-(\d{6,})-[0-9a-f]{8}\.nc")
_KEPT, _LOCK, _INFO, _ASIDE = "merged.nc", "lock", "sweep.json", "set-aside"
_crash_counts: dict[str, int] = {}


def read_info(parts: str) -> dict | None:
    """``sweep.json`` of the parts folder ``parts`` if it is this user's and well formed."""
    full = os.path.join(parts, _INFO)
    if not _mine(full):
        return None
    try:
        with open(full) as fh:
            info = json.load(fh)
    except (OSError, ValueError):
        return None
    keys = ("format", "sweep_spec_hash", "sweep_id", "spec_text", "spec_source", "spec_name")
    if not isinstance(info, dict) or not all(isinstance(info.get(k), str) for k in keys):
        return None
    return info


def unfinished(path: str) -> tuple[SweepSpec, str, list[str]] | None:
    """The spec, sweep id and part files of the sweep stopped or running at ``path``, if its
    parts folder (this user's) holds parts; else None. Raises :class:`OutputError` when the
    folder's ``sweep.json`` is missing, malformed, another user's or of another format."""
    parts = os.path.realpath(path) + ".parts"
    names = sorted(n for n in os.listdir(parts) if _PART.fullmatch(n)) \
        if _mine(parts, stat.S_IFDIR) else []
    if not names:
        return None
    info, where = read_info(parts), os.path.join(parts, _INFO)
    try:
        if info is None or info["format"] != FORMAT:
            raise SpecError(f"not a sweep record of this user in format {FORMAT}")
        spec = from_text(info["spec_text"], info["spec_source"], info["spec_name"])
    except SpecError as exc:
        raise OutputError(f"{where!r} is missing, malformed or another's ({exc}), so the parts "
                          f"beside it are not read: run the sweep again to resume it, or open "
                          f"{path!r} alone with xarray.open_dataset") from None
    return spec, info["sweep_id"], [os.path.join(parts, n) for n in names]


def crash_point(step: str) -> None:
    """Fault injection for the crash tests: ``DRUMSWEEP_CRASH_AT="STEP:N"`` kills this
    process with SIGKILL the N-th time it reaches ``step`` (one of :data:`CRASH_STEPS`)."""
    name, _, count = os.environ.get("DRUMSWEEP_CRASH_AT", "").partition(":")
    if name == step:
        _crash_counts[step] = _crash_counts.get(step, 0) + 1
        if _crash_counts[step] == int(count or 1):
            os.kill(os.getpid(), signal.SIGKILL)


def _warn(text: str) -> None:
    warnings.warn(text, SweepWarning, stacklevel=3)


def _mine(path: str, kind: int = stat.S_IFREG) -> bool:
    """True for a file (or folder) of this user that is no symbolic link."""
    try:
        st = os.lstat(path)
    except OSError:
        return False
    return stat.S_IFMT(st.st_mode) == kind and st.st_uid == os.getuid()


def _identity(path: str) -> tuple[int, int, int, int] | None:
    try:
        st = os.stat(path)
    except OSError:
        return None
    return st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns


def _fsync(path: str) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


# ------------------------------------------------------------------- the store
class SweepStore:
    """The output file of one sweep and its parts folder; use :meth:`open`.

    ``done`` maps every run with a final status to it; :meth:`todo` lists the
    others. ``grown`` is ``(runs before, after)`` when opening grew the sweep.
    """

    def __init__(self, path: str, spec: SweepSpec, lock_fd: int) -> None:
        self.path = path
        self.spec = spec
        self.parts = path + ".parts"
        self.layout = layout_of(spec)
        self._lock_fd = lock_fd
        self.sweep_id = ""
        self.done: dict[int, str] = {}
        self.sources: list[Source] = []  # the old output first, then the parts in order
        self.grown: tuple[int, int] | None = None
        self._identity: tuple | None = None  # the output as this session found or wrote it
        self._run_map: np.ndarray | None = None  # old output run -> this spec's run (growth)
        self.commit_time = 0.0
        self.consolidated = True  # nothing beside the output that it does not hold

    # ----------------------------------------------------------------- opening
    @classmethod
    def open(cls, path: str | os.PathLike, spec: SweepSpec, overwrite: bool = False
             ) -> SweepStore:
        """Check the output, take the lock and find what is already done; an
        :class:`OutputError` when the output belongs to another spec or is not a sweep file
        (unless ``overwrite``), another sweep writes it, or its parts folder is another's."""
        path = os.path.realpath(os.fspath(path))
        parts = path + ".parts"
        folder = os.path.dirname(path)
        if not os.path.isdir(folder):
            raise OutputError(f"output folder {folder!r} of {path!r} does not exist")
        if os.path.isdir(path):
            raise OutputError(f"output {path!r} is a directory")
        if os.path.lexists(path + ".journal"):
            raise OutputError(
                f"{path + '.journal'!r} is the journal of an unfinished sweep of drumsweep "
                "0.1.0, whose format this version does not read: finish it with that version, "
                f"or delete the folder to resume from {path!r} (the runs it held run again)")
        if os.path.lexists(parts) and not _mine(parts, stat.S_IFDIR):
            raise OutputError(f"{parts!r} is not a parts folder of this user (a file, a link or "
                              "another user's folder); nothing in it is read: move it away or "
                              "choose another output")
        try:
            os.makedirs(parts, mode=0o700, exist_ok=True)
            lock_fd = os.open(os.path.join(parts, _LOCK), os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW,
                              0o600)
        except OSError as exc:
            raise OutputError(f"cannot create the parts folder {parts!r}: {exc.strerror}") from None
        try:
            fcntl.flock(lock_fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(lock_fd)
            raise OutputError(f"output {path!r} is being written by another sweep (its parts "
                              f"folder {parts!r} is locked)") from None
        store = cls(path, spec, lock_fd)
        try:
            if overwrite:
                store._clear()
            store._load()
        except BaseException:
            store.release()
            raise
        return store

    def _clear(self) -> None:
        if os.path.lexists(self.path):
            os.remove(self.path)
        for name in os.listdir(self.parts):
            full = os.path.join(self.parts, name)
            if name == _LOCK:
                continue
            if _mine(full, stat.S_IFDIR):
                shutil.rmtree(full)
            else:
                os.remove(full)

    def _write_info(self) -> None:
        full = os.path.join(self.parts, _INFO)
        with open(full + ".tmp", "w") as fh:
            json.dump({"format": FORMAT, "drumsweep_version": __version__,
                       "sweep_spec_hash": self.spec.hash, "sweep_id": self.sweep_id,
                       "spec_text": self.spec.text, "spec_source": self.spec.source,
                       "spec_name": self.spec.name}, fh)
        os.replace(full + ".tmp", full)

    def _part_names(self) -> list[str]:
        return sorted(n for n in os.listdir(self.parts) if n.startswith("part-"))

    def _finished(self) -> str:
        n = 0
        for src in self._output_source(quiet=True) + self._part_sources(quiet=True):
            n += sum(s in FINAL_STATUSES for s in src.statuses)
        return f"{n} finished run{'s' if n != 1 else ''}"

    def _kept_note(self) -> str:
        kept = os.path.join(self.parts, _KEPT)
        if not _mine(kept) or os.path.exists(self.path) and os.path.samefile(kept, self.path):
            return ""
        return (f"; this sweep's finished runs are kept in {kept}: move {self.path!r} away and "
                "run the same command to resume them")

    def _refuse(self, why: str) -> OutputError:
        return OutputError(f"output {self.path!r} {why}{self._kept_note()}; choose another "
                           "output file, or pass --overwrite (overwrite=True), which deletes its "
                           f"{self._finished()}")

    def _load(self) -> None:
        """Settle the sweep id, check the output and the parts, and find what is done."""
        info = read_info(self.parts)
        kept = os.path.join(self.parts, _KEPT)
        if not os.path.lexists(self.path) and _mine(kept):
            os.link(kept, self.path)
            _warn(f"output {self.path!r} was missing; restored from its parts folder ({kept})")
        attrs = self._output_attrs()
        if info is not None and info["format"] != FORMAT:
            raise OutputError(f"the parts folder {self.parts!r} is of another drumsweep format "
                              f"({info['format']}): delete it to resume from {self.path!r}")
        if info is not None and info["sweep_spec_hash"] != self.spec.hash and \
                self._part_names():  # an unfinished sweep of another spec
            old = self._stored_spec(info)
            if old is None or attrs is not None and attrs.get("sweep_spec_hash") != old.hash:
                raise self._refuse("has unfinished parts of another specification")
            self._finish_old(old, info)
            info, attrs = None, self._output_attrs()
        if attrs is not None:
            self.sweep_id = str(attrs.get("sweep_id", ""))
            if attrs.get("sweep_spec_hash") != self.spec.hash:
                self._plan_growth(attrs)
        elif info is not None and info["sweep_spec_hash"] == self.spec.hash:
            self.sweep_id = info["sweep_id"]
        self.sweep_id = self.sweep_id or uuid.uuid4().hex
        self._write_info()
        self.sources = self._output_source() + self._part_sources()
        for src in self.sources:
            for run, status in zip(src.runs, src.statuses):
                if status in FINAL_STATUSES or self.done.get(int(run)) not in FINAL_STATUSES:
                    self.done[int(run)] = status
        self.done = {k: s for k, s in self.done.items() if s in FINAL_STATUSES}
        self.consolidated = len(self.sources) <= 1 and self._run_map is None
        if os.path.exists(self.path):
            self._identity = _identity(self.path)
            self._keep_link()

    def _output_attrs(self) -> dict | None:
        """The output's global attributes; None without one. Refuses a file that is not a
        sweep or does not open."""
        if not os.path.exists(self.path):
            return None
        try:
            with netCDF4.Dataset(self.path) as nc:
                attrs = {k: nc.getncattr(k) for k in nc.ncattrs()}
        except Exception as exc:  # not netCDF, or an HDF error in its header
            kept = os.path.join(self.parts, _KEPT)
            if not (_mine(kept) and os.path.samefile(kept, self.path)):
                raise OutputError(f"output file {self.path!r} exists and cannot be read as "
                                  f"netCDF ({type(exc).__name__}){self._kept_note()}; it is left "
                                  "as it is: move it away, or pass --overwrite (overwrite=True), "
                                  "which deletes it") from None
            aside = self._set_aside_output()
            _warn(f"output {self.path!r} was damaged: 0 finished runs recovered, the file does "
                  f"not open: every run runs again; the damaged file is kept as {aside}")
            return None
        if "sweep_spec_hash" not in attrs:
            raise OutputError(f"output file {self.path!r} exists and is not a drumsweep sweep"
                              f"{self._kept_note()}; pass --overwrite (overwrite=True), which "
                              "deletes it, to replace it")
        return attrs

    def _set_aside_output(self) -> str:
        aside = self.path + ".damaged"
        k = 1
        while os.path.lexists(aside):
            aside, k = f"{self.path}.damaged.{k}", k + 1
        os.rename(self.path, aside)
        kept = os.path.join(self.parts, _KEPT)
        if os.path.lexists(kept):
            os.remove(kept)
        return aside

    def _stored_spec(self, info: dict) -> SweepSpec | None:
        try:
            return from_text(info["spec_text"], info["spec_source"], info["spec_name"])
        except (SpecError, ValueError):
            return None

    def _finish_old(self, old: SweepSpec, info: dict) -> None:
        """Consolidate the parts of the stored spec's unfinished sweep into the output."""
        store = SweepStore(self.path, old, -1)
        store.parts = self.parts
        store.sweep_id = info["sweep_id"]
        store.sources = store._output_source() + store._part_sources()
        store._identity = _identity(self.path)
        store.consolidate()

    def _plan_growth(self, attrs: dict) -> None:
        try:
            old = spec_of(self.path)
            self._run_map = growth_map(old, self.spec)
        except SpecError as exc:
            raise self._refuse(f"holds a sweep of a different specification (hash "
                               f"{str(attrs['sweep_spec_hash'])[:12]}, this spec "
                               f"{self.spec.hash[:12]}) that this one cannot resume or grow: "
                               f"{exc}") from None
        self.grown = (old.n_runs, self.spec.n_runs)

    def _output_source(self, quiet: bool = False) -> list[Source]:
        if not os.path.exists(self.path):
            return []
        try:
            src = read_index(self.path, self._run_map)
        except Exception as exc:  # an HDF error in the run or status variables
            if quiet:
                return []
            aside = self._set_aside_output()
            _warn(f"output {self.path!r} was damaged ({type(exc).__name__}): its runs run "
                  f"again; the damaged file is kept as {aside}")
            return []
        complete = sum(st in FINAL_STATUSES for st in src.statuses) == self.spec.n_runs
        if quiet or complete and src.native and not self._part_names() and self._run_map is None:
            return [src]
        src = self._checked(src)  # resuming or growing: every row must read
        if not src.native:  # an earlier format: its rows become parts of this one
            self._convert(src)
            return []
        return [src]

    def _convert(self, src: Source) -> None:
        """Write the rows of ``src``, a file of an earlier format, as parts of this format
        (read by xarray, stored as :func:`write_part` stores runs)."""
        with xr.open_dataset(src.path) as ds:
            for b0 in range(0, len(src.rows), BLOCK_RUNS):
                rows, runs = src.rows[b0:b0 + BLOCK_RUNS], src.runs[b0:b0 + BLOCK_RUNS]
                sub = ds.isel(run=rows)
                have = [n for n in self.layout.variables if n in sub.variables]
                values = stack(self.layout.variables, self.layout.sizes,
                               [{n: sub[n].values[k] for n in have} for k in range(len(rows))])
                self._write_part([int(r) for r in runs], values)

    def _checked(self, src: Source) -> Source:
        """``src`` without the runs whose rows do not read (damaged chunks)."""
        bad: set[int] = set()
        with netCDF4.Dataset(src.path) as nc:
            nc.set_auto_maskandscale(False)
            for name in self.layout.variables:
                if name not in nc.variables:
                    continue
                var, step = nc[name], var_chunk(nc[name])
                for b in range(0, len(src.rows), step):
                    rows = src.rows[b:b + step]
                    try:
                        var[int(rows[0]):int(rows[-1]) + 1]
                    except Exception:  # a checksum, zlib or HDF error: find its rows
                        for k, row in enumerate(rows):
                            try:
                                var[int(row)]
                            except Exception:
                                bad.add(b + k)
        if not bad:
            return src
        aside = self._set_aside_output()
        keep = np.array([k not in bad for k in range(len(src.rows))])
        _warn(f"output {self.path!r} was damaged: {int(keep.sum())} finished runs recovered, "
              f"{len(bad)} could not be read and run again "
              f"({runs_text(sorted(int(src.runs[k]) for k in bad))}); the damaged file is kept "
              f"as {aside}")
        return Source(aside, src.runs[keep], src.rows[keep],
                      [s for s, k in zip(src.statuses, keep) if k], src.native)

    def _part_sources(self, quiet: bool = False) -> list[Source]:
        out, refused = [], []
        for name in self._part_names():
            full = os.path.join(self.parts, name)
            if name.endswith(".tmp"):  # a write that a kill interrupted
                if not quiet:
                    os.remove(full)
                continue
            why = None
            if not _mine(full):
                st = os.lstat(full)
                why = f"owned by uid {st.st_uid}" if st.st_uid != os.getuid() else \
                    "not a regular file"
            elif not _PART.fullmatch(name):
                why = "not a part name"
            else:
                try:
                    with netCDF4.Dataset(full) as nc:
                        meta = {k: str(nc.getncattr(k)) for k in ("drumsweep_format", "sweep_id")
                                if k in nc.ncattrs()}
                        for var in nc.variables.values():  # every chunk checked once
                            var[:]
                    src = read_index(full)
                except Exception as exc:  # not netCDF, truncated, damaged, no run or status
                    why = f"damaged or not a part ({type(exc).__name__})"
                else:
                    first = int(_PART.fullmatch(name)[1])
                    if meta.get("drumsweep_format") != FORMAT:
                        why = "another format"
                    elif meta.get("sweep_id") != self.sweep_id:
                        why = "another sweep's"
                    elif len(src.runs) == 0 or src.runs.min() < 0 or \
                            src.runs.max() >= self.spec.n_runs:
                        why = "runs outside this sweep"
                    elif int(src.runs.min()) != first:
                        why = f"holds runs from {int(src.runs.min())}, not from {first}"
                    else:
                        out.append(src)
            if why:
                refused.append((name, why))
        if refused and not quiet:
            self._set_aside(refused)
        return out

    def _set_aside(self, refused: list[tuple[str, str]]) -> None:
        folder = os.path.join(self.parts, _ASIDE)
        if not os.path.lexists(folder):
            os.mkdir(folder, 0o700)
        for name, _ in refused:
            os.replace(os.path.join(self.parts, name), os.path.join(folder, name))
        listed = "; ".join(f"{name}: {why}" for name, why in refused[:5])
        more = f"; and {len(refused) - 5} more" if len(refused) > 5 else ""
        _warn(f"{len(refused)} file(s) in {self.parts} are not parts of this sweep and were not "
              f"read ({listed}{more}); moved to {folder}; their runs run again")

    def _keep_link(self) -> None:
        kept = os.path.join(self.parts, _KEPT)
        try:
            if os.path.lexists(kept):
                os.remove(kept)
            os.link(self.path, kept)
        except OSError:  # a file system without hard links: no copy is kept
            pass

    # ---------------------------------------------------------------- the runs
    def todo(self) -> list[int]:
        """Runs still to compute (pending or lost), in run order."""
        return [i for i in range(self.spec.n_runs) if i not in self.done]

    def _write_part(self, runs: list[int], values: dict[str, np.ndarray]) -> Source:
        full = os.path.join(self.parts, f"part-{min(runs):06d}-{uuid.uuid4().hex[:8]}.nc")
        write_part(full + ".tmp", self.layout, runs, values, self.sweep_id)
        crash_point("part_written")
        os.replace(full + ".tmp", full)
        crash_point("part_renamed")
        return Source(full, np.asarray(runs), np.arange(len(runs)),
                      [str(s) for s in values["status"]])

    def add(self, runs: list[int], values: dict[str, np.ndarray]) -> None:
        """Commit the runs of one batch (:func:`stack`'s arrays) as a part (durable when this
        returns)."""
        t0 = time.perf_counter()
        src = self._write_part(runs, values)
        statuses = src.statuses
        self.sources.append(src)
        for run, status in zip(runs, statuses):
            if status in FINAL_STATUSES:
                self.done[int(run)] = status
        self.consolidated = False
        self.commit_time += time.perf_counter() - t0

    def check_output(self) -> None:
        """Make sure the output is the file this sweep found; restore it if deleted, raise
        :class:`OutputChanged` if another process created, replaced or modified it."""
        now = _identity(self.path)
        if now == self._identity:
            return
        kept = os.path.join(self.parts, _KEPT)
        if now is None and _identity(kept) == self._identity:
            os.link(kept, self.path)
            _warn(f"output {self.path!r} was deleted while the sweep was writing it; restored "
                  f"from its parts folder ({kept})")
            return
        what = "deleted" if now is None else "created" if self._identity is None else \
            "replaced or modified"
        raise OutputChanged(f"output {self.path!r} was {what} by another process while the "
                            f"sweep ran; this sweep's runs are in {self.parts}: move the other "
                            "file away and run the same command to resume")

    # ------------------------------------------------------------ consolidation
    def consolidate(self, attrs: dict[str, Any] | None = None) -> bool:
        """Write the output from the old one and the parts, replace it, remove the parts;
        False when there was nothing to do. ``attrs``: global attributes to set."""
        if self.consolidated and not attrs:
            return False
        t0 = time.perf_counter()
        self.check_output()
        winner = np.full(self.spec.n_runs, -1)  # the source of each run
        rank = np.full(self.spec.n_runs, -1)
        for k, src in enumerate(self.sources):  # final beats lost; later beats earlier
            for run, status in zip(src.runs, src.statuses):
                r = 1 if status in FINAL_STATUSES else 0
                if r >= rank[run]:
                    winner[run], rank[run] = k, r
        fd, tmp = tempfile.mkstemp(prefix="consolidated-", suffix=".nc.tmp", dir=self.parts)
        os.close(fd)
        try:
            with netCDF4.Dataset(tmp, "w", format="NETCDF4") as out:
                define(out, self.layout, np.arange(self.spec.n_runs), COMPLEVEL,
                        self.layout.variables, run_coords=True)
                out.set_auto_maskandscale(False)
                copy_runs(out, self.sources, self.layout.variables, winner)
                old = self._old_attrs()
                out.setncatts({**old, **self.layout.attrs, "sweep_id": self.sweep_id,
                               **{k: netcdf_attr(v) for k, v in (attrs or {}).items()}})
            if os.path.exists(self.path):
                os.chmod(tmp, stat.S_IMODE(os.stat(self.path).st_mode))
            else:
                umask = os.umask(0)
                os.umask(umask)
                os.chmod(tmp, 0o666 & ~umask)
            _fsync(tmp)
        except BaseException:
            os.remove(tmp)
            raise
        crash_point("merged")
        os.replace(tmp, self.path)
        _fsync(os.path.dirname(self.path))
        crash_point("output_replaced")
        self._identity = _identity(self.path)
        self._keep_link()
        for src in self.sources:  # the parts (a damaged output set aside stays)
            if os.path.dirname(src.path) == self.parts and os.path.exists(src.path):
                os.remove(src.path)
        self.sources = [read_index(self.path)]
        self._run_map = None
        self.consolidated = True
        self.commit_time += time.perf_counter() - t0
        return True

    def _old_attrs(self) -> dict[str, Any]:
        """The old output's session attributes, kept until this session sets its own."""
        if self._identity is None:
            return {}
        with netCDF4.Dataset(self.path) as nc:
            return {k: nc.getncattr(k) for k in nc.ncattrs() if k.startswith("session_")}

    # ----------------------------------------------------------------- closing
    def release(self) -> None:
        """Drop the lock; remove the parts folder when the output holds everything in it."""
        if self._lock_fd < 0:
            return
        try:
            if self.consolidated and not self._part_names():
                shutil.rmtree(self.parts, ignore_errors=True)
                crash_point("parts_removed")
        finally:
            os.close(self._lock_fd)
            self._lock_fd = -1

