"""docs/benchmarks.md: every section is headed by a command that exists."""

import os
import re

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_every_section_names_a_benchmark_script_and_its_flags():
    with open(os.path.join(ROOT, "docs", "benchmarks.md"), encoding="utf-8") as fh:
        text = fh.read()
    heads = re.findall(r"<!-- begin (\w+) -->\n## (\w+): `python -m benchmarks\.(\w+)([^`]*)`",
                       text)
    assert len(heads) == text.count("<!-- begin ") > 10
    for marker, title, module, flags in heads:
        assert marker == title
        path = os.path.join(ROOT, "benchmarks", f"{module}.py")
        assert os.path.exists(path), f"section {marker}: no benchmarks/{module}.py"
        with open(path, encoding="utf-8") as fh:
            source = fh.read()
        for flag in re.findall(r"--[\w-]+", flags):
            assert f'"{flag}"' in source, f"section {marker}: {module} has no {flag}"
