"""Sobol sensitivity indices of a finished ``[sobol]`` sweep (``docs/sensitivity.md``).

The spec's design (``drumsweep.orchestrator.sobol``) lays the runs out as
Saltelli's estimator needs them; :func:`sobol_indices` reads the design back from
the file and returns the first-order and total indices of one output. SALib is an
optional dependency: ``pip install 'drumsweep[sensitivity]'``.
"""

from __future__ import annotations

import importlib.metadata
import json
import tomllib
from typing import Any

import numpy as np
import xarray as xr

from .analysis import METRIC_ATTRS, REGIMES
from .inputs import is_count
from .orchestrator.sobol import INSTALL_HINT

#: what to do with base samples that have a run whose status is not "ok"
FAILED_POLICIES = ("raise", "drop")


def _version(text: str) -> tuple[int, ...]:
    """The leading numbers of a version string: "1.5.2rc1" -> (1, 5, 2)."""
    parts = []
    for p in text.split(".")[:3]:
        digits = p[: len(p) - len(p.lstrip("0123456789"))]
        parts.append(int(digits or 0))
    return tuple(parts)


def _check_salib_numpy() -> None:
    """SALib before 1.5.2 calls ``ndarray.ptp`` in its analyser, which numpy 2 removed
    (SALib 1.5.2 on needs numpy 2; 1.4.7 is the last that installs with numpy 1)."""
    try:
        salib = importlib.metadata.version("SALib")
    except importlib.metadata.PackageNotFoundError:  # pragma: no cover - not installed
        return
    if _version(salib) < (1, 5, 2) and _version(np.__version__) >= (2,):
        raise ImportError(f"SALib {salib} does not work with numpy {np.__version__} (it calls "
                          "ndarray.ptp, removed in numpy 2): pip install 'SALib>=1.5.2'")


def sweep_spec_table(ds: xr.Dataset) -> dict:
    """The spec a sweep file was made from, parsed from its ``sweep_spec`` attribute.

    A spec given as a file is stored as its TOML text, one given as a dict as JSON.
    """
    text = ds.attrs.get("sweep_spec")
    if not isinstance(text, str):
        raise ValueError("the dataset is not a drumsweep sweep (no attribute sweep_spec)")
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError:
        pass
    try:
        raw = json.loads(text)
    except json.JSONDecodeError:
        raise ValueError("the attribute sweep_spec is neither TOML nor JSON") from None
    if not isinstance(raw, dict):
        raise ValueError("the attribute sweep_spec is not a table")
    return raw


def is_sobol(ds: xr.Dataset) -> bool:
    """Whether a sweep dataset holds a Sobol design (its spec has a ``[sobol]`` table)."""
    try:
        return "sobol" in sweep_spec_table(ds)
    except ValueError:
        return False


def _output(ds: xr.Dataset, output: str | xr.DataArray) -> tuple[np.ndarray, str, str]:
    """(values per run, name, long name) of the output to analyse."""
    if isinstance(output, xr.DataArray):
        if output.dims != ("run",) or output.sizes["run"] != ds.sizes["run"]:
            raise ValueError(f"output is invalid: a DataArray must be on the dataset's run "
                             f"dimension alone, got dims {output.dims}")
        name = str(output.name or "output")
        return np.asarray(output.values, dtype=float), name, output.attrs.get("long_name", name)
    if not isinstance(output, str):
        raise ValueError(f"output={output!r} is invalid: allowed a variable name, a regime "
                         f"({', '.join(REGIMES)}) or a DataArray on run")
    if output in REGIMES:
        if "regime" not in ds:
            raise ValueError(f"output={output!r} needs the variable regime, which the dataset "
                             "lacks")
        hit = (ds["regime"].values.astype(str) == output).astype(float)
        long_name = (f"1 if the run's regime is {output!r}, else 0 (its mean is the streak "
                     "probability)")
        return hit, output, long_name
    numeric = [n for n, v in ds.data_vars.items()
               if v.dims == ("run",) and v.dtype.kind in "iufb"]
    if output not in ds or ds[output].dims != ("run",) or ds[output].dtype.kind not in "iufb":
        ours = [n for n in METRIC_ATTRS if n in numeric]
        raise ValueError(f"output={output!r} is invalid: allowed a numeric variable on run "
                         f"({', '.join(ours + [n for n in numeric if n not in ours][:8])}, ...) "
                         f"or a regime ({', '.join(REGIMES)})")
    var = ds[output]
    return np.asarray(var.values, dtype=float), output, var.attrs.get("long_name", output)


def _check_layout(x: np.ndarray, d: int, rows: int) -> None:
    """Raise unless the design points ``x`` (runs x axes) are laid out as Saltelli's."""
    blocks = x.reshape(-1, rows, d)
    a, b = blocks[:, 0, :], blocks[:, -1, :]
    crossed = [(1 + j, a, b, j) for j in range(d)]  # A with column j of B
    if rows == 2 * d + 2:
        crossed += [(1 + d + j, b, a, j) for j in range(d)]  # B with column j of A
    for row, into, source, j in crossed:
        want = into.copy()
        want[:, j] = source[:, j]
        if not np.array_equal(blocks[:, row, :], want):
            raise ValueError("the runs are not in the order of a Saltelli design (A, A with "
                             "one column of B, ..., B per base sample); was the file reordered "
                             "or combined?")


def sobol_indices(ds: xr.Dataset, output: str | xr.DataArray = "streak_penetration", *,
                  failed: str = "raise", conf_level: float = 0.95,
                  num_resamples: int = 1000, seed: int = 0) -> xr.Dataset:
    """First-order and total Sobol indices of one output of a Sobol sweep.

    Parameters
    ----------
    ds : the flat output of a sweep whose spec has a ``[sobol]`` table (all of its
        runs, in the file's order).
    output : a numeric variable on ``run`` (``streak_penetration``, ``streak_count``,
        ``streak_index``, ``max_cfl``, ...), a regime (``"streaks"``, ``"partial"``,
        ``"none"``: the indicator 1 where the run's regime is that one, whose mean is
        the streak probability of ``drumsweep.analysis.streak_probability``), or a
        DataArray on ``run`` (e.g. ``ds.q_mid.isel(rev=-1)``).
    failed : what to do when runs are not "ok" (failed, lost or still pending) or
        their output is NaN: "raise" (the default) refuses; "drop" leaves out every
        base sample that has such a run (the estimator needs all rows of a base
        sample) and analyses the rest, which biases the indices if failures depend
        on the parameters.
    conf_level : confidence level of the bootstrap intervals, in (0, 1).
    num_resamples : bootstrap resamples for the intervals.
    seed : seed of the bootstrap resampling (the intervals are reproducible).

    Returns
    -------
    xarray.Dataset on ``parameter`` (the axis names) with ``S1``, ``S1_conf``, ``ST``,
    ``ST_conf`` (the index and the half-width of its confidence interval), and
    with a second-order design ``S2``, ``S2_conf`` on ``(parameter, parameter_2)``
    (symmetric, NaN on the diagonal); ``lower``, ``upper``, ``scale``: the bounds of
    each axis; attributes ``output``, ``n_base`` (base samples analysed), ``n_dropped``,
    ``n_runs``, ``conf_level``. ``res[["S1", "S1_conf", "ST", "ST_conf"]].to_dataframe()``
    is the table.

    Raises
    ------
    ValueError
        For a file that is not a Sobol sweep or does not hold all of its runs in
        order, an unknown output, runs that are not "ok" with ``failed="raise"``, an
        output that is the same in every run (no variance to share), and bad arguments.
    ImportError
        Without SALib (``pip install 'drumsweep[sensitivity]'``).
    """
    if failed not in FAILED_POLICIES:
        raise ValueError(f"failed={failed!r} is invalid: allowed {' or '.join(FAILED_POLICIES)}")
    if not (isinstance(conf_level, (int, float)) and 0 < conf_level < 1):
        raise ValueError(f"conf_level={conf_level!r} is invalid: allowed 0 < conf_level < 1")
    if not is_count(num_resamples) or num_resamples < 2:
        raise ValueError(f"num_resamples={num_resamples!r} is invalid: allowed an integer >= 2")
    if not is_count(seed) or seed < 0:
        raise ValueError(f"seed={seed!r} is invalid: allowed an integer >= 0")
    raw = sweep_spec_table(ds)
    if "sobol" not in raw:
        raise ValueError("the dataset is not a Sobol sweep (its spec has no [sobol] table); "
                         "use drumsweep.grid for a grid sweep")
    table = raw["sobol"]
    second = bool(table.get("second_order", False))
    n = int(table["n"])
    axes_raw = raw.get("axes", {})
    names = json.loads(ds.attrs["sweep_axes"])[0] if "sweep_axes" in ds.attrs else list(axes_raw)
    d = len(names)
    rows = 2 * d + 2 if second else d + 2
    n_runs = n * rows
    if "run" not in ds.dims or ds.sizes["run"] != n_runs or not np.array_equal(
            ds["run"].values, np.arange(n_runs)):
        have = ds.sizes.get("run", 0)
        raise ValueError(f"the dataset holds {have} runs, not the {n_runs} runs 0..{n_runs - 1} "
                         f"of its design ({n} base samples x {rows}); analyse the whole file")
    missing = [nm for nm in names if nm not in ds.coords and nm not in ds]
    if missing:
        raise ValueError(f"the dataset lacks the axes {', '.join(missing)} of its design")
    x = np.stack([np.asarray(ds[nm].values, dtype=float) for nm in names], axis=1)
    _check_layout(x, d, rows)

    y, out_name, long_name = _output(ds, output)
    status = ds["status"].values.astype(str) if "status" in ds else np.full(n_runs, "ok")
    bad = (status != "ok") | ~np.isfinite(y)
    bad_blocks = bad.reshape(n, rows).any(axis=1)
    if bad.any() and failed == "raise":
        runs = np.flatnonzero(bad)
        kinds = ", ".join(f"{int((status[runs] == s).sum())} {s}" for s in
                          sorted(set(status[runs].tolist())))
        shown = ", ".join(map(str, runs[:8])) + (", ..." if runs.size > 8 else "")
        raise ValueError(f"{runs.size} of {n_runs} runs have no usable {out_name} ({kinds}: "
                         f"runs {shown}); resume the sweep to finish them, or pass "
                         f"failed='drop' to leave out the {int(bad_blocks.sum())} base samples "
                         "they belong to")
    keep = ~bad_blocks
    if not keep.any():
        raise ValueError(f"every base sample of the design has a run with no usable {out_name}")
    y_used = y.reshape(n, rows)[keep].ravel()
    if np.ptp(y_used) == 0:
        raise ValueError(f"output {out_name!r} is {y_used[0]:g} in every run analysed: with no "
                         "variance there is nothing to apportion (choose another output, or "
                         "wider bounds)")

    try:
        from SALib.analyze import sobol as analyzer
    except ImportError:
        raise ImportError(f"sobol_indices needs SALib: {INSTALL_HINT}") from None
    _check_salib_numpy()
    problem = {"num_vars": d, "names": names, "bounds": [[0.0, 1.0]] * d}
    # a Generator rather than the int: SALib takes seed=0 for "unseeded"
    res = analyzer.analyze(problem, y_used, calc_second_order=second,
                           num_resamples=num_resamples, conf_level=float(conf_level),
                           print_to_console=False, seed=np.random.default_rng(seed))

    lows, highs, scales = [], [], []
    for nm in names:
        field = nm[: -len("_offset")] if nm not in axes_raw and nm.endswith("_offset") else nm
        v = axes_raw.get(field, {})
        v = v.get("offset", v) if isinstance(v, dict) and "offset" in v else v
        lows.append(float(v.get("min", np.nan)) if isinstance(v, dict) else np.nan)
        highs.append(float(v.get("max", np.nan)) if isinstance(v, dict) else np.nan)
        scales.append(str(v.get("scale", "linear")) if isinstance(v, dict) else "linear")
    pct = f"{100 * conf_level:g} %"
    data = {
        "S1": ("parameter", np.asarray(res["S1"], float),
               {"units": "1", "long_name": f"first-order Sobol index of {out_name}"}),
        "S1_conf": ("parameter", np.asarray(res["S1_conf"], float),
                    {"units": "1", "long_name": f"half-width of the {pct} bootstrap interval "
                                                "of S1"}),
        "ST": ("parameter", np.asarray(res["ST"], float),
               {"units": "1", "long_name": f"total Sobol index of {out_name}"}),
        "ST_conf": ("parameter", np.asarray(res["ST_conf"], float),
                    {"units": "1", "long_name": f"half-width of the {pct} bootstrap interval "
                                                "of ST"}),
    }
    data["lower"] = ("parameter", lows, {"long_name": "lower bound of the axis"})
    data["upper"] = ("parameter", highs, {"long_name": "upper bound of the axis"})
    data["scale"] = ("parameter", scales, {"long_name": "sampling scale: linear or log"})
    coords: dict[str, Any] = {"parameter": names}
    if second:
        s2, s2c = (np.asarray(res[k], float) for k in ("S2", "S2_conf"))
        s2 = np.where(np.isnan(s2), s2.T, s2)
        s2c = np.where(np.isnan(s2c), s2c.T, s2c)
        np.fill_diagonal(s2, np.nan)
        np.fill_diagonal(s2c, np.nan)
        dims = ("parameter", "parameter_2")
        data["S2"] = (dims, s2, {"units": "1", "long_name": f"second-order Sobol index of "
                                                            f"{out_name}"})
        data["S2_conf"] = (dims, s2c, {"units": "1", "long_name": f"half-width of the {pct} "
                                                                  "bootstrap interval of S2"})
        coords["parameter_2"] = names
    attrs = {"output": out_name, "output_long_name": long_name, "n_base": int(keep.sum()),
             "n_dropped": int(bad_blocks.sum()), "n_runs": int(keep.sum()) * rows,
             "second_order": int(second), "conf_level": float(conf_level),
             "num_resamples": int(num_resamples), "design_seed": int(table.get("seed", 0)),
             "sweep_spec_hash": ds.attrs.get("sweep_spec_hash", "")}
    return xr.Dataset(data, coords=coords, attrs=attrs)
