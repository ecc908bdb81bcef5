"""Files say which software wrote them (drumsweep.provenance, docs/output.md)."""

from __future__ import annotations

import importlib.metadata
import re
import shutil
import subprocess

import netCDF4
import pytest
from output_helpers import RUN_REVOLUTIONS, run_file, sweep_file

import drumsweep
from drumsweep import provenance

HISTORY = r"^\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ drumsweep (\S+): (.+)$"


@pytest.fixture(scope="module")
def attrs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("provenance")
    run_file(folder / "run.nc")
    sweep_file(folder / "sweep.nc")
    out = {}
    for kind in ("run", "sweep"):
        with netCDF4.Dataset(folder / f"{kind}.nc") as nc:
            out[kind] = {k: nc.getncattr(k) for k in nc.ncattrs()}
    return out


@pytest.mark.parametrize("kind", ["run", "sweep"])
def test_files_carry_versions_and_a_history_line(attrs, kind):
    a = attrs[kind]
    assert a["drumsweep_version"] == importlib.metadata.version("drumsweep")
    for name in ("numba", "numpy", "xarray", "netCDF4", "dask", "distributed"):
        assert a[f"{name}_version"] == importlib.metadata.version(name), name
    version, action = re.match(HISTORY, a["history"]).groups()
    assert version == a["drumsweep_version"]
    assert action == (f"run of scene core, {RUN_REVOLUTIONS:g} rev" if kind == "run" else
                      f"sweep tiny of 4 runs (sweep_spec_hash {a['sweep_spec_hash'][:12]})")
    assert a["created"].startswith(a["history"][:19])
    assert a.get("drumsweep_commit") == provenance.git_commit()


def test_git_commit_is_the_checkout_head_when_imported_from_one():
    top = provenance.os.path.dirname(provenance._PACKAGE_DIR)
    if shutil.which("git") is None or not provenance.os.path.exists(f"{top}/.git"):
        pytest.skip("drumsweep is not imported from a git checkout here")
    head = subprocess.run(["git", "-C", top, "rev-parse", "HEAD"], capture_output=True,
                          text=True, check=True).stdout.strip()
    assert provenance.git_commit() in (head, f"{head}-dirty")


def test_git_commit_is_none_without_git_or_outside_a_checkout(monkeypatch, tmp_path):
    provenance.git_commit.cache_clear()
    try:
        monkeypatch.setenv("PATH", str(tmp_path))  # no git on the path
        assert provenance.git_commit() is None
        provenance.git_commit.cache_clear()
        monkeypatch.undo()
        (tmp_path / "site" / "drumsweep").mkdir(parents=True)  # an installed copy
        monkeypatch.setattr(provenance, "_PACKAGE_DIR", str(tmp_path / "site" / "drumsweep"))
        assert provenance.git_commit() is None
    finally:
        monkeypatch.undo()
        provenance.git_commit.cache_clear()


def test_the_dataset_of_a_run_carries_it_too():
    ds = drumsweep.run(drumsweep.Params(n_x=32, n_theta=64), "pure", 1 / 64, progress=False)
    assert ds.attrs["Conventions"] == "CF-1.9"
    assert re.match(HISTORY, ds.attrs["history"]).group(2) == "run of scene pure, 0.015625 rev"
