"""The schema of a sweep file: what the file of a spec holds, from the spec alone: its variables (the declared
outputs of ``drumsweep.output.VARIABLES`` that its runs have), their shapes, the
coordinates shared by every run, the per-run coordinates and the global attributes; and
how the values of a batch's runs become one array per variable (:func:`stack`)."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any

import netCDF4
import numpy as np

from ..output import (
    SCALING_NOTE,
    VARIABLES,
    coordinate_values,
    netcdf_attr,
    param_attrs,
    param_meta,
)
from ..provenance import provenance_attrs
from ..runner import plan_run
from ..scenes import make_scene
from .spec import SweepSpec, axis_values, param_table

#: the format of a sweep file and of its parts (global attribute ``drumsweep_format``)
FORMAT = "drumsweep-sweep-3"
#: a packed fraction: int16 steps of 1/32767 (CF scale_factor), netCDF's default int16 fill
PACKED_SCALE, PACKED_FILL = np.float32(1.0 / 32767), np.int16(netCDF4.default_fillvals["i2"])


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
    """The schema of a sweep file: what the file of a spec holds: its variables and their shapes, the dimension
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
