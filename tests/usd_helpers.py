"""Building small USD files for tests, and reading values back through USD itself."""

from __future__ import annotations

import numpy as np
from pxr import Sdf, Usd, UsdSkel, Vt


def write_animation(path, rotations, rotation_times, *, translations=None, translation_times=None,
                    scales=None, tcps=24.0, fps=None, prim="/Root/Skel/Anim", joints=None, extra=True):
    """A SkelRoot/Skeleton/SkelAnimation file; rotations (K, J, 4) xyzw, translations (K2, J, 3),
    scales (J, 3) as the attribute's default (UsdSkel poses joints only from all three)."""
    stage = Usd.Stage.CreateNew(str(path))
    stage.SetTimeCodesPerSecond(tcps)
    if fps is not None:
        stage.SetFramesPerSecond(fps)
    root = UsdSkel.Root.Define(stage, "/Root")
    skel = UsdSkel.Skeleton.Define(stage, "/Root/Skel")
    anim = UsdSkel.Animation.Define(stage, prim)
    count = rotations.shape[1]
    names = joints or [f"j{i}" if i == 0 else f"j0/j{i}" for i in range(count)]
    skel.GetJointsAttr().Set(names)
    anim.GetJointsAttr().Set(names)
    UsdSkel.BindingAPI.Apply(skel.GetPrim()).CreateAnimationSourceRel().SetTargets([Sdf.Path(prim)])
    attr = anim.GetRotationsAttr()
    for k, t in enumerate(rotation_times):
        attr.Set(Vt.QuatfArray.FromNumpy(np.ascontiguousarray(rotations[k], dtype=np.float32)), float(t))
    if translations is not None:
        tr = anim.GetTranslationsAttr()
        for k, t in enumerate(translation_times):
            tr.Set(Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(translations[k], dtype=np.float32)), float(t))
    if scales is not None:
        anim.GetScalesAttr().Set(Vt.Vec3hArray.FromNumpy(np.ascontiguousarray(scales, dtype=np.float16)))
    if extra:  # things the writer must keep
        root.GetPrim().SetMetadata("comment", "keep me")
        root.GetPrim().CreateAttribute("userProperties:note", Sdf.ValueTypeNames.String).Set("untouched")
        vs = root.GetPrim().GetVariantSets().AddVariantSet("look")
        vs.AddVariant("a")
        vs.AddVariant("b")
        vs.SetVariantSelection("a")
    stage.GetRootLayer().Save()
    return path


def usd_values(path, prim, attribute, times):
    """What USD itself shows at `times` (its own value resolution), as an (F, N, C) array."""
    stage = Usd.Stage.Open(str(path))
    attr = stage.GetPrimAtPath(prim).GetAttribute(attribute)
    return np.stack([np.asarray(attr.Get(Usd.TimeCode(float(t))), dtype=np.float64) for t in times])


def skel_animations(path):
    stage = Usd.Stage.Open(str(path))
    return stage, [p for p in stage.Traverse() if p.IsA(UsdSkel.Animation)]


def normalized_copy(src, dst):
    """`src` flattened to `dst` with every SkelAnimation rotation sample made unit length.

    USD's GfSlerp does not normalise, so between keys that are off unit length by eps it
    shows a path up to about eps rad away from the great arc of the rotations themselves.
    """
    stage = Usd.Stage.Open(str(src))
    layer = stage.Flatten()
    for prim in stage.Traverse():
        if prim.IsA(UsdSkel.Animation):
            path = prim.GetPath().AppendProperty("rotations")
            for t in layer.ListTimeSamplesForPath(path):
                q = np.asarray(layer.QueryTimeSample(path, t), dtype=np.float64)
                q /= np.linalg.norm(q, axis=-1, keepdims=True)
                layer.SetTimeSample(path, t, Vt.QuatfArray.FromNumpy(q.astype(np.float32)))
    layer.Export(str(dst))
    return dst


def max_non_unit(path):
    stage, prims = skel_animations(path)
    worst = 0.0
    for prim in prims:
        attr = prim.GetAttribute("rotations")
        for t in attr.GetTimeSamples():
            worst = max(
                worst, float(np.abs(np.linalg.norm(np.asarray(attr.Get(t), dtype=np.float64), axis=-1) - 1).max())
            )
    return worst


def write_crowd(path, specs, rng, *, translations=False):
    """A stage of several SkelAnimations, each with its own key times: specs maps a prim path
    to (key times, joint count); random unit rotations (and translations) at 24 fps."""
    from .conftest import random_unit_quats

    stage = Usd.Stage.CreateNew(str(path))
    stage.SetTimeCodesPerSecond(24)
    for prim, (times, joints) in specs.items():
        anim = UsdSkel.Animation.Define(stage, prim)
        anim.GetJointsAttr().Set([f"j{i}" for i in range(joints)])
        for t in times:
            rotations = random_unit_quats(rng, (joints,), np.float32)
            anim.GetRotationsAttr().Set(Vt.QuatfArray.FromNumpy(rotations), float(t))
            if translations:
                anim.GetTranslationsAttr().Set(
                    Vt.Vec3fArray.FromNumpy(rng.normal(size=(joints, 3)).astype(np.float32)), float(t))
    stage.GetRootLayer().Save()
    return path
