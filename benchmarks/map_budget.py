"""The shipped maps' cost against the budget: at most twice the 972-run map they replaced.

Run from the repository root:  python -m benchmarks.map_budget [--repeats 3]

The budget of an ensemble map is twice the wall time of the regime map drumsweep
shipped before maps became ensembles: 972 runs, 5 rev each, upwind at n_x = 280 and
n_theta = 1120 (the preset `map` of that time), one layer model and three f_c offsets
(``REFERENCE`` below, that spec as it was). Each repeat runs, as commands in new empty
folders and in this order, the reference, `sweeps/regime_map.toml`,
`sweeps/streak_window.toml` and `sweeps/regime_screen.toml` on 2 local workers, after one default sweep that fills a new
numba cache (compiling is not counted). Reports each sweep's median wall time and its
ratio to the reference within each repeat. Prints a table and writes the section
between the markers in docs/benchmarks.md.
"""

from __future__ import annotations

import os
import platform
import re
import shutil
import statistics
import tempfile

from ._report import cpu_model, repeat_and_publish
from .first_sweep import one

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
#: the map shipped before the ensembles (sweeps/regime_map.toml at 5043969), comments cut
REFERENCE = """\
name = "regime_map"
scene = "core"
revolutions = 5.0
record_every_rev = 0.0125

[params]
model = "moving"
f_c = "track"
scheme = "upwind"
n_x = 280
n_theta = 1120
cfl = 0.9

[axes]
omega_rpm = [0.5, 0.75, 1.0, 1.5, 2.25, 3.0]
fill = [0.2, 0.35, 0.5, 0.55, 0.65, 0.8]
size_ratio = [0.3333333333333333, 0.5, 0.6666666666666666]
delta_m = {start = 0.005, stop = 0.02, num = 3, scale = "log"}
f_c_offset = [-0.015, 0.005, 0.025]
"""
SWEEPS = {"972-run map (budget / 2)": None,
          "sweeps/regime_map.toml": os.path.join(ROOT, "sweeps", "regime_map.toml"),
          "sweeps/streak_window.toml": os.path.join(ROOT, "sweeps", "streak_window.toml"),
          "sweeps/regime_screen.toml": os.path.join(ROOT, "sweeps", "regime_screen.toml")}
RUNS = re.compile(r"^out\.nc: (\d+) runs over", re.M)


def measure(repeats: int) -> dict[str, list[dict]]:
    rows: dict[str, list[dict]] = {k: [] for k in SWEEPS}
    base = tempfile.mkdtemp(prefix="map-budget-")
    try:
        cache = os.path.join(base, "numba-cache")
        warm = os.path.join(base, "warm")
        os.mkdir(warm)
        one(warm, cache)
        with open(os.path.join(base, "reference.toml"), "w") as fh:
            fh.write(REFERENCE)
        for rep in range(repeats):
            for k, (name, spec) in enumerate(SWEEPS.items()):
                folder = os.path.join(base, f"{rep}-{k}")
                os.mkdir(folder)
                row = one(folder, cache, spec or os.path.join(base, "reference.toml"), "-o",
                          "out.nc")
                rows[name].append(row)
                print(f"repeat {rep} {name}: {row['wall']:.1f} s", flush=True)
                shutil.rmtree(folder)
    finally:
        shutil.rmtree(base, ignore_errors=True)
    return rows


def report(rows: dict[str, list[dict]]) -> str:
    ref = rows["972-run map (budget / 2)"]
    lines = [
        f"Machine: {platform.machine()}, {cpu_model()}, Python {platform.python_version()}, "
        f"{os.cpu_count()} cores. `python -m drumsweep sweep SPEC -o out.nc` as a command on "
        "2 local workers, kernels compiled beforehand; the sweeps in turn, "
        f"{len(ref)} times. *Ratio*: the median over repeats of the sweep's wall time over "
        "the 972-run map's in the same repeat; the budget is 2.",
        "",
        "| sweep | runs | wall time (median) | range | ratio to the 972-run map |",
        "|---|---|---|---|---|",
    ]
    for name, got in rows.items():
        walls = [r["wall"] for r in got]
        runs = RUNS.search(got[-1]["summary"] + "\n")
        ratio = statistics.median(a["wall"] / b["wall"] for a, b in zip(got, ref))
        lines.append(f"| {name} | {runs.group(1) if runs else '?'} | "
                     f"{statistics.median(walls):.1f} s | {min(walls):.1f}-{max(walls):.1f} s "
                     f"| {ratio:.2f} |")
    return "\n".join(lines)


def main() -> None:
    repeat_and_publish("map_budget", __doc__, measure, report)


if __name__ == "__main__":
    main()
