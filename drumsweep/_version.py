"""drumsweep's version and the commit it was built from, in a module of its own so that any
module can import them without importing the whole package.

Both come from git when the package is built: setuptools-scm writes ``drumsweep/_build.py``
(pyproject.toml). The source tree used without being built has version ``0+unknown``.
"""

from __future__ import annotations

try:
    from ._build import dirty, node, version
except ImportError:  # not built: the source tree on sys.path
    version, node, dirty = "0+unknown", None, False


def commit_of(node: str | None, dirty: bool) -> str | None:
    """The commit of setuptools-scm's git node (``"g"`` and the full hash), with ``-dirty``
    when tracked files differed from it; None when the build saw no git checkout."""
    if not (isinstance(node, str) and node.startswith("g")):
        return None
    return node[1:] + ("-dirty" if dirty else "")


__version__ = version
#: the commit the package was built from (:func:`commit_of`)
build_commit = commit_of(node, dirty)
