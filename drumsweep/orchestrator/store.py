"""The sweep's netCDF file, its journal, resume and crash safety.

Layout on disk, for ``-o OUT.nc``:

- ``OUT.nc``: the dataset (dimension ``run`` and the run's own dimensions).
  It is only ever replaced by ``os.replace`` of a complete, closed, fsynced
  file, so at any moment it is either absent, the previous version or the new
  one, never a half-written HDF5 file.
- ``OUT.nc.journal/``: exists while a sweep is incomplete. ``spec.json`` (the
  spec's hash), ``lock`` (an ``flock`` held by the running sweep) and one
  ``run-NNNNNN.pkl`` per finished run not yet merged into ``OUT.nc``, each
  written to a temporary name and renamed, so an entry is complete or absent.

A finished run is committed to the journal at once (one small file); the
journal is merged into ``OUT.nc`` by copying it to a temporary file, writing
the new rows there (each run's variables are their own HDF5 chunks, so a row
is written once and nothing else moves), fsyncing and renaming. A SIGKILL at
any point loses only runs that were still computing: entries already renamed
are merged by the next sweep with the same spec, half-written temporaries are
deleted. Only the parent process writes files.
"""

from __future__ import annotations

import datetime as _dt
import fcntl
import json
import os
import pickle
import shutil
import time
from dataclasses import dataclass, field
from typing import Any

import netCDF4
import numpy as np

from .._version import __version__
from ..output import netcdf_attr, param_attrs
from ..params import Params
from .spec import SweepSpec

#: per-run status values; the first four are final, "lost" and "pending" run again on resume
STATUSES = ("ok", "error", "nonfinite", "defect", "lost", "pending")
FINAL_STATUSES = STATUSES[:4]
#: per-run timings (they differ between runs of the same point; everything else is bitwise equal)
TIMING_VARS = ("wall_time", "init_time", "task_time")
#: zlib level of every per-run array (beds, series, profiles)
COMPLEVEL = 4

def _param_meta(field: str | None) -> tuple[str, str]:
    """Units and long name of a sweep coordinate: a Params field, or a label (None)."""
    if field is None:
        return "1", "label of the run"
    meta = Params.field_meta(field)
    return meta["units"], meta["long_name"]


_STRING_VARS = ("status", "message")


class OutputError(ValueError):
    """The output cannot be written or resumed (exists, other spec, in use)."""


Var = tuple[tuple[str, ...], np.ndarray, dict]


@dataclass
class RunRecord:
    """One finished run as the parent stores it.

    variables : per-run arrays without the ``run`` dimension: ``{name: (dims,
        values, attrs)}``; empty when the run raised.
    coords : the dimension coordinates the variables use (``time``, ``xi``, ...),
        the same for every run of a sweep.
    coord_names : which ``variables`` are coordinates (``x``).
    scene_attrs : attributes fixed by the scene (``species``, ``has_bed``).
    """

    index: int
    status: str
    message: str
    variables: dict[str, Var] = field(default_factory=dict)
    coords: dict[str, Var] = field(default_factory=dict)
    coord_names: tuple[str, ...] = ()
    scene_attrs: dict[str, Any] = field(default_factory=dict)

    @property
    def has_data(self) -> bool:
        """True when the run produced output (it defines the file's dimensions)."""
        return bool(self.coords)


# ---------------------------------------------------------------- the journal
def _fsync_dir(path: str) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _write_entry(path: str, rec: RunRecord) -> None:
    """Write a journal entry under a temporary name, then rename it into place.

    Not fsynced: a killed process loses nothing the kernel already has, and
    an fsync per run costs more parent CPU than a merge (measured); a power
    cut may lose the last entries, never the merged file, which is fsynced.
    """
    tmp = path + ".tmp"
    with open(tmp, "wb") as fh:
        pickle.dump(rec, fh, protocol=5)
    os.replace(tmp, path)


def _read_entry(path: str) -> RunRecord:
    try:
        with open(path, "rb") as fh:
            rec = pickle.load(fh)
    except Exception as exc:  # an entry written by other code: not resumable
        raise OutputError(f"journal entry {path!r} cannot be read ({type(exc).__name__}: {exc}); "
                          "pass --overwrite (overwrite=True) to start over") from None
    if not isinstance(rec, RunRecord):
        raise OutputError(f"journal entry {path!r} is not a drumsweep run record")
    return rec


# ------------------------------------------------------------- the main file
def _param_table(spec: SweepSpec) -> tuple[dict[str, Any], dict[str, list]]:
    """Params fields constant over the sweep, and the per-run values of the others."""
    rows = [spec.params(i).to_dict() for i in range(spec.n_runs)]
    const, varying = {}, {}
    for name in rows[0]:
        values = [r[name] for r in rows]
        if all(v == values[0] for v in values):
            const[name] = values[0]
        else:
            varying[name] = values
    return const, varying


def _create(path: str, spec: SweepSpec, template: RunRecord | None) -> None:
    """A new file with every run pending (rows unwritten: HDF5 keeps no chunk for them)."""
    n = spec.n_runs
    const, varying = _param_table(spec)
    nc = netCDF4.Dataset(path, "w", format="NETCDF4")
    try:
        nc.createDimension("run", n)
        v = nc.createVariable("run", "i8", ("run",))
        v[:] = np.arange(n)
        v.setncatts({"long_name": "run index (C order over the sweep's axes)", "units": "1"})
        coords = ["run"]
        run_coords: list[str] = []
        for axis in spec.axes:
            values = np.array([spec.point(i)[axis.name] for i in range(n)])
            units, long = _param_meta(axis.field)
            if axis.base is not None:
                long += f", offset from {netcdf_attr(axis.base)!r}"
            v = nc.createVariable(axis.name, str if values.dtype.kind == "U" else "f8", ("run",))
            v[:] = values.astype(object) if values.dtype.kind == "U" else values
            v.setncatts({"long_name": long, "units": units})
            run_coords.append(axis.name)
        for name, values in varying.items():
            if name in run_coords:
                continue
            units, long = _param_meta(name)
            if isinstance(values[0], tuple):  # a schedule: one value per step
                dim = f"{name}_step"
                nc.createDimension(dim, len(values[0]))
                v = nc.createVariable(name, "f8", ("run", dim))
                v[:] = np.array(values, dtype=float)
            elif isinstance(values[0], str):
                v = nc.createVariable(name, str, ("run",))
                v[:] = np.array(values, dtype=object)
            else:
                v = nc.createVariable(name, "f8", ("run",))
                v[:] = np.array(values, dtype=float)
            v.setncatts({"long_name": long, "units": units})
            run_coords.append(name)
        coords += run_coords
        if template is not None:
            for name, (dims, values, attrs) in template.coords.items():
                nc.createDimension(name, len(values))
                v = nc.createVariable(name, values.dtype, (name,))
                v[:] = values
                v.setncatts(attrs)
                coords.append(name)
            for name, (dims, values, attrs) in template.variables.items():
                _define(nc, name, dims, values, attrs)
            for name in template.coord_names:
                coords.append(name)
        for name in _STRING_VARS:
            v = nc.createVariable(name, str, ("run",))
            v[:] = np.array(["pending" if name == "status" else ""] * n, dtype=object)
        nc["status"].setncatts({"long_name": "outcome of the run: " + ", ".join(STATUSES)})
        nc["message"].setncatts({"long_name": "why a run is not ok, and the warnings it raised "
                                              "(empty for a clean run)"})
        # tell xarray which variables are coordinates
        for name, var in nc.variables.items():
            if name in coords:
                continue
            dims = set(var.dimensions)
            mine = [c for c in coords if c not in nc.dimensions and set(nc[c].dimensions) <= dims]
            if mine:
                var.setncattr("coordinates", " ".join(mine))
        attrs: dict[str, Any] = {
            "title": f"drumsweep sweep {spec.name}",
            "Conventions": "CF-1.8",
            "sweep_name": spec.name,
            "sweep_description": spec.description,
            "sweep_spec": spec.text,
            "sweep_spec_source": spec.source,
            "sweep_spec_hash": spec.hash,
            "sweep_axes": json.dumps([[a.name for a in g] for g in spec.groups]),
            "sweep_plot": json.dumps(spec.plot),
            "n_runs": n,
            "drumsweep_version": __version__,
            "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
            "scene": spec.scene,
            "scene_options": json.dumps(spec.scene_options, sort_keys=True),
            "revolutions": spec.revolutions,
            "record_every_rev": netcdf_attr(spec.record_every_rev),
            "snapshot_every_rev": spec.snapshot_every_rev,
            "defect_tolerance": spec.defect_tolerance,
        }
        attrs.update(param_attrs(const))
        if template is not None:
            attrs.update(template.scene_attrs)
            attrs["sweep_coords_run"] = template.index
        nc.setncatts(attrs)
    finally:
        nc.close()


def _define(nc: netCDF4.Dataset, name: str, dims: tuple[str, ...], values: np.ndarray,
            attrs: dict) -> None:
    """A per-run variable: one chunk per run, zlib for arrays; NaN fill for floats."""
    kind = values.dtype.kind
    if kind == "U":
        v = nc.createVariable(name, str, ("run",) + dims)
    else:
        kw: dict[str, Any] = {}
        if kind == "f":
            kw["fill_value"] = np.array(np.nan, dtype=values.dtype)
        if values.ndim:
            kw.update(zlib=True, complevel=COMPLEVEL, shuffle=True,
                      chunksizes=(1,) + values.shape)
        v = nc.createVariable(name, values.dtype, ("run",) + dims, **kw)
    v.setncatts(attrs)


def _write_rows(nc: netCDF4.Dataset, records: list[RunRecord]) -> None:
    """Write the rows of ``records``; runs of consecutive indices are written per variable
    in one call (netCDF4's Python indexing costs about as much as a small write)."""
    for rec in records:
        for name, (dims, values, attrs) in rec.variables.items():
            if name not in nc.variables:  # e.g. task_time of a failed run in a file without data
                _define(nc, name, dims, values, attrs)
            shape = nc[name].shape[1:]
            if shape != values.shape:
                raise ValueError(f"run {rec.index}: {name} has shape {values.shape}, the file "
                                 f"{shape}: one sweep must have one grid")
    ordered = sorted(records, key=lambda r: r.index)
    start = 0
    while start < len(ordered):
        end = start + 1
        while end < len(ordered) and ordered[end].index == ordered[end - 1].index + 1:
            end += 1
        block = ordered[start:end]
        i0, i1 = block[0].index, block[-1].index + 1
        nc["status"][i0:i1] = np.array([r.status for r in block], dtype=object)
        nc["message"][i0:i1] = np.array([r.message for r in block], dtype=object)
        names = dict.fromkeys(n for r in block for n in r.variables)
        for name in names:
            var = nc[name]
            text = var.dtype is str
            if all(name in r.variables for r in block) and not text:
                var[i0:i1] = np.stack([r.variables[name][1] for r in block])
                continue
            for r in block:  # a variable some runs of the block lack (failed runs)
                if name in r.variables:
                    values = r.variables[name][1]
                    var[r.index] = str(values) if text else values
        start = end


def _canonical_coords(nc: netCDF4.Dataset, records: list[RunRecord]) -> None:
    """Keep the shared coordinates of the lowest run index with data.

    Runs agree on ``time``, ``xi``, ``r``, ``theta`` only to round-off (``xi =
    x / L`` is computed per fill); taking them from one fixed run makes the
    file independent of the order in which runs finish.
    """
    data = sorted((r for r in records if r.has_data), key=lambda r: r.index)
    if not data:
        return
    have = {name: np.asarray(nc[name][:]) for name in data[0].coords}
    for rec in data:
        for name, (_, values, _) in rec.coords.items():
            if have[name].shape != values.shape or not np.allclose(have[name], values, rtol=1e-9,
                                                                   atol=1e-12):
                raise ValueError(f"run {rec.index}: coordinate {name} differs from the file's: "
                                 "one sweep must have one grid")
    first = data[0]
    if first.index < int(nc.getncattr("sweep_coords_run")):
        for name, (_, values, _) in first.coords.items():
            nc[name][:] = values
        nc.setncattr("sweep_coords_run", first.index)


def _has_data(nc: netCDF4.Dataset) -> bool:
    return "time" in nc.dimensions


# ------------------------------------------------------------------ the store
class Store:
    """The output file of one sweep and its journal; use :meth:`open`.

    ``done`` maps every run with a final status to that status; ``todo()``
    lists the others.
    """

    def __init__(self, path: str, spec: SweepSpec, lock_fd: int) -> None:
        self.path = path
        self.spec = spec
        self.journal = path + ".journal"
        self._lock_fd = lock_fd
        self.done: dict[int, str] = {}
        self._unmerged: set[int] = set()
        self._added: dict[int, RunRecord] = {}  # unmerged records of this session (no re-read)
        self._unmerged_data = False  # an unmerged run has data (it can create the file)
        self.commit_time = 0.0  # seconds spent writing the journal and the file

    # ------------------------------------------------------------- opening
    @classmethod
    def open(cls, path: str | os.PathLike, spec: SweepSpec, overwrite: bool = False) -> Store:
        """Check the output, take the lock, and find what is already done.

        Raises
        ------
        OutputError
            When the output exists and belongs to another spec or is not a
            sweep file (unless ``overwrite``), or another sweep is writing it.
        """
        path = os.fspath(path)
        journal = path + ".journal"
        folder = os.path.dirname(os.path.abspath(path))
        if not os.path.isdir(folder):
            raise OutputError(f"output folder {folder!r} of {path!r} does not exist")
        if os.path.isdir(path):
            raise OutputError(f"output {path!r} is a directory")
        new_journal = not os.path.isdir(journal)
        os.makedirs(journal, exist_ok=True)
        lock_fd = os.open(os.path.join(journal, "lock"), os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(lock_fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(lock_fd)
            raise OutputError(f"output {path!r} is being written by another sweep "
                              f"(its journal {journal!r} is locked)") from None
        store = cls(path, spec, lock_fd)
        try:
            if overwrite:
                store._clear()
            store._check_owner()
            store._load_state()
        except BaseException:
            store.release()
            if new_journal:  # refused: leave no trace
                shutil.rmtree(journal, ignore_errors=True)
            raise
        return store

    def _clear(self) -> None:
        if os.path.exists(self.path):
            os.remove(self.path)
        for name in os.listdir(self.journal):
            if name != "lock":
                os.remove(os.path.join(self.journal, name))

    def _check_owner(self) -> None:
        """Refuse an output that another spec (or no sweep) wrote."""
        spec_file = os.path.join(self.journal, "spec.json")
        owner = None
        if os.path.exists(self.path):
            try:
                with netCDF4.Dataset(self.path) as nc:
                    owner = {k: nc.getncattr(k) for k in ("sweep_spec_hash", "drumsweep_version")
                             if k in nc.ncattrs()}
            except OSError as exc:
                raise OutputError(f"output file {self.path!r} exists and is not netCDF ({exc}); "
                                  "pass --overwrite (overwrite=True) to replace it") from None
            if "sweep_spec_hash" not in owner:
                raise OutputError(f"output file {self.path!r} exists and is not a drumsweep sweep; "
                                  "pass --overwrite (overwrite=True) to replace it")
        elif os.path.exists(spec_file):
            with open(spec_file) as fh:
                owner = json.load(fh)
        if owner is None:
            with open(spec_file + ".tmp", "w") as fh:
                json.dump({"sweep_spec_hash": self.spec.hash, "drumsweep_version": __version__}, fh)
            os.replace(spec_file + ".tmp", spec_file)
            return
        if owner["sweep_spec_hash"] != self.spec.hash:
            raise OutputError(
                f"output {self.path!r} holds a sweep of a different specification (hash "
                f"{owner['sweep_spec_hash'][:12]}, this spec {self.spec.hash[:12]}) and cannot be "
                "resumed with it; pass --overwrite (overwrite=True) to start over, or choose "
                "another output file")
        if owner.get("drumsweep_version") != __version__:
            raise OutputError(
                f"output {self.path!r} was written by drumsweep {owner.get('drumsweep_version')}, "
                f"this is {__version__}: results would mix two versions; pass --overwrite "
                "(overwrite=True) to start over")
        if not os.path.exists(spec_file):
            with open(spec_file, "w") as fh:
                json.dump(owner, fh)

    def _load_state(self) -> None:
        if os.path.exists(self.path):
            with netCDF4.Dataset(self.path) as nc:
                status = nc["status"][:]
            self.done = {i: str(s) for i, s in enumerate(status) if s in FINAL_STATUSES}
        for name in sorted(os.listdir(self.journal)):
            full = os.path.join(self.journal, name)
            if name.endswith(".tmp"):  # a write that a kill interrupted
                os.remove(full)
            elif name.startswith("run-") and name.endswith(".pkl"):
                index = int(name[4:-4])
                if index in self.done:  # merged, then killed before the entry was removed
                    os.remove(full)
                    continue
                rec = _read_entry(full)
                self._unmerged.add(index)
                self._unmerged_data |= rec.has_data
                if rec.status in FINAL_STATUSES:
                    self.done[index] = rec.status

    def todo(self) -> list[int]:
        """Runs still to compute (pending or lost), in run order."""
        return [i for i in range(self.spec.n_runs) if self.done.get(i) not in FINAL_STATUSES]

    # ------------------------------------------------------------- writing
    def _entry(self, index: int) -> str:
        return os.path.join(self.journal, f"run-{index:06d}.pkl")

    def add(self, rec: RunRecord) -> None:
        """Commit one finished run to the journal (durable when this returns)."""
        t0 = time.perf_counter()
        _write_entry(self._entry(rec.index), rec)
        self._added[rec.index] = rec
        if rec.status in FINAL_STATUSES:
            self.done[rec.index] = rec.status
        self._unmerged.add(rec.index)
        self._unmerged_data |= rec.has_data
        self.commit_time += time.perf_counter() - t0

    def flush(self, final: bool = False, attrs: dict[str, Any] | None = None) -> bool:
        """Merge the journal into the output file, atomically; False if nothing changed.

        The file is created by the first flush that has a run with data (which
        defines the dimensions), or by the ``final`` one if every run failed.
        ``attrs`` are global attributes to set.
        """
        t0 = time.perf_counter()
        indices = sorted(self._unmerged)
        exists = os.path.exists(self.path)
        if not indices and not (exists and attrs):
            return False
        if not exists and not self._unmerged_data and not final:
            return False  # no run with data yet to define the file's dimensions
        records = [self._added.get(i) or _read_entry(self._entry(i)) for i in indices]
        template = min((r for r in records if r.has_data), key=lambda r: r.index, default=None)
        has_data = False
        if exists:
            with netCDF4.Dataset(self.path) as nc:
                has_data = _has_data(nc)
        tmp = os.path.join(self.journal, "output.nc.tmp")
        if exists and (has_data or template is None):
            shutil.copyfile(self.path, tmp)
        else:  # a new file, or the first data for a file of failed runs only
            if exists:
                records = self._rows(exclude=set(indices)) + records
            _create(tmp, self.spec, template)
        with netCDF4.Dataset(tmp, "r+") as nc:
            _write_rows(nc, records)
            _canonical_coords(nc, records)
            if attrs:
                nc.setncatts({k: netcdf_attr(v) for k, v in attrs.items()})
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, self.path)
        _fsync_dir(os.path.dirname(os.path.abspath(self.path)))
        for i in indices:
            os.remove(self._entry(i))
        self._unmerged.clear()
        self._added.clear()
        self._unmerged_data = False
        self.commit_time += time.perf_counter() - t0
        return True

    def _rows(self, exclude: set[int]) -> list[RunRecord]:
        """The finished rows of a file without data: status, message and per-run scalars."""
        out = []
        with netCDF4.Dataset(self.path) as nc:
            listed = {c for v in nc.variables.values() for c in v.__dict__.get("coordinates", "").split()}
            names = [n for n, v in nc.variables.items() if v.dimensions == ("run",)
                     and n not in _STRING_VARS and n not in nc.dimensions and n not in listed]
            status = nc["status"][:]
            message = nc["message"][:]
            for i, s in enumerate(status):
                if s not in FINAL_STATUSES or i in exclude:
                    continue
                variables = {n: ((), np.asarray(nc[n][i].data if np.ma.isMaskedArray(nc[n][i])
                                                else nc[n][i]),
                                 {k: v for k, v in nc[n].__dict__.items()
                                  if k not in ("_FillValue", "coordinates")})
                             for n in names}
                out.append(RunRecord(i, str(s), str(message[i]), variables))
        return out

    # ------------------------------------------------------------- closing
    def complete(self) -> bool:
        return not self.todo() and not self._unmerged

    def release(self) -> None:
        """Drop the lock; remove the journal when nothing is left in it."""
        if self._lock_fd < 0:
            return
        if self.complete() and os.path.exists(self.path):
            shutil.rmtree(self.journal, ignore_errors=True)
        os.close(self._lock_fd)
        self._lock_fd = -1
