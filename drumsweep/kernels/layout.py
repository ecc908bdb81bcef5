"""Named slots of every packed array the kernels share.

The kernels take a handful of flat arrays instead of dozens of arguments. Each
array has a fixed layout given here; Python fills the arrays once per run
(``drumsweep.state``) and the kernels read the slots by these names. Adding a
scalar parameter means one new ``COEF_*`` slot, one line where
``drumsweep.state.coefficients`` fills it, and the kernel code that uses it.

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
U_DELTA = 0  # layer thickness delta [m]
U_Q = 1  # volume flux q [m^2/s]
U_C = 2  # small-bead thickness C = f delta [m]
N_U = 3

# ---------------------------------------------------------------- W: per-cell work
W_FQ = 0  # flux of delta through the cell's downstream face [m^2/s]
W_FM = 1  # flux of q (momentum) through that face [m^3/s^2]
W_FA = 2  # flux of C through that face [m^2/s]
W_FINT = 3  # interface composition handed to the bed (Eq. 25)
W_LAM = 4  # largest wave speed of the cell [m/s]
W_DEP_SMALL = 5  # small-bead volume given to the bed in this interval [m^2]
W_SRC_IN = 6  # feed from the bed, as a rate of thickness [m/s]
W_SRCC_IN = 7  # small-bead part of that feed [m/s]
W_SRC_OUT = 8  # deposit into the bed [m/s]
W_WALL_W = 9  # weight of the cell in the remap of the wall outflow [1/m]
W_GG = 10  # driving acceleration g (sin beta - mu cos beta) [m/s^2]
W_SEG = 11  # surface segment of the cell: -1 upper, 0 central, +1 lower
# MUSCL scratch (drumsweep.kernels.muscl)
W_DELTA0 = 12  # state at the start of the step
W_Q0 = 13
W_C0 = 14
W_VEL = 15  # cell velocity q / delta (0 in empty cells)
W_SMALL = 16  # small-bead thickness clipped to [0, delta]; delta for a pure layer
W_LARGE = 17  # large-bead thickness delta - C
W_DEP = 18  # small-bead deposit of the stages
# hydrostatic layer model (drumsweep.kernels.pressure)
W_DREF = 19  # reference thickness delta_ref the pressure acts on deviations from [m]
W_KAP = 20  # kappa of the face below the cell, dt^2 g cos(beta) delta_ref / dx^2
W_CP = 21  # the tridiagonal factorisation: c' of the Thomas algorithm
W_INV = 22  # ... and the inverse pivots
W_ETA = 23  # scratch: deviation eta, then the face transfers
W_SBT = 24  # scratch: small-bead part of the face transfers; limiter factors
W_QOLD = 25  # q before the explicit step (its change is a face flux, see pressure.py)
W_SUB = 26  # ... the sub-diagonal factors of the forward sweep
N_W = 27

# ---------------------------------------------------------------- coef: run constants
COEF_DX = 0  # layer cell length [m]
COEF_CBD2 = 1  # c_bagnold d_small^2 [m^2], the friction coefficient of Eq. 20
COEF_SIZE_RATIO = 2  # r = d_small / d_large
COEF_DELTA_M = 3  # mixed-zone thickness delta_m of Eq. 25 [m]
COEF_TINY = 4  # thickness below which a cell counts as empty [m]
COEF_F_PURE = 5  # composition of a one-component layer (1 small, 0 large)
COEF_SPECIES = 6  # 1: the small-bead equation is solved
COEF_HAS_BED = 7  # 1: the polar bed and its exchange with the layer exist
COEF_MOVING = 8  # 1: moving interface (Section 2.2)
COEF_OMEGA = 9  # drum rotation rate [rad/s]
COEF_DTHETA = 10  # angle of one bed cell [rad]
COEF_FIXED_DT = 11  # 1: fixed layer step, 0: CFL-adaptive
COEF_DT_FIXED = 12  # fixed step [rad of drum rotation, i.e. units of 1/omega]
COEF_CFL = 13  # target Courant number of the adaptive step
COEF_SCHEME = 14  # SCHEME_UPWIND or SCHEME_MUSCL
COEF_FC_TRACK = 15  # 1: f_c follows the upper segment's running composition
COEF_FC_OFFSET = 16  # added to the tracked f_c
COEF_FC_ALPHA = 17  # weight of one interval in the running mean (1 / (tau n_theta))
COEF_BETA_A = 18  # equilibrium angle of a small-bead-rich segment [rad]
COEF_BETA_B = 19  # ... of a large-bead-rich segment [rad]
COEF_BETA_C = 20  # angle of the central segment [rad]
COEF_DBETA = 21  # largest turn of a segment in one bed interval [rad]
COEF_GRAVITY = 22  # gravitational acceleration [m/s^2]
COEF_MU = 23  # Coulomb friction coefficient tan(beta_static)
COEF_H = 24  # distance of the free surface below the axis [m]
COEF_X_C = 25  # half-length of the central segment [m]
COEF_PRESSURE = 26  # 1: hydrostatic pressure of the deviation from delta_ref (layer_model)
COEF_GCOS = 27  # g cos(beta) of that pressure [m/s^2]
COEF_REF_ALPHA = 28  # weight of one bed interval in delta_ref's running mean (1 / (tau n_theta))
COEF_RULE = 29  # RULE_* id of interface_rule
COEF_FC_WIDTH = 30  # half-width of the band around f_c of the smooth, hysteresis, proportional rules
COEF_EXACT_ENDS = 31  # 1: bed ends follow the exact segment crossings (bed_boundary "exact")
N_COEF = 32

SCHEME_UPWIND = 0
SCHEME_MUSCL = 1  # MUSCL with 2 SSP Runge-Kutta stages (Heun)
SCHEME_MUSCL3 = 2  # ... with 3 stages
SCHEME_MUSCL4 = 3  # ... with 4 stages
#: scheme ids by the names ``Params.scheme`` accepts
SCHEME_IDS = {"upwind": SCHEME_UPWIND, "muscl": SCHEME_MUSCL, "muscl3": SCHEME_MUSCL3,
              "muscl4": SCHEME_MUSCL4}

RULE_SWITCH = 0
RULE_SMOOTH = 1
RULE_HYSTERESIS = 2
RULE_PROPORTIONAL = 3
#: rule ids by the names ``Params.interface_rule`` accepts
RULE_IDS = {"switch": RULE_SWITCH, "smooth": RULE_SMOOTH, "hysteresis": RULE_HYSTERESIS,
            "proportional": RULE_PROPORTIONAL}

# ---------------------------------------------------------------- RI: ring integers
RI_T_DEP = 0  # travel position of the ring's first bed cell (deposit end)
RI_T_FEED = 1  # one past its last bed cell (feed end)
RI_T_DEP_N = 2  # the same at the end of the interval being planned
RI_T_FEED_N = 3
RI_K_FEED = 4  # cells leaving at the feed end in this interval (< 0: added)
RI_K_DEP = 5  # cells deposited at the deposit end (< 0: eroded)
RI_M_CELLS = 6  # bed cells of the ring under the flat chord
RI_P_DEP = 7  # lab angular index of the ring's reference deposit point
RI_EXCHANGING = 8  # 1 if the ring reaches the free surface
N_RI = 9

# ---------------------------------------------------------------- RF: ring reals
RF_CELL_AREA = 0  # area of one bed cell [m^2]
RF_R_MID = 1  # ring centre radius [m]
RF_THETA_DEP0 = 2  # angle where the ring crosses the flat chord at x > 0 [rad]
RF_THETA_FEED0 = 3  # ... at x < 0 [rad]
RF_F_OUT_FEED = 4  # summed fractions of the cells leaving at the feed end
RF_F_OUT_DEP = 5  # ... of the cells eroded at the deposit end
RF_DEP_DEP = 6  # weighted small-bead deposit gathered for the deposit end
RF_DEP_FEED = 7  # ... for the feed end (cells added there)
RF_K_FEED = 8  # volume leaving at the feed end in this interval, in cells (< 0: added)
RF_K_DEP = 9  # volume deposited at the deposit end, in cells (< 0: eroded)
# bed_boundary "exact": the bed ends as real travel positions (the end cells partly filled)
RF_A = 10  # deposit end
RF_B = 11  # feed end
RF_A_N = 12  # the same at the end of the interval being planned
RF_B_N = 13
N_RF = 14

# ---------------------------------------------------------------- CPL: coupling
CPL_CELL = 0  # layer cell (x > 0 half; its mirror n_x - 1 - i feeds)
CPL_RING = 1  # bed ring
N_CPL = 2

# ---------------------------------------------------------------- iface
I_BETA_U = 0  # upper segment angle [rad]
I_BETA_L = 1  # lower segment angle [rad]
I_FC_EMA = 2  # running mean of the upper segment's fraction, followed by f_c = "track"
I_F_U = 3  # mean small-bead fraction of the upper segment (last interval)
I_F_L = 4  # ... of the lower segment
I_FC = 5  # f_c in force (last interval)
I_TGT_U = 6  # equilibrium angle the upper segment turns towards [rad] (hysteresis rule)
I_TGT_L = 7  # ... the lower segment
N_IFACE = 8  # the f_c schedule (one value per half revolution) follows from here

# ---------------------------------------------------------------- ctrl
CTRL_S0 = 0  # bed updates done before this call
CTRL_N_INTERVALS = 1  # bed intervals to advance
CTRL_RELAX = 2  # 1: hold the bed still and let the wall outflow leave (relaxation)
CTRL_RECORD_INITIAL = 3  # 1: record a series row before the first interval
CTRL_RECORD_EVERY = 4  # record when the update count is a multiple of this (0: never)
CTRL_SNAP_EVERY = 5  # take a bed image when it is a multiple of this (0: never)
N_CTRL = 6

# ---------------------------------------------------------------- series columns
S_TIME = 0  # bed intervals since the start
S_Q_MID = 1  # q at x = 0 (the face between the two central cells) [m^2/s]
S_UA_MID = 2  # u_A at x = 0 [m/s]
S_UB_MID = 3  # u_B at x = 0 [m/s]
S_DELTA_MID = 4  # delta at x = 0 [m]
S_F_MID = 5  # f at x = 0
S_LAYER_VOLUME = 6  # integral of delta dx [m^2]
S_LAYER_SMALL = 7  # integral of C dx [m^2]
S_BED_SMALL = 8  # small-bead volume in the bed [m^2]
S_VOLUME_DEFECT = 9  # cumulative volume created by positivity clipping [m^2]
S_SMALL_DEFECT = 10  # cumulative small-bead volume created by clipping [m^2]
S_WALL_FLUX = 11  # flux reaching the wall x = L, remapped into the layer [m^2/s]
S_CFL = 12  # largest Courant number in the last interval
S_STEPS = 13  # layer steps in the last interval
S_BETA_U = 14  # upper segment angle [rad] (moving interface)
S_BETA_L = 15  # lower segment angle [rad]
S_F_U = 16  # mean small-bead fraction of the upper segment
S_F_L = 17  # ... of the lower segment
S_F_C = 18  # critical fraction in force
S_BED_CHANGE = 19  # change of the bed's volume since the start [m^2]
N_SERIES = 20

# ---------------------------------------------------------------- diag
DIAG_VOLUME_DEFECT = 0  # volume created by clipping delta at 0 [m^2]
DIAG_SMALL_DEFECT = 1  # small-bead volume created by clipping C to [0, delta] [m^2]
DIAG_STEPS = 2  # number of layer steps taken
DIAG_MAX_CFL = 3  # largest Courant number seen
DIAG_STATUS = 4  # one of STATUS_*
DIAG_STATUS_TIME = 5  # bed interval at which the status was set
DIAG_Q_CLIPPED = 6  # number of cell updates where q would have become negative
DIAG_BED_SMALL = 7  # running small-bead volume of the bed [m^2]
DIAG_BED_SMALL_C = 8  # compensation term of that running sum
DIAG_BED_CELLS = 9  # change of the bed's volume since the start [m^2] (moving interface)
DIAG_BED_CELLS_C = 10  # compensation term
N_DIAG = 11

STATUS_OK = 0
STATUS_CFL = 1  # Courant number above the scheme's limit with a fixed step
STATUS_NONFINITE = 2  # the layer state became non-finite
