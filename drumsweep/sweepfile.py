"""A finished sweep file on its axes: from its flat ``run`` dimension to a grid, to one run,
to a slice; nothing here runs a sweep.

A sweep file keeps one ``run`` dimension (netCDF has no MultiIndex) with every
swept axis as a coordinate on ``run``; the global attribute ``sweep_axes``
lists the axis groups (a group is one axis, or several zipped ones).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any

import numpy as np
import pandas as pd
import xarray as xr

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
def nearest_value(name: str, values: list, target: object) -> object:
    """The value of the axis ``name`` that ``target`` selects among its ``values``: a text
    value itself, a number the nearest one within half the axis' smallest spacing.

    Raises
    ------
    ValueError
        Naming the axis, ``target`` and the values allowed.
    """
    if isinstance(values[0], str):
        if target not in values:
            raise ValueError(f"{name}={target!r} is invalid: allowed {', '.join(values)}")
        return target
    try:
        t = float(target)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"{name}={target!r} is invalid: allowed a number") from None
    v = np.array(sorted(values), dtype=float)
    k = int(np.argmin(np.abs(v - t)))
    half = 0.5 * float(np.min(np.diff(v))) if len(v) > 1 else np.inf
    if not abs(v[k] - t) <= half * (1 + 1e-9):
        raise ValueError(f"{name}={target!r} is invalid: allowed one of "
                         f"{', '.join(f'{x:.4g}' for x in v)}")
    return float(v[k])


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
