"""Grid convergence of the moving interface: the paper's switch, one ingredient changed at a time.

Run from the repository root:  python -m benchmarks.moving_convergence [--quick]

The measure of issue 21: the raw q(0) series (every bed interval of the coarsest
level) of the Fig. 10 streak pass (``core_streak``, moving interface,
f_c = "track", 1 rev), upwind at cfl 0.9 with n_x, n_r = n_x / 2 and
n_theta = 4 n_x refined together from the sweep grid (n_x 280, 560, 1120;
--levels to choose), relative L2 difference of each level from the next coarser
one, both layer models; and on the Fig. 13 bed (``core``, 5 rev, 0.75 rpm) the
streak count and regime at every level. Three rows again at a second point
(``SECOND_POINT``, both scenes at its rate, fill, size ratio and delta_m).

Each row changes one ingredient of the paper's model (docs/model.md, "The
moving interface"): the static interface (the floor the layer itself sets), the
paper's switch (Eq. 26) with whole-cell bed ends, bed ends that follow the exact
crossing (``bed_boundary="exact"``), a fixed f_c instead of the tracked one, the
smooth target (``interface_rule="smooth"``) and the proportional rule
(``interface_rule="proportional"``) at several ``f_c_width``. ``--extra N_X``
adds the q(0) series of a finer level to some rows. Runs are cached in
``--cache`` (one .npz per run), so a rerun only computes what is new. Prints the
tables and writes the section between the markers in docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import time
import warnings

import numpy as np

from benchmarks._report import publish
from drumsweep import Params, run
from drumsweep.analysis import dataset_metrics

LEVELS = (280, 560, 1120)
LAYER_MODELS = ("paper", "hydrostatic")
#: the upper segment's fraction at t = 0 on these grids (0.4079-0.4088) plus the tracked
#: offset 0.005: the f_c that "track" starts from, held fixed
F_C_FIXED = 0.414
#: the rule whose solutions converge (docs/model.md, "Which setting to use")
RECOMMENDED = {"model": "moving", "interface_rule": "smooth", "f_c_width": 0.02,
               "bed_boundary": "exact"}
EXACT = {"model": "moving", "bed_boundary": "exact"}
ROWS = {
    "static interface": {"model": "static"},
    "switch (the paper's)": {"model": "moving"},
    "switch, exact bed ends": EXACT,
    f"switch, f_c fixed at {F_C_FIXED}": {"model": "moving", "f_c": F_C_FIXED},
    f"switch, exact ends, f_c fixed at {F_C_FIXED}": dict(EXACT, f_c=F_C_FIXED),
    "smooth 0.02, whole cells": dict(RECOMMENDED, bed_boundary="cells"),
    **{f"smooth {w:g}, exact ends": dict(RECOMMENDED, f_c_width=w) for w in (0.01, 0.015, 0.02,
                                                                              0.03)},
    **{f"proportional {w:g}, exact ends": dict(EXACT, interface_rule="proportional", f_c_width=w)
       for w in (0.01, 0.015, 0.02)},
}
QUICK_ROWS = ("static interface", "switch (the paper's)", "smooth 0.02, exact ends")
#: rows whose q(0) series also run at the --extra levels (and the Fig. 13 bed, for the first)
EXTRA_ROWS = ("smooth 0.02, exact ends", "switch (the paper's)", "switch, exact bed ends",
              "proportional 0.015, exact ends")
DEFAULT_CACHE = "/tmp/drumsweep-moving-convergence"
#: a second point, of the knife-edge (point A of benchmarks/ensemble.py: the paper's switch
#: flips its label 4-12 times over f_c_offset there), and the rows measured at it
SECOND_POINT = {"omega_rpm": 0.517, "fill": 0.514, "size_ratio": 0.441, "delta_m": 0.014}
SECOND_ROWS = ("switch (the paper's)", "smooth 0.02, exact ends",
               "proportional 0.015, exact ends")


def level(n_x: int, **kw) -> Params:
    return Params(n_x=n_x, n_r=n_x // 2, n_theta=4 * n_x, scheme="upwind", cfl=0.9, **kw)


class RunCache:
    """One .npz per run, named by a hash of what it computes and the Params fields that
    differ from the defaults."""

    def __init__(self, path: str | None):
        self.path = path
        if path:
            os.makedirs(path, exist_ok=True)

    def get(self, p: Params, what: str, compute) -> dict:
        default = Params().to_dict()
        fields = {k: v for k, v in p.to_dict().items() if v != default[k]}
        name = json.dumps([what, fields], sort_keys=True, default=str)
        file = self.path and os.path.join(
            self.path, hashlib.sha256(name.encode()).hexdigest()[:20] + ".npz")
        if file and os.path.exists(file):
            with np.load(file) as data:
                return {k: data[k] for k in data.files}
        out = compute()
        if file:
            np.savez(file + ".tmp.npz", **out)
            os.replace(file + ".tmp.npz", file)
        return out


def streak_pass(p: Params, record_every_rev: float) -> dict:
    """The raw q(0) series of the Fig. 10 streak pass."""
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = run(p, "core_streak", 1.0, record_every_rev=record_every_rev,
                 snapshot_every_rev=None, progress=False)
    return {"q": ds.q_mid.values, "seconds": np.float64(time.perf_counter() - t0)}


def fig13_bed(p: Params) -> dict:
    """Streak count after each revolution and the final regime of the Fig. 13 bed."""
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = run(p, "core", 5.0, snapshot_every_rev=1.0, progress=False)
    m = dataset_metrics(ds)
    return {"counts": m.streak_count_snapshots.values.astype(np.int64),
            "regime": np.array(str(m.regime_snapshots.values[-1])),
            "seconds": np.float64(time.perf_counter() - t0)}


def rel_l2(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def differences(series: list[np.ndarray]) -> list[float]:
    return [rel_l2(series[i + 1], series[i]) for i in range(len(series) - 1)]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help=f"only the rows {', '.join(QUICK_ROWS)}")
    ap.add_argument("--levels", type=int, nargs="+", default=list(LEVELS), metavar="N_X")
    ap.add_argument("--extra", type=int, nargs="*", default=[2240], metavar="N_X",
                    help="finer levels of the q(0) series for the rows "
                         f"{', '.join(EXTRA_ROWS)}, and of the Fig. 13 bed for the first with "
                         "the hydrostatic layer (default 2240; none: --extra)")
    ap.add_argument("--cache", default=DEFAULT_CACHE, help="directory of cached runs ('' for none)")
    ap.add_argument("--no-write", action="store_true", help="print only")
    args = ap.parse_args(argv)
    levels = sorted(args.levels)
    cache = RunCache(args.cache or None)
    rec = 1.0 / (4 * levels[0])  # one bed interval of the coarsest level
    rows = {k: v for k, v in ROWS.items() if not args.quick or k in QUICK_ROWS}
    t0 = time.perf_counter()
    table = [("| rule | layer model | q(0) raw, successive differences | finest pair < 2 % | "
              "Fig. 13: streaks after 1-5 rev (regime) at n_x = "
              f"{', '.join(map(str, levels))} |"), "|---|---|---|---|---|"]
    extra_lines = []

    def row(name: str, kw: dict, model: str, ns: list[int]) -> list[float]:
        """Append the table row of rule ``name`` (Params ``kw``) with ``model``; returns the
        successive differences of its q(0) series over the levels ``ns``."""
        runs = []
        for n_x in ns:
            p = level(n_x, layer_model=model, **kw)
            runs.append(cache.get(p, f"pass {rec}", lambda p=p: streak_pass(p, rec)))
        d = differences([r["q"] for r in runs])
        beds = []
        if kw["model"] == "moving":
            for n_x in levels:
                p = level(n_x, layer_model=model, **kw)
                b = cache.get(p, "fig13", lambda p=p: fig13_bed(p))
                beds.append(f"{list(map(int, b['counts']))} ({b['regime']})")
        first = d[:len(levels) - 1]
        table.append(f"| {name} | {model} | {', '.join(f'{100 * x:.2f} %' for x in first)} | "
                     f"{'yes' if first[-1] < 0.02 else 'no'} | {'; '.join(beds)} |")
        print(table[-1], flush=True)
        return d

    for name, kw in rows.items():
        for model in LAYER_MODELS:
            ns = levels + ([n for n in args.extra if n > levels[-1]] if name in EXTRA_ROWS else [])
            d = row(name, kw, model, ns)
            first = d[:len(levels) - 1]
            if len(d) > len(first):
                extra_lines.append(
                    f"- {name}, {model} layer: n_x {', '.join(map(str, ns))}: "
                    f"{', '.join(f'{100 * x:.2f} %' for x in d)}")
                if name == EXTRA_ROWS[0] and model == "hydrostatic":
                    beds = [cache.get(p, "fig13", lambda p=p: fig13_bed(p)) for p in
                            (level(n, layer_model=model, **kw) for n in ns[len(levels):])]
                    extra_lines[-1] += "; Fig. 13 at " + ", ".join(
                        f"{n}: {list(map(int, b['counts']))} ({b['regime']})"
                        for n, b in zip(ns[len(levels):], beds))
    text = "\n".join(table)
    if extra_lines:
        text += ("\n\nWith finer levels (the q(0) series; the Fig. 13 bed too for "
                 f"{EXTRA_ROWS[0]}, hydrostatic layer):\n\n" + "\n".join(extra_lines))
    table = table[:2]
    for name in (n for n in SECOND_ROWS if n in rows):
        for model in LAYER_MODELS:
            row(name, dict(ROWS[name], **SECOND_POINT), model, levels)
    point = ", ".join(f"{k} {v:g}" for k, v in SECOND_POINT.items())
    text += (f"\n\nThe same at a second point, of the knife-edge ({point}; point A of the "
             "ensemble section), in both scenes:\n\n" + "\n".join(table))
    text += (
        f"\n\nRaw q(0) of the Fig. 10 streak pass (`core_streak`, 1 rev, f_c = \"track\" "
        f"+ 0.005 unless fixed, recorded every {rec:.3g} rev) and the Fig. 13 bed (`core`, "
        "5 rev, 0.75 rpm); upwind, cfl 0.9, n_r = n_x / 2, n_theta = 4 n_x; relative L2 "
        "differences between successive levels. The hydrostatic layer with pressure_tau_rev "
        f"= 0.5. A fixed f_c is the tracked value at t = 0 ({F_C_FIXED}). Total "
        f"{time.perf_counter() - t0:.0f} s (cached runs not rerun).")
    publish("moving_convergence", text, write=not args.no_write)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
