"""`warpquat reduce`: the fewest time codes USD needs to show the same motion, within a
bound in world units, through UsdSkel's own bindings, topology and rest transforms."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pxr import Sdf, Usd, UsdGeom, UsdSkel

from warpquat.kinematics import Rig, make_rig
from warpquat.reduce import ATTRIBUTES, ReducedKeys, evaluation_times, reduce_keys

from .errors import InputError
from .reader import Animation, AnimationFile
from .writer import (
    atomic_output,
    commit_layer,
    copy_root_layer,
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


def stage_bound(stage: Usd.Stage, *, max_error: float | None = None, shell: float | None = None,
                max_angle: float | None = None) -> Bound:
    """The bound in the stage's units: the given distances as they are, the defaults (ACL's
    0.01 cm and 3 cm) converted with metersPerUnit."""
    mpu = float(UsdGeom.GetStageMetersPerUnit(stage))
    per_cm = 0.01 / mpu
    return Bound(max_error=DEFAULT_MAX_ERROR_CM * per_cm if max_error is None else float(max_error),
                 shell=DEFAULT_SHELL_CM * per_cm if shell is None else float(shell),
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
            tracks[name] = (anim.tracks[name].times, anim.tracks[name].values)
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
                ensure_attribute_specs(layer, res.animation.path, {n: res.animation.tracks[n] for n in res.times})
        with Sdf.ChangeBlock():
            for res in results:
                for name, kept in (res.result.kept.items() if res.result else ()):
                    track = res.animation.tracks[name]
                    set_time_samples(layer, res.animation.path.AppendProperty(name), str(track.type_name),
                                     track.times[kept], track.values[kept])
            stamp_layer(layer, stamp)
        commit_layer(layer, anim_file, dst, tmp_dir)
    return dst


def reduce_and_write(anim_file: AnimationFile, output_path, bound: Bound, *, device=None, stamp: bool = True,
                     progress=None) -> list[ReducedAnimation]:
    """Reduce every animation of `anim_file` (:func:`reduce_file`) and write OUTPUT
    (:func:`write_reduced`), its root layer stamped with what made it."""
    from .stamp import make_stamp

    results = reduce_file(anim_file, bound, device=device, progress=progress)
    options = {"command": "reduce", "max_error": bound.max_error, "shell": bound.shell,
               "max_angle": bound.max_angle_deg, "prim": anim_file.prim}
    write_reduced(anim_file, results, output_path, stamp=make_stamp(anim_file.path, options) if stamp else None)
    return results
