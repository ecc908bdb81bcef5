"""Fig. 9 (left) and Fig. 10: a preformed streak with the static interface."""

import numpy as np
import pytest

from drumsweep import Params, run


@pytest.fixture(scope="module")
def streak_run():
    return run(Params(), "core_streak", 5.0, snapshot_every_rev=1.0)


def outside_core_small(ds, k, margin=0.05):
    """Area-weighted small fraction of the bed outside the core radius (+ margin)."""
    img = ds.bed_snapshots.values[k]
    r = ds.r.values[:, None] * np.ones_like(img)
    sel = (r > ds.attrs["core_radius"] + margin) & np.isfinite(img)
    return float(np.sum((img * r)[sel]) / np.sum(r[sel]))


def test_streak_fades_revolution_by_revolution(streak_run):
    ds = streak_run
    s = [outside_core_small(ds, k) for k in range(ds.sizes["snapshot"])]
    # the streak loses small beads outside the core: at 5 rev well below the first revolution
    assert s[-1] < 0.6 * s[0]
    assert s[1] < s[0]


def test_midlayer_signals_as_the_streak_passes(streak_run):
    ds = streak_run
    first = ds.sel(rev=slice(0.0, 0.5))
    # before the streak arrives the flux is the steady 1/2
    assert float(first.q_mid.sel(rev=slice(0, 0.2)).max()) == pytest.approx(0.5, abs=1e-6)
    # q(0) rises as the streak enters ...
    assert float(first.q_mid.max()) > 0.55
    # ... u_B(0) drops to near zero while small beads fill the layer ...
    assert float(first.uB_mid.min()) < 0.05 * float(first.uB_mid[0])
    # ... and the flux returns to 1/2
    assert float(ds.q_mid[-1]) == pytest.approx(0.5, abs=0.01)


def test_flux_peak_decays_pass_by_pass(streak_run):
    # the static model's peak falls with every passage (Fig. 12, static curve)
    q = streak_run.q_mid
    peaks = [float(q.sel(rev=slice(a, a + 0.5)).max()) for a in np.arange(0.0, 3.0, 0.5)][:5]
    peaks = [pk for pk in peaks[1:]]  # skip the first half revolution, before the streak
    assert all(b < a for a, b in zip(peaks, peaks[1:]))


def test_halving_dt_changes_little():
    # Fig. 10: the paper's step dt = 1e-4/omega and half of it give the same q(0)
    base = Params(dt_policy="fixed", dt_fixed=1e-4)
    a = run(base, "core_streak", 0.6, snapshot_every_rev=None)
    b = run(base.replace(dt_fixed=5e-5), "core_streak", 0.6, snapshot_every_rev=None)
    diff = np.max(np.abs(a.q_mid.values - b.q_mid.values))
    assert diff < 5e-3  # 1 % of the steady q(0) = 1/2; measured 1.9e-3
