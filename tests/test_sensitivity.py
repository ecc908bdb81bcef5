"""Sobol sensitivity studies: the Saltelli design of a [sobol] spec and the indices of its file.

Synthetic sweep files (the attributes and coordinates a sweep writes, an output that is
a known function of the axes) check the indices against their analytic values without
running the model; one slow test runs a real tiny Sobol sweep. The tests that read a
[sobol] spec through ``load_spec`` need its hook in drumsweep/orchestrator/spec.py and
the grid refusal in grid.py; they are skipped where the hook is missing.
"""

from __future__ import annotations

import json
import math
import tomllib

import numpy as np
import pytest
import xarray as xr

pytest.importorskip("SALib")

import drumsweep  # noqa: E402
import drumsweep.orchestrator.spec as spec_module  # noqa: E402
from drumsweep.orchestrator.sobol import sobol_group  # noqa: E402
from drumsweep.orchestrator.spec import MAX_SPEC_RUNS, SpecError  # noqa: E402
from drumsweep.sensitivity import sobol_indices  # noqa: E402

HOOK = "sobol" in spec_module._TOP_KEYS
needs_hook = pytest.mark.skipif(not HOOK, reason="spec.py has no [sobol] support yet")

TOML = """\
name = "sobol_test"
scene = "core"
revolutions = 0.125

[params]
model = "moving"
n_x = 32
n_theta = 128

[sobol]
n = {n}
second_order = {second}
seed = {seed}

[axes]
{axes}
"""
AXES2 = 'omega_rpm = {min = 0.5, max = 3.0}\nfill = {min = 0.3, max = 0.7}'
AXES3 = AXES2 + '\ndelta_m = {min = 0.005, max = 0.02, scale = "log"}'


def toml(n=8, second=False, seed=0, axes=AXES2):
    return TOML.format(n=n, second=str(second).lower(), seed=seed, axes=axes)


def fail(key, message):
    return SpecError(f"test.toml: key '{key}': {message}")


def design(text):
    raw = tomllib.loads(text)
    return sobol_group(raw["sobol"], raw["axes"], raw.get("params", {}), fail)


def unit(axis, low, high, log=False):
    """The axis values mapped to [0, 1]."""
    x = np.asarray(axis.values)
    if log:
        return (np.log(x) - math.log(low)) / (math.log(high) - math.log(low))
    return (x - low) / (high - low)


def synthetic(text, y, status=None, regime=None):
    """A flat sweep dataset of the design of ``text`` whose streak_penetration is ``y``."""
    group = design(text)
    n = len(group[0].values)
    coords = {"run": ("run", np.arange(n))}
    coords.update({a.name: ("run", np.asarray(a.values)) for a in group})
    data = {"streak_penetration": ("run", np.asarray(y, float)),
            "status": ("run", np.array(["ok"] * n if status is None else status, dtype=object)),
            "regime": ("run", np.array(["none"] * n if regime is None else regime, dtype=object))}
    attrs = {"sweep_spec": text, "sweep_axes": json.dumps([[a.name for a in group]]),
             "sweep_spec_hash": "0" * 64}
    return xr.Dataset(data, coords=coords, attrs=attrs), group


# ---------------------------------------------------------------------- the design
def test_design_is_reproducible_in_bounds_and_has_saltelli_run_counts():
    a, b = design(toml(n=16, axes=AXES3)), design(toml(n=16, axes=AXES3))
    assert [x.values for x in a] == [x.values for x in b]
    assert [x.values for x in design(toml(n=16, axes=AXES3, seed=1))] != [x.values for x in a]
    assert [x.name for x in a] == ["omega_rpm", "fill", "delta_m"]
    assert all(len(x.values) == 16 * (3 + 2) for x in a)                          # N (D + 2)
    assert all(len(x.values) == 16 * (2 * 3 + 2)
               for x in design(toml(n=16, axes=AXES3, second=True)))              # N (2D + 2)
    for axis, (low, high) in zip(a, [(0.5, 3.0), (0.3, 0.7), (0.005, 0.02)]):
        v = np.asarray(axis.values)
        assert all(type(x) is float for x in axis.values)
        assert v.min() >= low and v.max() <= high
        assert v.max() - v.min() > 0.5 * (high - low)           # spread over the box
    # the log axis is uniform in log: its median is near the geometric mean
    assert abs(np.median(np.log(a[2].values)) - math.log(math.sqrt(0.005 * 0.02))) < 0.15


def test_design_rows_are_a_b_and_crossed():
    group = design(toml(n=4, second=True))
    x = np.stack([g.values for g in group], axis=1).reshape(4, 6, 2)  # 2D + 2 rows per sample
    a, b = x[:, 0], x[:, -1]
    np.testing.assert_array_equal(x[:, 1], np.c_[b[:, 0], a[:, 1]])  # A with column 0 of B
    np.testing.assert_array_equal(x[:, 2], np.c_[a[:, 0], b[:, 1]])
    np.testing.assert_array_equal(x[:, 3], np.c_[a[:, 0], b[:, 1]])  # B with column 0 of A
    np.testing.assert_array_equal(x[:, 4], np.c_[b[:, 0], a[:, 1]])


def test_offset_axis_samples_the_offset_of_a_base():
    axes = ('omega_rpm = {min = 0.5, max = 3.0}\n'
            'f_c = {base = [0.37, 0.32], offset = {min = -0.04, max = 0.04}}')
    group = design(toml(n=4, axes=axes))
    off = group[1]
    assert (off.name, off.field, off.base) == ("f_c_offset", "f_c", (0.37, 0.32))
    assert all(-0.04 <= v <= 0.04 for v in off.values)
    assert off.param(0) == (round(0.37 + off.values[0], 12), round(0.32 + off.values[0], 12))
    ds, _ = synthetic(toml(n=4, axes=axes), np.asarray(group[0].values) + off.values)
    res = sobol_indices(ds)
    assert list(res.parameter.values) == ["omega_rpm", "f_c_offset"]
    np.testing.assert_allclose(res.lower.values, [0.5, -0.04])


@pytest.mark.parametrize("sobol, axes, key, match", [
    ("n = 12", AXES2, "sobol.n", "12 is invalid: allowed a power of 2"),
    ("n = 1", AXES2, "sobol.n", "1 is invalid: allowed a power of 2"),
    ("", AXES2, "sobol.n", "missing"),
    ("n = 8\nseed = -1", AXES2, "sobol.seed", "-1 is invalid: allowed an integer >= 0"),
    ("n = 8\nsecond_order = 1", AXES2, "sobol.second_order", "allowed true or false"),
    ("n = 8\nsamples = 3", AXES2, "sobol.samples", "unknown key; allowed n, second_order, seed"),
    ("n = 262144", AXES2, "sobol.n", f"are 1048576 runs: allowed at most {MAX_SPEC_RUNS}"),
    ("n = 8", "omega_rpm = [0.5, 1.0]", "axes.omega_rpm", "between bounds: give {min"),
    ("n = 8", "omega_rpm = {start = 0.5, stop = 1.0, num = 3}", "axes.omega_rpm",
     "between bounds"),
    ("n = 8", "omega_rpm = {min = 3.0, max = 0.5}", "axes.omega_rpm",
     "min=3.0, max=0.5 are invalid: allowed finite numbers with min < max"),
    ("n = 8", "omega_rpm = {min = 0.5}", "axes.omega_rpm", "missing max"),
    ("n = 8", "fill = {min = 0.3, max = 0.95}", "axes.fill", "fill=0.95 is invalid"),
    ("n = 8", "spin = {min = 0.3, max = 0.5}", "axes.spin", "not a drumsweep.Params field"),
    ("n = 8", "n_x = {min = 32, max = 64}", "axes.n_x", "cannot be swept"),
    ("n = 8", "scheme = {min = 0, max = 1}", "axes.scheme", "not a real number"),
    ("n = 8", "model = {min = 0, max = 1}", "axes.model", "also fixed in [params]"),
    ("n = 8", 'delta_m = {min = 0.0, max = 0.02, scale = "log"}', "axes.delta_m",
     "min=0.0 is invalid for scale = 'log'"),
    ("n = 8\nsecond_order = true", "fill = {min = 0.3, max = 0.7}", "sobol.second_order",
     "at least two axes"),
])
def test_bad_sobol_specs_name_the_key(sobol, axes, key, match):
    text = TOML.split("[sobol]")[0] + f"[sobol]\n{sobol}\n\n[axes]\n{axes}\n"
    with pytest.raises(SpecError, match=f"key '{key}': .*{_re(match)}") as info:
        design(text)
    assert "\n" not in str(info.value)


def _re(text):
    import re

    return re.escape(text)


# ---------------------------------------------------------------------- the indices
def test_linear_output_recovers_analytic_indices():
    # Y = 2 u1 + u2 with u uniform on [0, 1]: the shares of the variance are 4/5 and 1/5
    text = toml(n=512)
    _, group = synthetic(text, np.zeros(512 * 4))
    u1, u2 = unit(group[0], 0.5, 3.0), unit(group[1], 0.3, 0.7)
    ds, _ = synthetic(text, 2 * u1 + u2)
    res = sobol_indices(ds)
    assert list(res.parameter.values) == ["omega_rpm", "fill"]
    exact = np.array([0.8, 0.2])
    for name in ("S1", "ST"):
        err = np.abs(res[name].values - exact)
        assert np.all(err <= res[f"{name}_conf"].values), (name, res[name].values)
        assert np.all(res[f"{name}_conf"].values < 0.1)
    assert res.attrs["n_base"] == 512 and res.attrs["n_runs"] == 2048
    assert "S2" not in res
    np.testing.assert_allclose(res["lower"].values, [0.5, 0.3])
    np.testing.assert_allclose(res["upper"].values, [3.0, 0.7])
    # the same file gives the same intervals (seeded bootstrap); another seed others
    again = sobol_indices(ds)
    np.testing.assert_array_equal(again.S1_conf.values, res.S1_conf.values)
    assert not np.array_equal(sobol_indices(ds, seed=5).S1_conf.values, res.S1_conf.values)


def test_ishigami_recovers_first_total_and_second_order_indices():
    # Ishigami, a = 7, b = 0.1, on [-pi, pi]^3: S1 = (0.314, 0.442, 0), ST = (0.558, 0.442,
    # 0.244), S13 = 0.244 and no other interaction
    text = toml(n=1024, axes=AXES3, second=True)
    _, group = synthetic(text, np.zeros(1024 * 8))
    x = [math.pi * (2 * unit(g, lo, hi, log) - 1) for g, (lo, hi, log) in
         zip(group, [(0.5, 3.0, False), (0.3, 0.7, False), (0.005, 0.02, True)])]
    y = np.sin(x[0]) + 7 * np.sin(x[1]) ** 2 + 0.1 * x[2] ** 4 * np.sin(x[0])
    ds, _ = synthetic(text, y)
    res = sobol_indices(ds)
    var = 7 ** 2 / 8 + 0.1 * math.pi ** 4 / 5 + 0.1 ** 2 * math.pi ** 8 / 18 + 0.5
    v1 = 0.5 * (1 + 0.1 * math.pi ** 4 / 5) ** 2
    v2 = 7 ** 2 / 8
    v13 = 0.1 ** 2 * math.pi ** 8 * (1 / 18 - 1 / 50)
    s1 = np.array([v1, v2, 0.0]) / var
    st = np.array([v1 + v13, v2, v13]) / var
    for name, exact in (("S1", s1), ("ST", st)):
        err = np.abs(res[name].values - exact)
        assert np.all(err <= res[f"{name}_conf"].values), (name, res[name].values, exact)
    s2 = res.S2.sel(parameter="omega_rpm", parameter_2="delta_m")
    assert abs(s2 - v13 / var) <= res.S2_conf.sel(parameter="omega_rpm", parameter_2="delta_m")
    assert abs(res.S2.sel(parameter="omega_rpm", parameter_2="fill")) <= \
        res.S2_conf.sel(parameter="omega_rpm", parameter_2="fill")
    assert float(s2) == float(res.S2.sel(parameter="delta_m", parameter_2="omega_rpm"))
    assert np.isnan(res.S2.sel(parameter="fill", parameter_2="fill"))
    assert list(res.scale.values) == ["linear", "linear", "log"]


def test_streak_indicator_output():
    # streaks where omega_rpm > 1.75 (half of the box): S1 = ST = 1 for omega_rpm, 0 for fill
    text = toml(n=256)
    _, group = synthetic(text, np.zeros(256 * 4))
    regime = np.where(np.asarray(group[0].values) > 1.75, "streaks", "partial")
    ds, _ = synthetic(text, np.zeros(256 * 4), regime=regime)
    res = sobol_indices(ds, "streaks")
    assert res.attrs["output"] == "streaks"
    np.testing.assert_allclose(res.S1.values, [1.0, 0.0], atol=0.05)
    np.testing.assert_allclose(res.ST.values, [1.0, 0.0], atol=0.05)
    res2 = sobol_indices(ds, output=ds.streak_penetration + xr.DataArray(
        np.asarray(group[1].values), dims="run"))
    np.testing.assert_allclose(res2.ST.values, [0.0, 1.0], atol=0.05)


def test_failed_runs_are_refused_or_their_base_samples_dropped():
    text = toml(n=8)
    _, group = synthetic(text, np.zeros(32))
    y = unit(group[0], 0.5, 3.0) + 0.5 * unit(group[1], 0.3, 0.7)
    status = ["ok"] * 32
    status[5], status[30] = "error", "pending"
    ds, _ = synthetic(text, y, status=status)
    with pytest.raises(ValueError, match=r"2 of 32 runs have no usable streak_penetration "
                                         r"\(1 error, 1 pending: runs 5, 30\); resume .* "
                                         r"failed='drop' to leave out the 2 base samples"):
        sobol_indices(ds)
    res = sobol_indices(ds, failed="drop")
    assert (res.attrs["n_base"], res.attrs["n_dropped"], res.attrs["n_runs"]) == (6, 2, 24)
    assert np.all(np.isfinite(res.S1.values))
    y[7] = np.nan  # an ok run with no value counts as failed
    ds, _ = synthetic(text, y)
    with pytest.raises(ValueError, match="1 of 32 runs .*1 ok: runs 7"):
        sobol_indices(ds)


def test_bad_files_and_arguments_are_refused_in_one_line():
    text = toml(n=4)
    ds, _ = synthetic(text, np.arange(16.0))
    cases = [
        (lambda: sobol_indices(ds, "stripes"),
         "output='stripes' is invalid: allowed a numeric variable on run (streak_penetration"),
        (lambda: sobol_indices(ds, failed="ignore"),
         "failed='ignore' is invalid: allowed raise or drop"),
        (lambda: sobol_indices(ds, conf_level=95), "conf_level=95 is invalid"),
        (lambda: sobol_indices(ds.isel(run=slice(0, 12))), "holds 12 runs, not the 16 runs"),
        (lambda: sobol_indices(ds.isel(run=np.r_[0, 2, 1, 3:16]).assign_coords(run=np.arange(16))),
         "not in the order of a Saltelli design"),
        (lambda: sobol_indices(ds.assign(streak_penetration=ds.streak_penetration * 0 + 0.5)),
         "output 'streak_penetration' is 0.5 in every run analysed"),
        (lambda: sobol_indices(ds.assign_attrs(sweep_spec=text.split("[sobol]")[0])),
         "not a Sobol sweep"),
        (lambda: sobol_indices(ds.drop_attrs() if hasattr(ds, "drop_attrs") else
                               ds.assign_attrs(sweep_spec=None)), "not a drumsweep sweep"),
    ]
    for call, message in cases:
        with pytest.raises(ValueError) as info:
            call()
        assert message in str(info.value) and "\n" not in str(info.value), str(info.value)


# ------------------------------------------------------- through load_spec (the hook)
@needs_hook
def test_spec_hash_is_reproducible_and_the_spec_holds_the_design(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(toml(n=8))
    a, b = drumsweep.orchestrator.load_spec(path), drumsweep.orchestrator.load_spec(path)
    assert a.hash == b.hash and a.n_runs == 8 * 4 and a.shape == (32,)
    assert [x.values for x in a.axes] == [x.values for x in design(toml(n=8))]
    path.write_text(toml(n=8, seed=3))
    assert drumsweep.orchestrator.load_spec(path).hash != a.hash
    p = a.params(1)
    assert (p.omega_rpm, p.fill) == (a.axes[0].values[1], a.axes[1].values[1])


@needs_hook
@pytest.mark.parametrize("extra, key", [('zip = [["omega_rpm", "fill"]]\n', "zip"),
                                        ('points = {omega_rpm = [1.0], fill = [0.5]}\n', "points"),
                                        (None, "plot")])
def test_zip_points_and_plot_are_refused_with_sobol(tmp_path, extra, key):
    text = toml(n=4)
    if extra:
        text = extra + text
    else:
        text += '\n[plot]\nx = "omega_rpm"\ny = "fill"\n'
    path = tmp_path / "s.toml"
    path.write_text(text)
    with pytest.raises(SpecError, match=f"key '{key}': not allowed with \\[sobol\\]"):
        drumsweep.orchestrator.load_spec(path)


@needs_hook
def test_cli_reports_a_bad_sobol_spec_in_one_line(tmp_path, capsys):
    from drumsweep import cli

    path = tmp_path / "s.toml"
    path.write_text(toml(n=6))
    assert cli.main(["sweep", str(path), "--dry-run"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("drumsweep: error: ") and "key 'sobol.n': 6 is invalid" in err
    assert len(err.splitlines()) == 1


@needs_hook
@pytest.mark.slow
def test_tiny_sobol_sweep_end_to_end(tmp_path):
    from drumsweep.orchestrator import sweep

    path = tmp_path / "tiny_sobol.toml"
    path.write_text(toml(n=4))
    spec = drumsweep.orchestrator.load_spec(path)
    with sweep(path, tmp_path / "tiny_sobol.nc", workers=1, progress=False) as ds:
        assert ds.sizes["run"] == 16 and set(ds.status.values.astype(str)) == {"ok"}
        np.testing.assert_array_equal(ds.omega_rpm.values, spec.axes[0].values)
        np.testing.assert_array_equal(ds.fill.values, spec.axes[1].values)
        # after 1/8 rev the streaks have not formed; the layer's flux at mid-surface depends
        # on both axes, so use it as the output
        res = sobol_indices(ds, ds.q_mid.isel(rev=-1))
        assert res.sizes["parameter"] == 2 and np.all(np.isfinite(res.ST.values))
        assert res.attrs["n_runs"] == 16
        with pytest.raises(ValueError, match="sobol_indices"):
            drumsweep.grid(ds)


def test_an_old_salib_with_numpy_2_is_refused_in_one_line(monkeypatch):
    import importlib.metadata

    from drumsweep import sensitivity

    ds, _ = synthetic(toml(n=4), np.arange(16.0))
    monkeypatch.setattr(importlib.metadata, "version", lambda name: "1.4.7")
    monkeypatch.setattr(np, "__version__", "2.1.0")
    with pytest.raises(ImportError, match=r"^SALib 1.4.7 does not work with numpy 2.1.0 .*"
                                          r"pip install 'SALib>=1.5.2'$"):
        sobol_indices(ds)
    monkeypatch.setattr(np, "__version__", "1.26.4")
    sensitivity._check_salib_numpy()  # SALib 1.4.7 with numpy 1 is fine


@needs_hook
def test_shipped_sobol_spec(tmp_path):
    import os

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    spec = drumsweep.orchestrator.load_spec(os.path.join(root, "sweeps", "sobol_small.toml"))
    assert spec.n_runs == 16 * (3 + 2) and [a.name for a in spec.axes] == [
        "omega_rpm", "fill", "f_c_offset"]
    assert spec.revolutions == 5.0 and spec.params(0).model == "moving"
    assert min(spec.axes[2].values) >= -0.015 and max(spec.axes[2].values) <= 0.025


@needs_hook
def test_sweep_plots_refuse_a_sobol_design_in_one_line(tmp_path, capsys):
    from drumsweep import cli
    from drumsweep.plotting.sweep import plot_beds, plot_probability, plot_regime

    n = len(design(toml(n=4))[0].values)
    ds, _ = synthetic(toml(n=4), np.linspace(0, 1, n))
    ds["streak_count"] = ("run", np.zeros(n, dtype=np.int64))
    for draw in (lambda: plot_regime(ds, "omega_rpm", "fill"),
                 lambda: plot_beds(ds, "omega_rpm", "fill"),
                 lambda: plot_probability(ds, "omega_rpm", "fill", "f_c_offset")):
        with pytest.raises(ValueError, match="Sobol design.*sobol_indices"):
            draw()
    path = tmp_path / "s.nc"
    ds.to_netcdf(path)
    for figure in ("regime", "probability", "beds"):
        assert cli.main(["plot", figure, str(path), "-o", str(tmp_path / "x.png")]) == 2
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and "is a Sobol design" in err, err
    assert not (tmp_path / "x.png").exists()
    before = path.read_bytes()
    assert cli.main(["refine", str(path), "--budget", "4"]) == 2
    assert "is a Sobol design" in capsys.readouterr().err
    assert path.read_bytes() == before
