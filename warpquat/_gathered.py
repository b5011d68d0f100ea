"""The host side of the CPU's exact Bezier in the vectorised shape (plan loop "gathered",
_kernels.gathered): the frames on keys copied from their key rows; for the others, a chunk
of frames at a time, each frame's four rows of control data gathered by NumPy into buffers
a core's cache holds (the window of keys around its segment, plan handles "window"; or its
segment's key, handles and next key from the tables, "tables"), a launch over their
samples, and the samples it marks evaluated again by the frame loop's own evaluation. The
same bits as the frame loop."""

from __future__ import annotations

import ctypes

import numpy as np
import warp as wp

from ._host import view_at
from ._kernels import lazy

gathered_k = lazy("gathered")

#: bytes of gathered rows (four quaternions of 16 bytes a sample) for one launch: within a
#: core's cache, and enough samples that the launch's own cost (about 20 us) is small
GATHER_BYTES = 2 << 20


def gathered_kernel():
    """A vectorised kernel of the module (loaded before a launch is split over threads)."""
    return gathered_k.sample_window_gathered


def _host_view(array: wp.array) -> np.ndarray:
    """The (..., 4) float32 NumPy view of a contiguous CPU quatf array's memory (a slice's
    own .numpy() may refuse its address)."""
    count = 4 * array.size
    memory = (ctypes.c_float * count).from_address(int(array.ptr))
    return np.frombuffer(memory, dtype=np.float32, count=count).reshape(tuple(array.shape) + (4,))


def _rows_of(array: wp.array) -> np.ndarray:
    return _host_view(array) if array.is_contiguous else array.numpy()


def wide_step_share(keys: wp.array) -> float:
    """The share of each joint's consecutive keys (K, J) quatf on the CPU that lie farther
    apart than a four-term SLERP reaches (14 degrees in 4D), in one vectorised pass: about
    the share of samples the vectorised Bezier would evaluate again (0 under two keys)."""
    if keys.shape[0] < 2 or keys.shape[1] == 0:
        return 0.0
    if not keys.is_contiguous:
        keys = wp.clone(keys)
    count = (keys.shape[0] - 1) * keys.shape[1]
    flags = np.empty(count, dtype=np.uint8)
    wp.launch(gathered_k.flag_wide_steps, dim=count, device=keys.device,
              inputs=[view_at(keys, 0, (4 * count,), wp.float32),
                      view_at(keys, 16 * keys.shape[1], (4 * count,), wp.float32),
                      wp.array(flags, device=keys.device, copy=False)])
    return np.count_nonzero(flags) / count


def sample_gathered(keys: wp.array, handles: tuple | None, key_times: wp.array, sample_times: wp.array,
                    out: wp.array) -> int:
    """Sample the exact polynomial Bezier at the snapped `sample_times` (F,) into `out` (F, J)
    quatf, all on the CPU: with `handles` None from the prepared float32 `keys` (K, J), its
    handles made where it samples (bezier_curve.evaluate_window); else from its tables `handles`
    (aligned keys, a, b; each (K, J) quatf: bezier_curve.control_points(q_bezier_poly_near)).
    Returns how many samples were evaluated again (a polynomial out of its range: wide arcs
    between keys)."""
    if handles is None:
        return _sample_gathered(keys, None, key_times, sample_times, out)
    return _sample_gathered(handles[0], tuple(handles[1:]), key_times, sample_times, out)


def _sample_gathered(keys: wp.array, tables: tuple | None, key_times: wp.array, sample_times: wp.array,
                     out: wp.array) -> int:
    if not out.is_contiguous:  # a view with gaps (a caller's): sampled beside it, then copied in
        whole = wp.empty(out.shape, dtype=out.dtype, device=out.device)
        evaluated_again = _sample_gathered(keys, tables, key_times, sample_times, whole)
        wp.copy(out, whole)
        return evaluated_again
    frames, device = out.shape[0], out.device
    first = np.empty(frames, dtype=np.int32)
    frame_data = np.empty((frames, 4), dtype=np.float64)
    wp.launch(gathered_k.window_frames, dim=frames, device=device,
              inputs=[key_times, sample_times] + [wp.array(a, device=device, copy=False) for a in (first, frame_data)])
    key_rows = _rows_of(keys)
    on_key = frame_data[:, 0] == 0.0  # on a key, or outside the keys (held): the key, as the frame loop returns it
    if not on_key.any():
        return _sample_between(keys, tables, key_rows, first, frame_data, out)
    out_rows = _host_view(out)
    out_rows[on_key] = key_rows[first[on_key]]
    between = np.flatnonzero(~on_key)
    if not between.size:
        return 0
    return _sample_between(keys, tables, key_rows, first[between], frame_data[between], out, between)


def _sample_between(keys: wp.array, tables: tuple | None, key_rows: np.ndarray, first: np.ndarray,
                    frame_data: np.ndarray, out: wp.array, frame_index: np.ndarray | None = None) -> int:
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
    if tables is None:  # the window: the keys before, at, after and two after the segment's start
        sources = ((key_rows, np.maximum(first - 1, 0)), (key_rows, first), (key_rows, following),
                   (key_rows, np.minimum(following + 1, last)))
        kernel, listed_kernel, listed_data = gathered_k.sample_window_gathered, gathered_k.sample_window_listed, [keys]
    else:  # the segment's control points: q_i, a_i, b_{i+1}, q_{i+1}
        out_handles, in_handles = (_rows_of(t) for t in tables)
        sources = ((key_rows, first), (out_handles, first), (in_handles, following), (key_rows, following))
        kernel, listed_kernel = gathered_k.sample_handles_gathered, gathered_k.sample_handles_listed
        listed_data = [keys, *tables]
    step = max(1, min(frames, GATHER_BYTES // (64 * max(joints, 1))))
    buffers = [np.empty((step, joints, 4), dtype=np.float32) for _ in sources]
    views = [wp.array(b.reshape(-1), device=device, copy=False) for b in buffers]
    out_rows = _host_view(out)
    chunk = None if frame_index is None else wp.empty((step, joints), dtype=wp.quatf, device=device)
    chunk_rows = None if chunk is None else _host_view(chunk)
    evaluated_again = 0
    for lo in range(0, frames, step):
        hi = min(frames, lo + step)
        for buffer, (source, row) in zip(buffers, sources):
            np.take(source, row[lo:hi], axis=0, out=buffer[:hi - lo], mode="clip")  # clip: unbuffered
        count = (hi - lo) * joints
        into, into_rows = (out[lo:hi], out_rows[lo:hi]) if chunk is None else (chunk[:hi - lo], chunk_rows[:hi - lo])
        wp.launch(kernel, dim=count, device=device,
                  inputs=views + [flat_frame_data, lo, joints, view_at(into, 0, (4 * count,), wp.float32)])
        again = np.isnan(into_rows[:, :, 3])  # the samples a polynomial left its range for
        if again.any():
            listed = np.flatnonzero(again).astype(np.int32)
            evaluated_again += listed.size
            wp.launch(listed_kernel, dim=listed.size, device=device,
                      inputs=listed_data + [first_wp[lo:hi], frame_data_wp[lo:hi],
                                            wp.array(listed, device=device, copy=False), into])
        if chunk is not None:
            out_rows[frame_index[lo:hi]] = into_rows
    return evaluated_again
