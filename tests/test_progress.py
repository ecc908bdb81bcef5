"""Progress where the user looks: lines in a log (a file or a pipe), a bar on a terminal
or in a notebook, nothing when asked for none."""

import re

import pytest

from drumsweep import progress
from drumsweep.progress import LOG_SECONDS, LogProgress, progress_bar

LINE = re.compile(r"^work: (\d+)/1000 runs \((\d+) %\)(, [\d.]+ runs/s)?(, about .* left)?$")


class Clock:
    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


@pytest.fixture
def clock(monkeypatch):
    c = Clock()
    monkeypatch.setattr(progress.time, "monotonic", c)
    return c


def lines(capsys):
    return capsys.readouterr().err.splitlines()


def test_a_log_gets_a_line_at_the_start_and_every_tenth_of_the_work(clock, capsys, monkeypatch):
    monkeypatch.setattr(progress.sys.stderr, "isatty", lambda: False, raising=False)
    bar = progress_bar(1000, "work", "runs", enabled=True)
    assert isinstance(bar, LogProgress)
    for _ in range(1000):
        clock.now += 0.01  # 10 s in all: never 30 s without a line
        bar.update(1)
    out = lines(capsys)
    assert all(LINE.match(s) for s in out), out
    done = [int(LINE.match(s).group(1)) for s in out]
    assert done == list(range(0, 1001, 100))
    assert out[0] == "work: 0/1000 runs (0 %)"  # no rate before anything finished
    assert out[5] == "work: 500/1000 runs (50 %), 100 runs/s, about 5 s left"
    assert out[-1] == "work: 1000/1000 runs (100 %), 100 runs/s"


def test_a_slow_log_gets_a_line_every_30_s(clock, capsys):
    bar = LogProgress(1000, "work", "runs", initial=300)
    clock.now += LOG_SECONDS - 1
    bar.update(1)  # 29 s and 0.1 % later: quiet
    clock.now += 1
    bar.update(1)  # 30 s since the last line
    out = lines(capsys)
    assert out == ["work: 300/1000 runs (30 %)",
                   "work: 302/1000 runs (30 %), 0.0667 runs/s, about 2.9 h left"]


def test_a_bar_only_where_asked_for(monkeypatch):
    monkeypatch.setattr(progress.sys.stderr, "isatty", lambda: False, raising=False)
    assert progress_bar(10, "work", "runs", enabled=None) is None  # a log, not asked
    assert progress_bar(10, "work", "runs", enabled=False) is None
    monkeypatch.setattr(progress, "in_notebook", lambda: True)
    bar = progress_bar(10, "work", "runs", enabled=None)  # a notebook: tqdm's own bar
    try:
        assert type(bar).__module__.startswith("tqdm") and bar.total == 10
    finally:
        bar.close()
