"""How a sweep's runs are cut into dask tasks: guided self-scheduling (no dask here).

A task runs a batch of consecutive runs. Batches start at about
:data:`BATCH_SECONDS` of work by the run time measured so far, hold at most
1/(:data:`GUIDED_SHARE` x worker threads) of the runs left, and shrink at the
end of the sweep to :func:`choose_batch_size`'s size, so that a sweep of short
runs costs few tasks and its workers still finish together.
"""

from __future__ import annotations

import collections

#: the wall time a batch task aims at [s]: long beside dask's per-task cost (a few ms of
#: CPU over scheduler, worker and parent), short enough that a lost worker loses little
BATCH_SECONDS = 5.0
#: tasks per worker thread at least, counted at the size of the last batches: a worker
#: idles for about half a batch at the end of a sweep, so this many keep that tail short
BATCHES_PER_THREAD = 20
#: a batch holds at most 1/(this x worker threads) of the runs left
GUIDED_SHARE = 2
#: runs in one batch at most
MAX_BATCH = 256


def choose_batch_size(seconds_per_run: float, n_todo: int, threads: int) -> int:
    """Runs per task at the end of a sweep: about :data:`BATCH_SECONDS` of work, but at
    least :data:`BATCHES_PER_THREAD` tasks of this size per worker thread."""
    by_time = max(1, round(BATCH_SECONDS / max(seconds_per_run, 1e-4)))
    by_balance = max(1, n_todo // (BATCHES_PER_THREAD * max(1, threads)))
    return int(max(1, min(by_time, by_balance, MAX_BATCH)))


class Batches:
    """The runs to do (``todo``, in order), handed out in batches by :meth:`next`: of
    ``batch_size`` runs, or sized by the run time measured so far (:meth:`observe`;
    ``seconds_per_run``, the estimate, until a batch reports)."""

    def __init__(self, todo: list[int], threads: int = 1, seconds_per_run: float = 1.0,
                 batch_size: int | None = None) -> None:
        self.threads = max(1, int(threads))
        self.fixed = batch_size
        self.smallest = batch_size or choose_batch_size(seconds_per_run, len(todo),
                                                        self.threads)
        self.seconds_per_run = seconds_per_run
        self._measured = [0.0, 0]  # seconds and runs of the batches that reported
        self._left = collections.deque(todo)
        self.largest = 0
        self.count = 0

    @property
    def left(self) -> int:
        return len(self._left)

    def observe(self, runs: int, seconds: float) -> None:
        """A batch of ``runs`` runs took ``seconds`` on its worker."""
        if runs > 0 and seconds > 0:
            self._measured[0] += seconds
            self._measured[1] += runs
            self.seconds_per_run = self._measured[0] / self._measured[1]

    @property
    def measured(self) -> float:
        """Seconds per run measured on the workers so far (0 until a batch reported)."""
        return self._measured[0] / self._measured[1] if self._measured[1] else 0.0

    def size(self) -> int:
        if self.fixed:
            return self.fixed
        by_time = round(BATCH_SECONDS / max(self.seconds_per_run, 1e-4))
        share = -(-self.left // (GUIDED_SHARE * self.threads))
        return max(self.smallest, min(by_time, share, MAX_BATCH))

    def next(self) -> list[int] | None:
        """The next batch, or None when every run is handed out."""
        if not self._left:
            return None
        size = self.size()
        batch = [self._left.popleft() for _ in range(min(size, self.left))]
        self.largest = max(self.largest, len(batch))
        self.count += 1
        return batch
