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


def _two_unknowns():
    """A grid over omega_rpm (4 points) x f_c_offset (5) x layer_model (2): at each omega
    a chosen number of the 10 members has streaks (count 7 or 8), the others "none"."""
    streaky = [10, 9, 5, 0]  # members with streaks at each omega
    regime = np.empty((4, 5, 2), dtype=object)
    count = np.zeros((4, 5, 2))
    for i, n in enumerate(streaky):
        flat = np.array(["streaks"] * n + ["none"] * (10 - n), dtype=object)
        regime[i] = flat.reshape(5, 2)
        count[i] = np.where(flat == "streaks", 7 + np.arange(10) % 2, 0).reshape(5, 2)
    status = np.full((4, 5, 2), "ok", dtype=object)
    dims = ("omega_rpm", "f_c_offset", "layer_model")
    coords = {"omega_rpm": [0.5, 1.0, 1.5, 2.0], "f_c_offset": [0.0, 0.002, 0.004, 0.006, 0.008],
              "layer_model": ["paper", "hydrostatic"]}
    return xr.Dataset({"regime": (dims, regime.astype(str)), "status": (dims, status.astype(str)),
                       "streak_count": (dims, count)}, coords=coords), streaky


def test_an_ensemble_labels_only_where_it_agrees():
    from drumsweep.analysis import ensemble_regime

    g, streaky = _two_unknowns()
    e = ensemble_regime(g, ("f_c_offset", "layer_model"))
    np.testing.assert_allclose(e["streak_probability"].values, np.array(streaky) / 10)
    assert list(e["regime"].values) == ["streaks", "streaks", "undecided", "none"]
    np.testing.assert_allclose(e["agreement"].values, [1.0, 0.9, 0.5, 1.0])
    assert list(e["members"].values) == [10] * 4
    # the median count of the members with streaks, where the label is streaks
    np.testing.assert_allclose(e["streak_count"].values[:2], [7.5, 7.0])
    assert np.isnan(e["streak_count"].values[2:]).all()
    strict = ensemble_regime(g, ("f_c_offset", "layer_model"), agreement=1.0)
    assert list(strict["regime"].values) == ["streaks", "undecided", "undecided", "none"]
    g["status"][0, 0, 0] = "error"  # a failed member is left out, not counted as none
    assert int(ensemble_regime(g, ("f_c_offset", "layer_model"))["members"][0]) == 9
    with pytest.raises(ValueError, match=r"agreement=0.4 is invalid: allowed 0.5 < agreement"):
        ensemble_regime(g, "f_c_offset", agreement=0.4)


def test_the_ensemble_map_hatches_undecided_cells_and_writes_decided_counts():
    import json

    import matplotlib

    matplotlib.use("Agg")
    from drumsweep.plotting.sweep import plot_probability

    g, streaky = _two_unknowns()
    g = g.expand_dims(fill=[0.5]).transpose("omega_rpm", "fill", ...)
    flat = g.stack(run=("omega_rpm", "fill", "f_c_offset", "layer_model")).reset_index("run")
    flat = flat.assign_coords(run=np.arange(flat.sizes["run"]))
    flat.attrs["sweep_axes"] = json.dumps([["omega_rpm"], ["fill"], ["f_c_offset"],
                                           ["layer_model"]])
    fig = plot_probability(flat, "omega_rpm", "fill", over=("f_c_offset", "layer_model"))
    ax = fig.axes[0]
    hatched = [p for p in ax.patches if p.get_label() == "undecided"]
    assert len(hatched) == 1 and hatched[0].get_x() == 1.25  # the cell of omega 1.5
    # decided streaks: the median count (7.5 shows as 8); the others their probability
    assert sorted(t.get_text() for t in ax.texts) == [".5", "0", "7", "8"]
    assert "integers: median streak count" in fig._suptitle.get_text()
    assert "*" not in fig._suptitle.get_text()
    g["status"][2, 0, 0, 0] = "error"  # omega 1.5 now has 4 of 9 finished members streaking
    flat = g.stack(run=("omega_rpm", "fill", "f_c_offset", "layer_model")).reset_index("run")
    flat = flat.assign_coords(run=np.arange(flat.sizes["run"]))
    flat.attrs["sweep_axes"] = json.dumps([["omega_rpm"], ["fill"], ["f_c_offset"],
                                           ["layer_model"]])
    fig = plot_probability(flat, "omega_rpm", "fill", over=("f_c_offset", "layer_model"))
    assert sorted(t.get_text() for t in fig.axes[0].texts) == [".44*", "0", "7", "8"]
    assert "*: fewer than 10 runs finished" in fig._suptitle.get_text()
