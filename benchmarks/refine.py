"""Refinement where the regime boundary is, against a full grid of 4 times finer spacing.

Run from the repository root:  python -m benchmarks.refine [--workers 2] [--budget 61]

The slice of the regime map drawn by sweeps/regime_map.toml at its first
facet: the moving-interface model from a segregated core, 5 rev, size ratio
1/3, delta_m = 0.01 R, f_c by the tracking rule with its default offset 0.005,
over rotation rate (0.5-3 rpm) and fill (0.2-0.8). Three files:

- ``coarse``: a 5 x 5 grid (25 runs);
- ``fine``: the 17 x 17 grid of 4 times finer spacing (289 runs), the reference;
- ``refined``: the coarse file refined by ``drumsweep.refine`` with ``--budget``
  runs (default 61, so that it holds at most 30 % of the fine grid's runs).

Each is scored against the fine grid's labels: the label of every fine-grid
point predicted by the nearest run of the file (normalised coordinates), and
the distance of the fine grid's boundary (midpoints of its neighbouring points
of different regimes) from the file's boundary (midpoints of its differing
Delaunay edges), in units of the fine spacing. The 9 x 9 grid (every second
fine point, 81 runs) is scored the same way. Prints a table, writes
docs/figures/refine.png and the refine section of docs/benchmarks.md. The
files are kept in --workdir (default: ./refine-bench) and reused: a finished
sweep is not run again and a refined file is not refined again.
"""

from __future__ import annotations

import argparse
import os
import shutil
import time

import numpy as np
import xarray as xr

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FIG = os.path.join(ROOT, "docs", "figures", "refine.png")
FIG_FINE = os.path.join(ROOT, "docs", "figures", "refine_fine.png")
FIG_ENSEMBLE = os.path.join(ROOT, "docs", "figures", "refine_ensemble.png")
FINE_RUNS = 17 * 17


#: the ensemble of the probability label: f_c_offset around its default 0.005, within the
#: width of the knife edge (docs/benchmarks.md, knife_edge); the offsets of
#: sweeps/regime_map.toml (-0.015, 0.005, 0.025) are wider than it: streaks at 0.005 only
OFFSETS = [0.002, 0.005, 0.008]


def spec(num: int, ensemble: bool = False) -> dict:
    """The slice as a sweep spec of ``num`` x ``num`` runs (times the offsets, ``ensemble``)."""
    out = {
        "name": f"refine_bench_{num}x{num}", "scene": "core", "revolutions": 5.0,
        "record_every_rev": 0.05,
        "params": {"model": "moving", "f_c": "track", "size_ratio": 1 / 3, "delta_m": 0.01},
        "axes": {"omega_rpm": {"start": 0.5, "stop": 3.0, "num": num},
                 "fill": {"start": 0.2, "stop": 0.8, "num": num}},
        "plot": {"x": "omega_rpm", "y": "fill"},
    }
    if ensemble:
        out["name"] = f"refine_bench_ensemble_{num}x{num}"
        out["axes"]["f_c_offset"] = list(OFFSETS)
        out["plot"]["sel"] = {"f_c_offset": 0.005}
    return out


def locations(ds: xr.Dataset) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Normalised (omega, fill) of the labelled locations of an ensemble file, their labels
    (streak probability >= 1/2) and probabilities."""
    from drumsweep.orchestrator.refine import slice_of

    sl = slice_of(ds, ("omega_rpm", "fill"), {}, over="f_c_offset")
    ok = sl.labelled
    xy = (sl.values[ok] - [0.5, 0.2]) / [2.5, 0.6]
    return xy, np.array([str(v) for v in sl.labels[ok]]), sl.probability[ok]


def points(ds: xr.Dataset) -> tuple[np.ndarray, np.ndarray]:
    """Normalised (omega, fill) of the runs that finished ok, and their regimes."""
    ok = np.asarray(ds["status"].values).astype(str) == "ok"
    xy = np.stack([(ds["omega_rpm"].values - 0.5) / 2.5, (ds["fill"].values - 0.2) / 0.6], axis=1)
    return xy[ok], np.asarray(ds["regime"].values).astype(str)[ok]


def boundary(xy: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """Midpoints of the Delaunay edges between runs of different regimes."""
    from drumsweep.orchestrator.refine import delaunay_edges

    e = delaunay_edges(xy)
    e = e[labels[e[:, 0]] != labels[e[:, 1]]]
    return 0.5 * (xy[e[:, 0]] + xy[e[:, 1]])


def grid_boundary(xy: np.ndarray, labels: np.ndarray, h: float) -> np.ndarray:
    """Midpoints between axis neighbours (distance h) of different regimes on a grid."""
    from scipy.spatial import cKDTree

    pairs = np.array(sorted(cKDTree(xy).query_pairs(h * 1.001)))
    pairs = pairs[labels[pairs[:, 0]] != labels[pairs[:, 1]]]
    return 0.5 * (xy[pairs[:, 0]] + xy[pairs[:, 1]])


def score(xy, labels, ref_xy, ref_labels, ref_boundary, h):
    """Disagreements with the reference's labels, and its boundary's distance from ours."""
    from scipy.spatial import cKDTree

    nearest = cKDTree(xy).query(ref_xy)[1]
    wrong = int(np.sum(labels[nearest] != ref_labels))
    ours = boundary(xy, labels)
    if not len(ref_boundary):
        return wrong, float("nan"), float("nan"), float("nan")
    d = (cKDTree(ours).query(ref_boundary)[0] / h if len(ours)
         else np.full(len(ref_boundary), np.inf))
    return wrong, float(np.median(d)), float(np.percentile(d, 90)), float(np.mean(d <= 1.0))


def figure(refined: xr.Dataset, fine: xr.Dataset) -> None:
    """docs/figures/refine.png (the refined file, the fine grid's boundary as red squares)
    and docs/figures/refine_fine.png (the fine grid's regime map)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from drumsweep.plotting.sweep import plot_regime

    fig = plot_regime(refined, "omega_rpm", "fill", counts=False)
    ax = fig.axes[0]
    fxy, fl = points(fine)
    b = grid_boundary(fxy, fl, 1 / 16) * [2.5, 0.6] + [0.5, 0.2]
    ax.plot(b[:, 0], b[:, 1], ls="", marker="s", ms=2.2, mfc="none", mec="crimson", mew=0.6,
            zorder=5, label="17 x 17 grid boundary")
    fig.savefig(FIG, dpi=130)
    plt.close(fig)
    fig = plot_regime(fine, "omega_rpm", "fill", counts=False)
    fig.savefig(FIG_FINE, dpi=130)
    plt.close(fig)


def ensemble_figure(refined: xr.Dataset, fine: xr.Dataset) -> None:
    """docs/figures/refine_ensemble.png: the refined ensemble's locations shaded by their
    streak probability, its boundary, and the fine grid's boundary."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from drumsweep.plotting.sweep import boundary_segments

    scale, shift = np.array([2.5, 0.6]), np.array([0.5, 0.2])
    fig, ax = plt.subplots(figsize=(4.6, 3.6), layout="constrained")
    xy, lab, prob = locations(refined)
    fxy, flab, _ = locations(fine)
    for seg in boundary_segments(xy, lab):
        seg = seg * scale + shift
        ax.plot(seg[:, 0], seg[:, 1], color="black", lw=1.2)
    fb = grid_boundary(fxy, flab, 1 / 16) * scale + shift
    ax.plot(fb[:, 0], fb[:, 1], ls="", marker="s", ms=2.5, mfc="none", mec="crimson", mew=0.6,
            label="17 x 17 x 3 grid boundary")
    p = xy * scale + shift
    grid5 = np.all(np.isclose((xy * 4) % 1, 0) | np.isclose((xy * 4) % 1, 1), axis=1)
    for mask, marker, name in ((grid5, "s", "5 x 5 grid"), (~grid5, "o", "added by refine")):
        sc = ax.scatter(p[mask, 0], p[mask, 1], c=prob[mask], cmap="cividis", vmin=0, vmax=1,
                        marker=marker, s=26, edgecolors="black", linewidths=0.5, label=name,
                        zorder=3)
    fig.colorbar(sc, ax=ax, label="streak probability (3 offsets)")
    ax.set_xlabel("drum rotation rate [rpm]")
    ax.set_ylabel("fill fraction")
    ax.set_xlim(0.4, 3.1)
    ax.set_ylim(0.17, 0.83)
    ax.legend(loc="upper right", fontsize=7, framealpha=0.9)
    ax.set_title("refined streak probability >= 1/2 (black) vs 17 x 17 x 3", fontsize=9)
    fig.savefig(FIG_ENSEMBLE, dpi=130)
    plt.close(fig)


def oracle_rounds(start_xy, oracle, budget, h, per_round=None):
    """drumsweep's proposal run round by round with labels from ``oracle`` (no model runs)."""
    from drumsweep.orchestrator.refine import boundary_candidates

    xy, spent = start_xy.copy(), 0
    while spent < budget:
        limit = budget - spent if per_round is None else min(per_round, budget - spent)
        cand = boundary_candidates(xy, oracle(xy), h, limit=limit)
        if not len(cand.points):
            break
        xy, spent = np.concatenate([xy, cand.points]), spent + len(cand.points)
    return xy


def learner_rounds(start_xy, oracle, budget, h, per_round):
    """python-adaptive's Learner2D (ask/tell, no Runner) with a loss that is the area of
    the triangles whose corners differ (0 below half a fine cell), labels as 0, 1, 2."""
    import adaptive
    from adaptive.learner.learner2D import areas

    def loss(ip):
        v = ip.values.ravel()[ip.tri.simplices]
        a = areas(ip)
        return np.where((v.max(axis=1) != v.min(axis=1)) & (a > 0.5 * h * h), a, 0.0)

    codes = {}

    def code(labels):
        return [codes.setdefault(lab, len(codes)) for lab in labels]

    learner = adaptive.Learner2D(None, bounds=[(0, 1), (0, 1)], loss_per_triangle=loss)
    learner.tell_many([tuple(p) for p in start_xy], code(oracle(start_xy)))
    spent = 0
    while spent < budget:
        pts, losses = learner.ask(min(per_round, budget - spent), tell_pending=False)
        pts = [p for p, v in zip(pts, losses) if v > 0]
        if not pts:
            break
        learner.tell_many(pts, code(oracle(np.array(pts))))
        spent += len(pts)
    return np.array(list(learner.data.keys()), dtype=float)


def strategies(fxy, fl, fb, h, budgets):
    """Rows of the strategy comparison on the fine grid as an oracle (nearest fine point)."""
    from scipy.spatial import cKDTree

    tree = cKDTree(fxy)

    def oracle(p):
        return fl[tree.query(np.asarray(p, dtype=float).reshape(-1, 2))[1]]

    k = np.rint(fxy / h).astype(int)
    start = fxy[np.all(k % 4 == 0, axis=1)]
    runs = {}
    for budget in budgets:
        runs[f"drumsweep, all a round finds, budget {budget}"] = oracle_rounds(
            start, oracle, budget, h)
        runs[f"drumsweep, 10 per round, budget {budget}"] = oracle_rounds(
            start, oracle, budget, h, 10)
        try:
            runs[f"Learner2D, 10 per round, budget {budget}"] = learner_rounds(
                start, oracle, budget, h, 10)
        except ImportError:
            pass
    rows = []
    for name, xy in runs.items():
        rows.append((name, len(xy)) + score(xy, oracle(xy), fxy, fl, fb, h))
    return rows


def smooth(budget, h):
    """The synthetic smooth boundary fill = 0.3 + 0.4 omega^2 (normalised): refined 5 x 5
    against the 17 x 17 grid, both scored against the 65 x 65 grid of the exact labels."""
    g65 = np.linspace(0, 1, 65)
    txy = np.array([(a, b) for a in g65 for b in g65])

    def truth(p):
        p = np.asarray(p, dtype=float).reshape(-1, 2)
        return np.where(p[:, 1] > 0.3 + 0.4 * p[:, 0] ** 2, "above", "below")

    tb = grid_boundary(txy, truth(txy), 1 / 64)
    g5, g17 = np.linspace(0, 1, 5), np.linspace(0, 1, 17)
    coarse = np.array([(a, b) for a in g5 for b in g5])
    fine = np.array([(a, b) for a in g17 for b in g17])
    rows = []
    for name, xy in (("5 x 5 grid", coarse),
                     (f"5 x 5 refined, budget {budget}", oracle_rounds(coarse, truth, budget, h)),
                     ("17 x 17 grid", fine)):
        wrong, med, p90, within = score(xy, truth(xy), txy, truth(txy), tb, h)
        rows.append((name, len(xy), wrong, med, p90, within))
    return rows, len(txy)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workdir", default="refine-bench")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--budget", type=int, default=61)
    ap.add_argument("--no-write", action="store_true", help="print only")
    args = ap.parse_args(argv)

    from benchmarks._report import publish
    from drumsweep.orchestrator import sweep
    from drumsweep.orchestrator.refine import refine

    os.makedirs(args.workdir, exist_ok=True)
    names = ("coarse", "fine", "refined", "ens_coarse", "ens_fine", "ens_refined")
    paths = {n: os.path.join(args.workdir, f"{n}.nc") for n in names}
    wall = {}
    for name, num, ens in (("coarse", 5, False), ("fine", 17, False),
                           ("ens_coarse", 5, True), ("ens_fine", 17, True)):
        if os.path.exists(paths[name]) and not os.path.exists(paths[name] + ".parts"):
            continue
        t0 = time.perf_counter()
        sweep(spec(num, ens), paths[name], workers=args.workers, progress=False).close()
        wall[name] = time.perf_counter() - t0
    ens_budget = 3 * ((3 * FINE_RUNS * 3 // 10 - 3 * 25) // 3)
    for name, budget, over in (("refined", args.budget, None),
                               ("ens_refined", ens_budget, "f_c_offset")):
        if os.path.exists(paths[name]):
            continue
        tmp = paths[name] + ".part.nc"
        shutil.copyfile(paths[name.replace("refined", "coarse")], tmp)
        t0 = time.perf_counter()
        refine(tmp, budget, over=over, sel={} if over else None, workers=args.workers,
               progress=True).close()
        wall[name] = time.perf_counter() - t0
        os.replace(tmp, paths[name])
    with xr.open_dataset(paths["fine"]) as f:
        fine = f.load()
    with xr.open_dataset(paths["refined"]) as r:
        refined = r.load()
    with xr.open_dataset(paths["coarse"]) as c:
        coarse = c.load()
    h = 1 / 16
    fxy, fl = points(fine)
    fb = grid_boundary(fxy, fl, h)
    island = islands(fxy, fl, h)
    k = np.rint(fxy / h).astype(int)
    every2 = np.all(k % 2 == 0, axis=1)
    rows = []
    for name, (xy, lab) in {"5 x 5 grid": points(coarse),
                            "9 x 9 grid (every 2nd fine point)": (fxy[every2], fl[every2]),
                            f"5 x 5 refined, budget {args.budget}": points(refined),
                            "17 x 17 grid (reference)": (fxy, fl)}.items():
        from scipy.spatial import cKDTree

        wrong_mask = lab[cKDTree(xy).query(fxy)[1]] != fl
        wrong, med, p90, within = score(xy, lab, fxy, fl, fb, h)
        rows.append((name, len(xy), wrong, int(np.sum(wrong_mask & island)), med, p90, within))
    n_ref = refined.sizes["run"]
    added = int(np.sum(np.asarray(refined["on_grid"].values) == 0))
    head = ("| {} | runs ok | fine-grid points labelled wrong (nearest run) | of them one-point "
            "islands | boundary distance, median [h] | 90th percentile [h] | fine boundary "
            "within 1 h |")
    lines = [
        "Slice of sweeps/regime_map.toml: moving interface, core, 5 rev, size ratio 1/3, "
        "delta_m 0.01, f_c tracked + 0.005; omega 0.5-3 rpm x fill 0.2-0.8, labels the regime "
        "(none, partial, streaks). Reference: the 17 x 17 grid "
        f"({len(fxy)} runs ok of {FINE_RUNS}; h = 1/16 of each axis range, the fine spacing), "
        f"which has {int(island.sum())} one-point islands (a label none of its four neighbours "
        f"has). The refined file has {n_ref} runs ({added} added by `drumsweep.refine`, default "
        f"min_spacing = h), {100 * n_ref / FINE_RUNS:.0f} % of the fine grid's. Scores: the "
        "label of each fine-grid point predicted by the nearest run of the file; the distance "
        "of each midpoint between differing fine-grid neighbours from the file's boundary "
        "(midpoints of its differing Delaunay edges).",
        "",
        head.format("file"),
        "|---|---|---|---|---|---|---|",
    ]
    for name, n, wrong, isl, med, p90, within in rows:
        lines.append(f"| {name} | {n} | {wrong} of {len(fxy)} | {isl} | {med:.2f} | {p90:.2f} | "
                     f"{100 * within:.0f} % |")
    lines += ["", "![refined regime map](figures/refine.png)", "",
              "*The refined file (`plot_regime`): the 5 x 5 grid's cells, the runs refine added "
              "as circles, the boundary through all runs in black; red squares: the 17 x 17 "
              "grid's boundary (its regime map is figures/refine_fine.png).*"]
    lines += ["", "Strategies compared without model runs, the fine grid as the oracle (the "
              "label of a point is that of the nearest fine-grid run), from the 5 x 5 grid:", "",
              "| strategy | runs | fine-grid points labelled wrong | boundary distance, median "
              "[h] | 90th percentile [h] | fine boundary within 1 h |",
              "|---|---|---|---|---|---|"]
    for name, n, wrong, med, p90, within in strategies(fxy, fl, fb, h, (61, 100, 150)):
        lines.append(f"| {name} | {n} | {wrong} of {len(fxy)} | {med:.2f} | {p90:.2f} | "
                     f"{100 * within:.0f} % |")
    with xr.open_dataset(paths["ens_fine"]) as f:
        fds = f.load()
        exy, elab, eprob = locations(fds)
    with xr.open_dataset(paths["ens_coarse"]) as c:
        cxy, clab, _ = locations(c.load())
    with xr.open_dataset(paths["ens_refined"]) as r:
        rds = r.load()
        rxy, rlab, _ = locations(rds)
        n_ens = rds.sizes["run"]
    ensemble_figure(rds, fds)
    efb = grid_boundary(exy, elab, h)
    eisl = islands(exy, elab, h)
    k2 = np.all(np.rint(exy / h).astype(int) % 2 == 0, axis=1)
    lines += ["", "**The streak probability** (`refine(..., over=\"f_c_offset\")`): each "
              f"location runs the {len(OFFSETS)} offsets {', '.join(map(str, OFFSETS))} (within "
              "the knife edge of docs/benchmarks.md, knife_edge; at the offsets of "
              "sweeps/regime_map.toml, -0.015, 0.005 and 0.025, this slice has streaks at "
              "0.005 only, so no location reaches 1/2) and its label is whether at least half "
              "of them give "
              "\"streaks\" (`drumsweep.analysis.streak_probability` against 1/2). Reference: "
              f"the 17 x 17 x {len(OFFSETS)} grid ({3 * FINE_RUNS} runs; {len(exy)} locations "
              f"labelled, {int(eisl.sum())} one-point islands); the refined file has {n_ens} "
              f"runs, {100 * n_ens / (3 * FINE_RUNS):.0f} % of the fine grid's.", "",
              head.format("file").replace("runs ok", "locations labelled"),
              "|---|---|---|---|---|---|---|"]
    for name, (xy, lab) in {"5 x 5 grid": (cxy, clab),
                            "9 x 9 grid (every 2nd fine point)": (exy[k2], elab[k2]),
                            f"5 x 5 refined, budget {ens_budget}": (rxy, rlab),
                            "17 x 17 grid (reference)": (exy, elab)}.items():
        from scipy.spatial import cKDTree

        wrong_mask = lab[cKDTree(xy).query(exy)[1]] != elab
        wrong, med, p90, within = score(xy, lab, exy, elab, efb, h)
        lines.append(f"| {name} | {len(xy)} | {wrong} of {len(exy)} | "
                     f"{int(np.sum(wrong_mask & eisl))} | {med:.2f} | {p90:.2f} | "
                     f"{100 * within:.0f} % |")
    lines += ["", "![refined streak probability](figures/refine_ensemble.png)"]
    rows, n_truth = smooth(args.budget, h)
    lines += ["", "A smooth boundary (synthetic labels, fill = 0.3 + 0.4 omega^2 in normalised "
              f"units), scored against the exact labels at the {n_truth} points of a 65 x 65 "
              "grid:", "",
              "| file | runs | points labelled wrong | boundary distance, median [h] | "
              "90th percentile [h] | exact boundary within 1 h |",
              "|---|---|---|---|---|---|"]
    for name, n, wrong, med, p90, within in rows:
        lines.append(f"| {name} | {n} | {wrong} of {n_truth} | {med:.2f} | {p90:.2f} | "
                     f"{100 * within:.0f} % |")
    if wall:
        lines += ["", "Wall time of this invocation (nice 10, 2 shared cores, one measurement "
                  f"each, {args.workers} workers): "
                  + ", ".join(f"{k} {v:.0f} s" for k, v in wall.items()) + "."]
    lines += ["", f"Median task time per fine-grid run: "
              f"{float(np.median(fine['task_time'].values)):.2f} s."]
    figure(refined, fine)
    publish("refine", "\n".join(lines), write=not args.no_write)
    return 0


def islands(xy: np.ndarray, labels: np.ndarray, h: float) -> np.ndarray:
    """Grid points whose label none of their axis neighbours has."""
    from scipy.spatial import cKDTree

    out = np.ones(len(xy), dtype=bool)
    for i, j in cKDTree(xy).query_pairs(h * 1.001):
        if labels[i] == labels[j]:
            out[i] = out[j] = False
    return out


if __name__ == "__main__":
    raise SystemExit(main())
