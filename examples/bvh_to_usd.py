"""Convert a BVH motion capture file into a UsdSkel SkelRoot/Skeleton/SkelAnimation.

    python examples/bvh_to_usd.py ../shared/data/bvh/cmu_walk.bvh examples/cmu_walk_120fps.usda

Time codes are BVH frames, so timeCodesPerSecond = framesPerSecond = 1 / Frame Time
(120 for CMU mocap). Joint rotations are joint-local (x, y, z, w) quaternions composed
from the Euler channels in the order they are listed; the root's position goes into its
translation, every other joint's translation is its constant OFFSET.
This is how the bundled example was made (warpquat's own code, on CMU data).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from pxr import Gf, Sdf, Usd, UsdGeom, UsdSkel, Vt

from warpquat import reference as R

AXES = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}


def parse_bvh(text: str):
    tokens = text.split()
    pos = 0
    joints = []  # (path, offset, channels)
    stack = []

    def take():
        nonlocal pos
        pos += 1
        return tokens[pos - 1]

    if take() != "HIERARCHY":
        raise ValueError("not a BVH file: no HIERARCHY")
    pending = None
    while True:
        tok = take()
        if tok in ("ROOT", "JOINT"):
            pending = take()
        elif tok == "End":
            take()  # "Site"
            pending = None
            depth = 1
            take()  # "{"
            while depth:
                t = take()
                depth += {"{": 1, "}": -1}.get(t, 0)
        elif tok == "{":
            path = "/".join([j[0].split("/")[-1] for j in stack] + [pending]) if stack else pending
            if stack:
                path = stack[-1][0] + "/" + pending
            joints.append([path, None, []])
            stack.append(joints[-1])
        elif tok == "OFFSET":
            stack[-1][1] = [float(take()) for _ in range(3)]
        elif tok == "CHANNELS":
            stack[-1][2] = [take() for _ in range(int(take()))]
        elif tok == "}":
            stack.pop()
        elif tok == "MOTION":
            break
    take()  # Frames:
    frames = int(take())
    take(), take()  # Frame Time:
    frame_time = float(take())
    width = sum(len(j[2]) for j in joints)
    data = np.array(tokens[pos : pos + frames * width], dtype=np.float64).reshape(frames, width)
    return joints, frame_time, data


def to_usd(joints, frame_time, data, out_path: Path) -> None:
    frames = data.shape[0]
    count = len(joints)
    rotations = np.tile(np.array([0.0, 0.0, 0.0, 1.0]), (frames, count, 1))
    translations = np.tile(np.array([j[1] for j in joints], dtype=np.float64), (frames, 1, 1))
    col = 0
    for j, (_, _, channels) in enumerate(joints):
        for name in channels:
            values = data[:, col]
            col += 1
            axis = name[0]
            if name.endswith("position"):
                translations[:, j, "XYZ".index(axis)] += values
            else:
                q = R.from_axis_angle(np.broadcast_to(AXES[axis], (frames, 3)), np.radians(values))
                rotations[:, j] = R.multiply(rotations[:, j], q)
    fps = round(1.0 / frame_time, 3)
    stage = Usd.Stage.CreateNew(str(out_path))
    stage.SetTimeCodesPerSecond(fps)
    stage.SetFramesPerSecond(fps)
    stage.SetStartTimeCode(0)
    stage.SetEndTimeCode(frames - 1)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    root = UsdSkel.Root.Define(stage, "/Walk")
    stage.SetDefaultPrim(root.GetPrim())
    skel = UsdSkel.Skeleton.Define(stage, "/Walk/Skeleton")
    anim = UsdSkel.Animation.Define(stage, "/Walk/Skeleton/Motion")
    names = [j[0] for j in joints]
    for prim in (skel, anim):
        prim.GetJointsAttr().Set(names)
    rest = [Gf.Matrix4d(1.0).SetTranslate(Gf.Vec3d(*j[1])) for j in joints]
    world = []
    index = {j[0]: i for i, j in enumerate(joints)}
    for i, (path, _, _) in enumerate(joints):
        parent = path.rsplit("/", 1)[0] if "/" in path else None
        world.append(rest[i] * world[index[parent]] if parent else rest[i])
    skel.GetRestTransformsAttr().Set(Vt.Matrix4dArray(rest))
    skel.GetBindTransformsAttr().Set(Vt.Matrix4dArray(world))
    UsdSkel.BindingAPI.Apply(skel.GetPrim()).CreateAnimationSourceRel().SetTargets([anim.GetPath()])
    scales = Vt.Vec3hArray.FromNumpy(np.ones((count, 3), dtype=np.float16))
    anim.GetScalesAttr().Set(scales)
    rot_attr, tr_attr = anim.GetRotationsAttr(), anim.GetTranslationsAttr()
    with Sdf.ChangeBlock():
        for f in range(frames):
            rot_attr.Set(Vt.QuatfArray.FromNumpy(rotations[f].astype(np.float32)), float(f))
            tr_attr.Set(Vt.Vec3fArray.FromNumpy(translations[f].astype(np.float32)), float(f))
    root.GetPrim().SetMetadata(
        "comment", "CMU motion capture (free for any use), converted by warpquat's examples/bvh_to_usd.py"
    )
    stage.GetRootLayer().Save()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("bvh", type=Path)
    parser.add_argument("output", type=Path)
    args = parser.parse_args(argv)
    joints, frame_time, data = parse_bvh(args.bvh.read_text())
    to_usd(joints, frame_time, data, args.output)
    print(f"{args.output}: {len(joints)} joints, {data.shape[0]} frames at {1 / frame_time:g} fps")
    return 0


if __name__ == "__main__":
    sys.exit(main())
