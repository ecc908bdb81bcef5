"""Steady one-component layer: exact mass balance and the independent ODE reference."""

import numpy as np
import pytest
from reference import steady_profile

from drumsweep import Params, run


@pytest.fixture(scope="module", params=[0.3, 0.5, 0.7])
def steady(request):
    p = Params(fill=request.param)
    return p, run(p, "pure", 0.05)


def test_flux_follows_mass_balance(steady):
    # steady: dq/dx = -omega x with q(-L) = 0, so q = omega (L^2 - x^2)/2; upwind q_i is the
    # flux through the downstream face of cell i
    p, ds = steady
    L = ds.attrs["L_over_R"]
    x_face = ds.x.values + (ds.x.values[1] - ds.x.values[0]) / 2
    upper = x_face <= 0
    exact = 0.5 * (L**2 - x_face[upper] ** 2)
    np.testing.assert_allclose(ds.q.values[upper], exact, rtol=1e-9, atol=1e-12)


def test_midpoint_flux(steady):
    p, ds = steady
    H = ds.attrs["H_over_R"]
    assert abs(ds.q_mid.values[-1] - (1 - H**2) / 2) < 1e-3


def test_thickness_against_ode_reference(steady):
    p, ds = steady
    x = ds.x.values * p.R
    L = ds.attrs["L_over_R"] * p.R
    m = np.abs(x) <= 0.8 * L
    ref = steady_profile(p, x[m])
    err = np.abs(ds.delta.values[m] * p.R - ref) / ref
    assert err.max() < 0.01


def test_no_wall_flux_and_no_clipping(steady):
    p, ds = steady
    assert abs(ds.wall_flux.values[-1]) < 1e-6
    # the last cell's steady inflow equals its kinematic outflow: only round-off is clipped
    assert ds.volume_defect.values[-1] < 1e-12


def test_start_from_rest_reaches_steady_quickly():
    # Fig. 8: from rest on the steady thickness profile, steady within about 0.02 rev
    # a start from rest clips 3.5 % of the bead volume (docs/model.md, Positivity)
    ds = run(Params(), "pure", 0.1, start="rest", record_every_rev=0.00125, defect_tolerance=0.05)
    q = ds.q_mid
    assert q.values[0] == 0.0
    after = q.sel(rev=slice(0.05, None)).values
    assert np.all(np.abs(after - 0.5) < 5e-3)
    t_steady = float(q.rev[np.nonzero(np.abs(q.values - 0.5) > 0.01)[0][-1] + 1])
    assert t_steady < 0.05
