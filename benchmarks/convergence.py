"""Grid convergence of the paper's layer equations and the hydrostatic layer, side by side.

Run from the repository root:  python -m benchmarks.convergence [--quick]

Both layer models (``layer_model="paper"`` and ``"hydrostatic"``), MUSCL at
Courant number 0.5, refining n_x, n_r = n_x / 2 and n_theta = max(800, 4 n_x)
together (n_x = 100, 200, 400, 800, 1600; --quick: 50, 100, 200; --levels to choose):

- the raw q(0) series (every 1/800 rev, no running mean) of the Fig. 10
  streak pass (static interface, ``core_streak``, 0.6 rev): relative L2
  difference of each level from the next coarser one;
- the Fig. 13 bed (moving interface, ``core``, f_c = "track", 5 rev): L1
  difference per bed area from the next coarser level (the finer bed averaged
  onto the coarser grid), and the streak count and regime at every level.

Successive differences that fall with refinement mean the series converges;
the observed order is the least-squares slope of log(difference) against
log(n_x). Prints a table and writes the section between the markers in
docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np

from drumsweep import Params, run
from drumsweep.analysis import dataset_metrics

from benchmarks._report import publish
from benchmarks.work_precision import bed_l1, order

PASS_REV = 0.6
PATTERN_REV = 5.0
# the hydrostatic layer's reference time constant [rev] (docs/model.md, "The hydrostatic layer")
HYDRO_TAU = 0.5


def rel_l2(a: np.ndarray, b: np.ndarray) -> float:
    """Relative L2 difference of two series on the same time grid."""
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def level(n_x: int, layer_model: str, **kw) -> Params:
    if layer_model == "hydrostatic":
        kw.setdefault("pressure_tau_rev", HYDRO_TAU)
    return Params(n_x=n_x, n_r=n_x // 2, n_theta=max(800, 4 * n_x), scheme="muscl", cfl=0.5,
                  layer_model=layer_model, **kw)


def runs(n_x: int, layer_model: str) -> dict:
    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        p = level(n_x, layer_model, model="static")
        series = run(p, "core_streak", PASS_REV, record_every_rev=1 / 800,
                     snapshot_every_rev=None, progress=False)
        bed = run(level(n_x, layer_model, model="moving"), "core", PATTERN_REV,
                  snapshot_every_rev=None, progress=False)
    m = dataset_metrics(bed)
    return {"q": series.q_mid.values, "bed": bed.bed.values.astype(float), "r": bed.r.values,
            "count": int(m["streak_count"]), "regime": str(m["regime"].values),
            "defect": float(bed.volume_defect.values[-1] / bed.attrs["initial_volume"]),
            "warned": len(caught), "seconds": time.perf_counter() - t0}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="n_x 50, 100, 200")
    ap.add_argument("--levels", type=int, nargs="+", metavar="N_X",
                    help="the n_x of the levels (default 100 200 400 800 1600)")
    ap.add_argument("--no-write", action="store_true", help="print only")
    args = ap.parse_args(argv)
    levels = args.levels or ([50, 100, 200] if args.quick else [100, 200, 400, 800, 1600])
    rows = ["| layer model | n_x | n_r | n_theta | q(0) raw vs coarser | bed L1 vs coarser | "
            "streaks | regime | defect | time |", "|---|---|---|---|---|---|---|---|---|---|"]
    summary = []
    for model in ("paper", "hydrostatic"):
        prev = None
        dq, db, last = [], [], []
        for n_x in levels:
            res = runs(n_x, model)
            p = level(n_x, model)
            q_diff = bed_diff = None
            if prev is not None:
                q_diff = rel_l2(res["q"], prev["q"])
                bed_diff = bed_l1(prev["bed"], res["bed"], prev["r"])
                dq.append(q_diff)
                db.append(bed_diff)
            rows.append(
                f"| {model} | {n_x} | {p.n_r} | {p.n_theta} | "
                f"{'' if q_diff is None else f'{100 * q_diff:.2f} %'} | "
                f"{'' if bed_diff is None else f'{bed_diff:.4f}'} | {res['count']} | "
                f"{res['regime']} | {res['defect']:.1e} | {res['seconds']:.1f} s |")
            print(rows[-1], flush=True)
            last = (last + [f"{res['count']} streaks ({res['regime']})"])[-2:]
            prev = res
        ns = levels[1:]
        summary.append(
            f"- {model}: q(0) differences {', '.join(f'{100 * d:.2f} %' for d in dq)} "
            f"(observed order {order(ns, dq):.2f}); bed L1 "
            f"{', '.join(f'{d:.4f}' for d in db)} (order {order(ns, db):.2f}); the two finest "
            f"levels give {' and '.join(last)}.")
    text = "\n".join(rows) + "\n\n" + "\n".join(summary) + (
        f"\n\nMUSCL, cfl 0.5, hydrostatic layer with pressure_tau_rev = {HYDRO_TAU}; "
        "defect = volume created by positivity clipping over the bead "
        "volume (5-rev bed run); time = both runs of the level. Differences are between "
        "successive levels (no fine reference: a converged one does not exist for the "
        "paper's equations).")
    publish("convergence", text, write=not args.no_write)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
