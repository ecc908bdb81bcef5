"""``drumsweep.open``: a sweep's output with the runs that its parts hold (a running or
stopped sweep), as one dataset."""

from __future__ import annotations

import os
from typing import Any

import numpy as np
import xarray as xr

from ..output import VARIABLES, current_names
from .schema import fill_value, layout_of
from .spec import growth_map, spec_of
from .storage import unfinished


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
