"""The paper's computed results (Figs. 7-15) as drumsweep reproduces them.

Each test asserts what drumsweep produces, including where it differs from the
paper (docs/reproduction.md gives both side by side, from docs/reproduce.py,
whose case functions these tests call).
"""

import importlib.util
import os

import numpy as np
import pytest

_spec = importlib.util.spec_from_file_location(
    "reproduce", os.path.join(os.path.dirname(__file__), "..", "docs", "reproduce.py"))
R = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(R)


def test_fig7_8_pure_layer():
    r = R.fig7_8()
    assert r["delta_l2"] < 0.01  # steady profile vs the scipy ODE
    assert r["t_steady"] < 0.03  # paper: steady within about 0.02 rev
    assert r["q_final"] == pytest.approx(0.5, abs=1e-3)


def test_fig9_static_streak_fades_moving_streak_survives():
    r = R.fig9()
    st, mv = r["static_metrics"], r["moving_metrics"]
    assert st["penetration"][-1] == 0.0 and st["count"][-1] == 0  # gone by 5 rev (paper: ~5 rev)
    assert st["penetration"][0] < 0.6  # differs from the paper: already short after one pass
    assert mv["penetration"][-1] > 0.9  # survives to the wall
    assert max(mv["count"]) >= 3  # and more streaks appear in its wake


def test_fig10_12_midlayer_flux():
    r = R.fig10_12()
    assert r["uB_min_static"] < 0.05  # u_B(0) drops to ~0 as the streak fills the layer
    ps, pm = r["peaks_static"], r["peaks_moving"]
    assert all(b < a for a, b in zip(ps[1:6], ps[2:6]))  # static: decays pass by pass
    assert np.mean(pm[2:6]) > np.mean(ps[2:6]) + 0.1  # moving: the peak stays high ("pumping")


def test_fig13_14_streaks_from_a_core():
    r = R.fig13_14()
    slow, fast, sched = r["slow_metrics"], r["fast_metrics"], r["sched_metrics"]
    assert slow["regime"][-1] == "streaks" and slow["count"][-1] >= 5
    assert slow["penetration"][0] < slow["penetration"][2]  # streaks grow
    assert fast["count"][-1] < slow["count"][-1]  # 1.5 rpm, delta_m 0.02 R: fewer streaks
    # the paper's hand schedule never crosses drumsweep's segment fractions: no motion, no streaks
    assert min(r["f_initial"]) > 0.37
    assert sched["count"] == [0, 0, 0, 0, 0]
    assert r["sched_beta_range"] == pytest.approx((29.2, 29.2, 29.2, 29.2))
    # Fig. 14: a time-periodic segment angle in the first revolution (the upper one here)
    assert r["cycles_upper"] >= 3 and 0.05 < r["period_upper"] < 0.5


def test_fig15_fill_and_size_ratio():
    r = R.fig15()
    base = R.fig13_14()["slow_metrics"]
    assert r["ratio_metrics"]["count"][-1] < base["count"][-1]  # size ratio 2/3: fewer
    # fill 0.25: weaker than at half fill, but not "none" as in the paper
    assert r["low_fill_metrics"]["count"][-1] < base["count"][-1]
    assert r["low_fill_metrics"]["regime"][-1] == "partial"


def test_trend_with_rotation_rate():
    tr = R.trends()
    pen = [tr[(rpm, 0.02)]["penetration"][-1] for rpm in (0.75, 1.5, 2.25)]
    count = [tr[(rpm, 0.01)]["count"][-1] for rpm in (0.75, 1.5, 2.25)]
    assert pen[2] < pen[1] <= pen[0]  # weaker with omega ...
    assert count[2] < count[0]
    assert tr[(2.25, 0.02)]["regime"][-1] == "partial"  # ... but not gone at 2.25 rpm


@pytest.mark.slow
def test_fifty_revolutions_coarsen():
    m = R.long_run()["metrics"]
    assert max(m["count"][:10]) > m["count"][-1]  # streaks merge over long times
    assert m["penetration"][-1] > 0.5  # the pattern persists
