"""drumsweep.plotting: the drum cross-section and the mid-layer series."""

from __future__ import annotations

import math
import subprocess
import sys

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import drumsweep  # noqa: E402
from drumsweep.plotting import plot_bed, plot_series  # noqa: E402


@pytest.fixture(scope="module")
def ds():
    """A radially segregated core below the axis (fill 0.4: H > 0)."""
    return drumsweep.run(drumsweep.Params(n_x=40, n_theta=160, fill=0.4), "core", 0.5,
                         record_every_rev=0.025, snapshot_every_rev=0.25, progress=False)


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def _by_label(artists, label):
    found = [a for a in artists if a.get_label() == label]
    assert len(found) == 1, [a.get_label() for a in artists]
    return found[0]


def _grey_at(ax, points):
    """Mean grey level (0 black .. 1 white) of the rendered pixels at lab points."""
    fig = ax.figure
    fig.canvas.draw()
    rgba = np.asarray(fig.canvas.buffer_rgba(), dtype=float) / 255.0
    h = rgba.shape[0]
    out = []
    for px, py in ax.transData.transform(np.asarray(points, dtype=float)):
        i, j = int(round(h - py)), int(round(px))
        out.append(rgba[i - 1:i + 2, j - 1:j + 2, :3].mean())
    return np.array(out)


def test_surface_chord_and_wall(ds):
    ax = plot_bed(ds)
    H, L = ds.attrs["H_over_R"], ds.attrs["L_over_R"]
    b = math.radians(ds.attrs["param_beta_small_deg"])
    assert H > 0.1  # fill 0.4: the surface is below the axis
    line = _by_label(ax.get_lines(), "free surface")
    # chord (-L, -H) .. (L, -H) turned clockwise by beta
    expect_x = [-L * math.cos(b) - H * math.sin(b), L * math.cos(b) - H * math.sin(b)]
    expect_y = [L * math.sin(b) - H * math.cos(b), -L * math.sin(b) - H * math.cos(b)]
    np.testing.assert_allclose(line.get_xdata(), expect_x, atol=1e-12)
    np.testing.assert_allclose(line.get_ydata(), expect_y, atol=1e-12)
    assert expect_y[0] > 0 > expect_y[1]  # upper end top left, downslope to the right
    wall = _by_label(ax.patches, "drum wall")
    assert wall.get_radius() == 1.0 and tuple(wall.center) == (0.0, 0.0)
    assert ax.get_aspect() == 1.0 and not ax.axison
    assert len(ax.figure.axes) == 2  # the drum and its colour bar


def test_bed_pixels_light_core_dark_ring_empty_above(ds):
    ax = plot_bed(ds)
    b = math.radians(ds.attrs["param_beta_small_deg"])
    bed = ds["bed"]
    down = 1.5 * math.pi  # surface frame: straight away from the surface
    # the data first: small beads in the core, large at the wall
    assert float(bed.sel(r=0.4, theta=down, method="nearest")) > 0.99
    assert float(bed.sel(r=0.95, theta=down, method="nearest")) < 0.01

    def lab(r, theta):  # surface frame -> lab: the picture is turned clockwise by beta
        return r * math.cos(theta - b), r * math.sin(theta - b)

    g = _grey_at(ax, [lab(0.4, down), lab(0.95, down), lab(0.6, 0.5 * math.pi),
                      (-0.95, 0.0), (0.95, 0.0), (0.0, 0.95)])
    assert 0.75 < g[0] < 0.97  # light grey core, distinguishable from the background
    assert g[1] < 0.35  # dark outer ring
    assert g[2] > 0.99  # above the surface: empty
    # lab left at mid-height is bed (below the raised upper end), lab right is above the surface
    assert g[3] < 0.35
    assert g[4] > 0.99 and g[5] > 0.99


def test_bed_mesh_holds_the_data(ds):
    ax = plot_bed(ds)
    mesh = _by_label(ax.collections, "bed")
    shown = np.ma.filled(np.ma.asarray(mesh.get_array(), dtype=float), np.nan).ravel()
    np.testing.assert_array_equal(shown, ds["bed"].values.astype(float).ravel())
    assert np.isnan(shown).any() and np.nanmax(shown) > 0.99 and np.nanmin(shown) < 0.01
    assert mesh.get_clim() == (0.0, 1.0)
    assert "t = 0.5 rev" in ax.get_title() and "core" in ax.get_title()


def test_snapshot_nearest_and_out_of_range(ds):
    ax = plot_bed(ds, snapshot=0.3)
    mesh = _by_label(ax.collections, "bed")
    shown = np.ma.filled(np.ma.asarray(mesh.get_array(), dtype=float), np.nan).ravel()
    expect = ds["bed_snapshots"].sel(snapshot=0.25).values.astype(float).ravel()
    np.testing.assert_array_equal(shown, expect)
    assert "t = 0.25 rev" in ax.get_title()
    with pytest.raises(ValueError, match="snapshot=5"):
        plot_bed(ds, snapshot=5.0)
    with pytest.raises(ValueError, match="no bed snapshots"):
        plot_bed(ds.drop_vars("bed_snapshots"), snapshot=0.25)
    with pytest.raises(ValueError, match="no bed"):
        plot_bed(ds.drop_vars(["bed", "bed_snapshots"]))


def test_plot_bed_on_given_axes_without_colorbar(ds):
    fig, (a1, a2) = plt.subplots(1, 2)
    assert plot_bed(ds, ax=a2, colorbar=False) is a2
    assert len(fig.axes) == 2 and not a1.collections and a2.collections


def test_series_lines_and_units(ds):
    fig = plot_series(ds)
    ax_u, ax_d, ax_q = fig.axes  # twin flux axis is added last
    t = ds["time"].values
    u_lines = ax_u.get_lines()
    assert len(u_lines) == 2
    np.testing.assert_array_equal(u_lines[0].get_xdata(), t)
    np.testing.assert_array_equal(u_lines[0].get_ydata(), ds["uA_mid"].values)
    np.testing.assert_array_equal(u_lines[1].get_ydata(), ds["uB_mid"].values)
    np.testing.assert_array_equal(ax_q.get_lines()[0].get_ydata(), ds["q_mid"].values)
    np.testing.assert_array_equal(ax_d.get_lines()[0].get_ydata(), ds["delta_mid"].values)
    assert ax_u.get_ylabel().endswith("[ω R]")
    assert ax_q.get_ylabel().endswith("[ω R²]")
    assert ax_d.get_ylabel().endswith("[R]")
    assert ax_d.get_xlabel() == "time [rev]"
    assert len(ax_u.get_legend().get_texts()) == 3


def test_importing_plotting_picks_no_backend():
    code = "import sys, drumsweep.plotting; print('matplotlib.pyplot' in sys.modules)"
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "False"
