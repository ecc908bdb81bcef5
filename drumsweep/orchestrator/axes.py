"""What every part of a sweep spec knows about its axes: the :class:`Axis` of a swept
coordinate, the error of a specification and the limits of a grid."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from ..inputs import is_number

#: Params fields that set an output dimension; one sweep has one grid.
SHAPE_FIELDS = ("n_x", "n_r", "n_theta")
#: runs of one specification at most, whatever ``max_runs`` a sweep allows: every run is
#: checked when the spec is read (about 0.1 ms each), and one file holds them all (about
#: 57 GB for 10^6 runs at the paper's resolution)
MAX_SPEC_RUNS = 1_000_000
#: the keys of an offset axis' table
OFFSET_KEYS = {"base", "offset"}


class SpecError(ValueError):
    """A sweep specification that cannot run: the message names the file and the key."""


def tidy(v: float) -> float:
    """Round a generated axis value to 12 significant digits (0.30000000000000004 -> 0.3)."""
    return float(f"{v:.12g}")


@dataclass(frozen=True)
class Axis:
    """One swept coordinate.

    name : coordinate name in the output (the field, or ``<field>_offset``).
    field : the ``Params`` field it sets; None for a label axis (strings that
        name the points of a zip group, e.g. the paper's cases).
    values : coordinate values, one per point of the axis.
    base : for an offset axis, the value the offsets are added to (a number or
        a tuple, offset element-wise); None for a plain axis.
    """

    name: str
    field: str | None
    values: tuple
    base: float | tuple[float, ...] | None = None

    def param(self, k: int) -> Any:
        """The ``Params`` value at point ``k`` of the axis."""
        return self.param_of(self.values[k])

    def param_of(self, v: Any) -> Any:
        """The ``Params`` value at the coordinate value ``v``."""
        if self.base is None:
            return v
        if isinstance(self.base, tuple):
            return tuple(tidy(b + v) for b in self.base)
        return tidy(self.base + v)


def offset_base(key: str, b: Any, fail) -> float | tuple[float, ...]:
    """The ``base`` of an offset axis: a finite number or a non-empty list of them."""
    if isinstance(b, list) and b and all(is_number(v) for v in b):
        return tuple(float(v) for v in b)
    if is_number(b):
        return float(b)
    raise fail(f"{key}.base", f"{b!r} is invalid: allowed a number or a non-empty list of numbers")
