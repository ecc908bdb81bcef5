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
offset resolution a label can be trusted to. Prints a table and writes the
section between the markers in docs/benchmarks.md.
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


def label(p: Params) -> tuple[str, float]:
    """Regime letter and the time-mean upper-segment fraction of one 5-rev run."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ds = run(p, "core", 5.0, snapshot_every_rev=None, progress=False)
    except RunError:
        return "x", float("nan")
    return LETTER[str(dataset_metrics(ds)["regime"].values)], float(ds.f_upper.mean())


def transition(letters: str, offsets: np.ndarray) -> str:
    """Offsets between which the label changes."""
    flips = [f"{0.5 * (offsets[i] + offsets[i + 1]):+.4f}"
             for i in range(len(letters) - 1) if letters[i] != letters[i + 1]]
    return ", ".join(flips) if flips else "none"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="offset step 0.0025")
    ap.add_argument("--no-write", action="store_true", help="print only")
    args = ap.parse_args(argv)
    step = 0.0025 if args.quick else 0.001
    offsets = np.round(np.arange(-0.015, 0.025 + 1e-9, step), 4)
    t0 = time.perf_counter()
    rows = ["| point | layer model | regime at f_c_offset = "
            f"{offsets[0]:+.3f} ... {offsets[-1]:+.3f} (step {step:g}) | label changes at | "
            "f_upper: default vs MUSCL 400 |", "|---|---|---|---|---|"]
    for name, pt in POINTS.items():
        for model in ("paper", "hydrostatic"):
            base = Params(model="moving", layer_model=model, **pt)
            results = [label(base.replace(f_c_offset=float(o))) for o in offsets]
            letters = "".join(r[0] for r in results)
            mid = base.replace(f_c_offset=0.005)
            fine = mid.replace(scheme="muscl", n_x=400, n_theta=1600)
            f_def = label(mid)[1]
            f_fine = label(fine)[1]
            rows.append(f"| {name} | {model} | `{letters}` | {transition(letters, offsets)} | "
                        f"{f_def:.4f} vs {f_fine:.4f} ({f_fine - f_def:+.4f}) |")
            print(rows[-1], flush=True)
    text = "\n".join(rows) + (
        "\n\nn none, p partial, s streaks, x failed; moving interface, `core`, 5 rev, "
        "f_c = \"track\", upwind n_x = 200 (the default). The last column is the time-mean "
        "small-bead fraction of the upper segment at f_c_offset = 0.005 on the default grid "
        "and with MUSCL at n_x = 400 (n_r 200, n_theta 1600): where labels change within a "
        "few thousandths of the offset, a grid error of that size in the segment fraction "
        "moves the boundary by as much, so a single run's label near a flip is not a "
        f"property of the model. Total {time.perf_counter() - t0:.0f} s.")
    publish("knife_edge", text, write=not args.no_write)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
