"""The one timing helper the benchmark scripts share: best of N wall-clock runs (optionally after a warm-up)."""

from __future__ import annotations

import time


def best_of(fn, repeats: int = 5, *, warmup: bool = True) -> float:
    """Shortest of `repeats` timed calls of fn() in seconds (the least disturbed by other load)."""
    if warmup:
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)
