"""Figures of a sweep: the regime map (where streaks form) and a grid of final beds.

Users reach them as ``drumsweep.plotting.plot_regime`` and ``plot_beds``. Both
take a sweep dataset (flat, as read from the file), choose two axes (and a
facet), fix every other axis at one value (given, or the middle one) and read
only the variables they draw; the regime map also draws the scattered runs of
the slice (``drumsweep refine``). Importing this module does not choose a
matplotlib backend.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import xarray as xr
from matplotlib import rcParams
from matplotlib.axes import Axes
from matplotlib.collections import LineCollection
from matplotlib.colors import to_rgb
from matplotlib.figure import Figure
from matplotlib.font_manager import FontProperties
from matplotlib.patches import Rectangle
from matplotlib.ticker import NullLocator

from ..analysis import AGREEMENT, REGIME_WALL_PENETRATION, REGIMES, UNDECIDED, ensemble_regime
from ..params import Params
from ..sweepfile import (
    cell_edges,
    format_value,
    grid,
    leader,
    require_grid,
    select,
    single_run,
    sweep_axes,
)
from .run import bed_legend_handles, plot_bed

#: colour of each regime (``drumsweep.analysis.REGIMES``): grey and two hues of Okabe and
#: Ito's palette, which stay apart for readers with any of the common colour-vision deficiencies
REGIME_COLOURS = {"none": "#BBBBBB", "partial": "#E69F00", "streaks": "#0072B2"}
#: label, colour and marker of runs that ended without metrics (status other than ok, pending)
FAILED = "failed"
FAILED_COLOUR = "#FFFFFF"
FAILED_MARKER = "x"
#: marker of a scattered run (off the grid: ``on_grid == 0``, e.g. added by ``drumsweep refine``)
SCATTERED_MARKER = "o"
#: weight of a regime's colour against white at shade 0 (at shade 1 the weight is 1)
SHADE_FLOOR = 0.15
#: regimes shaded by the streak penetration (or another shade variable in [0, 1])
SHADED = ("partial", "streaks")
#: display form of UDUNITS strings in axis labels ("1": no unit shown)
DISPLAY_UNITS = {"1": "", "1/min": "rpm", "degree": "\N{DEGREE SIGN}"}


def _squeeze(g: xr.Dataset, keep_dims: list[str]) -> xr.Dataset:
    lead = [grp[0] for grp in sweep_axes(g)]
    return g.isel({d: 0 for d in lead if d not in keep_dims})


def _axis_meta(name: str) -> tuple[str, str]:
    """Long name and display unit of a sweep axis (see ``axis_label``)."""
    fields = Params.field_names()
    base = name[:-len("_offset")] if name.endswith("_offset") else None
    if name in fields:
        meta = Params.field_meta(name)
        long = meta["long_name"]
    elif base in fields:
        meta = Params.field_meta(base)
        long = f"offset of the {meta['long_name']}"
    else:
        return name, ""
    return long, DISPLAY_UNITS.get(meta["units"], meta["units"])


def axis_label(name: str) -> str:
    """Physical name of a sweep axis with its unit: ``omega_rpm`` -> "drum rotation rate [rpm]".

    A ``Params`` field takes ``long_name`` and ``units`` from ``Params.field_meta``
    (shown as in ``DISPLAY_UNITS``; dimensionless "1" is not shown); an offset
    axis ``<field>_offset`` is "offset of the <field's long name>"; a label axis
    (``case``) keeps its name.
    """
    long, unit = _axis_meta(name)
    return f"{long} [{unit}]" if unit else long


def axis_value(name: str, value: object) -> str:
    """An axis and a value: "drum rotation rate = 1.5 rpm", "fill fraction = 0.5"."""
    long, unit = _axis_meta(name)
    return f"{long} = {format_value(value, 3)}" + (f" {unit}" if unit else "")


def regime_labels(status: np.ndarray, regime: np.ndarray) -> np.ndarray:
    """The label of each run: its regime if ``status`` is "ok", ``FAILED`` if it ended
    otherwise, "" if it has not run (pending)."""
    status = np.asarray(status).astype(str)
    out = np.where(status == "ok", np.asarray(regime).astype(str), FAILED).astype(object)
    out[status == "pending"] = ""
    return out


def cell_colours(labels: np.ndarray, shade: np.ndarray) -> np.ndarray:
    """RGBA colour of each cell from its label and shade.

    A regime in ``SHADED`` mixes its colour with white, the colour's weight
    running from ``SHADE_FLOOR`` at shade 0 to 1 at shade 1 (the shade is
    clipped to [0, 1]; NaN counts as 0), so a deeper colour is a longer streak;
    "none" and ``FAILED`` keep their colour; a cell without a label is transparent.
    """
    labels = np.asarray(labels, dtype=object)
    s = np.clip(np.nan_to_num(np.asarray(shade, dtype=float), nan=0.0), 0.0, 1.0)
    rgba = np.zeros(labels.shape + (4,))
    colours = REGIME_COLOURS | {FAILED: FAILED_COLOUR}
    for name, colour in colours.items():
        m = labels == name
        base = np.array(to_rgb(colour))
        if name in SHADED:
            w = SHADE_FLOOR + (1.0 - SHADE_FLOOR) * s[m]
            rgba[m, :3] = 1.0 - w[:, None] * (1.0 - base)
        else:
            rgba[m, :3] = base
        rgba[m, 3] = 1.0
    return rgba


def label_boundaries(labels: np.ndarray, x_edges: np.ndarray, y_edges: np.ndarray
                     ) -> list[list[tuple[float, float]]]:
    """Line segments on the cell edges between neighbouring cells with different labels.

    ``labels`` has shape (len(y_edges) - 1, len(x_edges) - 1); cells without a
    label (runs not done) draw no boundary.
    """
    labels = np.asarray(labels, dtype=object)
    segments = []
    diff_x = (labels[:, 1:] != labels[:, :-1]) & (labels[:, 1:] != "") & (labels[:, :-1] != "")
    for i, j in zip(*np.nonzero(diff_x)):
        segments.append([(x_edges[j + 1], y_edges[i]), (x_edges[j + 1], y_edges[i + 1])])
    diff_y = (labels[1:, :] != labels[:-1, :]) & (labels[1:, :] != "") & (labels[:-1, :] != "")
    for i, j in zip(*np.nonzero(diff_y)):
        segments.append([(x_edges[j], y_edges[i + 1]), (x_edges[j + 1], y_edges[i + 1])])
    return segments


def _title(ds: xr.Dataset, what: str, fixed: dict[str, object]) -> str:
    head = f"{what}: {ds.attrs.get('sweep_name', 'sweep')}"
    if fixed:
        head += "\n" + ", ".join(axis_value(k, v) for k, v in fixed.items())
    return head


def _set_axis(ax: Axes, which: str, values: np.ndarray, edges: np.ndarray, scale: str,
              label: str) -> np.ndarray:
    """Limits, scale, ticks at the grid's values and label of one axis; the values' positions."""
    numeric = values.dtype.kind in "fiu"
    pos = values.astype(float) if numeric else np.arange(len(values), dtype=float)
    getattr(ax, f"set_{which}scale")(scale)
    getattr(ax, f"set_{which}lim")(edges[0], edges[-1])
    if not numeric or len(values) <= 8:
        texts = [format_value(v) for v in values]
        getattr(ax, f"set_{which}ticks")(pos, _spaced(ax, which, pos, texts, edges, scale))
        getattr(ax, f"{which}axis").set_minor_locator(NullLocator())
    getattr(ax, f"set_{which}label")(label, fontsize=10)
    return pos


def _spaced(ax: Axes, which: str, pos: np.ndarray, texts: list[str], edges: np.ndarray,
            scale: str) -> list[str]:
    """``texts`` with every label that would touch the previous shown one left blank (the tick
    stays), judged from the axes' size on the figure and the tick labels' font size."""
    size = FontProperties(size=rcParams[f"{which}tick.labelsize"]).get_size_in_points()
    box = ax.get_position()
    inches = (box.width * ax.figure.get_figwidth() if which == "x"
              else box.height * ax.figure.get_figheight())
    f = np.log if scale == "log" else np.asarray
    lo, hi = f(float(edges[0])), f(float(edges[-1]))
    at = (f(pos) - lo) / (hi - lo) * 0.8 * inches * 72.0  # points along the axis, some margin
    extent = [(0.6 * size * len(t) if which == "x" else 1.2 * size) + 3.0 for t in texts]
    out, last = [], None
    for k, t in enumerate(texts):
        if last is None or at[k] - at[last] >= 0.5 * (extent[k] + extent[last]):
            out.append(t)
            last = k
        else:
            out.append("")
    return out


def _regime_key(ax: Axes, failed: bool, pending: bool, counts: bool,
                scattered: bool = False) -> None:
    """The key: each regime's colours over the streak penetrations it can have, and the
    marks of failed runs, runs not done and the streak count (those shown in the map)."""
    p = np.concatenate([[0.0], np.linspace(0.05, 1.0, 96)])
    p_edges = np.concatenate([[-0.03], [0.05], 0.5 * (p[2:] + p[1:-1]), [1.0]])
    allowed = {"none": p <= 0.0, "partial": p > 0.0,
               "streaks": p >= REGIME_WALL_PENETRATION - 1e-9, FAILED: p <= 0.0}
    rows = list(REGIMES)[::-1] + ([FAILED] if failed else [])
    names = list(rows)
    for k, name in enumerate(rows):
        labels = np.where(allowed[name], name, "").astype(object)[None, :]
        ax.pcolormesh(p_edges, [k - 0.4, k + 0.4], cell_colours(labels, p[None, :]),
                      shading="flat", edgecolors="none", rasterized=True)
        if name in ("none", FAILED):
            ax.add_patch(_outline(p_edges[0], p_edges[1], k))
        if name == FAILED:
            ax.plot([0.01], [k], ls="", marker=FAILED_MARKER, color="0.3", ms=5)
    if pending:
        ax.add_patch(_outline(p_edges[0], p_edges[1], len(names)))
        names.append("not run yet")
    if counts:
        ax.add_patch(_outline(p_edges[0], p_edges[1], len(names)))
        ax.text(0.01, len(names), "n", ha="center", va="center", fontsize=8)
        names.append("n: streak count")
    if scattered:
        ax.plot([0.01], [len(names)], ls="", marker=SCATTERED_MARKER, ms=5, mfc="white",
                mec="black", mew=0.6)
        names.append("run off the grid")
    ax.set_yticks(range(len(names)), names)
    ax.set_ylim(len(names) - 0.5, -0.5)
    ax.set_xlim(-0.04, 1.0)
    ax.set_xticks([0, REGIME_WALL_PENETRATION, 1], ["0", format_value(REGIME_WALL_PENETRATION), "1"])
    ax.set_xlabel("streak penetration", fontsize=9)
    ax.tick_params(labelsize=9, length=2)
    ax.tick_params(axis="y", length=0)
    for side in ("top", "right", "left"):
        ax.spines[side].set_visible(False)
    ax.set_box_aspect(0.25 * len(names))
    ax.set_title("regime", fontsize=10)


def _outline(x0: float, x1: float, k: int) -> Rectangle:
    return Rectangle((x0, k - 0.4), x1 - x0, 0.8, fill=False, ec="0.3", lw=0.5)


def plot_regime(ds: xr.Dataset, x: str, y: str, facet: str | None = None,
                sel: Mapping[str, object] | None = None, shade: str = "streak_penetration",
                counts: bool | None = None) -> Figure:
    """Regime map over two axes of a sweep: regime as colour, streak penetration as shade.

    Every grid run is a cell (``cell_edges``: halfway to its neighbours) coloured by
    its regime (``REGIME_COLOURS``: "none" grey, "partial" orange, "streaks"
    blue) or white with a cross if it failed; within "partial" and "streaks" a
    deeper colour is a larger ``shade`` (``cell_colours``). Black lines separate
    neighbouring cells of different labels; the number in a cell is its streak
    count. A key on the right shows the colours over the penetrations each
    regime can have ("streaks" needs ``REGIME_WALL_PENETRATION``).

    Scattered runs of the slice (``on_grid == 0``, such as ``drumsweep refine``
    adds) are circles in the same colours, drawn over the cells; when a panel
    has any, its boundary is drawn through all its runs instead
    (:func:`boundary_segments`: the midpoints of the
    edges of a Delaunay triangulation whose ends differ, in coordinates
    normalised to the panel). A slice with scattered runs only has no cells.

    Parameters
    ----------
    ds : a sweep dataset with ``regime``, ``status``, ``streak_count`` and ``shade``.
    x, y : axes on the horizontal and vertical axis (labelled with ``axis_label``).
    facet : an axis with one panel per value.
    sel : values of the other axes (default: the middle value of each).
    shade : a variable on ``run`` with values in [0, 1] that shades the cells, such
        as a streak probability computed over repeated runs.
    counts : write the streak count in the cells (default: when both axes have at
        most 12 values).

    Returns
    -------
    The Figure; runs not yet done are left blank. Each panel holds the cells as a
    ``QuadMesh`` labelled "regime cells" (its array is the RGBA of each cell, rows
    along ``y``), a ``LineCollection`` labelled "regime boundaries" and, if the
    slice has scattered runs, a ``PathCollection`` labelled "scattered runs"
    (one point per run).
    """
    import matplotlib.pyplot as plt

    require_grid(ds)

    need = ["regime", "status", "streak_count", shade]
    missing = [v for v in need if v not in ds]
    if missing:
        raise ValueError(f"the sweep has no {', '.join(missing)}: the regime map needs the streak "
                         "metrics of a scene with a bed")
    keep = [x, y] + ([facet] if facet else [])
    sub, fixed = select(ds[list(dict.fromkeys(need))], keep, sel)
    sub = sub.load()
    on = (np.asarray(sub["on_grid"].values) == 1 if "on_grid" in sub.variables
          else np.ones(sub.sizes["run"], dtype=bool))
    lead = leader(ds)
    g = _squeeze(grid(sub), [lead[n] for n in keep]) if on.any() else None
    pts = sub.isel(run=np.flatnonzero(~on))
    if g is None and not pts.sizes["run"]:
        raise ValueError("the slice has no runs")
    if facet:
        facets = sorted(set((g[facet].values.tolist() if g is not None else [])
                            + pts[facet].values.tolist()))
    else:
        facets = [None]
    fig = plt.figure(figsize=(2.8 * len(facets) + 1.9, 3.1), layout="constrained")
    gs = fig.add_gridspec(1, len(facets) + 1, width_ratios=[1.0] * len(facets) + [0.62])
    axes: list[Axes] = []
    failed = pending = False
    any_scattered = bool(pts.sizes["run"])
    for k, fv in enumerate(facets):
        ax = fig.add_subplot(gs[0, k], sharey=axes[0] if axes else None)
        axes.append(ax)
        one = g
        if g is not None and facet is not None:
            fvals = g[facet].values.tolist()
            one = g.isel({lead[facet]: fvals.index(fv)}) if fv in fvals else None
        p = pts if facet is None else pts.isel(run=np.flatnonzero(pts[facet].values == fv))
        p_labels = regime_labels(p["status"].values, p["regime"].values)
        if one is not None:
            one = one.transpose(lead[y], lead[x])
            xv, yv = one[x].values, one[y].values
        else:
            xv, yv = np.unique(p[x].values), np.unique(p[y].values)
        xe, x_scale = cell_edges(xv)
        ye, y_scale = cell_edges(yv)
        if one is None:  # scattered runs only: their range, with a margin
            xe, ye = _margin(xv, xe, x_scale), _margin(yv, ye, y_scale)
        xp = _set_axis(ax, "x", xv, xe, x_scale, axis_label(x))
        yp = _set_axis(ax, "y", yv, ye, y_scale, axis_label(y) if k == 0 else "")
        if k:
            ax.tick_params(labelleft=False)
        flat_xy, flat_labels = [], []
        labels = np.zeros((0, 0), dtype=object)
        if one is not None:
            labels = regime_labels(one["status"].values, one["regime"].values)
            rgba = cell_colours(labels, one[shade].values)
            ax.pcolormesh(xe, ye, rgba, shading="flat", edgecolors="white", linewidth=0.8,
                          label="regime cells")
            X, Y = np.meshgrid(xp, yp)
            flat_xy = list(zip(X.ravel(), Y.ravel()))
            flat_labels = list(labels.ravel())
            bad = labels == FAILED
            ax.plot(X[bad], Y[bad], ls="", marker=FAILED_MARKER, color="0.3", ms=7, label=FAILED)
            if counts is None:
                counts = max(len(xv), len(yv)) <= 12
            if counts:
                n = one["streak_count"].values
                for i, j in zip(*np.nonzero((labels != "") & ~bad)):
                    dark = float(np.dot(rgba[i, j, :3], [0.299, 0.587, 0.114])) < 0.5
                    ax.text(X[i, j], Y[i, j], f"{int(n[i, j])}", ha="center", va="center",
                            fontsize=8, color="white" if dark else "black")
        if p.sizes["run"]:
            segments = _triangulated_boundary(
                np.array(flat_xy + list(zip(p[x].values.astype(float), p[y].values.astype(float))),
                         dtype=float).reshape(-1, 2),
                np.array(flat_labels + list(p_labels), dtype=object), (x_scale, y_scale))
        else:
            segments = label_boundaries(labels, xe, ye) if one is not None else []
        ax.add_collection(LineCollection(segments, colors="black", linewidths=1.4,
                                         capstyle="projecting", label="regime boundaries"))
        if p.sizes["run"]:
            colours = cell_colours(p_labels, p[shade].values)
            colours[p_labels == "", :] = [1.0, 1.0, 1.0, 0.0]
            ax.scatter(p[x].values.astype(float), p[y].values.astype(float), c=colours,
                       marker=SCATTERED_MARKER, s=22, edgecolors="black", linewidths=0.6,
                       zorder=3, label="scattered runs")
            bad = p_labels == FAILED
            ax.plot(p[x].values[bad], p[y].values[bad], ls="", marker=FAILED_MARKER,
                    color="0.3", ms=4, zorder=4, label=f"scattered {FAILED}")
        failed |= bool((labels == FAILED).any() or (p_labels == FAILED).any())
        pending |= bool((labels == "").any() or (p_labels == "").any())
        ax.tick_params(labelsize=9)
        if fv is not None:
            ax.set_title(axis_value(facet, fv), fontsize=9)
    _regime_key(fig.add_subplot(gs[0, len(facets)]), failed, pending, bool(counts),
                any_scattered)
    fig.suptitle(_title(ds, "regime map", fixed), fontsize=10)
    return fig


def _margin(values: np.ndarray, edges: np.ndarray, scale: str) -> np.ndarray:
    """Axis limits of scattered runs: their range and 5 % of it on each side (one value:
    its cell's ``edges``)."""
    v = np.asarray(values, dtype=float)
    if len(v) < 2:
        return edges
    w = np.log(v) if scale == "log" else v
    pad = 0.05 * (w.max() - w.min())
    lim = np.array([w.min() - pad, w.max() + pad])
    return np.exp(lim) if scale == "log" else lim


def boundary_segments(xy: np.ndarray, labels: Sequence[Any]) -> np.ndarray:
    """The boundary between labels as line segments (k, 2, 2) in the coordinates of ``xy``.

    In each triangle of the Delaunay triangulation of ``xy`` whose corners do
    not all share a label, the segment joins the midpoints of its two edges
    between different labels; with three different labels, each of the three
    midpoints is joined to the centroid. Points on one line give no segment.
    """
    from scipy.spatial import Delaunay, QhullError

    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    labels = np.asarray(labels, dtype=object)
    if len(xy) < 3:
        return np.zeros((0, 2, 2))
    try:
        simplices = Delaunay(xy).simplices
    except QhullError:
        return np.zeros((0, 2, 2))
    segments = []
    for tri in simplices:
        lab = labels[tri]
        mids = [0.5 * (xy[tri[a]] + xy[tri[b]]) for a, b in ((0, 1), (1, 2), (0, 2))
                if lab[a] != lab[b]]
        if len(mids) == 2:
            segments.append(mids)
        elif len(mids) == 3:
            centre = xy[tri].mean(axis=0)
            segments += [[m, centre] for m in mids]
    return np.array(segments, dtype=float).reshape(-1, 2, 2)


def _triangulated_boundary(xy: np.ndarray, labels: np.ndarray, scales: tuple[str, str]
                           ) -> list[np.ndarray]:
    """Boundary segments through runs at ``xy`` (physical coordinates) of ``labels``; runs
    without a regime (failed, not run) take no part. Triangulated in coordinates normalised
    to the runs' range (log for a log axis)."""
    use = np.array([lab not in ("", FAILED) for lab in labels], dtype=bool)
    xy, labels = xy[use], labels[use]
    if len(xy) < 3:
        return []
    log = np.array([s == "log" for s in scales])
    t = np.where(log, np.log(np.where(log, xy, 1.0)), xy)
    lo, span = t.min(axis=0), np.ptp(t, axis=0)
    span = np.where(span > 0, span, 1.0)
    seg = boundary_segments((t - lo) / span, labels)
    back = seg * span + lo
    back = np.where(log, np.exp(back), back)
    return list(back)


def plot_beds(ds: xr.Dataset, x: str, y: str | None = None,
              sel: Mapping[str, object] | None = None) -> Figure:
    """Final bed images of a sweep on a grid over one or two axes.

    Parameters
    ----------
    ds : a sweep dataset with ``bed``.
    x : axis along the columns; y : axis along the rows (top: largest value).
    sel : values of the other axes (default: the middle value of each).

    Returns
    -------
    The Figure, one drum cross-section (``drumsweep.plotting.plot_bed``) per run.
    """
    import matplotlib.pyplot as plt

    require_grid(ds)
    if "bed" not in ds:
        raise ValueError(f"the sweep has no bed images (scene {ds.attrs.get('scene', '?')!r})")
    keep = [x] + ([y] if y else [])
    sub, fixed = select(ds, keep, sel)
    # of the series only the segment angles, which place the free surface
    sub = sub.drop_vars([n for n, v in sub.data_vars.items()
                         if ("rev" in v.dims and n not in ("beta_upper", "beta_lower"))
                         or "snapshot" in v.dims]).load()
    lead = leader(ds)
    g = _squeeze(grid(sub), [lead[n] for n in keep])
    xs = list(g[x].values)
    ys = list(g[y].values)[::-1] if y else [None]
    fig, axes = plt.subplots(len(ys), len(xs), figsize=(2.1 * len(xs) + 1.0, 2.1 * len(ys) + 0.8),
                             layout="constrained", squeeze=False)
    mesh = None
    for i, yv in enumerate(ys):
        for j, xv in enumerate(xs):
            point = {lead[x]: j} | ({lead[y]: list(g[y].values).index(yv)} if y else {})
            one = single_run(g.isel(point))
            ax = plot_bed(one, ax=axes[i][j], colorbar=False, legend=False)
            mesh = ax.collections[0]
            label = axis_value(x, xv) + (f"\n{axis_value(y, yv)}" if y else "")
            status = one.attrs.get("status")
            label += f"\n{one.attrs.get('regime') if status == 'ok' else status}"
            ax.set_title(label, fontsize=8)
    if mesh is not None:
        fig.colorbar(mesh, ax=axes.ravel().tolist(), shrink=0.6,
                     label="small-bead fraction (0 large, 1 small)")
    fig.legend(handles=bed_legend_handles(), loc="outside lower center", ncols=2, frameon=False,
               fontsize=9)
    fig.suptitle(_title(ds, "final beds", fixed), fontsize=11)
    return fig


#: the most cells of a panel of :func:`plot_probability` that carry their probability
NUMBERED_CELLS = 100


def _share(p: float) -> str:
    """A probability in a cell: "0", ".36", "1"."""
    text = f"{p:.2f}".rstrip("0").rstrip(".")
    return text.removeprefix("0") if text.startswith("0.") else text


def plot_probability(ds: xr.Dataset, x: str, y: str,
                     over: str | tuple[str, ...] = "f_c_offset", facet: str | None = None,
                     sel: Mapping[str, object] | None = None,
                     agreement: float = AGREEMENT) -> Figure:
    """The ensemble map: streak probability over the ensemble axes of a sweep, on two others.

    The regime of one run flips within a few thousandths of ``f_c_offset``
    (docs/benchmarks.md, knife_edge); the share of an ensemble of runs along the
    axes ``over`` with streaks (:func:`drumsweep.analysis.ensemble_regime`; failed
    runs left out) does not. Every grid point is a cell coloured by that share (0 to 1,
    colour bar on the right; blank where no run of the ensemble finished); a black line
    follows the probability 1/2, between cells on either side of it; cells where fewer
    than ``agreement`` of the ensemble share one regime are hatched ("undecided"), and a
    decided "streaks" cell carries the median streak count. On a panel of at most
    ``NUMBERED_CELLS`` cells every other cell carries its probability (".36"), with a
    star where fewer than all members finished (failed runs are left out, so there the
    probability is over fewer runs).

    Parameters
    ----------
    ds : a sweep dataset with ``regime``, ``status`` and the axes ``over``.
    x, y : axes on the horizontal and vertical axis.
    over : the ensemble axis, or axes, averaged over.
    facet : an axis with one panel per value.
    sel : values of the other axes (default: the middle value of each).
    agreement : the share of the ensemble that decides a regime.

    Returns
    -------
    The Figure; each panel holds the cells as a ``QuadMesh`` labelled
    "probability cells" (its array is the probability of each cell, rows along
    ``y``), a ``LineCollection`` labelled "probability 1/2", the hatched
    rectangles of undecided cells labelled "undecided" and the numbers as texts.
    """
    import matplotlib.pyplot as plt

    require_grid(ds)
    over = (over,) if isinstance(over, str) else tuple(over)
    for name, what in ((x, "x"), (y, "y"), *((o, "over") for o in over)) + (
            ((facet, "facet"),) if facet else ()):
        if name not in ds.variables:
            raise ValueError(f"{what}={name!r} is invalid: not an axis of the sweep")
    clash = [o for o in over if o in (x, y, facet)]
    if clash:
        raise ValueError(f"over={clash[0]!r} is invalid: it is also drawn as an axis; allowed an "
                         "axis that is neither x, y nor facet")
    keep = [x, y, *over] + ([facet] if facet else [])
    names = ["regime", "status"] + (["streak_count"] if "streak_count" in ds else [])
    sub, fixed = select(ds[names], keep, sel)
    if "streak_count" not in sub:
        sub["streak_count"] = ("run", np.full(sub.sizes["run"], np.nan))
    lead = leader(ds)
    g = _squeeze(grid(sub.load()), [lead[n] for n in keep])
    ens = ensemble_regime(g, tuple(lead[o] for o in over), agreement)
    facets = ens[facet].values.tolist() if facet else [None]
    fig = plt.figure(figsize=(max(5.0, 2.8 * len(facets) + 1.4), 3.4), layout="constrained")
    axes: list[Axes] = []
    mesh = None
    undecided = counted = starred = 0
    n = int(np.prod([g.sizes[lead[o]] for o in over]))
    for k, fv in enumerate(facets):
        ax = fig.add_subplot(1, len(facets), k + 1, sharey=axes[0] if axes else None)
        axes.append(ax)
        one = ens if facet is None else ens.isel({lead[facet]: k})
        one = one.transpose(lead[y], lead[x])
        xv, yv = one[x].values, one[y].values
        xe, x_scale = cell_edges(xv)
        ye, y_scale = cell_edges(yv)
        _set_axis(ax, "x", xv, xe, x_scale, axis_label(x))
        _set_axis(ax, "y", yv, ye, y_scale, axis_label(y) if k == 0 else "")
        if k:
            ax.tick_params(labelleft=False)
        values = np.asarray(one["streak_probability"].values, dtype=float)
        mesh = ax.pcolormesh(xe, ye, np.ma.masked_invalid(values), shading="flat",
                             cmap="viridis", vmin=0.0, vmax=1.0, edgecolors="white",
                             linewidth=0.8, label="probability cells")
        side = np.where(np.isnan(values), "", np.where(values >= 0.5, "above", "below"))
        ax.add_collection(LineCollection(label_boundaries(side.astype(object), xe, ye),
                                         colors="black", linewidths=1.4,
                                         capstyle="projecting", label="probability 1/2"))
        labels = one["regime"].values
        counts = one["streak_count"].values
        for i, j in zip(*np.nonzero(labels == UNDECIDED)):
            ax.add_patch(Rectangle((xe[j], ye[i]), xe[j + 1] - xe[j], ye[i + 1] - ye[i],
                                   fill=False, hatch="///", edgecolor="white", linewidth=0,
                                   label="undecided"))
            undecided += 1
        numbered = values.size <= NUMBERED_CELLS
        members = one["members"].values
        for i, j in np.ndindex(values.shape):
            if labels[i, j] == "streaks" and np.isfinite(counts[i, j]):
                text = f"{counts[i, j]:.0f}"
                counted += 1
            elif numbered and np.isfinite(values[i, j]):
                text = _share(values[i, j]) + ("*" if members[i, j] < n else "")
                starred += members[i, j] < n
            else:
                continue
            xc = 0.5 * (xe[j] + xe[j + 1]) if x_scale == "linear" else np.sqrt(xe[j] * xe[j + 1])
            yc = 0.5 * (ye[i] + ye[i + 1]) if y_scale == "linear" else np.sqrt(ye[i] * ye[i + 1])
            ax.text(xc, yc, text, ha="center", va="center", fontsize=7, color="black",
                    bbox={"boxstyle": "round,pad=0.15", "facecolor": "white", "alpha": 0.85,
                          "edgecolor": "none"})
        if facet:
            ax.set_title(axis_value(facet, fv), fontsize=9)
    bar = fig.colorbar(mesh, ax=axes, shrink=0.9)
    bar.set_label(f"P(streaks) over {n} runs of {', '.join(over)}", fontsize=8)
    notes = ([f"hatched: undecided (fewer than {agreement:g} agree)"] if undecided else []) + \
        (["integers: median streak count"] if counted else []) + \
        ([f"*: fewer than {n} runs finished"] if starred else [])
    note = "; ".join(notes)
    head = _title(ds, "streak probability", fixed)
    fig.suptitle(f"{head}\n{note}" if note else head, fontsize=9)
    return fig
