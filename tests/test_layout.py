"""The kernels' slot numbering (drumsweep.kernels.layout) and the run constants that fill it."""

from __future__ import annotations

import ast
import collections
import inspect
import runpy

import numpy as np
import pytest

from drumsweep import Params, make_scene
from drumsweep.geometry import build_geometry
from drumsweep.kernels import layout
from drumsweep.state import coefficients

TUPLES = {"U": "U_SLOTS", "W": "W_SLOTS", "COEF": "COEF_SLOTS", "RI": "RI_SLOTS",
          "RF": "RF_SLOTS", "CPL": "CPL_SLOTS", "I": "IFACE_SLOTS", "CTRL": "CTRL_SLOTS",
          "S": "SERIES_SLOTS", "DIAG": "DIAG_SLOTS", "SCHEME": "SCHEMES", "RULE": "RULES",
          "STATUS": "STATUSES"}


@pytest.mark.parametrize("prefix", TUPLES)
def test_every_slot_is_a_distinct_int_numbered_in_order(prefix):
    names = getattr(layout, TUPLES[prefix])
    assert len(set(names)) == len(names)
    values = [getattr(layout, f"{prefix}_{n}") for n in names]
    assert values == list(range(len(names)))
    assert all(type(v) is int for v in values)  # numba compiles a global int as a constant


def test_counts_are_the_lengths_of_their_tuples():
    counts = {"N_U": "U_SLOTS", "N_W": "W_SLOTS", "N_COEF": "COEF_SLOTS", "N_RI": "RI_SLOTS",
              "N_RF": "RF_SLOTS", "N_CPL": "CPL_SLOTS", "N_IFACE": "IFACE_SLOTS",
              "N_CTRL": "CTRL_SLOTS", "N_SERIES": "SERIES_SLOTS", "N_DIAG": "DIAG_SLOTS"}
    for count, names in counts.items():
        assert getattr(layout, count) == len(getattr(layout, names)), count
    assert layout.SCHEME_IDS == {"upwind": 0, "muscl": 1, "muscl3": 2, "muscl4": 3}
    assert layout.RULE_IDS == {"switch": 0, "smooth": 1, "hysteresis": 2, "proportional": 3}


def _coef_assignments() -> list[str]:
    """The slot names ``coefficients`` assigns, ``coef[layout.COEF_X] = ...``, in order."""
    tree = ast.parse(inspect.getsource(coefficients))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, (ast.Assign, ast.AugAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            for t in targets:
                if isinstance(t, ast.Subscript) and getattr(t.value, "id", None) == "coef":
                    assert isinstance(t.slice, ast.Attribute), ast.unparse(t)
                    out.append(t.slice.attr)
    return out


def test_every_coefficient_slot_is_assigned_exactly_once():
    assigned = collections.Counter(_coef_assignments())
    twice = [name for name, n in assigned.items() if n > 1]
    assert twice == []
    assert set(assigned) == {f"COEF_{n}" for n in layout.COEF_SLOTS}


@pytest.mark.parametrize("scene, kw", [
    ("core", {}),
    ("pure", {"scheme": "muscl"}),
    ("mixed", {"dt_policy": "fixed", "layer_model": "hydrostatic"}),
    ("core", {"model": "moving", "f_c": "track", "interface_rule": "smooth", "f_c_width": 0.02,
              "bed_boundary": "exact", "scheme": "muscl4"}),
])
def test_coefficients_leave_no_slot_unset(scene, kw):
    p = Params(n_x=16, n_theta=64, **kw)
    coef = coefficients(p, make_scene(scene), build_geometry(p))
    assert coef.shape == (layout.N_COEF,)
    assert [layout.COEF_SLOTS[k] for k in np.flatnonzero(np.isnan(coef))] == []


def test_the_module_defines_nothing_but_its_tuples_and_their_numbers():
    names = {k for k in runpy.run_path(layout.__file__) if k.isupper()}
    made = {f"{p}_{n}" for p, t in TUPLES.items() for n in getattr(layout, t)}
    counts = {"N_U", "N_W", "N_COEF", "N_RI", "N_RF", "N_CPL", "N_IFACE", "N_CTRL", "N_SERIES",
              "N_DIAG", "SCHEME_IDS", "RULE_IDS"}
    assert names == made | counts | set(TUPLES.values())
