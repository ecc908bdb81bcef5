"""A sweep's worker starts the members of an ensemble point from one relaxed state
(drumsweep.state.SharedStart): their runs must be bit for bit the runs that relax anew."""

import numpy as np
import pytest

from drumsweep import Params
from drumsweep.runner import run_output
from drumsweep.state import AFTER_START, SharedStart

BASE = Params(model="moving", f_c="track", n_x=40, n_theta=160, scheme="muscl4")
#: attributes that differ between two runs of the same thing (timings, the date)
TIMES = {"wall_time", "init_time", "compile_time", "cpu_time", "history", "created"}
#: a value other than BASE's for every field of AFTER_START
OTHER = {"f_c_offset": 0.012, "f_c_tau_rev": 0.4, "interface_rule": "smooth", "f_c_width": 0.03,
         "omega_i_ratio": 0.5, "layer_model": "hydrostatic", "pressure_tau_rev": 0.1,
         "pressure_split": "step"}


def _same(a, b):
    assert a.data.keys() == b.data.keys()
    for name, (_, values, _) in a.data.items():
        np.testing.assert_array_equal(values, b.data[name][1], err_msg=name, strict=True)
    for key in a.attrs.keys() - TIMES:
        assert a.attrs[key] == b.attrs[key] or a.attrs[key] != a.attrs[key], key


def _run(p, initial=None):
    return run_output(p, "core", 0.5, snapshot_every_rev=None, initial=initial)


def test_every_field_after_start_is_named():
    assert set(OTHER) == set(AFTER_START)


@pytest.mark.parametrize("field", AFTER_START)
def test_a_member_from_the_shared_start_is_its_own_run(field):
    shared = SharedStart()
    _run(BASE, shared)  # keeps BASE's relaxed state
    member = BASE.replace(**{field: OTHER[field]})
    assert shared._kept is not None and shared._key(member, shared._kept[1].scene) == shared._kept[0]
    _same(_run(member, shared), _run(member))


def test_a_point_that_differs_before_start_relaxes_anew():
    shared = SharedStart()
    _run(BASE, shared)
    other = BASE.replace(fill=0.45)
    assert shared._key(other, shared._kept[1].scene) != shared._kept[0]
    _same(_run(other, shared), _run(other))


def test_a_large_bed_is_not_kept():
    shared = SharedStart(max_bytes=1000)
    _run(BASE, shared)
    assert shared._kept is None
