"""Independent references: the steady one-component layer (docs/model_notes.md, section 5).

With the steady mass balance ``q(x) = omega (L^2 - x^2) / 2`` the momentum
balance of a one-component layer,

    d/dx (4 q^2 / (3 delta)) = -4 c d^2 q^2 / delta^4 + g delta (sin b - mu cos b),

is an ODE for delta(x). It is integrated with scipy's Radau method at tight
tolerance from just below the upper end, started on the local-equilibrium
asymptote ``delta = (4 c d^2 q^2 / (g G))^(1/5)``, G = sin b - mu cos b.
Nothing here uses drumsweep's kernels.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp


def steady_profile(p, x_eval, component="small", start_frac=1e-6, rtol=1e-11, atol=1e-14):
    """delta(x) [m] of the steady one-component layer at positions ``x_eval`` [m].

    ``p`` is a ``drumsweep.Params``; the dynamic angle is beta_small (the static
    interface model uses it for every composition).
    """
    R, om = p.R, p.omega
    h = _surface_offset(p.fill)
    H = h * R
    L = math.sqrt(R * R - H * H)
    d = p.d_small if component == "small" else p.d_large
    beta = math.radians(p.beta_small_deg)
    G = p.g * (math.sin(beta) - p.mu * math.cos(beta))
    k = 4.0 * p.c_bagnold * d * d

    def q_of(x):
        return 0.5 * om * (L * L - x * x)

    def rhs(x, y):
        delta = y[0]
        q = q_of(x)
        dq = -om * x
        # d/dx(4 q^2/(3 delta)) = 8 q q'/(3 delta) - 4 q^2 delta'/(3 delta^2)
        src = -k * q * q / delta**4 + delta * G
        return [(8.0 * q * dq / (3.0 * delta) - src) * 3.0 * delta**2 / (4.0 * q * q)]

    x0 = -L * (1.0 - start_frac)
    d0 = (k * q_of(x0) ** 2 / G) ** 0.2
    x_eval = np.asarray(x_eval, dtype=float)
    x_end = float(x_eval.max())
    sol = solve_ivp(rhs, (x0, x_end), [d0], method="Radau", t_eval=np.sort(x_eval),
                    rtol=rtol, atol=atol)
    if not sol.success:
        raise RuntimeError(sol.message)
    order = np.argsort(x_eval)
    out = np.empty_like(x_eval)
    out[order] = sol.y[0]
    return out


def _surface_offset(fill):
    """H/R for a fill fraction (bisection; independent of drumsweep.geometry)."""
    lo, hi = -1.0, 1.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        frac = (math.acos(mid) - mid * math.sqrt(1 - mid * mid)) / math.pi
        lo, hi = (mid, hi) if frac > fill else (lo, mid)
    return 0.5 * (lo + hi)
