"""A sweep's files: the output, the parts of finished batches, resume and consolidation.

On disk, for ``-o OUT.nc``:

- ``OUT.nc``: the sweep file, one row per run on the dimension ``run``. It is
  only ever replaced by ``os.replace`` of a complete, fsynced file, so it is
  absent, the previous version or the new one, never half written.
- ``OUT.nc.parts/`` (mode 0700) while the sweep is not complete: ``sweep.json``
  (the file format, the spec and the sweep's id), ``lock`` (held by the running
  sweep), ``merged.nc`` (a hard link to the ``OUT.nc`` this sweep last saw, so a
  deleted output loses nothing) and one ``part-*.nc`` per finished batch: a
  netCDF file of the batch's runs, written under a temporary name and renamed,
  so it is complete or absent.

A finished batch is durable once its part is renamed into place. At the end of
a session (or when it stops) :meth:`SweepStore.consolidate` writes a new
``OUT.nc`` from the old one and the parts, replaces the output and removes the
parts; a complete sweep leaves ``OUT.nc`` alone. Every file carries the format
version :data:`FORMAT`; files of this sweep are recognised by their sweep id,
anything else in the parts folder is set aside unread. Only the parent process
writes files; netCDF's own fletcher32 checksums guard the output's chunks.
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
import uuid
import warnings
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import netCDF4
import numpy as np
import xarray as xr

from .._version import __version__
from ..output import (COORDS, SCALING_NOTE, VARIABLES, coordinate_values, netcdf_attr,
                      param_attrs, param_meta)
from ..provenance import provenance_attrs
from ..runner import plan_run
from ..scenes import make_scene
from .errors import OutputChanged, OutputError, SweepWarning
from .spec import SpecError, SweepSpec, axis_values, growth_map, param_table, spec_of

#: the format of a sweep file and of its parts (global attribute ``drumsweep_format``)
FORMAT = "drumsweep-sweep-2"
#: per-run status values; the first four are final, "lost" and "pending" run again on resume
STATUSES = ("ok", "error", "nonfinite", "defect", "lost", "pending")
FINAL_STATUSES = STATUSES[:4]
#: per-run timings (they differ between runs of the same point; everything else is bitwise equal)
TIMING_VARS = ("wall_time", "init_time", "compile_time", "cpu_time", "task_time")
#: zlib level of the output's arrays, and of the parts (read once, then removed)
COMPLEVEL, PART_COMPLEVEL = 4, 1
#: uncompressed size [bytes] of the output's chunks along ``run`` at most
CHUNK_BYTES = 1 << 20
#: the steps of the commit protocol, in the order a finished batch passes them
CRASH_STEPS = ("run_finished", "entry_written", "entry_renamed", "merged", "output_replaced",
               "journal_removed")
#: a packed fraction: int16 steps of 1/32767 (CF scale_factor), netCDF's default int16 fill
PACKED_SCALE, PACKED_FILL = np.float32(1.0 / 32767), np.int16(netCDF4.default_fillvals["i2"])
_PART = re.compile(r"part-(\d{6,})-[0-9a-f]{8}\.nc")
_KEPT, _LOCK, _INFO, _ASIDE = "merged.nc", "lock", "sweep.json", "set-aside"
_crash_counts: dict[str, int] = {}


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


def runs_text(indices: list[int], limit: int = 8) -> str:
    """``run 3`` / ``runs 3, 17`` / ``runs 3, 17, ... (+4 more)``."""
    indices = sorted(indices)
    head = ", ".join(map(str, indices[:limit]))
    more = f", ... (+{len(indices) - limit} more)" if len(indices) > limit else ""
    return f"run{'s' if len(indices) > 1 else ''} {head}{more}"


# ------------------------------------------------------------------ what a file holds
def fill_value(name: str) -> Any:
    """The value of a run that has none: NaN, the int16 fill of a packed fraction, -1 for
    counts, "pending" or ""."""
    var = VARIABLES[name]
    if var.packed:
        return PACKED_FILL
    if var.dtype == "str":
        return "pending" if name == "status" else ""
    return np.nan if var.dtype.startswith("float") else np.array(-1, dtype=var.dtype)


@dataclass
class Layout:
    """What the sweep file of a spec holds: its variables and their shapes, the dimension
    coordinates (the same for every run), the per-run coordinates and global attributes."""

    n_runs: int
    variables: list[str]
    sizes: dict[str, int]
    coords: dict[str, np.ndarray]
    run_coords: dict[str, tuple[tuple[str, ...], np.ndarray, dict]]
    attrs: dict[str, Any] = field(default_factory=dict)

    def shape(self, name: str) -> tuple[int, ...]:
        return tuple(self.sizes[d] for d in VARIABLES[name].dims)


def layout_of(spec: SweepSpec) -> Layout:
    """The :class:`Layout` of ``spec``'s sweep file, from the spec alone (no run)."""
    const, varying = param_table(spec)
    p = spec.params(0)
    scene = make_scene(spec.scene, **spec.scene_options)
    kw = spec.run_kwargs()
    plan = plan_run(p, scene, kw["revolutions"], kw["record_every_rev"], kw["snapshot_every_rev"],
                    memory_limit=float("inf"))
    models = set(varying.get("model", [const.get("model")]))
    present = {"", "moving"} if "moving" in models else {""}
    if scene.has_bed:
        present.add("bed")
        if plan.n_snapshots:
            present.add("snapshots")
    coords = {"time": coordinate_values("time", p, plan.record_every, plan.n_rows),
              "xi": coordinate_values("xi", p)}
    if "bed" in present:
        coords["r"] = coordinate_values("r", p)
        coords["theta"] = coordinate_values("theta", p)
    if "snapshots" in present:
        coords["snapshot"] = coordinate_values("snapshot", p, snap_every=plan.snapshot_every,
                                               n_snap=plan.n_snapshots)
    names = [n for n, v in VARIABLES.items() if v.when in present]
    if not scene.species:  # the streak metrics need two kinds of bead
        names = [n for n in names if n not in ("streak_count", "streak_penetration",
                                               "streak_index", "regime")]
    n = spec.n_runs
    run_coords: dict[str, tuple[tuple[str, ...], np.ndarray, dict]] = {
        "run": (("run",), np.arange(n), {"long_name": "run index (C order over the sweep's "
                                                      "axes)", "units": "1",
                                         "standard_name": "realization"}),
        "on_grid": (("run",), (np.arange(n) < spec.n_grid).astype(np.int8),
                    {"long_name": "1 for a run of the sweep's grid, 0 for a scattered point "
                                  "(spec key points)", "units": "1"}),
    }
    for axis in spec.axes:
        meta = {"units": "1", "long_name": "label of the run"} if axis.field is None else \
            param_meta(axis.field)
        if axis.base is not None:
            meta["long_name"] += f", offset from {netcdf_attr(axis.base)!r}"
        run_coords[axis.name] = (("run",), axis_values(spec, axis.name), meta)
    for name, values in varying.items():
        if name in run_coords:
            continue
        if isinstance(values[0], tuple):  # a schedule: one value per step
            run_coords[name] = (("run", f"{name}_step"), np.array(values, dtype=float),
                                param_meta(name))
        else:
            run_coords[name] = (("run",), np.array(values), param_meta(name))
    attrs: dict[str, Any] = {
        "title": f"drumsweep sweep {spec.name}",
        **provenance_attrs(f"sweep {spec.name} of {n} runs (sweep_spec_hash {spec.hash[:12]})"),
        "drumsweep_format": FORMAT,
        "scaling_note": SCALING_NOTE,
        "sweep_name": spec.name,
        "sweep_description": spec.description,
        "sweep_spec": spec.text,
        "sweep_spec_source": spec.source,
        "sweep_spec_hash": spec.hash,
        "sweep_axes": json.dumps([[a.name for a in g] for g in spec.groups]),
        "sweep_plot": json.dumps(spec.plot),
        "n_runs": n,
        "scene": spec.scene,
        "scene_options": json.dumps(spec.scene_options, sort_keys=True),
        "revolutions": spec.revolutions,
        "record_every_rev": netcdf_attr(spec.record_every_rev),
        "snapshot_every_rev": spec.snapshot_every_rev,
        "defect_tolerance": spec.defect_tolerance,
        "species": int(scene.species),
        "has_bed": int(scene.has_bed),
        **param_attrs(const),
    }
    sizes = {d: len(v) for d, v in coords.items()}
    return Layout(n, names, sizes, coords, run_coords, attrs)


def stack(variables: list[str], sizes: dict[str, int], rows: list[dict[str, Any]]
          ) -> dict[str, np.ndarray]:
    """The values of several runs (``{name: value}`` each; a run without data has only
    its status, message and task time) as one array per variable (a :class:`Layout`'s
    ``variables`` and ``sizes``), with the runs first and :func:`fill_value` where a run
    has none. A run whose array does not have the sweep's shape becomes an error (its
    data are dropped)."""
    for row in rows:
        wrong = [f"{n} has shape {np.shape(row[n])}, the sweep's grid "
                 f"{tuple(sizes[d] for d in VARIABLES[n].dims)}" for n in variables
                 if n in row and np.shape(row[n]) != tuple(sizes[d] for d in VARIABLES[n].dims)]
        if wrong:
            kept = {k: row[k] for k in ("task_time",) if k in row}
            row.clear()
            row.update(kept, status="error", message="; ".join(wrong))
    out = {}
    for name in variables:
        var = VARIABLES[name]
        dtype = object if var.dtype == "str" else np.float32 if var.packed else var.dtype
        a = np.empty((len(rows), *(sizes[d] for d in var.dims)), dtype=dtype)
        fill = np.nan if var.packed else fill_value(name)
        for k, row in enumerate(rows):
            a[k] = row.get(name, fill)
        if var.packed:  # no bed (NaN) and non-finite values are the fill value
            a = np.where(np.isfinite(a), np.clip(a, 0.0, 1.0), np.float32(np.nan))
        out[name] = a
    return out


# ------------------------------------------------------------------- netCDF files
def _chunk_runs(layout: Layout, name: str, n: int) -> int:
    row = int(np.prod(layout.shape(name))) * (2 if VARIABLES[name].packed else 8)
    return max(1, min(n, CHUNK_BYTES // max(row, 1)))


def _define(nc: netCDF4.Dataset, layout: Layout, runs: np.ndarray, complevel: int,
            names: Iterable[str], run_coords: bool) -> None:
    """Dimensions, coordinates and (empty) variables of a file of ``runs``; the per-run
    coordinates of the spec with ``run_coords``, else the run indices only (a part)."""
    nc.createDimension("run", len(runs))
    for d, values in layout.coords.items():
        nc.createDimension(d, len(values))
        v = nc.createVariable(d, "f8", (d,))
        v[:] = values
        v.setncatts(COORDS[d].attrs() | ({"axis": "X"} if d == "xi" else {}))
    coords = {"x": ("run", "xi")}
    given = layout.run_coords if run_coords else {"run": layout.run_coords["run"]}
    for name, (dims, values, attrs) in given.items():
        for d in dims[1:]:
            if d not in nc.dimensions:
                nc.createDimension(d, values.shape[1])
        kind = str if values.dtype.kind in "UO" else values.dtype
        v = nc.createVariable(name, kind, dims)
        v[:] = (values.astype(object) if kind is str else values) if run_coords else runs
        v.setncatts(attrs)
        if name != "run":
            coords[name] = dims
    for name in names:
        var = VARIABLES[name]
        dims = ("run", *var.dims)
        attrs = var.attrs()
        if var.dtype == "str":
            v = nc.createVariable(name, str, dims)
        else:
            dtype = "i2" if var.packed else var.dtype
            fill = PACKED_FILL if var.packed else np.nan if dtype.startswith("float") else None
            v = nc.createVariable(name, dtype, dims, fill_value=fill, zlib=True,
                                  complevel=complevel, shuffle=True, fletcher32=True,
                                  chunksizes=(_chunk_runs(layout, name, len(runs)),
                                              *layout.shape(name)))
            if var.packed:
                attrs["scale_factor"] = PACKED_SCALE
        mine = [c for c, cdims in coords.items() if c != name and set(cdims) <= set(dims)]
        if mine:  # so that xarray reads them as coordinates
            attrs["coordinates"] = " ".join(mine)
        v.setncatts(attrs)


def write_part(path: str, layout: Layout, runs: list[int], values: dict[str, np.ndarray],
               sweep_id: str, complevel: int = PART_COMPLEVEL) -> None:
    """A part: the runs of one batch (``stack``'s arrays) as a netCDF file at ``path``."""
    with netCDF4.Dataset(path, "w", format="NETCDF4") as nc:
        _define(nc, layout, np.asarray(runs), complevel, values, run_coords=False)
        for name, a in values.items():
            if VARIABLES[name].packed:  # netCDF4 packs (scale_factor) and fills the NaNs
                a = np.ma.masked_array(np.nan_to_num(a), mask=np.isnan(a))
            nc[name][:] = a
        nc.setncatts({"drumsweep_format": FORMAT, "sweep_id": sweep_id,
                      "drumsweep_version": __version__})


@dataclass
class Source:
    """A file with runs of this sweep: the old output or a part. ``rows[k]`` is the file's
    row of run ``runs[k]`` (this sweep's index); ``native``: written in :data:`FORMAT`
    (its values are copied as stored, else decoded and encoded again)."""

    path: str
    runs: np.ndarray
    rows: np.ndarray
    statuses: list[str]
    native: bool = True


def var_chunk(var: netCDF4.Variable) -> int:
    """Runs per chunk of a per-run variable (1 for an unchunked one)."""
    chunks = var.chunking()
    return 1 if chunks == "contiguous" else int(chunks[0])


def _read_index(path: str, run_map: np.ndarray | None = None) -> Source:
    """The runs a file holds and their statuses (rows of a pending run are left out)."""
    with netCDF4.Dataset(path) as nc:
        status = [str(s) for s in nc["status"][:]]
        runs = np.asarray(nc["run"][:], dtype=np.int64)
        native = getattr(nc, "drumsweep_format", None) == FORMAT
    rows = np.array([k for k, s in enumerate(status) if s != "pending"], dtype=np.int64)
    runs = runs[rows] if run_map is None else run_map[runs[rows]]
    return Source(path, runs, rows, [status[k] for k in rows], native)


def _segments(src: np.ndarray, dst: np.ndarray) -> Iterable[tuple[int, int, int]]:
    """(src start, dst start, length) of the runs where both indices step by one."""
    start = 0
    for k in range(1, len(src) + 1):
        if k == len(src) or src[k] != src[k - 1] + 1 or dst[k] != dst[k - 1] + 1:
            yield int(src[start]), int(dst[start]), k - start
            start = k


def _copy_rows(out: netCDF4.Dataset, src: Source, index: int, names: list[str],
               winner: np.ndarray) -> None:
    """Copy the rows of ``src`` (source ``index``) that ``winner`` chose into ``out``, as
    stored (packed fractions stay packed)."""
    mine = winner[src.runs] == index
    if not mine.any():
        return
    rows, runs = src.rows[mine], src.runs[mine]
    order = np.argsort(runs, kind="stable")
    rows, runs = rows[order], runs[order]
    with netCDF4.Dataset(src.path) as nc:
        nc.set_auto_maskandscale(not src.native)
        for name in names:
            if name not in nc.variables:
                continue
            a, b = nc[name], out[name]
            b.set_auto_maskandscale(not src.native)
            step = max(1, CHUNK_BYTES * 16 // max(1, a[0].nbytes if a.ndim > 1 else 8))
            for s0, d0, n in _segments(rows, runs):
                for k in range(0, n, step):
                    m = min(step, n - k)
                    b[d0 + k:d0 + k + m] = a[s0 + k:s0 + k + m]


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
        """Check the output, take the lock and find what is already done.

        Raises
        ------
        OutputError
            When the output exists and belongs to another spec or is not a
            sweep file (unless ``overwrite``), another sweep is writing it, or
            its parts folder is not this user's.
        """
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

    def _info(self) -> dict | None:
        """``sweep.json`` if it is this user's and well formed."""
        full = os.path.join(self.parts, _INFO)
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
        info = self._info()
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
        from .spec import _from_text

        try:
            return _from_text(info["spec_text"], info["spec_source"], info["spec_name"])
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
            src = _read_index(self.path, self._run_map)
        except Exception as exc:  # an HDF error in the run or status variables
            if quiet:
                return []
            aside = self._set_aside_output()
            _warn(f"output {self.path!r} was damaged ({type(exc).__name__}): its runs run "
                  f"again; the damaged file is kept as {aside}")
            return []
        complete = sum(st in FINAL_STATUSES for st in src.statuses) == self.spec.n_runs
        if quiet or complete and not self._part_names() and self._run_map is None:
            return [src]
        return [self._checked(src)]  # resuming or growing: every row must read

    def _checked(self, src: Source) -> Source:
        """``src`` without the runs whose rows do not read (damaged chunks)."""
        bad: set[int] = set()
        with netCDF4.Dataset(src.path) as nc:
            nc.set_auto_maskandscale(False)
            for name in self.layout.variables:
                if name not in nc.variables or not nc[name].dimensions[1:]:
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
                    src = _read_index(full)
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

    def add(self, runs: list[int], values: dict[str, np.ndarray]) -> None:
        """Commit the runs of one batch (:func:`stack`'s arrays) as a part (durable when this
        returns)."""
        name = f"part-{min(runs):06d}-{uuid.uuid4().hex[:8]}.nc"
        full = os.path.join(self.parts, name)
        t0 = _now()
        write_part(full + ".tmp", self.layout, runs, values, self.sweep_id)
        crash_point("entry_written")
        os.replace(full + ".tmp", full)
        crash_point("entry_renamed")
        statuses = [str(s) for s in values["status"]]
        self.sources.append(Source(full, np.asarray(runs), np.arange(len(runs)), statuses))
        for run, status in zip(runs, statuses):
            if status in FINAL_STATUSES:
                self.done[int(run)] = status
        self.consolidated = False
        self.commit_time += _now() - t0

    def check_output(self) -> None:
        """Make sure the output is the file this sweep found; restore it if deleted.

        Raises
        ------
        OutputChanged
            When another process created, replaced or modified the output.
        """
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
        t0 = _now()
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
                _define(out, self.layout, np.arange(self.spec.n_runs), COMPLEVEL,
                        self.layout.variables, run_coords=True)
                out["status"][:] = np.array(["pending"] * self.spec.n_runs, dtype=object)
                out["message"][:] = np.array([""] * self.spec.n_runs, dtype=object)
                out.set_auto_maskandscale(False)
                for k, src in enumerate(self.sources):
                    _copy_rows(out, src, k, self.layout.variables, winner)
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
        self.sources = [_read_index(self.path)]
        self._run_map = None
        self.consolidated = True
        self.commit_time += _now() - t0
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
                crash_point("journal_removed")
        finally:
            os.close(self._lock_fd)
            self._lock_fd = -1


def _now() -> float:
    import time

    return time.perf_counter()


# --------------------------------------------------------------- reading a sweep
def open_sweep(path: str | os.PathLike, **kwargs: Any) -> xr.Dataset:
    """A sweep's output as one dataset, with the runs its parts hold that the output does
    not hold yet (a sweep that is running or was stopped); ``kwargs`` go to
    ``xarray.open_dataset``. Without parts this is ``xarray.open_dataset(path)``."""
    path = os.fspath(path)
    parts = os.path.realpath(path) + ".parts"
    names = sorted(n for n in os.listdir(parts) if _PART.fullmatch(n)) \
        if _mine(parts, stat.S_IFDIR) else []
    if not names:
        return xr.open_dataset(path, **kwargs)
    with open(os.path.join(parts, _INFO)) as fh:
        info = json.load(fh)
    from .spec import _from_text

    spec = _from_text(info["spec_text"], info["spec_source"], info["spec_name"])
    layout = layout_of(spec)
    pieces = []
    if os.path.exists(path):
        base = xr.open_dataset(path, **kwargs)
        base = base.isel(run=np.flatnonzero(base["status"].values != "pending"))
        if base.attrs.get("sweep_spec_hash") != spec.hash:  # a sweep that grows
            base = base.assign_coords(run=growth_map(spec_of(path), spec)[base["run"].values])
        pieces.append(base.drop_vars([c for c in base.coords if c in layout.run_coords
                                      and c != "run"]))
    for name in names:
        part = xr.open_dataset(os.path.join(parts, name), **kwargs)
        if part.attrs.get("sweep_id") == info["sweep_id"]:
            pieces.append(part)
    ds = xr.concat(pieces, "run", data_vars="minimal", coords="minimal", compat="override",
                   join="override")
    _, last = np.unique(ds["run"].values[::-1], return_index=True)
    ds = ds.isel(run=np.sort(len(ds["run"]) - 1 - last))
    fills = {name: fill_value(name) for name in layout.variables if VARIABLES[name].dtype == "str"}
    ds = ds.reindex(run=np.arange(layout.n_runs), fill_value=fills)
    ds = ds.assign_coords({k: (dims, v, a) for k, (dims, v, a) in layout.run_coords.items()
                           if k != "run"})
    ds.attrs = {**layout.attrs, "sweep_id": info["sweep_id"]}
    return ds
