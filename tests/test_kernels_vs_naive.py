"""Compiled kernels against the slow NumPy specification in tests/naive.py."""

import copy

import numpy as np
import pytest
from naive import naive_integrate, naive_step

from drumsweep import Params, make_scene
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
    steps = naive_integrate(twin, 24)
    assert st.diag[2] - steps_before == steps  # same time-step plan
    np.testing.assert_allclose(st.delta, twin.delta, rtol=1e-11, atol=1e-13 * st.p.R)
    np.testing.assert_allclose(st.q, twin.q, rtol=1e-11, atol=1e-13 * st.p.omega * st.p.R**2)
    np.testing.assert_allclose(st.C, twin.C, rtol=1e-11, atol=1e-13 * st.p.R)
    np.testing.assert_array_equal(np.isnan(st.bed), np.isnan(twin.bed))
    np.testing.assert_allclose(np.nan_to_num(st.bed), np.nan_to_num(twin.bed), rtol=0, atol=1e-11)
    assert steps >= 24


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
