"""Labelled output: kernel arrays -> ``xarray.Dataset`` (scaled as in the paper), netCDF.

Scaled quantities are dimensionless: their ``units`` are ``"1"`` and their
``scaling`` attribute names what they are divided by (:data:`SCALINGS`;
lengths by R, fluxes by omega R^2, velocities by omega R, areas (volumes per
unit drum depth) by R^2, time in revolutions, i.e. divided by 2 pi / omega).
docs/output.md describes every attribute.
"""

from __future__ import annotations

import fcntl
import functools
import json
import os
import stat
import tempfile
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from .kernels import layout
from .kernels.closure import layer_velocities, shape_factors
from .kernels.layout import DIAG_MAX_CFL, DIAG_Q_CLIPPED, DIAG_STEPS
from .params import Params
from .provenance import provenance_attrs

if TYPE_CHECKING:  # a worker runs without xarray: what builds a dataset imports it
    import xarray as xr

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


@dataclass(frozen=True)
class Variable:
    """One stored variable: its dimensions (a sweep file adds ``run`` in front), its
    meaning and units, and how files store it.

    ``scaling`` is a key of :data:`SCALINGS` (None: not scaled); ``packed``: a
    fraction in [0, 1] stored as int16 steps of 1/32767 (CF ``scale_factor``);
    ``when`` says which runs have it ("" all, "bed" scenes with a bed, "moving"
    the moving interface, "snapshots" runs that take bed snapshots); ``sweep``:
    only sweep files hold it (one value per run).
    """

    dims: tuple[str, ...]
    long_name: str
    units: str = "1"
    scaling: str | None = None
    dtype: str = "float64"
    packed: bool = False
    when: str = ""
    sweep: bool = False

    def attrs(self) -> dict[str, str]:
        return scaled(self.scaling, self.long_name, self.units)


_T, _X, _IMG = ("rev",), ("xi",), ("r", "theta")
_BED_LONG = "small-bead fraction of the bed (NaN: no bed)"
#: every variable a run's dataset or a sweep file holds, in file order
VARIABLES: dict[str, Variable] = {
    # time series at the layer midpoint and integrals (kernels.layout.S_* columns)
    "q_mid": Variable(_T, "volume flux at the layer midpoint q(0)/(omega R^2)", scaling="flux"),
    "uA_mid": Variable(_T, "small-bead velocity parameter u_A(0)/(omega R)", scaling="vel"),
    "uB_mid": Variable(_T, "large-bead velocity parameter u_B(0)/(omega R)", scaling="vel"),
    "delta_mid": Variable(_T, "layer thickness at the midpoint delta(0)/R", scaling="len"),
    "f_mid": Variable(_T, "small-bead fraction of the layer at the midpoint"),
    "layer_volume": Variable(_T, "layer volume per unit depth / R^2", scaling="area"),
    "wall_flux": Variable(_T, "flux reaching the wall x = L (remapped) / (omega R^2)",
                          scaling="flux"),
    "volume_defect": Variable(_T, "cumulative volume created by clipping negative thickness / "
                                  "R^2", scaling="area"),
    "small_defect": Variable(_T, "cumulative small-bead volume created by clipping C to [0, "
                                 "delta] / R^2", scaling="area"),
    "courant": Variable(_T, "largest Courant number in the preceding bed interval"),
    "small_volume": Variable(_T, "small-bead volume per unit depth, bed plus layer, / R^2",
                             scaling="area"),
    "total_volume": Variable(_T, "bead volume per unit depth, bed plus layer, / R^2",
                             scaling="area"),
    "beta_upper": Variable(_T, "angle of the upper surface segment", "degree", when="moving"),
    "beta_lower": Variable(_T, "angle of the lower surface segment", "degree", when="moving"),
    "f_upper": Variable(_T, "mean small-bead fraction of the upper segment", when="moving"),
    "f_lower": Variable(_T, "mean small-bead fraction of the lower segment", when="moving"),
    "f_c_in_force": Variable(_T, "critical small-bead fraction in force", when="moving"),
    "steps": Variable(_T, "layer steps in the preceding bed interval", dtype="int32"),
    # final layer profiles
    "delta": Variable(_X, "layer thickness delta/R", scaling="len"),
    "q": Variable(_X, "volume flux q/(omega R^2) (upwind: also the flux through the cell's "
                      "downstream face)", scaling="flux"),
    "f": Variable(_X, "small-bead fraction of the layer"),
    "uA": Variable(_X, "small-bead velocity parameter u_A/(omega R)", scaling="vel"),
    "uB": Variable(_X, "large-bead velocity parameter u_B/(omega R)", scaling="vel"),
    "x": Variable(_X, "position along the layer x/R", scaling="len"),
    # bed images
    "bed": Variable(_IMG, _BED_LONG, dtype="float32", packed=True, when="bed"),
    "bed_snapshots": Variable(("snapshot", *_IMG), _BED_LONG, dtype="float32", packed=True,
                              when="snapshots"),
    # scalars of a run (attributes of a run's dataset, variables on run in a sweep file)
    "H_over_R": Variable((), "distance H/R of the free surface below the axis", scaling="len"),
    "L_over_R": Variable((), "half-length L/R of the free surface", scaling="len"),
    "n_steps": Variable((), "layer steps taken", dtype="int64"),
    "max_cfl": Variable((), "largest Courant number of the run"),
    "q_clipped": Variable((), "cell updates where q would have become negative", dtype="int64"),
    "bed_small_volume_exact": Variable((), "small-bead volume per unit depth of the final bed / "
                                           "R^2", scaling="area"),
    "bed_volume_exact": Variable((), "bead volume per unit depth of the final bed / R^2",
                                 scaling="area"),
    "relax_rev": Variable((), "duration of the initial relaxation of the layer in revolutions",
                          scaling="rev"),
    "relax_residual": Variable((), "residual of the initial relaxation of the layer"),
    "core_radius": Variable((), "radius of the initial core of small beads / R", scaling="len"),
    "wall_time": Variable((), "wall time of the run's time loop, without compilation", "s"),
    "init_time": Variable((), "wall time of the run's initial state (relaxation), without "
                              "compilation", "s"),
    "compile_time": Variable((), "wall time numba spent compiling kernels during the run (0: "
                                 "loaded from the cache)", "s"),
    "cpu_time": Variable((), "CPU time of the run's thread over its initial state and time loop "
                             "(the same span as init_time plus wall_time, with compilation if "
                             "any)", "s"),
    "initial_volume": Variable((), "bead volume per unit depth at t = 0 / R^2", scaling="area"),
    "initial_small_volume": Variable((), "small-bead volume per unit depth at t = 0 / R^2",
                                     scaling="area"),
    "volume_created_fraction": Variable((), "volume created by positivity clipping over the "
                                            "initial bead volume (the larger of volume_defect and "
                                            "|small_defect| at the end)"),
    # streak metrics of the final bed (drumsweep.analysis)
    "streak_count": Variable((), "number of radial streaks of small beads outside the core",
                             dtype="int64", when="bed", sweep=True),
    "streak_penetration": Variable((), "reach of the longest streak (r_tip - r_core)/(1 - "
                                       "r_core)", when="bed", sweep=True),
    "streak_index": Variable((), "azimuthal contrast of the bed outside the core (0 uniform "
                                 "rings, 1 sharp fingers)", when="bed", sweep=True),
    "regime": Variable((), "streak regime: none, partial or streaks", dtype="str", when="bed",
                       sweep=True),
    # what a sweep records of each run
    "status": Variable((), "outcome of the run: ok, error, nonfinite, defect, lost or pending",
                       dtype="str", sweep=True),
    "message": Variable((), "why a run failed or what it warned about (empty: nothing)",
                        dtype="str", sweep=True),
    "task_time": Variable((), "wall time of the whole task on its worker (run, checks, metrics)",
                          "s", sweep=True),
}
#: the series variables that are columns of the kernels' series array, with the column
SERIES_COLUMNS = {
    "q_mid": layout.S_Q_MID, "uA_mid": layout.S_UA_MID, "uB_mid": layout.S_UB_MID,
    "delta_mid": layout.S_DELTA_MID, "f_mid": layout.S_F_MID,
    "layer_volume": layout.S_LAYER_VOLUME, "wall_flux": layout.S_WALL_FLUX,
    "volume_defect": layout.S_VOLUME_DEFECT, "small_defect": layout.S_SMALL_DEFECT,
    "courant": layout.S_CFL,
}
#: the dimension coordinates (the same for every run of a sweep)
COORDS: dict[str, Variable] = {
    # not "time": CF checkers take a variable of that name for a CF time (units since a date)
    "rev": Variable(_T, "time in drum revolutions t omega/(2 pi)", scaling="rev"),
    "xi": Variable(_X, "position along the layer x/L (cell centres)", scaling="along"),
    "r": Variable(("r",), "radius r/R (ring centres)", scaling="len", when="bed"),
    "theta": Variable(("theta",), "angle from the downslope direction of the free surface, "
                                  "counter-clockwise", "rad", when="bed"),
    "snapshot": Variable(("snapshot",), "time of the bed snapshot in drum revolutions",
                         scaling="rev", when="snapshots"),
}
#: the scalars of a run that are the attributes of its dataset
RUN_SCALARS = tuple(n for n, v in VARIABLES.items() if not v.dims and not v.sweep)


def coordinate_values(name: str, p: Params, record_every: int = 0, n_rec: int = 0,
                      snap_every: int = 0, n_snap: int = 0) -> np.ndarray:
    """The values of the dimension coordinate ``name`` of runs with the grid of ``p``:
    computed from the grid's sizes alone, so that every run and every file of a sweep
    holds the same numbers, bit for bit. ``rev`` and ``snapshot`` take the recording
    interval and count in bed updates."""
    if name == "xi":
        return (np.arange(p.n_x) + 0.5) * (2.0 / p.n_x) - 1.0
    if name == "r":
        return (np.arange(p.n_r) + 0.5) / p.n_r
    if name == "theta":
        return (np.arange(p.n_theta) + 0.5) * (2.0 * np.pi / p.n_theta)
    if name == "rev":
        return np.arange(n_rec) * record_every / p.n_theta
    if name == "snapshot":
        return np.arange(1, n_snap + 1) * snap_every / p.n_theta
    raise KeyError(name)


#: coordinates that files of drumsweep 0.1.0 named otherwise: old name -> today's
RENAMED_COORDS = {"time": "rev"}


def current_names(ds: xr.Dataset) -> xr.Dataset:
    """``ds``, a run's or a sweep's dataset, with the coordinates of files written by
    earlier releases under today's names (:data:`RENAMED_COORDS`); a dataset with
    today's names is returned as it is. Only a coordinate with drumsweep's scaling
    attribute is renamed: a CF time of another file keeps its name."""
    old = {a: b for a, b in RENAMED_COORDS.items() if a in ds.dims and b not in ds.variables
           and ds[a].attrs.get("scaling") == SCALINGS[COORDS[b].scaling]}
    return ds.rename(old) if old else ds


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
        import xarray as xr

        ds = xr.Dataset(self.data, coords=self.coords)
        ds.attrs = self.attrs
        return ds


def build_output(st: "State", series: np.ndarray, snaps: np.ndarray, rec: int, snap: int,
                 info: dict[str, float], extra: dict[str, float],
                 file_attrs: bool = True) -> RunOutput:
    """The labelled output of a finished run (:data:`VARIABLES`; scalings in the module
    docstring).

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
    if not sc.species:  # one component: the clip creates small beads in proportion
        series = series.copy()
        series[:, layout.S_SMALL_DEFECT] = sc.f_pure * series[:, layout.S_VOLUME_DEFECT]
    values: dict[str, Any] = {name: series[:, col] / scale[VARIABLES[name].scaling]
                              for name, col in SERIES_COLUMNS.items()}
    bed_area = geom.bed_area() if sc.has_bed else 0.0
    values["small_volume"] = (series[:, layout.S_LAYER_SMALL]
                              + series[:, layout.S_BED_SMALL]) / R**2
    values["total_volume"] = (series[:, layout.S_LAYER_VOLUME] + bed_area
                              + series[:, layout.S_BED_CHANGE]) / R**2
    if p.model == "moving":
        values["beta_upper"] = np.degrees(series[:, layout.S_BETA_U])
        values["beta_lower"] = np.degrees(series[:, layout.S_BETA_L])
        values["f_upper"] = series[:, layout.S_F_U]
        values["f_lower"] = series[:, layout.S_F_L]
        values["f_c_in_force"] = series[:, layout.S_F_C]
    values["steps"] = series[:, layout.S_STEPS].astype(np.int32)

    d = st.delta
    if sc.species:
        f = np.where(d > 1e-10 * R, np.clip(st.C / np.where(d > 0, d, 1.0), 0.0, 1.0), 0.0)
    else:
        f = np.full_like(d, sc.f_pure)
    P, _ = shape_factors.py_func(f, p.size_ratio)
    ua, ub = layer_velocities.py_func(st.q, np.where(d > 1e-10 * R, d, np.inf), f,
                                      p.size_ratio, P)
    values["delta"] = d / R
    values["q"] = st.q / (om * R * R)
    values["f"] = f
    values["uA"] = ua / (om * R)
    values["uB"] = ub / (om * R)
    coords: dict[str, Any] = {
        "rev": ("rev", coordinate_values("rev", p, rec, series.shape[0])),
        "xi": ("xi", coordinate_values("xi", p)),
        "x": ("xi", geom.x / R),
    }
    if sc.has_bed:
        coords["r"] = ("r", coordinate_values("r", p))
        coords["theta"] = ("theta", coordinate_values("theta", p))
        values["bed"] = st.image(np.float32)
        if snap and snaps.shape[0] > 0:
            coords["snapshot"] = ("snapshot", coordinate_values("snapshot", p, n_snap=snaps.shape[0],
                                                                snap_every=snap))
            values["bed_snapshots"] = np.asarray(snaps, np.float32)
    data = {name: (VARIABLES[name].dims, v, VARIABLES[name].attrs()) for name, v in values.items()}
    coords = {name: (dims, v, (VARIABLES.get(name) or COORDS[name]).attrs())
              for name, (dims, v) in coords.items()}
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
    while a sweep writes it (its parts folder's ``path.parts/lock`` is locked). A
    symbolic link is followed: the file it names is replaced, the link stays.
    A new file gets the mode a plain ``open()`` gives.
    """
    path = os.fspath(path)
    target = os.path.realpath(path)
    exists = os.path.exists(target)
    if exists and not overwrite:
        raise FileExistsError(
            f"output file {path!r} exists; pass overwrite=True (--overwrite) to replace it")
    try:
        lock = os.open(os.path.join(target + ".parts", "lock"), os.O_RDONLY | os.O_NOFOLLOW)
    except OSError:  # no sweep's parts folder next to it
        lock = -1
    if lock >= 0:
        try:
            fcntl.flock(lock, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            raise FileExistsError(f"output file {path!r} is being written by a running sweep "
                                  f"(its parts folder {target + '.parts'!r} is locked); choose "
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
