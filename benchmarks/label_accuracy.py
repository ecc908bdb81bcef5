"""Regime-label accuracy against cost: which setting the regime map should run on.

Run from the repository root:  python -m benchmarks.label_accuracy [--quick] [--jobs 2] [--fine K]

Every run is a map run: moving interface, ``core`` scene, 5 rev, f_c = "track",
both layer models (the hydrostatic one with pressure_tau_rev = 0.5). Each setting
is scored against the reference of the same layer model, MUSCL at n_x = 400
(n_r 200, n_theta 1600, cfl 0.5), on four point sets (sizes: ``SIZES``; ``--quick``
takes a few points of each and five settings, a check that the study runs):

- ``choose``: 40 random points of the box of sweeps/regime_screen.toml (omega
  0.5-3 rpm, fill 0.2-0.8, size ratio 1/3-2/3, delta_m 0.005-0.02 log-uniform,
  f_c_offset -0.015..0.025), seed ``SEEDS["choose"]``: the sample the sweep default
  is chosen on;
- ``score``: 40 fresh points of the same box, seed ``SEEDS["score"]``, on which
  nothing was chosen: the out-of-sample label share;
- ``strata``: a sample stratified by the reference's label, up to 8 points per label
  and layer model, taken in order from the score points and then from points of the
  corner where the paper's mixture makes streaks (``STREAK_BOX``, ``NEAR_PAPER``; seeds
  ``SEEDS["pool"]`` + 0, 1), so that every regime is present;
- ``scans``: the paper's mixture (size ratio 1/3, delta_m 0.01, f_c_offset 0.005)
  at 10 rates of 0.5..3 rpm (fill 0.5) and 10 fills of 0.2..0.8 (0.75 rpm), scored as the
  issue asks: how many regimes differ from the reference's, and whether every
  streak count where the reference says "streaks" is within 1.

``--fine K`` also runs MUSCL at n_x = 800 (minutes a run) on the first K ``score``
points and on the ``choose``, ``score`` and ``scans`` points where MUSCL 200 or the sweep
default disagree with MUSCL 400, to show whether the reference is converged there.

Costs: every run records its thread's CPU time (set-up and time loop) and its cell
updates (layer steps x n_x). Since the machine is shared, the cost column is
measured apart (``cost_pass``): a few points of ``choose`` run by every setting in
turn, round after round in one process, and each setting's cost is the median of
its per-point ratio to the ``BASE`` setting's time times that setting's median time.

Adaptive fidelity (``drumsweep.fidelity``): a run labelled by two cheap settings is
kept if they agree and its metrics are away from the thresholds, and run again
on the fine setting otherwise; its label share and mean cost are scored like a
setting. Per-run results are cached in a JSON file (``--cache``), keyed by the
point, the setting's fields and the layer model, so that an interrupted study
resumes. Prints the tables, writes the section between the markers in
docs/benchmarks.md and the figure docs/figures/label_accuracy.png.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import time
import warnings
from concurrent.futures import ProcessPoolExecutor, as_completed

import numpy as np

from benchmarks._report import publish
from benchmarks.convergence import HYDRO_TAU  # the hydrostatic layer's reference time constant
from drumsweep import Params, RunError, run
from drumsweep.analysis import dataset_metrics
from drumsweep.fidelity import escalate
from drumsweep.presets import PRESETS

SEEDS = {"choose": 20261216, "score": 20270501, "pool": 20270502}
BOX = {"omega_rpm": (0.5, 3.0), "fill": (0.2, 0.8), "size_ratio": (1 / 3, 2 / 3),
       "delta_m": (0.005, 0.02), "f_c_offset": (-0.015, 0.025)}
#: the corner where the paper's mixture forms streaks (docs/benchmarks.md, the scans), and the
#: part of it near the paper's mixture, where most of the reference's streaks are
STREAK_BOX = {**BOX, "omega_rpm": (0.5, 2.0), "fill": (0.4, 0.65), "size_ratio": (1 / 3, 0.45)}
NEAR_PAPER = {"omega_rpm": (0.5, 1.8), "fill": (0.45, 0.6), "size_ratio": (1 / 3, 0.4),
              "delta_m": (0.008, 0.012), "f_c_offset": (0.0, 0.01)}
#: the sizes of the study and of its --quick form: points of the choose and score samples,
#: extra points of STREAK_BOX and NEAR_PAPER in the pool of the stratified sample, points per
#: label taken from it, the scan points run, and the settings run
SIZES = {
    "full": {"choose": 40, "score": 40, "extra": (6, 6), "per_label": 8, "scans": None,
             "settings": None},
    "quick": {"choose": 4, "score": 4, "extra": (2, 2), "per_label": 2,
              "scans": ((0.75, 2.5), (0.45,)),
              "settings": ("preset default", "upwind 280", "MUSCL4 140", "MUSCL 200",
                           "MUSCL 400")},
}
PAPER_MIXTURE = {"size_ratio": 1 / 3, "delta_m": 0.01, "f_c_offset": 0.005}
#: the scans, finer where the reference's regime changes (about 1.9 rpm; fill 0.45 and 0.65)
SCAN_OMEGA = [0.5, 0.75, 1.0, 1.25, 1.5, 1.75, 1.875, 2.0, 2.5, 3.0]  # rpm, fill 0.5
SCAN_FILL = [0.2, 0.3, 0.4, 0.45, 0.5, 0.55, 0.6, 0.65, 0.7, 0.8]  # at 0.75 rpm
LAYER_MODELS = ("paper", "hydrostatic")
REFERENCE = "MUSCL 400"
COARSER = "MUSCL 200"
FINE = "MUSCL 800"
BASE = "upwind 280"  # the sweep default before MUSCL4 140, the unit of the cost column
ADAPTIVE = ("adaptive", "upwind 100", "MUSCL4 80", "MUSCL4 200")  # name, cheap, cheap, fine
MARGINS = (0, 0.0)  # escalate()'s count_margin and penetration_margin
FIGURE = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "docs",
                      "figures", "label_accuracy.png")


def grid(scheme: str, n_x: int, cfl: float, **extra) -> dict:
    """A setting refining n_x, n_r = n_x / 2 and n_theta = max(800, 4 n_x) together."""
    return {"scheme": scheme, "n_x": n_x, "n_r": n_x // 2, "n_theta": max(800, 4 * n_x),
            "dt_policy": "cfl", "cfl": cfl, **extra}


# name -> Params fields; the "reference" preset (n_x = 1600, ~2 min a run) is left out
SETTINGS = {
    "preset default": dict(PRESETS["default"]),
    BASE: {"scheme": "upwind", "n_x": 280, "n_theta": 1120, "dt_policy": "cfl", "cfl": 0.9},
    "upwind 100": grid("upwind", 100, 0.9),
    "MUSCL4 80": grid("muscl4", 80, 1.35),
    "MUSCL4 100": grid("muscl4", 100, 1.35),
    "MUSCL4 140": grid("muscl4", 140, 1.35),
    "MUSCL4 140, pressure per step": grid("muscl4", 140, 1.35, pressure_split="step"),
    "MUSCL4 200": grid("muscl4", 200, 1.35),
    COARSER: grid("muscl", 200, 0.5),
    REFERENCE: grid("muscl", 400, 0.5),
}
FINE_GRID = grid("muscl", 800, 0.5)  # the check of the reference
#: the setting of PRESETS["map"], the sweep default
SWEEP_DEFAULT = "MUSCL4 140"


def draw(n: int, seed: int, box: dict = BOX) -> list[dict]:
    """``n`` points of ``box`` (delta_m log-uniform, the rest uniform)."""
    rng = np.random.default_rng(seed)
    pts = []
    for _ in range(n):
        u = rng.random(len(box))
        pt = {}
        for k, (name, (lo, hi)) in enumerate(box.items()):
            pt[name] = float(lo * (hi / lo) ** u[k]) if name == "delta_m" else float(
                lo + (hi - lo) * u[k])
        pts.append(pt)
    return pts


def point_sets(size: dict) -> dict[str, list[dict]]:
    """The point sets of a study of ``size`` (an entry of SIZES)."""
    omegas, fills = size["scans"] or (SCAN_OMEGA, SCAN_FILL)
    score = draw(size["score"], SEEDS["score"])
    extra = [p for k, (n, box) in enumerate(zip(size["extra"], (STREAK_BOX, NEAR_PAPER)))
             for p in draw(n, SEEDS["pool"] + k, box)]
    omega_scan = [{**PAPER_MIXTURE, "omega_rpm": w, "fill": 0.5} for w in omegas]
    fill_scan = [{**PAPER_MIXTURE, "omega_rpm": 0.75, "fill": round(f, 4)} for f in fills]
    return {"choose": draw(size["choose"], SEEDS["choose"]), "score": score,
            "pool": score + extra, "omega_scan": omega_scan, "fill_scan": fill_scan,
            "scans": omega_scan + fill_scan}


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
                "seconds": time.perf_counter() - t0, "cpu": math.nan, "cell_updates": math.nan,
                "defect": math.nan, "error": str(exc)}
    m = dataset_metrics(ds)
    return {"regime": str(m["regime"].values), "count": int(m["streak_count"]),
            "penetration": float(m["streak_penetration"]),
            "seconds": float(ds.attrs["wall_time"] + ds.attrs["init_time"]),
            "cpu": float(ds.attrs["cpu_time"]),
            "cell_updates": float(ds.attrs["n_steps"]) * p.n_x,
            "defect": float(ds.attrs["volume_created_fraction"])}


def key(point: dict, setting: dict, layer_model: str) -> str:
    return json.dumps([point, setting, layer_model], sort_keys=True)


class Cache:
    """Per-run results in a JSON file, written after every run."""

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

    def put(self, k: str, value: dict) -> None:
        self.data[k] = value
        if self.path:
            tmp = self.path + ".tmp"
            with open(tmp, "w") as fh:
                json.dump(self.data, fh)
            os.replace(tmp, self.path)


def _task(args):
    return args[0], one_run(*args[1:])


def run_all(cache: Cache, tasks: list[tuple[dict, dict, str]], jobs: int) -> None:
    """Run the tasks missing from ``cache``, ``jobs`` at a time, caching each result."""
    todo, seen = [], set()
    for point, setting, model in tasks:
        k = key(point, setting, model)
        if k not in cache.data and k not in seen:
            seen.add(k)
            todo.append((k, point, setting, model))
    if not todo or jobs == 0:
        return
    print(f"{len(todo)} runs to do", flush=True)
    if jobs <= 1:
        for i, t in enumerate(todo):
            cache.put(*_task(t))
            print(f"  {i + 1}/{len(todo)}", flush=True)
        return
    with ProcessPoolExecutor(max_workers=jobs) as ex:
        for i, fut in enumerate(as_completed([ex.submit(_task, t) for t in todo])):
            cache.put(*fut.result())
            if (i + 1) % 10 == 0:
                print(f"  {i + 1}/{len(todo)}", flush=True)


#: a run the cache does not hold yet (a study read with --no-run before it finished)
MISSING = {"regime": "missing", "count": -1, "penetration": math.nan, "cell_updates": math.nan}
NO_LABEL = ("failed", "missing")


def results(cache: Cache, points: list[dict], setting: dict, model: str) -> list[dict]:
    return [cache.data.get(key(p, setting, model), MISSING) for p in points]


def compare(res: list[dict], ref: list[dict]) -> dict:
    """Label agreement, mean |count error| and the misses of ``res`` against ``ref``."""
    pairs = [(a, b) for a, b in zip(res, ref) if not {a["regime"], b["regime"]} & set(NO_LABEL)]
    if not pairs:
        return {"agree": math.nan, "count_err": math.nan, "n": 0, "hits": 0}
    hits = sum(a["regime"] == b["regime"] for a, b in pairs)
    return {"agree": hits / len(pairs), "hits": hits, "n": len(pairs),
            "count_err": float(np.mean([abs(a["count"] - b["count"]) for a, b in pairs]))}


def scan_score(res: list[dict], ref: list[dict]) -> dict:
    """The issue's scan criterion: regimes that differ, and streak counts off by more than 1
    where the reference says "streaks"."""
    pairs = [(a, b) for a, b in zip(res, ref) if "missing" not in (a["regime"], b["regime"])]
    differ = sum(a["regime"] != b["regime"] for a, b in pairs)
    off = sum(abs(a["count"] - b["count"]) > 1 for a, b in pairs if b["regime"] == "streaks")
    return {"differ": differ, "count_off": off, "ok": differ <= 1 and off == 0,
            "n": len(pairs), "of": len(res)}


def stratified(cache: Cache, pool: list[dict], model: str, per_label: int) -> list[dict]:
    """Up to ``per_label`` pool points per reference label (in pool order)."""
    ref = results(cache, pool, SETTINGS[REFERENCE], model)
    out, taken = [], {}
    for p, r in zip(pool, ref):
        if r["regime"] not in NO_LABEL and taken.get(r["regime"], 0) < per_label:
            taken[r["regime"]] = taken.get(r["regime"], 0) + 1
            out.append(p)
    return out


def cost_pass(names: list[str], points: list[dict], rounds: int) -> dict[str, float]:
    """Per-run CPU seconds of each setting (paper layer): every setting in turn on every point,
    ``rounds`` times, in this process; the median over points and rounds of the ratio to the
    ``BASE`` run of the same point and round, times BASE's median."""
    for name in names:  # compile (or load) every kernel the settings need
        one_run(points[0], dict(SETTINGS[name], n_x=32, n_r=16, n_theta=800), "paper")
    times = {n: [] for n in names}
    for _ in range(rounds):
        for p in points:
            row = {n: one_run(p, SETTINGS[n], "paper")["cpu"] for n in names}
            for n in names:
                times[n].append((row[n], row[BASE]))
    base = statistics.median(b for _, b in times[BASE])
    return {n: base * statistics.median(a / b for a, b in v) for n, v in times.items()}


def cached_cost(cache: Cache, points: list[dict], name: str, base_cost: float) -> float:
    """A setting's cost from the study's own runs (paper layer): the median of its per-point
    ratio of CPU time to BASE's, times ``base_cost``."""
    ratios = [a["cpu"] / b["cpu"] for a, b in zip(
        results(cache, points, SETTINGS[name], "paper"),
        results(cache, points, SETTINGS[BASE], "paper"))
        if not {a["regime"], b["regime"]} & set(NO_LABEL)]
    return base_cost * statistics.median(ratios) if ratios else math.nan


def adaptive(cheap_a: list[dict], cheap_b: list[dict],
             fine: list[dict]) -> tuple[list[dict], float]:
    """The labels of the adaptive policy and the share of runs it escalated."""
    out, n_up = [], 0
    for a, b, f in zip(cheap_a, cheap_b, fine):
        if "missing" in (a["regime"], b["regime"]):
            out.append(MISSING)
        elif escalate(a, b, *MARGINS):
            out.append(f)
            n_up += 1
        else:
            out.append(b)
    return out, n_up / max(len(out), 1)


def figure(rows: list[dict], default: str, path: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.4), constrained_layout=True)
    for model, marker, colour in (("paper", "o", "tab:blue"), ("hydrostatic", "s", "tab:orange")):
        sub = [r for r in rows if r["layer_model"] == model and r["setting"] != REFERENCE]
        ax.scatter([r["cost"] for r in sub], [100 * r["agree"] for r in sub], marker=marker,
                   color=colour, label=f"{model} layer (vs its MUSCL 400 reference)")
        above = model == "paper"
        for r in sub:
            ax.annotate(r["setting"].replace("preset ", ""), (r["cost"], 100 * r["agree"]),
                        textcoords="offset points", xytext=(3, 4 if above else -5), fontsize=6.5,
                        color=colour, rotation=0 if above else -35,
                        va="bottom" if above else "top", rotation_mode="anchor")
        mine = [r for r in sub if r["setting"] == default]
        ax.scatter([r["cost"] for r in mine], [100 * r["agree"] for r in mine], s=160,
                   facecolors="none", edgecolors="k", linewidths=1.2)
    ax.scatter([], [], s=160, facecolors="none", edgecolors="k", label=f"sweep default ({default})")
    ax.axhline(97, color="grey", lw=0.8, ls="--")
    ax.text(0.01, 97.3, "97 %", fontsize=7, color="grey", transform=ax.get_yaxis_transform())
    ax.set_xscale("log")
    ax.margins(x=0.12)
    ax.set_xlabel("CPU time per map run [s] (set-up + time loop, one core)")
    ax.set_ylabel("labels equal to the reference, fresh sample [%]")
    shares = [100 * r["agree"] for r in rows if math.isfinite(r["agree"])]
    low = 5 * math.floor(min(shares) / 5) - 5 if shares else 60
    ax.set_ylim(min(60, low), 101)
    ax.set_title("Regime labels against cost (moving interface, core, 5 rev)", fontsize=9)
    ax.legend(fontsize=7, loc="lower right")
    os.makedirs(os.path.dirname(path), exist_ok=True)
    fig.savefig(path, dpi=150)
    plt.close(fig)


def fine_points(cache: Cache, sets: dict, k: int) -> dict[str, list[dict]]:
    """Per layer model: the choose, score and scan points where MUSCL 200 or the sweep default
    disagree with MUSCL 400, and the first ``k`` score points."""
    out = {}
    for model in LAYER_MODELS:
        pts = []
        for name in ("score", "choose", "scans"):
            ref = results(cache, sets[name], SETTINGS[REFERENCE], model)
            for setting in (SWEEP_DEFAULT, COARSER):
                res = results(cache, sets[name], SETTINGS[setting], model)
                pts += [p for p, a, b in zip(sets[name], res, ref)
                        if a["regime"] != b["regime"] and p not in pts]
            if name == "score":
                pts += [p for p in sets["score"][:k] if p not in pts]
        out[model] = pts
    return out


def scan_fields(res: list[dict], ref: list[dict], sets: dict) -> dict:
    """The scans' criterion on each scan and the label of the Fig. 13 point (0.75 rpm, fill
    0.5) for the results ``res`` of ``sets["scans"]`` against the reference's ``ref``."""
    k = len(sets["omega_scan"])
    fig13 = [p["omega_rpm"] for p in sets["omega_scan"]].index(0.75)
    return {"scan_omega": scan_score(res[:k], ref[:k]), "scan_fill": scan_score(res[k:], ref[k:]),
            "fig13": (res[fig13]["regime"], res[fig13]["count"]),
            "fig13_ok": res[fig13]["regime"] == ref[fig13]["regime"]}


def score_setting(cache: Cache, sets: dict, strata: dict, name: str, model: str) -> dict:
    """Agreement with the reference on every point set, and the scans' criterion."""
    setting, ref = SETTINGS[name], SETTINGS[REFERENCE]
    row = {"setting": name, "layer_model": model}
    for set_name, pts in (("choose", sets["choose"]), ("score", sets["score"]),
                          ("strata", strata[model])):
        row[set_name] = compare(results(cache, pts, setting, model),
                                results(cache, pts, ref, model))
    row.update(scan_fields(results(cache, sets["scans"], setting, model),
                           results(cache, sets["scans"], ref, model), sets))
    cells = [r["cell_updates"] for r in results(cache, sets["choose"], setting, model)
             if r["regime"] not in NO_LABEL]
    row["cells"] = statistics.median(cells) if cells else math.nan
    return row


def adaptive_row(cache: Cache, sets: dict, strata: dict, model: str, costs: dict) -> dict:
    """``score_setting`` for the adaptive policy ``ADAPTIVE``; its cost is the mean over the
    score sample of the two cheap runs plus the fine run where it escalated."""
    name, a, b, fine = ADAPTIVE
    ref = SETTINGS[REFERENCE]
    row = {"setting": name, "layer_model": model}
    for set_name, pts in (("choose", sets["choose"]), ("score", sets["score"]),
                          ("strata", strata[model]), ("scans", sets["scans"])):
        labels, share = adaptive(*(results(cache, pts, SETTINGS[n], model) for n in (a, b, fine)))
        row[f"{set_name}_escalated"] = share
        if set_name == "scans":
            row.update(scan_fields(labels, results(cache, pts, ref, model), sets))
        else:
            row[set_name] = compare(labels, results(cache, pts, ref, model))
    row["cost"] = costs[a] + costs[b] + row["score_escalated"] * costs[fine]
    return row


def fine_check(cache: Cache, sets: dict, set_name: str, name: str, model: str) -> str:
    """Where ``name`` misses the reference on a point set: MUSCL 800's label there."""
    pts = sets[set_name]
    res = results(cache, pts, SETTINGS[name], model)
    ref = results(cache, pts, SETTINGS[REFERENCE], model)
    miss = [(p, a) for p, a, b in zip(pts, res, ref) if a["regime"] != b["regime"]]
    fine = [cache.data.get(key(p, FINE_GRID, model)) for p, _ in miss]
    checked = [(a, f) for (_, a), f in zip(miss, fine) if f is not None]
    sides = sum(a["regime"] == f["regime"] for a, f in checked)
    return (f"{model} layer, {name}: {len(miss)} labels of the {set_name} differ from MUSCL "
            f"400's; MUSCL 800, run at {len(checked)} of them, gives {name}'s label at {sides}.")


def scan_text(sc: dict) -> str:
    done = "" if sc["n"] == sc["of"] else f" ({sc['n']} of {sc['of']} run)"
    return f"{sc['differ']} / {sc['count_off']}" + ("" if sc["ok"] else " (fails)") + done


def pct(c: dict) -> str:
    return f"{100 * c['agree']:.1f} % ({c['hits']}/{c['n']})"


def choose_default(rows: list[dict], costs: dict) -> tuple[str | None, bool]:
    """The sweep default by the choose sample alone: the cheapest setting with at least 97 %
    of the reference's labels there for both layer models and the reference's Fig. 13 label
    (True with it); if there is none, the setting no more costly than BASE with the most
    choose labels of both layer models together and the Fig. 13 label, the cheaper of equals
    (False with it). The scans' criterion is reported beside it."""
    by_name: dict[str, list[dict]] = {}
    for r in rows:
        if r["setting"] in SETTINGS and r["setting"] != REFERENCE:
            by_name.setdefault(r["setting"], []).append(r)
    fig13 = {n: all(r["fig13_ok"] for r in rr) for n, rr in by_name.items()}
    good = [n for n, rr in by_name.items()
            if fig13[n] and all(r["choose"]["agree"] >= 0.97 for r in rr)]
    if good:
        return min(good, key=costs.get), True
    cheap = [n for n in by_name if fig13[n] and costs[n] <= costs[BASE]]
    if not cheap:
        return None, False
    return min(cheap, key=lambda n: (-sum(r["choose"]["hits"] for r in by_name[n]),
                                     costs[n])), False


def report(rows: list[dict], costs: dict, sets: dict, strata: dict, fine: dict, cache: Cache,
           chosen: tuple[str | None, bool], default: str, per_label: int, quick: bool,
           cached: bool) -> str:
    base = costs[BASE]
    header = ("| layer model | setting | Params | cost per run | x map | cell updates | choose | "
              "score (fresh) | stratified | omega scan | fill scan | Fig. 13 |")
    table = [header, "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        name = r["setting"]
        if name in SETTINGS:
            s = SETTINGS[name]
            desc = f"{s['scheme']}, n_x {s['n_x']}, n_r {s.get('n_r', s['n_x'] // 2)}, " \
                   f"n_theta {s['n_theta']}, cfl {s['cfl']}"
            cells = f"{r['cells'] / 1e6:.1f} M"
        else:
            desc = f"{ADAPTIVE[1]} and {ADAPTIVE[2]}, {ADAPTIVE[3]} where they disagree " \
                   f"or are near a threshold (escalated: {100 * r['score_escalated']:.0f} % " \
                   "of the score sample)"
            cells = ""
        mark = " (reference)" if name == REFERENCE else (" (sweep default)" if name == default
                                                         else "")
        table.append(
            f"| {r['layer_model']} | {name}{mark} | {desc} | {r['cost']:.2f} s | "
            f"{r['cost'] / base:.2f} | {cells} | {pct(r['choose'])} | {pct(r['score'])} | "
            f"{pct(r['strata'])} | {scan_text(r['scan_omega'])} | {scan_text(r['scan_fill'])} | "
            f"{r['fig13'][0]} {r['fig13'][1]} |")
    lines = []
    for model in LAYER_MODELS:
        pts = sets["choose"] + sets["score"]
        c = compare(results(cache, pts, SETTINGS[COARSER], model),
                    results(cache, pts, SETTINGS[REFERENCE], model))
        lines.append(f"- {model} layer: MUSCL 200 gives the reference's label at {pct(c)} of the "
                     "choose and score points.")
        if fine.get(model):
            for what, pts in (("the points checked", fine[model]),):
                c8 = compare(results(cache, pts, FINE_GRID, model),
                             results(cache, pts, SETTINGS[REFERENCE], model))
                lines.append(f"  MUSCL 800 gives MUSCL 400's label at {pct(c8)} of {what}.")
        labels = [r["regime"] for r in results(cache, strata[model], SETTINGS[REFERENCE], model)]
        lines.append("  Stratified sample: " + ", ".join(
            f"{labels.count(g)} {g}" for g in ("none", "partial", "streaks")) + ".")
    cross = compare(results(cache, sets["score"], SETTINGS[REFERENCE], "hydrostatic"),
                    results(cache, sets["score"], SETTINGS[REFERENCE], "paper"))
    lines.append(f"- The two layer models' references give the same label at {pct(cross)} of "
                 "the score points.")
    for model in fine:
        for name in (default, COARSER):
            for set_name in ("score", "scans"):
                lines.append("- " + fine_check(cache, sets, set_name, name, model))
    name, met = chosen
    rule = ("the cheapest setting with at least 97 % of the reference's labels there for both "
            "layer models and the reference's Fig. 13 label" if met else
            "no setting has at least 97 % of the reference's labels there for both layer models "
            f"with the reference's Fig. 13 label; of those no more costly than {BASE} with the "
            "Fig. 13 label, the one with the most labels of both layer models together")
    lines.append(f"- Chosen on the choose sample (seed {SEEDS['choose']}; {rule}): **{name}**"
                 + (f" ({costs[name] / base:.2f}x the cost of {BASE})" if name else "")
                 + f"; the shipped sweep default (preset `map`) is {default}.")
    omegas = [p["omega_rpm"] for p in sets["omega_scan"]]
    fills = [p["fill"] for p in sets["fill_scan"]]
    n_extra = len(sets["pool"]) - len(sets["score"])
    return "\n".join(table) + "\n\n" + "\n".join(lines) + (
        f"\n\nPoint sets{' (--quick)' if quick else ''}: choose = {len(sets['choose'])} random "
        f"points of the regime map's box (seed {SEEDS['choose']}); score = {len(sets['score'])} "
        f"fresh points of the box (seed {SEEDS['score']}, nothing was chosen on them); "
        f"stratified = up to {per_label} points per reference label, taken in order from the "
        f"score points and {n_extra} points of the streak corner (omega 0.5-2 rpm, fill "
        "0.4-0.65, size ratio 1/3-0.45) and near the paper's mixture (omega 0.5-1.8 rpm, fill "
        "0.45-0.6, size ratio 1/3-0.4, delta_m 0.008-0.012, f_c_offset 0-0.01; seeds "
        f"{SEEDS['pool']}, {SEEDS['pool'] + 1}); scans = the paper's mixture (size ratio 1/3, "
        f"delta_m 0.01, f_c_offset 0.005) at omega {omegas[0]:g}-{omegas[-1]:g} rpm "
        f"({len(omegas)} rates, fill 0.5) and at fill {fills[0]:g}-{fills[-1]:g} ({len(fills)} "
        "fills, 0.75 rpm), given as regimes that differ from the reference's / streak counts off "
        "by more than 1 where the reference says streaks (criterion: at most 1 / none). Every "
        f"run: moving interface, `core`, 5 rev, f_c = \"track\"; hydrostatic layer with "
        f"pressure_tau_rev = {HYDRO_TAU}; labels none / partial / streaks (docs/analysis.md). "
        "Cost: CPU seconds of set-up plus time loop per run (paper layer), " + (
            f"median of the per-point ratio to {BASE} in the study's runs, times {BASE}'s median "
            "(--no-run)" if cached else
            f"median of the per-point ratio to {BASE} over {COST_POINTS} choose points x "
            f"{COST_ROUNDS} rounds run in turn in one process, times {BASE}'s median (the "
            "reference: the median per-point ratio of the study's runs)")
        + "; cell updates = layer steps x n_x (median over the choose points), which do not "
        "depend on the machine's load."
        + (" Read before the study finished (--no-run): the counts in the table are the points "
           "whose runs were done." if cached else ""))


COST_POINTS = 6
COST_ROUNDS = 2


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true",
                    help="4 + 4 points, 3 scan points, 5 settings (a few minutes)")
    ap.add_argument("--jobs", type=int, default=1, help="runs at a time")
    ap.add_argument("--fine", type=int, default=0, metavar="K",
                    help="MUSCL 800 on the first K score points and where the sweep default or "
                         "MUSCL 200 disagree with MUSCL 400 (minutes per run)")
    ap.add_argument("--cache", default="/tmp/drumsweep-label-accuracy.json",
                    help="JSON file of per-run results ('' for none)")
    ap.add_argument("--no-write", action="store_true", help="print only")
    ap.add_argument("--no-run", action="store_true",
                    help="score only what the cache holds (a study still running), costs "
                         "from the CPU times of its runs")
    args = ap.parse_args(argv)
    size = SIZES["quick" if args.quick else "full"]
    names = list(size["settings"] or SETTINGS)
    cache = Cache(args.cache or None)
    sets = point_sets(size)
    jobs = 0 if args.no_run else args.jobs
    # point by point (the paper layer's scans, then choose and score points in turn, the
    # hydrostatic scans, the pool) so that a study stopped early has whole points to read
    order = [REFERENCE] + [n for n in names if n != REFERENCE]
    pairs = [p for pair in zip(sets["choose"], sets["score"]) for p in pair]
    first = ([(p, "paper") for p in sets["scans"]]
             + [(p, m) for p in pairs for m in LAYER_MODELS]
             + [(p, "hydrostatic") for p in sets["scans"]])
    run_all(cache, [(p, SETTINGS[n], m) for p, m in first for n in order]
            + [(p, SETTINGS[REFERENCE], m) for p in sets["pool"] for m in LAYER_MODELS], jobs)
    strata = {m: stratified(cache, sets["pool"], m, size["per_label"]) for m in LAYER_MODELS}
    run_all(cache, [(p, SETTINGS[n], m) for m in LAYER_MODELS for p in strata[m] for n in names],
            jobs)
    fine = fine_points(cache, sets, args.fine) if args.fine else {}
    run_all(cache, [(p, FINE_GRID, m) for m in fine for p in fine[m]], jobs)
    measured = sets["choose"] + sets["score"] + sets["scans"]
    if args.no_run:
        base = statistics.median(r["cpu"] for r in results(cache, measured, SETTINGS[BASE], "paper")
                                 if r["regime"] not in NO_LABEL)
        costs = {n: cached_cost(cache, measured, n, base) for n in names}
    else:
        passed = [n for n in names if n != REFERENCE]
        rounds = 1 if args.quick else COST_ROUNDS
        k = json.dumps(["cost_pass", passed, COST_POINTS, rounds])
        if k not in cache.data:  # kept, so that the report can be written again without it
            cache.put(k, cost_pass(passed, sets["choose"][:COST_POINTS], rounds))
        costs = dict(cache.data[k])
        costs[REFERENCE] = cached_cost(cache, measured, REFERENCE, costs[BASE])
    rows = [{**score_setting(cache, sets, strata, name, model), "cost": costs[name]}
            for name in names for model in LAYER_MODELS]
    if set(ADAPTIVE[1:]) <= set(names):
        rows += [adaptive_row(cache, sets, strata, m, costs) for m in LAYER_MODELS]
    default = SWEEP_DEFAULT
    if Params(**SETTINGS[default]) != Params(**PRESETS["map"]):
        raise SystemExit(f"SWEEP_DEFAULT {default!r} is not drumsweep.presets.PRESETS['map']")
    chosen = choose_default(rows, costs)
    text = report(rows, costs, sets, strata, fine, cache, chosen, default, size["per_label"],
                  args.quick, args.no_run)
    publish("label_accuracy", text, write=not args.no_write)
    if not args.no_write:
        figure([{**r, "agree": r["score"]["agree"]} for r in rows], default, FIGURE)
        print(f"wrote {FIGURE}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
