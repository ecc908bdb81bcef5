"""What a sweep raises and warns: one class per way it can end or be refused."""

from __future__ import annotations

import numpy as np


class OutputError(ValueError):
    """The output is refused before anything runs (another spec, not a sweep file, locked)."""


class SweepError(RuntimeError):
    """The sweep stopped: the cluster did not start, workers kept dying, nothing ran."""


class OutputChanged(SweepError):
    """Another process replaced, modified or deleted the output while the sweep wrote it."""


class SweepInterrupted(KeyboardInterrupt):
    """Ctrl-C stopped the sweep; what had finished is committed (the message says where)."""


class SweepWarning(UserWarning):
    """Something beside the output was set aside, recovered or restored."""


def one_line(text: str) -> str:
    """``text`` with its line breaks and runs of spaces folded into single spaces."""
    return " ".join(text.split())


def runs_text(indices: list[int], limit: int = 8) -> str:
    """``run 3`` / ``runs 3, 17`` / ``runs 3, 17, ... (+4 more)``."""
    indices = sorted(indices)
    head = ", ".join(map(str, indices[:limit]))
    more = f", ... (+{len(indices) - limit} more)" if len(indices) > limit else ""
    return f"run{'s' if len(indices) > 1 else ''} {head}{more}"


def check_count(name: str, value: object, none_ok: bool = False,
                most: int | None = None) -> int | None:
    """``value`` if it is an integer from 1 (to ``most``), or None with ``none_ok``; else a
    ValueError naming ``name``, the value and what is allowed."""
    if value is None and none_ok:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1 or \
            most is not None and value > most:
        raise ValueError(f"{name}={value!r} is invalid: allowed an integer "
                         + (">= 1" if most is None else f"from 1 to {most}")
                         + (" or None" if none_ok else ""))
    return int(value)
