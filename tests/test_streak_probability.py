"""drumsweep.analysis.streak_probability: the ensemble fraction of runs with streaks."""

import numpy as np
import pytest
import xarray as xr

from drumsweep.analysis import streak_probability


def ensemble():
    regime = np.array([["none", "streaks"], ["streaks", "streaks"], ["partial", "none"],
                       ["streaks", "partial"]])
    status = np.array([["ok", "ok"], ["ok", "ok"], ["ok", "error"], ["ok", "ok"]])
    coords = {"f_c_offset": [-0.01, 0.0, 0.01, 0.02], "omega_rpm": [0.75, 1.5]}
    return xr.Dataset({"regime": (("f_c_offset", "omega_rpm"), regime),
                       "status": (("f_c_offset", "omega_rpm"), status)}, coords=coords)


def test_fraction_over_the_ensemble_axis_leaves_failed_runs_out():
    p = streak_probability(ensemble())
    assert p.dims == ("omega_rpm",)
    np.testing.assert_allclose(p.values, [2 / 4, 2 / 3])  # the failed run is not counted
    both = streak_probability(ensemble(), regimes=("streaks", "partial"))
    np.testing.assert_allclose(both.values, [3 / 4, 3 / 3])
    assert p.attrs["units"] == "1"


def test_bad_arguments_name_what_is_allowed():
    with pytest.raises(ValueError, match="over='fill' is invalid: fill is not an axis"):
        streak_probability(ensemble(), over="fill")
    with pytest.raises(ValueError, match="regimes=.*is invalid: allowed a tuple of none"):
        streak_probability(ensemble(), regimes=("stripes",))


def _ensemble_sweep():
    """A flat sweep over omega_rpm x fill x f_c_offset (C order) with a known fraction of
    "streaks" per (omega, fill): 0, 1/3, 2/3 or 1 of the three offsets; one run failed."""
    import json

    from drumsweep import Params

    omega, fill, offset = [0.75, 1.5, 2.25], [0.4, 0.5], [0.0, 0.005, 0.01]
    pts = [(o, f, c) for o in omega for f in fill for c in offset]
    want = {}
    regime, status = [], []
    for k, (o, f, c) in enumerate(pts):
        n = (omega.index(o) + fill.index(f)) % 4  # how many offsets have streaks
        want[(o, f)] = n / 3
        regime.append("streaks" if offset.index(c) < n else "partial")
        status.append("ok")
    status[0] = "error"  # omega 0.75, fill 0.4, offset 0: n = 0, so the fraction stays 0
    coords = {"run": np.arange(len(pts))}
    for i, name in enumerate(("omega_rpm", "fill", "f_c_offset")):
        meta = Params.field_meta(name) if name != "f_c_offset" else {"units": "1",
                                                                     "long_name": "offset"}
        coords[name] = ("run", [p[i] for p in pts], {"units": meta["units"],
                                                     "long_name": meta["long_name"]})
    ds = xr.Dataset({"regime": ("run", regime), "status": ("run", status)}, coords=coords,
                    attrs={"sweep_axes": json.dumps([["omega_rpm"], ["fill"], ["f_c_offset"]]),
                           "sweep_name": "ensemble"})
    return ds, want, omega, fill


def test_probability_map_draws_the_ensemble_fraction_and_its_half_line():
    import matplotlib

    matplotlib.use("Agg")
    from drumsweep.plotting.sweep import plot_probability

    ds, want, omega, fill = _ensemble_sweep()
    fig = plot_probability(ds, "omega_rpm", "fill")
    ax = fig.axes[0]
    mesh = next(c for c in ax.collections if c.get_label() == "probability cells")
    drawn = np.asarray(mesh.get_array()).reshape(len(fill), len(omega))
    expect = np.array([[want[(o, f)] for o in omega] for f in fill])
    np.testing.assert_allclose(drawn, expect)
    line = next(c for c in ax.collections if c.get_label() == "probability 1/2")
    above = expect >= 0.5
    n_edges = int((above[:, 1:] != above[:, :-1]).sum() + (above[1:, :] != above[:-1, :]).sum())
    assert len(line.get_segments()) == n_edges > 0
    with pytest.raises(ValueError, match="over='fill' is invalid: it is also drawn"):
        plot_probability(ds, "omega_rpm", "fill", over="fill")
