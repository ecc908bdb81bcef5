"""Total and small-bead volume, bed plus layer (docs/model_notes.md, section 4)."""

import numpy as np
import pytest

from drumsweep import Params, run


def drift(ds):
    """Largest relative change of total and small-bead volume net of counted clipping."""
    tv, sv = ds.total_volume.values, ds.small_volume.values
    d_total = np.max(np.abs(tv - tv[0] - ds.volume_defect.values)) / tv[0]
    d_small = np.max(np.abs(sv - sv[0] - ds.small_defect.values)) / sv[0]
    return d_total, d_small


@pytest.mark.parametrize("scene,fill", [("core", 0.5), ("core_streak", 0.35), ("core_streak", 0.65)])
def test_conserved_to_round_off_over_20_rev(scene, fill):
    ds = run(Params(fill=fill), scene, 20.0, snapshot_every_rev=None, record_every_rev=0.05)
    d_total, d_small = drift(ds)
    assert d_total < 1e-12
    assert d_small < 1e-12
    # the series' bed total is a running sum: it must agree with a full recount
    layer_small = float(np.sum(ds.f.values * ds.delta.values) * (ds.x.values[1] - ds.x.values[0]))
    bed_small_running = ds.small_volume.values[-1] - layer_small
    assert bed_small_running == pytest.approx(ds.attrs["bed_small_volume_exact"], rel=1e-12)
    # positivity clipping is counted, and small: report its size
    assert ds.volume_defect.values[-1] / ds.total_volume.values[0] < 1e-5
    assert ds.attrs["initial_small_volume"] > 0


def test_core_holds_half_the_material():
    ds = run(Params(), "core", 0.01, snapshot_every_rev=None)
    assert ds.attrs["initial_small_volume"] / ds.attrs["initial_volume"] == pytest.approx(0.5, abs=2e-6)
