"""`warpquat reduce`: the fewest time codes USD needs to show the same motion, within a
bound in world units, through UsdSkel's own bindings, topology and rest transforms."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pxr import Sdf, Usd, UsdGeom, UsdSkel

from warpquat.kinematics import Rig, make_rig
from warpquat.reduce import ATTRIBUTES, ReducedKeys, evaluation_times, measure_error, reduce_keys

from .errors import InputError
from .reader import Animation, AnimationFile
from .writer import (
    atomic_output,
    commit_layer,
    copy_root_layer,
    drop_shadowed_clips,
    ensure_attribute_specs,
    output_format,
    set_time_samples,
    stamp_layer,
)

#: ACL's defaults, in centimetres: the error bound and the virtual vertices' distance
DEFAULT_MAX_ERROR_CM = 0.01
DEFAULT_SHELL_CM = 3.0
DEFAULT_MAX_ANGLE_DEG = 0.01


@dataclass(frozen=True)
class Bound:
    """The error bound of a reduce, in the stage's units (metersPerUnit converts)."""

    max_error: float
    shell: float
    max_angle_deg: float
    meters_per_unit: float

    def describe(self) -> str:
        cm = 100.0 * self.meters_per_unit
        return (f"{self.max_error:g} units ({self.max_error * cm:g} cm) at a shell of {self.shell:g} units "
                f"({self.shell * cm:g} cm); {self.max_angle_deg:g} deg for animations bound to no skeleton")


@dataclass(frozen=True)
class Distance:
    """A distance as given: a value in the stage's units (unit "") or in mm, cm or m."""

    value: float
    unit: str = ""

    def in_stage_units(self, meters_per_unit: float) -> float:
        return self.value if not self.unit else self.value * _UNIT_METERS[self.unit] / meters_per_unit

    def __str__(self) -> str:
        return f"{self.value:g}{self.unit}"


_UNIT_METERS = {"mm": 0.001, "cm": 0.01, "m": 1.0}


def parse_distance(text: str, name: str = "distance") -> Distance:
    """"0.01cm", "0.1mm", "0.0001m" or a bare number (the stage's units), positive."""
    match = re.fullmatch(r"\s*([-+0-9.eE]+)\s*(mm|cm|m)?\s*", str(text))
    try:
        value = float(match.group(1)) if match else math.nan
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a positive distance in the stage's units, or with a unit (0.1mm, 0.01cm, "
                         f"0.0001m); got {text!r}")
    return Distance(value, match.group(2) or "")


def stage_bound(stage: Usd.Stage, *, max_error=None, shell=None, max_angle: float | None = None) -> Bound:
    """The bound in the stage's units: max_error and shell as Distance (converted with
    metersPerUnit) or numbers in the stage's units; None: ACL's 0.01 cm and 3 cm."""
    mpu = float(UsdGeom.GetStageMetersPerUnit(stage))

    def units(value, default_cm):
        if value is None:
            value = Distance(default_cm, "cm")
        return value.in_stage_units(mpu) if isinstance(value, Distance) else float(value)

    return Bound(max_error=units(max_error, DEFAULT_MAX_ERROR_CM), shell=units(shell, DEFAULT_SHELL_CM),
                 max_angle_deg=DEFAULT_MAX_ANGLE_DEG if max_angle is None else float(max_angle),
                 meters_per_unit=mpu)


@dataclass
class Binding:
    """A Skeleton that an animation drives, as UsdSkel resolves it."""

    skeleton: Sdf.Path
    query: UsdSkel.SkeletonQuery


def skeleton_bindings(stage: Usd.Stage) -> dict[Sdf.Path, list[Binding]]:
    """SkelAnimation path -> the Skeletons bound to it (skel:animationSource, inherited as
    UsdSkel inherits it)."""
    cache = UsdSkel.Cache()
    found: dict[Sdf.Path, list[Binding]] = {}
    for prim in stage.Traverse():
        if not prim.IsA(UsdSkel.Skeleton):
            continue
        query = cache.GetSkelQuery(UsdSkel.Skeleton(prim))
        anim = query.GetAnimQuery() if query else None
        if anim:
            found.setdefault(anim.GetPrim().GetPath(), []).append(Binding(prim.GetPath(), query))
    return found


def _root_transforms(prim: Usd.Prim, times: np.ndarray) -> np.ndarray:
    """The Skeleton prim's local-to-world, once where no transform above it varies in time,
    else at each of `times`."""
    varying = False
    p = prim
    while p and not p.IsPseudoRoot():
        xf = UsdGeom.Xformable(p)
        if xf and xf.TransformMightBeTimeVarying():
            varying = True
            break
        p = p.GetParent()
    xformable = UsdGeom.Xformable(prim)
    if not varying:
        return np.array(xformable.ComputeLocalToWorldTransform(Usd.TimeCode.Default()))
    return np.array([xformable.ComputeLocalToWorldTransform(float(t)) for t in times])


def make_rigs(anim: Animation, bindings: list[Binding], times: np.ndarray, file, device) -> list[Rig]:
    rigs = []
    index = {name: i for i, name in enumerate(anim.joints)}
    for b in bindings:
        skel = UsdSkel.Skeleton(b.query.GetPrim())
        joints = [str(j) for j in b.query.GetJointOrder()]
        parents = np.asarray(b.query.GetTopology().GetParentIndices(), dtype=np.int64)
        joint_map = np.array([index.get(j, -1) for j in joints], dtype=np.int64)
        rest = skel.GetRestTransformsAttr().Get()
        if rest is None or len(rest) != len(joints):
            if (joint_map < 0).any():
                got = "none" if rest is None else f"{len(rest)}"
                raise InputError(f"restTransforms has {got} entries; expected {len(joints)}, one per joint, for the "
                                 f"joints the animation {anim.path} does not drive", file=file, prim=b.skeleton)
            rest = None
        try:
            rigs.append(make_rig(parents, animated_count=anim.joint_count, joint_map=joint_map,
                                 rest_transforms=None if rest is None else np.array(rest),
                                 root_transforms=_root_transforms(b.query.GetPrim(), times),
                                 frame_count=times.size, device=device))
        except ValueError as exc:
            raise InputError(f"its skeleton cannot be evaluated: {exc}", file=file, prim=b.skeleton) from None
    return rigs


def _tracks_of(anim: Animation, prim: Usd.Prim) -> dict[str, tuple]:
    """name -> (times, values) for reduce_keys: time-sampled attributes as read, an attribute
    with only a default as (None, its value)."""
    tracks = {}
    for name in ATTRIBUTES:
        if name in anim.tracks:
            tracks[name] = (anim.tracks[name].times, anim.tracks[name].sampled_values)
            continue
        attr = prim.GetAttribute(name)
        value = attr.Get() if attr else None
        if value is not None and len(value) == anim.joint_count:
            arr = np.array(value, dtype=np.float32).reshape(1, anim.joint_count, -1)
            if name == "rotations":  # Gf quaternions: (w, x, y, z) -> (x, y, z, w)
                arr = np.array([[[q.imaginary[0], q.imaginary[1], q.imaginary[2], q.real] for q in value]],
                               dtype=np.float32)
            tracks[name] = (None, arr)
    return tracks


@dataclass
class ReducedAnimation:
    animation: Animation
    result: ReducedKeys | None
    skeletons: list[str] = field(default_factory=list)
    times: dict[str, np.ndarray] = field(default_factory=dict)  # name -> kept time codes

    def summary(self) -> dict:
        r = self.result
        out = {"prim": str(self.animation.path), "joints": self.animation.joint_count,
               "skeletons": self.skeletons, "error_space": "world" if self.skeletons else "joint-local"}
        if r is not None:
            out.update(keys={n: {"input": r.key_counts[n], "kept": int(r.kept[n].size)} for n in r.kept},
                       max_error=r.max_error, evaluations=r.evaluations)
        return out


def reduce_file(anim_file: AnimationFile, bound: Bound, *, device=None, progress=None) -> list[ReducedAnimation]:
    """Reduce every animation of `anim_file`: with skeletons bound to it, the world-space
    error of each within bound.max_error; without, the joint-local --max-angle."""
    bindings = skeleton_bindings(anim_file.stage)
    results = []
    for n, anim in enumerate(anim_file.animations):
        prim = anim_file.stage.GetPrimAtPath(anim.path)
        tracks = _tracks_of(anim, prim)
        if "rotations" not in tracks or not any(t is not None and t.size > 1 for t, _ in tracks.values()):
            results.append(ReducedAnimation(anim, None))
            continue
        times = evaluation_times(tracks)
        found = bindings.get(anim.path, [])
        rigs = make_rigs(anim, found, times, anim_file.path, device)
        result = reduce_keys(tracks, rigs=rigs, max_error=bound.max_error, shell=bound.shell,
                             max_angle=math.radians(bound.max_angle_deg), device=device)
        kept_times = {name: anim.tracks[name].times[result.kept[name]] for name in result.kept}
        results.append(ReducedAnimation(anim, result, [str(b.skeleton) for b in found], kept_times))
        if progress is not None:
            progress(n + 1, len(anim_file.animations))
    return results


def write_reduced(anim_file: AnimationFile, results: list[ReducedAnimation], output_path, *,
                  stamp: dict | None = None) -> Path:
    """OUTPUT: INPUT's root layer with each reduced attribute's time samples replaced by its
    kept ones (their values as read); everything else as it was. Atomic."""
    dst = Path(output_path)
    with atomic_output(dst) as tmp_dir:
        layer = copy_root_layer(anim_file, output_format(anim_file, dst))
        for res in results:
            if res.result is not None:
                ensure_attribute_specs(layer, res.animation.path, res.animation.type_names(res.times))
        with Sdf.ChangeBlock():
            for res in results:
                for name, kept in (res.result.kept.items() if res.result else ()):
                    track = res.animation.tracks[name]
                    set_time_samples(layer, res.animation.path.AppendProperty(name), str(track.type_name),
                                     track.times[kept], track.values[kept], source=track)
                if res.result is not None:
                    drop_shadowed_clips(layer, anim_file, res.animation.path, res.result.kept)
            stamp_layer(layer, stamp)
        commit_layer(layer, anim_file, dst, tmp_dir)
    return dst


def reduce_and_write(anim_file: AnimationFile, output_path, *, max_error=None, shell=None, max_angle=None,
                     device=None, stamp: bool = True, progress=None) -> tuple[Bound, list[ReducedAnimation]]:
    """Reduce every animation of `anim_file` within the bound (:func:`stage_bound` of
    max_error, shell and max_angle) and write OUTPUT (:func:`write_reduced`), its root
    layer stamped with the options as given. Returns the bound and the results."""
    from .stamp import make_stamp

    bound = stage_bound(anim_file.stage, max_error=max_error, shell=shell, max_angle=max_angle)
    results = reduce_file(anim_file, bound, device=device, progress=progress)
    options = reduce_options(max_error=max_error, shell=shell, max_angle=max_angle, prim=anim_file.prim)
    write_reduced(anim_file, results, output_path, stamp=make_stamp(anim_file.path, options) if stamp else None)
    return bound, results


def reduce_options(*, max_error=None, shell=None, max_angle=None, prim=None) -> dict:
    """The options of a reduce as its stamp records them (distances as given)."""
    return {"command": "reduce", "max_error": "" if max_error is None else str(max_error),
            "shell": "" if shell is None else str(shell), "max_angle": "" if max_angle is None else str(max_angle),
            "prim": prim}


def world_error(input_path, output_path, *, max_error: float | None = None, shell: float | None = None,
                device=None) -> dict:
    """ACL's world-space error of OUTPUT against INPUT at INPUT's time codes, per animation
    bound to a Skeleton (in INPUT): what USD shows for each, through the same FK.

    Returns prim -> {skeletons, bound, shell, max, p99, within (the share of INPUT's time
    codes within the bound), joints: [{skeleton, joint, max}] worst first}; distances in
    the stage's units (defaults ACL's, converted with metersPerUnit).
    """
    from .reader import read_animations

    src = read_animations(input_path)
    out = read_animations(output_path)
    bound = stage_bound(src.stage, max_error=max_error, shell=shell)
    bindings = skeleton_bindings(src.stage)
    by_path = {a.path: a for a in out.animations}
    report = {}
    for anim in src.animations:
        found = bindings.get(anim.path, [])
        tracks = _tracks_of(anim, src.stage.GetPrimAtPath(anim.path))
        if not found or "rotations" not in tracks:
            continue
        other = by_path.get(anim.path)
        if other is None:
            raise InputError(f"has no SkelAnimation at {anim.path}, which INPUT has", file=output_path)
        if other.joints != anim.joints:
            raise InputError(f"its joints differ from INPUT's ({other.joint_count} against {anim.joint_count})",
                             file=output_path, prim=anim.path)
        curves = _tracks_of(other, out.stage.GetPrimAtPath(anim.path))
        curves = {n: (np.zeros(1) if t is None else t, v) for n, (t, v) in curves.items()}
        times = evaluation_times(tracks)
        rigs = make_rigs(anim, found, times, input_path, device)
        err = measure_error(tracks, curves, rigs=rigs, shell=bound.shell, device=device)
        per_time = err.max(axis=1)
        joints = []
        for b in found:
            joints += [(str(b.skeleton), str(j)) for j in b.query.GetJointOrder()]
        worst = err.max(axis=0)
        order = np.argsort(-worst, kind="stable")
        report[str(anim.path)] = {
            "skeletons": [str(b.skeleton) for b in found], "bound": bound.max_error, "shell": bound.shell,
            "meters_per_unit": bound.meters_per_unit, "max": float(per_time.max()),
            "p99": float(np.percentile(per_time, 99)), "within": float((per_time <= bound.max_error).mean()),
            "time_codes": int(times.size),
            "joints": [{"skeleton": joints[i][0], "joint": joints[i][1], "max": float(worst[i])} for i in order],
        }
    return report
