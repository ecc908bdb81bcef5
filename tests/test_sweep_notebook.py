"""docs/notebooks/regime_analysis.ipynb: shipped executed, and run from top to bottom on a
sweep made by the tests and on the sweep it makes itself."""

import json
import os

import pytest
from sweep_helpers import shared_sweep

NOTEBOOK = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "docs",
                        "notebooks", "regime_analysis.ipynb")


def _execute(folder):
    """The notebook executed with ``folder`` as its working directory."""
    nbformat = pytest.importorskip("nbformat", reason="needs the test extras (nbformat)")
    nbclient = pytest.importorskip("nbclient", reason="needs the test extras (nbclient)")
    pytest.importorskip("ipykernel", reason="needs the test extras (ipykernel)")
    nb = nbformat.read(NOTEBOOK, as_version=4)
    nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                            resources={"metadata": {"path": str(folder)}}).execute()
    return nb


def _outputs(nb):
    return [o for c in nb["cells"] if c["cell_type"] == "code" for o in c["outputs"]]


def _errors(nb):
    return [f"{o['ename']}: {o['evalue']}" for o in _outputs(nb) if o["output_type"] == "error"]


def _images(nb):
    return [o for o in _outputs(nb) if "image/png" in o.get("data", {})]


def test_regime_analysis_notebook_runs(tmp_path_factory, tmp_path, monkeypatch):
    path = shared_sweep(tmp_path_factory)
    monkeypatch.setenv("DRUMSWEEP_SWEEP", path)
    nb = _execute(tmp_path)
    assert not _errors(nb)
    assert len(_images(nb)) >= 4  # regime map, beds, q(0) of several runs, series
    text = "".join(o.get("text", "") for o in _outputs(nb))
    assert "tiny" in text and "axes: [['omega_rpm'], ['fill'], ['size_ratio']]" in text


@pytest.mark.slow
def test_notebook_makes_its_own_sweep_where_there_is_none(tmp_path, monkeypatch):
    """Run in a folder without a sweep file (as from docs/notebooks on a fresh clone): the
    notebook runs the default sweep into a temporary folder and removes it at the end."""
    monkeypatch.delenv("DRUMSWEEP_SWEEP", raising=False)
    nb = _execute(tmp_path)
    assert not _errors(nb)
    assert len(_images(nb)) >= 4
    text = "".join(o.get("text", "") for o in _outputs(nb))
    from drumsweep.orchestrator import load_spec

    assert "drumsweep-regime - " in text and f"ok    {load_spec(None).n_runs}" in text
    assert os.listdir(tmp_path) == []  # nothing written where it ran


def test_shipped_notebook_is_executed():
    """The file carries the outputs of one run from top to bottom, small enough to ship."""
    assert os.path.getsize(NOTEBOOK) < 400_000
    with open(NOTEBOOK, encoding="utf-8") as f:
        nb = json.load(f)
    code = [c for c in nb["cells"] if c["cell_type"] == "code"]
    assert [c["execution_count"] for c in code] == list(range(1, len(code) + 1))
    assert all(c["outputs"] for c in code[:-1])  # every cell but the last (closing) shows something
    assert not _errors(nb) and len(_images(nb)) >= 4
    text = json.dumps([c["outputs"] for c in code])
    assert "/tmp" not in text and "Traceback" not in text
