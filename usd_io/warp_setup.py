"""Warp's set-up for the command line and its batch workers: quiet, and CUDA memory pools that
keep what they freed (the library itself sets nothing)."""

from __future__ import annotations

import functools
import os

from .quiet import quiet_stderr

#: the share of each CUDA device's memory that Warp's memory pool keeps once freed, not
#: handing it back to the driver at the next synchronisation (CUDA's default keeps none).
#: A file's or a batch task's samplers free their tables at the end of each call, and
#: growing the pool again costs about half of a one-shot call at 10 frames a key
#: (BENCHMARKS.md). Only memory this process used and freed is kept, never reserved ahead.
KEEP_FREED_SHARE = 0.25


@functools.cache  # once a process: each batch task calls it, and find_library runs gcc and ldconfig
def init_warp() -> None:
    """Initialise Warp quietly: no banner or per-module load lines (warnings and errors
    still show) and, on a machine with no CUDA driver at all, without the one-line "Could
    not find or load the NVIDIA CUDA driver" warning that Warp's C code prints
    (WARPQUAT_VERBOSE=1 keeps Warp's own output)."""
    import ctypes.util

    import warp as wp

    if os.environ.get("WARPQUAT_VERBOSE"):
        wp.init()
    else:
        wp.config.quiet = True
        wp.config.log_level = max(wp.config.log_level, wp.LOG_WARNING)
        if ctypes.util.find_library("cuda") is None:
            with quiet_stderr():
                wp.init()
            return  # no CUDA driver: no device pools
        wp.init()
    keep_freed_device_memory(KEEP_FREED_SHARE)


def keep_freed_device_memory(share: float) -> None:
    """Let each CUDA device's memory pool keep up to `share` of the device's memory once
    freed (wp.set_mempool_release_threshold), for the process's later calls."""
    import warp as wp

    for device in wp.get_cuda_devices():
        if device.is_mempool_supported:
            wp.set_mempool_release_threshold(device, share)
