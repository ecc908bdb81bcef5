"""The moving-interface model (Section 2.2): limits, geometry (Eq. 27), conservation, f_c rules."""

import math

import numpy as np
import pytest

from drumsweep import Params, run
from drumsweep.kernels.interface import crossings
from drumsweep.kernels.layout import RF_A_N, RI_T_DEP_N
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
    late = ds.sel(rev=slice(t_turn + 0.01, None))
    assert np.all(late.beta_upper.values == pytest.approx(33.5, abs=1e-12))
    assert np.all(late.beta_lower.values == pytest.approx(33.5, abs=1e-12))
    early = ds.beta_lower.sel(rev=slice(0, t_turn - 0.005)).values
    assert np.all(np.diff(early) > 0)  # turning at a constant rate until it gets there
    rate = np.diff(early).mean() / np.diff(ds.rev.values).mean()  # deg per rev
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
    t_start = ds.rev.values[1:] - 1 / 800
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
    late = ds.sel(rev=slice(1.0, None))
    assert abs(float(late.f_c_in_force.mean()) - float(late.f_upper.mean()) - 0.005) < 0.02


@pytest.mark.parametrize("rule", ["switch", "proportional"])
def test_exact_bed_boundary_conserves_volume(rule):
    ds = run(Params(model="moving", interface_rule=rule, bed_boundary="exact"), "core", 3.0,
             snapshot_every_rev=None)
    tv, sv = ds.total_volume.values, ds.small_volume.values
    assert np.max(np.abs(tv - tv[0] - ds.volume_defect.values)) / tv[0] < 1e-12
    assert np.max(np.abs(sv - sv[0] - ds.small_defect.values)) / sv[0] < 1e-12
    assert ds.attrs["bed_volume_exact"] == pytest.approx(tv[-1] - ds.layer_volume.values[-1],
                                                        rel=1e-12)
    # the running bed sum against a full recount, partly filled end cells in part
    layer_small = float(np.sum(ds.f.values * ds.delta.values) * (ds.x.values[1] - ds.x.values[0]))
    assert sv[-1] - layer_small == pytest.approx(ds.attrs["bed_small_volume_exact"], rel=1e-12)
    assert ds.beta_upper.max() > 29.2 + 1.0


def test_exact_bed_boundary_exchange_is_eq27():
    """With exact bed ends a lower segment turning at omega_i deposits omega_eff x dx per unit
    time on every ring at every interval, not in whole cells: over 10 intervals (a turn of
    1.35 deg, where Eq. 27's small-angle form holds to 1e-3) each ring's deposit is Eq. 27's
    to 0.002 cells per interval, against up to one cell with whole cells."""
    p = Params(n_x=200, n_theta=800, bed_boundary="exact")
    st = build_state(p, make_scene("core"))
    g = st.geom
    x_c, ratio, n_int = p.x_c * p.R, 0.3, 10
    crossings(0.0, n_int * ratio * g.dtheta, st.RI, st.RF, st.coef, p.n_theta)
    deposited = n_int - st.RF[RF_A_N]  # n_int intervals of one cell each, less the end's move
    r = g.r_mid
    outside = r > x_c + 0.02 * p.R
    expected = n_int * (1.0 - ratio * np.abs(r - x_c) / r)
    assert np.max(np.abs(deposited[outside] - expected[outside])) < 0.002 * n_int
    cells = n_int - st.RI[RI_T_DEP_N]
    assert np.max(np.abs(cells[outside] - expected[outside])) > 0.3  # rounded: not so close


def test_moving_model_needs_a_bed():
    with pytest.raises(ValueError, match="model='moving' is invalid for scene 'pure'"):
        run(Params(model="moving"), "pure", 0.1)


# ------------------------------------------------------------------ interface rules
BETA_A, BETA_B = math.radians(29.2), math.radians(33.5)


def test_smooth_rule_target_angle_by_hand():
    from drumsweep.kernels.interface import smooth_target

    # f_c 0.42, width 0.01, f 0.425: t = (0.425 - 0.42 + 0.01) / 0.02 = 0.75, the smooth step
    # t^2 (3 - 2 t) = 0.84375, so 33.5 - 4.3 * 0.84375 = 29.871875 deg
    deg = lambda f: math.degrees(smooth_target(f, 0.42, 0.01, BETA_A, BETA_B))
    assert deg(0.425) == pytest.approx(29.871875, abs=1e-12)
    assert deg(0.42) == pytest.approx(31.35, abs=1e-12)  # the midpoint at f = f_c
    assert deg(0.41) == pytest.approx(33.5, abs=1e-12) and deg(0.3) == pytest.approx(33.5)
    assert deg(0.43) == pytest.approx(29.2, abs=1e-12) and deg(0.9) == pytest.approx(29.2)
    f = np.linspace(0.40, 0.44, 401)
    assert np.all(np.diff([deg(v) for v in f]) <= 0.0)  # more small beads: never steeper


def test_hysteresis_rule_keeps_its_target_inside_the_band():
    from drumsweep.kernels.interface import hysteresis_target

    h = lambda prev, f: hysteresis_target(prev, f, 0.42, 0.005, BETA_A, BETA_B)
    assert h(BETA_B, 0.426) == BETA_A and h(BETA_A, 0.414) == BETA_B
    assert h(BETA_A, 0.418) == BETA_A and h(BETA_B, 0.418) == BETA_B  # inside: unchanged
    assert h(BETA_B, 0.424) == BETA_B and h(BETA_A, 0.416) == BETA_A


def _replay(ds, target_of):
    """The segment angles a rule gives from the recorded fractions and f_c, interval by interval."""
    dbeta = 0.3 * 2 * math.pi / 800  # omega_i / omega times one bed cell [rad]
    out = {}
    for seg in ("upper", "lower"):
        f, fc = ds[f"f_{seg}"].values, ds.f_c_in_force.values
        beta, tgt, got = BETA_A, BETA_A, []
        for k in range(1, len(f)):  # row k: f and f_c at the start of interval k, angle after it
            tgt = target_of(tgt, f[k], fc[k])
            beta = beta + min(max(tgt - beta, -dbeta), dbeta)
            got.append(math.degrees(beta))
        out[seg] = np.array(got)
    return out


def test_proportional_rule_by_hand():
    from drumsweep.kernels.interface import turn_proportional

    step = 0.01  # the largest turn in one interval [rad]
    turn = lambda beta, f: turn_proportional(beta, f, 0.42, 0.02, BETA_A, BETA_B, step)
    # 0.005 below f_c: a quarter of the largest step, towards beta_B (steeper)
    assert turn(0.55, 0.415) == pytest.approx(0.5525, abs=1e-15)
    assert turn(0.55, 0.43) == pytest.approx(0.545, abs=1e-15)  # above: half a step back
    assert turn(0.55, 0.30) == pytest.approx(0.56, abs=1e-15)  # far below: omega_i
    assert turn(0.55, 0.42) == 0.55  # at f_c it stands
    assert turn(BETA_B - 0.001, 0.30) == BETA_B  # and it stops on the angle
    assert turn(BETA_A, 0.9) == BETA_A


@pytest.mark.parametrize("rule,width", [("smooth", 0.01), ("hysteresis", 0.004),
                                        ("proportional", 0.01)])
def test_interface_rule_reaches_the_kernel(rule, width):
    from drumsweep.kernels.interface import hysteresis_target, smooth_target

    ds = run(Params(model="moving", interface_rule=rule, f_c_width=width),
             "core", 1.0, record_every_rev=1 / 800, snapshot_every_rev=None)
    if rule == "proportional":  # its step is not dbeta: replayed on its own
        dbeta = 0.3 * 2 * math.pi / 800
        for seg in ("upper", "lower"):
            f, fc, beta = ds[f"f_{seg}"].values, ds.f_c_in_force.values, ds[f"beta_{seg}"].values
            excess = np.clip((fc[1:] - f[1:]) / width, -1, 1)
            want = np.clip(np.radians(beta[:-1]) + excess * dbeta, BETA_A, BETA_B)
            np.testing.assert_allclose(np.radians(beta[1:]), want, rtol=0, atol=1e-12)
        steps = np.abs(np.diff(ds.beta_upper.values)) / math.degrees(dbeta)
        assert np.sum((steps > 0.05) & (steps < 0.95)) > 40  # rates between 0 and omega_i
        return
    if rule == "smooth":
        target_of = lambda prev, f, fc: smooth_target(f, fc, width, BETA_A, BETA_B)
    else:
        target_of = lambda prev, f, fc: hysteresis_target(
            prev, f, fc, width, BETA_A, BETA_B)
    want = _replay(ds, target_of)
    for seg in ("upper", "lower"):
        got = ds[f"beta_{seg}"].values[1:]
        np.testing.assert_allclose(got, want[seg], rtol=0, atol=1e-9)
    assert ds.beta_upper.max() > 29.2 + 0.5  # it moves
    if rule == "smooth":  # and the run passes through the ramp, not only its two ends
        tgt = np.degrees([smooth_target(f, fc, width, BETA_A, BETA_B) for f, fc in
                          zip(ds.f_upper.values, ds.f_c_in_force.values)])
        assert np.mean((tgt > 29.3) & (tgt < 33.4)) > 0.1


def test_switch_is_the_default_and_ignores_the_width():
    p = Params(model="moving")
    assert (p.interface_rule, p.f_c_width, p.bed_boundary) == ("switch", 0.02, "cells")
    a = run(p, "core", 0.5, snapshot_every_rev=None)
    b = run(p.replace(interface_rule="switch", f_c_width=0.3), "core", 0.5, snapshot_every_rev=None)
    for v in ("beta_upper", "beta_lower", "f_upper", "delta", "q", "f"):
        np.testing.assert_array_equal(a[v].values, b[v].values)
    c = run(p.replace(interface_rule="smooth"), "core", 0.5, snapshot_every_rev=None)
    assert not np.array_equal(a.beta_upper.values, c.beta_upper.values)  # the option does act


@pytest.mark.parametrize("kw,msg", [
    (dict(interface_rule="ramp"), ("interface_rule='ramp' is invalid: allowed 'switch' or "
                                   "'smooth' or 'hysteresis' or 'proportional'")),
    (dict(interface_rule=1), ("interface_rule=1 is invalid: allowed 'switch' or 'smooth' or "
                              "'hysteresis' or 'proportional'")),
    (dict(f_c_width=None), "f_c_width=None is invalid: allowed 0.0001 <= f_c_width <= 0.5"),
    (dict(bed_boundary="round"),
     "bed_boundary='round' is invalid: allowed 'cells' or 'exact'"),
    (dict(f_c_width=0.0), "f_c_width=0.0 is invalid: allowed 0.0001 <= f_c_width <= 0.5"),
    (dict(f_c_width=0.6), "f_c_width=0.6 is invalid: allowed 0.0001 <= f_c_width <= 0.5"),
    (dict(f_c_width="wide"), "f_c_width='wide' is invalid: allowed 0.0001 <= f_c_width <= 0.5"),
])
def test_interface_rule_bad_values_are_one_line_errors(kw, msg):
    with pytest.raises(ValueError) as err:
        Params(model="moving", **kw)
    assert str(err.value) == msg
