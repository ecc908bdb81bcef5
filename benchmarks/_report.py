"""Write one benchmark's table into its own section of docs/benchmarks.md."""

from __future__ import annotations

import os
import re

DOC = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "docs",
                   "benchmarks.md")
TITLE = "# Benchmarks\n\nEach section is written by the script named in it; rerun the script to refresh it.\n"


def write_section(name: str, body: str, doc: str = DOC) -> None:
    """Replace (or append) the block between the markers of section ``name``."""
    begin, end = f"<!-- begin {name} -->", f"<!-- end {name} -->"
    block = f"{begin}\n## {name}: `python -m benchmarks.{name}`\n\n{body}\n{end}"
    text = open(doc).read() if os.path.exists(doc) else TITLE
    pattern = re.compile(re.escape(begin) + ".*?" + re.escape(end), re.S)
    if pattern.search(text):
        text = pattern.sub(lambda m: block, text)
    else:
        text = text.rstrip("\n") + "\n\n" + block + "\n"
    with open(doc, "w") as fh:
        fh.write(text)
