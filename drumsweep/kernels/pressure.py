"""Hydrostatic pressure of the layer's deviation from its reference thickness (``layer_model="hydrostatic"``).

The paper's layer equations hold the free surface flat while the thickness
varies, so a locally thicker layer meets no restoring force; with the
kinematic-wave speed ``5/2 <v>`` above the largest characteristic speed
``2 <v>`` they grow roll waves (docs/model_notes.md, section 3). The
hydrostatic variant adds to the momentum equation the pressure gradient of the
surface's deviation ``eta = delta - delta_ref`` from the reference thickness,

    dq/dt + ... = ... - g cos(beta) delta_ref d(eta)/dx,

where ``delta_ref`` (``W[W_DREF]``) is the depth of the bed-layer interface
below the chord: a running mean of delta over ``tau`` (the bed follows the
layer by erosion and deposition, which takes time). In a steady state
``eta = 0`` and the term vanishes, so every steady result of the paper's model
holds unchanged; faster deviations travel as gravity waves of speed
``sqrt(g cos(beta) delta)``, and the subcharacteristic condition holds below a
Froude number of ``sqrt(12/11)`` (docs/model.md, "The hydrostatic layer").

The waves are about three times faster than the flow, so the term is taken
implicitly, after each explicit step of the paper's scheme, in two parts:

1. the mass flux of the explicit step's change of momentum, ``dt (q - q_old)``
   through each interior face (``q_old = W[W_QOLD]``, saved before the step): so
   that thickness moves with the new momentum, as in a semi-implicit scheme.
   Without it the correction below and the explicit upwinding of q (self-
   advection speed ``2 a <v>``, above the largest characteristic speed) feed
   a grid-scale oscillation (von Neumann factor 2.4 at kdx = pi, Courant 0.9);
   with it the combined step is stable (factor <= 1 for all k);
2. with ``kappa_{i+1/2} = dt^2 g cos(beta) delta_ref,{i+1/2} / dx^2`` the new
   deviation solves the tridiagonal system

       (1 + kappa_{i-1/2} + kappa_{i+1/2}) eta_i - kappa_{i-1/2} eta_{i-1} - kappa_{i+1/2} eta_{i+1} = eta*_i

   (backward Euler for the wave part: unconditionally stable, no new limit on
   the time step), closed at both walls; ``pressure_factor`` factorises it (it
   depends on dt and delta_ref only: once per bed interval). The thickness moved
   across face i+1/2 is ``G = kappa (eta_{i+1} - eta_i)`` (from cell i+1 into
   cell i when positive), and the face's flux changes by ``-G dx / dt``.

Both parts move thickness between neighbours (``_transfer``), so total and
small-bead volume are conserved to round-off; a small-bead thickness that a
transfer leaves below the smallest normal float (2.2e-308 m, a subnormal) is
set to 0, which changes the small-bead volume by less than 2.2e-308 m times dx
per cell and step: arithmetic on subnormals costs some hundred cycles, and the
lower end of the layer, where small beads deposit, otherwise keeps some ten
cells decaying through that range for thousands of steps (the paper's explicit
step on them doubled the cost of a step). Transfers out of a cell are
scaled down where they would exceed what it holds, so delta >= 0 and
0 <= C <= delta hold without clipping. Part 1 moves small beads in the
proportion of the donor's fluxes ``q_A / q`` (the same velocity profile),
part 2 in the donor's volume fraction ``C / delta``. An upslope transfer of
part 2 is capped at what stops the face's flux (the upwind schemes carry
downslope fluxes only), so mass and momentum stay consistent. A state with
``eta = 0`` and an unchanged momentum is left exactly as it is (but for
subnormal small-bead thicknesses, set to 0).
"""

from .config import jit
from .layout import (
    COEF_DX,
    COEF_GCOS,
    COEF_SPECIES,
    U_C,
    U_DELTA,
    U_Q,
    W_CP,
    W_DREF,
    W_ETA,
    W_FA,
    W_FQ,
    W_INV,
    W_KAP,
    W_QOLD,
    W_SBT,
    W_SUB,
)

#: relative change of dt below which ``pressure_factor``'s factorisation is kept (dt
#: computed as ``t_left / n_left`` changes by a few ulps between the steps of a bed
#: interval; a real change of the step is at least 1 / n_left)
DT_SAME = 1e-14
_BIG = 2.0 ** 500
_SMALL = 2.0 ** -500
_TINY = 2.0 ** -1022  # the smallest normal float


@jit(nrt=False)
def pressure_factor(W, coef, dt):
    """Factorise the pressure system for step ``dt`` from ``W[W_DREF]`` (rows W_KAP, W_CP,
    W_INV, W_SUB).

    A twisted factorisation: eliminated from the upper wall down and from the lower wall
    up at once, meeting in cell ``m = n // 2``, so that the factorisation and both
    sweeps of ``pressure_correction`` run two independent recurrences side by side.
    Cells ``i < m`` store the pivot ``inv_i`` and the factors of their upper
    neighbour in the forward sweep (``sub_i``) and of their lower one in the back
    substitution (``cp_i``); cells ``i > m`` the mirror image; cell ``m`` both
    neighbours' factors of the forward sweep (``sub_m``, ``cp_m``).
    """
    dref, kap, cp, inv, sub = W[W_DREF], W[W_KAP], W[W_CP], W[W_INV], W[W_SUB]
    n = dref.shape[0]
    dx = coef[COEF_DX]
    k0 = 0.5 * dt * dt * coef[COEF_GCOS] / (dx * dx)
    for i in range(n - 1):
        kap[i] = k0 * (dref[i] + dref[i + 1])
    kap[n - 1] = 0.0
    m = n // 2
    nb = n - 1 - m  # cells below m; m cells above it (nb or nb + 1)
    # the pivots as ratios of minors: from above d_i = P_i / P_{i-1} with
    # P_i = (1 + k_{i-1} + k_i) P_{i-1} - k_{i-1}^2 P_{i-2}, from below the same with the
    # trailing minors Q_i: a multiply and a subtraction per cell on each critical path,
    # the division beside it; P and Q grow (>= 1), rescaled by a power of 2 (exact)
    # before they overflow
    p1 = 1.0
    p2 = 0.0
    ka = 0.0  # kappa of the face above cell i
    q1 = 1.0
    q2 = 0.0
    kb = 0.0  # kappa of the face below cell k
    for j in range(m):
        i = j
        kp = kap[i]
        p = (1.0 + ka + kp) * p1 - (ka * ka) * p2
        x = p1 / p
        inv[i] = x
        sub[i] = ka * x
        cp[i] = -kp * x
        if p > _BIG:
            p *= _SMALL
            p1 *= _SMALL
        p2 = p1
        p1 = p
        ka = kp
        if j < nb:
            k = n - 1 - j
            ku = kap[k - 1]
            qq = (1.0 + ku + kb) * q1 - (kb * kb) * q2
            y = q1 / qq
            inv[k] = y
            sub[k] = kb * y
            cp[k] = -ku * y
            if qq > _BIG:
                qq *= _SMALL
                q1 *= _SMALL
            q2 = q1
            q1 = qq
            kb = ku
    # the meeting cell: both neighbours eliminated
    ku = kap[m - 1] if m > 0 else 0.0
    kd = kap[m]
    g = 1.0 + ku + kd
    if m > 0:
        g -= ku * ku * inv[m - 1]
    if m + 1 < n:
        g -= kd * kd * inv[m + 1]
    x = 1.0 / g
    inv[m] = x
    sub[m] = ku * x
    cp[m] = kd * x


@jit(nrt=False)
def _ratio(num, den):
    """``clip(num / den, 0, 1)``, 0 where ``den <= 0``."""
    live = den > 0.0
    return min(max((num if live else 0.0) / (den if live else 1.0), 0.0), 1.0) if live else 0.0


@jit(nrt=False)
def _transfer(delta, C, t, h, r, species, q, inv_c):
    """Move thickness ``t[i]`` across face i+1/2 (into cell i when positive, out of it
    when negative; ``t[n-1]`` must be 0), small beads in the donor's ratio ``r``
    (``q_A/q`` or ``C/delta``), large beads with the rest; limited so that no cell gives
    more small or large beads than it holds; a small-bead thickness left below the
    smallest normal float (2.2e-308 m) is set to 0 (module docstring). With
    ``inv_c > 0`` (part 2), takes the face flux change ``t / c`` off ``q`` (at most to 0);
    with ``inv_c == 0`` (part 1) leaves the new ``C/delta`` of a layer with small beads in
    ``r`` instead. (One argument for both: a literal ``False`` passed for a flag would
    compile a second copy of this kernel, about 3 s from an empty cache.)

    The limiter is rarely needed: a vectorisable test first, the scalar scaling only
    in a step that needs it (as the clip of ``layer.upwind_update``).
    """
    n = delta.shape[0]
    keep_ratio = species and inv_c == 0.0
    if species:
        for i in range(n - 1):
            g = t[i]
            h[i] = g * (r[i + 1] if g > 0.0 else r[i])
    else:
        for i in range(n - 1):
            h[i] = 0.0
    h[n - 1] = 0.0
    # outflows of each cell: all beads, small beads, large beads
    out = max(-t[0], 0.0)
    out_s = max(-h[0], 0.0)
    need = (out > delta[0]) | (out_s > C[0]) | (out - out_s > delta[0] - C[0])
    for i in range(1, n):
        out = max(-t[i], 0.0) + max(t[i - 1], 0.0)
        out_s = max(-h[i], 0.0) + max(h[i - 1], 0.0)
        need |= (out > delta[i]) | (out_s > C[i]) | (out - out_s > delta[i] - C[i])
    if need:
        for i in range(n):
            t_in = t[i - 1] if i > 0 else 0.0
            h_in = h[i - 1] if i > 0 else 0.0
            out = max(-t[i], 0.0) + max(t_in, 0.0)
            out_s = max(-h[i], 0.0) + max(h_in, 0.0)
            out_l = out - out_s
            d = max(delta[i], 0.0)
            cs = min(max(C[i], 0.0), d)
            # the smallest of the three limits, as the specification takes it (successive
            # tests of ``out_s * scale > cs`` round differently for subnormal cs)
            scale = 1.0
            if out > d:
                scale = d / out
            if out_s > cs:
                scale = min(scale, cs / out_s)
            if out_l > d - cs:
                scale = min(scale, (d - cs) / out_l)
            if scale < 1.0:
                if t[i] < 0.0:
                    t[i] *= scale
                    h[i] *= scale
                if i > 0 and t[i - 1] > 0.0:
                    t[i - 1] *= scale
                    h[i - 1] *= scale
    if species:
        d = max(delta[0] + t[0], 0.0)
        delta[0] = d
        cs = min(max(C[0] + h[0], 0.0), d)
        cs = cs if cs >= _TINY else 0.0
        C[0] = cs
        if keep_ratio:
            r[0] = _ratio(cs, d)
        for i in range(1, n):
            d = max(delta[i] + t[i] - t[i - 1], 0.0)
            delta[i] = d
            cs = min(max(C[i] + h[i] - h[i - 1], 0.0), d)
            cs = cs if cs >= _TINY else 0.0
            C[i] = cs
            if keep_ratio:
                r[i] = _ratio(cs, d)
    else:
        delta[0] = max(delta[0] + t[0], 0.0)
        for i in range(1, n):
            delta[i] = max(delta[i] + t[i] - t[i - 1], 0.0)
    if inv_c > 0.0:
        for i in range(n - 1):
            q[i] = max(q[i] - t[i] * inv_c, 0.0)


@jit(nrt=False)
def save_momentum(U, W):
    """Keep q before an explicit step (``W[W_QOLD]``) for ``pressure_correction``."""
    q, qold = U[U_Q], W[W_QOLD]
    for i in range(q.shape[0]):
        qold[i] = q[i]


@jit(nrt=False)
def pressure_correction(U, W, coef, dt):
    """The implicit pressure step of length ``dt`` after an explicit step (module docstring).

    Needs q before the explicit step in ``W[W_QOLD]`` (``save_momentum``) and
    ``pressure_factor`` for ``dt``; overwrites ``W[W_QOLD]`` (with the small-bead ratios
    of the transfers).
    """
    _correction(U, W, coef, dt, coef[COEF_SPECIES] != 0.0)


@jit(nrt=False)
def _correction(U, W, coef, dt, species):
    """``pressure_correction`` for a layer with (``species``) or without small beads."""
    delta, q, C = U[U_DELTA], U[U_Q], U[U_C]
    dref, kap, cp, inv, sub, qold = W[W_DREF], W[W_KAP], W[W_CP], W[W_INV], W[W_SUB], W[W_QOLD]
    t, h = W[W_ETA], W[W_SBT]  # thickness and small beads moved across the faces
    r = W[W_QOLD]  # the donors' small-bead ratios, once q_old is used
    n = delta.shape[0]
    c = dt / coef[COEF_DX]
    # 1. the mass flux of the explicit step's change of momentum (interior faces)
    for i in range(n - 1):
        t[i] = -c * (q[i] - qold[i])
    t[n - 1] = 0.0
    if species:
        FA, Fq = W[W_FA], W[W_FQ]
        for i in range(n):
            r[i] = _ratio(FA[i], Fq[i])
    _transfer(delta, C, t, h, r, species, q, 0.0)  # r: C / delta after it
    # 2. the pressure: solve for eta, the forward sweep from both walls at once (no
    # division; one multiply-add per cell on each critical path) ...
    m = n // 2
    nb = n - 1 - m
    y = 0.0
    z = 0.0
    for j in range(nb):
        k = n - 1 - j
        y = (delta[j] - dref[j]) * inv[j] + sub[j] * y
        t[j] = y
        z = (delta[k] - dref[k]) * inv[k] + sub[k] * z
        t[k] = z
    if m > nb:
        i = m - 1
        y = (delta[i] - dref[i]) * inv[i] + sub[i] * y
        t[i] = y
    xm = ((delta[m] - dref[m]) * inv[m] + sub[m] * y) + cp[m] * z
    # ... and the back substitution from the meeting cell out, with the face transfers
    # G_{i+1/2} = kappa (eta_{i+1} - eta_i) as it goes
    # (an upslope transfer may stop a face's flux, not reverse it: the upwind schemes
    # carry downslope fluxes only, and a reversed flux set to 0 would leave the mass
    # moved and the momentum out of step)
    xt = xm  # eta of the cell below the upper part's next
    xb = xm  # eta of the cell above the lower part's next
    top = m - 1
    if m > nb:
        x = t[top] - cp[top] * xt
        t[top] = min(kap[top] * (xt - x), c * max(q[top], 0.0))
        xt = x
        top -= 1
    for j in range(nb):
        i = top - j
        x = t[i] - cp[i] * xt
        t[i] = min(kap[i] * (xt - x), c * max(q[i], 0.0))
        xt = x
        k = m + 1 + j
        x = t[k] - cp[k] * xb
        t[k - 1] = min(kap[k - 1] * (x - xb), c * max(q[k - 1], 0.0))
        xb = x
    t[n - 1] = 0.0
    # ... moved, small beads in the donor's C / delta, and the change of the face fluxes
    # they imply (>= 0 but for round-off)
    _transfer(delta, C, t, h, r, species, q, 1.0 / c)
