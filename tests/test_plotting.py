"""drumsweep.plotting (the drum cross-section and the mid-layer series), the sweep figures
of drumsweep.plotting.sweep and ``drumsweep plot``'s choice of a run and an image name."""

from __future__ import annotations

import math
import os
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


def _boxes_overlap(a, b):
    return a.x0 < b.x1 and b.x0 < a.x1 and a.y0 < b.y1 and b.y0 < a.y1


def _legend_outside(fig, legend, axes):
    """True if the legend's box overlaps none of ``axes`` (in the drawn figure)."""
    fig.canvas.draw()
    box = legend.get_window_extent()
    return not any(_boxes_overlap(box, ax.get_window_extent()) for ax in axes)


def test_series_stacked_panels_on_one_time_axis(ds):
    fig = plot_series(ds)
    panels = fig.axes
    assert len(panels) == 3  # q, u, delta; one y axis each: no twin axes
    t = ds["rev"].values
    shown = {ln.get_label(): (ax, ln) for ax in panels for ln in ax.get_lines()}
    names = {"q_mid": "$q(0)$", "uA_mid": "$u_A(0)$, small beads",
             "uB_mid": "$u_B(0)$, large beads", "delta_mid": r"$\delta(0)$"}
    where = {}
    for var, label in names.items():
        ax, line = shown[label]
        np.testing.assert_array_equal(line.get_xdata(), t)
        np.testing.assert_array_equal(line.get_ydata(), ds[var].values)
        assert line.get_linestyle() == "-"  # solid lines only
        where[var] = panels.index(ax)
    assert where == {"q_mid": 0, "uA_mid": 1, "uB_mid": 1, "delta_mid": 2}
    # one time axis, shared; stacked top to bottom without overlap
    assert all(ax.get_shared_x_axes().joined(panels[0], ax) for ax in panels)
    fig.canvas.draw()
    boxes = [ax.get_window_extent() for ax in panels]
    assert all(boxes[k].y0 > boxes[k + 1].y1 for k in range(2))
    assert panels[-1].get_xlabel() == "time [rev]" and not panels[0].get_xlabel()
    assert "q(0)" in panels[0].get_ylabel() and "u(0)" in panels[1].get_ylabel()
    assert r"\delta(0)" in panels[2].get_ylabel()
    # the u panel's legend is outside every panel; single-line panels need none
    assert panels[0].get_legend() is None and panels[2].get_legend() is None
    assert _legend_outside(fig, panels[1].get_legend(), panels)
    assert len({ln.get_color() for ax in panels for ln in ax.get_lines()}) == 4


@pytest.fixture(scope="module")
def moving():
    """The moving interface from a core at half fill: the outer segments turn."""
    return drumsweep.run(drumsweep.Params(model="moving", n_x=40, n_theta=200), "core", 1.0,
                         record_every_rev=0.01, progress=False)


def test_series_of_the_moving_interface_adds_the_segment_angles(moving):
    fig = plot_series(moving)
    assert len(fig.axes) == 4
    ax = fig.axes[3]
    lines = {ln.get_label(): ln for ln in ax.get_lines()}
    np.testing.assert_array_equal(lines["upper segment"].get_ydata(), moving["beta_upper"].values)
    np.testing.assert_array_equal(lines["lower segment"].get_ydata(), moving["beta_lower"].values)
    a = moving.attrs
    np.testing.assert_allclose(ax.get_yticks(), [a["param_beta_small_deg"], a["param_beta_large_deg"]])
    assert _legend_outside(fig, ax.get_legend(), fig.axes)
    with pytest.raises(ValueError, match="allowed 4"):
        plot_series(moving, axes=plt.subplots(3, 1)[1])


def test_bed_surface_follows_the_moving_segments(moving):
    """The drawn free surface is where the bed ends: hinged segments, not the chord."""
    from drumsweep.plotting import surface_line

    a = moving.attrs
    H, x_c, beta_a = a["H_over_R"], a["param_x_c"], a["param_beta_small_deg"]
    x, y, angles = surface_line(moving)
    up, low = float(moving["beta_upper"][-1]), float(moving["beta_lower"][-1])
    assert angles == (up, beta_a, low) and max(abs(up - beta_a), abs(low - beta_a)) > 1.0
    np.testing.assert_allclose(x[1:3], [-x_c, x_c])
    np.testing.assert_allclose(y[1:3], [-H, -H])
    np.testing.assert_allclose(np.hypot(x[[0, 3]], y[[0, 3]]), 1.0)  # the ends are on the wall
    turn = [math.degrees(math.atan2(y[0] - y[1], x[1] - x[0])),
            math.degrees(math.atan2(y[2] - y[3], x[3] - x[2]))]
    np.testing.assert_allclose(turn, [up - beta_a, low - beta_a], atol=1e-9)

    # bed cells (ring centres beyond the core) lie below the drawn line, empty cells above
    r, th = np.meshgrid(moving["r"].values, moving["theta"].values, indexing="ij")
    px, py = r * np.cos(th), r * np.sin(th)
    has_bed = ~np.isnan(moving["bed"].values)

    def mismatch(lx, ly):
        below = py < np.interp(px, lx, ly)
        far = np.abs(py - np.interp(px, lx, ly)) > 0.01  # off the line's own cells
        outer = r > abs(H) + 0.05
        return int(np.sum((below != has_bed) & far & outer))

    L = a["L_over_R"]
    assert mismatch(x, y) == 0
    assert mismatch(np.array([-L, L]), np.array([-H, -H])) > 20  # the chord alone is not
    ax = plot_bed(moving)
    line = _by_label(ax.get_lines(), "free surface")
    assert len(line.get_xdata()) == 4


def test_bed_legend_explains_the_surface_and_rotation(ds):
    ax = plot_bed(ds)
    texts = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "free surface at 29.2\N{DEGREE SIGN}" in texts[0] and "flowing layer" in texts[0]
    assert "clockwise" in texts[1]
    handle = ax.get_legend().legend_handles[0]
    assert handle.get_color() == _by_label(ax.get_lines(), "free surface").get_color()
    fig = ax.figure
    fig.canvas.draw()
    wall = _by_label(ax.patches, "drum wall")
    assert not _boxes_overlap(ax.get_legend().get_window_extent(), wall.get_window_extent())
    assert plot_bed(ds, colorbar=False, legend=False).get_legend() is None


def test_importing_plotting_picks_no_backend():
    code = "import sys, drumsweep.plotting; print('matplotlib.pyplot' in sys.modules)"
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "False"


# ------------------------------------------------------------------ the regime map
OMEGA = [0.75, 1.5, 2.25, 3.0]
FILL = [0.25, 0.5, 0.6, 0.7]  # not evenly spaced
RATIO = [1 / 3, 0.5]


def synthetic_sweep():
    """A flat sweep over omega_rpm x fill x size_ratio (C order) with chosen metrics.

    Regimes: "streaks" at fill 0.5 below 2 rpm, "none" from 2.25 rpm at fill 0.25 and
    at 3 rpm, else "partial"; run 5 failed ("error") and run 30 is pending.
    """
    import json

    import xarray as xr

    from drumsweep import Params

    pts = [(o, f, s) for o in OMEGA for f in FILL for s in RATIO]
    regime, pen, count, status = [], [], [], []
    for k, (o, f, s) in enumerate(pts):
        if f == 0.5 and o < 2:
            regime.append("streaks"), pen.append(0.8 + 0.1 * (o == 0.75)), count.append(5)
        elif (o >= 2.25 and f == 0.25) or o == 3.0:
            regime.append("none"), pen.append(0.0), count.append(0)
        else:
            regime.append("partial"), pen.append(round(0.2 + 0.1 * (k % 7), 2)), count.append(1)
        status.append("error" if k == 5 else "pending" if k == 30 else "ok")
    coords = {"run": np.arange(len(pts))}
    for i, name in enumerate(("omega_rpm", "fill", "size_ratio")):
        meta = Params.field_meta(name)
        coords[name] = ("run", [p[i] for p in pts],
                        {"units": meta["units"], "long_name": meta["long_name"]})
    return xr.Dataset(
        {"regime": ("run", regime), "streak_penetration": ("run", pen),
         "streak_count": ("run", count), "status": ("run", status),
         "streak_index": ("run", np.full(len(pts), 0.8))},
        coords=coords,
        attrs={"sweep_axes": json.dumps([["omega_rpm"], ["fill"], ["size_ratio"]]),
               "sweep_name": "synthetic"})


def _panel(fig, k=0):
    ax = fig.axes[k]
    return ax, _by_label(ax.collections, "regime cells"), _by_label(ax.collections,
                                                                    "regime boundaries")


def _panel_grid(sw, ratio):
    """(labels, penetration, counts) of one size ratio on (fill, omega) as the test expects."""
    labels = np.empty((len(FILL), len(OMEGA)), dtype=object)
    pen = np.zeros(labels.shape)
    for k in range(sw.sizes["run"]):
        p = sw.isel(run=k)
        if not math.isclose(float(p.size_ratio), ratio):
            continue
        i, j = FILL.index(float(p.fill)), OMEGA.index(float(p.omega_rpm))
        st = str(p.status.values)
        labels[i, j] = "" if st == "pending" else str(p.regime.values) if st == "ok" else "failed"
        pen[i, j] = float(p.streak_penetration)
    return labels, pen


def test_regime_cells_are_sized_by_the_grid():
    from drumsweep.plotting.sweep import cell_edges, plot_regime

    fig = plot_regime(synthetic_sweep(), "omega_rpm", "fill", facet="size_ratio")
    for k in range(2):
        ax, mesh, _ = _panel(fig, k)
        c = mesh.get_coordinates()  # (rows + 1, cols + 1, 2) corners
        np.testing.assert_allclose(c[0, :, 0], [0.375, 1.125, 1.875, 2.625, 3.375])
        # halfway between values; the first and last cells reach half their spacing
        np.testing.assert_allclose(c[:, 0, 1], [0.125, 0.375, 0.55, 0.65, 0.75])
        assert ax.get_ylim() == pytest.approx((0.125, 0.75))
        np.testing.assert_allclose(ax.get_yticks(), FILL)
    # geometric progressions on a log axis with geometric midpoints; text at 0, 1, 2
    edges, scale = cell_edges(np.array([0.005, 0.01, 0.02]))
    assert scale == "log"
    np.testing.assert_allclose(edges, 0.01 * np.sqrt(2.0) ** np.array([-3, -1, 1, 3]))
    assert cell_edges(np.array([0.1, 0.2, 0.3]))[1] == "linear"
    np.testing.assert_allclose(cell_edges(np.array(["a", "b"]))[0], [-0.5, 0.5, 1.5])


def test_regime_colours_are_categories_shaded_by_penetration():
    from matplotlib.colors import to_rgb

    from drumsweep.plotting import sweep as plots

    sw = synthetic_sweep()
    fig = plots.plot_regime(sw, "omega_rpm", "fill", facet="size_ratio")
    for k, ratio in enumerate(RATIO):
        ax, mesh, _ = _panel(fig, k)
        rgba = np.asarray(mesh.get_array())
        labels, pen = _panel_grid(sw, ratio)
        for i, j in np.ndindex(labels.shape):
            name, got = labels[i, j], rgba[i, j]
            if name == "":
                assert got[3] == 0.0  # not run: blank
                continue
            base = np.array(to_rgb(plots.REGIME_COLOURS.get(name, plots.FAILED_COLOUR)))
            if name in ("partial", "streaks"):
                w = plots.SHADE_FLOOR + (1 - plots.SHADE_FLOOR) * pen[i, j]
                np.testing.assert_allclose(got[:3], 1 - w * (1 - base))
            else:
                np.testing.assert_allclose(got[:3], base)
        # the failed run is marked with a cross at its grid point
        crosses = _by_label(ax.get_lines(), "failed")
        failed = [(OMEGA[j], FILL[i]) for i, j in zip(*np.nonzero(labels == "failed"))]
        assert sorted(zip(crosses.get_xdata(), crosses.get_ydata())) == sorted(failed)
    # three distinct hues, not one colour scale; deeper colour for a longer streak
    colours = [np.array(to_rgb(c)) for c in plots.REGIME_COLOURS.values()]
    assert min(np.abs(a - b).max() for a in colours for b in colours if a is not b) > 0.3
    light, deep = plots.cell_colours(np.array([["partial", "partial"]], dtype=object),
                                     np.array([[0.3, 0.9]]))[0]
    assert deep[:3].sum() < light[:3].sum() - 0.3


def test_regime_boundaries_lie_between_different_labels():
    from drumsweep.plotting.sweep import plot_regime

    sw = synthetic_sweep()
    fig = plot_regime(sw, "omega_rpm", "fill", facet="size_ratio")
    xe = [0.375, 1.125, 1.875, 2.625, 3.375]
    ye = [0.125, 0.375, 0.55, 0.65, 0.75]
    for k, ratio in enumerate(RATIO):
        _, _, lines = _panel(fig, k)
        labels, _ = _panel_grid(sw, ratio)
        expect = set()
        for i, j in np.ndindex(labels.shape):
            a = labels[i, j]
            if j + 1 < len(OMEGA) and a and labels[i, j + 1] and labels[i, j + 1] != a:
                expect.add(((xe[j + 1], ye[i]), (xe[j + 1], ye[i + 1])))
            if i + 1 < len(FILL) and a and labels[i + 1, j] and labels[i + 1, j] != a:
                expect.add(((xe[j], ye[i + 1]), (xe[j + 1], ye[i + 1])))
        got = {tuple(tuple(round(float(v), 9) for v in p) for p in seg) for seg in lines.get_segments()}
        expect = {tuple(tuple(round(v, 9) for v in p) for p in seg) for seg in expect}
        assert got == expect and len(expect) >= 6


def test_regime_axes_carry_physical_names_and_units():
    from drumsweep import Params
    from drumsweep.plotting.sweep import axis_label, plot_regime

    fig = plot_regime(synthetic_sweep(), "omega_rpm", "fill", facet="size_ratio")
    ax = fig.axes[0]
    assert ax.get_xlabel() == "drum rotation rate [rpm]"
    assert ax.get_ylabel() == Params.field_meta("fill")["long_name"] == "fill fraction"
    assert fig.axes[1].get_title() == "size ratio d_small/d_large = 0.5"
    assert axis_label("d_small") == "small-bead diameter [m]"
    assert axis_label("f_c_offset").startswith("offset of the")
    assert axis_label("case") == "case"
    # the numbers in the cells are the streak counts of the runs that have one
    counts = sorted(t.get_text() for t in ax.texts)
    assert counts.count("5") == 2 and "0" in counts and "1" in counts


def test_regime_key_sits_outside_the_data_in_readable_type():
    from drumsweep.plotting.sweep import plot_regime

    fig = plot_regime(synthetic_sweep(), "omega_rpm", "fill", facet="size_ratio")
    fig.canvas.draw()
    panels, key = fig.axes[:2], fig.axes[2]
    assert [t.get_text() for t in key.get_yticklabels()] == [
        "streaks", "partial", "none", "failed", "not run yet", "n: streak count"]
    assert key.get_xlabel() == "streak penetration"
    box = key.get_tightbbox()
    assert not any(_boxes_overlap(box, ax.get_window_extent()) for ax in panels)
    sizes = [t.get_fontsize() for ax in fig.axes for t in
             [*ax.texts, ax.xaxis.label, ax.yaxis.label, *ax.get_xticklabels(),
              *ax.get_yticklabels()] if t.get_text()]
    assert min(sizes) >= 8


def test_regime_palette_survives_colour_blindness():
    """Every pair of labels stays apart (CAM02-UCS distance) for the three dichromacies."""
    cs = pytest.importorskip("colorspacious", reason="needs the test extras (colorspacious)")
    from matplotlib.colors import to_rgb

    from drumsweep.plotting import sweep as plots

    colours = np.array([to_rgb(c) for c in
                        [*plots.REGIME_COLOURS.values(), plots.FAILED_COLOUR]])
    palest = plots.cell_colours(np.array([list(plots.SHADED)], dtype=object),
                                np.zeros((1, 2)))[0, :, :3]
    colours = np.vstack([colours, palest])
    for cvd in ("deuteranomaly", "protanomaly", "tritanomaly"):
        seen = np.clip(cs.cspace_convert(colours, {"name": "sRGB1+CVD", "cvd_type": cvd,
                                                   "severity": 100}, "sRGB1"), 0, 1)
        ucs = cs.cspace_convert(seen, "sRGB1", "CAM02-UCS")
        d = np.linalg.norm(ucs[:, None] - ucs[None, :], axis=-1)
        np.fill_diagonal(d, np.inf)
        assert d[:4, :4].min() > 15, cvd  # the full colours of none, partial, streaks, failed
        assert d[1, 2] > 25, cvd  # partial and streaks
        assert d[0, 4:].min() > 12, cvd  # "none" and the palest partial or streaks cell


# ------------------------------------------------- drumsweep plot: one run of a sweep
@pytest.fixture(scope="module")
def sweep_file(tmp_path_factory):
    from sweep_helpers import shared_sweep

    return shared_sweep(tmp_path_factory)


def _drawn(argv):
    """The figure ``drumsweep plot ARGV`` draws, and the parsed arguments."""
    import xarray as xr

    from drumsweep.cli import build_parser

    args = build_parser().parse_args(["plot", *argv, "-o", "unused.png"])
    with xr.open_dataset(args.input) as sweep:
        return args.draw(sweep, args), args


@pytest.mark.parametrize("choose", [["--run", "7"], ["--sel", "omega_rpm=1.5", "--sel", "fill=0.35"]])
def test_plot_bed_and_series_of_one_run_of_a_sweep(sweep_file, choose):
    import xarray as xr

    with xr.open_dataset(sweep_file) as sw:
        if choose[0] == "--run":
            k = 7
        else:  # size_ratio not given: its middle value, the lower one of two
            k = int(np.nonzero((sw.omega_rpm.values == 1.5) & (sw.fill.values == 0.35)
                               & (sw.size_ratio.values == sw.size_ratio.values.min()))[0][0])
        bed = sw["bed"].isel(run=k).values.astype(float)
        q = sw["q_mid"].isel(run=k).values
    fig, args = _drawn(["bed", sweep_file, *choose])
    mesh = _by_label(fig.axes[0].collections, "bed")
    shown = np.ma.filled(np.ma.asarray(mesh.get_array(), dtype=float), np.nan)
    np.testing.assert_array_equal(shown.ravel(), bed.ravel())
    assert f"tiny run {k}," in fig.axes[0].get_title() and args.drawn.startswith(f" run {k} (")
    fig, _ = _drawn(["series", sweep_file, *choose])
    np.testing.assert_array_equal(fig.axes[0].get_lines()[0].get_ydata(), q)


@pytest.mark.parametrize("argv, words", [
    (["bed"], "is a sweep of 12 runs: choose one with --run N (0 to 11) or --sel"),
    (["bed", "--run", "12"], "run=12 is invalid: allowed 0 to 11"),
    (["series", "--sel", "fill=0.9"], "fill=0.9 is invalid"),
    (["series", "--sel", "omega=1"], "'omega' is not an axis"),
    (["bed", "--run", "1", "--sel", "fill=0.5"], "not allowed with argument --run"),
])
def test_plot_one_run_of_a_sweep_errors(sweep_file, tmp_path, capsys, argv, words):
    from sweep_helpers import main

    png = tmp_path / "x.png"
    assert main(["plot", argv[0], sweep_file, *argv[1:], "-o", str(png)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("drumsweep: error: ") and words in err and err.count("\n") == 1
    assert not png.exists()


def test_a_sel_between_axis_values_says_which_value_it_drew(sweep_file, tmp_path, capsys):
    from sweep_helpers import main

    png = tmp_path / "x.png"
    assert main(["plot", "bed", sweep_file, "--sel", "fill=0.37", "--sel", "omega_rpm=1.5",
                 "-o", str(png)]) == 0
    err = capsys.readouterr().err
    assert err == "note: --sel fill=0.37 drew the nearest value of the axis, fill = 0.35\n"


def test_plot_run_flags_on_a_run_file(ds, tmp_path, capsys):
    from sweep_helpers import main

    path = tmp_path / "run.nc"
    drumsweep.write_netcdf(ds, str(path))
    assert main(["plot", "bed", str(path), "--run", "0", "-o", str(tmp_path / "b.png")]) == 2
    assert "is not a sweep's file" in capsys.readouterr().err


def test_default_image_name_does_not_repeat_the_figure(sweep_file, tmp_path, capsys):
    import shutil

    from sweep_helpers import main

    from drumsweep.cli.plot import default_image

    assert default_image("drumsweep-regime.nc", "regime") == "drumsweep-regime-map.png"
    assert default_image("out/tiny.nc", "regime") == "out/tiny-regime.png"
    assert default_image("a_beds.nc", "beds") == "a_beds-grid.png"
    assert default_image("regimes.nc", "regime") == "regimes-regime.png"
    copy = tmp_path / "drumsweep-regime.nc"
    shutil.copy(sweep_file, copy)
    assert main(["plot", "regime", str(copy)]) == 0
    assert sorted(os.listdir(tmp_path)) == ["drumsweep-regime-map.png", "drumsweep-regime.nc"]
    assert "drumsweep-regime-map.png: regime of" in capsys.readouterr().out
