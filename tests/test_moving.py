"""The moving-interface model (Section 2.2): limits, geometry (Eq. 27), conservation, f_c rules."""

import math

import numpy as np
import pytest

from drumsweep import Params, run
from drumsweep.kernels.interface import crossings
from drumsweep.kernels.layout import RI_T_DEP_N
from drumsweep.scenes import make_scene
from drumsweep.state import build_state

SERIES = ["q_mid", "uA_mid", "uB_mid", "delta_mid", "layer_volume", "small_volume"]


def test_f_c_zero_is_the_static_model_exactly():
    # f_c = 0: every segment sees f > f_c, wants beta_A (= the static angle) and never turns
    static = run(Params(), "core_streak", 1.5, snapshot_every_rev=0.5)
    moving = run(Params(model="moving", f_c=0.0), "core_streak", 1.5, snapshot_every_rev=0.5)
    for v in SERIES + ["delta", "q", "f"]:
        np.testing.assert_array_equal(moving[v].values, static[v].values)
    np.testing.assert_array_equal(moving.bed_snapshots.values, static.bed_snapshots.values)
    for v in ("beta_upper", "beta_lower"):
        np.testing.assert_allclose(moving[v].values, 29.2, rtol=1e-14)


def test_f_c_one_pins_the_segments_at_the_large_angle():
    # f_c = 1: no segment can exceed it; both turn to beta_B at omega_i and stay
    ds = run(Params(model="moving", f_c=1.0), "core", 1.0, snapshot_every_rev=None)
    t_turn = math.radians(33.5 - 29.2) / (0.3 * 2 * math.pi)  # rev to turn 4.3 deg at 0.3 omega
    late = ds.sel(time=slice(t_turn + 0.01, None))
    assert np.all(late.beta_upper.values == pytest.approx(33.5, abs=1e-12))
    assert np.all(late.beta_lower.values == pytest.approx(33.5, abs=1e-12))
    early = ds.beta_lower.sel(time=slice(0, t_turn - 0.005)).values
    assert np.all(np.diff(early) > 0)  # turning at a constant rate until it gets there
    rate = np.diff(early).mean() / np.diff(ds.time.values).mean()  # deg per rev
    assert rate == pytest.approx(math.degrees(0.3 * 2 * math.pi), rel=1e-9)


def test_angles_stay_between_the_two_dynamic_angles():
    ds = run(Params(model="moving"), "core", 3.0, snapshot_every_rev=None)
    for v in ("beta_upper", "beta_lower"):
        a = ds[v].values
        assert a.min() >= 29.2 - 1e-12 and a.max() <= 33.5 + 1e-12
    assert ds.beta_upper.max() == pytest.approx(33.5)  # it does move in the default case


def test_turning_segment_exchange_is_eq27_at_half_fill():
    """At H = 0 a lower segment turning steeper at omega_i moves each ring's deposit point so
    that the bed takes omega_eff x dx with omega_eff = omega - |x - x_c| omega_i / |x| (Eq. 27)."""
    p = Params(n_x=200, n_theta=800)
    st = build_state(p, make_scene("core"))
    g = st.geom
    assert abs(g.H) < 1e-12
    x_c = p.x_c * p.R
    ratio = 0.3  # omega_i / omega
    n_int = 60  # bed intervals; the segment turns by 60 * 0.3 * pi/400 = 8 deg
    n = len(g.r_lo)
    t_dep = st.RI[RI_T_DEP_N]  # written by crossings
    deposited = np.zeros(n)
    prev = np.zeros(n, dtype=np.int64)
    for s in range(1, n_int + 1):
        phi = s * ratio * g.dtheta
        crossings(0.0, phi, st.RI, st.RF, st.coef, p.n_theta)
        deposited += prev + 1 - t_dep  # cells deposited at this update (k_dep)
        prev = t_dep.copy()
    r = g.r_mid
    expected = n_int * (1.0 - ratio * np.abs(r - x_c) / r)  # omega_eff / omega per interval
    outside = r > x_c + 0.02 * p.R  # crossing on the turning segment
    # whole cells: the count can be off by the rounding of one position (+-1 cell)
    assert np.all(np.abs(deposited[outside] - expected[outside]) <= 1.0 + 0.02 * n_int)
    inside = r < x_c
    assert np.all(deposited[inside] == n_int)  # the central segment does not move
    # and on average over rings it is Eq. 27 to within a fraction of a cell
    assert np.mean(deposited[outside] - expected[outside]) == pytest.approx(0.0, abs=0.6)


@pytest.mark.parametrize("scene,fill", [("core", 0.5), ("core_streak", 0.35), ("core_streak", 0.65)])
def test_moving_model_conserves_volume(scene, fill):
    ds = run(Params(model="moving", fill=fill), scene, 5.0, snapshot_every_rev=None)
    tv, sv = ds.total_volume.values, ds.small_volume.values
    assert np.max(np.abs(tv - tv[0] - ds.volume_defect.values)) / tv[0] < 1e-12
    assert np.max(np.abs(sv - sv[0] - ds.small_defect.values)) / sv[0] < 1e-12
    assert ds.attrs["bed_volume_exact"] == pytest.approx(tv[-1] - ds.layer_volume.values[-1],
                                                        rel=1e-12)
    assert ds.beta_upper.max() > 29.2 + 1.0  # the interface did move


def test_f_c_schedule_one_value_per_half_revolution():
    sched = (0.37, 0.32, 0.26, 0.23)
    ds = run(Params(model="moving", f_c=sched), "core", 2.5, snapshot_every_rev=None)
    # the value in force during the interval that ends at each sample
    t_start = ds.time.values[1:] - 1 / 800
    expect = np.array(sched)[np.minimum((2 * t_start + 1e-9).astype(int), 3)]
    np.testing.assert_allclose(ds.f_c_in_force.values[1:], expect)
    assert ds.f_c_in_force.values[-1] == 0.23  # the last value holds after the list ends


def test_f_c_track_follows_the_upper_segment():
    ds = run(Params(model="moving", f_c="track", f_c_offset=0.005, f_c_tau_rev=0.5), "core", 2.0,
             snapshot_every_rev=None)
    fu, fc = ds.f_upper.values, ds.f_c_in_force.values
    assert fc[0] == pytest.approx(fu[0] + 0.005)
    # a running mean: smoother than f_upper, and within its range
    assert np.std(np.diff(fc)) < 0.2 * np.std(np.diff(fu))
    late = ds.sel(time=slice(1.0, None))
    assert abs(float(late.f_c_in_force.mean()) - float(late.f_upper.mean()) - 0.005) < 0.02


def test_moving_model_needs_a_bed():
    with pytest.raises(ValueError, match="model='moving' is invalid for scene 'pure'"):
        run(Params(model="moving"), "pure", 0.1)
