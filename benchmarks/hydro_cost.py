"""Cost of the hydrostatic layer against the paper's per map run, interleaved.

Run from the repository root:  python -m benchmarks.hydro_cost [--points N] [--repeats K]

On the first N points (default 40, the whole sample) of the fixed-seed sample of the regime-map box
that benchmarks/label_accuracy.py uses (moving interface, ``core``, 5 rev, f_c =
"track"), each point runs with the paper layer and the hydrostatic layer one after
the other, K times (ABAB...), on the grids of the presets ``default`` and ``map``.
Per point and grid the ratio of the medians of set-up plus time loop
(``init_time + wall_time``) and of the time loop alone, and the ratio of the step
counts; the table gives the median ratio over the points. The third grid is the map's
with ``pressure_split="step"`` (the paper layer ignores it). Interleaving puts both
layer models under the same load of this shared machine, so the ratio is steadier
than either time.
"""

from __future__ import annotations

import argparse
import statistics
import time
import warnings

from drumsweep import Params, run
from drumsweep.presets import PRESETS

from benchmarks._report import publish
from benchmarks.convergence import HYDRO_TAU
from benchmarks.label_accuracy import SEEDS, draw


def timed(point: dict, grid: dict, layer_model: str) -> tuple[float, float, int]:
    extra = {"pressure_tau_rev": HYDRO_TAU} if layer_model == "hydrostatic" else {}
    p = Params(model="moving", f_c="track", layer_model=layer_model, **extra, **point, **grid)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = run(p, "core", 5.0, snapshot_every_rev=None, progress=False)
    return (float(ds.attrs["init_time"] + ds.attrs["wall_time"]), float(ds.attrs["wall_time"]),
            int(ds.attrs["n_steps"]))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=40)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--no-write", action="store_true", help="print only")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    points = draw(40, SEEDS["choose"])[:args.points]
    rows = []
    grids = {"default": PRESETS["default"], "map": PRESETS["map"],
             "map, pressure per step": {**PRESETS["map"], "pressure_split": "step"}}
    for name, grid in grids.items():
        timed(points[0], grid, "paper")  # kernels loaded
        timed(points[0], grid, "hydrostatic")
        whole, loop, paper_s, steps = [], [], [], []
        for pt in points:
            t = {"paper": [], "hydrostatic": []}
            for _ in range(args.repeats):
                for model in ("paper", "hydrostatic"):
                    t[model].append(timed(pt, grid, model))
            med = {m: (statistics.median(x[0] for x in v), statistics.median(x[1] for x in v))
                   for m, v in t.items()}
            whole.append(med["hydrostatic"][0] / med["paper"][0])
            loop.append(med["hydrostatic"][1] / med["paper"][1])
            paper_s.append(med["paper"][0])
            steps.append(t["hydrostatic"][0][2] / t["paper"][0][2])
            print(f"  {name} point {len(whole) - 1}: per run {whole[-1]:.2f}x, loop "
                  f"{loop[-1]:.2f}x, steps {steps[-1]:.3f}x", flush=True)
        rows.append((name, grid, statistics.median(paper_s), statistics.median(whole),
                     min(whole), max(whole), statistics.median(loop),
                     statistics.median(steps), min(steps), max(steps)))
        print(rows[-1], flush=True)
    lines = [("| grid (preset) | paper layer, per run | hydrostatic / paper, per run "
              "(median; range over the points) | time loop alone | steps |"),
             "|---|---|---|---|---|"]
    for name, grid, ps, w, lo, hi, lp, st, st_lo, st_hi in rows:
        lines.append(f"| {name}: {grid['scheme']}, n_x {grid['n_x']}"
                     f"{', n_theta ' + str(grid['n_theta']) if 'n_theta' in grid else ''}"
                     f"{', pressure_split ' + grid['pressure_split'] if 'pressure_split' in grid else ''} "
                     f"| {ps:.3f} s | **{w:.2f}x** ({lo:.2f}-{hi:.2f}) | {lp:.2f}x "
                     f"| {st:.3f}x ({st_lo:.3f}-{st_hi:.3f}) |")
    text = "\n".join(lines) + (
        f"\n\n{args.points} points of the fixed-seed sample of the regime-map box "
        "(benchmarks/label_accuracy.py), moving interface, `core`, 5 rev, f_c = \"track\"; "
        f"hydrostatic: pressure_tau_rev = {HYDRO_TAU}; each point {args.repeats} times per layer "
        "model, interleaved; per point the ratio of the medians of init_time + wall_time "
        "(per run) and of wall_time (time loop), and of the step counts; the median and "
        "range of the ratios over the "
        f"points. Target of issue 10: at most 1.5x per run at equal grid. Total "
        f"{time.perf_counter() - t0:.0f} s.")
    publish("hydro_cost", text, write=not args.no_write)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
