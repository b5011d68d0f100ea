"""Huge rigs: resampled time samples written as USD value clips, one chunk of frames per
clip layer, so that memory is bounded by a chunk rather than by the whole output.

An Sdf layer holds every time sample it has in memory until it is saved, so a rig of
10,000 joints resampled to 100,000 frames (16 GB of rotations, 12 GB of translations)
cannot go through one layer. Value clips are USD's own answer for caches of that size:
the output's root layer is the input's, with the resampled attributes' time samples
removed and `clips` metadata on each animation prim; the samples live in clip layers of
`clip_frames` frames each (plus the next clip's first frame, so that USD interpolates
across the seam), written and released one at a time while the kernels stream the next
chunk (Sampler.iter_chunks), by this process or (jobs > 1) by worker processes that write
several at once (usd_io.clip_writers). USD's value resolution gives the same values as from the
single-layer output, at the sample times and between them.

The clips go into a folder beside the output, `<stem>.clips-<token>/`, with a manifest;
the root layer is written last and the previous write's clip folder is removed after it,
so the output is never half-written: an interrupted write leaves the previous output.
"""

from __future__ import annotations

import contextlib
import math
import os
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pxr import Sdf, Vt

import warpquat as wq

from .clip_writers import ClipWriterPool, local_buffers, write_clip
from .errors import OutputError
from .reader import AnimationFile
from .resample import output_frame_count, output_sample_times
from .writer import (
    atomic_output,
    copy_root_layer,
    ensure_attribute_specs,
    export_layer,
    output_format,
    pin_timing,
    reanchor_asset_paths,
    stamp_layer,
)

#: "auto" writes clips once the resampled samples of a file exceed this many bytes
AUTO_CLIP_BYTES = 1 << 30
#: and then sizes each clip to about this many bytes of samples
CLIP_BYTES = 256 << 20
#: bytes per element of each resampled track in memory (float32 channels)
_TRACK_BYTES = {"rotations": 16, "translations": 12, "scales": 12, "blendShapeWeights": 4}


@dataclass
class ClipSummary:
    animations: int
    joints: int
    frames: int
    clips: int
    samples: int
    clip_dir: Path


def frame_plan(anim_file: AnimationFile, fps: float):
    """(animation, output frame count, names of the tracks to resample) for every animation
    that has tracks to resample; the frames are counted, not made (a huge fps is refused
    from this count before anything is allocated)."""
    plan = []
    for anim in anim_file.animations:
        span = anim.key_range()
        names = [n for n, t in anim.tracks.items() if t.key_count >= 2]
        if span is not None and names:
            plan.append((anim, output_frame_count(span[0], span[1], anim_file.time_codes_per_second, fps), names))
    return plan


def _row_bytes(anim, names) -> int:
    """Bytes of one output frame of the animation's resampled tracks."""
    return sum(anim.tracks[n].values.shape[1] * _TRACK_BYTES[n] for n in names)


def clip_count(plan, clip_frames: int) -> int:
    """The clip layers that writing frame_plan `plan` in clips of `clip_frames` makes."""
    return sum(math.ceil(frames / clip_frames) for _, frames, _ in plan)


def frame_plan_bytes(plan) -> int:
    return sum(frames * _row_bytes(anim, names) for anim, frames, names in plan)


def resampled_bytes(anim_file: AnimationFile, fps: float) -> int:
    """Bytes of resampled time samples that resampling `anim_file` to `fps` produces."""
    return frame_plan_bytes(frame_plan(anim_file, fps))


def auto_clip_frames(anim_file: AnimationFile, fps: float, plan=None) -> int:
    """0 (one layer) below AUTO_CLIP_BYTES of output, else frames for clips of ~CLIP_BYTES;
    `plan` is frame_plan(anim_file, fps) where the caller has it."""
    plan = frame_plan(anim_file, fps) if plan is None else plan
    if frame_plan_bytes(plan) <= AUTO_CLIP_BYTES:
        return 0
    row = max(_row_bytes(anim, names) for anim, _, names in plan)
    return max(2, CLIP_BYTES // max(row, 1))


def _value_chunk(track, times: np.ndarray, method: str, device, out: np.ndarray) -> np.ndarray:
    """sample_values over the keys that `times` (sorted) need, into `out`, bit for bit the
    values the whole track gives: the segments' two keys and their neighbours, for the
    cubic's slopes."""
    kt, values = track.times, track.sampled_values
    lo = max(0, int(np.searchsorted(kt, times[0], "right")) - 2)
    hi = min(kt.size, int(np.searchsorted(kt, times[-1], "right")) + 2)
    direct = values.dtype == out.dtype  # halves are sampled as USD samples them, then widened into `out`
    got = wq.sample_values(values[lo:hi], kt[lo:hi], times, method=method, device=device, check_finite=False,
                           out=out if direct else None)
    if not direct:
        out[...] = got
    return out


def _chunks(anim, times, names, *, clip_frames: int, method: str, device, take):
    """(start, stop, buffers, values, seam) for consecutive chunks of frames, sampled into
    `take()`'s ChunkBuffers (usd_io.clip_writers): values {name: (stop - start, N, C)},
    and the seam, frame `stop` (the next chunk's first), as the whole job computes it
    (same kernels, same SLERP form: the same bits); None for the last."""
    import warp as wp

    bounds = [(a, min(a + clip_frames, times.size)) for a in range(0, times.size, clip_frames)]
    sampler, streamed, plan = None, iter(()), None
    if "rotations" in names:
        sampler = wq.Sampler(anim.tracks["rotations"].values, anim.tracks["rotations"].times, method=method,
                             device=device, check_keys=False)  # the reader checked and normalised every key
        # the job's plan, its frames sampled once, as the single layer plans its one call
        # (usd_io.resample): the same kernels, the same bits
        plan = sampler.plan(times.size, single_use=True)
        if sampler.device.is_cuda:  # device buffers, their copies back overlapping the next chunk
            streamed = sampler.iter_chunks(times, chunk_frames=clip_frames)
    value_method = wq.VALUE_METHOD_FOR[method]

    def rotations_into(at: np.ndarray, block: np.ndarray):
        if sampler.device.is_cuda:
            block[...] = sampler.sample_device(wp.array(at, dtype=wp.float64, device=sampler.device),
                                               plan=plan).numpy().view(np.float32)
            return
        sampler.sample_device(wp.array(at, dtype=wp.float64, device="cpu"),
                              wp.array(block, dtype=wp.quatf, device="cpu", copy=False), plan=plan)

    for a, b in bounds:
        buffers = take()
        values, seam = {}, ({} if b < times.size else None)
        for n in names:
            width = anim.tracks[n].values.shape[1:]
            values[n] = block = buffers.array(n, (b - a,) + width, np.float32)
            if n == "rotations" and sampler.device.is_cuda:
                block[...] = next(streamed)[2]  # the same bounds (chunk_frames=clip_frames)
            elif n == "rotations":
                rotations_into(times[a:b], block)
            else:
                _value_chunk(anim.tracks[n], times[a:b], value_method, device, block)
            if seam is not None:
                seam[n] = edge = buffers.array(n, (1,) + width, np.float32, seam=True)
                if n == "rotations":
                    rotations_into(times[b : b + 1], edge)
                else:
                    _value_chunk(anim.tracks[n], times[b : b + 1], value_method, device, edge)
        yield a, b, buffers, values, seam


def write_clipped(anim_file: AnimationFile, output_path, *, fps: float, method: str = "slerp", device=None,
                  clip_frames: int, jobs: int = 1, progress=None,
                  stamp: dict | Callable[[], dict] | None = None) -> ClipSummary:
    """Resample `anim_file` to `fps` and write `output_path` with its samples in value clips.

    Parameters
    ----------
    clip_frames : int
        Frames per clip layer (at least 2).
    jobs : int
        Processes that write clip layers while the kernels sample the next chunks (1: the
        calling process writes each in turn); the output is the same bits either way.
    progress : callable, optional
        progress(clips_written, clips_total) after each clip.
    stamp : dict or callable, optional
        What made the output (usd_io.stamp), for the root layer's customLayerData; a function
        returning it (usd_io.stamp.begin_stamp) is called where the root layer is written.
    """
    dst = Path(output_path)
    ext = dst.suffix.lower().lstrip(".")
    if ext == "usdz":
        raise OutputError(f"{dst}: value clips cannot go into a .usdz package; write .usd, .usda or .usdc")
    if not (isinstance(clip_frames, int) and clip_frames >= 2):
        raise ValueError(f"clip_frames must be an integer of at least 2; got {clip_frames!r}")
    if not (isinstance(jobs, int) and jobs >= 1):
        raise ValueError(f"jobs must be a positive integer; got {jobs!r}")
    fmt = output_format(anim_file, dst)
    tcps = anim_file.time_codes_per_second
    plan = frame_plan(anim_file, fps)
    total = clip_count(plan, clip_frames)
    parent = dst.parent if str(dst.parent) else Path(".")
    clip_name = f"{dst.stem}.clips-{time.time_ns():x}"
    written = 0

    def wrote(count):
        if progress is not None:
            progress(count, total)

    with atomic_output(dst) as tmp_dir, contextlib.ExitStack() as writers:
        pool = None
        chunk_bytes = max((_row_bytes(anim, names) * (clip_frames + 1) + 128 * len(names) for anim, _, names in plan),
                          default=1)  # a chunk and its seam, each array padded to 64 bytes
        if jobs > 1 and total > 1:
            pool = writers.enter_context(ClipWriterPool(min(jobs, total), chunk_bytes, progress=wrote))
            take = pool.take
        else:
            take = local_buffers(chunk_bytes).new
        clip_dir = tmp_dir / clip_name
        clip_dir.mkdir()
        layer = copy_root_layer(anim_file, fmt)
        reanchor_asset_paths(layer, anim_file.path, parent)  # before our clip paths go in
        manifest = Sdf.Layer.CreateNew(str(clip_dir / "manifest.usda"))
        clip_sets = []
        for index, (anim, _, names) in enumerate(plan):
            times = output_sample_times(*anim.key_range(), tcps, fps)
            type_names = anim.type_names(names)
            ensure_attribute_specs(manifest, anim.path, type_names)
            assets, active = [], []
            chunks = _chunks(anim, times, names, clip_frames=clip_frames, method=method, device=device, take=take)
            for a, b, buffers, values, seam in chunks:
                path = clip_dir / f"{index:03d}_{len(assets):05d}.usdc"
                seam_time = None if seam is None else float(times[b])
                if pool is None:
                    write_clip(path, anim.path, type_names, times[a:b], values,
                               None if seam is None else (seam_time, seam))
                    wrote(written + 1)
                else:
                    pool.submit(buffers, path, anim.path, type_names, times[a:b], seam_time)
                assets.append(f"./{clip_name}/{path.name}")
                active.append((float(times[a]), float(len(active))))
                written += 1
            clip_sets.append((anim, names, assets, active, (float(times[0]), float(times[-1]))))
        if pool is not None:
            pool.drain()
        if not manifest.Save():
            raise OutputError(f"{dst}: USD could not write the clips' manifest; nothing was written")
        for anim, names, _, _, _ in clip_sets:
            ensure_attribute_specs(layer, anim.path, anim.type_names(names))
        with Sdf.ChangeBlock():
            for anim, names, assets, active, (t0, t1) in clip_sets:
                prim_spec = layer.GetPrimAtPath(anim.path)
                for n in names:  # the root layer's own samples would be stronger than the clips
                    layer.GetAttributeAtPath(anim.path.AppendProperty(n)).ClearInfo("timeSamples")
                prim_spec.ClearInfo("clipSets")
                prim_spec.SetInfo("clips", {"default": {
                    "assetPaths": Sdf.AssetPathArray(assets),
                    "primPath": str(anim.path),
                    "active": Vt.Vec2dArray(active),
                    "times": Vt.Vec2dArray([(t0, t0), (t1, t1)]),
                    "manifestAssetPath": Sdf.AssetPath(f"./{clip_name}/manifest.usda"),
                }})
            pin_timing(layer, anim_file, fps, max((c[4][1] for c in clip_sets), default=None))
            stamp_layer(layer, stamp)
        tmp_out = tmp_dir / ("out." + (ext or fmt))
        export_layer(layer, tmp_out, fmt, dst)
        # clips first, the root layer last (the moment the new output exists), then the old
        # clips; under a lock of the folder, so that a concurrent write of the same OUTPUT
        # cannot remove these clips between the two renames
        with _folder_lock(parent):
            os.replace(clip_dir, parent / clip_name)
            os.replace(tmp_out, dst)
            for stale in os.listdir(parent):
                if stale.startswith(f"{dst.stem}.clips-") and stale != clip_name and (parent / stale).is_dir():
                    shutil.rmtree(parent / stale, ignore_errors=True)
    return ClipSummary(
        animations=len(plan), joints=sum(a.joint_count for a, _, _ in plan),
        frames=max((frames for _, frames, _ in plan), default=0), clips=written,
        samples=sum(frames * a.joint_count for a, frames, _ in plan), clip_dir=parent / clip_name,
    )


@contextlib.contextmanager
def _folder_lock(folder: Path):
    """An exclusive advisory lock (flock) on the folder itself, where the system has one."""
    try:
        import fcntl
    except ImportError:  # no flock (Windows): the renames alone
        yield
        return
    fd = os.open(folder, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # releases the lock


def parse_clip_frames(value) -> int | str:
    """"auto", or an integer: 0 for one layer, else frames per clip (at least 2)."""
    if value in (None, "auto"):
        return "auto"
    try:
        frames = int(value)
    except (TypeError, ValueError):
        raise ValueError(f"clip_frames must be auto, 0 or a number of frames of at least 2; got {value!r}") from None
    if frames < 0 or frames == 1:
        raise ValueError(f"clip_frames must be auto, 0 or a number of frames of at least 2; got {value!r}")
    return frames
