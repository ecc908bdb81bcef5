"""Slow NumPy version of the MUSCL / SSP Runge-Kutta layer step (drumsweep/kernels/muscl.py).

Reconstruction of (C, B = delta - C, v = q/delta) (pure: delta, v) with the
minmod of the two upstream differences, face value clipped at 0, zero slope
in the first two cells; each of the s stages is the upwind step of tests/naive.py
of length dt / (s - 1) with the face fluxes; the result is (old state + (s - 1) x
last stage) / s, deposits and defects weighted (s - 1) / s (s = 2: Heun's mean of the
old state and the second stage, weights 1/2).
"""

from __future__ import annotations

import numpy as np
from naive import naive_step, shape_factors

def minmod(a, b):
    return np.where(a * b > 0, np.sign(a) * np.minimum(np.abs(a), np.abs(b)), 0.0)

def face_values(u):
    """Right-face value of every cell from the cell and its two upstream neighbours."""
    face = u.copy()
    slope = minmod(u[2:] - u[1:-1], u[1:-1] - u[:-2])
    face[2:] = np.maximum(u[2:] + 0.5 * slope, 0.0)
    return face

def muscl_fluxes(delta, q, C, r, tiny, f_pure=None):
    """Face fluxes (q, q_m, q_A) and the cell composition f (for Eq. 25)."""
    live = delta > tiny
    d = np.where(live, delta, 1.0)
    v = np.where(live, q / d, 0.0)
    if f_pure is None:
        small = np.where(live, np.clip(C, 0.0, delta), 0.0)
        large = np.where(live, delta - small, 0.0)
        cf, bf = face_values(small), face_values(large)
        df = cf + bf
        f_face = np.minimum(cf / np.where(df > tiny, df, 1.0), 1.0)
        f_cell = np.where(live, np.clip(C / d, 0.0, 1.0), 0.0)
    else:
        df = face_values(np.where(live, delta, 0.0))
        f_face = np.full_like(delta, f_pure)
        f_cell = f_face
    vf = face_values(v)
    P, M = shape_factors(f_face, r)
    qf = np.where(df > tiny, df * vf, 0.0)
    Fm = qf * vf * M / P**2
    FA = 0.5 * f_face**2 * qf / P if f_pure is None else np.zeros_like(qf)
    return qf, Fm, FA, f_cell

def naive_muscl_step(delta, q, C, dt, dx, src_in, srcC_in, src_out, wall_w, gG, cbd2, r, dm,
                     tiny, species=True, f_pure=1.0, remap_wall=True, stages=2):
    """One MUSCL step with ``stages`` SSP-RK stages; returns new (delta, q, C), deposit,
    volume and small defect."""
    state = (delta, q, C)
    dep = np.zeros_like(delta)
    vdef = sdef = 0.0
    h = dt / (stages - 1)
    for _ in range(stages):
        Fq, Fm, FA, f = muscl_fluxes(*state, r, tiny, None if species else f_pure)
        dn, qn, cn, dp, vd, sd, _ = naive_step(
            *state, h, dx, src_in, srcC_in, src_out, wall_w, gG, cbd2, r, dm, tiny, species,
            f_pure, remap_wall, fluxes=(Fq, Fm, FA, f, np.zeros(1)))
        state = (dn, qn, cn)
        dep, vdef, sdef = dep + dp, vdef + vd, sdef + sd
    w = (stages - 1) / stages
    dn, qn, cn = ((a + (stages - 1) * b) / stages for a, b in zip((delta, q, C), state))
    return dn, qn, cn, w * dep, w * vdef, w * sdef
