"""The bed: a polar grid in the rotating frame, turned by a ring-buffer offset.

``bed[j, k]`` is the small-bead fraction of cell ``k`` of ring ``j``. After
``s`` bed updates the cell at travel position ``t`` (cells counted clockwise
from the deposit point, 0 <= t < m_j) is ``bed[j, (s - t) % n_theta]``, so a
rotation by one cell is the increment of ``s``: nothing moves and nothing is
interpolated (no numerical diffusion of the pattern). An update touches two
cells per ring, O(n_r) in all: the oldest cell (t = m_j - 1) has fed the layer
during the interval and leaves, and a new cell at t = 0 takes the time-averaged
composition deposited into that ring (Eq. 25 averaged over the interval).
"""

import math

from .config import jit
from .layer import DIAG_BED_SMALL, DIAG_BED_SMALL_C


@jit
def _kahan_add(diag, value):
    """Neumaier-compensated running sum in diag[DIAG_BED_SMALL(_C)]."""
    s = diag[DIAG_BED_SMALL]
    t = s + value
    if abs(s) >= abs(value):
        diag[DIAG_BED_SMALL_C] += (s - t) + value
    else:
        diag[DIAG_BED_SMALL_C] += (value - t) + s
    diag[DIAG_BED_SMALL] = t


@jit
def bed_feed(bed, s, m_cells, w_cell, w_ring, w, omega, dx, n_x, f_exit, feedC):
    """Small-bead feed rate into the upper half of the layer during interval ``s``.

    Each exchanging ring feeds with the composition of its oldest cell; layer
    cell ``n_x - 1 - i`` on the upper half mirrors deposit cell ``i``.
    """
    n_theta = bed.shape[1]
    for j in range(m_cells.shape[0]):
        f_exit[j] = bed[j, (s - m_cells[j] + 1) % n_theta]
    for i in range(n_x // 2):
        feedC[i] = 0.0
    for e in range(w.shape[0]):
        feedC[n_x - 1 - w_cell[e]] += omega * w[e] * f_exit[w_ring[e]] / dx


@jit
def bed_update(bed, s, m_cells, exchanging, cell_area, w_cell, w_ring, w, w_sum_cell,
               dep_small, f_exit, dep_ring, diag):
    """Turn the bed by one cell after interval ``s`` and store the deposits.

    ``dep_small`` (small-bead volume each deposit cell gave during the interval)
    is split over the rings in proportion to the exchange weights and reset.
    """
    n_theta = bed.shape[1]
    n_rings = m_cells.shape[0]
    for j in range(n_rings):
        dep_ring[j] = 0.0
    for e in range(w.shape[0]):
        i = w_cell[e]
        dep_ring[w_ring[e]] += dep_small[i] * (w[e] / w_sum_cell[i])
    for i in range(dep_small.shape[0]):
        dep_small[i] = 0.0
    k_new = (s + 1) % n_theta
    for j in range(n_rings):
        if not exchanging[j]:
            continue
        a = cell_area[j]
        f_new = dep_ring[j] / a
        if f_new > 1.0:
            f_new = 1.0
        elif f_new < 0.0:
            f_new = 0.0
        _kahan_add(diag, a * (f_new - f_exit[j]))
        bed[j, (s - m_cells[j] + 1) % n_theta] = math.nan
        bed[j, k_new] = f_new


@jit
def bed_small_volume(bed, s, m_cells, cell_area):
    """Small-bead volume of the bed after ``s`` updates (a full sum) [m^2]."""
    n_theta = bed.shape[1]
    total = 0.0
    for j in range(m_cells.shape[0]):
        acc = 0.0
        for t in range(m_cells[j]):
            acc += bed[j, (s - t) % n_theta]
        total += acc * cell_area[j]
    return total


@jit
def bed_image(bed, s, m_cells, p_dep, out_ring, img):
    """Lab-frame image ``img[k, p]`` of the bed after ``s`` updates (NaN = no bed).

    Row k shows internal ring ``out_ring[k]``; column p is the angular cell
    ``[p, p+1) * 2 pi / n_theta`` measured counter-clockwise from +x.
    """
    n_theta = bed.shape[1]
    for k in range(out_ring.shape[0]):
        j = out_ring[k]
        for p in range(n_theta):
            if j < 0:
                img[k, p] = math.nan
                continue
            t = (p_dep[j] - 1 - p) % n_theta
            if t < m_cells[j]:
                img[k, p] = bed[j, (s - t) % n_theta]
            else:
                img[k, p] = math.nan
