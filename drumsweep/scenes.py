"""Scenes: an initial state plus what a run has to compute.

A scene says which parts of the engine run (``species``: the small-bead
equation; ``has_bed``: the polar bed and its exchange with the layer) and
gives the initial small-bead fraction of the bed. ``pure`` carries neither
species nor bed: one component flows over a bed whose composition never
matters. The layer itself is always started from the steady state of the
initial bed (see ``drumsweep.run``), unless ``pure`` is asked to start at rest.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .geometry import Geometry

SCENE_NAMES = ("pure", "core", "core_streak", "mixed")


@dataclass(frozen=True)
class Scene:
    """An initial state and the parts of the model it needs.

    name : one of ``SCENE_NAMES``.
    options : the scene's settings (see :func:`make_scene`).
    """

    name: str
    options: dict[str, Any] = field(default_factory=dict)

    @property
    def species(self) -> bool:
        return self.name != "pure"

    @property
    def has_bed(self) -> bool:
        return self.name != "pure"

    @property
    def f_pure(self) -> float:
        """Composition of a one-component layer (1 small, 0 large)."""
        return 1.0 if self.options.get("component", "small") == "small" else 0.0

    @property
    def start_at_rest(self) -> bool:
        return self.options.get("start", "steady") == "rest"

    def bed_fraction(self, geom: Geometry, small_bed_volume: float | None = None) -> np.ndarray:
        """Small-bead fraction per ring and travel position, shape (n_rings, n_theta).

        Index ``[j, t]`` is ring j, t cells clockwise from its deposit point;
        positions t >= m_j are outside the bed (NaN). ``small_bed_volume`` sets
        the core's small-bead volume for ``core``/``core_streak`` (default: half
        the bed).
        """
        n_theta = geom.n_theta
        t = np.arange(n_theta)
        phi = (geom.p_dep[:, None] - 1 - t[None, :] + 0.5) * geom.dtheta
        rr = np.broadcast_to(geom.r_mid[:, None], phi.shape)
        inside = t[None, :] < geom.m_cells[:, None]
        out = np.full(phi.shape, np.nan)
        if self.name == "pure":
            out[inside] = self.f_pure
            return out
        if self.name == "mixed":
            out[inside] = self.options.get("fraction", 0.5)
            return out
        target = 0.5 * geom.bed_area() if small_bed_volume is None else small_bed_volume
        ring_f = core_ring_fractions(geom, target)
        out[inside] = np.broadcast_to(ring_f[:, None], phi.shape)[inside]
        if self.name == "core_streak":
            width = self.options.get("streak_width", 0.1) * geom.R
            ang = self.options.get("streak_angle", -0.5 * math.pi)
            along = rr * np.cos(phi - ang)
            across = rr * np.sin(phi - ang)
            streak = inside & (along > 0.0) & (np.abs(across) < 0.5 * width)
            out[streak] = 1.0
        return out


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


# allowed options: a tuple of strings, or (low, high, closed) for a number
_OPTIONS: dict[str, dict[str, Any]] = {
    "pure": {"component": ("small", "large"), "start": ("steady", "rest")},
    "core": {},
    "core_streak": {"streak_width": (0.0, 1.0, False), "streak_angle": (-10.0, 10.0, True)},
    "mixed": {"fraction": (0.0, 1.0, True)},
}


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
    """Build and check a scene.

    - ``pure``: ``component`` "small" (default) or "large"; ``start`` "steady"
      (the full steady state, default) or "rest" (steady thickness, q = 0: Fig. 8).
    - ``core``: radially segregated core of small beads holding half the material.
    - ``core_streak``: the core plus one radial streak of small beads reaching the
      wall (Fig. 9); ``streak_width`` in units of R (0.1), ``streak_angle`` the lab
      angle of the streak's axis in radians (-pi/2: straight down, a quarter turn
      before it reaches the upper half of the surface).
    - ``mixed``: uniform mixture; ``fraction`` of small beads (0.5).
    """
    if isinstance(name, Scene):
        if options:
            raise ValueError("scene options cannot be given with a Scene object")
        return name
    if name not in _OPTIONS:
        raise ValueError(f"scene={name!r} is invalid: allowed {', '.join(SCENE_NAMES)}")
    allowed = _OPTIONS[name]
    for key, value in options.items():
        if key not in allowed:
            ok = ", ".join(allowed) if allowed else "no options"
            raise ValueError(f"scene option {key}={value!r} is invalid for scene {name!r}: allowed {ok}")
        _check_option(key, value, allowed[key])
    return Scene(name, dict(options))
