"""Key reduction: the fewest keys whose interpolation stays within a bound of the original.

Each attribute (rotations, translations, scales) keeps its own subset of its key times,
shared by all its joints, as UsdSkel stores them; between kept keys the curve is what USD
shows (shortest-path SLERP for rotations, linear for the others), held past the ends. The
error is measured at every time of the input (the union of the attributes' key times),
on the device:

- with skeletons (:class:`~warpquat.kinematics.Rig`): ACL's error, the largest distance
  between the input's and the output's virtual vertices, each joint's world origin and
  the points `shell` along its three world axes, over joints and skeletons;
- without: the joint-local error, the rotation's angle against `max_angle` and the
  translation's distance (and `shell` times the scale's change) against `max_error`.

The search (:func:`reduce_keys`): per attribute, with the others exact, Ramer-Douglas-Peucker
refinement, every segment over the bound split at once at its worst time; then, all
attributes together, the segments still over it split (each time in the attribute whose
own error there is largest); then removal passes, which drop every other kept key at once
wherever the error stays within the bound, until none can go.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import warp as wp

from ._host import _over_frame_ranges, resolve_device
from ._kernels import fk as fk_k
from .kinematics import Rig, _threads
from .oneshot import sample
from .values import sample_values

#: the attributes reduced, in the order they are searched
ATTRIBUTES = ("rotations", "translations", "scales")
#: the search aims this far inside the bound, so that float rounding between its own
#: evaluation and USD's cannot carry a time over it
BOUND_MARGIN = 1e-3


@dataclass(frozen=True)
class ReducedKeys:
    """What :func:`reduce_keys` kept, and the error it measured for that choice.

    kept maps each attribute to the indices of its kept keys (into its key times);
    max_error is in the bound's units (stage units, or for the joint-local error the
    fraction of the bound); joint_error is the worst per joint (skeleton joints of every
    rig side by side, or the animation's joints without rigs); error_times is the worst
    per input time.
    """

    kept: dict[str, np.ndarray]
    key_counts: dict[str, int]
    max_error: float
    joint_error: np.ndarray
    error_times: np.ndarray
    evaluations: int = 0
    frames_evaluated: int = 0

    def describe(self) -> str:
        parts = ", ".join(f"{n} {self.kept[n].size}/{self.key_counts[n]}" for n in self.kept)
        return f"kept {parts}; max error {self.max_error:.4g}"


@dataclass
class _Track:
    name: str
    times: np.ndarray
    values: np.ndarray  # (K, A, C) float32
    at_frames: np.ndarray  # (F, A, C): the input at every evaluation time
    kept: np.ndarray = field(default_factory=lambda: np.empty(0, dtype=np.int64))

    @property
    def reducible(self) -> bool:
        return self.times.size > 1


def _interpolate(name: str, times: np.ndarray, values: np.ndarray, at: np.ndarray, device) -> np.ndarray:
    if times.size == 1 or at.size == 0:
        return np.broadcast_to(values[:1], (at.size,) + values.shape[1:]).astype(np.float32)
    if name == "rotations":
        return sample(values, times, at, method="slerp", device=device, check_keys=False)
    return sample_values(values, times, at, method="linear", device=device, check_finite=False)


class _Evaluator:
    """The error of a choice of kept keys at a set of evaluation times, normalised so that
    1 is the bound."""

    def __init__(self, tracks: dict[str, _Track], frame_times: np.ndarray, animated: int, rigs: Sequence[Rig],
                 *, max_error: float, shell: float, max_angle: float, device):
        self.tracks, self.frame_times, self.rigs, self.device = tracks, frame_times, list(rigs), device
        self.animated, self.max_error, self.shell, self.max_angle = animated, max_error, shell, max_angle
        self.evaluations = self.frames_evaluated = 0
        frames = frame_times.size
        full = self._locals(np.arange(frames), {})
        if self.rigs:
            from .kinematics import world_transforms

            self.truth = []
            for rig in self.rigs:
                wc, wt = world_transforms(rig, *full)
                points = wp.empty((frames, rig.joint_count, 4), dtype=wp.vec3f, device=device)
                wp.launch(fk_k.shell_points, dim=(frames, rig.joint_count), inputs=[wc, wt, wp.float64(shell), points],
                          device=device)
                self.truth.append(points)
            self.scratch = [(wp.empty((frames, r.joint_count), dtype=wp.mat33d, device=device),
                             wp.empty((frames, r.joint_count), dtype=wp.vec3d, device=device)) for r in self.rigs]
        else:
            self.truth = list(full)

    def _locals(self, frames: np.ndarray, kept: Mapping[str, np.ndarray]):
        """(rotations, translations, scales) device arrays at `frames`: each track's kept keys
        interpolated, the input where `kept` has no entry."""
        out = []
        for name, channels, fill in (("rotations", 4, None), ("translations", 3, 0.0), ("scales", 3, 1.0)):
            track = self.tracks.get(name)
            if track is None:
                if fill is None:  # rotations are required
                    raise ValueError("rotations are required")
                arr = np.full((frames.size, self.animated, channels), fill, dtype=np.float32)
            elif name in kept:
                k = kept[name]
                arr = _interpolate(name, track.times[k], track.values[k], self.frame_times[frames], self.device)
            else:
                arr = track.at_frames[frames]
            dtype = wp.quatf if channels == 4 else wp.vec3f
            out.append(wp.array(np.ascontiguousarray(arr, dtype=np.float32), dtype=dtype, device=self.device))
        return out

    def errors(self, frames: np.ndarray, kept: Mapping[str, np.ndarray]) -> np.ndarray:
        """(n, joints) errors as fractions of the bound at evaluation times `frames`."""
        self.evaluations += 1
        self.frames_evaluated += frames.size
        n = frames.size
        if n == 0:
            return np.zeros((0, sum(r.joint_count for r in self.rigs) or self.animated), dtype=np.float32)
        rot, tr, sc = self._locals(frames, kept)
        index = wp.array(frames.astype(np.int32), dtype=wp.int32, device=self.device)
        dev = self.device
        if not self.rigs:
            err = wp.empty((n, self.animated), dtype=wp.float32, device=dev)
            wp.launch(fk_k.local_error, dim=(n, self.animated), device=dev,
                      inputs=[rot, tr, sc, index, *self.truth, wp.float64(self.max_angle), wp.float64(self.max_error),
                              wp.float64(self.shell), err])
            return err.numpy()
        parts = []
        for rig, truth, (wc, wt) in zip(self.rigs, self.truth, self.scratch):
            err = wp.empty((n, rig.joint_count), dtype=wp.float32, device=dev)

            def launch(r, t, s, idx, c, w, e, rig=rig, truth=truth):
                wp.launch(fk_k.shell_error, dim=r.shape[0], device=dev,
                          inputs=[r, t, s, idx, rig.source, rig.parent, rig.rest_c, rig.rest_t, rig.root_c,
                                  rig.root_t, truth, wp.float64(self.shell), c, w, e])

            _over_frame_ranges(launch, n, rig.joint_count * 8, _threads(dev), rot, tr, sc, index, wc[:n], wt[:n], err)
            parts.append(err.numpy())
        out = np.concatenate(parts, axis=1) if len(parts) > 1 else parts[0]
        return out / np.float32(self.max_error)


def _group_worst(groups: np.ndarray, values: np.ndarray):
    """For non-decreasing group ids: (group ids, their largest value, the position of its
    first occurrence)."""
    starts = np.flatnonzero(np.r_[True, groups[1:] != groups[:-1]])
    worst = np.maximum.reduceat(values, starts)
    sizes = np.diff(np.r_[starts, values.size])
    at = np.flatnonzero(values == np.repeat(worst, sizes))
    first = np.unique(np.searchsorted(starts, at, side="right") - 1, return_index=True)[1]
    return groups[starts], worst, at[first]


def _segment_of(track: _Track, kept: np.ndarray, at_times: np.ndarray) -> np.ndarray:
    return np.searchsorted(track.times[kept], at_times, side="right") - 1


def _interior_frames(frame_times: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Evaluation frames strictly between lo[i] and hi[i] for some i (sorted, unique)."""
    a = np.searchsorted(frame_times, lo, side="right")
    b = np.searchsorted(frame_times, hi, side="left")
    counts = np.maximum(b - a, 0)
    if not counts.sum():
        return np.empty(0, dtype=np.int64)
    starts = np.repeat(a - np.cumsum(np.r_[0, counts[:-1]]), counts)
    return np.unique(starts + np.arange(counts.sum()))


def _nearest_interior(times: np.ndarray, lo: int, hi: int, t: float) -> int | None:
    """The key index strictly between lo and hi nearest to time t, None if none."""
    if hi - lo < 2:
        return None
    i = int(np.clip(np.searchsorted(times, t), lo + 1, hi - 1))
    if i - 1 > lo and abs(times[i - 1] - t) < abs(times[i] - t):
        i -= 1
    return i


def _split(track: _Track, kept: np.ndarray, frame_times, frames, worst_value, bound) -> tuple[np.ndarray, list]:
    """Split every segment of `kept` whose worst frame is over `bound` at a key nearest that
    frame; returns the new kept indices and the segments (lo, hi) made."""
    seg = _segment_of(track, kept, frame_times[frames])
    ids, worst, at = _group_worst(seg, worst_value)
    added, made = [], []
    for s, w, a in zip(ids, worst, at):
        if w <= bound or s < 0 or s >= kept.size - 1:
            continue
        lo, hi = int(kept[s]), int(kept[s + 1])
        k = _nearest_interior(track.times, lo, hi, frame_times[frames[a]])
        if k is not None:
            added.append(k)
            made += [(lo, k), (k, hi)]
    if not added:
        return kept, []
    return np.union1d(kept, np.array(added, dtype=np.int64)), made


def reduce_keys(tracks: Mapping[str, tuple], *, rigs: Sequence[Rig] = (), max_error: float, shell: float,
                max_angle: float = math.radians(0.01), device=None) -> ReducedKeys:
    """The fewest keys per attribute whose interpolation stays within the bound at every
    input time.

    Parameters
    ----------
    tracks : mapping of name -> (times, values)
        "rotations" (K, A, 4) (x, y, z, w) and optionally "translations" and "scales"
        (K, A, 3), each with its own strictly increasing times (K,). times None: a value
        (1, A, C) that holds at every time (an attribute with only a default), never reduced.
    rigs : sequence of Rig, keyword-only
        The skeletons the animation drives (:func:`warpquat.kinematics.make_rig`), whose
        root_transforms are one, or one per evaluation time (:func:`evaluation_times`).
        None: the joint-local error.
    max_error : float, keyword-only
        The bound on the world-space distance (stage units); without rigs, on a joint's
        translation.
    shell : float, keyword-only
        Distance of the virtual vertices from each joint, along its axes (stage units).
    max_angle : float, keyword-only
        Without rigs, the bound on a joint's rotation, in radians.

    Returns
    -------
    ReducedKeys
    """
    for name, value in (("max_error", max_error), ("shell", shell), ("max_angle", max_angle)):
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a positive finite number; got {value!r}")
    unknown = sorted(set(tracks) - set(ATTRIBUTES))
    if unknown:
        raise ValueError(f"tracks may hold {', '.join(ATTRIBUTES)}; got {', '.join(unknown)}")
    if "rotations" not in tracks:
        raise ValueError("tracks must hold rotations")
    dev = resolve_device(device)
    frame_times = evaluation_times(tracks)
    animated = np.asarray(tracks["rotations"][1]).shape[1]
    prepared: dict[str, _Track] = {}
    for name in ATTRIBUTES:
        if name not in tracks:
            continue
        times, values = tracks[name]
        values = np.ascontiguousarray(values, dtype=np.float32)
        if values.ndim != 3 or values.shape[1] != animated:
            raise ValueError(f"{name} must have shape (K, {animated}, C); got shape {values.shape}")
        times = np.zeros(1) if times is None else np.asarray(times, dtype=np.float64)
        if times.shape != values.shape[:1]:
            raise ValueError(f"{name}: {times.size} times for {values.shape[0]} keys")
        at = _interpolate(name, times, values, frame_times, dev)
        prepared[name] = _Track(name, times, values, np.ascontiguousarray(at, dtype=np.float32),
                                kept=np.arange(times.size))
    for rig in rigs:
        if rig.animated_count != animated:
            raise ValueError(f"a rig drives {rig.animated_count} animated joints; the tracks have {animated}")
        if rig.root_c.shape[0] not in (1, frame_times.size):
            raise ValueError(f"a rig has {rig.root_c.shape[0]} root transforms; expected 1 or {frame_times.size}")
    ev = _Evaluator(prepared, frame_times, animated, rigs, max_error=max_error, shell=shell, max_angle=max_angle,
                    device=dev)
    bound = 1.0 - BOUND_MARGIN
    reducible = [t for t in prepared.values() if t.reducible and tracks[t.name][0] is not None]
    isolated = {t.name: np.zeros(frame_times.size, dtype=np.float32) for t in reducible}

    # 1. per attribute, the others exact: every segment over the bound split at once
    for track in reducible:
        kept = np.array([0, track.times.size - 1])
        segments = [(0, track.times.size - 1)]
        while segments:
            lo = track.times[[s[0] for s in segments]]
            hi = track.times[[s[1] for s in segments]]
            frames = _interior_frames(frame_times, lo, hi)
            if not frames.size:
                break
            worst = ev.errors(frames, {track.name: kept}).max(axis=1)
            isolated[track.name][frames] = worst
            kept, segments = _split(track, kept, frame_times, frames, worst, bound)
        track.kept = kept

    # 2. all attributes together: split where the combination is over the bound, each time
    # in the attribute whose own error there is largest
    every = np.arange(frame_times.size)
    while reducible:
        worst = ev.errors(every, {t.name: t.kept for t in reducible}).max(axis=1)
        over = np.flatnonzero(worst > bound)
        if not over.size:
            break
        changed = False
        blame = np.stack([isolated[t.name][over] for t in reducible])
        order = np.argsort(-blame, axis=0)
        for rank in range(len(reducible)):
            for track_index, track in enumerate(reducible):
                frames = over[order[rank] == track_index]
                if not frames.size:
                    continue
                kept, made = _split(track, track.kept, frame_times, frames, worst[frames], bound)
                if made:
                    track.kept, changed = kept, True
            if changed:
                break
        if not changed:
            break  # every key is kept around the times over: float rounding, reported below

    # 3. removal: every other kept key at once, kept out wherever the error stays within it
    for _ in range(4):
        removed = 0
        for track in reducible:
            for parity in (0, 1):
                removed += _remove_pass(ev, reducible, track, parity, frame_times, bound)
        if not removed:
            break

    final = ev.errors(every, {t.name: t.kept for t in reducible})
    scale = max_error if rigs else 1.0
    return ReducedKeys(
        kept={t.name: t.kept.copy() for t in prepared.values() if tracks[t.name][0] is not None},
        key_counts={t.name: t.times.size for t in prepared.values() if tracks[t.name][0] is not None},
        max_error=float(final.max(initial=0.0)) * scale,
        joint_error=final.max(axis=0, initial=0.0) * scale if final.size else np.zeros(final.shape[1]),
        error_times=final.max(axis=1) * scale,
        evaluations=ev.evaluations,
        frames_evaluated=ev.frames_evaluated,
    )


def _remove_pass(ev: _Evaluator, reducible, track: _Track, parity: int, frame_times, bound) -> int:
    kept = track.kept
    if kept.size < 2:
        return 0
    positions = np.arange(parity, kept.size, 2)
    times = track.times[kept]
    lo = np.where(positions > 0, times[np.maximum(positions - 1, 0)], -np.inf)
    hi = np.where(positions < kept.size - 1, times[np.minimum(positions + 1, kept.size - 1)], np.inf)
    trial = np.delete(kept, positions)  # never empty: kept has two keys or more
    frames = _interior_frames(frame_times, lo, hi)
    state = {t.name: t.kept for t in reducible}
    state[track.name] = trial
    worst = ev.errors(frames, state).max(axis=1) if frames.size else np.zeros(0, dtype=np.float32)
    # each frame lies in the span of one candidate (spans of every other key do not overlap)
    owner = np.searchsorted(lo, frame_times[frames], side="right") - 1
    bad = np.zeros(positions.size, dtype=bool)
    np.logical_or.at(bad, owner[worst > bound], True)
    drop = positions[~bad]
    track.kept = np.delete(kept, drop)
    return int(drop.size)


def evaluation_times(tracks: Mapping[str, tuple]) -> np.ndarray:
    """The times at which :func:`reduce_keys` measures the error: the union of the tracks'
    key times (float64, sorted)."""
    sampled = [np.asarray(t, dtype=np.float64) for t, _ in tracks.values() if t is not None]
    return np.unique(np.concatenate(sampled)) if sampled else np.zeros(1)
