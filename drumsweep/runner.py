"""One run: ``Params`` + scene -> packed state -> compiled time loop -> ``xarray.Dataset``.

:func:`run` is the thin driver: it checks its arguments, builds the state
(``drumsweep.state``), lets the scene bring it to t = 0, advances it one
revolution per kernel call (with a progress bar) and labels the output
(``drumsweep.output``). The whole time loop is ``drumsweep.kernels.driver.integrate``.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import xarray as xr

from .kernels.layout import N_SERIES
from .params import Params
from .scenes import Scene, make_scene
from .state import initial_state

DEFAULT_RECORD_REV = 0.005  # default sampling interval of the series [rev]


def _progress(total: float, enabled: bool | None, desc: str):
    if enabled is False:
        return None
    import sys

    if enabled is None and not sys.stderr.isatty():
        return None
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, unit="rev", leave=False,
                bar_format="{l_bar}{bar}| {n:.2f}/{total:.2f} rev [{elapsed}<{remaining}]")


def run(
    params: Params | None = None,
    scene: str | Scene = "core",
    revolutions: float = 5.0,
    *,
    record_every_rev: float | None = None,
    snapshot_every_rev: float | None = 1.0,
    progress: bool | None = None,
    **scene_options: Any,
) -> xr.Dataset:
    """Run the model and return its labelled output.

    Parameters
    ----------
    params : all physical and numerical parameters (default ``Params()``).
    scene : "pure", "core", "core_streak" or "mixed" (see ``drumsweep.scenes``),
        or a ``Scene``; ``scene_options`` are passed to ``make_scene``.
    revolutions : duration [rev], rounded to whole bed updates (1/n_theta rev).
    record_every_rev : sampling interval of the time series [rev], a multiple of
        1/n_theta; None: the multiple nearest to 0.005 rev (4 bed updates at n_theta=800).
    snapshot_every_rev : interval of bed snapshots [rev]; None or 0 for none.
    progress : show a progress bar (None: only when stderr is a terminal).

    Returns
    -------
    xarray.Dataset with series on ``time`` [rev], final profiles on ``xi``,
    the final bed on (``r``, ``theta``) and snapshots on ``snapshot``.
    """
    p = Params() if params is None else params
    if not isinstance(p, Params):
        raise TypeError(f"params must be a drumsweep.Params, not {type(p).__name__}")
    sc = make_scene(scene, **scene_options)
    if p.model == "moving" and not sc.has_bed:
        raise ValueError(
            f"model='moving' is invalid for scene {sc.name!r}: the moving interface moves the bed "
            "and this scene has none; allowed model='static'")
    if isinstance(revolutions, bool) or not isinstance(revolutions, (int, float)):
        raise ValueError(f"revolutions={revolutions!r} is invalid: allowed a positive number")
    # the duration is rounded to whole bed updates (1/n_theta rev each)
    n_int = int(round(float(revolutions) * p.n_theta)) if math.isfinite(revolutions) else 0
    if n_int < 1:
        raise ValueError(
            f"revolutions={revolutions!r} is invalid: allowed a number >= {0.5 / p.n_theta:.4g} "
            f"(one bed update is 1/n_theta = {1 / p.n_theta:.4g} rev)"
        )
    if record_every_rev is None:
        rec = max(1, int(round(DEFAULT_RECORD_REV * p.n_theta)))
    else:
        rec = p.bed_updates(record_every_rev, "record_every_rev")
    snap = 0
    if snapshot_every_rev:
        snap = p.bed_updates(snapshot_every_rev, "snapshot_every_rev")
    if not sc.has_bed:
        snap = 0

    t0 = time.perf_counter()
    st, info = initial_state(p, sc)
    t_init = time.perf_counter() - t0
    init_volume = st.layer_volume() + (st.geom.bed_area() if sc.has_bed else 0.0)
    init_small = st.layer_small() + st.bed_small_exact()

    n_rows = n_int // rec + 1
    series = np.zeros((n_rows, N_SERIES))
    n_snaps = n_int // snap if snap else 0
    snaps = np.full((max(n_snaps, 0), len(st.out_ring), p.n_theta), np.nan)
    bar = _progress(n_int / p.n_theta, progress, f"drumsweep {sc.name}")
    chunk = p.n_theta  # one revolution per call
    row = 0
    k_snap = 0
    t1 = time.perf_counter()
    try:
        done = 0
        while done < n_int:
            m = min(chunk, n_int - done)
            s_before = st.s
            st.integrate(m, record_initial=(done == 0), record_every=rec,
                         series=series[row:], snap_every=snap, snaps=snaps[k_snap:])
            row += (st.s // rec - s_before // rec) + (1 if done == 0 else 0)
            if snap:
                k_snap += st.s // snap - s_before // snap
            done += m
            if bar is not None:
                bar.update(m / p.n_theta)
    finally:
        if bar is not None:
            bar.close()
    t_run = time.perf_counter() - t1
    from .output import build_dataset

    return build_dataset(st, series[:row], snaps[:k_snap], rec, snap, info, {
        "wall_time": t_run,
        "init_time": t_init,
        "initial_volume": init_volume,
        "initial_small_volume": init_small,
    })
