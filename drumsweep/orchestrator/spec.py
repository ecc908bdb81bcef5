"""Sweep specifications: a TOML file (or dict) -> a validated :class:`SweepSpec`.

The format is ``docs/sweeps.md``'s. Everything is checked before anything runs:
every key, every run's ``Params``, and what every run would need in memory and
time (``drumsweep.runner.plan_run``); an axis has at most :data:`MAX_AXIS_POINTS`
values and a spec at most :data:`MAX_SPEC_RUNS` runs. Every mistake raises
:class:`SpecError` (a ``ValueError``) whose one-line message names the file and
the key.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
import random
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from dataclasses import field as dc_field
from functools import cached_property
from importlib import resources
from typing import TYPE_CHECKING, Any

import numpy as np

from ..inputs import is_number, nearest_value, nesting, read_text
from ..params import DEFAULT_DEFECT_TOLERANCE, Params
from ..scenes import SCENE_NAMES, make_scene
from .axes import MAX_SPEC_RUNS, OFFSET_KEYS, SHAPE_FIELDS, Axis, SpecError, offset_base, tidy
from .sobol import sobol_axes

if TYPE_CHECKING:
    from ..runner import RunPlan

DEFAULT_SPEC = "default_regime.toml"
#: runs a sweep may have without ``max_runs`` raised (``--max-runs``): a grid past it is
#: refused before anything starts (check it with ``--dry-run`` first)
MAX_RUNS = 100_000
#: runs whose parameters, memory and time a dry run (``driver.estimate``) checks at most: a
#: fixed sample of a larger grid, whose sweep checks every run before it starts
DRY_RUN_CHECKS = 2000
#: values of one axis at most: a range's ``num`` is checked before anything is generated
MAX_AXIS_POINTS = 10_000
#: bytes of a spec file at most (a spec of ranges is a few kB; a larger file is refused
#: before it is read)
MAX_SPEC_BYTES = 2**20
#: tables and lists nested in a spec at most (a spec needs 4: the file, [axes], an offset
#: axis' table, its list)
MAX_SPEC_NESTING = 16
#: arguments of drumsweep.run that a spec sets, checked per run by drumsweep.runner.plan_run
_RUN_KEYS = ("revolutions", "record_every_rev", "snapshot_every_rev")

_TOP_KEYS = {
    "name": str, "description": str, "scene": str, "revolutions": float,
    "record_every_rev": float, "snapshot_every_rev": float, "defect_tolerance": float,
    "zip": list, "scene_options": dict, "params": dict, "axes": dict, "plot": dict,
    "points": dict, "sobol": dict,
}
_REQUIRED = ("scene", "revolutions", "axes")
_PLOT_KEYS = {"x": str, "y": str, "facet": str, "sel": dict, "over": list}
_RANGE_KEYS = {"start", "stop", "num", "scale"}
#: the settings every run of a sweep shares (a grown sweep too); with the runs' Params they
#: are what changes results
_RUN_SETTINGS = ("scene", "scene_options", "revolutions", "record_every_rev",
                 "snapshot_every_rev", "defect_tolerance")


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep: fixed parameters, scene, cadence and axes.

    Runs are numbered in C order over the groups (the first group varies
    slowest); a group is one axis or several zipped axes of equal length.
    The ``n_grid`` runs of that grid are followed by ``n_points`` scattered
    runs (``points``: ``{axis name: coordinate values}``, one value per run and
    axis), such as :func:`~drumsweep.orchestrator.refine` adds.
    """

    source: str
    text: str
    name: str
    description: str
    scene: str
    scene_options: dict
    revolutions: float
    record_every_rev: float | None
    snapshot_every_rev: float
    defect_tolerance: float
    fixed: dict
    groups: tuple[tuple[Axis, ...], ...]
    plot: dict
    points: dict = dc_field(default_factory=dict)

    @property
    def axes(self) -> tuple[Axis, ...]:
        return tuple(a for g in self.groups for a in g)

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(len(g[0].values) for g in self.groups)

    @property
    def n_grid(self) -> int:
        return math.prod(self.shape)

    @property
    def n_points(self) -> int:
        return len(next(iter(self.points.values()))) if self.points else 0

    @property
    def n_runs(self) -> int:
        return self.n_grid + self.n_points

    def point(self, index: int) -> dict[str, Any]:
        """Coordinate values of run ``index``: ``{axis name: value}``."""
        if index >= self.n_grid:
            return {a.name: self.points[a.name][index - self.n_grid] for a in self.axes}
        ks = np.unravel_index(index, self.shape)
        return {a.name: a.values[k] for g, k in zip(self.groups, ks) for a in g}

    def params(self, index: int) -> Params:
        if not 0 <= index < self.n_runs:
            raise IndexError(f"run {index} is not a run of this sweep (0 to {self.n_runs - 1})")
        point = self.point(index)
        return Params(**self.fixed, **{a.field: a.param_of(point[a.name]) for a in self.axes
                                       if a.field is not None})

    def with_points(self, points: Mapping[str, Any]) -> SweepSpec:
        """This spec with the scattered runs ``points`` (``{axis name: values}``) appended;
        a :class:`SpecError` for a missing or unknown axis, lists of unequal length, an
        invalid value, or a point that is already a run of the sweep."""
        raw = _parse(self.text, self.source)
        old = raw.get("points", {})
        raw["points"] = {name: list(old.get(name, [])) + list(points.get(name, []))
                         for name in {**old, **points}}
        return check_plans(_build(raw, self.source, json.dumps(raw, default=list), self.name))

    def run_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of ``drumsweep.run`` besides params (same for every run)."""
        return dict(scene=self.scene, revolutions=self.revolutions,
                    record_every_rev=self.record_every_rev,
                    snapshot_every_rev=self.snapshot_every_rev or None,
                    defect_tolerance=self.defect_tolerance, **self.scene_options)

    def plan(self, index: int, memory_limit: float | None = math.inf) -> RunPlan:
        """``drumsweep.runner.plan_run`` of run ``index``: its checks, memory and time (None:
        the memory this machine has available)."""
        from ..runner import plan_run  # numba: reading and counting a spec does without it

        kwargs = self.run_kwargs()
        kwargs.pop("defect_tolerance")
        return plan_run(self.params(index), memory_limit=memory_limit, **kwargs)

    @cached_property
    def hash(self) -> str:
        """sha256 of everything that changes results (not name, description or plot)."""
        canon = {name: getattr(self, name) for name in _RUN_SETTINGS}
        canon["fixed"] = self.fixed
        canon["groups"] = [[[a.name, a.field, list(a.values), a.base] for a in g]
                           for g in self.groups]
        if self.points:  # a spec without points keeps the hash it always had
            canon["points"] = {k: list(v) for k, v in sorted(self.points.items())}
        blob = json.dumps(canon, sort_keys=True, separators=(",", ":"), default=list)
        return hashlib.sha256(blob.encode()).hexdigest()


# ---------------------------------------------------------------------- parsing
def load_spec(spec: str | os.PathLike | Mapping | SweepSpec | None,
              max_runs: int | None = None, check_runs: int | None = None) -> SweepSpec:
    """Read and validate a sweep specification: the path of a TOML file (at most
    :data:`MAX_SPEC_BYTES`), a dict of the same structure, a ``SweepSpec`` (returned as is)
    or None for the embedded default regime sweep.

    ``max_runs`` refuses a spec of more runs, counted from its axes before any run is
    checked (None: :data:`MAX_SPEC_RUNS` only). Every run's parameters, memory and time
    are checked, or with ``check_runs`` a fixed sample of that many (the first and last run
    among them), as a dry run of a large grid does. Raises :class:`SpecError` naming the
    file and the key.
    """
    if isinstance(spec, SweepSpec):
        check_size(spec, max_runs)
        return spec
    if spec is None:
        text = resources.files(__package__).joinpath(DEFAULT_SPEC).read_text()
        built = from_text(text, f"<embedded {DEFAULT_SPEC}>", "drumsweep-regime")
    elif isinstance(spec, Mapping):
        _check_nesting(spec, "<dict>")  # before json, which recurses
        text = json.dumps(spec, default=list)  # in order: [axes] order is the grid's
        built = _build(dict(spec), "<dict>", text, "sweep")
    else:
        path = os.fspath(spec)
        try:
            text = read_text(path, "the sweep specification", MAX_SPEC_BYTES, "a TOML text file")
        except ValueError as exc:
            raise SpecError(str(exc)) from None
        built = from_text(text, path, os.path.splitext(os.path.basename(path))[0])
    check_size(built, max_runs)  # counted from the axes, before any run is checked
    return check_plans(built, check_runs)


def _too_deep(source: str) -> SpecError:
    return SpecError(f"{source}: tables and lists nested more than {MAX_SPEC_NESTING} levels "
                     f"deep; allowed at most {MAX_SPEC_NESTING} levels")


def _check_nesting(raw: Any, source: str) -> None:
    if nesting(raw, MAX_SPEC_NESTING) > MAX_SPEC_NESTING:
        raise _too_deep(source)


def from_text(text: str, source: str, default_name: str) -> SweepSpec:
    """The spec of a TOML text (a file's), or of the JSON text a dict spec is stored as; its
    runs' plans are not checked (:func:`check_plans`)."""
    raw = _parse(text, source)
    _check_nesting(raw, source)
    return _build(raw, source, text, default_name)


def _parse(text: str, source: str) -> dict:
    """The table of a spec's text: TOML, or the JSON a dict spec is stored as."""
    try:
        return json.loads(text) if text.lstrip().startswith("{") else tomllib.loads(text)
    except (tomllib.TOMLDecodeError, ValueError) as exc:
        raise SpecError(f"{source}: invalid TOML: {exc}") from None
    except RecursionError:  # tomllib recurses per nested value: nested past the stack
        raise _too_deep(source) from None


def check_size(spec: SweepSpec, max_runs: int | None) -> None:
    """Refuse a sweep of more than ``max_runs`` runs (None: no limit), saying how to run it
    anyway."""
    if max_runs is None or spec.n_runs <= max_runs:
        return
    axes = " x ".join(f"{len(g[0].values)} {'+'.join(a.name for a in g)}" for g in spec.groups)
    raise SpecError(f"{spec.source}: {spec.n_runs} runs ({axes}) are more than max_runs = "
                    f"{max_runs}: check the grid, its time and disk with --dry-run, then pass "
                    f"--max-runs {spec.n_runs} (max_runs={spec.n_runs}) to run it")


def checked_runs(n_runs: int, check_runs: int | None) -> list[int] | range:
    """The runs whose plans :func:`check_plans` checks: all, or a fixed random sample of
    ``check_runs`` with the first and the last run."""
    if check_runs is None or n_runs <= check_runs:
        return range(n_runs)
    inner = random.Random(0).sample(range(1, n_runs - 1), max(0, check_runs - 2))
    return sorted({0, n_runs - 1, *inner})


def check_plans(spec: SweepSpec, check_runs: int | None = None) -> SweepSpec:
    """``spec`` once its runs' parameters, memory and time are valid (all runs, or a sample
    of ``check_runs``): combinations can be invalid where each value alone is not (two
    angles), and a run may need more memory or time than allowed (``runner.plan_run``)."""
    for i in checked_runs(spec.n_runs, check_runs):
        try:
            spec.plan(i, None)
        except (ValueError, TypeError) as exc:
            head = str(exc).split("=", 1)[0].split()[0]
            key = head if head in _RUN_KEYS else f"params.{head}" if head in spec.fixed else "axes"
            where = ", ".join(f"{k}={v!r}" for k, v in spec.point(i).items())
            raise SpecError(f"{spec.source}: key '{key}': run {i} ({where}): {exc}") from None
    return spec


def _build(raw: dict, source: str, text: str, default_name: str) -> SweepSpec:
    def fail(key: str, message: str) -> SpecError:
        return SpecError(f"{source}: key '{key}': {message}")

    for key in raw:
        if key not in _TOP_KEYS:
            raise fail(key, f"unknown key; allowed {', '.join(sorted(_TOP_KEYS))}")
    for key in _REQUIRED:
        if key not in raw:
            raise fail(key, "missing (required)")
    for key, kind in _TOP_KEYS.items():
        if key in raw:
            v = raw[key]
            ok = is_number(v) if kind is float else isinstance(v, kind)
            if not ok:
                raise fail(key, f"{v!r} is invalid: allowed a {_kind_name(kind)}")

    # run settings -------------------------------------------------------------
    scene = raw["scene"]
    scene_options = dict(raw.get("scene_options", {}))
    try:
        make_scene(scene, **scene_options)
    except ValueError as exc:
        key = "scene" if scene not in SCENE_NAMES else "scene_options"
        raise fail(key, str(exc)) from None
    fixed = dict(raw.get("params", {}))
    for key in fixed:
        if key not in Params.field_names():
            raise fail(f"params.{key}", "not a drumsweep.Params field")
    try:
        base = Params(**fixed)
    except (ValueError, TypeError) as exc:
        raise fail(f"params.{_param_in(str(exc), fixed)}", str(exc)) from None
    fixed = {k: list(v) if isinstance(v, tuple) else v for k, v in fixed.items()}
    revolutions = float(raw["revolutions"])
    record = raw.get("record_every_rev")
    snapshot = float(raw.get("snapshot_every_rev", 0.0))
    for key, value, zero_ok in (("revolutions", revolutions, False),
                                ("record_every_rev", record, False),
                                ("snapshot_every_rev", snapshot, True)):
        if value is None or (zero_ok and value == 0.0):
            continue
        try:
            base.bed_updates(float(value), key)
        except ValueError as exc:
            raise fail(key, str(exc)) from None
    if snapshot < 0:
        raise fail("snapshot_every_rev", f"{snapshot!r} is invalid: allowed >= 0 (0: no snapshots)")
    tol = float(raw.get("defect_tolerance", DEFAULT_DEFECT_TOLERANCE))
    if not (math.isfinite(tol) and tol >= 0):
        raise fail("defect_tolerance", f"{tol!r} is invalid: allowed a finite number >= 0")

    # axes ----------------------------------------------------------------------
    if not raw["axes"]:
        raise fail("axes", "empty: a sweep needs at least one axis")
    # a Saltelli design: one zip group of sampled axes (sobol.py)
    sobol = sobol_axes(raw, fixed, fail) if "sobol" in raw else None
    axes: dict[str, Axis] = {} if sobol is None else {a.name: a for a in sobol}
    for name, value in ({} if sobol else raw["axes"]).items():
        axis = _axis(name, value, fixed, fail)
        for k in range(len(axis.values) if axis.field else 0):
            try:
                base.replace(**{axis.field: axis.param(k)})
            except (ValueError, TypeError) as exc:
                raise fail(f"axes.{name}", str(exc)) from None
        if axis.name in axes:
            raise fail(f"axes.{name}", f"a second axis named {axis.name!r}")
        axes[axis.name] = axis
    fields = [a.field for a in axes.values() if a.field]
    for f in fields:
        if fields.count(f) > 1:
            raise fail("axes", f"two axes set the field {f!r}")
    groups = (sobol,) if sobol else _groups(raw.get("zip", []), axes, fail)
    points = _points(raw.get("points", {}), groups, fail)
    spec = SweepSpec(
        source=source, text=text, name=raw.get("name", default_name),
        description=raw.get("description", ""), scene=scene, scene_options=scene_options,
        revolutions=revolutions, record_every_rev=None if record is None else float(record),
        snapshot_every_rev=snapshot, defect_tolerance=tol, fixed=fixed, groups=groups,
        plot=_plot(raw.get("plot", {}), groups, points, fail), points=points,
    )
    if spec.n_runs > MAX_SPEC_RUNS:
        raise fail("axes", f"{spec.n_runs} runs are invalid: allowed at most {MAX_SPEC_RUNS} "
                           "in one spec (split it into several)")
    return spec


def _kind_name(kind: type) -> str:
    return {float: "number", str: "string", list: "list", dict: "table"}[kind]


def _param_in(message: str, keys: Mapping) -> str:
    """The field a Params error message is about (it starts with ``name=``)."""
    head = message.split("=", 1)[0].strip()
    return head if head in Params.field_names() else next(iter(keys), "?")


def _axis(name: str, value: Any, fixed: dict, fail) -> Axis:
    key = f"axes.{name}"
    offset = isinstance(value, dict) and set(value) & OFFSET_KEYS
    field = name
    if field not in Params.field_names():
        if isinstance(value, list) and value and all(isinstance(v, str) for v in value):
            return Axis(name, None, tuple(value))  # a label axis; _groups checks it is zipped
        raise fail(key, "not a drumsweep.Params field (an axis of strings that is not a field "
                        "is a label, allowed first in a zip group)")
    if field in SHAPE_FIELDS:
        raise fail(key, f"{field} sets the grid of every output variable and cannot be swept; "
                        "fix it in [params] and run one sweep per grid")
    if field in fixed:
        raise fail(key, "also fixed in [params]; give it in one place")
    if offset:
        extra = set(value) - OFFSET_KEYS
        if extra or "base" not in value or "offset" not in value:
            raise fail(key, "an offset axis is {base = X or [X, ...], offset = [...] or "
                            "{start, stop, num}}" + (f"; unknown {sorted(extra)}" if extra else ""))
        b = offset_base(key, value["base"], fail)
        values = _values(f"{key}.offset", value["offset"], fail)
        if not all(isinstance(v, float) for v in values):
            raise fail(f"{key}.offset", "offsets must be numbers")
        return Axis(f"{field}_offset", field, values, b)
    return Axis(name, field, _values(key, value, fail))


def _values(key: str, value: Any, fail) -> tuple:
    if isinstance(value, dict):
        extra = set(value) - _RANGE_KEYS
        if extra:
            raise fail(key, f"unknown keys {sorted(extra)}; allowed start, stop, num, scale")
        missing = {"start", "stop", "num"} - set(value)
        if missing:
            raise fail(key, f"missing {', '.join(sorted(missing))} (a range is start, stop, num)")
        start, stop, num = value["start"], value["stop"], value["num"]
        scale = value.get("scale", "linear")
        if not (is_number(start) and is_number(stop)):
            raise fail(key, f"start={start!r}, stop={stop!r} are invalid: allowed finite numbers")
        if isinstance(num, bool) or not isinstance(num, int) or not 1 <= num <= MAX_AXIS_POINTS:
            raise fail(f"{key}.num", f"{num!r} is invalid: allowed an integer from 1 to "
                                     f"{MAX_AXIS_POINTS}")
        if scale == "linear":
            vals = np.linspace(start, stop, num)
        elif scale == "log":
            if not (start > 0 and stop > 0):
                raise fail(key, f"start={start!r}, stop={stop!r} are invalid for scale = 'log': "
                                "allowed > 0")
            vals = np.geomspace(start, stop, num)
        else:
            raise fail(f"{key}.scale", f"{scale!r} is invalid: allowed 'linear' or 'log'")
        out = tuple(tidy(float(v)) for v in vals)
    elif isinstance(value, list):
        if not value:
            raise fail(key, "empty: an axis needs at least one value")
        if len(value) > MAX_AXIS_POINTS:
            raise fail(key, f"{len(value)} values are invalid: allowed at most {MAX_AXIS_POINTS}")
        if all(is_number(v) for v in value):
            out = tuple(float(v) for v in value)
        elif all(isinstance(v, str) for v in value):
            out = tuple(value)
        elif any(isinstance(v, list) for v in value):
            raise fail(key, "list values cannot be a flat coordinate; sweep a schedule as "
                            "{base = [...], offset = [...]}")
        else:
            raise fail(key, f"{value!r} is invalid: allowed numbers or strings, all of one kind")
    else:
        raise fail(key, f"{value!r} is invalid: allowed a list of values or a table "
                        "{start, stop, num[, scale]}")
    return out


def _groups(zips: list, axes: dict[str, Axis], fail) -> tuple[tuple[Axis, ...], ...]:
    member: dict[str, int] = {}
    zipped: list[list[str]] = []
    for k, group in enumerate(zips):
        key = f"zip[{k}]"
        if not (isinstance(group, list) and len(group) >= 2 and all(isinstance(n, str) for n in group)):
            raise fail(key, f"{group!r} is invalid: allowed a list of two or more axis names")
        for n in group:
            if n not in axes:
                raise fail(key, f"{n!r} is not an axis; axes are {', '.join(axes)}")
            if n in member:
                raise fail(key, f"{n!r} is in two zip groups")
            member[n] = k
        lengths = {n: len(axes[n].values) for n in group}
        if len(set(lengths.values())) > 1:
            raise fail(key, f"zipped axes need equal lengths, got {lengths}")
        zipped.append(group)
    out: list[tuple[Axis, ...]] = []
    done: set[int] = set()
    for n in axes:  # groups in the order of their first axis in [axes]
        if n not in member:
            out.append((axes[n],))
        elif member[n] not in done:
            done.add(member[n])
            out.append(tuple(axes[m] for m in zipped[member[n]]))
    for group in out:
        # the first axis of a group labels its points in grid(ds): its values must differ
        lead = group[0]
        key = f"axes.{lead.name}"
        if len(set(lead.values)) != len(lead.values):
            raise fail(key, f"repeated values in {list(lead.values)!r}"
                            + ("" if len(group) == 1 else " (the first axis of a zip group labels "
                               "its points; put an axis with distinct values first)"))
        for a in group:
            if a.field is None and (a is not lead or len(group) == 1):
                raise fail(f"axes.{a.name}", "not a drumsweep.Params field; a label axis (strings) "
                                             "must come first in a zip group with Params axes")
    return tuple(out)


def _points(table: dict, groups: tuple[tuple[Axis, ...], ...], fail) -> dict:
    """The ``points`` table: every axis, equal-length lists, values of the axis's kind, no
    point that is a run of the grid or another point."""
    if not table:
        return {}
    axes = {a.name: a for g in groups for a in g}
    for name in table:
        if name not in axes:
            raise fail(f"points.{name}", f"not an axis; axes are {', '.join(axes)}")
    missing = [n for n in axes if n not in table]
    if missing:
        raise fail("points", f"missing {', '.join(missing)}: a point gives a value for every axis")
    lengths = {n: len(v) if isinstance(v, list) else -1 for n, v in table.items()}
    if min(lengths.values()) < 1 or len(set(lengths.values())) > 1:
        raise fail("points", f"lists of values of equal length (at least 1) are needed, "
                             f"got lengths {lengths}")
    out: dict[str, tuple] = {}
    for name, axis in axes.items():
        text = isinstance(axis.values[0], str)  # a label axis or a text field (layer_model)
        vals = []
        for v in table[name]:
            ok = isinstance(v, str) if text else is_number(v)
            if not ok:
                raise fail(f"points.{name}", f"{v!r} is invalid: allowed "
                                             f"{'a string' if text else 'a finite number'}")
            vals.append(v if text else float(v))
        out[name] = tuple(vals)
    members = [{tuple(a.values[k] for a in g) for k in range(len(g[0].values))} for g in groups]
    seen: dict[tuple, int] = {}
    for k in range(lengths[next(iter(table))]):
        here = tuple(out[a.name][k] for g in groups for a in g)
        where = ", ".join(f"{n}={v!r}" for n, v in zip(axes, here))
        if all(tuple(out[a.name][k] for a in g) in m for g, m in zip(groups, members)):
            raise fail("points", f"point {k} ({where}) is a run of the grid")
        if here in seen:
            raise fail("points", f"point {k} ({where}) repeats point {seen[here]}")
        seen[here] = k
    return out


def spec_of(source: Any) -> SweepSpec:
    """The spec of the runs a sweep file (a path, or a dataset opened from one) holds;
    :class:`SpecError` when it is not a sweep file, or its stored spec does not reproduce
    its ``sweep_spec_hash`` (another drumsweep version)."""
    if isinstance(source, (str, os.PathLike)):
        import netCDF4  # a sweep file's: reading a TOML spec does without it

        path = os.fspath(source)
        try:
            with netCDF4.Dataset(path) as nc:
                attrs = {k: nc.getncattr(k) for k in nc.ncattrs()}
        except OSError as exc:
            raise SpecError(f"{path}: cannot be read as a sweep file ({exc})") from None
        where = path
    else:
        attrs, where = dict(source.attrs), "the dataset"
    missing = [k for k in ("sweep_spec", "sweep_spec_hash") if k not in attrs]
    if missing:
        raise SpecError(f"{where} is not a drumsweep sweep file (no attribute {missing[0]})")
    text = str(attrs["sweep_spec"])
    try:
        spec = from_text(text, str(attrs.get("sweep_spec_source", "<file>")),
                         str(attrs.get("sweep_name", "sweep")))
    except SpecError as exc:
        raise SpecError(f"{where}: its sweep_spec is not a spec ({exc})") from None
    if spec.hash != str(attrs["sweep_spec_hash"]):
        raise SpecError(f"{where}: its stored spec gives hash {spec.hash[:12]}, the file says "
                        f"{str(attrs['sweep_spec_hash'])[:12]}: written by another drumsweep "
                        "version")
    return spec


# ------------------------------------------------------- per-run tables of a spec
def _run_of(spec: SweepSpec, point: dict[int, int]) -> int:
    """The run index at ``{group: position}`` (other groups at their first point)."""
    return int(np.ravel_multi_index([point.get(j, 0) for j in range(len(spec.shape))], spec.shape))


def axis_values(spec: SweepSpec, name: str) -> np.ndarray:
    """The per-run values of the axis ``name`` (C order over the groups, then the scattered
    points), without a loop over runs."""
    for j, group in enumerate(spec.groups):
        for axis in group:
            if axis.name == name:
                k = np.unravel_index(np.arange(spec.n_grid), spec.shape)[j]
                values = np.asarray(axis.values)[k]
                if spec.n_points:
                    values = np.concatenate([values, np.asarray(spec.points[name])])
                return values
    raise KeyError(name)


def param_table(spec: SweepSpec) -> tuple[dict[str, Any], dict[str, list]]:
    """Params fields constant over the sweep, and the per-run values of the others
    (computed once per spec; do not change them).

    Without one ``Params`` per run: a field that varies along some groups (an axis
    field, or one ``Params`` derives from swept ones, such as ``d_small`` from
    ``size_ratio``) is evaluated on the product of those groups only and broadcast.
    """
    if "_param_table" not in spec.__dict__:
        const, varying = _grid_param_table(spec)
        rows = [spec.params(spec.n_grid + k).to_dict() for k in range(spec.n_points)]
        if rows:
            for name in list(const):
                if any(r[name] != const[name] for r in rows):
                    varying[name] = [const.pop(name)] * spec.n_grid
            for name in varying:
                varying[name] = list(varying[name]) + [r[name] for r in rows]
        spec.__dict__["_param_table"] = const, varying
    return spec.__dict__["_param_table"]


def _grid_param_table(spec: SweepSpec) -> tuple[dict[str, Any], dict[str, list]]:
    shape = spec.shape
    base = spec.params(0).to_dict()
    along: dict[str, list[int]] = {name: [] for name in base}
    probes = []  # the fields at every point of group j, the other groups at their first point
    for j, size in enumerate(shape):
        rows = [base] + [spec.params(_run_of(spec, {j: k})).to_dict() for k in range(1, size)]
        probes.append(rows)
        for name in base:
            if any(r[name] != base[name] for r in rows):
                along[name].append(j)
    const = {name: base[name] for name, groups in along.items() if not groups}
    varying: dict[str, list] = {}
    if len(const) < len(base):
        ks = np.unravel_index(np.arange(spec.n_grid), shape)
    for name, groups in along.items():
        if not groups:
            continue
        sizes = [shape[j] for j in groups]
        table = np.empty(int(np.prod(sizes)), dtype=object)
        for flat, combo in enumerate(itertools.product(*map(range, sizes))):
            table[flat] = (probes[groups[0]][combo[0]][name] if len(groups) == 1 else
                           getattr(spec.params(_run_of(spec, dict(zip(groups, combo)))), name))
        varying[name] = table[np.ravel_multi_index([ks[j] for j in groups], sizes)].tolist()
    return const, varying


def _run_key(params: Params) -> str:
    return json.dumps(params.to_dict(), sort_keys=True, default=list)


def growth_map(old: SweepSpec, new: SweepSpec) -> np.ndarray:
    """Where every run of ``old`` is in ``new``, which extends it: ``new`` index per old run.

    ``new`` extends ``old`` when it has the same :data:`_RUN_SETTINGS` and every run of
    ``old`` (the same ``Params``) is a run of ``new``; else a :class:`SpecError` says
    which stored runs would be wrong or lost.
    """
    for name in _RUN_SETTINGS:
        a, b = getattr(old, name), getattr(new, name)
        if a != b:
            raise SpecError(f"{name} is {a!r} in the stored sweep and {b!r} here: its runs "
                            "would not be runs of this spec")
    old_const, _ = param_table(old)
    new_const, new_varying = param_table(new)
    for name, value in old_const.items():
        if name in new_const and new_const[name] != value:
            what = "the resolution" if name in SHAPE_FIELDS else "a fixed parameter"
            raise SpecError(f"{name} ({what}) is {value!r} in the stored sweep and "
                            f"{new_const[name]!r} here: its runs would not be runs of this spec")
        if name in new_varying and value not in new_varying[name]:
            raise SpecError(f"{name} is {value!r} in every stored run, a value this spec's "
                            f"runs never take: they would be lost")
    index = {_run_key(new.params(i)): i for i in range(new.n_runs)}
    out = np.empty(old.n_runs, dtype=np.int64)
    for i in range(old.n_runs):
        j = index.get(_run_key(old.params(i)))
        if j is None:
            where = ", ".join(f"{k}={v!r}" for k, v in old.point(i).items())
            raise SpecError(f"stored run {i} ({where}) is not a run of this spec: growing a "
                            "sweep keeps every stored run, so values and axes can be added, "
                            "not removed")
        out[i] = j
    return out


def _plot(plot: dict, groups: tuple[tuple[Axis, ...], ...], points: dict, fail) -> dict:
    """The ``[plot]`` table, checked as the regime map will use it after the sweep."""

    axes = {a.name: a for g in groups for a in g}
    group_of = {a.name: k for k, g in enumerate(groups) for a in g}
    for key, value in plot.items():
        if key not in _PLOT_KEYS:
            raise fail(f"plot.{key}", f"unknown key; allowed {', '.join(_PLOT_KEYS)}")
        if not isinstance(value, _PLOT_KEYS[key]):
            raise fail(f"plot.{key}", f"{value!r} is invalid: allowed a {_kind_name(_PLOT_KEYS[key])}")
    for key in ("x", "y"):
        if plot and key not in plot:
            raise fail(f"plot.{key}", "missing: a [plot] table names the axes x and y")
    drawn: dict[int, str] = {}  # group -> the key that draws it
    for key in ("x", "y", "facet"):
        if key not in plot:
            continue
        name = plot[key]
        if name not in axes:
            raise fail(f"plot.{key}", f"{name!r} is not an axis; axes are {', '.join(axes)}")
        if group_of[name] in drawn:
            other = drawn[group_of[name]]
            raise fail(f"plot.{key}", f"{name!r} is invalid: plot.{other} draws "
                                      f"{'it' if plot[other] == name else 'its zip group'}; "
                                      "allowed an axis of another group")
        drawn[group_of[name]] = key
    for name in plot.get("over", []):
        key = "plot.over"
        if not isinstance(name, str) or name not in axes:
            raise fail(key, f"{name!r} is not an axis; axes are {', '.join(axes)}")
        if group_of[name] in drawn:
            raise fail(key, f"{name!r} is drawn by plot.{drawn[group_of[name]]}; allowed the "
                            "ensemble's axes, which are not drawn")
        if name in plot.get("sel", {}):
            raise fail(key, f"{name!r} is fixed by plot.sel; an ensemble axis is averaged over")
    for name, value in plot.get("sel", {}).items():
        key = f"plot.sel.{name}"
        if name not in axes:
            raise fail(key, f"not an axis; axes are {', '.join(axes)}")
        if group_of[name] in drawn:
            raise fail(key, f"{name!r} is drawn by plot.{drawn[group_of[name]]} and cannot be "
                            "fixed; allowed an axis that is not drawn")
        try:
            nearest_value(name, list(axes[name].values) + list(points.get(name, ())), value)
        except ValueError as exc:
            raise fail(key, str(exc)) from None
    return dict(plot)
