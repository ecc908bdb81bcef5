"""The sweep file format: what the file of a spec holds, from the spec alone (its variables,
the declared outputs of ``drumsweep.output.VARIABLES`` that its runs have, their shapes,
the coordinates and global attributes: :func:`layout_of`), how a batch's runs become one
array per variable (:func:`stack`), and how netCDF files hold runs: the output
(:func:`define`, :func:`copy_runs`) and the parts of finished batches (:func:`write_part`,
:func:`read_rows`). The store (``storage``) decides which file holds what and when."""

from __future__ import annotations

import json
import os
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import netCDF4
import numpy as np

from .._version import __version__
from ..output import (
    COORDS,
    SCALING_NOTE,
    VARIABLES,
    coordinate_values,
    netcdf_attr,
    param_attrs,
    param_meta,
)
from ..provenance import provenance_attrs
from ..scenes import make_scene
from .spec import SweepSpec, axis_values, param_table

#: the format of a sweep file and of its parts (global attribute ``drumsweep_format``)
FORMAT = "drumsweep-sweep-3"
#: a packed fraction: int16 steps of 1/32767 (CF scale_factor), netCDF's default int16 fill
PACKED_SCALE, PACKED_FILL = np.float32(1.0 / 32767), np.int16(netCDF4.default_fillvals["i2"])
#: zlib level of the output's arrays, and of the parts (read once, then removed)
COMPLEVEL, PART_COMPLEVEL = 4, 0
#: uncompressed size [bytes] of the output's chunks along ``run`` at most
CHUNK_BYTES = 1 << 20
#: runs the consolidation assembles in memory at a time (whole chunks of every variable)
BLOCK_RUNS = 256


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
    plan = spec.plan(0)
    models = set(varying.get("model", [const.get("model")]))
    present = {"", "moving"} if "moving" in models else {""}
    if scene.has_bed:
        present.add("bed")
        if plan.n_snapshots:
            present.add("snapshots")
    coords = {"rev": coordinate_values("rev", p, plan.record_every, plan.n_rows),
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


# ------------------------------------------------------- the runs in netCDF files
def _chunk_runs(layout: Layout, name: str, n: int) -> int:
    """Runs per chunk of ``name`` in a file of ``n`` runs: a power of two of at most
    :data:`CHUNK_BYTES`, so that a block of :data:`BLOCK_RUNS` runs is whole chunks."""
    row = int(np.prod(layout.shape(name))) * (2 if VARIABLES[name].packed else 8)
    k = 1 << max(0, int(CHUNK_BYTES // max(row, 1)).bit_length() - 1)
    return max(1, min(n, k, BLOCK_RUNS))


def define(nc: netCDF4.Dataset, layout: Layout, runs: np.ndarray, complevel: int,
            names: Iterable[str], run_coords: bool) -> None:
    """Dimensions, coordinates and (empty) variables of a file of ``runs``; the per-run
    coordinates of the spec with ``run_coords``, else the run indices only (a part)."""
    nc.createDimension("run", len(runs))
    for d, values in layout.coords.items():
        nc.createDimension(d, len(values))
        v = nc.createVariable(d, "f8", (d,))
        v[:] = values
        v.setncatts(COORDS[d].attrs())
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
        dims = ("run", *VARIABLES[name].dims)
        v = _variable(nc, name, name, dims, complevel,
                      (_chunk_runs(layout, name, len(runs)), *layout.shape(name)))
        attrs = VARIABLES[name].attrs()
        mine = [c for c, cdims in coords.items() if c != name and set(cdims) <= set(dims)]
        if mine:  # so that xarray reads them as coordinates
            attrs["coordinates"] = " ".join(mine)
        v.setncatts(attrs)


def _variable(nc: netCDF4.Dataset, name: str, like: str, dims: tuple[str, ...], complevel: int,
              chunks: tuple[int, ...] | None = None) -> netCDF4.Variable:
    """An empty variable ``name`` stored as the declared output ``like`` is: packed fractions
    as int16 with their scale factor, NaN the fill of floats, zlib at ``complevel``."""
    var = VARIABLES[like]
    if var.dtype == "str":
        return nc.createVariable(name, str, dims)
    dtype = "i2" if var.packed else var.dtype
    fill = PACKED_FILL if var.packed else np.nan if dtype.startswith("float") else None
    v = nc.createVariable(name, dtype, dims, fill_value=fill, zlib=complevel > 0,
                          complevel=max(1, complevel), shuffle=complevel > 0, fletcher32=True,
                          chunksizes=chunks)
    if var.packed:
        v.scale_factor = PACKED_SCALE
    return v


def part_groups(names: Iterable[str]) -> dict[str, list[str]]:
    """The variables of a part, grouped by dimensions and type: a part stores each group as
    one variable (``part_<dims>_<type>``, its attribute ``variables`` naming its members),
    so that a batch costs a handful of netCDF variables, not one per output."""
    groups: dict[str, list[str]] = {}
    for name in names:
        var = VARIABLES[name]
        if name != "status":
            kind = "packed" if var.packed else var.dtype
            groups.setdefault("_".join(["part", *var.dims, kind]), []).append(name)
    return groups


def write_part(path: str, layout: Layout, runs: list[int], values: dict[str, np.ndarray],
               sweep_id: str, complevel: int = PART_COMPLEVEL) -> None:
    """A part: the runs of one batch (``stack``'s arrays) as a netCDF file at ``path``: the
    variables ``run`` and ``status``, and one variable per :func:`part_groups` group."""
    with netCDF4.Dataset(path, "w", format="NETCDF4") as nc:
        for d, n in [("run", len(runs)), *layout.sizes.items()]:
            nc.createDimension(d, n)
        nc.createVariable("run", "i8", ("run",))[:] = np.asarray(runs)
        nc.createVariable("status", str, ("run",))[:] = values["status"]
        for group, names in part_groups(values).items():
            var = VARIABLES[names[0]]
            nc.createDimension(f"{group}_var", len(names))
            v = _variable(nc, group, names[0], ("run", f"{group}_var", *var.dims), complevel)
            v.setncattr("variables", " ".join(names))
            _put(v, var.packed, slice(None), np.stack([values[n] for n in names], axis=1))
        nc.setncatts({"drumsweep_format": FORMAT, "sweep_id": sweep_id,
                      "drumsweep_version": __version__})


def _put(v: netCDF4.Variable, packed: bool, rows: slice, a: np.ndarray) -> None:
    """Write ``stack``'s values ``a`` to rows ``rows`` of ``v``."""
    if packed:  # netCDF4 packs; no bed (NaN) is -1, packed to the fill
        v.set_auto_mask(False)
        a = np.where(np.isnan(a), np.float32(-1.0), a)
    v[rows] = a


def output_bytes(path: str, layout: Layout, values: dict[str, np.ndarray] | None = None) -> int:
    """The size of the sweep file of ``layout`` written at ``path`` as a consolidation writes
    it (every run's row, chunks, attributes), with ``stack``'s ``values`` in its first rows
    and the other rows never written (HDF5 allocates no chunk for them)."""
    with netCDF4.Dataset(path, "w", format="NETCDF4") as nc:
        define(nc, layout, np.arange(layout.n_runs), COMPLEVEL, layout.variables, run_coords=True)
        for name, a in (values or {}).items():
            if name in nc.variables:
                _put(nc[name], VARIABLES[name].packed, slice(0, len(a)), a)
        nc.setncatts(layout.attrs)
    return os.path.getsize(path)


def read_rows(nc: netCDF4.Dataset, lo: int, hi: int) -> dict[str, np.ndarray]:
    """The values of rows ``lo`` to ``hi`` of every variable of a sweep file or a part, as
    the file stores them (packed fractions packed; set ``nc.set_auto_maskandscale(False)``
    first for that)."""
    out = {}
    for name, var in nc.variables.items():
        members = var.getncattr("variables").split() if "variables" in var.ncattrs() else None
        if members:
            a = var[lo:hi]
            out.update({m: a[:, j] for j, m in enumerate(members)})
        elif name in VARIABLES and var.dimensions[:1] == ("run",):
            out[name] = var[lo:hi]
    return out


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


def read_index(path: str, run_map: np.ndarray | None = None) -> Source:
    """The runs a file holds and their statuses (rows of a pending run are left out)."""
    with netCDF4.Dataset(path) as nc:
        status = [str(s) for s in nc["status"][:]]
        runs = np.asarray(nc["run"][:], dtype=np.int64)
        native = getattr(nc, "drumsweep_format", None) == FORMAT
    rows = np.array([k for k, s in enumerate(status) if s != "pending"], dtype=np.int64)
    runs = runs[rows] if run_map is None else run_map[runs[rows]]
    return Source(path, runs, rows, [status[k] for k in rows], native)


def _raw_fill(nc: netCDF4.Dataset, name: str) -> Any:
    var = nc[name]
    if var.dtype is str:
        return "pending" if name == "status" else ""
    if "_FillValue" in var.ncattrs():
        return var.getncattr("_FillValue")
    return netCDF4.default_fillvals[np.dtype(var.dtype).str[1:]]


def copy_runs(out: netCDF4.Dataset, sources: list[Source], names: list[str],
               winner: np.ndarray) -> None:
    """Fill the rows of ``out`` from the sources that ``winner`` chose for each run, as
    stored (packed fractions stay packed), in blocks of :data:`BLOCK_RUNS` runs: every
    chunk of the output is written once, whole."""
    n = len(winner)
    fills = {name: _raw_fill(out, name) for name in names}
    for b0 in range(0, n, BLOCK_RUNS):
        b1 = min(n, b0 + BLOCK_RUNS)
        block = {name: np.full((b1 - b0, *out[name].shape[1:]), fills[name],
                               dtype=object if out[name].dtype is str else out[name].dtype)
                 for name in names}
        for k, src in enumerate(sources):
            mine = (winner[src.runs] == k) & (src.runs >= b0) & (src.runs < b1)
            if not mine.any():
                continue
            rows, runs = src.rows[mine], src.runs[mine] - b0
            order = np.argsort(rows)
            rows, runs = rows[order], runs[order]
            cuts = np.flatnonzero(np.diff(rows) != 1) + 1  # contiguous rows read at once
            with netCDF4.Dataset(src.path) as nc:
                nc.set_auto_maskandscale(False)
                for r, d in zip(np.split(rows, cuts), np.split(runs, cuts)):
                    for name, a in read_rows(nc, int(r[0]), int(r[-1]) + 1).items():
                        if name in block:
                            block[name][d] = a
        for name in names:
            out[name][b0:b1] = block[name]
