"""Figures of a run's dataset: the drum cross-section (paper Figs. 9/13) and
the mid-layer time series (Figs. 8/10).

The functions take the ``xarray.Dataset`` of :func:`drumsweep.run` (or one
read back from netCDF) and draw on given Axes or on a new pyplot figure, so
they work in notebooks as well as from ``drumsweep plot``. Importing this
module does not choose a matplotlib backend.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np
import xarray as xr
from matplotlib.axes import Axes
from matplotlib.colors import ListedColormap
from matplotlib.figure import Figure
from matplotlib.patches import Circle, FancyArrowPatch

#: Grey scale for the small-bead fraction: 0 (large beads) dark, 1 (small) light.
#: It stops short of black and white so that light beads stand out from the
#: white background and dark beads from the black outlines.
BED_CMAP = ListedColormap(
    np.repeat(np.linspace(0.18, 0.88, 256)[:, None], 3, axis=1), name="drumsweep_bed")

SERIES_STYLE = {
    # name: (label, colour)
    "uA_mid": ("$u_A(0)$ small", "tab:blue"),
    "uB_mid": ("$u_B(0)$ large", "tab:red"),
    "q_mid": ("$q(0)$", "black"),
    "delta_mid": (r"$\delta(0)$", "tab:green"),
}


def _pretty_units(units: str) -> str:
    """'omega R^2' -> 'ω R²' for axis labels."""
    omega, squared = "\N{GREEK SMALL LETTER OMEGA}", "\N{SUPERSCRIPT TWO}"
    return units.replace("omega", omega).replace("^2", squared)


def _units(var: xr.DataArray) -> str:
    return _pretty_units(str(var.attrs.get("units", "?")))


def _edges(centres: np.ndarray, lower: float | None = None) -> np.ndarray:
    """Cell edges from (uniformly or smoothly spaced) cell centres."""
    c = np.asarray(centres, dtype=float)
    e = np.empty(len(c) + 1)
    e[1:-1] = 0.5 * (c[1:] + c[:-1])
    e[0] = c[0] - (e[1] - c[0])
    e[-1] = c[-1] + (c[-1] - e[-2])
    if lower is not None:
        e[0] = max(e[0], lower)
    return e


def surface_tilt(ds: xr.Dataset) -> float:
    """Lab tilt of the free surface [rad]: the dynamic angle of the small beads."""
    return math.radians(float(ds.attrs["param_beta_small_deg"]))


def to_lab(x: np.ndarray, y: np.ndarray, beta: float) -> tuple[np.ndarray, np.ndarray]:
    """Surface-aligned frame (x downslope, units of R) -> lab frame.

    Turns clockwise by ``beta`` so that the upper end of the layer (x = -L)
    is at the top left and the surface falls to the right at the angle beta.
    """
    c, s = math.cos(beta), math.sin(beta)
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    return c * x + s * y, -s * x + c * y


def _select_bed(ds: xr.Dataset, snapshot: float | None) -> tuple[xr.DataArray, float]:
    """The bed image to draw and its time [rev]."""
    if "bed" not in ds:
        scene = ds.attrs.get("scene", "?")
        raise ValueError(f"the dataset has no bed to draw (scene {scene!r} carries no bed)")
    if snapshot is None:
        bed = ds["bed"]
        t = float(ds["time"][-1]) if "time" in ds.coords and ds.sizes.get("time", 0) else math.nan
    else:
        if "bed_snapshots" not in ds or ds.sizes.get("snapshot", 0) == 0:
            raise ValueError(
                f"snapshot={snapshot!r} is invalid: the run has no bed snapshots "
                "(rerun with --snapshot-every-rev > 0)")
        times = ds["snapshot"].values.astype(float)
        k = int(np.argmin(np.abs(times - snapshot)))
        spacing = float(np.min(np.diff(times))) if len(times) > 1 else float(times[0])
        if not abs(times[k] - snapshot) <= 0.5 * spacing + 1e-9:
            raise ValueError(
                f"snapshot={snapshot!r} is invalid: allowed a time near one of the "
                f"{len(times)} bed snapshots, {times[0]:g} to {times[-1]:g} rev")
        bed = ds["bed_snapshots"].isel(snapshot=k)
        t = float(times[k])
    if bed.dims != ("r", "theta"):
        raise ValueError(
            f"bed has dims {bed.dims}: plot_bed draws one run, dims ('r', 'theta'); "
            "select one first, e.g. ds.isel(run=0)")
    return bed, t


def _rotation_arrow(ax: Axes, radius: float = 1.05, half_angle: float = 0.35) -> None:
    """A clockwise arrow under the drum: the bed turns clockwise, rising on the left."""
    a0, a1 = -0.5 * math.pi + half_angle, -0.5 * math.pi - half_angle
    start = (radius * math.cos(a0), radius * math.sin(a0))
    end = (radius * math.cos(a1), radius * math.sin(a1))
    ax.add_patch(FancyArrowPatch(
        start, end, connectionstyle=f"arc3,rad={-math.tan(0.5 * half_angle):.6f}",
        arrowstyle="-|>", mutation_scale=12, lw=1.2, color="0.35", label="rotation"))


def plot_bed(ds: xr.Dataset, ax: Axes | None = None, snapshot: float | None = None,
             colorbar: bool = True) -> Axes:
    """Draw the drum's cross-section: bed composition, free surface and wall.

    Parameters
    ----------
    ds : dataset of one run with ``bed`` on (``r`` [R], ``theta`` [rad, counter-
        clockwise from the downslope direction of the surface]) and the
        attributes ``H_over_R``, ``L_over_R`` and ``param_beta_small_deg``.
    ax : Axes to draw on (default: a new pyplot figure).
    snapshot : time [rev] of the bed snapshot to draw (the nearest one in
        ``bed_snapshots``); None draws the final bed.
    colorbar : add a colour bar for the small-bead fraction.

    Returns
    -------
    The Axes. Its artists carry labels: "bed" (the mesh), "free surface",
    "drum wall", "rotation" (an arrow showing the clockwise sense of rotation).
    """
    bed, t = _select_bed(ds, snapshot)
    if ax is None:
        import matplotlib.pyplot as plt

        _, ax = plt.subplots(figsize=(5.6, 4.8), layout="constrained")
    beta = surface_tilt(ds)
    H = float(ds.attrs["H_over_R"])
    L = float(ds.attrs["L_over_R"])

    r_e = _edges(ds["r"].values, lower=0.0)
    th_e = _edges(ds["theta"].values)
    rr, tt = np.meshgrid(r_e, th_e, indexing="ij")
    X, Y = to_lab(rr * np.cos(tt), rr * np.sin(tt), beta)
    frac = np.ma.masked_invalid(np.asarray(bed.values, dtype=float))
    mesh = ax.pcolormesh(X, Y, frac, cmap=BED_CMAP, vmin=0.0, vmax=1.0, shading="flat",
                         antialiased=False, linewidth=0, label="bed")

    sx, sy = to_lab(np.array([-L, L]), np.array([-H, -H]), beta)
    ax.plot(sx, sy, color="tab:orange", lw=1.8, solid_capstyle="round", label="free surface")
    ax.add_patch(Circle((0.0, 0.0), 1.0, fill=False, ec="black", lw=1.5, label="drum wall"))
    _rotation_arrow(ax)

    ax.set_aspect("equal")
    ax.set_xlim(-1.1, 1.1)
    ax.set_ylim(-1.1, 1.1)
    ax.set_axis_off()
    scene = ds.attrs.get("scene", "?")
    when = f"t = {t:.4g} rev" if math.isfinite(t) else "final bed"
    a = ds.attrs
    details = []
    if "param_fill" in a:
        details.append(f"fill {a['param_fill']:.3g}")
    if "param_omega_rpm" in a:
        details.append(f"{a['param_omega_rpm']:.3g} rpm")
    if "param_size_ratio" in a:
        details.append(f"$d_s/d_l$ = {a['param_size_ratio']:.3g}")
    ax.set_title(f"{scene}, {when}\n{', '.join(details)}".strip(), fontsize=10)
    if colorbar:
        cb = ax.figure.colorbar(mesh, ax=ax, shrink=0.7, pad=0.02, ticks=[0, 0.25, 0.5, 0.75, 1])
        cb.set_label("small-bead fraction (0 large, 1 small)")
    return ax


def plot_series(ds: xr.Dataset, axes: Sequence[Axes] | None = None) -> Figure:
    """The mid-layer time series of Figs. 8/10 against time [rev].

    Top panel: ``uA_mid`` and ``uB_mid`` (left axis) and ``q_mid`` (right
    axis, its units differ); bottom panel: ``delta_mid``.

    Parameters
    ----------
    ds : dataset of one run (series on ``time``).
    axes : two Axes (top, bottom) to draw on; default: a new pyplot figure.

    Returns
    -------
    The Figure (``fig.axes`` holds the two panels and the flux axis).
    """
    missing = [v for v in ("q_mid", "uA_mid", "uB_mid", "delta_mid") if v not in ds]
    if missing:
        raise ValueError(f"the dataset has no time series {', '.join(missing)}")
    if ds["q_mid"].dims != ("time",):
        raise ValueError(
            f"q_mid has dims {ds['q_mid'].dims}: plot_series draws one run, dims ('time',); "
            "select one first, e.g. ds.isel(run=0)")
    if axes is None:
        import matplotlib.pyplot as plt

        _, axes = plt.subplots(2, 1, sharex=True, figsize=(6.4, 5.2), layout="constrained",
                               gridspec_kw={"height_ratios": [2, 1]})
    ax_u, ax_d = axes
    t = ds["time"].values
    lines = []
    for name in ("uA_mid", "uB_mid"):
        label, colour = SERIES_STYLE[name]
        lines += ax_u.plot(t, ds[name].values, color=colour, lw=1.4, label=label)
    ax_u.set_ylabel(f"velocity at x = 0 [{_units(ds['uA_mid'])}]")
    ax_q = ax_u.twinx()
    label, colour = SERIES_STYLE["q_mid"]
    lines += ax_q.plot(t, ds["q_mid"].values, color=colour, lw=1.4, ls="--", label=label)
    ax_q.set_ylabel(f"volume flux at x = 0 [{_units(ds['q_mid'])}]")
    ax_u.legend(lines, [ln.get_label() for ln in lines], loc="best", fontsize=9)

    label, colour = SERIES_STYLE["delta_mid"]
    ax_d.plot(t, ds["delta_mid"].values, color=colour, lw=1.4, label=label)
    ax_d.set_ylabel(f"thickness at x = 0 [{_units(ds['delta_mid'])}]")
    ax_d.set_xlabel(f"time [{ds['time'].attrs.get('units', 'rev')}]")
    for ax in (ax_u, ax_d):
        ax.grid(True, alpha=0.3)
    if len(t) > 1:
        ax_d.set_xlim(t[0], t[-1])
    ax_u.set_title(f"{ds.attrs.get('scene', '?')}: layer midpoint", fontsize=10)
    return ax_u.figure
