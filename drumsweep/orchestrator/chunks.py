"""HDF5 chunks of a sweep file's per-run arrays, encoded where the run was computed.

While a sweep runs, every per-run array of the file is stored as one HDF5
chunk per run with the filters ``fletcher32``, ``shuffle``, ``deflate`` (in that
order, as netCDF-4 sets them up; ``store._define``). A worker encodes its runs'
arrays into the bytes HDF5 stores (:func:`encode`), and the
parent writes those bytes into the file as they are (``h5py``'s direct chunk
write), so merging a run costs the parent a file write, not a compression.
netCDF-4 reads such a chunk like any other: it decompresses it and checks its
fletcher32 checksum.

The deflate step is zlib-ng's (``zlib_ng``), a faster implementation of the same
format: for a chunk of 12 packed 100 x 800 beds it took 0.13 ms per run where
Python's zlib took 0.61 ms at the same level, for the same size (+1 %; measured on
the beds of the ``sweep_scale`` benchmark). Its streams differ from the ones
HDF5's own zlib writes, byte for byte, but inflate to the same bytes: the
checksummed, shuffled values HDF5 writes (tests/test_sweep_batches.py checks both
against a chunk the library wrote).
"""

from __future__ import annotations

import zlib

import numpy as np
from zlib_ng import zlib_ng

from ..kernels.config import jit


@jit
def fletcher32(data: np.ndarray) -> np.uint32:
    """HDF5's Fletcher-32 checksum of the bytes ``data`` (16-bit big-endian words, sums
    folded every 360 words, an odd last byte as the high byte of a word)."""
    n = data.size // 2
    s1 = np.uint32(0)
    s2 = np.uint32(0)
    k = 0
    mask = np.uint32(0xFFFF)
    sixteen = np.uint32(16)
    while n:
        t = 360 if n > 360 else n
        n -= t
        for _ in range(t):
            s1 += (np.uint32(data[k]) << np.uint32(8)) | np.uint32(data[k + 1])
            k += 2
            s2 += s1
        s1 = (s1 & mask) + (s1 >> sixteen)
        s2 = (s2 & mask) + (s2 >> sixteen)
    if data.size % 2:
        s1 += np.uint32(data[k]) << np.uint32(8)
        s2 += s1
        s1 = (s1 & mask) + (s1 >> sixteen)
        s2 = (s2 & mask) + (s2 >> sixteen)
    s1 = (s1 & mask) + (s1 >> sixteen)
    s2 = (s2 & mask) + (s2 >> sixteen)
    return (s2 << sixteen) | s1


@jit
def _checked_shuffle(raw: np.ndarray, check: np.ndarray, size: int) -> np.ndarray:
    """``raw`` then the 4 bytes ``check``, shuffled: byte b of element i (of ``size``
    bytes) goes to ``b * n + i``; a tail shorter than an element stays as it is."""
    m = raw.size
    total = m + 4
    n = total // size
    body = m // size  # elements wholly inside raw
    out = np.empty(total, np.uint8)
    for b in range(size):  # written in order, read with a stride
        base = b * n
        for i in range(body):
            out[base + i] = raw[i * size + b]
    for i in range(body, n):
        for b in range(size):
            k = i * size + b
            out[b * n + i] = raw[k] if k < m else check[k - m]
    for k in range(n * size, total):
        out[k] = raw[k] if k < m else check[k - m]
    return out


def encode(values: np.ndarray, level: int) -> bytes:
    """The stored bytes of one chunk holding ``values``: fletcher32, then shuffle, then
    deflate at ``level`` (the order of the filter pipeline netCDF-4 creates)."""
    a = np.ascontiguousarray(values)
    raw = a.reshape(-1).view(np.uint8)
    check = np.frombuffer(int(fletcher32(raw)).to_bytes(4, "little"), np.uint8)
    return zlib_ng.compress(_checked_shuffle(raw, check, a.dtype.itemsize), level)


def decode(blob: bytes, dtype: np.dtype, shape: tuple[int, ...]) -> np.ndarray:
    """The values of a chunk :func:`encode` made; ValueError if its checksum does not match."""
    dtype = np.dtype(dtype)
    full = np.frombuffer(zlib.decompress(blob), np.uint8)
    size = dtype.itemsize
    n = full.size // size
    body = full[:n * size].reshape(size, n).T.reshape(-1)
    full = np.concatenate([body, full[n * size:]])
    raw, check = full[:-4], int.from_bytes(full[-4:].tobytes(), "little")
    if int(fletcher32(raw)) != check:
        raise ValueError("chunk checksum mismatch")
    return raw.view(dtype).reshape(shape).copy()
