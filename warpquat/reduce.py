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

from ._host import _to_device, resolve_device
from ._reduce_error import _Evaluator, _interpolate, _Track
from .kinematics import Rig
from .values import lerp_as_usd, slerp_as_usd

#: the attributes reduced, in the order they are searched
ATTRIBUTES = ("rotations", "translations", "scales")
#: the search aims this far inside the bound (and inside the rounding of its float32
#: reference, _Evaluator.reference_rounding), so that float rounding between its own
#: evaluation and USD's cannot carry a time over it: its interpolation is USD's own
#: arithmetic and its FK UsdSkel's (GfMatrix3f of the stored quaternion) on the CPU, where
#: that leaves float64's rounding; on CUDA the sines and acos are CUDA's (an ulp or two)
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


def _frames_within(frame_times: np.ndarray, lo: np.ndarray, hi: np.ndarray):
    """(owner, frames): for each span i, the evaluation frames strictly between times lo[i]
    and hi[i] (either may be infinite), each with owner[r] = i."""
    a = np.searchsorted(frame_times, lo, side="right")
    b = np.searchsorted(frame_times, hi, side="left")
    counts = np.maximum(b - a, 0)
    owner = np.repeat(np.arange(lo.size), counts)
    return owner, np.repeat(a, counts) + np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)


def _interior_frames(frame_times: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Evaluation frames strictly between lo[i] and hi[i] for some i (sorted, unique)."""
    return np.unique(_frames_within(frame_times, lo, hi)[1])


#: a first split that would keep more than this share of an attribute's keys keeps them all
#: (and the removal passes take out what can go), saving the rounds that would get there
DENSE_SHARE = 0.7


def _needs_most_keys(track: _Track, kept, frame_times, frames, worst_value, bound) -> bool:
    """Whether the next split (see _split) would keep more than DENSE_SHARE of the keys."""
    seg = _segment_of(track, kept, frame_times[frames])
    _, worst, _ = _group_worst(seg, worst_value)
    pieces = np.ceil(np.sqrt(np.maximum(worst, 0) / bound))
    return float(kept.size + np.maximum(pieces - 1, 0).sum()) > DENSE_SHARE * track.times.size


#: an attribute of at least this many keys is first tested on a sample of them
#: (_dense_by_sample): up to DENSE_SAMPLE keys evenly spread
DENSE_TEST_KEYS, DENSE_SAMPLE = 256, 256


def _dense_by_sample(ev: _Evaluator, state: dict, track: _Track, frame_times, bound) -> bool:
    """Whether more than DENSE_SHARE of a sample of `track`'s interior keys (evenly spread,
    no two neighbours) each go over `bound` removed alone, every other key kept and the
    other attributes as in `state`: the attribute then needs most of its keys (a key that
    cannot go alone stays). One evaluation, at the frames of the sample's spans."""
    count = track.times.size
    if count < DENSE_TEST_KEYS:
        return False
    sample = np.unique(np.linspace(1, count - 2, min(DENSE_SAMPLE, (count - 1) // 2)).astype(np.int64))
    # the keys either side of each: all the interpolation reads at those frames
    cost = _span_worst(ev, {**state, track.name: np.union1d(sample - 1, sample + 1)}, frame_times,
                       track.times[sample - 1], track.times[sample + 1])
    return float(np.mean(cost > bound)) > DENSE_SHARE


def _span_worst(ev: _Evaluator, state: dict, frame_times, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Per span i (sorted, disjoint), the largest error of the kept keys `state` over the
    evaluation frames strictly between times lo[i] and hi[i] (0 where there are none): one
    evaluation for all."""
    frames = _interior_frames(frame_times, lo, hi)
    worst = ev.errors(frames, state).max(axis=1) if frames.size else np.zeros(0, dtype=np.float32)
    out = np.zeros(lo.size)
    np.maximum.at(out, np.searchsorted(lo, frame_times[frames], side="right") - 1, worst)
    return out


def _split(track: _Track, kept: np.ndarray, frame_times, frames, worst_value, bound) -> tuple[np.ndarray, list]:
    """Split every segment of `kept` whose worst frame is over `bound`: at the key nearest
    that frame, and, as an interpolation's error grows with the square of its span, into
    about sqrt(worst / bound) pieces of equal time. Returns the new kept indices and the
    segments (lo, hi) made."""
    seg = _segment_of(track, kept, frame_times[frames])
    ids, worst, at = _group_worst(seg, worst_value)
    over = (worst > bound) & (ids >= 0) & (ids < kept.size - 1)
    if not over.any():
        return kept, []
    ids, worst, at = ids[over], worst[over], at[over]
    lo, hi = kept[ids], kept[ids + 1]
    room = hi - lo - 1
    pieces = np.minimum(np.ceil(np.sqrt(worst / bound)).astype(np.int64), room + 1)
    inner = np.maximum(pieces - 1, 0)
    which = np.repeat(np.arange(ids.size), inner)
    step = np.arange(inner.sum()) - np.repeat(np.cumsum(inner) - inner, inner) + 1
    t_lo, t_hi = track.times[lo], track.times[hi]
    targets = np.r_[frame_times[frames[at]], t_lo[which] + (t_hi - t_lo)[which] * step / pieces[which]]
    owner = np.r_[np.arange(ids.size), which]
    k = np.searchsorted(track.times, targets)
    k = np.clip(k, lo[owner] + 1, np.maximum(hi[owner] - 1, lo[owner] + 1))
    left = np.maximum(k - 1, lo[owner] + 1)
    closer = np.abs(track.times[left] - targets) < np.abs(track.times[k] - targets)
    k = np.where(closer, left, k)
    valid = room[owner] > 0
    added = np.unique(k[valid])
    if not added.size:
        return kept, []
    new = np.union1d(kept, added)
    starts = np.searchsorted(new, lo[room > 0])
    ends = np.searchsorted(new, hi[room > 0])
    made = [(int(new[i]), int(new[i + 1])) for a_, b_ in zip(starts, ends) for i in range(a_, b_)]
    return new, made


def _prepare(tracks: Mapping[str, tuple], rigs: Sequence[Rig], *, max_error, shell, max_angle, device) -> _Evaluator:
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
        half = getattr(values, "dtype", None) == np.float16
        values = np.ascontiguousarray(values, dtype=np.float32)
        if values.ndim != 3 or values.shape[1] != animated:
            raise ValueError(f"{name} must have shape (K, {animated}, C); got shape {values.shape}")
        times = np.zeros(1) if times is None else np.asarray(times, dtype=np.float64)
        if times.shape != values.shape[:1]:
            raise ValueError(f"{name}: {times.size} times for {values.shape[0]} keys")
        same = times.size == frame_times.size and np.array_equal(times, frame_times)
        at = values if same else _interpolate(name, times, values, frame_times, dev, half=half)
        prepared[name] = _Track(name, times, values, np.ascontiguousarray(at, dtype=np.float32),
                                kept=np.arange(times.size), half=half)
    for rig in rigs:
        if rig.animated_count != animated:
            raise ValueError(f"a rig drives {rig.animated_count} animated joints; the tracks have {animated}")
        if rig.root_count not in (1, frame_times.size):
            raise ValueError(f"a rig has {rig.root_count} root transforms; expected 1 or {frame_times.size}")
    return _Evaluator(prepared, frame_times, animated, rigs, max_error=max_error, shell=shell, max_angle=max_angle,
                    device=dev)


def measure_error(tracks: Mapping[str, tuple], curves: Mapping[str, tuple], *, rigs: Sequence[Rig] = (),
                  shell: float, max_error: float = 1.0, max_angle: float = math.radians(0.01),
                  device=None) -> np.ndarray:
    """The error of `curves` against `tracks` at every input time, as reduce_keys measures it.

    Parameters
    ----------
    tracks, rigs, shell, max_angle, device
        As for :func:`reduce_keys`: the input and its skeletons.
    curves : mapping of name -> (times, values)
        The curves to measure (interpolated as USD does); an attribute they lack is the input's.
    max_error : float, keyword-only
        Without rigs, the translation bound that the joint-local error is a fraction of.

    Returns
    -------
    ndarray, shape (T, J), float32
        Per input time (:func:`evaluation_times`) and joint: with rigs, the distance in stage
        units (skeleton joints of every rig side by side); without, the fraction of the bounds.
    """
    ev = _prepare(tracks, rigs, max_error=max_error, shell=shell, max_angle=max_angle, device=device)
    err = ev.curve_errors(np.arange(ev.frame_times.size), {n: (np.asarray(t, dtype=np.float64),
                                                               np.asarray(v, dtype=np.float32))
                                                           for n, (t, v) in curves.items()})
    return err * np.float32(max_error) if rigs else err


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
    ev = _prepare(tracks, rigs, max_error=max_error, shell=shell, max_angle=max_angle, device=device)
    prepared, frame_times = ev.tracks, ev.frame_times
    bound = 1.0 - BOUND_MARGIN - ev.reference_rounding
    reducible = [t for t in prepared.values() if t.reducible and tracks[t.name][0] is not None]
    isolated = {t.name: np.zeros(frame_times.size, dtype=np.float32) for t in reducible}

    # 1. per attribute, those before it as reduced and the rest exact: every segment over the
    # bound split at once, until none is. frame_error follows the error of this state at
    # every time: where the attribute being reduced is exact (at its kept keys, and between
    # neighbouring keys) it is what it was before that attribute
    finished: dict[str, np.ndarray] = {}
    frame_error = np.zeros(frame_times.size, dtype=np.float32)
    for track in reducible:
        before = frame_error.copy()
        kept = np.array([0, track.times.size - 1])
        segments = [(0, track.times.size - 1)]
        if _dense_by_sample(ev, finished, track, frame_times, bound):
            kept, segments = np.arange(track.times.size), []
        while segments:
            lo = track.times[[s[0] for s in segments]]
            hi = track.times[[s[1] for s in segments]]
            frames = _interior_frames(frame_times, lo, hi)
            if not frames.size:
                break
            worst = ev.errors(frames, {**finished, track.name: kept}).max(axis=1)
            isolated[track.name][frames] = frame_error[frames] = worst
            if _needs_most_keys(track, kept, frame_times, frames, worst, bound):
                kept, segments = np.arange(track.times.size), []
                frame_error[:] = before
                break
            kept, segments = _split(track, kept, frame_times, frames, worst, bound)
            at_keys = np.searchsorted(frame_times, track.times[kept])
            frame_error[at_keys] = before[at_keys]
        track.kept = finished[track.name] = kept

    # 2. all attributes together: split where the combination is over the bound, each time
    # in the attribute whose own error there is largest
    every = np.arange(frame_times.size)
    worst = frame_error
    while reducible:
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
        worst = ev.errors(every, {t.name: t.kept for t in reducible}).max(axis=1)

    # 3. removal, cheapest first: each round measures what removing each key alone would cost
    # (two evaluations: every other key at once) and removes the cheapest within the bound
    costs = _Costs()
    for _ in range(64):
        if not sum(_remove_round(ev, reducible, track, frame_times, bound, costs) for track in reducible):
            break

    # 4. per attribute, the others as they are: the fewest keys over the measured segments of
    # up to `window` keys (a shortest path), where those measurements fit PATH_BUDGET
    window = _path_window(frame_times.size, sum(r.joint_count for r in rigs) if rigs else ev.animated)
    if window >= MIN_WINDOW:
        changed, seen = 0, {}  # an attribute runs again only once another has changed since it ran
        for _ in range(2):
            for track in reducible:
                if seen.get(track.name) == changed:
                    continue
                if _fewest_keys(ev, reducible, track, frame_times, every, bound, window):
                    changed += 1
                seen[track.name] = changed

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


@dataclass
class _Costs:
    """The error each kept key's removal would make (its neighbours kept), cached while
    nothing changes within its span: when and where keys went, and each cost's stamp."""

    times: list = field(default_factory=list)
    stamps: list = field(default_factory=list)
    cost: dict = field(default_factory=dict)  # track name -> (cost per key, NaN unknown; its stamp)
    stamp: int = 0

    def _of(self, name: str, count: int) -> tuple[np.ndarray, np.ndarray]:
        if name not in self.cost:
            self.cost[name] = (np.full(count, np.nan), np.full(count, -1, dtype=np.int64))
        return self.cost[name]

    def cached(self, name: str, count: int, keys: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """Per key (of the track's `count`), its cost where nothing changed in [lo, hi]
        since it was measured, else NaN."""
        known, stamped = self._of(name, count)
        cost, stamp = known[keys], stamped[keys]
        if self.times:
            order = np.argsort(self.times, kind="stable")
            times, stamps = np.asarray(self.times)[order], np.asarray(self.stamps)[order]
            a, b = np.searchsorted(times, lo, side="left"), np.searchsorted(times, hi, side="right")
            some = b > a
            if some.any():  # the newest change in each [a, b): reduceat over (a0, b0, a1, b1, ...)
                newest = np.maximum.reduceat(np.r_[stamps, -1], np.stack([a[some], b[some]], axis=1).ravel())[::2]
                changed = np.zeros(keys.size, dtype=bool)
                changed[some] = newest > stamp[some]
                cost[changed] = np.nan
        return cost

    def store(self, name: str, count: int, keys: np.ndarray, cost: np.ndarray) -> None:
        known, stamped = self._of(name, count)
        known[keys], stamped[keys] = cost, self.stamp

    def removed(self, times: np.ndarray) -> None:
        self.stamp += 1
        self.times += times.tolist()
        self.stamps += [self.stamp] * times.size


def _removal_costs(ev: _Evaluator, reducible, track: _Track, frame_times, costs: _Costs) -> np.ndarray:
    """Per kept key of `track`, the largest error over its span were it removed alone."""
    kept = track.kept
    times = track.times[kept]
    out = np.empty(kept.size)
    for parity in (0, 1):  # the spans of every other key do not overlap: one evaluation each
        positions = np.arange(parity, kept.size, 2)
        lo = np.where(positions > 0, times[np.maximum(positions - 1, 0)], -np.inf)
        hi = np.where(positions < kept.size - 1, times[np.minimum(positions + 1, kept.size - 1)], np.inf)
        cost = costs.cached(track.name, track.times.size, kept[positions], lo, hi)
        need = np.isnan(cost)
        if need.any():
            state = {t.name: t.kept for t in reducible}
            state[track.name] = np.delete(kept, positions[need])
            measured = _span_worst(ev, state, frame_times, lo[need], hi[need])
            cost[need] = measured
            costs.store(track.name, track.times.size, kept[positions[need]], measured)
        out[positions] = cost
    return out


def _remove_round(ev: _Evaluator, reducible, track: _Track, frame_times, bound, costs: _Costs) -> int:
    """Remove the cheapest keys whose removal keeps the error within the bound, no two
    neighbours in one round (each cost assumes its neighbours stay)."""
    kept = track.kept
    if kept.size < 2:
        return 0
    cost = _removal_costs(ev, reducible, track, frame_times, costs)
    candidates = np.flatnonzero(cost <= bound)
    candidates = candidates[np.argsort(cost[candidates], kind="stable")]
    blocked = np.zeros(kept.size + 1, dtype=bool)
    taken = []
    for p in candidates.tolist():
        if not blocked[p] and len(taken) < kept.size - 1:
            taken.append(p)
            blocked[p - 1 if p else 0] = blocked[p + 1] = True
    if not taken:
        return 0
    taken = np.array(taken)
    costs.removed(track.times[kept[taken]])
    track.kept = np.delete(kept, taken)
    return int(taken.size)


#: phase 4 measures every segment of up to `window` keys: about window**2 / 2 times every
#: frame and joint, which it keeps within this many joint-frames an attribute
PATH_BUDGET = 1e7
MIN_WINDOW, MAX_WINDOW = 4, 16


def _path_window(frames: int, joints: int) -> int:
    """The longest segment (in keys) phase 4 measures for an animation of this size."""
    return int(min(MAX_WINDOW, math.sqrt(2 * PATH_BUDGET / max(frames * joints, 1))))


def _rows_inside(track: _Track, frame_times: np.ndarray, lo: np.ndarray, hi: np.ndarray):
    """_frames_within the spans from key lo[i]'s time to key hi[i]'s (either -1: unbounded)."""
    t_lo = np.where(lo >= 0, track.times[np.maximum(lo, 0)], -np.inf)
    t_hi = np.where(hi >= 0, track.times[np.maximum(hi, 0)], np.inf)
    return _frames_within(frame_times, t_lo, t_hi)


#: joint-frames a stacked evaluation of phase 4 holds at once
STACK_JOINT_FRAMES = 1 << 21


def _stacked_worst(ev: _Evaluator, track: _Track, base: list, frame_times, lo, hi, held=None) -> np.ndarray:
    """Per span i (as _rows_inside), the largest error over its frames when `track` runs
    from key lo[i] to key hi[i] there (the sampler's SLERP, or linear) or, with held, holds
    key held[i]; the other attributes as in `base` (their values at every frame). Every
    span's rows go into a few launches, not one launch a span."""
    owner, frames = _rows_inside(track, frame_times, lo, hi)
    worst = np.zeros(lo.size)
    channel = {"rotations": 0, "translations": 1, "scales": 2}[track.name]
    joints = track.values.shape[1]
    step = max(1, STACK_JOINT_FRAMES // max(joints, 1))
    for start in range(0, frames.size, step):
        rows, at = owner[start : start + step], frames[start : start + step]
        if held is not None:
            values = track.values[held[rows]]
        else:
            k0, k1 = lo[rows], hi[rows]
            t0, t1 = track.times[k0], track.times[k1]
            a = (frame_times[at] - t0) / (t1 - t0)  # float64, as USD's fraction
            v0, v1 = track.values[k0], track.values[k1]
            if track.name == "rotations":
                values = slerp_as_usd(v0.reshape(-1, 4), v1.reshape(-1, 4), np.repeat(a, joints),
                                      device=ev.device).reshape(v0.shape)
            else:
                values = lerp_as_usd(v0, v1, a[:, None, None], half=track.half)
        values = _to_device(np.ascontiguousarray(values, dtype=np.float32), wp.quatf if channel == 0 else wp.vec3f,
                            ev.device)
        # the rows' index on the device once a stack, for both attributes gathered there
        index = wp.array(at.astype(np.int32), dtype=wp.int32, device=ev.device) if ev.on_device else None
        arrays = [values if c == channel else _rows_of(b, at, index, ev.device) for c, b in enumerate(base)]
        np.maximum.at(worst, rows, ev.local_errors(at, arrays).max(axis=1))
    return worst


def _rows_of(values, rows: np.ndarray, index: wp.array | None, device) -> wp.array:
    """values[rows] on `device`: gathered there from a device array (_fewest_keys' base on
    CUDA) by `index`, rows on the device, or on the host and aliased (the CPU's base, NumPy)."""
    if isinstance(values, wp.array):
        out = wp.empty((rows.size,) + values.shape[1:], dtype=values.dtype, device=device)
        wp.copy(out, values[index])
        return out
    return _to_device(np.ascontiguousarray(values[rows]), wp.quatf if values.shape[-1] == 4 else wp.vec3f, device)


def _fewest_keys(ev: _Evaluator, reducible, track: _Track, frame_times, every, bound, window: int) -> bool:
    """Replace `track`'s kept keys by the fewest whose every segment stays within the bound,
    the other attributes as they are: every segment of 2..window keys is measured (up to
    the first length none of whose segments holds), and the first and last kept key up to
    `window` keys in (USD holds a first or last sample); then the shortest path over those
    and the current segments. Kept only where the whole animation, measured again, stays
    within the bound. Returns whether it kept fewer."""
    count = track.times.size
    current = track.kept
    if count <= 2 or current.size <= 2:
        return False
    state = {t.name: t.kept for t in reducible}
    others = {t.name: (t.times[t.kept], t.values[t.kept]) for t in reducible
              if t is not track and t.kept.size < t.times.size}
    base = ev._locals(every, others)  # every attribute at every frame: device arrays on CUDA, else NumPy
    if not ev.on_device:
        base = [a.numpy() for a in base]
    ok = np.zeros((count, window + 1), dtype=bool)  # ok[s, d]: keys s and s + d, none between
    ok[:, 1] = True
    for d in range(2, min(window, count - 1) + 1):
        starts = np.arange(count - d)
        ok[starts, d] = _stacked_worst(ev, track, base, frame_times, starts, starts + d) <= bound
        if not ok[:, d].any():
            break  # no segment of d keys holds: longer ones are not measured
    first = np.zeros(count, dtype=bool)  # the first kept key may be k: the value held before it
    last = np.zeros(count, dtype=bool)
    first[[0, current[0]]] = last[[count - 1, current[-1]]] = True
    ks = np.arange(1, min(window, count - 2) + 1)
    none = np.full(ks.size, -1)
    first[ks] |= _stacked_worst(ev, track, base, frame_times, none, ks, held=ks) <= bound
    ks = np.arange(max(count - 1 - window, 1), count - 1)
    last[ks] |= _stacked_worst(ev, track, base, frame_times, ks, np.full(ks.size, -1), held=ks) <= bound
    best = np.where(first, 1, count + 1)
    prev = np.full(count, -1)
    longer = {int(b): int(a) for a, b in zip(current[:-1], current[1:]) if b - a > window}  # within the bound
    for e in range(1, count):
        d = np.arange(1, min(window, e) + 1)
        d = d[ok[e - d, d]]
        if d.size:
            s = e - d[np.argmin(best[e - d])]
            if best[s] + 1 < best[e]:
                best[e], prev[e] = best[s] + 1, s
        if e in longer and best[longer[e]] + 1 < best[e]:
            best[e], prev[e] = best[longer[e]] + 1, longer[e]
    ends = np.flatnonzero(last)
    end = int(ends[np.argmin(best[ends])])
    if best[end] >= current.size:
        return False
    path = [end]
    while prev[path[-1]] >= 0:
        path.append(int(prev[path[-1]]))
    candidate = np.array(path[::-1])
    state[track.name] = candidate
    if ev.errors(every, state).max(initial=0.0) > bound:
        return False
    track.kept = candidate
    return True


def evaluation_times(tracks: Mapping[str, tuple]) -> np.ndarray:
    """The times at which :func:`reduce_keys` measures the error: the union of the tracks'
    key times (float64, sorted)."""
    sampled = [np.asarray(t, dtype=np.float64) for t, _ in tracks.values() if t is not None]
    return np.unique(np.concatenate(sampled)) if sampled else np.zeros(1)
