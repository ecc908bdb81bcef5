"""Where a file came from: drumsweep's version and commit, the versions it ran with, a CF history line.

Run files (``drumsweep.output``) and sweep files (``drumsweep.orchestrator.storage``)
carry the global attributes of :func:`provenance_attrs` (docs/output.md).
"""

from __future__ import annotations

import datetime as _dt
import functools
import importlib.metadata
import json
import os
import platform
import subprocess

from ._version import __version__, build_commit

#: the CF version the files follow (CF-1.9 admits the int64 counts of sweep files)
CONVENTIONS = "CF-1.9"
#: the libraries whose versions a file records, as ``<name>_version`` attributes
RECORDED_PACKAGES = ("numba", "numpy", "xarray", "netCDF4", "dask", "distributed")

_PACKAGE_DIR = os.path.dirname(os.path.abspath(__file__))


@functools.lru_cache(maxsize=1)
def package_version() -> str:
    """drumsweep's version from the installed distribution's metadata.

    ``drumsweep._version.__version__`` when the package is imported from a
    checkout that is not installed.
    """
    try:
        return importlib.metadata.version("drumsweep")
    except importlib.metadata.PackageNotFoundError:
        return __version__


@functools.lru_cache(maxsize=1)
def git_commit() -> str | None:
    """The commit drumsweep was installed or imported from, if that is known cheaply.

    The ``vcs_info`` that pip records for ``pip install git+URL``; else, when
    the package is imported from a git checkout of drumsweep (an editable
    install, or the source tree on ``sys.path``), ``git describe --always
    --dirty`` of that checkout (the full hash, ``-dirty`` when tracked files
    differ from it); else the commit the installed package was built from
    (``drumsweep._version.build_commit``: ``pip install .`` of a checkout or of an sdist
    made from one).
    None when none is known (a build without git); asked once per process.
    """
    try:
        text = importlib.metadata.distribution("drumsweep").read_text("direct_url.json")
        commit = json.loads(text or "{}").get("vcs_info", {}).get("commit_id")
    except (importlib.metadata.PackageNotFoundError, ValueError, AttributeError):
        commit = None
    return str(commit) if commit else _checkout_commit() or build_commit


def _checkout_commit() -> str | None:
    """``git describe`` of the checkout drumsweep is imported from; None outside one, without
    git or on any failure."""
    top = os.path.dirname(_PACKAGE_DIR)
    # only drumsweep's own checkout: a site-packages inside another repository is not one
    if not (os.path.exists(os.path.join(top, ".git"))
            and os.path.isfile(os.path.join(top, "pyproject.toml"))):
        return None
    try:
        out = subprocess.run(["git", "-C", top, "describe", "--always", "--dirty", "--abbrev=40"],
                             capture_output=True, text=True, timeout=10, check=True)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None


@functools.lru_cache(maxsize=1)
def library_versions() -> dict[str, str]:
    """``{"python": ..., name: version}`` for Python and each of :data:`RECORDED_PACKAGES`
    that is installed."""
    versions = {"python": platform.python_version()}
    for name in RECORDED_PACKAGES:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            pass
    return versions


def provenance_attrs(action: str) -> dict[str, str]:
    """Global attributes that say which software wrote a file, and when.

    Parameters
    ----------
    action : what wrote the file, e.g. ``"run of scene core, 5 rev"``; it
        ends the CF ``history`` line.

    Returns
    -------
    dict with ``Conventions``, ``history`` (``"<UTC time> drumsweep <version>:
    <action>"``), ``created`` (the same UTC time, ISO 8601), ``drumsweep_version``
    (:func:`package_version`), ``drumsweep_commit`` (:func:`git_commit`, only
    when known) and ``<name>_version`` for Python and each library of
    :func:`library_versions`.
    """
    now = _dt.datetime.now(_dt.UTC).replace(microsecond=0)
    version = package_version()
    attrs = {
        "Conventions": CONVENTIONS,
        "history": f"{now:%Y-%m-%dT%H:%M:%SZ} drumsweep {version}: {action}",
        "created": now.isoformat(),
        "drumsweep_version": version,
    }
    commit = git_commit()
    if commit:
        attrs["drumsweep_commit"] = commit
    attrs.update({f"{name}_version": v for name, v in library_versions().items()})
    return attrs
