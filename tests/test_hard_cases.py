"""Hard cases of the engine: each runs to completion with a finite,
non-negative state, conserves total and small-bead volume net of the counted
positivity clipping, and reports ``volume_defect``; each docstring or entry of
``CASES`` names what it stresses.

Conservation is measured as in ``tests/test_conservation.py``: the largest
``|V(t) - V(0) - defect(t)|`` over the run, relative to the largest bead volume
of the run (the initial one except for the nearly empty layer, whose volume
grows a hundredfold). A case "hits the positivity limiter" when its
``volume_defect`` or ``small_defect`` is non-zero at the end. The target of
a drift below 1e-12 over 50 revolutions for every case that does
not; the others are held to ``LIMITER_TOL`` and their defect is reported by
``python tests/test_hard_cases.py`` (a table of every case).

Known breakages are written as ``xfail(strict=True)`` tests stating the
property that should hold: they turn into failures when the engine is fixed,
so that the marker is removed. One is open: a member of the regime map at
delta_m = 0.02 R creates 1 % of the bead volume by clipping
(:func:`test_map_member_stays_within_the_sweep_tolerance`). The two before it
(the 10 rpm start-up relaxation, the pure-bed defect counter) are regular tests
now, their docstrings say what changed.
"""

from __future__ import annotations

import importlib
import math
import time
import warnings

import numpy as np
import pytest

import drumsweep
from drumsweep import Params, RunError, run
from drumsweep.presets import PRESETS
from drumsweep.state import RELAX_TOL

run_module = importlib.import_module("drumsweep.runner")

TARGET = 1e-12  # drift over 50 rev of a case that does not hit the limiter
LIMITER_TOL = 1e-10  # drift allowed to a case that does (the target exempts it)
SHORT_REV = 1.0  # duration of the default-suite runs
LONG_REV = 50.0

# name: (Params fields, scene, scene options, what it stresses)
CASES: dict[str, tuple[dict, str, dict, str]] = {
    "rpm_10": ({"omega_rpm": 10.0}, "core", {},
               "high rotation: fast, thick layer (0.18 R), slow start-up relaxation"),
    "fill_0.15": ({"fill": 0.15}, "core", {}, "low fill: surface far below the axis, short layer"),
    "fill_0.85": ({"fill": 0.85}, "core", {}, "high fill: surface above the axis, unmixed core"),
    "size_ratio_0.2": ({"size_ratio": 0.2}, "core", {},
                       "extreme size ratio: large beads slow at the base, stiff composition"),
    "size_ratio_0.95": ({"size_ratio": 0.95}, "core", {}, "nearly equal sizes: weak segregation"),
    "delta_m_0": ({"delta_m": 0.0}, "core", {},
                  "Eq. 25 with no mixed zone: the deposit is all-small while any C is left"),
    "delta_m_0.3": ({"delta_m": 0.3}, "core", {},
                    "mixed zone thicker than the layer (0.3 R vs ~0.08 R): deposit = layer mean"),
    "f_c_0": ({"model": "moving", "f_c": 0.0}, "core", {},
              "moving interface, f_c = 0: both segments held at beta_small"),
    "f_c_1": ({"model": "moving", "f_c": 1.0}, "core", {},
              "moving interface, f_c = 1: both segments turn to beta_large, bed boundary moves"),
    "pure_small": ({}, "pure", {"component": "small"}, "one component, no bed, f = 1"),
    "pure_large": ({}, "pure", {"component": "large"}, "one component, no bed, f = 0 (r = 1/3)"),
    "bed_all_small": ({}, "mixed", {"fraction": 1.0}, "species on, bed of small beads only"),
    "bed_all_large": ({}, "mixed", {"fraction": 0.0}, "species on, no small beads at all"),
    "streak_front": ({}, "core_streak", {"streak_angle": -0.97 * math.pi, "streak_width": 0.02},
                     "a sharp, narrow streak entering the layer in the first bed updates"),
    "n_x_26": ({"n_x": 26}, "core", {}, "coarse grid (issue: 25, odd, rejected: 26 is the "
                                        "nearest even n_x at least as fine)"),
    "cfl_0.99": ({"cfl": 0.99}, "core", {}, "adaptive step planned at Courant 0.99"),
    "cfl_1.0": ({"cfl": 1.0}, "core", {}, "adaptive step planned at the CFL limit itself"),
    "map_member_delta_m_0.02": (
        {"model": "moving", "f_c_offset": 0.001, "omega_rpm": 0.5, "fill": 0.2,
         "delta_m": 0.02, **PRESETS["map"]}, "core", {},
        "a member of sweeps/regime_map.toml at a thick mixed zone: the first switches of the "
        "upper segment drain the layer's last cells before the lower wall"),
}

#: cases that hit the positivity limiter (defect != 0 at the end of SHORT_REV), measured.
#: pure and all-large beds clip their empty wall cell at round-off (1e-19 R^2 per step),
#: the all-small bed clips C > delta at round-off (2e-17 of the volume)
LIMITER = {"rpm_10", "fill_0.15", "delta_m_0", "delta_m_0.3", "pure_small", "pure_large",
           "bed_all_large", "bed_all_small", "n_x_26", "map_member_delta_m_0.02"}
#: cases whose clipping exceeds the default defect_tolerance, so that their run warns
WARNS = {"map_member_delta_m_0.02"}


def _run(name: str, revolutions: float, **kwargs) -> "xr.Dataset":  # noqa: F821
    fields, scene, options, _ = CASES[name]
    return run(Params(**fields), scene, revolutions, snapshot_every_rev=None, progress=False,
               **options, **kwargs)


#: small-bead volumes below this fraction of the bead volume are a trace (see :func:`drift`)
TRACE = 1e-6


def drift(ds) -> tuple[float, float]:
    """Largest |V(t) - V(0) - defect(t)| of total and small-bead volume, relative
    to the largest total (small: the largest small volume, but at least
    :data:`TRACE` of the total) of the run.

    A trace of small beads is conserved to the round-off of arithmetic on the
    whole bead volume, not to that of the trace: a mixed bed of fraction 1e-16
    (n_x 16, 1/64 rev) moves its small volume by 5e-20 R^2, 3e-20 of the bead
    volume but 4.7e-11 of the small volume, in every drumsweep version.
    """
    tv, sv = ds.total_volume.values, ds.small_volume.values
    d_total = np.max(np.abs(tv - tv[0] - ds.volume_defect.values)) / np.max(tv)
    ref_small = max(np.max(sv), TRACE * np.max(tv))
    d_small = np.max(np.abs(sv - sv[0] - ds.small_defect.values)) / ref_small
    return float(d_total), float(d_small)


def defects(ds) -> tuple[float, float]:
    """Final volume_defect and small_defect relative to the initial bead volume."""
    v0 = float(ds.attrs["initial_volume"])
    return float(ds.volume_defect.values[-1]) / v0, float(ds.small_defect.values[-1]) / v0


def check_state(ds) -> None:
    """Finite, non-negative state; compositions in [0, 1]; defects counted and finite."""
    for name, var in ds.data_vars.items():
        values = var.values
        if name in ("bed", "bed_snapshots"):  # NaN marks "no bed"
            assert not np.isinf(values).any(), name
            inside = values[np.isfinite(values)]
            assert inside.min() >= 0.0 and inside.max() <= 1.0, name
        elif values.dtype.kind == "f":
            assert np.isfinite(values).all(), f"{name} is not finite"
    assert ds.delta.values.min() >= 0.0
    assert ds.q.values.min() >= 0.0
    assert 0.0 <= ds.f.values.min() and ds.f.values.max() <= 1.0
    assert ds.layer_volume.values.min() > 0.0
    sv, tv = ds.small_volume.values, ds.total_volume.values
    assert sv.min() >= -1e-15 * tv.max() and np.all(sv <= tv * (1 + 1e-14))
    assert ds.volume_defect.values.min() >= 0.0  # created volume only
    assert np.all(np.diff(ds.volume_defect.values) >= 0.0)  # cumulative


def check_conserved(name: str, ds) -> None:
    d_total, d_small = drift(ds)
    tol = LIMITER_TOL if name in LIMITER else TARGET
    assert d_total < tol, f"{name}: total volume drift {d_total:.3g}"
    assert d_small < tol, f"{name}: small-bead volume drift {d_small:.3g}"
    v, s = defects(ds)
    if name not in LIMITER:  # the classification itself is a measured claim
        assert v == 0.0 and s == 0.0, f"{name}: clipping {v:.3g}, {s:.3g} (update LIMITER)"


@pytest.mark.parametrize("name", sorted(CASES))
def test_hard_case_runs_and_conserves(name):
    """Every case over 1 rev: finite non-negative state, conservation, defect reported."""
    if name in WARNS:
        with pytest.warns(RuntimeWarning, match="positivity clipping created"):
            ds = _run(name, SHORT_REV)
    else:
        ds = _run(name, SHORT_REV)
    check_state(ds)
    check_conserved(name, ds)
    limit = max(1.0, Params(**CASES[name][0]).cfl)  # muscl4 runs above 1 (docs/model.md)
    assert ds.attrs["n_steps"] > 0 and ds.attrs["max_cfl"] <= limit


@pytest.mark.xfail(strict=True, reason="Eqs. 26-27's exchange outruns the layer's supply "
                   "near the lower wall (docs/analysis.md, What the shipped map shows)")
def test_map_member_stays_within_the_sweep_tolerance():
    """A member of sweeps/regime_map.toml (0.5 rpm, fill 0.2, size ratio 1/3, delta_m
    0.02 R, f_c_offset 0.001) should create no more than the sweep's defect_tolerance
    (1e-3) of the bead volume; it creates 0.99 %, all between 0.025 and 0.05 rev."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # the warning says the same
        ds = _run("map_member_delta_m_0.02", 0.1)
    assert ds.attrs["volume_created_fraction"] <= 1e-3


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(CASES))
def test_hard_case_over_50_revolutions(name):
    """Every case over 50 rev: conservation drift does not accumulate (target 1e-12)."""
    if name == "pure_large":
        pytest.skip("see test_pure_bed_defect_counter_does_not_drift")
    with warnings.catch_warnings():
        if name in WARNS:  # test_hard_case_runs_and_conserves checks the warning
            warnings.simplefilter("ignore", RuntimeWarning)
        ds = _run(name, LONG_REV, record_every_rev=0.05)
    check_state(ds)
    check_conserved(name, ds)


def test_50_revolutions_default_core_drift():
    """50 rev of the default core run (conservation drift): below 1e-12, no clipping."""
    ds = run(Params(), "core", LONG_REV, snapshot_every_rev=None, record_every_rev=0.05,
             progress=False)
    check_state(ds)
    d_total, d_small = drift(ds)
    assert d_total < TARGET and d_small < TARGET
    assert defects(ds) == (0.0, 0.0)
    assert float(ds.rev[-1]) == pytest.approx(LONG_REV)


def test_pure_bed_defect_counter_does_not_drift():
    """Pure large layer over 50 rev: drift net of volume_defect below 1e-12, like the raw total.

    The empty wall cell is clipped every step: its steady inflow misses the bed's
    uptake by ~2e-14 relative (accumulated round-off of the steady state, ~100 eps,
    not the last operation's), the same arithmetic every step, so volume_defect grows
    linearly, 1.4e-14 of the layer volume per rev (7e-13 at 50 rev with the
    one-division closure; 1.3e-12 with the earlier form, which was an xfail), while
    the layer volume stays exact. The target holds at 50 rev, not for ever."""
    ds = _run("pure_large", LONG_REV, record_every_rev=1.0)
    tv = ds.total_volume.values
    assert np.max(np.abs(tv - tv[0])) / tv[0] < 1e-14  # holds: the layer volume is exact
    assert drift(ds)[0] < TARGET


def test_pure_small_clipping_is_counted_as_small():
    """Pure small layer started at rest (Fig. 8; clips 3.5 % of the layer): the small-bead
    volume created is counted in small_defect, so small-bead conservation holds."""
    ds = run(Params(), "pure", 1.0, progress=False, component="small", start="rest",
             defect_tolerance=0.05)
    assert float(ds.volume_defect[-1]) > 1e-3  # the clip is real
    assert drift(ds)[1] < TARGET


# ------------------------------------------------------------- case specific
def test_high_rotation_mass_balance():
    """10 rpm (tight CFL in time, layer 2-3x thicker): q(0) keeps the steady mass balance
    and the clipping stays below 1e-4 of the bead volume."""
    ds = _run("rpm_10", SHORT_REV)
    assert float(ds.q_mid[-1]) == pytest.approx(0.5, rel=0.01)
    assert defects(ds)[0] < 1e-4
    # the step count per revolution is not larger than at 0.75 rpm: dt is bounded in
    # units of 1/omega by dx / (omega R^2 / delta), and delta grows with omega
    assert ds.attrs["n_steps"] < _run("cfl_0.99", SHORT_REV).attrs["n_steps"]


def test_high_rotation_initial_layer_is_relaxed():
    """10 rpm: the initial layer reaches RELAX_TOL before the run starts.

    It did not while each pass of the core-resizing loop started from the last
    relaxed layer: small beads left where the resized core feeds large ones
    (f ~ 4e-4 at the core's edge) wash out only like 1/t, since their flux
    q_A ~ f^2 q vanishes with f (residual 2.7e-5 after 1 rev, 7e-6 after 2).
    A pass that does not converge is now redone from a composition guessed afresh
    from the new bed (the converging passes are unchanged, so are the default runs)."""
    ds = run(Params(omega_rpm=10.0), "core", 1 / 800, snapshot_every_rev=None)
    assert ds.attrs["relax_residual"] < RELAX_TOL


@pytest.mark.parametrize("fill", [0.15, 0.85])
def test_off_centre_surface_mass_balance(fill):
    """Low and high fill (off-centre surface): q(0)/(omega R^2) = (R^2 - H^2)/(2 R^2)."""
    ds = _run(f"fill_{fill}", SHORT_REV)
    expected = 0.5 * ds.attrs["L_over_R"] ** 2
    assert float(ds.q_mid[-1]) == pytest.approx(expected, rel=0.01)


def test_high_fill_core_stays_unmixed():
    """Fill 0.85 (unmixed core): rings inside |H| never reach the surface, so a uniform
    mixture there keeps its composition exactly while the rest of the bed segregates."""
    ds = run(Params(fill=0.85), "mixed", 2.0, snapshot_every_rev=None, progress=False,
             fraction=0.3, defect_tolerance=0.05)  # the short layer clips 0.7 %: counted
    check_state(ds)
    assert drift(ds)[0] < TARGET and drift(ds)[1] < TARGET
    bed, r = ds.bed.values, ds.r.values
    core = bed[r < abs(ds.attrs["H_over_R"]) - 0.01]
    assert core.size and np.all(core == np.float32(0.3))
    outer = bed[r > abs(ds.attrs["H_over_R"]) + 0.05]
    outer = outer[np.isfinite(outer)]
    assert outer.max() - outer.min() > 0.5  # segregated outside the core


@pytest.mark.parametrize("name", ["size_ratio_0.2", "size_ratio_0.95"])
def test_extreme_size_ratio_mass_balance(name):
    """Extreme size ratios: q(0) = omega R^2 / 2 at half fill, whatever the closure."""
    ds = _run(name, SHORT_REV)
    assert float(ds.q_mid[-1]) == pytest.approx(0.5, rel=0.01)


def test_no_mixed_zone_creates_no_small_beads():
    """delta_m = 0 (Eq. 25 without a mixed zone): small beads created by clipping stay
    below 1e-6 of the small-bead volume."""
    ds = _run("delta_m_0", SHORT_REV)
    assert abs(float(ds.small_defect[-1])) < 1e-6 * float(ds.small_volume[0])


def test_no_mixed_zone_is_counted():
    """delta_m = 0: a deposit asking for more small beads than a cell holds is completed
    with large beads, so nothing is clipped and conservation holds exactly."""
    ds = _run("delta_m_0", SHORT_REV)
    assert drift(ds)[1] < TARGET
    assert float(ds.small_defect[-1]) == 0.0
    assert float(ds.volume_defect[-1]) == 0.0


def test_thick_mixed_zone_deposits_layer_mean():
    """delta_m above the layer thickness: every cell deposits its mean composition (Eq. 25
    first branch), so any delta_m above the thickest layer gives the same run, and the
    outer bed receives small beads that delta_m = 0.01 keeps in the core."""
    thick = _run("delta_m_0.3", 2.0)
    assert float(thick.delta.max()) < 0.12  # the layer is indeed thinner than delta_m
    other = run(Params(delta_m=0.12), "core", 2.0, snapshot_every_rev=None, progress=False)
    np.testing.assert_array_equal(thick.q_mid.values, other.q_mid.values)
    ref = run(Params(), "core", 2.0, snapshot_every_rev=None, progress=False)

    def outer_small(ds):
        return float(np.nanmean(ds.bed.values[ds.r.values > 0.8]))

    assert outer_small(ref) < 0.01 < 0.2 < outer_small(thick)


@pytest.mark.parametrize("f_c,beta", [(0.0, 29.2), (1.0, 33.5)])
def test_critical_fraction_limits(f_c, beta):
    """f_c at 0 and 1 (moving interface): both segments end at beta_small / beta_large
    (Eq. 26, clamped, no chatter), and the moving bed boundary conserves volume."""
    ds = _run(f"f_c_{f_c:.0f}", SHORT_REV)
    for seg in ("beta_upper", "beta_lower"):
        assert float(ds[seg][-1]) == pytest.approx(beta, abs=1e-12)
        tail = ds[seg].values[len(ds.rev) // 2:]
        assert np.ptp(tail) == 0.0
    assert drift(ds)[0] < TARGET


@pytest.mark.parametrize("eps", [1e-3, 1e-6])
def test_nearly_empty_layer(monkeypatch, eps):
    """A layer starting nearly empty (delta, C, q scaled by eps after relaxation; no scene
    option exists for it): the run completes, q(0) recovers the mass balance, and the
    static interface can refill the layer only through the positivity clip, so the volume
    it gains equals volume_defect."""
    original = run_module.initial_state

    def emptied(p, scene):
        st, info = original(p, scene)
        st.delta *= eps
        st.C *= eps
        st.q *= eps
        return st, info

    monkeypatch.setattr(run_module, "initial_state", emptied)
    ds = run(Params(), "core", SHORT_REV, snapshot_every_rev=None, progress=False,
             defect_tolerance=1.0)  # the clip refills the layer: that is the case
    check_state(ds)
    d_total, d_small = drift(ds)
    assert d_total < TARGET and d_small < TARGET
    lv = ds.layer_volume.values
    assert lv[-1] > 100 * lv[0]  # refilled
    assert float(ds.volume_defect[-1]) == pytest.approx(lv[-1] - lv[0], rel=1e-12)
    assert float(ds.q_mid[-1]) == pytest.approx(0.5, rel=0.02)


def test_bed_without_small_beads_creates_none():
    """A bed of large beads only with the species equation on: no small bead appears."""
    ds = _run("bed_all_large", SHORT_REV)
    sv = ds.small_volume.values
    # the start holds 3e-20 R^2 (the bisection of run._steady_fraction stops at 2^-61, not 0)
    assert sv[0] < 1e-18 * float(ds.total_volume[0])
    assert np.max(sv) <= sv[0] * (1 + 1e-12)
    assert float(np.max(ds.f.values)) < 1e-15


def test_bed_of_small_beads_stays_pure():
    """A bed of small beads only: f = 1 everywhere, small volume = total volume."""
    ds = _run("bed_all_small", SHORT_REV)
    assert float(np.min(ds.f.values)) > 1.0 - 1e-12
    np.testing.assert_allclose(ds.small_volume.values, ds.total_volume.values, rtol=1e-13)


def test_sharp_streak_front():
    """A sharp streak entering the layer at once: q(0) rises as it enters (Fig. 10), C
    stays within [0, delta] without clipping, and the flux returns to 1/2."""
    ds = _run("streak_front", SHORT_REV)
    q = ds.q_mid.values
    t_peak = float(ds.rev[np.argmax(q)])
    assert q.max() > 0.55 and t_peak < 0.1
    assert float(ds.small_defect[-1]) == 0.0
    assert float(ds.q_mid[-1]) == pytest.approx(0.5, rel=0.01)


def test_odd_grid_rejected():
    """n_x = 25 (the issue's coarse grid) is refused with a message saying why."""
    with pytest.raises(ValueError, match="n_x=25 is invalid.*even"):
        Params(n_x=25)


def test_coarse_grid_mass_balance():
    """n_x = 26 (coarse): the upwind scheme keeps the exact mass balance at x = 0."""
    ds = _run("n_x_26", SHORT_REV)
    assert float(ds.q_mid[-1]) == pytest.approx(0.5, rel=0.01)


@pytest.mark.slow
def test_fine_grid():
    """n_x = 3200 (fine: 16x the cells and steps of the default) for 0.01 rev. The start-up
    relaxation stops at RELAX_MAX_REV (residual ~3e-7, most of the ~20 s) and the wall
    cell is clipped at round-off (8e-13 of the volume)."""
    ds = run(Params(n_x=3200), "core", 0.01, snapshot_every_rev=None, progress=False,
             record_every_rev=1 / 800)
    check_state(ds)
    d_total, d_small = drift(ds)
    assert d_total < TARGET and d_small < TARGET
    assert max(abs(v) for v in defects(ds)) < 1e-10
    assert float(ds.q_mid[-1]) == pytest.approx(0.5, rel=0.01)
    assert ds.attrs["max_cfl"] <= 1.0


# ---------------------------------------------------------------- time step
def test_cfl_099_runs_near_the_limit():
    """A step at 0.99 of the CFL limit. At the default n_theta the interval holds a whole
    number of steps (10), so cfl=0.99 gives the same steps as 0.9; with n_theta chosen so
    that one step fills an interval the achieved Courant number is 0.97-0.99."""
    base = _run("cfl_0.99", 0.25)
    assert base.attrs["max_cfl"] <= 1.0
    courant_per_interval = float(np.max(base.courant.values * base.steps.values))
    n_theta = 4 * math.ceil(800 * courant_per_interval / (0.99 * 4))
    ds = run(Params(cfl=0.99, n_theta=n_theta), "core", 0.25, snapshot_every_rev=None,
             progress=False)
    check_state(ds)
    assert 0.97 < ds.attrs["max_cfl"] <= 1.0
    assert drift(ds)[0] < TARGET and defects(ds) == (0.0, 0.0)
    assert float(ds.q_mid[-1]) == pytest.approx(0.5, rel=0.01)


def test_cfl_1_adaptive_stays_at_the_limit():
    """cfl = 1.0 (adaptive): the largest Courant number is at most 1, no NaN, no clipping."""
    ds = _run("cfl_1.0", SHORT_REV)
    assert 0.99 < ds.attrs["max_cfl"] <= 1.0


def test_cfl_above_1_rejected():
    """cfl above the limit is refused by Params (no silent sub-stepping to hide it)."""
    with pytest.raises(ValueError, match="cfl=1.01 is invalid"):
        Params(cfl=1.01)


@pytest.mark.parametrize("scene", ["core", "pure"])
def test_fixed_step_above_limit_is_a_clear_error(scene):
    """A fixed step above the CFL limit (1.2e-3/omega: 7 steps per bed update, Courant
    ~1.3): RunError naming dt_fixed, raised before any NaN."""
    t0 = time.perf_counter()
    with pytest.raises(RunError, match=r"dt_fixed=0\.0012 breaks the CFL condition") as err:
        run(Params(dt_policy="fixed", dt_fixed=1.2e-3), scene, 1.0, progress=False)
    assert "Courant number" in str(err.value)
    courant = float(str(err.value).split("Courant number ")[1].split()[0])
    assert 1.0 < courant < 2.0
    assert time.perf_counter() - t0 < 30


def test_fixed_step_below_limit_runs():
    """The paper's fixed step 1e-4/omega is far below the limit: runs and conserves."""
    ds = run(Params(dt_policy="fixed"), "core", 0.25, snapshot_every_rev=None, progress=False)
    check_state(ds)
    assert ds.attrs["max_cfl"] < 0.2 and drift(ds)[0] < TARGET


def test_fixed_step_above_one_bed_update_rejected():
    """dt_fixed longer than a bed update is refused by Params with the bound in the message."""
    with pytest.raises(ValueError, match="dt_fixed=0.01 is invalid: allowed at most one bed update"):
        Params(dt_policy="fixed", dt_fixed=0.01)


# -------------------------------------------------------------------- table
def case_table(revolutions: float = LONG_REV) -> str:
    """Markdown table of every case: drift, defects and run time."""
    lines = ["| case | stresses | drift total | drift small | volume_defect / V | "
             "small_defect / V | max Courant | run time |", "|---|---|---|---|---|---|---|---|"]
    for name in CASES:
        t0 = time.perf_counter()
        ds = _run(name, revolutions, record_every_rev=0.05)
        wall = time.perf_counter() - t0
        d_t, d_s = drift(ds)
        v, s = defects(ds)
        lines.append(f"| {name} | {CASES[name][3]} | {d_t:.1e} | {d_s:.1e} | {v:.1e} | {s:.1e} | "
                     f"{ds.attrs['max_cfl']:.3f} | {wall:.2f} s |")
    return "\n".join(lines)


if __name__ == "__main__":
    import sys

    run(Params(n_x=32, n_theta=128), "core", 0.1)  # compile
    print(f"drumsweep {drumsweep.__version__}")
    print(case_table(float(sys.argv[1]) if len(sys.argv) > 1 else LONG_REV))
