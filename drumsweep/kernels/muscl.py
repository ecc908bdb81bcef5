"""Second-order MUSCL update of the layer equations 28-30, with 2, 3 or 4 SSP Runge-Kutta stages.

Reconstruction. Per cell the kernel reconstructs linearly the thicknesses of
the two species ``C`` (small) and ``B = delta - C`` (large) and the mean
velocity ``v = q / delta``; a pure layer reconstructs ``delta`` and ``v``.
Every characteristic speed is positive (docs/model_notes.md, section 3), so the flux
through face i+1/2 is the closure flux of the right-face state of cell i: no
Riemann solver, and nothing enters at the upper wall. The slope of cell i is
the minmod of its two *upstream* differences, ``u_i - u_{i-1}`` and
``u_{i-1} - u_{i-2}`` (second order for smooth data), and the face value is
clipped at 0. Why:

- fully upwind stencil: a face depends on cells i-2..i only, like the
  equations (information travels downslope only). The usual MUSCL slope
  ``minmod(u_i - u_{i-1}, u_{i+1} - u_i)`` makes each face depend on the
  downstream cell; with it the steady pure layer never became steady at
  n_x >= 200 (relaxation residual 1e-3..1e-2, error growing with n_x). The
  layer equations without a pressure term violate the subcharacteristic
  condition (kinematic-wave speed 5/2 <v> > largest frozen speed 2 <v>):
  uniform flow is linearly unstable to roll waves (growth up to ~6 /s at the
  default parameters), only convectively, which upwind's diffusion and a
  strictly downstream stencil keep in check, but an upstream coupling turns
  into a self-sustained oscillation;
- ``C`` and ``B`` are conserved and each face value is at most 3/2 of its
  cell value (|minmod| <= u_i - u_{i-1} <= u_i), so the outflow of a cell is
  bounded by what it holds (below); ``C, B >= 0`` at faces gives
  ``delta >= 0`` and ``0 <= f <= 1`` there;
- ``v`` rather than ``q``: the face velocity stays bounded by the upstream
  velocities, whereas ``q_face / delta_face`` blows up where a face
  thickness is limited towards an empty neighbour. Conservation does not
  depend on what is reconstructed (fluxes are differenced).

Time step. A step of ``s`` stages (``schemes.STAGES``: scheme "muscl" 2, "muscl3" 3,
"muscl4" 4) is the SSP Runge-Kutta scheme of second order SSPRK(s,2): s
forward-Euler steps ``E_h`` of ``h = dt / (s - 1)`` one after the other, then
``U^{n+1} = (U + (s - 1) E_h^s(U)) / s``; with s = 2 it is Heun's
``U^{n+1} = (U + E(E(U))) / 2``. Its SSP coefficient is s - 1: it keeps every
bound a forward-Euler step of ``s - 1`` times its length keeps.

Positivity (transport). The outflow of cell i in a forward-Euler step is
``dt/dx * s * u_face <= 3/2 dt/dx * s * u_i`` with s the species' mean speed at
the face (u_A/2 for the small beads, u_A + u_B/2 for the large ones), so
``u_i^{n+1} >= 0`` when ``s dt/dx <= 2/3``. Both speeds are below the
driver's largest wave speed ``lam`` (small at most lam/2, large at most
0.994 lam over f for r in [1/3, 2/3]; a pure layer moves at lam/2), so a
Courant number ``lam h / dx <= 2/3`` of each stage keeps C, B and delta
non-negative, and the convex combination keeps the bound: Courant numbers
``lam dt / dx`` up to 2/3, 4/3 and 2 for 2, 3 and 4 stages. The bed sink
``src_out`` can still empty a cell (as with upwind); the clip of
``upwind_update`` with its bookkeeping covers that.

Stability. In smooth regions the scheme is the linear second-order upwind
scheme, whose von Neumann limit is 0.500 with 2 stages, 0.965 with 3 and 1.372
with 4 (largest Courant number with |G| <= 1 at every wavenumber); below the
positivity bounds, so ``schemes.CFL_MAX`` is 0.5, 0.95 and 1.35, enforced by the driver
and by ``Params``. Per unit of time that is 4.0, 3.2 and 3.0 stages per Courant
number: the 4-stage scheme needs a quarter fewer flux evaluations than Heun's.

Each stage is ``upwind_update`` (the same sources, wall remap, clip with
bookkeeping and point-implicit friction) applied with the MUSCL face fluxes;
its defects and deposits are collected in scratch space and added with the
weight (s - 1) / s, so ``dep_small`` is what the layer actually lost to the
bed and the defects are the volume the combined step created.
"""

from .closure import interface_fraction, shape_factors
from .config import jit
from .layer import upwind_update
from .layout import (
    COEF_DELTA_M,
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
    W_C0,
    W_DELTA0,
    W_DEP,
    W_FA,
    W_FINT,
    W_FM,
    W_FQ,
    W_LARGE,
    W_Q0,
    W_SMALL,
    W_VEL,
)
from .pressure import pressure_correction, save_momentum


@jit
def _face(umm, um, u):
    """Right-face value of the last cell: upwind-limited linear reconstruction.

    The slope is minmod of the two upstream differences
    (``max(0, min(a, b)) + min(0, max(a, b))`` without branches), the face
    value clipped at 0; so ``0 <= face <= 3/2 u`` for u >= 0.
    """
    a = u - um
    b = um - umm
    return max(u + 0.5 * (max(0.0, min(a, b)) + min(0.0, max(a, b))), 0.0)


@jit
def _species_flux(cf, bf, vf, r, tiny):
    """(q, q_m, q_A) of a face state: small and large thickness, velocity."""
    df = cf + bf
    live = df > tiny
    f = min(cf / (df if live else 1.0), 1.0)
    P, M = shape_factors(f, r)
    inv_p = 1.0 / P
    qf = df * vf if live else 0.0
    return qf, qf * vf * M * inv_p * inv_p, 0.5 * f * f * qf * inv_p


@jit
def _species_faces(sm, lg, vel, Fq, Fm, FA, r, tiny):
    """Fluxes through faces 2+1/2 ... of the small, large and velocity rows.

    A kernel of its own with the rows as arguments, and cell j + 2 indexed from
    j = 0: in ``muscl_fluxes`` the rows are views of one 2-d array written and read
    at shifted indices in the same loop, which LLVM does not vectorise ("unsafe
    indirect dependence"); passed in, they get a run-time overlap check. Indices
    ``i - 2``, ``i - 1`` would each cost numba's negative-index wrap-around (a
    select per load that also stops vectorised loads); ``j``, ``j + 1`` provably
    do not wrap. Bit for bit the same operations either way.
    """
    for j in range(sm.shape[0] - 2):
        cf = _face(sm[j], sm[j + 1], sm[j + 2])
        bf = _face(lg[j], lg[j + 1], lg[j + 2])
        vf = _face(vel[j], vel[j + 1], vel[j + 2])
        Fq[j + 2], Fm[j + 2], FA[j + 2] = _species_flux(cf, bf, vf, r, tiny)


@jit
def _pure_faces(dl, vel, Fq, Fm, a, tiny):
    """``_species_faces`` for a one-component layer (``a = M / P^2``)."""
    for j in range(dl.shape[0] - 2):
        df = _face(dl[j], dl[j + 1], dl[j + 2])
        vf = _face(vel[j], vel[j + 1], vel[j + 2])
        qf = df * vf if df > tiny else 0.0
        Fq[j + 2] = qf
        Fm[j + 2] = qf * vf * a


@jit
def muscl_fluxes(U, W, coef):
    """Face fluxes of the MUSCL reconstruction of ``U`` into ``W[W_FQ]``, ``W[W_FM]``,
    ``W[W_FA]``; entry i is the flux through face i+1/2.

    The first two cells keep a zero slope (no upstream neighbours), so the
    upper end is first order; they are peeled off the vectorisable loop
    (``_species_faces``).
    ``fint`` (Eq. 25) uses the cell values: it is the composition the cell
    hands to the bed.
    """
    delta, q, C = U[U_DELTA], U[U_Q], U[U_C]
    Fq, Fm, FA, fint = W[W_FQ], W[W_FM], W[W_FA], W[W_FINT]
    vel, sm, lg = W[W_VEL], W[W_SMALL], W[W_LARGE]
    r, tiny, dm = coef[COEF_SIZE_RATIO], coef[COEF_TINY], coef[COEF_DELTA_M]
    species = coef[COEF_SPECIES] != 0.0
    n = delta.shape[0]
    for i in range(n):
        d = delta[i]
        live = d > tiny
        dd = d if live else 1.0
        vel[i] = q[i] / dd if live else 0.0
        Ci = max(C[i], 0.0)
        c = min(Ci, d) if species else d
        sm[i] = c if live else 0.0
        lg[i] = d - c if live else 0.0
        fint[i] = interface_fraction(d, min(Ci, dd), dd, live, dm)  # unused without species
    if species:
        for i in (0, 1):
            Fq[i], Fm[i], FA[i] = _species_flux(sm[i], lg[i], vel[i], r, tiny)
        _species_faces(sm, lg, vel, Fq, Fm, FA, r, tiny)
    else:
        P, M = shape_factors(coef[COEF_F_PURE], r)
        a = M / (P * P)
        for i in (0, 1):
            Fq[i] = sm[i] * vel[i]
            Fm[i] = Fq[i] * vel[i] * a
        _pure_faces(sm, vel, Fq, Fm, a, tiny)


@jit
def muscl_update(U, W, coef, dt, stages, remap_wall, pressure, dep_small, diag, stage_diag):
    """Advance the layer ``U`` by ``dt``: the SSP Runge-Kutta scheme of second order with
    ``stages`` stages, each an ``upwind_update`` with MUSCL fluxes.

    ``stages`` forward-Euler steps of ``h = dt / (stages - 1)`` one after the other,
    then the convex combination ``U^{n+1} = (U^n + (stages - 1) U^(stages)) / stages``
    (SSPRK(s,2) of Shu and Osher's family; 2 stages is Heun's method). So the step
    adds ``dt / stages`` times the sum of the stages' right-hand sides, and
    ``(stages - 1) / stages`` of each stage's defects and deposits (computed with
    step ``h``) go to ``diag`` and ``dep_small``; every clipped q of every stage goes
    to ``diag[DIAG_Q_CLIPPED]`` and one step is counted. Other arguments as
    ``upwind_update``, plus ``pressure`` (each stage ends with the implicit
    ``pressure.pressure_correction``, factorised for ``h``) and ``stage_diag``
    (scratch of the diagnostics' length); the MUSCL scratch rows of ``W`` are
    overwritten.
    """
    delta, q, C = U[U_DELTA], U[U_Q], U[U_C]
    n = delta.shape[0]
    d0 = W[W_DELTA0]
    q0 = W[W_Q0]
    c0 = W[W_C0]
    dep = W[W_DEP]
    for i in range(n):
        d0[i] = delta[i]
        q0[i] = q[i]
        c0[i] = C[i]
        dep[i] = 0.0
    stage_diag[DIAG_VOLUME_DEFECT] = 0.0
    stage_diag[DIAG_SMALL_DEFECT] = 0.0
    stage_diag[DIAG_Q_CLIPPED] = 0.0
    h = dt / (stages - 1)
    for stage in range(stages):
        muscl_fluxes(U, W, coef)
        if pressure:
            save_momentum(U, W)
        upwind_update(U, W, coef, h, remap_wall, dep, stage_diag)
        if pressure:
            pressure_correction(U, W, coef, h)
    # convex combination: stays within [0, delta] without another clip (with 2 stages
    # (d0 + delta) * 0.5, the rounding of Heun's 0.5 * (d0 + delta))
    inv_s = 1.0 / stages
    rest = stages - 1.0
    w = rest * inv_s
    for i in range(n):
        delta[i] = (d0[i] + rest * delta[i]) * inv_s
        q[i] = (q0[i] + rest * q[i]) * inv_s
    if coef[COEF_SPECIES] != 0.0:
        for i in range(n):
            C[i] = (c0[i] + rest * C[i]) * inv_s
            dep_small[i] += w * dep[i]
    diag[DIAG_VOLUME_DEFECT] += w * stage_diag[DIAG_VOLUME_DEFECT]
    diag[DIAG_SMALL_DEFECT] += w * stage_diag[DIAG_SMALL_DEFECT]
    diag[DIAG_Q_CLIPPED] += stage_diag[DIAG_Q_CLIPPED]
    diag[DIAG_STEPS] += 1.0
