"""The host side of the CPU's one-shot Bezier in the vectorised shape (plan loop
"gathered", _kernels.window): each frame's four window rows of keys gathered by NumPy into
buffers a core's cache holds, a launch over their samples, and the samples it flags
evaluated again by the frame loop's evaluation. The same bits as the frame loop."""

from __future__ import annotations

import ctypes

import numpy as np
import warp as wp

from ._kernels import lazy

window_k = lazy("window")

#: bytes of window rows (four keys of 16 bytes a sample) gathered for one launch: within a
#: core's cache, and enough samples that the launch's own cost (about 20 us) is small
GATHER_BYTES = 2 << 20


def window_kernel():
    """The vectorised kernel (its module loaded before a launch split over threads)."""
    return window_k.sample_window_gathered


def _host_view(array: wp.array) -> np.ndarray:
    """The (..., 4) float32 NumPy view of a contiguous CPU quatf array's memory (a slice's
    own .numpy() may refuse its address)."""
    count = 4 * array.size
    memory = (ctypes.c_float * count).from_address(int(array.ptr))
    return np.frombuffer(memory, dtype=np.float32, count=count).reshape(tuple(array.shape) + (4,))


def _flat(array: wp.array, offset: int, count: int, dtype) -> wp.array:
    """A flat view of `count` elements of `dtype` from byte `offset` of a contiguous array."""
    view = wp.array(ptr=int(array.ptr) + offset, dtype=dtype, shape=(count,), device=array.device)
    view._ref = array  # keep the memory alive with the view
    return view


def sample_window_gathered(keys: wp.array, key_times: wp.array, sample_times: wp.array, out: wp.array) -> int:
    """Sample the Bezier with handles made where it samples (bezier.evaluate_window) at the
    snapped `sample_times` (F,) into `out` (F, J) quatf, contiguous, all on the CPU, from
    the prepared float32 `keys` (K, J); returns how many samples were evaluated again
    (a polynomial out of its range: wide arcs between keys)."""
    if not out.is_contiguous:  # a view with gaps (a caller's): sampled beside it, then copied in
        whole = wp.empty(out.shape, dtype=out.dtype, device=out.device)
        evaluated_again = sample_window_gathered(keys, key_times, sample_times, whole)
        wp.copy(out, whole)
        return evaluated_again
    frames, joints = out.shape
    device = out.device
    first = np.empty(frames, dtype=np.int32)
    frame_data = np.empty((frames, 4), dtype=np.float64)
    wp.launch(window_k.window_frames, dim=frames, device=device,
              inputs=[key_times, sample_times] + [wp.array(a, device=device, copy=False) for a in (first, frame_data)])
    key_rows = _host_view(keys) if keys.is_contiguous else keys.numpy()
    on_key = frame_data[:, 0] == 0.0  # on a key, or outside the keys (held): the key, as the frame loop returns it
    if not on_key.any():
        return _sample_between(keys, key_rows, first, frame_data, out)
    out_rows = _host_view(out)
    out_rows[on_key] = key_rows[first[on_key]]
    between = np.flatnonzero(~on_key)
    return _sample_between(keys, key_rows, first[between], frame_data[between], out, between) if between.size else 0


def _sample_between(keys: wp.array, key_rows: np.ndarray, first: np.ndarray, frame_data: np.ndarray, out: wp.array,
                    frame_index: np.ndarray | None = None) -> int:
    """The frames whose segments start at keys `first` (N,), with `frame_data` (N, 4) of
    window_frames (fractions not 0), into rows `frame_index` (N,) of the contiguous `out`
    (F, J) (None: all its rows, in order): the vectorised launch over their gathered rows a
    chunk of frames at a time (into `out` itself, or into a chunk's buffer then its rows),
    and the frame loop's evaluation where it marked a sample."""
    frames, joints = first.size, out.shape[1]
    device = out.device
    first_wp, frame_data_wp = (wp.array(a, device=device, copy=False) for a in (first, frame_data))
    flat_frame_data = wp.array(frame_data.reshape(-1), device=device, copy=False)
    last = keys.shape[0] - 1
    following = np.minimum(first + 1, last)
    rows = (np.maximum(first - 1, 0), first, following, np.minimum(following + 1, last))
    step = max(1, min(frames, GATHER_BYTES // (64 * max(joints, 1))))
    buffers = [np.empty((step, joints, 4), dtype=np.float32) for _ in rows]
    views = [wp.array(b.reshape(-1), device=device, copy=False) for b in buffers]
    out_rows = _host_view(out)
    chunk = None if frame_index is None else wp.empty((step, joints), dtype=wp.quatf, device=device)
    chunk_rows = None if chunk is None else _host_view(chunk)
    evaluated_again = 0
    for lo in range(0, frames, step):
        hi = min(frames, lo + step)
        for buffer, row in zip(buffers, rows):
            np.take(key_rows, row[lo:hi], axis=0, out=buffer[:hi - lo], mode="clip")  # clip: unbuffered
        count = (hi - lo) * joints
        into, into_rows = (out[lo:hi], out_rows[lo:hi]) if chunk is None else (chunk[:hi - lo], chunk_rows[:hi - lo])
        wp.launch(window_k.sample_window_gathered, dim=count, device=device,
                  inputs=views + [flat_frame_data, lo, joints, _flat(into, 0, 4 * count, wp.float32)])
        again = np.isnan(into_rows[:, :, 3])  # the samples a polynomial left its range for
        if again.any():
            listed = np.flatnonzero(again).astype(np.int32)
            evaluated_again += listed.size
            wp.launch(window_k.sample_window_listed, dim=listed.size, device=device,
                      inputs=[keys, first_wp[lo:hi], frame_data_wp[lo:hi], wp.array(listed, device=device, copy=False),
                              into])
        if chunk is not None:
            out_rows[frame_index[lo:hi]] = into_rows
    return evaluated_again
