"""The map's streak probability on its setting against the same ensemble on a converged grid.

Run from the repository root:  python -m benchmarks.ensemble_grid [--workers 2] [--converging]

A single run's label flips within 0.001 of ``f_c_offset`` (section knife_edge), so the
label agreement of section label_accuracy asks a single run for something the model does
not fix. What ``sweeps/regime_map.toml`` reports is the streak probability over its 22
members (its offsets, each with both layer models). This benchmark runs those 22 members
at a few points on the map's setting (preset ``map``), on three other settings of section
label_accuracy (``SCORED``) and on its reference (MUSCL 400), and compares each setting's
probability with the reference's. A member counts as the sweep counts it:
left out where its positivity clipping created more than the sweep's
``defect_tolerance`` of the bead volume. ``--converging`` asks the same of the rule whose
solutions converge (smooth 0.02, exact ends, hydrostatic layer; docs/model.md): its
members are the offsets alone, on the map's setting, the reference and MUSCL 800
(section ``ensemble_grid_converging``).

Points (nothing was chosen on them): the Fig. 13 point, and points drawn with seed
``SEED`` from the part of the box where the screen finds streaks possible and with
``SEED + 1`` from the whole box. Runs are cached in a JSON file (``--cache``). Prints a
table and writes the section between the markers in docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from benchmarks._report import publish
from benchmarks.ensemble import STREAK_PART, shipped_offsets
from benchmarks.label_accuracy import (
    BOX,
    FINE_GRID,
    LAYER_MODELS,
    REFERENCE,
    SETTINGS,
    SWEEP_DEFAULT,
    Cache,
    draw,
    key,
    run_all,
)
from drumsweep.orchestrator.spec import load_spec

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
#: draws the points (SEED: where streaks are possible, SEED + 1: the whole box); chose nothing
SEED = 20270601
N_STREAK, N_BOX = 6, 3
FIG13 = {"omega_rpm": 0.75, "fill": 0.5, "size_ratio": 1 / 3, "delta_m": 0.01}
TOLERANCE = 0.05
#: the rule whose solutions converge under refinement (docs/model.md), for ``--converging``
CONVERGING = {"interface_rule": "smooth", "f_c_width": 0.02, "bed_boundary": "exact"}
#: the settings scored against the reference (section label_accuracy's names)
SCORED = (SWEEP_DEFAULT, "MUSCL4 200", "MUSCL 200", "upwind 280")
#: the reference is checked against MUSCL 800 at this many of the points (the first ones)
N_FINE = 4


def shipped():
    """The map's offsets and its defect tolerance."""
    spec = load_spec(os.path.join(ROOT, "sweeps", "regime_map.toml"))
    return (list(shipped_offsets()["regime_map.toml"]),
            float(spec.run_kwargs()["defect_tolerance"]))


def points() -> dict[str, dict]:
    out = {"Fig. 13": dict(FIG13)}
    for k, (n, box) in enumerate(((N_STREAK, {**BOX, **STREAK_PART}), (N_BOX, BOX))):
        for pt in draw(n, SEED + k, box):
            out[(f"{'streak part' if k == 0 else 'box'} ({pt['omega_rpm']:.3g} rpm, fill "
                 f"{pt['fill']:.3g}, r {pt['size_ratio']:.3g}, delta_m {pt['delta_m']:.3g})")] = pt
    return out


def probability(results: list[dict], tolerance: float) -> tuple[float, int, int]:
    """Share of the counted members with streaks, the members counted, those left out."""
    counted = [r for r in results if r["regime"] != "failed"
               and not (r.get("defect", 0.0) > tolerance)]
    n = len(counted)
    share = sum(r["regime"] == "streaks" for r in counted) / n if n else float("nan")
    return share, n, len(results) - n


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2, help="processes that run (default 2)")
    ap.add_argument("--cache", default="/tmp/drumsweep-ensemble-grid.json",
                    help="JSON file of cached runs ('' for none)")
    ap.add_argument("--no-write", action="store_true", help="print only")
    ap.add_argument("--converging", action="store_true",
                    help="the converging rule (smooth 0.02, exact ends) with the hydrostatic "
                         "layer, members over the offsets only (section "
                         "ensemble_grid_converging)")
    args = ap.parse_args(argv)
    offsets, tolerance = shipped()
    pts = points()
    names = [*SCORED, REFERENCE]
    layers = LAYER_MODELS
    if args.converging:
        pts = {k: {**v, **CONVERGING} for k, v in pts.items()}
        names, layers = [SWEEP_DEFAULT, REFERENCE], ("hydrostatic",)
    cache = Cache(args.cache or None)
    t0 = time.perf_counter()
    tasks = [({**pt, "f_c_offset": o}, SETTINGS[s], m) for s in names
             for pt in pts.values() for o in offsets for m in layers]
    fine_pts = dict(list(pts.items())[:N_FINE])
    tasks += [({**pt, "f_c_offset": o}, FINE_GRID, m) for pt in fine_pts.values()
              for o in offsets for m in layers]
    run_all(cache, tasks, args.workers)
    got = {(pn, s): [cache.data[key({**pt, "f_c_offset": o}, SETTINGS[s], m)]
                     for o in offsets for m in layers]
           for pn, pt in pts.items() for s in names}
    prob = {c: probability(res, tolerance) for c, res in got.items()}
    scored = [s for s in names if s != REFERENCE]
    rows = ["| point | P, reference (members) | " +
            " | ".join(f"P, {s}{' (map)' if s == SWEEP_DEFAULT else ''}" for s in scored) +
            " |", "|---|---|" + "---|" * len(scored)]
    for pn in pts:
        pr, nr, _ = prob[(pn, REFERENCE)]
        cells = []
        for s in scored:
            pk, nk, _ = prob[(pn, s)]
            cells.append(f"{pk:.2f} ({pk - pr:+.2f})" + (f", {nk} members" if nk < len(
                got[(pn, s)]) else ""))
        rows.append(f"| {pn} | {pr:.2f}" + (f" ({nr})" if nr < len(got[(pn, REFERENCE)]) else "")
                    + " | " + " | ".join(cells) + " |")
    summary = ["| setting | CPU per run [s], median | P - P_reference: largest abs | median abs | "
               "mean | members with the reference's label |", "|---|---|---|---|---|---|"]
    worst = {}
    for s in scored:
        d = [prob[(pn, s)][0] - prob[(pn, REFERENCE)][0] for pn in pts]
        worst[s] = max(abs(x) for x in d)
        same = sum(a["regime"] == b["regime"] for pn in pts
                   for a, b in zip(got[(pn, s)], got[(pn, REFERENCE)]))
        total = sum(len(got[(pn, s)]) for pn in pts)
        secs = np.median([r["cpu"] for pn in pts for r in got[(pn, s)]])
        summary.append(f"| {s}{' (the map)' if s == SWEEP_DEFAULT else ''} | {secs:.2f} | "
                       f"{worst[s]:.2f} | {np.median(np.abs(d)):.2f} | {np.mean(d):+.2f} | "
                       f"{same}/{total} ({100 * same / total:.1f} %) |")
    fine = []
    for pn, pt in fine_pts.items():
        pf, nf, _ = probability([cache.data[key({**pt, "f_c_offset": o}, FINE_GRID, m)]
                                 for o in offsets for m in layers], tolerance)
        fine.append(f"{pn}: {pf:.2f} ({pf - prob[(pn, REFERENCE)][0]:+.2f})")
    ref_secs = np.median([r["cpu"] for pn in pts for r in got[(pn, REFERENCE)]])
    ok = [s for s in scored if worst[s] <= TOLERANCE + 1e-12]
    text = "\n".join(summary) + "\n\n" + "\n".join(rows) + (
        f"\n\nThe map's setting ({SWEEP_DEFAULT}) is within {TOLERANCE:g} of the reference's "
        f"streak probability at {'all' if worst[SWEEP_DEFAULT] <= TOLERANCE + 1e-12 else 'not all'}"
        f" of these points (largest difference {worst[SWEEP_DEFAULT]:.2f}). Settings within "
        f"{TOLERANCE:g} at every point: {', '.join(ok) if ok else 'none'}. The reference "
        f"checked on the finer grid (MUSCL 800, n_r 400, n_theta 3200) at the first {N_FINE} "
        f"points, P and its difference from the reference's: {'; '.join(fine)}.\n\n"
        f"Members: sweeps/regime_map.toml's f_c_offset = {offsets}, " +
        ("with the hydrostatic layer (pressure_tau_rev 0.5) and the converging rule ("
         + ", ".join(f"{k} {v}" for k, v in CONVERGING.items()) + ")" if args.converging else
         "each with both layer models (hydrostatic with pressure_tau_rev 0.5)") +
        f"; moving interface, `core`, 5 rev, f_c = \"track\". Reference: {REFERENCE} "
        f"({', '.join(f'{k} {v}' for k, v in SETTINGS[REFERENCE].items())}; median "
        f"{ref_secs:.2f} CPU s per run); the settings are those of section label_accuracy. "
        f"A member whose clipping created more than {tolerance:g} of the bead volume is left "
        f"out, as the sweep leaves it out. Points: Fig. 13 (0.75 rpm, fill 0.5, size ratio "
        f"1/3, delta_m 0.01 R), {N_STREAK} drawn with seed {SEED} from the part where the "
        f"screen finds streaks possible (" + ", ".join(f"{k} {lo:.3g}-{hi:.3g}"
                                          for k, (lo, hi) in STREAK_PART.items()) +
        f") and {N_BOX} with seed {SEED + 1} from the map's box; nothing was chosen on them. "
        f"CPU per run: the thread's CPU time over set-up and time loop, {args.workers} "
        f"process(es) side by side; total {time.perf_counter() - t0:.0f} s (cached runs not "
        "rerun).")
    if args.converging:
        publish("ensemble_grid_converging", text, write=not args.no_write,
                command="python -m benchmarks.ensemble_grid --converging")
    else:
        publish("ensemble_grid", text, write=not args.no_write)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
