"""Layer closure: two-layer linear velocity profile in the epsilon-free form.

With ``D = f + r (1 - f)`` and the surface velocity ``w = u_A + u_B``
(docs/model_notes.md, section 2), the layer averages are ``<v> = w P / D`` (Eq. 15) and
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

THIRD = 1.0 / 3.0
TWO_THIRDS = 2.0 / 3.0


@jit
def driving_acceleration(g, mu, beta):
    """g (sin beta - mu cos beta): gravity along a surface at angle beta [rad] less its
    Coulomb friction (the terms of Eq. 20 without the Bagnold stress) [m/s^2]."""
    return g * (math.sin(beta) - mu * math.cos(beta))


def steady_thickness(c, d, q, P, drive):
    """The thickness of a steady layer of flux q, where the Bagnold stress K q^2 balances
    the driving acceleration: (c d^2 q^2 / (P^2 drive))^(1/5) (Eq. 20); arrays or numbers."""
    return (c * d**2 * q**2 / (P * P * drive)) ** 0.2


@jit
def shape_factors(f, r):
    """P(f) and M(f) of the module docstring (numbers or, through ``.py_func``, arrays)."""
    g = 1.0 - f
    P = f * (1.0 - 0.5 * f) + 0.5 * r * g * g
    M = f * f * (1.0 - TWO_THIRDS * f) + f * r * g * g + THIRD * r * r * g * g * g
    return P, M


@jit
def layer_velocities(q, delta, f, r, P):
    """u_A = q f / (delta P) and u_B = q r (1 - f) / (delta P) (Eq. 12) of a layer of
    thickness delta > 0, flux q and small-bead fraction f, with P = P(f)."""
    return q * f / (delta * P), q * r * (1.0 - f) / (delta * P)


@jit
def scaled_shape_factors(delta, C, r):
    """``delta^2 P(f)`` and ``delta^3 M(f)`` for ``f = C / delta``, without dividing.

    With ``B = delta - C`` both are sums of non-negative terms for 0 <= C <= delta,

        delta^2 P = C (delta - C/2) + r B^2 / 2
        delta^3 M = C^2 (delta - 2 C / 3) + r C B^2 + r^2 B^3 / 3,

    so they are exact to rounding at f = 0 and f = 1 and cost no division: the
    layer kernels need one division per cell for all their fluxes and one for
    the friction (divisions and square roots bound the kernels' speed).
    """
    b = delta - C
    pd2 = C * (delta - 0.5 * C) + 0.5 * r * b * b
    # the thirds as constants: ``x / 3.0`` would be a division per call (without
    # fastmath the compiler may not turn it into a multiplication)
    r2 = THIRD * r * r  # loop-invariant where this is inlined
    md3 = C * C * (delta - TWO_THIRDS * C) + r * C * b * b + r2 * b * b * b
    return pd2, md3


@jit
def wave_factor(P, M):
    """Largest characteristic speed of (delta, q) divided by <v>.

    The flux Jacobian has eigenvalues ``<v> (a +- sqrt(a^2 - a))`` with
    ``a = <v^2>/<v>^2 = M / P^2 >= 1`` (docs/model_notes.md, section 3); 2 for one component.
    """
    a = M / (P * P)
    disc = a * a - a
    if disc < 0.0:
        disc = 0.0
    return a + math.sqrt(disc)


@jit
def interface_fraction(delta, C, dd, live, dm):
    """Small-bead fraction at the bed-layer interface, Eq. 25 (``dm`` = delta_m).

    ``f = C / delta`` if the layer is no thicker than delta_m (0 in an empty cell,
    ``live`` false), else the fraction of the bottom delta_m that is small beads:
    1 when C >= delta_m (0 if there are none at all), C / delta_m below. ``dd`` is
    delta where ``live``, any positive number elsewhere. One division, by delta or
    by delta_m, whichever the cell needs (both are the same quotient as written
    out, so the result does not depend on the form); selects, not branches, so
    that a loop calling it vectorises.
    """
    thin = delta <= dm
    x = C / (dd if thin else dm)
    thick = 1.0 if C > 0.0 else 0.0
    return (x if live else 0.0) if thin else (x if C < dm else thick)


@jit
def implicit_friction(qs, S, kq):
    """Solve ``q = qs - (kq / 4) q^2 / S^2`` for q >= 0 in a form that cannot overflow.

    This is the point-implicit friction step ``q = qs - dt K q^2`` with
    ``K = c d_A^2 / S^2``, ``S = delta^2 P`` and ``kq = 4 dt c d_A^2``. The positive
    root ``2 qs S / (S + sqrt(S^2 + kq qs))`` needs one division, gives 0 for
    qs = 0 and tends to 0 smoothly as S -> 0 (thin layer), where the textbook
    form ``(-1 + sqrt(1 + 4 K dt qs)) / (2 K dt)`` cancels catastrophically and
    ``K`` itself overflows (docs/model_notes.md, section 3). ``qs`` must be >= 0.
    """
    return 2.0 * qs * S / (S + math.sqrt(S * S + kq * qs))
