"""Scenes: one class per initial state, each owning how a run starts.

A scene says which parts of the engine run (``species``: the small-bead
equation; ``has_bed``: the polar bed and its exchange with the layer), gives
the initial small-bead fraction of the bed (``bed_fraction``) and brings a
freshly built :class:`drumsweep.state.State` to its state at t = 0
(``initialize``): the layer relaxed to the steady state of the initial bed,
the core resized for the layer's own load, or a layer at rest.

- ``pure`` (:class:`PureScene`): one component, no species, no bed.
- ``core`` (:class:`CoreScene`): a radially segregated core of small beads that
  holds half of all material, bed plus layer.
- ``core_streak`` (:class:`CoreStreakScene`): that core plus one radial streak
  of small beads reaching the wall (Fig. 9).
- ``mixed`` (:class:`MixedScene`): a uniform mixture.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from .geometry import Geometry

SCENE_NAMES = ("pure", "core", "core_streak", "mixed")


@dataclass(frozen=True)
class Scene:
    """An initial state and the parts of the model it needs (base class).

    options : the scene's settings (see :func:`make_scene`).
    """

    options: dict[str, Any] = field(default_factory=dict)

    name: ClassVar[str] = ""
    species: ClassVar[bool] = True
    has_bed: ClassVar[bool] = True
    #: allowed options: a tuple of strings, or (low, high, closed) for a number
    allowed: ClassVar[dict[str, tuple]] = {}

    @property
    def f_pure(self) -> float:
        """Composition of a one-component layer (1 small, 0 large)."""
        return 1.0

    def _inside(self, geom: Geometry) -> np.ndarray:
        """Mask (n_rings, n_theta) of the travel positions inside the bed."""
        return np.arange(geom.n_theta)[None, :] < geom.m_cells[:, None]

    def _uniform(self, geom: Geometry, fraction: float) -> np.ndarray:
        out = np.full((geom.n_rings, geom.n_theta), np.nan)
        out[self._inside(geom)] = fraction
        return out

    def bed_fraction(self, geom: Geometry) -> np.ndarray:
        """Small-bead fraction per ring and travel position, shape (n_rings, n_theta).

        Index ``[j, t]`` is ring j, t cells clockwise from its deposit point;
        positions t >= m_j are outside the bed (NaN).
        """
        raise NotImplementedError

    def initialize(self, st: Any) -> dict[str, float]:  # st: a drumsweep.state.State
        """Bring ``st`` (bed filled, layer guessed) to t = 0; returns facts about the start.

        The default relaxes the layer to the steady state of the initial bed.
        """
        return st.relax()


@dataclass(frozen=True)
class PureScene(Scene):
    """One component flowing over a bed whose composition never matters.

    ``component``: "small" (default) or "large"; ``start``: "steady" (the full
    steady state, default) or "rest" (steady thickness, q = 0: Fig. 8).
    """

    name: ClassVar[str] = "pure"
    species: ClassVar[bool] = False
    has_bed: ClassVar[bool] = False
    allowed: ClassVar[dict[str, tuple]] = {"component": ("small", "large"),
                                           "start": ("steady", "rest")}

    @property
    def f_pure(self) -> float:
        return 1.0 if self.options.get("component", "small") == "small" else 0.0

    @property
    def start_at_rest(self) -> bool:
        return self.options.get("start", "steady") == "rest"

    def bed_fraction(self, geom: Geometry) -> np.ndarray:
        return self._uniform(geom, self.f_pure)

    def initialize(self, st: Any) -> dict[str, float]:  # st: a drumsweep.state.State
        info = st.relax()
        if self.start_at_rest:
            st.q[:] = 0.0
        return info


@dataclass(frozen=True)
class MixedScene(Scene):
    """A uniform mixture; ``fraction`` of small beads (0.5)."""

    name: ClassVar[str] = "mixed"
    allowed: ClassVar[dict[str, tuple]] = {"fraction": (0.0, 1.0, True)}

    def bed_fraction(self, geom: Geometry) -> np.ndarray:
        return self._uniform(geom, self.options.get("fraction", 0.5))


@dataclass(frozen=True)
class CoreScene(Scene):
    """A radially segregated core of small beads holding half of all material.

    The core is sized so that it holds half of bed plus layer: the layer's own
    load is only known once it is relaxed, so the core is resized and the layer
    relaxed again until the halves balance (a fixed point, 2-4 passes).
    """

    name: ClassVar[str] = "core"
    #: resizing passes at most; the core stops early once the halves balance
    resize_passes: ClassVar[int] = 4
    resize_tol: ClassVar[float] = 1e-6

    def bed_fraction(self, geom: Geometry, small_bed_volume: float | None = None) -> np.ndarray:
        """As :meth:`Scene.bed_fraction`; ``small_bed_volume`` [m^2] sets the core's
        small-bead volume (default: half the bed)."""
        target = 0.5 * geom.bed_area() if small_bed_volume is None else small_bed_volume
        out = np.full((geom.n_rings, geom.n_theta), np.nan)
        inside = self._inside(geom)
        ring_f = core_ring_fractions(geom, target)
        out[inside] = np.broadcast_to(ring_f[:, None], out.shape)[inside]
        return out

    def initialize(self, st: Any) -> dict[str, float]:  # st: a drumsweep.state.State
        info = st.relax()
        geom = st.geom
        core_small = 0.5 * geom.bed_area()
        retried = False
        for _ in range(self.resize_passes):
            core_small = 0.5 * (geom.bed_area() + st.layer_volume()) - st.layer_small()
            st.set_bed(self.bed_fraction(geom, small_bed_volume=core_small))
            info = st.relax(warn=retried)
            if info["relax_residual"] >= st.RELAX_TOL and not retried:
                # small beads left where the resized core now feeds large ones wash out
                # only like 1/t (State.guess_composition; seen at 10 rpm): guess afresh, once
                retried = True
                st.guess_composition()
                info = st.relax()
            total = geom.bed_area() + st.layer_volume()
            if abs(core_small + st.layer_small() - 0.5 * total) < self.resize_tol * total:
                break
        info["core_radius"] = core_radius(geom, core_small) / geom.R
        return info


@dataclass(frozen=True)
class CoreStreakScene(CoreScene):
    """The core plus one radial streak of small beads reaching the wall (Fig. 9).

    ``streak_width`` in units of R (0.1); ``streak_angle`` the lab angle of the
    streak's axis in radians (-pi/2: straight down, a quarter turn before it
    reaches the upper half of the surface). The core is resized once, for the
    layer's load, and the streak is added on top of it.
    """

    name: ClassVar[str] = "core_streak"
    resize_passes: ClassVar[int] = 1
    allowed: ClassVar[dict[str, tuple]] = {"streak_width": (0.0, 1.0, False),
                                           "streak_angle": (-10.0, 10.0, True)}

    def bed_fraction(self, geom: Geometry, small_bed_volume: float | None = None) -> np.ndarray:
        out = super().bed_fraction(geom, small_bed_volume)
        t = np.arange(geom.n_theta)
        phi = (geom.p_dep[:, None] - 1 - t[None, :] + 0.5) * geom.dtheta
        rr = np.broadcast_to(geom.r_mid[:, None], phi.shape)
        width = self.options.get("streak_width", 0.1) * geom.R
        ang = self.options.get("streak_angle", -0.5 * math.pi)
        along = rr * np.cos(phi - ang)
        across = rr * np.sin(phi - ang)
        out[self._inside(geom) & (along > 0.0) & (np.abs(across) < 0.5 * width)] = 1.0
        return out


SCENES: dict[str, type[Scene]] = {
    cls.name: cls for cls in (PureScene, CoreScene, CoreStreakScene, MixedScene)}


def core_ring_fractions(geom: Geometry, small_volume: float) -> np.ndarray:
    """Per-ring small fraction of a radially segregated core of given volume.

    Rings fill from the axis outwards; the ring where the core ends is filled
    fractionally so that the core holds exactly ``small_volume`` [m^2].
    """
    ring_vol = geom.m_cells * geom.cell_area
    total = float(ring_vol.sum())
    if not 0.0 <= small_volume <= total:
        raise ValueError(
            f"core small-bead volume {small_volume!r} is invalid: allowed 0 to the bed area {total!r}"
        )
    cum = np.cumsum(ring_vol)
    f = np.where(cum <= small_volume, 1.0, 0.0)
    k = int(np.searchsorted(cum, small_volume, side="right"))
    if k < len(f):
        before = cum[k - 1] if k > 0 else 0.0
        f[k] = (small_volume - before) / ring_vol[k]
    return f


def core_radius(geom: Geometry, small_volume: float) -> float:
    """Radius [m] of a core of ``small_volume`` built by :func:`core_ring_fractions`."""
    f = core_ring_fractions(geom, small_volume)
    k = int(np.argmin(f >= 1.0)) if np.any(f < 1.0) else len(f) - 1
    return float(np.sqrt(geom.r_lo[k] ** 2 + f[k] * (geom.r_hi[k] ** 2 - geom.r_lo[k] ** 2)))


def _check_option(key: str, value: Any, spec: tuple) -> None:
    if isinstance(spec[0], str):
        if value not in spec:
            raise ValueError(f"{key}={value!r} is invalid: allowed {' or '.join(spec)}")
        return
    lo, hi, closed = spec
    number = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    ok = number and (lo <= value <= hi if closed else lo < value < hi)
    if not ok:
        op = "<=" if closed else "<"
        raise ValueError(f"{key}={value!r} is invalid: allowed {lo} {op} {key} {op} {hi}")


def make_scene(name: str | Scene, **options: Any) -> Scene:
    """Build and check a scene by name ("pure", "core", "core_streak", "mixed").

    The options of each scene are listed in its class's docstring
    (:class:`PureScene`, :class:`CoreScene`, :class:`CoreStreakScene`,
    :class:`MixedScene`). A ``Scene`` object is returned as it is.
    """
    if isinstance(name, Scene):
        if options:
            raise ValueError("scene options cannot be given with a Scene object")
        return name
    if name not in SCENES:
        raise ValueError(f"scene={name!r} is invalid: allowed {', '.join(SCENE_NAMES)}")
    cls = SCENES[name]
    for key, value in options.items():
        if key not in cls.allowed:
            ok = ", ".join(cls.allowed) if cls.allowed else "no options"
            raise ValueError(f"scene option {key}={value!r} is invalid for scene {name!r}: allowed {ok}")
        _check_option(key, value, cls.allowed[key])
    return cls(dict(options))
