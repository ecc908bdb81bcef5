"""What the local cluster's TLS costs: the default sweep with and without it, alternating.

``drumsweep sweep`` starts its local cluster with TLS and credentials only the sweep's
process holds (``secure=True``); ``--insecure`` (``secure=False``) starts it with plain
TCP. Each repeat runs the same short sweep both ways into new files, in alternating
order, each on a new local cluster of 2 workers: the time to the first run (cluster
start, credentials, worker start and warm-up) and the whole sweep. The runs' results
are the same bit for bit (checked). The sweep is a few seconds of kernels, so the fixed
costs show; a sweep of minutes pays the same fixed cost.

Usage: python -m benchmarks.tls [--repeats K] [--no-write]
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time

import numpy as np

from drumsweep.orchestrator import load_spec, sweep

from ._report import publish

SPEC = {"name": "tls", "scene": "core", "revolutions": 0.5, "record_every_rev": 0.01,
        "params": {"model": "moving", "f_c": "track"},
        "axes": {"omega_rpm": [0.75, 1.5, 2.25, 3.0], "fill": [0.4, 0.5, 0.6]}}


def one(spec, folder: str, secure: bool, tag: str) -> dict:
    out = os.path.join(folder, f"{tag}.nc")
    t0 = time.perf_counter()
    with sweep(spec, out, workers=2, secure=secure, progress=False) as ds:
        wall = time.perf_counter() - t0
        q = ds["q_mid"].values.copy()
        return {"wall": wall, "warmup": float(ds.attrs["session_warmup_time"]), "q": q,
                "ok": int((ds["status"] == "ok").sum())}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    spec = load_spec(SPEC)
    rows: dict[bool, list[dict]] = {True: [], False: []}
    with tempfile.TemporaryDirectory() as folder:
        for rep in range(args.repeats):
            for secure in ((True, False) if rep % 2 == 0 else (False, True)):
                row = one(spec, folder, secure, f"{rep}-{secure}")
                rows[secure].append(row)
                print(f"repeat {rep} {'TLS' if secure else 'TCP'}: {row['wall']:.2f} s "
                      f"(warm-up {row['warmup']:.2f} s)", flush=True)
    same = all(np.array_equal(a["q"], b["q"], equal_nan=True)
               for a, b in zip(rows[True], rows[False]))
    med = {s: {k: statistics.median(r[k] for r in rows[s]) for k in ("wall", "warmup")}
           for s in rows}
    ratios = [a["wall"] / b["wall"] for a, b in zip(rows[True], rows[False])]
    lines = [
        f"A {spec.n_runs}-run sweep (`core`, moving interface, 0.5 rev) on a new local cluster "
        f"of 2 workers, with TLS (the default) and without (`--insecure`), alternating, "
        f"{args.repeats} pairs; medians. Results bit for bit the same: {same}.",
        "",
        "| cluster | sweep [s] | of which start and warm-up [s] |",
        "|---|---|---|",
        f"| TLS | {med[True]['wall']:.2f} | {med[True]['warmup']:.2f} |",
        f"| TCP | {med[False]['wall']:.2f} | {med[False]['warmup']:.2f} |",
        "",
        f"TLS / TCP per pair: median {statistics.median(ratios):.3f} "
        f"(pairs {', '.join(f'{r:.3f}' for r in ratios)}); "
        f"difference of medians {med[True]['wall'] - med[False]['wall']:+.2f} s per sweep.",
    ]
    publish("tls", "\n".join(lines), write=not args.no_write)


if __name__ == "__main__":
    main()
