"""Reading UsdSkel SkelAnimations into NumPy arrays, validated, quaternions (x, y, z, w)."""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np
from pxr import Sdf, Tf, Usd, UsdSkel

from .errors import InputError, tf_reason

#: animated SkelAnimation attributes: name -> (channels per element, what one element is)
TRACKS = {"rotations": 4, "translations": 3, "scales": 3, "blendShapeWeights": 1}
#: |norm - 1| above this counts a quaternion as non-unit (float32 rounding stays under 6e-7)
NON_UNIT_TOLERANCE = 1.0e-6
#: the float32 screen of rotations' squared norms: within this of 1, a key is unit
UNIT_SCREEN = np.float32(1.0e-6)
USD_EXTENSIONS = (".usd", ".usda", ".usdc", ".usdz")


@dataclass
class Track:
    """One animated attribute: its own key times and values.

    values is (K, N, C): rotations (K, J, 4) xyzw float32, translations (K, J, 3) float32,
    scales (K, J, 3) float32 (read from half3), blendShapeWeights (K, B, 1) float32.
    samples holds USD's own array of each time sample as read (a Vt array), or None where
    values[k] does not hold its bits (a rotation key normalised here); empty where not kept.
    """

    name: str
    type_name: Sdf.ValueTypeName
    times: np.ndarray
    values: np.ndarray
    non_unit: int = 0
    samples: tuple = ()

    @property
    def key_count(self) -> int:
        return int(self.times.size)

    @property
    def sampled_values(self) -> np.ndarray:
        """values in the precision USD interpolates them in: float16 for a half attribute
        (half3 scales; the float32 values hold halves exactly), else as they are."""
        return self.values.astype(np.float16) if str(self.type_name).startswith("half") else self.values

    @property
    def sign_flips(self) -> int:
        """Consecutive rotation keys of a joint in opposite hemispheres (q.q' < 0)."""
        v = self.values
        return int((np.einsum("kjc,kjc->kj", v[:-1], v[1:]) < 0).sum()) if self.name == "rotations" else 0


@dataclass
class Animation:
    path: Sdf.Path
    joints: list[str]
    blend_shapes: list[str]
    tracks: dict[str, Track] = field(default_factory=dict)
    #: of translations, rotations and scales, those with no value (neither a default nor a
    #: time sample) where the others have one: UsdSkel poses joints only from all three, so
    #: it shows the skeletons bound to such an animation in their rest pose
    missing_for_pose: tuple[str, ...] = ()

    @property
    def joint_count(self) -> int:
        return len(self.joints)

    def key_range(self) -> tuple[float, float] | None:
        """[first, last] key time over every time-sampled attribute, None if none is."""
        sampled = [t.times for t in self.tracks.values() if t.key_count]
        if not sampled:
            return None
        return float(min(t[0] for t in sampled)), float(max(t[-1] for t in sampled))

    def type_names(self, names) -> dict[str, str]:
        """{name: USD type name, as "quatf[]"} of the tracks `names`."""
        return {n: str(self.tracks[n].type_name) for n in names}


@dataclass
class AnimationFile:
    path: Path
    stage: Usd.Stage
    time_codes_per_second: float
    frames_per_second: float
    start_time_code: float
    end_time_code: float
    animations: list[Animation]
    prim: str | None = None  # the one SkelAnimation asked for, None for every one

    def __del__(self):
        # the tracks' arrays of USD's own (Track.samples) go before the stage, even where a
        # result still holds the animations: a crate file's arrays share its memory map,
        # which USD copies out for every array still held when the file closes (75 ms for
        # 5,000 arrays of 200 quaternions)
        for anim in self.animations:
            for track in anim.tracks.values():
                track.samples = ()
        self.animations = []


class KeySelection(Protocol):
    """Which keys of a track to read: called with the track's own key times (K,), its
    animation's key range (first, last over every track) and the stage's time codes per
    second; returns the indices to read (sorted, unique) or None for every key. The first
    and last keys must be among them, so that the animation's key range stays the file's."""

    def __call__(self, key_times: np.ndarray, span: tuple[float, float], time_codes_per_second: float
                 ) -> np.ndarray | None: ...


def _check_crate(data_head: bytes, size: int, file, what: str = "file") -> None:
    """USD aborts the whole process on some truncated crate (.usdc) files: check first.

    A crate starts with b"PXR-USDC", an 8-byte version, and the table of contents'
    little-endian int64 offset, which must lie inside the file.
    """
    if not data_head.startswith(b"PXR-USDC"):
        return
    if size < 88 or len(data_head) < 24:
        raise InputError(f"truncated: the crate {what} is {size} bytes, shorter than its header", file=file)
    toc = int.from_bytes(data_head[16:24], "little", signed=True)
    if not 24 <= toc < size:
        raise InputError(f"truncated: the crate {what} is {size} bytes but its table of contents starts at byte {toc}",
                         file=file)


def _precheck(path: Path) -> None:
    size = path.stat().st_size
    with open(path, "rb") as fh:
        head = fh.read(24)
    if path.suffix.lower() == ".usdz":
        import zipfile

        try:
            with zipfile.ZipFile(path) as package:
                infos = package.infolist()
                if not infos:
                    raise InputError("the USDZ package is empty", file=path)
                with package.open(infos[0]) as root:
                    _check_crate(root.read(24), infos[0].file_size, path, f"layer {infos[0].filename}")
        except zipfile.BadZipFile as exc:
            raise InputError(f"cannot be opened as USDZ (unreadable or truncated?): {exc}", file=path) from None
        return
    _check_crate(head, size, path)


def open_stage(path) -> Usd.Stage:
    """Open a .usd/.usda/.usdc/.usdz stage; a missing, unreadable or truncated file raises InputError."""
    path = Path(path)
    if not path.exists():
        raise InputError("no such file", file=path)
    if path.is_dir():
        raise InputError("is a directory, not a USD file", file=path)
    if path.suffix.lower() not in USD_EXTENSIONS:
        raise InputError(f"not a USD file (expected one of {', '.join(USD_EXTENSIONS)})", file=path)
    _precheck(path)
    try:
        stage = Usd.Stage.Open(str(path), Usd.Stage.LoadAll)
    except Tf.ErrorException as exc:
        raise InputError(f"cannot be opened as USD (unreadable or truncated?): {tf_reason(exc)}", file=path) from None
    if stage is None:
        raise InputError("cannot be opened as USD (unreadable or truncated?)", file=path)
    return stage


def _describe_contents(stage: Usd.Stage) -> str:
    counts = collections.Counter(p.GetTypeName() or "untyped" for p in stage.Traverse())
    if not counts:
        return "it holds no prims"
    parts = ", ".join(f"{n} {t}" for t, n in counts.most_common(6))
    return f"it holds {sum(counts.values())} prims: {parts}"


def find_animations(stage: Usd.Stage, file, prim: str | None = None) -> list[Usd.Prim]:
    if prim is not None:
        p = stage.GetPrimAtPath(prim) if Sdf.Path.IsValidPathString(prim) else None
        if not p:
            raise InputError(f"no prim at prim={prim}", file=file)
        if not p.IsA(UsdSkel.Animation):
            raise InputError(f"prim={prim} is a {p.GetTypeName() or 'untyped prim'}, not a SkelAnimation", file=file)
        if p.IsInstanceProxy():
            raise InputError(f"prim={prim} lies inside an instance, where no edit of the stage can reach it; "
                             "resample the file that defines the instanced prototype", file=file)
        return [p]
    # instance proxies are skipped: opinions written at their paths would be ignored
    found = [p for p in stage.Traverse() if p.IsA(UsdSkel.Animation)]
    if not found:
        inside = [p for p in stage.Traverse(Usd.TraverseInstanceProxies()) if p.IsA(UsdSkel.Animation)]
        if inside:
            raise InputError(f"its {len(inside)} SkelAnimation(s) lie inside instances (first: {inside[0].GetPath()}), "
                             "where no edit of the stage can reach them; resample the file that defines the "
                             "instanced prototype", file=file)
        raise InputError(f"no SkelAnimation in the file; {_describe_contents(stage)}", file=file)
    return found


def read_values(attr: Usd.Attribute, times, file) -> list:
    """What USD shows for `attr` at each of `times` (value resolution cached once for the
    attribute); a sample USD cannot read is an InputError naming file, prim, attribute and
    time, without the line Boost.Python prints to sys.stderr for the failed value."""
    import contextlib
    import io
    import sys

    query = Usd.AttributeQuery(attr)
    noise = io.StringIO()
    get = query.Get
    with contextlib.redirect_stderr(noise):
        try:
            values = [get(t) for t in times]  # one try around the loop: 0.2 us a sample less
        except Tf.ErrorException:
            for t in times:  # again, to name the sample that fails
                try:
                    get(t)
                except Tf.ErrorException as exc:
                    raise InputError(f"the time sample cannot be read (corrupt file?): {tf_reason(exc)}", file=file,
                                     prim=attr.GetPrim().GetPath(), attribute=attr.GetName(), time=t) from None
            raise
    if noise.getvalue():  # what USD said about readable samples still shows
        sys.stderr.write(noise.getvalue())
    return values


def read_own_samples(attr: Usd.Attribute, times, file) -> list:
    """What USD shows for `attr` at its own time samples `times` (attr.GetTimeSamples()):
    where its one opinion is time samples in the stage's root layer at its own path (no
    other layer, reference, clip or offset composes it), those samples as stored, read
    from the layer (2.3x a query's Get; USD's value at a sample's time is that sample);
    else, or where a sample is not an array (blocked, or of another type), read_values."""
    stack = attr.GetPropertyStack()
    layer = attr.GetStage().GetRootLayer()
    if not (len(stack) == 1 and stack[0].layer == layer and stack[0].path == attr.GetPath()
            and attr.GetResolveInfo().GetSource() == Usd.ResolveInfoSourceTimeSamples):
        return read_values(attr, times, file)
    query, path = layer.QueryTimeSample, attr.GetPath()
    try:
        values = [query(path, t) for t in times]
    except Tf.ErrorException:
        return read_values(attr, times, file)  # its message names the sample USD cannot read
    if not all(hasattr(v, "__len__") for v in values):
        return read_values(attr, times, file)  # USD's own value of each: None where blocked
    return values


def _stack_samples(raw: list, shape: tuple) -> np.ndarray:
    """The Vt arrays `raw` (one a time sample, each of shape[1] elements) as one writable
    float32 array of `shape`: float32 buffers joined in one pass (half the time of a row
    assignment each), others (half3 widens here) row by row."""
    if raw and memoryview(raw[0]).format == "f":  # an attribute's samples share its type
        joined = bytearray().join(raw)
        if len(joined) == 4 * math.prod(shape):  # each of shape[1] elements, as the caller checked
            return np.frombuffer(joined, dtype=np.float32).reshape(shape)
    values = np.empty(shape, dtype=np.float32)
    rows = values[..., 0] if shape[2] == 1 else values  # float[] samples are (B,), not (B, 1)
    for k, value in enumerate(raw):
        rows[k] = value
    return values


def _time_samples(attr: Usd.Attribute, name: str, file) -> np.ndarray:
    """The attribute's time sample times (float64), as USD lists them."""
    try:
        return np.asarray(attr.GetTimeSamples(), dtype=np.float64)
    except Tf.ErrorException as exc:
        raise InputError(f"its time samples cannot be read (corrupt file?): {tf_reason(exc)}",
                         file=file, prim=attr.GetPrim().GetPath(), attribute=name) from None


def _read_track(attr: Usd.Attribute, name: str, elements: int, element_names: list[str], file,
                times: np.ndarray) -> Track | None:
    """The track of `attr`'s samples at `times` (its own sample times, all or some)."""
    prim = attr.GetPrim().GetPath()
    if times.size == 0:
        return None
    channels = TRACKS[name]
    raw = read_own_samples(attr, times.tolist(), file)
    try:  # every sample's length at C speed; a blocked sample (None) has none: the loop names it
        lengths_ok = bool((np.fromiter(map(len, raw), dtype=np.int64, count=len(raw)) == elements).all())
    except TypeError:
        lengths_ok = False
    for k, value in enumerate(() if lengths_ok else raw):
        if value is None:
            raise InputError("the time sample is blocked or empty; expected an array", file=file, prim=prim,
                             attribute=name, time=times[k])
        if len(value) != elements:
            what = "blend shapes" if name == "blendShapeWeights" else "joints"
            raise InputError(f"has {len(value)} entries; expected {elements} (one per entry of {what})",
                             file=file, prim=prim, attribute=name, time=times[k])
    values = _stack_samples(raw, (times.size, elements, channels))
    if not np.isfinite(values).all():
        k, j = (int(i) for i in np.argwhere(~np.isfinite(values).all(axis=-1))[0])
        raise InputError(f"value {tuple(float(x) for x in values[k, j])} is not finite (NaN or inf)", file=file,
                         prim=prim, attribute=name, time=times[k], joint=j, joint_name=element_names[j])
    track = Track(name=name, type_name=attr.GetTypeName(), times=times, values=values, samples=tuple(raw))
    if name == "rotations":
        # a float32 screen first: |n2 - 1| <= UNIT_SCREEN in float32 (rounding under 5e-7)
        # leaves |norm - 1| under 8e-7 < NON_UNIT_TOLERANCE, so those keys are unit; the rest
        # (off unit, zero, or past 1.8e19, where the float32 squares overflow) in float64
        with np.errstate(over="ignore", invalid="ignore"):
            x, y, z, w = (values[..., c] for c in range(4))
            n2 = x * x + y * y + z * z + w * w  # faster than einsum's reduction here
        suspect = ~(np.abs(n2 - np.float32(1.0)) <= UNIT_SCREEN)
        if suspect.any():
            wide = values[suspect].astype(np.float64)
            norms = np.sqrt(np.einsum("nc,nc->n", wide, wide))
            zero = norms <= 1e-6
            if zero.any():
                k, j = (int(i) for i in np.argwhere(suspect)[np.flatnonzero(zero)[0]])
                raise InputError("is a zero quaternion; expected a rotation (non-zero)", file=file, prim=prim,
                                 attribute=name, time=times[k], joint=j, joint_name=element_names[j])
            off = np.abs(norms - 1.0) > NON_UNIT_TOLERANCE
            track.non_unit = int(off.sum())
            # only keys off unit length are rewritten, so unit keys read back bit for bit
            where = tuple(i[off] for i in np.nonzero(suspect))
            values[where] = (wide[off] / norms[off][:, None]).astype(np.float32)
            if where[0].size:  # those keys' arrays are no longer what values hold
                samples = list(track.samples)
                for k in np.unique(where[0]).tolist():
                    samples[k] = None
                track.samples = tuple(samples)
    return track


def read_animation(prim: Usd.Prim, file, *, keys: KeySelection | None = None) -> Animation:
    """The SkelAnimation at `prim`, its tracks validated; with `keys`, each track holds only
    the keys `keys` selects of its own (see :class:`KeySelection`)."""
    anim = UsdSkel.Animation(prim)
    try:
        joints = [str(j) for j in (anim.GetJointsAttr().Get() or [])]
        shapes = [str(b) for b in (anim.GetBlendShapesAttr().Get() or [])]
    except Tf.ErrorException as exc:
        raise InputError(f"its joints cannot be read (corrupt file?): {tf_reason(exc)}", file=file,
                         prim=prim.GetPath()) from None
    result = Animation(path=prim.GetPath(), joints=joints, blend_shapes=shapes)
    sampled = {}
    for name in TRACKS:
        attr = prim.GetAttribute(name)
        if attr:
            sampled[name] = (attr, _time_samples(attr, name, file))
    spans = [times for _, times in sampled.values() if times.size]
    span = (float(min(t[0] for t in spans)), float(max(t[-1] for t in spans))) if spans else None
    for name, (attr, times) in sampled.items():
        names = shapes if name == "blendShapeWeights" else joints
        if keys is not None and span is not None and times.size:
            rows = keys(times, span, prim.GetStage().GetTimeCodesPerSecond())
            if rows is not None:
                times = times[rows]
        track = _read_track(attr, name, len(names), names, file, times)
        if track is not None:
            result.tracks[name] = track
    attrs = (prim.GetAttribute(n) for n in POSE_COMPONENTS)
    missing = tuple(n for n, attr in zip(POSE_COMPONENTS, attrs) if not (attr and attr.HasValue()))
    if joints and len(missing) < len(POSE_COMPONENTS):
        result.missing_for_pose = missing
    return result


#: what UsdSkel needs, all three, to pose an animation's joints
POSE_COMPONENTS = ("translations", "rotations", "scales")


def rest_pose_warning(anim: Animation) -> str | None:
    """The sentence that says UsdSkel shows `anim`'s skeletons in their rest pose, or None."""
    if not anim.missing_for_pose:
        return None
    return (f"{anim.path} has no {' or '.join(anim.missing_for_pose)}: UsdSkel poses joints only from "
            "translations, rotations and scales together, so it shows the skeletons bound to it in their rest pose")


def read_animations(path, *, prim: str | None = None, stage: Usd.Stage | None = None,
                    keys: KeySelection | None = None) -> AnimationFile:
    """Every SkelAnimation of the file (or the one at `prim`), validated.

    With `keys` (a :class:`KeySelection`, as usd_io.resample.keys_for_resampling makes),
    each track holds, and the reader reads and checks, only the keys it selects: a
    resampling's samples read no other.

    Raises
    ------
    InputError
        The file cannot be opened, holds no SkelAnimation, or an attribute has the wrong
        length at some time, a NaN or inf, or a zero quaternion; the message names the
        file, prim, attribute, time code and joint.
    """
    path = Path(path)
    stage = stage or open_stage(path)
    try:
        animations = [read_animation(p, path, keys=keys) for p in find_animations(stage, path, prim)]
    except Tf.ErrorException as exc:  # a corrupt prim or spec that no step above names
        raise InputError(f"cannot be read (corrupt file?): {tf_reason(exc)}", file=path) from None
    return AnimationFile(
        path=path,
        stage=stage,
        time_codes_per_second=stage.GetTimeCodesPerSecond(),
        frames_per_second=stage.GetFramesPerSecond(),
        start_time_code=stage.GetStartTimeCode(),
        end_time_code=stage.GetEndTimeCode(),
        animations=animations,
        prim=prim,
    )
