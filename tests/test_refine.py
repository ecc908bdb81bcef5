"""drumsweep refine: points between differing neighbours, the spacing stop, the budget,
failed runs, the regime map of a refined file, and refinement rounds end to end."""

import json
import os
import shutil
import signal
import subprocess
import time

import matplotlib
import numpy as np
import pytest
import xarray as xr
from sweep_helpers import command, main

import drumsweep
from drumsweep.orchestrator.refine import (
    boundary_candidates,
    delaunay_edges,
    propose,
    refine,
    slice_of,
)
from drumsweep.plotting.sweep import boundary_segments

matplotlib.use("Agg")


def curve(xy):
    """The synthetic labels: 1 above a curved boundary, 0 below."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    return (xy[:, 1] > 0.3 + 0.4 * xy[:, 0] ** 2).astype(int)


def unit_grid(n):
    g = np.linspace(0.0, 1.0, n)
    return np.array([(a, b) for a in g for b in g])


# ------------------------------------------------------------------- geometry
def test_candidates_are_midpoints_of_edges_between_different_labels():
    xy = unit_grid(5)
    labels = curve(xy)
    cand = boundary_candidates(xy, labels, 0.05)
    assert len(cand.points) > 0
    edges = delaunay_edges(xy)
    differ = edges[labels[edges[:, 0]] != labels[edges[:, 1]]]
    mids = 0.5 * (xy[differ[:, 0]] + xy[differ[:, 1]])
    for p in cand.points:
        assert np.min(np.hypot(*(mids - p).T)) < 1e-12
    # and not a single point between equal labels
    same = edges[labels[edges[:, 0]] == labels[edges[:, 1]]]
    same_mids = 0.5 * (xy[same[:, 0]] + xy[same[:, 1]])
    for p in cand.points:
        assert np.min(np.hypot(*(same_mids - p).T)) > 1e-9
    # longest edge first
    assert np.all(np.diff(cand.lengths) <= 1e-12)


def test_uniform_labels_give_no_candidate():
    xy = unit_grid(4)
    cand = boundary_candidates(xy, np.zeros(len(xy)), 0.01)
    assert len(cand.points) == 0 and cand.n_boundary == 0


def test_rounds_stop_when_the_boundary_is_resolved():
    spacing = 1 / 16
    xy = unit_grid(5)
    for rounds in range(1, 30):
        cand = boundary_candidates(xy, curve(xy), spacing)
        if not len(cand.points):
            break
        # a new point is never nearer than half the spacing to another point
        d = np.hypot(*(cand.points[:, None, :] - xy[None, :, :]).transpose(2, 0, 1))
        assert d.min() >= spacing / 2 * (1 - 1e-9)
        xy = np.concatenate([xy, cand.points])
    else:
        pytest.fail("refinement did not stop")
    # resolved: every boundary edge is at most the spacing long, or a run lies within half
    # the spacing of its midpoint (so its halves are shorter edges of the triangulation)
    labels = curve(xy)
    e = delaunay_edges(xy)
    e = e[labels[e[:, 0]] != labels[e[:, 1]]]
    length = np.hypot(*(xy[e[:, 1]] - xy[e[:, 0]]).T)
    assert cand.longest == pytest.approx(length.max()) and cand.longest <= 2 * spacing
    for i, j in e[length > spacing * (1 + 1e-9)]:
        mid = 0.5 * (xy[i] + xy[j])
        assert np.min(np.hypot(*(xy - mid).T)) < spacing / 2
    # the boundary of the converged points lies within the spacing of the true curve
    seg = boundary_segments(xy, curve(xy))
    pts = seg.reshape(-1, 2)
    gap = np.abs(pts[:, 1] - (0.3 + 0.4 * pts[:, 0] ** 2))
    assert gap.max() <= spacing
    # far fewer points than the grid of that spacing (17 x 17)
    assert len(xy) < 0.5 * 17 * 17


@pytest.mark.parametrize("limit", [1, 3, 7])
def test_limit_is_never_exceeded(limit):
    xy = unit_grid(6)
    cand = boundary_candidates(xy, curve(xy), 0.01, limit=limit)
    assert len(cand.points) == limit
    full = boundary_candidates(xy, curve(xy), 0.01)
    assert np.array_equal(cand.points, full.points[:limit])  # the longest edges first


def test_boundary_segments_lie_between_the_labels():
    xy = unit_grid(5)
    labels = (xy[:, 0] > 0.6).astype(int)  # between the columns 0.5 and 0.75
    seg = boundary_segments(xy, labels)
    assert len(seg) > 0
    x = seg[..., 0].ravel()
    assert x.min() >= 0.5 - 1e-12 and x.max() <= 0.75 + 1e-12


# ---------------------------------------------------------- synthetic sweeps
def fake_sweep(omega, fill, regime_of, extra=(), status_of=None, delta=(0.01,)):
    """A flat sweep dataset: the grid omega x fill x delta_m, then scattered runs ``extra``
    ((omega, fill, delta_m) triples), regime from ``regime_of(omega, fill)``."""
    rows = [(o, f, d, 1) for o in omega for f in fill for d in delta]
    rows += [(o, f, d, 0) for o, f, d in extra]
    o, f, d, on = (np.array(c) for c in zip(*rows))
    regime = np.array([regime_of(a, b) for a, b in zip(o, f)], dtype=object)
    status = np.array(["ok" if status_of is None else status_of(a, b) for a, b in zip(o, f)],
                      dtype=object)
    n = len(rows)
    ds = xr.Dataset(
        {"regime": ("run", regime), "status": ("run", status),
         "streak_count": ("run", np.where(regime == "streaks", 3, 0)),
         "streak_penetration": ("run", np.where(regime == "none", 0.0, 0.9)),
         "message": ("run", np.full(n, "", dtype=object))},
        coords={"run": np.arange(n), "omega_rpm": ("run", o), "fill": ("run", f),
                "delta_m": ("run", d), "on_grid": ("run", on)},
        attrs={"sweep_axes": json.dumps([["omega_rpm"], ["fill"], ["delta_m"]]),
               "sweep_plot": json.dumps({"x": "omega_rpm", "y": "fill",
                                         "sel": {"delta_m": delta[0]}}),
               "sweep_name": "fake"})
    return ds


def diagonal(o, f):
    return "streaks" if f > 0.2 + 0.2 * o else "none"


def test_slice_and_proposal_of_a_sweep():
    ds = fake_sweep([0.5, 1.0, 1.5, 2.0], [0.2, 0.4, 0.6, 0.8], diagonal, delta=(0.01, 0.02))
    sl = slice_of(ds)
    assert (sl.x, sl.y) == ("omega_rpm", "fill") and sl.fixed == {"delta_m": 0.01}
    assert len(sl.values) == 16 and sl.grid_step == pytest.approx(1 / 3)
    assert slice_of(ds, sel={"delta_m": 0.02}).fixed == {"delta_m": 0.02}  # over the plot's
    prop = propose(sl, 0.05, limit=5)
    assert prop.n == 5 and set(prop.points) == {"omega_rpm", "fill", "delta_m"}
    assert prop.points["delta_m"] == [0.01] * 5
    for o, f in zip(prop.points["omega_rpm"], prop.points["fill"]):
        assert 0.5 <= o <= 2.0 and 0.2 <= f <= 0.8
        # between runs of different regimes: the regime changes within half a grid step
        near = [diagonal(o + do, f + df) for do in (-0.25, 0.25) for df in (-0.1, 0.1)]
        assert len(set(near)) == 2


def test_failed_runs_are_no_labels():
    # the centre run would be the only other regime, but it failed: no boundary at all
    def regime(o, f):
        return "streaks" if (o, f) == (1.0, 0.5) else "none"

    def status(o, f):
        return "error" if (o, f) == (1.0, 0.5) else "ok"

    ds = fake_sweep([0.5, 1.0, 1.5], [0.2, 0.5, 0.8], regime, status_of=status)
    sl = slice_of(ds)
    assert sum(lab is None for lab in sl.labels) == 1
    prop = propose(sl, 0.01)
    assert prop.n == 0 and prop.n_boundary == 0


def test_a_failed_run_is_not_proposed_again():
    # a failed scattered run sits at the midpoint the boundary asks for: it is not proposed
    ds = fake_sweep([0.5, 1.5], [0.2, 0.8], lambda o, f: "streaks" if o > 1 else "none",
                    extra=[(1.0, 0.2, 0.01)],
                    status_of=lambda o, f: "error" if (o, f) == (1.0, 0.2) else "ok")
    prop = propose(slice_of(ds), 0.1)
    pts = set(zip(prop.points["omega_rpm"], prop.points["fill"]))
    assert (1.0, 0.2) not in pts
    assert all(abs(o - 1.0) < 1e-9 or abs(f - 0.5) < 1e-9 for o, f in pts)


def test_numeric_label_crosses_the_threshold():
    ds = fake_sweep([0.5, 1.0, 1.5], [0.2, 0.5, 0.8], diagonal)
    ds["p"] = ("run", ds["fill"].values.astype(float))  # crosses 1/2 between fill 0.2 and 0.5?
    sl = slice_of(ds, label="p", threshold=0.45)
    assert set(sl.labels) == {True, False}
    prop = propose(sl, 0.01)
    assert prop.n > 0 and all(0.2 < f < 0.5 for f in prop.points["fill"])


def ensemble_sweep(extra=()):
    """omega x fill x f_c_offset (3 members): streaks at 2 or 3 members where fill > 0.5."""
    omega, fill, offsets = [0.5, 1.0, 1.5], [0.2, 0.5, 0.8], [-0.01, 0.0, 0.01]
    rows = [(o, f, c, 1) for o in omega for f in fill for c in offsets]
    rows += [(o, f, c, 0) for o, f, c in extra]
    o, f, c, on = (np.array(v) for v in zip(*rows))
    streaks = (f > 0.5) & ~((c == 0.01) & (o > 1.2))  # one member differs at omega 1.5
    streaks |= (f == 0.5) & (c == -0.01)               # 1 of 3: probability 1/3 < 1/2
    regime = np.where(streaks, "streaks", "partial").astype(object)
    n = len(rows)
    return xr.Dataset(
        {"regime": ("run", regime), "status": ("run", np.full(n, "ok", dtype=object))},
        coords={"run": np.arange(n), "omega_rpm": ("run", o), "fill": ("run", f),
                "f_c_offset": ("run", c), "on_grid": ("run", on)},
        attrs={"sweep_axes": json.dumps([["omega_rpm"], ["fill"], ["f_c_offset"]]),
               "sweep_plot": json.dumps({"x": "omega_rpm", "y": "fill"})})


def test_ensemble_labels_are_streak_probabilities():
    sl = slice_of(ensemble_sweep(), over="f_c_offset")
    assert sl.over_values == (-0.01, 0.0, 0.01) and len(sl.values) == 9
    prob = {tuple(v): p for v, p in zip(sl.values.tolist(), sl.probability)}
    assert prob[(0.5, 0.8)] == 1.0 and prob[(1.5, 0.8)] == pytest.approx(2 / 3)
    assert prob[(1.0, 0.5)] == pytest.approx(1 / 3) and prob[(1.0, 0.2)] == 0.0
    assert [bool(lab) for lab in sl.labels] == [p >= 0.5 for p in sl.probability]
    prop = propose(sl, 0.05, limit=7)  # two locations of three runs each
    assert prop.n == 6
    assert prop.points["f_c_offset"] == [-0.01, 0.0, 0.01] * 2
    for k in range(0, 6, 3):
        loc = {(prop.points["omega_rpm"][k + j], prop.points["fill"][k + j]) for j in range(3)}
        assert len(loc) == 1 and 0.5 < prop.points["fill"][k] < 0.8
    assert propose(sl, 0.05, limit=2).n == 0  # fewer runs than one location needs


def test_ensemble_location_with_a_pending_member_has_no_label():
    ds = ensemble_sweep(extra=[(0.75, 0.65, c) for c in (-0.01, 0.0, 0.01)])
    ds["status"].values[-1] = "pending"
    sl = slice_of(ds, over="f_c_offset")
    k = [tuple(v) for v in sl.values.tolist()].index((0.75, 0.65))
    assert sl.labels[k] is None and not sl.on_grid[k]


@pytest.mark.parametrize("kw, words", [
    ({"axes": ("omega_rpm", "size_ratio")}, "'size_ratio' is not an axis"),
    ({"axes": ("fill", "fill")}, "two different axes"),
    ({"label": "nope"}, "label='nope' is invalid"),
])
def test_slice_errors_name_the_parameter(kw, words):
    ds = fake_sweep([0.5, 1.0], [0.2, 0.5], diagonal)
    with pytest.raises(ValueError, match=words):
        slice_of(ds, **kw)


# ------------------------------------------------------------ the regime map
def scattered_points(fig):
    return [c for ax in fig.axes for c in ax.collections if c.get_label() == "scattered runs"]


def test_regime_map_draws_the_scattered_runs_of_the_slice():
    from drumsweep.plotting.sweep import plot_regime

    extra = [(0.75, 0.35, 0.01), (1.25, 0.5, 0.01), (1.75, 0.65, 0.01),
             (0.75, 0.35, 0.02)]  # the last one is in another slice
    ds = fake_sweep([0.5, 1.0, 1.5, 2.0], [0.2, 0.4, 0.6, 0.8], diagonal, extra=extra,
                    delta=(0.01, 0.02))
    fig = plot_regime(ds, "omega_rpm", "fill", sel={"delta_m": 0.01})
    (pc,) = scattered_points(fig)
    assert len(pc.get_offsets()) == 3
    assert sorted(map(tuple, np.asarray(pc.get_offsets()).round(6))) == [
        (0.75, 0.35), (1.25, 0.5), (1.75, 0.65)]
    (lines,) = [c for c in fig.axes[0].collections if c.get_label() == "regime boundaries"]
    assert len(lines.get_segments()) > 0
    fig2 = plot_regime(ds, "omega_rpm", "fill", sel={"delta_m": 0.02})
    assert len(scattered_points(fig2)[0].get_offsets()) == 1


def test_regime_map_of_scattered_runs_only():
    from drumsweep.plotting.sweep import plot_regime

    ds = fake_sweep([0.5, 1.0], [0.2, 0.8], diagonal, delta=(0.01,),
                    extra=[(0.6, 0.3, 0.015), (0.9, 0.7, 0.015), (0.7, 0.6, 0.015)])
    fig = plot_regime(ds, "omega_rpm", "fill", sel={"delta_m": 0.015})
    assert len(scattered_points(fig)[0].get_offsets()) == 3
    assert not [c for c in fig.axes[0].collections if c.get_label() == "regime cells"]


# ------------------------------------------------------------- end to end
TINY = {"scene": "core", "revolutions": 0.0625, "record_every_rev": 0.03125,
        "params": {"n_x": 16, "n_theta": 64},
        "axes": {"omega_rpm": [0.5, 1.5, 3.0], "fill": [0.3, 0.5, 0.7]},
        "plot": {"x": "omega_rpm", "y": "fill"}}
#: a label that changes across the tiny slice within 0.06 rev
LABEL = {"label": "streak_index", "threshold": 0.02}


@pytest.fixture(scope="module")
def coarse(tmp_path_factory):
    from drumsweep.orchestrator import sweep

    out = tmp_path_factory.mktemp("refine") / "coarse.nc"
    sweep(TINY, out, workers=1, progress=False).close()
    return out


def labels_of(ds):
    lab = np.where(ds["streak_index"].values >= 0.02, 1, 0)
    return {(round(float(o), 9), round(float(f), 9)): int(v)
            for o, f, v in zip(ds["omega_rpm"].values, ds["fill"].values, lab)}


@pytest.mark.slow
def test_a_round_adds_scattered_runs(coarse, tmp_path):
    from drumsweep.orchestrator import spec_of

    out = tmp_path / "r.nc"
    shutil.copy(coarse, out)
    with xr.open_dataset(out) as ds:
        expected = propose(slice_of(ds, **LABEL), 0.1)
    assert expected.n > 0
    with refine(out, 50, rounds=1, min_spacing=0.1, workers=1, progress=False, **LABEL) as ds:
        assert ds.sizes["run"] == 9 + expected.n
        new = ds.isel(run=np.flatnonzero(ds["on_grid"].values == 0))
        assert new.sizes["run"] == expected.n
        assert list(new["run"].values) == list(range(9, 9 + expected.n))
        assert np.allclose(new["omega_rpm"].values, expected.points["omega_rpm"])
        assert np.allclose(new["fill"].values, expected.points["fill"])
        assert set(new["status"].values.astype(str)) == {"ok"}
        spec = spec_of(out)
        for k in new["run"].values:
            p = spec.params(int(k))
            assert p.omega_rpm == pytest.approx(float(ds["omega_rpm"].values[k]))
            assert p.fill == pytest.approx(float(ds["fill"].values[k]))
        assert int((ds["on_grid"].values == 1).sum()) == 9


@pytest.mark.slow
def test_budget_is_never_exceeded_over_rounds(coarse, tmp_path):
    out = tmp_path / "b.nc"
    shutil.copy(coarse, out)
    seen = []
    with refine(out, 5, per_round=2, min_spacing=0.02, workers=1, progress=False,
                callback=lambda i, s: seen.append(i), **LABEL) as ds:
        assert ds.sizes["run"] == 9 + 5 and len(seen) == 5
        assert int((ds["on_grid"].values == 0).sum()) == 5


class Stop(Exception):
    pass


def _refined_and_copy(coarse, tmp_path):
    """One uninterrupted refinement round of a copy of ``coarse`` (its labels and number of
    new runs are the reference) and a second copy to interrupt: (that copy, the round's
    keywords, the reference labels, the number of new runs)."""
    whole, cut = tmp_path / "whole.nc", tmp_path / "cut.nc"
    shutil.copy(coarse, whole)
    shutil.copy(coarse, cut)
    kw = dict(rounds=1, min_spacing=0.1, workers=1, progress=False, **LABEL)
    with refine(whole, 50, **kw) as ds:
        return cut, kw, labels_of(ds), int((ds["on_grid"].values == 0).sum())


@pytest.mark.slow
def test_interrupted_round_resumes_with_the_missing_runs_only(coarse, tmp_path):
    cut, kw, reference, n_new = _refined_and_copy(coarse, tmp_path)
    assert n_new >= 4
    first = []

    def stop_at_the_first(index, status):  # after the first batch is committed
        first.append(index)
        raise Stop

    with pytest.raises(Stop):
        refine(cut, 50, callback=stop_at_the_first, **kw)
    kept = saved_runs(cut)  # that batch: committed, though the callback saw one of its runs
    assert set(first) <= kept and 1 <= len(kept) < n_new
    second = []
    with refine(cut, 50, callback=lambda i, s: second.append(i), **kw) as ds:
        assert len(second) == n_new - len(kept) and not set(second) & kept
        assert labels_of(ds) == reference
        assert set(ds["status"].values.astype(str)) == {"ok"}


#: a dask worker preload: every run takes 0.4 s longer, so that a kill lands mid-round
SLOW_RUNS = """\
import time

import drumsweep.orchestrator.worker as worker

_real = getattr(worker.run_point, "__wrapped__", worker.run_point)


def run_point(*args, **kwargs):
    time.sleep(0.4)
    return _real(*args, **kwargs)


run_point.__wrapped__ = _real
worker.run_point = run_point
"""


def saved_runs(out):
    """Indices of the scattered runs a killed refinement left finished (in the file or in
    its parts)."""
    if not os.path.exists(out):
        return set()
    with drumsweep.open(out) as ds:
        ok = (ds["on_grid"].values == 0) & (ds["status"].values.astype(str) == "ok")
        return set(int(i) for i in ds["run"].values[ok])


@pytest.mark.slow
def test_refine_killed_with_sigkill_resumes(coarse, tmp_path):
    cut, kw, reference, n_new = _refined_and_copy(coarse, tmp_path)
    preload = tmp_path / "slow_runs.py"
    preload.write_text(SLOW_RUNS)
    env = {**os.environ, "DASK_DISTRIBUTED__WORKER__PRELOAD": repr([str(preload)])}
    proc = subprocess.Popen(command("refine", cut, "--budget", 50, "--rounds", 1,
                                    "--min-spacing", 0.1, "--label", "streak_index",
                                    "--threshold", 0.02, "--workers", 1, "--quiet"),
                            env=env, start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while len(saved_runs(cut)) < 2 and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert proc.poll() is None, "the refinement ended before it could be killed"
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=30)
    saved = saved_runs(cut)
    assert 2 <= len(saved) < n_new
    second = []
    with refine(cut, 50, callback=lambda i, s: second.append(i), **kw) as ds:
        assert sorted(second) == sorted(set(range(9, 9 + n_new)) - saved)
        assert labels_of(ds) == reference
        assert set(ds["status"].values.astype(str)) == {"ok"}


@pytest.mark.slow
def test_refine_command(coarse, tmp_path, capsys):
    out = tmp_path / "c.nc"
    shutil.copy(coarse, out)
    assert main(["refine", str(out), "--budget", "4", "--label", "streak_index",
                 "--threshold", "0.02", "--workers", "1", "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "13 runs, 4 of them off the grid" in text
    png = tmp_path / "c.png"
    assert main(["plot", "regime", str(out), "-o", str(png)]) == 0
    assert png.stat().st_size > 0


@pytest.mark.parametrize("argv, words", [
    (["--budget", "0"], "argument --budget: 0 is invalid: allowed an integer >= 1"),
    (["--budget", "3", "--axes", "omega_rpm", "size_ratio"], "'size_ratio' is not an axis"),
    (["--budget", "3", "--min-spacing", "1.5"], "--min-spacing: 1.5 is invalid"),
    (["--budget", "3", "--label", "nope"], "label='nope' is invalid"),
])
def test_refine_command_errors_are_one_line(tmp_path, capsys, argv, words):
    out = tmp_path / "f.nc"
    fake_sweep([0.5, 1.0], [0.2, 0.5], diagonal).to_netcdf(out)
    assert main(["refine", str(out), *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and words in err and err.startswith("drumsweep: error:")


def test_refine_command_refuses_a_file_that_is_not_a_sweep(tmp_path, capsys):
    out = tmp_path / "x.nc"
    xr.Dataset({"a": ("t", [1.0])}).to_netcdf(out)
    assert main(["refine", str(out), "--budget", "2"]) == 2
    err = capsys.readouterr().err
    assert "is not a sweep file" in err and err.count("\n") == 1


@pytest.mark.parametrize("flags, secure", [([], True), (["--insecure"], False)])
def test_refine_starts_its_local_cluster_with_tls_unless_insecure(flags, secure, tmp_path,
                                                                   monkeypatch):
    import importlib

    from drumsweep.orchestrator import SweepError

    refine_module = importlib.import_module("drumsweep.orchestrator.refine")

    seen = {}

    def fake_refine(path, budget, **kw):
        seen.update(kw)
        raise SweepError("stopped here")

    monkeypatch.setattr(refine_module, "refine", fake_refine)
    path = tmp_path / "s.nc"
    path.write_bytes(b"")
    assert main(["refine", str(path), "--budget", "1", *flags]) == 1
    assert seen["secure"] is secure
