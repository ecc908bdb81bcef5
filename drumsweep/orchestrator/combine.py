"""Sweep files as datasets: a running sweep's output with its parts (:func:`open_sweep`),
and several sweep files as one dataset, the runs of all of them on one ``run`` dimension.

``xarray.open_mfdataset`` over sweep files repeats the run indexes (each file
counts from 0) and keeps the attributes of one file; :func:`combine` numbers
the runs anew, records where each came from, and keeps every file's
attributes (docs/sweeps.md, section "Several sweep files").
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from typing import Any

import numpy as np
import xarray as xr

from ..output import VARIABLES, current_names, param_meta
from ..params import Params
from .schema import fill_value, layout_of
from .spec import growth_map, spec_of
from .storage import unfinished


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.shape(a) == np.shape(b) and bool(np.all(np.asarray(a) == np.asarray(b)))
    return type(a) is type(b) and a == b


def _file_values(values: list[Any]) -> np.ndarray:
    """One value per file as an array: numbers stay numbers, anything else becomes text."""
    if all(np.ndim(v) == 0 and isinstance(v, (int, float, np.number)) for v in values):
        return np.asarray(values)
    return np.array(["" if v is None else str(v) for v in values], dtype=object)


def combine(paths: Iterable[str | os.PathLike], *, chunks: Any = None) -> xr.Dataset:
    """Open several sweep files as one dataset, the runs of all files along ``run``.

    Parameters
    ----------
    paths : sweep files (``drumsweep sweep`` outputs) on the same grid: the same
        ``rev``, ``xi``, ``r``, ``theta`` (and ``snapshot``) coordinates.
    chunks : passed to ``xarray.open_dataset`` (``{}``: dask arrays in the files'
        own chunks; None: numpy arrays read lazily).

    Returns
    -------
    xarray.Dataset with ``run`` numbered 0 .. N-1 in the order of ``paths``;
    the coordinates ``file_index`` (which file, an index into the new dimension
    ``file``, whose coordinate is the path) and ``file_run`` (the run's index in
    its file) on ``run``. Global attributes equal in every file stay global;
    the others become variables ``file_<name>`` on ``file`` (e.g.
    ``file_sweep_spec_hash``, ``file_history``), except a ``Params`` field fixed
    at different values per file (``param_<name>``), which becomes a coordinate
    ``<name>`` on ``run``. The files stay open for lazy reading: close the
    result when done (or use ``with``).

    Raises
    ------
    ValueError
        For no paths, a file that is not a sweep file, or files whose shared
        coordinates differ.

    Examples
    --------
    >>> with drumsweep.combine(["low_fill.nc", "high_fill.nc"]) as ds:
    ...     ds.streak_index.groupby("fill").mean()
    """
    names = [os.fspath(p) for p in paths]
    if not names:
        raise ValueError("paths=[] is invalid: allowed one or more sweep files")
    dsets = [current_names(xr.open_dataset(p, chunks=chunks)) for p in names]
    try:
        return _combine(names, dsets)
    except BaseException:
        for ds in dsets:
            ds.close()
        raise


def _combine(names: list[str], dsets: list[xr.Dataset]) -> xr.Dataset:
    first = dsets[0]
    for name, ds in zip(names, dsets):
        if "sweep_axes" not in ds.attrs or "run" not in ds.dims:
            raise ValueError(f"{name!r} is not a drumsweep sweep file (no run dimension and "
                             "attribute sweep_axes)")
        for dim in ds.dims:
            if dim == "run" or dim not in ds.coords or dim not in first.coords:
                continue
            a, b = first[dim].values, ds[dim].values
            if a.shape != b.shape or not np.allclose(a, b, rtol=1e-9, atol=1e-12):
                raise ValueError(f"{name!r} cannot be combined with {names[0]!r}: coordinate "
                                 f"{dim} differs (one grid for all files)")
    keys = list(dict.fromkeys(k for ds in dsets for k in ds.attrs))
    shared = {k: first.attrs[k] for k in keys
              if all(k in ds.attrs and _same(ds.attrs[k], first.attrs[k]) for ds in dsets)}
    differ = [k for k in keys if k not in shared]
    fields = set(Params.field_names())
    run_params = [k for k in differ if k.startswith("param_") and k[6:] in fields
                  and all(np.ndim(ds.attrs.get(k, 0)) == 0 for ds in dsets)
                  and all(k[6:] not in ds.variables for ds in dsets)]
    parts = []
    for i, ds in enumerate(dsets):
        n = ds.sizes["run"]
        coords = {"file_index": ("run", np.full(n, i), {
                      "units": "1", "long_name": "index of the run's sweep file on dimension file"}),
                  "file_run": ("run", ds["run"].values, {
                      "units": "1", "long_name": "index of the run in its sweep file"})}
        for key in run_params:
            value = ds.attrs.get(key)
            coords[key[6:]] = ("run", np.full(n, np.nan if value is None else value),
                               param_meta(key[6:]))
        parts.append(ds.drop_vars("run").assign_coords(coords))
    out = xr.concat(parts, "run", data_vars="minimal", coords="minimal", compat="override",
                    join="override", combine_attrs="override")
    out = out.assign_coords(
        run=("run", np.arange(out.sizes["run"]), {
            "units": "1", "standard_name": "realization",
            "long_name": "run index over the combined files (file_index, file_run: its origin)"}),
        file=("file", np.array(names, dtype=object), {"long_name": "sweep file"}))
    for key in differ:
        if key in run_params:
            continue
        out[f"file_{key}"] = ("file", _file_values([ds.attrs.get(key) for ds in dsets]),
                              {"long_name": f"global attribute {key} of each sweep file"})
    out.attrs = shared
    out.set_close(lambda: [ds.close() for ds in dsets])
    return out


def _unstacked(part: xr.Dataset) -> xr.Dataset:
    """A part's grouped variables (``storage.part_groups``) as the output's variables."""
    out = part[["status"]]
    for name, var in part.data_vars.items():
        for j, member in enumerate(var.attrs.get("variables", "").split()):
            out[member] = var.isel({var.dims[1]: j}, drop=True).assign_attrs(
                VARIABLES[member].attrs())
    return out.set_coords("x") if "x" in out else out


def open_sweep(path: str | os.PathLike, **kwargs: Any) -> xr.Dataset:
    """A sweep's output as one dataset, with the runs its parts hold that the output does
    not hold yet (a sweep that is running or was stopped); ``kwargs`` go to
    ``xarray.open_dataset``. Without parts this is ``xarray.open_dataset(path)``, with the
    coordinates of files of earlier releases renamed (``output.current_names``)."""
    path = os.fspath(path)
    found = unfinished(path)
    if found is None:
        return current_names(xr.open_dataset(path, **kwargs))
    spec, sweep_id, parts = found
    layout = layout_of(spec)
    pieces = []
    if os.path.exists(path):
        base = current_names(xr.open_dataset(path, **kwargs))
        base = base.isel(run=np.flatnonzero(base["status"].values != "pending"))
        if base.attrs.get("sweep_spec_hash") != spec.hash:  # a sweep that grows
            base = base.assign_coords(run=growth_map(spec_of(path), spec)[base["run"].values])
        pieces.append(base.drop_vars([c for c in base.coords if c in layout.run_coords
                                      and c != "run"]))
    for part in parts:
        ds = xr.open_dataset(part, **kwargs)
        if ds.attrs.get("sweep_id") == sweep_id:
            pieces.append(_unstacked(ds))
    ds = xr.concat(pieces, "run", data_vars="minimal", coords="minimal", compat="override",
                   join="override")
    _, last = np.unique(ds["run"].values[::-1], return_index=True)  # a run's latest result
    ds = ds.isel(run=np.sort(len(ds["run"]) - 1 - last))
    fills = {name: fill_value(name) for name in layout.variables if VARIABLES[name].dtype == "str"}
    ds = ds.reindex(run=np.arange(layout.n_runs), fill_value=fills)
    ds = ds.assign_coords({k: (dims, v, a) for k, (dims, v, a) in layout.run_coords.items()
                           if k != "run"})
    ds.attrs = {**layout.attrs, "sweep_id": sweep_id}
    return ds
