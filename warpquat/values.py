"""Sampling keyed values (translations, scales, blend shape weights): held, linear, cubic;
and USD's own interpolation arithmetic (lerp_as_usd, slerp_as_usd, rotations_as_usd), to
measure what USD shows of keys."""

from __future__ import annotations

from typing import Literal, get_args

import numpy as np
import warp as wp

from ._cores import cpu_threads
from ._host import (
    _MIN_SAMPLES_PER_THREAD,
    SCALAR_OF,
    _in_parts,
    _over_frame_ranges,
    _snapped,
    _times_on_device,
    _to_device,
    check_choice,
    float_array,
    host_times,
    new_array,
    new_array_like,
    resolve_device,
    snapped_on_host,
)
from ._kernels import lazy
from ._kernels.overloads import overload

values_k = lazy("values")

ValueMethod = Literal["held", "linear", "cubic"]
VALUE_METHODS: tuple[str, ...] = get_args(ValueMethod)
#: on the CPU a thread samples this many elements of a frame (CUDA: one)
VALUE_ELEMENTS_PER_THREAD = 256

#: the value method that goes with each rotation method (resampling a whole animation)
VALUE_METHOD_FOR = {"held": "held", "lerp": "linear", "nlerp": "linear", "slerp": "linear", "bezier": "cubic"}


def lerp_as_usd(v0: np.ndarray, v1: np.ndarray, a: np.ndarray, *, half: bool = False) -> np.ndarray:
    """(1 - a) v0 + a v1 with USD's arithmetic for vectors (translations, scales), as
    sample_values' linear kernel: float32 values' products in float64 rounded to float32,
    then their float32 sum; with `half` (float32 arrays holding halves) the products in
    float32 rounded to halves, and the sum too. `a` (float64) broadcasts against the
    values; returns float32."""
    a = np.asarray(a, dtype=np.float64)
    if half:
        x0 = (v0.astype(np.float32) * (1.0 - a).astype(np.float32)).astype(np.float16).astype(np.float32)
        x1 = (v1.astype(np.float32) * a.astype(np.float32)).astype(np.float16).astype(np.float32)
        return (x0 + x1).astype(np.float16).astype(np.float32)
    return (v0.astype(np.float64) * (1.0 - a)).astype(np.float32) + (v1.astype(np.float64) * a).astype(np.float32)


def slerp_as_usd(q0: np.ndarray, q1: np.ndarray, alpha: np.ndarray, *, device=None) -> np.ndarray:
    """USD's GfSlerp(alpha, q0, q1) for quatf, pair by pair (q_slerp_as_usd): on the CPU the
    bits USD's Get returns at fraction alpha between the samples q0 and q1.

    Parameters
    ----------
    q0, q1 : ndarray, shape (N, 4), float32
        (x, y, z, w) quaternions as stored (not normalised, not aligned: USD does neither).
    alpha : ndarray, shape (N,), float64
        (t - t0) / (t1 - t0) as USD computes it; 0 returns q0 as stored.

    Returns
    -------
    ndarray, shape (N, 4), float32
    """
    dev = resolve_device(device)
    first = np.ascontiguousarray(q0, dtype=np.float32)
    out = new_array(first.shape[0], wp.quatf, dev)
    if first.shape[0]:
        ends = [_to_device(first, wp.quatf, dev), _to_device(np.ascontiguousarray(q1, dtype=np.float32), wp.quatf, dev)]
        fraction = _to_device(np.ascontiguousarray(alpha, dtype=np.float64), wp.float64, dev)
        wp.launch(values_k.slerp_pairs_as_usd, dim=first.shape[0], inputs=[*ends, fraction, out], device=dev)
    return out.numpy().reshape(first.shape)


def rotations_as_usd(keys: np.ndarray, key_times: np.ndarray, sample_times: np.ndarray, *,
                     device=None) -> np.ndarray:
    """What USD's Get returns for quatf keys at each sample time: the stored key on a key
    time and outside the key range, GfSlerp's arithmetic between (slerp_as_usd). Times
    are not snapped to key times: USD does not.

    Parameters
    ----------
    keys : ndarray, shape (K, J, 4), float32
    key_times : ndarray, shape (K,), strictly increasing
    sample_times : ndarray, shape (F,)

    Returns
    -------
    ndarray, shape (F, J, 4), float32
    """
    out = rotations_as_usd_on_device(keys, key_times, sample_times, device=resolve_device(device))
    return out.numpy().reshape(out.shape[0], out.shape[1], 4)


def rotations_as_usd_on_device(keys: np.ndarray, key_times, sample_times, *, device: wp.Device) -> wp.array:
    """rotations_as_usd's samples as a (F, J) quatf array on `device`, not copied back."""
    dev = device
    q = np.ascontiguousarray(keys, dtype=np.float32)
    kt = _times_on_device(key_times, "key_times", dev, strictly_increasing=True)
    st = _times_on_device(sample_times, "sample_times", dev, strictly_increasing=False)
    frames, joints = st.shape[0], q.shape[1]
    out = new_array((frames, joints), wp.quatf, dev)
    if frames and joints:
        keys = _to_device(q, wp.quatf, dev)
        # the arcs once a segment where the samples are twice the keys or more (an arc costs
        # about two samples), else at each sample
        threads = 1 if dev.is_cuda else cpu_threads()
        arcs = wp.empty((0, 0), dtype=wp.vec3f, device=dev)
        if frames >= 2 * keys.shape[0]:
            arcs = new_array(keys.shape, wp.vec3f, dev)

            def build(lo: int, hi: int) -> None:
                wp.launch(values_k.arcs_as_usd, dim=(hi - lo, joints), inputs=[keys, lo, arcs], device=dev)

            _in_parts(build, keys.shape[0], min(threads, max(1, keys.shape[0] * joints // _MIN_SAMPLES_PER_THREAD)),
                      load=(values_k.arcs_as_usd, dev))
        seg = wp.empty(frames, dtype=wp.int32, device=dev)
        frac = wp.empty(frames, dtype=wp.float64, device=dev)
        wp.launch(values_k.segments, dim=frames, inputs=[kt, st, seg, frac], device=dev)

        def launch(seg, frac, block):
            wp.launch(values_k.sample_rotations_as_usd, dim=block.shape[0], inputs=[keys, arcs, seg, frac, block],
                      device=dev)

        _over_frame_ranges(launch, frames, joints, threads, seg, frac, out,
                           load=(values_k.sample_rotations_as_usd, dev))
    return out


def sample_values(values, key_times, sample_times, *, method: ValueMethod = "linear", device=None,
                  check_finite: bool = True, out: np.ndarray | None = None) -> np.ndarray:
    """Sample keyed values (translations, scales, weights) at many times in one launch.

    Parameters
    ----------
    values : array_like, shape (K, ...)
        One entry per key; trailing axes are independent channels.
    key_times : array_like, shape (K,)
        Strictly increasing.
    sample_times : array_like, shape (F,)
        Any order; outside the key range the first or last value is held.
    method : {"held", "linear", "cubic"}, keyword-only
        "cubic" is a C1 Hermite whose slope at each key comes from both neighbouring
        intervals weighted by their durations (the rotation Bezier's handle rule), so it
        reproduces linear motion exactly and its velocity is continuous in time. Where the
        samples read under half the keys (retiming down), the slopes are taken over those
        keys alone: the same samples.
    check_finite : bool, keyword-only
        False skips the NaN/inf check of `values` (as in scipy), for callers that did it.
    out : ndarray, shape (F, ...), keyword-only, optional
        C-contiguous, of the result's dtype: the samples go there (on the CPU the kernels
        write it directly), and it is returned.

    Returns
    -------
    ndarray, shape (F, ...), float32 for float32 input, float16 for float16 input (half3
    scales), else float64. "linear" is USD's own arithmetic for each: (1 - a) x0 + a x1,
    for a vector's channels each product rounded to the values' precision and then their
    sum (a half's products in float32), for scalars (one channel: float[]) all in float64
    rounded once, so that its samples are the bits USD's Get returns between two keys.
    """
    check_choice(method, "method", VALUE_METHODS)
    half = getattr(values, "dtype", None) == np.float16
    arr = np.asarray(values, dtype=np.float32) if half else float_array(values, "values")
    if arr.ndim < 1 or arr.shape[0] == 0:
        raise ValueError(f"values must have shape (K, ...) with at least one key; got shape {arr.shape}")
    if check_finite and not np.isfinite(arr).all():
        bad = np.argwhere(~np.isfinite(arr))[0]
        idx = ", ".join(str(int(i)) for i in bad)
        raise ValueError(f"values[{idx}] must be finite; got {arr[tuple(bad)]}")
    dev = resolve_device(device)
    kt, st = _key_and_snapped_times(key_times, sample_times, dev, key_count=arr.shape[0])
    frames, tail = st.shape[0], arr.shape[1:]
    out_dtype = np.dtype(np.float16) if half else arr.dtype
    if out is not None:
        want = (frames,) + tail
        if not isinstance(out, np.ndarray) or out.shape != want or out.dtype != out_dtype \
                or not out.flags.c_contiguous or not out.flags.writeable:
            got = f"{type(out).__name__} {getattr(out, 'dtype', '')} {getattr(out, 'shape', '')}".strip()
            raise ValueError(f"out must be a writeable C-contiguous {out_dtype} array of shape {want}; got {got}")
    direct = out is not None and dev.is_cpu and not half  # the kernels write the caller's memory
    dest = None
    if direct:
        dest = wp.array(out.reshape((frames,) + _value_layout(tail)), dtype=SCALAR_OF[arr.dtype], device=dev,
                        copy=False)
    dest = _values_on_device(arr, kt, st, method=method, half=half, device=dev, dest=dest)
    if out is None:
        return dest.numpy().reshape((frames,) + tail).astype(out_dtype, copy=False)
    if not direct:
        out[...] = dest.numpy().reshape(out.shape)
    return out


def _value_layout(tail: tuple) -> tuple[int, int]:
    """(elements, channels) of values whose entries have shape `tail`: one thread per
    element, looping over up to 4 channels."""
    channels = tail[-1] if len(tail) >= 2 and tail[-1] <= 4 else 1
    return int(np.prod(tail, dtype=np.int64)) // max(channels, 1), channels


def linear_values_on_device(values: np.ndarray, key_times: np.ndarray, sample_times: np.ndarray, *,
                            device: wp.Device, dest: wp.array, half: bool = False) -> wp.array:
    """sample_values(method="linear", check_finite=False) of float32 `values` (K, ...) into
    `dest`, a (F, elements, channels) float32 array on `device` (_value_layout), not copied
    back; `half`: values that are halves, in USD's half arithmetic."""
    arr = np.asarray(values, dtype=np.float32)
    if half:
        arr = arr.astype(np.float16).astype(np.float32)
    kt, st = _key_and_snapped_times(key_times, sample_times, device, key_count=arr.shape[0])
    return _values_on_device(arr, kt, st, method="linear", half=half, device=device, dest=dest)


def _key_and_snapped_times(key_times, sample_times, device: wp.Device, *, key_count: int) -> tuple[wp.array, wp.array]:
    """(key times, sample times snapped to them), validated float64 arrays on `device`, the
    key times one a key: host times bound for the CPU snapped with NumPy (as a one-shot
    call's), others by the kernel on their device."""
    on_host = device.is_cpu and not isinstance(key_times, wp.array) and not isinstance(sample_times, wp.array)
    kt = (host_times(key_times, "key_times", strictly_increasing=True) if on_host
          else _times_on_device(key_times, "key_times", device, strictly_increasing=True))
    if kt.shape[0] != key_count:
        raise ValueError(f"key_times must have one entry per key ({key_count}); got {kt.shape[0]}")
    if not on_host:
        return kt, _snapped(kt, _times_on_device(sample_times, "sample_times", device, strictly_increasing=False))
    st = snapped_on_host(kt, host_times(sample_times, "sample_times", strictly_increasing=False))
    return _to_device(kt, wp.float64, device), _to_device(st, wp.float64, device)


def _values_on_device(arr: np.ndarray, kt: wp.array, st: wp.array, *, method: ValueMethod, half: bool,
                      device: wp.Device, dest: wp.array | None = None) -> wp.array:
    """sample_values' samples of the (K, ...) values `arr` (float32 holding halves where
    `half`) at the snapped times `st`, as a (F, elements, channels) array of arr's scalar on
    `device` (_value_layout): into `dest` where given."""
    dev = device
    if method == "cubic" and st.shape[0] and arr.shape[0] > 2:
        # the tangents of the keys the samples read alone, where they are few (retiming down:
        # a key no sample reads cannot change a sample, and one sampled on its time is a copy)
        from .oneshot import keys_read_snapped

        key_times_host = kt.numpy()
        used = keys_read_snapped(key_times_host, st.numpy(), "bezier")  # a segment's keys and their neighbours
        if 2 * used.size < arr.shape[0]:
            arr, kt = arr[used], wp.array(key_times_host[used], dtype=wp.float64, device=dev)
    frames = st.shape[0]
    elements, channels = _value_layout(arr.shape[1:])
    flat = np.ascontiguousarray(arr.reshape(arr.shape[0], elements, channels))
    scalar = SCALAR_OF[arr.dtype]
    if dest is None:
        dest = new_array((frames, elements, channels), scalar, dev)
    if frames and elements:
        vals = _to_device(flat, scalar, dev)
        tangents = vals  # read by the cubic mode only
        if method == "cubic":
            tangents = new_array_like(vals)
            wp.launch(overload(values_k.value_tangents, scalar), dim=vals.shape[:2], inputs=[vals, kt, tangents],
                      device=dev)
        eper = 1 if dev.is_cuda else VALUE_ELEMENTS_PER_THREAD
        mode = {"held": values_k.VALUES_HELD, "linear": values_k.VALUES_LINEAR, "cubic": values_k.VALUES_CUBIC}[method]

        vec3f = dev.is_cpu and channels == 3 and scalar == wp.float32 and dest.is_contiguous  # sample_vec3f
        vectors = (_as_vec3f(vals), _as_vec3f(tangents)) if vec3f else ()  # views: vals and tangents own them

        def launch(times, block):
            seg = wp.empty(times.shape[0], dtype=wp.int32, device=dev)
            frac = wp.empty(times.shape[0], dtype=wp.float64, device=dev)
            wp.launch(values_k.segments, dim=times.shape[0], inputs=[kt, times, seg, frac], device=dev)
            if vec3f:
                wp.launch(values_k.sample_vec3f, dim=block.shape[0], device=dev,
                          inputs=[mode, int(half), *vectors, kt, seg, frac, _as_vec3f(block)])
                return
            wp.launch(overload(values_k.sample_values, scalar), dim=(block.shape[0], -(-block.shape[1] // eper)),
                      device=dev,
                      inputs=[mode, int(half), vals, tangents, kt, seg, frac, eper, block])

        _over_frame_ranges(launch, frames, elements * channels, 1 if dev.is_cuda else cpu_threads(), st, dest,
                           load=(values_k.segments, dev))
    return dest


def _as_vec3f(channels: wp.array) -> wp.array:
    """A C-contiguous (rows, elements, 3) float32 array as (rows, elements) vec3f, aliased:
    the caller keeps `channels`, which owns the memory."""
    return wp.array(ptr=channels.ptr, dtype=wp.vec3f, shape=channels.shape[:2], device=channels.device,
                    copy=False) if channels.shape[0] else wp.empty(channels.shape[:2], dtype=wp.vec3f,
                                                                  device=channels.device)
