"""Closure (docs/model_notes.md, section 2) against the paper's formulas and direct integration."""

import numpy as np
import pytest
from numpy.polynomial.legendre import leggauss

from drumsweep.kernels.closure import (
    implicit_friction, interface_fraction, scaled_shape_factors, shape_factors, wave_factor,
)


def profile(y, f, r, delta, uA):
    """Eq. 9 with u_B from Eq. 12 (y in (-delta, 0))."""
    uB = uA * r * (1 - f) / f
    lower = uA * (y + delta) / (f * delta)
    upper = uA + uB * (1 + y / ((1 - f) * delta))
    return np.where(y < -(1 - f) * delta, lower, upper)


def gauss(fun, a, b, n=40):
    x, w = leggauss(n)
    xm = 0.5 * (b - a) * x + 0.5 * (a + b)
    return 0.5 * (b - a) * np.sum(w * fun(xm))


@pytest.mark.parametrize("f", [0.0, 1.0])
@pytest.mark.parametrize("r", [1 / 3, 2 / 3, 1.0])
def test_one_component_limits(f, r):
    # <v> = w/2 and <v^2> = w^2/3 for a single linear profile: with D = f + r(1-f),
    # P/D = 1/2 and M/D^2 = 1/3
    P, M = shape_factors(f, r)
    D = f + r * (1 - f)
    assert P / D == pytest.approx(0.5, abs=1e-15)
    assert M / D**2 == pytest.approx(1 / 3, abs=1e-15)
    assert wave_factor(P, M) == pytest.approx(2.0, abs=1e-12)


@pytest.mark.parametrize("seed", range(8))
def test_against_integrated_profile(seed):
    rng = np.random.default_rng(seed)
    f = rng.uniform(0.02, 0.98)
    r = rng.uniform(0.15, 1.0)
    delta, uA = 1.0, rng.uniform(0.5, 2.0)
    y_i = -(1 - f) * delta  # interface between the small (lower) and large layers
    v = lambda y: profile(y, f, r, delta, uA)  # noqa: E731
    mean_v = (gauss(v, -delta, y_i) + gauss(v, y_i, 0.0)) / delta
    mean_v2 = (gauss(lambda y: v(y) ** 2, -delta, y_i) + gauss(lambda y: v(y) ** 2, y_i, 0.0)) / delta
    qA = gauss(v, -delta, y_i)  # flux of the small beads (they fill the lower layer)
    P, M = shape_factors(f, r)
    D = f + r * (1 - f)
    w = uA * D / f  # surface velocity u_A + u_B
    assert w * P / D == pytest.approx(mean_v, rel=1e-12)  # Eq. 15
    assert w**2 * M / D**2 == pytest.approx(mean_v2, rel=1e-12)  # Eq. 19
    q = delta * mean_v
    assert f * f * q / (2 * P) == pytest.approx(qA, rel=1e-12)  # Eq. 22: q_A = C u_A / 2
    # Eq. 20: the shear rate at the base, u_A/(f delta), equals q/(delta^2 P): K q^2 form
    assert uA / (f * delta) == pytest.approx(q / (delta**2 * P), rel=1e-12)
    # both branches of Eq. 20 agree: d_A u_A/(f delta) = d_B u_B/((1-f) delta)
    uB = uA * r * (1 - f) / f
    assert r * uA / (f * delta) == pytest.approx(uB / ((1 - f) * delta), rel=1e-12)
    # the characteristic speeds of (delta, q): <v>(a +- sqrt(a^2-a)), a = <v^2>/<v>^2
    a = mean_v2 / mean_v**2
    assert wave_factor(P, M) == pytest.approx(a + np.sqrt(a * a - a), rel=1e-10)


def test_interface_fraction_eq25():
    dm = 0.01
    assert interface_fraction(0.1, 0.02, 0.1, True, dm) == 1.0  # f delta >= delta_m
    assert interface_fraction(0.1, 0.004, 0.1, True, dm) == pytest.approx(0.4)  # f delta / delta_m
    assert interface_fraction(0.008, 0.004, 0.008, True, dm) == 0.5  # delta <= delta_m: f
    assert interface_fraction(1e-12, 1e-13, 1.0, False, dm) == 0.0  # an empty cell
    assert interface_fraction(0.1, 0.0, 0.1, True, 0.0) == 0.0  # delta_m = 0 and no small beads


def test_implicit_friction_solves_and_never_overflows():
    # q = qs - dt K q^2 with K = kq / (4 dt S^2)
    for qs, S, kq in [(1e-3, 1e-5, 4e-6), (2.0, 1.0, 1e-7), (1e-4, 1e-25, 1e-8), (0.5, 1e-3, 0.0)]:
        q = implicit_friction(qs, S, kq)
        assert np.isfinite(q) and q >= 0
        assert q + kq / 4 * q * q / (S * S) == pytest.approx(qs, rel=1e-12)
    assert implicit_friction(0.0, 1e-3, 1.0) == 0.0
    # S -> 0 (delta -> 0, K -> infinity): q -> 0 without NaN
    assert implicit_friction(1e-3, 1e-160, 1.0) < 1e-150
    assert implicit_friction(1e-3, 0.0, 1.0) == 0.0


@pytest.mark.parametrize("r", [0.2, 1 / 3, 2 / 3, 0.95])
def test_scaled_shape_factors_match_shape_factors(r):
    """delta^2 P(C/delta) and delta^3 M(C/delta) without division, exact at f = 0 and 1."""
    for delta in (1e-12, 3e-3, 0.7):
        for f in (0.0, 1e-9, 0.2, 0.5, 0.9, 1.0):
            P, M = shape_factors(f, r)
            pd2, md3 = scaled_shape_factors(delta, f * delta, r)
            assert pd2 == pytest.approx(delta**2 * P, rel=1e-14)
            assert md3 == pytest.approx(delta**3 * M, rel=1e-14)
