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

from .bed import apply_exchange, bed_image, hold_ends, plan_exchange
from .closure import layer_velocities, shape_factors
from .config import jit
from .interface import (
    crossings,
    hysteresis_target,
    segment_fractions,
    segment_gravity,
    smooth_target,
    turn,
    turn_proportional,
    turn_to,
)
from .layer import upwind_fluxes, upwind_update, wave_speed
from .layout import (
    COEF_BETA_A,
    COEF_BETA_B,
    COEF_BETA_C,
    COEF_CFL,
    COEF_DBETA,
    COEF_DT_FIXED,
    COEF_DTHETA,
    COEF_DX,
    COEF_F_PURE,
    COEF_FC_ALPHA,
    COEF_FC_OFFSET,
    COEF_FC_TRACK,
    COEF_FC_WIDTH,
    COEF_FIXED_DT,
    COEF_HAS_BED,
    COEF_MOVING,
    COEF_OMEGA,
    COEF_PRESSURE,
    COEF_PRESSURE_STEP,
    COEF_REF_ALPHA,
    COEF_RULE,
    COEF_SCHEME,
    COEF_SIZE_RATIO,
    COEF_SPECIES,
    COEF_TINY,
    CTRL_N_INTERVALS,
    CTRL_RECORD_EVERY,
    CTRL_RECORD_INITIAL,
    CTRL_RELAX,
    CTRL_S0,
    CTRL_SNAP_EVERY,
    DIAG_BED_CELLS,
    DIAG_BED_CELLS_C,
    DIAG_BED_SMALL,
    DIAG_BED_SMALL_C,
    DIAG_MAX_CFL,
    DIAG_SMALL_DEFECT,
    DIAG_STATUS,
    DIAG_STATUS_TIME,
    DIAG_VOLUME_DEFECT,
    I_BETA_L,
    I_BETA_U,
    I_F_L,
    I_F_U,
    I_FC,
    I_FC_EMA,
    I_TGT_L,
    I_TGT_U,
    N_IFACE,
    RULE_HYSTERESIS,
    RULE_PROPORTIONAL,
    RULE_SMOOTH,
    S_BED_CHANGE,
    S_BED_SMALL,
    S_BETA_L,
    S_BETA_U,
    S_CFL,
    S_DELTA_MID,
    S_F_C,
    S_F_L,
    S_F_MID,
    S_F_U,
    S_LAYER_SMALL,
    S_LAYER_VOLUME,
    S_Q_MID,
    S_SMALL_DEFECT,
    S_STEPS,
    S_TIME,
    S_UA_MID,
    S_UB_MID,
    S_VOLUME_DEFECT,
    S_WALL_FLUX,
    SCHEME_UPWIND,
    STATUS_CFL,
    STATUS_NONFINITE,
    U_C,
    U_DELTA,
    U_Q,
    W_DEP_SMALL,
    W_DREF,
    W_SEG,
)
from .muscl import muscl_update
from .pressure import DT_SAME, pressure_correction, pressure_factor, save_momentum
from .schemes import CFL_MAX, STAGES


@jit
def _mid_velocities(U, i, coef):
    """(u_A, u_B, f) of layer cell i."""
    delta, q, C = U[U_DELTA], U[U_Q], U[U_C]
    r = coef[COEF_SIZE_RATIO]
    d = delta[i]
    if d <= coef[COEF_TINY]:
        return 0.0, 0.0, 0.0
    if coef[COEF_SPECIES] != 0.0:
        f = min(max(C[i] / d, 0.0), 1.0)
    else:
        f = coef[COEF_F_PURE]
    P, _ = shape_factors(f, r)
    ua, ub = layer_velocities(q[i], d, f, r, P)
    return ua, ub, f


@jit
def _record(series, row, s, U, coef, diag, cfl, steps, iface):
    """Write series row ``row`` (columns ``S_*``) for the state after ``s`` bed updates."""
    delta, q, C = U[U_DELTA], U[U_Q], U[U_C]
    dx = coef[COEF_DX]
    n = delta.shape[0]
    i0 = n // 2 - 1
    i1 = n // 2
    ua0, ub0, f0 = _mid_velocities(U, i0, coef)
    ua1, ub1, f1 = _mid_velocities(U, i1, coef)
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
    series[row, S_LAYER_SMALL] = ls * dx if coef[COEF_SPECIES] != 0.0 else coef[COEF_F_PURE] * lv * dx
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
def move_interface(U, W, coef, s, n_theta, RI, RF, iface):
    """Turn the segments over interval ``s`` (Eq. 26) and place the new bed boundary.

    f_c is the running mean of the upper segment's composition plus an offset
    (``COEF_FC_TRACK``) or the schedule stored in ``iface`` from ``N_IFACE`` on,
    one value per half revolution, the last one holding after. The equilibrium
    angle is Eq. 26's switch or, by ``COEF_RULE``, the smooth or hysteresis rule
    (targets kept in ``iface[I_TGT_*]``) or the proportional rule. Sets the
    segments' driving accelerations ``W[W_GG]`` for the interval and the
    planned positions ``RI[RI_T_DEP_N]``, ``RI[RI_T_FEED_N]``.
    """
    fu, fl = segment_fractions(U[U_DELTA], U[U_C], W[W_SEG])
    if coef[COEF_FC_TRACK] != 0.0:
        iface[I_FC_EMA] += coef[COEF_FC_ALPHA] * (fu - iface[I_FC_EMA])
        fc = iface[I_FC_EMA] + coef[COEF_FC_OFFSET]
    else:
        n_sched = iface.shape[0] - N_IFACE
        k = int(2 * s // n_theta)  # one schedule value per half revolution
        if k >= n_sched:
            k = n_sched - 1
        fc = iface[N_IFACE + k]
    iface[I_F_U] = fu
    iface[I_F_L] = fl
    iface[I_FC] = fc
    segment_gravity(iface[I_BETA_U], iface[I_BETA_L], W, coef)
    beta_a, beta_b, dbeta = coef[COEF_BETA_A], coef[COEF_BETA_B], coef[COEF_DBETA]
    rule = int(coef[COEF_RULE])
    width = coef[COEF_FC_WIDTH]
    if rule == RULE_SMOOTH:
        iface[I_TGT_U] = smooth_target(fu, fc, width, beta_a, beta_b)
        iface[I_TGT_L] = smooth_target(fl, fc, width, beta_a, beta_b)
    elif rule == RULE_HYSTERESIS:
        iface[I_TGT_U] = hysteresis_target(iface[I_TGT_U], fu, fc, width, beta_a, beta_b)
        iface[I_TGT_L] = hysteresis_target(iface[I_TGT_L], fl, fc, width, beta_a, beta_b)
    if rule == RULE_SMOOTH or rule == RULE_HYSTERESIS:
        iface[I_BETA_U] = turn_to(iface[I_BETA_U], iface[I_TGT_U], dbeta)
        iface[I_BETA_L] = turn_to(iface[I_BETA_L], iface[I_TGT_L], dbeta)
    elif rule == RULE_PROPORTIONAL:
        iface[I_BETA_U] = turn_proportional(iface[I_BETA_U], fu, fc, width, beta_a, beta_b, dbeta)
        iface[I_BETA_L] = turn_proportional(iface[I_BETA_L], fl, fc, width, beta_a, beta_b, dbeta)
    else:  # "switch", the paper's Eq. 26
        iface[I_BETA_U] = turn(iface[I_BETA_U], fu, fc, beta_a, beta_b, dbeta)
        iface[I_BETA_L] = turn(iface[I_BETA_L], fl, fc, beta_a, beta_b, dbeta)
    beta_c = coef[COEF_BETA_C]
    crossings(iface[I_BETA_U] - beta_c, iface[I_BETA_L] - beta_c, RI, RF, coef, n_theta)


@jit
def integrate(U, W, coef, bed, RI, RF, CPL, cw, out_ring, iface, ctrl, series, snaps, diag):
    """Advance a run by ``ctrl[CTRL_N_INTERVALS]`` bed intervals after ``ctrl[CTRL_S0]`` updates.

    Parameters (layouts in ``drumsweep.kernels.layout``)
    ----------
    U : layer state (delta, q, C), updated in place.
    W : per-cell work rows; the sources, wall weights, driving accelerations and
        segments must be filled (``drumsweep.state``).
    coef : run constants and switches.
    bed, RI, RF, CPL, cw, out_ring : the bed, its ring tables, the ring-layer
        coupling and the output rings; unused without a bed (``COEF_HAS_BED`` 0),
        in which case the sources in ``W`` are used as they are.
    iface : moving-interface state and f_c schedule.
    ctrl : what this call does (``CTRL_*``).
    series, snaps : output, written from row 0: a series row when the update
        count is a multiple of ``ctrl[CTRL_RECORD_EVERY]`` (and once before the
        first interval with ``CTRL_RECORD_INITIAL``), a bed image when it is a
        multiple of ``ctrl[CTRL_SNAP_EVERY]``; so a long run can be done in chunks.
    diag : diagnostics, accumulated; ``diag[DIAG_STATUS]`` says whether the run
        stopped early.

    With ``ctrl[CTRL_RELAX]`` the bed is held still (the feed keeps the
    composition of the cells at the surface), the wall outflow leaves instead
    of being remapped and nothing is recorded: this brings the layer to the
    steady state of the initial bed without a prescribed layer volume.

    Returns the number of bed updates done.
    """
    s0 = ctrl[CTRL_S0]
    n_intervals = ctrl[CTRL_N_INTERVALS]
    relax = ctrl[CTRL_RELAX] != 0
    record_every = ctrl[CTRL_RECORD_EVERY]
    snap_every = ctrl[CTRL_SNAP_EVERY]
    delta, q = U[U_DELTA], U[U_Q]
    dep_small = W[W_DEP_SMALL]
    has_bed = coef[COEF_HAS_BED] != 0.0
    moving = coef[COEF_MOVING] != 0.0
    fixed_dt = coef[COEF_FIXED_DT] != 0.0
    dx, omega, dtheta = coef[COEF_DX], coef[COEF_OMEGA], coef[COEF_DTHETA]
    dt_fixed, cfl_target = coef[COEF_DT_FIXED], coef[COEF_CFL]
    n_x = delta.shape[0]
    scheme = int(coef[COEF_SCHEME])
    muscl = scheme != SCHEME_UPWIND
    stages = STAGES[scheme]
    cfl_max = CFL_MAX[scheme]
    mdiag = np.zeros(diag.shape[0])
    t_bed = dtheta / omega
    remap_wall = not relax
    # the hydrostatic layer model; off while relaxing (its steady state is the paper's)
    pressure = coef[COEF_PRESSURE] != 0.0 and not relax
    # pressure_split "step": the MUSCL step as one explicit step, then one pressure step
    pstep = pressure and muscl and coef[COEF_PRESSURE_STEP] != 0.0
    dref = W[W_DREF]
    ref_alpha = coef[COEF_REF_ALPHA]
    dt_factored = -1.0  # the step the pressure system is factorised for
    row = 0
    snap = 0
    last_cfl = 0.0
    last_steps = 0
    if ctrl[CTRL_RECORD_INITIAL] != 0 and not relax and record_every > 0:
        # np.int64: a literal 0 would compile _record a second time, for the type Literal[int](0)
        _record(series, np.int64(0), s0, U, coef, diag, 0.0, np.int64(0), iface)
        row = 1
    s = s0
    for it in range(n_intervals):
        if has_bed:
            if moving and not relax:
                move_interface(U, W, coef, s, bed.shape[1], RI, RF, iface)
            else:
                hold_ends(RI, RF)
            plan_exchange(bed, s, RI, RF, CPL, cw, W, coef)
        # MUSCL evaluates its own fluxes: upwind's only for their wave speed
        lam = wave_speed(U, W, coef) if muscl else upwind_fluxes(U, W, coef)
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
                lam = wave_speed(U, W, coef) if muscl else upwind_fluxes(U, W, coef)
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
            # dt = t_left / n_left drifts by an ulp or two from step to step: a factorisation
            # for a dt within round-off of this one solves the same system
            if pressure and abs(dt - dt_factored) > DT_SAME * dt:
                # for a stage of the MUSCL step, or the whole step
                pressure_factor(W, coef, dt / (stages - 1) if muscl and not pstep else dt)
                dt_factored = dt
            if pstep:
                save_momentum(U, W)
                # not pstep is False, typed bool as below: a literal False would compile a
                # second muscl_update
                muscl_update(U, W, coef, dt, stages, remap_wall, not pstep, dep_small, diag,
                             mdiag)
                pressure_correction(U, W, coef, dt)
            elif muscl:
                muscl_update(U, W, coef, dt, stages, remap_wall, pressure, dep_small, diag, mdiag)
            elif pressure:
                save_momentum(U, W)
                upwind_update(U, W, coef, dt, remap_wall, dep_small, diag)
                pressure_correction(U, W, coef, dt)
            else:
                upwind_update(U, W, coef, dt, remap_wall, dep_small, diag)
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
            apply_exchange(bed, s, RI, RF, CPL, cw, W, coef, diag)
        if pressure:
            for i in range(n_x):
                dref[i] += ref_alpha * (delta[i] - dref[i])
            dt_factored = -1.0
        s += 1
        if record_every > 0 and s % record_every == 0:
            _record(series, row, s, U, coef, diag, last_cfl, last_steps, iface)
            row += 1
        if has_bed and snap_every > 0 and s % snap_every == 0:
            bed_image(bed, s, RI, out_ring, snaps[snap])
            snap += 1
    return s - s0
