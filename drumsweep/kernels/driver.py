"""The compiled time loop: layer steps between bed updates, sampling, snapshots.

Time is organised in bed intervals of one angular cell (2 pi / n_theta of a
revolution, pi/400 for the paper's 800 cells). At the start of an interval
the moving interface (if any) turns its segments and the bed exchange of the
interval is planned; the interval is then split into layer steps of equal
length: a fixed number (``dt_policy="fixed"``) or as few as keep the Courant
number at ``cfl`` (``"cfl"``), re-planned within the interval if the flow
speeds up. At the end of the interval the bed turns by one cell. Series are
sampled and bed images taken at interval ends, so every recorded quantity
refers to a state in which bed + layer volume is exact.
"""

import math

import numpy as np

from .bed import apply_exchange, bed_image, plan_exchange
from .config import jit
from .interface import crossings, segment_fractions, segment_gravity, turn
from .layer import (
    DIAG_BED_CELLS, DIAG_BED_CELLS_C, DIAG_BED_SMALL, DIAG_BED_SMALL_C, DIAG_MAX_CFL, DIAG_SMALL_DEFECT, DIAG_STATUS,
    DIAG_STATUS_TIME, DIAG_VOLUME_DEFECT, STATUS_CFL, STATUS_NONFINITE,
    upwind_fluxes, upwind_update,
)
from .closure import shape_factors
from .muscl import CFL_MAX, N_WORK, SCHEME_MUSCL, muscl_update

# slots of the moving-interface state array ``iface``
I_BETA_U = 0  # upper segment angle [rad]
I_BETA_L = 1  # lower segment angle [rad]
I_FC_EMA = 2  # running mean of the upper segment's fraction, followed by f_c = "track"
I_F_U = 3  # mean small-bead fraction of the upper segment (last interval)
I_F_L = 4  # ... of the lower segment
I_FC = 5  # f_c in force (last interval)
N_IFACE = 6

# columns of the series array written by ``integrate`` (SI units, scaled in Python)
S_TIME = 0  # bed intervals since the start
S_Q_MID = 1  # q at x = 0 (the face between the two central cells) [m^2/s]
S_UA_MID = 2  # u_A at x = 0 [m/s]
S_UB_MID = 3  # u_B at x = 0 [m/s]
S_DELTA_MID = 4  # delta at x = 0 [m]
S_F_MID = 5  # f at x = 0
S_LAYER_VOLUME = 6  # integral of delta dx [m^2]
S_LAYER_SMALL = 7  # integral of C dx [m^2]
S_BED_SMALL = 8  # small-bead volume in the bed [m^2]
S_VOLUME_DEFECT = 9  # cumulative volume created by positivity clipping [m^2]
S_SMALL_DEFECT = 10  # cumulative small-bead volume created by clipping [m^2]
S_WALL_FLUX = 11  # flux reaching the wall x = L, remapped into the layer [m^2/s]
S_CFL = 12  # largest Courant number in the last interval
S_STEPS = 13  # layer steps in the last interval
S_BETA_U = 14  # upper segment angle [rad] (moving interface)
S_BETA_L = 15  # lower segment angle [rad]
S_F_U = 16  # mean small-bead fraction of the upper segment
S_F_L = 17  # ... of the lower segment
S_F_C = 18  # critical fraction in force
S_BED_CHANGE = 19  # change of the bed's volume since the start [m^2]
N_SERIES = 20


@jit
def _mid_velocities(delta, q, C, i, species, f_pure, r, tiny):
    d = delta[i]
    if d <= tiny:
        return 0.0, 0.0, 0.0
    if species:
        f = min(max(C[i] / d, 0.0), 1.0)
    else:
        f = f_pure
    P, M = shape_factors(f, r)
    ua = q[i] * f / (d * P)
    ub = q[i] * r * (1.0 - f) / (d * P)
    return ua, ub, f


@jit
def _record(series, row, s, delta, q, C, dx, species, f_pure, r, tiny, diag, cfl, steps, iface):
    n = delta.shape[0]
    i0 = n // 2 - 1
    i1 = n // 2
    ua0, ub0, f0 = _mid_velocities(delta, q, C, i0, species, f_pure, r, tiny)
    ua1, ub1, f1 = _mid_velocities(delta, q, C, i1, species, f_pure, r, tiny)
    lv = 0.0
    ls = 0.0
    for i in range(n):
        lv += delta[i]
        ls += C[i]
    series[row, S_TIME] = s
    series[row, S_Q_MID] = q[i0]
    series[row, S_UA_MID] = 0.5 * (ua0 + ua1)
    series[row, S_UB_MID] = 0.5 * (ub0 + ub1)
    series[row, S_DELTA_MID] = 0.5 * (delta[i0] + delta[i1])
    series[row, S_F_MID] = 0.5 * (f0 + f1)
    series[row, S_LAYER_VOLUME] = lv * dx
    series[row, S_LAYER_SMALL] = ls * dx if species else f_pure * lv * dx
    series[row, S_BED_SMALL] = diag[DIAG_BED_SMALL] + diag[DIAG_BED_SMALL_C]
    series[row, S_VOLUME_DEFECT] = diag[DIAG_VOLUME_DEFECT]
    series[row, S_SMALL_DEFECT] = diag[DIAG_SMALL_DEFECT]
    series[row, S_WALL_FLUX] = q[n - 1]
    series[row, S_CFL] = cfl
    series[row, S_STEPS] = steps
    series[row, S_BETA_U] = iface[I_BETA_U]
    series[row, S_BETA_L] = iface[I_BETA_L]
    series[row, S_F_U] = iface[I_F_U]
    series[row, S_F_L] = iface[I_F_L]
    series[row, S_F_C] = iface[I_FC]
    series[row, S_BED_CHANGE] = diag[DIAG_BED_CELLS] + diag[DIAG_BED_CELLS_C]


@jit
def _move_interface(delta, C, s, n_theta, seg, iface, fc_sched, fc_track, fc_offset, fc_alpha,
                    beta_a, beta_b, beta_c, dbeta, g, mu, gG, r_mid, H, x_c, exchanging,
                    m_cells, theta_dep0, theta_feed0, dtheta, t_dep_n, t_feed_n):
    """Turn the segments over one interval (Eq. 26) and place the new bed boundary."""
    fu, fl = segment_fractions(delta, C, seg)
    if fc_track:
        # f_c = "track": a running mean of the upper segment's own composition
        iface[I_FC_EMA] += fc_alpha * (fu - iface[I_FC_EMA])
        fc = iface[I_FC_EMA] + fc_offset
    else:
        k = int(2 * s // n_theta)  # one schedule value per half revolution
        if k >= fc_sched.shape[0]:
            k = fc_sched.shape[0] - 1
        fc = fc_sched[k]
    iface[I_F_U] = fu
    iface[I_F_L] = fl
    iface[I_FC] = fc
    segment_gravity(iface[I_BETA_U], beta_c, iface[I_BETA_L], seg, g, mu, gG)
    iface[I_BETA_U] = turn(iface[I_BETA_U], fu, fc, beta_a, beta_b, dbeta)
    iface[I_BETA_L] = turn(iface[I_BETA_L], fl, fc, beta_a, beta_b, dbeta)
    crossings(iface[I_BETA_U] - beta_c, iface[I_BETA_L] - beta_c, r_mid, H, x_c, exchanging,
              m_cells, theta_dep0, theta_feed0, dtheta, n_theta, t_dep_n, t_feed_n)


@jit
def integrate(
    # layer state and work arrays
    delta, q, C, Fq, Fm, FA, fint, lam_cell, dep_small,
    # layer coefficients and bed-exchange rates
    dx, src_in, srcC_in, src_out, wall_w, gG, cbd2, r, dm, tiny, species, f_pure,
    # bed and coupling
    has_bed, bed, t_dep, t_feed, t_dep_n, t_feed_n, m_cells, p_dep, exchanging, cell_area,
    w_cell, w_ring, w, k_feed, k_dep, f_out_feed, f_out_dep, dep_dep, dep_feed, out_ring,
    # moving interface
    moving, seg, iface, fc_sched, fc_track, fc_offset, fc_alpha, beta_a, beta_b, beta_c, dbeta,
    g, mu, r_mid, H, x_c, theta_dep0, theta_feed0,
    # time control
    omega, dtheta, s0, n_intervals, fixed_dt, dt_fixed, cfl_target, relax, scheme,
    # output
    record_initial, record_every, series, snap_every, snaps, diag,
):
    """Advance the run by ``n_intervals`` bed intervals starting after ``s0`` updates.

    ``relax=True`` holds the bed still (the feed keeps the composition of the
    cells at the surface), lets the wall outflow leave instead of remapping it,
    and records nothing: it brings the layer to the steady state of the
    initial bed without a prescribed layer volume. Returns the number of bed
    updates done; ``diag[DIAG_STATUS]`` says whether the run stopped early.
    Series rows are written when the update count is a multiple of
    ``record_every`` (and once before the first interval if ``record_initial``),
    snapshots when it is a multiple of ``snap_every``; both start at row 0 of
    the arrays passed in, so a long run can be done in chunks.

    Without a bed (``has_bed=False``) the exchange rates passed in are used as
    they are; with one they are planned every interval.

    ``scheme`` is ``SCHEME_MUSCL`` for the MUSCL/SSP-RK2 step (Courant number
    at most ``muscl.CFL_MAX``), anything else for first-order upwind (at most 1).
    """
    n_x = delta.shape[0]
    muscl = scheme == SCHEME_MUSCL
    cfl_max = CFL_MAX if muscl else 1.0
    # MUSCL work space, once per call
    mwork = np.zeros((N_WORK, n_x if muscl else 0))
    mdiag = np.zeros(diag.shape[0])
    t_bed = dtheta / omega
    remap_wall = not relax
    row = 0
    snap = 0
    last_cfl = 0.0
    last_steps = 0
    if record_initial and not relax and record_every > 0:
        _record(series, 0, s0, delta, q, C, dx, species, f_pure, r, tiny, diag, 0.0, 0, iface)
        row = 1
    s = s0
    for it in range(n_intervals):
        if has_bed:
            if moving and not relax:
                _move_interface(delta, C, s, bed.shape[1], seg, iface, fc_sched, fc_track,
                                fc_offset, fc_alpha, beta_a, beta_b, beta_c, dbeta, g, mu, gG,
                                r_mid, H, x_c, exchanging, m_cells, theta_dep0, theta_feed0,
                                dtheta, t_dep_n, t_feed_n)
            else:
                for j in range(t_dep.shape[0]):
                    t_dep_n[j] = t_dep[j]
                    t_feed_n[j] = t_feed[j]
            plan_exchange(bed, s, exchanging, t_dep, t_feed, t_dep_n, t_feed_n, w_cell, w_ring,
                          w, dtheta, t_bed, dx, k_feed, k_dep, f_out_feed, f_out_dep, src_in,
                          srcC_in, src_out)
        lam = upwind_fluxes(delta, q, C, species, f_pure, r, dm, tiny, Fq, Fm, FA, fint,
                            lam_cell)
        if fixed_dt:
            n_left = int(math.ceil(dtheta / dt_fixed - 1e-9))
        else:
            n_left = max(1, int(math.ceil(t_bed * lam / (cfl_target * dx) - 1e-9)))
        steps = 0
        cfl_int = 0.0
        t_left = t_bed
        while n_left > 0:
            dt = t_left / n_left
            if steps > 0:
                lam = upwind_fluxes(delta, q, C, species, f_pure, r, dm, tiny, Fq, Fm, FA, fint,
                                    lam_cell)
            cfl = lam * dt / dx
            if cfl > cfl_max:
                if fixed_dt:
                    diag[DIAG_STATUS] = STATUS_CFL
                    diag[DIAG_STATUS_TIME] = s
                    diag[DIAG_MAX_CFL] = max(diag[DIAG_MAX_CFL], cfl)
                    return s - s0
                n_left = int(math.ceil(t_left * lam / (cfl_target * dx) - 1e-9))
                dt = t_left / n_left
                cfl = lam * dt / dx
            if cfl > cfl_int:
                cfl_int = cfl
            if muscl:
                muscl_update(delta, q, C, dt, dx, src_in, srcC_in, src_out, wall_w, gG, cbd2,
                             species, f_pure, r, dm, tiny, remap_wall, Fq, Fm, FA, fint,
                             dep_small, diag, mwork, mdiag)
            else:
                upwind_update(delta, q, C, dt, dx, src_in, srcC_in, src_out, wall_w, gG, cbd2,
                              species, f_pure, r, tiny, remap_wall, Fq, Fm, FA, fint, dep_small,
                              diag)
            t_left -= dt
            n_left -= 1
            steps += 1
        if cfl_int > diag[DIAG_MAX_CFL]:
            diag[DIAG_MAX_CFL] = cfl_int
        last_cfl = cfl_int
        last_steps = steps
        # a NaN anywhere in the layer makes this sum NaN
        chk = 0.0
        for i in range(n_x):
            chk += delta[i] + q[i]
        if not math.isfinite(chk):
            diag[DIAG_STATUS] = STATUS_NONFINITE
            diag[DIAG_STATUS_TIME] = s
            return s - s0
        if relax:
            for i in range(n_x):
                dep_small[i] = 0.0
            continue
        if has_bed:
            apply_exchange(bed, s, exchanging, t_dep, t_feed, t_dep_n, t_feed_n, cell_area,
                           w_cell, w_ring, w, dtheta, t_bed, dx, k_feed, k_dep, src_out,
                           dep_small, dep_dep, dep_feed, diag)
        s += 1
        if record_every > 0 and s % record_every == 0:
            _record(series, row, s, delta, q, C, dx, species, f_pure, r, tiny, diag,
                    last_cfl, last_steps, iface)
            row += 1
        if has_bed and snap_every > 0 and s % snap_every == 0:
            bed_image(bed, s, t_dep, t_feed, p_dep, out_ring, snaps[snap])
            snap += 1
    return s - s0
