"""Work-precision study of the layer schemes.

Run from the repository root:  python -m benchmarks.work_precision [--quick] [--repeats 3]

For every scheme x resolution x time-step policy it measures the wall time of
the compiled time loop (median of repeats, after compilation, initial
relaxation excluded) and three errors, each against an independent reference:

1. steady: relative L2 error of delta(x) over |x| <= 0.9 L of the steady pure
   layer against the scipy ODE of docs/model_notes.md, section 5 (tests/reference.py);
2. transient: relative L2 difference of the q_mid and uA_mid series of the
   Fig. 10 ``core_streak`` pass (3 rev) from the fine reference, *after a
   running mean over WINDOW_REV = 0.02 rev* (series recorded every bed update);
   the raw (unfiltered, sampled every 0.005 rev) difference of q_mid is reported
   too. Why filtered: the layer equations carry roll waves (kinematic-wave
   speed 5/2 <v> above the largest characteristic speed 2 <v>, see
   drumsweep/kernels/muscl.py); at fine resolution they grow from the
   bed-update steps and streak fronts into a saturated wave train
   (wavelength ~0.1 R, period ~0.001 rev) whose phase is not reproducible,
   and the raw series diverge under refinement (docs/benchmarks.md);
3. pattern: final bed after 5 rev of the Fig. 13 ``core`` scene with the
   default moving interface (``Params(model="moving")``, f_c = "track"):
   L1 difference of the small-bead fraction per bed area from the fine
   reference (averaged onto each coarse bed grid), and whether the streak count
   and regime (drumsweep.analysis.dataset_metrics) agree.

Every run refines the bed with the layer: n_r = n_x / 2 (the default) and
n_theta = max(800, 4 n_x), so the bed update (and the piecewise-constant feed
composition) is refined together with dx and dt. The fine reference is MUSCL
at n_x = 1600, n_theta = 6400, cfl 0.5: 8x the default resolution (n_x 200,
n_theta 800) and an eighth of the default MUSCL time step (Richardson-style);
MUSCL runs of the study stop at n_x = 800, upwind goes to 1600.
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
import warnings

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "tests"))

from drumsweep import Params, run  # noqa: E402
from drumsweep.analysis import dataset_metrics  # noqa: E402
from drumsweep import RunError  # noqa: E402

from benchmarks._report import write_section  # noqa: E402

FIG = os.path.join(ROOT, "docs", "figures", "work_precision.png")
TRANSIENT_REV = 3.0
PATTERN_REV = 5.0
WINDOW_REV = 0.02  # running-mean window of the transient measure
GRID_REV = 0.005  # common sampling grid of the compared series
PATTERN = dict(model="moving")  # default f_c = "track", offset 0.005
FINE_NX = 1600
FINE = dict(scheme="muscl", dt_policy="cfl", cfl=0.5)
MAX_NX = {"upwind": 1600, "muscl": 800, "muscl3": 800, "muscl4": 800}
# policies: label -> Params fields
POLICIES = {
    "upwind": {"fixed": dict(dt_policy="fixed"), "cfl 0.3": dict(cfl=0.3),
               "cfl 0.6": dict(cfl=0.6), "cfl 0.9": dict(cfl=0.9)},
    "muscl": {"fixed": dict(dt_policy="fixed"), "cfl 0.3": dict(cfl=0.3),
              "cfl 0.5": dict(cfl=0.5)},
    "muscl3": {"cfl 0.95": {"cfl": 0.95}},
    "muscl4": {"cfl 1.35": {"cfl": 1.35}},
}
TARGETS = {"steady": 0.01, "transient": 0.02}

# Measured before the study (MUSCL cfl 0.5 unless noted; raw q_mid series of
# core_streak, 3 rev, relative L2 between successive resolutions); kept here
# so that the report states why the transient measure is filtered.
DIAGNOSIS = """\
**Why the raw transient measure does not converge.** Relative L2 differences of the raw q_mid series between successive resolutions (MUSCL, cfl 0.5):

| refined | 100 -> 200 | 200 -> 400 | 400 -> 800 | 800 -> 1600 |
|---|---|---|---|---|
| n_x, n_r = n_x/2, n_theta = 800 | 0.64 % | 3.2 % | 19.2 % | 39 % |
| n_x, n_r = 200 fixed, n_theta = 800 | 0.60 % | 3.2 % | 17.7 % | |
| n_x, n_r = n_x/2, n_theta = max(800, 4 n_x) | 0.64 % | 1.3 % | 5.5 % | 19.2 % |

At n_x = 400: n_r alone 50 -> 100 -> 200 -> 400 changes q_mid by 1.4 %, 0.8 %, 0.0 %; n_theta alone 400 -> 800 -> 1600 -> 3200 by 3.8 %, 3.5 %, 0.9 %. The differences *grow* with resolution because the fine runs carry roll waves: the layer equations violate the subcharacteristic condition (kinematic-wave speed 5/2 <v> > 2 <v>, drumsweep/kernels/muscl.py), and as numerical diffusion falls the perturbations seeded by the bed updates (piecewise-constant feed composition, n_theta) and the streak fronts grow into a saturated wave train downstream of x ~ -0.3 R, wavelength ~0.1 R (40-95 cells at n_x = 800-3200, so physical, not grid-scale), crests at twice the mean depth. q(0)/(omega R^2) ranges 0.45-0.69 at n_x = 100, 0.41-0.74 at 400, 0.28-1.52 at 800 and 0.18-1.89 at 1600 (n_theta 800); with n_theta = 4 n_x 0.28-0.83 at 800 and 0.21-1.34 at 1600 (std 0.12 after 1.5 rev). Upwind at cfl 0.9 is the same, one level later: 0.45-0.59 at 400, 0.38-0.72 at 800, 0.29-1.54 at 1600, 0.24-1.40 at 3200. Their phase is not reproducible, so no fine run is a reference for the raw series: the old 4 % floor was the roll-wave content of the n_x = 400, cfl 0.25 reference, which coarser runs damp. Bed grid n_r: negligible; n_theta: the main seed (refine it with n_x); the dominant component is the roll waves (b), and any fine reference (c) shows them.

**What is compared instead.** Running means of q_mid and uA_mid over 0.02 rev (about 20 roll-wave periods; series recorded every bed update) on a 0.005-rev grid; every run refines n_theta = max(800, 4 n_x). Successive differences of this measure are 0.11 %, 0.11 %, 0.19 %, 0.39 % (MUSCL 100 -> 1600) and 0.10-0.18 % (upwind cfl 0.9, 100 -> 1600): small, but still not decreasing, so against the fine reference every setting sits on a floor of ~0.35 % (the reference's own residual roll waves). The measure shows that all settings meet the 2 % target; it cannot rank them, and the observed orders of q_mid and uA_mid above are near 0 for that reason. Restricting to the first pass (t <= 0.6 rev) does not help (raw 1.2, 2.7, 9.4, 8.4 %).
"""


def n_theta_for(n_x: int) -> int:
    """Bed cells refined with the layer: 4 per layer cell, at least the paper's 800."""
    return max(800, 4 * n_x)


def make_params(n_x: int, scheme: str, **kw) -> Params:
    return Params(n_x=n_x, n_theta=n_theta_for(n_x), scheme=scheme, **kw)


def timed_run(p: Params, scene: str, rev: float, repeats: int):
    """Dataset of one run (series every bed update) and the median wall time of its loop."""
    times = []
    for _ in range(repeats):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # relaxation residual warnings of fine grids
            ds = run(p, scene, rev, snapshot_every_rev=None, progress=False,
                     record_every_rev=1.0 / p.n_theta)
        times.append(ds.attrs["wall_time"])
    return ds, statistics.median(times)


def steady_error(p: Params) -> float:
    from reference import steady_profile

    ds = run(p, "pure", 0.05, progress=False)
    x = ds.x.values * p.R
    m = np.abs(x) <= 0.9 * ds.attrs["L_over_R"] * p.R
    ref = steady_profile(p, x[m])
    return float(np.linalg.norm(ds.delta.values[m] * p.R - ref) / np.linalg.norm(ref))


def window_mean(t: np.ndarray, y: np.ndarray, grid: np.ndarray, w: float) -> np.ndarray:
    """Mean of the piecewise-linear series y(t) over [T - w/2, T + w/2] for T in grid."""
    integral = np.concatenate([[0.0], np.cumsum(0.5 * (y[1:] + y[:-1]) * np.diff(t))])
    lo, hi = np.clip(grid - w / 2, t[0], t[-1]), np.clip(grid + w / 2, t[0], t[-1])
    return (np.interp(hi, t, integral) - np.interp(lo, t, integral)) / (hi - lo)


def series_error(ds, ref, name: str, w: float) -> float:
    grid = np.arange(0.0, TRANSIENT_REV + 1e-9, GRID_REV)
    t, tr = ds.rev.values, ref.rev.values
    if w > 0:
        a = window_mean(t, ds[name].values, grid, w)
        b = window_mean(tr, ref[name].values, grid, w)
    else:
        a, b = np.interp(grid, t, ds[name].values), np.interp(grid, tr, ref[name].values)
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def coarsen_bed(bed: np.ndarray, n_r: int, n_theta: int) -> np.ndarray:
    """Average a fine bed onto n_r x n_theta cells (area weights; NaN = no bed)."""
    kr, kt = bed.shape[0] // n_r, bed.shape[1] // n_theta
    r = (np.arange(bed.shape[0]) + 0.5)[:, None] * np.ones((1, bed.shape[1]))
    ok = np.isfinite(bed)

    def blocks(a):
        return a.reshape(n_r, kr, n_theta, kt).sum(axis=(1, 3))

    wsum, fsum, full = blocks(np.where(ok, r, 0.0)), blocks(np.where(ok, bed * r, 0.0)), blocks(r)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(wsum > 0.5 * full, fsum / wsum, np.nan)


def bed_l1(bed: np.ndarray, fine: np.ndarray, r: np.ndarray) -> float:
    ref = coarsen_bed(fine, bed.shape[0], bed.shape[1])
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


def metrics(ds) -> dict:
    m = dataset_metrics(ds)
    return {"streak_count": int(m["streak_count"]), "regime": str(m["regime"].values)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="n_x 50-200, reference at n_x 400")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--no-write", action="store_true", help="print only")
    args = ap.parse_args(argv)
    t_start = time.perf_counter()
    n_all = [50, 100, 200] if args.quick else [50, 100, 200, 400, 800, 1600]
    fine_nx = 400 if args.quick else FINE_NX
    for s in POLICIES:  # compile (or load the cache)
        run(Params(n_x=32, n_theta=128, scheme=s, cfl=0.5, **PATTERN), "core", 0.125)
        run(Params(n_x=32, n_theta=128, scheme=s, cfl=0.5), "pure", 0.125)

    pf = make_params(fine_nx, **FINE)
    fine_tr, t_fine_tr = timed_run(pf, "core_streak", TRANSIENT_REV, 1)
    fine_pat, t_fine_pat = timed_run(pf.replace(n_theta=pf.n_theta, **PATTERN), "core",
                                     PATTERN_REV, 1)
    fine_metrics = metrics(fine_pat)
    fine_bed = fine_pat.bed.values.astype(float)
    print("fine", t_fine_tr, t_fine_pat, fine_metrics, flush=True)

    rows = []
    for scheme, pols in POLICIES.items():
        for pol, kw in pols.items():
            for n in n_all:
                if n > MAX_NX[scheme] or (scheme == FINE["scheme"] and n >= fine_nx):
                    continue
                p = make_params(n, scheme, **kw)
                row = dict(scheme=scheme, policy=pol, n_x=n, n_theta=p.n_theta)
                try:
                    rep = args.repeats if n <= 200 else 1
                    tr, t_tr = timed_run(p, "core_streak", TRANSIENT_REV, rep)
                    pat, t_pat = timed_run(p.replace(n_theta=p.n_theta, **PATTERN), "core",
                                           PATTERN_REV, rep)
                except RunError as exc:
                    row["note"] = "CFL > limit" if "CFL" in str(exc) else str(exc)
                    rows.append(row)
                    print(row, flush=True)
                    continue
                m = metrics(pat)
                row.update(
                    steady=steady_error(p),
                    q_mid=series_error(tr, fine_tr, "q_mid", WINDOW_REV),
                    uA_mid=series_error(tr, fine_tr, "uA_mid", WINDOW_REV),
                    q_raw=series_error(tr, fine_tr, "q_mid", 0.0),
                    bed_l1=bed_l1(pat.bed.values.astype(float), fine_bed, pat.r.values),
                    streaks=m["streak_count"], regime=m["regime"],
                    t_transient=t_tr, t_pattern=t_pat, max_cfl=tr.attrs["max_cfl"],
                )
                row["transient"] = max(row["q_mid"], row["uA_mid"])
                rows.append(row)
                print({k: (f"{v:.3g}" if isinstance(v, float) else v) for k, v in row.items()},
                      flush=True)

    text = report(rows, fine_metrics, pf, t_fine_tr, t_fine_pat,
                  time.perf_counter() - t_start, args)
    print(text)
    plot(rows)
    if not args.no_write:
        write_section("work_precision", text)
    return 0


def select(rows, fine_metrics, band=None):
    """The cheapest setting (transient time) meeting the targets and the streak count.

    ``band`` (lo, hi): accept any count in it with the reference's regime instead
    of the reference's exact count.
    """
    def count_ok(r):
        if band is None:
            return r["streaks"] == fine_metrics["streak_count"]
        return band[0] <= r["streaks"] <= band[1] and r["regime"] == fine_metrics["regime"]

    ok = [r for r in rows if "steady" in r and r["steady"] < TARGETS["steady"]
          and r["transient"] < TARGETS["transient"] and count_ok(r)]
    return min(ok, key=lambda r: r["t_transient"]) if ok else None


def fine_band(rows, fine_metrics, n_min=400):
    """Spread of the streak count over the resolved runs (n_x >= n_min) and the reference."""
    counts = [r["streaks"] for r in rows if "steady" in r and r["n_x"] >= n_min]
    counts.append(fine_metrics["streak_count"])
    return min(counts), max(counts)


def report(rows, fine_metrics, pf, t_fine_tr, t_fine_pat, t_total, args) -> str:
    lines = [
        f"Fine reference: scheme={pf.scheme}, n_x={pf.n_x}, n_r={pf.n_r}, n_theta={pf.n_theta}, "
        f"cfl={pf.cfl} ({t_fine_tr:.0f} s for the 3-rev transient run, {t_fine_pat:.0f} s for "
        f"the 5-rev pattern run); its final moving-interface `core` bed: "
        f"{fine_metrics['streak_count']} streaks, regime {fine_metrics['regime']!r}. "
        "Every run uses n_r = n_x/2 and n_theta = max(800, 4 n_x). Times: compiled time loop, "
        f"median of {args.repeats} repeats for n_x <= 200, one above; 2 cores shared with other "
        "work. Errors: steady = rel. L2 of delta over |x| <= 0.9 L vs the scipy ODE; q_mid, "
        f"uA_mid = rel. L2 differences of the {WINDOW_REV} rev running means of the series "
        "(core_streak, 3 rev) from the fine run, transient = the larger of the two; q raw = "
        "the same for the unfiltered q_mid samples (dominated by roll waves, see below); "
        "bed L1 = mean |f - f_fine| per bed area after 5 rev of the moving-interface core "
        "(f_c = track); streaks/regime from drumsweep.analysis.dataset_metrics.",
        "",
        "| scheme | policy | n_x | n_theta | steady | q_mid | uA_mid | q raw | bed L1 | streaks "
        "| regime | time 3 rev [s] | time 5 rev [s] |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        if "steady" not in r:
            lines.append(f"| {r['scheme']} | {r['policy']} | {r['n_x']} | {r['n_theta']} | "
                         f"{r['note']} | | | | | | | | |")
            continue
        lines.append(
            f"| {r['scheme']} | {r['policy']} | {r['n_x']} | {r['n_theta']} | "
            f"{100 * r['steady']:.3f} % | {100 * r['q_mid']:.2f} % | {100 * r['uA_mid']:.2f} % | "
            f"{100 * r['q_raw']:.1f} % | {r['bed_l1']:.4f} | {r['streaks']} | {r['regime']} | "
            f"{r['t_transient']:.3f} | {r['t_pattern']:.3f} |")
    lines += ["", "Observed order of convergence (least-squares slope of log error over log n_x):",
              "", "| scheme | policy | steady | q_mid | uA_mid | q raw | bed L1 |",
              "|---|---|---|---|---|---|---|"]
    for scheme, pols in POLICIES.items():
        for pol in pols:
            rr = [r for r in rows if r["scheme"] == scheme and r["policy"] == pol and "steady" in r]
            ns = [r["n_x"] for r in rr]
            lines.append(f"| {scheme} | {pol} | " + " | ".join(
                f"{order(ns, [r[k] for r in rr]):.2f}"
                for k in ("steady", "q_mid", "uA_mid", "q_raw", "bed_l1")) + " |")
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
    band = fine_band(rows, fine_metrics)
    steady_ok = [r for r in rows if "steady" in r and r["steady"] < TARGETS["steady"]
                 and r["transient"] < TARGETS["transient"]]
    if steady_ok:
        c = min(steady_ok, key=lambda r: r["t_transient"])
        lines.append(
            f"Cheapest with steady < 1 % and transient < 2 % only: scheme={c['scheme']}, "
            f"{c['policy']}, n_x={c['n_x']} ({c['streaks']} streaks, regime {c['regime']}, "
            f"{c['t_transient']:.3f} s).")
    alt = select(rows, fine_metrics, band)
    lines.append(
        f"The streak count after 5 rev is not reproducible across resolutions: the resolved "
        f"runs (n_x >= 400) and the reference give {band[0]}-{band[1]} streaks. "
        + (f"Cheapest setting with steady < 1 %, transient < 2 %, regime {fine_metrics['regime']!r} "
           f"and a count in {band[0]}-{band[1]}: scheme={alt['scheme']}, {alt['policy']}, "
           f"n_x={alt['n_x']} (steady {100 * alt['steady']:.3f} %, transient "
           f"{100 * alt['transient']:.2f} %, {alt['streaks']} streaks, "
           f"{alt['t_transient']:.3f} s for 3 rev)." if alt else
           "No setting meets that relaxed criterion either."))
    lines += ["", DIAGNOSIS]
    lines.append(f"\n_Generated in {t_total:.0f} s{' (--quick)' if args.quick else ''}._")
    return "\n".join(lines)


def plot(rows) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 4, figsize=(19, 4.8))
    for ax, key, tkey, title in zip(
            axes, ("steady", "transient", "q_raw", "bed_l1"),
            ("t_transient", "t_transient", "t_transient", "t_pattern"),
            ("steady pure layer (rel. L2 of delta)",
             f"transient ({WINDOW_REV} rev means of q_mid, uA_mid; 3 rev)",
             "raw q_mid samples (roll waves; does not converge)",
             "pattern (bed L1 after 5 rev, moving interface)")):
        for scheme, pols in POLICIES.items():
            for pol in pols:
                rr = [r for r in rows if r["scheme"] == scheme and r["policy"] == pol
                      and "steady" in r]
                if not rr:
                    continue
                ax.loglog([r[tkey] for r in rr], [r[key] for r in rr],
                          "s--" if scheme == "upwind" else "o-", label=f"{scheme}, {pol}")
                for r in rr:
                    ax.annotate(str(r["n_x"]), (r[tkey], r[key]), fontsize=6)
        ax.set_xlabel(f"wall time of the time loop [s] ({tkey.split('_')[1]} run)")
        ax.set_title(title, fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].axhline(TARGETS["steady"], color="k", lw=0.8, ls=":")
    axes[1].axhline(TARGETS["transient"], color="k", lw=0.8, ls=":")
    axes[0].set_ylabel("error")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    os.makedirs(os.path.dirname(FIG), exist_ok=True)
    fig.savefig(FIG, dpi=120)


if __name__ == "__main__":
    raise SystemExit(main())
