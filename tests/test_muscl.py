"""The MUSCL / SSP Runge-Kutta layer schemes: against their NumPy specification, positivity,
conservation and observed order of convergence."""

import numpy as np
import pytest
from naive_muscl import naive_muscl_step
from reference import steady_profile
from test_kernels_vs_naive import assert_step_matches, perturbed_state, set_sources

from drumsweep import Params, make_scene, run
from drumsweep.kernels.layer import upwind_fluxes
from drumsweep.kernels.layout import N_DIAG, SCHEME_IDS
from drumsweep.kernels.muscl import muscl_update
from drumsweep.kernels.schemes import CFL_MAX, STAGES
from drumsweep.state import initial_state

#: the MUSCL schemes: name -> (Runge-Kutta stages, largest Courant number)
MUSCL = {s: (STAGES[i], CFL_MAX[i]) for s, i in SCHEME_IDS.items() if s != "upwind"}


def courant_dt(st, cfl):
    lam = upwind_fluxes(st.U, st.W, st.coef)
    return cfl * st.geom.dx / max(lam, 1e-30)


def step(st, dt, src_in, srcC_in, src_out, remap_wall=True, stages=2):
    """One compiled MUSCL step with these exchange rates (the deposit is added to)."""
    st.src_in, st.srcC_in, st.src_out = src_in, srcC_in, src_out
    muscl_update(st.U, st.W, st.coef, dt, stages, remap_wall, False, st.dep_small, st.diag,
                 np.zeros(N_DIAG))


@pytest.mark.parametrize("scheme", MUSCL)
@pytest.mark.parametrize("scene", ["core_streak", "pure", "mixed"])
def test_one_step_matches_numpy(scene, scheme):
    stages, cfl = MUSCL[scheme]
    st = perturbed_state(scene, scheme=scheme, cfl=cfl)
    p, g, sc = st.p, st.geom, st.scene
    dt = courant_dt(st, cfl)
    rng = np.random.default_rng(1)
    src_in = st.src_in + 0.2 * rng.uniform(size=p.n_x) * st.src_in.max()
    src_out = st.src_out + 0.2 * rng.uniform(size=p.n_x) * st.src_out.max()
    srcC_in = src_in * rng.uniform(size=p.n_x)
    st.delta[5] = 1e-3 * st.delta[4]  # a sharp drop and an empty cell (set by perturbed_state)
    ref = naive_muscl_step(st.delta.copy(), st.q.copy(), st.C.copy(), dt, g.dx, src_in, srcC_in,
                           src_out, st.wall_w, st.gG, p.c_bagnold * p.d_small**2, p.size_ratio,
                           p.delta_m * p.R, 1e-10 * p.R, sc.species, sc.f_pure, stages=stages)
    diag0 = st.diag.copy()
    set_sources(st, src_in, srcC_in, src_out)
    step(st, dt, src_in, srcC_in, src_out, stages=stages)
    assert_step_matches(st, diag0, ref)
    assert st.diag[2] - diag0[2] == 1


def hard_start(n_x=128):
    """A nearly empty, fast layer with a sharp composition front."""
    st, _ = initial_state(Params(n_x=n_x, n_theta=320, scheme="muscl", cfl=0.5),
                          make_scene("core_streak"))
    x = st.geom.x / st.geom.L
    st.delta[:] = st.delta * np.where(np.abs(x + 0.3) < 0.1, 1.0, 1e-4)  # a thin film + a slug
    st.delta[::7] = 0.0  # empty cells scattered through it
    st.C[:] = np.where(x < -0.3, st.delta, 0.0)  # pure small beads behind a front
    st.q[:] = st.delta * 0.5 * st.p.omega * st.p.R * 4  # fast: Courant number set by the slug
    return st


@pytest.mark.parametrize("scheme", MUSCL)
def test_transport_keeps_positivity_without_clipping(scheme):
    # no bed exchange: the limited reconstruction and the convex Runge-Kutta combination
    # alone must keep delta >= 0 and 0 <= C <= delta at Courant numbers up to the limit
    stages, cfl = MUSCL[scheme]
    st = hard_start()
    zero = np.zeros(st.p.n_x)
    for k in range(400):
        step(st, courant_dt(st, cfl), zero, zero, zero, stages=stages)
        assert np.all(st.delta >= 0) and np.all(st.q >= 0)
        assert np.all(st.C >= 0) and np.all(st.C <= st.delta)
    assert st.diag[0] == 0.0 and st.diag[1] == 0.0  # nothing was clipped


def test_hard_start_with_bed_stays_positive_and_counts_its_clip():
    st = hard_start()
    v0 = st.layer_volume() + st.geom.bed_area()
    s0 = st.layer_small() + st.bed_small_exact()
    st.integrate(160)  # half a revolution, bed exchange on
    assert np.all(np.isfinite(st.delta)) and np.all(st.delta >= 0)
    assert np.all(st.C >= 0) and np.all(st.C <= st.delta)
    v1 = st.layer_volume() + st.geom.bed_area()
    s1 = st.layer_small() + st.bed_small_exact()
    assert abs(v1 - v0 - st.diag[0]) < 1e-12 * v0
    assert abs(s1 - s0 - st.diag[1]) < 1e-12 * s0


@pytest.mark.parametrize("scheme", MUSCL)
def test_conserved_to_round_off(scheme):
    p = Params(scheme=scheme)
    assert p.cfl == MUSCL[scheme][1]  # the scheme's limit is its default
    ds = run(p, "core_streak", 2.0, snapshot_every_rev=None, record_every_rev=0.05,
             progress=False)
    tv, sv = ds.total_volume.values, ds.small_volume.values
    assert np.max(np.abs(tv - tv[0] - ds.volume_defect.values)) / tv[0] < 1e-12
    assert np.max(np.abs(sv - sv[0] - ds.small_defect.values)) / sv[0] < 1e-12
    assert ds.attrs["max_cfl"] <= p.cfl + 1e-12


def test_second_order_on_the_steady_layer():
    # the singular upper end (delta ~ (L + x)^(2/5)) and the wall are excluded: |x| <= 0.8 L
    errs = []
    for n_x in (100, 200, 400):
        p = Params(n_x=n_x, scheme="muscl", cfl=0.5)
        ds = run(p, "pure", 0.05, progress=False)
        x = ds.x.values * p.R
        m = np.abs(x) <= 0.8 * ds.attrs["L_over_R"] * p.R
        ref = steady_profile(p, x[m])
        errs.append(np.linalg.norm(ds.delta.values[m] * p.R - ref) / np.linalg.norm(ref))
    order = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(order > 1.5), (errs, order)
    assert errs[1] < 3e-4  # 0.011 % at the default n_x (upwind: 0.29 %)


def test_cfl_above_the_limit_is_rejected():
    for scheme, (_, cfl) in MUSCL.items():
        with pytest.raises(ValueError, match=f"cfl <= {cfl:g}"):
            Params(scheme=scheme, cfl=cfl + 0.01)
    with pytest.raises(ValueError, match="cfl <= 1 with scheme='upwind'"):
        Params(cfl=1.1)
    Params(scheme="muscl", dt_policy="fixed")  # cfl unused; dt_fixed is checked per step
