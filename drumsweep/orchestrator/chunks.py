"""HDF5 chunks of a sweep file's per-run arrays, encoded where the run was computed.

While a sweep runs, every per-run array of the file is stored as one HDF5
chunk per run with the filters ``fletcher32``, ``shuffle``, ``deflate`` (in that
order, as netCDF-4 sets them up; ``store._define``). A worker encodes its runs'
arrays into exactly the bytes HDF5 would store (:func:`encode`), and the
parent writes those bytes into the file as they are (``h5py``'s direct chunk
write), so merging a run costs the parent a file write, not a compression.
netCDF-4 reads such a chunk like any other: it decompresses it and checks its
fletcher32 checksum. tests/test_store_chunks.py checks byte equality with what
the library writes itself.
"""

from __future__ import annotations

import zlib

import numpy as np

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


def encode(values: np.ndarray, level: int) -> bytes:
    """The stored bytes of one chunk holding ``values``: fletcher32, then shuffle, then
    deflate at ``level`` (the order of the filter pipeline netCDF-4 creates)."""
    a = np.ascontiguousarray(values)
    raw = a.reshape(-1).view(np.uint8)
    check = np.frombuffer(int(fletcher32(raw)).to_bytes(4, "little"), np.uint8)
    full = np.concatenate([raw, check])
    size = a.dtype.itemsize
    n = full.size // size  # shuffle moves whole elements; the checksum's tail stays as it is
    shuffled = full[:n * size].reshape(n, size).T.tobytes() + full[n * size:].tobytes()
    return zlib.compress(shuffled, level)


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
