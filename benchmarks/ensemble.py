"""Streak probability over the model's unknowns: how many f_c_offset members a map point needs.

Run from the repository root:  python -m benchmarks.ensemble [--quick]

A regime label on the map hinges on f_c_offset (docs/model.md, "The knife-edge"), on the
layer model and on omega_i and x_c, which the paper calls unknown. At a handful of map
points (the paper's Fig. 13 case, its 1.5 rpm / delta_m 0.02 R case, the two knife-edge
points of benchmarks/knife_edge.py and two points drawn from the map's box with a seed
that chose nothing else) this script runs the map's scene (moving interface, ``core``,
5 rev, f_c = "track") on the sweep grid (the ``map`` preset) at f_c_offset
-0.015 ... 0.025 in steps of 0.001 (41 members, the large ensemble; --quick: step 0.0025
and the first two points), for

- the paper's switch and the smooth rule with exact bed ends (``interface_rule="smooth"``,
  ``f_c_width=0.02``, ``bed_boundary="exact"``: docs/model.md, "A rule with a limit"),
- both layer models,
- omega_i / omega 0.3 (the paper's) and 0.15, 0.6, and x_c 0.05 R (the paper's) and
  0.025, 0.1 R, one at a time (half and twice the paper's values: "of the same order
  of magnitude as omega" and "small").

For every case: the labels along the offsets, how often they change, the streak
probability P (share of members labelled "streaks") and the streak counts. The ensemble
size: for K members at the centres of K equal bins of the offset range (snapped to the
0.001 grid), |P_K - P_41| over all cases; the smallest K from which it stays within
0.05 everywhere; the same for K members drawn at random (95th percentile of 200 draws).
Runs are cached in a JSON file (``--cache``). Prints the tables and writes the section
between the markers in docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import itertools
import math
import time
import warnings

import numpy as np

from benchmarks._report import publish
from benchmarks.label_accuracy import BOX, Cache
from drumsweep import Params, RunError, run
from drumsweep.analysis import dataset_metrics
from drumsweep.presets import PRESETS

#: draws the two random points; used for nothing else
SEED = 20270301
OFFSETS = (-0.015, 0.025)
STEP = 0.001
FIXED_POINTS = {
    "Fig. 13 (0.75 rpm, fill 0.5, r 1/3, delta_m 0.01)":
        dict(omega_rpm=0.75, fill=0.5, size_ratio=1 / 3, delta_m=0.01),
    "Fig. 13 at 1.5 rpm, delta_m 0.02":
        dict(omega_rpm=1.5, fill=0.5, size_ratio=1 / 3, delta_m=0.02),
    "A (0.517 rpm, fill 0.514, r 0.441, delta_m 0.014)":
        dict(omega_rpm=0.517, fill=0.514, size_ratio=0.441, delta_m=0.014),
    "B (0.713 rpm, fill 0.489, r 0.569, delta_m 0.010)":
        dict(omega_rpm=0.713, fill=0.489, size_ratio=0.569, delta_m=0.010),
}
RULES = {
    "switch": dict(interface_rule="switch"),
    "smooth 0.02, exact ends": dict(interface_rule="smooth", f_c_width=0.02, bed_boundary="exact"),
}
LAYER_MODELS = ("paper", "hydrostatic")
#: the unknowns other than the offset, one at a time: name -> Params fields
UNKNOWNS = {
    "nominal": {},
    "omega_i 0.15": dict(omega_i_ratio=0.15),
    "omega_i 0.6": dict(omega_i_ratio=0.6),
    "x_c 0.025": dict(x_c=0.025),
    "x_c 0.1": dict(x_c=0.1),
}
LETTER = {"none": "n", "partial": "p", "streaks": "s", "failed": "x"}
TOLERANCE = 0.05


def random_points(n: int) -> dict:
    rng = np.random.default_rng(SEED)
    out = {}
    for _ in range(n):
        pt = {}
        for k in ("omega_rpm", "fill", "size_ratio", "delta_m"):
            lo, hi = BOX[k]
            pt[k] = float(math.exp(rng.uniform(math.log(lo), math.log(hi))) if k == "delta_m"
                          else rng.uniform(lo, hi))
        name = (f"random ({pt['omega_rpm']:.3g} rpm, fill {pt['fill']:.3g}, "
                f"r {pt['size_ratio']:.3g}, delta_m {pt['delta_m']:.3g})")
        out[name] = pt
    return out


def one_run(p: Params) -> dict:
    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ds = run(p, "core", 5.0, snapshot_every_rev=None, progress=False)
    except RunError:
        return {"regime": "failed", "count": -1, "seconds": time.perf_counter() - t0}
    m = dataset_metrics(ds)
    return {"regime": str(m["regime"].values), "count": int(m["streak_count"]),
            "seconds": time.perf_counter() - t0}


def subset(k: int, n: int) -> np.ndarray:
    """Indices of k members at the centres of k equal bins of n grid offsets."""
    return np.unique(np.round((np.arange(k) + 0.5) * n / k - 0.5).astype(int).clip(0, n - 1))


def flips(letters: str) -> int:
    return sum(a != b for a, b in itertools.pairwise(letters))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="offset step 0.0025, two points")
    ap.add_argument("--cache", default="/tmp/drumsweep-ensemble.json",
                    help="JSON file of cached runs ('' for none)")
    ap.add_argument("--no-write", action="store_true", help="print only")
    args = ap.parse_args(argv)
    step = 0.0025 if args.quick else STEP
    offsets = np.round(np.arange(OFFSETS[0], OFFSETS[1] + 1e-9, step), 4)
    points = {**FIXED_POINTS, **random_points(2)}
    if args.quick:
        points = dict(list(points.items())[:2])
    cache = Cache(args.cache or None)
    grid = PRESETS["map"]
    t0 = time.perf_counter()
    cases = []  # (point, rule, layer model, unknown, letters, counts, seconds)
    for pname, pt in points.items():
        for rname, rule in RULES.items():
            for model in LAYER_MODELS:
                for uname, unk in UNKNOWNS.items():
                    res = []
                    for o in offsets:
                        p = Params(model="moving", layer_model=model, f_c_offset=float(o),
                                   **grid, **pt, **rule, **unk)
                        key = f"{pname}|{rname}|{model}|{uname}|{o:.4f}"
                        res.append(cache.get(key, lambda p=p: one_run(p)))
                    letters = "".join(LETTER[r["regime"]] for r in res)
                    cases.append((pname, rname, model, uname, letters,
                                  [r["count"] for r in res], [r["seconds"] for r in res]))
                    print(f"{pname} | {rname} | {model} | {uname} | {letters}", flush=True)

    def prob(letters, idx=None):
        sel = letters if idx is None else "".join(letters[i] for i in idx)
        return sel.count("s") / len(sel)

    n = len(offsets)
    lines = [(f"| point | rule | layer model | labels at f_c_offset {offsets[0]:+.3f} ... "
              f"{offsets[-1]:+.3f} (step {step:g}) | changes | P(streaks) | streak counts "
              "(min-max over streak members) |"), "|---|---|---|---|---|---|---|"]
    for pname, rname, model, uname, letters, counts, _ in cases:
        if uname != "nominal":
            continue
        sc = [c for c, ch in zip(counts, letters) if ch == "s"]
        span = f"{min(sc)}-{max(sc)}" if sc else ""
        lines.append(f"| {pname} | {rname} | {model} | `{letters}` | {flips(letters)} | "
                     f"{prob(letters):.2f} | {span} |")
    # the other unknowns: P against the nominal case of the same point, rule, layer model
    nominal = {(c[0], c[1], c[2]): prob(c[4]) for c in cases if c[3] == "nominal"}
    sens = ["| rule | layer model | " + " | ".join(f"P: {u}" for u in UNKNOWNS) +
            " | largest change of P by omega_i or x_c | by the layer model |",
            "|---|---|" + "---|" * (len(UNKNOWNS) + 2)]
    for rname in RULES:
        for model in LAYER_MODELS:
            row, worst = [], 0.0
            for uname in UNKNOWNS:
                ps = [prob(c[4]) for c in cases if c[1:4] == (rname, model, uname)]
                base = [nominal[(c[0], rname, model)] for c in cases
                        if c[1:4] == (rname, model, uname)]
                row.append(", ".join(f"{v:.2f}" for v in ps))
                if uname != "nominal":
                    worst = max(worst, max(abs(a - b) for a, b in zip(ps, base)))
            other = "hydrostatic" if model == "paper" else "paper"
            by_layer = max(abs(nominal[(pn, rname, model)] - nominal[(pn, rname, other)])
                           for pn in points)
            sens.append(f"| {rname} | {model} | " + " | ".join(row) +
                        f" | {worst:.2f} | {by_layer:.2f} |")
    # ensemble size
    rng = np.random.default_rng(SEED + 1)
    size = [("| rule | K members (bin centres): largest abs(P_K - P_41) over the cases | "
             f"smallest K within {TOLERANCE} from there on | random K members: 95th percentile "
             "of abs(P_K - P_41) at K = 5, 10, 20 |"), "|---|---|---|---|"]
    ks = [k for k in (3, 5, 7, 9, 11, 15, 21) if k <= n]
    for rname in RULES:
        sub = [c for c in cases if c[1] == rname]
        worst = {}
        for k in range(2, n + 1):
            idx = subset(k, n)
            worst[k] = max(abs(prob(c[4], idx) - prob(c[4])) for c in sub)
        k_ok = next((k for k in range(2, n + 1)
                     if all(worst[j] <= TOLERANCE + 1e-12 for j in range(k, n + 1))), n)
        rand = []
        for k in (5, 10, 20):
            if k > n:
                continue
            errs = [abs(prob(c[4], rng.choice(n, k, replace=False)) - prob(c[4]))
                    for c in sub for _ in range(200)]
            rand.append(f"{np.percentile(errs, 95):.2f}")
        size.append(f"| {rname} | " + ", ".join(f"K={k}: {worst[k]:.2f}" for k in ks) +
                    f" | {k_ok} | {', '.join(rand)} |")
    seconds = [s for c in cases for s in c[6]]
    text = "\n".join(lines) + "\n\n" + "\n".join(sens) + "\n\n" + "\n".join(size) + (
        "\n\nn none, p partial, s streaks, x failed. Moving interface, `core`, 5 rev, "
        "f_c = \"track\", the sweep grid (`map` preset: upwind, n_x 280, n_theta 1120); "
        "smooth 0.02, exact ends = `interface_rule=\"smooth\"`, `f_c_width=0.02`, "
        "`bed_boundary=\"exact\"`. P(streaks): share of the offsets labelled \"streaks\". "
        "Second table: P at each point (in the order of the first) with omega_i / omega "
        "0.15 or 0.6 or x_c 0.025 or 0.1 R instead of the paper's 0.3 and 0.05 R, and "
        "the largest change of P over the points; the last column compares the two layer "
        "models. Third table: P from K of the offsets against all of them, over every "
        f"case of the rule (points x layer models x unknowns); random draws seeded "
        f"{SEED + 1}, the two random points seeded {SEED}. Median run "
        f"{np.median(seconds):.2f} s; total {time.perf_counter() - t0:.0f} s (cached "
        "runs not rerun).")
    publish("ensemble", text, write=not args.no_write)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
