"""Read -> check -> resample -> write: the one pipeline behind `warpquat resample` and `batch`."""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass
from pathlib import Path

from .clip_writers import available_cores
from .clips import auto_clip_frames, clip_count, frame_plan, frame_plan_bytes, parse_clip_frames, write_clipped
from .errors import OutputError
from .reader import AnimationFile
from .resample import resample_file
from .stamp import begin_stamp
from .writer import output_format, write_resampled

#: bytes of memory a one-layer write holds per byte of samples: the kernels' output and
#: the layer's own copy of it
LAYER_MEMORY_FACTOR = 2
#: bytes on disk per byte of samples: crate files store the floats as they are, text
#: writes each float32 as up to 12 characters and a separator
DISK_FACTOR = {"usdc": 1.0, "usdz": 1.0, "usda": 3.5}


@dataclass(frozen=True)
class WritePlan:
    """What a resample will write, decided before any work: print it, test it."""

    frames: int  # the most output frames of any animation
    joints: int  # over every animation
    sample_bytes: int  # resampled time samples, float32
    clip_frames: int  # 0: one layer; else frames per value clip
    disk_bytes: int  # estimated size of the output on disk
    memory_bytes: int  # estimated memory the write holds at once
    writers: int = 1  # processes writing value clips at once (1: this process, in turn)

    def describe(self) -> str:
        layout = f"value clips of {_count(self.clip_frames)} frames" if self.clip_frames else "one layer"
        if self.writers > 1:
            layout += f", {self.writers} writers"
        return (f"{_count(self.frames)} frames x {self.joints} joints, {human_bytes(self.sample_bytes)} of samples "
                f"({layout})")


def _count(n: int) -> str:
    return f"{n}" if n < 10**12 else f"{float(n):.3g}"


def human_bytes(count: float) -> str:
    """1536 -> '1.5 KiB'; past PiB in PiB with three digits."""
    count = float(count)
    for unit in ("bytes", "KiB", "MiB", "GiB", "TiB"):
        if count < 1024:
            return f"{count:.0f} {unit}" if unit == "bytes" else f"{count:.1f} {unit}"
        count /= 1024
    return f"{count / 1024:.3g} PiB"


def available_memory() -> int | None:
    """Bytes of memory available to a new allocation (MemAvailable), None if unknown."""
    try:
        with open("/proc/meminfo", "rb") as fh:  # one read, not a line at a time: a call a file in a batch
            text = fh.read()
        at = text.find(b"MemAvailable:")
        if at >= 0:
            return int(text[at:].split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def plan_write(anim_file: AnimationFile, output_path, *, fps: float, clip_frames="auto", jobs=1) -> WritePlan:
    """The write's size and layout, from frame counts alone (nothing is allocated).

    jobs : int or "auto"
        Value clips: processes that write clips at once (usd_io.clip_writers). "auto" takes
        one per core this process may use, as many as the available memory holds (each
        writer holds a clip's layer, and the shared slots one clip each, plus one); an
        integer is taken as asked, and check_fits refuses it where it cannot fit.
    """
    dst = Path(output_path)
    clip_frames = parse_clip_frames(clip_frames)
    if jobs != "auto" and not (isinstance(jobs, int) and jobs >= 1):
        raise ValueError(f"jobs must be auto or a positive integer; got {jobs!r}")
    plan = frame_plan(anim_file, fps)
    sample_bytes = frame_plan_bytes(plan)
    if clip_frames == "auto":
        clip_frames = auto_clip_frames(anim_file, fps, plan)
        if clip_frames and dst.suffix.lower() == ".usdz":
            clip_frames = 0  # a package holds one layer: the user asked for .usdz
    fmt = "usdz" if dst.suffix.lower() == ".usdz" else output_format(anim_file, dst)
    writers = 1
    if clip_frames:  # the clips are crate files whatever OUTPUT's format; one clip in memory a writer
        row = max((sample_bytes // max(frames, 1) for _, frames, _ in plan), default=0)
        clip = row * (clip_frames + 1)
        clips = clip_count(plan, clip_frames)
        writers = max(1, min(available_cores() if jobs == "auto" else jobs, clips))

        def memory_for(count: int) -> int:  # count == 1: a buffer and its layer, in this process
            return LAYER_MEMORY_FACTOR * clip if count == 1 else (2 * count + 1) * clip

        free = available_memory()
        while jobs == "auto" and writers > 1 and free is not None and memory_for(writers) > free:
            writers -= 1
        disk, memory = sample_bytes, memory_for(writers)
    else:
        disk, memory = DISK_FACTOR[fmt] * sample_bytes, LAYER_MEMORY_FACTOR * sample_bytes
    return WritePlan(frames=max((frames for _, frames, _ in plan), default=0),
                     joints=sum(a.joint_count for a, _, _ in plan), sample_bytes=sample_bytes,
                     clip_frames=clip_frames, disk_bytes=int(disk), memory_bytes=int(memory), writers=writers)


def check_fits(write: WritePlan, output_path) -> None:
    """Refuse, before any work, a write that cannot fit the free disk at OUTPUT's folder or
    (one layer) the available memory; the message gives the estimate."""
    dst = Path(output_path)
    parent = dst.parent if str(dst.parent) else Path(".")
    free = shutil.disk_usage(parent).free
    if write.disk_bytes > free:
        raise OutputError(f"{dst}: the output would hold {write.describe()}, about {human_bytes(write.disk_bytes)} on "
                          f"disk, and {parent} has {human_bytes(free)} free; nothing was written (lower the fps?)")
    memory = available_memory()
    if memory is not None and write.memory_bytes > memory:
        hint = "a smaller clip_frames" if write.clip_frames else "clip_frames auto or N (value clips)"
        if write.writers > 1:
            hint = "fewer jobs, or " + hint
        raise OutputError(f"{dst}: the output would hold {write.describe()}, and writing it needs about "
                          f"{human_bytes(write.memory_bytes)} of memory, {human_bytes(memory)} available; nothing "
                          f"was written (lower the fps, or use {hint})")


def resample_and_write(anim_file: AnimationFile, output_path, *, fps: float, method: str = "slerp", device=None,
                       clip_frames="auto", jobs=1, progress=None, stamp: bool = True) -> dict:
    """Resample and write, as one layer or (huge output, or clip_frames > 0) as value clips.

    The output's size is estimated first and the write refused where it cannot fit
    (:func:`check_fits`). With `stamp`, the root layer records what made it
    (usd_io.stamp), so that batch reruns know whether it is current. `jobs` (an integer or
    "auto", as for :func:`plan_write`) processes write value clips (usd_io.clip_writers);
    one layer is always written by this process.

    Returns a summary: animations, joints, frames, samples, clips (0 for one layer), clip_dir,
    writers (the processes that wrote the clips; 1 for one layer).
    """
    write = plan_write(anim_file, output_path, fps=fps, clip_frames=clip_frames, jobs=jobs)
    check_fits(write, output_path)
    options = {"fps": fps, "method": method, "prim": anim_file.prim, "clip_frames": parse_clip_frames(clip_frames)}
    record = begin_stamp(anim_file.path, options) if stamp else None  # its digest waited for at the write
    if write.clip_frames:
        s = write_clipped(anim_file, output_path, fps=fps, method=method, device=device,
                          clip_frames=write.clip_frames, jobs=write.writers, progress=progress, stamp=record)
        return dict(animations=s.animations, joints=s.joints, frames=s.frames, samples=s.samples, clips=s.clips,
                    clip_dir=str(s.clip_dir), writers=write.writers)
    results = resample_file(anim_file, fps=fps, method=method, device=device)
    write_resampled(anim_file, results, output_path, fps=fps, stamp=record)
    return dict(animations=len(results), joints=sum(r.animation.joint_count for r in results),
                frames=max((r.sample_times.size for r in results), default=0),
                samples=sum(r.sample_times.size * r.animation.joint_count for r in results), clips=0, clip_dir="",
                writers=1)
