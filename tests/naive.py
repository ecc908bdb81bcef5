"""Slow, obvious NumPy versions of the compiled kernels: the executable specification.

Each function does what its namesake in ``drumsweep.kernels`` does, written as
directly from the equations as possible (whole-array NumPy, no loops over
cells where a vector expression says the same). Tests compare the compiled
kernels with these to 1e-12; the benchmark times ``naive_integrate`` against
the compiled loop.
"""

from __future__ import annotations

import math

import numpy as np


def shape_factors(f, r):
    """P(f), M(f): <v> = w P / D and <v^2> = w^2 M / D^2 (Eqs. 15, 19)."""
    P = f * (1 - f / 2) + r * (1 - f) ** 2 / 2
    M = f**2 * (1 - 2 * f / 3) + f * r * (1 - f) ** 2 + r**2 * (1 - f) ** 3 / 3
    return P, M


def closure(delta, q, C, r, tiny, f_pure=None):
    """Fluxes (q, q_m, q_A), f and the largest wave speed of every cell."""
    live = delta > tiny
    d = np.where(live, delta, 1.0)
    if f_pure is None:
        f = np.where(live, np.clip(C / d, 0.0, 1.0), 0.0)
    else:
        f = np.full_like(delta, f_pure)
    P, M = shape_factors(f, r)
    Fq = np.where(live, q, 0.0)
    Fm = np.where(live, q**2 * M / (d * P**2), 0.0)
    FA = np.where(live, f**2 * q / (2 * P), 0.0)
    a = M / P**2
    lam = np.where(live, q / d * (a + np.sqrt(np.maximum(a * a - a, 0.0))), 0.0)
    return Fq, Fm, FA, f, lam


def interface_fraction(delta, C, f, dm):
    """Eq. 25."""
    out = np.where(C >= dm, np.where(C > 0, 1.0, 0.0), C / max(dm, 1e-300))
    return np.where(delta <= dm, f, out)


def naive_step(delta, q, C, dt, dx, src, feedC, wall_w, gG, cbd2, r, dm, tiny,
               species=True, f_pure=1.0, remap_wall=True, fluxes=None):
    """One upwind step; returns new (delta, q, C), deposited small volume per
    cell, volume defect, small defect and the largest wave speed.

    ``fluxes``: the ``closure`` of the old state if the caller has it already.
    """
    n = len(delta)
    half = n // 2
    if fluxes is None:
        fluxes = closure(delta, q, C, r, tiny, None if species else f_pure)
    Fq, Fm, FA, f, lam = fluxes
    fint = interface_fraction(delta, C, f, dm)
    inflow = lambda F: np.concatenate([[0.0], F[:-1]])  # noqa: E731  upwind: face i-1/2
    wall_q = Fq[-1] if remap_wall else 0.0
    wall_A = FA[-1] if (remap_wall and species) else 0.0
    dn = delta - dt / dx * (Fq - inflow(Fq)) + dt * (src + wall_q * wall_w)
    vdef = float(np.sum(np.where(dn < 0, -dn, 0.0)) * dx)
    dn = np.maximum(dn, 0.0)
    qs = q - dt / dx * (Fm - inflow(Fm)) + dt * gG * dn
    dep = np.zeros(n)
    sdef = 0.0
    if species:
        sC = np.where(np.arange(n) < half, feedC, src * fint)
        dep[half:] = -sC[half:] * dt * dx
        cn = C - dt / dx * (FA - inflow(FA)) + dt * (sC + wall_A * wall_w)
        sdef = float(np.sum(np.where(cn < 0, -cn, 0.0)) * dx)
        cn = np.maximum(cn, 0.0)
        sdef -= float(np.sum(np.where(cn > dn, cn - dn, 0.0)) * dx)
        cn = np.minimum(cn, dn)
        fn = np.where(dn > tiny, cn / np.where(dn > tiny, dn, 1.0), 0.0)
    else:
        cn = C.copy()
        fn = np.full(n, f_pure)
    Pn, _ = shape_factors(fn, r)
    live = dn > tiny
    dsafe = np.where(live, dn, 1.0)
    K = cbd2 / (dsafe**4 * Pn**2)
    qn = np.where(live & (qs > 0), 2 * qs / (1 + np.sqrt(1 + 4 * K * dt * np.maximum(qs, 0))), 0.0)
    return dn, qn, cn, dep, vdef, sdef, float(lam.max())


def naive_bed_feed(bed, s, m_cells, w_cell, w_ring, w, omega, dx, n_x):
    """Composition of each ring's oldest cell and the small-bead feed rate."""
    n_theta = bed.shape[1]
    f_exit = bed[np.arange(bed.shape[0]), (s - m_cells + 1) % n_theta]
    feedC = np.zeros(n_x)
    np.add.at(feedC, n_x - 1 - w_cell, omega * w * f_exit[w_ring] / dx)
    return f_exit, feedC


def naive_bed_update(bed, s, m_cells, exchanging, cell_area, w_cell, w_ring, w, w_sum_cell,
                     dep_small, f_exit):
    """Turn the bed by one cell; returns the change of its small-bead volume."""
    n_theta = bed.shape[1]
    dep_ring = np.zeros(bed.shape[0])
    np.add.at(dep_ring, w_ring, dep_small[w_cell] * (w / w_sum_cell[w_cell]))
    j = np.nonzero(exchanging)[0]
    f_new = np.clip(dep_ring[j] / cell_area[j], 0.0, 1.0)
    bed[j, (s - m_cells[j] + 1) % n_theta] = np.nan
    bed[j, (s + 1) % n_theta] = f_new
    return float(np.sum(cell_area[j] * (f_new - f_exit[j])))


def naive_integrate(st, n_intervals):
    """The driver's loop for ``n_intervals`` bed intervals on a ``drumsweep.run.State``.

    Same time-step policy as the compiled driver; returns the number of steps.
    Mutates the state's arrays like the compiled version.
    """
    p, g, sc = st.p, st.geom, st.scene
    dt_bed = g.dtheta / p.omega
    cbd2 = p.c_bagnold * p.d_small**2
    dm, tiny = p.delta_m * p.R, 1e-10 * p.R
    steps = 0
    feedC = np.zeros(p.n_x)
    f_exit = None
    dep_total = np.zeros(p.n_x)
    for _ in range(n_intervals):
        if sc.has_bed:
            f_exit, feedC = naive_bed_feed(st.bed, st.s, g.m_cells, g.w_cell, g.w_ring, g.w,
                                           p.omega, g.dx, p.n_x)
        fl = closure(st.delta, st.q, st.C, p.size_ratio, tiny, None if sc.species else sc.f_pure)
        lam = fl[4].max()
        if p.dt_policy == "fixed":
            n_left = int(math.ceil(g.dtheta / p.dt_fixed - 1e-9))
        else:
            n_left = max(1, int(math.ceil(dt_bed * lam / (p.cfl * g.dx) - 1e-9)))
        t_left = dt_bed
        dep_total[:] = 0.0
        while n_left > 0:
            dt = t_left / n_left
            if lam * dt / g.dx > 1.0:
                if p.dt_policy == "fixed":
                    raise RuntimeError("CFL violated")
                n_left = int(math.ceil(t_left * lam / (p.cfl * g.dx) - 1e-9))
                dt = t_left / n_left
            dn, qn, cn, dep, vdef, sdef, _ = naive_step(
                st.delta, st.q, st.C, dt, g.dx, st.src, feedC, st.wall_w, st.gG, cbd2,
                p.size_ratio, dm, tiny, sc.species, sc.f_pure, True, fl)
            st.delta[:], st.q[:], st.C[:] = dn, qn, cn
            dep_total += dep
            st.diag[0] += vdef
            st.diag[1] += sdef
            t_left -= dt
            n_left -= 1
            steps += 1
            fl = closure(st.delta, st.q, st.C, p.size_ratio, tiny,
                         None if sc.species else sc.f_pure)
            lam = fl[4].max()
        if sc.has_bed:
            naive_bed_update(st.bed, st.s, g.m_cells, g.exchanging, g.cell_area, g.w_cell,
                             g.w_ring, g.w, g.w_sum_cell, dep_total, f_exit)
        st.s += 1
    return steps
