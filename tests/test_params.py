"""Parameters: defaults, derived values and one-line errors that name the parameter."""

import math

import pytest

from drumsweep import Params, make_scene, run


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
    (dict(fill=1.0), ["fill", "1.0", "0 < fill < 1"]),
    (dict(fill=0.0), ["fill", "0.0"]),
    (dict(size_ratio=0.0), ["size_ratio", "0.0"]),
    (dict(size_ratio=1.5), ["size_ratio", "1.5"]),
    (dict(omega_rpm=-1.0), ["omega_rpm", "-1.0", "> 0"]),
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
    (dict(dt_fixed=0.1), ["dt_fixed", "0.1"]),
])
def test_invalid_values_name_the_parameter(kw, words):
    with pytest.raises(ValueError) as err:
        Params(**kw)
    msg = str(err.value)
    assert "\n" not in msg
    for w in words:
        assert w in msg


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

    assert {"fast", "default", "accurate", "reference", "paper"} <= set(PRESETS)
    for name, fields in PRESETS.items():
        Params(**fields)  # raises if a preset is not a valid setting
    assert Params(**PRESETS["default"]) == Params()
