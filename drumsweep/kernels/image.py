"""Compiled helpers for bed images: the streak metrics' coarse-graining box mean
(drumsweep.analysis) and the packing of images into a sweep file's int16 steps
(drumsweep.orchestrator.store.pack_fraction).

Kept here, beside the other kernels, so numba's cache and its source-hash check
cover it. The sums are taken in the order of the NumPy formulation they
replace (a running sum along theta over the periodically extended ring, then a
running sum over rings), so the result is the same to the last bit.
"""

import numpy as np

from .config import jit


@jit
def box_mean(img, half_r, half_t):
    """NaN-aware box mean of ``img`` (float64, 2-D) over (2 half_r + 1) rings x
    (2 half_t + 1) cells: periodic in theta, truncated at the first and last ring,
    NaN where the centre cell is NaN."""
    n_r, n = img.shape
    h = min(half_t, (n - 1) // 2)
    s = np.empty((n_r, n))
    k = np.empty((n_r, n))
    for i in range(n_r):
        if half_t <= 0:  # no window in theta: the values themselves
            for j in range(n):
                x = img[i, j]
                fin = np.isfinite(x)
                s[i, j] = x if fin else 0.0
                k[i, j] = 1.0 if fin else 0.0
            continue
        # running sums over the extended ring: cells n-h..n-1, 0..n-1, 0..h-1
        cv = 0.0
        cc = 0.0
        m = n + 2 * h
        run_v = np.empty(m + 1)
        run_c = np.empty(m + 1)
        run_v[0] = 0.0
        run_c[0] = 0.0
        for e in range(m):
            j = (e - h) % n
            x = img[i, j]
            if np.isfinite(x):
                cv += x
                cc += 1.0
            else:
                cv += 0.0
            run_v[e + 1] = cv
            run_c[e + 1] = cc
        for j in range(n):
            s[i, j] = run_v[j + 2 * h + 1] - run_v[j]
            k[i, j] = run_c[j + 2 * h + 1] - run_c[j]
    out = np.empty((n_r, n))
    if half_r > 0:
        cs = np.zeros((n_r + 1, n))
        ck = np.zeros((n_r + 1, n))
        for i in range(n_r):
            for j in range(n):
                cs[i + 1, j] = cs[i, j] + s[i, j]
                ck[i + 1, j] = ck[i, j] + k[i, j]
        for i in range(n_r):
            hi = min(i + half_r + 1, n_r)
            lo = max(i - half_r, 0)
            for j in range(n):
                s[i, j] = cs[hi, j] - cs[lo, j]
                k[i, j] = ck[hi, j] - ck[lo, j]
    for i in range(n_r):
        for j in range(n):
            out[i, j] = s[i, j] / k[i, j] if np.isfinite(img[i, j]) else np.nan
    return out


@jit
def pack_steps(values, steps, fill, out):
    """``out[i] = round(clip(values[i], 0, 1) * steps)`` (half to even, in float64) for
    finite values, ``fill`` for NaN and +-inf; ``values`` float32 and ``out`` int16, 1-D."""
    for i in range(values.size):
        v = np.float64(values[i])
        if np.isfinite(v):
            out[i] = np.int16(np.rint(min(max(v, 0.0), 1.0) * steps))
        else:
            out[i] = fill
