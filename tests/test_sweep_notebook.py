"""docs/notebooks/regime_analysis.ipynb runs from top to bottom on a sweep made by the tests."""

import os

import pytest
from sweep_helpers import shared_sweep

NOTEBOOK = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "docs",
                        "notebooks", "regime_analysis.ipynb")


def test_regime_analysis_notebook_runs(tmp_path_factory, tmp_path, monkeypatch):
    nbformat = pytest.importorskip("nbformat", reason="needs the test extras (nbformat)")
    nbclient = pytest.importorskip("nbclient", reason="needs the test extras (nbclient)")
    pytest.importorskip("ipykernel", reason="needs the test extras (ipykernel)")
    path = shared_sweep(tmp_path_factory)
    monkeypatch.setenv("DRUMSWEEP_SWEEP", path)
    nb = nbformat.read(NOTEBOOK, as_version=4)
    nbclient.NotebookClient(nb, timeout=300, kernel_name="python3",
                            resources={"metadata": {"path": str(tmp_path)}}).execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    images = [o for o in outputs if "image/png" in o.get("data", {})]
    assert len(images) >= 4  # streak index, regime map, beds, series
