"""Drum geometry: free-surface chord, layer grid, polar bed rings and their coupling.

Frame: the origin is the drum axis and the x axis runs down the free surface
(the chord), so the upper end of the layer is ``x = -L`` and the lower end
``x = +L``. The chord lies at ``y = -H``; ``H > 0`` for fill < 1/2 (surface
below the axis), ``H < 0`` for fill > 1/2. The bed is the part of the disc below
the chord and turns clockwise in this frame, so at the chord its normal velocity
is ``-omega x`` (Eq. 16): it rises into the layer for x < 0 and takes material
back for x > 0. Angles ``theta`` are measured counter-clockwise from +x.

Exchange between layer and bed is defined from one ring geometry (docs/model_notes.md,
section 4): ring ``j`` spanning radii ``[r_lo, r_hi]`` (with ``r_lo >= |H|``)
crosses the chord at ``|x|`` in ``[a_lo, a_hi]``, ``a = sqrt(r^2 - H^2)``; the
weight ``w_ij`` is the part of ``integral |x| dx`` over layer cell ``i`` that
falls in that interval. The same weights feed the layer from the bed (x < 0),
take material from the layer (x > 0) and define the area of a bed cell, so both
sides of the exchange use identical numbers.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from .params import Params


@functools.cache  # a sweep checks every run's plan, and has a few fills
def surface_offset(fill: float) -> float:
    """Signed distance H/R of the free surface below the axis for a fill fraction.

    Solves ``fill = (acos h - h sqrt(1 - h^2)) / pi`` (area of the circular
    segment below the chord) by bisection; exact to round-off.
    """
    if not 0.0 < fill < 1.0:
        raise ValueError(f"fill={fill!r} is invalid: allowed 0 < fill < 1")
    lo, hi = -1.0, 1.0  # segment fraction decreases with h
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        frac = (math.acos(mid) - mid * math.sqrt(1.0 - mid * mid)) / math.pi
        if frac > fill:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-16:
            break
    return 0.5 * (lo + hi)


@dataclass(frozen=True)
class Geometry:
    """Grids and coupling arrays for one set of parameters (lengths in metres)."""

    R: float
    H: float
    L: float
    # layer
    n_x: int
    dx: float
    x_faces: np.ndarray
    x: np.ndarray
    # internal bed rings (core rings first, then exchanging rings)
    r_lo: np.ndarray
    r_hi: np.ndarray
    exchanging: np.ndarray  # bool per ring
    n_core: int
    m_cells: np.ndarray  # bed cells per ring (int64)
    p_dep: np.ndarray  # lab angular index of the deposit point per ring (int64)
    theta_dep0: np.ndarray  # angle where each ring's centre line crosses the chord, x > 0
    theta_feed0: np.ndarray  # ... and x < 0
    cell_area: np.ndarray  # area of one bed cell per ring [m^2]
    n_theta: int
    dtheta: float
    # coupling (COO, deposit side; the feed side is the mirror cell n_x-1-i)
    w_cell: np.ndarray  # layer cell index (x > 0) (int64)
    w_ring: np.ndarray  # ring index (int64)
    w: np.ndarray  # weight [m^2]
    w_sum_cell: np.ndarray  # sum of weights per layer cell (x > 0 half, 0 elsewhere)
    # output image grid
    r_out: np.ndarray  # centres of the uniform output rings [m]
    out_ring: np.ndarray  # internal ring shown at each output radius, -1 = outside bed

    @property
    def n_rings(self) -> int:
        return len(self.r_lo)

    @property
    def r_mid(self) -> np.ndarray:
        return 0.5 * (self.r_lo + self.r_hi)

    def bed_area(self) -> float:
        return float(np.sum(self.m_cells * self.cell_area))


def build_geometry(p: Params) -> Geometry:
    """Grids and coupling arrays for ``p`` (module docstring: frame, rings, weights).

    The layer has ``n_x`` uniform cells on ``(-L, L)`` with a face at x = 0; the
    bed has ``n_r`` exchanging rings of equal width between ``|H|`` and ``R``
    (plus core rings inside ``|H|`` when fill > 1/2) and ``n_theta`` angular
    cells; output images use ``n_r`` uniform rings over ``[0, R]``.
    """
    R = p.R
    H = surface_offset(p.fill) * R
    L = math.sqrt(R * R - H * H)
    n_x = p.n_x
    x_faces = np.linspace(-L, L, n_x + 1)
    x_faces[n_x // 2] = 0.0
    x = 0.5 * (x_faces[1:] + x_faces[:-1])
    dx = 2.0 * L / n_x
    n_theta = p.n_theta
    dtheta = 2.0 * math.pi / n_theta

    aH = abs(H)
    dr = (R - aH) / p.n_r
    ex_edges = aH + dr * np.arange(p.n_r + 1)
    ex_edges[-1] = R
    if H < 0.0 and aH > 1e-9 * R:
        n_core = max(1, int(math.ceil(aH / dr - 1e-9)))
        core_edges = np.linspace(0.0, aH, n_core + 1)
        edges = np.concatenate([core_edges[:-1], ex_edges])
    else:
        n_core = 0
        edges = ex_edges
    r_lo = edges[:-1].copy()
    r_hi = edges[1:].copy()
    n_rings = len(r_lo)
    exchanging = np.zeros(n_rings, dtype=bool)
    exchanging[n_core:] = True

    def chord_x(r: np.ndarray) -> np.ndarray:
        return np.sqrt(np.maximum(r * r - H * H, 0.0))

    a_lo = chord_x(r_lo)
    a_hi = chord_x(r_hi)
    a_hi[-1] = L  # same number as the last layer face

    # ring-layer weights on the deposit side (x > 0)
    cells, rings, ws = [], [], []
    half = n_x // 2
    for i in range(half, n_x):
        xl, xh = x_faces[i], x_faces[i + 1]
        js = np.nonzero((a_hi > xl) & (a_lo < xh) & exchanging)[0]
        for j in js:
            lo = max(xl, a_lo[j])
            hi = min(xh, a_hi[j])
            wij = 0.5 * (hi * hi - lo * lo)
            if wij > 0.0:
                cells.append(i)
                rings.append(j)
                ws.append(wij)
    w_cell = np.asarray(cells, dtype=np.int64)
    w_ring = np.asarray(rings, dtype=np.int64)
    w = np.asarray(ws, dtype=np.float64)
    w_sum_cell = np.zeros(n_x)
    np.add.at(w_sum_cell, w_cell, w)

    # bed cells: area from the same weights, so exchange and bed agree exactly
    ring_w = np.zeros(n_rings)
    np.add.at(ring_w, w_ring, w)
    cell_area = np.where(exchanging, ring_w, 0.5 * (r_hi**2 - r_lo**2)) * dtheta
    r_c = 0.5 * (r_lo + r_hi)
    m_cells = np.empty(n_rings, dtype=np.int64)
    p_dep = np.zeros(n_rings, dtype=np.int64)
    for j in range(n_rings):
        if not exchanging[j]:
            m_cells[j] = n_theta
            continue
        ratio = min(1.0, max(-1.0, H / r_c[j]))
        arc = 2.0 * math.acos(ratio)  # angle of ring j below the chord
        m_cells[j] = min(n_theta, max(1, int(round(arc / dtheta))))
        phi_dep = math.atan2(-H, math.sqrt(max(r_c[j] ** 2 - H * H, 0.0)))
        p_dep[j] = int(round(phi_dep / dtheta)) % n_theta

    a_mid = np.sqrt(np.maximum(r_c**2 - H * H, 0.0))
    theta_dep0 = np.arctan2(-H * np.ones_like(r_c), a_mid)
    theta_feed0 = np.arctan2(-H * np.ones_like(r_c), -a_mid)

    n_out = p.n_r
    r_out = (np.arange(n_out) + 0.5) * R / n_out
    out_ring = np.searchsorted(r_hi, r_out, side="right").astype(np.int64)
    out_ring[(r_out < r_lo[0]) | (out_ring >= n_rings)] = -1

    return Geometry(
        R=R, H=H, L=L, n_x=n_x, dx=dx, x_faces=x_faces, x=x,
        r_lo=r_lo, r_hi=r_hi, exchanging=exchanging, n_core=n_core,
        m_cells=m_cells, p_dep=p_dep, theta_dep0=theta_dep0, theta_feed0=theta_feed0,
        cell_area=cell_area,
        n_theta=n_theta, dtheta=dtheta,
        w_cell=w_cell, w_ring=w_ring, w=w, w_sum_cell=w_sum_cell,
        r_out=r_out, out_ring=out_ring,
    )
