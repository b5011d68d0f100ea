"""Host helpers shared by the public API: devices, dtypes, validation of NumPy input."""

from __future__ import annotations

import numpy as np
import warp as wp

QUAT_OF = {np.dtype(np.float32): wp.quatf, np.dtype(np.float64): wp.quatd}
VEC3_OF = {np.dtype(np.float32): wp.vec3f, np.dtype(np.float64): wp.vec3d}
SCALAR_OF = {np.dtype(np.float32): wp.float32, np.dtype(np.float64): wp.float64}
NP_OF_QUAT = {wp.quatf: np.dtype(np.float32), wp.quatd: np.dtype(np.float64)}


def resolve_device(device=None) -> wp.Device:
    """``None`` or ``"auto"``: CUDA when available, else CPU; otherwise Warp's own name."""
    if device is None or device == "auto":
        return wp.get_device("cuda" if wp.is_cuda_available() else "cpu")
    if isinstance(device, wp.Device):
        return device
    try:
        return wp.get_device(device)
    except Exception as exc:  # Warp raises plain RuntimeError/ValueError variants
        available = ", ".join(d.alias for d in wp.get_devices())
        raise ValueError(f"unknown device {device!r}; available: auto, {available}") from exc


def float_array(value, name: str) -> np.ndarray:
    """``value`` as a float32 array if it is one, else as float64 (lists, ints, float16)."""
    try:
        arr = np.asarray(value)
    except Exception as exc:
        raise TypeError(f"{name} must be array_like of numbers; got {type(value).__name__}") from exc
    if arr.dtype == np.float32:
        return arr
    if not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
        raise TypeError(f"{name} must hold real numbers; got dtype {arr.dtype}")
    return arr.astype(np.float64)


def check_quat_shape(arr: np.ndarray, name: str, layout: str) -> None:
    if arr.ndim < 1 or arr.shape[-1] != 4:
        raise ValueError(f"{name} must have shape {layout} with (x, y, z, w) last; got shape {arr.shape}")


def check_times(times: np.ndarray, name: str, *, strictly_increasing: bool, offset: int = 0) -> None:
    """Finite entries, and strictly increasing ones where asked; messages name the index
    (`offset` is the index of times[0] when times is a slice of a longer array)."""
    bad = np.flatnonzero(~np.isfinite(times))
    if bad.size:
        i = int(bad[0])
        raise ValueError(f"{name}[{i + offset}] must be finite; got {times[i]}")
    if strictly_increasing and times.size > 1:
        steps = np.flatnonzero(np.diff(times) <= 0)
        if steps.size:
            i = int(steps[0]) + 1
            n = i + offset
            raise ValueError(
                f"{name} must be strictly increasing; got {name}[{n}] = {times[i]} "
                f"after {name}[{n - 1}] = {times[i - 1]}"
            )


def describe_bad_key(name: str, index: tuple[int, ...], value, *, nonfinite: bool) -> str:
    where = ", ".join(str(i) for i in index)
    got = "(" + ", ".join(f"{float(c):.6g}" for c in value) + ")"
    if nonfinite:
        return f"{name}[{where}] must be a finite quaternion (x, y, z, w); got {got}"
    return f"{name}[{where}] must be a non-zero quaternion (x, y, z, w); got {got}"
