"""Resampling whole animations: the output time rule and batched kernel launches."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

import warpquat as wq

from .reader import Animation, AnimationFile

#: a grid point within this fraction of a step of t1 counts as t1 (time codes are doubles
#: computed as t0 + k * step, whose rounding is far below it)
_GRID_SLACK = 1e-9


def output_frame_count(t0: float, t1: float, time_codes_per_second: float, fps: float) -> int:
    """How many samples :func:`output_sample_times` returns, without making them."""
    if not (math.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a positive number; got {fps}")
    steps = (t1 - t0) / (time_codes_per_second / fps)
    if not math.isfinite(steps):
        raise ValueError(f"fps {fps:g} gives more samples than can be counted over time codes {t0:g}..{t1:g}")
    # the first grid point at or after t1, so that the last key (which USD holds past t1) is reached
    return int(math.ceil(steps - _GRID_SLACK * max(1.0, steps))) + 1


def output_sample_times(t0: float, t1: float, time_codes_per_second: float, fps: float) -> np.ndarray:
    """t0 + k * (time_codes_per_second / fps) for k = 0, 1, ... up to the first at or after t1.

    The last sample lies at t1 or up to one output frame past it, where USD holds the last
    key: the resampled clip always ends on the input's final pose.
    """
    count = output_frame_count(t0, t1, time_codes_per_second, fps)
    return t0 + (time_codes_per_second / fps) * np.arange(count, dtype=np.float64)


def keys_for_resampling(*, fps: float, method: wq.sampling.Method = "slerp"):
    """The reader's key selection (reader.KeySelection) for :func:`resample_file` at `fps`
    with `method`: the keys its samples read (warpquat.keys_read), the same samples bit for
    bit, so that retiming 120 fps keys to 24 reads and checks a fifth of them. For "bezier",
    whose hemisphere alignment along all keys sets its samples' signs, only where every
    sample lands on a key (its copy: warpquat.oneshot.keys_copied), else every key."""

    def select(key_times: np.ndarray, span: tuple[float, float], time_codes_per_second: float):
        try:
            frames = output_frame_count(span[0], span[1], time_codes_per_second, fps)
        except (ValueError, OverflowError):
            return None  # the resampling names the rate
        if frames > key_times.size:  # denser than the keys: few or none left unread
            return None
        times = output_sample_times(span[0], span[1], time_codes_per_second, fps)
        if method == "bezier":
            from warpquat.oneshot import keys_copied  # here: the module imports Warp

            copied = keys_copied(key_times, times)
            rows = None if copied is None else np.unique(copied)
        else:
            rows = wq.keys_read(key_times, times, method)
        return None if rows is None or rows.size == key_times.size else rows

    return select


@dataclass
class ResampledAnimation:
    animation: Animation
    sample_times: np.ndarray
    #: name -> (F, N, C) values for every track that was resampled (two keys or more)
    tracks: dict[str, np.ndarray] = field(default_factory=dict)


def _group_key(times: np.ndarray, sample_times: np.ndarray) -> tuple:
    return times.tobytes(), sample_times.tobytes()


def resample_file(
    anim_file: AnimationFile,
    *,
    fps: float,
    method: wq.sampling.Method = "slerp",
    device=None,
) -> list[ResampledAnimation]:
    """Resample every animation of `anim_file` to `fps`.

    Rotations use `method`; translations, scales and blend shape weights go linear for
    lerp/nlerp/slerp, held for held, and C1 cubic for bezier. Tracks with fewer than two
    keys are left as they are. Tracks that share key times and sample times (across
    joints and animations) go through the kernels in one launch.
    """
    from warpquat.oneshot import keys_copied  # here: the module imports Warp

    results = []
    rotation_groups: dict[tuple[bytes, bytes], list[tuple[ResampledAnimation, np.ndarray, np.ndarray]]] = {}
    value_groups: dict[tuple[bytes, bytes], list[tuple[ResampledAnimation, str, np.ndarray, np.ndarray]]] = {}
    for anim in anim_file.animations:
        span = anim.key_range()
        if span is None:
            results.append(ResampledAnimation(anim, np.empty(0)))
            continue
        times = output_sample_times(span[0], span[1], anim_file.time_codes_per_second, fps)
        res = ResampledAnimation(anim, times)
        results.append(res)
        for name, track in anim.tracks.items():
            if track.key_count < 2:
                continue
            key = _group_key(track.times, times)
            if name == "rotations":
                rotation_groups.setdefault(key, []).append((res, track.times, track.values))
            else:  # grouped by channel count and precision too (a launch loops over a vector's channels)
                values = track.sampled_values
                value_groups.setdefault(key + (values.shape[2], values.dtype.str), []).append(
                    (res, name, track.times, values)
                )
    for members in rotation_groups.values():
        # all joints side by side (one member, the usual case, needs no copy)
        keys = members[0][2] if len(members) == 1 else np.concatenate([m[2] for m in members], axis=1)
        # the reader has checked every key and normalised those off unit length. One-shot:
        # only the keys the samples read are prepared; the Bezier over every key, its one use
        # planned as value clips' chunks plan theirs (usd_io.clips), so that its hemisphere
        # signs are theirs, bit for bit (under 0.7 frames a key it makes its handles where it
        # samples, each segment aligned to its first key, no tables)
        times = members[0][0].sample_times
        copied = keys_copied(members[0][1], times) if method == "bezier" else None
        if copied is not None:  # every sample on a key: the Bezier passes through them, its copies
            out = keys[copied]
        elif method == "bezier":
            out = wq.Sampler(keys, members[0][1], method=method, device=device, check_keys=False)(times,
                                                                                                 single_use=True)
        else:
            out = wq.sample(keys, members[0][1], times, method=method, device=device, check_keys=False)
        start = 0
        for res, _, values in members:
            width = values.shape[1]
            res.tracks["rotations"] = out[:, start : start + width]
            start += width
    value_method = wq.VALUE_METHOD_FOR[method]
    for members in value_groups.values():
        values = members[0][3] if len(members) == 1 else np.concatenate([m[3] for m in members], axis=1)
        copied = keys_copied(members[0][2], members[0][0].sample_times) if method == "bezier" else None
        if copied is not None:  # as for its rotations
            out = values[copied]
        else:
            out = wq.sample_values(values, members[0][2], members[0][0].sample_times, method=value_method,
                                   device=device, check_finite=False)  # the reader has checked every value
        start = 0
        for res, name, _, values in members:
            res.tracks[name] = out[:, start : start + values.shape[1]]
            start += values.shape[1]
    return results
