"""Physical and numerical parameters of one drumsweep run.

Every quantity is in SI units unless its name says otherwise (``*_deg`` in
degrees, ``*_rpm`` in revolutions per minute, ``delta_m`` and ``x_c`` in units
of the drum radius ``R``). Defaults are the paper's values (Table 1 and
Section 4.2); ``c_bagnold`` is calibrated as described in ``docs/model.md``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field, fields
from typing import Any

from .kernels.layout import SCHEME_IDS
from .kernels.schemes import CFL_MAX

MODELS = ("static", "moving")  # Section 2.1 / Section 2.2
SCHEMES = tuple(SCHEME_IDS)  # "upwind", "muscl", "muscl3", "muscl4"
LAYER_MODELS = ("paper", "hydrostatic")
PRESSURE_SPLITS = ("stage", "step")
BED_BOUNDARIES = ("cells", "exact")
INTERFACE_RULES = ("switch", "smooth", "hysteresis", "proportional")  # ids: drumsweep.kernels.layout.RULE_IDS
DT_POLICIES = ("cfl", "fixed")
#: Froude numbers omega^2 R / g of a rolling layer: from two decades below the slumping
#: transition (about 1e-4) to the onset of cataracting (about 0.1)
FROUDE_RANGE = (1e-6, 0.1)
#: volume created by positivity clipping, over the initial bead volume, above which a run warns
#: (``defect_tolerance`` of ``drumsweep.run`` and of a sweep spec)
DEFAULT_DEFECT_TOLERANCE = 1e-3


def _fail(name: str, value: Any, allowed: str) -> None:
    raise ValueError(f"{name}={value!r} is invalid: allowed {allowed}")


def _field(default: Any, units: str, long_name: str, help: str, *,
           valid_range: tuple[float, float] | None = None, multiple_of: int = 1,
           choices: tuple[str, ...] | None = None) -> Any:
    """A Params field with its default and its metadata (see :meth:`Params.field_meta`).

    ``valid_range`` is the closed physical range ``(low, high)`` of a number (and
    ``multiple_of`` the step of an integer); ``choices`` the words a string may be.
    """
    meta: dict[str, Any] = {"units": units, "long_name": long_name, "help": help}
    if valid_range is not None:
        meta["valid_range"] = valid_range
        if multiple_of > 1:
            meta["multiple_of"] = multiple_of
    if choices is not None:
        meta["choices"] = choices
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class Params:
    """All parameters of one run (frozen; use :meth:`replace` to vary one).

    Each field carries its units, a long name, a help text and its allowed
    values (``valid_range``, a closed physical range, or ``choices``) as
    ``dataclasses.field`` metadata (:meth:`field_meta`); the command-line flags
    and the netCDF attributes of run and sweep files are made from it. A value
    outside its range, or a combination that breaks a condition between fields
    (d_small <= d_large <= R / 10, size ratio >= 0.15, a Froude number
    omega^2 R / g in [1e-6, 0.1], dynamic angles above the static one, the
    step limits), raises ``ValueError`` with one line naming the field, the
    value and what is allowed (:meth:`allowed`); each help text says why.

    Physical
    --------
    R : drum radius [m].
    fill : fraction of the drum's cross-section occupied by beads, in [0.1, 0.9].
    omega_rpm : drum rotation rate [rev/min].
    d_small, d_large : bead diameters [m].
    size_ratio : d_small / d_large; passing it sets ``d_small = size_ratio * d_large``.
    beta_small_deg, beta_large_deg : dynamic angles of repose (Table 1) [deg].
        The static interface model uses ``beta_small_deg`` everywhere (Section 2.1).
    beta_static_deg : static angle of repose; the friction coefficient is
        ``mu = tan(beta_static)`` (Eq. 8) [deg].
    c_bagnold : composite Bagnold coefficient ``c lambda^2 rho_p / rho`` of Eq. 20.
    delta_m : thickness of the mixed zone at the bed-layer interface (Eq. 25) [R].
    g : gravitational acceleration [m/s^2].

    Interface model
    ---------------
    model : "static" (Section 2.1) or "moving" (Section 2.2).
    omega_i_ratio : interface turning rate omega_i / omega (moving model).
    x_c : half-length of the fixed central surface segment [R] (moving model).
    f_c : critical small-bead fraction (moving model): a number in [0, 1], a
        tuple with one value per half revolution (the last value holds after;
        the paper's Fig. 13 used 0.37, 0.32, 0.26, 0.23), or "track" (default):
        the running mean of the upper segment's own small-bead fraction plus
        ``f_c_offset`` (see docs/model.md).
    f_c_offset : added to the tracked value when ``f_c="track"``.
    f_c_tau_rev : time constant of the tracked running mean [rev].
    interface_rule : how a segment's fraction f sets its turning: "switch"
        (default, Eq. 26: at omega_i towards beta_A above f_c, else beta_B),
        "smooth" (at omega_i towards an angle that ramps from beta_B at
        f_c - f_c_width to beta_A at f_c + f_c_width, a cubic smooth step between),
        "hysteresis" (towards beta_A once f exceeds f_c + f_c_width, beta_B once it
        falls below f_c - f_c_width, unchanged between) or "proportional" (towards
        the switch's angles at omega_i min(1, |f - f_c| / f_c_width)).
    f_c_width : half-width of the band of f around f_c of the "smooth",
        "hysteresis" and "proportional" rules; unused by "switch".
    bed_boundary : where a moving segment crosses a bed ring: "cells" (rounded to
        whole bed cells, the paper's bookkeeping) or "exact" (partly filled end
        cells follow the exact crossing).

    Numerical
    ---------
    n_x : layer cells along the free surface (even).
    n_r : bed rings between the innermost ring that reaches the surface and the
        wall; ``None`` means ``n_x // 2``.
    n_theta : angular bed cells; one bed update turns the drum by 2 pi / n_theta
        (800 gives the paper's pi/400).
    dt_policy : "cfl" (the largest step allowed by ``cfl``, chosen once per bed
        update) or "fixed" (``dt_fixed / omega``, the paper's 1e-4 / omega).
    cfl : target Courant number for ``dt_policy="cfl"``; None: the scheme's
        default (0.9 for "upwind", the scheme's limit for the MUSCL schemes).
    dt_fixed : fixed step in units of 1/omega for ``dt_policy="fixed"``.
    scheme : layer discretisation; "upwind" is the paper's FTBS scheme, "muscl",
        "muscl3" and "muscl4" the second-order MUSCL (minmod) scheme of
        ``drumsweep.kernels.muscl`` with 2, 3 or 4 SSP Runge-Kutta stages, which need a
        Courant number of at most 0.5, 0.95 or 1.35 (``cfl`` and ``dt_fixed``).
    """

    R: float = _field(
        0.16, "m", "drum radius",
        "drum radius [m]: laboratory drums of a few centimetres to kilns of a few metres, and at "
        "least 10 large-bead diameters (a continuum layer needs many beads across the drum).",
        valid_range=(0.01, 10.0))
    fill: float = _field(
        0.5, "1", "fill fraction",
        "fraction of the drum's cross-section occupied by beads; from 0.1 to 0.9 the free "
        "surface lies at least 0.31 R from the wall, several layer thicknesses.",
        valid_range=(0.1, 0.9))
    omega_rpm: float = _field(
        0.75, "1/min", "drum rotation rate",
        "drum rotation rate [rev/min]; with R and g also a Froude number omega^2 R / g from 1e-6 "
        "to 0.1: a rolling layer, neither slumping (discrete avalanches) nor cataracting (beads "
        "thrown off the surface).", valid_range=(0.01, 100.0))
    d_small: float = _field(
        1e-3, "m", "small-bead diameter",
        "diameter of the small beads [m], d_A of the paper: non-cohesive grains from 50 um "
        "(finer powders cohere and feel the air) to 5 cm; size_ratio, when given, sets it.",
        valid_range=(5e-5, 0.05))
    d_large: float = _field(
        3e-3, "m", "large-bead diameter",
        "diameter of the large beads [m], d_B of the paper: at least d_small and at most R / 10; "
        "50 um to 5 cm like d_small.", valid_range=(5e-5, 0.05))
    size_ratio: float | None = _field(
        None, "1", "size ratio d_small/d_large",
        "d_small / d_large; passing it sets d_small = size_ratio * d_large. At about 0.15 and "
        "below small beads fall through the gaps between touching large ones under gravity alone "
        "(spontaneous percolation, 2/sqrt(3) - 1 = 0.155), which the closure's flow-driven "
        "segregation does not describe.", valid_range=(0.15, 1.0))
    beta_small_deg: float = _field(
        29.2, "degree", "dynamic angle of repose of the small beads",
        "dynamic angle of repose of the small beads (Table 1) [deg]; the static interface "
        "model uses it everywhere (Section 2.1); above beta_static_deg, or nothing flows. 10-60 "
        "deg covers dry granular materials.", valid_range=(10.0, 60.0))
    beta_large_deg: float = _field(
        33.5, "degree", "dynamic angle of repose of the large beads",
        "dynamic angle of repose of the large beads (Table 1) [deg]; above beta_static_deg, or "
        "nothing flows. 10-60 deg covers dry granular materials.", valid_range=(10.0, 60.0))
    beta_static_deg: float = _field(
        25.7, "degree", "static angle of repose",
        "static angle of repose; the friction coefficient is mu = tan(beta_static) (Eq. 8) "
        "[deg]. 10-60 deg covers dry granular materials.", valid_range=(10.0, 60.0))
    c_bagnold: float = _field(
        57.0, "1", "composite Bagnold coefficient",
        "composite Bagnold coefficient c lambda^2 rho_p / rho of Eq. 20; 1 to 1000 brackets the "
        "calibrated 57 by more than a decade either way (the layer thickness goes as its fifth "
        "root).", valid_range=(1.0, 1000.0))
    delta_m: float = _field(
        0.01, "1", "mixed-zone thickness in units of R",
        "thickness of the mixed zone at the bed-layer interface (Eq. 25), in units of R; up to "
        "0.5 R, beyond any layer thickness (a zone thicker than the layer deposits the layer "
        "mean).", valid_range=(0.0, 0.5))
    g: float = _field(9.81, "m s-2", "gravitational acceleration",
                      "gravitational acceleration [m/s^2]; 0.1 to 1000 covers low-gravity and "
                      "centrifuge experiments (omega_rpm's Froude limits use it).",
                      valid_range=(0.1, 1000.0))
    model: str = _field("static", "1", "interface model",
                        "interface model: \"static\" (Section 2.1) or \"moving\" (Section 2.2).",
                        choices=MODELS)
    omega_i_ratio: float = _field(
        0.3, "1", "interface turning rate omega_i/omega",
        "interface turning rate omega_i / omega (moving model); at most 1, the rate at which the "
        "drum turns the bed the interface lies in.", valid_range=(0.0, 1.0))
    x_c: float = _field(
        0.05, "1", "half-length of the fixed central surface segment in units of R",
        "half-length of the fixed central surface segment (moving model), in units of R; at "
        "most 0.5, inside the free surface's half-length (at least 0.73 R at the allowed "
        "fills).", valid_range=(0.0, 0.5))
    f_c: float | tuple[float, ...] | str = _field(
        "track", "1", "critical small-bead fraction",
        "critical small-bead fraction (moving model): a number in [0, 1], a list with one "
        "value per half revolution (the last value holds after; the paper's Fig. 13 used "
        "0.37, 0.32, 0.26, 0.23), or \"track\" (default): the running mean of the upper "
        "segment's own small-bead fraction plus f_c_offset (see docs/model.md).",
        valid_range=(0.0, 1.0))
    f_c_offset: float = _field(
        0.005, "1", "offset of the tracked critical small-bead fraction",
        "added to the tracked value when f_c=\"track\"; within 0.5 either way of a fraction "
        "that lies in [0, 1].", valid_range=(-0.5, 0.5))
    f_c_tau_rev: float = _field(
        0.5, "1", "time constant of the tracked running mean in revolutions",
        "time constant of the tracked running mean, in revolutions; from 0.02 (about one bed "
        "update at the coarsest n_theta: a running mean needs several) to 100.",
        valid_range=(0.02, 100.0))
    interface_rule: str = _field(
        "switch", "1", "rule from a segment's fraction to its equilibrium angle",
        "how a segment's small-bead fraction f sets its equilibrium angle (moving model): "
        "\"switch\" (Eq. 26: beta_A if f > f_c, else beta_B), \"smooth\" (from beta_B at "
        "f_c - f_c_width to beta_A at f_c + f_c_width along a cubic smooth step) or "
        "\"hysteresis\" (towards beta_A once f > f_c + f_c_width, towards beta_B once "
        "f < f_c - f_c_width, unchanged between) or \"proportional\" (towards the "
        "switch's angles at omega_i min(1, |f - f_c| / f_c_width); docs/model.md).",
        choices=INTERFACE_RULES)
    f_c_width: float = _field(
        0.02, "1", "half-width of the band around f_c",
        "half-width of the band of small-bead fraction around f_c in which the \"smooth\" "
        "rule ramps the equilibrium angle, the \"hysteresis\" rule keeps it and the "
        "\"proportional\" rule's turning rate grows from 0 to omega_i; unused by \"switch\". "
        "From 1e-4 (far below the grid's error in a segment's fraction, a few thousandths) to "
        "0.5; the smooth rule's runs converge under refinement from the sweep grid on at 0.02 "
        "(docs/model.md).", valid_range=(1e-4, 0.5))
    bed_boundary: str = _field(
        "cells", "1", "bed boundary under a moving segment",
        "where a moving surface segment crosses a bed ring (moving model): \"cells\" (rounded "
        "to whole bed cells: the paper's bookkeeping, whose exchange with the layer jumps by a "
        "cell at a time) or \"exact\" (the ring's end cell is partly filled and follows the "
        "exact crossing, so the exchange rate is Eq. 27's at every bed update).",
        choices=BED_BOUNDARIES)
    n_x: int = _field(
        200, "1", "layer cells along the free surface",
        "layer cells along the free surface (even); 16 resolve the layer coarsely; memory and run "
        "time, estimated before a run starts, bound fine grids.",
        valid_range=(16, 1_000_000), multiple_of=2)
    n_r: int | None = _field(
        None, "1", "bed rings",
        "bed rings between the innermost ring that reaches the surface and the wall; none "
        "means n_x // 2. The bed holds about n_r x n_theta cells: memory, estimated before a "
        "run starts, bounds it.", valid_range=(4, 1_000_000))
    n_theta: int = _field(
        800, "1", "angular bed cells",
        "angular bed cells (a multiple of 4); one bed update turns the drum by 2 pi / n_theta "
        "(800 gives the paper's pi/400).", valid_range=(64, 1_000_000), multiple_of=4)
    dt_policy: str = _field(
        "cfl", "1", "time-step policy",
        "time-step policy: \"cfl\" (the largest step allowed by cfl, chosen once per bed "
        "update) or \"fixed\" (dt_fixed / omega, the paper's 1e-4 / omega).",
        choices=DT_POLICIES)
    cfl: float | None = _field(
        None, "1", "target Courant number",
        "target Courant number for dt_policy=\"cfl\"; none: the scheme's default (0.9 for "
        "\"upwind\", whose limit is 1; the limit for the MUSCL schemes: 0.5 for \"muscl\", "
        "0.95 for \"muscl3\", 1.35 for \"muscl4\"). Below 0.01 the steps multiply without "
        "gaining accuracy.", valid_range=(0.01, max(CFL_MAX)))
    dt_fixed: float = _field(
        1e-4, "1", "fixed time step in units of 1/omega",
        "fixed step for dt_policy=\"fixed\", in units of 1/omega; at most one bed update, "
        "2 pi / n_theta, and at least 1e-6, a hundredth of the paper's 1e-4.",
        valid_range=(1e-6, 0.1))
    scheme: str = _field(
        "upwind", "1", "layer discretisation",
        "layer discretisation: \"upwind\" is the paper's FTBS scheme; \"muscl\", \"muscl3\" "
        "and \"muscl4\" the second-order MUSCL (minmod) scheme of drumsweep.kernels.muscl "
        "with 2, 3 or 4 SSP Runge-Kutta stages, which needs a Courant number of at most 0.5, "
        "0.95 or 1.35 (cfl and dt_fixed).", choices=SCHEMES)
    layer_model: str = _field(
        "paper", "1", "layer equations",
        "layer equations: \"paper\" (Eqs. 28-30: the free surface held flat, no pressure) or "
        "\"hydrostatic\" (adds the hydrostatic pressure of the layer's deviation from its "
        "running-mean thickness, which vanishes in steady states and damps roll waves; "
        "docs/model.md).", choices=LAYER_MODELS)
    pressure_tau_rev: float = _field(
        0.5, "1", "time constant of the reference thickness in revolutions",
        "time constant of the running mean of delta that the hydrostatic layer's pressure "
        "acts on deviations from, in revolutions (layer_model=\"hydrostatic\"); from 0.02 "
        "(about one bed update at the coarsest n_theta) to 100. Below about 0.5 the reference "
        "follows slow humps of the layer and the pressure holds them (docs/model.md).",
        valid_range=(0.02, 100.0))
    pressure_split: str = _field(
        "stage", "1", "when a multi-stage scheme takes the pressure step",
        "when a MUSCL scheme applies the hydrostatic layer's implicit pressure step: after "
        "every Runge-Kutta stage (\"stage\") or once after the whole step (\"step\": a "
        "quarter of the pressure solves of \"muscl4\", the pressure then entering at first "
        "order in time; docs/model.md). Unused by \"upwind\" and the paper's layer.",
        choices=PRESSURE_SPLITS)
    _validated: bool = field(default=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        # Normalise types first so that error messages and equality are stable.
        for f in fields(self):
            if f.name.startswith("_"):
                continue
            v = getattr(self, f.name)
            number = isinstance(v, (int, float)) and not isinstance(v, bool)
            if f.type in ("float", "float | None") and number:
                set_(f.name, float(v))
        if isinstance(self.f_c, (list, tuple)):
            try:
                set_("f_c", tuple(float(v) for v in self.f_c))
            except (TypeError, ValueError):
                _fail("f_c", self.f_c, "a number in [0, 1], a non-empty list of them, or 'track'")
        elif isinstance(self.f_c, (int, float)) and not isinstance(self.f_c, bool):
            set_("f_c", float(self.f_c))
        for f in fields(self):
            if not f.name.startswith("_"):
                self._check_field(f)
        if self.size_ratio is None:
            set_("size_ratio", self.d_small / self.d_large)
            lo, hi = self.field_meta("size_ratio")["valid_range"]
            if not lo <= self.size_ratio <= hi:
                _fail("d_small", self.d_small,
                      f"{lo:g} * d_large <= d_small <= d_large = {self.d_large:g} [m] (the size "
                      f"ratio d_small / d_large = {self.size_ratio:.4g} must lie in [{lo:g}, {hi:g}])")
        else:
            set_("d_small", self.size_ratio * self.d_large)
            lo, hi = self.field_meta("d_small")["valid_range"]
            if not lo <= self.d_small <= hi:
                _fail("size_ratio", self.size_ratio,
                      f"a ratio that makes d_small = size_ratio * d_large = {self.d_small:.4g} m "
                      f"lie in [{lo:g}, {hi:g}] m (d_large = {self.d_large:g} m)")
        if self.n_r is None:
            set_("n_r", self.n_x // 2)  # within n_r's range for every allowed n_x
        if self.cfl is None:
            set_("cfl", 0.9 if self.scheme == "upwind" else self.cfl_limit())
        self._check_combinations()
        set_("_validated", True)

    # ------------------------------------------------------------------ checks
    def _check_field(self, f: dataclasses.Field) -> None:
        """Type and range of one field alone, from its metadata (:meth:`allowed`)."""
        v, meta = getattr(self, f.name), f.metadata
        bad = False
        if "choices" in meta:
            bad = not isinstance(v, str) or v not in meta["choices"]
        elif f.name == "f_c":
            lo, hi = meta["valid_range"]
            vals = v if isinstance(v, tuple) else (v,)
            bad = v != "track" and (
                not vals or not all(isinstance(x, float) and lo <= x <= hi for x in vals))
        elif v is None:
            bad = "None" not in f.type
        else:
            kind = int if f.type.startswith("int") else float
            lo, hi = meta.get("valid_range", (-math.inf, math.inf))
            bad = (isinstance(v, bool) or not isinstance(v, kind) or not math.isfinite(v)
                   or not lo <= v <= hi or (kind is int and v % meta.get("multiple_of", 1)))
        if bad:
            _fail(f.name, v, self.allowed(f.name))

    def _check_combinations(self) -> None:
        """Conditions that tie fields together (each field alone is valid)."""
        if self.R < 10.0 * self.d_large:
            _fail("R", self.R, f"R >= 10 d_large = {10.0 * self.d_large:g} [m]: a continuum "
                               "layer needs many beads across the drum")
        froude = self.omega**2 * self.R / self.g
        if not FROUDE_RANGE[0] <= froude <= FROUDE_RANGE[1]:
            lo, hi = (math.sqrt(fr * self.g / self.R) * 30.0 / math.pi for fr in FROUDE_RANGE)
            _fail("omega_rpm", self.omega_rpm,
                  f"{lo:.3g} <= omega_rpm <= {hi:.3g} at R = {self.R:g} m and g = {self.g:g} "
                  f"m/s^2: the Froude number omega^2 R / g = {froude:.3g} must lie in "
                  f"[{FROUDE_RANGE[0]:g}, {FROUDE_RANGE[1]:g}] for a rolling layer")
        for name in ("beta_small_deg", "beta_large_deg"):
            b = getattr(self, name)
            if not b > self.beta_static_deg:
                _fail(name, b, f"{name} > beta_static_deg = {self.beta_static_deg:g}: at or "
                               "below the static angle nothing flows")
        if self.dt_policy == "cfl" and self.cfl > self.cfl_limit():
            lo = self.field_meta("cfl")["valid_range"][0]
            _fail("cfl", self.cfl, f"{lo:g} <= cfl <= {self.cfl_limit():.4g} with "
                                   f"scheme={self.scheme!r}")
        bed_update = 2 * math.pi / self.n_theta
        if self.dt_policy == "fixed" and self.dt_fixed > bed_update:
            _fail("dt_fixed", self.dt_fixed,
                  f"at most one bed update, 2*pi/n_theta = {bed_update:.4g} (units of 1/omega)")

    @classmethod
    def allowed(cls, name: str) -> str:
        """What the public field ``name`` may be, as error messages and ``--help`` say it.

        Conditions between fields (bead sizes, Froude number, angles, steps) are
        checked too and described in each field's ``help``.
        """
        meta = cls.field_meta(name)
        if "choices" in meta:
            return " or ".join(repr(c) for c in meta["choices"])
        if name == "f_c":
            return "a number in [0, 1], a non-empty list of them, or 'track'"
        hint = next(f.type for f in fields(cls) if f.name == name)
        lo, hi = meta["valid_range"]
        text = f"{lo:g} <= {name} <= {hi:g}"
        if hint.startswith("int"):
            step = meta.get("multiple_of", 1)
            kind = {1: "an integer", 2: "an even integer"}.get(step, f"a multiple of {step}")
            text = f"{kind} with {lo} <= {name} <= {hi}"
        elif meta["units"] not in ("1", ""):
            text += f" [{meta['units']}]"
        return text + (", or none" if "None" in hint else "")

    # --------------------------------------------------------------- derived
    @property
    def omega(self) -> float:
        """Rotation rate [rad/s]."""
        return self.omega_rpm * 2.0 * math.pi / 60.0

    @property
    def mu(self) -> float:
        """Coulomb friction coefficient tan(beta_static) (Eq. 8)."""
        return math.tan(math.radians(self.beta_static_deg))

    @property
    def period(self) -> float:
        """Duration of one revolution [s]."""
        return 2.0 * math.pi / self.omega

    @property
    def f_c_mode(self) -> str:
        """How the moving interface chooses f_c: "track", "constant" or "schedule"."""
        if isinstance(self.f_c, str):
            return "track"
        return "schedule" if isinstance(self.f_c, tuple) and len(self.f_c) > 1 else "constant"

    @property
    def f_c_values(self) -> tuple[float, ...]:
        """f_c per half revolution (the last one holds after); empty for "track"."""
        if isinstance(self.f_c, str):
            return ()
        return self.f_c if isinstance(self.f_c, tuple) else (self.f_c,)

    def f_c_initial(self, f_upper: float) -> float:
        """f_c in force at t = 0, when the upper segment's fraction is ``f_upper``."""
        return f_upper + self.f_c_offset if self.f_c_mode == "track" else self.f_c_values[0]

    def bed_updates(self, rev: float, name: str, allow_zero: bool = False) -> int:
        """``rev`` revolutions as a whole number of bed updates (1/n_theta rev each).

        Raises ValueError naming ``name`` unless ``rev`` is such a multiple (> 0, or
        >= 0 with ``allow_zero``); the message gives the nearest allowed values.
        """
        n = rev * self.n_theta
        k = round(n) if math.isfinite(n) else -1
        if not math.isfinite(n) or abs(n - k) > 1e-6 * max(1.0, abs(n)) or k < (0 if allow_zero else 1):
            near = ""
            if math.isfinite(n) and n > 0:
                lo = max(math.floor(n), 0 if allow_zero else 1)
                near = f" (nearest: {lo / self.n_theta:.10g} or {(lo + 1) / self.n_theta:.10g})"
            raise ValueError(f"{name}={rev!r} is invalid: allowed a positive multiple of "
                             f"1/n_theta = {1 / self.n_theta:.6g} rev{near}")
        return k

    def replace(self, **changes: Any) -> "Params":
        """A copy with some fields changed (validated again).

        Changing ``d_small`` or ``d_large`` without ``size_ratio`` recomputes the ratio.
        """
        if ("d_small" in changes or "d_large" in changes) and "size_ratio" not in changes:
            changes["size_ratio"] = None
            if "d_small" not in changes:
                changes["d_small"] = self.d_small
        if "n_x" in changes and "n_r" not in changes:
            changes["n_r"] = None
        if "scheme" in changes and "cfl" not in changes:
            changes["cfl"] = None
        return dataclasses.replace(self, **changes)

    def cfl_limit(self) -> float:
        """The largest Courant number ``scheme`` allows (``drumsweep.kernels.schemes.CFL_MAX``)."""
        return CFL_MAX[SCHEME_IDS[self.scheme]]

    def to_dict(self) -> dict[str, Any]:
        """Plain dict of every public field (tuples kept)."""
        return {f.name: getattr(self, f.name) for f in fields(self) if not f.name.startswith("_")}

    @classmethod
    def field_names(cls) -> list[str]:
        """Names of the public fields, in declaration order."""
        return [f.name for f in fields(cls) if not f.name.startswith("_")]

    @classmethod
    def field_meta(cls, name: str) -> dict[str, str]:
        """Units and meaning of the public field ``name``.

        Returns
        -------
        dict with the keys ``units`` (a UDUNITS string; ``"1"`` for numbers without
        a unit, for quantities in units of the drum radius R, of 1/omega or of
        revolutions, and for words), ``long_name`` (a short description, as in a
        netCDF variable), ``help`` (one or two sentences, with the unit in
        brackets and why the range is what it is), and either ``valid_range``
        (``(low, high)``, closed, in the field's units; with ``multiple_of`` for
        integers that must be even or multiples of 4) or ``choices`` (the words a
        string field may be).

        Raises
        ------
        KeyError
            If ``name`` is not a public field.
        """
        for f in fields(cls):
            if f.name == name and not name.startswith("_"):
                return dict(f.metadata)
        raise KeyError(f"{name!r} is not a field of drumsweep.Params")
