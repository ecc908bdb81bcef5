"""Refinement of a sweep where its regime boundary is: runs added between differing neighbours.

A round triangulates the finished runs of a two-axis slice of the sweep (grid
runs and scattered runs alike, in coordinates normalised to the slice's
range), takes the edges whose two ends have different labels and are farther
apart than ``min_spacing``, and proposes their midpoints, longest edge first.
The proposed points join the sweep file as scattered runs
(``SweepSpec.with_points``) and are run by :func:`drumsweep.sweep`, so they
keep the file's crash safety and resume. Rounds go on until the budget is
spent or no boundary edge is longer than ``min_spacing``. See ``docs/refine.md``.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import xarray as xr

from ..inputs import regular_file
from ..progress import echo, messages_on
from ..sweepfile import cell_edges, require_grid, select, sweep_axes
from .axes import tidy
from .cluster import check_target, connect, require_main_guard, silence_limit
from .driver import LOCAL_STALL_TIMEOUT, sweep
from .errors import check_count
from .reading import open_sweep
from .spec import SweepSpec, spec_of

#: default ``min_spacing``: this fraction of the smallest grid step of each drawn axis
#: (a boundary resolved as finely as a grid of 4 times finer spacing)
DEFAULT_GRID_FRACTION = 0.25
#: the level a numeric label (or an ensemble's fraction) crosses at the boundary
DEFAULT_THRESHOLD = 0.5


# ------------------------------------------------------------------ the geometry
def delaunay_edges(xy: np.ndarray) -> np.ndarray:
    """The edges ``(i, j)``, ``i < j``, of the Delaunay triangulation of points ``xy`` (n, 2).

    Fewer than three points, or points on one line, have no triangles; their
    edges are then the segments between neighbours along the line.
    """
    from scipy.spatial import Delaunay, QhullError

    xy = np.asarray(xy, dtype=float)
    n = len(xy)
    if n < 2:
        return np.zeros((0, 2), dtype=int)
    try:
        simplices = Delaunay(xy).simplices if n >= 3 else None
    except QhullError:  # all points on one line
        simplices = None
    if simplices is None:
        direction = xy[-1] - xy[0] if np.any(xy[-1] != xy[0]) else np.array([1.0, 0.0])
        order = np.argsort(xy @ direction, kind="stable")
        pairs = np.stack([order[:-1], order[1:]], axis=1)
    else:
        pairs = np.concatenate([simplices[:, [0, 1]], simplices[:, [1, 2]],
                                simplices[:, [0, 2]]])
    pairs = np.sort(pairs, axis=1)
    return np.unique(pairs, axis=0)


@dataclass(frozen=True)
class Candidates:
    """What :func:`boundary_candidates` found: the new points (m, 2), the ``lengths`` of the
    edges they halve, the edges between differing labels (``n_boundary``), those longer
    than the spacing (``n_unresolved``) and the longest of them (0 without one)."""

    points: np.ndarray
    lengths: np.ndarray
    n_boundary: int
    n_unresolved: int
    longest: float


def boundary_candidates(xy: np.ndarray, labels: Sequence[Any], min_spacing: float,
                        existing: np.ndarray | None = None, limit: int | None = None
                        ) -> Candidates:
    """New points between neighbouring points ``xy`` (n, 2, normalised) of different
    ``labels`` (compared with ``!=``), at most ``limit`` (None: all).

    An edge between differing labels is resolved when it is at most ``min_spacing``
    long; a midpoint nearer than half of it to a point of ``existing`` (every run,
    labelled or not; default ``xy``) or to one already proposed is not proposed. The
    order is deterministic (longest edge first, ties by coordinates).
    """
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    labels = np.asarray(labels, dtype=object)
    if len(labels) != len(xy):
        raise ValueError(f"labels has {len(labels)} entries for {len(xy)} points")
    if not (min_spacing > 0 and math.isfinite(min_spacing)):
        raise ValueError(f"min_spacing={min_spacing!r} is invalid: allowed a finite value > 0")
    existing = xy if existing is None else np.asarray(existing, dtype=float).reshape(-1, 2)
    edges = delaunay_edges(xy)
    if len(edges):
        edges = edges[labels[edges[:, 0]] != labels[edges[:, 1]]]
    length = np.hypot(*(xy[edges[:, 1]] - xy[edges[:, 0]]).T) if len(edges) else np.zeros(0)
    longest = float(length.max()) if len(length) else 0.0
    long = length > min_spacing * (1 + 1e-9)
    mids = 0.5 * (xy[edges[long, 0]] + xy[edges[long, 1]])
    lens = length[long]
    order = np.lexsort((mids[:, 1], mids[:, 0], -lens)) if len(lens) else np.zeros(0, dtype=int)
    taken: list[np.ndarray] = []
    taken_len: list[float] = []
    near = 0.5 * min_spacing * (1 - 1e-9)
    for k in order:
        if limit is not None and len(taken) >= limit:
            break
        p = mids[k]
        if len(existing) and np.min(np.hypot(*(existing - p).T)) < near:
            continue
        if taken and np.min(np.hypot(*(np.array(taken) - p).T)) < near:
            continue
        taken.append(p)
        taken_len.append(float(lens[k]))
    points = np.array(taken, dtype=float).reshape(-1, 2)
    return Candidates(points, np.array(taken_len), len(edges), int(long.sum()), longest)


# --------------------------------------------------------------- the slice
@dataclass(frozen=True)
class Slice:
    """The runs of a sweep on the axes ``x`` and ``y``, every other axis at its value in
    ``fixed`` (zipped partners included, as scattered runs of the slice need them).

    ``labels`` is None where a run has none (failed, pending or NaN); ``lo``, ``hi`` and
    ``log`` normalise each axis (from the slice's grid values). With an ensemble axis
    ``over``, each row of ``values`` is a location whose label is whether the fraction
    (``probability``) of its finished runs in ``regimes`` reaches the threshold.
    """

    x: str
    y: str
    fixed: dict[str, Any]
    values: np.ndarray
    labels: np.ndarray
    on_grid: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    log: np.ndarray
    integer: np.ndarray
    grid_step: float
    over: str | None = None
    over_values: tuple = ()
    probability: np.ndarray | None = None

    def normalise(self, values: np.ndarray) -> np.ndarray:
        v = np.asarray(values, dtype=float).reshape(-1, 2)
        v = np.where(self.log, np.log(np.where(self.log, v, 1.0)), v)
        return (v - self.lo) / (self.hi - self.lo)

    def physical(self, xy: np.ndarray) -> np.ndarray:
        v = self.lo + np.asarray(xy, dtype=float).reshape(-1, 2) * (self.hi - self.lo)
        v = np.where(self.log, np.exp(v), v)
        v = np.array([[tidy(c) for c in row] for row in v]).reshape(-1, 2)
        return np.where(self.integer, np.round(v), v)

    @property
    def labelled(self) -> np.ndarray:
        return np.array([lab is not None for lab in self.labels], dtype=bool)


def plot_axes(ds: xr.Dataset) -> tuple[str | None, str | None, dict[str, Any]]:
    """x, y and sel of the sweep's plot table (attribute ``sweep_plot``); None where absent."""
    try:
        plot = json.loads(ds.attrs.get("sweep_plot") or "{}")
    except ValueError:
        plot = {}
    return plot.get("x"), plot.get("y"), dict(plot.get("sel") or {})


def run_labels(sub: xr.Dataset, label: str, threshold: float) -> np.ndarray:
    """The label of each run of ``sub``: None unless its status is "ok"; a numeric
    ``label`` variable gives ``value >= threshold`` (None where NaN)."""
    status = np.asarray(sub["status"].values).astype(str)
    raw = np.asarray(sub[label].values)
    out = np.empty(len(status), dtype=object)
    for k, (s, v) in enumerate(zip(status, raw)):
        if s != "ok":
            out[k] = None
        elif raw.dtype.kind == "f":
            out[k] = None if not np.isfinite(v) else bool(v >= threshold)
        elif raw.dtype.kind == "b":
            out[k] = bool(v)
        elif raw.dtype.kind in "iu":
            out[k] = int(v)
        else:
            out[k] = str(v)
    return out


def _on_grid(ds: xr.Dataset) -> np.ndarray:
    """Whether each run is a grid run (a file without ``on_grid`` has grid runs only)."""
    if "on_grid" in ds.variables:
        return np.asarray(ds["on_grid"].values) == 1
    return np.ones(ds.sizes["run"], dtype=bool)


def _is_log(values: np.ndarray) -> bool:
    v = np.unique(np.asarray(values, dtype=float))
    return len(v) >= 2 and cell_edges(v)[1] == "log"


def slice_of(ds: xr.Dataset, axes: Sequence[str] | None = None,
             sel: Mapping[str, Any] | None = None, label: str = "regime",
             threshold: float = DEFAULT_THRESHOLD, over: str | None = None,
             regimes: Sequence[str] = ("streaks",)) -> Slice:
    """The :class:`Slice` a refinement works on: ``axes`` default to the plot table's x and
    y, else the sweep's first two axes; ``sel`` (axis by axis) to the plot table's, else
    the middle value of the axis, as in the regime map."""
    require_grid(ds)
    groups = sweep_axes(ds)
    px, py, psel = plot_axes(ds)
    if axes is None:
        names = [g[0] for g in groups]
        axes = (px, py) if px and py else tuple(names[:2])
    axes = tuple(axes)
    if len(axes) != 2:
        raise ValueError(f"axes={list(axes)!r} is invalid: allowed two axes of the sweep")
    lead = {n: g for g in groups for n in g}
    if len(groups) < 2:
        raise ValueError(f"the sweep has one axis, {groups[0][0]}; refine needs two")
    for name in axes + ((over,) if over is not None else ()):
        what = "axis" if name in axes else "over"
        if name not in lead:
            raise ValueError(f"{what} {name!r} is not an axis of the sweep; axes are "
                             f"{', '.join(lead)}")
        if len(lead[name]) > 1:
            others = ", ".join(n for n in lead[name] if n != name)
            raise ValueError(f"{what} {name!r} is zipped with {others}; refine needs axes that "
                             "vary alone")
        if name in axes and ds[name].dtype.kind not in "fiu":
            raise ValueError(f"axis {name!r} has text values; refine needs numeric axes")
    if axes[0] == axes[1]:
        raise ValueError(f"axes={list(axes)!r} is invalid: allowed two different axes")
    if over is not None and over in axes:
        raise ValueError(f"over={over!r} is invalid: it is one of the axes refined")
    # the regime (categorical) or a numeric per-run variable (status and message are text)
    labels = [n for n, v in ds.data_vars.items()
              if v.dims == ("run",) and (n == "regime" or v.dtype.kind in "biuf")]
    if label not in labels:
        metrics = [n for n in ("regime", "streak_count", "streak_penetration", "streak_index")
                   if n in labels]
        why = "" if label in ds.variables else f" the sweep has no variable {label!r};"
        raise ValueError(f"label={label!r} is invalid:{why} allowed regime or a numeric result "
                         f"with one value per run, such as {', '.join((metrics or labels)[:6])}")
    if "status" not in ds:
        raise ValueError("the sweep has no variable 'status'")
    if over is not None and ds[label].dtype.kind in "fiub":
        raise ValueError(f"over={over!r} needs a text label such as regime; label={label!r} "
                         "is numeric")

    keep = list(axes) + ([over] if over is not None else [])
    sel = {**{k: v for k, v in psel.items() if k not in keep}, **dict(sel or {})}
    sub, fixed = select(ds[[label, "status"]], keep, sel)
    sub = sub.load()
    if sub.sizes["run"] == 0:
        raise ValueError("the slice has no runs: "
                         + ", ".join(f"{k}={v}" for k, v in fixed.items()))
    # values of every axis of the fixed groups (zipped partners included)
    values_fixed: dict[str, Any] = {}
    for group in groups:
        if group[0] in keep:
            continue
        for name in group:
            v = sub[name].values[0]
            values_fixed[name] = v.item() if hasattr(v, "item") else v
    vals = np.stack([sub[a].values.astype(float) for a in axes], axis=1)
    on_grid = _on_grid(sub)
    labels = run_labels(sub, label, threshold)
    over_values: tuple = ()
    probability = None
    if over is not None:
        ov = sub[over].values
        over_values = tuple(sorted(set((ov[on_grid] if on_grid.any() else ov).tolist())))
        status = np.asarray(sub["status"].values).astype(str)
        locs, inverse = np.unique(vals, axis=0, return_inverse=True)
        inverse = np.asarray(inverse).ravel()
        loc_labels = np.empty(len(locs), dtype=object)
        probability = np.full(len(locs), np.nan)
        for k in range(len(locs)):
            mine = inverse == k
            ok = [lab for lab in labels[mine] if lab is not None]
            if ok and not np.any(status[mine] == "pending"):
                probability[k] = float(np.mean([lab in tuple(regimes) for lab in ok]))
                loc_labels[k] = bool(probability[k] >= threshold)
        on_grid = np.array([bool(on_grid[inverse == k].any()) for k in range(len(locs))])
        vals, labels = locs, loc_labels
    base = vals[on_grid] if on_grid.any() else vals
    log = np.array([_is_log(base[:, k]) and bool(np.all(base[:, k] > 0)) for k in range(2)])
    t = np.where(log, np.log(np.where(log, base, 1.0)), base)
    lo, hi = t.min(axis=0), t.max(axis=0)
    for k, name in enumerate(axes):
        if not hi[k] > lo[k]:
            raise ValueError(f"axis {name!r} has one value in the slice; refine needs two axes "
                             "with at least two values each")
    steps = []
    for k in range(2):
        u = np.unique(t[:, k])
        steps.append(float(np.min(np.diff(u))) / (hi[k] - lo[k]))
    integer = np.array([ds[a].dtype.kind in "iu" for a in axes])
    return Slice(axes[0], axes[1], values_fixed, vals, labels, on_grid, lo, hi, log, integer,
                 min(steps), over, over_values, probability)


@dataclass(frozen=True)
class Proposal:
    """One round's new runs: ``points`` maps every axis of the sweep to the values of the
    new runs (empty lists when there is none); the rest as in :class:`Candidates`."""

    points: dict[str, list]
    n_boundary: int
    n_unresolved: int
    longest: float

    @property
    def n(self) -> int:
        return len(next(iter(self.points.values()))) if self.points else 0


def propose(sl: Slice, min_spacing: float, limit: int | None = None) -> Proposal:
    """The new runs of one round on the slice ``sl`` (at most ``limit``; with an ensemble
    axis, one run per value of it at each new location)."""
    per_location = max(1, len(sl.over_values))
    if limit is not None:
        limit = limit // per_location
        if limit == 0:
            return Proposal({}, 0, 0, 0.0)
    ok = sl.labelled
    xy = sl.normalise(sl.values)
    cand = boundary_candidates(xy[ok], sl.labels[ok], min_spacing, existing=xy, limit=None)
    phys = sl.physical(cand.points)
    # integer axes: a rounded point may land on one that exists; keep distinct, new points
    seen, new = {tuple(v) for v in sl.values.tolist()}, []
    for v in map(tuple, phys.tolist()):
        if v not in seen and (limit is None or len(new) < limit):
            seen.add(v)
            new.append(v)
    names = [sl.x, sl.y] + ([sl.over] if sl.over is not None else []) + list(sl.fixed)
    rows = [[int(vx) if sl.integer[0] else vx, int(vy) if sl.integer[1] else vy]
            + ([member] if sl.over is not None else []) + list(sl.fixed.values())
            for vx, vy in new for member in sl.over_values or (None,)]
    points = {name: [row[k] for row in rows] for k, name in enumerate(names)}
    return Proposal(points, cand.n_boundary, cand.n_unresolved, cand.longest)


# ------------------------------------------------------------------ the rounds
def refine(out: str | os.PathLike, budget: int, *, axes: Sequence[str] | None = None,
           sel: Mapping[str, Any] | None = None, label: str = "regime",
           threshold: float = DEFAULT_THRESHOLD, over: str | None = None,
           regimes: Sequence[str] = ("streaks",), min_spacing: float | None = None,
           rounds: int | None = None, per_round: int | None = None,
           workers: int | None = None, client: Any = None, scheduler: str | None = None,
           progress: bool | None = None,
           callback: Callable[[int, str], None] | None = None,
           secure: bool = True) -> xr.Dataset:
    """Add runs to a sweep file where the labels of neighbouring runs differ.

    Parameters
    ----------
    out : a sweep file written by :func:`drumsweep.sweep` (its grid finished).
    budget : at most this many new runs in all (an integer >= 1).
    axes : the two axes of the slice (default: the plot table's x and y).
    sel : values of the other axes; those not given take the plot table's
        ``sel``, then the middle value of the axis, as in the regime map.
    label : the per-run variable whose changes mark the boundary: ``regime``,
        ``streak_count``, or a numeric variable compared with ``threshold``
        (e.g. a streak probability against 1/2). Runs whose status is not
        "ok" have no label.
    threshold : the level a numeric (float) ``label`` crosses, or with ``over`` the
        level of the fraction of an ensemble.
    over : an ensemble axis of the sweep (e.g. ``f_c_offset``), not fixed: a
        location's label is whether the fraction of its finished runs whose
        ``label`` is one of ``regimes`` reaches ``threshold`` (the streak
        probability against 1/2), and each new location gets one run per value
        of ``over`` (they count toward ``budget`` and ``per_round``).
    regimes : the labels an ensemble counts (with ``over``).
    min_spacing : the resolution sought, as a fraction of each axis' range in
        the slice (log axes in log): boundary edges at most this long are not
        halved. Default: a quarter of the smallest grid step of the slice.
    rounds : at most this many rounds (None: until the budget is spent or the
        boundary is resolved).
    per_round : at most this many runs per round (None: as many as the round finds).
    workers, client, scheduler, progress, secure, callback : as for :func:`drumsweep.sweep`
        (progress: also a message per round); one cluster serves every round.

    Returns
    -------
    The refined file opened with ``xarray.open_dataset`` (close it when done).

    Notes
    -----
    Runs the file has not finished (a refinement that was interrupted) run
    first, before any new round; they count toward ``budget`` and ``rounds``.
    A round's points depend only on the finished runs, so resuming with the
    same arguments gives the same points as an uninterrupted refinement.
    """
    budget = check_count("budget", budget)
    check_target(client, scheduler, workers)
    rounds = check_count("rounds", rounds, none_ok=True)
    per_round = check_count("per_round", per_round, none_ok=True)
    if min_spacing is not None and not (0 < min_spacing < 1 and math.isfinite(min_spacing)):
        raise ValueError(f"min_spacing={min_spacing!r} is invalid: allowed 0 < min_spacing < 1 "
                         "(a fraction of each axis' range)")
    try:
        threshold = float(threshold)
    except (TypeError, ValueError):
        raise ValueError(f"threshold={threshold!r} is invalid: allowed a number") from None
    if not math.isfinite(threshold):
        raise ValueError(f"threshold={threshold!r} is invalid: allowed a finite number")
    out = os.fspath(out)
    show = messages_on(progress)
    with _open(out) as ds:
        sl = slice_of(ds, axes, sel, label, threshold, over, regimes)
        status = np.asarray(ds["status"].values).astype(str)
        unfinished_grid = int(((status == "pending") & _on_grid(ds)).sum())
        unfinished = int(((status == "pending") | (status == "lost")).sum())
    if unfinished_grid:
        raise ValueError(f"{out} has {unfinished_grid} grid runs not done: finish the sweep "
                         "first (run the same drumsweep sweep command again)")
    spacing = DEFAULT_GRID_FRACTION * sl.grid_step if min_spacing is None else float(min_spacing)
    where = f"{sl.x} x {sl.y}" + ("".join(f", {k}={v:.4g}" if isinstance(v, float) else
                                          f", {k}={v}" for k, v in sl.fixed.items()))
    if over is not None:
        where += f"; ensemble over {over} ({len(sl.over_values)} values)"
    echo(show, f"refine {out}: {where}; label {label}, min spacing {spacing:.3g} of each "
                f"axis' range, budget {budget}")
    spent = 0
    done_rounds = 0
    kw = dict(progress=progress, callback=callback, max_runs=None)
    if client is None and scheduler is None:
        require_main_guard("drumsweep.refine")
        kw["stall_timeout"] = LOCAL_STALL_TIMEOUT
    with contextlib.ExitStack() as stack:
        cl = client

        def run(spec: SweepSpec) -> None:
            nonlocal cl
            if cl is None:  # one cluster for every round, started when a round has runs
                cl = stack.enter_context(connect(None, scheduler, workers, secure=secure,
                                                 worker_ttl=silence_limit(kw.get("stall_timeout"))))
            sweep(spec, out, client=cl, **kw).close()

        if unfinished:
            done_rounds += 1
            echo(show, f"refine round {done_rounds}: finishing the {unfinished} runs an "
                        "interrupted refinement left")
            run(_spec(out))
            spent += unfinished
        while spent < budget and (rounds is None or done_rounds < rounds):
            with _open(out) as ds:
                sel = {k: v for k, v in sl.fixed.items() if v is not None}
                sl = slice_of(ds, (sl.x, sl.y), sel, label, threshold, over, regimes)
            limit = budget - spent if per_round is None else min(per_round, budget - spent)
            prop = propose(sl, spacing, limit)
            if prop.n == 0 and limit < max(1, len(sl.over_values)):
                echo(show, f"refine: the {limit} runs left of the budget are fewer than the "
                            f"{len(sl.over_values)} of a location")
                break
            if prop.n == 0:
                echo(show, f"refine: boundary resolved ({prop.n_boundary} boundary edges, the "
                            f"longest {prop.longest:.3g}; no new point at least {spacing / 2:.3g}"
                            " from the others)" if prop.n_boundary else
                            "refine: no neighbouring runs with different labels in the slice")
                break
            done_rounds += 1
            echo(show, f"refine round {done_rounds}: {prop.n_unresolved} of {prop.n_boundary} "
                        f"boundary edges longer than {spacing:.3g} (longest {prop.longest:.3g}); "
                        f"{prop.n} new runs, {budget - spent - prop.n} of the budget left")
            run(_spec(out).with_points(prop.points))
            spent += prop.n
    return xr.open_dataset(out)


def _spec(path: str) -> SweepSpec:
    """The spec of the sweep at ``path``: of the one running or stopped there, if any."""
    with open_sweep(path) as ds:
        return spec_of(ds)


@contextlib.contextmanager
def _open(path: str) -> Iterator[xr.Dataset]:
    """The sweep file ``path`` opened with xarray; a ValueError of one line if it is not one."""
    regular_file(path, "the sweep file")
    try:
        ds = open_sweep(path)
    except Exception as exc:  # any failure to read is bad input here
        raise ValueError(f"{path!r} is not a sweep file: it does not open as netCDF "
                         f"({type(exc).__name__})") from None
    with ds:
        if "sweep_axes" not in ds.attrs or "run" not in ds.dims:
            raise ValueError(f"{path!r} is not a sweep file (no attribute sweep_axes)")
        yield ds
