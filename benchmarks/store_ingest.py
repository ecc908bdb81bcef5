"""Store ingest: how many finished runs per second the sweep's parent can commit, and what
merging them into the netCDF file costs per run.

No simulation is timed. 32 real runs of a regime-map setting (`core`, moving interface,
5 rev, n_x = 200, n_theta = 800, a 0.01 rev series, omega 0.5-3 rpm) give records of real
size and content; the synthetic results are those records, cycled, under every run index
of a 2048-run sweep (distinct neighbours, so compression is not flattered by copies).

- *worker: pack* is what a batch task does after its runs (``pack_batch``: stack the
  variables of its runs, deflate them, checksum each row (sha256) and the whole entry (CRC-32));
- *parent: ingest* is what the parent does per finished batch (``Store.add_batch``: write
  the bytes it received to the journal and rename them into place);
- *parent: per-run entry* is the path of one run per task (``Store.add``: the parent
  writes each run's entry itself), the engine's only path before batches;
- *merge* is ``Store.flush`` of the journal into the file, in steps of about 256 runs
  (the periodic merge while a sweep runs); *final* the last flush. Batches are whole HDF5
  chunks of the file (12 runs here), as the engine makes them.

Usage: python -m benchmarks.store_ingest [--runs N] [--batch B] [--no-write]
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import tempfile
import time
import warnings

import numpy as np

from drumsweep import __version__
from drumsweep.orchestrator.engine import run_point
from drumsweep.orchestrator.spec import load_spec
from drumsweep.orchestrator.store import RunRecord, Store, chunk_runs_for, pack_batch

from ._report import publish

DISTINCT = 32  # real runs behind the synthetic results


def spec_of_size(n_runs: int) -> dict:
    return {"name": "ingest", "scene": "core", "revolutions": 5.0, "record_every_rev": 0.01,
            "params": {"model": "moving", "f_c": "track", "fill": 0.5},
            "axes": {"omega_rpm": {"start": 0.5, "stop": 3.0, "num": n_runs}}}


def record_like(template: RunRecord, index: int) -> RunRecord:
    return RunRecord(index, template.status, template.message, dict(template.variables),
                     dict(template.coords), template.coord_names, dict(template.scene_attrs))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=2048)
    ap.add_argument("--batch", type=int, default=None,
                    help="runs per batch (default: one HDF5 chunk of the file)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    spec = load_spec(spec_of_size(args.runs))
    picks = np.linspace(0, args.runs - 1, DISTINCT).astype(int)
    templates = [run_point(int(i), spec.params(int(i)), spec.run_kwargs(), spec.defect_tolerance)
                 for i in picks]
    raw = sum(np.asarray(v[1]).nbytes for v in templates[0].variables.values())
    n = args.runs
    c = chunk_runs_for(spec)
    b = args.batch or c
    batches = [list(range(k, min(n, k + b))) for k in range(0, n, b)]

    rows: dict[str, list[float]] = {k: [] for k in
                                    ("pack", "ingest", "entry", "merge", "final", "blob")}
    for _ in range(args.repeats):
        with tempfile.TemporaryDirectory(dir=os.getcwd()) as d:
            store = Store.open(os.path.join(d, "ingest.nc"), spec)
            blobs = []
            t0 = time.perf_counter()
            for idx in batches:
                blobs.append(pack_batch([record_like(templates[i % DISTINCT], i) for i in idx],
                                        store.sweep_id, spec.hash, store.chunk_runs, n))
            rows["pack"].append((time.perf_counter() - t0) / n)
            rows["blob"].append(sum(map(len, blobs)) / n)
            # as a running sweep does: ingest every batch, merge about every 256 runs
            step = max(1, 256 // b)
            ingest = merge = 0.0
            merged = 0
            for k in range(0, len(batches), step):
                t0 = time.perf_counter()
                for idx, blob in zip(batches[k:k + step], blobs[k:k + step]):
                    store.add_batch(idx, ["ok"] * len(idx), blob, True)
                ingest += time.perf_counter() - t0
                if k + step >= len(batches):
                    break
                t0 = time.perf_counter()
                store.flush()
                merge += time.perf_counter() - t0
                merged += sum(len(x) for x in batches[k:k + step])
            t0 = time.perf_counter()
            store.flush(final=True)
            rows["final"].append((time.perf_counter() - t0) / n)
            rows["ingest"].append(ingest / n)
            rows["merge"].append(merge / max(1, merged))
            size = os.path.getsize(store.path)
            store.release()
        with tempfile.TemporaryDirectory(dir=os.getcwd()) as d:
            store = Store.open(os.path.join(d, "entries.nc"), spec)
            m = min(n, 512)
            t0 = time.perf_counter()
            for i in range(m):
                store.add(record_like(templates[i % DISTINCT], i))
            rows["entry"].append((time.perf_counter() - t0) / m)
            store.release()

    med = {k: statistics.median(v) for k, v in rows.items()}
    text = "\n".join([
        f"`benchmarks/store_ingest.py`, drumsweep {__version__}, Python "
        f"{platform.python_version()}, {os.cpu_count()} cores. Synthetic results of real size: "
        f"{DISTINCT} real runs (`core`, moving interface, 5 rev, n_x = 200, n_theta = 800, "
        f"series every 0.01 rev, omega 0.5-3 rpm: {raw / 1e3:.0f} kB of arrays per run, "
        f"{med['blob'] / 1e3:.1f} kB packed) cycled over {n} run indices, batches of {b}; "
        f"medians of {args.repeats} repeats; this machine was shared with other work.",
        "",
        "| step | where | per run | runs/s |",
        "|---|---|---|---|",
        f"| pack a batch (encode its arrays as HDF5 chunks, row checksums) | worker | {med['pack'] * 1e3:.2f} ms | "
        f"{1 / med['pack']:.0f} |",
        f"| ingest a batch (`Store.add_batch`) | parent | {med['ingest'] * 1e6:.0f} us | "
        f"**{1 / med['ingest']:.0f}** |",
        f"| one entry per run (`Store.add`, the path before batches) | parent | "
        f"{med['entry'] * 1e3:.2f} ms | {1 / med['entry']:.0f} |",
        f"| merge into the file, 256 runs per merge (`Store.flush`: copy, write the "
        f"chunks as they are) | parent | "
        f"{med['merge'] * 1e3:.2f} ms | {1 / med['merge']:.0f} |",
        f"| the last flush (its runs and the file's close), over all runs of the sweep | "
        f"parent | {med['final'] * 1e3:.2f} ms | {1 / med['final']:.0f} |",
        "",
        f"The finished file: {size / 1e6:.1f} MB for {n} runs ({size / n / 1e3:.1f} kB per run). "
        "Ingest is what a finished batch costs the parent while a sweep runs: at 0.26 s per "
        f"5-rev run, {1 / med['ingest']:.0f} runs/s keep {0.26 / med['ingest']:.0f} workers busy "
        "(target: 2000 runs/s, 500 workers). Merging into the netCDF file runs every few seconds "
        "with an interval of at least 20 times its last cost, so it never takes more than 1/21 "
        "of the parent's time; when runs arrive faster than it merges (above about "
        f"{1 / (21 * med['merge']):.0f} runs/s) the journal holds the rest and the last merge "
        f"takes them: the file's assembly adds {med['merge'] * 1e3:.2f} ms per run, at the end "
        "of a sweep that fast. The worker encodes the arrays of each complete chunk of "
        f"{c} runs into the bytes HDF5 stores (fletcher32, shuffle, deflate by zlib-ng), and the "
        "merge writes them with h5py's direct chunk write: the parent compresses nothing, and "
        "the file is born with many runs per chunk, so there is no final rewrite (it was about "
        "10 ms per run). What a merge still costs per run is its share of the copy of the file "
        "it makes for crash safety and the netCDF writes of the per-run scalars, status and "
        "checksums.",
    ])
    publish("store_ingest", text, write=not args.no_write)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
