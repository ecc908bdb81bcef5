"""What a dask worker does for a sweep: run a batch of points, check and measure each run.

A batch task returns a :class:`BatchResult`, the runs' values as one array per
stored variable (``schema.stack``); it writes no file. A run that raises or
fails a check is that run's failure, recorded with its message: a batch never
fails for its runs.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..analysis import bed_metrics
from ..output import RUN_SCALARS, RunOutput
from ..params import Params
from ..runner import run_output
from ..state import SharedStart
from .errors import one_line
from .schema import stack


def classify(out: RunOutput, defect_tolerance: float) -> tuple[str, str]:
    """Status and message of a finished run: ``"nonfinite"`` for a NaN or inf anywhere but
    the NaN of "no bed" in bed images, ``"defect"`` when the volume positivity clipping
    created (at the end) exceeds ``defect_tolerance`` times the bead volume, else ``"ok"``.
    """
    bad = []
    for name, (dims, values, _) in out.data.items():
        values = np.asarray(values)
        if values.dtype.kind != "f":
            continue
        broken = np.isinf(values).any() if "r" in dims else not np.isfinite(values).all()
        if broken:
            bad.append(name)
    if bad:
        return "nonfinite", f"non-finite values in {', '.join(bad)}"
    defect, small = out.data.get("volume_defect"), out.data.get("small_defect")
    if defect is not None and small is not None and len(defect[1]):
        worst = max(abs(float(defect[1][-1])), abs(float(small[1][-1])))
        volume = float(out.attrs["initial_volume"])
        if worst > defect_tolerance * volume:
            return "defect", (f"positivity defect {worst:.3g} R^2 is {worst / volume:.3g} of "
                              f"the bead volume, above defect_tolerance = {defect_tolerance:g}")
    return "ok", ""


def run_values(out: RunOutput, defect_tolerance: float) -> dict[str, Any]:
    """The stored values of one run's output: its arrays, scalars, streak metrics, status
    and message."""
    values: dict[str, Any] = {n: v for n, (_, v, _) in out.data.items()}
    values["x"] = out.coords["x"][1]
    values.update({k: out.attrs[k] for k in RUN_SCALARS if k in out.attrs})
    status, message = classify(out, defect_tolerance)
    if "bed" in out.data and out.attrs.get("species", 1):
        try:
            values.update(bed_metrics(np.asarray(out.data["bed"][1]),
                                      np.asarray(out.coords["r"][1]),
                                      np.asarray(out.coords["theta"][1]),
                                      out.attrs.get("core_radius")))
        except Exception as exc:  # a metric failure is this run's failure, not the sweep's
            status, message = "error", f"streak metrics failed: {type(exc).__name__}: {exc}"
    values["status"], values["message"] = status, message
    return values


#: a worker's last relaxed initial state: the members of an ensemble point share it
SHARED_START = SharedStart()


def run_point(params: Params, run_kwargs: dict[str, Any]) -> dict[str, Any]:
    """One run of a sweep (``drumsweep.run`` unchanged, with the spec's ``run_kwargs``) as its
    stored values; never raises for a failing run. Warnings the run raises go to its
    ``message``."""
    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            out = run_output(params, progress=False, file_attrs=False, initial=SHARED_START,
                             **run_kwargs)
        except Exception as exc:  # recorded with its message; the sweep goes on
            values = {"status": "error", "message": one_line(f"{type(exc).__name__}: {exc}")}
        else:
            values = run_values(out, run_kwargs["defect_tolerance"])
    notes = list(dict.fromkeys(one_line(f"{w.category.__name__}: {w.message}") for w in caught))
    values["message"] = "; ".join(([values["message"]] if values["message"] else []) + notes)
    values["task_time"] = time.perf_counter() - t0
    return values


@dataclass
class BatchResult:
    """What a batch task sends back: its runs, their values (``schema.stack``), its time."""

    runs: list[int]
    values: dict[str, np.ndarray]
    seconds: float

    @property
    def statuses(self) -> list[str]:
        return [str(s) for s in self.values["status"]]


def run_batch(runs: list[int], params: list[Params], run_kwargs: dict[str, Any],
              variables: list[str], sizes: dict[str, int]) -> BatchResult:
    """Several runs of a sweep in one dask task, on a worker; never raises for a failing run.
    ``variables`` and ``sizes`` are those of the sweep's ``schema.Layout``."""
    t0 = time.perf_counter()
    rows = [run_point(p, run_kwargs) for p in params]
    return BatchResult(list(runs), stack(variables, sizes, rows), time.perf_counter() - t0)
