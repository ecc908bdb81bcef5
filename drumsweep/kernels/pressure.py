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
small-bead volume are conserved to round-off; transfers out of a cell are
scaled down where they would exceed what it holds, so delta >= 0 and
0 <= C <= delta hold without clipping. Part 1 moves small beads in the
proportion of the donor's fluxes ``q_A / q`` (the same velocity profile),
part 2 in the donor's volume fraction ``C / delta``. An upslope transfer of
part 2 is capped at what stops the face's flux (the upwind schemes carry
downslope fluxes only), so mass and momentum stay consistent. A state with
``eta = 0`` and an unchanged momentum is left exactly as it is.
"""

from .config import jit
from .layout import (
    COEF_DX, COEF_GCOS, COEF_SPECIES, U_C, U_DELTA, U_Q, W_CP, W_DREF, W_ETA,
    W_FA, W_FQ, W_INV, W_KAP, W_QOLD, W_SBT, W_SUB,
)


@jit
def pressure_factor(W, coef, dt):
    """Factorise the pressure system for step ``dt`` from ``W[W_DREF]`` (rows W_KAP, W_CP,
    W_INV, W_SUB)."""
    dref, kap, cp, inv, sub = W[W_DREF], W[W_KAP], W[W_CP], W[W_INV], W[W_SUB]
    n = dref.shape[0]
    dx = coef[COEF_DX]
    k0 = 0.5 * dt * dt * coef[COEF_GCOS] / (dx * dx)
    for i in range(n - 1):
        kap[i] = k0 * (dref[i] + dref[i + 1])
    kap[n - 1] = 0.0
    km = 0.0
    prev_c = 0.0
    for i in range(n):
        kp = kap[i]
        x = 1.0 / (1.0 + km + kp + km * prev_c)
        inv[i] = x
        sub[i] = km * x  # the forward sweep is then y_i = sub_i y_{i-1} + inv_i rhs_i
        prev_c = -kp * x
        cp[i] = prev_c
        km = kp


@jit
def _transfer(U, W, coef, t, by_flux):
    """Move thickness ``t[i]`` across face i+1/2 (into cell i when positive, out of it
    when negative; ``t[n-1]`` must be 0), small beads in the donor's ``q_A/q``
    (``by_flux``) or ``C/delta``, large beads with the rest; limited so that no cell
    gives more small or large beads than it holds.

    The limiter is rarely needed: a vectorisable test first, the scalar scaling only
    in a step that needs it (as the clip of ``layer.upwind_update``).
    """
    delta, C = U[U_DELTA], U[U_C]
    Fq, FA, h = W[W_FQ], W[W_FA], W[W_SBT]
    n = delta.shape[0]
    species = coef[COEF_SPECIES] != 0.0
    if species:
        num_row, den_row = (FA, Fq) if by_flux else (C, delta)
        for i in range(n - 1):
            g = t[i]
            up = g > 0.0
            num = num_row[i + 1] if up else num_row[i]
            den = den_row[i + 1] if up else den_row[i]
            live = den > 0.0
            h[i] = g * min(max(num / (den if live else 1.0), 0.0), 1.0) if live else 0.0
    else:
        for i in range(n - 1):
            h[i] = 0.0
    h[n - 1] = 0.0
    # outflows of each cell: all beads, small beads, large beads
    need = False
    for i in range(n):
        t_in = t[i - 1] if i > 0 else 0.0
        h_in = h[i - 1] if i > 0 else 0.0
        out = max(-t[i], 0.0) + max(t_in, 0.0)
        out_s = max(-h[i], 0.0) + max(h_in, 0.0)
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
            scale = 1.0
            if out > d:
                scale = d / out
            if out_s * scale > cs:
                scale = cs / out_s
            if out_l * scale > d - cs:
                scale = (d - cs) / out_l
            if scale < 1.0:
                if t[i] < 0.0:
                    t[i] *= scale
                    h[i] *= scale
                if i > 0 and t[i - 1] > 0.0:
                    t[i - 1] *= scale
                    h[i - 1] *= scale
    delta[0] = max(delta[0] + t[0], 0.0)
    for i in range(1, n):
        delta[i] = max(delta[i] + t[i] - t[i - 1], 0.0)
    if species:
        C[0] = min(max(C[0] + h[0], 0.0), delta[0])
        for i in range(1, n):
            C[i] = min(max(C[i] + h[i] - h[i - 1], 0.0), delta[i])


@jit
def save_momentum(U, W):
    """Keep q before an explicit step (``W[W_QOLD]``) for ``pressure_correction``."""
    q, qold = U[U_Q], W[W_QOLD]
    for i in range(q.shape[0]):
        qold[i] = q[i]


@jit
def pressure_correction(U, W, coef, dt):
    """The implicit pressure step of length ``dt`` after an explicit step (module docstring).

    Needs ``save_momentum`` before the explicit step and ``pressure_factor`` for ``dt``.
    """
    delta, q = U[U_DELTA], U[U_Q]
    dref, kap, cp, inv, sub, qold = (W[W_DREF], W[W_KAP], W[W_CP], W[W_INV], W[W_SUB],
                                     W[W_QOLD])
    t = W[W_ETA]
    n = delta.shape[0]
    c = dt / coef[COEF_DX]
    # 1. the mass flux of the explicit step's change of momentum (interior faces)
    for i in range(n - 1):
        t[i] = -c * (q[i] - qold[i])
    t[n - 1] = 0.0
    _transfer(U, W, coef, t, True)
    # 2. the pressure: solve for eta (forward and back substitution, no division) ...
    for i in range(n):
        t[i] = (delta[i] - dref[i]) * inv[i]
    for i in range(1, n):  # one multiply-add per cell on the critical path
        t[i] += sub[i] * t[i - 1]
    for i in range(n - 2, -1, -1):
        t[i] -= cp[i] * t[i + 1]
    # ... the face transfers G_{i+1/2} = kappa (eta_{i+1} - eta_i) ...
    # (an upslope transfer may stop a face's flux, not reverse it: the upwind schemes
    # carry downslope fluxes only, and a reversed flux set to 0 would leave the mass
    # moved and the momentum out of step)
    for i in range(n - 1):
        t[i] = min(kap[i] * (t[i + 1] - t[i]), c * max(q[i], 0.0))
    t[n - 1] = 0.0
    _transfer(U, W, coef, t, False)
    # ... and the change of the face fluxes they imply (>= 0 but for round-off)
    inv_c = 1.0 / c
    for i in range(n - 1):
        q[i] = max(q[i] - t[i] * inv_c, 0.0)
