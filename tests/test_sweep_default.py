"""The README's main command: ``drumsweep sweep`` with no SPEC (9 points, an ensemble of 22
runs each)."""

import os

import pytest
import xarray as xr
from sweep_helpers import run_command

from drumsweep.orchestrator import load_spec


@pytest.mark.slow
def test_default_sweep_writes_the_regime_map(tmp_path):
    result = run_command("sweep", "--workers", "2", cwd=tmp_path, timeout=600)
    assert result.returncode == 0, result.stderr
    assert sorted(os.listdir(tmp_path)) == ["drumsweep-regime.nc", "drumsweep-regime.png"]
    spec = load_spec(None)
    with xr.open_dataset(tmp_path / "drumsweep-regime.nc") as ds:
        assert ds.sizes["run"] == spec.n_runs and (ds["status"] == "ok").all()
        assert ds.attrs["sweep_spec_hash"] == spec.hash
    assert "9 points of the ensemble over f_c_offset, layer_model: " in result.stdout
    assert "ensemble map drumsweep-regime.png" in result.stdout
    # the same command again: nothing to run (the regime map is redrawn from the file)
    again = run_command("sweep", cwd=tmp_path, timeout=120)
    assert again.returncode == 0 and "already done" in again.stderr
