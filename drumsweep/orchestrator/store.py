"""The sweep's netCDF file, its journal, resume and crash safety.

Layout on disk, for ``-o OUT.nc``:

- ``OUT.nc``: the dataset (dimension ``run`` and the run's own dimensions).
  It is only ever replaced by ``os.replace`` of a complete, closed, fsynced
  file, so at any moment it is either absent, the previous version or the new
  one, never a half-written HDF5 file. Numeric chunks carry HDF5's fletcher32
  checksum and each row a ``run_checksum``, so a resume finds damaged rows,
  rebuilds the file from the intact ones (the damaged file is kept as
  ``OUT.nc.damaged``) and runs the damaged runs again.
- ``OUT.nc.journal/`` (mode 0700): exists while a sweep is incomplete.
  ``spec.json`` (the spec's hash and the sweep id), ``lock`` (an ``flock``
  held by the running sweep), ``merged.nc`` (a hard link to the last
  ``OUT.nc`` this sweep wrote, so a deleted or replaced output loses nothing)
  and the finished runs not yet merged into ``OUT.nc``: one ``batch-FIRST-LAST.batch``
  per batch task (:func:`pack_batch`) or one ``run-NNNNNN.npz`` per run,
  each written to a temporary name and renamed, so an entry is complete or
  absent. An entry holds arrays and JSON text only (no object arrays, nothing is
  unpickled), the sweep id and a checksum; entries that
  this sweep did not write (another owner, another sweep id, a bad name, an
  index that does not match the name, a wrong checksum) are never read as
  data: they are moved to ``set-aside/`` with a warning and their runs run
  again.

A finished run is committed to the journal at once (one small file); the
journal is merged into ``OUT.nc`` by copying it to a temporary file, writing
the new rows there (each run's variables are their own HDF5 chunks, so a row
is written once and nothing else moves), fsyncing and renaming. A SIGKILL at
any point loses only runs that were still computing: entries already renamed
are merged by the next sweep with the same spec, half-written temporaries are
deleted. Only the parent process writes files.
"""

from __future__ import annotations

import dataclasses
import fcntl
import hashlib
import itertools
import json
import os
import re
import shutil
import signal
import stat
import time
import tomllib
import uuid
import warnings
from dataclasses import dataclass, field
from typing import Any

import netCDF4
import numpy as np
from zlib_ng import zlib_ng

from .._version import __version__
from ..output import SCALING_NOTE, netcdf_attr, param_attrs, param_meta
from ..provenance import provenance_attrs
from .chunks import decode, encode
from .spec import SpecError, SweepSpec, _build, growth_map, spec_of

#: per-run status values; the first four are final, "lost" and "pending" run again on resume
STATUSES = ("ok", "error", "nonfinite", "defect", "lost", "pending")
FINAL_STATUSES = STATUSES[:4]
#: per-run timings (they differ between runs of the same point; everything else is bitwise equal)
TIMING_VARS = ("wall_time", "init_time", "compile_time", "cpu_time", "task_time")
#: zlib level of every per-run array (beds, series, profiles)
COMPLEVEL = 4
#: uncompressed size [bytes] of the HDF5 chunks of a finished file's per-run arrays
CHUNK_BYTES = 4_000_000
#: a complete file of one run per chunk (a small sweep, run one run per task) of at most
#: this many runs is rewritten with many runs per chunk (:func:`rechunk`, about 1.6 ms per
#: run in the parent for 0.4 MB runs; it was 4 ms before bed images were copied as stored);
#: larger sweeps run in batches whose workers encode whole chunks
RECHUNK_MAX_RUNS = 2000


def _param_meta(field: str | None) -> dict[str, str]:
    """Attributes of a sweep coordinate: a Params field, or a label (None)."""
    return {"units": "1", "long_name": "label of the run"} if field is None else param_meta(field)


_STRING_VARS = ("status", "message")


class OutputError(ValueError):
    """The output cannot be written or resumed (exists, other spec, in use)."""


class SweepError(RuntimeError):
    """The sweep stopped before every run finished (the cluster did not start, workers kept
    dying, the output changed under it); what had finished is committed."""


class OutputChanged(SweepError):
    """Another process replaced, modified or deleted the output while the sweep wrote it."""


class SweepWarning(UserWarning):
    """Something in the output or its journal was set aside, recovered or restored."""


class EntryError(ValueError):
    """A journal entry that is not a complete entry of this sweep (never read as data)."""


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
    #: the row checksum (:func:`_row_digest`) when the worker computed it, else None
    digest: int | None = None

    @property
    def has_data(self) -> bool:
        """True when the run produced output (it defines the file's dimensions)."""
        return bool(self.coords)


# ---------------------------------------------------------------- the journal
#: the durable steps of a sweep's commit protocol, in the order a finished batch passes them
CRASH_STEPS = ("run_finished", "entry_written", "entry_renamed", "merged", "output_replaced",
               "journal_removed")
_crash_counts: dict[str, int] = {}


def crash_point(step: str) -> None:
    """Fault injection for the crash tests: ``DRUMSWEEP_CRASH_AT="STEP:N"`` kills this
    process with SIGKILL the N-th time it reaches ``step`` (one of :data:`CRASH_STEPS`)."""
    target = os.environ.get("DRUMSWEEP_CRASH_AT")
    if not target:
        return
    name, _, count = target.partition(":")
    if name != step:
        return
    _crash_counts[step] = _crash_counts.get(step, 0) + 1
    if _crash_counts[step] == int(count or 1):
        os.kill(os.getpid(), signal.SIGKILL)


def _fsync_dir(path: str) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


#: the format of a journal entry (a ``.npz`` of arrays and one JSON text, no pickles)
ENTRY_FORMAT = "drumsweep-journal-entry-1"
#: the only names a journal entry can have: ``run-`` and the index with at least 6 digits
_ENTRY_NAME = re.compile(r"run-(\d{6,})\.npz")
#: files of the journal that are not entries
_BOOKKEEPING = ("lock", "spec.json")
MERGED = "merged.nc"
SET_ASIDE = "set-aside"


def _entry_name(index: int) -> str:
    return f"run-{index:06d}.npz"


def _json_value(value: Any) -> Any:
    """An attribute value as JSON: numpy scalars and arrays as numbers and lists."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (np.ndarray, tuple, list)):
        return [_json_value(v) for v in value]
    return value


def _digest(meta: str, arrays: list[np.ndarray]) -> str:
    """sha256 of an entry: its JSON text, then every array's dtype, shape and bytes."""
    h = hashlib.sha256(meta.encode())
    for a in arrays:
        h.update(f"|{a.dtype.str}{a.shape}|".encode())
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def _write_entry(path: str, rec: RunRecord, sweep_id: str, spec_hash: str) -> None:
    """Write a journal entry under a temporary name, then rename it into place.

    The entry is a ``.npz`` (numpy's zip of ``.npy`` arrays, uncompressed):
    ``meta`` (JSON: format, sweep id, spec hash, index, status, message, the
    name, dims and attributes of every array), ``sha256`` (of ``meta`` and the
    arrays) and the arrays ``a0``, ``a1``, ... Not fsynced: a killed process
    loses nothing the kernel already has, and an fsync per run costs more
    parent CPU than a merge (measured); a power cut may lose the last entries,
    never the merged file, which is fsynced.
    """
    items = [("variables", name, var) for name, var in rec.variables.items()]
    items += [("coords", name, var) for name, var in rec.coords.items()]
    arrays = []
    for _, _, (_, values, _) in items:
        a = np.asarray(values)
        arrays.append(a.astype(str) if a.dtype.kind == "O" else a)
    meta = json.dumps({
        "format": ENTRY_FORMAT, "sweep_id": sweep_id, "spec_hash": spec_hash,
        "index": rec.index, "status": rec.status, "message": rec.message,
        "coord_names": list(rec.coord_names),
        "scene_attrs": {k: _json_value(v) for k, v in rec.scene_attrs.items()},
        "arrays": [[kind, name, list(dims), {k: _json_value(v) for k, v in attrs.items()}]
                   for kind, name, (dims, _, attrs) in items],
    }, sort_keys=True)
    members = {f"a{k}": a for k, a in enumerate(arrays)}
    tmp = path + ".tmp"
    with open(tmp, "wb") as fh:
        np.savez(fh, meta=np.array(meta), sha256=np.array(_digest(meta, arrays)), **members)
    os.replace(tmp, path)


def _load_entry(path: str, fmt: str, sweep_id: str, spec_hash: str,
                members: Any) -> tuple[str, dict, list[np.ndarray]]:
    """The JSON text, its table and the arrays of the journal entry ``path`` of format
    ``fmt``, read only if it is a regular file of this user, a ``.npz`` of arrays (a pickle
    is refused unread) of this sweep and spec whose checksum matches; ``members(meta)``
    is the number of arrays it holds.

    Raises
    ------
    EntryError
        For anything else.
    """
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW)
    except OSError as exc:
        raise EntryError(f"cannot be opened ({exc.strerror})") from None
    with os.fdopen(fd, "rb") as fh:
        st = os.fstat(fh.fileno())
        if not stat.S_ISREG(st.st_mode):
            raise EntryError("not a regular file")
        if st.st_uid != os.getuid():
            raise EntryError(f"owned by uid {st.st_uid}, not by this user")
        digest = None
        if fmt == BATCH_FORMAT:  # one read, one checksum over all of it
            text, arrays = _unpack_arrays(fh.read())
            meta = _json_or_none(text)
        else:
            try:
                with np.load(fh, allow_pickle=False) as z:
                    text, digest = str(z["meta"][()]), str(z["sha256"][()])
                    meta = json.loads(text)
                    arrays = [z[f"a{k}"] for k in range(members(meta))]
            except Exception as exc:  # truncated, not a zip, a pickle, a missing member, ...
                raise EntryError(f"damaged or not an entry ({type(exc).__name__}: {exc})") from None
    if not isinstance(meta, dict) or meta.get("format") != fmt:
        raise EntryError("not a drumsweep journal entry" if fmt == ENTRY_FORMAT
                         else "not a drumsweep batch entry")
    if meta.get("sweep_id") != sweep_id or meta.get("spec_hash") != spec_hash:
        raise EntryError(f"written by another sweep (sweep id {str(meta.get('sweep_id'))[:12]!r})")
    if digest is not None and _digest(text, arrays) != digest:
        raise EntryError("damaged (checksum mismatch)")
    if fmt == BATCH_FORMAT:
        try:
            wanted = members(meta)
        except (KeyError, TypeError) as exc:
            raise EntryError(f"malformed ({type(exc).__name__}: {exc})") from None
        if len(arrays) != wanted:
            raise EntryError(f"malformed ({len(arrays)} arrays for {wanted})")
    return text, meta, arrays


def _json_or_none(text: str) -> Any:
    try:
        return json.loads(text)
    except ValueError:
        return None


def _read_entry(path: str, sweep_id: str, spec_hash: str, index: int) -> RunRecord:
    """The run record in the journal entry ``path``, checked before anything is used.

    Raises
    ------
    EntryError
        When the entry is not a regular file of this user, not of the
        entry format (a pickle is refused unread), of another sweep or spec,
        of another index than its name says, or its checksum does not match.
    """
    text, meta, arrays = _load_entry(path, ENTRY_FORMAT, sweep_id, spec_hash,
                                     lambda m: len(m["arrays"]))
    if meta.get("index") != index:
        raise EntryError(f"holds run {meta.get('index')!r}, not run {index}")
    if meta.get("status") not in STATUSES[:-1] or not isinstance(meta.get("message"), str):
        raise EntryError(f"invalid status {meta.get('status')!r}")
    rec = RunRecord(index, meta["status"], meta["message"], {}, {},
                    tuple(meta["coord_names"]), dict(meta["scene_attrs"]))
    for (kind, name, dims, attrs), a in zip(meta["arrays"], arrays):
        getattr(rec, kind)[name] = (tuple(dims), a, attrs)
    return rec


#: the format of a batch entry: the runs of one dask task, stacked, written by the worker
BATCH_FORMAT = "drumsweep-journal-batch-3"
#: the earlier format of a batch entry (an ``.npz``), still read from a journal
BATCH_FORMAT_NPZ = "drumsweep-journal-batch-2"
#: the first bytes of a batch entry of :data:`BATCH_FORMAT`
_BATCH_MAGIC = b"DRUMSWEEP-BATCH\n"
#: the bytes of a batch entry before its JSON text
_BATCH_HEAD = len(_BATCH_MAGIC) + 24
#: the array kinds an entry may hold (no objects: nothing in it is ever unpickled)
_ARRAY_KINDS = "biufU"


class _NpzEntry(EntryError):
    """A batch entry of the earlier format, :data:`BATCH_FORMAT_NPZ`."""


def _pack_arrays(meta: str, arrays: list[np.ndarray]) -> bytes:
    """A batch entry: :data:`_BATCH_MAGIC`, the lengths of its JSON text and of its
    layout (8 bytes each, little-endian), the CRC-32 of everything after the header
    (4 bytes, then 4 zero bytes), then the JSON text ``meta``, the layout (JSON: dtype,
    shape and offset of each array, padded so that the arrays start at a multiple of
    8) and the arrays' bytes, each from a multiple of 8.

    The CRC finds damage (a truncated or changed file) as a sha256 would, at 1/36 of
    its cost (zlib-ng's, on 600 kB); what may be read is guarded by the checks of
    :func:`_load_entry` (owner, format, sweep id), not by the checksum."""
    parts, layout, offset = [], [], 0
    for a in arrays:
        if a.dtype.kind not in _ARRAY_KINDS:
            raise TypeError(f"an entry holds no {a.dtype} array")
        raw = np.ascontiguousarray(a).tobytes()
        layout.append([a.dtype.str, list(a.shape), offset])
        parts += [raw, bytes(-len(raw) % 8)]
        offset += len(raw) + len(parts[-1])
    text = meta.encode()
    table = json.dumps(layout).encode()
    table += b" " * (-(_BATCH_HEAD + len(text) + len(table)) % 8)
    body = b"".join([text, table, *parts])
    return b"".join([_BATCH_MAGIC, len(text).to_bytes(8, "little"),
                     len(table).to_bytes(8, "little"),
                     zlib_ng.crc32(body).to_bytes(4, "little"), bytes(4), body])


def _unpack_arrays(data: bytes) -> tuple[str, list[np.ndarray]]:
    """The JSON text and the arrays of a batch entry :func:`_pack_arrays` made.

    Raises
    ------
    EntryError
        When the bytes are not such an entry or their checksum does not match.
    """
    head = _BATCH_HEAD
    if data.startswith(b"PK\x03\x04"):
        raise _NpzEntry("an .npz")
    if len(data) < head or not data.startswith(_BATCH_MAGIC):
        raise EntryError("not a drumsweep batch entry")
    n_text = int.from_bytes(data[head - 24:head - 16], "little")
    n_table = int.from_bytes(data[head - 16:head - 8], "little")
    body = memoryview(data)[head:]
    if zlib_ng.crc32(body) != int.from_bytes(data[head - 8:head - 4], "little"):
        raise EntryError("damaged (checksum mismatch)")
    start = n_text + n_table
    try:
        text = bytes(body[:n_text]).decode()
        arrays = []
        for dtype, shape, offset in json.loads(bytes(body[n_text:start])):
            dt = np.dtype(str(dtype))
            if dt.kind not in _ARRAY_KINDS:
                raise ValueError(f"an array of dtype {dt}")
            if not all(isinstance(n, int) and n >= 0 for n in shape):
                raise ValueError(f"an array of shape {shape}")
            count = int(np.prod(shape, dtype=np.int64))
            arrays.append(np.frombuffer(body, dt, count, start + int(offset)).reshape(shape))
    except (ValueError, TypeError, UnicodeDecodeError) as exc:
        raise EntryError(f"malformed ({type(exc).__name__}: {exc})") from None
    return text, arrays


#: a batch entry's name: ``batch-`` and its first and last run index (``.npz``: of the
#: earlier format)
_BATCH_NAME = re.compile(r"batch-(\d{6,})-(\d{6,})\.(?:batch|npz)")


def batch_name(indices: list[int]) -> str:
    return f"batch-{min(indices):06d}-{max(indices):06d}.batch"


def _chunked(values: np.ndarray) -> bool:
    """True for a per-run array stored in chunks of several runs (numbers with dimensions)."""
    return values.ndim > 0 and values.dtype.kind in "fiu"


def pack_batch(records: list[RunRecord], sweep_id: str, spec_hash: str, chunk_runs: int = 1,
               n_runs: int | None = None) -> bytes:
    """The journal entry of a batch of finished runs, as bytes (made on the worker).

    Where the batch holds every run of an HDF5 chunk of the file (``chunk_runs``
    runs from a multiple of it; the last chunk ends at ``n_runs``), each per-run
    array of those runs is encoded into that chunk's stored bytes
    (:func:`.chunks.encode`, fill for failed runs), so the parent writes it as it
    is. The rest (scalars, text, coordinates, arrays of runs whose chunk is not
    complete here) is stacked over the runs that have it. Each run's row
    checksum is computed here. The entry holds arrays and one JSON text only, and a
    CRC-32 of both (:func:`_pack_arrays`).
    """
    records = sorted(records, key=lambda r: r.index)
    n_runs = n_runs if n_runs is not None else max(r.index for r in records) + 1
    c = max(1, int(chunk_runs))
    by_chunk: dict[int, list[RunRecord]] = {}
    for r in records:
        by_chunk.setdefault(r.index // c, []).append(r)
    full = {k for k, rs in by_chunk.items() if len(rs) == min(c, n_runs - k * c)}
    blobs: list[bytes] = []  # the encoded chunks, end to end in the first member
    chunk_meta = []
    for k in sorted(full):
        rs = by_chunk[k]
        names: dict[str, tuple] = {}
        for r in rs:
            for name, (dims, values, attrs) in r.variables.items():
                v = np.asarray(values)
                if _chunked(v):
                    names.setdefault(name, (dims, attrs, v.dtype, v.shape))
        for name, (dims, attrs, dtype, shape) in names.items():
            stack = np.full((c,) + tuple(shape), _fill(dtype), dtype=dtype)
            ok = True
            for r in rs:
                if name in r.variables:
                    v = np.asarray(r.variables[name][1])
                    if v.shape != tuple(shape) or v.dtype != dtype:
                        ok = False
                        break
                    stack[r.index - k * c] = v
            if not ok:  # not one grid: left to the rows, where the file refuses it
                continue
            blobs.append(encode(stack, COMPLEVEL))
            chunk_meta.append([name, list(dims), _jsonable(attrs), np.dtype(dtype).str,
                               list(shape), k * c, len(rs), c, len(blobs[-1])])
    arrays: list[np.ndarray] = [np.frombuffer(b"".join(blobs), np.uint8)]
    in_chunks = {(m[0], m[5] // c) for m in chunk_meta}
    data = [r for r in records if r.has_data]
    stacks: dict[tuple[str, str], list[int]] = {}
    for k, r in enumerate(records):
        for name in r.variables:
            if (name, r.index // c) not in in_chunks:
                stacks.setdefault(("variables", name), []).append(k)
        for name in r.coords:
            stacks.setdefault(("coords", name), []).append(k)
    described = []
    scalars = []  # per-run numbers and texts: in the JSON text (exact: floats as repr)
    for (kind, name), rows in stacks.items():
        dims, _, attrs = getattr(records[rows[0]], kind)[name]
        values = [np.asarray(getattr(records[k], kind)[name][1]) for k in rows]
        values = [v.astype(str) if v.dtype.kind == "O" else v for v in values]
        if kind == "variables" and len({v.dtype.str for v in values}) == 1 and all(
                v.ndim == 0 and v.dtype.kind in "fiuU" for v in values):
            scalars.append([name, values[0].dtype.str, _jsonable(attrs),
                            [[k, v.item()] for k, v in zip(rows, values)]])
            continue
        if len({(v.shape, v.dtype.str) for v in values}) > 1:  # not stackable: one per run
            for k, v in zip(rows, values):
                arrays.append(v[None])
                described.append([kind, name, list(dims), _jsonable(attrs), [k]])
            continue
        arrays.append(np.stack(values))
        described.append([kind, name, list(dims), _jsonable(attrs), rows])
    meta = json.dumps({
        "format": BATCH_FORMAT, "sweep_id": sweep_id, "spec_hash": spec_hash,
        "runs": [[r.index, r.status, r.message,
                  _row_digest(r.status, r.message, {n: v[1] for n, v in r.variables.items()})]
                 for r in records],
        "coord_names": list(data[0].coord_names) if data else [],
        "scene_attrs": {k: _json_value(v) for k, v in data[0].scene_attrs.items()} if data else {},
        "chunks": chunk_meta,
        "scalars": scalars,
        "arrays": described,
    }, sort_keys=True)
    return _pack_arrays(meta, arrays)


def _jsonable(attrs: dict) -> dict:
    return {k: _json_value(v) for k, v in attrs.items()}


def _read_batch(path: str, sweep_id: str, spec_hash: str, first: int, last: int,
                n_runs: int) -> tuple[list[RunRecord], list[Chunk]]:
    """The run records and encoded chunks of the batch entry ``path``, checked as
    :func:`_read_entry` checks a run entry; every index must lie in ``first..last`` (its
    name) and the sweep.

    Raises
    ------
    EntryError
        For anything that is not a complete batch entry of this sweep.
    """
    members = (lambda m: 1 + len(m["arrays"]))  # noqa: E731
    try:
        text, meta, arrays = _load_entry(path, BATCH_FORMAT, sweep_id, spec_hash, members)
    except _NpzEntry:  # of the earlier format
        text, meta, arrays = _load_entry(path, BATCH_FORMAT_NPZ, sweep_id, spec_hash, members)
    try:
        runs = [(int(i), str(s), str(m), int(d)) for i, s, m, d in meta["runs"]]
        records = [RunRecord(i, s, m, {}, {}, tuple(meta["coord_names"]),
                             dict(meta["scene_attrs"]), digest=d) for i, s, m, d in runs]
        data, pos, chunks_ = arrays[0].tobytes(), 0, []
        for name, dims, attrs, dtype, shape, c0, count, rows, size in meta["chunks"]:
            chunks_.append(Chunk(str(name), tuple(dims), dict(attrs), np.dtype(dtype),
                                 tuple(shape), int(c0), int(count), int(rows),
                                 data[pos:pos + int(size)]))
            pos += int(size)
        if pos != len(data):
            raise ValueError(f"chunk sizes add up to {pos} bytes, the member has {len(data)}")
        n_chunks = 1
        for name, dtype, attrs, rows in meta["scalars"]:
            for k, value in rows:
                records[k].variables[str(name)] = ((), np.asarray(value, dtype=dtype), attrs)
        for (kind, name, dims, attrs, rows), a in zip(meta["arrays"], arrays[n_chunks:]):
            if len(rows) != len(a):
                raise ValueError(f"{name}: {len(a)} rows for {len(rows)} runs")
            for k, values in zip(rows, a):
                getattr(records[k], kind)[name] = (tuple(dims), values, attrs)
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise EntryError(f"malformed ({type(exc).__name__}: {exc})") from None
    for ch in chunks_:
        if not (first <= ch.first <= last and ch.first + ch.count <= n_runs and ch.count >= 1):
            raise EntryError(f"holds a chunk of runs {ch.first}..{ch.first + ch.count - 1}, "
                             f"outside {first}..{last} of its name")
    for rec in records:
        if not (first <= rec.index <= last and rec.index < n_runs):
            raise EntryError(f"holds run {rec.index}, outside {first}..{last} of its name")
        if rec.status not in FINAL_STATUSES:
            raise EntryError(f"invalid status {rec.status!r}")
    return records, chunks_


# ------------------------------------------------------------- the main file
def _run_of(spec: SweepSpec, point: dict[int, int]) -> int:
    """The run index at ``{group: position}`` (other groups at their first point)."""
    return int(np.ravel_multi_index([point.get(j, 0) for j in range(len(spec.shape))], spec.shape))


def _axis_values(spec: SweepSpec, name: str) -> np.ndarray:
    """The per-run values of the axis ``name`` (C order over the groups, then the scattered
    points), without a loop over runs."""
    for j, group in enumerate(spec.groups):
        for axis in group:
            if axis.name == name:
                k = np.unravel_index(np.arange(spec.n_grid), spec.shape)[j]
                values = np.asarray(axis.values)[k]
                if spec.n_points:
                    values = np.concatenate([values, np.asarray(spec.points[name])])
                return values
    raise KeyError(name)


def param_table(spec: SweepSpec) -> tuple[dict[str, Any], dict[str, list]]:
    """Params fields constant over the sweep, and the per-run values of the others.

    Built without one ``Params`` per run (a 10^6-run grid takes milliseconds):
    each field is probed along every group from run 0, and a field that varies
    along some groups (an axis field, or a field ``Params`` derives from swept
    ones, such as ``d_small`` from ``size_ratio``) is evaluated on the product
    of those groups only and broadcast to the runs. Scattered points (few) are
    evaluated one by one.
    """
    const, varying = _grid_param_table(spec)
    if not spec.n_points:
        return const, varying
    rows = [spec.params(spec.n_grid + k).to_dict() for k in range(spec.n_points)]
    for name in list(const):
        if any(r[name] != const[name] for r in rows):
            varying[name] = [const.pop(name)] * spec.n_grid
    for name in varying:
        varying[name] = list(varying[name]) + [r[name] for r in rows]
    return const, varying


def _grid_param_table(spec: SweepSpec) -> tuple[dict[str, Any], dict[str, list]]:
    """:func:`param_table` of the grid's runs."""
    shape = spec.shape
    base = spec.params(0).to_dict()
    along: dict[str, list[int]] = {name: [] for name in base}
    probes = []  # the fields at every point of group j, the other groups at their first point
    for j, size in enumerate(shape):
        rows = [base] + [spec.params(_run_of(spec, {j: k})).to_dict() for k in range(1, size)]
        probes.append(rows)
        for name in base:
            if any(r[name] != base[name] for r in rows):
                along[name].append(j)
    const = {name: base[name] for name, groups in along.items() if not groups}
    varying: dict[str, list] = {}
    if len(const) < len(base):
        ks = np.unravel_index(np.arange(spec.n_grid), shape)
    for name, groups in along.items():
        if not groups:
            continue
        sizes = [shape[j] for j in groups]
        table = np.empty(int(np.prod(sizes)), dtype=object)
        for flat, combo in enumerate(itertools.product(*map(range, sizes))):
            table[flat] = (probes[groups[0]][combo[0]][name] if len(groups) == 1 else
                           getattr(spec.params(_run_of(spec, dict(zip(groups, combo)))), name))
        varying[name] = table[np.ravel_multi_index([ks[j] for j in groups], sizes)].tolist()
    return const, varying


def _create(path: str, spec: SweepSpec, template: RunRecord | None, chunk_runs: int = 1,
            protos: list[Chunk] = ()) -> None:
    """A new file with every run pending (rows unwritten: HDF5 keeps no chunk for them);
    its per-run arrays are stored ``chunk_runs`` runs per HDF5 chunk. The variables of
    ``template`` and of the encoded chunks ``protos`` are defined."""
    n = spec.n_runs
    const, varying = param_table(spec)
    nc = netCDF4.Dataset(path, "w", format="NETCDF4")
    try:
        nc.setncattr("sweep_chunk_runs", int(chunk_runs))
        nc.createDimension("run", n)
        v = nc.createVariable("run", "i8", ("run",))
        v[:] = np.arange(n)
        v.setncatts({"long_name": "run index (C order over the sweep's axes)", "units": "1",
                     "standard_name": "realization"})
        v = nc.createVariable("on_grid", "i1", ("run",))
        v[:] = (np.arange(n) < spec.n_grid).astype(np.int8)
        v.setncatts({"long_name": "1 for a run of the sweep's grid, 0 for a scattered point "
                                  "(spec key points)", "units": "1"})
        coords = ["run", "on_grid"]
        run_coords: list[str] = []
        for axis in spec.axes:
            values = _axis_values(spec, axis.name)
            meta = _param_meta(axis.field)
            if axis.base is not None:
                meta["long_name"] += f", offset from {netcdf_attr(axis.base)!r}"
            v = nc.createVariable(axis.name, str if values.dtype.kind == "U" else "f8", ("run",))
            v[:] = values.astype(object) if values.dtype.kind == "U" else values
            v.setncatts(meta)
            run_coords.append(axis.name)
        for name, values in varying.items():
            if name in run_coords:
                continue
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
            v.setncatts(_param_meta(name))
            run_coords.append(name)
        coords += run_coords
        if template is not None:
            for name, (dims, values, attrs) in template.coords.items():
                nc.createDimension(name, len(values))
                v = nc.createVariable(name, values.dtype, (name,), fletcher32=True)
                v[:] = values
                v.setncatts(attrs)
                coords.append(name)
            for name, (dims, values, attrs) in template.variables.items():
                _define(nc, name, dims, values, attrs)
            for ch in protos:
                if ch.name not in nc.variables:
                    _define(nc, ch.name, ch.dims, ch, ch.attrs)
            for name in template.coord_names:
                coords.append(name)
        for name in _STRING_VARS:
            v = nc.createVariable(name, str, ("run",))
            v[:] = np.array(["pending" if name == "status" else ""] * n, dtype=object)
        _define_checksum(nc)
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
        attrs: dict[str, Any] = {"title": f"drumsweep sweep {spec.name}"}
        attrs.update(provenance_attrs(f"sweep {spec.name} of {n} runs (sweep_spec_hash "
                                      f"{spec.hash[:12]})"))
        attrs.update({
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
        })
        attrs.update(param_attrs(const))
        if template is not None:
            attrs.update(template.scene_attrs)
            attrs["sweep_coords_run"] = template.index
        nc.setncatts(attrs)
    finally:
        nc.close()


def _define_checksum(nc: netCDF4.Dataset) -> None:
    """The per-run :data:`CHECKSUM_VAR` (int64, netCDF's fill value for runs not written)."""
    v = nc.createVariable(CHECKSUM_VAR, "i8", ("run",), fletcher32=True)
    v.setncatts({"long_name": "checksum of the run's row (first 8 bytes of the sha256 of its "
                              "status, message and data), checked when a damaged file is "
                              "recovered", "units": "1"})


def _chunk_runs(nc: netCDF4.Dataset) -> int:
    """Runs per HDF5 chunk of the file's per-run arrays (1 in files that do not say)."""
    return int(nc.getncattr("sweep_chunk_runs")) if "sweep_chunk_runs" in nc.ncattrs() else 1


def _define(nc: netCDF4.Dataset, name: str, dims: tuple[str, ...], values: np.ndarray,
            attrs: dict) -> None:
    """A per-run variable: zlib for arrays, ``sweep_chunk_runs`` runs per chunk; NaN fill
    for floats; a fletcher32 checksum per chunk for numbers."""
    kind = values.dtype.kind
    if kind == "U":
        v = nc.createVariable(name, str, ("run",) + dims)
    else:  # HDF5's fletcher32 checksum: a damaged row fails to read instead of reading wrong
        kw: dict[str, Any] = {"fletcher32": True}
        if kind == "f":
            kw["fill_value"] = np.array(np.nan, dtype=values.dtype)
        elif "scale_factor" in attrs:  # packed: CF readers mask the fill value
            kw["fill_value"] = np.array(_fill(values.dtype), dtype=values.dtype)
            # float32, as packed (a journal's JSON made it a float): readers unpack to float32
            attrs = {**attrs, "scale_factor": np.float32(attrs["scale_factor"])}
        if values.ndim:
            c = min(_chunk_runs(nc), len(nc.dimensions["run"]))
            kw.update(zlib=True, complevel=COMPLEVEL, shuffle=True,
                      chunksizes=(c,) + tuple(values.shape))
        v = nc.createVariable(name, values.dtype, ("run",) + dims, **kw)
    v.setncatts(attrs)


def chunk_runs_for(spec: SweepSpec) -> int:
    """Runs per HDF5 chunk of a new sweep file: as many as :func:`runs_per_chunk` allows for
    its largest per-run array (the bed, its snapshots or a series), from run 0's plan."""
    from ..runner import plan_run

    kwargs = spec.run_kwargs()
    kwargs.pop("defect_tolerance")
    p = spec.params(0)
    plan = plan_run(p, memory_limit=float("inf"), **kwargs)
    # sized as float32 images (they are stored packed, half that): the chunks, and the
    # batches that follow them, stay as small as load balance wants
    image = p.n_r * p.n_theta * 4
    largest = max(image, plan.n_snapshots * image, plan.n_rows * 8, p.n_x * 8)
    return runs_per_chunk(spec.n_runs, largest)


def runs_per_chunk(n_runs: int, run_bytes: int) -> int:
    """Runs per HDF5 chunk of a finished file's per-run array of ``run_bytes`` per run
    (uncompressed): as many as fit in :data:`CHUNK_BYTES`, at least 1, at most ``n_runs``."""
    return max(1, min(n_runs, CHUNK_BYTES // max(1, run_bytes)))


#: per-run arrays of at least this many bytes per run (bed images) are chunks of their own
#: already: :func:`rechunk` copies their chunks as they are instead of compressing them again
ROW_CHUNK_BYTES = 65_536


def rechunk(path: str) -> None:
    """Rewrite the sweep file ``path`` with :func:`runs_per_chunk` runs per HDF5 chunk.

    While a sweep runs, each run's arrays are their own chunks, so a merge
    writes new chunks and rewrites none. Analysis reads many runs at once
    (``xarray.open_dataset(path, chunks={})`` makes one dask chunk per HDF5
    chunk), so the finished file is rewritten once with many runs per chunk:
    the small per-run arrays (series, profiles). An array of at least
    :data:`ROW_CHUNK_BYTES` per run (a bed image) keeps one run per chunk, a
    chunk large enough to read, and its chunks are copied as stored (h5py),
    not decompressed and compressed again, which was most of the rewrite's
    cost. Values, dtypes, fill values and attributes are copied unchanged; the
    new file replaces ``path`` atomically. A file already chunked so is left as
    it is.
    """
    def target(var: netCDF4.Variable) -> list[int] | None:  # None: not a per-run array
        if var.dimensions[:1] != ("run",) or var.ndim < 2:
            return None
        row = int(np.prod(var.shape[1:])) * var.dtype.itemsize
        runs = 1 if row >= ROW_CHUNK_BYTES else runs_per_chunk(var.shape[0], row)
        return [runs] + list(var.shape[1:])

    with netCDF4.Dataset(path) as nc:
        if all(var.chunking() == target(var) for var in nc.variables.values()
               if target(var) is not None):
            return
    tmp = path + ".rechunk"
    raw = []  # arrays whose chunks are copied as stored
    with netCDF4.Dataset(path) as src, netCDF4.Dataset(tmp, "w", format="NETCDF4") as dst:
        dst.setncatts(src.__dict__)
        for name, dim in src.dimensions.items():
            dst.createDimension(name, len(dim))
        for name, var in src.variables.items():
            attrs = dict(var.__dict__)
            filters = var.filters() or {}
            kw: dict[str, Any] = {"fill_value": attrs.pop("_FillValue", None),
                                  "fletcher32": bool(filters.get("fletcher32"))}
            chunks = target(var)
            copy = chunks is not None and chunks == var.chunking()
            if copy:  # the same chunks and filters: the stored bytes stay valid
                kw.update(zlib=bool(filters.get("zlib")), complevel=filters.get("complevel", 0),
                          shuffle=bool(filters.get("shuffle")), chunksizes=chunks)
            elif chunks is not None:
                kw.update(zlib=True, complevel=COMPLEVEL, shuffle=True, chunksizes=chunks)
            out = dst.createVariable(name, var.datatype, var.dimensions, **kw)
            out.setncatts(attrs)
            if copy:
                raw.append(name)
                continue
            var.set_auto_maskandscale(False)
            out.set_auto_maskandscale(False)
            if var.ndim == 0:
                out.assignValue(var.getValue())
                continue
            step = chunks[0] if chunks is not None else max(1, len(var))
            for i in range(0, len(var), step):
                out[i:i + step] = var[i:i + step]
    if raw:
        import h5py

        with h5py.File(path, "r") as src, h5py.File(tmp, "r+") as dst:
            for name in raw:
                a, b = src[name].id, dst[name].id
                for k in range(a.get_num_chunks()):
                    offset = a.get_chunk_info(k).chunk_offset
                    mask, blob = a.read_direct_chunk(offset)
                    b.write_direct_chunk(offset, blob, mask)
    os.replace(tmp, path)


def _write_rows(nc: netCDF4.Dataset, records: list[RunRecord]) -> None:
    """Write the rows of ``records``; runs of consecutive indices are written per variable
    in one call (netCDF4's Python indexing costs about as much as a small write)."""
    shapes: dict[str, tuple[int, ...]] = {}
    for rec in records:
        for name, (dims, values, attrs) in rec.variables.items():
            if name not in shapes:
                if name not in nc.variables:  # e.g. task_time of a failed run, no data yet
                    _define(nc, name, dims, values, attrs)
                shapes[name] = nc[name].shape[1:]
                _same_dtype(nc[name], name, np.asarray(values).dtype, rec.index)
            if shapes[name] != values.shape:
                raise ValueError(f"run {rec.index}: {name} has shape {values.shape}, the file "
                                 f"{shapes[name]}: one sweep must have one grid")
    if CHECKSUM_VAR not in nc.variables:  # a file written before rows had checksums
        _define_checksum(nc)
    ordered = sorted(records, key=lambda r: r.index)
    variables = nc.variables
    start = 0
    while start < len(ordered):
        end = start + 1
        while end < len(ordered) and ordered[end].index == ordered[end - 1].index + 1:
            end += 1
        block = ordered[start:end]
        i0, i1 = block[0].index, block[-1].index + 1
        nc["status"][i0:i1] = np.array([r.status for r in block], dtype=object)
        nc["message"][i0:i1] = np.array([r.message for r in block], dtype=object)
        nc[CHECKSUM_VAR][i0:i1] = np.array(
            [r.digest if r.digest is not None else
             _row_digest(r.status, r.message, {n: v[1] for n, v in r.variables.items()})
             for r in block], dtype=np.int64)
        names = dict.fromkeys(n for r in block for n in r.variables)
        for name in names:
            var = _raw(variables[name])
            text = var.dtype is str
            if all(name in r.variables for r in block) and not text:
                var[i0:i1] = np.stack([r.variables[name][1] for r in block])
                continue
            for r in block:  # a variable some runs of the block lack (failed runs)
                if name in r.variables:
                    values = r.variables[name][1]
                    var[r.index] = str(values) if text else values
        start = end


@dataclass
class Chunk:
    """One HDF5 chunk of a per-run array, encoded on a worker (:func:`.chunks.encode`):
    ``count`` runs from ``first`` (the rest of the chunk, past the last run, is fill)."""

    name: str
    dims: tuple[str, ...]
    attrs: dict
    dtype: np.dtype
    shape: tuple[int, ...]  # of one run
    first: int
    count: int
    rows: int  # rows encoded: the file's runs per chunk (padded with fill past the last run)
    blob: bytes

    @property
    def ndim(self) -> int:  # so that _define can define the variable from a chunk
        return len(self.shape)


#: per-run images of small-bead fractions (values in [0, 1], NaN = no bed) that a sweep stores
#: packed (CF ``scale_factor``): int16 k >= 0 stands for k / FRACTION_STEPS, netCDF's int16
#: fill value for "no bed"; half a step (1.5e-5) is the largest error, far below the model's
#: discretisation error (docs/sweeps.md, "What a run stores"). Signed, as CF 1.9 wants
#: packed data (its checker refuses unsigned types).
PACKED_FRACTIONS = ("bed", "bed_snapshots")
FRACTION_STEPS = 32767
FRACTION_SCALE = np.float32(1.0 / FRACTION_STEPS)
FRACTION_FILL = np.int16(netCDF4.default_fillvals["i2"])


def pack_fraction(values: Any) -> np.ndarray:
    """A fraction image as the sweep file stores it: ``round(f * FRACTION_STEPS)`` as int16
    (``f`` clipped to [0, 1]); NaN and other non-finite values become the fill value."""
    from ..kernels.image import pack_steps

    a = np.ascontiguousarray(values, dtype=np.float32)
    out = np.empty(a.shape, dtype=np.int16)
    pack_steps(a.reshape(-1), float(FRACTION_STEPS), FRACTION_FILL, out.reshape(-1))
    return out


def unpack_fraction(packed: Any) -> np.ndarray:
    """The float32 fractions of a packed image, as CF readers (xarray) decode them."""
    p = np.asarray(packed)
    return np.where(p == FRACTION_FILL, np.float32(np.nan), p.astype(np.float32) * FRACTION_SCALE)


def packed_attrs(attrs: dict) -> dict:
    """The attributes of a packed fraction image (``attrs`` plus ``scale_factor``)."""
    return {**attrs, "scale_factor": FRACTION_SCALE}


def _raw(var: Any) -> Any:
    """``var`` with netCDF4's packing off: packed images are written and read as stored."""
    var.set_auto_scale(False)
    return var


def _same_dtype(var: Any, name: str, dtype: np.dtype, index: int) -> None:
    if var.dtype is not str and np.dtype(var.dtype) != np.dtype(dtype):
        raise ValueError(f"run {index}: {name} has dtype {np.dtype(dtype)}, the file "
                         f"{np.dtype(var.dtype)}: it was written by another drumsweep version; "
                         "pass --overwrite (overwrite=True) to start it again")


def _fill(dtype: np.dtype) -> Any:
    """The value of a row no run wrote: NaN for floats, netCDF's default fill otherwise."""
    dtype = np.dtype(dtype)
    return np.nan if dtype.kind == "f" else netCDF4.default_fillvals[dtype.str[1:]]


def _place_chunks(nc: netCDF4.Dataset, chunks_: list[Chunk]) -> list[Chunk]:
    """Define the variables of ``chunks_`` if needed; return those whose bytes fit the file's
    chunks (to write with :func:`_write_chunks` once ``nc`` is closed) and write the others'
    values here (a file with another chunk layout)."""
    direct = []
    for ch in chunks_:
        if ch.name not in nc.variables:
            _define(nc, ch.name, ch.dims, ch, ch.attrs)
        var = _raw(nc[ch.name])
        _same_dtype(var, ch.name, ch.dtype, ch.first)
        c = var.chunking()
        f = var.filters() or {}
        fits = (c != "contiguous" and c[0] and ch.first % c[0] == 0 and list(c[1:]) == list(ch.shape)
                and c[0] == ch.rows and np.dtype(var.dtype) == ch.dtype
                and bool(f.get("fletcher32")) and bool(f.get("shuffle")) and bool(f.get("zlib"))
                and f.get("complevel") == COMPLEVEL)
        if fits:
            direct.append(ch)
        else:
            rows = decode(ch.blob, ch.dtype, (ch.rows,) + ch.shape)
            var[ch.first:ch.first + ch.count] = rows[:ch.count]
    return direct


def _write_chunks(path: str, direct: list[Chunk]) -> None:
    """Write encoded chunks into the closed netCDF file ``path`` as they are (h5py)."""
    if not direct:
        return
    import h5py

    with h5py.File(path, "r+") as f:
        ids = {}
        for ch in direct:
            if ch.name not in ids:
                d = f[ch.name]
                ids[ch.name] = (d.id, (0,) * (d.ndim - 1))
            dsid, zeros = ids[ch.name]
            dsid.write_direct_chunk((ch.first, *zeros), ch.blob)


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
    for name, ref in have.items():  # every run at once: one comparison per coordinate
        values = [np.asarray(rec.coords[name][1]) if name in rec.coords else None for rec in data]
        same = [v is not None and v.shape == ref.shape for v in values]
        if all(same):
            close = np.isclose(np.stack(values), ref, rtol=1e-9, atol=1e-12).all(
                axis=tuple(range(1, ref.ndim + 1)))
            same = list(close)
        if not all(same):
            rec = data[same.index(False)]
            raise ValueError(f"run {rec.index}: coordinate {name} differs from the file's: "
                             "one sweep must have one grid")
    first = data[0]
    if first.index < int(nc.getncattr("sweep_coords_run")):
        for name, (_, values, _) in first.coords.items():
            nc[name][:] = values
        nc.setncattr("sweep_coords_run", first.index)


def _has_data(nc: netCDF4.Dataset) -> bool:
    return "time" in nc.dimensions


#: rows read at once when a file is checked or recovered
_READ_BLOCK = 256
#: the per-run variable that holds the checksum of each run's row
CHECKSUM_VAR = "run_checksum"


def _only_fill(a: np.ndarray) -> bool:
    """True when ``a`` holds nothing but netCDF fill values (a row a run never wrote)."""
    kind = a.dtype.kind
    if a.ndim == 0 and kind in "fiu":  # most of a row: a scalar, without a ufunc call
        v = a.item()
        return v != v if kind == "f" else v == netCDF4.default_fillvals[a.dtype.str[1:]]
    if kind == "f":
        return bool(np.isnan(a).all())
    if kind in "iu":
        return bool((a == netCDF4.default_fillvals[a.dtype.str[1:]]).all())
    if kind in "UO":
        return all(str(v) == "" for v in a.ravel())
    return False


def _row_digest(status: str, message: str, values: dict[str, np.ndarray]) -> int:
    """Checksum of one run's row: the first 8 bytes of the sha256 of its status, message and
    every variable that holds data, as an int64.

    Variables holding only fill values are left out on both sides, so the row of
    a failed run (no arrays) read back from the file gives the same checksum;
    so are timings (``*_time``), so the checksum is as reproducible as the data.
    The sha256 of pieces fed one after another is that of their concatenation: short
    pieces are joined and fed at once, arrays as their own buffers (no copy).
    """
    h = hashlib.sha256()
    small = [f"{status}\0{message}\0".encode()]  # short pieces, hashed together
    for name in sorted(values):
        a = np.asarray(values[name])
        if name.endswith("_time") or _only_fill(a):
            continue
        small.append(f"|{name}|{a.dtype.str}|{a.shape}|".encode())
        if a.dtype.kind in "UO":
            small.append(str(a).encode())
        elif a.size <= 64:
            small.append(a.tobytes())
        else:  # an array: its own buffer
            h.update(b"".join(small))
            small = []
            h.update(np.ascontiguousarray(a))
    h.update(b"".join(small))
    return int.from_bytes(h.digest()[:8], "little", signed=True)


def _file_records(path: str, run_coords: set[str], keep: bool = True,
                  exclude: set[int] = frozenset(), sink: Any = None,
                  ) -> tuple[list[RunRecord], set[int], dict]:
    """Read the finished runs of the sweep file ``path``, a block of rows at a time.

    A row is damaged when one of its variables fails to read (HDF5 checksum,
    zlib or HDF error) or its :data:`CHECKSUM_VAR` does not match what it reads.

    Returns
    -------
    records : the finished runs (not in ``exclude``) whose rows read intact, as
        run records (none with ``keep=False``, which only checks the file; none
        with a ``sink``, which is called with each block of them instead).
    damaged : the finished runs whose rows are damaged (every run when the
        status or a shared coordinate cannot be read).
    attrs : the file's global attributes.

    Raises
    ------
    OSError
        When the file does not open as netCDF.
    """
    with netCDF4.Dataset(path) as nc:
        nc.set_auto_maskandscale(False)  # rows as stored (packed images packed)
        n = len(nc.dimensions["run"])
        names = [name for name, v in nc.variables.items() if v.dimensions[:1] == ("run",)
                 and name not in run_coords and name not in _STRING_VARS
                 and name != CHECKSUM_VAR]
        var_dims = {name: nc[name].dimensions[1:] for name in names}
        checked = [*names, *([CHECKSUM_VAR] if CHECKSUM_VAR in nc.variables else [])]
        try:
            attrs = {k: nc.getncattr(k) for k in nc.ncattrs()}
            var_attrs = {name: {k: nc[name].getncattr(k) for k in nc[name].ncattrs()
                                if k not in ("_FillValue", "coordinates")} for name in names}
            listed = {c for v in nc.variables.values()
                      for c in str(v.__dict__.get("coordinates", "")).split()}
            status = [str(s) for s in nc["status"][:]]
            message = [str(m) for m in nc["message"][:]]
            dims = dict.fromkeys(d for name in names for d in var_dims[name])
            coords = {d: ((d,), np.asarray(nc[d][:]),
                          {k: nc[d].getncattr(k) for k in nc[d].ncattrs()})
                      for d in dims if d in nc.variables}
        except Exception:  # any HDF error: no row of the file can be placed
            return [], set(range(n)), {}
        final = [i for i, s in enumerate(status) if s in FINAL_STATUSES and i not in exclude]
        wanted = set(final)
        damaged: set[int] = set()
        records = []
        for b0 in range(0, n, _READ_BLOCK):
            block = [i for i in range(b0, min(n, b0 + _READ_BLOCK)) if i in wanted]
            if not block:
                continue
            rows: dict[int, dict[str, np.ndarray]] = {i: {} for i in block}
            for name in checked:
                var = nc[name]
                try:
                    values = var[b0:b0 + _READ_BLOCK]
                    got = {i: values[i - b0] for i in block}
                except Exception:  # a damaged chunk: find its rows
                    got = {}
                    for i in block:
                        try:
                            got[i] = var[i]
                        except Exception:
                            damaged.add(i)
                for i, v in got.items():
                    rows[i][name] = np.array(v)
            for i in block:
                if i in damaged:
                    continue
                row = rows[i]
                stored = row.pop(CHECKSUM_VAR, None)
                if stored is not None and int(stored) != _row_digest(status[i], message[i], row):
                    damaged.add(i)  # reads, but not what was written (e.g. damaged metadata)
                elif keep:
                    records.append(RunRecord(
                        i, status[i], message[i],
                        {name: (var_dims[name], row[name], var_attrs[name]) for name in names},
                        coords, tuple(name for name in names if name in listed)))
            if sink is not None and records:
                sink(records)
                records = []
    return records, damaged, attrs


def _identity(path: str) -> tuple[int, int, int, int] | None:
    """(device, inode, size, mtime) of ``path``, None when it does not exist."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return None
    return st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns


def _mine(path: str, kind: int = stat.S_IFREG) -> bool:
    """True when ``path`` (not followed if a link) is of ``kind`` and belongs to this user."""
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return False
    return stat.S_IFMT(st.st_mode) == kind and st.st_uid == os.getuid()


def runs_text(indices: list[int], limit: int = 8) -> str:
    """``run 3`` / ``runs 3, 17`` / ``runs 3, 17, ... (+4 more)``."""
    indices = sorted(indices)
    head = ", ".join(map(str, indices[:limit]))
    more = f", ... (+{len(indices) - limit} more)" if len(indices) > limit else ""
    return f"run{'s' if len(indices) > 1 else ''} {head}{more}"


def _unused(path: str) -> str:
    """``path``, or ``path.1``, ``path.2``, ... if it exists."""
    candidate, k = path, 0
    while os.path.lexists(candidate):
        k += 1
        candidate = f"{path}.{k}"
    return candidate


def _warn(text: str) -> None:
    warnings.warn(text, SweepWarning, stacklevel=3)


# ------------------------------------------------------------------ the store
class Store:
    """The output file of one sweep and its journal; use :meth:`open`.

    ``path`` is the resolved output (a symbolic link is followed, so the lock
    and the journal belong to the file it names). ``done`` maps every run with
    a final status to that status; ``todo()`` lists the others. Notes on what
    was set aside, recovered or restored are issued as :class:`SweepWarning`.
    """

    def __init__(self, path: str, spec: SweepSpec, lock_fd: int) -> None:
        self.path = path
        self.spec = spec
        self.journal = path + ".journal"
        self._lock_fd = lock_fd
        self.sweep_id = ""
        self.done: dict[int, str] = {}
        self._unmerged: set[int] = set()
        self._added: dict[int, RunRecord] = {}  # unmerged records (never read twice)
        self._batches: dict[str, list[int]] = {}  # unmerged batch entries not read yet
        self._chunks: list[Chunk] = []  # encoded chunks of unmerged runs, read from entries
        self._entry_files: set[str] = set()  # journal entries to remove after the next merge
        self._unmerged_data = False  # an unmerged run has data (it can create the file)
        self._identity: tuple | None = None  # the output as this store last wrote or found it
        self._damaged = False  # the output is this sweep's but does not open
        self._hard_links = True  # the file system keeps merged.nc as a hard link
        self._run_coords: set[str] | None = None
        self._grow: tuple[SweepSpec, np.ndarray] | None = None  # (stored spec, its runs' rows)
        self.grown: tuple[int, int] | None = None  # (runs before, after) when opening grew it
        #: runs per HDF5 chunk of the file's per-run arrays (its own, or for a new file
        #: :func:`chunk_runs_for`); batches are aligned to these chunks
        self.chunk_runs = 1
        self.commit_time = 0.0  # seconds spent writing the journal and the file

    # ------------------------------------------------------------- opening
    @classmethod
    def open(cls, path: str | os.PathLike, spec: SweepSpec, overwrite: bool = False) -> Store:
        """Check the output, take the lock, and find what is already done.

        Raises
        ------
        OutputError
            When the output exists and belongs to another spec or is not a
            sweep file (unless ``overwrite``), another sweep is writing it, or
            its journal is not this user's folder.
        """
        path = os.path.realpath(os.fspath(path))
        journal = path + ".journal"
        folder = os.path.dirname(path)
        if not os.path.isdir(folder):
            raise OutputError(f"output folder {folder!r} of {path!r} does not exist")
        if os.path.isdir(path):
            raise OutputError(f"output {path!r} is a directory")
        if os.path.lexists(journal) and not _mine(journal, stat.S_IFDIR):
            raise OutputError(f"{journal!r} is not a journal folder of this user (a file, a link "
                              "or another user's folder); nothing in it is read: move it away "
                              "or choose another output")
        try:
            os.makedirs(journal, mode=0o700, exist_ok=True)
            lock_fd = os.open(os.path.join(journal, "lock"),
                              os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o600)
        except OSError as exc:
            raise OutputError(f"cannot create the journal {journal!r}: {exc.strerror}") from None
        try:
            fcntl.flock(lock_fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(lock_fd)
            raise OutputError(f"output {path!r} is being written by another sweep "
                              f"(its journal {journal!r} is locked)") from None
        store = cls(path, spec, lock_fd)
        try:
            store.chunk_runs = chunk_runs_for(spec)
            if overwrite:
                store._clear()
            store._check_owner()
            store._load_state()
            if store._identity is not None:  # batches follow the file's own chunks
                with netCDF4.Dataset(store.path) as nc:
                    store.chunk_runs = _chunk_runs(nc)
        except BaseException:
            store.release()
            raise
        return store

    def _clear(self) -> None:
        if os.path.lexists(self.path):
            os.remove(self.path)
        for name in os.listdir(self.journal):
            full = os.path.join(self.journal, name)
            if name == "lock":
                continue
            if _mine(full, stat.S_IFDIR):
                shutil.rmtree(full)
            else:
                os.remove(full)

    def _entries(self) -> list[str]:
        return [n for n in os.listdir(self.journal)
                if _ENTRY_NAME.fullmatch(n) or _BATCH_NAME.fullmatch(n)]

    def _finished(self) -> str:
        """How many finished runs the output and its journal hold, for messages."""
        n = len(self._entries())
        try:
            with netCDF4.Dataset(self.path) as nc:
                n += sum(str(s) in FINAL_STATUSES for s in nc["status"][:])
        except Exception:  # absent or unreadable: count the journal only
            pass
        return f"{n} finished run{'s' if n != 1 else ''}"

    def _spec_json(self) -> dict | None:
        """The journal's ``spec.json`` if it is this user's and well formed, else None."""
        spec_file = os.path.join(self.journal, "spec.json")
        if not _mine(spec_file):
            return None
        try:
            with open(spec_file) as fh:
                info = json.load(fh)
        except (OSError, ValueError):
            return None
        keys = ("sweep_spec_hash", "drumsweep_version", "sweep_id")
        if not isinstance(info, dict) or not all(isinstance(info.get(k), str) for k in keys):
            return None
        return {k: info[k] for k in keys}

    def _merged_is_mine(self) -> bool:
        return _mine(os.path.join(self.journal, MERGED))

    def _check_owner(self) -> None:
        """Refuse an output that another spec (or no sweep) wrote; restore a deleted output
        from ``merged.nc``; settle the sweep id and write ``spec.json``."""
        info = self._spec_json()
        merged = os.path.join(self.journal, MERGED)
        if not os.path.lexists(self.path) and self._merged_is_mine():
            os.link(merged, self.path)
            _warn(f"output {self.path!r} was missing; restored from its journal ({merged})")
        kept = (f"; this sweep's finished runs are kept in {merged}: move {self.path!r} away and "
                "run the same command to resume them" if self._merged_is_mine() else "")
        owner = None
        unpacked: list[tuple[str, np.dtype]] = []  # fraction images stored unpacked (older files)
        if os.path.exists(self.path):
            try:
                with netCDF4.Dataset(self.path) as nc:
                    owner = {k: str(nc.getncattr(k)) for k in
                             ("sweep_spec_hash", "drumsweep_version", "sweep_id")
                             if k in nc.ncattrs()}
                    unpacked = [(n, np.dtype(nc[n].dtype)) for n in PACKED_FRACTIONS
                                if n in nc.variables and nc[n].dtype != FRACTION_FILL.dtype]
            except Exception as exc:  # not netCDF, or an HDF error in its header
                if info is not None and self._merged_is_mine() and os.path.samefile(merged,
                                                                                    self.path):
                    self._damaged = True  # this sweep's own file: recovered in _load_state
                    owner = info
                else:
                    raise OutputError(
                        f"output file {self.path!r} exists and cannot be read as netCDF ({exc})"
                        f"{kept}; it is left as it is: move it away, or pass --overwrite "
                        "(overwrite=True), which deletes it") from None
            else:
                if "sweep_spec_hash" not in owner:
                    raise OutputError(
                        f"output file {self.path!r} exists and is not a drumsweep sweep{kept}; "
                        "pass --overwrite (overwrite=True), which deletes it, to replace it")
                self._identity = _identity(self.path)
        elif info is not None and self._entries():
            owner = info
        if owner is None:  # a new sweep (a journal without entries or file holds nothing)
            self.sweep_id = uuid.uuid4().hex
        else:
            if owner.get("drumsweep_version") != __version__:
                raise OutputError(
                    f"output {self.path!r} was written by drumsweep "
                    f"{owner.get('drumsweep_version')}, this is {__version__}: results would mix "
                    "two versions; choose another output file, or pass --overwrite "
                    f"(overwrite=True), which deletes its {self._finished()}")
            if unpacked:
                name, dtype = unpacked[0]
                raise OutputError(
                    f"output {self.path!r} stores {name} as {dtype}, as drumsweep did before "
                    "bed images were packed (int16, docs/sweeps.md): results would mix two "
                    "formats; choose another output file, or pass --overwrite "
                    f"(overwrite=True), which deletes its {self._finished()}")
            if owner["sweep_spec_hash"] != self.spec.hash:
                reason = self._plan_growth(owner)
                if reason is not None:
                    raise OutputError(
                        f"output {self.path!r} holds a sweep of a different specification "
                        f"(hash {owner['sweep_spec_hash'][:12]}, this spec "
                        f"{self.spec.hash[:12]}) that this one cannot resume or grow: "
                        f"{reason}{kept}; choose another output file, or pass --overwrite "
                        f"(overwrite=True), which deletes its {self._finished()}")
            same = info is not None and info["sweep_spec_hash"] == self.spec.hash
            self.sweep_id = owner.get("sweep_id") or (info["sweep_id"] if same else "") \
                or uuid.uuid4().hex
        if self._grow is None:
            self._write_spec_json(info)

    def _write_spec_json(self, info: dict | None) -> None:
        """Record this sweep's spec (hash, text) and id in the journal."""
        mine = {"sweep_spec_hash": self.spec.hash, "drumsweep_version": __version__,
                "sweep_id": self.sweep_id}
        if info != mine or not self._spec_text_stored():
            spec_file = os.path.join(self.journal, "spec.json")
            with open(spec_file + ".tmp", "w") as fh:
                json.dump({**mine, "spec_text": self.spec.text, "spec_source": self.spec.source,
                           "spec_name": self.spec.name}, fh)
            os.replace(spec_file + ".tmp", spec_file)

    def _spec_text_stored(self) -> bool:
        try:
            with open(os.path.join(self.journal, "spec.json")) as fh:
                return isinstance(json.load(fh).get("spec_text"), str)
        except (OSError, ValueError, AttributeError):
            return False

    def _stored_spec(self) -> SweepSpec | None:
        """The spec the output (or, without one, the journal) was written for."""
        if self._identity is not None:
            return spec_of(self.path)
        try:
            with open(os.path.join(self.journal, "spec.json")) as fh:
                info = json.load(fh)
            text, source, name = info["spec_text"], info["spec_source"], info["spec_name"]
        except (OSError, ValueError, KeyError, TypeError):
            return None
        raw = json.loads(text) if text.lstrip().startswith("{") else tomllib.loads(text)
        return _build(raw, source, text, name)

    def _plan_growth(self, owner: dict) -> str | None:
        """Check that this spec extends the stored one; None when it does (the output is
        grown by :meth:`_grow_output`), else the reason why not."""
        if self._damaged:
            return "the output is damaged: resume it with its own spec first"
        try:
            old = self._stored_spec()
            if old is None:
                return "its spec is not stored in the journal"
            if old.hash != owner["sweep_spec_hash"]:
                return "its stored spec does not match its hash"
            self._grow = (old, growth_map(old, self.spec))
        except (SpecError, tomllib.TOMLDecodeError, ValueError) as exc:
            return str(exc)
        return None

    def _grow_output(self) -> None:
        """Grow the stored sweep into this spec's: merge the old journal into the old
        file, then rewrite it with every stored run in its new row (atomically)."""
        old, where = self._grow
        self._grow = None
        new = self.spec
        self.spec, self._run_coords = old, None
        self._load_state()
        self.flush(final=True)
        self.spec, self._run_coords = new, None
        if self._identity is not None:
            tmp = os.path.join(self.journal, "output.nc.tmp")
            done: dict[int, str] = {}
            out: list[netCDF4.Dataset] = []

            def sink(block: list[RunRecord]) -> None:
                moved = [dataclasses.replace(r, index=int(where[r.index])) for r in block]
                if not out:
                    _create(tmp, new, moved[0], self.chunk_runs)
                    out.append(netCDF4.Dataset(tmp, "r+"))
                _write_rows(out[0], moved)
                _canonical_coords(out[0], moved)
                done.update({r.index: r.status for r in moved})

            old_coords = {"run", "on_grid"} | {a.name for a in old.axes} | set(param_table(old)[1])
            try:
                _, damaged, _ = _file_records(self.path, old_coords, sink=sink)
                if out:
                    out[0].setncattr("sweep_id", self.sweep_id)
            finally:
                if out:
                    out[0].close()
            if damaged:
                raise OutputError(f"output {self.path!r} has {len(damaged)} damaged rows "
                                  f"({runs_text(list(damaged))}): resume it with its own spec "
                                  "first, which recovers them")
            if out:
                os.chmod(tmp, stat.S_IMODE(os.stat(self.path).st_mode))
                with open(tmp, "rb+") as fh:
                    os.fsync(fh.fileno())
                self._install(tmp)
            self.done = done
        self.grown = (old.n_runs, new.n_runs)
        self._write_spec_json(None)

    def _coords_of_runs(self) -> set[str]:
        """Names of the per-run coordinates the spec defines (axes, varying fields)."""
        if self._run_coords is None:
            self._run_coords = ({"run", "on_grid"} | {a.name for a in self.spec.axes}
                                | set(param_table(self.spec)[1]))
        return self._run_coords

    def _load_state(self) -> None:
        if self._grow is not None:
            self._grow_output()
            return
        if self._damaged:
            self._recover()
        elif self._identity is not None:
            try:
                with netCDF4.Dataset(self.path) as nc:
                    status = [str(s) for s in nc["status"][:]]
            except Exception:  # an HDF error in the status: check every row
                status = []
            self.done = {i: s for i, s in enumerate(status) if s in FINAL_STATUSES}
            if len(self.done) < self.spec.n_runs or self._entries():  # resuming: check the rows
                try:
                    _, damaged, _ = _file_records(self.path, self._coords_of_runs(), keep=False)
                except Exception:  # an HDF error in the file's metadata
                    damaged = {-1}
                if damaged or not status:
                    self._recover()
        self._read_journal()

    def _read_journal(self) -> None:
        """Take every valid entry of this sweep; set the others aside (never read as data)."""
        refused: list[tuple[str, str]] = []
        for name in sorted(os.listdir(self.journal)):
            if name in _BOOKKEEPING or name in (MERGED, SET_ASIDE):
                continue
            full = os.path.join(self.journal, name)
            batch = _BATCH_NAME.fullmatch(name)
            if batch and _mine(full):
                first, last = int(batch[1]), int(batch[2])
                try:
                    recs = _read_batch(full, self.sweep_id, self.spec.hash, first, last,
                                       self.spec.n_runs)
                except EntryError as exc:
                    refused.append((name, str(exc)))
                    continue
                recs, chunks_ = recs
                kept = False
                for rec in recs:
                    if rec.index not in self.done or rec.index in self._unmerged:
                        self._keep(rec)
                        kept = True
                if kept:
                    self._chunks.extend(chunks_)
                self._entry_files.add(full)
                continue
            match = _ENTRY_NAME.fullmatch(name)
            index = int(match[1]) if match else -1
            if not _mine(full):
                st = os.lstat(full)
                refused.append((name, f"owned by uid {st.st_uid}" if st.st_uid != os.getuid()
                                else "not a regular file"))
            elif name.endswith(".tmp"):  # a write that a kill interrupted
                os.remove(full)
            elif not match or name != _entry_name(index) or index >= self.spec.n_runs:
                refused.append((name, "not a journal entry name"))
            elif index in self.done:  # merged, then killed before the entry was removed
                os.remove(full)
            else:
                try:
                    rec = _read_entry(full, self.sweep_id, self.spec.hash, index)
                except EntryError as exc:
                    refused.append((name, str(exc)))
                else:
                    self._keep(rec, full)
        if refused:
            self._set_aside(refused)

    def _set_aside(self, refused: list[tuple[str, str]]) -> None:
        folder = os.path.join(self.journal, SET_ASIDE)
        if not os.path.lexists(folder):
            os.mkdir(folder, 0o700)
        where = "left in place"
        if _mine(folder, stat.S_IFDIR):
            where = f"moved to {folder}"
            for name, _ in refused:
                try:
                    os.replace(os.path.join(self.journal, name), os.path.join(folder, name))
                except OSError:
                    where = f"moved to {folder} where possible"
        listed = "; ".join(f"{name}: {why}" for name, why in refused[:5])
        more = f"; and {len(refused) - 5} more" if len(refused) > 5 else ""
        _warn(f"{len(refused)} file(s) in the journal {self.journal} are not entries of this sweep "
              f"and were not read ({listed}{more}); {where}; their runs run again")

    def _recover(self) -> None:
        """Rebuild a damaged output from the rows that still read; keep the damaged file."""
        try:
            records, damaged, attrs = _file_records(self.path, self._coords_of_runs())
        except Exception:  # not even the header reads
            records, damaged, attrs = [], None, {}
        aside = _unused(self.path + ".damaged")
        os.rename(self.path, aside)
        merged = os.path.join(self.journal, MERGED)
        if os.path.lexists(merged):
            os.remove(merged)
        self._identity = None
        self.done = {}
        if records:
            tmp = os.path.join(self.journal, "output.nc.tmp")
            template = min((r for r in records if r.has_data), key=lambda r: r.index, default=None)
            _create(tmp, self.spec, template, self.chunk_runs)
            with netCDF4.Dataset(tmp, "r+") as nc:
                _write_rows(nc, records)
                _canonical_coords(nc, records)
                nc.setncatts(attrs)
            os.chmod(tmp, stat.S_IMODE(os.stat(aside).st_mode))
            self._install(tmp)
            self.done = {r.index: r.status for r in records}
        if damaged is None:
            lost = "the file does not open: every run runs again"
        elif damaged:
            lost = f"{len(damaged)} could not be read and run again ({runs_text(list(damaged))})"
        else:
            lost = "none lost"
        _warn(f"output {self.path!r} was damaged: {len(records)} finished runs recovered, {lost}; "
              f"the damaged file is kept as {aside}")

    def _keep(self, rec: RunRecord, path: str | None = None) -> None:
        """Take an unmerged record (from the entry ``path``); a "lost" record never
        replaces a finished one."""
        if path is not None:
            self._entry_files.add(path)
        if rec.status not in FINAL_STATUSES and rec.index in self.done:
            return
        self._added[rec.index] = rec
        if rec.status in FINAL_STATUSES:
            self.done[rec.index] = rec.status
        self._unmerged.add(rec.index)
        self._unmerged_data |= rec.has_data

    def has_file(self) -> bool:
        """True when the output file exists (its chunk layout is then fixed)."""
        return self._identity is not None

    def todo(self) -> list[int]:
        """Runs still to compute (pending or lost), in run order."""
        return [i for i in range(self.spec.n_runs) if self.done.get(i) not in FINAL_STATUSES]

    # ------------------------------------------------------------- writing
    def _entry(self, index: int) -> str:
        return os.path.join(self.journal, _entry_name(index))

    def add(self, rec: RunRecord) -> None:
        """Commit one finished run to the journal (durable when this returns)."""
        t0 = time.perf_counter()
        path = self._entry(rec.index)
        _write_entry(path, rec, self.sweep_id, self.spec.hash)
        self._keep(rec, path)
        self.commit_time += time.perf_counter() - t0

    def add_batch(self, indices: list[int], statuses: list[str], blob: bytes,
                  has_data: bool) -> None:
        """Commit a batch entry a worker packed (:func:`pack_batch`) to the journal.

        The parent writes the bytes as they came and reads them only when it
        merges; this is all a finished run costs it until then.
        """
        t0 = time.perf_counter()
        path = os.path.join(self.journal, batch_name(indices))
        tmp = path + ".tmp"
        with open(tmp, "wb") as fh:
            fh.write(blob)
        crash_point("entry_written")
        os.replace(tmp, path)
        crash_point("entry_renamed")
        self._batches[path] = list(indices)
        self._entry_files.add(path)
        for i, status in zip(indices, statuses):
            self.done[i] = status
            self._added.pop(i, None)  # a "lost" record of an earlier try
        self._unmerged.update(indices)
        self._unmerged_data |= has_data
        self.commit_time += time.perf_counter() - t0

    def _load_batches(self) -> None:
        """Read the batch entries of this session into records (for a merge)."""
        for path, indices in list(self._batches.items()):
            first, last = min(indices), max(indices)
            recs, chunks_ = _read_batch(path, self.sweep_id, self.spec.hash, first, last,
                                        self.spec.n_runs)
            for rec in recs:
                self._added[rec.index] = rec
            self._chunks.extend(chunks_)
            del self._batches[path]

    def check_output(self) -> None:
        """Make sure the output is the file this sweep last wrote; restore it if deleted.

        Raises
        ------
        OutputChanged
            When another process created, replaced or modified the output.
        """
        now = _identity(self.path)
        if now == self._identity:
            return
        merged = os.path.join(self.journal, MERGED)
        if now is None and self._merged_is_mine() and _identity(merged) == self._identity:
            os.link(merged, self.path)
            _warn(f"output {self.path!r} was deleted while the sweep was writing it; restored "
                  f"from its journal ({merged})")
            return
        if now is None:
            raise OutputChanged(
                f"output {self.path!r} was deleted while the sweep was writing it (this file "
                f"system keeps no copy); the runs not yet merged are in {self.journal}: run the "
                "same command to resume, the deleted runs run again")
        kept = (f"this sweep's merged runs are kept in {merged}, the others in {self.journal}"
                if self._identity is not None and self._merged_is_mine()
                else f"this sweep's runs are in {self.journal}")
        raise OutputChanged(
            f"output {self.path!r} was {'replaced or modified' if self._identity else 'created'} "
            f"by another process while the sweep was writing it; {kept}: move the other file "
            "away and run the same command to resume")

    def _install(self, tmp: str) -> None:
        """Rename the complete, fsynced ``tmp`` over the output; keep a hard link in the journal."""
        merged = os.path.join(self.journal, MERGED)
        link = merged + ".tmp"
        linked = False
        if self._hard_links:
            try:
                if os.path.lexists(link):
                    os.remove(link)
                os.link(tmp, link)
                linked = True
            except OSError:  # a file system without hard links: no copy is kept
                self._hard_links = False
        os.replace(tmp, self.path)
        if linked:
            os.replace(link, merged)
        _fsync_dir(os.path.dirname(self.path))
        self._identity = _identity(self.path)

    def flush(self, final: bool = False, attrs: dict[str, Any] | None = None) -> bool:
        """Merge the journal into the output file, atomically; False if nothing changed.

        The file is created by the first flush that has a run with data (which
        defines the dimensions), or by the ``final`` one if every run failed.
        ``attrs`` are global attributes to set. The file keeps its mode.

        Raises
        ------
        OutputChanged
            When another process replaced the output (see :meth:`check_output`).
        OutputError
            When the netCDF library fails on the file (a damaged output); the
            runs stay in the journal, and the next open recovers the file.
        """
        t0 = time.perf_counter()
        self.check_output()
        indices = sorted(self._unmerged)
        exists = self._identity is not None
        if not indices and not (exists and attrs):
            return False
        if not exists and not self._unmerged_data and not final:
            return False  # no run with data yet to define the file's dimensions
        try:
            self._load_batches()
        except EntryError as exc:  # this session's own entry: the disk changed under it
            raise OutputError(f"a journal entry of this sweep in {self.journal} cannot be read "
                              f"back ({exc}); run the same command to resume, which sets it "
                              "aside and runs its runs again") from None
        records = [self._added[i] for i in indices]
        template = min((r for r in records if r.has_data), key=lambda r: r.index, default=None)
        tmp = os.path.join(self.journal, "output.nc.tmp")
        try:
            has_data = False
            if exists:
                with netCDF4.Dataset(self.path) as nc:
                    has_data = _has_data(nc)
            if exists and (has_data or template is None):
                shutil.copyfile(self.path, tmp)
            else:  # a new file, or the first data for a file of failed runs only
                if exists:
                    old, _, _ = _file_records(self.path, self._coords_of_runs(),
                                              exclude=set(indices))
                    records = old + records
                _create(tmp, self.spec, template, self.chunk_runs, self._chunks)
            with netCDF4.Dataset(tmp, "r+") as nc:
                direct = _place_chunks(nc, self._chunks)
                _write_rows(nc, records)
                _canonical_coords(nc, records)
                nc.setncattr("sweep_id", self.sweep_id)
                if attrs:
                    nc.setncatts({k: netcdf_attr(v) for k, v in attrs.items()})
            _write_chunks(tmp, direct)
            if (not self.todo() and self.chunk_runs == 1 and self.spec.n_runs > 1
                    and self.spec.n_runs <= RECHUNK_MAX_RUNS):
                rechunk(tmp)  # a small sweep of one run per task: many runs per chunk at last
        except (RuntimeError, OSError) as exc:
            if isinstance(exc, OSError) and (exc.errno or 0) > 0:
                raise  # the system's errors (no space, no permission) as they are
            raise OutputError(
                f"merging the journal into {self.path!r} failed ({type(exc).__name__}: {exc}); "
                "the runs not merged stay in the journal: run the same command to check the file "
                "and recover its readable runs") from None
        if exists:
            os.chmod(tmp, stat.S_IMODE(os.stat(self.path).st_mode))
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        crash_point("merged")
        self._install(tmp)
        crash_point("output_replaced")
        for path in self._entry_files:
            if os.path.lexists(path):
                os.remove(path)
        self._entry_files.clear()
        self._unmerged.clear()
        self._added.clear()
        self._chunks.clear()
        self._unmerged_data = False
        self.commit_time += time.perf_counter() - t0
        return True

    # ------------------------------------------------------------- closing
    def complete(self) -> bool:
        return not self.todo() and not self._unmerged

    def _journal_holds_nothing(self) -> bool:
        """True when removing the journal loses nothing: no entry and no merged copy that the
        output does not also hold."""
        merged = os.path.join(self.journal, MERGED)
        for name in os.listdir(self.journal):
            if name in _BOOKKEEPING or name == SET_ASIDE or name.endswith(".tmp"):
                continue
            if name == MERGED and os.path.exists(self.path) and os.path.samefile(merged,
                                                                                 self.path):
                continue
            return False
        return True

    def release(self) -> None:
        """Drop the lock; remove the journal when the sweep is complete or it holds nothing."""
        if self._lock_fd < 0:
            return
        try:
            if (self.complete() and os.path.exists(self.path)) or self._journal_holds_nothing():
                shutil.rmtree(self.journal, ignore_errors=True)
                crash_point("journal_removed")
        finally:
            os.close(self._lock_fd)
            self._lock_fd = -1
