"""Sweep specifications: a TOML file (or dict) -> a validated :class:`SweepSpec`.

Format (documented with examples in ``docs/sweeps.md``)::

    name = "regime_map"                  # optional, default: the file's stem
    description = "..."                  # optional
    scene = "core"                       # required: a scene of drumsweep.make_scene
    revolutions = 5.0                    # required [rev]
    record_every_rev = 0.01              # optional: series sampling interval [rev]
    snapshot_every_rev = 0.0             # optional: bed snapshots [rev], 0 = none (default)
    defect_tolerance = 1e-3              # optional: volume created by clipping / volume: "defect"
    zip = [["omega_rpm", "delta_m"]]     # optional: axes that vary together

    [scene_options]                      # optional: options of the scene
    [params]                             # fixed drumsweep.Params fields
    [axes]                               # swept fields, Cartesian product in this order
    omega_rpm = [0.75, 1.5, 2.25]                          # a list
    fill = {start = 0.2, stop = 0.8, num = 7}              # linear
    delta_m = {start = 0.005, stop = 0.02, num = 3, scale = "log"}
    f_c = {base = [0.37, 0.32, 0.26, 0.23], offset = [-0.04, 0.0, 0.04]}  # coordinate f_c_offset
    [plot]                               # optional: the regime map drawn after the sweep
    x = "omega_rpm"
    y = "fill"

Everything is checked before anything runs: every key, every run's
``Params``, and what every run would need in memory and time
(``drumsweep.runner.plan_run``); an axis has at most :data:`MAX_AXIS_POINTS`
values and a spec at most :data:`MAX_SPEC_RUNS` runs. Every mistake raises
:class:`SpecError` (a ``ValueError``) whose one-line message names the file and
the key.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cached_property
from importlib import resources
from typing import Any

import numpy as np

from ..params import Params
from ..runner import DEFAULT_DEFECT_TOLERANCE, available_memory, plan_run
from ..scenes import SCENE_NAMES, make_scene

#: Params fields that set an output dimension; one sweep has one grid.
SHAPE_FIELDS = ("n_x", "n_r", "n_theta")
DEFAULT_SPEC = "default_regime.toml"
#: values of one axis at most: a range's ``num`` is checked before anything is generated
MAX_AXIS_POINTS = 10_000
#: runs of one specification at most, whatever ``max_runs`` a sweep allows: every run is
#: checked when the spec is read (about 0.1 ms each), and one file holds them all (about
#: 57 GB for 10^6 runs at the paper's resolution)
MAX_SPEC_RUNS = 1_000_000
#: arguments of drumsweep.run that a spec sets, checked per run by drumsweep.runner.plan_run
_RUN_KEYS = ("revolutions", "record_every_rev", "snapshot_every_rev")

_TOP_KEYS = {
    "name": str, "description": str, "scene": str, "revolutions": float,
    "record_every_rev": float, "snapshot_every_rev": float, "defect_tolerance": float,
    "zip": list, "scene_options": dict, "params": dict, "axes": dict, "plot": dict,
}
_REQUIRED = ("scene", "revolutions", "axes")
_PLOT_KEYS = {"x": str, "y": str, "facet": str, "sel": dict}
_RANGE_KEYS = {"start", "stop", "num", "scale"}
_OFFSET_KEYS = {"base", "offset"}


class SpecError(ValueError):
    """A sweep specification that cannot run: the message names the file and the key."""


def _number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _tidy(v: float) -> float:
    """Round a generated axis value to 12 significant digits (0.30000000000000004 -> 0.3)."""
    return float(f"{v:.12g}")


@dataclass(frozen=True)
class Axis:
    """One swept coordinate.

    name : coordinate name in the output (the field, or ``<field>_offset``).
    field : the ``Params`` field it sets; None for a label axis (strings that
        name the points of a zip group, e.g. the paper's cases).
    values : coordinate values, one per point of the axis.
    base : for an offset axis, the value the offsets are added to (a number or
        a tuple, offset element-wise); None for a plain axis.
    """

    name: str
    field: str | None
    values: tuple
    base: float | tuple[float, ...] | None = None

    def param(self, k: int) -> Any:
        """The ``Params`` value at point ``k`` of the axis."""
        v = self.values[k]
        if self.base is None:
            return v
        if isinstance(self.base, tuple):
            return tuple(_tidy(b + v) for b in self.base)
        return _tidy(self.base + v)


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep: fixed parameters, scene, cadence and axes.

    Runs are numbered in C order over the groups (the first group varies
    slowest); a group is one axis or several zipped axes of equal length.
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

    @property
    def axes(self) -> tuple[Axis, ...]:
        return tuple(a for g in self.groups for a in g)

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(len(g[0].values) for g in self.groups)

    @property
    def n_runs(self) -> int:
        return math.prod(self.shape)

    def point(self, index: int) -> dict[str, Any]:
        """Coordinate values of run ``index``: ``{axis name: value}``."""
        ks = np.unravel_index(index, self.shape)
        return {a.name: a.values[k] for g, k in zip(self.groups, ks) for a in g}

    def params(self, index: int) -> Params:
        """The ``Params`` of run ``index``."""
        ks = np.unravel_index(index, self.shape)
        kw = dict(self.fixed)
        for g, k in zip(self.groups, ks):
            for a in g:
                if a.field is not None:
                    kw[a.field] = a.param(int(k))
        return Params(**kw)

    def run_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of ``drumsweep.run`` besides params (same for every run)."""
        return dict(scene=self.scene, revolutions=self.revolutions,
                    record_every_rev=self.record_every_rev,
                    snapshot_every_rev=self.snapshot_every_rev or None,
                    defect_tolerance=self.defect_tolerance, **self.scene_options)

    @cached_property
    def hash(self) -> str:
        """sha256 of everything that changes results (not name, description or plot)."""
        canon = {
            "scene": self.scene, "scene_options": self.scene_options,
            "revolutions": self.revolutions, "record_every_rev": self.record_every_rev,
            "snapshot_every_rev": self.snapshot_every_rev,
            "defect_tolerance": self.defect_tolerance, "fixed": self.fixed,
            "groups": [[[a.name, a.field, list(a.values), a.base] for a in g] for g in self.groups],
        }
        blob = json.dumps(canon, sort_keys=True, separators=(",", ":"), default=list)
        return hashlib.sha256(blob.encode()).hexdigest()


# ---------------------------------------------------------------------- parsing
def load_spec(spec: str | os.PathLike | Mapping | SweepSpec | None) -> SweepSpec:
    """Read and validate a sweep specification.

    Parameters
    ----------
    spec : path of a TOML file, a dict with the same structure, a ``SweepSpec``
        (returned as is) or None for the embedded default regime sweep.

    Raises
    ------
    SpecError
        For a file that cannot be read or parsed and for every invalid key,
        with the file and the key in the message.
    """
    if isinstance(spec, SweepSpec):
        return spec
    if spec is None:
        text = resources.files(__package__).joinpath(DEFAULT_SPEC).read_text()
        return _from_text(text, f"<embedded {DEFAULT_SPEC}>", "drumsweep-regime")
    if isinstance(spec, Mapping):
        text = json.dumps(spec, sort_keys=True, default=list)
        return _build(dict(spec), "<dict>", text, "sweep")
    path = os.fspath(spec)
    try:
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
    except OSError as exc:
        raise SpecError(f"{path}: cannot read the sweep specification: {exc.strerror}") from None
    stem = os.path.splitext(os.path.basename(path))[0]
    return _from_text(text, path, stem)


def _from_text(text: str, source: str, default_name: str) -> SweepSpec:
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{source}: invalid TOML: {exc}") from None
    return _build(raw, source, text, default_name)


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
            ok = _number(v) if kind is float else isinstance(v, kind)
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
    axes: dict[str, Axis] = {}
    for name, value in raw["axes"].items():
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
    groups = _groups(raw.get("zip", []), axes, fail)
    n_runs = math.prod(len(g[0].values) for g in groups)
    if n_runs > MAX_SPEC_RUNS:
        raise fail("axes", f"{n_runs} runs are invalid: allowed at most {MAX_SPEC_RUNS} in one "
                           "spec (split it into several)")
    spec = SweepSpec(
        source=source, text=text, name=raw.get("name", default_name),
        description=raw.get("description", ""), scene=scene, scene_options=scene_options,
        revolutions=revolutions, record_every_rev=None if record is None else float(record),
        snapshot_every_rev=snapshot, defect_tolerance=tol, fixed=fixed, groups=groups,
        plot=_plot(raw.get("plot", {}), axes, fail),
    )
    # combinations can be invalid where each value alone is not (e.g. two angles), and a
    # run may need more memory or time than allowed (drumsweep.runner.plan_run)
    kwargs = spec.run_kwargs()
    kwargs.pop("defect_tolerance")
    limit = available_memory()
    for i in range(spec.n_runs):
        try:
            plan_run(spec.params(i), memory_limit=limit, **kwargs)
        except (ValueError, TypeError) as exc:
            head = str(exc).split("=", 1)[0].split()[0]
            key = head if head in _RUN_KEYS else f"params.{head}" if head in spec.fixed else "axes"
            where = ", ".join(f"{k}={v!r}" for k, v in spec.point(i).items())
            raise fail(key, f"run {i} ({where}): {exc}") from None
    return spec


def _kind_name(kind: type) -> str:
    return {float: "number", str: "string", list: "list", dict: "table"}[kind]


def _param_in(message: str, keys: Mapping) -> str:
    """The field a Params error message is about (it starts with ``name=``)."""
    head = message.split("=", 1)[0].strip()
    return head if head in Params.field_names() else next(iter(keys), "?")


def _axis(name: str, value: Any, fixed: dict, fail) -> Axis:
    key = f"axes.{name}"
    offset = isinstance(value, dict) and set(value) & _OFFSET_KEYS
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
        extra = set(value) - _OFFSET_KEYS
        if extra or "base" not in value or "offset" not in value:
            raise fail(key, "an offset axis is {base = X or [X, ...], offset = [...] or "
                            "{start, stop, num}}" + (f"; unknown {sorted(extra)}" if extra else ""))
        b = value["base"]
        if isinstance(b, list):
            if not b or not all(_number(x) for x in b):
                raise fail(f"{key}.base", f"{b!r} is invalid: allowed a number or a non-empty "
                                          "list of numbers")
            b = tuple(float(x) for x in b)
        elif _number(b):
            b = float(b)
        else:
            raise fail(f"{key}.base", f"{b!r} is invalid: allowed a number or a list of numbers")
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
        if not (_number(start) and _number(stop) and math.isfinite(start) and math.isfinite(stop)):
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
        out = tuple(_tidy(float(v)) for v in vals)
    elif isinstance(value, list):
        if not value:
            raise fail(key, "empty: an axis needs at least one value")
        if len(value) > MAX_AXIS_POINTS:
            raise fail(key, f"{len(value)} values are invalid: allowed at most {MAX_AXIS_POINTS}")
        if all(_number(v) for v in value):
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


def _plot(plot: dict, axes: dict[str, Axis], fail) -> dict:
    for key, value in plot.items():
        if key not in _PLOT_KEYS:
            raise fail(f"plot.{key}", f"unknown key; allowed {', '.join(_PLOT_KEYS)}")
        if not isinstance(value, _PLOT_KEYS[key]):
            raise fail(f"plot.{key}", f"{value!r} is invalid: allowed a {_kind_name(_PLOT_KEYS[key])}")
    for key in ("x", "y"):
        if plot and key not in plot:
            raise fail(f"plot.{key}", "missing: a [plot] table names the axes x and y")
    for key in ("x", "y", "facet"):
        if key in plot and plot[key] not in axes:
            raise fail(f"plot.{key}", f"{plot[key]!r} is not an axis; axes are {', '.join(axes)}")
    for name in plot.get("sel", {}):
        if name not in axes:
            raise fail(f"plot.sel.{name}", f"not an axis; axes are {', '.join(axes)}")
    return dict(plot)

