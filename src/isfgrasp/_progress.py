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

__all__ = ["log", "announce_compile", "compiled_in_this_process", "Ticker"]

log = logging.getLogger("isfgrasp.progress")
_announced = False
_compiling = False


def _uncached() -> bool:
    """Whether ISF's kernel (the largest, compiled by every plan) has no cache on disk."""
    from . import _fitting_kernels

    cache = getattr(_fitting_kernels.isf, "_cache", None)
    index = getattr(getattr(cache, "_cache_file", None), "_index_path", None)
    return index is not None and not Path(index).exists()


def announce_compile() -> None:
    """Say once per process, before the work starts, that numba compiles the kernels
    (a first run on a machine, or after an upgrade: 30-90 s)."""
    global _announced, _compiling
    if _announced:
        return
    _announced = True
    try:
        missing = _uncached()
    except Exception:  # numba internals moved: say nothing rather than fail  # noqa: BLE001
        return
    _compiling = missing
    if missing:
        log.info("compiling the numba kernels (first run of this isfgrasp on this machine, "
                 "30-90 s; later runs load them from the cache)")


def compiled_in_this_process() -> bool:
    """Whether this process found the kernels uncompiled (:func:`announce_compile`): its
    first plan's time includes compiling them."""
    return _compiling


class Ticker:
    """``tick(i)`` logs ``what i/n ...`` at most every ``every`` seconds; the time left is
    estimated from the items after the first (the first may include compiling kernels),
    and not given before two are done."""

    def __init__(self, what: str, total: int, every: float = 5.0) -> None:
        self.what, self.total, self.every = what, total, every
        self.start = self.last = time.perf_counter()
        self.first: tuple[float, int] | None = None  # (time, count) when one was done

    def tick(self, done: int, extra: str = "") -> None:
        now = time.perf_counter()
        if self.first is None and done >= 1:
            self.first = (now, done)
        if now - self.last >= self.every:
            self.last = now
            left = ""
            if self.first is not None and done > self.first[1]:
                rate = (done - self.first[1]) / max(now - self.first[0], 1e-9)
                left = f", about {(self.total - done) / rate:.0f} s left"
            log.info("%s %d/%d%s%s", self.what, done, self.total,
                     f" ({extra})" if extra else "", left)
