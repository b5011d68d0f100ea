"""Sampling in chunks of frames with bounded memory (Sampler.iter_chunks): on CUDA the copy
back of one chunk overlaps the computation of the next."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import warp as wp

from ._host import _times_on_device

if TYPE_CHECKING:
    from .sampling import Sampler


def chunks_of(sampler: Sampler, sample_times, *, chunk_frames: int | None, chunk_bytes: int):
    """Sampler.iter_chunks: yields (start, stop, block), block a NumPy (stop - start, J, 4)
    view valid until the next step."""
    times = _times_on_device(sample_times, "sample_times", wp.get_device("cpu"), strictly_increasing=False).numpy()
    frames = times.size
    joints = sampler.joint_count
    row_bytes = max(1, joints * 4 * sampler.dtype.itemsize)
    chunk = int(chunk_frames or max(1, chunk_bytes // row_bytes))
    if chunk < 1:
        raise ValueError(f"chunk_frames must be positive; got {chunk_frames}")
    qtype = wp.quatf if sampler.dtype == np.float32 else wp.quatd
    bounds = [(a, min(a + chunk, frames)) for a in range(0, frames, chunk)]
    if not sampler.device.is_cuda:
        host = np.empty((min(chunk, frames), joints, 4), dtype=sampler.dtype)
        buf = wp.array(host, dtype=qtype, device="cpu", copy=False)
        for a, b in bounds:
            sampler.sample_device(wp.array(times[a:b], dtype=wp.float64, device="cpu"), buf[: b - a],
                                  total_frames=frames)
            yield a, b, host[: b - a]
        return
    d = sampler.device
    compute, copier = wp.Stream(d), wp.Stream(d)
    dev = [wp.empty((chunk, joints), dtype=qtype, device=d) for _ in range(2)]
    pinned = [wp.empty((chunk, joints), dtype=qtype, device="cpu", pinned=True) for _ in range(2)]
    copied = [None, None]

    def finished(c: int, a: int, b: int):
        wp.synchronize_event(copied[c % 2])
        return a, b, pinned[c % 2].numpy()[: b - a].view(sampler.dtype).reshape(b - a, joints, 4)

    pending = None
    for c, (a, b) in enumerate(bounds):
        k = c % 2
        with wp.ScopedStream(compute):
            if copied[k] is not None:
                compute.wait_event(copied[k])  # that buffer's previous copy is done
            st = wp.array(times[a:b], dtype=wp.float64, device=d)
            sampler.sample_device(st, dev[k][: b - a], total_frames=frames)
            done = compute.record_event()
        copier.wait_event(done)
        wp.copy(pinned[k], dev[k], count=(b - a) * joints, stream=copier)
        copied[k] = copier.record_event()
        if pending is not None:
            yield finished(*pending)
        pending = (c, a, b)
    if pending is not None:
        yield finished(*pending)
