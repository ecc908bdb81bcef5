"""First-order upwind (FTBS) update of the layer equations 28-30.

State per layer cell: thickness ``delta``, volume flux ``q`` and small-bead
thickness ``C = f delta``. Every characteristic speed is positive
(docs/model_notes.md, section 3), so the flux through face i+1/2 is the flux of cell i
and nothing enters at the upper wall x = -L. One step is two passes:
``upwind_fluxes`` evaluates the closure on the old state, ``upwind_update``
applies flux differences, sources, the wall remap and the point-implicit
friction. The volume that positivity could not deliver is added to
``diag[DIAG_VOLUME_DEFECT]`` (created volume) and ``diag[DIAG_SMALL_DEFECT]``.
"""

import math

from .closure import (
    implicit_friction,
    interface_fraction,
    scaled_shape_factors,
    shape_factors,
    wave_factor,
)
from .config import jit
from .layout import (
    COEF_CBD2,
    COEF_DELTA_M,
    COEF_DX,
    COEF_F_PURE,
    COEF_SIZE_RATIO,
    COEF_SPECIES,
    COEF_TINY,
    DIAG_Q_CLIPPED,
    DIAG_SMALL_DEFECT,
    DIAG_STEPS,
    DIAG_VOLUME_DEFECT,
    U_C,
    U_DELTA,
    U_Q,
    W_FA,
    W_FINT,
    W_FM,
    W_FQ,
    W_GG,
    W_LAM,
    W_SRC_IN,
    W_SRC_OUT,
    W_SRCC_IN,
    W_WALL_W,
)


@jit
def upwind_fluxes(U, W, coef):
    """Closure fluxes of every cell of the layer ``U``; returns the largest wave speed [m/s].

    Writes the fluxes ``W[W_FQ]``, ``W[W_FM]``, ``W[W_FA]`` of every cell (with
    upwinding, the fluxes through its downstream face), the interface
    composition ``W[W_FINT]`` of Eq. 25 (what a cell hands to the bed) and each
    cell's largest wave speed ``W[W_LAM]``. The loops are branch-free
    (selects instead of ifs) and the maximum is taken in a loop of its own, so
    that LLVM can vectorise them (a floating-point max reduction inside the
    loop would stop it).
    """
    delta, q, C = U[U_DELTA], U[U_Q], U[U_C]
    Fq, Fm, FA, fint, lam = W[W_FQ], W[W_FM], W[W_FA], W[W_FINT], W[W_LAM]
    r, dm, tiny = coef[COEF_SIZE_RATIO], coef[COEF_DELTA_M], coef[COEF_TINY]
    n = delta.shape[0]
    if coef[COEF_SPECIES] != 0.0:
        for i in range(n):
            d = delta[i]
            live, dd, c, qi, inv, va, lam[i] = _species_closure(d, C[i], q[i], r, tiny)
            Fq[i] = qi
            Fm[i] = qi * va
            FA[i] = 0.5 * c * c * qi * inv
            fint[i] = interface_fraction(d, c, dd, live, dm)
    else:
        P, M = shape_factors(coef[COEF_F_PURE], r)
        a = M / (P * P)
        wf = wave_factor(P, M)
        for i in range(n):
            qi, v = _pure_closure(delta[i], q[i], tiny)
            Fq[i] = qi
            Fm[i] = qi * v * a
            lam[i] = v * wf
    return _largest(lam)


@jit
def _species_closure(d, Ci, qi, r, tiny):
    """Of a cell of a two-species layer: (live, delta or 1 if empty, C clipped to
    [0, delta], q or 0 if empty, 1 / (delta^2 P), <v> a, largest wave speed)."""
    live = d > tiny
    dd = d if live else 1.0
    c = min(max(Ci, 0.0), dd)
    pd2, md3 = scaled_shape_factors(dd, c, r)
    x = 1.0 / (dd * pd2)  # the cell's only division
    inv_d = pd2 * x  # 1 / delta
    inv = dd * x  # 1 / (delta^2 P)
    qi = qi if live else 0.0
    v = qi * inv_d
    va = qi * md3 * inv * inv  # <v> a = <v^2> / <v>
    return live, dd, c, qi, inv, va, va + math.sqrt(max(va * va - v * va, 0.0))


@jit
def _pure_closure(d, qi, tiny):
    """Of a cell of a one-component layer: (q or 0 if empty, <v>)."""
    live = d > tiny
    qi = qi if live else 0.0
    return qi, qi / (d if live else 1.0)


@jit
def _largest(lam):
    """max(0, largest entry); a loop of its own (module docstring of ``upwind_fluxes``)."""
    lam_max = 0.0
    for i in range(lam.shape[0]):
        if lam[i] > lam_max:
            lam_max = lam[i]
    return lam_max


@jit
def wave_speed(U, W, coef):
    """The largest wave speed of ``upwind_fluxes`` [m/s] alone (into ``W[W_LAM]``), for a
    scheme that evaluates its fluxes elsewhere: a third of the divisions, no stores of
    fluxes."""
    delta, q, C = U[U_DELTA], U[U_Q], U[U_C]
    lam = W[W_LAM]
    r, tiny = coef[COEF_SIZE_RATIO], coef[COEF_TINY]
    n = delta.shape[0]
    if coef[COEF_SPECIES] != 0.0:
        for i in range(n):
            lam[i] = _species_closure(delta[i], C[i], q[i], r, tiny)[6]
    else:
        P, M = shape_factors(coef[COEF_F_PURE], r)
        wf = wave_factor(P, M)
        for i in range(n):
            lam[i] = _pure_closure(delta[i], q[i], tiny)[1] * wf
    return _largest(lam)


@jit
def upwind_update(U, W, coef, dt, remap_wall, dep_small, diag):
    """Advance the layer ``U`` by ``dt`` with the fluxes of ``upwind_fluxes`` in ``W``.

    Bed exchange per cell, as rates of thickness: ``W[W_SRC_IN]`` from the bed
    into the layer with small-bead part ``W[W_SRCC_IN]``, ``W[W_SRC_OUT]`` from
    the layer into the bed (its small-bead part is ``W_SRC_OUT * W_FINT``, Eq. 25,
    added as volume to ``dep_small`` for the bed). ``W[W_WALL_W]`` is the linear
    remap weight of the wall outflow (used when ``remap_wall``) and
    ``W[W_GG] = g (sin beta - mu cos beta)``. What clipping creates is added to
    ``diag`` (``DIAG_*`` slots).

    Three parts: the explicit update (vectorisable), the positivity clip (a
    vectorisable test; the scalar clip with its bookkeeping runs only in a step
    that needs it), the point-implicit friction (vectorisable, one division and
    one square root per cell).
    """
    delta, q, C = U[U_DELTA], U[U_Q], U[U_C]
    Fq, Fm, FA, fint = W[W_FQ], W[W_FM], W[W_FA], W[W_FINT]
    src_in, srcC_in, src_out = W[W_SRC_IN], W[W_SRCC_IN], W[W_SRC_OUT]
    wall_w, gG = W[W_WALL_W], W[W_GG]
    dx, cbd2, r, tiny = coef[COEF_DX], coef[COEF_CBD2], coef[COEF_SIZE_RATIO], coef[COEF_TINY]
    species = coef[COEF_SPECIES] != 0.0
    n = delta.shape[0]
    c = dt / dx
    wall_q = Fq[n - 1] if remap_wall else 0.0
    wall_A = FA[n - 1] if (remap_wall and species) else 0.0
    # 1. explicit part; delta may go negative here and is clipped in 2.
    #    (cell 0 peeled: nothing enters through the upper wall)
    dn = delta[0] - c * Fq[0] + dt * (src_in[0] - src_out[0] + wall_q * wall_w[0])
    delta[0] = dn
    q[0] = q[0] - c * Fm[0] + dt * gG[0] * max(dn, 0.0)
    for i in range(1, n):
        dn = delta[i] - c * (Fq[i] - Fq[i - 1]) + dt * (src_in[i] - src_out[i] + wall_q * wall_w[i])
        delta[i] = dn
        q[i] = q[i] - c * (Fm[i] - Fm[i - 1]) + dt * gG[i] * max(dn, 0.0)
    if species:
        out = src_out[0] * fint[0]
        dep_small[0] += out * dt * dx
        C[0] = C[0] - c * FA[0] + dt * (srcC_in[0] - out + wall_A * wall_w[0])
        for i in range(1, n):
            out = src_out[i] * fint[i]
            dep_small[i] += out * dt * dx
            C[i] = C[i] - c * (FA[i] - FA[i - 1]) + dt * (srcC_in[i] - out + wall_A * wall_w[i])
    # 2. positivity: delta >= 0, 0 <= C <= delta; what clipping creates is counted.
    #    Clipping is rare: a vectorisable test first, the scalar bookkeeping only if needed
    need = False
    for i in range(n):
        dn = delta[i]
        bad = (dn < 0.0) | ((q[i] < 0.0) & (dn > tiny))
        if species:
            bad = bad | (C[i] < 0.0) | (C[i] > dn)
        need |= bad
    vdef = 0.0
    sdef = 0.0
    nclip = 0
    if need:
        for i in range(n):
            dn = delta[i]
            if dn < 0.0:
                vdef -= dn * dx
                dn = 0.0
                delta[i] = 0.0
            if species:
                cn = C[i]
                if cn < 0.0:
                    # Eq. 25 asks for more small beads than the cell holds (a thin small
                    # layer, delta_m -> 0): what is missing is deposited as large beads
                    back = min(-cn, src_out[i] * fint[i] * dt)
                    dep_small[i] -= back * dx
                    cn += back
                    C[i] = cn
                if cn < 0.0:
                    sdef -= cn * dx
                    C[i] = 0.0
                elif cn > dn:
                    sdef -= (cn - dn) * dx
                    C[i] = dn
            if q[i] < 0.0 and dn > tiny:
                nclip += 1
    # 3. friction, point-implicit: q = qs - dt K q^2 with K = cbd2 / (delta^2 P)^2 from
    #    the new state (closure.implicit_friction: one division, no overflow)
    kq = 4.0 * dt * cbd2
    if species:
        for i in range(n):
            dn = delta[i]
            live = dn > tiny
            dd = dn if live else 1.0
            pd2, md3 = scaled_shape_factors(dd, C[i], r)
            qs = max(q[i], 0.0)
            qn = implicit_friction(qs, pd2, kq)
            q[i] = qn if live else 0.0
    else:
        P, M = shape_factors(coef[COEF_F_PURE], r)
        for i in range(n):
            dn = delta[i]
            live = dn > tiny
            dd = dn if live else 1.0
            pd2 = P * dd * dd
            qs = max(q[i], 0.0)
            qn = implicit_friction(qs, pd2, kq)
            q[i] = qn if live else 0.0
    diag[DIAG_VOLUME_DEFECT] += vdef
    diag[DIAG_SMALL_DEFECT] += sdef
    diag[DIAG_Q_CLIPPED] += nclip
    diag[DIAG_STEPS] += 1.0
