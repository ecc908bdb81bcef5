"""Store ingest: what a finished batch costs the sweep's parent and what the consolidation of
the output costs per run, on the libraries' path (netCDF parts, netCDF4 consolidation).

No simulation is timed. 32 real runs of the regime map's setting (``sweeps/regime_map.toml``:
its scene, grid, scheme and recording; omega 0.5-3 rpm)
give run values of real size and content, cycled under every run index of a sweep of
``--runs`` runs (distinct neighbours, so compression is not flattered by copies).

- *worker: stack* is what a batch task does after its runs (``storage.stack``: one array
  per variable, the runs first);
- *parent: part* is what the parent does per finished batch (``SweepStore.add``: write
  the batch as a netCDF part under a temporary name and rename it into place);
- *parent: consolidate* is ``SweepStore.consolidate`` at the end of a session: the output
  written from the parts, per run of the sweep.

Usage: python -m benchmarks.store_ingest [--runs N] [--batch B] [--no-write]
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import tempfile
import time
import tomllib
import warnings

import numpy as np

from drumsweep import __version__
from drumsweep.orchestrator.schema import stack
from drumsweep.orchestrator.spec import load_spec
from drumsweep.orchestrator.storage import SweepStore
from drumsweep.orchestrator.worker import run_point

from ._report import publish

DISTINCT = 32  # real runs behind the synthetic results
MAP = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "sweeps",
                   "regime_map.toml")


def spec_of_size(n_runs: int) -> dict:
    """The regime map's runs (its scene, grid, scheme and recording) over one axis."""
    with open(MAP, "rb") as f:
        spec = tomllib.load(f)
    return {"name": "ingest", "scene": spec["scene"], "revolutions": spec["revolutions"],
            "record_every_rev": spec["record_every_rev"], "params": spec["params"],
            "axes": {"omega_rpm": {"start": 0.5, "stop": 3.0, "num": n_runs}}}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=1944, help="runs of the sweep (1944: the map)")
    ap.add_argument("--batch", type=int, default=20,
                    help="runs per batch (20: about 5 s of 0.25-s runs, as the map's batches)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    spec = load_spec(spec_of_size(args.runs))
    picks = np.linspace(0, args.runs - 1, DISTINCT).astype(int)
    templates = [run_point(spec.params(int(i)), spec.run_kwargs()) for i in picks]
    n, b = args.runs, args.batch
    batches = [list(range(k, min(n, k + b))) for k in range(0, n, b)]

    rows: dict[str, list[float]] = {k: [] for k in ("stack", "part", "consolidate")}
    for _ in range(args.repeats):
        with tempfile.TemporaryDirectory(dir=os.getcwd()) as d:
            store = SweepStore.open(os.path.join(d, "ingest.nc"), spec)
            names, sizes = store.layout.variables, store.layout.sizes
            t0 = time.perf_counter()
            stacked = [stack(names, sizes, [dict(templates[i % DISTINCT]) for i in idx])
                       for idx in batches]
            rows["stack"].append((time.perf_counter() - t0) / n)
            t0 = time.perf_counter()
            for idx, values in zip(batches, stacked):
                store.add(idx, values)
            rows["part"].append((time.perf_counter() - t0) / n)
            parts = sum(os.path.getsize(s.path) for s in store.sources)
            t0 = time.perf_counter()
            store.consolidate()
            rows["consolidate"].append((time.perf_counter() - t0) / n)
            size = os.path.getsize(store.path)
            store.release()

    p0 = spec.params(0)
    med = {k: statistics.median(v) for k, v in rows.items()}
    total = sum(med.values())
    text = "\n".join([
        f"`benchmarks/store_ingest.py`, drumsweep {__version__}, Python "
        f"{platform.python_version()}, {os.cpu_count()} cores. Synthetic results of real size: "
        f"{DISTINCT} real runs of the regime map's setting ({p0.scheme}, n_x = {p0.n_x}, "
        f"n_theta = {p0.n_theta}, {spec.revolutions:g} rev, series every "
        f"{spec.record_every_rev:g} rev, omega 0.5-3 rpm) cycled over {n} run "
        f"indices, batches of {b}; medians of {args.repeats} repeats; this machine was shared "
        "with other work.",
        "",
        "| step | where | per run | runs/s |",
        "|---|---|---|---|",
        f"| stack a batch's values (`storage.stack`) | worker | {med['stack'] * 1e3:.2f} ms | "
        f"{1 / med['stack']:.0f} |",
        f"| write the batch as a netCDF part and rename it (`SweepStore.add`) | parent | "
        f"{med['part'] * 1e3:.2f} ms | {1 / med['part']:.0f} |",
        f"| consolidate the parts into the output (`SweepStore.consolidate`), at the end | "
        f"parent | {med['consolidate'] * 1e3:.2f} ms | {1 / med['consolidate']:.0f} |",
        f"| all of it | | **{total * 1e3:.2f} ms** | |",
        "",
        f"The parts: {parts / n / 1e3:.1f} kB per run (uncompressed); the finished file: "
        f"{size / 1e6:.1f} MB for {n} runs ({size / n / 1e3:.1f} kB per run, level 4). A part "
        "costs the parent one netCDF file per batch while the workers run; the consolidation "
        f"runs once, after the last batch: for the {n}-run map it adds "
        f"{med['consolidate'] * n:.1f} s to the sweep's wall time.",
    ])
    publish("store_ingest", text, write=not args.no_write)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
