"""One run: ``Params`` + scene -> flat arrays -> compiled time loop -> ``xarray.Dataset``.

Python only prepares arrays and collects output; the whole time loop is
``drumsweep.kernels.driver.integrate``.
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
import xarray as xr

from .geometry import Geometry, build_geometry
from .kernels import driver as K
from .kernels.layer import (
    DIAG_BED_SMALL, DIAG_MAX_CFL, DIAG_STATUS, DIAG_STATUS_TIME,
    N_DIAG, STATUS_CFL, STATUS_NONFINITE,
)
from .kernels.bed import bed_image, bed_small_volume, plan_exchange
from .kernels.muscl import CFL_MAX as MUSCL_CFL_MAX
from .params import SCHEMES, Params
from .scenes import Scene, core_ring_fractions, make_scene

DEFAULT_RECORD_REV = 0.005  # default sampling interval of the series [rev]
RELAX_CHUNK_REV = 0.02  # relaxation is checked for steadiness after each chunk
RELAX_MAX_REV = 1.0
RELAX_TOL = 1e-10  # max |change of delta or C| over a chunk, relative to max delta


class RunError(RuntimeError):
    """A run that could not be completed (CFL violated, non-finite state)."""


@dataclass
class State:
    """Every array the kernels work on, built once per run."""

    p: Params
    scene: Scene
    geom: Geometry
    delta: np.ndarray
    q: np.ndarray
    C: np.ndarray
    bed: np.ndarray
    src_in: np.ndarray
    srcC_in: np.ndarray
    src_out: np.ndarray
    wall_w: np.ndarray
    gG: np.ndarray
    diag: np.ndarray
    work: dict[str, np.ndarray]
    t_dep: np.ndarray
    t_feed: np.ndarray
    seg: np.ndarray
    iface: np.ndarray
    s: int = 0

    def integrate(self, n_intervals: int, *, relax: bool = False, record_initial: bool = False,
                  record_every: int = 0, series: np.ndarray | None = None,
                  snap_every: int = 0, snaps: np.ndarray | None = None) -> int:
        p, g, w = self.p, self.geom, self.work
        if series is None:
            series = np.zeros((0, K.N_SERIES))
        if snaps is None:
            snaps = np.zeros((0, 0, 0))
        fc_track = isinstance(p.f_c, str)
        fc_sched = np.atleast_1d(np.asarray(0.0 if fc_track else p.f_c, dtype=float))
        done = K.integrate(
            self.delta, self.q, self.C, w["Fq"], w["Fm"], w["FA"], w["fint"], w["lam"],
            w["dep_small"],
            g.dx, self.src_in, self.srcC_in, self.src_out, self.wall_w, self.gG,
            p.c_bagnold * p.d_small**2, p.size_ratio, p.delta_m * p.R, 1e-10 * p.R,
            self.scene.species, self.scene.f_pure,
            self.scene.has_bed, self.bed, self.t_dep, self.t_feed, w["t_dep_n"], w["t_feed_n"],
            g.m_cells, g.p_dep, g.exchanging, g.cell_area, g.w_cell, g.w_ring, g.w,
            w["k_feed"], w["k_dep"], w["f_out_feed"], w["f_out_dep"], w["dep_dep"], w["dep_feed"],
            g.out_ring,
            p.model == "moving", self.seg, self.iface, fc_sched, fc_track, p.f_c_offset,
            1.0 / (p.f_c_tau_rev * p.n_theta), math.radians(p.beta_small_deg),
            math.radians(p.beta_large_deg), math.radians(p.beta_small_deg),
            p.omega_i_ratio * g.dtheta, p.g, p.mu, g.r_mid, g.H, p.x_c * p.R,
            g.theta_dep0, g.theta_feed0,
            p.omega, g.dtheta, self.s, n_intervals, p.dt_policy == "fixed", p.dt_fixed, p.cfl,
            relax, SCHEMES.index(p.scheme), record_initial, record_every, series, snap_every,
            snaps, self.diag,
        )
        if not relax:
            self.s += done
        status = int(self.diag[DIAG_STATUS])
        if status:
            at = self.diag[DIAG_STATUS_TIME] / p.n_theta
            if status == STATUS_CFL:
                limit = MUSCL_CFL_MAX if p.scheme == "muscl" else 1.0
                raise RunError(
                    f"dt_fixed={p.dt_fixed!r} breaks the CFL condition (Courant number "
                    f"{self.diag[DIAG_MAX_CFL]:.3g} > {limit:g} for scheme={p.scheme!r} at "
                    f"{at:.4g} rev); use dt_policy='cfl' or a smaller dt_fixed"
                )
            if status == STATUS_NONFINITE:
                raise RunError(f"the layer state became non-finite at {at:.4g} rev")
        return done

    # derived quantities -----------------------------------------------------
    def bed_small_exact(self) -> float:
        if not self.scene.has_bed:
            return 0.0
        return float(bed_small_volume(self.bed, self.s, self.t_dep, self.t_feed,
                                      self.geom.cell_area))

    def layer_volume(self) -> float:
        return float(self.delta.sum() * self.geom.dx)

    def layer_small(self) -> float:
        if self.scene.species:
            return float(self.C.sum() * self.geom.dx)
        return self.scene.f_pure * self.layer_volume()

    def image(self) -> np.ndarray:
        g = self.geom
        img = np.empty((len(g.out_ring), g.n_theta))
        bed_image(self.bed, self.s, self.t_dep, self.t_feed, g.p_dep, g.out_ring, img)
        return img


def _layer_guess(p: Params, g: Geometry, f: float) -> tuple[np.ndarray, np.ndarray]:
    """Local-equilibrium thickness for the steady flux (a start for relaxation)."""
    from .kernels.closure import shape_factors

    P, _ = shape_factors(f, p.size_ratio)
    xf = g.x_faces[1:]
    q = 0.5 * p.omega * np.maximum(g.L**2 - xf**2, 0.0)
    q[-1] = q[-2] * 0.5
    beta = math.radians(p.beta_small_deg)
    gG = p.g * (math.sin(beta) - p.mu * math.cos(beta))
    delta = (p.c_bagnold * p.d_small**2 * q**2 / (P * P * gG)) ** 0.2
    delta = np.maximum(delta, 1e-6 * p.R)
    return delta, q


def _steady_fraction(phi: np.ndarray, r: float) -> np.ndarray:
    """f with q_A/q = f^2 / (2 P(f)) = phi (steady upper half: fluxes = cumulative feeds)."""
    lo = np.zeros_like(phi)
    hi = np.ones_like(phi)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        P = mid * (1.0 - 0.5 * mid) + 0.5 * r * (1.0 - mid) ** 2
        big = mid * mid / (2.0 * P) > phi
        hi = np.where(big, mid, hi)
        lo = np.where(big, lo, mid)
    return 0.5 * (lo + hi)


def build_state(p: Params, scene: Scene) -> State:
    """Arrays for a run, with the layer not yet relaxed."""
    g = build_geometry(p)
    n = p.n_x
    half = n // 2
    # static exchange rates (used as they are by a scene without a bed)
    src_in = np.zeros(n)
    src_out = np.zeros(n)
    src_out[half:] = p.omega * g.w_sum_cell[half:] / g.dx
    src_in[:half] = p.omega * g.w_sum_cell[half:][::-1] / g.dx
    srcC_in = np.zeros(n)
    wall_w = np.zeros(n)
    xf = g.x_faces
    wall_w[half:] = (xf[half + 1:] ** 2 - xf[half:-1] ** 2) / (g.L**2 * g.dx)
    beta = math.radians(p.beta_small_deg)
    gG = np.full(n, p.g * (math.sin(beta) - p.mu * math.cos(beta)))
    f0 = scene.f_pure if not scene.species else 0.5
    delta, q = _layer_guess(p, g, f0)
    C = np.zeros(n)
    n_rings = g.n_rings
    t_dep = np.zeros(n_rings, dtype=np.int64)
    t_feed = g.m_cells.copy()
    if scene.has_bed:
        frac = scene.bed_fraction(g)
        bed = np.full((n_rings, p.n_theta), np.nan)
        t = np.arange(p.n_theta)
        bed[:, (-t) % p.n_theta] = frac
    else:
        bed = np.zeros((0, p.n_theta))
    work = {k: np.zeros(n) for k in ("Fq", "Fm", "FA", "fint", "lam", "dep_small")}
    for k in ("f_out_feed", "f_out_dep", "dep_dep", "dep_feed"):
        work[k] = np.zeros(n_rings)
    for k in ("t_dep_n", "t_feed_n", "k_feed", "k_dep"):
        work[k] = np.zeros(n_rings, dtype=np.int64)
    seg = np.zeros(n, dtype=np.int8)
    seg[g.x < -p.x_c * p.R] = -1
    seg[g.x > p.x_c * p.R] = 1
    iface = np.zeros(K.N_IFACE)
    iface[K.I_BETA_U] = iface[K.I_BETA_L] = beta
    diag = np.zeros(N_DIAG)
    st = State(p, scene, g, delta, q, C, bed, src_in, srcC_in, src_out, wall_w, gG, diag, work,
               t_dep, t_feed, seg, iface)
    if scene.species:
        _guess_composition(st)
    _reset_bed_sum(st)
    return st


def _guess_composition(st: State) -> None:
    """Start C near its steady state: on the upper half the flux ratio q_A/q
    equals the cumulative feed ratio; downstream of x = 0 keep the midpoint f.

    A poor guess relaxes slowly: small beads at the base of a nearly pure large
    layer move at u_A/2 -> 0, so excess C far upstream washes out only like 1/t.
    """
    g, w = st.geom, st.work
    n, half = st.p.n_x, st.p.n_x // 2
    plan_exchange(st.bed, st.s, g.exchanging, st.t_dep, st.t_feed, st.t_dep, st.t_feed, g.w_cell,
                  g.w_ring, g.w, g.dtheta, g.dtheta / st.p.omega, g.dx, w["k_feed"], w["k_dep"],
                  w["f_out_feed"], w["f_out_dep"], st.src_in, st.srcC_in, st.src_out)
    feed_small = np.cumsum(st.srcC_in[:half])
    feed_total = np.cumsum(st.src_in[:half])
    phi = np.clip(feed_small / np.maximum(feed_total, 1e-300), 0.0, 1.0)
    f = np.empty(n)
    f[:half] = _steady_fraction(phi, st.p.size_ratio)
    f[half:] = f[half - 1]
    st.C[:] = f * st.delta


def _reset_bed_sum(st: State) -> None:
    st.diag[:] = 0.0
    st.diag[DIAG_BED_SMALL] = st.bed_small_exact()


def relax_layer(st: State, warn: bool = True) -> dict[str, float]:
    """Bring the layer to the steady state of the initial bed (bed held still).

    The wall outflow leaves during relaxation, so the steady state reached is
    the one with no flux at the wall whatever the initial guess held
    (MODEL_NOTES section 4). Steadiness is judged on every cell but the last:
    in the discrete steady state the last cell's inflow equals its kinematic
    outflow exactly, so it empties, but only algebraically slowly (its own
    outflow vanishes with its thickness); what it still holds is physically
    negligible and leaves through the wall remap once the run starts.
    Returns the relaxation time [rev] and the final residual; warns if the
    residual is above ``RELAX_TOL`` after ``RELAX_MAX_REV`` (unless ``warn=False``).
    """
    chunk = max(1, int(round(RELAX_CHUNK_REV * st.p.n_theta)))
    elapsed = 0
    resid = math.inf
    while elapsed < RELAX_MAX_REV * st.p.n_theta:
        before = np.concatenate([st.delta[:-1], st.C[:-1]])
        st.integrate(chunk, relax=True)
        elapsed += chunk
        change = np.max(np.abs(np.concatenate([st.delta[:-1], st.C[:-1]]) - before))
        resid = float(change / max(np.max(st.delta), 1e-300))
        if resid < RELAX_TOL:
            break
    else:
        if not warn:
            return {"relax_rev": elapsed / st.p.n_theta, "relax_residual": resid}
        warnings.warn(
            f"the initial layer did not become steady within {RELAX_MAX_REV} rev of relaxation "
            f"(residual {resid:.2g} > {RELAX_TOL:g}); the run starts from that state",
            RuntimeWarning, stacklevel=4)
    return {"relax_rev": elapsed / st.p.n_theta, "relax_residual": resid}


def initial_state(p: Params, scene: Scene) -> tuple[State, dict[str, float]]:
    """A run's state at t = 0: bed from the scene, layer relaxed over it."""
    st = build_state(p, scene)
    info = relax_layer(st)
    if scene.name in ("core", "core_streak"):
        # the core holds half of all material, bed plus layer: adjust it for the
        # layer's own load and relax again (a fixed point; 2-4 passes)
        # (the streak of core_streak is added on top of that core)
        g = st.geom
        t = np.arange(p.n_theta)
        core_small = 0.5 * g.bed_area()
        retried = False
        for _ in range(4):
            core_small = 0.5 * (g.bed_area() + st.layer_volume()) - st.layer_small()
            st.bed[:, (-t) % p.n_theta] = scene.bed_fraction(g, small_bed_volume=core_small)
            info = relax_layer(st, warn=retried)
            if info["relax_residual"] >= RELAX_TOL and not retried:
                # small beads left where the resized core now feeds large ones wash out
                # only like 1/t (_guess_composition; seen at 10 rpm): guess afresh, once
                retried = True
                _guess_composition(st)
                info = relax_layer(st)
            total = g.bed_area() + st.layer_volume()
            if scene.name == "core_streak":
                break
            if abs(core_small + st.layer_small() - 0.5 * total) < 1e-6 * total:
                break
        info["core_radius"] = core_radius(g, core_small) / p.R
    if scene.name == "pure" and scene.start_at_rest:
        st.q[:] = 0.0
    if scene.species:
        from .kernels.interface import segment_fractions

        fu, fl = segment_fractions(st.delta, st.C, st.seg)
        st.iface[K.I_F_U], st.iface[K.I_F_L] = fu, fl
        st.iface[K.I_FC_EMA] = fu
        st.iface[K.I_FC] = (fu + p.f_c_offset if isinstance(p.f_c, str)
                            else np.atleast_1d(p.f_c)[0])
    _reset_bed_sum(st)
    return st, info


def core_radius(g: Geometry, small_volume: float) -> float:
    """Radius [m] of a core of ``small_volume`` built by ``core_ring_fractions``."""
    f = core_ring_fractions(g, small_volume)
    k = int(np.argmin(f >= 1.0)) if np.any(f < 1.0) else len(f) - 1
    return float(np.sqrt(g.r_lo[k] ** 2 + f[k] * (g.r_hi[k] ** 2 - g.r_lo[k] ** 2)))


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
    series = np.zeros((n_rows, K.N_SERIES))
    n_snaps = n_int // snap if snap else 0
    snaps = np.full((max(n_snaps, 0), len(st.geom.out_ring), p.n_theta), np.nan)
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
