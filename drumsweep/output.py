"""Labelled output: kernel arrays -> ``xarray.Dataset`` (scaled as in the paper), netCDF.

Scalings: lengths by R, fluxes by omega R^2, velocities by omega R, areas
(volumes per unit drum depth) by R^2, time in revolutions.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import tempfile
from typing import TYPE_CHECKING, Any

import numpy as np
import xarray as xr

from ._version import __version__
from .kernels import layout
from .kernels.layout import DIAG_MAX_CFL, DIAG_Q_CLIPPED, DIAG_STEPS
from .params import Params

if TYPE_CHECKING:
    from .state import State

SERIES_VARS = {
    # name: (column, scale key, units, long_name)
    "q_mid": (layout.S_Q_MID, "flux", "omega R^2", "volume flux at the layer midpoint q(0)/(omega R^2)"),
    "uA_mid": (layout.S_UA_MID, "vel", "omega R", "small-bead velocity parameter u_A(0)/(omega R)"),
    "uB_mid": (layout.S_UB_MID, "vel", "omega R", "large-bead velocity parameter u_B(0)/(omega R)"),
    "delta_mid": (layout.S_DELTA_MID, "len", "R", "layer thickness at the midpoint delta(0)/R"),
    "f_mid": (layout.S_F_MID, None, "1", "small-bead fraction of the layer at the midpoint"),
    "layer_volume": (layout.S_LAYER_VOLUME, "area", "R^2", "layer volume per unit depth"),
    "wall_flux": (layout.S_WALL_FLUX, "flux", "omega R^2", "flux reaching the wall x = L (remapped)"),
    "volume_defect": (layout.S_VOLUME_DEFECT, "area", "R^2",
                      "cumulative volume created by clipping negative thickness"),
    "small_defect": (layout.S_SMALL_DEFECT, "area", "R^2",
                     "cumulative small-bead volume created by clipping C to [0, delta]"),
    "courant": (layout.S_CFL, None, "1", "largest Courant number in the preceding bed interval"),
}

#: units and meaning of the scalar attributes of a run's dataset (``ds.attrs``)
RUN_ATTR_META = {
    name: {"units": units, "long_name": long} for name, units, long in [
        ("n_steps", "1", "layer steps taken"),
        ("max_cfl", "1", "largest Courant number of the run"),
        ("q_clipped", "1", "cell updates where q would have become negative"),
        ("bed_small_volume_exact", "R^2", "small-bead volume per unit depth of the final bed"),
        ("bed_volume_exact", "R^2", "bead volume per unit depth of the final bed"),
        ("H_over_R", "R", "distance H/R of the free surface below the axis"),
        ("L_over_R", "R", "half-length L/R of the free surface"),
        ("species", "1", "1 if the run tracks two bead sizes, 0 for one component"),
        ("has_bed", "1", "1 if the scene has a bed, 0 for the layer alone"),
        ("relax_rev", "rev", "duration of the initial relaxation of the layer"),
        ("relax_residual", "1", "residual of the initial relaxation of the layer"),
        ("core_radius", "R", "radius of the initial core of small beads"),
        ("wall_time", "s", "wall time of the run's time loop"),
        ("init_time", "s", "wall time of the run's initial state (relaxation)"),
        ("initial_volume", "R^2", "bead volume per unit depth at t = 0"),
        ("initial_small_volume", "R^2", "small-bead volume per unit depth at t = 0"),
    ]
}


def netcdf_attr(value: Any) -> Any:
    """netCDF-safe attribute value."""
    if value is None:
        return "none"
    if isinstance(value, bool):
        return int(value)
    if isinstance(value, tuple):
        return np.asarray(value, dtype=float)
    return value


def param_attrs(values: dict[str, Any]) -> dict[str, Any]:
    """Global netCDF attributes for values of ``Params`` fields.

    Parameters
    ----------
    values : ``{field name: value}``, e.g. ``Params.to_dict()``.

    Returns
    -------
    ``param_<name>`` for each value (:func:`netcdf_attr`) and
    ``parameter_metadata``, a JSON object ``{name: {"units": ..., "long_name": ...}}``
    of those fields (:meth:`drumsweep.params.Params.field_meta`).
    """
    attrs = {f"param_{k}": netcdf_attr(v) for k, v in values.items()}
    meta = {k: {m: Params.field_meta(k)[m] for m in ("units", "long_name")} for k in values}
    attrs["parameter_metadata"] = json.dumps(meta)
    return attrs


def build_dataset(st: "State", series: np.ndarray, snaps: np.ndarray, rec: int, snap: int,
                  info: dict[str, float], extra: dict[str, float]) -> xr.Dataset:
    """The labelled dataset of a finished run (scalings in the module docstring).

    Parameters
    ----------
    st : the run's state at its end (final profiles, bed, diagnostics).
    series : recorded rows, columns ``kernels.layout.S_*`` (SI units).
    snaps : bed images taken every ``snap`` bed updates.
    rec, snap : recording and snapshot intervals [bed updates].
    info : facts about the start from the scene (relaxation, core radius).
    extra : timings and initial volumes (SI units; volumes are scaled here).
    """
    p, geom, sc = st.p, st.geom, st.scene
    R, om = p.R, p.omega
    scale = {"flux": om * R * R, "vel": om * R, "len": R, "area": R * R, None: 1.0}
    time_rev = series[:, layout.S_TIME] / p.n_theta
    if not sc.species:  # one component: the clip creates small beads in proportion
        series = series.copy()
        series[:, layout.S_SMALL_DEFECT] = sc.f_pure * series[:, layout.S_VOLUME_DEFECT]
    data: dict[str, Any] = {}
    for name, (col, key, units, long) in SERIES_VARS.items():
        data[name] = ("time", series[:, col] / scale[key], {"units": units, "long_name": long})
    bed_area = geom.bed_area() if sc.has_bed else 0.0
    small = series[:, layout.S_LAYER_SMALL] + series[:, layout.S_BED_SMALL]
    data["small_volume"] = ("time", small / R**2, {
        "units": "R^2", "long_name": "small-bead volume per unit depth, bed plus layer"})
    bed_volume = bed_area + series[:, layout.S_BED_CHANGE]
    data["total_volume"] = ("time", (series[:, layout.S_LAYER_VOLUME] + bed_volume) / R**2, {
        "units": "R^2", "long_name": "bead volume per unit depth, bed plus layer"})
    if p.model == "moving":
        for name, col, long in [("beta_upper", layout.S_BETA_U, "angle of the upper surface segment"),
                                ("beta_lower", layout.S_BETA_L, "angle of the lower surface segment")]:
            data[name] = ("time", np.degrees(series[:, col]), {"units": "degree", "long_name": long})
        for name, col, long in [
            ("f_upper", layout.S_F_U, "mean small-bead fraction of the upper segment"),
            ("f_lower", layout.S_F_L, "mean small-bead fraction of the lower segment"),
            ("f_c_in_force", layout.S_F_C, "critical small-bead fraction in force"),
        ]:
            data[name] = ("time", series[:, col], {"units": "1", "long_name": long})
    data["steps"] = ("time", series[:, layout.S_STEPS].astype(np.int32), {
        "units": "1", "long_name": "layer steps in the preceding bed interval"})

    # final layer profiles
    d = st.delta
    if sc.species:
        f = np.where(d > 1e-10 * R, np.clip(st.C / np.where(d > 0, d, 1.0), 0.0, 1.0), 0.0)
    else:
        f = np.full_like(d, sc.f_pure)
    P = f * (1.0 - 0.5 * f) + 0.5 * p.size_ratio * (1.0 - f) ** 2  # closure.shape_factors
    safe = np.where(d > 1e-10 * R, d, np.inf)
    uA = st.q * f / (safe * P)
    uB = st.q * p.size_ratio * (1 - f) / (safe * P)
    xi = geom.x / geom.L
    data["delta"] = ("xi", d / R, {"units": "R", "long_name": "layer thickness delta/R"})
    data["q"] = ("xi", st.q / (om * R * R), {
        "units": "omega R^2",
        "long_name": "volume flux q/(omega R^2) (upwind: also the flux through the cell's downstream face)"})
    data["f"] = ("xi", f, {"units": "1", "long_name": "small-bead fraction of the layer"})
    data["uA"] = ("xi", uA / (om * R), {"units": "omega R", "long_name": "u_A/(omega R)"})
    data["uB"] = ("xi", uB / (om * R), {"units": "omega R", "long_name": "u_B/(omega R)"})
    coords: dict[str, Any] = {
        "time": ("time", time_rev, {"units": "rev", "long_name": "time in drum revolutions"}),
        "xi": ("xi", xi, {"units": "1", "long_name": "position along the layer x/L (cell centres)"}),
        "x": ("xi", geom.x / R, {"units": "R", "long_name": "position along the layer x/R"}),
    }
    if sc.has_bed:
        theta = (np.arange(p.n_theta) + 0.5) * geom.dtheta
        coords["r"] = ("r", geom.r_out / R, {"units": "R", "long_name": "radius r/R (ring centres)"})
        coords["theta"] = ("theta", theta, {
            "units": "rad",
            "long_name": "angle from the downslope direction of the free surface, counter-clockwise"})
        bed_attrs = {"units": "1", "long_name": "small-bead fraction of the bed (NaN: no bed)"}
        data["bed"] = (("r", "theta"), st.image().astype(np.float32), bed_attrs)
        if snap and snaps.shape[0] > 0:
            n_s = snaps.shape[0]
            coords["snapshot"] = ("snapshot", (np.arange(1, n_s + 1) * snap) / p.n_theta,
                                  {"units": "rev", "long_name": "time of the bed snapshot"})
            data["bed_snapshots"] = (("snapshot", "r", "theta"), snaps.astype(np.float32),
                                     bed_attrs)
    ds = xr.Dataset(data, coords=coords)
    attrs: dict[str, Any] = param_attrs(p.to_dict())
    attrs.update({
        "title": "drumsweep run",
        "scene": sc.name,
        "scene_options": json.dumps(sc.options, sort_keys=True),
        "drumsweep_version": __version__,
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "H_over_R": geom.H / R,
        "L_over_R": geom.L / R,
        "n_steps": int(st.diag[DIAG_STEPS]),
        "max_cfl": float(st.diag[DIAG_MAX_CFL]),
        "q_clipped": int(st.diag[DIAG_Q_CLIPPED]),
        "bed_small_volume_exact": st.bed_small_exact() / R**2,
        "bed_volume_exact": st.bed_volume_exact() / R**2,
        "species": int(sc.species),
        "has_bed": int(sc.has_bed),
    })
    attrs.update({k: float(v) for k, v in info.items()})
    attrs.update({k: float(v) for k, v in extra.items()})
    attrs["initial_volume"] /= R**2
    attrs["initial_small_volume"] /= R**2
    ds.attrs = attrs
    return ds


def encoding_for(ds: xr.Dataset) -> dict[str, dict[str, Any]]:
    """zlib compression for the large variables."""
    enc = {}
    for name, var in ds.data_vars.items():
        if var.ndim >= 2:
            enc[name] = {"zlib": True, "complevel": 4}
    return enc


def atomic_write(path: str | os.PathLike, write, suffix: str = "", overwrite: bool = False) -> None:
    """Call ``write(tmp_path)`` on a temporary file in the target folder, then rename.

    Either the complete file appears at ``path`` or nothing does; an existing
    file is replaced only with ``overwrite``.
    """
    path = os.fspath(path)
    if os.path.exists(path) and not overwrite:
        raise FileExistsError(
            f"output file {path!r} exists; pass overwrite=True (--overwrite) to replace it")
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix=".drumsweep-", suffix=suffix, dir=folder)
    os.close(fd)
    try:
        write(tmp)
        # mkstemp creates the file as 0600; give it the mode a plain open() would
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise


def write_netcdf(ds: xr.Dataset, path: str | os.PathLike, overwrite: bool = False) -> None:
    """Write a run's dataset atomically, compressing the bed images."""
    atomic_write(path, lambda tmp: ds.to_netcdf(tmp, engine="netcdf4", encoding=encoding_for(ds)),
                 suffix=".nc", overwrite=overwrite)
