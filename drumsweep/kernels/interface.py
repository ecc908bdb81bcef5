"""The moving interface (Section 2.2): hinged surface segments and the bed they move.

The free surface is three straight segments: a fixed central one on
``|x| <= x_c`` at angle ``beta_c`` (the small beads' dynamic angle, as in the
static model) and an upper and a lower one hinged at ``x = -x_c`` and
``x = +x_c``. Each outer segment turns at ``omega_i`` towards its equilibrium
angle (Eq. 26: ``beta_A`` if its mean small-bead fraction exceeds ``f_c``,
else ``beta_B``; or, with ``interface_rule`` "smooth" or "hysteresis", the
angle of ``smooth_target`` or ``hysteresis_target``) and stops there; the
"proportional" rule turns towards the same angles at a rate that grows from 0
at f = f_c to omega_i at ``|f - f_c| = f_c_width`` (``turn_proportional``). In the surface frame (axis at the origin,
chord at ``y = -H``) a segment turned by ``phi = beta - beta_c`` is the line

    upper:  y = -H - (x + x_c) tan(phi_u),   x <= -x_c   (steeper: raised)
    lower:  y = -H - (x - x_c) tan(phi_l),   x >= +x_c   (steeper: lowered)

The bed is whatever lies below the surface, so a turning segment moves each
ring's feed or deposit point: ``crossings`` gives the new travel positions
(whole cells, rounded from the exact circle-line intersection) and the bed
module turns the change into cells added to or eroded from the bed. At
``H = 0`` the resulting exchange rate is the paper's Eq. 27,
``omega_eff = omega - |x - x_c| omega_i / sqrt(x^2 + H^2)`` for a segment
turning at ``omega_i`` (tests/test_moving.py checks it). The layer stays on
the chord's grid (thin-layer, small-angle approximation: the angles differ by
at most beta_B - beta_A, 4.3 degrees by default); only gravity sees the
segment angles.
"""

import math

from .closure import driving_acceleration
from .config import jit
from .layout import (
    COEF_BETA_C,
    COEF_DTHETA,
    COEF_GRAVITY,
    COEF_H,
    COEF_MU,
    COEF_X_C,
    RF_A_N,
    RF_B_N,
    RF_R_MID,
    RF_THETA_DEP0,
    RF_THETA_FEED0,
    RI_EXCHANGING,
    RI_M_CELLS,
    RI_T_DEP_N,
    RI_T_FEED_N,
    W_GG,
    W_SEG,
)


@jit
def _crossing_angle(radius, H, x_c, tan_phi, side):
    """Lab angle where a ring of radius ``radius`` crosses the turned segment: the upper
    one with ``side = -1.0``, the lower one with ``side = 1.0`` (a number, not a flag: a
    literal ``True`` and ``False`` would compile the kernel twice).

    Negating is exact, so either side rounds as its own formula would.
    """
    a = -tan_phi
    b = -H + (side * x_c) * tan_phi
    disc = radius * radius * (1.0 + a * a) - b * b
    x = (-a * b + side * math.sqrt(max(disc, 0.0))) / (1.0 + a * a)
    return math.atan2(a * x + b, x)


@jit
def crossings(phi_u, phi_l, RI, RF, coef, n_theta):
    """Travel positions of every ring's deposit and feed points for segment angles.

    ``phi_u``, ``phi_l`` are the turns of the upper and lower segments from the
    central angle [rad]; the positions are written rounded to whole cells to
    ``RI[RI_T_DEP_N]`` and ``RI[RI_T_FEED_N]`` and exactly (for
    ``bed_boundary="exact"``) to ``RF[RF_A_N]`` and ``RF[RF_B_N]``.
    ``RF[RF_THETA_DEP0]``/``RF[RF_THETA_FEED0]`` are the
    crossing angles with the flat chord; a ring whose crossing lies on the
    central segment (``sqrt(r^2 - H^2) <= x_c``) is not affected. Each ring
    keeps at least one cell and at most n_theta.
    """
    exchanging, m_cells = RI[RI_EXCHANGING], RI[RI_M_CELLS]
    t_dep_n, t_feed_n = RI[RI_T_DEP_N], RI[RI_T_FEED_N]
    a_n, b_n = RF[RF_A_N], RF[RF_B_N]
    r_mid, theta_dep0, theta_feed0 = RF[RF_R_MID], RF[RF_THETA_DEP0], RF[RF_THETA_FEED0]
    H, x_c, dtheta = coef[COEF_H], coef[COEF_X_C], coef[COEF_DTHETA]
    tu = math.tan(phi_u)
    tl = math.tan(phi_l)
    for j in range(r_mid.shape[0]):
        if exchanging[j] == 0:
            continue
        radius = r_mid[j]
        a0 = math.sqrt(max(radius * radius - H * H, 0.0))
        ud = 0.0  # the ends' moves from the chord's crossings [cells]
        uf = 0.0
        if a0 > x_c:
            if phi_l != 0.0:
                th = _crossing_angle(radius, H, x_c, tl, 1.0)
                d = theta_dep0[j] - th
                ud = ((d + math.pi) % (2.0 * math.pi) - math.pi) / dtheta
            if phi_u != 0.0:
                th = _crossing_angle(radius, H, x_c, tu, -1.0)
                d = theta_feed0[j] - th
                uf = ((d + math.pi) % (2.0 * math.pi) - math.pi) / dtheta
        td = int(round(ud))
        t_dep_n[j] = td
        t_feed_n[j] = min(max(m_cells[j] + int(round(uf)), td + 1), td + n_theta)
        a_n[j] = ud
        b_n[j] = min(max(m_cells[j] + uf, ud + 1.0), ud + n_theta)


@jit
def segment_fractions(delta, C, seg):
    """Volume-weighted mean small-bead fraction of the upper (seg -1) and lower (+1) segments."""
    du = 0.0
    cu = 0.0
    dl = 0.0
    cl = 0.0
    for i in range(delta.shape[0]):
        if seg[i] < 0:
            du += delta[i]
            cu += C[i]
        elif seg[i] > 0:
            dl += delta[i]
            cl += C[i]
    fu = cu / du if du > 0.0 else 0.0
    fl = cl / dl if dl > 0.0 else 0.0
    return fu, fl


@jit
def smooth_target(f_seg, f_c, width, beta_a, beta_b):
    """Equilibrium angle of the "smooth" rule: beta_B at f_c - width, beta_A at f_c + width.

    Between, the cubic smooth step ``s = t^2 (3 - 2 t)`` of ``t = (f_seg - f_c + width) /
    (2 width)``: the angle and its slope are continuous in ``f_seg``, and it is the
    midpoint ``(beta_A + beta_B) / 2`` at ``f_seg = f_c``.
    """
    t = (f_seg - f_c + width) / (2.0 * width)
    if t <= 0.0:
        return beta_b
    if t >= 1.0:
        return beta_a
    return beta_b + (beta_a - beta_b) * (t * t * (3.0 - 2.0 * t))


@jit
def hysteresis_target(previous, f_seg, f_c, width, beta_a, beta_b):
    """Equilibrium angle of the "hysteresis" rule: beta_A above f_c + width, beta_B below
    f_c - width, ``previous`` (the last target) in the band between."""
    if f_seg > f_c + width:
        return beta_a
    if f_seg < f_c - width:
        return beta_b
    return previous


@jit
def turn_proportional(beta, f_seg, f_c, width, beta_a, beta_b, dbeta_max):
    """The "proportional" rule over one bed interval: towards beta_B while the fraction is
    below f_c, towards beta_A while above, by ``dbeta_max`` times ``|f_c - f_seg| / width``
    (at most ``dbeta_max``: the rate omega_i), stopping on the angle."""
    excess = min(max((f_c - f_seg) / width, -1.0), 1.0)
    return turn_to(beta, beta_b if excess > 0.0 else beta_a, abs(excess) * dbeta_max)


@jit
def turn(beta, f_seg, f_c, beta_a, beta_b, dbeta_max):
    """Eq. 26 over one bed interval: move towards the equilibrium angle, stop on it."""
    target = beta_a if f_seg > f_c else beta_b
    return turn_to(beta, target, dbeta_max)


@jit
def turn_to(beta, target, dbeta_max):
    """Move ``beta`` towards ``target`` by at most ``dbeta_max``, stopping on it."""
    d = target - beta
    if d > dbeta_max:
        d = dbeta_max
    elif d < -dbeta_max:
        d = -dbeta_max
    return beta + d


@jit
def segment_gravity(beta_u, beta_l, W, coef):
    """``W[W_GG] = g (sin beta - mu cos beta)`` for each layer cell from its segment's angle."""
    grav, mu, beta_c = coef[COEF_GRAVITY], coef[COEF_MU], coef[COEF_BETA_C]
    seg, gG = W[W_SEG], W[W_GG]
    gu = driving_acceleration(grav, mu, beta_u)
    gc = driving_acceleration(grav, mu, beta_c)
    gl = driving_acceleration(grav, mu, beta_l)
    for i in range(seg.shape[0]):
        if seg[i] < 0:
            gG[i] = gu
        elif seg[i] > 0:
            gG[i] = gl
        else:
            gG[i] = gc
