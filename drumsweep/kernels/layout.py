"""Named slots of every packed array the kernels share.

The kernels take a handful of flat arrays instead of dozens of arguments. Each
array has a fixed layout given here; Python fills the arrays once per run
(``drumsweep.state``) and the kernels read the slots by these names. Adding a
scalar parameter means one new name in :data:`COEF_SLOTS`, one line where
``drumsweep.state.coefficients`` fills it, and the kernel code that uses it. Each
``*_SLOTS`` tuple numbers its names in order: ``COEF_SLOTS[3] == "DELTA_M"`` makes
``COEF_DELTA_M = 3``, and ``N_COEF`` is the tuple's length.

Arrays (``n_x`` layer cells, ``n_rings`` bed rings, ``n_w`` ring-layer weights):

========== ===================== ======= ===============================================
name       shape                 dtype   holds
========== ===================== ======= ===============================================
U          (N_U, n_x)            float   layer state: thickness, flux, small-bead thickness
W          (N_W, n_x)            float   per-cell work: fluxes, sources, deposits, scratch
coef       (N_COEF,)             float   run constants and switches (switches are 0 or 1)
bed        (n_rings, n_theta)    float   small-bead fraction of the bed cells (ring buffer)
RI         (N_RI, n_rings)       int64   per-ring integers: interface positions, counts
RF         (N_RF, n_rings)       float   per-ring reals: cell areas, radii, angles, scratch
CPL        (N_CPL, n_w)          int64   ring-layer coupling: layer cell and ring per weight
cw         (n_w,)                float   ring-layer coupling weights [m^2]
out_ring   (n_out,)              int64   internal ring shown at each output radius (-1: none)
iface      (N_IFACE + n_sched,)  float   moving-interface state, then the f_c schedule
ctrl       (N_CTRL,)             int64   what one call of ``driver.integrate`` does
series     (rows, N_SERIES)      float   recorded time series (SI units)
snaps      (k, n_out, n_theta)   float   bed images
diag       (N_DIAG,)             float   diagnostics and status, accumulated over a run
========== ===================== ======= ===============================================
"""

# ---------------------------------------------------------------- U: layer state
U_SLOTS = (
    "DELTA",  # layer thickness delta [m]
    "Q",  # volume flux q [m^2/s]
    "C",  # small-bead thickness C = f delta [m]
)

# ---------------------------------------------------------------- W: per-cell work
W_SLOTS = (
    "FQ",  # flux of delta through the cell's downstream face [m^2/s]
    "FM",  # flux of q (momentum) through that face [m^3/s^2]
    "FA",  # flux of C through that face [m^2/s]
    "FINT",  # interface composition handed to the bed (Eq. 25)
    "LAM",  # largest wave speed of the cell [m/s]
    "DEP_SMALL",  # small-bead volume given to the bed in this interval [m^2]
    "SRC_IN",  # feed from the bed, as a rate of thickness [m/s]
    "SRCC_IN",  # small-bead part of that feed [m/s]
    "SRC_OUT",  # deposit into the bed [m/s]
    "WALL_W",  # weight of the cell in the remap of the wall outflow [1/m]
    "GG",  # driving acceleration g (sin beta - mu cos beta) [m/s^2]
    "SEG",  # surface segment of the cell: -1 upper, 0 central, +1 lower
    # MUSCL scratch (drumsweep.kernels.muscl)
    "DELTA0",  # state at the start of the step
    "Q0",
    "C0",
    "VEL",  # cell velocity q / delta (0 in empty cells)
    "SMALL",  # small-bead thickness clipped to [0, delta]; delta for a pure layer
    "LARGE",  # large-bead thickness delta - C
    "DEP",  # small-bead deposit of the stages
    # hydrostatic layer model (drumsweep.kernels.pressure)
    "DREF",  # reference thickness delta_ref the pressure acts on deviations from [m]
    "KAP",  # kappa of the face below the cell, dt^2 g cos(beta) delta_ref / dx^2
    "CP",  # the tridiagonal factorisation: c' of the Thomas algorithm
    "INV",  # ... and the inverse pivots
    "ETA",  # scratch: deviation eta, then the face transfers
    "SBT",  # scratch: small-bead part of the face transfers; limiter factors
    "QOLD",  # q before the explicit step (its change is a face flux, see pressure.py)
    "SUB",  # ... the sub-diagonal factors of the forward sweep
)

# ---------------------------------------------------------------- coef: run constants
COEF_SLOTS = (
    "DX",  # layer cell length [m]
    "CBD2",  # c_bagnold d_small^2 [m^2], the friction coefficient of Eq. 20
    "SIZE_RATIO",  # r = d_small / d_large
    "DELTA_M",  # mixed-zone thickness delta_m of Eq. 25 [m]
    "TINY",  # thickness below which a cell counts as empty [m]
    "F_PURE",  # composition of a one-component layer (1 small, 0 large)
    "SPECIES",  # 1: the small-bead equation is solved
    "HAS_BED",  # 1: the polar bed and its exchange with the layer exist
    "MOVING",  # 1: moving interface (Section 2.2)
    "OMEGA",  # drum rotation rate [rad/s]
    "DTHETA",  # angle of one bed cell [rad]
    "FIXED_DT",  # 1: fixed layer step, 0: CFL-adaptive
    "DT_FIXED",  # fixed step [rad of drum rotation, i.e. units of 1/omega]
    "CFL",  # target Courant number of the adaptive step
    "SCHEME",  # SCHEME_UPWIND or SCHEME_MUSCL
    "FC_TRACK",  # 1: f_c follows the upper segment's running composition
    "FC_OFFSET",  # added to the tracked f_c
    "FC_ALPHA",  # weight of one interval in the running mean (1 / (tau n_theta))
    "BETA_A",  # equilibrium angle of a small-bead-rich segment [rad]
    "BETA_B",  # ... of a large-bead-rich segment [rad]
    "BETA_C",  # angle of the central segment [rad]
    "DBETA",  # largest turn of a segment in one bed interval [rad]
    "GRAVITY",  # gravitational acceleration [m/s^2]
    "MU",  # Coulomb friction coefficient tan(beta_static)
    "H",  # distance of the free surface below the axis [m]
    "X_C",  # half-length of the central segment [m]
    "PRESSURE",  # 1: hydrostatic pressure of the deviation from delta_ref (layer_model)
    "GCOS",  # g cos(beta) of that pressure [m/s^2]
    "REF_ALPHA",  # weight of one bed interval in delta_ref's running mean (1 / (tau n_theta))
    "RULE",  # RULE_* id of interface_rule
    "FC_WIDTH",  # half-width of the band around f_c of the smooth, hysteresis, proportional rules
    "EXACT_ENDS",  # 1: bed ends follow the exact segment crossings (bed_boundary "exact")
)

#: the numerical schemes, numbered ``SCHEME_*``
SCHEMES = (
    "UPWIND",
    "MUSCL",  # MUSCL with 2 SSP Runge-Kutta stages (Heun)
    "MUSCL3",  # ... with 3 stages
    "MUSCL4",  # ... with 4 stages
)

#: the moving interface's rules, numbered ``RULE_*``
RULES = (
    "SWITCH",
    "SMOOTH",
    "HYSTERESIS",
    "PROPORTIONAL",
)

# ---------------------------------------------------------------- RI: ring integers
RI_SLOTS = (
    "T_DEP",  # travel position of the ring's first bed cell (deposit end)
    "T_FEED",  # one past its last bed cell (feed end)
    "T_DEP_N",  # the same at the end of the interval being planned
    "T_FEED_N",
    "K_FEED",  # cells leaving at the feed end in this interval (< 0: added)
    "K_DEP",  # cells deposited at the deposit end (< 0: eroded)
    "M_CELLS",  # bed cells of the ring under the flat chord
    "P_DEP",  # lab angular index of the ring's reference deposit point
    "EXCHANGING",  # 1 if the ring reaches the free surface
)

# ---------------------------------------------------------------- RF: ring reals
RF_SLOTS = (
    "CELL_AREA",  # area of one bed cell [m^2]
    "R_MID",  # ring centre radius [m]
    "THETA_DEP0",  # angle where the ring crosses the flat chord at x > 0 [rad]
    "THETA_FEED0",  # ... at x < 0 [rad]
    "F_OUT_FEED",  # summed fractions of the cells leaving at the feed end
    "F_OUT_DEP",  # ... of the cells eroded at the deposit end
    "DEP_DEP",  # weighted small-bead deposit gathered for the deposit end
    "DEP_FEED",  # ... for the feed end (cells added there)
    "K_FEED",  # volume leaving at the feed end in this interval, in cells (< 0: added)
    "K_DEP",  # volume deposited at the deposit end, in cells (< 0: eroded)
    # bed_boundary "exact": the bed ends as real travel positions (the end cells partly filled)
    "A",  # deposit end
    "B",  # feed end
    "A_N",  # the same at the end of the interval being planned
    "B_N",
)

# ---------------------------------------------------------------- CPL: coupling
CPL_SLOTS = (
    "CELL",  # layer cell (x > 0 half; its mirror n_x - 1 - i feeds)
    "RING",  # bed ring
)

# ---------------------------------------------------------------- iface
IFACE_SLOTS = (
    "BETA_U",  # upper segment angle [rad]
    "BETA_L",  # lower segment angle [rad]
    "FC_EMA",  # running mean of the upper segment's fraction, followed by f_c = "track"
    "F_U",  # mean small-bead fraction of the upper segment (last interval)
    "F_L",  # ... of the lower segment
    "FC",  # f_c in force (last interval)
    "TGT_U",  # equilibrium angle the upper segment turns towards [rad] (hysteresis rule)
    "TGT_L",  # ... the lower segment
)
# N_IFACE: the f_c schedule (one value per half revolution) follows from here

# ---------------------------------------------------------------- ctrl
CTRL_SLOTS = (
    "S0",  # bed updates done before this call
    "N_INTERVALS",  # bed intervals to advance
    "RELAX",  # 1: hold the bed still and let the wall outflow leave (relaxation)
    "RECORD_INITIAL",  # 1: record a series row before the first interval
    "RECORD_EVERY",  # record when the update count is a multiple of this (0: never)
    "SNAP_EVERY",  # take a bed image when it is a multiple of this (0: never)
)

# ---------------------------------------------------------------- series columns
SERIES_SLOTS = (
    "TIME",  # bed intervals since the start
    "Q_MID",  # q at x = 0 (the face between the two central cells) [m^2/s]
    "UA_MID",  # u_A at x = 0 [m/s]
    "UB_MID",  # u_B at x = 0 [m/s]
    "DELTA_MID",  # delta at x = 0 [m]
    "F_MID",  # f at x = 0
    "LAYER_VOLUME",  # integral of delta dx [m^2]
    "LAYER_SMALL",  # integral of C dx [m^2]
    "BED_SMALL",  # small-bead volume in the bed [m^2]
    "VOLUME_DEFECT",  # cumulative volume created by positivity clipping [m^2]
    "SMALL_DEFECT",  # cumulative small-bead volume created by clipping [m^2]
    "WALL_FLUX",  # flux reaching the wall x = L, remapped into the layer [m^2/s]
    "CFL",  # largest Courant number in the last interval
    "STEPS",  # layer steps in the last interval
    "BETA_U",  # upper segment angle [rad] (moving interface)
    "BETA_L",  # lower segment angle [rad]
    "F_U",  # mean small-bead fraction of the upper segment
    "F_L",  # ... of the lower segment
    "F_C",  # critical fraction in force
    "BED_CHANGE",  # change of the bed's volume since the start [m^2]
)

# ---------------------------------------------------------------- diag
DIAG_SLOTS = (
    "VOLUME_DEFECT",  # volume created by clipping delta at 0 [m^2]
    "SMALL_DEFECT",  # small-bead volume created by clipping C to [0, delta] [m^2]
    "STEPS",  # number of layer steps taken
    "MAX_CFL",  # largest Courant number seen
    "STATUS",  # one of STATUS_*
    "STATUS_TIME",  # bed interval at which the status was set
    "Q_CLIPPED",  # number of cell updates where q would have become negative
    "BED_SMALL",  # running small-bead volume of the bed [m^2]
    "BED_SMALL_C",  # compensation term of that running sum
    "BED_CELLS",  # change of the bed's volume since the start [m^2] (moving interface)
    "BED_CELLS_C",  # compensation term
)

#: what ``DIAG_STATUS`` says of a run, numbered ``STATUS_*``
STATUSES = (
    "OK",
    "CFL",  # Courant number above the scheme's limit with a fixed step
    "NONFINITE",  # the layer state became non-finite
)


def _number(prefix: str, names: tuple[str, ...], count: str | None = None) -> None:
    """``<prefix>_<NAME> = k`` for the k-th of ``names`` (and ``count = len(names)``) as
    module globals: plain ints, which numba compiles into the kernels as constants."""
    for k, name in enumerate(names):
        globals()[f"{prefix}_{name}"] = k
    if count is not None:
        globals()[count] = len(names)


_number("U", U_SLOTS, "N_U")
_number("W", W_SLOTS, "N_W")
_number("COEF", COEF_SLOTS, "N_COEF")
_number("SCHEME", SCHEMES)
_number("RULE", RULES)
_number("RI", RI_SLOTS, "N_RI")
_number("RF", RF_SLOTS, "N_RF")
_number("CPL", CPL_SLOTS, "N_CPL")
_number("I", IFACE_SLOTS, "N_IFACE")
_number("CTRL", CTRL_SLOTS, "N_CTRL")
_number("S", SERIES_SLOTS, "N_SERIES")
_number("DIAG", DIAG_SLOTS, "N_DIAG")
_number("STATUS", STATUSES)

#: scheme ids by the names ``Params.scheme`` accepts
SCHEME_IDS = {name.lower(): k for k, name in enumerate(SCHEMES)}
#: rule ids by the names ``Params.interface_rule`` accepts
RULE_IDS = {name.lower(): k for k, name in enumerate(RULES)}
