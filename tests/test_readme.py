"""Every ```python block of README.md and docs/sweeps.md runs as a script, as a new user
would run it: saved to a file in an empty folder and started with ``python script.py``.

The folder holds a link to the repository's ``sweeps/`` (the snippets name its files
relative to the top of a clone); a block that imports a package that is not installed
(such as ``dask_jobqueue`` for a batch cluster) is skipped, naming it, and so is a block
right under a line ``<!-- not a script: REASON -->``, giving the reason.
"""

from __future__ import annotations

import ast
import importlib.util
import os
import re
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DOCUMENTS = ("README.md", os.path.join("docs", "sweeps.md"))
_BLOCK = re.compile(r"^(?:<!-- not a script: ([^\n]*?) -->\n)?```python[ \t]*\n(.*?)^```[ \t]*$",
                    re.DOTALL | re.MULTILINE)


def python_blocks(text: str) -> list[tuple[int, str, str | None]]:
    """(line number of the opening fence, code, the reason it is not a script or None) of
    every ```python block of a Markdown text."""
    return [(text.count("\n", 0, m.start(2)), m.group(2), m.group(1))
            for m in _BLOCK.finditer(text)]


def _read(doc: str) -> str:
    with open(os.path.join(ROOT, doc), encoding="utf-8") as f:
        return f.read()


def _blocks() -> list:
    params = []
    for doc in DOCUMENTS:
        for line, code, reason in python_blocks(_read(doc)):
            marks = [pytest.mark.skip(reason=f"not a script: {reason}")] if reason else []
            params.append(pytest.param(doc, code, id=f"{doc}:{line}", marks=marks))
    return params


def _missing_modules(code: str) -> list[str]:
    """Top-level packages the code imports that are not installed."""
    names = set()
    for node in ast.walk(ast.parse(code)):
        if isinstance(node, ast.Import):
            names.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            names.add(node.module.split(".")[0])
    return sorted(n for n in names if importlib.util.find_spec(n) is None)


def _written_files(code: str) -> list[str]:
    """File names the code passes as string literals ending in .nc or .png (its outputs)."""
    return sorted({n.value for n in ast.walk(ast.parse(code))
                   if isinstance(n, ast.Constant) and isinstance(n.value, str)
                   and re.fullmatch(r"[\w./-]+\.(nc|png)", n.value)})


def test_blocks_are_found():
    found = {doc: python_blocks(_read(doc)) for doc in DOCUMENTS}
    assert len(found["README.md"]) >= 2 and len(found[DOCUMENTS[1]]) >= 2
    text = "text\n```python\nx = 1\n```\n```bash\nls\n```\n<!-- not a script: needs a.nc -->\n"
    assert python_blocks(text + "```python\ny = 2\n```\n") == [
        (2, "x = 1\n", None), (9, "y = 2\n", "needs a.nc")]
    # a mark above a shell block (tests/test_docs_in_order.py) does not reach a later block
    text = "<!-- not a script: a -->\n```console\nx\n```\n<!-- a note -->\n```python\ny = 1\n```\n"
    assert python_blocks(text) == [(6, "y = 1\n", None)]


@pytest.mark.slow
@pytest.mark.parametrize("doc, code", _blocks())
def test_snippet_runs_as_a_script(doc, code, tmp_path):
    missing = _missing_modules(code)
    if missing:
        pytest.skip(f"needs {', '.join(missing)}, not installed")
    os.symlink(os.path.join(ROOT, "sweeps"), tmp_path / "sweeps")
    script = tmp_path / "snippet.py"
    script.write_text(code, encoding="utf-8")
    env = dict(os.environ, MPLBACKEND="Agg")  # no windows; a headless machine picks Agg too
    res = subprocess.run([sys.executable, script.name], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=1800, check=False)
    assert res.returncode == 0, f"{doc} snippet failed:\n{res.stderr[-4000:]}"
    assert "Traceback" not in res.stderr, res.stderr[-4000:]
    for name in _written_files(code):
        assert (tmp_path / name).is_file(), f"the snippet did not write {name}"
    assert not list(tmp_path.glob("*.parts")), "a sweep's parts folder was left behind"
