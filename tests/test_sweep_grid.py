"""grid(ds) and single_run(ds), and the sweep figures from the command line."""

import json
import os

import matplotlib
import numpy as np
import pytest
import xarray as xr
from sweep_helpers import main, shared_sweep

from drumsweep.orchestrator import grid, single_run
from drumsweep.plotting import plot_bed

matplotlib.use("Agg")


@pytest.fixture(scope="module")
def sweep_file(tmp_path_factory):
    return shared_sweep(tmp_path_factory)


def test_grid_unstacks_the_axes(sweep_file):
    with xr.open_dataset(sweep_file) as ds:
        g = grid(ds)
        assert dict(g.sizes)["omega_rpm"] == 2 and g.sizes["fill"] == 3 and g.sizes["size_ratio"] == 2
        assert g["bed"].dims == ("omega_rpm", "fill", "size_ratio", "r", "theta")
        assert g["x"].dims == ("omega_rpm", "fill", "size_ratio", "xi")
        assert list(g["fill"].values) == [0.35, 0.5, 0.6] and g["fill"].attrs["units"] == "1"
        for k in range(ds.sizes["run"]):
            p = ds.isel(run=k)
            point = g.sel(omega_rpm=p.omega_rpm, fill=p.fill, size_ratio=p.size_ratio)
            assert int(point["run_index"]) == k
            assert np.array_equal(point["q_mid"].values, p["q_mid"].values)
            assert point["status"].item() == p["status"].item()


def test_grid_reads_series_and_beds_only_when_used(sweep_file):
    with xr.open_dataset(sweep_file) as ds:
        lazy, eager = grid(ds), grid(ds, lazy=False)
        for name in ("bed", "q_mid", "delta"):
            assert lazy[name].chunks is not None and eager[name].chunks is None, name
            np.testing.assert_array_equal(lazy[name].values, eager[name].values)
        assert lazy["streak_count"].chunks is None  # a scalar per run is read at once


def test_grid_of_zipped_and_label_axes():
    n = 6
    ds = xr.Dataset(
        {"value": ("run", np.arange(n, dtype=float))},
        coords={"run": np.arange(n),
                "case": ("run", ["a", "a", "a", "b", "b", "b"]),
                "omega_rpm": ("run", [0.75] * 3 + [1.5] * 3),
                "fill": ("run", [0.3, 0.5, 0.7] * 2)},
        attrs={"sweep_axes": json.dumps([["case", "omega_rpm"], ["fill"]])})
    g = grid(ds)
    assert g["value"].dims == ("case", "fill")
    assert g["omega_rpm"].dims == ("case",) and list(g["omega_rpm"].values) == [0.75, 1.5]
    assert g["value"].sel(case="b", fill=0.5).item() == 4.0


def test_single_run_looks_like_a_run(sweep_file):
    with xr.open_dataset(sweep_file) as ds:
        one = single_run(ds, 4)
        assert one["bed"].dims == ("r", "theta") and one["q_mid"].dims == ("rev",)
        a = one.attrs
        assert a["status"] == "ok" and a["param_fill"] == float(ds.fill[4])
        assert a["param_n_x"] == 32 and "H_over_R" in a and "streak_index" in a
        plot_bed(one, colorbar=False)  # the single-run figures accept it
        same = single_run(grid(ds).sel(omega_rpm=float(ds.omega_rpm[4]), fill=float(ds.fill[4]),
                                       size_ratio=float(ds.size_ratio[4])))
        assert np.array_equal(same["bed"].values, one["bed"].values, equal_nan=True)
        with pytest.raises(ValueError, match="select one point first"):
            single_run(grid(ds))


def test_plot_commands_write_images(sweep_file, tmp_path, capsys):
    regime = tmp_path / "regime.png"
    beds = tmp_path / "beds.png"
    assert main(["plot", "regime", sweep_file, "--x", "omega_rpm", "--y", "fill",
                 "--facet", "size_ratio", "-o", str(regime)]) == 0
    assert main(["plot", "beds", sweep_file, "--x", "fill", "--y", "omega_rpm",
                 "--sel", "size_ratio=0.67", "-o", str(beds)]) == 0
    assert regime.stat().st_size > 10_000 and beds.stat().st_size > 10_000
    default = sweep_file[:-3] + "-regime.png"
    assert main(["plot", "regime", sweep_file]) == 0 and os.path.exists(default)
    capsys.readouterr()


ENSEMBLE_TOML = """name = "ens"
scene = "core"
revolutions = 0.25
record_every_rev = 0.0078125
[params]
model = "moving"
f_c = "track"
n_x = 32
n_theta = 128
[axes]
omega_rpm = [0.75]
fill = [0.4, 0.5]
f_c_offset = [0.0, 0.01]
layer_model = ["paper", "hydrostatic"]
[plot]
x = "omega_rpm"
y = "fill"
over = ["f_c_offset", "layer_model"]
"""


def test_a_sweep_with_an_ensemble_reports_and_draws_what_its_members_agree_on(tmp_path, capsys):
    from drumsweep.analysis import ensemble_regime

    spec = tmp_path / "ens.toml"
    spec.write_text(ENSEMBLE_TOML)
    assert main(["sweep", str(spec), "-o", str(tmp_path / "ens.nc"), "--workers", "1",
                 "--quiet", "--insecure"]) == 0
    line = capsys.readouterr().out.strip().splitlines()[-1]
    with xr.open_dataset(tmp_path / "ens.nc") as ds:
        e = ensemble_regime(grid(ds), ("f_c_offset", "layer_model"))
        labels = list(e["regime"].values.ravel())
        prob = e["streak_probability"].values.ravel()
        regimes = ds["regime"].values.reshape(2, 2, 2)  # fill x offset x layer
    for k, label in enumerate(labels):  # decided only where all four members agree
        assert (label != "undecided") == (len(set(regimes[k].ravel())) == 1)
    counts = ", ".join(f"{labels.count(r)} {r}"
                       for r in ("streaks", "partial", "none", "undecided"))
    assert f"2 points of the ensemble over f_c_offset, layer_model: {counts}; streak " \
           f"probability above 0 at {(prob > 0).sum()}, 1/2 or more at {(prob >= 0.5).sum()}; " \
           f"ensemble map {tmp_path / 'ens.png'}" in line
    assert (tmp_path / "ens.png").stat().st_size > 10_000


@pytest.mark.parametrize("argv, words", [
    (["--x", "omega"], "'omega' is not an axis"),
    (["--x", "fill", "--y", "fill"], "distinct"),
    (["--sel", "size_ratio=0.9"], "size_ratio=0.9 is invalid"),
    (["--sel", "fill=0.5"], "cannot be fixed"),
])
def test_plot_errors_are_one_line(sweep_file, tmp_path, capsys, argv, words):
    assert main(["plot", "regime", sweep_file, "-o", str(tmp_path / "r.png"), *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("drumsweep: error: ") and words in err and err.count("\n") == 1
    assert not (tmp_path / "r.png").exists()


def test_plot_of_a_file_that_is_not_a_sweep(tmp_path, capsys):
    path = tmp_path / "run.nc"
    xr.Dataset({"bed": (("r", "theta"), np.zeros((2, 8)))}).to_netcdf(path)
    assert main(["plot", "beds", str(path), "-o", str(tmp_path / "b.png")]) == 2
    assert "not a drumsweep sweep" in capsys.readouterr().err


def test_sweep_refuses_to_overwrite_an_image(tmp_path, capsys):
    from sweep_helpers import TINY_TOML

    spec = tmp_path / "tiny.toml"
    spec.write_text(TINY_TOML)
    (tmp_path / "tiny.png").write_bytes(b"an image of something else")
    assert main(["sweep", str(spec), "-o", str(tmp_path / "tiny.nc"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "tiny.png' exists" in err and err.count("\n") == 1
    assert sorted(os.listdir(tmp_path)) == ["tiny.png", "tiny.toml"]
