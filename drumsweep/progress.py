"""Progress of long work where the user looks: a bar on a terminal, a notebook bar in
Jupyter, and in a log or a pipe a line at least every 10 % of the work or every 30 s."""

from __future__ import annotations

import sys
import time
from typing import Any, TextIO

#: a log line at least this often [s], and at least every this share of the work
LOG_SECONDS, LOG_SHARE = 30.0, 0.1


def in_notebook() -> bool:
    """True inside a Jupyter kernel (IPython's ZMQ shell)."""
    shell = sys.modules.get("IPython")
    ip = shell.get_ipython() if shell is not None and hasattr(shell, "get_ipython") else None
    return ip is not None and type(ip).__name__ == "ZMQInteractiveShell"


def messages_on(progress: bool | None) -> bool:
    """Whether long work prints its messages: ``progress`` None means on a terminal or in a
    notebook."""
    return (sys.stderr.isatty() or in_notebook()) if progress is None else bool(progress)


def echo(show: bool, text: str) -> None:
    """Print a message line on stderr when ``show``."""
    if show:
        print(text, file=sys.stderr, flush=True)


def _duration(seconds: float) -> str:
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


class LogProgress:
    """A progress line on ``file`` when the work starts, then at least every
    :data:`LOG_SHARE` of ``total`` or :data:`LOG_SECONDS`: ``desc: done/total unit (share),
    rate, time left``."""

    def __init__(self, total: float, desc: str, unit: str, initial: float = 0.0,
                 file: TextIO | None = None, fmt: str = "{:g}") -> None:
        self.total, self.desc, self.unit, self.fmt = total, desc, unit, fmt
        self.n = self.start_n = initial
        self.file = file or sys.stderr
        self.t0 = self.last_t = time.monotonic()
        self.last_n = initial
        self.postfix = ""
        self._line(self.t0)

    def set_postfix(self, refresh: bool = False, **items: Any) -> None:
        self.postfix = ", ".join(f"{k} {v}" for k, v in items.items() if v)

    def update(self, n: float = 1.0) -> None:
        self.n += n
        now = time.monotonic()
        if (self.n - self.last_n >= LOG_SHARE * self.total or now - self.last_t >= LOG_SECONDS
                or self.n >= self.total):
            self._line(now)

    def _line(self, now: float) -> None:
        self.last_t, self.last_n = now, self.n
        done = self.n - self.start_n
        rate = done / max(now - self.t0, 1e-9)
        speed = f", {rate:.3g} {self.unit}/s" if done > 0 else ""
        left = f", about {_duration((self.total - self.n) / rate)} left" \
            if 0 < rate and self.n < self.total else ""
        share = 100.0 * self.n / self.total if self.total else 100.0
        extra = f", {self.postfix}" if self.postfix else ""
        print(f"{self.desc}: {self.fmt.format(self.n)}/{self.fmt.format(self.total)} {self.unit} "
              f"({share:.0f} %){speed}{left}{extra}", file=self.file, flush=True)

    def close(self) -> None:
        pass


def progress_bar(total: float, desc: str, unit: str, enabled: bool | None = None,
                 initial: float = 0.0, fmt: str = "{:g}") -> Any:
    """A progress reporter with ``update(n)``, ``set_postfix(...)`` and ``close()``, or None.

    ``enabled`` None: on a terminal or in a notebook only; True: also in a log or a pipe
    (:class:`LogProgress` lines); False: never.
    """
    if enabled is False:
        return None
    tty = sys.stderr.isatty()
    if in_notebook() or tty:
        from tqdm.auto import tqdm

        return tqdm(total=total, desc=desc, unit=unit, initial=initial, leave=False,
                    file=None if in_notebook() else sys.stderr, dynamic_ncols=True)
    if enabled is None:
        return None
    return LogProgress(total, desc, unit, initial, fmt=fmt)
