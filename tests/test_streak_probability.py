"""drumsweep.analysis.streak_probability: the ensemble fraction of runs with streaks."""

import numpy as np
import pytest
import xarray as xr

from drumsweep.analysis import streak_probability


def ensemble():
    regime = np.array([["none", "streaks"], ["streaks", "streaks"], ["partial", "none"],
                       ["streaks", "partial"]])
    status = np.array([["ok", "ok"], ["ok", "ok"], ["ok", "error"], ["ok", "ok"]])
    coords = {"f_c_offset": [-0.01, 0.0, 0.01, 0.02], "omega_rpm": [0.75, 1.5]}
    return xr.Dataset({"regime": (("f_c_offset", "omega_rpm"), regime),
                       "status": (("f_c_offset", "omega_rpm"), status)}, coords=coords)


def test_fraction_over_the_ensemble_axis_leaves_failed_runs_out():
    p = streak_probability(ensemble())
    assert p.dims == ("omega_rpm",)
    np.testing.assert_allclose(p.values, [2 / 4, 2 / 3])  # the failed run is not counted
    both = streak_probability(ensemble(), regimes=("streaks", "partial"))
    np.testing.assert_allclose(both.values, [3 / 4, 3 / 3])
    assert p.attrs["units"] == "1"


def test_bad_arguments_name_what_is_allowed():
    with pytest.raises(ValueError, match="over='fill' is invalid: fill is not an axis"):
        streak_probability(ensemble(), over="fill")
    with pytest.raises(ValueError, match="regimes=.*is invalid: allowed a tuple of none"):
        streak_probability(ensemble(), regimes=("stripes",))
