"""Finished sweep files as datasets; nothing here runs a sweep.

A sweep file keeps one ``run`` dimension (netCDF has no MultiIndex) with every
swept axis as a coordinate on ``run``; the global attribute ``sweep_axes``
lists the axis groups (a group is one axis, or several zipped ones). Here:
from that flat dimension to a grid (:func:`grid`), to one run, to a slice; and
several files as one dataset (:func:`combine`: ``xarray.open_mfdataset`` would
repeat the run indexes and keep one file's attributes).
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np
import pandas as pd
import xarray as xr

from .inputs import nearest_value
from .output import current_names, param_meta
from .params import Params
from .sensitivity import is_sobol


def sweep_axes(ds: xr.Dataset) -> list[list[str]]:
    """The axis groups of a sweep dataset, e.g. ``[["omega_rpm"], ["fill"], ["delta_m", "x_c"]]``.

    In :func:`grid` each group becomes one dimension named after its first axis.
    """
    if "sweep_axes" not in ds.attrs:
        raise ValueError("the dataset is not a drumsweep sweep (no attribute sweep_axes)")
    return json.loads(ds.attrs["sweep_axes"])


def require_grid(ds: xr.Dataset) -> None:
    """Raise ValueError if ``ds`` is a Sobol design, whose runs are sample points of a box:
    there is no grid to unstack, slice or draw."""
    if is_sobol(ds):
        raise ValueError("the dataset is a Sobol design (its spec has a [sobol] table): its runs "
                         "are sample points, not a grid; compute its indices with "
                         "drumsweep.orchestrator.sobol_indices(ds)")


def grid(ds: xr.Dataset, *, lazy: bool = True) -> xr.Dataset:
    """Unstack ``run`` into one dimension per axis group of the sweep.

    Every variable on ``run`` gets the sweep's axes as dimensions instead
    (sorted values); a zipped axis other than the first of its group becomes
    a coordinate on the first one's dimension; ``run_index`` holds the run
    number of each grid point. Scattered points (``on_grid == 0``, added by
    ``points`` in the spec or by ``drumsweep refine``) are not on the grid and
    are left out: :func:`scattered` gives them.

    With ``lazy`` (the default) the arrays that have dimensions besides ``run``
    (series, beds) stay on disk as dask arrays in the file's chunks until their
    values are used; ``lazy=False`` reads them into memory.

    Examples
    --------
    >>> g = drumsweep.grid(xr.open_dataset("drumsweep-regime.nc"))
    >>> g.streak_index.sel(size_ratio=1 / 3, method="nearest").plot(x="omega_rpm", y="fill")
    """
    groups = sweep_axes(ds)
    require_grid(ds)
    if lazy:
        ds = _on_dask(ds)
    if "on_grid" in ds.variables:
        on = np.asarray(ds["on_grid"].values) == 1
        if not on.all():
            ds = ds.isel(run=np.flatnonzero(on))
        ds = ds.drop_vars("on_grid")
    leaders = [g[0] for g in groups]
    partners = {p: g[0] for g in groups for p in g[1:]}
    index = pd.MultiIndex.from_arrays([ds[n].values for n in leaders], names=leaders)
    flat = ds.drop_vars(leaders + list(partners)).assign_coords(run_index=("run", ds["run"].values))
    flat = flat.drop_vars("run").assign_coords(xr.Coordinates.from_pandas_multiindex(index, "run"))
    out = flat.unstack("run")
    for name in leaders:
        out[name].attrs = dict(ds[name].attrs)
    for name, leader in partners.items():
        lookup = dict(zip(ds[leader].values.tolist(), ds[name].values.tolist()))
        out = out.assign_coords({name: (leader, [lookup[v] for v in out[leader].values.tolist()],
                                        dict(ds[name].attrs))})
    out = out.transpose(*leaders, ...)
    out["run_index"].attrs = {"long_name": "index of the grid point on the file's run dimension",
                              "units": "1"}
    return out


def _on_dask(ds: xr.Dataset) -> xr.Dataset:
    """``ds`` with every numpy-backed variable on ``run`` and other dimensions as a dask array
    chunked along ``run`` as the file stores it (unstacking a numpy array reads all of it)."""
    big = {name: var.encoding.get("preferred_chunks", {}).get("run", "auto")
           for name, var in ds.data_vars.items()
           if "run" in var.dims and var.ndim > 1 and var.chunks is None}
    if not big:
        return ds
    return ds.assign({name: ds[name].chunk({"run": c}) for name, c in big.items()})


def scattered(ds: xr.Dataset) -> xr.Dataset:
    """The scattered points of a sweep dataset (``on_grid == 0``), on its ``run`` dimension;
    each run's parameters are its coordinates. Empty when the sweep has none."""
    sweep_axes(ds)
    if "on_grid" not in ds.variables:
        return ds.isel(run=slice(0, 0))
    return ds.isel(run=np.flatnonzero(np.asarray(ds["on_grid"].values) == 0))


def single_run(ds: xr.Dataset, run: int | None = None) -> xr.Dataset:
    """One point of a sweep, shaped like the output of ``drumsweep.run``.

    Parameters
    ----------
    ds : a sweep dataset (flat, or a grid from :func:`grid`).
    run : the run index on a flat dataset; None if ``ds`` is already reduced to
        one point (e.g. ``grid(ds).sel(omega_rpm=1.5, fill=0.5, ...)``).

    Returns
    -------
    The run's variables without the ``run`` (or axis) dimensions; its per-run
    scalars (``H_over_R``, ``core_radius``, metrics, ``status``, ...) and its
    parameters (``param_<name>``) as attributes, as in a single run's
    dataset, so ``drumsweep.plotting.plot_bed`` and ``plot_series`` draw it.
    """
    one = ds.isel(run=run) if run is not None else ds
    axis_dims = [d for g in sweep_axes(ds) for d in g[:1]] + ["run"]
    left = [d for d in axis_dims if d in one.dims]
    if left:
        raise ValueError(f"select one point first: the dataset still has the sweep "
                         f"dimensions {', '.join(left)}")
    attrs: dict[str, Any] = dict(one.attrs)
    drop = []
    for name, var in one.variables.items():
        if name in one.dims or any(not d.endswith("_step") for d in var.dims):
            continue  # an array of the run (a schedule such as f_c is kept as an attribute)
        value = var.values
        value = value.item() if value.ndim == 0 else np.asarray(value)
        key = f"param_{name}" if name in Params.field_names() else name
        attrs[key] = value
        drop.append(name)
    return one.drop_vars(drop).assign_attrs(attrs)


# ------------------------------------------------------------ slices of a sweep
def leader(ds: xr.Dataset) -> dict[str, str]:
    """Axis name -> the grid dimension it lies on (the first axis of its group)."""
    return {name: g[0] for g in sweep_axes(ds) for name in g}


def format_value(value: object, digits: int = 4) -> str:
    return f"{value:.{digits}g}" if isinstance(value, (float, np.floating)) else str(value)


def select(ds: xr.Dataset, keep: list[str], sel: Mapping[str, object] | None = None
           ) -> tuple[xr.Dataset, dict[str, object]]:
    """The runs of a flat sweep on the axes ``keep``, every other axis at one value.

    ``sel`` gives those values (the nearest axis value is taken, within half
    the spacing of the axis); an axis not in ``sel`` takes the middle value of
    the grid's values. Scattered runs (``on_grid == 0``) at those values are kept.
    Returns the flat subset and ``{axis: value}`` of the fixed axes.
    """
    require_grid(ds)
    sel = dict(sel or {})
    lead = leader(ds)
    for name in list(keep) + list(sel):
        if name not in lead:
            raise ValueError(f"{name!r} is not an axis of the sweep; axes are {', '.join(lead)}")
    dims = {lead[n] for n in keep}
    if len(dims) != len(keep):
        raise ValueError(f"axes {', '.join(keep)} must be distinct and not zipped together")
    mask = np.ones(ds.sizes["run"], dtype=bool)
    on_grid = (np.asarray(ds["on_grid"].values) == 1 if "on_grid" in ds.variables
               else np.ones(ds.sizes["run"], dtype=bool))
    fixed: dict[str, object] = {}
    for group in sweep_axes(ds):
        if group[0] in dims:
            continue
        given = [n for n in group if n in sel]
        name = given[0] if given else group[0]
        values = list(dict.fromkeys(ds[name].values.tolist()))
        if given:
            value = nearest_value(name, values, sel[name])
        else:
            on = list(dict.fromkeys(ds[name].values[on_grid].tolist())) or values
            value = sorted(on)[(len(on) - 1) // 2]
        mask &= ds[name].values == value
        fixed[name] = value
    for name in sel:
        if lead[name] in dims:
            raise ValueError(f"{name!r} is drawn on an axis of the figure and cannot be fixed")
    return ds.isel(run=np.nonzero(mask)[0]), fixed


def cell_edges(values: np.ndarray) -> tuple[np.ndarray, str]:
    """Edges of the cells drawn for sorted, distinct axis values, and the axis scale.

    Each edge lies halfway between two neighbouring values, and the first and
    last cells reach half the spacing to their neighbour beyond their value, so
    a cell covers the points nearer its value than any other and a sparse part
    of the grid keeps its own, wider cells. Values in geometric progression
    (three or more, positive, not evenly spaced) are drawn on a log axis with
    geometric midpoints; text values sit at 0, 1, 2, ... and one value gets a
    cell of width 1 (or of 10 % of its value).

    Returns
    -------
    edges : array of ``len(values) + 1`` edges (text values: of their positions).
    scale : "linear" or "log".
    """
    v = np.asarray(values)
    if v.dtype.kind not in "fiu":
        return np.arange(len(v) + 1, dtype=float) - 0.5, "linear"
    v = v.astype(float)
    if len(v) == 1:
        half = 0.05 * abs(v[0]) if v[0] else 0.5
        return np.array([v[0] - half, v[0] + half]), "linear"
    log = (len(v) >= 3 and bool(np.all(v > 0))
           and np.allclose(np.diff(np.log(v)), np.log(v[1] / v[0]), rtol=1e-6)
           and not np.allclose(np.diff(v), v[1] - v[0], rtol=1e-6))
    w = np.log(v) if log else v
    e = np.empty(len(w) + 1)
    e[1:-1] = 0.5 * (w[1:] + w[:-1])
    e[0] = w[0] - 0.5 * (w[1] - w[0])
    e[-1] = w[-1] + 0.5 * (w[-1] - w[-2])
    return (np.exp(e), "log") if log else (e, "linear")


# ------------------------------------------------------------ several sweep files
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
