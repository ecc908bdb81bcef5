"""Parameters: defaults, derived values, ranges and one-line errors that name the parameter."""

import dataclasses
import math
import time
import warnings

import pytest

from drumsweep import Params, make_scene, run
from drumsweep import runner as runner_module
from drumsweep.runner import plan_run


def test_defaults_are_the_papers():
    p = Params()
    assert (p.R, p.fill, p.omega_rpm) == (0.16, 0.5, 0.75)
    assert p.size_ratio == pytest.approx(1 / 3)
    assert p.mu == pytest.approx(math.tan(math.radians(25.7)))
    assert p.n_theta == 800  # one bed update turns pi/400
    assert p.n_r == p.n_x // 2


def test_size_ratio_sets_small_diameter():
    p = Params(size_ratio=2 / 3)
    assert p.d_large == 3e-3 and p.d_small == pytest.approx(2e-3)
    assert p.replace(d_large=6e-3).size_ratio == pytest.approx(1 / 3)  # 2 mm / 6 mm
    assert p.replace(d_small=1e-3).size_ratio == pytest.approx(1 / 3)  # 1 mm / 3 mm
    assert p.replace(n_x=100).n_r == 50


@pytest.mark.parametrize("kw,words", [
    (dict(fill=1.0), ["fill", "1.0", "0.1 <= fill <= 0.9"]),
    (dict(fill=0.0), ["fill", "0.0"]),
    (dict(size_ratio=0.0), ["size_ratio", "0.0"]),
    (dict(size_ratio=1.5), ["size_ratio", "1.5"]),
    (dict(omega_rpm=-1.0), ["omega_rpm", "-1.0", "0.01 <= omega_rpm <= 100"]),
    (dict(c_bagnold=0.0), ["c_bagnold"]),
    (dict(beta_small_deg=25.0), ["beta_small_deg", "25.0", "nothing flows"]),
    (dict(beta_static_deg=40.0), ["beta_small_deg"]),
    (dict(n_x=15), ["n_x", "15"]),
    (dict(n_x=101), ["n_x", "101", "even"]),
    (dict(n_theta=30), ["n_theta", "30"]),
    (dict(cfl=1.5), ["cfl", "1.5"]),
    (dict(dt_policy="adaptive"), ["dt_policy", "adaptive", "cfl"]),
    (dict(scheme="weno"), ["scheme", "weno", "upwind"]),
    (dict(model="dynamic"), ["model", "dynamic", "static"]),
    (dict(f_c="auto"), ["f_c", "auto", "track"]),
    (dict(f_c_tau_rev=0.0), ["f_c_tau_rev"]),
    (dict(f_c=1.2), ["f_c", "1.2"]),
    (dict(f_c=()), ["f_c"]),
    (dict(delta_m=-0.01), ["delta_m", "-0.01"]),
    (dict(fill="half"), ["fill", "half"]),
    (dict(n_x=64.0), ["n_x", "64.0", "integer"]),
    (dict(dt_policy="fixed", dt_fixed=0.05), ["dt_fixed", "0.05", "at most one bed update"]),
])
def test_invalid_values_name_the_parameter(kw, words):
    with pytest.raises(ValueError) as err:
        Params(**kw)
    msg = str(err.value)
    assert "\n" not in msg
    for w in words:
        assert w in msg


# ------------------------------------------------------------------ ranges
def test_every_field_has_a_finite_documented_range():
    """Each field's metadata holds its range (or its words); the default lies inside, the help
    says why, and a value just outside either end is a one-line error with the range."""
    for f in dataclasses.fields(Params):
        if f.name.startswith("_"):
            continue
        meta = Params.field_meta(f.name)
        assert len(meta["help"]) > 40, f.name  # says what and why, not only a name
        if "choices" in meta:
            assert f.default in meta["choices"]
            continue
        lo, hi = meta["valid_range"]
        assert math.isfinite(lo) and math.isfinite(hi) and lo < hi, f.name
        default = getattr(Params(), f.name)
        assert default == "track" or lo <= default <= hi, f.name  # f_c may be a word
        step = meta.get("multiple_of", 1)
        for bad in (lo - step if isinstance(lo, int) else lo - 0.01 * (hi - lo) - 1e-12,
                    hi + step if isinstance(hi, int) else hi + 0.01 * (hi - lo)):
            with pytest.raises(ValueError) as err:
                Params(**{f.name: bad})
            msg = str(err.value)
            assert "\n" not in msg and msg.startswith(f"{f.name}={bad!r} is invalid: allowed ")
            assert Params.allowed(f.name) in msg


#: the bad values of the issue and more like them: (fields, words of the one-line message)
BAD_VALUES = [
    (dict(d_large=0.0), ["d_large=0.0", "5e-05 <= d_large <= 0.05"]),
    (dict(R=1e300), ["R=1e+300", "0.01 <= R <= 10"]),
    (dict(omega_rpm=1e-300), ["omega_rpm=1e-300", "0.01 <= omega_rpm"]),
    (dict(size_ratio=1e-300), ["size_ratio=1e-300", "0.15 <= size_ratio <= 1"]),
    (dict(size_ratio=1e-4), ["size_ratio=0.0001"]),
    (dict(n_x=200_000_000), ["n_x=200000000", "16 <= n_x <= 1000000"]),
    (dict(n_r=10_000_000), ["n_r=10000000", "4 <= n_r <= 1000000"]),
    (dict(n_theta=10**9), ["n_theta=1000000000"]),
    (dict(c_bagnold=1e300), ["c_bagnold=1e+300"]),
    (dict(g=0.0), ["g=0.0"]),
    (dict(cfl=1e-300), ["cfl=1e-300"]),
    (dict(dt_policy="fixed", dt_fixed=1e-300), ["dt_fixed=1e-300"]),
    (dict(f_c_tau_rev=1e-300), ["f_c_tau_rev=1e-300"]),
    (dict(fill=1e-300), ["fill=1e-300"]),
    (dict(delta_m=1e300), ["delta_m=1e+300"]),
    (dict(omega_i_ratio=1e300), ["omega_i_ratio=1e+300"]),
    (dict(d_small=1e-300), ["d_small=1e-300"]),
    # conditions between fields
    (dict(d_small=1e-4), ["d_small=0.0001", "0.15 * d_large <= d_small <= d_large"]),
    (dict(d_large=0.04, size_ratio=0.001), ["size_ratio=0.001"]),
    (dict(omega_rpm=60.0), ["omega_rpm=60.0", "Froude", "rolling"]),
    (dict(omega_rpm=0.05), ["omega_rpm=0.05", "0.0748 <= omega_rpm <= 23.6"]),
    (dict(R=10.0, omega_rpm=20.0), ["omega_rpm=20.0", "Froude"]),
    (dict(R=0.02), ["R=0.02", "10 d_large = 0.03"]),
]


@pytest.mark.parametrize("kw,words", BAD_VALUES, ids=[str(kw) for kw, _ in BAD_VALUES])
def test_bad_values_are_one_line_errors(kw, words):
    with pytest.raises(ValueError) as err:
        Params(**kw)
    msg = str(err.value)
    assert "\n" not in msg and "is invalid: allowed" in msg
    for w in words:
        assert w in msg


def test_whole_numbers_are_accepted_for_number_fields():
    """A TOML or Python integer is a number: cfl = 1 is the CFL limit, not a type error."""
    p = Params(cfl=1, size_ratio=1, R=1)
    assert (p.cfl, p.size_ratio, p.R) == (1.0, 1.0, 1.0) and type(p.cfl) is float


def test_froude_limits_follow_R_and_g():
    """The rolling range omega^2 R / g in [1e-6, 0.1] moves with the drum and gravity."""
    for R, g in [(0.16, 9.81), (1.0, 9.81), (0.16, 1.6)]:
        top = math.sqrt(0.1 * g / R) * 30 / math.pi  # rpm at Froude number 0.1
        if top <= 100:
            assert Params(R=R, g=g, omega_rpm=0.999 * top).omega_rpm == 0.999 * top
            with pytest.raises(ValueError, match="Froude"):
                Params(R=R, g=g, omega_rpm=1.001 * top)


# ------------------------------------------------------------ a run's plan
def test_revolutions_off_the_bed_clock_are_refused():
    p = Params(n_x=32, n_theta=800)
    with pytest.raises(ValueError) as err:
        run(p, "core", 1.0003)
    assert str(err.value) == ("revolutions=1.0003 is invalid: allowed a positive multiple of "
                              "1/n_theta = 0.00125 rev (nearest: 1 or 1.00125)")
    assert plan_run(p, "core", 0.1).bed_updates == 80  # 0.1 * 800 to rounding error


def test_recording_intervals_off_the_bed_clock_are_rounded_with_a_warning():
    p = Params(n_x=32, n_theta=1120)
    with pytest.warns(UserWarning) as got:
        plan = plan_run(p, "core", 0.1, record_every_rev=0.01, snapshot_every_rev=0.051)
    assert [str(w.message) for w in got] == [
        "record_every_rev=0.01 is not a multiple of 1/n_theta = 0.000892857 rev: rounded to "
        "0.00982143 rev (11 bed updates)",
        "snapshot_every_rev=0.051 is not a multiple of 1/n_theta = 0.000892857 rev: rounded to "
        "0.0508929 rev (57 bed updates)"]
    assert (plan.record_every, plan.snapshot_every) == (11, 57)


@pytest.mark.parametrize("args,words", [
    (dict(revolutions=1e12), ["revolutions=1000000000000.0", "memory", "available"]),
    (dict(revolutions=1e9, snapshot_every_rev=None), ["revolutions=1000000000.0", "time series"]),
    (dict(revolutions=float("inf")), ["revolutions=inf"]),
    (dict(revolutions=1.0, record_every_rev=float("inf")), ["record_every_rev=inf"]),
    (dict(revolutions=1.0, snapshot_every_rev=float("inf")), ["snapshot_every_rev=inf"]),
])
def test_runs_the_machine_cannot_hold_are_refused_before_allocating(args, words):
    t0 = time.perf_counter()
    with pytest.raises(ValueError) as err:
        run(Params(), "core", **args)
    assert time.perf_counter() - t0 < 5  # refused from the estimate, not by a failed allocation
    msg = str(err.value)
    assert "\n" not in msg
    for w in words:
        assert w in msg


def test_memory_estimate_names_the_part_and_the_limit():
    p = Params(n_r=2000)  # bed 2000 rings x 800 cells
    plan = plan_run(p, "core", 1.0)
    assert plan.n_rings == 2000 and max(plan.memory, key=plan.memory.get) == "bed"
    assert plan.memory["bed"] == pytest.approx(2000 * 800 * 25.0)
    with pytest.raises(ValueError) as err:
        plan_run(p, "core", 1.0, memory_limit=10e6)
    total = f"{plan.memory_bytes / 1e6:.3g} MB"  # the bed, one snapshot, series and layer
    assert str(err.value).startswith(
        f"n_r=2000 with n_theta=800 is invalid: the run would need about {total} of memory, 40 MB "
        "of it for the bed (2000 rings x 800 cells), and 10 MB are available; allowed fewer")
    # fill > 1/2: core rings above the axis, as drumsweep.geometry builds them
    from drumsweep.geometry import build_geometry

    high = p.replace(fill=0.8, n_r=50)
    assert plan_run(high, "core", 1.0).n_rings == build_geometry(high).n_rings


@pytest.mark.parametrize("kw,scene", [({}, "core"), ({"model": "moving"}, "core"),
                                      ({"omega_rpm": 10.0}, "core"), ({"n_x": 400}, "pure"),
                                      ({"scheme": "muscl", "fill": 0.3}, "mixed"),
                                      ({"dt_policy": "fixed"}, "pure")])
def test_layer_step_estimate_is_close_to_the_steps_taken(kw, scene):
    p = Params(**kw)
    plan = plan_run(p, scene, 0.25, snapshot_every_rev=None)
    ds = run(p, scene, 0.25, snapshot_every_rev=None, progress=False)
    per_update = ds.attrs["n_steps"] / plan.bed_updates
    estimate = runner_module._steps_per_update(p, make_scene(scene))
    assert 0.6 <= per_update / estimate <= 1.5, (per_update, estimate)


def test_long_runs_warn_and_very_long_ones_are_refused(monkeypatch):
    p = Params(n_x=32, n_theta=128)
    seconds = plan_run(p, "core", 0.25).seconds
    monkeypatch.setattr(runner_module, "LONG_RUN_SECONDS", 0.5 * seconds)
    with pytest.warns(RuntimeWarning, match="the run is estimated to take about"):
        ds = run(p, "core", 0.25, progress=False)
    assert "estimated to take" in ds.attrs["warnings"]
    monkeypatch.setattr(runner_module, "MAX_RUN_SECONDS", 0.5 * seconds)
    with pytest.raises(ValueError, match=r"revolutions=0.25 is invalid with n_x=32, n_theta=128: "
                                         r"the run would take about .* allowed for one run"):
        run(p, "core", 0.25, progress=False)


# -------------------------------------------------- volume created by clipping
def test_volume_created_by_clipping_warns_and_is_recorded():
    p = Params(n_x=32, n_theta=128, omega_rpm=10.0)
    with pytest.warns(RuntimeWarning, match="positivity clipping created 0.2"):
        ds = run(p, "pure", 2.0, progress=False, start="rest")
    created = float(ds.volume_defect[-1]) / ds.attrs["initial_volume"]
    assert ds.attrs["volume_created_fraction"] == pytest.approx(created)
    assert 0.2 < created < 0.3  # the 25 % at the default grid
    assert "defect_tolerance = 0.001" in ds.attrs["warnings"]
    # a tolerance above what the run creates: no warning
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        quiet = run(p, "pure", 2.0, progress=False, start="rest", defect_tolerance=0.3)
    assert quiet.attrs["warnings"] == ""
    with pytest.raises(ValueError, match="defect_tolerance=-1"):
        run(p, "pure", 0.25, defect_tolerance=-1)


def test_clean_run_has_no_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ds = run(Params(n_x=32, n_theta=128), "core", 0.5, progress=False)
    assert ds.attrs["warnings"] == "" and ds.attrs["volume_created_fraction"] < 1e-9


def test_f_c_schedule_is_a_tuple():
    assert Params(f_c=[0.37, 0.32]).f_c == (0.37, 0.32)


@pytest.mark.parametrize("call,words", [
    (lambda: make_scene("nope"), ["scene", "nope", "core"]),
    (lambda: make_scene("pure", component="medium"), ["component", "medium"]),
    (lambda: make_scene("core", fraction=0.3), ["fraction", "core"]),
    (lambda: make_scene("mixed", fraction=1.5), ["fraction", "1.5"]),
    (lambda: run(Params(n_x=32, n_theta=128), "core", -1.0), ["revolutions", "-1.0"]),
    (lambda: run(Params(n_x=32, n_theta=128), "core", 0.001), ["revolutions", "0.001"]),
    (lambda: run(Params(n_x=32, n_theta=128), "core", float("nan")), ["revolutions", "nan"]),
    (lambda: run(Params(n_x=32, n_theta=128), "core", 1.0, record_every_rev=0.003),
     ["record_every_rev"]),
])
def test_invalid_run_arguments(call, words):
    with pytest.raises(ValueError) as err:
        call()
    for w in words:
        assert w in str(err.value)


def test_fixed_step_above_cfl_stops_with_a_clear_error():
    from drumsweep import RunError

    # 10 rpm with the largest fixed step allowed by the bed clock: the layer is too fast
    p = Params(omega_rpm=10.0, n_x=400, dt_policy="fixed", dt_fixed=2 * math.pi / 800)
    with pytest.raises(RunError, match="CFL"):
        run(p, "pure", 0.01)


def test_presets_are_valid_and_default_is_the_default():
    from drumsweep.presets import PRESETS

    assert {"fast", "default", "accurate", "reference", "paper", "map"} <= set(PRESETS)
    for name, fields in PRESETS.items():
        Params(**fields)  # raises if a preset is not a valid setting
    assert Params(**PRESETS["default"]) == Params()


def test_available_memory_is_read_at_most_once_a_second(monkeypatch):
    import math

    import psutil

    from drumsweep import runner

    calls = []

    class Reading:
        available = 5e9

    monkeypatch.setattr(psutil, "virtual_memory", lambda: calls.append(1) or Reading)
    clock = [1000.0]
    monkeypatch.setattr(runner.time, "monotonic", lambda: clock[0])
    monkeypatch.setattr(runner, "_memory_reading", [-math.inf, 0.0])
    assert runner.available_memory() == 5e9 and runner.available_memory() == 5e9
    assert len(calls) == 1
    clock[0] += runner.MEMORY_READING_SECONDS
    Reading.available = 1e9
    assert runner.available_memory() == 1e9 and len(calls) == 2
