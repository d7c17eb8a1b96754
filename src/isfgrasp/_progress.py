"""Progress lines for long work: the first-run numba compile, long loops, convex
decomposition.

They go to the logger ``isfgrasp.progress`` at INFO; the command line shows them on
stderr (``-q`` hides them), a library user sees them after
``logging.getLogger("isfgrasp.progress").setLevel(logging.INFO)`` with a handler.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

__all__ = ["log", "announce_compile", "Ticker"]

log = logging.getLogger("isfgrasp.progress")
_announced = False


def _uncached() -> bool:
    """Whether ISF's kernel (the largest, compiled by every plan) has no cache on disk."""
    from . import _fitting_kernels

    cache = getattr(_fitting_kernels.isf, "_cache", None)
    index = getattr(getattr(cache, "_cache_file", None), "_index_path", None)
    return index is not None and not Path(index).exists()


def announce_compile() -> None:
    """Say once per process, before the work starts, that numba compiles the kernels
    (a first run on a machine, or after an upgrade: 30-90 s)."""
    global _announced
    if _announced:
        return
    _announced = True
    try:
        missing = _uncached()
    except Exception:  # numba internals moved: say nothing rather than fail  # noqa: BLE001
        return
    if missing:
        log.info("compiling the numba kernels (first run of this isfgrasp on this machine, "
                 "30-90 s; later runs load them from the cache)")


class Ticker:
    """``tick(i)`` logs ``what i/n ...`` at most every ``every`` seconds."""

    def __init__(self, what: str, total: int, every: float = 5.0) -> None:
        self.what, self.total, self.every = what, total, every
        self.start = self.last = time.perf_counter()

    def tick(self, done: int, extra: str = "") -> None:
        now = time.perf_counter()
        if now - self.last >= self.every:
            self.last = now
            rate = done / max(now - self.start, 1e-9)
            left = (self.total - done) / rate if rate > 0 else float("nan")
            log.info("%s %d/%d%s, about %.0f s left", self.what, done, self.total,
                     f" ({extra})" if extra else "", left)
