"""usd_io: read, resample and write UsdSkel SkelAnimations without losing anything else.

Quaternions cross the USD boundary as Vt.QuatfArray memory, which is (x, y, z, w) like
Warp's wp.quat; only Gf.Quatf(w, x, y, z) takes the real part first.
"""

import importlib

# where each name lives: loaded on first use, so that `warpquat --help` (which imports
# usd_io.cli) loads neither USD nor Warp
_EXPORTS = {
    "InputError": ".errors", "OutputError": ".errors", "UsdIoError": ".errors",
    "describe_file": ".info",
    "WritePlan": ".pipeline", "plan_write": ".pipeline", "resample_and_write": ".pipeline",
    "TRACKS": ".reader", "Animation": ".reader", "AnimationFile": ".reader", "Track": ".reader",
    "open_stage": ".reader", "read_animations": ".reader",
    "ResampledAnimation": ".resample", "output_sample_times": ".resample", "resample_file": ".resample",
    "check_output": ".writer", "write_resampled": ".writer",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name not in _EXPORTS:
        raise AttributeError(f"module 'usd_io' has no attribute {name!r}")
    value = getattr(importlib.import_module(_EXPORTS[name], __name__), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))
