"""Compiled kernels against the slow NumPy specification in tests/naive.py."""

import copy

import numpy as np
import pytest
from naive import (
    NaiveInterface,
    naive_apply,
    naive_apply_exact,
    naive_crossings,
    naive_integrate,
    naive_plan,
    naive_plan_exact,
    naive_step,
)

from drumsweep import Params, make_scene
from drumsweep.kernels import layout
from drumsweep.kernels.layer import upwind_fluxes, upwind_update
from drumsweep.state import initial_state


def perturbed_state(scene, seed=0, **kw):
    st, _ = initial_state(Params(n_x=64, n_theta=320, **kw), make_scene(scene))
    st.integrate(40)  # leave the initial steady state: the streak/core is moving
    rng = np.random.default_rng(seed)
    st.delta *= 1 + 0.05 * rng.standard_normal(st.delta.size)
    st.q *= 1 + 0.05 * rng.standard_normal(st.q.size)
    if st.scene.species:
        st.C[:] = np.clip(st.C * (1 + 0.05 * rng.standard_normal(st.C.size)), 0, st.delta)
    st.delta[-2] = 0.0  # an empty cell and a clipped one must agree too
    return st


def assert_step_matches(st, diag0, ref):
    """The state, the deposit and the counted clipping of ``st`` after one compiled step
    (diagnostics ``diag0`` before it) equal the NumPy reference ``ref`` to 1e-12."""
    p = st.p
    dn, qn, cn, dep, vdef, sdef = ref[:6]
    np.testing.assert_allclose(st.delta, dn, rtol=1e-12, atol=1e-14 * p.R)
    np.testing.assert_allclose(st.q, qn, rtol=1e-12, atol=1e-14 * p.omega * p.R**2)
    if st.scene.species:
        np.testing.assert_allclose(st.C, cn, rtol=1e-12, atol=1e-14 * p.R)
        np.testing.assert_allclose(st.dep_small, dep, rtol=1e-12, atol=1e-20)
    assert st.diag[0] - diag0[0] == pytest.approx(vdef, rel=1e-12, abs=1e-20)
    assert st.diag[1] - diag0[1] == pytest.approx(sdef, rel=1e-12, abs=1e-20)


def set_sources(st, src_in, srcC_in, src_out):
    """Give the compiled step these exchange rates and an empty deposit."""
    st.src_in, st.srcC_in, st.src_out = src_in, srcC_in, src_out
    st.dep_small = 0.0


@pytest.mark.parametrize("scene", ["core_streak", "pure", "mixed"])
def test_one_step_matches_numpy(scene):
    st = perturbed_state(scene)
    p, g = st.p, st.geom
    sc = st.scene
    dt = 0.5 * g.dx / max(1e-30, upwind_fluxes(st.U, st.W, st.coef))
    rng = np.random.default_rng(1)
    # exchange in both directions on both halves, as the moving interface produces
    src_in = st.src_in + 0.2 * rng.uniform(size=p.n_x) * st.src_in.max()
    src_out = st.src_out + 0.2 * rng.uniform(size=p.n_x) * st.src_out.max()
    srcC_in = src_in * rng.uniform(size=p.n_x)
    cbd2 = p.c_bagnold * p.d_small**2
    ref = naive_step(st.delta.copy(), st.q.copy(), st.C.copy(), dt, g.dx, src_in, srcC_in, src_out,
                     st.wall_w, st.gG, cbd2, p.size_ratio, p.delta_m * p.R, 1e-10 * p.R,
                     sc.species, sc.f_pure)
    diag0 = st.diag.copy()
    set_sources(st, src_in, srcC_in, src_out)
    upwind_update(st.U, st.W, st.coef, dt, True, st.dep_small, st.diag)
    assert_step_matches(st, diag0, ref)


@pytest.mark.parametrize("policy", ["cfl", "fixed"])
def test_time_loop_with_bed_matches_numpy(policy):
    st = perturbed_state("core_streak", dt_policy=policy)
    twin = copy.deepcopy(st)
    steps_before = st.diag[2]
    st.integrate(24)
    steps, _ = naive_integrate(twin, 24)
    assert st.diag[2] - steps_before == steps  # same time-step plan
    np.testing.assert_allclose(st.delta, twin.delta, rtol=1e-11, atol=1e-13 * st.p.R)
    np.testing.assert_allclose(st.q, twin.q, rtol=1e-11, atol=1e-13 * st.p.omega * st.p.R**2)
    np.testing.assert_allclose(st.C, twin.C, rtol=1e-11, atol=1e-13 * st.p.R)
    np.testing.assert_array_equal(np.isnan(st.bed), np.isnan(twin.bed))
    np.testing.assert_allclose(np.nan_to_num(st.bed), np.nan_to_num(twin.bed), rtol=0, atol=1e-11)
    assert steps >= 24


def assert_states_match(st, twin):
    """Layer, bed and bed ends of two states agree (the compiled run and its NumPy twin)."""
    p = st.p
    np.testing.assert_allclose(st.delta, twin.delta, rtol=1e-12, atol=1e-14 * p.R)
    np.testing.assert_allclose(st.q, twin.q, rtol=1e-12, atol=1e-14 * p.omega * p.R**2)
    np.testing.assert_allclose(st.C, twin.C, rtol=1e-12, atol=1e-14 * p.R)
    np.testing.assert_array_equal(st.t_dep, twin.t_dep)
    np.testing.assert_array_equal(st.t_feed, twin.t_feed)
    np.testing.assert_array_equal(np.isnan(st.bed), np.isnan(twin.bed))
    np.testing.assert_allclose(np.nan_to_num(st.bed), np.nan_to_num(twin.bed), rtol=0, atol=1e-12)


MOVING_CASES = [
    ("switch", "track", "paper"), ("switch", "track", "hydrostatic"),
    ("switch", 0.41, "paper"), ("switch", (0.43, 0.40, 0.38), "hydrostatic"),
    ("smooth", "track", "paper"), ("hysteresis", "track", "hydrostatic"),
    ("proportional", "track", "paper"), ("proportional", 0.43, "hydrostatic"),
]
BOUNDARIES = [(*case, "cells") for case in MOVING_CASES] + [
    ("switch", "track", "paper", "exact"), ("proportional", "track", "hydrostatic", "exact"),
]


@pytest.mark.parametrize("rule,f_c,layer_model,bed_boundary", BOUNDARIES)
def test_moving_interface_matches_numpy(rule, f_c, layer_model, bed_boundary):
    """250 bed intervals (about 2 rev, several hundred layer steps) of the moving interface
    against its NumPy specification: segment fractions, f_c in each form, the angles each
    rule gives, the bed ends they move and the cells added and eroded at both ends, with
    the paper's and the hydrostatic layer, bed ends in whole cells and exact. The segments
    turn fast (omega_i = 0.5 omega) on a coarse grid (test_exchange_matches_numpy and
    test_exact_exchange_matches_numpy cover every kind of exchange one interval can make)."""
    p = Params(n_x=64, n_theta=128, model="moving", interface_rule=rule, f_c=f_c,
               f_c_width=0.01, omega_i_ratio=0.5, layer_model=layer_model,
               bed_boundary=bed_boundary)
    st, _ = initial_state(p, make_scene("core_streak"))
    twin = copy.deepcopy(st)
    iface = NaiveInterface(twin)
    k = layout
    angles, fractions, exchanged = [], [], []
    for _ in range(25):
        st.integrate(10)
        exchanged += naive_integrate(twin, 10, iface)[1]
        angles.append((st.iface[k.I_BETA_U], st.iface[k.I_BETA_L], *iface.beta))
        fractions.append((st.iface[k.I_F_U], st.iface[k.I_F_L], st.iface[k.I_FC],
                          iface.f_u, iface.f_l, iface.f_c))
    angles, fractions = np.array(angles), np.array(fractions)
    np.testing.assert_allclose(angles[:, :2], angles[:, 2:], rtol=0, atol=1e-12)
    np.testing.assert_allclose(fractions[:, :3], fractions[:, 3:], rtol=0, atol=1e-12)
    assert_states_match(st, twin)
    np.testing.assert_allclose(st.RF[layout.RF_A], twin.RF[layout.RF_A], rtol=0, atol=1e-10)
    np.testing.assert_allclose(st.RF[layout.RF_B], twin.RF[layout.RF_B], rtol=0, atol=1e-10)
    assert st.diag[layout.DIAG_STEPS] > 300
    ex = st.geom.exchanging
    k_feed = np.array([e[0] for e in exchanged])[:, ex]
    k_dep = np.array([e[1] for e in exchanged])[:, ex]
    if bed_boundary == "cells":  # the ends moved
        assert (k_feed != 1).any() and (k_dep != 1).any()
    else:  # parts of cells
        assert ((k_feed % 1 > 0.01) & (k_feed % 1 < 0.99)).any()
        assert ((k_dep % 1 > 0.01) & (k_dep % 1 < 0.99)).any()
        # the bed's running small-bead sum is its content, partly filled end cells in part
        assert st.diag[layout.DIAG_BED_SMALL] + st.diag[layout.DIAG_BED_SMALL_C] == (
            pytest.approx(st.bed_small_exact(), rel=1e-12))


@pytest.mark.parametrize("seed", range(4))
def test_exchange_matches_numpy(seed):
    """``plan_exchange`` and ``apply_exchange`` for bed ends that move by up to three cells
    either way in one interval (cells added at the feed end and filled by the layer, the
    newest cells eroded at the deposit end, several cells leaving or deposited at once)
    against naive_plan and naive_apply: the layer's sources and the bed after the update."""
    from drumsweep.kernels.bed import apply_exchange, plan_exchange

    st = perturbed_state("core_streak", seed=seed)
    g, p = st.geom, st.p
    rng = np.random.default_rng(seed)
    ex = g.exchanging
    RI = st.RI
    RI[layout.RI_T_DEP_N] = st.t_dep + np.where(ex, rng.integers(-2, 4, g.n_rings), 0)
    RI[layout.RI_T_FEED_N] = np.maximum(
        st.t_feed + np.where(ex, rng.integers(-2, 4, g.n_rings), 0), RI[layout.RI_T_DEP_N] + 1)
    t_dep_n, t_feed_n = RI[layout.RI_T_DEP_N].copy(), RI[layout.RI_T_FEED_N].copy()
    k = t_feed_n - st.t_feed, t_dep_n - st.t_dep
    assert (k[0] > 1).any() and (k[0] < 0).any() and (k[1] > 1).any() and (k[1] < 0).any()
    bed = st.bed.copy()
    t_bed = g.dtheta / p.omega
    ref = naive_plan(bed, st.s, st.t_dep.copy(), st.t_feed.copy(), t_dep_n, t_feed_n, ex,
                     g.w_cell, g.w_ring, g.w, g.dtheta, t_bed, g.dx, p.n_x)
    plan_exchange(st.bed, st.s, st.RI, st.RF, st.CPL, st.cw, st.W, st.coef)
    for got, want in zip((st.src_in, st.srcC_in, st.src_out), ref[:3]):
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=0)
    # the layer's small-bead deposit of the interval: any composition below the sources
    st.dep_small = st.src_out * t_bed * g.dx * rng.uniform(0, 1, p.n_x)
    t_dep, t_feed = st.t_dep.copy(), st.t_feed.copy()
    change = naive_apply(bed, st.s, t_dep, t_feed, t_dep_n, t_feed_n, ex, g.cell_area,
                         g.w_cell, g.w_ring, g.w, g.dtheta, t_bed, g.dx, ref[3], ref[4],
                         st.src_out.copy(), st.dep_small.copy())
    small0 = st.diag[layout.DIAG_BED_SMALL]
    apply_exchange(st.bed, st.s, st.RI, st.RF, st.CPL, st.cw, st.W, st.coef, st.diag)
    np.testing.assert_array_equal(np.isnan(st.bed), np.isnan(bed))
    np.testing.assert_allclose(np.nan_to_num(st.bed), np.nan_to_num(bed), rtol=0, atol=1e-13)
    np.testing.assert_array_equal(st.t_dep, t_dep)
    np.testing.assert_array_equal(st.t_feed, t_feed)
    assert st.diag[layout.DIAG_BED_SMALL] - small0 == pytest.approx(change, rel=1e-10)


@pytest.mark.parametrize("seed", range(3))
def test_crossings_match_their_definition(seed):
    """``interface.crossings`` (a circle-line intersection in slope form) against the
    crossing by distance along the segment from its hinge, for random turns of both
    segments, at a fill below, at and above one half."""
    from drumsweep.kernels.interface import crossings

    rng = np.random.default_rng(seed)
    for fill in (0.35, 0.5, 0.65):
        st, _ = initial_state(Params(fill=fill, n_x=64, n_theta=256, model="moving"),
                              make_scene("core"))
        for _ in range(20):
            phi_u, phi_l = rng.uniform(-0.1, 0.1, 2) * (rng.random(2) > 0.2)
            crossings(phi_u, phi_l, st.RI, st.RF, st.coef, st.p.n_theta)
            t_dep, t_feed, a, b = naive_crossings(phi_u, phi_l, st.geom, st.p.x_c * st.p.R)
            ex = st.geom.exchanging
            np.testing.assert_array_equal(st.RI[layout.RI_T_DEP_N][ex], t_dep[ex])
            np.testing.assert_array_equal(st.RI[layout.RI_T_FEED_N][ex], t_feed[ex])
            np.testing.assert_allclose(st.RF[layout.RF_A_N][ex], a[ex], rtol=0, atol=1e-9)
            np.testing.assert_allclose(st.RF[layout.RF_B_N][ex], b[ex], rtol=0, atol=1e-9)


@pytest.mark.parametrize("seed", range(4))
def test_exact_exchange_matches_numpy(seed):
    """``bed_boundary="exact"``: plan and apply for real bed ends that move by up to 2.5
    cells either way in one interval (parts of end cells leaving, eroded, deposited and
    added, mixed by volume with what an end cell holds) against naive_plan_exact and
    naive_apply_exact, over a few intervals so that partly filled cells are moved again."""
    from drumsweep.kernels.bed import apply_exchange, plan_exchange

    st = perturbed_state("core_streak", seed=seed, bed_boundary="exact")
    g, p = st.geom, st.p
    rng = np.random.default_rng(seed)
    ex = g.exchanging
    t_bed = g.dtheta / p.omega
    bed = st.bed.copy()
    ends = st.RF[layout.RF_A].copy(), st.RF[layout.RF_B].copy()
    shown = st.t_dep.copy(), st.t_feed.copy()
    for step in range(4):
        a_n = st.RF[layout.RF_A] + 1 + np.where(ex, rng.uniform(-1.5, 2.5, g.n_rings), -1)
        b_n = np.maximum(st.RF[layout.RF_B] + 1 + np.where(ex, rng.uniform(-1.5, 2.5, g.n_rings),
                                                           -1), a_n + 1)
        st.RF[layout.RF_A_N], st.RF[layout.RF_B_N] = a_n, b_n
        ref = naive_plan_exact(bed, st.s, *ends, a_n, b_n, ex, g.w_cell, g.w_ring, g.w, g.dtheta,
                               t_bed, g.dx, p.n_x)
        plan_exchange(st.bed, st.s, st.RI, st.RF, st.CPL, st.cw, st.W, st.coef)
        for got, want in zip((st.src_in, st.srcC_in, st.src_out), ref[:3]):
            np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-300)
        st.dep_small = st.src_out * t_bed * g.dx * rng.uniform(0, 1, p.n_x)
        change = naive_apply_exact(bed, st.s, ends, (a_n.copy(), b_n.copy()), shown, ex,
                                   g.cell_area, g.w_cell, g.w_ring, g.w, g.dtheta, t_bed, g.dx,
                                   ref[3], ref[4], st.src_out.copy(), st.dep_small.copy())
        small0 = st.diag[layout.DIAG_BED_SMALL] + st.diag[layout.DIAG_BED_SMALL_C]
        apply_exchange(st.bed, st.s, st.RI, st.RF, st.CPL, st.cw, st.W, st.coef, st.diag)
        st.s += 1
        np.testing.assert_array_equal(np.isnan(st.bed), np.isnan(bed))
        np.testing.assert_allclose(np.nan_to_num(st.bed), np.nan_to_num(bed), rtol=0, atol=1e-13)
        np.testing.assert_array_equal(st.t_dep, shown[0])
        np.testing.assert_array_equal(st.t_feed, shown[1])
        small = st.diag[layout.DIAG_BED_SMALL] + st.diag[layout.DIAG_BED_SMALL_C]
        assert small - small0 == pytest.approx(change, rel=1e-9)
        assert small == pytest.approx(st.bed_small_exact(), rel=1e-12)


def _image_spec(bed, s, t_dep, t_feed, p_dep, out_ring):
    """The bed image by its definition: column p shows travel position
    ``(p_dep - 1 - p) mod n``, taken into [t_dep, t_feed) where a representative lies
    there, stored in column ``(s - t) mod n`` (NaN: no bed)."""
    n = bed.shape[1]
    img = np.full((len(out_ring), n), np.nan)
    for k, j in enumerate(out_ring):
        if j < 0:
            continue
        for p in range(n):
            t = (p_dep[j] - 1 - p) % n
            if t < t_dep[j]:
                t += n
            if t >= t_feed[j]:
                t -= n
            if t_dep[j] <= t < t_feed[j]:
                img[k, p] = bed[j, (s - t) % n]
    return img


@pytest.mark.parametrize("seed", range(4))
def test_bed_image_and_small_volume_match_their_definition(seed):
    """``bed_image`` and ``bed_small_volume`` step their column indices by hand instead of
    an integer modulo per cell: the same image and, summed in the same order, the same
    float (bitwise) as the definition, for rings whose bed starts before travel position
    0, ends past n_theta, is empty or full, at any s."""
    from drumsweep.kernels.bed import bed_image, bed_small_volume
    from drumsweep.kernels.layout import N_RF, N_RI, RF_CELL_AREA, RI_P_DEP, RI_T_DEP, RI_T_FEED

    rng = np.random.default_rng(seed)
    n_rings, n = 12, 37
    bed = rng.uniform(size=(n_rings, n))
    RI = np.zeros((N_RI, n_rings), dtype=np.int64)
    RF = np.zeros((N_RF, n_rings))
    lo = rng.integers(-n // 2, n // 2, size=n_rings)
    length = rng.integers(0, n + 1, size=n_rings)
    length[:2] = (0, n)  # an empty ring and a full one
    RI[RI_T_DEP], RI[RI_T_FEED] = lo, lo + length
    RI[RI_P_DEP] = rng.integers(0, n, size=n_rings)
    RF[RF_CELL_AREA] = rng.uniform(0.5, 2.0, size=n_rings)
    out_ring = np.array([-1, *rng.permutation(n_rings)[:8], 0, 1], dtype=np.int64)
    for s in (0, 5, n - 1, 10 * n + 3, int(rng.integers(0, 10**6))):
        img = np.empty((len(out_ring), n))
        bed_image(bed, s, RI, out_ring, img)
        np.testing.assert_array_equal(img, _image_spec(bed, s, RI[RI_T_DEP], RI[RI_T_FEED],
                                                       RI[RI_P_DEP], out_ring))
        total = 0.0
        for j in range(n_rings):
            acc = 0.0
            for t in range(RI[RI_T_DEP, j], RI[RI_T_FEED, j]):
                acc += bed[j, (s - t) % n]
            total += acc * RF[RF_CELL_AREA, j]
        assert bed_small_volume(bed, s, RI, RF) == total
