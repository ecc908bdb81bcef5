"""Compiled helpers for bed images: the streak metrics' coarse-graining box mean
(drumsweep.analysis).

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
    NaN where the centre cell is NaN.

    The window sums along theta of ring i go straight into row i + 1 of the running
    sums over rings (``cs``, ``ck``; row 0 is zero), and the means are taken from
    those in one last pass: the same additions as sums stored and summed again, so
    the same bits, with two passes over the image fewer.
    """
    n_r, n = img.shape
    h = min(half_t, (n - 1) // 2)
    over_r = half_r > 0
    cs = np.empty((n_r + 1, n))
    ck = np.empty((n_r + 1, n))
    for j in range(n):
        cs[0, j] = 0.0
        ck[0, j] = 0.0
    m = n + 2 * h
    run_v = np.empty(m + 1)
    run_c = np.empty(m + 1)
    for i in range(n_r):
        if half_t <= 0:  # no window in theta: the values themselves
            for j in range(n):
                x = img[i, j]
                fin = np.isfinite(x)
                sv = x if fin else 0.0
                sk = 1.0 if fin else 0.0
                cs[i + 1, j] = cs[i, j] + sv if over_r else sv
                ck[i + 1, j] = ck[i, j] + sk if over_r else sk
            continue
        # running sums over the extended ring: cells n-h..n-1, 0..n-1, 0..h-1
        cv = 0.0
        cc = 0.0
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
            sv = run_v[j + 2 * h + 1] - run_v[j]
            sk = run_c[j + 2 * h + 1] - run_c[j]
            cs[i + 1, j] = cs[i, j] + sv if over_r else sv
            ck[i + 1, j] = ck[i, j] + sk if over_r else sk
    out = np.empty((n_r, n))
    for i in range(n_r):
        hi = min(i + half_r + 1, n_r) if over_r else i + 1
        lo = max(i - half_r, 0)
        for j in range(n):
            if np.isfinite(img[i, j]):
                if over_r:
                    out[i, j] = (cs[hi, j] - cs[lo, j]) / (ck[hi, j] - ck[lo, j])
                else:
                    out[i, j] = cs[hi, j] / ck[hi, j]
            else:
                out[i, j] = np.nan
    return out


@jit
def _crosses(s1, l1, s2, l2, n):
    """Two periodic arcs (start, length) of n cells share a cell: one starts inside the other."""
    return (s2 - s1) % n < l1 or (s1 - s2) % n < l2


@jit
def _root(parent, i):
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


@jit
def streak_tips(img, r_rows, dr, dtheta, level, min_width, max_share, rc, min_length):
    """Outer radius [R] of every streak of the coarse-grained annulus ``img`` (rings at
    ``r_rows``), in the order the rings first meet each streak (drumsweep.analysis).

    Per ring, the periodic runs of cells at or above ``level`` are streak sections
    when narrow (at most ``max_share`` of the ring's bed cells, at least
    ``min_width`` wide) and core-like when wider. Sections of neighbouring rings
    that share a cell are one set (union-find); a set is a streak when its
    innermost section is in the first ring with bed or touches a core-like run of
    the ring inside it, and when it reaches ``rc + min_length``.
    """
    n_rows, n = img.shape
    cap = n_rows * (n // 2 + 1) + 1
    sec_s = np.empty(cap, np.int64)
    sec_l = np.empty(cap, np.int64)
    sec_ptr = np.zeros(n_rows + 1, np.int64)
    core_s = np.empty(cap, np.int64)
    core_l = np.empty(cap, np.int64)
    core_ptr = np.zeros(n_rows + 1, np.int64)
    first = n_rows
    ks = 0
    kc = 0
    for i in range(n_rows):
        n_bed = 0
        z = -1  # a cell outside every run, where the scan starts (no run wraps past it)
        for p in range(n):
            v = img[i, p]
            if np.isfinite(v):
                n_bed += 1
            if not (np.isfinite(v) and v >= level) and z < 0:
                z = p
        if n_bed > 0 and first == n_rows:
            first = i
        if z < 0:
            z = 0
        length = 0
        start = 0
        for q in range(n + 1):
            m = False
            p = (z + q) % n
            if q < n:
                v = img[i, p]
                m = np.isfinite(v) and v >= level
            if m:
                if length == 0:
                    start = p
                length += 1
            elif length > 0:
                if length > max_share * n_bed:
                    core_s[kc] = start
                    core_l[kc] = length
                    kc += 1
                elif length * dtheta * r_rows[i] >= min_width:
                    sec_s[ks] = start
                    sec_l[ks] = length
                    ks += 1
                length = 0
        sec_ptr[i + 1] = ks
        core_ptr[i + 1] = kc
    parent = np.arange(ks)
    for i in range(1, n_rows):
        for a in range(sec_ptr[i - 1], sec_ptr[i]):
            for b in range(sec_ptr[i], sec_ptr[i + 1]):
                if _crosses(sec_s[a], sec_l[a], sec_s[b], sec_l[b], n):
                    ra = _root(parent, a)
                    rb = _root(parent, b)
                    if ra != rb:
                        parent[rb] = ra
    inner = np.full(ks, -1, np.int64)
    outer = np.full(ks, -1, np.int64)
    attached = np.zeros(ks, np.bool_)
    order = np.empty(ks, np.int64)
    n_sets = 0
    for i in range(n_rows):
        for j in range(sec_ptr[i], sec_ptr[i + 1]):
            root = _root(parent, j)
            if inner[root] < 0:
                inner[root] = i
                order[n_sets] = root
                n_sets += 1
            outer[root] = i
            if inner[root] != i:
                continue
            ok = i == first
            if not ok:
                for c in range(core_ptr[i - 1], core_ptr[i]):
                    if _crosses(sec_s[j], sec_l[j], core_s[c], core_l[c], n):
                        ok = True
                        break
            attached[root] = attached[root] or ok
    tips = np.empty(n_sets, np.float64)
    k = 0
    for t in range(n_sets):
        root = order[t]
        r_tip = r_rows[outer[root]] + 0.5 * dr
        if attached[root] and r_tip >= rc + min_length - 1e-12:
            tips[k] = min(r_tip, 1.0)
            k += 1
    return tips[:k]
