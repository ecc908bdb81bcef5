"""The bed: a polar grid in the rotating frame, turned by a ring-buffer offset.

``bed[j, k]`` is the small-bead fraction of cell ``k`` of ring ``j``. After
``s`` bed updates the cell at travel position ``t`` (cells counted clockwise
from the ring's reference deposit point) is ``bed[j, (s - t) % n_theta]``, so
a rotation by one cell is the increment of ``s``: nothing moves and nothing is
interpolated (no numerical diffusion of the pattern). Ring ``j`` holds beads
at travel positions ``t_dep[j] <= t < t_feed[j]``; with a static interface
these never change (0 and the ring's arc in cells).

One bed interval (the time the drum takes to turn one cell) is planned at its
start and applied at its end:

- ``plan_exchange``: the interface positions at the end of the interval
  (``t_dep_n``, ``t_feed_n``) say how many cells each ring exchanges at each
  end: ``k_feed = t_feed + 1 - t_feed_n`` cells leave at the feed end (1 with
  a static interface; 0 or negative when the surface there rises and the bed
  grows, in which case the layer fills the new cells) and
  ``k_dep = t_dep + 1 - t_dep_n`` cells are deposited at the other end
  (negative: the newest cells are eroded into the layer). Those volumes are
  spread over the layer cells in proportion to the ring-layer weights and
  turned into source rates for the interval, so the layer delivers and
  receives exactly what the bed gains and loses.
- ``apply_exchange``: the bed turns by one cell; cells that left become NaN,
  new cells take the time-averaged interface composition (Eq. 25) of what
  the layer cells gave them during the interval.

Every update touches only the cells at the ends of each ring: O(n_r).
"""

import math

from .config import jit
from .layout import (
    COEF_DTHETA,
    COEF_DX,
    COEF_EXACT_ENDS,
    COEF_OMEGA,
    CPL_CELL,
    CPL_RING,
    DIAG_BED_CELLS,
    DIAG_BED_CELLS_C,
    DIAG_BED_SMALL,
    DIAG_BED_SMALL_C,
    RF_A,
    RF_A_N,
    RF_B,
    RF_B_N,
    RF_CELL_AREA,
    RF_DEP_DEP,
    RF_DEP_FEED,
    RF_F_OUT_DEP,
    RF_F_OUT_FEED,
    RF_K_DEP,
    RF_K_FEED,
    RI_EXCHANGING,
    RI_K_DEP,
    RI_K_FEED,
    RI_P_DEP,
    RI_T_DEP,
    RI_T_DEP_N,
    RI_T_FEED,
    RI_T_FEED_N,
    W_DEP_SMALL,
    W_SRC_IN,
    W_SRC_OUT,
    W_SRCC_IN,
)


@jit
def _neumaier(s, c, value):
    """A Neumaier-compensated running sum ``s`` with compensation ``c``, after adding
    ``value``: the new ``(s, c)``. (Scalars in and out: the diagnostics' slot passed as
    an index would be a literal constant, and compile the kernel once per slot.)"""
    t = s + value
    if abs(s) >= abs(value):
        return t, c + ((s - t) + value)
    return t, c + ((value - t) + s)


@jit
def _end_small(bed, s, j, t0, t1):
    """Sum of the fractions of ring j's cells at travel positions t0 <= t < t1."""
    n_theta = bed.shape[1]
    acc = 0.0
    for t in range(t0, t1):
        acc += bed[j, (s - t) % n_theta]
    return acc


@jit
def _overlap(t, lo, hi):
    """Length of cell ``[t, t + 1)`` inside ``[lo, hi)`` (travel positions, in cells)."""
    return max(0.0, min(t + 1.0, hi) - max(float(t), lo))


@jit
def _range_small(bed, s, j, lo, hi):
    """Small-bead content of ring j over travel positions ``[lo, hi)`` [cells], end cells
    counted by the length of them inside."""
    n_theta = bed.shape[1]
    acc = 0.0
    for t in range(math.floor(lo), math.ceil(hi)):
        w = _overlap(t, lo, hi)
        if w > 0.0:
            acc += w * bed[j, (s - t) % n_theta]
    return acc


@jit
def _take(bed, s, j, lo, hi, keep_lo, keep_hi):
    """Small-bead content of ``[lo, hi)`` of ring j, which leaves it; a cell with nothing
    left inside ``[keep_lo, keep_hi)`` (the ring's new extent) becomes NaN."""
    n_theta = bed.shape[1]
    acc = 0.0
    for t in range(math.floor(lo), math.ceil(hi)):
        w = _overlap(t, lo, hi)
        if w > 0.0:
            k = (s - t) % n_theta
            acc += w * bed[j, k]
            if _overlap(t, keep_lo, keep_hi) <= 0.0:
                bed[j, k] = math.nan
    return acc


@jit
def _put(bed, s, j, lo, hi, held_lo, held_hi, f):
    """Fill ``[lo, hi)`` of ring j with beads of small-bead fraction ``f``: a cell that
    already holds the part ``[held_lo, held_hi)`` takes the volume-weighted mean. Returns
    the small-bead content added [cells]."""
    n_theta = bed.shape[1]
    acc = 0.0
    for t in range(math.floor(lo), math.ceil(hi)):
        w = _overlap(t, lo, hi)
        if w > 0.0:
            k = (s - t) % n_theta
            old = _overlap(t, held_lo, held_hi)
            bed[j, k] = (old * bed[j, k] + w * f) / (old + w) if old > 0.0 else f
            acc += w * f
    return acc


@jit
def hold_ends(RI, RF):
    """Plan an interval in which no bed end moves (static interface, relaxation)."""
    for j in range(RI.shape[1]):
        RI[RI_T_DEP_N, j] = RI[RI_T_DEP, j]
        RI[RI_T_FEED_N, j] = RI[RI_T_FEED, j]
        RF[RF_A_N, j] = RF[RF_A, j]
        RF[RF_B_N, j] = RF[RF_B, j]


@jit
def plan_exchange(bed, s, RI, RF, CPL, cw, W, coef):
    """Source rates of the layer for bed interval ``s`` (see the module docstring).

    Reads the interface positions ``RI[RI_T_DEP]``, ``RI[RI_T_FEED]`` and those
    planned for the interval's end, ``RI[RI_T_DEP_N]``, ``RI[RI_T_FEED_N]``;
    writes the cell counts ``RI[RI_K_FEED]``, ``RI[RI_K_DEP]`` (and as reals
    ``RF[RF_K_FEED]``, ``RF[RF_K_DEP]``), the summed
    fractions of the cells each ring hands to the layer at its feed end
    (``RF[RF_F_OUT_FEED]``, leaving) and deposit end (``RF[RF_F_OUT_DEP]``,
    eroded), and the rates ``W[W_SRC_IN]``, ``W[W_SRCC_IN]``, ``W[W_SRC_OUT]``.
    With ``bed_boundary="exact"`` the ends are the real positions ``RF[RF_A]``,
    ``RF[RF_B]`` (planned: ``RF[RF_A_N]``, ``RF[RF_B_N]``), so the counts are
    volumes in cells and the end cells count by the part of them exchanged.
    """
    exchanging, t_dep, t_feed = RI[RI_EXCHANGING], RI[RI_T_DEP], RI[RI_T_FEED]
    t_dep_n, t_feed_n, k_feed, k_dep = RI[RI_T_DEP_N], RI[RI_T_FEED_N], RI[RI_K_FEED], RI[RI_K_DEP]
    f_out_feed, f_out_dep = RF[RF_F_OUT_FEED], RF[RF_F_OUT_DEP]
    w_cell, w_ring = CPL[CPL_CELL], CPL[CPL_RING]
    src_in, srcC_in, src_out = W[W_SRC_IN], W[W_SRCC_IN], W[W_SRC_OUT]
    dtheta, dx = coef[COEF_DTHETA], coef[COEF_DX]
    t_bed = dtheta / coef[COEF_OMEGA]
    n_x = src_in.shape[0]
    for i in range(n_x):
        src_in[i] = 0.0
        srcC_in[i] = 0.0
        src_out[i] = 0.0
    kf_r, kd_r = RF[RF_K_FEED], RF[RF_K_DEP]
    a, b, a_n, b_n = RF[RF_A], RF[RF_B], RF[RF_A_N], RF[RF_B_N]
    exact = coef[COEF_EXACT_ENDS] != 0.0
    for j in range(t_dep.shape[0]):
        if exact:
            kf_r[j] = b[j] + 1.0 - b_n[j] if exchanging[j] != 0 else 0.0
            kd_r[j] = a[j] + 1.0 - a_n[j] if exchanging[j] != 0 else 0.0
            f_out_feed[j] = _range_small(bed, s, j, b_n[j] - 1.0, b[j]) if kf_r[j] > 0 else 0.0
            f_out_dep[j] = _range_small(bed, s, j, a[j], a_n[j] - 1.0) if kd_r[j] < 0 else 0.0
            continue
        k_feed[j] = t_feed[j] + 1 - t_feed_n[j] if exchanging[j] != 0 else 0
        k_dep[j] = t_dep[j] + 1 - t_dep_n[j] if exchanging[j] != 0 else 0
        f_out_feed[j] = _end_small(bed, s, j, t_feed_n[j] - 1, t_feed[j]) if k_feed[j] > 0 else 0.0
        f_out_dep[j] = _end_small(bed, s, j, t_dep[j], t_dep_n[j] - 1) if k_dep[j] < 0 else 0.0
        kf_r[j] = k_feed[j]
        kd_r[j] = k_dep[j]
    scale = dtheta / (t_bed * dx)  # cell volume per unit weight -> rate of thickness
    for e in range(cw.shape[0]):
        j = w_ring[e]
        i_dep = w_cell[e]
        i_feed = n_x - 1 - i_dep
        we = cw[e] * scale
        kf = kf_r[j]
        kd = kd_r[j]
        if kf > 0:
            src_in[i_feed] += kf * we
            srcC_in[i_feed] += f_out_feed[j] * we
        elif kf < 0:
            src_out[i_feed] -= kf * we
        if kd > 0:
            src_out[i_dep] += kd * we
        elif kd < 0:
            src_in[i_dep] -= kd * we
            srcC_in[i_dep] += f_out_dep[j] * we


@jit
def apply_exchange(bed, s, RI, RF, CPL, cw, W, coef, diag):
    """Turn the bed by one cell after interval ``s`` and store the deposits.

    ``W[W_DEP_SMALL][i]`` (small-bead volume layer cell i gave the bed during
    the interval) over ``W[W_SRC_OUT][i] * t_bed * dx`` (the volume it gave) is
    that cell's time-averaged interface composition; each ring's new cells take
    the weighted mean over the cells that fed them. ``W[W_DEP_SMALL]`` is reset,
    the planned positions become the ring's positions, and the change of the
    bed's small-bead volume (and of its cell count) is added to ``diag``.
    """
    exchanging, t_dep, t_feed = RI[RI_EXCHANGING], RI[RI_T_DEP], RI[RI_T_FEED]
    t_dep_n, t_feed_n, k_feed, k_dep = RI[RI_T_DEP_N], RI[RI_T_FEED_N], RF[RF_K_FEED], RF[RF_K_DEP]
    cell_area, dep_dep, dep_feed = RF[RF_CELL_AREA], RF[RF_DEP_DEP], RF[RF_DEP_FEED]
    exact = coef[COEF_EXACT_ENDS] != 0.0
    w_cell, w_ring = CPL[CPL_CELL], CPL[CPL_RING]
    src_out, dep_small = W[W_SRC_OUT], W[W_DEP_SMALL]
    dtheta, dx = coef[COEF_DTHETA], coef[COEF_DX]
    t_bed = dtheta / coef[COEF_OMEGA]
    n_theta = bed.shape[1]
    n_x = src_out.shape[0]
    n_rings = t_dep.shape[0]
    sm, sm_c, ce, ce_c = DIAG_BED_SMALL, DIAG_BED_SMALL_C, DIAG_BED_CELLS, DIAG_BED_CELLS_C
    for j in range(n_rings):
        dep_dep[j] = 0.0
        dep_feed[j] = 0.0
    for e in range(cw.shape[0]):
        j = w_ring[e]
        i_dep = w_cell[e]
        i_feed = n_x - 1 - i_dep
        if k_dep[j] > 0:
            vol = src_out[i_dep] * t_bed * dx
            if vol > 0.0:
                dep_dep[j] += cw[e] * dep_small[i_dep] / vol
        if k_feed[j] < 0:
            vol = src_out[i_feed] * t_bed * dx
            if vol > 0.0:
                dep_feed[j] += cw[e] * dep_small[i_feed] / vol
    for i in range(n_x):
        dep_small[i] = 0.0
    s1 = s + 1
    for j in range(n_rings):
        if exchanging[j] == 0:
            continue
        area = cell_area[j]
        ring_w = area / dtheta
        if exact:
            f_dep = min(max(dep_dep[j] / ring_w, 0.0), 1.0)
            f_feed = min(max(dep_feed[j] / ring_w, 0.0), 1.0)
            small, cells = _apply_ring_exact(bed, s, j, RI, RF, f_dep, f_feed)
            diag[sm], diag[sm_c] = _neumaier(diag[sm], diag[sm_c], area * small)
            diag[ce], diag[ce_c] = _neumaier(diag[ce], diag[ce_c], area * cells)
            continue
        n_removed = 0
        removed = 0.0
        # cells that left: pre-shift travel positions, slot (s - t)
        for t in range(t_feed_n[j] - 1, t_feed[j]):
            k = (s - t) % n_theta
            removed += bed[j, k]
            bed[j, k] = math.nan
            n_removed += 1
        for t in range(t_dep[j], t_dep_n[j] - 1):
            k = (s - t) % n_theta
            removed += bed[j, k]
            bed[j, k] = math.nan
            n_removed += 1
        added = 0.0
        n_added = 0
        if k_dep[j] > 0:
            f_new = min(max(dep_dep[j] / ring_w, 0.0), 1.0)
            for t in range(t_dep_n[j], t_dep[j] + 1):  # post-shift positions
                bed[j, (s1 - t) % n_theta] = f_new
                added += f_new
                n_added += 1
        if k_feed[j] < 0:
            f_new = min(max(dep_feed[j] / ring_w, 0.0), 1.0)
            for t in range(t_feed[j] + 1, t_feed_n[j]):
                bed[j, (s1 - t) % n_theta] = f_new
                added += f_new
                n_added += 1
        diag[sm], diag[sm_c] = _neumaier(diag[sm], diag[sm_c], area * (added - removed))
        if n_added != n_removed:
            diag[ce], diag[ce_c] = _neumaier(diag[ce], diag[ce_c], area * (n_added - n_removed))
        t_dep[j] = t_dep_n[j]
        t_feed[j] = t_feed_n[j]


@jit
def _apply_ring_exact(bed, s, j, RI, RF, f_dep, f_feed):
    """Move ring j's real bed ends to the planned ones (``bed_boundary="exact"``).

    In the stored frame (before the turn) the ring holds ``[a, b)`` and is to hold
    ``[a_n - 1, b_n - 1)``; what leaves at either end goes to the layer, what is added
    at the deposit end takes ``f_dep`` and at the feed end ``f_feed``, mixed by volume
    into a partly filled end cell. The whole cells shown in images (``RI[RI_T_DEP]``,
    ``RI[RI_T_FEED]``) are those whose centre lies inside. Returns the changes of the
    ring's small-bead content and of its volume [cells].
    """
    a, b = RF[RF_A, j], RF[RF_B, j]
    a2, b2 = RF[RF_A_N, j] - 1.0, RF[RF_B_N, j] - 1.0
    lo, hi = max(a, a2), min(b, b2)  # what stays
    small = 0.0
    if b2 < b:
        small -= _take(bed, s, j, b2, b, a2, b2)
    if a2 > a:
        small -= _take(bed, s, j, a, a2, a2, b2)
    if b2 > b:
        small += _put(bed, s, j, b, b2, lo, hi, f_feed)
        hi = b2  # held now, should the deposit end reach the same cell
    if a2 < a:
        small += _put(bed, s, j, a2, a, lo, hi, f_dep)
    RF[RF_A, j] = a2 + 1.0
    RF[RF_B, j] = b2 + 1.0
    RI[RI_T_DEP, j] = math.ceil(a2 + 0.5)
    RI[RI_T_FEED, j] = math.ceil(b2 + 0.5)
    return small, (b2 - a2) - (b - a)


@jit
def bed_small_partial(bed, s, RF):
    """Small-bead volume of the bed after ``s`` updates with real ends ``RF[RF_A]``,
    ``RF[RF_B]`` (``bed_boundary="exact"``; a full sum) [m^2]."""
    total = 0.0
    for j in range(RF.shape[1]):
        total += _range_small(bed, s, j, RF[RF_A, j], RF[RF_B, j]) * RF[RF_CELL_AREA, j]
    return total


@jit
def bed_small_volume(bed, s, RI, RF):
    """Small-bead volume of the bed after ``s`` updates (a full sum) [m^2].

    Each ring is summed in order of travel position ``t`` from ``t_dep`` up, i.e.
    over the stored columns ``(s - t) mod n_theta`` downwards, wrapped by hand (an
    integer modulo per cell cost more than the sum).
    """
    t_dep, t_feed, cell_area = RI[RI_T_DEP], RI[RI_T_FEED], RF[RF_CELL_AREA]
    n_theta = bed.shape[1]
    total = 0.0
    for j in range(t_dep.shape[0]):
        acc = 0.0
        col = (s - t_dep[j]) % n_theta
        for _ in range(t_dep[j], t_feed[j]):
            acc += bed[j, col]
            col = col - 1 if col > 0 else n_theta - 1
        total += acc * cell_area[j]
    return total


@jit
def bed_image(bed, s, RI, out_ring, img):
    """Lab-frame image ``img[k, p]`` of the bed after ``s`` updates (NaN = no bed).

    Row k shows internal ring ``out_ring[k]``; column p is the angular cell
    ``[p, p+1) * 2 pi / n_theta`` measured counter-clockwise from +x. Column p
    holds travel position ``(p_dep - 1 - p) mod n_theta``, stored in column
    ``(s - t) mod n_theta``; both are stepped along p and wrapped by hand.
    """
    t_dep, t_feed, p_dep = RI[RI_T_DEP], RI[RI_T_FEED], RI[RI_P_DEP]
    n_theta = bed.shape[1]
    for k in range(out_ring.shape[0]):
        j = out_ring[k]
        if j < 0:
            for p in range(n_theta):
                img[k, p] = math.nan
            continue
        lo, hi = t_dep[j], t_feed[j]
        t0 = (p_dep[j] - 1) % n_theta  # travel position of column p in [0, n_theta)
        col = (s - t0) % n_theta
        for p in range(n_theta):
            # travel positions run from t_dep (may be < 0) to t_feed (may pass n_theta)
            t = t0 + n_theta if t0 < lo else t0
            if t >= hi:
                t -= n_theta
            img[k, p] = bed[j, col] if lo <= t < hi else math.nan
            t0 = t0 - 1 if t0 > 0 else n_theta - 1
            col = col + 1 if col < n_theta - 1 else 0