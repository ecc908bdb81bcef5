"""A run's state: every array the kernels work on, packed as ``drumsweep.kernels.layout`` says.

:func:`build_state` turns ``Params`` + scene into the packed arrays (layer
state ``U``, work rows ``W``, coefficients ``coef``, bed and ring tables,
coupling, moving-interface state) with the bed filled from the scene and the
layer at a first guess; the scene's ``initialize`` then relaxes it.
:meth:`State.integrate` is the one call into the compiled time loop.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from dataclasses import dataclass

import numpy as np

from .errors import RunError
from .geometry import Geometry, build_geometry
from .kernels import layout
from .kernels.bed import bed_image, bed_small_partial, bed_small_volume, hold_ends, plan_exchange
from .kernels.closure import driving_acceleration, shape_factors, steady_thickness
from .kernels.driver import integrate
from .kernels.interface import segment_fractions
from .params import Params
from .scenes import Scene

RELAX_CHUNK_REV = 0.02  # relaxation is checked for steadiness after each chunk
RELAX_MAX_REV = 1.0
RELAX_TOL = 1e-10  # max |change of delta or C| over a chunk, relative to max delta


def _row(name: str, slot: int, table: str, doc: str) -> property:
    def get(self):
        return getattr(self, table)[slot]

    def set_(self, value):
        getattr(self, table)[slot][...] = value

    return property(get, set_, doc=f"{doc} (view of ``{table}[{name}]``)")


@dataclass
class State:
    """The packed arrays of one run (layouts in ``drumsweep.kernels.layout``).

    p, scene, geom : what the arrays were built from.
    U, W, coef : layer state, per-cell work rows, run constants.
    bed, RI, RF, CPL, cw, out_ring : bed ring buffer, ring tables, ring-layer
        coupling and the rings shown in output images (empty without a bed).
    iface : moving-interface state followed by the f_c schedule.
    diag : diagnostics accumulated over the run.
    s : bed updates done.

    The rows most code needs have names: ``delta``, ``q``, ``C`` (layer state),
    ``src_in``, ``srcC_in``, ``src_out``, ``wall_w``, ``gG``, ``dep_small``
    (work rows) and ``t_dep``, ``t_feed`` (ring tables); each is a view, so
    writing into it writes the packed array.
    """

    RELAX_TOL = RELAX_TOL

    p: Params
    scene: Scene
    geom: Geometry
    U: np.ndarray
    W: np.ndarray
    coef: np.ndarray
    bed: np.ndarray
    RI: np.ndarray
    RF: np.ndarray
    CPL: np.ndarray
    cw: np.ndarray
    out_ring: np.ndarray
    iface: np.ndarray
    diag: np.ndarray
    s: int = 0

    delta = _row("U_DELTA", layout.U_DELTA, "U", "layer thickness [m]")
    q = _row("U_Q", layout.U_Q, "U", "volume flux [m^2/s]")
    C = _row("U_C", layout.U_C, "U", "small-bead thickness [m]")
    src_in = _row("W_SRC_IN", layout.W_SRC_IN, "W", "feed from the bed [m/s]")
    srcC_in = _row("W_SRCC_IN", layout.W_SRCC_IN, "W", "small-bead part of the feed [m/s]")
    src_out = _row("W_SRC_OUT", layout.W_SRC_OUT, "W", "deposit into the bed [m/s]")
    wall_w = _row("W_WALL_W", layout.W_WALL_W, "W", "wall-outflow remap weights [1/m]")
    gG = _row("W_GG", layout.W_GG, "W", "driving acceleration g (sin beta - mu cos beta) [m/s^2]")
    dep_small = _row("W_DEP_SMALL", layout.W_DEP_SMALL, "W", "small-bead deposit of the interval [m^2]")
    t_dep = _row("RI_T_DEP", layout.RI_T_DEP, "RI", "travel position of each ring's first bed cell")
    t_feed = _row("RI_T_FEED", layout.RI_T_FEED, "RI", "one past each ring's last bed cell")

    def integrate(self, n_intervals: int, *, relax: bool = False, record_initial: bool = False,
                  record_every: int = 0, series: np.ndarray | None = None,
                  snap_every: int = 0, snaps: np.ndarray | None = None) -> int:
        """Advance by ``n_intervals`` bed intervals in the compiled loop; returns the updates done.

        ``relax`` holds the bed still and lets the wall outflow leave (see
        :meth:`relax`). Series rows (``series``, columns ``layout.S_*``) are
        written when the update count is a multiple of ``record_every`` (and once
        first with ``record_initial``), bed images into ``snaps`` when it is a
        multiple of ``snap_every``; both from row 0. Raises :class:`RunError`
        when the kernel stops early.
        """
        if series is None:
            series = np.zeros((0, layout.N_SERIES))
        if snaps is None:
            snaps = np.zeros((0, 0, 0), np.float32)
        ctrl = np.zeros(layout.N_CTRL, dtype=np.int64)
        ctrl[layout.CTRL_S0] = self.s
        ctrl[layout.CTRL_N_INTERVALS] = n_intervals
        ctrl[layout.CTRL_RELAX] = relax
        ctrl[layout.CTRL_RECORD_INITIAL] = record_initial
        ctrl[layout.CTRL_RECORD_EVERY] = record_every
        ctrl[layout.CTRL_SNAP_EVERY] = snap_every
        done = integrate(self.U, self.W, self.coef, self.bed, self.RI, self.RF, self.CPL, self.cw,
                         self.out_ring, self.iface, ctrl, series, snaps, self.diag)
        if not relax:
            self.s += done
        self._raise_status()
        return done

    def copy(self, p: Params) -> "State":
        """A copy of the arrays for ``p``, a Params that differs from this state's only in
        :data:`AFTER_START` (the coefficients are built for ``p``)."""
        arrays = {f.name: getattr(self, f.name).copy() for f in dataclasses.fields(self)
                  if isinstance(getattr(self, f.name), np.ndarray)}
        arrays["coef"] = coefficients(p, self.scene, self.geom)
        return dataclasses.replace(self, p=p, **arrays)

    def _raise_status(self) -> None:
        status = int(self.diag[layout.DIAG_STATUS])
        if not status:
            return
        p = self.p
        at = self.diag[layout.DIAG_STATUS_TIME] / p.n_theta
        if status == layout.STATUS_CFL:
            limit = p.cfl_limit()
            raise RunError(
                f"dt_fixed={p.dt_fixed!r} breaks the CFL condition (Courant number "
                f"{self.diag[layout.DIAG_MAX_CFL]:.3g} > {limit:g} for scheme={p.scheme!r} at "
                f"{at:.4g} rev); use dt_policy='cfl' or a smaller dt_fixed"
            )
        raise RunError(f"the layer state became non-finite at {at:.4g} rev")

    def relax(self, warn: bool = True) -> dict[str, float]:
        """Bring the layer to the steady state of the current bed (bed held still).

        The wall outflow leaves during relaxation, so the steady state reached is
        the one with no flux at the wall whatever the initial guess held
        (docs/model_notes.md, section 4). Steadiness is judged on every cell but
        the last: in the discrete steady state the last cell's inflow equals its
        kinematic outflow exactly, so it empties, but only algebraically slowly
        (its own outflow vanishes with its thickness); what it still holds is
        physically negligible and leaves through the wall remap once the run
        starts. Returns the relaxation time [rev] and the final residual; warns if
        the residual is above ``RELAX_TOL`` after ``RELAX_MAX_REV`` (unless
        ``warn=False``).
        """
        n_theta = self.p.n_theta
        chunk = max(1, int(round(RELAX_CHUNK_REV * n_theta)))
        elapsed = 0
        resid = math.inf
        while elapsed < RELAX_MAX_REV * n_theta:
            before = np.concatenate([self.delta[:-1], self.C[:-1]])
            self.integrate(chunk, relax=True)
            elapsed += chunk
            change = np.max(np.abs(np.concatenate([self.delta[:-1], self.C[:-1]]) - before))
            resid = float(change / max(np.max(self.delta), 1e-300))
            if resid < RELAX_TOL:
                break
        else:
            if warn:
                warnings.warn(
                    f"the initial layer did not become steady within {RELAX_MAX_REV} rev of "
                    f"relaxation (residual {resid:.2g} > {RELAX_TOL:g}); the run starts from "
                    "that state", RuntimeWarning, stacklevel=5)
        return {"relax_rev": elapsed / n_theta, "relax_residual": resid}

    def set_bed(self, fraction: np.ndarray) -> None:
        """Fill the bed from ``fraction[j, t]`` (ring j, travel position t) at s = 0."""
        t = np.arange(self.p.n_theta)
        self.bed[:, (-t) % self.p.n_theta] = fraction

    def guess_composition(self) -> None:
        """Start C near its steady state: on the upper half the flux ratio q_A/q
        equals the cumulative feed ratio; downstream of x = 0 keep the midpoint f.

        A poor guess relaxes slowly: small beads at the base of a nearly pure large
        layer move at u_A/2 -> 0, so excess C far upstream washes out only like 1/t.
        """
        n = self.p.n_x
        half = n // 2
        hold_ends(self.RI, self.RF)
        plan_exchange(self.bed, self.s, self.RI, self.RF, self.CPL, self.cw, self.W, self.coef)
        feed_small = np.cumsum(self.srcC_in[:half])
        feed_total = np.cumsum(self.src_in[:half])
        phi = np.clip(feed_small / np.maximum(feed_total, 1e-300), 0.0, 1.0)
        f = np.empty(n)
        f[:half] = _steady_fraction(phi, self.p.size_ratio)
        f[half:] = f[half - 1]
        self.C[:] = f * self.delta

    def start(self) -> None:
        """Make the relaxed state the run's t = 0: interface fractions, f_c, the reference
        thickness of the hydrostatic layer, diagnostics."""
        if self.scene.species:
            fu, fl = segment_fractions(self.delta, self.C, self.W[layout.W_SEG])
            self.iface[layout.I_F_U], self.iface[layout.I_F_L] = fu, fl
            self.iface[layout.I_FC_EMA] = fu
            self.iface[layout.I_FC] = self.p.f_c_initial(fu)
        self.W[layout.W_DREF] = self.delta
        self.reset_diagnostics()

    def reset_diagnostics(self) -> None:
        """Zero the diagnostics and start the bed's running small-bead sum from a full sum."""
        self.diag[:] = 0.0
        self.diag[layout.DIAG_BED_SMALL] = self.bed_small_exact()

    # derived quantities -----------------------------------------------------
    def bed_small_exact(self) -> float:
        """Small-bead volume of the bed (a full sum) [m^2]."""
        if not self.scene.has_bed:
            return 0.0
        if self.coef[layout.COEF_EXACT_ENDS]:
            return float(bed_small_partial(self.bed, self.s, self.RF))
        return float(bed_small_volume(self.bed, self.s, self.RI, self.RF))

    def bed_volume_exact(self) -> float:
        """Volume of the bed from its cell counts [m^2]."""
        if not self.scene.has_bed:
            return 0.0
        if self.coef[layout.COEF_EXACT_ENDS]:
            cells = self.RF[layout.RF_B] - self.RF[layout.RF_A]
        else:
            cells = self.t_feed - self.t_dep
        return float(np.sum(cells * self.RF[layout.RF_CELL_AREA]))

    def layer_volume(self) -> float:
        """Integral of delta over the layer [m^2]."""
        return float(self.delta.sum() * self.geom.dx)

    def layer_small(self) -> float:
        """Small-bead volume of the layer [m^2]."""
        if self.scene.species:
            return float(self.C.sum() * self.geom.dx)
        return self.scene.f_pure * self.layer_volume()

    def image(self, dtype: type = np.float64) -> np.ndarray:
        """Lab-frame image of the bed on the output rings, shape (n_out, n_theta), as
        ``dtype`` (float32: the values rounded as ``astype`` rounds them)."""
        img = np.empty((len(self.out_ring), self.geom.n_theta), dtype=dtype)
        bed_image(self.bed, self.s, self.RI, self.out_ring, img)
        return img


def coefficients(p: Params, scene: Scene, geom: Geometry) -> np.ndarray:
    """The run constants ``coef`` (slots ``layout.COEF_*``, each set once below: one left out
    stays NaN, which the kernels carry into the run's state)."""
    coef = np.full(layout.N_COEF, np.nan)
    beta_small = math.radians(p.beta_small_deg)
    coef[layout.COEF_DX] = geom.dx
    coef[layout.COEF_CBD2] = p.c_bagnold * p.d_small**2
    coef[layout.COEF_SIZE_RATIO] = p.size_ratio
    coef[layout.COEF_DELTA_M] = p.delta_m * p.R
    coef[layout.COEF_TINY] = 1e-10 * p.R
    coef[layout.COEF_F_PURE] = scene.f_pure
    coef[layout.COEF_SPECIES] = scene.species
    coef[layout.COEF_HAS_BED] = scene.has_bed
    coef[layout.COEF_MOVING] = p.model == "moving"
    coef[layout.COEF_OMEGA] = p.omega
    coef[layout.COEF_DTHETA] = geom.dtheta
    coef[layout.COEF_FIXED_DT] = p.dt_policy == "fixed"
    coef[layout.COEF_DT_FIXED] = p.dt_fixed
    coef[layout.COEF_CFL] = p.cfl
    coef[layout.COEF_SCHEME] = layout.SCHEME_IDS[p.scheme]
    coef[layout.COEF_FC_TRACK] = p.f_c_mode == "track"
    coef[layout.COEF_FC_OFFSET] = p.f_c_offset
    coef[layout.COEF_FC_ALPHA] = 1.0 / (p.f_c_tau_rev * p.n_theta)
    coef[layout.COEF_BETA_A] = beta_small
    coef[layout.COEF_BETA_B] = math.radians(p.beta_large_deg)
    coef[layout.COEF_BETA_C] = beta_small
    coef[layout.COEF_DBETA] = p.omega_i_ratio * geom.dtheta
    coef[layout.COEF_GRAVITY] = p.g
    coef[layout.COEF_MU] = p.mu
    coef[layout.COEF_H] = geom.H
    coef[layout.COEF_X_C] = p.x_c * p.R
    coef[layout.COEF_PRESSURE] = p.layer_model == "hydrostatic"
    coef[layout.COEF_PRESSURE_STEP] = p.pressure_split == "step"
    coef[layout.COEF_GCOS] = p.g * math.cos(beta_small)
    coef[layout.COEF_REF_ALPHA] = 1.0 / (p.pressure_tau_rev * p.n_theta)
    coef[layout.COEF_RULE] = layout.RULE_IDS[p.interface_rule]
    coef[layout.COEF_FC_WIDTH] = p.f_c_width
    coef[layout.COEF_EXACT_ENDS] = p.bed_boundary == "exact"
    return coef


def _ring_tables(geom: Geometry, has_bed: bool) -> tuple[np.ndarray, ...]:
    """RI, RF, CPL, cw and out_ring of a geometry (empty without a bed)."""
    n_rings = geom.n_rings if has_bed else 0
    RI = np.zeros((layout.N_RI, n_rings), dtype=np.int64)
    RF = np.zeros((layout.N_RF, n_rings))
    if not has_bed:
        return (RI, RF, np.zeros((layout.N_CPL, 0), dtype=np.int64), np.zeros(0),
                np.zeros(0, dtype=np.int64))
    RI[layout.RI_T_FEED] = geom.m_cells
    RI[layout.RI_M_CELLS] = geom.m_cells
    RI[layout.RI_P_DEP] = geom.p_dep
    RI[layout.RI_EXCHANGING] = geom.exchanging
    RF[layout.RF_CELL_AREA] = geom.cell_area
    RF[layout.RF_R_MID] = geom.r_mid
    RF[layout.RF_THETA_DEP0] = geom.theta_dep0
    RF[layout.RF_THETA_FEED0] = geom.theta_feed0
    RF[layout.RF_B] = geom.m_cells
    CPL = np.zeros((layout.N_CPL, len(geom.w)), dtype=np.int64)
    CPL[layout.CPL_CELL] = geom.w_cell
    CPL[layout.CPL_RING] = geom.w_ring
    return RI, RF, CPL, geom.w.copy(), geom.out_ring.copy()


def _layer_guess(p: Params, geom: Geometry, f: float) -> tuple[np.ndarray, np.ndarray]:
    """Local-equilibrium thickness for the steady flux (a start for relaxation)."""
    P, _ = shape_factors(f, p.size_ratio)
    xf = geom.x_faces[1:]
    q = 0.5 * p.omega * np.maximum(geom.L**2 - xf**2, 0.0)
    q[-1] = q[-2] * 0.5
    gG = driving_acceleration.py_func(p.g, p.mu, math.radians(p.beta_small_deg))
    delta = steady_thickness(p.c_bagnold, p.d_small, q, P, gG)
    delta = np.maximum(delta, 1e-6 * p.R)
    return delta, q


def _steady_fraction(phi: np.ndarray, r: float) -> np.ndarray:
    """f with q_A/q = f^2 / (2 P(f)) = phi (steady upper half: fluxes = cumulative feeds)."""
    lo = np.zeros_like(phi)
    hi = np.ones_like(phi)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        P, _ = shape_factors.py_func(mid, r)
        big = mid * mid / (2.0 * P) > phi
        hi = np.where(big, mid, hi)
        lo = np.where(big, lo, mid)
    return 0.5 * (lo + hi)


def build_state(p: Params, scene: Scene) -> State:
    """The packed arrays of a run: bed filled from the scene, layer at a first guess.

    The static exchange rates (what a scene without a bed uses as they are) are
    the rigid-body feed and deposit of the flat chord; ``W[W_SEG]`` marks the
    moving interface's segments. Call ``scene.initialize`` next.
    """
    geom = build_geometry(p)
    n = p.n_x
    half = n // 2
    W = np.zeros((layout.N_W, n))
    W[layout.W_SRC_OUT, half:] = p.omega * geom.w_sum_cell[half:] / geom.dx
    W[layout.W_SRC_IN, :half] = p.omega * geom.w_sum_cell[half:][::-1] / geom.dx
    xf = geom.x_faces
    W[layout.W_WALL_W, half:] = (xf[half + 1:] ** 2 - xf[half:-1] ** 2) / (geom.L**2 * geom.dx)
    beta = math.radians(p.beta_small_deg)
    W[layout.W_GG] = driving_acceleration.py_func(p.g, p.mu, beta)
    W[layout.W_SEG, geom.x < -p.x_c * p.R] = -1.0
    W[layout.W_SEG, geom.x > p.x_c * p.R] = 1.0
    U = np.zeros((layout.N_U, n))
    U[layout.U_DELTA], U[layout.U_Q] = _layer_guess(p, geom, scene.f_pure if not scene.species else 0.5)
    RI, RF, CPL, cw, out_ring = _ring_tables(geom, scene.has_bed)
    bed = np.full((geom.n_rings, p.n_theta), np.nan) if scene.has_bed else np.zeros((0, p.n_theta))
    iface = np.zeros(layout.N_IFACE + len(p.f_c_values))
    iface[layout.I_BETA_U] = iface[layout.I_BETA_L] = beta
    iface[layout.I_TGT_U] = iface[layout.I_TGT_L] = beta  # segments start at rest on beta_A
    iface[layout.N_IFACE:] = p.f_c_values
    st = State(p, scene, geom, U, W, coefficients(p, scene, geom), bed, RI, RF, CPL, cw, out_ring,
               iface, np.zeros(layout.N_DIAG))
    if scene.has_bed:
        st.set_bed(scene.bed_fraction(geom))
    if scene.species:
        st.guess_composition()
    st.reset_diagnostics()
    return st


def initial_state(p: Params, scene: Scene) -> tuple[State, dict[str, float]]:
    """A run's state at t = 0: arrays built, the scene's initial state, diagnostics zeroed."""
    st = build_state(p, scene)
    info = scene.initialize(st)
    st.start()
    return st, info


#: Params fields that nothing before t = 0 reads (the moving interface's threshold, rule
#: and rate; the hydrostatic pressure, which relaxation turns off): runs that differ only
#: in them start from the same relaxed state (tests/test_shared_start.py checks it bit for bit)
AFTER_START = ("f_c_offset", "f_c_tau_rev", "interface_rule", "f_c_width", "omega_i_ratio",
               "layer_model", "pressure_tau_rev", "pressure_split")


class SharedStart:
    """:func:`initial_state` that keeps the last relaxed state and starts from a copy of
    it a run that differs from it only in :data:`AFTER_START` (as the members of a
    regime map's ensemble do), instead of relaxing again; beds above ``max_bytes``
    are not kept. The relaxation's warnings are raised again for every run that uses it."""

    def __init__(self, max_bytes: float = 64e6) -> None:
        self.max_bytes = max_bytes
        self._kept: tuple | None = None  # (key, state before start, info, warnings)

    @staticmethod
    def _key(p: Params, scene: Scene) -> tuple:
        fields = tuple((f.name, getattr(p, f.name)) for f in dataclasses.fields(p)
                       if f.name not in AFTER_START)
        return type(scene), scene.options, fields

    def __call__(self, p: Params, scene: Scene) -> tuple[State, dict[str, float]]:
        key = self._key(p, scene)
        if self._kept is not None and self._kept[0] == key:
            _, kept, info, caught = self._kept
            st = kept.copy(p)
        else:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                st = build_state(p, scene)
                info = scene.initialize(st)
            self._kept = ((key, st.copy(p), dict(info), list(caught))
                          if st.bed.nbytes <= self.max_bytes else None)
        for w in caught:
            warnings.warn(w.message, w.category, stacklevel=2)
        st.start()
        return st, dict(info)
