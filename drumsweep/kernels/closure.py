"""Layer closure: two-layer linear velocity profile in the epsilon-free form.

With ``D = f + r (1 - f)`` and the surface velocity ``w = u_A + u_B``
(MODEL_NOTES section 2), the layer averages are ``<v> = w P / D`` (Eq. 15) and
``<v^2> = w^2 M / D^2`` (Eq. 19) with

    P(f) = f (1 - f/2) + r (1 - f)^2 / 2
    M(f) = f^2 (1 - 2 f / 3) + f r (1 - f)^2 + r^2 (1 - f)^3 / 3.

Eliminating ``w`` with ``q = delta <v>`` gives every flux in terms of the
conserved variables (delta, q, C = f delta):

    q_m = q^2 M / (delta P^2)                      (q_m = delta <v^2>)
    q_A = f^2 q / (2 P)                            (Eq. 22, q_A = C u_A / 2)
    tau/rho = -K q^2 - g delta mu cos(beta),  K = c d_A^2 / (delta^4 P^2)   (Eq. 20)
    u_A = q f / (delta P),  u_B = q r (1 - f) / (delta P)                    (Eq. 12)

Both branches of Eq. 20 are the same expression here, so f = 0 and f = 1 are
ordinary points and no switch parameter epsilon is needed. ``r`` is the size
ratio d_A / d_B and ``c`` the composite Bagnold coefficient.
"""

import math

from .config import jit


@jit
def shape_factors(f, r):
    """P(f) and M(f) of the module docstring."""
    g = 1.0 - f
    P = f * (1.0 - 0.5 * f) + 0.5 * r * g * g
    M = f * f * (1.0 - 2.0 * f / 3.0) + f * r * g * g + r * r * g * g * g / 3.0
    return P, M


@jit
def wave_factor(P, M):
    """Largest characteristic speed of (delta, q) divided by <v>.

    The flux Jacobian has eigenvalues ``<v> (a +- sqrt(a^2 - a))`` with
    ``a = <v^2>/<v>^2 = M / P^2 >= 1`` (MODEL_NOTES section 3); 2 for one component.
    """
    a = M / (P * P)
    disc = a * a - a
    if disc < 0.0:
        disc = 0.0
    return a + math.sqrt(disc)


@jit
def interface_fraction(delta, C, f, dm):
    """Small-bead fraction at the bed-layer interface, Eq. 25 (``dm`` = delta_m)."""
    if delta <= dm:
        return f
    if C >= dm:
        return 1.0 if C > 0.0 else 0.0
    return C / dm


@jit
def implicit_friction(qs, K, dt):
    """Solve ``q = qs - dt K q^2`` for q >= 0 in a form that cannot overflow.

    ``2 qs / (1 + sqrt(1 + 4 K dt qs))`` is the positive root; it tends to 0
    smoothly as K -> infinity (thin layer), where the textbook form
    ``(-1 + sqrt(...)) / (2 K dt)`` cancels catastrophically (MODEL_NOTES section 3).
    """
    if qs <= 0.0:
        return 0.0
    return 2.0 * qs / (1.0 + math.sqrt(1.0 + 4.0 * K * dt * qs))
