"""Property-based test over random valid parameters (hypothesis): whatever the
parameters, a short run has no NaN, no negative thickness or flux, compositions
in [0, 1], and conserves total and small-bead volume net of the counted clipping.

Runs are kept short and coarse (n_x 16-64, n_theta 64-320, a fraction of a
revolution) so that each example costs tens of milliseconds; the default suite
draws ``EXAMPLES`` of them, the slow one ``EXAMPLES_SLOW``. The draws are
derandomised (the same examples on every run), so a failure is reproducible
from the printed falsifying example.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drumsweep import Params, run
from test_hard_cases import check_state, drift

EXAMPLES = 100
EXAMPLES_SLOW = 1500
TOL = 1e-12


@st.composite
def valid_runs(draw):
    """(Params, scene, scene options, revolutions) covering the validated ranges."""
    beta_static = draw(st.floats(15.0, 30.0))
    beta_small = draw(st.floats(beta_static + 0.5, beta_static + 12.0))
    beta_large = draw(st.floats(beta_small, beta_small + 8.0))
    scene = draw(st.sampled_from(["pure", "core", "core_streak", "mixed"]))
    model = "static" if scene == "pure" else draw(st.sampled_from(["static", "moving"]))
    f_c = draw(st.one_of(
        st.floats(0.0, 1.0),
        st.lists(st.floats(0.0, 1.0), min_size=1, max_size=4).map(tuple),
        st.just("track"),
    ))
    n_theta = 4 * draw(st.integers(16, 80))
    fields = dict(
        fill=draw(st.floats(0.1, 0.9)),
        omega_rpm=draw(st.floats(0.25, 10.0)),
        size_ratio=draw(st.floats(0.2, 1.0)),
        beta_static_deg=beta_static,
        beta_small_deg=beta_small,
        beta_large_deg=beta_large,
        c_bagnold=draw(st.floats(10.0, 200.0)),
        delta_m=draw(st.floats(0.0, 0.3)),
        model=model,
        f_c=f_c,
        omega_i_ratio=draw(st.floats(0.0, 1.0)),
        x_c=draw(st.floats(0.0, 0.3)),
        n_x=2 * draw(st.integers(8, 32)),
        n_theta=n_theta,
        cfl=draw(st.floats(0.3, 1.0)),
    )
    options = {}
    if scene == "pure":
        options = {"component": draw(st.sampled_from(["small", "large"]))}
    elif scene == "mixed":
        options = {"fraction": draw(st.floats(0.0, 1.0))}
    elif scene == "core_streak":
        options = {"streak_width": draw(st.floats(0.01, 0.3)),
                   "streak_angle": draw(st.floats(-math.pi, math.pi))}
    revolutions = draw(st.integers(1, n_theta // 4)) / n_theta  # up to 1/4 rev
    return Params(**fields), scene, options, revolutions


def _check(case):
    p, scene, options, revolutions = case
    # clipping may create volume on random grids; check_state counts it (volume_defect)
    ds = run(p, scene, revolutions, snapshot_every_rev=None, progress=False,
             defect_tolerance=1.0, **options)
    check_state(ds)
    if scene == "pure":
        # small_defect is not kept for pure scenes (test_pure_small_clipping_is_counted_as_small,
        # xfail): the small-bead part of the clip is f_pure * volume_defect
        f_pure = 1.0 if options["component"] == "small" else 0.0
        ds["small_defect"] = f_pure * ds.volume_defect
    d_total, d_small = drift(ds)
    assert d_total < TOL, f"total volume drift {d_total:.3g}"
    assert d_small < TOL, f"small-bead volume drift {d_small:.3g}"
    assert ds.attrs["max_cfl"] <= 1.0
    assert np.isfinite(ds.attrs["relax_residual"])


_common = dict(deadline=None, derandomize=True, database=None,
               suppress_health_check=[HealthCheck.too_slow])


# with random grids and rates the initial relaxation often stops short of its tolerance
# within 1 rev; run() warns about it, which is expected here
_UNSTEADY = pytest.mark.filterwarnings("ignore:the initial layer did not become steady")


@_UNSTEADY
@settings(max_examples=EXAMPLES, **_common)
@given(valid_runs())
def test_random_valid_parameters(case):
    """Random valid parameters (any scene, both interface models, f_c schedules, coarse
    grids, any Courant number): no NaN, no negative state, conservation to 1e-12."""
    _check(case)


@pytest.mark.slow
@_UNSTEADY
@settings(max_examples=EXAMPLES_SLOW, **_common)
@given(valid_runs())
def test_random_valid_parameters_many(case):
    """The same property over many more random parameter sets."""
    _check(case)
