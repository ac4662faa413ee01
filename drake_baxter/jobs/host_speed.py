"""How fast this machine runs Python right now: a fixed loop's wall time, beside a benchmark's numbers.

These machines are virtual and shared: on 2026-12-25 this loop took 0.22 to 0.51 s between runs a few
minutes apart, on a guest whose other processes were idle and which reported no steal time
(docs/console.md). A real-time rate measured at one speed says little at another, so ``bench --console``
times this loop before and after its session (the session's own cost is its loop thread's CPU seconds
per simulated second).
"""

from __future__ import annotations

import time

__all__ = ["LOOP_STEPS", "python_loop_s"]

#: Steps of the loop (0.22 to 0.51 s of one core on this machine, 2026-12-25).
LOOP_STEPS = 10_000_000


def python_loop_s(steps: int = LOOP_STEPS) -> float:
    """Wall seconds of ``steps`` additions in a pure-Python loop, on this thread, now."""
    start, total = time.perf_counter(), 0
    for i in range(steps):
        total += i
    return time.perf_counter() - start
