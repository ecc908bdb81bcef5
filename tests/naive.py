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

from drumsweep.kernels import layout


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


def exchange_sources(k_feed, k_dep, out_feed, out_dep, w_cell, w_ring, w, dtheta, t_bed, dx,
                     n_x):
    """Layer source rates of one bed interval from each ring's exchanged volumes [cells]
    (``k_feed`` leaving at the feed end, < 0: added; ``k_dep`` deposited, < 0: eroded)
    and the small-bead content of what leaves (``out_feed``) or is eroded (``out_dep``)."""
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
    return src_in, srcC_in, src_out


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
    return (*exchange_sources(k_feed, k_dep, out_feed, out_dep, w_cell, w_ring, w, dtheta, t_bed,
                              dx, n_x), k_feed, k_dep)


def overlap(t, lo, hi):
    """Length of each cell ``[t, t + 1)`` inside ``[lo, hi)``."""
    return np.clip(np.minimum(t + 1.0, hi) - np.maximum(t, lo), 0.0, None)


def content(row, s, lo, hi):
    """Small-bead content [cells] of a ring's travel positions ``[lo, hi)``."""
    t = np.arange(math.floor(lo), math.ceil(hi))
    return float((overlap(t, lo, hi) * row[(s - t) % len(row)]).sum())


def naive_plan_exact(bed, s, a, b, a_n, b_n, exchanging, w_cell, w_ring, w, dtheta, t_bed, dx,
                     n_x):
    """``naive_plan`` for real bed ends ``[a, b)`` moving to ``[a_n, b_n)`` (bed_boundary
    "exact"): the exchanged volumes are the ends' moves, end cells counted in part."""
    k_feed = np.where(exchanging, b + 1 - b_n, 0.0)
    k_dep = np.where(exchanging, a + 1 - a_n, 0.0)
    out_feed = np.array([content(bed[j], s, b_n[j] - 1, b[j]) if k_feed[j] > 0 else 0.0
                         for j in range(len(a))])
    out_dep = np.array([content(bed[j], s, a[j], a_n[j] - 1) if k_dep[j] < 0 else 0.0
                        for j in range(len(a))])
    return (*exchange_sources(k_feed, k_dep, out_feed, out_dep, w_cell, w_ring, w, dtheta, t_bed,
                              dx, n_x), k_feed, k_dep)


def deposit_fractions(cell_area, w_cell, w_ring, w, dtheta, t_bed, dx, k_feed, k_dep, src_out,
                      dep_small):
    """Fraction of the beads each ring receives at its deposit end and (where it grows) at
    its feed end: the ring-weighted mean of the time-averaged interface compositions of the
    layer cells that deposited them."""
    n_x = len(src_out)
    vol = src_out * t_bed * dx
    fbar = np.where(vol > 0, dep_small / np.where(vol > 0, vol, 1.0), 0.0)
    ring_w = cell_area / dtheta
    dep_dep, dep_feed = np.zeros(len(cell_area)), np.zeros(len(cell_area))
    np.add.at(dep_dep, w_ring, np.where(k_dep[w_ring] > 0, w * fbar[w_cell], 0.0))
    np.add.at(dep_feed, w_ring, np.where(k_feed[w_ring] < 0, w * fbar[n_x - 1 - w_cell], 0.0))
    return np.clip(dep_dep / ring_w, 0, 1), np.clip(dep_feed / ring_w, 0, 1)


def naive_apply(bed, s, t_dep, t_feed, t_dep_n, t_feed_n, exchanging, cell_area, w_cell, w_ring,
                w, dtheta, t_bed, dx, k_feed, k_dep, src_out, dep_small):
    """Turn the bed by one cell; returns the change of its small-bead volume."""
    n_theta = bed.shape[1]
    f_dep, f_feed = deposit_fractions(cell_area, w_cell, w_ring, w, dtheta, t_bed, dx, k_feed,
                                      k_dep, src_out, dep_small)
    change = 0.0
    for j in np.nonzero(exchanging)[0]:
        leaving = np.r_[np.arange(t_feed_n[j] - 1, t_feed[j]), np.arange(t_dep[j], t_dep_n[j] - 1)]
        change -= cell_area[j] * bed[j, (s - leaving) % n_theta].sum()
        bed[j, (s - leaving) % n_theta] = np.nan
        if k_dep[j] > 0:
            bed[j, (s + 1 - np.arange(t_dep_n[j], t_dep[j] + 1)) % n_theta] = f_dep[j]
            change += cell_area[j] * f_dep[j] * k_dep[j]
        if k_feed[j] < 0:
            bed[j, (s + 1 - np.arange(t_feed[j] + 1, t_feed_n[j])) % n_theta] = f_feed[j]
            change += cell_area[j] * f_feed[j] * (-k_feed[j])
    t_dep[:] = t_dep_n
    t_feed[:] = t_feed_n
    return change


def naive_apply_exact(bed, s, ends, ends_n, shown, exchanging, cell_area, w_cell, w_ring, w,
                      dtheta, t_bed, dx, k_feed, k_dep, src_out, dep_small):
    """``naive_apply`` for real bed ends: in the stored frame ring j holds ``[a, b)`` and
    will hold ``[a_n - 1, b_n - 1)``; each cell's new content is what stays of it plus
    what is added at either end, its fraction their volume-weighted mean (NaN: empty).
    ``ends`` = (a, b) becomes ``ends_n``; ``shown`` = (t_dep, t_feed) becomes the whole
    cells whose centres lie inside. Returns the change of the small-bead volume."""
    n_theta = bed.shape[1]
    f_dep, f_feed = deposit_fractions(cell_area, w_cell, w_ring, w, dtheta, t_bed, dx, k_feed,
                                      k_dep, src_out, dep_small)
    (a, b), (a_n, b_n) = ends, ends_n
    change = 0.0
    for j in np.nonzero(exchanging)[0]:
        a2, b2 = a_n[j] - 1, b_n[j] - 1
        t = np.arange(math.floor(min(a[j], a2)), math.ceil(max(b[j], b2)))
        k = (s - t) % n_theta
        c = bed[j, k]
        old, new = overlap(t, a[j], b[j]), overlap(t, a2, b2)
        stay = overlap(t, max(a[j], a2), min(b[j], b2))
        add_feed = overlap(t, b[j], b2) if b2 > b[j] else 0 * t
        add_dep = overlap(t, a2, a[j]) if a2 < a[j] else 0 * t
        changed = (add_feed > 0) | (add_dep > 0)
        with np.errstate(invalid="ignore"):
            mixed = (np.where(stay > 0, stay * c, 0) + add_feed * f_feed[j]
                     + add_dep * f_dep[j]) / np.where(new > 0, new, 1)
        change += cell_area[j] * float((add_feed * f_feed[j] + add_dep * f_dep[j]).sum()
                                       - np.where(old > stay, (old - stay) * c, 0).sum())
        bed[j, k] = np.where(new <= 0, np.nan, np.where(changed, mixed, c))
    a[:], b[:] = a_n, b_n
    shown[0][:] = np.where(exchanging, np.ceil(a_n - 0.5), shown[0])
    shown[1][:] = np.where(exchanging, np.ceil(b_n - 0.5), shown[1])
    return change


# ------------------------------------------------------------------ moving interface
def segment_fractions(delta, C, seg):
    """Mean small-bead fraction of the upper (seg < 0) and lower (seg > 0) segment, each
    ``sum C / sum delta`` over its cells (0 for an empty segment)."""
    out = []
    for cells in (seg < 0, seg > 0):
        vol = delta[cells].sum()
        out.append(C[cells].sum() / vol if vol > 0 else 0.0)
    return tuple(out)


def equilibrium_angle(rule, f, f_c, width, beta_a, beta_b, previous):
    """The angle a segment of fraction ``f`` turns towards under ``rule`` (Eq. 26 and the
    alternatives of ``Params.interface_rule``); ``previous``: its last target."""
    if rule == "switch":
        return beta_a if f > f_c else beta_b
    if rule == "smooth":  # cubic smooth step from beta_B at f_c - width to beta_A at f_c + width
        t = np.clip((f - f_c + width) / (2 * width), 0.0, 1.0)
        return beta_b + (beta_a - beta_b) * t * t * (3 - 2 * t)
    if rule == "hysteresis":
        return beta_a if f > f_c + width else beta_b if f < f_c - width else previous
    raise ValueError(rule)


def segment_crossing(radius, H, x_c, phi, upper):
    """Lab angle where the circle of ``radius`` about the axis meets the segment hinged at
    ``(-x_c, -H)`` (upper) or ``(x_c, -H)`` (lower) and turned by ``phi`` from the chord
    (steeper: the upper end raised, the lower end lowered): the point at distance
    ``s >= 0`` along the segment from its hinge, ``|hinge + s e|^2 = radius^2``."""
    if upper:
        hinge, e = np.array([-x_c, -H]), np.array([-math.cos(phi), math.sin(phi)])
    else:
        hinge, e = np.array([x_c, -H]), np.array([math.cos(phi), -math.sin(phi)])
    b = hinge @ e
    s = -b + math.sqrt(max(b * b - (hinge @ hinge - radius * radius), 0.0))
    x, y = hinge + s * e
    return math.atan2(y, x)


def wrap_angle(a):
    """``a`` moved into [-pi, pi) by whole turns."""
    return (a + math.pi) % (2 * math.pi) - math.pi


def naive_crossings(phi_u, phi_l, geom, x_c):
    """Travel positions of every ring's bed ends under turned segments: the crossing
    angle's distance from the chord's [cells], rounded to whole cells (t_dep, t_feed) and
    exact (a, b); rings that cross the central segment or do not reach the surface keep
    (0, m_cells); each ring keeps between one and n_theta cells."""
    n = geom.n_rings
    a, b = np.zeros(n), geom.m_cells.astype(float)
    for j in range(n):
        r = geom.r_mid[j]
        if not geom.exchanging[j] or math.sqrt(max(r * r - geom.H**2, 0.0)) <= x_c:
            continue
        if phi_l != 0.0:
            th = segment_crossing(r, geom.H, x_c, phi_l, upper=False)
            a[j] = wrap_angle(geom.theta_dep0[j] - th) / geom.dtheta
        if phi_u != 0.0:
            th = segment_crossing(r, geom.H, x_c, phi_u, upper=True)
            b[j] = geom.m_cells[j] + wrap_angle(geom.theta_feed0[j] - th) / geom.dtheta
    t_dep = np.round(a).astype(np.int64)
    t_feed = np.clip(geom.m_cells + np.round(b - geom.m_cells).astype(np.int64), t_dep + 1,
                     t_dep + geom.n_theta)
    return t_dep, t_feed, a, np.clip(b, a + 1, a + geom.n_theta)


class NaiveInterface:
    """The moving interface's state and its update at the start of each bed interval
    (Eq. 26 integrated over the interval, the f_c in force, the new bed ends)."""

    def __init__(self, st):
        p = st.p
        self.p, self.geom = p, st.geom
        self.seg = np.where(st.geom.x < -p.x_c * p.R, -1, np.where(st.geom.x > p.x_c * p.R, 1, 0))
        self.beta_a, self.beta_b = math.radians(p.beta_small_deg), math.radians(p.beta_large_deg)
        self.beta = [self.beta_a, self.beta_a]  # upper, lower: both start on the chord
        self.target = [self.beta_a, self.beta_a]
        self.f_u, self.f_l = segment_fractions(st.delta, st.C, self.seg)
        self.ema = self.f_u  # the running mean f_c = "track" follows
        self.f_c = p.f_c_initial(self.f_u)

    def gravity(self, beta_u, beta_l):
        """g (sin beta - mu cos beta) of every layer cell from its segment's angle."""
        p = self.p
        angle = np.where(self.seg < 0, beta_u, np.where(self.seg > 0, beta_l, self.beta_a))
        return p.g * (np.sin(angle) - p.mu * np.cos(angle))

    def update(self, st, s):
        """Interval ``s``: returns the driving accelerations during it and the bed ends
        at its end (``naive_crossings``)."""
        p = self.p
        self.f_u, self.f_l = segment_fractions(st.delta, st.C, self.seg)
        if p.f_c_mode == "track":  # an exponential running mean, time constant f_c_tau_rev
            self.ema += (self.f_u - self.ema) / (p.f_c_tau_rev * p.n_theta)
            self.f_c = self.ema + p.f_c_offset
        else:  # one value per half revolution, the last one holding
            self.f_c = p.f_c_values[min(2 * s // p.n_theta, len(p.f_c_values) - 1)]
        gG = self.gravity(*self.beta)  # the angles at the start of the interval
        dbeta = p.omega_i_ratio * self.geom.dtheta  # omega_i times the interval
        for k, f in enumerate((self.f_u, self.f_l)):
            if p.interface_rule == "proportional":  # the rate grows with |f - f_c| up to omega_i
                self.target[k] = self.beta_b if f < self.f_c else self.beta_a
                step = dbeta * min(1.0, abs(f - self.f_c) / p.f_c_width)
            else:
                self.target[k] = equilibrium_angle(p.interface_rule, f, self.f_c, p.f_c_width,
                                                   self.beta_a, self.beta_b, self.target[k])
                step = dbeta
            self.beta[k] += np.clip(self.target[k] - self.beta[k], -step, step)
        return gG, naive_crossings(self.beta[0] - self.beta_a, self.beta[1] - self.beta_a,
                                   self.geom, p.x_c * p.R)


def naive_integrate(st, n_intervals, iface=None):
    """The driver's loop for ``n_intervals`` bed intervals on a ``drumsweep.state.State``
    (both interface models, both layer models, upwind).

    Same time-step policy as the compiled driver; returns the number of steps and the
    cells exchanged at every bed update (``k_feed``, ``k_dep`` per ring). Mutates the
    state's arrays like the compiled version; the moving interface's state is
    ``iface`` (a :class:`NaiveInterface`, made from ``st`` if None).
    """
    p, g, sc = st.p, st.geom, st.scene
    moving = p.model == "moving"
    if moving and iface is None:
        iface = NaiveInterface(st)
    pressure = p.layer_model == "hydrostatic"
    gcos = p.g * math.cos(math.radians(p.beta_small_deg))
    dref = st.W[layout.W_DREF]
    dt_bed = g.dtheta / p.omega
    cbd2 = p.c_bagnold * p.d_small**2
    dm, tiny = p.delta_m * p.R, 1e-10 * p.R
    steps = 0
    exchanged = []
    src_in, srcC_in, src_out = st.src_in.copy(), st.srcC_in.copy(), st.src_out.copy()
    dep_total = np.zeros(p.n_x)
    exact = p.bed_boundary == "exact"
    ends = st.RF[layout.RF_A], st.RF[layout.RF_B]
    for _ in range(n_intervals):
        t_dep_n, t_feed_n = st.t_dep.copy(), st.t_feed.copy()
        ends_n = ends[0].copy(), ends[1].copy()
        if moving:
            st.gG[:], (t_dep_n, t_feed_n, *ends_n) = iface.update(st, st.s)
        if sc.has_bed:
            if exact:
                plan = naive_plan_exact(st.bed, st.s, *ends, *ends_n, g.exchanging, g.w_cell,
                                        g.w_ring, g.w, g.dtheta, dt_bed, g.dx, p.n_x)
            else:
                plan = naive_plan(st.bed, st.s, st.t_dep, st.t_feed, t_dep_n, t_feed_n,
                                  g.exchanging, g.w_cell, g.w_ring, g.w, g.dtheta, dt_bed, g.dx,
                                  p.n_x)
            src_in, srcC_in, src_out, k_feed, k_dep = plan
            exchanged.append((k_feed, k_dep))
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
            if pressure:
                dn, qn, cn = naive_pressure(dn, qn, cn, st.q.copy(), dref, fl[0], fl[2], dt,
                                            g.dx, gcos, sc.species)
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
            coupling = (g.exchanging, g.cell_area, g.w_cell, g.w_ring, g.w, g.dtheta, dt_bed,
                        g.dx, k_feed, k_dep, src_out, dep_total)
            if exact:
                naive_apply_exact(st.bed, st.s, ends, ends_n, (st.t_dep, st.t_feed), *coupling)
            else:
                naive_apply(st.bed, st.s, st.t_dep, st.t_feed, t_dep_n, t_feed_n, *coupling)
        if pressure:  # the reference thickness: a running mean, time constant pressure_tau_rev
            dref += (st.delta - dref) / (p.pressure_tau_rev * p.n_theta)
        st.s += 1
    return steps, exchanged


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
