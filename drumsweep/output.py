"""Labelled output: kernel arrays -> ``xarray.Dataset`` (scaled as in the paper), netCDF.

Scaled quantities are dimensionless: their ``units`` are ``"1"`` and their
``scaling`` attribute names what they are divided by (:data:`SCALINGS`;
lengths by R, fluxes by omega R^2, velocities by omega R, areas (volumes per
unit drum depth) by R^2, time in revolutions, i.e. divided by 2 pi / omega).
docs/output.md describes every attribute.
"""

from __future__ import annotations

import functools
import json
import os
import tempfile
from typing import TYPE_CHECKING, Any

import numpy as np
import xarray as xr

from .kernels import layout
from .kernels.layout import DIAG_MAX_CFL, DIAG_Q_CLIPPED, DIAG_STEPS
from .params import Params
from .provenance import provenance_attrs

if TYPE_CHECKING:
    from .state import State

#: ``scaling`` attribute of each kind of scaled quantity: the physical value is the
#: stored value times this (R the drum radius, omega the rotation rate in rad/s,
#: L the half-length of the free surface)
SCALINGS = {
    "len": "R",
    "area": "R^2",
    "vel": "omega R",
    "flux": "omega R^2",
    "rev": "2 pi / omega",
    "along": "L",
    "inv_omega": "1 / omega",
}
#: global attribute that explains ``scaling`` inside every file
SCALING_NOTE = (
    "A variable with units \"1\" and a scaling attribute S holds the quantity divided by S: "
    "R is the drum radius (param_R, m), omega the rotation rate in rad/s "
    "(2 pi param_omega_rpm / 60), 2 pi / omega the duration of one revolution, L = L_over_R R "
    "the half-length of the free surface.")
#: scaling of the ``Params`` fields given in units of R, of 1/omega or in revolutions
PARAM_SCALING = {"delta_m": "len", "x_c": "len", "f_c_tau_rev": "rev", "pressure_tau_rev": "rev",
                 "dt_fixed": "inv_omega"}


def scaled(kind: str | None, long_name: str, units: str = "1") -> dict[str, str]:
    """netCDF attributes of a quantity: ``units``, ``long_name`` and, for a scaled one
    (``kind`` a key of :data:`SCALINGS`), ``scaling``."""
    attrs = {"units": units, "long_name": long_name}
    if kind is not None:
        attrs["scaling"] = SCALINGS[kind]
    return attrs


SERIES_VARS = {
    # name: (column, scale key, long_name)
    "q_mid": (layout.S_Q_MID, "flux", "volume flux at the layer midpoint q(0)/(omega R^2)"),
    "uA_mid": (layout.S_UA_MID, "vel", "small-bead velocity parameter u_A(0)/(omega R)"),
    "uB_mid": (layout.S_UB_MID, "vel", "large-bead velocity parameter u_B(0)/(omega R)"),
    "delta_mid": (layout.S_DELTA_MID, "len", "layer thickness at the midpoint delta(0)/R"),
    "f_mid": (layout.S_F_MID, None, "small-bead fraction of the layer at the midpoint"),
    "layer_volume": (layout.S_LAYER_VOLUME, "area", "layer volume per unit depth / R^2"),
    "wall_flux": (layout.S_WALL_FLUX, "flux",
                  "flux reaching the wall x = L (remapped) / (omega R^2)"),
    "volume_defect": (layout.S_VOLUME_DEFECT, "area",
                      "cumulative volume created by clipping negative thickness / R^2"),
    "small_defect": (layout.S_SMALL_DEFECT, "area",
                     "cumulative small-bead volume created by clipping C to [0, delta] / R^2"),
    "courant": (layout.S_CFL, None, "largest Courant number in the preceding bed interval"),
}

#: units and meaning of the scalar attributes of a run's dataset (``ds.attrs``)
RUN_ATTR_META = {
    name: scaled(kind, long, units) for name, kind, units, long in [
        ("n_steps", None, "1", "layer steps taken"),
        ("max_cfl", None, "1", "largest Courant number of the run"),
        ("q_clipped", None, "1", "cell updates where q would have become negative"),
        ("bed_small_volume_exact", "area", "1",
         "small-bead volume per unit depth of the final bed / R^2"),
        ("bed_volume_exact", "area", "1", "bead volume per unit depth of the final bed / R^2"),
        ("H_over_R", "len", "1", "distance H/R of the free surface below the axis"),
        ("L_over_R", "len", "1", "half-length L/R of the free surface"),
        ("species", None, "1", "1 if the run tracks two bead sizes, 0 for one component"),
        ("has_bed", None, "1", "1 if the scene has a bed, 0 for the layer alone"),
        ("relax_rev", "rev", "1", "duration of the initial relaxation of the layer in revolutions"),
        ("relax_residual", None, "1", "residual of the initial relaxation of the layer"),
        ("core_radius", "len", "1", "radius of the initial core of small beads / R"),
        ("wall_time", None, "s", "wall time of the run's time loop, without compilation"),
        ("init_time", None, "s",
         "wall time of the run's initial state (relaxation), without compilation"),
        ("compile_time", None, "s",
         "wall time numba spent compiling kernels during the run (0: loaded from the cache)"),
        ("cpu_time", None, "s",
         "CPU time of the run's thread over its initial state and time loop (the same span as "
         "init_time plus wall_time, with compilation if any)"),
        ("initial_volume", "area", "1", "bead volume per unit depth at t = 0 / R^2"),
        ("initial_small_volume", "area", "1", "small-bead volume per unit depth at t = 0 / R^2"),
        ("volume_created_fraction", None, "1",
         ("volume created by positivity clipping over the initial bead volume (the larger of "
          "volume_defect and |small_defect| at the end)")),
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
    of those fields (:func:`param_meta`; with ``"scaling"`` for scaled ones).
    """
    attrs = {f"param_{k}": netcdf_attr(v) for k, v in values.items()}
    attrs["parameter_metadata"] = _parameter_metadata(tuple(values))
    return attrs


@functools.lru_cache(maxsize=16)
def _parameter_metadata(names: tuple[str, ...]) -> str:
    """The JSON text of :func:`param_meta` of ``names`` (the same for every run: made once)."""
    return json.dumps({k: param_meta(k) for k in names})


def param_meta(name: str) -> dict[str, str]:
    """netCDF attributes (``units``, ``long_name``, ``scaling`` if scaled) of the
    ``Params`` field ``name`` (:meth:`drumsweep.params.Params.field_meta`)."""
    meta = Params.field_meta(name)
    return scaled(PARAM_SCALING.get(name), meta["long_name"], meta["units"])


class RunOutput:
    """A finished run's labelled output before it is an ``xarray.Dataset``.

    ``data`` and ``coords`` map names to ``(dims, values, attrs)`` as
    ``xarray.Dataset`` takes them, ``attrs`` are the global attributes. A sweep
    stores runs from this directly (building a Dataset costs milliseconds per
    run); :meth:`dataset` is what ``drumsweep.run`` returns.
    """

    __slots__ = ("data", "coords", "attrs")

    def __init__(self, data: dict[str, Any], coords: dict[str, Any], attrs: dict[str, Any]):
        self.data, self.coords, self.attrs = data, coords, attrs

    @classmethod
    def from_dataset(cls, ds: xr.Dataset) -> RunOutput:
        data = {n: (v.dims, v.values, dict(v.attrs)) for n, v in ds.data_vars.items()}
        coords = {n: (c.dims, c.values, dict(c.attrs)) for n, c in ds.coords.items()}
        return cls(data, coords, dict(ds.attrs))

    def dims(self) -> set[str]:
        return {d for dims, _, _ in (*self.data.values(), *self.coords.values())
                for d in ((dims,) if isinstance(dims, str) else dims)}

    def dataset(self) -> xr.Dataset:
        ds = xr.Dataset(self.data, coords=self.coords)
        ds.attrs = self.attrs
        return ds


def build_output(st: "State", series: np.ndarray, snaps: np.ndarray, rec: int, snap: int,
                 info: dict[str, float], extra: dict[str, float],
                 file_attrs: bool = True) -> RunOutput:
    """The labelled output of a finished run (scalings in the module docstring).

    Parameters
    ----------
    st : the run's state at its end (final profiles, bed, diagnostics).
    series : recorded rows, columns ``kernels.layout.S_*`` (SI units).
    snaps : bed images taken every ``snap`` bed updates.
    rec, snap : recording and snapshot intervals [bed updates].
    info : facts about the start from the scene (relaxation, core radius).
    extra : timings and initial volumes (SI units; volumes are scaled here).
    file_attrs : False: without the text attributes of a file (title, provenance,
        scaling note, ``param_*`` and their metadata, scene and its options), which a
        sweep writes once for all runs or stores per run from its spec.
    """
    p, geom, sc = st.p, st.geom, st.scene
    R, om = p.R, p.omega
    scale = {"flux": om * R * R, "vel": om * R, "len": R, "area": R * R, None: 1.0}
    time_rev = series[:, layout.S_TIME] / p.n_theta
    if not sc.species:  # one component: the clip creates small beads in proportion
        series = series.copy()
        series[:, layout.S_SMALL_DEFECT] = sc.f_pure * series[:, layout.S_VOLUME_DEFECT]
    data: dict[str, Any] = {}
    for name, (col, key, long) in SERIES_VARS.items():
        data[name] = ("time", series[:, col] / scale[key], scaled(key, long))
    bed_area = geom.bed_area() if sc.has_bed else 0.0
    small = series[:, layout.S_LAYER_SMALL] + series[:, layout.S_BED_SMALL]
    data["small_volume"] = ("time", small / R**2, scaled(
        "area", "small-bead volume per unit depth, bed plus layer, / R^2"))
    bed_volume = bed_area + series[:, layout.S_BED_CHANGE]
    data["total_volume"] = ("time", (series[:, layout.S_LAYER_VOLUME] + bed_volume) / R**2,
                            scaled("area", "bead volume per unit depth, bed plus layer, / R^2"))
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
    data["delta"] = ("xi", d / R, scaled("len", "layer thickness delta/R"))
    data["q"] = ("xi", st.q / (om * R * R), scaled(
        "flux", "volume flux q/(omega R^2) (upwind: also the flux through the cell's downstream "
                "face)"))
    data["f"] = ("xi", f, scaled(None, "small-bead fraction of the layer"))
    data["uA"] = ("xi", uA / (om * R), scaled("vel", "small-bead velocity parameter u_A/(omega R)"))
    data["uB"] = ("xi", uB / (om * R), scaled("vel", "large-bead velocity parameter u_B/(omega R)"))
    coords: dict[str, Any] = {
        "time": ("time", time_rev, scaled("rev", "time in drum revolutions t omega/(2 pi)")),
        "xi": ("xi", xi, {**scaled("along", "position along the layer x/L (cell centres)"),
                          "axis": "X"}),
        "x": ("xi", geom.x / R, scaled("len", "position along the layer x/R")),
    }
    if sc.has_bed:
        theta = (np.arange(p.n_theta) + 0.5) * geom.dtheta
        coords["r"] = ("r", geom.r_out / R, scaled("len", "radius r/R (ring centres)"))
        coords["theta"] = ("theta", theta, {
            "units": "rad",
            "long_name": "angle from the downslope direction of the free surface, counter-clockwise"})
        bed_attrs = {"units": "1", "long_name": "small-bead fraction of the bed (NaN: no bed)"}
        data["bed"] = (("r", "theta"), st.image(np.float32), bed_attrs)
        if snap and snaps.shape[0] > 0:
            n_s = snaps.shape[0]
            coords["snapshot"] = ("snapshot", (np.arange(1, n_s + 1) * snap) / p.n_theta,
                                  scaled("rev", "time of the bed snapshot in drum revolutions"))
            data["bed_snapshots"] = (("snapshot", "r", "theta"), snaps.astype(np.float32),
                                     bed_attrs)
    attrs: dict[str, Any] = {}
    if file_attrs:
        attrs["title"] = "drumsweep run"
        attrs.update(provenance_attrs(f"run of scene {sc.name}, {st.s / p.n_theta:g} rev"))
        attrs["scaling_note"] = SCALING_NOTE
        attrs.update(param_attrs(p.to_dict()))
        attrs["scene"] = sc.name
        attrs["scene_options"] = json.dumps(sc.options, sort_keys=True)
    attrs.update({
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
    return RunOutput(data, coords, attrs)


def encoding_for(ds: xr.Dataset) -> dict[str, dict[str, Any]]:
    """zlib compression for the large variables; no ``_FillValue`` on coordinates (CF 2.5.1)."""
    enc: dict[str, dict[str, Any]] = {name: {"_FillValue": None} for name in ds.coords}
    for name, var in ds.data_vars.items():
        if var.ndim >= 2:
            enc[name] = {"zlib": True, "complevel": 4}
    return enc


def atomic_write(path: str | os.PathLike, write, suffix: str = "", overwrite: bool = False) -> None:
    """Call ``write(tmp_path)`` on a temporary file in the target folder, then rename.

    Either the complete file appears at ``path`` or nothing does; an existing
    file is replaced only with ``overwrite``, keeps its mode, and is refused
    while a sweep writes it (its journal ``path.journal/lock`` is locked). A
    symbolic link is followed: the file it names is replaced, the link stays.
    A new file gets the mode a plain ``open()`` gives.
    """
    import fcntl
    import stat

    path = os.fspath(path)
    target = os.path.realpath(path)
    exists = os.path.exists(target)
    if exists and not overwrite:
        raise FileExistsError(
            f"output file {path!r} exists; pass overwrite=True (--overwrite) to replace it")
    try:
        lock = os.open(os.path.join(target + ".journal", "lock"), os.O_RDONLY | os.O_NOFOLLOW)
    except OSError:  # no sweep journal next to it
        lock = -1
    if lock >= 0:
        try:
            fcntl.flock(lock, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            raise FileExistsError(f"output file {path!r} is being written by a running sweep "
                                  f"(its journal {target + '.journal'!r} is locked); choose "
                                  "another output") from None
        finally:
            os.close(lock)
    if exists:
        mode = stat.S_IMODE(os.stat(target).st_mode)
    else:  # mkstemp creates the file as 0600; give it the mode a plain open() would
        umask = os.umask(0)
        os.umask(umask)
        mode = 0o666 & ~umask
    fd, tmp = tempfile.mkstemp(prefix=".drumsweep-", suffix=suffix,
                               dir=os.path.dirname(target))
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, mode)
        os.replace(tmp, target)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise


def write_netcdf(ds: xr.Dataset, path: str | os.PathLike, overwrite: bool = False) -> None:
    """Write a run's dataset atomically, compressing the bed images."""
    atomic_write(path, lambda tmp: ds.to_netcdf(tmp, engine="netcdf4", encoding=encoding_for(ds)),
                 suffix=".nc", overwrite=overwrite)
