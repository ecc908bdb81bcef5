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


def naive_step(delta, q, C, dt, dx, src_in, srcC_in, src_out, wall_w, gG, cbd2, r, dm, tiny,
               species=True, f_pure=1.0, remap_wall=True, fluxes=None):
    """One upwind step; returns new (delta, q, C), deposited small volume per
    cell, volume defect, small defect and the largest wave speed.

    ``fluxes``: the ``closure`` of the old state if the caller has it already.
    """
    n = len(delta)
    if fluxes is None:
        fluxes = closure(delta, q, C, r, tiny, None if species else f_pure)
    Fq, Fm, FA, f, lam = fluxes
    fint = interface_fraction(delta, C, f, dm)
    inflow = lambda F: np.concatenate([[0.0], F[:-1]])  # noqa: E731  upwind: face i-1/2
    wall_q = Fq[-1] if remap_wall else 0.0
    wall_A = FA[-1] if (remap_wall and species) else 0.0
    dn = delta - dt / dx * (Fq - inflow(Fq)) + dt * (src_in - src_out + wall_q * wall_w)
    vdef = float(np.sum(np.where(dn < 0, -dn, 0.0)) * dx)
    dn = np.maximum(dn, 0.0)
    qs = q - dt / dx * (Fm - inflow(Fm)) + dt * gG * dn
    dep = np.zeros(n)
    sdef = 0.0
    if species:
        dep = src_out * fint * dt * dx
        cn = C - dt / dx * (FA - inflow(FA)) + dt * (srcC_in - src_out * fint + wall_A * wall_w)
        # a small-bead deposit larger than the cell's small beads is completed with large ones
        back = np.where(cn < 0, np.minimum(-cn, src_out * fint * dt), 0.0)
        dep = dep - back * dx
        cn = cn + back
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


def naive_plan(bed, s, t_dep, t_feed, t_dep_n, t_feed_n, exchanging, w_cell, w_ring, w, dtheta,
               t_bed, dx, n_x):
    """Exchange rates of one bed interval from the ring counts (see kernels/bed.py)."""
    n_theta = bed.shape[1]
    k_feed = np.where(exchanging, t_feed + 1 - t_feed_n, 0)
    k_dep = np.where(exchanging, t_dep + 1 - t_dep_n, 0)
    out_feed = np.array([bed[j, (s - np.arange(t_feed_n[j] - 1, t_feed[j])) % n_theta].sum()
                         if k_feed[j] > 0 else 0.0 for j in range(len(t_dep))])
    out_dep = np.array([bed[j, (s - np.arange(t_dep[j], t_dep_n[j] - 1)) % n_theta].sum()
                        if k_dep[j] < 0 else 0.0 for j in range(len(t_dep))])
    we = w * dtheta / (t_bed * dx)
    i_feed = n_x - 1 - w_cell
    kf, kd = k_feed[w_ring], k_dep[w_ring]
    src_in, srcC_in, src_out = np.zeros(n_x), np.zeros(n_x), np.zeros(n_x)
    np.add.at(src_in, i_feed, np.where(kf > 0, kf, 0) * we)
    np.add.at(srcC_in, i_feed, np.where(kf > 0, out_feed[w_ring], 0) * we)
    np.add.at(src_out, i_feed, np.where(kf < 0, -kf, 0) * we)
    np.add.at(src_out, w_cell, np.where(kd > 0, kd, 0) * we)
    np.add.at(src_in, w_cell, np.where(kd < 0, -kd, 0) * we)
    np.add.at(srcC_in, w_cell, np.where(kd < 0, out_dep[w_ring], 0) * we)
    return src_in, srcC_in, src_out, k_feed, k_dep


def naive_apply(bed, s, t_dep, t_feed, t_dep_n, t_feed_n, exchanging, cell_area, w_cell, w_ring,
                w, dtheta, t_bed, dx, k_feed, k_dep, src_out, dep_small):
    """Turn the bed by one cell; returns the change of its small-bead volume."""
    n_theta, n_x = bed.shape[1], len(src_out)
    vol = src_out * t_bed * dx
    fbar = np.where(vol > 0, dep_small / np.where(vol > 0, vol, 1.0), 0.0)
    ring_w = cell_area / dtheta
    dep_dep, dep_feed = np.zeros(len(t_dep)), np.zeros(len(t_dep))
    np.add.at(dep_dep, w_ring, np.where(k_dep[w_ring] > 0, w * fbar[w_cell], 0.0))
    np.add.at(dep_feed, w_ring, np.where(k_feed[w_ring] < 0, w * fbar[n_x - 1 - w_cell], 0.0))
    change = 0.0
    for j in np.nonzero(exchanging)[0]:
        leaving = np.r_[np.arange(t_feed_n[j] - 1, t_feed[j]), np.arange(t_dep[j], t_dep_n[j] - 1)]
        change -= cell_area[j] * bed[j, (s - leaving) % n_theta].sum()
        bed[j, (s - leaving) % n_theta] = np.nan
        if k_dep[j] > 0:
            f_new = np.clip(dep_dep[j] / ring_w[j], 0, 1)
            bed[j, (s + 1 - np.arange(t_dep_n[j], t_dep[j] + 1)) % n_theta] = f_new
            change += cell_area[j] * f_new * k_dep[j]
        if k_feed[j] < 0:
            f_new = np.clip(dep_feed[j] / ring_w[j], 0, 1)
            bed[j, (s + 1 - np.arange(t_feed[j] + 1, t_feed_n[j])) % n_theta] = f_new
            change += cell_area[j] * f_new * (-k_feed[j])
    t_dep[:] = t_dep_n
    t_feed[:] = t_feed_n
    return change


def naive_integrate(st, n_intervals):
    """The driver's loop for ``n_intervals`` bed intervals on a ``drumsweep.state.State``
    (static interface).

    Same time-step policy as the compiled driver; returns the number of steps.
    Mutates the state's arrays like the compiled version.
    """
    p, g, sc = st.p, st.geom, st.scene
    dt_bed = g.dtheta / p.omega
    cbd2 = p.c_bagnold * p.d_small**2
    dm, tiny = p.delta_m * p.R, 1e-10 * p.R
    steps = 0
    src_in, srcC_in, src_out = st.src_in.copy(), st.srcC_in.copy(), st.src_out.copy()
    dep_total = np.zeros(p.n_x)
    for _ in range(n_intervals):
        if sc.has_bed:
            src_in, srcC_in, src_out, k_feed, k_dep = naive_plan(
                st.bed, st.s, st.t_dep, st.t_feed, st.t_dep, st.t_feed, g.exchanging, g.w_cell,
                g.w_ring, g.w, g.dtheta, dt_bed, g.dx, p.n_x)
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
                st.delta, st.q, st.C, dt, g.dx, src_in, srcC_in, src_out, st.wall_w, st.gG, cbd2,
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
            naive_apply(st.bed, st.s, st.t_dep, st.t_feed, st.t_dep.copy(), st.t_feed.copy(),
                        g.exchanging, g.cell_area, g.w_cell, g.w_ring, g.w, g.dtheta, dt_bed,
                        g.dx, k_feed, k_dep, src_out, dep_total)
        st.s += 1
    return steps


def naive_transfer(delta, C, t, ratio_num, ratio_den, species=True):
    """Thickness ``t[i]`` moved across face i+1/2 (into cell i when positive), small
    beads in the donor's ratio ``ratio_num / ratio_den``, limited so that no cell gives
    more small or large beads than it holds; a small-bead thickness left below the
    smallest normal float is set to 0; returns new (delta, C, t)."""
    n = len(t)
    donor = np.where(t > 0, np.minimum(np.arange(n) + 1, n - 1), np.arange(n))
    if species:
        num, den = ratio_num[donor], ratio_den[donor]
        h = np.where(den > 0, t * np.clip(num / np.where(den > 0, den, 1.0), 0.0, 1.0), 0.0)
    else:
        h = np.zeros(n)
    h[-1] = 0.0
    before = lambda a: np.concatenate([[0.0], a[:-1]])  # noqa: E731
    out = np.maximum(-t, 0.0) + np.maximum(before(t), 0.0)
    out_s = np.maximum(-h, 0.0) + np.maximum(before(h), 0.0)
    d = np.maximum(delta, 0.0)
    cs = np.clip(C, 0.0, d)
    with np.errstate(divide="ignore", invalid="ignore"):
        lim = np.minimum.reduce([np.ones(n), np.where(out > d, d / out, 1.0),
                                 np.where(out_s > cs, cs / out_s, 1.0),
                                 np.where(out - out_s > d - cs, (d - cs) / (out - out_s), 1.0)])
    t, h = t * lim[donor], h * lim[donor]
    dn = np.maximum(delta + t - before(t), 0.0)
    if species:
        cn = np.minimum(np.maximum(C + h - before(h), 0.0), dn)
        cn[cn < 2.0 ** -1022] = 0.0
    else:
        cn = C.copy()
    return dn, cn, t


def naive_pressure(delta, q, C, q_old, dref, Fq, FA, dt, dx, gcos, species=True):
    """The hydrostatic layer's implicit pressure step (kernels/pressure.py) with a dense
    solve; returns new (delta, q, C)."""
    n = len(delta)
    c = dt / dx
    t = np.zeros(n)
    t[:-1] = -c * (q[:-1] - q_old[:-1])
    delta, C, _ = naive_transfer(delta, C, t, FA, Fq, species)
    kap = np.zeros(n)
    kap[:-1] = dt * dt * gcos * 0.5 * (dref[:-1] + dref[1:]) / dx**2
    km = np.concatenate([[0.0], kap[:-1]])
    A = np.diag(1.0 + km + kap) - np.diag(kap[:-1], 1) - np.diag(kap[:-1], -1)
    eta = np.linalg.solve(A, delta - dref)
    G = np.zeros(n)
    G[:-1] = np.minimum(kap[:-1] * (eta[1:] - eta[:-1]), c * np.maximum(q[:-1], 0.0))
    delta, C, G = naive_transfer(delta, C, G, C, delta, species)
    qn = q.copy()
    qn[:-1] = q[:-1] - G[:-1] / c
    return delta, np.maximum(qn, 0.0), C
