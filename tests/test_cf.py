"""Run and sweep files follow the CF conventions (docs/output.md).

The files go through the IOOS compliance checker (``compliance-checker``, CF
1.9 suite) and every ``units`` attribute through UDUNITS (``cf_units``).
"""

from __future__ import annotations

import json
import math

import cf_units
import netCDF4
import numpy as np
import pytest
import xarray as xr
from compliance_checker.runner import CheckSuite, ComplianceChecker
from output_helpers import run_file, sweep_file

from drumsweep.output import PARAM_SCALING, SCALINGS
from drumsweep.params import Params


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("cf")
    run_file(folder / "run.nc")
    sweep_file(folder / "sweep.nc")
    return {"run": folder / "run.nc", "sweep": folder / "sweep.nc"}


#: the checker's test of 2-D latitude/longitude grids and sampling geometries (CF 5.6, 9),
#: which have no counterpart in these files, costs 2/3 of its time on a sweep file
GRID_CHECK = "check_grid_coordinates"


def cf_report(path, report, skip=()):
    """The checker's failed messages for ``path``: (errors, warnings)."""
    CheckSuite.load_all_available_checkers()
    ComplianceChecker.run_checker(str(path), ["cf:1.9"], 0, "normal", skip_checks=list(skip),
                                  output_filename=str(report), output_format="json")
    result = json.loads(report.read_text())["cf:1.9"]
    return tuple([m for item in result[key] for m in item["msgs"]]
                 for key in ("high_priorities", "medium_priorities"))


def check_cf(path, report, skip=()):
    errors, warnings = cf_report(path, report, skip)
    assert (errors, warnings) == ([], [])
    with netCDF4.Dataset(path) as nc:
        assert nc.getncattr("Conventions") == "CF-1.9"


@pytest.mark.parametrize("kind", ["run", "sweep"])
def test_files_pass_the_cf_checker(files, kind, tmp_path):
    check_cf(files[kind], tmp_path / "report.json", skip=[GRID_CHECK])


def test_the_checker_rejects_what_udunits_does_not_parse(files, tmp_path):
    bad = tmp_path / "bad.nc"
    bad.write_bytes(files["run"].read_bytes())
    with netCDF4.Dataset(bad, "r+") as nc:
        nc["q_mid"].setncattr("units", "omega R^2")
        nc["rev"].setncattr("units", "rev")
    errors, _ = cf_report(bad, tmp_path / "report.json", skip=[GRID_CHECK])
    assert sorted(errors) == [
        'units for q_mid, "omega R^2" are not recognized by UDUNITS',
        'units for rev, "rev" are not recognized by UDUNITS']


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["run", "sweep"])
def test_files_pass_every_check_of_the_cf_checker(files, kind, tmp_path):
    check_cf(files[kind], tmp_path / "report.json")


@pytest.mark.parametrize("kind", ["run", "sweep"])
def test_every_unit_is_udunits_and_scaled_quantities_say_their_scaling(files, kind):
    with netCDF4.Dataset(files[kind]) as nc:
        for name, var in nc.variables.items():
            attrs = var.__dict__
            assert "long_name" in attrs, name
            if "units" in attrs:
                cf_units.Unit(attrs["units"])  # raises for what UDUNITS does not parse
            if "scaling" in attrs:
                assert attrs["units"] == "1" and attrs["scaling"] in SCALINGS.values(), name
        scaled = {n: v.getncattr("scaling") for n, v in nc.variables.items()
                  if "scaling" in v.ncattrs()}
        units = {n: v.getncattr("units") for n, v in nc.variables.items() if "units" in v.ncattrs()}
    assert scaled["q_mid"] == scaled["q"] == scaled["wall_flux"] == "omega R^2"
    assert scaled["uA_mid"] == scaled["uB"] == "omega R"
    assert scaled["delta"] == scaled["x"] == scaled["r"] == "R"
    assert scaled["total_volume"] == scaled["initial_volume" if kind == "sweep" else
                                            "layer_volume"] == "R^2"
    assert scaled["rev"] == scaled["snapshot"] == "2 pi / omega" and units["rev"] == "1"
    assert units["beta_upper"] == "degree" and units["theta"] == "rad"
    for name in ("H_over_R", "core_radius"):
        if kind == "sweep":
            assert units[name] == "1" and scaled[name] == "R"


def test_run_attributes_are_scaled_as_documented(files):
    with xr.open_dataset(files["run"]) as ds:
        for key in ("H_over_R", "L_over_R", "core_radius", "initial_volume"):
            assert key in ds.attrs
        note = ds.attrs["scaling_note"]
        assert "R is the drum radius" in note and "2 pi / omega" in note
        # time in revolutions: times the duration of a revolution, the time in seconds
        omega = 2 * math.pi * ds.attrs["param_omega_rpm"] / 60
        seconds = float(ds["rev"][-1]) * (2 * math.pi / omega)
        assert seconds == pytest.approx(0.25 * 60 / ds.attrs["param_omega_rpm"], rel=1e-12)
        # x = xi L, with L = L_over_R R
        assert np.allclose(ds["x"].values, ds["xi"].values * ds.attrs["L_over_R"])
        # no axis = "X": CF readers then take xi for a longitude
        assert ds["xi"].attrs["scaling"] == "L" and "axis" not in ds["xi"].attrs
        assert "_FillValue" not in ds["rev"].encoding or ds["rev"].encoding["_FillValue"] is None


def test_sweep_coordinates_carry_standard_name_and_scaling(files, tmp_path):
    spec = {"name": "tiny", "scene": "core", "revolutions": 0.25, "record_every_rev": 1 / 64,
            "params": {"n_x": 32, "n_theta": 64}, "axes": {"delta_m": [0.005, 0.01]}}
    path = sweep_file(tmp_path / "delta.nc", spec)
    with netCDF4.Dataset(path) as nc:
        assert nc["run"].getncattr("standard_name") == "realization"
        assert nc["delta_m"].getncattr("units") == "1"
        assert nc["delta_m"].getncattr("scaling") == "R"
        meta = json.loads(nc.getncattr("parameter_metadata"))
    assert meta["x_c"]["scaling"] == "R" and meta["dt_fixed"]["scaling"] == "1 / omega"
    assert meta["R"] == {"units": "m", "long_name": Params.field_meta("R")["long_name"]}


def test_params_units_are_udunits_and_every_scaled_field_has_a_scaling():
    for name in Params.field_names():
        meta = Params.field_meta(name)
        cf_units.Unit(meta["units"])
        text = f"{meta['long_name']} {meta['help']}"
        says_scaled = any(w in text for w in ("in units of R", "in units of 1/omega",
                                              "in revolutions"))
        assert (name in PARAM_SCALING) == says_scaled, name
        if name in PARAM_SCALING:
            assert meta["units"] == "1", name
