"""The first sweep of a fresh install: `drumsweep sweep` from an empty numba cache, then again.

Run from the repository root:  python -m benchmarks.first_sweep [--repeats 3]

Each repeat runs the embedded default sweep (`drumsweep sweep`, no arguments) twice in a
new empty folder as a command of its own, stderr to a pipe as in a log: first with a new
empty ``NUMBA_CACHE_DIR`` (numba then writes and reads its cache there, so this is the
first sweep of a fresh install), then with the cache that run filled (every later sweep).
It reports the wall time of the command, the compile time the sweep itself reports, the
longest time stderr stayed silent (no progress or compiling line), and the README's
quotes of these times with the ratio of quote to measurement. Prints a table and writes
the section between the markers in docs/benchmarks.md.
"""

from __future__ import annotations

import importlib.util
import os
import platform
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time

from ._report import cpu_model, repeat_and_publish

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
#: the README's sentence on the default sweep's times
QUOTE = re.compile(r"(\d+) runs in about (\d+) s on 2 cores, plus about (\d+) s the first time")
COMPILED = re.compile(r"compiling the kernels (\d+) s")


def one(folder: str, cache: str, *args: str) -> dict:
    """One `drumsweep sweep [args]` in ``folder`` with the numba cache in ``cache``."""
    env = dict(os.environ, NUMBA_CACHE_DIR=cache)
    stamps: list[tuple[float, str]] = []
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "drumsweep", "sweep", *args], cwd=folder,
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

    def read() -> None:  # a line ends at "\n" or at a bar's "\r"
        line = ""
        while (c := proc.stderr.read(1)):
            if c in "\r\n":
                if line.strip():
                    stamps.append((time.perf_counter() - t0, line.strip()))
                line = ""
            else:
                line += c

    reader = threading.Thread(target=read)
    reader.start()
    out = proc.stdout.read()
    proc.wait()
    wall = time.perf_counter() - t0
    reader.join()
    if proc.returncode != 0:
        raise RuntimeError(f"drumsweep sweep exited {proc.returncode}: "
                           + " | ".join(s for _, s in stamps[-3:]))
    times = [0.0, *(t for t, _ in stamps), wall]
    text = " ".join(s for _, s in stamps)
    found = COMPILED.search(text)
    return {"wall": wall, "silence": max(b - a for a, b in zip(times, times[1:])),
            "compile": float(found.group(1)) if found else 0.0, "summary": out.strip()}


def measure(repeats: int) -> dict[str, list[dict]]:
    rows: dict[str, list[dict]] = {"first": [], "later": []}
    for rep in range(repeats):
        base = tempfile.mkdtemp(prefix="first-sweep-")
        try:
            cache = os.path.join(base, "numba-cache")
            for kind in ("first", "later"):
                folder = os.path.join(base, kind)
                os.mkdir(folder)
                row = one(folder, cache)
                rows[kind].append(row)
                print(f"repeat {rep} {kind}: {row['wall']:.1f} s (compiling {row['compile']:.0f}"
                      f" s, longest silence {row['silence']:.1f} s)", flush=True)
        finally:
            shutil.rmtree(base, ignore_errors=True)
    return rows


def report(rows: dict[str, list[dict]]) -> str:
    med = {k: {f: statistics.median(r[f] for r in v) for f in ("wall", "compile", "silence")}
           for k, v in rows.items()}
    first, later = med["first"], med["later"]
    n = len(rows["first"])
    readme = open(os.path.join(ROOT, "README.md"), encoding="utf-8").read()
    quote = QUOTE.search(" ".join(readme.split()))
    lines = [
        f"Machine: {platform.machine()}, {cpu_model()}, Python {platform.python_version()}, "
        f"{os.cpu_count()} cores. `python -m drumsweep sweep` (the embedded default sweep) "
        "as a command, stderr to a pipe, in a new empty folder; *first*: a new empty "
        "`NUMBA_CACHE_DIR` (the first sweep of a fresh install), *later*: the cache the "
        f"first one filled. Medians of {n} repeats, first and later alternating; "
        "*compiling* is what the sweep reports (`... (compiling the kernels N s)`), "
        "*silence* the longest time without a line on stderr. The dask dashboard "
        + ("is started (bokeh is installed, as with the `dashboard` or `test` extra)."
           if importlib.util.find_spec("bokeh") else "is not started (bokeh is not installed)."),
        "",
        "| sweep | wall time | compiling | longest silence |",
        "|---|---|---|---|",
        f"| first (empty cache) | {first['wall']:.1f} s | {first['compile']:.0f} s | "
        f"{first['silence']:.1f} s |",
        f"| later (cache filled) | {later['wall']:.1f} s | - | {later['silence']:.1f} s |",
        "",
        f"Range of the first sweep: {min(r['wall'] for r in rows['first']):.1f}-"
        f"{max(r['wall'] for r in rows['first']):.1f} s. Summary line: "
        f"`{rows['later'][-1]['summary'][:120]}...`",
    ]
    if quote:
        runs, q_later, q_compile = (int(g) for g in quote.groups())
        extra = first["wall"] - later["wall"]
        lines += ["", f"The README quotes {runs} runs in about {q_later} s plus about "
                  f"{q_compile} s the first time: {q_later / later['wall']:.2f}x the later "
                  f"sweep and {q_compile / extra:.2f}x the first sweep's extra "
                  f"{extra:.1f} s (within 2x when both lie in 0.5-2)."]
    return "\n".join(lines)


def main() -> None:
    repeat_and_publish("first_sweep", __doc__, measure, report)


if __name__ == "__main__":
    main()
