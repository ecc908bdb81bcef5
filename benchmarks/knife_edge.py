"""The f_c knife-edge: regime against f_c_offset at fine spacing, against the grid's error in f.

Run from the repository root:  python -m benchmarks.knife_edge [--quick]

With f_c = "track" the moving interface steepens a segment when its mean
small-bead fraction exceeds its own running mean plus ``f_c_offset``; the
outcome of a run hinges on the sign of (segment fraction - running mean -
offset). For three points of the regime map (the paper's Fig. 13 case and the
two points whose labels did not settle under refinement) this script runs
the moving-interface ``core`` scene for 5 rev at offsets -0.015 ... 0.025 in
steps of 0.001 (--quick: 0.0025), for both layer models at the default grid,
and prints one letter per offset (n none, p partial, s streaks, x failed). It
also measures how much the upper segment's fraction (time mean over the run)
changes between the default grid and MUSCL at n_x = 400, which bounds the
offset resolution a label can be trusted to; with ``--fine-labels`` it also scans
the offsets on that finer grid and counts the offsets whose labels agree.

The same scan is repeated, paper layer only, for the other moving-interface
rules given by ``--rule RULE:WIDTH`` (``interface_rule``, ``f_c_width``; default
smooth:0.005 and smooth:0.01; ``--rule none`` for none), and a second table gives,
for the switch and each of those rules, the streak count per revolution and the
regime of the Figs. 13-15 cases (``core``, 5 rev, f_c_offset 0.005, as in
docs/reproduce.py). Prints the tables and writes the section between the
markers in docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np

from drumsweep import Params, RunError, run
from drumsweep.analysis import dataset_metrics

from benchmarks._report import publish

POINTS = {
    "Fig. 13 (0.75 rpm, fill 0.5, r 1/3, delta_m 0.01)":
        dict(omega_rpm=0.75, fill=0.5, size_ratio=1 / 3, delta_m=0.01),
    "A (0.517 rpm, fill 0.514, r 0.441, delta_m 0.014)":
        dict(omega_rpm=0.517, fill=0.514, size_ratio=0.441, delta_m=0.014),
    "B (0.713 rpm, fill 0.489, r 0.569, delta_m 0.010)":
        dict(omega_rpm=0.713, fill=0.489, size_ratio=0.569, delta_m=0.010),
}
LETTER = {"none": "n", "partial": "p", "streaks": "s"}
#: the Figs. 13-15 cases of docs/reproduce.py (moving interface, core, 5 rev)
FIGURES = {
    "13 (0.75 rpm)": {},
    "13 (1.5 rpm, delta_m 0.02)": dict(omega_rpm=1.5, delta_m=0.02),
    "15a (fill 0.25)": dict(fill=0.25),
    "15b (r 2/3)": dict(size_ratio=2 / 3),
}
DEFAULT_RULES = ("smooth:0.005", "smooth:0.01")


def parse_rule(text: str) -> dict:
    """``"smooth:0.005"`` -> ``{"interface_rule": "smooth", "f_c_width": 0.005}`` (checked by Params)."""
    rule, _, width = text.partition(":")
    kw = {"interface_rule": rule}
    if width:
        kw["f_c_width"] = float(width)
    Params(model="moving", **kw)  # a bad rule or width: Params' one-line ValueError
    return kw


def rule_name(kw: dict) -> str:
    return kw["interface_rule"] + (f" {kw['f_c_width']:g}" if "f_c_width" in kw else "")


def label(p: Params) -> tuple[str, float]:
    """Regime letter and the time-mean upper-segment fraction of one 5-rev run."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ds = run(p, "core", 5.0, snapshot_every_rev=None, progress=False)
    except RunError:
        return "x", float("nan")
    return LETTER[str(dataset_metrics(ds)["regime"].values)], float(ds.f_upper.mean())


def figure_case(p: Params) -> str:
    """Streak count after each of 5 revolutions and the final regime, as docs/reproduce.py."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ds = run(p, "core", 5.0, snapshot_every_rev=1.0, progress=False)
    except RunError:
        return "failed"
    m = dataset_metrics(ds)
    count = [int(v) for v in m.streak_count_snapshots.values]
    return f"{count}, {m.regime_snapshots.values[-1]}"


def transition(letters: str, offsets: np.ndarray) -> str:
    """Offsets between which the label changes."""
    flips = [f"{0.5 * (offsets[i] + offsets[i + 1]):+.4f}"
             for i in range(len(letters) - 1) if letters[i] != letters[i + 1]]
    return ", ".join(flips) if flips else "none"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="offset step 0.0025")
    ap.add_argument("--no-write", action="store_true", help="print only")
    ap.add_argument("--rule", action="append", metavar="RULE:WIDTH",
                    help="an interface_rule (and f_c_width) to scan with the paper layer; "
                         "repeatable; default smooth:0.005 and smooth:0.01; 'none': only the switch")
    ap.add_argument("--fine-labels", action="store_true",
                    help="also scan the offsets with MUSCL at n_x 400 and count where the "
                         "labels agree with the default grid (about 5 s a run)")
    args = ap.parse_args(argv)
    try:
        rules = [parse_rule(r) for r in (args.rule or DEFAULT_RULES) if r != "none"]
    except ValueError as exc:
        ap.error(str(exc))
    step = 0.0025 if args.quick else 0.001
    offsets = np.round(np.arange(-0.015, 0.025 + 1e-9, step), 4)
    t0 = time.perf_counter()
    rows = ["| point | layer model | regime at f_c_offset = "
            f"{offsets[0]:+.3f} ... {offsets[-1]:+.3f} (step {step:g}) | label changes at | "
            "f_upper: default vs MUSCL 400 |", "|---|---|---|---|---|"]
    variants = [(m, {}, m) for m in ("paper", "hydrostatic")]
    variants += [("paper", kw, f"paper, {rule_name(kw)}") for kw in rules]
    for name, pt in POINTS.items():
        for model, kw, shown in variants:
            base = Params(model="moving", layer_model=model, **pt, **kw)
            results = [label(base.replace(f_c_offset=float(o))) for o in offsets]
            letters = "".join(r[0] for r in results)
            mid = base.replace(f_c_offset=0.005)
            fine = mid.replace(scheme="muscl", n_x=400, n_theta=1600)
            f_def = label(mid)[1]
            f_fine = label(fine)[1]
            agree = ""
            if args.fine_labels:
                fl = "".join(label(fine.replace(f_c_offset=float(o)))[0] for o in offsets)
                same = sum(a == b for a, b in zip(letters, fl))
                agree = f"; labels agree at {same}/{len(offsets)} offsets (MUSCL 400: `{fl}`)"
            rows.append(f"| {name} | {shown} | `{letters}` | {transition(letters, offsets)} | "
                        f"{f_def:.4f} vs {f_fine:.4f} ({f_fine - f_def:+.4f}){agree} |")
            print(rows[-1], flush=True)
    fig = ["| interface rule | " + " | ".join(FIGURES) + " |",
           "|---|" + "---|" * len(FIGURES)]
    for kw in [{"interface_rule": "switch"}] + rules:
        cells = [figure_case(Params(model="moving", **pt, **kw)) for pt in FIGURES.values()]
        fig.append(f"| {rule_name(kw)} | " + " | ".join(cells) + " |")
        print(fig[-1], flush=True)
    text = "\n".join(rows) + "\n\n" + "\n".join(fig) + (
        "\n\nn none, p partial, s streaks, x failed; moving interface, `core`, 5 rev, "
        "f_c = \"track\", upwind n_x = 200 (the default). A layer model with a rule name "
        "uses that interface_rule and f_c_width (its number); the others the paper's switch "
        "(Eq. 26). The last column is the time-mean "
        "small-bead fraction of the upper segment at f_c_offset = 0.005 on the default grid "
        "and with MUSCL at n_x = 400 (n_r 200, n_theta 1600): where labels change within a "
        "few thousandths of the offset, a grid error of that size in the segment fraction "
        "moves the boundary by as much, so a single run's label near a flip is not a "
        "property of the model (with --fine-labels: the offsets whose labels the two grids "
        "share). The second table: streak count after each revolution and "
        "the regime after 5 of the Figs. 13-15 cases (docs/reproduce.py; f_c_offset 0.005) "
        f"with each rule. Total {time.perf_counter() - t0:.0f} s.")
    publish("knife_edge", text, write=not args.no_write)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
