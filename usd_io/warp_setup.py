"""Warp's set-up for the command line and its batch workers (the library itself sets nothing)."""

from __future__ import annotations

import functools
import os

from .quiet import quiet_stderr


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
        return
    wp.config.quiet = True
    wp.config.log_level = max(wp.config.log_level, wp.LOG_WARNING)
    if ctypes.util.find_library("cuda") is not None:
        wp.init()
        return
    with quiet_stderr():
        wp.init()
