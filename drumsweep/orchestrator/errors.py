"""What a sweep raises and warns: one class per way it can end or be refused."""

from __future__ import annotations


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
