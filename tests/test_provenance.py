"""Files say which software wrote them (drumsweep.provenance, docs/output.md)."""

from __future__ import annotations

import importlib.metadata
import importlib.util
import os
import re
import shutil
import subprocess
import sysconfig
import venv as venv_module

import netCDF4
import pytest
from output_helpers import RUN_REVOLUTIONS, run_file, sweep_file

import drumsweep
from drumsweep import _version, cli, provenance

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


def test_without_git_or_outside_a_checkout_the_commit_is_the_builds(monkeypatch, tmp_path):
    provenance.git_commit.cache_clear()
    monkeypatch.setattr(provenance, "build_commit", "b" * 40)
    try:
        monkeypatch.setenv("PATH", str(tmp_path))  # no git on the path
        assert provenance.git_commit() == "b" * 40
        provenance.git_commit.cache_clear()
        monkeypatch.delenv("PATH")
        (tmp_path / "site" / "drumsweep").mkdir(parents=True)  # an installed copy
        monkeypatch.setattr(provenance, "_PACKAGE_DIR", str(tmp_path / "site" / "drumsweep"))
        assert provenance.git_commit() == "b" * 40
    finally:
        monkeypatch.undo()
        provenance.git_commit.cache_clear()


def test_an_installed_copy_records_the_commit_it_was_built_from(monkeypatch):
    """``pip install .`` of a checkout: no checkout beside the installed package; the commit
    setuptools-scm saw at the build (drumsweep/_build.py) is the file's, none without git."""
    head = "0123456789abcdef0123456789abcdef01234567"
    assert _version.commit_of("g" + head, False) == head
    assert _version.commit_of("g" + head, True) == f"{head}-dirty"
    assert _version.commit_of(None, False) is None  # built from an archive without git
    provenance.git_commit.cache_clear()
    monkeypatch.setattr(provenance, "_checkout_commit", lambda: None)
    try:
        monkeypatch.setattr(provenance, "build_commit", head)
        assert provenance.provenance_attrs("a run")["drumsweep_commit"] == head
        provenance.git_commit.cache_clear()
        monkeypatch.setattr(provenance, "build_commit", None)
        assert "drumsweep_commit" not in provenance.provenance_attrs("a run")
    finally:
        monkeypatch.undo()
        provenance.git_commit.cache_clear()


def test_drumsweep_version_prints_the_built_version_and_the_commit(capsys):
    assert cli.main(["--version"]) == 0
    commit = provenance.git_commit()  # in a checkout, the checkout's (test above)
    said = f" (commit {commit})" if commit else ""
    assert capsys.readouterr().out == f"drumsweep {drumsweep.__version__}{said}\n"
    if importlib.util.find_spec("drumsweep._build") is not None:  # built (installed)
        assert drumsweep.__version__ == importlib.metadata.version("drumsweep")


@pytest.mark.slow
def test_pip_install_of_a_shallow_clone_without_tags_records_its_commit(tmp_path):
    """A fresh ``pip install .`` into a new environment, from a depth-1 clone of this
    checkout's HEAD without tags (as CI clones), records that commit; from the same
    sources without .git it installs the fallback version and records no commit."""
    top = provenance.os.path.dirname(provenance._PACKAGE_DIR)
    if shutil.which("git") is None or not provenance.os.path.exists(f"{top}/.git"):
        pytest.skip("drumsweep is not imported from a git checkout here")
    head = _git(top, "rev-parse", "HEAD")
    clone, bare = tmp_path / "clone", tmp_path / "sources"
    subprocess.run(["git", "init", "-q", str(clone)], check=True)
    _git(clone, "fetch", "-q", "--depth", "1", "--no-tags", f"file://{top}", "HEAD")
    _git(clone, "checkout", "-q", "FETCH_HEAD")
    assert _git(clone, "rev-parse", "--is-shallow-repository") == "true"
    assert _git(clone, "tag") == ""
    bare.mkdir()
    archive = subprocess.run(["git", "-C", str(clone), "archive", "HEAD"], capture_output=True,
                             check=True).stdout
    subprocess.run(["tar", "-x", "-C", str(bare)], input=archive, check=True)
    commit, version = _installed(clone, tmp_path / "venv")
    # the fallback (pyproject.toml) stands for the missing tag; the version names the commit
    assert commit == head and re.fullmatch(r"0\.1\.1\.dev1\+unknown\.g([0-9a-f]{7,})", version)
    assert head.startswith(version.rsplit(".g", 1)[1])
    assert _installed(bare, tmp_path / "venv-bare") == (None, "0.1.0+unknown")


def _git(where, *args) -> str:
    return subprocess.run(["git", "-C", str(where), *args], capture_output=True, text=True,
                          check=True).stdout.strip()


#: run in the new environment: where its packages go; what provenance says of its drumsweep
_PURELIB = "import sysconfig; print(sysconfig.get_paths()['purelib'])"
_SAYS = "from drumsweep import provenance as p; print(p.git_commit(), p.package_version(), p.__file__)"


def _installed(source, venv) -> tuple[str | None, str]:
    """``pip install --no-deps SOURCE`` into a new virtual environment ``venv`` (the
    dependencies from this one's site-packages); the installed package's commit and version
    as provenance sees them."""
    venv_module.create(venv, with_pip=True)
    python = str(venv / "bin" / "python")

    def out(*args: str) -> str:
        return subprocess.run([python, *args], cwd=venv, capture_output=True, text=True,
                              check=True).stdout

    with open(os.path.join(out("-c", _PURELIB).strip(), "deps.pth"), "w") as fh:
        fh.write(sysconfig.get_paths()["purelib"] + "\n")
    out("-m", "pip", "install", "-q", "--no-deps", str(source))
    commit, version, where = out("-c", _SAYS).split()
    assert where.startswith(str(venv))  # the copy just installed, not this checkout
    return (None if commit == "None" else commit), version


def test_the_dataset_of_a_run_carries_it_too():
    ds = drumsweep.run(drumsweep.Params(n_x=32, n_theta=64), "pure", 1 / 64, progress=False)
    assert ds.attrs["Conventions"] == "CF-1.9"
    assert re.match(HISTORY, ds.attrs["history"]).group(2) == "run of scene pure, 0.015625 rev"
