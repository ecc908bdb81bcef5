"""Figures of a run's dataset: the drum cross-section (paper Figs. 9/13) and the mid-layer
time series (Figs. 8/10). They take the ``xarray.Dataset`` of :func:`drumsweep.run` (or
one read back from netCDF, or ``drumsweep.orchestrator.single_run`` of a sweep) and draw
on given Axes or on a new pyplot figure."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import xarray as xr
from matplotlib.axes import Axes
from matplotlib.colors import ListedColormap
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, FancyArrowPatch

#: Grey scale for the small-bead fraction: 0 (large beads) dark, 1 (small) light.
#: It stops short of black and white so that light beads stand out from the
#: white background and dark beads from the black outlines.
BED_CMAP = ListedColormap(
    np.repeat(np.linspace(0.18, 0.88, 256)[:, None], 3, axis=1), name="drumsweep_bed")

#: Okabe and Ito's palette: colours that stay apart for readers with the common
#: colour-vision deficiencies (and in greyscale, by lightness, for most pairs)
OKABE_ITO = {"black": "#000000", "orange": "#E69F00", "sky blue": "#56B4E9",
             "bluish green": "#009E73", "yellow": "#F0E442", "blue": "#0072B2",
             "vermillion": "#D55E00", "reddish purple": "#CC79A7"}

#: the attributes of a run that place its bed in the drum (``surface_line``, ``surface_tilt``)
BED_ATTRS = ("H_over_R", "L_over_R", "param_beta_small_deg")

#: colour of the free surface in the bed plot
SURFACE_COLOUR = OKABE_ITO["orange"]

SERIES_STYLE = {
    # name: (legend label, colour)
    "q_mid": ("$q(0)$", OKABE_ITO["black"]),
    "uA_mid": ("$u_A(0)$, small beads", OKABE_ITO["blue"]),
    "uB_mid": ("$u_B(0)$, large beads", OKABE_ITO["vermillion"]),
    "delta_mid": (r"$\delta(0)$", OKABE_ITO["bluish green"]),
    "beta_upper": ("upper segment", OKABE_ITO["reddish purple"]),
    "beta_lower": ("lower segment", OKABE_ITO["sky blue"]),
}

#: the panels of ``plot_series``, top to bottom: (variables, y label); the last one
#: only for the moving interface
SERIES_PANELS = (
    (("q_mid",), "volume flux\n" + r"$q(0)\,/\,\omega R^2$"),
    (("uA_mid", "uB_mid"), "velocity\n" + r"$u(0)\,/\,\omega R$"),
    (("delta_mid",), "thickness\n" + r"$\delta(0)\,/\,R$"),
    (("beta_upper", "beta_lower"), "segment angle"),
)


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


def surface_line(ds: xr.Dataset, t: float = math.nan
                 ) -> tuple[np.ndarray, np.ndarray, tuple[float, ...]]:
    """The free surface in the surface-aligned frame (units of R), from the upper end.

    The chord ``y = -H`` from ``x = -L`` to ``L``; with the moving interface
    (``beta_upper`` and ``beta_lower`` on ``rev``, attribute ``param_x_c``)
    three segments: the central one on the chord for ``|x| <= x_c`` and the
    outer ones turned about ``x = -x_c`` and ``+x_c`` by their angle minus the
    small beads' dynamic angle at the time sample nearest ``t`` (NaN: the last),
    each ending on the wall (``drumsweep/kernels/interface.py``).

    Returns
    -------
    x, y : the corners of the line, from the upper end.
    angles : the lab angle of each segment below the horizontal [degree], from the upper end.
    """
    H = float(ds.attrs["H_over_R"])
    L = float(ds.attrs["L_over_R"])
    beta_c = float(ds.attrs["param_beta_small_deg"])
    moving = "beta_upper" in ds and "beta_lower" in ds and "param_x_c" in ds.attrs
    if not moving or ds["beta_upper"].dims != ("rev",) or ds.sizes["rev"] == 0:
        return np.array([-L, L]), np.array([-H, -H]), (beta_c,)
    k = -1 if not math.isfinite(t) else int(np.argmin(np.abs(ds["rev"].values - t)))
    x_c = float(ds.attrs["param_x_c"])
    xs, ys, angles = [], [], []
    for name, hinge, root in (("beta_upper", -x_c, -1.0), ("beta_lower", x_c, 1.0)):
        angles.append(float(ds[name].values[k]))
        tan = math.tan(math.radians(angles[-1] - beta_c))
        # the wall crossing of y = b - tan x, b = -H + hinge tan, beyond the hinge
        b = -H + hinge * tan
        disc = (b * tan) ** 2 - (1.0 + tan * tan) * (b * b - 1.0)
        x_end = (b * tan + root * math.sqrt(max(disc, 0.0))) / (1.0 + tan * tan)
        xs.append((x_end, hinge))
        ys.append((b - tan * x_end, -H))
    x = np.array([xs[0][0], xs[0][1], xs[1][1], xs[1][0]])
    y = np.array([ys[0][0], ys[0][1], ys[1][1], ys[1][0]])
    return x, y, (angles[0], beta_c, angles[1])


def _select_bed(ds: xr.Dataset, snapshot: float | None) -> tuple[xr.DataArray, float]:
    """The bed image to draw and its time [rev]."""
    if "bed" not in ds:
        scene = ds.attrs.get("scene", "?")
        raise ValueError(f"the dataset has no bed to draw (scene {scene!r} carries no bed)")
    if snapshot is None:
        bed = ds["bed"]
        t = float(ds["rev"][-1]) if "rev" in ds.coords and ds.sizes.get("rev", 0) else math.nan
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


def bed_legend_handles(angles: Sequence[float] = ()) -> list[Line2D]:
    """Legend entries of ``plot_bed``: the free surface (with the angles of its segments
    [degree], if given) and the sense of rotation."""
    deg = "\N{DEGREE SIGN}"
    tilt = (f" at {angles[0]:.3g}{deg}" if len(angles) == 1 else
            f" (segments at {', '.join(f'{a:.3g}{deg}' for a in angles)})" if angles else "")
    return [Line2D([], [], color=SURFACE_COLOUR, lw=1.8,
                   label=f"free surface{tilt},\nalong which the thin flowing layer runs"),
            Line2D([], [], ls="", marker="$\u21bb$", ms=11, color="0.35",
                   label="drum turns clockwise")]


def plot_bed(ds: xr.Dataset, ax: Axes | None = None, snapshot: float | None = None,
             colorbar: bool = True, legend: bool = True) -> Axes:
    """Draw the drum's cross-section: bed composition, free surface and wall.

    Parameters
    ----------
    ds : dataset of one run with ``bed`` on (``r`` [R], ``theta`` [rad, counter-
        clockwise from the downslope direction of the surface]) and the
        attributes ``BED_ATTRS``: ``H_over_R``, ``L_over_R`` and ``param_beta_small_deg``.
    ax : Axes to draw on (default: a new pyplot figure).
    snapshot : time [rev] of the bed snapshot to draw (the nearest one in
        ``bed_snapshots``); None draws the final bed.
    colorbar : add a colour bar for the small-bead fraction.
    legend : add a legend under the drum for the free surface and the rotation.

    Returns
    -------
    The Axes. Its artists carry labels: "bed" (the mesh), "free surface" (the
    orange line, ``surface_line``: the chord at the small beads' dynamic angle
    ``beta_small_deg``, or with the moving interface its three segments at the
    time drawn; the bed lies below it and the thin flowing layer runs along it,
    downslope from lab left to right; the layer's thickness, a few per cent of
    R, is not drawn), "drum wall", "rotation" (an arrow showing the clockwise
    sense of rotation). The legend under the drum says what the line and the
    arrow are.
    """
    bed, t = _select_bed(ds, snapshot)
    missing = [name for name in BED_ATTRS if name not in ds.attrs]
    if missing:
        raise ValueError(f"not a drumsweep run: no {', '.join(missing)} (plot_bed needs the "
                         f"attributes {', '.join(BED_ATTRS)} of a run)")
    if ax is None:
        import matplotlib.pyplot as plt

        _, ax = plt.subplots(figsize=(5.6, 4.8), layout="constrained")
    beta = surface_tilt(ds)
    r_e = _edges(ds["r"].values, lower=0.0)
    th_e = _edges(ds["theta"].values)
    rr, tt = np.meshgrid(r_e, th_e, indexing="ij")
    X, Y = to_lab(rr * np.cos(tt), rr * np.sin(tt), beta)
    frac = np.ma.masked_invalid(np.asarray(bed.values, dtype=float))
    mesh = ax.pcolormesh(X, Y, frac, cmap=BED_CMAP, vmin=0.0, vmax=1.0, shading="flat",
                         antialiased=False, linewidth=0, label="bed",
                         rasterized=True)  # a vector file: one image, not a path per cell

    sx, sy, angles = surface_line(ds, t)
    sx, sy = to_lab(sx, sy, beta)
    ax.plot(sx, sy, color=SURFACE_COLOUR, lw=1.8, solid_capstyle="round", solid_joinstyle="round",
            label="free surface")
    ax.add_patch(Circle((0.0, 0.0), 1.0, fill=False, ec="black", lw=1.5, label="drum wall"))
    _rotation_arrow(ax)

    ax.set_aspect("equal")
    ax.set_xlim(-1.1, 1.1)
    ax.set_ylim(-1.1, 1.1)
    ax.set_axis_off()
    ax.set_title(f"{_run_head(ds)}, {f't = {t:.4g} rev' if math.isfinite(t) else 'final bed'}"
                 f"\n{_run_title(ds)}".strip(), fontsize=10)
    if legend:
        ax.legend(handles=bed_legend_handles(angles), loc="upper center",
                  bbox_to_anchor=(0.5, 0.0), frameon=False, fontsize=9, handlelength=1.8)
    if colorbar:
        cb = ax.figure.colorbar(mesh, ax=ax, shrink=0.7, pad=0.02, ticks=[0, 0.25, 0.5, 0.75, 1])
        cb.set_label("small-bead fraction (0 large, 1 small)")
    return ax


def _run_head(ds: xr.Dataset) -> str:
    """The first words of a run's title: scene and interface model, e.g. "core, moving interface"."""
    model = ds.attrs.get("param_model")
    return f"{ds.attrs.get('scene', '?')}" + (f", {model} interface" if model else "")


def _run_title(ds: xr.Dataset) -> str:
    """The second title line of a run's figure: its sweep and run, fill, rotation rate, size ratio."""
    a = ds.attrs
    details = []
    if "sweep_name" in a and "run" in a:
        details.append(f"{a['sweep_name']} run {a['run']}")
    if "param_fill" in a:
        details.append(f"fill {a['param_fill']:.3g}")
    if "param_omega_rpm" in a:
        details.append(f"{a['param_omega_rpm']:.3g} rpm")
    if "param_size_ratio" in a:
        details.append(f"$d_s/d_l$ = {a['param_size_ratio']:.3g}")
    return ", ".join(details)


def plot_series(ds: xr.Dataset, axes: Sequence[Axes] | None = None) -> Figure:
    """The mid-layer time series of Figs. 8/10 (and 14) against time [rev].

    Stacked panels on one time axis (``SERIES_PANELS``): the volume flux
    ``q_mid``; the velocities ``uA_mid`` and ``uB_mid``; the thickness
    ``delta_mid``; with the moving interface also the angles of the upper and
    lower surface segments, ``beta_upper`` and ``beta_lower`` (ticks at the
    dynamic angles beta_A and beta_B between which they turn). Each panel has
    one quantity and one y axis; legends sit to the right of the panels.

    Parameters
    ----------
    ds : dataset of one run (series on ``rev``).
    axes : Axes to draw on, one per panel, top to bottom (3, or 4 with the
        moving interface); default: a new pyplot figure.

    Returns
    -------
    The Figure.
    """
    missing = [v for v in ("q_mid", "uA_mid", "uB_mid", "delta_mid") if v not in ds]
    if missing:
        raise ValueError(f"the dataset has no time series {', '.join(missing)}")
    if ds["q_mid"].dims != ("rev",):
        raise ValueError(
            f"q_mid has dims {ds['q_mid'].dims}: plot_series draws one run, dims ('rev',); "
            "select one first, e.g. ds.isel(run=0)")
    panels = [p for p in SERIES_PANELS if all(v in ds for v in p[0])]
    if axes is None:
        import matplotlib.pyplot as plt

        _, axes = plt.subplots(len(panels), 1, sharex=True, layout="constrained",
                               figsize=(6.4, 1.45 * len(panels) + 0.9))
    axes = list(np.atleast_1d(axes))
    if len(axes) != len(panels):
        raise ValueError(f"axes has {len(axes)} Axes: allowed {len(panels)}, one per panel "
                         f"({', '.join('/'.join(p[0]) for p in panels)})")
    t = ds["rev"].values
    for ax, (names, ylabel) in zip(axes, panels):
        # the lower segment is drawn wide and under the upper one, so both stay visible
        # where they coincide
        widths = {"beta_lower": 3.0}
        for name in names:
            label, colour = SERIES_STYLE[name]
            y = np.asarray(ds[name].values, dtype=float)
            mean = running_mean(t, y)
            if mean is not None:  # a chattering trace: faint, under its running mean
                ax.plot(t, y, color=colour, lw=0.6, alpha=0.35, zorder=1.0)
                y = mean
            ax.plot(t, y, color=colour, lw=widths.get(name, 1.4), label=label,
                    zorder=1.5 if name in widths else 2.0, solid_capstyle="butt")
            if mean is not None and len(names) == 1:
                ax.text(0.99, 0.96, f"running mean over {CHATTER_WINDOW_REV:g} rev; raw faint",
                        transform=ax.transAxes, ha="right", va="top", fontsize=7, alpha=0.8)
        ax.set_ylabel(ylabel, fontsize=10)
        ax.grid(True, alpha=0.3)
        ax.tick_params(labelsize=9)
        if len(names) > 1:
            ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), frameon=False, fontsize=9,
                      handlelength=1.6)
        if "beta_upper" in names:
            _angle_ticks(ax, ds)
    for ax in axes[:-1]:
        ax.tick_params(labelbottom=False)
    axes[-1].set_xlabel("time [rev]", fontsize=10)
    if len(t) > 1:
        axes[-1].set_xlim(t[0], t[-1])
    axes[0].set_title(f"{_run_head(ds)}: layer midpoint x = 0\n{_run_title(ds)}".strip(),
                      fontsize=10)
    return axes[0].figure


#: the window of the running mean drawn over a chattering series [rev]
CHATTER_WINDOW_REV = 0.02


def running_mean(t: np.ndarray, y: np.ndarray, window: float = CHATTER_WINDOW_REV,
                 ratio: float = 3.0) -> np.ndarray | None:
    """The centred running mean of ``y`` over ``window`` revolutions when the series chatters
    (its total variation more than ``ratio`` times the mean's), else None."""
    if len(t) < 8 or not np.all(np.isfinite(y)):
        return None
    n = int(round(window / float(np.median(np.diff(t)))))
    if n < 2:
        return None
    kernel = np.ones(n) / n
    pad = np.concatenate([np.full(n // 2, y[0]), y, np.full(n - 1 - n // 2, y[-1])])
    mean = np.convolve(pad, kernel, mode="valid")
    tv_raw, tv_mean = np.abs(np.diff(y)).sum(), np.abs(np.diff(mean)).sum()
    return mean if tv_raw > ratio * max(tv_mean, 1e-300) else None


def _angle_ticks(ax: Axes, ds: xr.Dataset) -> None:
    """Ticks at the dynamic angles beta_A and beta_B, and a margin around them."""
    a = ds.attrs
    if "param_beta_small_deg" not in a or "param_beta_large_deg" not in a:
        return
    lo, hi = float(a["param_beta_small_deg"]), float(a["param_beta_large_deg"])
    ax.set_yticks([lo, hi], [f"$\\beta_A$ = {lo:.3g}\N{DEGREE SIGN}",
                             f"$\\beta_B$ = {hi:.3g}\N{DEGREE SIGN}"])
    data = [np.nanmin(ax.dataLim.intervaly), np.nanmax(ax.dataLim.intervaly)]
    bottom, top = min(lo, hi, *data), max(lo, hi, *data)
    pad = 0.15 * (top - bottom)
    ax.set_ylim(bottom - pad, top + pad)
