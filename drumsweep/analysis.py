"""Streak metrics of a bed image: how many radial streaks, how far they reach, how sharp.

A bed image is ``bed[r, theta]``, the small-bead volume fraction on the polar
output grid of a run (``r`` ring centres in units of R, uniform in (0, 1);
``theta`` cell centres, uniform over [0, 2 pi), periodic; NaN where there is no
bed: above the free surface and, for fill < 1/2, inside r < |H|). The paper's
initial state is a radially segregated core of small beads (bed ~ 1 for
r < r_core, ~ 0 outside); a streak is a narrow finger of small beads reaching
out of the core towards the wall (Sections 1 and 4, Figs. 4, 5, 13, 15).

Every metric looks only at the annulus outside the core, ``r >= r_core +
CORE_MARGIN``, on the image coarse-grained over ``SMOOTH_ANGLE`` in theta and
``SMOOTH_LENGTH`` in r (a NaN-aware box mean, so pixel noise is not a streak):

- a *streak section* is a periodic run of cells in one ring with coarse-grained
  fraction ``>= STREAK_LEVEL``, at least ``STREAK_MIN_WIDTH`` of arc long and at
  most ``STREAK_MAX_SHARE`` of that ring's bed arc (a wider run is part of the
  core, not a finger);
- sections in neighbouring rings that share an angular cell are connected; a
  *streak* is a connected set that is attached to the core (its innermost ring
  is the first ring of the annulus, or lies just outside a core-like run) and
  reaches ``r_tip >= r_core + STREAK_MIN_LENGTH`` (r_tip: outer edge of its
  outermost ring).

See ``docs/analysis.md`` for the formulas, the thresholds and measured values
on synthetic images.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from .kernels.image import box_mean, streak_tips

if TYPE_CHECKING:  # a worker computes the metrics without xarray: the dataset functions import it
    import xarray as xr

# small-bead fraction above which a coarse-grained cell is small-rich
STREAK_LEVEL = 0.65
# smallest arc width of a streak section [R]
STREAK_MIN_WIDTH = 0.02
# a run covering more than this share of its ring's bed arc is core, not a finger
STREAK_MAX_SHARE = 0.25
# smallest reach of a streak beyond the core radius [R]
STREAK_MIN_LENGTH = 0.08
# gap between the core radius and the first ring examined [R]
CORE_MARGIN = 0.02
# coarse-graining window: angle [rad] (5 cells at n_theta = 800) and radial length [R]
SMOOTH_ANGLE = 2.0 * math.pi / 160.0
SMOOTH_LENGTH = 0.03
# the azimuthal mean falls below this at the estimated core radius
CORE_LEVEL = 0.5
# regime thresholds: "streaks" needs this many streaks and this penetration
REGIME_MIN_STREAKS = 2
REGIME_WALL_PENETRATION = 0.8
REGIMES = ("none", "partial", "streaks")

_RTOL_GRID = 1e-3


@dataclass(frozen=True)
class _Grid:
    bed: np.ndarray  # float64 (n_r, n_theta), NaN outside the bed
    r: np.ndarray
    dr: float
    dtheta: float


def _uniform(x: np.ndarray, step: float) -> bool:
    """Whether every step of ``x`` is ``step`` to ``_RTOL_GRID`` (``np.allclose(np.diff(x),
    step, rtol=_RTOL_GRID, atol=0)`` without its broadcasting: it is called per bed)."""
    return bool((np.abs(np.diff(x) - step) <= _RTOL_GRID * abs(step)).all())


def _grid(bed: Any, r: Any, theta: Any) -> _Grid:
    """Check a bed image and its polar grid; return float64 copies and spacings."""
    img = np.asarray(bed, dtype=np.float64)
    rr = np.asarray(r, dtype=np.float64)
    tt = np.asarray(theta, dtype=np.float64)
    if img.ndim != 2:
        raise ValueError(f"bed.shape={img.shape!r} is invalid: allowed a 2-D array (r, theta)")
    n_r, n_theta = img.shape
    if rr.shape != (n_r,) or n_r < 2:
        raise ValueError(
            f"r.shape={rr.shape!r} is invalid: allowed ({n_r},) with at least 2 rings"
            f" to match bed.shape={img.shape!r}"
        )
    if tt.shape != (n_theta,) or n_theta < 8:
        raise ValueError(
            f"theta.shape={tt.shape!r} is invalid: allowed ({n_theta},) with at least"
            f" 8 cells to match bed.shape={img.shape!r}"
        )
    dr = (rr[-1] - rr[0]) / (n_r - 1)
    if not (
        dr > 0
        and _uniform(rr, dr)
        and rr[0] > 0
        and rr[-1] < 1 + _RTOL_GRID
    ):
        raise ValueError("r is invalid: allowed uniform, increasing ring centres in (0, 1]")
    dtheta = 2.0 * math.pi / n_theta
    if not _uniform(tt, dtheta):
        raise ValueError(f"theta is invalid: allowed {n_theta} uniform cells covering [0, 2 pi)")
    return _Grid(img, rr, float(dr), dtheta)


def estimate_core_radius(bed: Any, r: Any) -> float:
    """Radius [R] where the azimuthal mean of the image first falls below ``CORE_LEVEL``.

    Rings are scanned outwards from the innermost ring that holds bed; the
    crossing is interpolated linearly between ring centres. If the first bed ring
    is already below the level, the result is that ring's inner edge; if the
    mean never falls below it, 1.

    Parameters
    ----------
    bed : array (n_r, n_theta)
        Small-bead fraction, NaN where there is no bed.
    r : array (n_r,)
        Ring centres [R], uniform.

    Returns
    -------
    float
        The core radius [R].
    """
    img = np.asarray(bed, dtype=np.float64)
    rr = np.asarray(r, dtype=np.float64)
    finite = np.isfinite(img)
    count = finite.sum(axis=1)
    mean = np.where(
        count > 0, np.where(finite, img, 0.0).sum(axis=1) / np.maximum(count, 1), np.nan
    )
    rows = np.nonzero(count > 0)[0]
    if rows.size == 0:
        return 1.0
    below = rows[mean[rows] < CORE_LEVEL]
    if below.size == 0:
        return 1.0
    k = int(below[0])
    if k == rows[0]:
        dr = (rr[-1] - rr[0]) / (len(rr) - 1)
        return float(max(rr[k] - 0.5 * dr, 0.0))
    j = int(rows[rows < k][-1])
    m0, m1 = mean[j], mean[k]
    return float(rr[j] + (m0 - CORE_LEVEL) / (m0 - m1) * (rr[k] - rr[j]))


def _core_radius(g: _Grid, core_radius: float | None) -> float:
    if core_radius is None:
        return estimate_core_radius(g.bed, g.r)
    rc = float(core_radius)
    if not (math.isfinite(rc) and 0.0 <= rc <= 1.0):
        raise ValueError(f"core_radius={core_radius!r} is invalid: allowed 0 <= core_radius <= 1")
    return rc


def _box_mean(img: np.ndarray, half_r: int, half_t: int) -> np.ndarray:
    """NaN-aware box mean over (2 half_r + 1) rings x (2 half_t + 1) cells.

    Periodic in theta, truncated at the first and last ring; NaN where the
    centre cell is NaN, so the bed outline is kept (compiled:
    ``drumsweep.kernels.image.box_mean``).
    """
    return box_mean(np.ascontiguousarray(img, dtype=np.float64), int(half_r), int(half_t))


def _coarse_annulus(g: _Grid, rc: float, margin: float) -> tuple[np.ndarray, np.ndarray]:
    """Ring indices of the annulus ``r >= rc + margin`` and its coarse-grained image."""
    rows = np.nonzero(g.r >= rc + margin - 1e-12)[0]
    if rows.size == 0:
        return rows, np.empty((0, g.bed.shape[1]))
    half_r = round(0.5 * (SMOOTH_LENGTH / g.dr - 1.0))
    half_t = round(0.5 * (SMOOTH_ANGLE / g.dtheta - 1.0))
    # smoothed within the annulus only, so the core does not leak into it (r increases:
    # the annulus is the rings from the first one on, clipped in one copy)
    sub = np.clip(g.bed[rows[0]:], 0.0, 1.0)
    return rows, _box_mean(sub, max(half_r, 0), max(half_t, 0))


def _streak_tips(
    g: _Grid, rc: float, level: float, min_width: float, min_length: float, margin: float,
    annulus: tuple[np.ndarray, np.ndarray] | None = None,
) -> list[float]:
    """Outer radius [R] of every streak, in no particular order (``annulus``: the
    ``_coarse_annulus`` of ``rc`` and ``margin`` if already computed; compiled:
    ``drumsweep.kernels.image.streak_tips``)."""
    rows, img = _coarse_annulus(g, rc, margin) if annulus is None else annulus
    if rows.size == 0:
        return []
    tips = streak_tips(np.ascontiguousarray(img, dtype=np.float64),
                       np.ascontiguousarray(g.r[rows]), float(g.dr), float(g.dtheta),
                       float(level), float(min_width), float(STREAK_MAX_SHARE), float(rc),
                       float(min_length))
    return [float(t) for t in tips]


def streak_count(
    bed: Any,
    r: Any,
    theta: Any,
    core_radius: float | None = None,
    *,
    level: float = STREAK_LEVEL,
    min_width: float = STREAK_MIN_WIDTH,
    min_length: float = STREAK_MIN_LENGTH,
    margin: float = CORE_MARGIN,
) -> int:
    """Number of distinct radial streaks of small beads outside the core.

    Parameters
    ----------
    bed : array (n_r, n_theta)
        Small-bead fraction in [0, 1], NaN where there is no bed.
    r : array (n_r,)
        Ring centres [R], uniform in (0, 1].
    theta : array (n_theta,)
        Angular cell centres [rad], uniform over [0, 2 pi) (periodic).
    core_radius : float, optional
        Radius of the initial core [R]; default: :func:`estimate_core_radius`.
    level : float
        Coarse-grained small fraction of a streak cell (``STREAK_LEVEL``).
    min_width : float
        Smallest arc width of a streak section [R] (``STREAK_MIN_WIDTH``).
    min_length : float
        Smallest reach beyond the core radius [R] (``STREAK_MIN_LENGTH``).
    margin : float
        The first ring examined is at ``r >= core_radius + margin`` [R]
        (``CORE_MARGIN``).

    Returns
    -------
    int
        The number of connected, core-attached sets of streak sections that
        reach ``core_radius + min_length`` (module docstring).
    """
    g = _grid(bed, r, theta)
    rc = _core_radius(g, core_radius)
    return len(_streak_tips(g, rc, level, min_width, min_length, margin))


def _penetration(tips: list[float], rc: float) -> float:
    if not tips or rc >= 1.0:
        return 0.0
    return float(np.clip((max(tips) - rc) / (1.0 - rc), 0.0, 1.0))


def streak_penetration(
    bed: Any,
    r: Any,
    theta: Any,
    core_radius: float | None = None,
    *,
    level: float = STREAK_LEVEL,
    min_width: float = STREAK_MIN_WIDTH,
    min_length: float = STREAK_MIN_LENGTH,
    margin: float = CORE_MARGIN,
) -> float:
    """Reach of the longest streak, as a fraction of the gap between core and wall.

    ``(r_tip - r_core) / (1 - r_core)`` for the streak with the largest outer
    radius ``r_tip`` (outer edge of its outermost ring, units of R): 0 when there
    is no streak, 1 when a streak touches the wall.

    Parameters
    ----------
    bed, r, theta, core_radius, level, min_width, min_length, margin
        As in :func:`streak_count` (the same streaks are measured).

    Returns
    -------
    float
        The penetration in [0, 1].
    """
    g = _grid(bed, r, theta)
    rc = _core_radius(g, core_radius)
    return _penetration(_streak_tips(g, rc, level, min_width, min_length, margin), rc)


def _index(g: _Grid, rc: float, margin: float,
           annulus: tuple[np.ndarray, np.ndarray] | None = None) -> float:
    rows, img = _coarse_annulus(g, rc, margin) if annulus is None else annulus
    if rows.size == 0:
        return 0.0
    finite = np.isfinite(img)
    n = finite.sum(axis=1)
    val = np.where(finite, img, 0.0)
    mean = val.sum(axis=1) / np.maximum(n, 1)
    var = np.where(finite, (val - mean[:, None]) ** 2, 0.0).sum(axis=1) / np.maximum(n, 1)
    w = n * g.r[rows]  # ring area in the bed, up to the constant dr dtheta
    den = float(np.sum(w * mean * (1.0 - mean)))
    if den <= 1e-12 * max(float(w.sum()), 1.0):
        return 0.0
    return float(np.clip(np.sum(w * var) / den, 0.0, 1.0))


def streak_index(
    bed: Any, r: Any, theta: Any, core_radius: float | None = None, *, margin: float = CORE_MARGIN
) -> float:
    """Azimuthal contrast of the bed outside the core, in [0, 1].

    With ``b`` the coarse-grained image, ring k of the annulus
    ``r >= core_radius + margin`` has mean ``m_k`` and variance ``v_k`` of ``b``
    over its bed cells, and area weight ``w_k = r_k n_k`` (n_k bed cells)::

        index = sum_k w_k v_k / sum_k w_k m_k (1 - m_k)

    ``m (1 - m)`` is the largest variance of values in [0, 1] with mean m, so the
    index is 1 for a pattern of sharp 0/1 fingers, 0 when every ring is uniform
    (core, mixture, pure large beads) and about 1/(3 N) for independent uniform
    noise coarse-grained over N cells. 0 when the annulus is empty or uniform.

    Parameters
    ----------
    bed, r, theta, core_radius, margin
        As in :func:`streak_count`.

    Returns
    -------
    float
        The streak index.
    """
    g = _grid(bed, r, theta)
    return _index(g, _core_radius(g, core_radius), margin)


def regime(streak_count: int, streak_penetration: float) -> str:
    """Streak regime from the count and the penetration.

    ``"streaks"`` if ``streak_count >= REGIME_MIN_STREAKS`` and
    ``streak_penetration >= REGIME_WALL_PENETRATION``; ``"partial"`` if there is
    at least one streak otherwise; ``"none"`` if there is no streak.

    Parameters
    ----------
    streak_count : int
        From :func:`streak_count`.
    streak_penetration : float
        From :func:`streak_penetration`.

    Returns
    -------
    str
        One of ``REGIMES``.
    """
    if streak_count <= 0:
        return "none"
    if streak_count >= REGIME_MIN_STREAKS and streak_penetration >= REGIME_WALL_PENETRATION:
        return "streaks"
    return "partial"


def bed_metrics(bed: Any, r: Any, theta: Any, core_radius: float | None = None) -> dict[str, Any]:
    """All streak metrics of one bed image (the defaults of the module constants).

    Parameters
    ----------
    bed, r, theta, core_radius
        As in :func:`streak_count`.

    Returns
    -------
    dict
        ``streak_count`` (int), ``streak_penetration`` (float),
        ``streak_index`` (float) and ``regime`` (str).
    """
    g = _grid(bed, r, theta)
    rc = _core_radius(g, core_radius)
    annulus = _coarse_annulus(g, rc, CORE_MARGIN)  # shared by both metrics
    tips = _streak_tips(g, rc, STREAK_LEVEL, STREAK_MIN_WIDTH, STREAK_MIN_LENGTH, CORE_MARGIN,
                        annulus)
    count, pen = len(tips), _penetration(tips, rc)
    return {
        "streak_count": count,
        "streak_penetration": pen,
        "streak_index": _index(g, rc, CORE_MARGIN, annulus),
        "regime": regime(count, pen),
    }


METRIC_ATTRS = {
    "streak_count": {
        "units": "1",
        "long_name": "number of radial streaks of small beads outside the core",
    },
    "streak_penetration": {
        "units": "1",
        "long_name": "reach of the longest streak (r_tip - r_core)/(1 - r_core)",
    },
    "streak_index": {
        "units": "1",
        "long_name": "azimuthal contrast of the bed outside the core (0 uniform rings, 1 sharp fingers)",
    },
    "regime": {"units": "1", "long_name": "streak regime: none, partial or streaks"},
}


_METRIC_DTYPES = {
    "streak_count": np.int64,
    "streak_penetration": np.float64,
    "streak_index": np.float64,
    "regime": str,
}


def _dataset_core_radius(ds: xr.Dataset, core_radius: float | None) -> tuple[float, str]:
    if core_radius is not None:
        return float(core_radius), "argument"
    value = ds.attrs.get("core_radius")
    try:
        rc = float(value)
    except (TypeError, ValueError):
        rc = math.nan
    if math.isfinite(rc):
        return rc, "dataset attribute core_radius"
    # one reference for the whole run: the earliest image
    if "bed_snapshots" in ds and ds.sizes.get("snapshot", 0) > 0:
        first = ds["bed_snapshots"].isel(snapshot=0).transpose("r", "theta").values
        return estimate_core_radius(first, ds["r"].values), "estimated from the first snapshot"
    return estimate_core_radius(
        ds["bed"].transpose("r", "theta").values, ds["r"].values
    ), "estimated from bed"


def dataset_metrics(ds: xr.Dataset, core_radius: float | None = None) -> xr.Dataset:
    """Streak metrics of a run: of ``ds.bed`` and of every bed snapshot.

    Parameters
    ----------
    ds : xarray.Dataset
        A run with ``bed`` (dims r, theta) and optionally ``bed_snapshots``
        (dims snapshot, r, theta).
    core_radius : float, optional
        Core radius [R]; default ``ds.attrs["core_radius"]``, else estimated
        (:func:`estimate_core_radius`) from the earliest image (first snapshot,
        else ``bed``) and used for every image of the run.

    Returns
    -------
    xarray.Dataset
        Scalars ``streak_count``, ``streak_penetration``, ``streak_index``,
        ``regime`` and ``core_radius``; with snapshots also
        ``<name>_snapshots`` on dim ``snapshot`` (coordinate copied from ``ds``).
    """
    import xarray as xr

    rc, source = _dataset_core_radius(ds, core_radius)
    r, theta = ds["r"].values, ds["theta"].values
    data: dict[str, Any] = {}
    final = bed_metrics(ds["bed"].transpose("r", "theta").values, r, theta, rc)
    for name, value in final.items():
        data[name] = ((), value, dict(METRIC_ATTRS[name]))
    data["core_radius"] = ((), rc, {"units": "1", "scaling": "R",
                                    "long_name": f"core radius used ({source}), in units of R"})
    coords: dict[str, Any] = {}
    if "bed_snapshots" in ds:
        snaps = ds["bed_snapshots"].transpose("snapshot", "r", "theta").values
        rows = [bed_metrics(img, r, theta, rc) for img in snaps]
        for name, attrs in METRIC_ATTRS.items():
            values = np.array([m[name] for m in rows], dtype=_METRIC_DTYPES[name])
            long = attrs["long_name"] + " (snapshots)"
            data[f"{name}_snapshots"] = ("snapshot", values, {**attrs, "long_name": long})
        coords["snapshot"] = ds["snapshot"]
    return xr.Dataset(data, coords=coords, attrs={"core_radius_source": source})


def streak_probability(ds: xr.Dataset, over: str | tuple[str, ...] = "f_c_offset",
                       regimes: tuple[str, ...] = ("streaks",)) -> xr.DataArray:
    """Fraction of an ensemble of runs whose regime is one of ``regimes``.

    The regime of a single run flips within a few thousandths of ``f_c_offset``
    (docs/benchmarks.md, knife_edge), less than the grid's error in the segment
    fractions; over an ensemble of offsets the fraction of runs with streaks is a
    quantity that does not. ``ds`` is a gridded sweep (:func:`drumsweep.grid`) with a
    ``regime`` variable; ``over`` names the ensemble axis (or axes) to average over.
    Runs whose ``status`` is not "ok" are left out of the average (NaN where none is).

    Returns
    -------
    xarray.DataArray on the remaining axes, in [0, 1], named ``streak_probability``.
    """
    import xarray as xr

    axes = (over,) if isinstance(over, str) else tuple(over)
    missing = [a for a in axes if a not in ds.dims]
    if missing:
        raise ValueError(f"over={over!r} is invalid: {', '.join(missing)} is not an axis of the "
                         f"dataset; allowed {', '.join(map(str, ds.dims))}")
    bad = [r for r in regimes if r not in REGIMES]
    if bad:
        raise ValueError(f"regimes={regimes!r} is invalid: allowed a tuple of {', '.join(REGIMES)}")
    hit = ds["regime"].isin(list(regimes)).astype(float)
    valid = ds["status"] == "ok" if "status" in ds else xr.ones_like(hit, dtype=bool)
    total = valid.sum(axes)
    out = hit.where(valid, 0.0).sum(axes) / total.where(total > 0)
    out.name = "streak_probability"
    out.attrs = {"units": "1",
                 "long_name": f"fraction of runs over {', '.join(axes)} with regime "
                              f"{' or '.join(regimes)}"}
    return out


#: the label of a grid point whose ensemble does not agree on a regime
UNDECIDED = "undecided"
#: the share of an ensemble's finished runs that must have one regime for it to be the label
AGREEMENT = 0.9


def ensemble_regime(ds: xr.Dataset, over: str | tuple[str, ...] = "f_c_offset",
                    agreement: float = AGREEMENT) -> xr.Dataset:
    """What an ensemble of runs over the model's unknowns says at each point of a sweep.

    ``ds`` is a gridded sweep (:func:`drumsweep.grid`) with ``regime``, ``status`` and
    ``streak_count``; ``over`` names the ensemble axes (the unknowns: ``f_c_offset``,
    ``layer_model``, ...). Runs whose ``status`` is not "ok" are left out.

    Returns
    -------
    xarray.Dataset on the remaining axes with ``streak_probability`` (the share of the
    finished members with streaks), ``regime`` (the regime of at least ``agreement`` of
    them, else ``"undecided"``; "" where none finished), ``agreement`` (the share of the
    most common regime), ``streak_count`` (the median count of the members with the
    label's regime, where decided) and ``members`` (the finished members).
    """
    import xarray as xr

    if not 0.5 < agreement <= 1.0:
        raise ValueError(f"agreement={agreement!r} is invalid: allowed 0.5 < agreement <= 1")
    axes = (over,) if isinstance(over, str) else tuple(over)
    prob = streak_probability(ds, axes)
    valid = ds["status"] == "ok" if "status" in ds else xr.ones_like(ds["regime"], dtype=bool)
    members = valid.sum(axes)
    shares = xr.concat([(ds["regime"] == r).where(valid, False).sum(axes) for r in REGIMES],
                       dim="regime_kind") / members.where(members > 0)
    top = shares.fillna(-1.0).argmax("regime_kind")
    share = shares.max("regime_kind")
    names = np.array(REGIMES, dtype=object)[top.values]
    label = np.where(share.values >= agreement - 1e-12, names, UNDECIDED)
    label = np.where(members.values > 0, label, "").astype(str)
    label_da = xr.DataArray(label, dims=share.dims, coords=share.coords)
    count = ds["streak_count"].where(valid & (ds["regime"] == label_da)).median(axes)
    count = count.where(label_da == "streaks")
    return xr.Dataset({
        "streak_probability": prob,
        "regime": label_da.assign_attrs(
            long_name=f"regime of at least {agreement:g} of the ensemble over "
                      f"{', '.join(axes)}, else {UNDECIDED}"),
        "agreement": share.assign_attrs(units="1", long_name="share of the ensemble's most "
                                                             "common regime"),
        "streak_count": count.assign_attrs(units="1", long_name="median streak count of the "
                                                                "ensemble, where it has streaks"),
        "members": members.assign_attrs(units="1", long_name="finished runs of the ensemble"),
    })
