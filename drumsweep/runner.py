"""One run: ``Params`` + scene -> packed state -> compiled time loop -> ``xarray.Dataset``.

:func:`run` is the thin driver: it checks its arguments and what the run will
cost (:func:`plan_run`), builds the state (``drumsweep.state``), lets the scene
bring it to t = 0, advances it one revolution per kernel call (with a progress
bar), labels the output (``drumsweep.output``) and reports the volume that
positivity clipping created. The whole time loop is
``drumsweep.kernels.driver.integrate``.
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from .geometry import surface_offset
from .kernels.closure import driving_acceleration, shape_factors, steady_thickness, wave_factor
from .kernels.config import compile_watch, say_compiling
from .kernels.layout import N_SERIES, SCHEME_IDS
from .kernels.schemes import STAGES
from .output import RunOutput, build_output
from .params import DEFAULT_DEFECT_TOLERANCE, Params
from .progress import progress_bar
from .scenes import Scene, make_scene
from .state import initial_state

if TYPE_CHECKING:  # a worker runs without xarray: run() imports it
    import xarray as xr

DEFAULT_RECORD_REV = 0.005  # default sampling interval of the series [rev]
#: a run estimated to take longer than this [s] warns with the estimate when it starts ...
LONG_RUN_SECONDS = 3600.0
#: ... and one estimated above this [s] is refused: even at 2.5 times the estimate's speed
#: such a run would take days, which no single run of the model needs
MAX_RUN_SECONDS = 7 * 86400.0

# Cost model of a run, measured on a shared 2-core AMD EPYC: tracemalloc peaks and wall
# times of 16 runs (all scenes, both schemes and step policies, n_x 32-2000, n_r up to
# 20000, up to 200 rev): the estimates were 0.8-1.6 times the measured peak memory and
# 0.4-1.4 times the measured time; tests/test_params.py checks the layer-step count.
#: peak bytes per bed cell (float64 bed plus the scene's temporary images of it)
_BED_BYTES = {"core_streak": 52.0}
_BED_BYTES_DEFAULT = 25.0
_SNAPSHOT_BYTES = 4.0  # per snapshot cell: the float32 buffer the output keeps
_SERIES_BYTES = 8.0 * N_SERIES * 3.0  # per series row: the buffer and the dataset's columns
_LAYER_BYTES = 360.0  # per layer cell: state, work rows, geometry, coupling and profiles
#: seconds per layer cell and step for a two-species layer (a pure layer: 0.35 x): upwind,
#: and the MUSCL schemes per Runge-Kutta stage
_CELL_STEP_SECONDS = 20e-9
_CELL_STAGE_SECONDS = 30e-9
_PURE_COST = 0.35
_RING_UPDATE_SECONDS = 200e-9  # bed work per ring and bed update (a large bed: cache misses)
#: seconds per bed cell to build the scene's initial bed (core: resized up to 4 times)
_INIT_CELL_SECONDS = {"core": 450e-9, "core_streak": 700e-9}
_INIT_CELL_SECONDS_DEFAULT = 120e-9
_STEP_MARGIN = 1.2  # measured layer steps over the estimate from the layer at x = 0
_RELAX_REV = 0.25  # a typical relaxation to the steady layer [rev]
_FIXED_SECONDS = 0.1  # building and labelling the dataset


@dataclass(frozen=True)
class RunPlan:
    """What a run will do and cost, known before anything is allocated.

    bed_updates, record_every, snapshot_every : duration and intervals in bed
        updates (``snapshot_every`` 0: no snapshots).
    n_rows, n_snapshots, n_rings : series rows, bed snapshots and bed rings.
    memory : estimated peak memory per part [bytes] ("bed", "snapshots",
        "series", "layer").
    layer_steps : estimated layer steps, relaxation included.
    seconds : estimated time on the machine the cost model was measured on.
    """

    bed_updates: int
    record_every: int
    snapshot_every: int
    n_rows: int
    n_snapshots: int
    n_rings: int
    memory: dict[str, float]
    layer_steps: float
    seconds: float

    @property
    def memory_bytes(self) -> float:
        """Estimated peak memory of the run [bytes]."""
        return sum(self.memory.values())


#: seconds a reading of the available memory is reused (a sweep's worker checks every run;
#: reading /proc/meminfo cost 0.25 ms of the ~3 ms of Python around a short run)
MEMORY_READING_SECONDS = 1.0
_memory_reading = [-math.inf, 0.0]  # [time.monotonic() of the reading, bytes]


def available_memory() -> float:
    """Memory this process can still allocate without swapping [bytes] (``psutil``; a
    reading younger than :data:`MEMORY_READING_SECONDS` is reused)."""
    import psutil

    now = time.monotonic()
    if now - _memory_reading[0] >= MEMORY_READING_SECONDS:
        _memory_reading[:] = [now, float(psutil.virtual_memory().available)]
    return _memory_reading[1]


def _bytes(n: float) -> str:
    for unit in ("B", "kB", "MB", "GB", "TB"):
        if n < 1000 or unit == "TB":
            return f"{n:.3g} {unit}"
        n /= 1000
    return ""


def _duration(seconds: float) -> str:
    for unit, size in (("days", 86400.0), ("h", 3600.0), ("min", 60.0)):
        if seconds >= size:
            return f"{seconds / size:.3g} {unit}"
    return f"{seconds:.2g} s"


def _steps_per_update(p: Params, sc: Scene) -> float:
    """Layer steps per bed update: the fixed step's count, or the CFL step of the steady
    layer at x = 0 (local equilibrium, the largest speed) with a measured margin."""
    bed_turn = 2.0 * math.pi / p.n_theta
    if p.dt_policy == "fixed":
        return float(math.ceil(bed_turn / p.dt_fixed - 1e-9))
    h = surface_offset(p.fill) * p.R
    half_length = math.sqrt(p.R * p.R - h * h)
    q0 = 0.5 * p.omega * half_length**2  # steady flux at x = 0
    # the kernels' closure as plain Python: no compiled code is loaded to plan a run
    P, M = shape_factors.py_func(0.5 if sc.species else sc.f_pure, p.size_ratio)
    drive = driving_acceleration.py_func(p.g, p.mu, math.radians(p.beta_small_deg))
    delta0 = steady_thickness(p.c_bagnold, p.d_small, q0, P, drive)
    speed = wave_factor.py_func(P, M) * q0 / delta0
    dx = 2.0 * half_length / p.n_x
    return max(1.0, math.ceil(_STEP_MARGIN * bed_turn / p.omega * speed / (p.cfl * dx)))


def _bed_rings(p: Params) -> int:
    """Rings of the bed: n_r exchanging rings plus the core rings above the axis
    (fill > 1/2), as ``drumsweep.geometry.build_geometry`` makes them."""
    h = surface_offset(p.fill)
    if h > -1e-9:
        return p.n_r
    return p.n_r + max(1, math.ceil(-h * p.n_r / (1.0 + h) - 1e-9))


def _cadence(p: Params, rev: float, name: str) -> int:
    """A recording interval ``rev`` as whole bed updates: rounded to the nearest with a
    warning when it is not a multiple of 1/n_theta (refused when that is none)."""
    n = float(rev) * p.n_theta if isinstance(rev, (int, float)) else math.nan
    if not math.isfinite(n) or round(n) < 1:
        return p.bed_updates(rev, name)  # the error message
    k = round(n)
    if abs(n - k) > 1e-6 * n:
        warnings.warn(f"{name}={rev!r} is not a multiple of 1/n_theta = {1 / p.n_theta:.6g} rev: "
                      f"rounded to {k / p.n_theta:.6g} rev ({k} bed updates)", stacklevel=3)
    return k


def plan_run(params: Params, scene: str | Scene = "core", revolutions: float = 5.0,
             record_every_rev: float | None = None, snapshot_every_rev: float | None = 1.0,
             memory_limit: float | None = None, **scene_options: Any) -> RunPlan:
    """Check a run's duration and cadences and estimate its memory and time.

    Parameters
    ----------
    params, scene, revolutions, record_every_rev, snapshot_every_rev, scene_options
        as for :func:`run`.
    memory_limit : bytes the run may use; None: what this machine has available now
        (:func:`available_memory`).

    Returns
    -------
    RunPlan

    Raises
    ------
    ValueError
        One line naming the argument: ``revolutions`` or a cadence that is not a
        positive multiple of 1/n_theta; a run whose estimated memory exceeds
        ``memory_limit`` (the message gives the estimate, the part that needs it and
        the limit); a run estimated to take more than ``MAX_RUN_SECONDS``.
    """
    p = Params() if params is None else params
    if not isinstance(p, Params):
        raise TypeError(f"params must be a drumsweep.Params, not {type(p).__name__}")
    sc = make_scene(scene, **scene_options)
    if isinstance(revolutions, bool) or not isinstance(revolutions, (int, float)):
        raise ValueError(f"revolutions={revolutions!r} is invalid: allowed a positive number")
    n_int = p.bed_updates(float(revolutions), "revolutions")
    if record_every_rev is None:
        rec = max(1, round(DEFAULT_RECORD_REV * p.n_theta))
    else:
        rec = _cadence(p, record_every_rev, "record_every_rev")
    snap = _cadence(p, snapshot_every_rev, "snapshot_every_rev") if snapshot_every_rev else 0
    if not sc.has_bed:
        snap = 0
    n_rows = n_int // rec + 1
    n_snaps = n_int // snap if snap else 0
    n_rings = _bed_rings(p) if sc.has_bed else 0
    bed_cells = float(n_rings) * p.n_theta
    memory = {
        "bed": bed_cells * _BED_BYTES.get(sc.name, _BED_BYTES_DEFAULT),
        "snapshots": float(n_snaps) * p.n_r * p.n_theta * _SNAPSHOT_BYTES,
        "series": float(n_rows) * _SERIES_BYTES,
        "layer": float(p.n_x) * _LAYER_BYTES,
    }
    relax_updates = _RELAX_REV * p.n_theta * (1 + getattr(sc, "resize_passes", 0))
    updates = n_int + relax_updates
    steps = updates * _steps_per_update(p, sc)
    stages = STAGES[SCHEME_IDS[p.scheme]]
    cell_step = (_CELL_STEP_SECONDS if p.scheme == "upwind" else stages * _CELL_STAGE_SECONDS) * (
        1.0 if sc.species else _PURE_COST)
    seconds = (_FIXED_SECONDS + steps * p.n_x * cell_step + updates * n_rings * _RING_UPDATE_SECONDS
               + bed_cells * _INIT_CELL_SECONDS.get(sc.name, _INIT_CELL_SECONDS_DEFAULT))
    plan = RunPlan(n_int, rec, snap, n_rows, n_snaps, n_rings, memory, steps, seconds)

    limit = available_memory() if memory_limit is None else memory_limit
    if plan.memory_bytes > limit:
        part = max(memory, key=memory.get)
        rec_rev, snap_rev = rec / p.n_theta, snap / p.n_theta
        what = {
            "bed": (f"n_r={p.n_r} with n_theta={p.n_theta}",
                    f"the bed ({n_rings} rings x {p.n_theta} cells)",
                    "fewer bed cells (n_r, which is n_x // 2 unless given, or n_theta)"),
            "snapshots": (f"revolutions={revolutions!r} with snapshot_every_rev={snap_rev:g}",
                          f"{n_snaps} bed snapshots",
                          "fewer snapshots (a longer snapshot_every_rev, or 0 for none)"),
            "series": (f"revolutions={revolutions!r} with record_every_rev={rec_rev:g}",
                       f"the time series ({n_rows:.3g} rows)",
                       "fewer rows (fewer revolutions or a longer record_every_rev)"),
            "layer": (f"n_x={p.n_x}", f"the layer ({p.n_x} cells)", "a smaller n_x"),
        }[part]
        raise ValueError(
            f"{what[0]} is invalid: the run would need about {_bytes(plan.memory_bytes)} of "
            f"memory, {_bytes(memory[part])} of it for {what[1]}, and {_bytes(limit)} are "
            f"available; allowed {what[2]}")
    if seconds > MAX_RUN_SECONDS:
        raise ValueError(
            f"revolutions={revolutions!r} is invalid with n_x={p.n_x}, n_theta={p.n_theta}: the "
            f"run would take about {_duration(seconds)} ({steps:.3g} layer steps of {p.n_x} "
            f"cells), more than the {_duration(MAX_RUN_SECONDS)} allowed for one run; allowed "
            "fewer revolutions or a coarser grid")
    return plan


def run(
    params: Params | None = None,
    scene: str | Scene = "core",
    revolutions: float = 5.0,
    *,
    record_every_rev: float | None = None,
    snapshot_every_rev: float | None = 1.0,
    progress: bool | None = None,
    defect_tolerance: float = DEFAULT_DEFECT_TOLERANCE,
    **scene_options: Any,
) -> xr.Dataset:
    """Run the model and return its labelled output.

    Parameters
    ----------
    params : all physical and numerical parameters (default ``Params()``).
    scene : "pure", "core", "core_streak" or "mixed" (see ``drumsweep.scenes``),
        or a ``Scene``; ``scene_options`` are passed to ``make_scene``.
    revolutions : duration [rev], a positive multiple of 1/n_theta (one bed update).
    record_every_rev : sampling interval of the time series [rev], a multiple of
        1/n_theta; None: the multiple nearest to 0.005 rev (4 bed updates at n_theta=800).
    snapshot_every_rev : interval of bed snapshots [rev]; None or 0 for none.
    progress : show progress (None: a bar on a terminal or in a notebook; True: also
        lines in a log or a pipe; False: never).
    defect_tolerance : volume that positivity clipping may create, as a fraction of
        the initial bead volume, before the run warns.

    Returns
    -------
    xarray.Dataset with series on ``rev`` (time in revolutions), final profiles on ``xi``,
    the final bed on (``r``, ``theta``) and snapshots on ``snapshot``. Its
    attributes ``volume_created_fraction`` (the larger of ``volume_defect`` and
    ``|small_defect|`` at the end over the initial bead volume) and ``warnings``
    (the RuntimeWarnings the run raised, joined by "; "; empty for a clean run)
    say how far to trust it.

    Raises
    ------
    ValueError
        For bad arguments and for a run this machine cannot hold or that would
        take too long (:func:`plan_run`), before anything is allocated.

    Warns
    -----
    RuntimeWarning
        When the run is estimated to take more than ``LONG_RUN_SECONDS`` (at the
        start, with the estimate), and when positivity clipping created more than
        ``defect_tolerance`` of the bead volume (at the end).
    """
    return run_output(params, scene, revolutions, record_every_rev=record_every_rev,
                      snapshot_every_rev=snapshot_every_rev, progress=progress,
                      defect_tolerance=defect_tolerance, **scene_options).dataset()


def run_output(params: Params | None = None, scene: str | Scene = "core",
               revolutions: float = 5.0, *, record_every_rev: float | None = None,
               snapshot_every_rev: float | None = 1.0, progress: bool | None = None,
               defect_tolerance: float = DEFAULT_DEFECT_TOLERANCE,
               file_attrs: bool = True, initial: Callable | None = None,
               **scene_options: Any) -> RunOutput:
    """:func:`run` without building the ``xarray.Dataset``: its parts
    (``drumsweep.output.RunOutput``), which a sweep stores directly.

    ``file_attrs=False`` leaves out the text attributes a sweep file holds once for
    all its runs or per run as variables (provenance, ``param_*``, scene; as
    ``drumsweep.output.build_output``). ``initial`` builds the state at t = 0 from
    ``(params, scene)`` (default ``drumsweep.state.initial_state``; a sweep's worker
    passes a ``drumsweep.state.SharedStart``)."""
    p = Params() if params is None else params
    sc = make_scene(scene, **scene_options)
    if p.model == "moving" and not sc.has_bed:
        raise ValueError(
            f"model='moving' is invalid for scene {sc.name!r}: the moving interface moves the bed "
            "and this scene has none; allowed model='static'")
    tol = defect_tolerance
    if isinstance(tol, bool) or not isinstance(tol, (int, float)) or not tol >= 0 or tol == math.inf:
        raise ValueError(f"defect_tolerance={tol!r} is invalid: allowed a finite number >= 0")
    plan = plan_run(p, sc, revolutions, record_every_rev, snapshot_every_rev)
    notes: list[str] = []
    if plan.seconds > LONG_RUN_SECONDS:
        notes.append(f"the run is estimated to take about {_duration(plan.seconds)} "
                     f"({plan.layer_steps:.3g} layer steps of {p.n_x} cells)")
        warnings.warn(notes[-1], RuntimeWarning, stacklevel=3)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = _integrate(p, sc, plan, progress, file_attrs, initial or initial_state)
    for w in caught:  # shown as raised, after the run, and kept in the dataset
        warnings.warn_explicit(w.message, w.category, w.filename, w.lineno, source=w.source)
        if issubclass(w.category, RuntimeWarning):
            notes.append(str(w.message))
    created = volume_created(out)
    out.attrs["volume_created_fraction"] = created
    if created > tol:
        notes.append(f"positivity clipping created {created:.3g} of the bead volume, above "
                     f"defect_tolerance = {tol:g} (volume_defect, small_defect; "
                     "docs/model.md, Positivity)")
        warnings.warn(notes[-1], RuntimeWarning, stacklevel=3)
    out.attrs["warnings"] = "; ".join(dict.fromkeys(notes))
    return out


def volume_created(out: RunOutput) -> float:
    """Volume created by positivity clipping over a run, as a fraction of its initial volume:
    the larger of ``volume_defect`` and ``|small_defect|`` at the end (of a run's parts)."""
    defect = out.data.get("volume_defect")
    if defect is None or not len(defect[1]):
        return 0.0
    last = max(abs(float(defect[1][-1])), abs(float(out.data["small_defect"][1][-1])))
    return last / float(out.attrs["initial_volume"])


def _integrate(p: Params, sc: Scene, plan: RunPlan, progress: bool | None,
               file_attrs: bool, initial: Callable) -> RunOutput:
    """Build the state, integrate it as ``plan`` says and label the output."""
    with compile_watch(say_compiling if progress is not False else None) as compiling:
        t0, cpu0 = time.perf_counter(), time.thread_time()
        st, info = initial(p, sc)
        c_init = compiling.seconds
        t_init = time.perf_counter() - t0 - c_init
        ds = _loop(p, sc, plan, progress, st, info, t_init, compiling, c_init, cpu0, file_attrs)
    return ds


def _loop(p: Params, sc: Scene, plan: RunPlan, progress: bool | None, st, info, t_init: float,
          compiling, c_init: float, cpu0: float, file_attrs: bool = True) -> RunOutput:
    """The time loop of :func:`_integrate` and the dataset; compilation is not run time."""
    n_int, rec, snap = plan.bed_updates, plan.record_every, plan.snapshot_every
    init_volume = st.layer_volume() + (st.geom.bed_area() if sc.has_bed else 0.0)
    init_small = st.layer_small() + st.bed_small_exact()

    series = np.zeros((plan.n_rows, N_SERIES))
    snaps = np.full((plan.n_snapshots, len(st.out_ring), p.n_theta), np.nan, np.float32)
    bar = progress_bar(n_int / p.n_theta, f"drumsweep {sc.name}", "rev", progress, fmt="{:.2f}")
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
    t_run = time.perf_counter() - t1 - (compiling.seconds - c_init)
    cpu = time.thread_time() - cpu0
    return build_output(st, series[:row], snaps[:k_snap], rec, snap, info, {
        "wall_time": t_run,
        "init_time": t_init,
        "compile_time": compiling.seconds,
        "cpu_time": cpu,
        "initial_volume": init_volume,
        "initial_small_volume": init_small,
    }, file_attrs=file_attrs)
