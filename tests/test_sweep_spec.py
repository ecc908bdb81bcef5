"""Sweep specifications: expansion into runs, the shipped specs, and one-line errors for bad ones."""

import os
import re

import numpy as np
import pytest
from sweep_helpers import TINY_TOML, main, tiny_spec

from drumsweep.orchestrator import SpecError, load_spec

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SWEEPS = os.path.join(ROOT, "sweeps")


def test_tiny_spec_expands_in_c_order(tmp_path):
    path = tmp_path / "tiny.toml"
    path.write_text(TINY_TOML)
    spec = load_spec(path)
    assert (spec.name, spec.n_runs, spec.shape) == ("tiny", 12, (2, 3, 2))
    assert spec.text == TINY_TOML  # verbatim, for the file's attributes
    # the first axis varies slowest, the last fastest
    assert spec.point(0) == {"omega_rpm": 0.75, "fill": 0.35, "size_ratio": 1 / 3}
    assert spec.point(1) == {"omega_rpm": 0.75, "fill": 0.35, "size_ratio": 2 / 3}
    assert spec.point(11) == {"omega_rpm": 1.5, "fill": 0.6, "size_ratio": 2 / 3}
    p = spec.params(5)
    assert (p.omega_rpm, p.fill, p.size_ratio, p.n_x, p.n_theta) == (0.75, 0.6, 2 / 3, 32, 128)
    assert p.d_small == pytest.approx(2e-3)


def test_ranges_offsets_and_zip():
    spec = load_spec(tiny_spec(
        axes={
            "omega_rpm": {"start": 0.5, "stop": 3.0, "num": 6},
            "delta_m": {"start": 0.005, "stop": 0.02, "num": 3, "scale": "log"},
            "f_c": {"base": [0.37, 0.32, 0.26, 0.23], "offset": {"start": -0.04, "stop": 0.04,
                                                                   "num": 3}},
            "x_c": [0.03, 0.05, 0.07],
        },
        zip=[["delta_m", "x_c"]],
    ))
    assert spec.shape == (6, 3, 3)  # the zipped pair is one group, in the place of its first axis
    assert [[a.name for a in g] for g in spec.groups] == [["omega_rpm"], ["delta_m", "x_c"],
                                                          ["f_c_offset"]]
    assert spec.groups[0][0].values == (0.5, 1.0, 1.5, 2.0, 2.5, 3.0)
    assert spec.groups[1][0].values == (0.005, 0.01, 0.02)
    assert spec.groups[2][0].values == (-0.04, 0.0, 0.04)
    p = spec.params(spec.n_runs - 1)
    assert p.f_c == (0.41, 0.36, 0.3, 0.27)
    assert (p.delta_m, p.x_c) == (0.02, 0.07)


def test_hash_covers_results_not_labels():
    base = load_spec(tiny_spec())
    assert load_spec(tiny_spec(name="other", description="x",
                               plot={"x": "fill", "y": "omega_rpm"})).hash == base.hash
    assert load_spec(tiny_spec(revolutions=0.25)).hash != base.hash
    assert load_spec(tiny_spec(axes={"omega_rpm": [0.75, 1.5], "fill": [0.4, 0.65]})).hash != base.hash


def _members(spec) -> int:
    """Runs per point of a spec whose plot table names its ensemble axes."""
    return int(np.prod([len(a.values) for a in spec.axes if a.name in spec.plot["over"]]))


def test_embedded_default_is_a_small_ensemble_map():
    spec = load_spec(None)
    assert spec.plot["over"] == ["f_c_offset", "layer_model"] and _members(spec) == 22
    offsets = next(a.values for a in spec.axes if a.field == "f_c_offset")
    assert [float(o) for o in offsets] == _measured_offsets()  # the maps' measured ensemble
    assert 6 <= spec.n_runs // _members(spec) <= 12  # points of the map (under a minute)
    assert spec.scene == "core" and spec.revolutions == 5.0
    assert {a.name for a in spec.axes} == {"omega_rpm", "fill", "f_c_offset", "layer_model"}
    assert spec.plot["x"] == "omega_rpm" and spec.plot["y"] == "fill"


@pytest.mark.parametrize("name", sorted(f for f in os.listdir(SWEEPS) if f.endswith(".toml")))
def test_shipped_specs_are_valid(name):
    if name == "sobol_small.toml":
        pytest.importorskip("SALib")  # the sensitivity extra
    spec = load_spec(os.path.join(SWEEPS, name))
    assert spec.description
    if name in ("regime_map.toml", "regime_screen.toml", "streak_window.toml"):
        assert {a.field for a in spec.axes} == {"omega_rpm", "fill", "size_ratio", "delta_m",
                                                "f_c_offset", "layer_model"}
        assert spec.scene == "core" and spec.revolutions == 5.0
        assert spec.params(0).model == "moving" and spec.params(0).f_c == "track"
        from drumsweep.presets import PRESETS  # the grid chosen by label accuracy

        assert {k: getattr(spec.params(0), k) for k in PRESETS["map"]} == PRESETS["map"]
        offsets = [float(o) for o in next(a.values for a in spec.axes if a.field == "f_c_offset")]
        if name == "regime_screen.toml":  # a screen: "streaks possible" or not
            assert spec.n_runs // _members(spec) == 324 and _members(spec) == 6
        else:  # the ensemble measured to give the probability within 0.05
            assert _members(spec) == 22 and offsets == _measured_offsets()
            assert spec.n_runs // _members(spec) == {"regime_map.toml": 80,
                                                     "streak_window.toml": 64}[name]
        screen = load_spec(os.path.join(SWEEPS, "regime_screen.toml"))
        swept = {a.field for a in spec.axes}

        def fixed(sp):
            return {k: v for k, v in sp.params(0).to_dict().items() if k not in swept}

        assert fixed(spec) == fixed(screen)
        assert (spec.scene, spec.revolutions, spec.run_kwargs()) == (
            screen.scene, screen.revolutions, screen.run_kwargs())


def _measured_offsets() -> list[float]:
    """The offsets docs/benchmarks.md, ensemble, chose for the paper's switch with both layer
    models."""
    with open(os.path.join(ROOT, "docs", "benchmarks.md"), encoding="utf-8") as fh:
        text = fh.read()
    found = re.search(r"switch, both layer models: K = \d+ of \d+, f_c_offset = \[([^\]]*)\]",
                      text)
    assert found, "docs/benchmarks.md, ensemble: no offsets chosen for the switch"
    return [float(v) for v in found.group(1).split(",")]


HEAD = 'scene = "core"\nrevolutions = 0.5\n[params]\nn_x = 32\nn_theta = 128\n'
BAD_SPECS = {
    # name: (toml text, key that the message must name)
    "unknown top-level key": ('revolution = 5\n' + HEAD + '[axes]\nfill = [0.5]\n', "'revolution'"),
    "missing revolutions": ('scene = "core"\n[axes]\nfill = [0.5]\n', "'revolutions'"),
    "wrong type": ('scene = "core"\nrevolutions = "5"\n[axes]\nfill = [0.5]\n', "'revolutions'"),
    "unknown parameter": (HEAD + 'omega = 1.0\n[axes]\nfill = [0.5]\n', "'params.omega'"),
    "fixed value rejected": (HEAD + 'fill = 1.5\n[axes]\nomega_rpm = [1.0]\n', "'params.fill'"),
    "axis value rejected": (HEAD + '[axes]\nfill = [0.5, 1.2]\n', "'axes.fill'"),
    "empty axis": (HEAD + '[axes]\nfill = []\n', "'axes.fill'"),
    "no axes": (HEAD + '[axes]\n', "'axes'"),
    "unknown axis": (HEAD + '[axes]\nfil = [0.5]\n', "'axes.fil'"),
    "shape axis": (HEAD.replace("n_x = 32\n", "") + '[axes]\nn_x = [32, 64]\n', "'axes.n_x'"),
    "axis also fixed": (HEAD + 'fill = 0.5\n[axes]\nfill = [0.4, 0.6]\n', "'axes.fill'"),
    "range without num": (HEAD + '[axes]\nfill = {start = 0.2, stop = 0.8}\n', "'axes.fill'"),
    "log range from zero": (HEAD + '[axes]\ndelta_m = {start = 0.0, stop = 0.02, num = 3, '
                                   'scale = "log"}\n', "'axes.delta_m'"),
    "bad scale": (HEAD + '[axes]\nfill = {start = 0.2, stop = 0.8, num = 3, scale = "exp"}\n',
                  "'axes.fill.scale'"),
    "repeated values": (HEAD + '[axes]\nfill = [0.5, 0.5]\n', "'axes.fill'"),
    "boolean value": (HEAD + '[axes]\nfill = [true]\n', "'axes.fill'"),
    "list values": (HEAD + '[axes]\nf_c = [[0.3, 0.2]]\n', "'axes.f_c'"),
    "zip of unequal axes": ('zip = [["fill", "omega_rpm"]]\n' + HEAD
                            + '[axes]\nfill = [0.4, 0.6]\nomega_rpm = [1.0]\n', "'zip[0]'"),
    "zip of a missing axis": ('zip = [["fill", "delta_m"]]\n' + HEAD + '[axes]\nfill = [0.4]\n',
                              "'zip[0]'"),
    "unknown scene": (HEAD.replace('"core"', '"cores"') + '[axes]\nfill = [0.5]\n', "'scene'"),
    "bad scene option": (HEAD + '[axes]\nfill = [0.5]\n[scene_options]\nfraction = 0.5\n',
                         "'scene_options'"),
    "revolutions off the grid": (HEAD.replace("0.5", "0.501") + '[axes]\nfill = [0.5]\n',
                                 "'revolutions'"),
    "invalid combination": (HEAD + '[axes]\nbeta_small_deg = [26.0, 30.0]\n'
                                   'beta_static_deg = [25.0, 27.0]\n', "'axes'"),
    "plot axis not swept": (HEAD + '[axes]\nfill = [0.5]\n[plot]\nx = "fill"\ny = "omega_rpm"\n',
                            "'plot.y'"),
    "ensemble axis drawn": (HEAD + '[axes]\nfill = [0.5]\nomega_rpm = [1.0]\n'
                                   'f_c_offset = [0.0, 0.01]\n[plot]\nx = "fill"\n'
                                   'y = "omega_rpm"\nover = ["fill"]\n', "'plot.over'"),
    "ensemble axis unknown": (HEAD + '[axes]\nfill = [0.5]\nomega_rpm = [1.0]\n[plot]\n'
                                     'x = "fill"\ny = "omega_rpm"\nover = ["f_c_offset"]\n',
                              "'plot.over'"),
    "not TOML": (HEAD + '[axes\nfill = [0.5]\n', "invalid TOML"),
    # values without a finite physical range, and sweeps this machine cannot hold
    "infinite revolutions": (HEAD.replace("0.5", "inf") + '[axes]\nfill = [0.5]\n',
                             "'revolutions'"),
    "a billion points": (HEAD + '[axes]\nfill = {start = 0.2, stop = 0.8, num = 1000000000}\n',
                         "'axes.fill.num'"),
    "10^12 runs": (HEAD + '[axes]\n' + "".join(
        f'{k} = {{start = {a}, stop = {b}, num = 1000}}\n'
        for k, a, b in [("fill", 0.2, 0.8), ("omega_rpm", 0.5, 3.0), ("delta_m", 0.0, 0.02),
                        ("f_c_offset", -0.1, 0.1)]), "'axes'"),
    "revolutions beyond memory": (HEAD.replace("0.5", "1e12") + '[axes]\nfill = [0.5]\n',
                                  "'revolutions'"),
    "bed beyond memory": (HEAD.replace("n_theta = 128", "n_theta = 100000") + 'n_r = 1000000\n'
                          '[axes]\nfill = [0.5]\n', "'params.n_r'"),
    "range to infinity": (HEAD + '[axes]\nfill = {start = 0.2, stop = inf, num = 3}\n',
                          "'axes.fill'"),
    "size ratio below the closure's range": (HEAD + '[axes]\nsize_ratio = [0.5, 1e-300]\n',
                                             "'axes.size_ratio'"),
    "rate beyond the rolling regime": (HEAD + '[axes]\nomega_rpm = [0.75, 50.0]\n',
                                       "'axes.omega_rpm'"),
}


@pytest.mark.parametrize("case", sorted(BAD_SPECS))
def test_bad_spec_is_one_line_error_naming_key_and_file(case, tmp_path, capsys):
    text, key = BAD_SPECS[case]
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(SpecError) as info:
        load_spec(path)
    message = str(info.value)
    assert message.startswith(f"{path}: ") and key in message and "\n" not in message
    assert main(["sweep", str(path), "-o", str(tmp_path / "out.nc")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("drumsweep: error: ") and key in err
    assert str(path) in err and "Traceback" not in err
    assert sorted(os.listdir(tmp_path)) == ["bad.toml"]  # nothing was written


def test_pure_start_from_rest_spec_has_no_defects():
    """sweeps/fig07_08_pure.toml keeps the start at rest (Fig. 8) with a stated tolerance:
    every run is ok, creates 3-11 % of its volume (the start, docs/model.md) and reaches
    q(0)/(omega R^2) = 1/2."""
    from sweep_helpers import records

    spec = load_spec(os.path.join(SWEEPS, "fig07_08_pure.toml"))
    assert spec.scene_options == {"start": "rest"} and spec.defect_tolerance == 0.15
    for _, values in records(spec, range(spec.n_runs)):
        assert (values["status"], values["message"]) == ("ok", "")
        assert 0.03 < float(values["volume_created_fraction"]) < 0.11
        assert float(values["q_mid"][-1]) == pytest.approx(0.5, abs=1e-3)


def test_run_kwargs_carry_the_defect_tolerance():
    spec = load_spec(tiny_spec())
    assert spec.run_kwargs()["defect_tolerance"] == spec.defect_tolerance == 1e-3


def test_missing_file_is_one_line_error(tmp_path, capsys):
    assert main(["sweep", str(tmp_path / "none.toml")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("drumsweep: error: ") and "none.toml" in err and err.count("\n") == 1


def test_workers_and_scheduler_exclude_each_other(tmp_path, capsys):
    path = tmp_path / "tiny.toml"
    path.write_text(TINY_TOML)
    assert main(["sweep", str(path), "--workers", "2", "--scheduler", "tcp://127.0.0.1:1"]) == 2
    assert capsys.readouterr().err.startswith("drumsweep: error: ")
    assert main(["sweep", str(path), "--workers", "0"]) == 2


def test_dry_run_prints_runs_time_and_disk(tmp_path, capsys):
    path = tmp_path / "tiny.toml"
    path.write_text(TINY_TOML)
    assert main(["sweep", str(path), "-o", str(tmp_path / "t.nc"), "--dry-run", "--workers", "2"]) == 0
    out = capsys.readouterr().out
    assert "12 runs over omega_rpm (2) x fill (3) x size_ratio (2)" in out
    assert "s per run" in out and "min on 2 local workers" in out and "disk: about" in out
    assert sorted(os.listdir(tmp_path)) == ["tiny.toml"]


def test_a_dry_run_of_a_million_runs_checks_a_sample(tmp_path, capsys, monkeypatch):
    """A grid of 10^6 runs is checked run by run in minutes; its dry run checks a fixed
    sample (the sweep itself checks them all before it starts)."""
    from drumsweep.orchestrator.spec import DRY_RUN_CHECKS, SweepSpec

    planned = []
    plan = SweepSpec.plan
    monkeypatch.setattr(SweepSpec, "plan", lambda self, i, *a: planned.append(i) or
                        plan(self, i, *a))
    path = tmp_path / "big.toml"
    path.write_text(TINY_TOML.replace("[axes]", "[axes]\ndelta_m = {start = 0.005, stop = "
                                      "0.02, num = 100}").replace(
        "omega_rpm = [0.75, 1.5]", "omega_rpm = {start = 0.5, stop = 3.0, num = 100}").replace(
        "fill = [0.35, 0.5, 0.6]", "fill = {start = 0.3, stop = 0.7, num = 50}"))
    assert main(["sweep", str(path), "-o", str(tmp_path / "big.nc"), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "1000000 runs over" in out
    assert f"checked: {DRY_RUN_CHECKS} sample runs'" in out and "all 1000000 before" in out
    assert "are more than --max-runs 100000" in out
    loaded = planned[:DRY_RUN_CHECKS]  # the estimate plans its own few after these
    assert len(set(loaded)) == DRY_RUN_CHECKS and {0, 999_999} <= set(loaded)
    assert len(planned) < DRY_RUN_CHECKS + 100


def test_checked_runs_are_all_or_a_fixed_sample():
    from drumsweep.orchestrator.spec import checked_runs

    assert list(checked_runs(5, None)) == list(checked_runs(5, 5)) == [0, 1, 2, 3, 4]
    sample = checked_runs(10_000, 50)
    assert sample == checked_runs(10_000, 50) and sample == sorted(set(sample))
    assert len(sample) == 50 and sample[0] == 0 and sample[-1] == 9_999


def test_reading_a_stored_spec_checks_no_run(tmp_path, monkeypatch):
    """A sweep file's spec was checked when it ran: opening the file does not plan its runs
    again (0.35 ms a run: 35 s for a sweep of 10^5 runs), loading a spec to run does."""
    import xarray as xr

    from drumsweep.orchestrator.spec import SweepSpec, spec_of

    spec = load_spec(tiny_spec())
    ds = xr.Dataset(attrs={"sweep_spec": spec.text, "sweep_spec_hash": spec.hash,
                           "sweep_spec_source": spec.source, "sweep_name": spec.name})

    def refuse(self, *args):
        raise AssertionError("a run was planned")

    monkeypatch.setattr(SweepSpec, "plan", refuse)
    assert spec_of(ds).hash == spec.hash
    with pytest.raises(AssertionError, match="a run was planned"):
        load_spec(tiny_spec())
