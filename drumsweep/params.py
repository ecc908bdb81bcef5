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

from .kernels.muscl import CFL_MAX as MUSCL_CFL_MAX

MODELS = ("static", "moving")  # Section 2.1 / Section 2.2
SCHEMES = ("upwind", "muscl")  # ids: drumsweep.kernels.layout.SCHEME_IDS
LAYER_MODELS = ("paper", "hydrostatic")
DT_POLICIES = ("cfl", "fixed")


def _fail(name: str, value: Any, allowed: str) -> None:
    raise ValueError(f"{name}={value!r} is invalid: allowed {allowed}")


def _field(default: Any, units: str, long_name: str, help: str) -> Any:
    """A Params field with its default and its metadata (see :meth:`Params.field_meta`)."""
    return field(default=default,
                 metadata={"units": units, "long_name": long_name, "help": help})


@dataclass(frozen=True)
class Params:
    """All parameters of one run (frozen; use :meth:`replace` to vary one).

    Each field carries its units, a long name and a help text as
    ``dataclasses.field`` metadata (:meth:`field_meta`); the command-line flags
    and the netCDF attributes of run and sweep files are made from it.

    Physical
    --------
    R : drum radius [m].
    fill : fraction of the drum's cross-section occupied by beads, in (0, 1).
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
        default (0.9 for "upwind", 0.5 for "muscl", whose limit is 1/2).
    dt_fixed : fixed step in units of 1/omega for ``dt_policy="fixed"``.
    scheme : layer discretisation; "upwind" is the paper's FTBS scheme, "muscl" the
        second-order MUSCL (minmod) / SSP-RK2 scheme of ``drumsweep.kernels.muscl``,
        which needs a Courant number of at most 1/2 (``cfl`` and ``dt_fixed``).
    """

    R: float = _field(0.16, "m", "drum radius", "drum radius [m].")
    fill: float = _field(0.5, "1", "fill fraction",
                         "fraction of the drum's cross-section occupied by beads, in (0, 1).")
    omega_rpm: float = _field(0.75, "1/min", "drum rotation rate",
                              "drum rotation rate [rev/min].")
    d_small: float = _field(1e-3, "m", "small-bead diameter", "small-bead diameter [m].")
    d_large: float = _field(3e-3, "m", "large-bead diameter", "large-bead diameter [m].")
    size_ratio: float | None = _field(
        None, "1", "size ratio d_small/d_large",
        "d_small / d_large; passing it sets d_small = size_ratio * d_large.")
    beta_small_deg: float = _field(
        29.2, "degree", "dynamic angle of repose of the small beads",
        "dynamic angle of repose of the small beads (Table 1) [deg]; the static interface "
        "model uses it everywhere (Section 2.1).")
    beta_large_deg: float = _field(
        33.5, "degree", "dynamic angle of repose of the large beads",
        "dynamic angle of repose of the large beads (Table 1) [deg].")
    beta_static_deg: float = _field(
        25.7, "degree", "static angle of repose",
        "static angle of repose; the friction coefficient is mu = tan(beta_static) (Eq. 8) "
        "[deg].")
    c_bagnold: float = _field(57.0, "1", "composite Bagnold coefficient",
                              "composite Bagnold coefficient c lambda^2 rho_p / rho of Eq. 20.")
    delta_m: float = _field(
        0.01, "1", "mixed-zone thickness in units of R",
        "thickness of the mixed zone at the bed-layer interface (Eq. 25), in units of R.")
    g: float = _field(9.81, "m s-2", "gravitational acceleration",
                      "gravitational acceleration [m/s^2].")
    model: str = _field("static", "1", "interface model",
                        "interface model: \"static\" (Section 2.1) or \"moving\" (Section 2.2).")
    omega_i_ratio: float = _field(0.3, "1", "interface turning rate omega_i/omega",
                                  "interface turning rate omega_i / omega (moving model).")
    x_c: float = _field(
        0.05, "1", "half-length of the fixed central surface segment in units of R",
        "half-length of the fixed central surface segment (moving model), in units of R.")
    f_c: float | tuple[float, ...] | str = _field(
        "track", "1", "critical small-bead fraction",
        "critical small-bead fraction (moving model): a number in [0, 1], a list with one "
        "value per half revolution (the last value holds after; the paper's Fig. 13 used "
        "0.37, 0.32, 0.26, 0.23), or \"track\" (default): the running mean of the upper "
        "segment's own small-bead fraction plus f_c_offset (see docs/model.md).")
    f_c_offset: float = _field(0.005, "1", "offset of the tracked critical small-bead fraction",
                               "added to the tracked value when f_c=\"track\".")
    f_c_tau_rev: float = _field(
        0.5, "1", "time constant of the tracked running mean in revolutions",
        "time constant of the tracked running mean, in revolutions.")
    n_x: int = _field(200, "1", "layer cells along the free surface",
                      "layer cells along the free surface (even).")
    n_r: int | None = _field(
        None, "1", "bed rings",
        "bed rings between the innermost ring that reaches the surface and the wall; none "
        "means n_x // 2.")
    n_theta: int = _field(
        800, "1", "angular bed cells",
        "angular bed cells; one bed update turns the drum by 2 pi / n_theta (800 gives the "
        "paper's pi/400).")
    dt_policy: str = _field(
        "cfl", "1", "time-step policy",
        "time-step policy: \"cfl\" (the largest step allowed by cfl, chosen once per bed "
        "update) or \"fixed\" (dt_fixed / omega, the paper's 1e-4 / omega).")
    cfl: float | None = _field(
        None, "1", "target Courant number",
        "target Courant number for dt_policy=\"cfl\"; none: the scheme's default (0.9 for "
        "\"upwind\", 0.5 for \"muscl\", whose limit is 1/2).")
    dt_fixed: float = _field(1e-4, "1", "fixed time step in units of 1/omega",
                             "fixed step for dt_policy=\"fixed\", in units of 1/omega.")
    scheme: str = _field(
        "upwind", "1", "layer discretisation",
        "layer discretisation: \"upwind\" is the paper's FTBS scheme, \"muscl\" the "
        "second-order MUSCL (minmod) / SSP-RK2 scheme of drumsweep.kernels.muscl, which needs "
        "a Courant number of at most 1/2 (cfl and dt_fixed).")
    layer_model: str = _field(
        "paper", "1", "layer equations",
        "layer equations: \"paper\" (Eqs. 28-30: the free surface held flat, no pressure) or "
        "\"hydrostatic\" (adds the hydrostatic pressure of the layer's deviation from its "
        "running-mean thickness, which vanishes in steady states and damps roll waves; "
        "docs/model.md).")
    pressure_tau_rev: float = _field(
        0.05, "1", "time constant of the reference thickness in revolutions",
        "time constant of the running mean of delta that the hydrostatic layer's pressure "
        "acts on deviations from, in revolutions (layer_model=\"hydrostatic\").")
    _validated: bool = field(default=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        # Normalise types first so that error messages and equality are stable.
        for f in fields(self):
            if f.name.startswith("_"):
                continue
            v = getattr(self, f.name)
            if f.type in ("float", float) and isinstance(v, (int, float)) and not isinstance(v, bool):
                set_(f.name, float(v))
        if isinstance(self.size_ratio, int) and not isinstance(self.size_ratio, bool):
            set_("size_ratio", float(self.size_ratio))
        if isinstance(self.f_c, (list, tuple)):
            try:
                set_("f_c", tuple(float(v) for v in self.f_c))
            except (TypeError, ValueError):
                _fail("f_c", self.f_c, "a number in [0, 1], a non-empty list of them, or 'track'")
        elif isinstance(self.f_c, (int, float)) and not isinstance(self.f_c, bool):
            set_("f_c", float(self.f_c))
        self._check_numbers()
        if self.size_ratio is None:
            set_("size_ratio", self.d_small / self.d_large)
        else:
            if not 0.0 < self.size_ratio <= 1.0:
                _fail("size_ratio", self.size_ratio, "0 < size_ratio <= 1")
            set_("d_small", self.size_ratio * self.d_large)
        if self.d_small > self.d_large:
            _fail("d_small", self.d_small, f"d_small <= d_large (= {self.d_large})")
        if self.n_r is None:
            set_("n_r", self.n_x // 2)
        if self.cfl is None:
            set_("cfl", MUSCL_CFL_MAX if self.scheme == "muscl" else 0.9)
        self._check_ranges()
        set_("_validated", True)

    # ------------------------------------------------------------------ checks
    def _check_numbers(self) -> None:
        for f in fields(self):
            if f.name.startswith("_"):
                continue
            v = getattr(self, f.name)
            if f.name in ("model", "scheme", "dt_policy", "layer_model"):
                if not isinstance(v, str):
                    _fail(f.name, v, "a string")
                continue
            if f.name == "f_c":
                if isinstance(v, str):
                    if v != "track":
                        _fail("f_c", v, "a number in [0, 1], a non-empty list of them, or 'track'")
                    continue
                vals = v if isinstance(v, tuple) else (v,)
                if len(vals) == 0:
                    _fail("f_c", v, "a number in [0, 1], a non-empty list of them, or 'track'")
                for x in vals:
                    if not isinstance(x, float) or not 0.0 <= x <= 1.0:
                        _fail("f_c", v, "a number in [0, 1], a non-empty list of them, or 'track'")
                continue
            if f.name in ("n_x", "n_r", "n_theta"):
                if v is None and f.name == "n_r":
                    continue
                if isinstance(v, bool) or not isinstance(v, int):
                    _fail(f.name, v, "an integer")
                continue
            if v is None and f.name in ("size_ratio", "cfl"):
                continue
            if isinstance(v, bool) or not isinstance(v, float) or not math.isfinite(v):
                _fail(f.name, v, "a finite number")

    def _check_ranges(self) -> None:
        positive = ("R", "omega_rpm", "d_small", "d_large", "c_bagnold", "g", "dt_fixed")
        for name in positive:
            if getattr(self, name) <= 0:
                _fail(name, getattr(self, name), "a value > 0")
        if not 0.0 < self.fill < 1.0:
            _fail("fill", self.fill, "0 < fill < 1")
        if not 0.0 <= self.delta_m < 1.0:
            _fail("delta_m", self.delta_m, "0 <= delta_m < 1 (units of R)")
        if not 0.0 <= self.beta_static_deg < 90.0:
            _fail("beta_static_deg", self.beta_static_deg, "0 <= beta_static_deg < 90")
        for name in ("beta_small_deg", "beta_large_deg"):
            b = getattr(self, name)
            if not self.beta_static_deg < b < 90.0:
                _fail(
                    name, b,
                    f"beta_static_deg ({self.beta_static_deg}) < {name} < 90: "
                    "at or below the static angle nothing flows",
                )
        if self.model not in MODELS:
            _fail("model", self.model, " or ".join(MODELS))
        if not -1.0 < self.f_c_offset < 1.0:
            _fail("f_c_offset", self.f_c_offset, "-1 < f_c_offset < 1")
        if self.f_c_tau_rev <= 0.0:
            _fail("f_c_tau_rev", self.f_c_tau_rev, "a value > 0 (revolutions)")
        if self.layer_model not in LAYER_MODELS:
            _fail("layer_model", self.layer_model, " or ".join(LAYER_MODELS))
        if self.pressure_tau_rev <= 0.0:
            _fail("pressure_tau_rev", self.pressure_tau_rev, "a value > 0 (revolutions)")
        if self.scheme not in SCHEMES:
            _fail("scheme", self.scheme, " or ".join(SCHEMES))
        if self.dt_policy not in DT_POLICIES:
            _fail("dt_policy", self.dt_policy, " or ".join(DT_POLICIES))
        if not 0.0 < self.cfl <= 1.0:
            _fail("cfl", self.cfl, "0 < cfl <= 1")
        if self.scheme == "muscl" and self.dt_policy == "cfl" and self.cfl > MUSCL_CFL_MAX:
            _fail("cfl", self.cfl, f"0 < cfl <= {MUSCL_CFL_MAX:.4g} with scheme='muscl'")
        if self.omega_i_ratio < 0:
            _fail("omega_i_ratio", self.omega_i_ratio, "a value >= 0")
        if not 0.0 <= self.x_c < 1.0:
            _fail("x_c", self.x_c, "0 <= x_c < 1 (units of R)")
        if self.n_x < 16 or self.n_x % 2:
            _fail("n_x", self.n_x, "an even integer >= 16 (coarser grids cannot resolve the layer)")
        if self.n_r < 4:
            _fail("n_r", self.n_r, "an integer >= 4")
        if self.n_theta < 64 or self.n_theta % 4:
            _fail("n_theta", self.n_theta, "a multiple of 4 that is >= 64")
        if self.dt_fixed > 2 * math.pi / self.n_theta:
            _fail(
                "dt_fixed", self.dt_fixed,
                f"at most one bed update, 2*pi/n_theta = {2 * math.pi / self.n_theta:.4g} (units of 1/omega)",
            )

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
        >= 0 with ``allow_zero``).
        """
        n = rev * self.n_theta
        k = int(round(n)) if math.isfinite(n) else -1
        if not math.isfinite(n) or abs(n - k) > 1e-6 * max(1.0, abs(n)) or k < (0 if allow_zero else 1):
            raise ValueError(f"{name}={rev!r} is invalid: allowed a positive multiple of "
                             f"1/n_theta = {1 / self.n_theta:.6g} rev")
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
        netCDF variable) and ``help`` (one or two sentences, with the unit in
        brackets).

        Raises
        ------
        KeyError
            If ``name`` is not a public field.
        """
        for f in fields(cls):
            if f.name == name and not name.startswith("_"):
                return dict(f.metadata)
        raise KeyError(f"{name!r} is not a field of drumsweep.Params")
