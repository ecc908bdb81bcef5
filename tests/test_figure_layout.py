"""Every figure drumsweep draws fits its page: no text outside the figure, no two texts on
top of each other (tick labels, titles, keys, the counts in the cells), at the size it is
drawn and written."""

from __future__ import annotations

import json
import itertools

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
import xarray as xr  # noqa: E402
from matplotlib.text import Text  # noqa: E402
from sweep_helpers import shared_sweep  # noqa: E402

from drumsweep import Params, run  # noqa: E402
from drumsweep.plotting import plot_bed, plot_series  # noqa: E402
from drumsweep.plotting.sweep import plot_beds, plot_probability, plot_regime  # noqa: E402


def text_problems(fig) -> list[str]:
    """Texts of ``fig`` that lie outside it or overlap another text, as written to a file.

    Only the texts the renderer draws count (tick labels beyond the axis limits, or of
    hidden axes, exist but are not drawn)."""
    drawn = []
    original = Text.draw

    def record(self, renderer):
        original(self, renderer)
        if self.get_visible() and self.get_text().strip() and self.get_alpha() != 0:
            bb = self.get_window_extent(renderer)
            if bb.width > 0 and bb.height > 0:
                drawn.append((self.get_text(), bb))

    Text.draw = record
    try:
        fig.canvas.draw()
    finally:
        Text.draw = original
    page = fig.bbox
    boxes = drawn
    problems = [f"{s!r} outside the figure" for s, bb in boxes
                if bb.x0 < page.x0 - 1 or bb.y0 < page.y0 - 1 or bb.x1 > page.x1 + 1
                or bb.y1 > page.y1 + 1]
    for (s1, b1), (s2, b2) in itertools.combinations(boxes, 2):
        w = min(b1.x1, b2.x1) - max(b1.x0, b2.x0)
        h = min(b1.y1, b2.y1) - max(b1.y0, b2.y0)
        if w > 1 and h > 1:  # more than a pixel each way
            problems.append(f"{s1!r} overlaps {s2!r}")
    return problems


@pytest.fixture(scope="module")
def moving_run():
    return run(Params(model="moving", n_x=40, n_theta=160), "core", 0.5,
               record_every_rev=0.0125, snapshot_every_rev=0.25, progress=False)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    with xr.open_dataset(shared_sweep(tmp_path_factory)) as ds:
        return ds.load()


def ensemble() -> xr.Dataset:
    """A flat sweep over omega_rpm x fill x size_ratio x f_c_offset with made-up regimes."""
    axes = {"omega_rpm": [0.5, 0.75, 1.0, 1.25, 1.5, 2.0, 2.5, 3.0],
            "fill": [0.3, 0.4, 0.5, 0.6, 0.7], "size_ratio": [1 / 3, 0.5, 2 / 3],
            "f_c_offset": [0.0, 0.005, 0.01]}
    pts = list(itertools.product(*axes.values()))
    rng = np.random.default_rng(5)
    coords = {"run": np.arange(len(pts))}
    for i, name in enumerate(axes):
        meta = (Params.field_meta(name) if name != "f_c_offset"
                else {"units": "1", "long_name": "offset of the tracked f_c"})
        coords[name] = ("run", [p[i] for p in pts], {"units": meta["units"],
                                                     "long_name": meta["long_name"]})
    regime = rng.choice(["none", "partial", "streaks"], len(pts), p=[0.2, 0.2, 0.6])
    count = np.where(regime == "streaks", rng.integers(2, 12, len(pts)), 0)
    return xr.Dataset({"regime": ("run", regime), "status": ("run", ["ok"] * len(pts)),
                       "streak_count": ("run", count)},
                      coords=coords, attrs={"sweep_axes": json.dumps([[n] for n in axes]),
                                            "sweep_name": "ensemble"})


FIGURES = {
    "bed": lambda r, s: plot_bed(r).figure,
    "series": lambda r, s: plot_series(r),
    "regime": lambda r, s: plot_regime(s, "omega_rpm", "fill"),
    "regime facets": lambda r, s: plot_regime(s, "omega_rpm", "fill", facet="size_ratio"),
    "beds": lambda r, s: plot_beds(s, "omega_rpm", "fill"),
    "probability": lambda r, s: plot_probability(ensemble(), "omega_rpm", "fill"),
    "probability facets": lambda r, s: plot_probability(ensemble(), "omega_rpm", "fill",
                                                        facet="size_ratio"),
}


@pytest.mark.parametrize("kind", list(FIGURES))
def test_no_text_leaves_the_figure_or_covers_another(kind, moving_run, tiny):
    fig = FIGURES[kind](moving_run, tiny)
    try:
        assert text_problems(fig) == []
    finally:
        plt.close("all")


@pytest.mark.parametrize("kind", ["bed", "beds", "regime"])
def test_vector_files_hold_beds_as_images(kind, moving_run, tiny, tmp_path):
    fig = FIGURES[kind](moving_run, tiny)
    try:
        fig.savefig(tmp_path / "f.svg")
    finally:
        plt.close("all")
    svg = (tmp_path / "f.svg").read_text()
    if kind != "regime":
        assert "<image" in svg
    # a path per bed cell would be thousands (20 x 160 cells per bed here)
    assert svg.count("<path") < 400 and (tmp_path / "f.svg").stat().st_size < 2e6


def test_a_chattering_series_is_drawn_as_its_running_mean_over_the_faint_trace(moving_run):
    from drumsweep.plotting.run import CHATTER_WINDOW_REV

    ds = moving_run.copy()
    t = ds["rev"].values
    chatter = 0.4 + 0.1 * np.where(np.arange(len(t)) % 2 == 0, 1.0, -1.0)
    ds["q_mid"] = ("rev", chatter)
    fig = plot_series(ds)
    try:
        raw, mean = fig.axes[0].get_lines()[:2]
        np.testing.assert_array_equal(raw.get_ydata(), chatter)
        assert raw.get_alpha() < 0.5 and mean.get_alpha() is None
        n = int(round(CHATTER_WINDOW_REV / np.median(np.diff(t))))
        inner = mean.get_ydata()[n:-n]
        assert np.all(np.abs(inner - 0.4) <= 0.1 / n + 1e-12)  # the band's middle
        # a smooth series stays one line
        assert len(fig.axes[2].get_lines()) == 1
        assert text_problems(fig) == []
    finally:
        plt.close("all")


def test_the_check_sees_clipped_and_overlapping_text():
    fig, ax = plt.subplots(figsize=(3, 2))
    ax.set_title("a title far too long for a figure this small, it runs off both edges")
    ax.text(0.5, 0.5, "here")
    ax.text(0.5, 0.5, "there")
    try:
        problems = text_problems(fig)
    finally:
        plt.close(fig)
    assert any("outside the figure" in p for p in problems)
    assert "'here' overlaps 'there'" in problems
