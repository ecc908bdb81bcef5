"""What the local cluster's TLS costs: the default sweep with and without it, alternating.

``drumsweep sweep`` starts its local cluster with TLS and credentials only the sweep's
process holds (``secure=True``); ``--insecure`` (``secure=False``) starts it with plain
TCP. Each repeat runs the same short sweep both ways into new files, in alternating
order, each on a new local cluster of 2 workers: the default sweep (48 runs of 5 rev,
about half a minute) and a 12-run sweep of 0.5 rev, where the fixed costs (credentials,
TLS handshakes, cluster start) show. The runs' results are the same bit for bit
(checked).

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

SHORT = {"name": "tls", "scene": "core", "revolutions": 0.5, "record_every_rev": 0.01,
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


def compare(spec, repeats: int, folder: str) -> dict:
    rows: dict[bool, list[dict]] = {True: [], False: []}
    for rep in range(repeats):
        for secure in ((True, False) if rep % 2 == 0 else (False, True)):
            row = one(spec, folder, secure, f"{spec.name}-{rep}-{secure}")
            rows[secure].append(row)
            print(f"{spec.name} repeat {rep} {'TLS' if secure else 'TCP'}: {row['wall']:.2f} s",
                  flush=True)
    same = all(np.array_equal(a["q"], b["q"], equal_nan=True)
               for a, b in zip(rows[True], rows[False]))
    med = {s: statistics.median(r["wall"] for r in rows[s]) for s in rows}
    ratios = [a["wall"] / b["wall"] for a, b in zip(rows[True], rows[False])]
    return {"runs": spec.n_runs, "same": same, "med": med, "ratios": ratios}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        specs = [load_spec(None), load_spec(SHORT)]
        results = [(f"{s.name} ({s.n_runs} runs of {s.revolutions:g} rev)",
                    compare(s, args.repeats, folder)) for s in specs]
    lines = [f"Each sweep on a new local cluster of 2 workers, with TLS (the default) and "
             f"without (`--insecure`), alternating, {args.repeats} pairs; medians of the "
             "whole `drumsweep.sweep` call (cluster start to closed file).", "",
             "| sweep | TLS [s] | TCP [s] | TLS / TCP per pair (median; pairs) | results equal |",
             "|---|---|---|---|---|"]
    for what, r in results:
        lines.append(f"| {what} | {r['med'][True]:.2f} | {r['med'][False]:.2f} | "
                     f"{statistics.median(r['ratios']):.3f} "
                     f"({', '.join(f'{x:.2f}' for x in r['ratios'])}) | {r['same']} |")
    publish("tls", "\n".join(lines), write=not args.no_write)


if __name__ == "__main__":
    main()
