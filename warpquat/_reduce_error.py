"""The error of a choice of kept keys (reduce_keys' evaluator): the input's tracks and each
candidate's curves through USD's own interpolation, then FK of the skeletons' virtual vertices
(ACL's error) or the joint-local angle, as fractions of the bound, on the device."""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import warp as wp

from ._host import _in_parallel, _load_first, _to_device, new_array
from ._kernels import lazy
from .kinematics import Rig, _threads
from .values import (
    linear_values_on_device,
    rotations_as_usd,
    rotations_as_usd_on_device,
    sample_values,
)

fk_k = lazy("fk")


@dataclass
class _Track:
    name: str
    times: np.ndarray
    values: np.ndarray  # (K, A, C) float32
    at_frames: np.ndarray  # (F, A, C): the input at every evaluation time
    kept: np.ndarray = field(default_factory=lambda: np.empty(0, dtype=np.int64))
    half: bool = False  # halves (half3 scales): interpolated with USD's half arithmetic

    @property
    def reducible(self) -> bool:
        return self.times.size > 1


def _interpolate(name: str, times: np.ndarray, values: np.ndarray, at: np.ndarray, device, *,
                 half: bool = False) -> np.ndarray:
    """What USD shows of the keys (times, values) at times `at`, float32 (half: values
    that are halves, interpolated as USD interpolates halves)."""
    if times.size == 1 or at.size == 0:
        return np.broadcast_to(values[:1], (at.size,) + values.shape[1:]).astype(np.float32)
    if name == "rotations":  # GfSlerp's own arithmetic: the bits USD's Get returns
        return rotations_as_usd(values, times, at, device=device)
    keys = values.astype(np.float16) if half else values  # float16 in: USD's half arithmetic
    out = sample_values(keys, times, at, method="linear", device=device, check_finite=False)
    return out.astype(np.float32, copy=False)  # float32 values come back without a copy


def _bracketing(times: np.ndarray, kept: np.ndarray, at: np.ndarray) -> np.ndarray:
    """The entries of `kept` (sorted key indices into `times`) whose segments hold the
    times `at`: each time's kept key at or before it and the next (the first or last kept
    key outside their range), sorted and unique. Where most are needed, `kept` itself."""
    if kept.size <= 2 or 4 * at.size >= kept.size:
        return kept
    right = np.searchsorted(times[kept], at, side="right")
    return kept[np.unique(np.r_[np.maximum(right - 1, 0), np.minimum(right, kept.size - 1)])]


def _fk_scratch(rows: int, joints: int, device) -> tuple[wp.array, wp.array]:
    """fk_k.fk_frames' scratch for `rows` rows of `joints` joints: world rotation-scales
    and translations, float64."""
    return (wp.empty((rows, joints), dtype=wp.mat33d, device=device),
            wp.empty((rows, joints), dtype=wp.vec3d, device=device))


class _Evaluator:
    """The error of a choice of kept keys at a set of evaluation times, normalised so that
    1 is the bound."""

    def __init__(self, tracks: dict[str, _Track], frame_times: np.ndarray, animated: int, rigs: Sequence[Rig],
                 *, max_error: float, shell: float, max_angle: float, device):
        self.tracks, self.frame_times, self.rigs, self.device = tracks, frame_times, list(rigs), device
        self.animated, self.max_error, self.shell, self.max_angle = animated, max_error, shell, max_angle
        self.evaluations = self.frames_evaluated = 0
        frames = frame_times.size
        # on CUDA each evaluation's inputs are made on the device: the input's own rows are
        # views of `full`, a kept curve is sampled there (copies both ways were 70% of a
        # reduce's time on an H100); on the CPU they are host arrays, aliased
        self.on_device = device.is_cuda
        self._full = None
        full = self._locals(np.arange(frames), {})
        self._full = full
        if self.rigs:
            # FK's scratch: on CUDA a row per evaluation row, grown where a call stacks more
            # (_shell_vertices); on the CPU a row per launch
            rows = frames if device.is_cuda else _threads(device)
            self.scratch = [_fk_scratch(rows, r.joint_count, device) for r in self.rigs]
            self.truth = [new_array((frames, r.joint_count, 4), wp.vec3f, device) for r in self.rigs]
            self.origins = [new_array(frames, wp.vec3d, device) for _ in self.rigs]
            self._shell_vertices(np.arange(frames), full, measure=False)
        else:
            self.truth = list(full)
        self.reference_rounding = self._reference_rounding()

    def _reference_rounding(self) -> float:
        """How far the reference's vertices may lie from the input's own, as a fraction of
        the bound: they are float32 offsets from each frame's first joint, each component
        within 2**-24 of its size, so a vertex within 2**-24 sqrt(3) of the largest offset
        (1.2e-5 cm 2 m out, a tenth of a 1e-4 cm bound). The search aims inside the bound by
        this too. 0 for the joint-local error, which compares the input's own values."""
        if not self.rigs:
            return 0.0
        largest = max((max(float(a.max()), -float(a.min())) for a in (t.numpy() for t in self.truth) if a.size),
                      default=0.0)
        return largest * 2.0**-24 * math.sqrt(3.0) / self.max_error

    def _shell_vertices(self, frames: np.ndarray, local, *, measure: bool) -> list:
        """fk_k.fk_frames at `frames` for each rig: the reference's vertices into
        self.truth (measure False), or the error against them, (n, J) per rig."""
        dev, n = self.device, frames.size
        rot, tr, sc = local
        index = wp.array(frames.astype(np.int32), dtype=wp.int32, device=dev)
        parts = []
        for r, (rig, truth, origin) in enumerate(zip(self.rigs, self.truth, self.origins)):
            if dev.is_cuda and self.scratch[r][0].shape[0] < n:  # candidates stacked: more rows than frames
                self.scratch[r] = _fk_scratch(max(n, 2 * self.scratch[r][0].shape[0]), rig.joint_count, dev)
            wc, wt = self.scratch[r]
            err = wp.empty((n, rig.joint_count) if measure else (1, 1), dtype=wp.float32, device=dev)
            # CPU: a launch per core over a range of frames, each with its one scratch row
            pieces = 1 if dev.is_cuda else max(1, min(_threads(dev), n * rig.joint_count // 65_536))
            bounds = np.linspace(0, n, pieces + 1).astype(int)

            def launch(i, rig=rig, truth=truth, origin=origin, wc=wc, wt=wt, err=err, bounds=bounds):
                lo, hi = int(bounds[i]), int(bounds[i + 1])
                rows = slice(0, hi - lo) if dev.is_cuda else slice(i, i + 1)
                wp.launch(fk_k.fk_frames, dim=hi - lo, device=dev,
                          inputs=[rot[lo:hi], tr[lo:hi], sc[lo:hi], index[lo:hi], rig.skeleton, wp.float64(self.shell),
                                  fk_k.ERROR if measure else fk_k.VERTICES, wc[rows], wt[rows], truth, origin,
                                  err[lo:hi] if measure else err])

            if pieces == 1:
                launch(0)
            else:
                _load_first(fk_k.fk_frames, dev)
                _in_parallel([functools.partial(launch, i) for i in range(pieces)])
            if measure:
                parts.append(err.numpy())
        return parts

    def _locals(self, frames: np.ndarray, kept: Mapping[str, tuple]):
        """(rotations, translations, scales) device arrays at `frames`: `kept`'s (times,
        values) interpolated, the input where `kept` has no entry."""
        out = []
        for c, (name, channels, fill) in enumerate((("rotations", 4, None), ("translations", 3, 0.0),
                                                    ("scales", 3, 1.0))):
            track = self.tracks.get(name)
            made = self._local_on_device(c, track, frames, kept) if self.on_device else None
            if made is not None:
                out.append(made)
                continue
            if track is None:  # never rotations: reduce_keys requires them
                arr = np.broadcast_to(np.float32(fill), (frames.size, self.animated, channels))
            elif name in kept:
                times, values = kept[name]
                arr = _interpolate(name, times, values, self.frame_times[frames], self.device, half=track.half)
            elif frames.size and (np.diff(frames) == 1).all():  # a range of frames: a view, not a copy
                arr = track.at_frames[frames[0] : frames[-1] + 1]
            else:
                arr = track.at_frames[frames]
            dtype = wp.quatf if channels == 4 else wp.vec3f
            out.append(_to_device(np.ascontiguousarray(arr, dtype=np.float32), dtype, self.device))
        return out

    def _local_on_device(self, channel: int, track: _Track | None, frames: np.ndarray, kept: Mapping[str, tuple]):
        """_locals' entry `channel` (rotations, translations, scales) made on the device, not
        copied there: a kept curve sampled there, a range of the input's rows a view of
        self._full; None where it is made on the host (rows out of order, a one-key curve)."""
        dev, n = self.device, frames.size
        if track is None or n == 0:
            return None
        if track.name in kept:
            times, values = kept[track.name]
            if times.size == 1:
                return None
            at = self.frame_times[frames]
            if channel == 0:  # GfSlerp's own arithmetic, as _interpolate
                return rotations_as_usd_on_device(values, times, at, device=dev)
            out = wp.empty((n, self.animated), dtype=wp.vec3f, device=dev)
            channels = wp.array(ptr=out.ptr, dtype=wp.float32, shape=(n, self.animated, 3), device=dev)
            linear_values_on_device(values, times, at, device=dev, dest=channels, half=track.half)
            return out
        if self._full is not None and (np.diff(frames) == 1).all():
            return self._full[channel][int(frames[0]) : int(frames[-1]) + 1]
        return None

    def errors(self, frames: np.ndarray, kept: Mapping[str, np.ndarray]) -> np.ndarray:
        """(n, joints) errors as fractions of the bound at evaluation times `frames`, for
        each track's keys at indices kept[name] (the input's where kept has no entry)."""
        # an attribute with every key kept is the input's own curve; of the others, the keys
        # either side of each frame are all its interpolation reads there
        at = self.frame_times[frames]
        curves = {}
        for name, k in kept.items():
            track = self.tracks[name]
            if k.size < track.times.size:
                k = _bracketing(track.times, k, at)
                curves[name] = (track.times[k], track.values[k])
        return self.curve_errors(frames, curves)

    def curve_errors(self, frames: np.ndarray, curves: Mapping[str, tuple]) -> np.ndarray:
        """The same for curves given as name -> (times, values)."""
        if frames.size == 0:
            return self.local_errors(frames, None)
        return self.local_errors(frames, self._locals(frames, curves))

    def local_errors(self, frames: np.ndarray, local) -> np.ndarray:
        """The same for the local transforms `local` (rotations, translations, scales device
        arrays, a row per entry of `frames`; frames may repeat, a row per candidate)."""
        self.evaluations += 1
        self.frames_evaluated += frames.size
        n = frames.size
        if n == 0:
            return np.zeros((0, sum(r.joint_count for r in self.rigs) or self.animated), dtype=np.float32)
        rot, tr, sc = local
        dev = self.device
        if not self.rigs:
            index = wp.array(frames.astype(np.int32), dtype=wp.int32, device=dev)
            err = wp.empty((n, self.animated), dtype=wp.float32, device=dev)
            wp.launch(fk_k.local_error, dim=(n, self.animated), device=dev,
                      inputs=[rot, tr, sc, index, *self.truth, wp.float64(self.max_angle), wp.float64(self.max_error),
                              wp.float64(self.shell), err])
            return err.numpy()
        parts = self._shell_vertices(frames, (rot, tr, sc), measure=True)
        out = np.concatenate(parts, axis=1) if len(parts) > 1 else parts[0]
        return out / np.float32(self.max_error)
