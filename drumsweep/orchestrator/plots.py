"""Figures of a sweep: the regime map (where streaks form) and a grid of final beds.

Both take a sweep dataset (flat, as read from the file), choose two axes (and
a facet), fix every other axis at one value (given, or the middle one) and
read only the variables they draw. Importing this module does not choose a
matplotlib backend.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import xarray as xr
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from .grid import grid, single_run, sweep_axes

#: marker of each regime (``drumsweep.analysis.REGIMES``) and of runs without metrics
REGIME_MARKERS = {"none": "o", "partial": "^", "streaks": "*"}
FAILED_MARKER = "x"


def _leader(ds: xr.Dataset) -> dict[str, str]:
    """Axis name -> the grid dimension it lies on (the first axis of its group)."""
    return {name: g[0] for g in sweep_axes(ds) for name in g}


def _format(value: object) -> str:
    return f"{value:.4g}" if isinstance(value, (float, np.floating)) else str(value)


def select(ds: xr.Dataset, keep: list[str], sel: Mapping[str, object] | None = None
           ) -> tuple[xr.Dataset, dict[str, object]]:
    """The runs of a flat sweep on the axes ``keep``, every other axis at one value.

    ``sel`` gives those values (the nearest axis value is taken, within half
    the spacing of the axis); an axis not in ``sel`` takes its middle value.
    Returns the flat subset and ``{axis: value}`` of the fixed axes.
    """
    sel = dict(sel or {})
    lead = _leader(ds)
    for name in list(keep) + list(sel):
        if name not in lead:
            raise ValueError(f"{name!r} is not an axis of the sweep; axes are {', '.join(lead)}")
    dims = {lead[n] for n in keep}
    if len(dims) != len(keep):
        raise ValueError(f"axes {', '.join(keep)} must be distinct and not zipped together")
    mask = np.ones(ds.sizes["run"], dtype=bool)
    fixed: dict[str, object] = {}
    for group in sweep_axes(ds):
        if group[0] in dims:
            continue
        given = [n for n in group if n in sel]
        name = given[0] if given else group[0]
        values = list(dict.fromkeys(ds[name].values.tolist()))
        if given:
            value = _nearest(name, values, sel[name])
        else:
            value = sorted(values)[(len(values) - 1) // 2]
        mask &= ds[name].values == value
        fixed[name] = value
    for name in sel:
        if lead[name] in dims:
            raise ValueError(f"{name!r} is drawn on an axis of the figure and cannot be fixed")
    return ds.isel(run=np.nonzero(mask)[0]), fixed


def _nearest(name: str, values: list, target: object) -> object:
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
                         f"{', '.join(_format(x) for x in v)}")
    return float(v[k])


def _squeeze(g: xr.Dataset, keep_dims: list[str]) -> xr.Dataset:
    lead = [grp[0] for grp in sweep_axes(g)]
    return g.isel({d: 0 for d in lead if d not in keep_dims})


def _positions(values: np.ndarray) -> tuple[np.ndarray, list[str] | None]:
    """Numeric axis values as they are; strings at 0, 1, ... with tick labels."""
    if values.dtype.kind in "fiu":
        return values.astype(float), None
    return np.arange(len(values), dtype=float), [str(v) for v in values]


def _title(ds: xr.Dataset, what: str, fixed: dict[str, object]) -> str:
    head = f"{what}: {ds.attrs.get('sweep_name', 'sweep')}"
    if fixed:
        head += "\n" + ", ".join(f"{k} = {_format(v)}" for k, v in fixed.items())
    return head


def plot_regime(ds: xr.Dataset, x: str, y: str, facet: str | None = None,
                sel: Mapping[str, object] | None = None) -> Figure:
    """Regime map: streak index as colour, regime as marker, over two axes.

    Parameters
    ----------
    ds : a sweep dataset with ``streak_index``, ``regime`` and ``status``.
    x, y : axes on the horizontal and vertical axis.
    facet : an axis with one panel per value.
    sel : values of the other axes (default: the middle value of each).

    Returns
    -------
    The Figure; failed runs are grey crosses, runs not yet done are left out.
    """
    import matplotlib.pyplot as plt

    missing = [v for v in ("streak_index", "regime", "status") if v not in ds]
    if missing:
        raise ValueError(f"the sweep has no {', '.join(missing)}: the regime map needs the streak "
                         "metrics of a scene with a bed")
    keep = [x, y] + ([facet] if facet else [])
    sub, fixed = select(ds[["streak_index", "regime", "status"]], keep, sel)
    lead = _leader(ds)
    g = _squeeze(grid(sub.load()), [lead[n] for n in keep])
    facets = list(g[facet].values) if facet else [None]
    fig, axes = plt.subplots(1, len(facets), figsize=(4.2 * len(facets) + 1.2, 3.9),
                             layout="constrained", squeeze=False, sharey=True)
    cmap = plt.get_cmap("viridis")
    for ax, fv in zip(axes[0], facets):
        one = g if facet is None else g.isel({lead[facet]: list(g[facet].values).index(fv)})
        one = one.transpose(lead[y], lead[x])
        xs, xlabels = _positions(one[x].values)
        ys, ylabels = _positions(one[y].values)
        X, Y = np.meshgrid(xs, ys)
        status = one["status"].values.astype(str)
        regime = one["regime"].values.astype(str)
        index = one["streak_index"].values
        for name, marker in REGIME_MARKERS.items():
            m = (status == "ok") & (regime == name)
            ax.scatter(X[m], Y[m], c=index[m], cmap=cmap, vmin=0.0, vmax=1.0, marker=marker,
                       s=170 if marker == "*" else 90, edgecolors="black", linewidths=0.6)
        bad = ~np.isin(status, ("ok", "pending"))
        ax.scatter(X[bad], Y[bad], marker=FAILED_MARKER, c="0.5", s=60)
        if xlabels:
            ax.set_xticks(xs, xlabels)
        if ylabels:
            ax.set_yticks(ys, ylabels)
        ax.set_xlabel(f"{x} [{ds[x].attrs.get('units', '1')}]")
        ax.margins(0.12)
        if fv is not None:
            ax.set_title(f"{facet} = {_format(fv)}", fontsize=10)
    axes[0][0].set_ylabel(f"{y} [{ds[y].attrs.get('units', '1')}]")
    mappable = plt.cm.ScalarMappable(cmap=cmap, norm=plt.Normalize(0.0, 1.0))
    fig.colorbar(mappable, ax=axes[0].tolist(), label="streak index", shrink=0.9)
    handles = [Line2D([], [], ls="", marker=m, mfc="white", mec="black", ms=9, label=n)
               for n, m in REGIME_MARKERS.items()]
    handles.append(Line2D([], [], ls="", marker=FAILED_MARKER, color="0.5", ms=8, label="failed"))
    fig.legend(handles=handles, loc="outside lower center", ncols=len(handles), frameon=False)
    fig.suptitle(_title(ds, "regime map", fixed), fontsize=11)
    return fig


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

    from ..plotting import plot_bed

    if "bed" not in ds:
        raise ValueError(f"the sweep has no bed images (scene {ds.attrs.get('scene', '?')!r})")
    keep = [x] + ([y] if y else [])
    sub, fixed = select(ds, keep, sel)
    sub = sub.drop_vars([n for n, v in sub.data_vars.items()
                         if "time" in v.dims or "snapshot" in v.dims]).load()
    lead = _leader(ds)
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
            ax = plot_bed(one, ax=axes[i][j], colorbar=False)
            mesh = ax.collections[0]
            label = f"{x} = {_format(xv)}" + (f"\n{y} = {_format(yv)}" if y else "")
            if one.attrs.get("status") != "ok":
                label += f"\n{one.attrs.get('status')}"
            ax.set_title(label, fontsize=8)
    if mesh is not None:
        fig.colorbar(mesh, ax=axes.ravel().tolist(), shrink=0.6,
                     label="small-bead fraction (0 large, 1 small)")
    fig.suptitle(_title(ds, "final beds", fixed), fontsize=11)
    return fig
