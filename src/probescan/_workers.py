"""Threads over cache-sized chunks of many points (imports nothing of ours: every layer
may use it)."""

from __future__ import annotations

import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

_CHUNK = 32_768  # points per pass: the arrays of a chunk stay in the CPU's cache


def resolve_workers(workers: int | None) -> int:
    """The threads a ``workers=`` argument asks for: ``None`` is two where the CPU has
    two cores or more, else one (numpy releases the GIL in its loops; on a busy machine
    one thread can be faster: pass ``workers=1``)."""
    if workers is None:
        return min(2, os.cpu_count() or 1)
    if workers < 1:
        raise ValueError(f"workers must be at least 1, not {workers}")
    return workers


def in_chunks(n: int, work: Callable[[slice], None], workers: int | None = None) -> None:
    """Run ``work(part)`` over cache-sized slices of ``range(n)``, on ``workers`` threads
    (:func:`resolve_workers`); each call writes its own slice of preallocated outputs."""
    parts = [slice(start, min(n, start + _CHUNK)) for start in range(0, n, _CHUNK)]
    workers = resolve_workers(workers)
    if workers <= 1 or len(parts) < 2 * workers:
        for part in parts:
            work(part)
        return
    with ThreadPoolExecutor(workers) as pool:
        for _ in pool.map(work, parts):  # re-raises a worker's exception
            pass
