"""Work-precision study of the layer schemes (issue 5).

Run from the repository root:  python -m benchmarks.work_precision [--quick] [--repeats 3]

For every scheme x resolution x time-step policy it measures the wall time of
the compiled time loop (median of repeats, after compilation, initial
relaxation excluded) and three errors, each against an independent reference:

1. steady: relative L2 error of delta(x) over |x| <= 0.9 L of the steady pure
   layer against the scipy ODE of MODEL_NOTES section 5 (tests/reference.py);
2. transient: relative L2 difference of the q_mid and uA_mid series of the
   Fig. 10 ``core_streak`` pass (3 rev) from a fine reference run;
3. pattern: L1 difference of the small-bead fraction per bed area of the final
   bed after 5 rev of the Fig. 13 ``core`` scene (moving interface, f_c
   schedule 0.37, 0.32, 0.26, 0.23) from the fine reference, and whether the
   streak count and regime (drumsweep.analysis) agree.

The fine reference is the MUSCL scheme at ``FINE_NX`` cells with a Courant
number of 0.25 (the study's most accurate setting, refined further); the bed
grid (n_theta = 800) is the same in every run and its rings follow
n_r = n_x / 2, so fine beds are averaged onto each coarse ring grid.
Writes docs/figures/work_precision.png and the work_precision section of
docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "tests"))

from drumsweep import Params, run  # noqa: E402
from drumsweep.analysis import bed_metrics  # noqa: E402
from drumsweep.run import RunError  # noqa: E402

from benchmarks._report import write_section  # noqa: E402

FIG = os.path.join(ROOT, "docs", "figures", "work_precision.png")
TRANSIENT_REV = 3.0
PATTERN_REV = 5.0
PATTERN = dict(model="moving", f_c=(0.37, 0.32, 0.26, 0.23))
FINE_NX = 1600
FINE = dict(scheme="muscl", dt_policy="cfl", cfl=0.25)
# policies: label -> Params fields
POLICIES = {
    "upwind": {"fixed": dict(dt_policy="fixed"), "cfl 0.3": dict(cfl=0.3),
               "cfl 0.6": dict(cfl=0.6), "cfl 0.9": dict(cfl=0.9)},
    "muscl": {"fixed": dict(dt_policy="fixed"), "cfl 0.3": dict(cfl=0.3),
              "cfl 0.5": dict(cfl=0.5)},
}
TARGETS = {"steady": 0.01, "transient": 0.02}


def timed_run(p: Params, scene: str, rev: float, repeats: int):
    """Dataset of one run and the median wall time of its time loop."""
    times = []
    for _ in range(repeats):
        ds = run(p, scene, rev, snapshot_every_rev=None, progress=False)
        times.append(ds.attrs["wall_time"])
    return ds, statistics.median(times)


def steady_error(p: Params) -> float:
    from reference import steady_profile

    ds = run(p, "pure", 0.05, progress=False)
    x = ds.x.values * p.R
    m = np.abs(x) <= 0.9 * ds.attrs["L_over_R"] * p.R
    ref = steady_profile(p, x[m])
    return float(np.linalg.norm(ds.delta.values[m] * p.R - ref) / np.linalg.norm(ref))


def series_error(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def coarsen_bed(bed: np.ndarray, n_r: int) -> np.ndarray:
    """Average the rings of a fine bed onto ``n_r`` rings (area weights; NaN = no bed)."""
    k = bed.shape[0] // n_r
    r = (np.arange(bed.shape[0]) + 0.5)[:, None] * np.ones((1, bed.shape[1]))
    ok = np.isfinite(bed)
    wsum = np.where(ok, r, 0.0).reshape(n_r, k, -1).sum(1)
    fsum = np.where(ok, bed * r, 0.0).reshape(n_r, k, -1).sum(1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(wsum > 0.5 * r.reshape(n_r, k, -1).sum(1), fsum / wsum, np.nan)


def bed_l1(bed: np.ndarray, fine: np.ndarray, r: np.ndarray) -> float:
    ref = coarsen_bed(fine, bed.shape[0])
    both = np.isfinite(bed) & np.isfinite(ref)
    w = np.broadcast_to(r[:, None], bed.shape)
    return float(np.sum(np.abs(bed - ref)[both] * w[both]) / np.sum(w[both]))


def order(ns, errs):
    """Least-squares slope of log(error) against log(n_x)."""
    ok = [(n, e) for n, e in zip(ns, errs) if e is not None and e > 0 and math.isfinite(e)]
    if len(ok) < 2:
        return float("nan")
    x, y = np.log([n for n, _ in ok]), np.log([e for _, e in ok])
    return float(-np.polyfit(x, y, 1)[0])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="n_x 50-200, coarser reference")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--no-write", action="store_true", help="print only")
    args = ap.parse_args(argv)
    t_start = time.perf_counter()
    n_list = [50, 100, 200] if args.quick else [50, 100, 200, 400, 800]
    fine_nx = 400 if args.quick else FINE_NX
    for s in POLICIES:  # compile (or load the cache)
        run(Params(n_x=32, n_theta=128, scheme=s, cfl=0.5, **PATTERN), "core", 0.1)
        run(Params(n_x=32, n_theta=128, scheme=s, cfl=0.5), "pure", 0.1)

    pf = Params(n_x=fine_nx, **FINE)
    t0 = time.perf_counter()
    fine_tr, _ = timed_run(pf, "core_streak", TRANSIENT_REV, 1)
    fine_pat, _ = timed_run(pf.replace(**PATTERN), "core", PATTERN_REV, 1)
    t_fine = time.perf_counter() - t0
    fine_metrics = bed_metrics(fine_pat.bed, fine_pat.r, fine_pat.theta)
    fine_bed = fine_pat.bed.values.astype(float)

    rows = []
    for scheme, pols in POLICIES.items():
        for pol, kw in pols.items():
            for n in n_list:
                p = Params(n_x=n, scheme=scheme, **kw)
                row = dict(scheme=scheme, policy=pol, n_x=n)
                try:
                    rep = args.repeats if n <= 200 else 1
                    tr, t_tr = timed_run(p, "core_streak", TRANSIENT_REV, rep)
                    pat, t_pat = timed_run(p.replace(**PATTERN), "core", PATTERN_REV, rep)
                except RunError as exc:
                    row["note"] = "CFL > limit" if "CFL" in str(exc) else str(exc)
                    rows.append(row)
                    print(row, flush=True)
                    continue
                m = bed_metrics(pat.bed, pat.r, pat.theta)
                row.update(
                    steady=steady_error(p),
                    q_mid=series_error(tr.q_mid.values, fine_tr.q_mid.values),
                    uA_mid=series_error(tr.uA_mid.values, fine_tr.uA_mid.values),
                    bed_l1=bed_l1(pat.bed.values.astype(float), fine_bed, pat.r.values),
                    streaks=m["streak_count"], regime=m["regime"],
                    t_transient=t_tr, t_pattern=t_pat, max_cfl=tr.attrs["max_cfl"],
                )
                row["transient"] = max(row["q_mid"], row["uA_mid"])
                rows.append(row)
                print({k: (f"{v:.3g}" if isinstance(v, float) else v) for k, v in row.items()},
                      flush=True)

    text = report(rows, fine_metrics, fine_nx, t_fine, time.perf_counter() - t_start, args)
    print(text)
    plot(rows)
    if not args.no_write:
        write_section("work_precision", text)
    return 0


def select(rows, fine_metrics):
    """The cheapest setting (transient time) meeting the targets and the streak count."""
    ok = [r for r in rows if "steady" in r and r["steady"] < TARGETS["steady"]
          and r["transient"] < TARGETS["transient"]
          and r["streaks"] == fine_metrics["streak_count"]]
    return min(ok, key=lambda r: r["t_transient"]) if ok else None


def report(rows, fine_metrics, fine_nx, t_fine, t_total, args) -> str:
    lines = [
        f"Fine reference: scheme={FINE['scheme']}, n_x={fine_nx}, cfl={FINE['cfl']} "
        f"({t_fine:.0f} s for both runs); its final `core` bed: {fine_metrics['streak_count']} "
        f"streaks, regime {fine_metrics['regime']!r}. Times: compiled time loop, median of "
        f"{args.repeats} repeats for n_x <= 200, one above; 2 shared cores. Errors: steady = rel. "
        "L2 of delta over |x| <= 0.9 L vs the scipy ODE; transient = max of the rel. L2 "
        "differences of the q_mid and uA_mid series (core_streak, 3 rev) from the fine run; "
        "bed L1 = mean |f - f_fine| per bed area after 5 rev of the moving-interface core.",
        "",
        "| scheme | policy | n_x | steady | q_mid | uA_mid | bed L1 | streaks | regime | "
        "time 3 rev [s] | time 5 rev [s] |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        if "steady" not in r:
            lines.append(f"| {r['scheme']} | {r['policy']} | {r['n_x']} | {r['note']} |"
                         " | | | | | | |")
            continue
        lines.append(
            f"| {r['scheme']} | {r['policy']} | {r['n_x']} | {100 * r['steady']:.3f} % | "
            f"{100 * r['q_mid']:.2f} % | {100 * r['uA_mid']:.2f} % | {r['bed_l1']:.4f} | "
            f"{r['streaks']} | {r['regime']} | {r['t_transient']:.3f} | {r['t_pattern']:.3f} |")
    lines += ["", "Observed order of convergence (least-squares slope over n_x):", "",
              "| scheme | policy | steady | q_mid | uA_mid | bed L1 |", "|---|---|---|---|---|---|"]
    for scheme, pols in POLICIES.items():
        for pol in pols:
            rr = [r for r in rows if r["scheme"] == scheme and r["policy"] == pol and "steady" in r]
            ns = [r["n_x"] for r in rr]
            lines.append(f"| {scheme} | {pol} | " + " | ".join(
                f"{order(ns, [r[k] for r in rr]):.2f}" for k in ("steady", "q_mid", "uA_mid",
                                                                  "bed_l1")) + " |")
    best = select(rows, fine_metrics)
    lines.append("")
    if best:
        lines.append(
            f"Cheapest setting with steady < 1 %, transient < 2 % and the reference's streak "
            f"count: scheme={best['scheme']}, {best['policy']}, n_x={best['n_x']} (steady "
            f"{100 * best['steady']:.3f} %, transient {100 * best['transient']:.2f} %, "
            f"{best['streaks']} streaks, {best['t_transient']:.3f} s for 3 rev).")
    else:
        lines.append("No setting met all three targets (steady < 1 %, transient < 2 %, "
                     "streak count of the reference).")
    lines.append(f"\n_Generated in {t_total:.0f} s{' (--quick)' if args.quick else ''}._")
    return "\n".join(lines)


def plot(rows) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.5))
    for ax, key, tkey, title in zip(
            axes, ("steady", "transient", "bed_l1"), ("t_transient", "t_transient", "t_pattern"),
            ("steady pure layer (rel. L2 of delta)", "transient (q_mid, uA_mid; 3 rev)",
             "pattern (bed L1 after 5 rev)")):
        for scheme, pols in POLICIES.items():
            for pol in pols:
                rr = [r for r in rows if r["scheme"] == scheme and r["policy"] == pol
                      and "steady" in r]
                if not rr:
                    continue
                ax.loglog([r[tkey] for r in rr], [r[key] for r in rr],
                          "o-" if scheme == "muscl" else "s--", label=f"{scheme}, {pol}")
                for r in rr:
                    ax.annotate(str(r["n_x"]), (r[tkey], r[key]), fontsize=6)
        ax.set_xlabel(f"wall time of the time loop [s] ({tkey.split('_')[1]} run)")
        ax.set_title(title, fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("error")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    os.makedirs(os.path.dirname(FIG), exist_ok=True)
    fig.savefig(FIG, dpi=120)


if __name__ == "__main__":
    raise SystemExit(main())
