"""The Saltelli design of a spec's ``[sobol]`` table (``docs/sensitivity.md``).

A spec with a ``[sobol]`` table (``n`` base samples, a power of 2; optional
``second_order`` and ``seed``) samples each axis between ``{min, max[, scale]}``
instead of listing it: ``n * (D + 2)`` runs for ``D`` axes (``n * (2D + 2)`` with
``second_order``), drawn with SALib's Sobol sampler, as one zip group in which every
axis lists one value per run, so that the rest of the sweep treats it as any other.
``drumsweep.sensitivity.sobol_indices`` analyses the finished file. SALib is an
optional dependency: ``pip install 'drumsweep[sensitivity]'``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np

from ..params import Params
from ..inputs import is_count, is_number
from .axes import MAX_SPEC_RUNS, OFFSET_KEYS, SHAPE_FIELDS, Axis, SpecError, offset_base

#: how to install SALib, which a Sobol design and its indices need
INSTALL_HINT = "pip install 'drumsweep[sensitivity]'"
#: keys of the [sobol] table
SOBOL_KEYS = ("n", "second_order", "seed")
_BOUND_KEYS = {"min", "max", "scale"}


def _float_fields() -> set[str]:
    """Params fields that a Sobol axis may sample: real numbers (f_c as a constant)."""
    return {f.name for f in dataclasses.fields(Params)
            if not f.name.startswith("_") and str(f.type).startswith("float")}


def sobol_group(table: dict, axes: dict, fixed: dict,
                fail: Callable[[str, str], SpecError]) -> tuple[Axis, ...]:
    """The Saltelli design of the ``[sobol]`` ``table`` over the raw ``[axes]`` table as
    one zip group (``fixed``: the ``[params]`` table; ``fail(key, message)`` returns the
    :class:`SpecError` to raise).

    One ``Axis`` per entry of ``axes``, in order: run ``b * (D + 2) + k`` is row ``k``
    of base sample ``b`` (A, then A with column j from B for each axis j, then, with
    second order, B with column j from A, then B), as SALib's analyser reads them.
    """
    for key in table:
        if key not in SOBOL_KEYS:
            raise fail(f"sobol.{key}", f"unknown key; allowed {', '.join(SOBOL_KEYS)}")
    if "n" not in table:
        raise fail("sobol.n", "missing (required): the number of base samples, a power of 2")
    n = table["n"]
    if not is_count(n) or n < 2 or n & (n - 1):
        raise fail("sobol.n", f"{n!r} is invalid: allowed a power of 2 from 2 on (the base "
                              "samples of the Sobol sequence; 8 to 1024 is usual)")
    second = table.get("second_order", False)
    if not isinstance(second, bool):
        raise fail("sobol.second_order", f"{second!r} is invalid: allowed true or false")
    seed = table.get("seed", 0)
    if not is_count(seed) or seed < 0:
        raise fail("sobol.seed", f"{seed!r} is invalid: allowed an integer >= 0")
    if not axes:
        raise fail("axes", "empty: a Sobol design needs at least one axis")
    if second and len(axes) < 2:
        raise fail("sobol.second_order", "true needs at least two axes (pairwise indices)")
    d = len(axes)
    n_runs = n * (2 * d + 2 if second else d + 2)
    if n_runs > MAX_SPEC_RUNS:
        raise fail("sobol.n", f"{n} base samples over {d} axes are {n_runs} runs: allowed at "
                              f"most {MAX_SPEC_RUNS} in one spec")

    base = Params(**fixed)
    allowed = _float_fields() - set(SHAPE_FIELDS)
    parsed = []  # (name, field, low, high, scale, base value)
    for name, value in axes.items():
        parsed.append(_bounds(name, value, fixed, allowed, base, fail))
    names = [p[0] for p in parsed]  # the fields are the table's keys: distinct
    for k, nm in enumerate(names):
        if nm in names[:k]:  # f_c_offset: a field, and the coordinate of an offset f_c
            raise fail(f"axes.{nm}", f"a second axis named {nm!r}")

    try:
        from SALib.sample import sobol as sampler
    except ImportError:
        raise fail("sobol", f"a Sobol design needs SALib: {INSTALL_HINT}") from None
    problem = {"num_vars": d, "names": names, "bounds": [[0.0, 1.0]] * d}
    unit = np.asarray(sampler.sample(problem, n, calc_second_order=second, scramble=True,
                                     seed=seed), dtype=float)
    if unit.shape != (n_runs, d):  # pragma: no cover - a SALib that lays the design out otherwise
        raise fail("sobol", f"SALib returned a design of shape {unit.shape}, expected "
                            f"{(n_runs, d)}")
    out = []
    for j, (name, field, low, high, scale, b) in enumerate(parsed):
        u = unit[:, j]
        if scale == "log":
            x = np.exp(np.log(low) + u * (np.log(high) - np.log(low)))
        else:
            x = low + u * (high - low)
        x = np.clip(x, low, high)  # rounding at the ends
        out.append(Axis(name, field, tuple(float(v) for v in x), b))
    return tuple(out)


def _bounds(name: str, value: Any, fixed: dict, allowed: set[str], base: Params, fail):
    """(coordinate name, field, min, max, scale, offset base) of one axis of a Sobol spec."""
    key = f"axes.{name}"
    ranged = isinstance(value, dict) and {"start", "stop", "num"} & set(value)
    if isinstance(value, list) or ranged:
        raise fail(key, "a Sobol spec samples each axis between bounds: give {min = ..., "
                        "max = ...[, scale = 'log']}, not a list or a range")
    if not isinstance(value, dict):
        raise fail(key, f"{value!r} is invalid: allowed a table {{min, max[, scale]}}")
    if name not in Params.field_names():
        raise fail(key, "not a drumsweep.Params field")
    if name in SHAPE_FIELDS:
        raise fail(key, f"{name} sets the grid of every output variable and cannot be swept; "
                        "fix it in [params]")
    if name in fixed:
        raise fail(key, "also fixed in [params]; give it in one place")
    base_value = None
    coord = name
    if set(value) & OFFSET_KEYS:
        extra = set(value) - OFFSET_KEYS
        if extra or not ({"base", "offset"} <= set(value)) or not isinstance(value["offset"], dict):
            raise fail(key, "an offset axis of a Sobol spec is {base = X or [X, ...], offset = "
                            "{min, max}}" + (f"; unknown {sorted(extra)}" if extra else ""))
        base_value = offset_base(key, value["base"], fail)
        coord, key, value = f"{name}_offset", f"{key}.offset", value["offset"]
    elif name not in allowed:
        raise fail(key, f"{name} is not a real number and cannot be sampled; a Sobol axis is "
                        f"one of {', '.join(sorted(allowed))}")
    extra = set(value) - _BOUND_KEYS
    if extra:
        raise fail(key, f"unknown keys {sorted(extra)}; allowed min, max, scale")
    missing = {"min", "max"} - set(value)
    if missing:
        raise fail(key, f"missing {', '.join(sorted(missing))} (bounds are {{min, max}})")
    low, high = value["min"], value["max"]
    if not (is_number(low) and is_number(high) and low < high):
        raise fail(key, f"min={low!r}, max={high!r} are invalid: allowed finite numbers with "
                        "min < max")
    scale = value.get("scale", "linear")
    if scale not in ("linear", "log"):
        raise fail(f"{key}.scale", f"{scale!r} is invalid: allowed 'linear' or 'log'")
    if scale == "log" and low <= 0:
        raise fail(key, f"min={low!r} is invalid for scale = 'log': allowed > 0")
    for end in (low, high):
        v = Axis(coord, name, (float(end),), base_value).param(0)
        try:
            base.replace(**{name: v})
        except (ValueError, TypeError) as exc:
            raise fail(key, str(exc)) from None
    return coord, name, float(low), float(high), scale, base_value


def sobol_axes(raw: dict, fixed: dict, fail: Callable[[str, str], SpecError]) -> tuple[Axis, ...]:
    """The axes of a spec with a ``[sobol]`` table (``raw``: the whole parsed spec).

    ``zip``, ``points`` and ``[plot]`` are refused (the design is one zip group of its
    own, which scattered runs would break, and has no grid to draw); the rest is
    :func:`sobol_group`.
    """
    if "zip" in raw:
        raise fail("zip", "not allowed with [sobol]: the design zips all of its axes itself")
    if "points" in raw:
        raise fail("points", "not allowed with [sobol]: scattered runs would break the "
                             "layout of the design (a larger design is a larger n)")
    if "plot" in raw:
        raise fail("plot", "not allowed with [sobol]: a Sobol design has no grid to draw a "
                           "regime map on; compute its indices with "
                           "drumsweep.sensitivity.sobol_indices")
    if not isinstance(raw["sobol"], dict):
        raise fail("sobol", f"{raw['sobol']!r} is invalid: allowed a table")
    return sobol_group(raw["sobol"], raw.get("axes", {}), fixed, fail)
