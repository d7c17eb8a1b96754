"""The progress lines: the time left is estimated from the items after the first."""

from __future__ import annotations

import logging

import pytest

from isfgrasp import _progress


def test_ticker_time_left_ignores_the_first_item(monkeypatch: pytest.MonkeyPatch,
                                                 caplog: pytest.LogCaptureFixture) -> None:
    clock = [0.0]
    monkeypatch.setattr(_progress.time, "perf_counter", lambda: clock[0])
    caplog.set_level(logging.INFO, logger="isfgrasp.progress")
    t = _progress.Ticker("work", 60, every=5.0)
    t.tick(0)
    clock[0] = 100.0  # the first item took 100 s (compiling)
    t.tick(1)
    for k in range(2, 12):  # then 1 s each
        clock[0] += 1.0
        t.tick(k)
    lines = [r.getMessage() for r in caplog.records]
    assert lines[0] == "work 1/60"  # one done: no estimate yet
    # at 6/60, 5 items in 5 s after the first: 54 s left (the mean over all six: 990 s)
    assert "work 6/60, about 54 s left" in lines, lines
