"""Checks of the files and values drumsweep reads, made before it uses them.

A FIFO or a device given as an input would block or never end (``/dev/zero``),
a huge file would fill the memory, and a parser that recurses overflows the
stack on deeply nested data: each is refused here with a ``ValueError`` of one
line that names the file and what is allowed; so is a value of an axis
(``--sel``, a spec's ``plot.sel``) that is none of the axis' values.
"""

from __future__ import annotations

import errno
import math
import os
import stat
from typing import Any

import numpy as np

#: what a file that is not a regular file is, by ``stat.S_IFMT``
_KINDS = {stat.S_IFDIR: "a folder", stat.S_IFIFO: "a FIFO (named pipe)",
          stat.S_IFCHR: "a character device", stat.S_IFBLK: "a block device",
          stat.S_IFSOCK: "a socket"}
#: the first bytes of a netCDF file: classic, 64-bit offset, CDF-5 and netCDF-4 (HDF5)
_NETCDF_MAGIC = (b"CDF\x01", b"CDF\x02", b"CDF\x05", b"\x89HDF\r\n\x1a\n")


def is_number(v: Any) -> bool:
    """A finite int or float, not a bool."""
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def is_count(v: Any) -> bool:
    """An int, not a bool."""
    return isinstance(v, int) and not isinstance(v, bool)


def nearest_value(name: str, values: list, target: object) -> object:
    """The value of the axis ``name`` that ``target`` selects among its ``values``: a text
    value itself, a number the nearest one within half the axis' smallest spacing.

    Raises
    ------
    ValueError
        Naming the axis, ``target`` and the values allowed.
    """
    if isinstance(values[0], str):
        if target not in values:
            raise ValueError(f"{name}={target!r} is invalid: allowed {', '.join(values)}")
        return target
    try:
        t = float(target)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"{name}={target!r} is invalid: allowed a number") from None
    v = np.array(sorted(values), dtype=float)
    k = int(np.argmin(np.abs(v - t)))
    half = 0.5 * float(np.min(np.diff(v))) if len(v) > 1 else np.inf
    if not abs(v[k] - t) <= half * (1 + 1e-9):
        raise ValueError(f"{name}={target!r} is invalid: allowed one of "
                         f"{', '.join(f'{x:.4g}' for x in v)}")
    return float(v[k])


def _require_regular(path: str, what: str, mode: int) -> None:
    if not stat.S_ISREG(mode):
        kind = _KINDS.get(stat.S_IFMT(mode), "not a regular file")
        raise ValueError(f"{path}: {what} is {kind}; allowed a regular file")


def regular_file(path: str | os.PathLike, what: str) -> os.stat_result:
    """The ``os.stat`` of ``path`` (a symbolic link followed) if it is a regular file.

    Raises
    ------
    ValueError
        When ``path`` does not exist, is a symbolic link that loops, cannot be
        looked at, or is a folder, FIFO, device or socket; ``what`` names the
        file in the message ("the input file", "the sweep specification"), which
        starts with ``path``.
    """
    path = os.fspath(path)
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise ValueError(f"{path}: {what} does not exist") from None
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise ValueError(f"{path}: {what} is a symbolic link that loops; allowed a "
                             "regular file") from None
        raise ValueError(f"{path}: {what} cannot be read: {exc.strerror}") from None
    _require_regular(path, what, st.st_mode)
    return st


def _check_size(path: str, what: str, size: int, limit: int) -> None:
    if size > limit:
        raise ValueError(f"{path}: {what} has {size} bytes; allowed at most {limit} "
                         f"({limit // 2**20} MiB)")


def read_text(path: str | os.PathLike, what: str, limit: int, kind: str) -> str:
    """The UTF-8 text of the regular file ``path`` of at most ``limit`` bytes; ``kind`` says
    what text is allowed in a message ("a TOML text file").

    The file is checked before it is opened (:func:`regular_file`, its size)
    and again on the open descriptor, so a file swapped for a FIFO in between
    is refused instead of blocking; at most ``limit`` bytes are read whatever
    the file grows to.

    Raises
    ------
    ValueError
        For a file that is not regular, larger than ``limit``, a netCDF file or
        not UTF-8 text, naming the file and what is allowed.
    """
    path = os.fspath(path)
    _check_size(path, what, regular_file(path, what).st_size, limit)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError as exc:
        raise ValueError(f"{path}: {what} cannot be read: {exc.strerror}") from None
    with os.fdopen(fd, "rb") as fh:
        st = os.fstat(fd)
        _require_regular(path, what, st.st_mode)
        data = fh.read(limit + 1)
    _check_size(path, what, max(len(data), st.st_size), limit)
    try:  # newlines translated as open() in text mode does
        return data.decode("utf-8").replace("\r\n", "\n").replace("\r", "\n")
    except UnicodeDecodeError as exc:
        if data.startswith(_NETCDF_MAGIC):
            raise ValueError(f"{path}: {what} is a netCDF file; allowed {kind}") from None
        raise ValueError(f"{path}: {what} is not UTF-8 text (byte 0x{data[exc.start]:02x} at "
                         f"offset {exc.start}); allowed {kind}") from None


def nesting(value: Any, limit: int) -> int:
    """The depth of the tables and lists nested in ``value`` (a scalar: 0), counted up to
    ``limit + 1`` without recursion, so that data nested past any stack is measured."""
    deepest = 0
    stack = [(value, 1)]
    while stack:
        item, depth = stack.pop()
        if isinstance(item, dict):
            children = item.values()
        elif isinstance(item, (list, tuple)):
            children = item
        else:
            continue
        deepest = max(deepest, depth)
        if depth <= limit:
            stack.extend((child, depth + 1) for child in children)
    return deepest
