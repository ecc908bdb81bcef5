"""What the benchmark scripts share: timing by medians, the CPU's name, and writing each one's section of docs/benchmarks.md."""

from __future__ import annotations

import argparse
import os
import re
import statistics
import time

DOC = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "docs",
                   "benchmarks.md")
TITLE = "# Benchmarks\n\nEach section is written by the script named in it; rerun the script to refresh it.\n"


def write_section(name: str, body: str, doc: str = DOC, command: str | None = None) -> None:
    """Replace (or append) the block between the markers of section ``name``, headed by the
    command that writes it (default ``python -m benchmarks.NAME``)."""
    begin, end = f"<!-- begin {name} -->", f"<!-- end {name} -->"
    command = command or f"python -m benchmarks.{name}"
    block = f"{begin}\n## {name}: `{command}`\n\n{body}\n{end}"
    text = open(doc).read() if os.path.exists(doc) else TITLE
    pattern = re.compile(re.escape(begin) + ".*?" + re.escape(end), re.S)
    if pattern.search(text):
        text = pattern.sub(lambda m: block, text)
    else:
        text = text.rstrip("\n") + "\n\n" + block + "\n"
    with open(doc, "w") as fh:
        fh.write(text)


def publish(name: str, text: str, write: bool = True, command: str | None = None) -> None:
    """Print a benchmark's report and, unless ``write`` is false, store it as section ``name``
    (headed by ``command``, see :func:`write_section`)."""
    print(text)
    if write:
        write_section(name, text, command=command)


def repeat_and_publish(name: str, doc: str, measure, report, repeats: int = 3) -> None:
    """The command line of a benchmark that measures ``--repeats`` times: print
    ``report(measure(repeats))`` and store it as section ``name`` unless ``--no-write``."""
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=repeats)
    ap.add_argument("--no-write", action="store_true", help="print only")
    args = ap.parse_args()
    publish(name, report(measure(args.repeats)), write=not args.no_write)


def cpu_model() -> str:
    """The CPU's model name from /proc/cpuinfo ("unknown CPU" where there is none)."""
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "unknown CPU"


def median_time(fn, repeats: int, warm: bool = False) -> float:
    """Median wall time [s] of ``repeats`` calls of ``fn`` (after one unmeasured call if ``warm``)."""
    if warm:
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)
