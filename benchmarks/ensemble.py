"""Streak probability over the model's unknowns: how many f_c_offset members a map point needs.

Run from the repository root:  python -m benchmarks.ensemble [--quick] [--workers 2]
                               [--rule switch] [--step 0.002] [--shipped]

A regime label on the map hinges on f_c_offset (docs/model.md, "The knife-edge and
ensembles"), on the layer model and on omega_i and x_c, which the paper calls unknown. This
script runs the map's scene (moving interface, ``core``, 5 rev, f_c = "track") on the sweep
grid (the ``map`` preset) at f_c_offset -0.015 ... 0.025 in steps of 0.001 (41 members, the
large ensemble; --quick: step 0.0025, one point of each kind) at

- four chosen points, which choose the ensemble size: the paper's Fig. 13 case, its 1.5 rpm /
  delta_m 0.02 R case and the two knife-edge points of benchmarks/knife_edge.py;
- six scoring points drawn with seeds that chose nothing else: three from the map's box,
  three from its part at 0.5-1.5 rpm, where streaks form,

for the paper's switch and the smooth rule with exact bed ends (``interface_rule="smooth"``,
``f_c_width=0.02``, ``bed_boundary="exact"``: docs/model.md, "Which setting to use"), both
layer models, and with omega_i / omega 0.15 or 0.6 (the paper's: 0.3) or x_c 0.025 or 0.1 R
(the paper's: 0.05 R), one at a time, at every second offset (21 members), at the chosen
points: half and twice the paper's values, "of the same order of magnitude as omega" and
"small".

For every case: the labels along the offsets, how often they change, the streak probability
P (share of members labelled "streaks") and the streak counts; how much omega_i, x_c and the
layer model change P. The ensemble size: for K offsets at the centres of K equal bins of the
offset range (snapped to the 0.001 grid), |P_K - P_all| per layer model, with both layer
models pooled and with omega_i and x_c pooled too; the smallest K from which it stays within
0.05 at every chosen point, and the error at that K at the scoring points (out of sample;
with omega_i and x_c pooled: chosen at the two Fig. 13 points, scored at the other two);
random K offsets for comparison (95th percentile of 200 draws). ``--shipped`` runs the
scoring points only, and scores the ensembles of sweeps/regime_screen.toml and
sweeps/regime_map.toml (their offsets with both layer models) against all offsets there
(section ``ensemble_shipped``). Runs are cached in a JSON
file (``--cache``). Prints the tables and writes the section between the markers in
docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import itertools
import math
import os
import time
import warnings
from concurrent.futures import ProcessPoolExecutor, as_completed

import numpy as np

from benchmarks._report import publish
from benchmarks.label_accuracy import BOX, Cache
from drumsweep import Params, RunError
from drumsweep.analysis import dataset_metrics
from drumsweep.presets import PRESETS
from drumsweep.runner import run_output
from drumsweep.state import SharedStart

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
#: draws the scoring points (SEED + 1 the random offsets, SEED + 2 the slow scoring points);
#: used for nothing else
SEED = 20270301
#: points drawn from the map's box, and from its slow part (where streaks form), that score
#: the ensemble size chosen at FIXED_POINTS
N_SCORING = 3
SLOW_RPM = (0.5, 1.5)
#: the part of the box where the screen's streak probability is above 0
#: (docs/analysis.md, "What the shipped map shows"): scoring points where P is not 0
STREAK_PART = {"omega_rpm": (0.5, 1.5), "fill": (0.45, 0.6), "size_ratio": (1 / 3, 0.5)}
#: the shipped ensembles, scored against all offsets at the scoring points by ``--shipped``
SHIPPED = ("regime_screen.toml", "regime_map.toml")
OFFSETS = (-0.015, 0.025)
STEP = 0.001
FIXED_POINTS = {
    "Fig. 13 (0.75 rpm, fill 0.5, r 1/3, delta_m 0.01)":
        {"omega_rpm": 0.75, "fill": 0.5, "size_ratio": 1 / 3, "delta_m": 0.01},
    "Fig. 13 at 1.5 rpm, delta_m 0.02":
        {"omega_rpm": 1.5, "fill": 0.5, "size_ratio": 1 / 3, "delta_m": 0.02},
    "A (0.517 rpm, fill 0.514, r 0.441, delta_m 0.014)":
        {"omega_rpm": 0.517, "fill": 0.514, "size_ratio": 0.441, "delta_m": 0.014},
    "B (0.713 rpm, fill 0.489, r 0.569, delta_m 0.010)":
        {"omega_rpm": 0.713, "fill": 0.489, "size_ratio": 0.569, "delta_m": 0.010},
}
RULES = {
    "switch": {"interface_rule": "switch"},
    "smooth 0.02, exact ends": {"interface_rule": "smooth", "f_c_width": 0.02,
                                "bed_boundary": "exact"},
}
LAYER_MODELS = ("paper", "hydrostatic")
#: the unknowns other than the offset, one at a time: name -> Params fields
UNKNOWNS = {
    "nominal": {},
    "omega_i 0.15": {"omega_i_ratio": 0.15},
    "omega_i 0.6": {"omega_i_ratio": 0.6},
    "x_c 0.025": {"x_c": 0.025},
    "x_c 0.1": {"x_c": 0.1},
}
#: the runs of one point and layer model differ in f_c_offset only: one relaxation for all
SHARED_START = SharedStart()
LETTER = {"none": "n", "partial": "p", "streaks": "s", "failed": "x"}
TOLERANCE = 0.05


def random_points(n: int, seed: int = SEED, part: dict | None = None) -> dict:
    """``n`` points drawn from the map's box (or from ``part`` of it), delta_m log-uniform."""
    rng = np.random.default_rng(seed)
    box = {**BOX, **(part or {})}
    out = {}
    for _ in range(n):
        pt = {}
        for k in ("omega_rpm", "fill", "size_ratio", "delta_m"):
            lo, hi = box[k]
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
            ds = run_output(p, "core", 5.0, snapshot_every_rev=None, progress=False,
                            initial=SHARED_START).dataset()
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


def run_all(todo: list, cache: Cache, workers: int) -> None:
    """Compute the (key, Params) pairs of ``todo`` into the cache: this process takes every
    second run, ``workers - 1`` others the rest."""
    if workers < 2 or len(todo) < 2:
        for key, p in todo:
            cache.put(key, one_run(p))
        return
    with ProcessPoolExecutor(workers - 1) as pool:
        futures = {pool.submit(one_run, p): key for key, p in todo[1::2]}
        for key, p in todo[::2]:
            cache.put(key, one_run(p))
            for fut in [f for f in futures if f.done()]:  # kept if the script is stopped
                cache.put(futures.pop(fut), fut.result())
        for fut in as_completed(futures):
            cache.put(futures[fut], fut.result())


def prob(letters: str, idx=None) -> float:
    sel = letters if idx is None else "".join(letters[i] for i in idx)
    return sel.count("s") / len(sel)


def size_errors(cases: list, n: int) -> dict:
    """K -> largest abs(P_K - P_n) over ``cases`` (each a tuple of label strings whose members
    are pooled), K members at the bin centres of every string."""
    out = {}
    for k in range(2, n + 1):
        idx = subset(k, n)
        out[k] = max(abs(prob("".join("".join(s[i] for i in idx) for s in c)) -
                         prob("".join(c))) for c in cases)
    return out


def shipped_offsets() -> dict[str, tuple[float, ...]]:
    """The f_c offsets of each shipped ensemble map, as its spec gives them."""
    from drumsweep.orchestrator.spec import load_spec

    out = {}
    for name in SHIPPED:
        spec = load_spec(os.path.join(ROOT, "sweeps", name))
        out[name] = tuple(float(o) for o in next(a.values for a in spec.axes
                                                 if a.field == "f_c_offset"))
    return out


def shipped_table(letters: dict, offsets: np.ndarray, scoring: dict, rules: dict,
                  step: float) -> str:
    """Each shipped ensemble's P (its offsets, both layer models) against all offsets' at the
    scoring points, with each point's labels."""
    ensembles = shipped_offsets()
    at = {}
    for name, offs in ensembles.items():
        at[name] = [int(np.argmin(np.abs(offsets - o))) for o in offs]
        if any(abs(offsets[i] - o) > 1e-9 for i, o in zip(at[name], offs)):
            raise SystemExit(f"--step {step:g}: the offsets of sweeps/{name} are not all on the "
                             "large ensemble's grid; use --step 0.001")
    worst = dict.fromkeys(ensembles, 0.0)
    head = "".join(f" P, sweeps/{n} ({len(o)} x 2) | difference |" for n, o in ensembles.items())
    rows = [f"| rule | scoring point | labels, paper / hydrostatic layer, f_c_offset "
            f"{offsets[0]:+.3f} ... {offsets[-1]:+.3f} (step {step:g}) | P, all "
            f"{len(offsets)} offsets x 2 layer models |{head}",
            "|---|---|---|---|" + "---|---|" * len(ensembles)]
    for rname in rules:
        for pn in scoring:
            both = [letters[(pn, rname, m, "nominal")] for m in LAYER_MODELS]
            p_all = prob("".join(both))
            row = f"| {rname} | {pn} | `{both[0]}` / `{both[1]}` | {p_all:.2f} |"
            for name, idx in at.items():
                p_k = prob("".join(s[i] for s in both for i in idx))
                row += f" {p_k:.2f} | {abs(p_k - p_all):.2f} |"
                worst[name] = max(worst[name], abs(p_k - p_all))
            rows.append(row)
    verdicts = [f"sweeps/{name}: largest difference {w:.2f}, "
                f"{'within' if w <= TOLERANCE + 1e-12 else 'not within'} {TOLERANCE:g} of the "
                "large ensemble at these points" for name, w in worst.items()]
    offs = "; ".join(f"sweeps/{n}: f_c_offset = {list(o)}" for n, o in ensembles.items())
    return "\n".join(rows) + "\n\n" + "; ".join(verdicts) + f".\n\nOffsets: {offs}."


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="offset step 0.0025, two points")
    ap.add_argument("--cache", default="/tmp/drumsweep-ensemble.json",
                    help="JSON file of cached runs ('' for none)")
    ap.add_argument("--workers", type=int, default=1, help="processes that run (default 1)")
    ap.add_argument("--no-write", action="store_true", help="print only")
    ap.add_argument("--rule", action="append", choices=list(RULES),
                    help="an interface rule to run (repeat for more; default: all)")
    ap.add_argument("--step", type=float, default=STEP,
                    help=f"offset step of the large ensemble (default {STEP})")
    ap.add_argument("--shipped", action="store_true",
                    help="only the shipped ensemble against all offsets at the scoring points "
                         "(section ensemble_shipped)")
    args = ap.parse_args(argv)
    rules = {r: RULES[r] for r in (args.rule or RULES)}
    step = 0.0025 if args.quick else args.step
    offsets = np.round(np.arange(OFFSETS[0], OFFSETS[1] + 1e-9, step), 4)
    chosen = dict(FIXED_POINTS)
    scoring = {**random_points(N_SCORING), **random_points(N_SCORING, SEED + 2,
                                                           {"omega_rpm": SLOW_RPM}),
               **random_points(N_SCORING, SEED + 3, STREAK_PART)}
    if args.quick:
        chosen, scoring = dict(list(chosen.items())[:1]), dict(list(scoring.items())[:1])
    points = {**chosen, **scoring}
    cache = Cache(args.cache or None)
    grid = PRESETS["map"]
    setting = ", ".join(f"{k} {v}" for k, v in grid.items())
    t0 = time.perf_counter()
    # every case: (point, rule, layer model, unknown) -> its offsets; the nominal cases first,
    # the other unknowns at the chosen points on every second offset
    plan = {}
    for uname in ("nominal",) if args.shipped else UNKNOWNS:
        for pname in (scoring if args.shipped else points) if uname == "nominal" else chosen:
            for rname in rules:
                for model in LAYER_MODELS:
                    plan[(pname, rname, model, uname)] = (offsets if uname == "nominal"
                                                          else offsets[::2])

    def params(case, o):
        pname, rname, model, uname = case
        return Params(model="moving", layer_model=model, f_c_offset=float(o), **grid,
                      **points[pname], **RULES[rname], **UNKNOWNS[uname])

    def key(case, o):
        return "|".join(case) + f"|{o:.4f}|" + setting

    todo = [(key(c, o), params(c, o)) for c, offs in plan.items() for o in offs
            if key(c, o) not in cache.data]
    print(f"{len(todo)} runs to do", flush=True)
    run_all(todo, cache, args.workers)
    res = {c: [cache.data[key(c, o)] for o in offs] for c, offs in plan.items()}
    letters = {c: "".join(LETTER[r["regime"]] for r in rs) for c, rs in res.items()}
    if args.shipped:
        text = shipped_table(letters, offsets, scoring, rules, step) + (
            f"\n\nMoving interface, `core`, 5 rev, f_c = \"track\", the `map` preset ({setting}). "
            f"Scoring points (which chose nothing): drawn from the map's box with seed {SEED}, "
            f"from its part at {SLOW_RPM[0]}-{SLOW_RPM[1]} rpm with seed {SEED + 2} and from "
            "the part where the screen's streak probability is above 0 (" +
            ", ".join(f"{k} {lo:.3g}-{hi:.3g}" for k, (lo, hi) in STREAK_PART.items()) +
            f") with seed {SEED + 3}. Median run "
            f"{np.median([r['seconds'] for rs in res.values() for r in rs]):.2f} s; total "
            f"{time.perf_counter() - t0:.0f} s with {args.workers} process(es) (cached runs not "
            "rerun).")
        publish("ensemble_shipped", text, write=not args.no_write,
                command="python -m benchmarks.ensemble --shipped --rule switch")
        return 0

    n = len(offsets)
    lines = [(f"| point | rule | layer model | labels at f_c_offset {offsets[0]:+.3f} ... "
              f"{offsets[-1]:+.3f} (step {step:g}) | changes | P(streaks) | streak counts "
              "(min-max over streak members) |"), "|---|---|---|---|---|---|---|"]
    for c, rs in res.items():
        if c[3] != "nominal":
            continue
        sc = [r["count"] for r in rs if r["regime"] == "streaks"]
        span = f"{min(sc)}-{max(sc)}" if sc else ""
        lines.append(f"| {c[0]} | {c[1]} | {c[2]} | `{letters[c]}` | {flips(letters[c])} | "
                     f"{prob(letters[c]):.2f} | {span} |")
    # the other unknowns: P against the nominal case on the same every-second offsets
    sens = ["| rule | layer model | " + " | ".join(f"P: {u}" for u in UNKNOWNS) +
            " | largest change of P by omega_i or x_c | by the layer model |",
            "|---|---|" + "---|" * (len(UNKNOWNS) + 2)]
    for rname in rules:
        for model in LAYER_MODELS:
            row, worst = [], 0.0
            for uname in UNKNOWNS:
                ps = [prob(letters[(pn, rname, model, uname)]) for pn in chosen]
                base = [prob(letters[(pn, rname, model, "nominal")][::2]) for pn in chosen]
                row.append(", ".join(f"{v:.2f}" for v in ps))
                if uname != "nominal":
                    worst = max(worst, max(abs(a - b) for a, b in zip(ps, base)))
            other = "hydrostatic" if model == "paper" else "paper"
            by_layer = max(abs(prob(letters[(pn, rname, model, "nominal")]) -
                               prob(letters[(pn, rname, other, "nominal")])) for pn in points)
            sens.append(f"| {rname} | {model} | " + " | ".join(row) +
                        f" | {worst:.2f} | {by_layer:.2f} |")
    # ensemble size: K chosen on the chosen points, scored on the scoring points
    rng = np.random.default_rng(SEED + 1)
    ks = [k for k in (3, 5, 7, 9, 11, 15, 21) if k <= n]
    size = [("| rule | members | K offsets (bin centres): largest abs(P_K - P_all) at the "
             "chosen points | smallest K within 0.05 from there on | at that K, the scoring "
             "points | random K offsets, scoring points: 95th percentile at K = 5, 10, 20 |"),
            "|---|---|---|---|---|---|"]
    # members pooled: name -> (layer models, unknowns); with other unknowns than the nominal
    # ones, every second offset of all of them
    pooled = {"paper": (("paper",), ("nominal",)),
              "hydrostatic": (("hydrostatic",), ("nominal",)),
              "both layer models": (LAYER_MODELS, ("nominal",)),
              "both, omega_i and x_c": (LAYER_MODELS, tuple(UNKNOWNS))}
    picked = {}
    for rname in rules:
        for mname, (models, unknowns) in pooled.items():
            every = 1 if unknowns == ("nominal",) else 2
            n = len(offsets[::every])

            def cases(pts, rname=rname, models=models, unknowns=unknowns, every=every):
                return [tuple(letters[(pn, rname, m, u)][::every if u == "nominal" else 1]
                              for m in models for u in unknowns) for pn in pts]
            # with omega_i and x_c (run at the chosen points only): K chosen at the paper's two
            # cases, scored at the two knife-edge points
            pick, score_at = ((chosen, scoring) if unknowns == ("nominal",) else
                              (list(chosen)[:2], list(chosen)[2:]))
            worst = size_errors(cases(pick), n)
            k_ok = next(k for k in range(2, n + 1)
                        if all(worst[j] <= TOLERANCE + 1e-12 for j in range(k, n + 1)))
            score = size_errors(cases(score_at), n)[k_ok] if k_ok < n else 0.0
            picked[(rname, mname)] = (k_ok, n, offsets[::every][subset(k_ok, n)])
            rand = []
            for k in (5, 10, 20):
                if k < n and score_at:
                    errs = []
                    for c in cases(score_at):
                        for _ in range(200):
                            idx = rng.choice(n, k, replace=False)
                            errs.append(abs(prob("".join("".join(s[i] for i in idx) for s in c))
                                            - prob("".join(c))))
                    rand.append(f"{np.percentile(errs, 95):.2f}")
            size.append(f"| {rname} | {mname} (of {n}) | " +
                        ", ".join(f"K={k}: {worst[k]:.2f}" for k in ks if k < n) +
                        f" | {k_ok} | {score:.2f} | {', '.join(rand)} |")
    chosen_sets = "; ".join(
        f"{r}, {m}: K = {k} of {nn}, f_c_offset = [{', '.join(f'{o:g}' for o in offs)}]"
        for (r, m), (k, nn, offs) in picked.items() if m.startswith("both"))
    seconds = [r["seconds"] for rs in res.values() for r in rs]
    text = ("\n".join(lines) + "\n\n" + "\n".join(sens) + "\n\n" + "\n".join(size) + (
        f"\n\nOffsets chosen (pooled over both layer models, and also over omega_i / omega "
        f"0.15, 0.3, 0.6 and x_c 0.025, 0.05, 0.1 R): {chosen_sets}."
        "\n\nn none, p partial, s streaks, x failed. Moving interface, `core`, 5 rev, "
        f"f_c = \"track\", the sweep grid (`map` preset: {setting}); "
        "smooth 0.02, exact ends = `interface_rule=\"smooth\"`, `f_c_width=0.02`, "
        "`bed_boundary=\"exact\"`. P(streaks): share of the members labelled \"streaks\". "
        "Chosen points: the four named ones (the paper's cases and the knife-edge points, "
        "which choose K); scoring points: drawn from the map's box with seed "
        f"{SEED}, from its part at {SLOW_RPM[0]}-{SLOW_RPM[1]} rpm with seed {SEED + 2} and "
        "from the part where the screen's streak probability is above 0 (" +
        ", ".join(f"{k} {lo:.3g}-{hi:.3g}" for k, (lo, hi) in STREAK_PART.items()) +
        f") with seed {SEED + 3}, which chose nothing. With omega_i and x_c pooled (run at the chosen points only) K "
        "is chosen at the two Fig. 13 points and scored at A and B. Second table, at the "
        "chosen points: P at each point "
        "(in the order of the first table) with omega_i / omega 0.15 or 0.6 or x_c 0.025 or "
        "0.1 R instead of the paper's 0.3 and 0.05 R (every second offset; nominal: all), the "
        "largest change of P against the nominal P on the same offsets; the last column "
        "compares the two layer models at all points. Third table: P from K of the offsets "
        "against all of them, per layer model and with both pooled; random draws seeded "
        f"{SEED + 1}. Median run {np.median(seconds):.2f} s; total "
        f"{time.perf_counter() - t0:.0f} s with {args.workers} process(es) (cached runs not "
        f"rerun); rules run: {', '.join(rules)}."))
    publish("ensemble", text, write=not args.no_write)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
