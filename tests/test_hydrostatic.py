"""The hydrostatic layer model (``layer_model="hydrostatic"``, drumsweep/kernels/pressure.py):
against its NumPy specification, well-balanced, conservative, the paper's steady state
unchanged, and a perturbed steady layer that decays instead of growing roll waves."""

import numpy as np
import pytest
from naive import naive_pressure

from drumsweep import Params, make_scene, run
from drumsweep.kernels import layout
from drumsweep.kernels.layer import upwind_fluxes
from drumsweep.kernels.layout import COEF_GCOS, W_DREF, W_FA, W_FQ, W_QOLD
from drumsweep.kernels.pressure import pressure_correction, pressure_factor, save_momentum
from drumsweep.state import initial_state


def developed_state(scene, **kw):
    st, _ = initial_state(Params(n_x=64, n_theta=320, layer_model="hydrostatic", **kw),
                          make_scene(scene))
    st.integrate(40)
    return st


@pytest.mark.parametrize("scene", ["core_streak", "pure"])
def test_pressure_step_matches_numpy(scene):
    st = developed_state(scene)
    rng = np.random.default_rng(3)
    # a rough deviation from the reference and a changed momentum, an empty cell
    st.delta *= 1 + 0.05 * rng.standard_normal(st.delta.size)
    st.delta[7] = 0.0
    if st.scene.species:
        st.C[:] = np.clip(st.C, 0, st.delta)
    dt = 0.9 * st.geom.dx / upwind_fluxes(st.U, st.W, st.coef)
    save_momentum(st.U, st.W)
    st.q *= 1 + 0.05 * rng.standard_normal(st.q.size)
    pressure_factor(st.W, st.coef, dt)
    W = st.W
    ref = naive_pressure(st.delta.copy(), st.q.copy(), st.C.copy(), W[W_QOLD].copy(),
                         W[W_DREF].copy(), W[W_FQ].copy(), W[W_FA].copy(), dt, st.geom.dx,
                         st.coef[COEF_GCOS], st.scene.species)
    pressure_correction(st.U, st.W, st.coef, dt)
    p = st.p
    np.testing.assert_allclose(st.delta, ref[0], rtol=1e-12, atol=1e-14 * p.R)
    np.testing.assert_allclose(st.q, ref[1], rtol=1e-12, atol=1e-14 * p.omega * p.R**2)
    if st.scene.species:
        np.testing.assert_allclose(st.C, ref[2], rtol=1e-12, atol=1e-14 * p.R)
    assert np.all(st.q >= 0)


@pytest.mark.parametrize("n", [2, 3, 4, 5, 200, 201, 1601])
@pytest.mark.parametrize("species", [True, False])
def test_pressure_step_matches_numpy_on_any_grid(n, species):
    """The twisted factorisation (even and odd cell counts, both halves meeting in cell
    n // 2), its rescaled minors (kappa up to ~100 over 200 cells and more would overflow
    them otherwise), steps long enough to be limited, empty cells and subnormal small-bead
    thicknesses (set to 0 by the step: none is left) against the dense NumPy solve."""
    rng = np.random.default_rng(n + 7 * species)
    dx, R = 0.01, 0.1
    for trial in range(10):
        U, W = np.zeros((layout.N_U, n)), np.zeros((layout.N_W, n))
        coef = np.zeros(layout.N_COEF)
        coef[layout.COEF_DX], coef[COEF_GCOS] = dx, 9.81 * rng.uniform(0.5, 1.0)
        coef[layout.COEF_SPECIES] = species
        delta = rng.uniform(0, 1e-2, n) * (rng.random(n) > 0.1)
        C = delta * rng.uniform(0, 1, n) * (rng.random(n) > 0.2)
        C[rng.random(n) < 0.1] = 1e-320
        U[layout.U_DELTA], U[layout.U_C] = delta, np.minimum(C, delta)
        U[layout.U_Q] = rng.uniform(0, 1e-3, n) * (delta > 0)
        W[W_DREF] = delta * rng.uniform(0.8, 1.2, n)
        W[W_FQ] = rng.uniform(0, 1e-3, n)
        W[W_FA] = W[W_FQ] * rng.uniform(0, 1, n)
        save_momentum(U, W)
        U[layout.U_Q] *= rng.uniform(0.9, 1.1, n)
        dt = 10 ** rng.uniform(-4, -0.5)
        pressure_factor(W, coef, dt)
        ref = naive_pressure(U[layout.U_DELTA].copy(), U[layout.U_Q].copy(), U[layout.U_C].copy(),
                             W[W_QOLD].copy(), W[W_DREF].copy(), W[W_FQ].copy(), W[W_FA].copy(),
                             dt, dx, coef[COEF_GCOS], species)
        pressure_correction(U, W, coef, dt)
        np.testing.assert_allclose(U[layout.U_DELTA], ref[0], rtol=1e-12, atol=1e-14 * R)
        np.testing.assert_allclose(U[layout.U_Q], ref[1], rtol=1e-12, atol=1e-14 * 1e-3)
        if species:
            np.testing.assert_allclose(U[layout.U_C], ref[2], rtol=1e-12, atol=1e-14 * R)
            assert not ((U[layout.U_C] > 0) & (U[layout.U_C] < 2.0 ** -1022)).any()


def test_kernels_without_reference_counting_cannot_allocate():
    """``jit(nrt=False)`` (the pressure kernels) compiles views without numba's reference
    counting; numba then refuses a kernel that allocates, which would otherwise leak."""
    from numba.core.errors import NumbaError

    from drumsweep.kernels.config import jit

    @jit(nrt=False)
    def row_sum(W, k):
        row = W[k]  # a view: fine
        s = 0.0
        for i in range(row.shape[0]):
            s += row[i]
        return s

    @jit(nrt=False)
    def allocates(W, k):
        tmp = W[k] * 2.0  # a new array
        return tmp[0]

    W = np.arange(12.0).reshape(3, 4)
    assert row_sum(W, 1) == 4 + 5 + 6 + 7
    with pytest.raises(NumbaError, match="NRT required but not enabled"):
        allocates(W, 1)
    from drumsweep.kernels import pressure

    for kernel in (pressure.pressure_factor, pressure.save_momentum, pressure.pressure_correction,
                   pressure._correction, pressure._transfer):
        assert kernel.targetoptions.get("_nrt") is False, kernel


def test_pressure_step_leaves_a_balanced_state_alone():
    st = developed_state("core_streak")
    st.W[W_DREF] = st.delta  # no deviation
    save_momentum(st.U, st.W)  # no change of momentum
    pressure_factor(st.W, st.coef, 1e-3)
    before = st.U.copy()
    pressure_correction(st.U, st.W, st.coef, 1e-3)
    np.testing.assert_array_equal(st.U, before)


def test_pressure_step_conserves_volume_and_small_beads():
    st = developed_state("core_streak")
    rng = np.random.default_rng(5)
    st.delta *= 1 + 0.2 * rng.standard_normal(st.delta.size).clip(-0.9, 2)
    st.C[:] = np.clip(st.C, 0, st.delta)
    save_momentum(st.U, st.W)
    st.q *= 1 + 0.3 * rng.standard_normal(st.q.size)
    v0, s0 = st.delta.sum(), st.C.sum()
    dt = 0.9 * st.geom.dx / upwind_fluxes(st.U, st.W, st.coef)
    pressure_factor(st.W, st.coef, 4 * dt)  # a long step: transfers large enough to be limited
    pressure_correction(st.U, st.W, st.coef, 4 * dt)
    assert abs(st.delta.sum() - v0) < 1e-13 * v0
    assert abs(st.C.sum() - s0) < 1e-13 * s0
    assert np.all(st.delta >= 0) and np.all(st.C >= 0) and np.all(st.C <= st.delta)


def test_steady_layer_is_the_papers():
    """The pressure acts on deviations from the running-mean thickness: a steady layer
    has none, so Fig. 7's profile (and the c_bagnold calibration on it) is unchanged."""
    paper = run(Params(), "pure", 0.2, progress=False)
    hydro = run(Params(layer_model="hydrostatic"), "pure", 0.2, progress=False)
    d0, d1 = paper.delta.values, hydro.delta.values
    assert np.linalg.norm(d1 - d0) / np.linalg.norm(d0) < 1e-10
    np.testing.assert_allclose(hydro.q_mid.values, paper.q_mid.values, rtol=0, atol=1e-10)


def perturbation_growth(layer_model, n_x=400, amp=0.01, seconds=1.0):
    """Growth rate [1/s] of a 1 % sinusoidal thickness perturbation (wavelength 0.1 R)
    on the upper half of the steady one-component layer, MUSCL, over ``seconds``."""
    p = Params(n_x=n_x, n_theta=4 * n_x, scheme="muscl", layer_model=layer_model)
    st, _ = initial_state(p, make_scene("pure"))
    steady = st.delta.copy()
    x, L = st.geom.x, st.geom.L
    st.delta[:] = steady * (1 + amp * np.sin(2 * np.pi * x / (0.1 * p.R))
                            * ((x > -0.8 * L) & (x < -0.2 * L)))
    inner = np.abs(x) <= 0.9 * L  # away from the walls' thin cells
    st.integrate(int(round(seconds / p.period * p.n_theta)))
    final = np.max(np.abs(st.delta[inner] / steady[inner] - 1))
    return np.log(final / amp) / seconds


def test_perturbed_steady_layer_decays_instead_of_growing_roll_waves():
    assert perturbation_growth("paper") > 1.0  # roll waves: the amplitude grows e-fold in < 1 s
    assert perturbation_growth("hydrostatic") < -1.0


@pytest.mark.parametrize("scheme, split", [("upwind", "stage"), ("muscl", "stage"),
                                           ("muscl4", "step")])
@pytest.mark.parametrize("model", ["static", "moving"])
def test_hydrostatic_runs_conserve_volume(scheme, split, model):
    ds = run(Params(layer_model="hydrostatic", scheme=scheme, model=model, n_x=100,
                    n_theta=400, pressure_split=split), "core_streak", 1.0,
             snapshot_every_rev=None, progress=False)
    tv, sv = ds.total_volume.values, ds.small_volume.values
    assert np.max(np.abs(tv - tv[0] - ds.volume_defect.values)) / tv[0] < 1e-12
    assert np.max(np.abs(sv - sv[0] - ds.small_defect.values)) / sv[0] < 1e-12


# The reference thickness follows the layer with time constant pressure_tau_rev. At 0.05 rev
# (its first default) it followed slow humps of the layer, so the pressure only saw their
# lag, a surface deviation tilted against the flow that held them in place (a pond): at
# 3 rpm, fill 0.2 the humps grew to 4x the layer's thickness and positivity clipping
# created 13 % of the bead volume on the default grid (36 % upwind at n_x 400); the lower
# end emptied in the Fig. 13 run with MUSCL at n_x 400 (0.20 %) and 800 (2.5 %).
# With 0.5 rev these runs are clean (docs/model.md, "The hydrostatic layer").
TAU = 0.5
PONDING_POINT = {"omega_rpm": 3.0, "fill": 0.2, "size_ratio": 1 / 3, "delta_m": 0.005}


def test_fast_thin_layer_does_not_pond():
    kw = {"model": "moving", **PONDING_POINT}
    paper = run(Params(**kw), "core", 5.0, snapshot_every_rev=None, progress=False)
    hydro = run(Params(layer_model="hydrostatic", pressure_tau_rev=TAU, **kw), "core", 5.0,
                snapshot_every_rev=None, progress=False)
    assert paper.attrs["volume_created_fraction"] == 0.0
    assert hydro.attrs["volume_created_fraction"] < 1e-5  # 0.13 with tau 0.05 rev
    # no humps: the thickest cell within 25 % of the paper layer's (2.6x with tau 0.05 rev)
    assert float(hydro.delta.max()) < 1.25 * float(paper.delta.max())


@pytest.mark.slow
def test_resolved_moving_interface_run_keeps_its_volume():
    """Fig. 13 (moving interface, core, 5 rev) with MUSCL at n_x 400: the lower end of the
    layer no longer empties (0.20 % of the volume created with tau 0.05 rev)."""
    p = Params(model="moving", layer_model="hydrostatic", pressure_tau_rev=TAU, scheme="muscl",
               n_x=400, n_r=200, n_theta=1600, cfl=0.5)
    ds = run(p, "core", 5.0, snapshot_every_rev=None, progress=False)
    assert ds.attrs["volume_created_fraction"] < 1e-5


def _final(**kw):
    ds = run(Params(model="moving", n_x=40, n_theta=160, **kw), "core", 0.5,
             snapshot_every_rev=None, progress=False)
    return np.concatenate([ds.delta.values, ds.q.values, ds.f.values])


def test_pressure_split_acts_only_on_the_pressure_of_a_multi_stage_scheme():
    for kw in ({"scheme": "muscl4"}, {"scheme": "upwind", "layer_model": "hydrostatic"}):
        np.testing.assert_array_equal(_final(pressure_split="step", **kw), _final(**kw))
    hydro = {"scheme": "muscl4", "layer_model": "hydrostatic"}
    assert not np.array_equal(_final(pressure_split="step", **hydro), _final(**hydro))


def test_layer_model_is_checked():
    with pytest.raises(ValueError, match=r"layer_model='flat' is invalid: allowed '?paper'? or '?hydrostatic'?"):
        Params(layer_model="flat")
    with pytest.raises(ValueError, match="pressure_tau_rev"):
        Params(pressure_tau_rev=0.0)
    assert Params().layer_model == "paper"
