"""Streak metrics on synthetic bed images with known answers (docs/analysis.md)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import xarray as xr
from hypothesis import given, settings
from hypothesis import strategies as st

from drumsweep import analysis as A

N_R, N_THETA = 100, 800
R = (np.arange(N_R) + 0.5) / N_R
THETA = (np.arange(N_THETA) + 0.5) * 2.0 * math.pi / N_THETA
RR, TT = np.meshgrid(R, THETA, indexing="ij")
DR = 1.0 / N_R


def in_bed(img: np.ndarray, H: float = 0.0) -> np.ndarray:
    """NaN above the chord ``r sin(theta) = -H`` and, for H > 0, inside r < H."""
    out = np.array(img, dtype=float)
    out[RR * np.sin(TT) > -H] = np.nan
    if H > 0:
        out[RR < H] = np.nan
    return out


def pattern(angles=(), rc=0.7, r_end=1.0, width=0.1, background=0.0, streak=1.0) -> np.ndarray:
    """Core of small beads (r < rc) plus straight radial strips of ``width`` [R] (no NaN)."""
    img = np.where(RR < rc, 1.0, background)
    for a in angles:
        along = RR * np.cos(TT - a)
        across = RR * np.sin(TT - a)
        img = np.where((along > 0) & (np.abs(across) < 0.5 * width) & (RR < r_end), streak, img)
    return img


def spread(k: int, lo: float = math.pi, hi: float = 2.0 * math.pi) -> np.ndarray:
    """k angles evenly inside (lo, hi)."""
    return lo + (np.arange(k) + 0.5) * (hi - lo) / k


def metrics(img, rc=0.7):
    return A.bed_metrics(img, R, THETA, rc)


# --- reference states ---------------------------------------------------------------------------


@pytest.mark.parametrize("rc", [0.7, None])
def test_segregated_core_has_no_streaks(rc):
    m = metrics(in_bed(pattern()), rc)
    assert m == {
        "streak_count": 0,
        "streak_penetration": 0.0,
        "streak_index": 0.0,
        "regime": "none",
    }


def test_core_radius_estimate():
    assert A.estimate_core_radius(in_bed(pattern(rc=0.7)), R) == pytest.approx(0.70, abs=1e-9)
    assert A.estimate_core_radius(in_bed(pattern(rc=0.75), H=0.4), R) == pytest.approx(
        0.75, abs=1e-9
    )
    # five 0.1-wide streaks cover less than half of every ring: the estimate is unchanged
    # (the crossing is interpolated towards the streaks' share, within half a ring)
    assert A.estimate_core_radius(in_bed(pattern(spread(5))), R) == pytest.approx(0.70, abs=DR / 2)
    assert A.estimate_core_radius(in_bed(np.full((N_R, N_THETA), 0.5)), R) == 1.0
    assert A.estimate_core_radius(in_bed(np.zeros((N_R, N_THETA))), R) == 0.0


@pytest.mark.parametrize("k", [1, 2, 3, 5, 8])
def test_k_streaks_to_the_wall(k):
    img = in_bed(pattern(spread(k)))
    for rc in (0.7, None):
        m = metrics(img, rc)
        assert m["streak_count"] == k
        assert m["streak_penetration"] == pytest.approx(1.0)
        assert 0.8 < m["streak_index"] <= 1.0
        assert m["regime"] == ("streaks" if k >= 2 else "partial")


def test_thin_streaks_are_resolved():
    # 0.04 R is 5 cells at the wall; the defaults resolve it (0.03 R they do not)
    m = metrics(in_bed(pattern(spread(8), width=0.04)))
    assert m["streak_count"] == 8
    assert m["streak_penetration"] == pytest.approx(1.0)


@pytest.mark.parametrize("r_end, expected", [(0.85, 0.5), (0.8, 1 / 3), (0.94, 0.8)])
def test_partial_streaks(r_end, expected):
    m = metrics(in_bed(pattern(spread(3), r_end=r_end)))
    assert m["streak_count"] == 3
    # tip = outer edge of the last ring, exact on this grid
    assert m["streak_penetration"] == pytest.approx(expected, abs=1e-9)
    assert m["streak_index"] > 0.8
    assert m["regime"] == ("streaks" if expected >= A.REGIME_WALL_PENETRATION - 1e-9 else "partial")


def test_nubs_and_detached_blobs_are_not_streaks():
    nubs = in_bed(pattern(spread(4), r_end=0.7 + A.STREAK_MIN_LENGTH - 0.01))
    assert metrics(nubs)["streak_count"] == 0
    blobs = pattern()
    blobs[(RR > 0.8) & (RR < 0.95) & (np.abs(TT - 1.5 * math.pi) < 0.1)] = 1.0
    m = metrics(in_bed(blobs))
    assert m["streak_count"] == 0
    assert m["streak_index"] > 0.5  # contrast without a core-attached finger
    # a wedge over 40 % of the bed arc is a widened core, not a finger
    wedge = pattern()
    wedge[(RR >= 0.7) & (TT > 1.1 * math.pi) & (TT < 1.5 * math.pi)] = 1.0
    assert metrics(in_bed(wedge))["streak_count"] == 0


def test_uniform_mixture():
    m = metrics(in_bed(np.full((N_R, N_THETA), 0.5)))
    assert m == {
        "streak_count": 0,
        "streak_penetration": 0.0,
        "streak_index": 0.0,
        "regime": "none",
    }
    # a small-rich mixture is not a streak either: one run covers each whole ring
    assert metrics(in_bed(np.full((N_R, N_THETA), 0.9)))["streak_count"] == 0


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_pixel_noise(seed):
    img = in_bed(np.random.default_rng(seed).uniform(size=(N_R, N_THETA)))
    for rc in (0.7, None):
        m = metrics(img, rc)
        assert m["streak_count"] == 0
        # independent noise coarse-grained over N = 3 x 5 cells: index ~ 1/(3 N)
        assert m["streak_index"] == pytest.approx(1.0 / 45.0, rel=0.15)


def test_streaks_survive_noise():
    rng = np.random.default_rng(7)
    clean = pattern(spread(5))
    img = in_bed(np.clip(clean + rng.uniform(-0.35, 0.35, clean.shape), 0.0, 1.0))
    m = metrics(img)
    assert m["streak_count"] == 5
    assert m["streak_penetration"] == pytest.approx(1.0)
    assert m["regime"] == "streaks"


def test_diluted_streaks_on_mixed_background():
    sharp = in_bed(pattern(spread(3)))
    img = 0.2 + 0.6 * sharp  # streaks 0.8 on a background of 0.2
    m = metrics(img)
    assert m["streak_count"] == 3
    assert m["streak_penetration"] == pytest.approx(1.0)
    # the map is linear: variances scale by 0.36, while the largest variance for the
    # ring mean m = 0.2 + 0.6 p grows from p (1 - p) to m (1 - m); p = streak share
    p = np.nanmean(sharp[R >= 0.72])
    mean = 0.2 + 0.6 * p
    expected = metrics(sharp)["streak_index"] * 0.36 * p * (1 - p) / (mean * (1 - mean))
    assert m["streak_index"] == pytest.approx(expected, rel=0.05)
    assert 0.1 < m["streak_index"] < 0.2


# --- periodicity and the empty sector -----------------------------------------------------------


def test_streak_across_the_seam_counts_once():
    # fill > 1/2 (H = -0.3): the bed crosses theta = 0 near the wall
    on_seam = metrics(in_bed(pattern([0.0]), H=-0.3))
    assert on_seam["streak_count"] == 1
    assert on_seam["streak_penetration"] == pytest.approx(1.0)
    # no empty sector at all: every ring is periodic
    full = A.bed_metrics(pattern([0.0, 0.5 * math.pi]), R, THETA, 0.7)
    assert full["streak_count"] == 2
    # the same streak away from the seam
    away = metrics(in_bed(pattern([1.5 * math.pi]), H=-0.3))
    assert on_seam["streak_index"] == pytest.approx(away["streak_index"], abs=0.01)


def test_streaks_touching_the_empty_sector():
    # half of each streak is cut by the free surface at theta = pi and at theta = 2 pi
    for angles, k in (
        ([math.pi], 1),
        ([2.0 * math.pi], 1),
        ([math.pi, 2.0 * math.pi], 2),
        ([math.pi + 0.02, 1.5 * math.pi, 2.0 * math.pi - 0.02], 3),
    ):
        m = metrics(in_bed(pattern(angles)))
        assert m["streak_count"] == k, angles
        assert m["streak_penetration"] == pytest.approx(1.0)


def test_fill_quarter_geometry():
    # H = +0.4: no bed inside r < 0.4 nor above the chord; core 0.4 < r < 0.75
    lo, hi = 1.5 * math.pi - 0.55, 1.5 * math.pi + 0.55
    assert metrics(in_bed(pattern(rc=0.75), H=0.4), None)["regime"] == "none"
    for k in (1, 3, 5):
        img = in_bed(pattern(spread(k, lo, hi), rc=0.75), H=0.4)
        for rc in (0.75, None):
            m = metrics(img, rc)
            assert m["streak_count"] == k
            assert m["streak_penetration"] == pytest.approx(1.0)
            assert m["streak_index"] > 0.8


def test_core_radius_given_too_small_or_too_large():
    img = in_bed(pattern(spread(3)))
    # the core reaches past 0.6: its full rings are core, streaks attach to them
    assert metrics(img, 0.6)["streak_count"] == 3
    assert metrics(img, 0.6)["streak_penetration"] == pytest.approx(1.0)
    assert metrics(img, 0.75)["streak_count"] == 3
    # nothing outside a core that fills the drum
    assert metrics(img, 1.0)["streak_count"] == 0


def test_rolling_the_whole_image_changes_nothing():
    img = in_bed(pattern(spread(3), r_end=0.9), H=-0.3)
    ref = metrics(img)
    for shift in (1, 137, 400, 799):
        m = metrics(np.roll(img, shift, axis=1))
        assert m["streak_count"] == ref["streak_count"] == 3
        assert m["streak_penetration"] == pytest.approx(ref["streak_penetration"], abs=1e-12)
        assert m["streak_index"] == pytest.approx(ref["streak_index"], abs=1e-12)


@settings(max_examples=25, deadline=None)
@given(k=st.integers(1, 6), shift=st.floats(0.0, 1.0), width=st.floats(0.05, 0.12))
def test_rotating_streaks_within_the_bed_keeps_the_count(k, shift, width):
    # k streaks 0.4 rad apart, the group moved anywhere inside the bed sector
    span = 0.4 * (k - 1)
    start = math.pi + 0.1 + shift * (math.pi - 0.2 - span)
    m = metrics(in_bed(pattern(start + 0.4 * np.arange(k), width=width)))
    assert m["streak_count"] == k
    assert m["streak_penetration"] == pytest.approx(1.0)


# --- regime, dataset, input checks --------------------------------------------------------------


def test_regime_thresholds():
    assert A.regime(0, 0.0) == "none"
    assert A.regime(1, 1.0) == "partial"
    assert A.regime(2, A.REGIME_WALL_PENETRATION) == "streaks"
    assert A.regime(5, A.REGIME_WALL_PENETRATION - 0.01) == "partial"
    assert set(A.REGIMES) == {"none", "partial", "streaks"}


def _run_dataset(attrs):
    snaps = np.stack(
        [in_bed(pattern()), in_bed(pattern(spread(2), r_end=0.85)), in_bed(pattern(spread(4)))]
    ).astype(np.float32)
    return xr.Dataset(
        {"bed": (("r", "theta"), snaps[-1]), "bed_snapshots": (("snapshot", "r", "theta"), snaps)},
        coords={"r": R, "theta": THETA, "snapshot": [1.0, 2.0, 3.0]},
        attrs=attrs,
    )


@pytest.mark.parametrize("attrs", [{"core_radius": 0.7}, {}, {"core_radius": "none"}])
def test_dataset_metrics(attrs, tmp_path):
    out = A.dataset_metrics(_run_dataset(attrs))
    out.to_netcdf(tmp_path / "metrics.nc")  # string and integer variables are netCDF-safe
    assert int(out["streak_count"]) == 4
    assert str(out["regime"].values) == "streaks"
    assert float(out["core_radius"]) == pytest.approx(0.7)
    assert out["streak_count_snapshots"].dims == ("snapshot",)
    assert out["streak_count_snapshots"].values.tolist() == [0, 2, 4]
    assert out["streak_penetration_snapshots"].values == pytest.approx([0.0, 0.5, 1.0])
    assert out["regime_snapshots"].values.tolist() == ["none", "partial", "streaks"]
    assert out["snapshot"].values.tolist() == [1.0, 2.0, 3.0]
    for name in (
        "streak_count",
        "streak_penetration",
        "streak_index",
        "regime",
        "streak_index_snapshots",
        "core_radius",
    ):
        assert out[name].attrs["units"] and out[name].attrs["long_name"]


def test_dataset_metrics_without_snapshots():
    ds = _run_dataset({"core_radius": 0.7}).drop_vars(["bed_snapshots", "snapshot"])
    out = A.dataset_metrics(ds)
    assert "streak_count_snapshots" not in out
    assert int(out["streak_count"]) == 4


@pytest.mark.parametrize(
    "bad",
    [
        lambda: A.streak_count(np.zeros((N_R, N_THETA)), R[:-1], THETA),
        lambda: A.streak_count(np.zeros((N_R, N_THETA)), R, THETA[:400]),
        lambda: A.streak_count(np.zeros(N_R), R, THETA),
        lambda: A.streak_count(np.zeros((N_R, N_THETA)), R, THETA, core_radius=1.5),
        lambda: A.streak_count(np.zeros((N_R, 400)), R, THETA[:400]),  # covers [0, pi) only
    ],
)
def test_invalid_input(bad):
    with pytest.raises(ValueError, match="invalid"):
        bad()


def _numpy_box_mean(img: np.ndarray, half_r: int, half_t: int) -> np.ndarray:
    """The coarse-graining written with NumPy running sums: the kernel's specification."""
    finite = np.isfinite(img)
    val = np.where(finite, img, 0.0)
    cnt = finite.astype(np.float64)

    def along_theta(a):
        if half_t == 0:
            return a
        n = a.shape[1]
        h = min(half_t, (n - 1) // 2)
        ext = np.concatenate([a[:, n - h:], a, a[:, :h]], axis=1)
        c = np.concatenate([np.zeros((a.shape[0], 1)), np.cumsum(ext, axis=1)], axis=1)
        return c[:, 2 * h + 1:] - c[:, :n]

    def along_r(a):
        if half_r == 0:
            return a
        n = a.shape[0]
        c = np.concatenate([np.zeros((1, a.shape[1])), np.cumsum(a, axis=0)], axis=0)
        return c[np.minimum(np.arange(n) + half_r + 1, n)] - c[np.maximum(np.arange(n) - half_r, 0)]

    s, k = along_r(along_theta(val)), along_r(along_theta(cnt))
    out = np.full(img.shape, np.nan)
    np.divide(s, k, out=out, where=finite)
    return out


@pytest.mark.parametrize("seed", range(6))
def test_compiled_box_mean_is_the_numpy_running_sum_bit_for_bit(seed):
    rng = np.random.default_rng(seed)
    n_r, n_t = int(rng.integers(1, 30)), int(rng.integers(8, 200))
    img = rng.random((n_r, n_t))
    img[rng.random(img.shape) < 0.25] = np.nan
    for half_r, half_t in [(0, 0), (0, 3), (2, 0), (1, 2), (3, 150)]:
        got = A._box_mean(img, half_r, half_t)
        want = _numpy_box_mean(img, half_r, half_t)
        assert np.array_equal(got, want, equal_nan=True), (half_r, half_t)


def _py_runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Maximal runs of True in a periodic 1-D mask: (start, length); a run may wrap."""
    n = mask.size
    if mask.all():
        return np.array([0]), np.array([n])
    z = int(np.argmin(mask))  # a False cell: no run crosses it
    m = np.roll(mask, -z).astype(np.int8)
    d = np.diff(np.concatenate([[0], m, [0]]))
    starts = np.nonzero(d == 1)[0]
    ends = np.nonzero(d == -1)[0]
    return (starts + z) % n, ends - starts


def _py_overlap(s1: np.ndarray, l1: np.ndarray, s2: np.ndarray, l2: np.ndarray, n: int) -> np.ndarray:
    """Matrix of periodic arc overlaps: arcs share a cell iff one starts inside the other."""
    a = (s2[None, :] - s1[:, None]) % n < l1[:, None]
    b = (s1[:, None] - s2[None, :]) % n < l2[None, :]
    return a | b


def _py_find(parent: list[int], i: int) -> int:
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


def _python_streak_tips(
    g, rc: float, level: float, min_width: float, min_length: float, margin: float,
    annulus: tuple[np.ndarray, np.ndarray] | None = None,
) -> list[float]:
    """The streak tips written with NumPy per ring and a Python union-find: the
    specification of the compiled ``drumsweep.kernels.image.streak_tips``."""
    rows, img = A._coarse_annulus(g, rc, margin) if annulus is None else annulus
    n_theta = g.bed.shape[1]
    # per ring: streak sections and core-like (too wide) runs, as (start, length)
    sections: list[tuple[np.ndarray, np.ndarray]] = []
    core_runs: list[tuple[np.ndarray, np.ndarray]] = []
    for i, k in enumerate(rows):
        finite = np.isfinite(img[i])
        n_bed = int(finite.sum())
        mask = finite & (img[i] >= level)
        if n_bed == 0 or not mask.any():
            empty = np.zeros(0, dtype=np.int64)
            sections.append((empty, empty))
            core_runs.append((empty, empty))
            continue
        s, ln = _py_runs(mask)
        wide = ln > A.STREAK_MAX_SHARE * n_bed
        narrow = ~wide & (ln * g.dtheta * g.r[k] >= min_width)
        sections.append((s[narrow], ln[narrow]))
        core_runs.append((s[wide], ln[wide]))

    # union-find over sections; ids are consecutive per ring
    offset = np.cumsum([0] + [len(s) for s, _ in sections])
    parent = list(range(int(offset[-1])))
    for i in range(1, len(sections)):
        (s0, l0), (s1, l1) = sections[i - 1], sections[i]
        if len(s0) == 0 or len(s1) == 0:
            continue
        for a, b in zip(*np.nonzero(_py_overlap(s0, l0, s1, l1, n_theta))):
            ra, rb = _py_find(parent, int(offset[i - 1] + a)), _py_find(parent, int(offset[i] + b))
            if ra != rb:
                parent[rb] = ra

    has_bed = [bool(np.isfinite(img[i]).any()) for i in range(len(rows))]
    first = has_bed.index(True) if any(has_bed) else len(rows)
    inner: dict[int, int] = {}
    outer: dict[int, int] = {}
    attached: dict[int, bool] = {}
    for i, (s, ln) in enumerate(sections):
        for j in range(len(s)):
            root = _py_find(parent, int(offset[i] + j))
            inner.setdefault(root, i)
            outer[root] = i
            if inner[root] != i:
                continue
            # a section in the innermost ring of its set: is it attached to the core?
            if i == first:
                ok = True
            else:
                cs, cl = core_runs[i - 1]
                ok = len(cs) > 0 and bool(
                    _py_overlap(s[j : j + 1], ln[j : j + 1], cs, cl, n_theta).any()
                )
            attached[root] = attached.get(root, False) or ok
    tips = []
    for root, i_out in outer.items():
        r_tip = g.r[rows[i_out]] + 0.5 * g.dr
        if attached[root] and r_tip >= rc + min_length - 1e-12:
            tips.append(float(min(r_tip, 1.0)))
    return tips


@pytest.mark.parametrize("seed", range(8))
def test_compiled_streak_tips_are_the_python_ones(seed):
    # fingers of random widths and lengths out of a core, noise, holes (no bed), wrap-around
    rng = np.random.default_rng(seed)
    n_r, n_t = int(rng.integers(20, 80)), int(rng.choice([64, 200, 800]))
    r = (np.arange(n_r) + 0.5) / n_r
    bed = np.where(rng.random((n_r, n_t)) < 0.3, 1.0, 0.0)
    bed[r < 0.3] = 1.0
    for _ in range(int(rng.integers(0, 14))):
        c, w = int(rng.integers(0, n_t)), int(rng.integers(1, n_t // 6))
        reach = rng.uniform(0.3, 1.0)
        cells = (np.arange(c, c + w) + np.round(3 * np.sin(np.arange(n_r)[:, None] / 5))) % n_t
        for k in np.nonzero(r < reach)[0]:
            bed[k, cells[k].astype(int)] = rng.uniform(0.6, 1.0)
    bed[rng.random(bed.shape) < 0.05 * (seed % 3)] = np.nan
    bed[: int(rng.integers(0, 4))] = np.nan  # rings without bed inside
    theta = (np.arange(n_t) + 0.5) * 2 * np.pi / n_t
    g = A._grid(bed, r, theta)
    for rc in (0.3, A.estimate_core_radius(bed, r)):
        for level in (A.STREAK_LEVEL, 0.3, 0.7):
            args = (g, rc, level, A.STREAK_MIN_WIDTH, A.STREAK_MIN_LENGTH, A.CORE_MARGIN)
            assert A._streak_tips(*args) == _python_streak_tips(*args), (rc, level)
