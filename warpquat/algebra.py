"""Quaternion algebra on arrays, run by the element-wise kernels.

Every function takes array_like input of (x, y, z, w) quaternions (..., 4), vectors
(..., 3) and scalars (...), broadcast together NumPy-style, and returns NumPy arrays of
the broadcast shape: float32 when every input is float32, float64 otherwise.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import warp as wp

from ._host import QUAT_OF, SCALAR_OF, VEC3_OF, float_array, new_array, resolve_device
from ._kernels import lazy

K = lazy("elementwise")

_WIDTH = {"q": 4, "v": 3, "s": 0}
_WP_TYPE = {"q": QUAT_OF, "v": VEC3_OF, "s": SCALAR_OF}


def _run(kernel, op, inputs, out_kinds, device):
    """Broadcast `inputs` [(value, name, kind)], launch, return outputs of `out_kinds`."""
    arrays, batch_shapes = [], []
    for value, name, kind in inputs:
        arr = float_array(value, name)
        width = _WIDTH[kind]
        if width:
            if arr.ndim < 1 or arr.shape[-1] != width:
                raise ValueError(f"{name} must have shape (..., {width}); got shape {arr.shape}")
            batch_shapes.append(arr.shape[:-1])
        else:
            batch_shapes.append(arr.shape)
        arrays.append(arr)
    try:
        batch = np.broadcast_shapes(*batch_shapes)
    except ValueError as exc:
        names = ", ".join(f"{n} {s}" for (_, n, _), s in zip(inputs, batch_shapes))
        raise ValueError(f"shapes do not broadcast: {names}") from exc
    dtype = np.dtype(np.float32) if all(a.dtype == np.float32 for a in arrays) else np.dtype(np.float64)
    count = int(np.prod(batch, dtype=np.int64))
    dev = resolve_device(device)
    wp_inputs = []
    for arr, (_, _, kind) in zip(arrays, inputs):
        width = _WIDTH[kind]
        full = np.broadcast_to(arr.astype(dtype, copy=False), batch + ((width,) if width else ()))
        flat = np.ascontiguousarray(full).reshape((count, width) if width else (count,))
        wp_inputs.append(wp.array(flat, dtype=_WP_TYPE[kind][dtype], device=dev))
    wp_outputs = [new_array(count, _WP_TYPE[kind][dtype], dev) for kind in out_kinds]
    if count:
        args = ([op] if op is not None else []) + wp_inputs + wp_outputs
        wp.launch(kernel, dim=count, inputs=args, device=dev)
    results = []
    for arr, kind in zip(wp_outputs, out_kinds):
        width = _WIDTH[kind]
        results.append(arr.numpy().reshape(batch + ((width,) if width else ())))
    return results[0] if len(results) == 1 else tuple(results)


def multiply(a, b, *, device=None) -> np.ndarray:
    """Hamilton product a b (not commutative)."""
    return _run(K.binary_quat, K.OP_MUL, [(a, "a", "q"), (b, "b", "q")], ["q"], device)


def conjugate(q, *, device=None) -> np.ndarray:
    """[s, -v]."""
    return _run(K.unary_quat, K.OP_CONJ, [(q, "q", "q")], ["q"], device)


def inverse(q, *, device=None) -> np.ndarray:
    """q* / |q|^2, the two-sided inverse of any non-zero q (unit or not)."""
    return _run(K.unary_quat, K.OP_INV, [(q, "q", "q")], ["q"], device)


def normalize(q, *, device=None) -> np.ndarray:
    """q / |q|."""
    return _run(K.unary_quat, K.OP_UNIT, [(q, "q", "q")], ["q"], device)


def norm(q, *, device=None) -> np.ndarray:
    """|q|, shape (...)."""
    return _run(K.quat_scalar, 0, [(q, "q", "q"), (q, "q", "q")], ["s"], device)


def dot(a, b, *, device=None) -> np.ndarray:
    """Four-dimensional dot product, shape (...)."""
    return _run(K.quat_scalar, 1, [(a, "a", "q"), (b, "b", "q")], ["s"], device)


def log(q, *, device=None) -> np.ndarray:
    """[v/|v| atan2(|v|, s), ln|q|]."""
    return _run(K.unary_quat, K.OP_LOG, [(q, "q", "q")], ["q"], device)


def exp(q, *, device=None) -> np.ndarray:
    """e^s [v/|v| sin|v|, cos|v|]."""
    return _run(K.unary_quat, K.OP_EXP, [(q, "q", "q")], ["q"], device)


def power(q, t, *, device=None) -> np.ndarray:
    """q^t = exp(t log q)."""
    return _run(K.interp_pair, K.OP_POW, [(q, "q", "q"), (q, "q", "q"), (t, "t", "s")], ["q"], device)


def rotate_vectors(q, v, *, device=None) -> np.ndarray:
    """q [0, v] q^-1 for vectors v (..., 3); correct for non-unit q too."""
    return _run(K.rotate_vectors, None, [(q, "q", "q"), (v, "v", "v")], ["v"], device)


def from_axis_angle(axis, angle, *, device=None) -> np.ndarray:
    """[sin(angle/2) u, cos(angle/2)] for axis (..., 3) of any non-zero length, angle in radians."""
    return _run(K.axis_angle_to_quat, None, [(axis, "axis", "v"), (angle, "angle", "s")], ["q"], device)


def to_axis_angle(q, *, device=None) -> tuple[np.ndarray, np.ndarray]:
    """(unit axis (..., 3), angle (...) in [0, 2 pi)); the identity gets the x axis."""
    return _run(K.quat_to_axis_angle, None, [(q, "q", "q")], ["v", "s"], device)


def bisect(p, q, *, device=None) -> np.ndarray:
    """(p + q) / |p + q|."""
    return _run(K.binary_quat, K.OP_BISECT, [(p, "p", "q"), (q, "q", "q")], ["q"], device)


def double(p, q, *, device=None) -> np.ndarray:
    """2 (p.q) q - p."""
    return _run(K.binary_quat, K.OP_DOUBLE, [(p, "p", "q"), (q, "q", "q")], ["q"], device)


def lerp(q0, q1, t, *, device=None) -> np.ndarray:
    """(1 - t) q0 + t q1 after the hemisphere choice (not unit length)."""
    return _run(K.interp_pair, K.OP_LERP, [(q0, "q0", "q"), (q1, "q1", "q"), (t, "t", "s")], ["q"], device)


def nlerp(q0, q1, t, *, device=None) -> np.ndarray:
    """LERP normalised; shortest path."""
    return _run(K.interp_pair, K.OP_NLERP, [(q0, "q0", "q"), (q1, "q1", "q"), (t, "t", "s")], ["q"], device)


def slerp(q0, q1, t, *, form: Literal["sine", "power"] = "sine", device=None) -> np.ndarray:
    """Shortest-path SLERP of unit q0, q1: the sine form or the power form q0 (q0^-1 q1)^t."""
    if form not in ("sine", "power"):
        raise ValueError(f"form must be 'sine' or 'power'; got {form!r}")
    op = K.OP_SLERP if form == "sine" else K.OP_SLERP_POWER
    return _run(K.interp_pair, op, [(q0, "q0", "q"), (q1, "q1", "q"), (t, "t", "s")], ["q"], device)


def bezier_point(p0, p1, p2, p3, t, *, device=None) -> np.ndarray:
    """De Casteljau of SLERPs on control points p0..p3 at parameter t."""
    inputs = [(p0, "p0", "q"), (p1, "p1", "q"), (p2, "p2", "q"), (p3, "p3", "q"), (t, "t", "s")]
    return _run(K.bezier_pair, None, inputs, ["q"], device)
