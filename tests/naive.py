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
    """Travel positions (t_dep, t_feed) of every ring's bed ends under turned segments:
    the crossing angle's distance from the chord's, in whole cells (rounded); rings that
    cross the central segment or do not reach the surface keep (0, m_cells); each ring
    keeps between one and n_theta cells."""
    n = geom.n_rings
    t_dep, t_feed = np.zeros(n, dtype=np.int64), geom.m_cells.copy()
    for j in range(n):
        r = geom.r_mid[j]
        if not geom.exchanging[j] or math.sqrt(max(r * r - geom.H**2, 0.0)) <= x_c:
            continue
        if phi_l != 0.0:
            th = segment_crossing(r, geom.H, x_c, phi_l, upper=False)
            t_dep[j] = round(wrap_angle(geom.theta_dep0[j] - th) / geom.dtheta)
        if phi_u != 0.0:
            th = segment_crossing(r, geom.H, x_c, phi_u, upper=True)
            t_feed[j] = geom.m_cells[j] + round(wrap_angle(geom.theta_feed0[j] - th) / geom.dtheta)
        t_feed[j] = min(max(t_feed[j], t_dep[j] + 1), t_dep[j] + geom.n_theta)
    return t_dep, t_feed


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
        (t_dep, t_feed) at its end."""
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
            self.target[k] = equilibrium_angle(p.interface_rule, f, self.f_c, p.f_c_width,
                                               self.beta_a, self.beta_b, self.target[k])
            self.beta[k] += np.clip(self.target[k] - self.beta[k], -dbeta, dbeta)
        t_dep, t_feed = naive_crossings(self.beta[0] - self.beta_a, self.beta[1] - self.beta_a,
                                        self.geom, p.x_c * p.R)
        return gG, t_dep, t_feed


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
    for _ in range(n_intervals):
        t_dep_n, t_feed_n = st.t_dep.copy(), st.t_feed.copy()
        if moving:
            st.gG[:], t_dep_n, t_feed_n = iface.update(st, st.s)
        if sc.has_bed:
            src_in, srcC_in, src_out, k_feed, k_dep = naive_plan(
                st.bed, st.s, st.t_dep, st.t_feed, t_dep_n, t_feed_n, g.exchanging, g.w_cell,
                g.w_ring, g.w, g.dtheta, dt_bed, g.dx, p.n_x)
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
            naive_apply(st.bed, st.s, st.t_dep, st.t_feed, t_dep_n, t_feed_n,
                        g.exchanging, g.cell_area, g.w_cell, g.w_ring, g.w, g.dtheta, dt_bed,
                        g.dx, k_feed, k_dep, src_out, dep_total)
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
