"""Regime-label accuracy against cost on a random sample of the regime map.

Run from the repository root:  python -m benchmarks.label_accuracy [--quick] [--fine K]

A fixed-seed random sample of the box of sweeps/regime_map.toml (omega
0.5-3 rpm, fill 0.2-0.8, size ratio 1/3-2/3, delta_m 0.005-0.02 log-uniform,
f_c_offset -0.015..0.025; 40 points, --quick: 12), each run as the map runs
it: moving interface, ``core`` scene, 5 rev, f_c = "track". Every setting
(the presets of drumsweep/presets.py that fit the CPU budget and a grid
ladder of both schemes) runs every point with both layer models.

The reference of each layer model is MUSCL at n_x = 400 (n_r 200, n_theta
1600, cfl 0.5); its next-coarser level is MUSCL at n_x = 200 (n_r 100,
n_theta 800). The reference counts as converged if the two agree on at least
95 % of the labels. ``--fine K`` also runs MUSCL at n_x = 800 (n_r 400,
n_theta 3200) on the first K points (about a minute per run) and reports how
it agrees with the reference there.

For every setting: cost per run (median wall time of the compiled loop plus
the set-up, and the median number of cell updates n_steps * n_x, which does
not depend on the machine's load), label agreement with the reference of the
same layer model, mean |streak count error| and mean |penetration error|.
Per-point results are cached in a JSON file (``--cache``) so that an
interrupted run resumes. Prints the table, writes the section between the
markers in docs/benchmarks.md and the figure docs/figures/label_accuracy.png.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
import warnings

import numpy as np

from benchmarks._report import publish
from benchmarks.convergence import HYDRO_TAU  # the hydrostatic layer's reference time constant
from drumsweep import Params, RunError, run
from drumsweep.analysis import dataset_metrics
from drumsweep.presets import PRESETS

SEED = 20261216
BOX = {"omega_rpm": (0.5, 3.0), "fill": (0.2, 0.8), "size_ratio": (1 / 3, 2 / 3),
       "delta_m": (0.005, 0.02), "f_c_offset": (-0.015, 0.025)}
LAYER_MODELS = ("paper", "hydrostatic")
REFERENCE = "MUSCL 400"
COARSER = "MUSCL 200"
FINE = "MUSCL 800"
FIGURE = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "docs",
                      "figures", "label_accuracy.png")


def grid(scheme: str, n_x: int, cfl: float) -> dict:
    """A setting refining n_x, n_r = n_x / 2 and n_theta = max(800, 4 n_x) together."""
    return {"scheme": scheme, "n_x": n_x, "n_r": n_x // 2, "n_theta": max(800, 4 * n_x),
            "dt_policy": "cfl", "cfl": cfl}


# name -> Params fields; the "reference" preset (n_x = 1600, ~2 min a run) is left out
SETTINGS = {
    "preset fast": dict(PRESETS["fast"]),
    "preset default": dict(PRESETS["default"]),
    "preset accurate": dict(PRESETS["accurate"]),
    "preset paper": dict(PRESETS["paper"]),
    "upwind 100": grid("upwind", 100, 0.9),
    "upwind 260": grid("upwind", 260, 0.9),
    "upwind 280": grid("upwind", 280, 0.9),
    "upwind 300": grid("upwind", 300, 0.9),
    "upwind 400": grid("upwind", 400, 0.9),
    "MUSCL 64": grid("muscl", 64, 0.5),
    "MUSCL 80": grid("muscl", 80, 0.5),
    COARSER: grid("muscl", 200, 0.5),
    REFERENCE: grid("muscl", 400, 0.5),
}


def sample(n: int, seed: int = SEED) -> list[dict]:
    """``n`` points of the regime-map box (delta_m log-uniform, the rest uniform)."""
    rng = np.random.default_rng(seed)
    pts = []
    for _ in range(n):
        u = rng.random(len(BOX))
        pt = {}
        for k, (name, (lo, hi)) in enumerate(BOX.items()):
            if name == "delta_m":
                pt[name] = float(lo * (hi / lo) ** u[k])
            else:
                pt[name] = float(lo + (hi - lo) * u[k])
        pts.append(pt)
    return pts


def one_run(point: dict, setting: dict, layer_model: str) -> dict:
    """Regime, streak count, penetration and cost of one map run."""
    extra = {"pressure_tau_rev": HYDRO_TAU} if layer_model == "hydrostatic" else {}
    p = Params(model="moving", f_c="track", layer_model=layer_model, **extra, **point, **setting)
    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ds = run(p, "core", 5.0, snapshot_every_rev=None, progress=False)
    except RunError as exc:
        return {"regime": "failed", "count": -1, "penetration": math.nan,
                "seconds": time.perf_counter() - t0, "cell_updates": math.nan,
                "defect": math.nan, "error": str(exc)}
    m = dataset_metrics(ds)
    return {"regime": str(m["regime"].values), "count": int(m["streak_count"]),
            "penetration": float(m["streak_penetration"]),
            "seconds": float(ds.attrs["wall_time"] + ds.attrs["init_time"]),
            "cell_updates": float(ds.attrs["n_steps"]) * p.n_x,
            "defect": float(ds.attrs["volume_created_fraction"])}


class Cache:
    """Per-point results in a JSON file, written after every run."""

    def __init__(self, path: str | None):
        self.path = path
        self.data = {}
        if path and os.path.exists(path):
            with open(path) as fh:
                self.data = json.load(fh)

    def get(self, key: str, compute):
        if key not in self.data:
            self.put(key, compute())
        return self.data[key]

    def put(self, key: str, value) -> None:
        self.data[key] = value
        if self.path:
            tmp = self.path + ".tmp"
            with open(tmp, "w") as fh:
                json.dump(self.data, fh)
            os.replace(tmp, self.path)


def compare(res: list[dict], ref: list[dict]) -> dict:
    """Label agreement, mean |count error| and mean |penetration error| of ``res`` against ``ref``."""
    ok = [a["regime"] != "failed" and b["regime"] != "failed" for a, b in zip(res, ref)]
    pairs = [(a, b) for a, b, good in zip(res, ref, ok) if good]
    if not pairs:
        return {"agree": math.nan, "count_err": math.nan, "pen_err": math.nan, "n": 0}
    return {"agree": float(np.mean([a["regime"] == b["regime"] for a, b in pairs])),
            "count_err": float(np.mean([abs(a["count"] - b["count"]) for a, b in pairs])),
            "pen_err": float(np.mean([abs(a["penetration"] - b["penetration"]) for a, b in pairs])),
            "n": len(pairs)}


def figure(rows: list[dict], path: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.2), constrained_layout=True)
    for model, marker, colour in (("paper", "o", "tab:blue"), ("hydrostatic", "s", "tab:orange")):
        sub = [r for r in rows if r["layer_model"] == model and r["setting"] != REFERENCE]
        ax.scatter([r["seconds"] for r in sub], [100 * r["agree"] for r in sub], marker=marker,
                   color=colour, label=f"{model} layer (vs its MUSCL 400 reference)")
        above = model == "paper"  # paper labels above the markers, hydrostatic ones below
        for r in sub:
            ax.annotate(r["setting"].replace("preset ", ""), (r["seconds"], 100 * r["agree"]),
                        textcoords="offset points", xytext=(3, 4 if above else -5), fontsize=7,
                        color=colour, rotation=0 if above else -35,
                        va="bottom" if above else "top", rotation_mode="anchor")
    ax.axhline(95, color="grey", lw=0.8, ls="--")
    ax.text(0.01, 95.5, "95 %", fontsize=7, color="grey", transform=ax.get_yaxis_transform())
    ax.set_xscale("log")
    ax.margins(x=0.12)
    ax.set_xlabel("cost per run [s] (median, set-up + time loop, shared 2-core machine)")
    ax.set_ylabel("regime labels equal to the reference [%]")
    ax.set_ylim(min(60, 5 * math.floor(min(100 * r["agree"] for r in rows) / 5) - 5), 101)
    ax.set_title("Regime-label accuracy against cost (moving interface, core, 5 rev)",
                 fontsize=9)
    ax.legend(fontsize=7, loc="lower right")
    os.makedirs(os.path.dirname(path), exist_ok=True)
    fig.savefig(path, dpi=150)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="12 points instead of 40")
    ap.add_argument("--points", type=int, default=None, help="number of sample points")
    ap.add_argument("--fine", type=int, default=0, metavar="K",
                    help="also run MUSCL 800 on the first K points")
    ap.add_argument("--cache", default="/tmp/drumsweep-label-accuracy.json",
                    help="JSON file of per-point results ('' for none)")
    ap.add_argument("--no-write", action="store_true", help="print only")
    args = ap.parse_args(argv)
    n = args.points or (12 if args.quick else 40)
    pts = sample(n)
    cache = Cache(args.cache or None)
    reused = any(k.startswith(FINE) for k in cache.data)
    settings = dict(SETTINGS)
    results: dict[tuple[str, str], list[dict]] = {}
    for model in LAYER_MODELS:
        for name, setting in settings.items():
            results[name, model] = [
                cache.get(f"{name}|{model}|{SEED}|{i}", lambda i=i, s=setting, m=model: one_run(pts[i], s, m))
                for i in range(n)]
            done = results[name, model]
            print(f"{model:12s} {name:16s} {''.join(r['regime'][0] for r in done)}", flush=True)
    fine = {}
    if args.fine:
        k = min(args.fine, n)
        for model in LAYER_MODELS:
            fine[model] = [cache.get(f"{FINE}|{model}|{SEED}|{i}",
                                     lambda i=i, m=model: one_run(pts[i], grid("muscl", 800, 0.5), m))
                           for i in range(k)]
            print(f"{model:12s} {FINE:16s} {''.join(r['regime'][0] for r in fine[model])}",
                  flush=True)
    total = sum(r["seconds"] for res in list(results.values()) + list(fine.values()) for r in res)
    rows = []
    for model in LAYER_MODELS:
        ref = results[REFERENCE, model]
        for name in settings:
            res = results[name, model]
            c = compare(res, ref)
            secs = [r["seconds"] for r in res if r["regime"] != "failed"]
            cells = [r["cell_updates"] for r in res if r["regime"] != "failed"]
            rows.append({"setting": name, "layer_model": model, **c,
                         "seconds": float(np.median(secs)), "cells": float(np.median(cells)),
                         "defects": int(sum(r["defect"] > 1e-3 for r in res if r["regime"] != "failed")),
                         "failed": int(sum(r["regime"] == "failed" for r in res))})
    base = next(r for r in rows if r["setting"] == "preset default" and r["layer_model"] == "paper")
    header = ("| layer model | setting | Params | cost per run | cell updates (x default) | "
              "labels = reference | mean abs(count error) | mean abs(penetration error) | "
              "runs with defect > 1e-3 |")
    table = [header, "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        s = settings[r["setting"]]
        desc = f"{s['scheme']}, n_x {s['n_x']}, n_theta {s['n_theta']}, " + (
            f"cfl {s['cfl']}" if s["dt_policy"] == "cfl" else f"dt {s['dt_fixed']:g}/omega")
        ref_mark = " (reference)" if r["setting"] == REFERENCE else ""
        table.append(
            f"| {r['layer_model']} | {r['setting']}{ref_mark} | {desc} | {r['seconds']:.2f} s | "
            f"{r['cells'] / base['cells']:.2f} | {100 * r['agree']:.1f} % ({r['n']}) | "
            f"{r['count_err']:.2f} | {r['pen_err']:.3f} | {r['defects']}"
            + (f", {r['failed']} failed" if r["failed"] else "") + " |")
    lines = []
    for model in LAYER_MODELS:
        c = compare(results[COARSER, model], results[REFERENCE, model])
        verdict = "converged" if c["agree"] >= 0.95 else "not converged"
        lines.append(f"- {model}: the reference (MUSCL 400) and its next-coarser level (MUSCL 200) "
                     f"give the same label at {100 * c['agree']:.1f} % of the {c['n']} points: "
                     f"{verdict} on labels (criterion 95 %).")
        if model in fine:
            k = len(fine[model])
            c8 = compare(fine[model], results[REFERENCE, model][:k])
            c42 = compare(results[COARSER, model][:k], results[REFERENCE, model][:k])
            lines.append(f"  On the first {k} points MUSCL 800 agrees with MUSCL 400 on "
                         f"{100 * c8['agree']:.1f} % of the labels (mean abs(count error) "
                         f"{c8['count_err']:.2f}), MUSCL 200 with MUSCL 400 on "
                         f"{100 * c42['agree']:.1f} %.")
    cross = compare(results[REFERENCE, "hydrostatic"], results[REFERENCE, "paper"])
    lines.append(f"- The two layer models' references give the same label at "
                 f"{100 * cross['agree']:.1f} % of the points.")
    for model in LAYER_MODELS:
        good = sorted((r for r in rows if r["layer_model"] == model and r["agree"] >= 0.95
                       and r["setting"] != REFERENCE), key=lambda r: r["seconds"])
        mine = next(r for r in rows if r["layer_model"] == model and r["setting"] == "preset default")
        if good:
            g = good[0]
            lines.append(
                f"- Sweep default, {model} layer: the cheapest setting with at least 95 % of the "
                f"reference's labels is {g['setting']} ({100 * g['agree']:.1f} %) at "
                f"{g['seconds'] / base['seconds']:.2f}x the per-run cost of today's default "
                f"(paper layer, upwind n_x 200), which gives {100 * mine['agree']:.1f} %.")
    text = "\n".join(table) + "\n\n" + "\n".join(lines) + (
        f"\n\n{n} points of the regime-map box (seed {SEED}; omega 0.5-3 rpm, fill 0.2-0.8, "
        "size ratio 1/3-2/3, delta_m 0.005-0.02 log-uniform, f_c_offset -0.015..0.025), moving "
        "interface, `core`, 5 rev, f_c = \"track\"; each setting against the MUSCL 400 run of "
        f"the same layer model (hydrostatic: pressure_tau_rev = {HYDRO_TAU}); n_r = n_x / 2, "
        "n_theta = max(800, 4 n_x) for the grid ladder; "
        "the presets as in drumsweep/presets.py, the n_x = 1600 `reference` preset left out for "
        "cost). Cost: median over the points of set-up plus time loop on the shared 2-core "
        "machine (expect +-30 %; the settings ran one after another, so the load differed "
        "between them; benchmarks/hydro_cost.py runs the two layer models interleaved for "
        "their ratio per point); cell updates = layer steps x n_x, relative to the paper "
        "layer's default, do not depend on the load. Labels: none / partial / streaks "
        f"(docs/analysis.md). Sum of the run times: {total / 60:.0f} min"
        + (" (the MUSCL 800 runs taken from --cache, where earlier runs left them)"
           if reused else "") + ".")
    publish("label_accuracy", text, write=not args.no_write)
    if not args.no_write:
        figure(rows, FIGURE)
        print(f"wrote {FIGURE}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
