"""First-order upwind (FTBS) update of the layer equations 28-30.

State per layer cell: thickness ``delta``, volume flux ``q`` and small-bead
thickness ``C = f delta``. Every characteristic speed is positive
(MODEL_NOTES section 3), so the flux through face i+1/2 is the flux of cell i
and nothing enters at the upper wall x = -L. One step is two passes:
``upwind_fluxes`` evaluates the closure on the old state, ``upwind_update``
applies flux differences, sources, the wall remap and the point-implicit
friction. The volume that positivity could not deliver is added to
``diag[DIAG_VOLUME_DEFECT]`` (created volume) and ``diag[DIAG_SMALL_DEFECT]``.
"""

from .closure import implicit_friction, interface_fraction, shape_factors, wave_factor
from .config import jit

# slots of the diagnostics array shared by the kernels
DIAG_VOLUME_DEFECT = 0  # volume created by clipping delta at 0 [m^2]
DIAG_SMALL_DEFECT = 1  # small-bead volume created by clipping C to [0, delta] [m^2]
DIAG_STEPS = 2  # number of layer steps taken
DIAG_MAX_CFL = 3  # largest Courant number seen
DIAG_STATUS = 4  # 0 ok, 1 CFL above 1 with a fixed step, 2 non-finite state
DIAG_STATUS_TIME = 5  # bed interval at which the status was set
DIAG_Q_CLIPPED = 6  # number of cell updates where q would have become negative
DIAG_BED_SMALL = 7  # running small-bead volume of the bed [m^2]
DIAG_BED_SMALL_C = 8  # compensation term of that running sum
N_DIAG = 9

STATUS_OK = 0
STATUS_CFL = 1
STATUS_NONFINITE = 2


@jit
def upwind_fluxes(delta, q, C, species, f_pure, r, dm, tiny, half, Fq, Fm, FA, fint):
    """Closure fluxes of every cell; returns the largest wave speed [m/s].

    ``fint`` (Eq. 25) is filled on the deposit half (cells >= ``half``) only.
    """
    n = delta.shape[0]
    lam_max = 0.0
    if species:
        for i in range(n):
            d = delta[i]
            if d > tiny:
                f = C[i] / d
                if f < 0.0:
                    f = 0.0
                elif f > 1.0:
                    f = 1.0
                P, M = shape_factors(f, r)
                qi = q[i]
                Fq[i] = qi
                Fm[i] = qi * qi * M / (d * P * P)
                FA[i] = f * f * qi / (2.0 * P)
                lam = qi / d * wave_factor(P, M)
                if lam > lam_max:
                    lam_max = lam
            else:
                f = 0.0
                Fq[i] = 0.0
                Fm[i] = 0.0
                FA[i] = 0.0
            if i >= half:
                fint[i] = interface_fraction(d, C[i], f, dm)
    else:
        P, M = shape_factors(f_pure, r)
        cm = M / (P * P)
        wf = wave_factor(P, M)
        for i in range(n):
            d = delta[i]
            if d > tiny:
                qi = q[i]
                Fq[i] = qi
                Fm[i] = qi * qi * cm / d
                lam = qi / d * wf
                if lam > lam_max:
                    lam_max = lam
            else:
                Fq[i] = 0.0
                Fm[i] = 0.0
    return lam_max


@jit
def upwind_update(
    delta, q, C, dt, dx, src, feedC, wall_w, gG, cbd2, species, f_pure, r, tiny, half,
    remap_wall, Fq, Fm, FA, fint, dep_small, diag,
):
    """Advance (delta, q, C) by ``dt`` with the fluxes of ``upwind_fluxes``.

    ``src[i]`` is the bed exchange rate of delta (``-omega x`` averaged over the
    cell), ``feedC[i]`` the small-bead feed rate on the upper half, ``wall_w[i]``
    the linear remap weight of the wall outflow (zero on the upper half) and
    ``gG[i] = g (sin beta - mu cos beta)``. ``dep_small`` accumulates the
    small-bead volume each deposit-side cell hands to the bed.
    """
    n = delta.shape[0]
    c = dt / dx
    wall_q = Fq[n - 1] if remap_wall else 0.0
    wall_A = FA[n - 1] if (remap_wall and species) else 0.0
    vdef = 0.0
    sdef = 0.0
    nclip = 0
    fq_in = 0.0
    fm_in = 0.0
    fa_in = 0.0
    k_pure = 0.0
    if not species:
        P, M = shape_factors(f_pure, r)
        k_pure = cbd2 / (P * P)
    for i in range(n):
        dn = delta[i] - c * (Fq[i] - fq_in) + dt * (src[i] + wall_q * wall_w[i])
        if dn < 0.0:
            vdef -= dn * dx
            dn = 0.0
        qs = q[i] - c * (Fm[i] - fm_in) + dt * gG[i] * dn
        if species:
            if i < half:
                sC = feedC[i]
            else:
                sC = src[i] * fint[i]
                dep_small[i] -= sC * dt * dx
            cn = C[i] - c * (FA[i] - fa_in) + dt * (sC + wall_A * wall_w[i])
            if cn < 0.0:
                sdef -= cn * dx
                cn = 0.0
            elif cn > dn:
                sdef -= (cn - dn) * dx
                cn = dn
            C[i] = cn
            fa_in = FA[i]
        if dn > tiny:
            if species:
                f = cn / dn
                P, M = shape_factors(f, r)
                K = cbd2 / (dn * dn * dn * dn * P * P)
            else:
                K = k_pure / (dn * dn * dn * dn)
            if qs < 0.0:
                nclip += 1
            qn = implicit_friction(qs, K, dt)
        else:
            qn = 0.0
        fq_in = Fq[i]
        fm_in = Fm[i]
        delta[i] = dn
        q[i] = qn
    diag[DIAG_VOLUME_DEFECT] += vdef
    diag[DIAG_SMALL_DEFECT] += sdef
    diag[DIAG_Q_CLIPPED] += nclip
    diag[DIAG_STEPS] += 1.0
