"""The cores this process may use, read without importing Warp or NumPy (for callers that
plan work, such as a batch that only submits to a farm, where no kernel runs)."""

from __future__ import annotations

import functools
import os


@functools.cache
def cpu_threads() -> int:
    """The CPU threads a launch is split over by default: the cores this process may run on
    (its CPU affinity where the system has one, as a farm's pinned worker or a container's
    cpuset; else os.cpu_count), read once: it costs about 20 us a call on a VM."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return os.cpu_count() or 1
