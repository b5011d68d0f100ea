"""Forward kinematics of UsdSkel-style skeletons, many frames in one launch.

Matrices at this boundary are USD's: row vectors, p' = p M, the translation in row 3, so
that a joint's skeleton-space transform is its local one times its parent's
(UsdSkelConcatJointTransforms) and its world transform that times the skeleton prim's
local-to-world. Local transforms come from (translation, rotation, scale) as UsdSkel makes
them: scale, then rotate, then translate.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, get_args

import numpy as np
import warp as wp

from ._cores import cpu_threads
from ._host import _over_frame_ranges, float_array, new_array, resolve_device
from ._kernels import lazy

fk_k = lazy("fk")


@dataclass(frozen=True)
class Rig:
    """A skeleton's topology and what drives each joint, on a device (see :func:`make_rig`).

    joint_count is the skeleton's J; animated_count the animation's A, whose joint a drives
    the skeleton joints j with joint_map[j] == a; skeleton the kernels' struct (source,
    parent, rest and root transforms in column-vector form).
    """

    joint_count: int
    animated_count: int
    root_count: int  # 1, or one root transform per frame
    skeleton: fk_k.Skeleton
    device: wp.Device


def _as_matrices(value, name: str, leading: tuple) -> np.ndarray:
    arr = float_array(value, name).astype(np.float64)
    if arr.shape[-2:] != (4, 4) or arr.shape[:-2] not in leading:
        want = " or ".join(str(s + (4, 4)) for s in leading)
        raise ValueError(f"{name} must have shape {want}; got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} must be finite")
    return arr


def _column_form(m: np.ndarray, device) -> tuple[wp.array, wp.array]:
    """USD row-vector 4x4 matrices (..., 4, 4) -> (C, t) arrays of mat33d and vec3d."""
    m = m.reshape(-1, 4, 4)
    c = np.ascontiguousarray(np.swapaxes(m[:, :3, :3], 1, 2))
    t = np.ascontiguousarray(m[:, 3, :3])
    return wp.array(c, dtype=wp.mat33d, device=device), wp.array(t, dtype=wp.vec3d, device=device)


def make_rig(parents, *, animated_count: int | None = None, joint_map=None, rest_transforms=None,
             root_transforms=None, frame_count: int | None = None, device=None) -> Rig:
    """Validate a skeleton and put it on the device.

    Parameters
    ----------
    parents : array_like of int, shape (J,)
        Each joint's parent index, -1 for a root; a parent comes before its children
        (parents[j] < j), as UsdSkel's topology requires.
    animated_count : int, optional
        A, the animation's joint count; default J.
    joint_map : array_like of int, shape (J,), optional
        The animated joint that drives each skeleton joint, -1 for one the animation does
        not drive; default the identity (A == J).
    rest_transforms : array_like, shape (J, 4, 4), optional
        Local rest transforms (USD row vectors), for joints the animation does not drive.
    root_transforms : array_like, shape (4, 4) or (F, 4, 4), optional
        The skeleton prim's local-to-world, once or per frame; default the identity
        (skeleton space).
    frame_count : int, optional
        F, required to check per-frame root_transforms.
    """
    par = np.asarray(parents)
    if not np.issubdtype(par.dtype, np.integer) or par.ndim != 1:
        raise ValueError(f"parents must be a 1-D array of ints; got dtype {par.dtype}, shape {par.shape}")
    joints = par.size
    bad = np.flatnonzero((par >= np.arange(joints)) | (par < -1))
    if bad.size:
        j = int(bad[0])
        raise ValueError(f"parents[{j}] must be -1 or a joint before it (0..{j - 1}); got {int(par[j])}")
    if joint_map is None:
        src = np.arange(joints)
        animated = joints if animated_count is None else animated_count
        if animated != joints:
            raise ValueError(f"joint_map is required when the animation's {animated} joints are not the skeleton's "
                             f"{joints}")
    else:
        src = np.asarray(joint_map)
        if not np.issubdtype(src.dtype, np.integer) or src.shape != (joints,):
            raise ValueError(f"joint_map must have one int per joint, shape ({joints},); got dtype {src.dtype}, "
                             f"shape {src.shape}")
        animated = int(src.max(initial=-1)) + 1 if animated_count is None else animated_count
        out = np.flatnonzero((src < -1) | (src >= animated))
        if out.size:
            j = int(out[0])
            raise ValueError(f"joint_map[{j}] must be -1 or an animated joint 0..{animated - 1}; got {int(src[j])}")
    rest = np.tile(np.eye(4), (joints, 1, 1))
    if rest_transforms is not None:
        rest = _as_matrices(rest_transforms, "rest_transforms", ((joints,),))
    elif (src < 0).any():
        raise ValueError(f"rest_transforms are required: joint {int(np.flatnonzero(src < 0)[0])} is not animated")
    root = np.eye(4)[None]
    if root_transforms is not None:
        leading = ((),) if frame_count is None else ((), (frame_count,))
        root = _as_matrices(root_transforms, "root_transforms", leading).reshape(-1, 4, 4)
    dev = resolve_device(device)
    skel = fk_k.Skeleton()
    skel.rest_c, skel.rest_t = _column_form(rest, dev)
    skel.root_c, skel.root_t = _column_form(root, dev)
    skel.source = wp.array(src.astype(np.int32), dtype=wp.int32, device=dev)
    skel.parent = wp.array(par.astype(np.int32), dtype=wp.int32, device=dev)
    return Rig(joint_count=joints, animated_count=animated, root_count=root.shape[0], skeleton=skel, device=dev)


def local_arrays(rotations, translations, scales, animated: int, device) -> tuple[wp.array, wp.array, wp.array]:
    """(F, A) quatf, vec3f, vec3f device arrays of the animation's local transforms;
    translations and scales may be None (zero and one)."""
    rot = float_array(rotations, "rotations").astype(np.float32)
    if rot.ndim != 3 or rot.shape[1:] != (animated, 4):
        raise ValueError(f"rotations must have shape (F, {animated}, 4) with (x, y, z, w) last; got shape {rot.shape}")
    frames = rot.shape[0]
    arrays = [rot]
    for name, value, fill in (("translations", translations, 0.0), ("scales", scales, 1.0)):
        if value is None:
            arrays.append(np.full((frames, animated, 3), fill, dtype=np.float32))
            continue
        arr = float_array(value, name).astype(np.float32)
        if arr.shape != (frames, animated, 3):
            raise ValueError(f"{name} must have shape ({frames}, {animated}, 3), as rotations; got shape {arr.shape}")
        arrays.append(arr)
    for name, arr in zip(("rotations", "translations", "scales"), arrays):
        if not np.isfinite(arr).all():
            raise ValueError(f"{name} must be finite")
    norms = np.linalg.norm(arrays[0].astype(np.float64), axis=-1)
    if (norms <= 1e-6).any():
        f, a = (int(i) for i in np.argwhere(norms <= 1e-6)[0])
        raise ValueError(f"rotations[{f}, {a}] must be a non-zero quaternion")
    # as they are, not normalised: UsdSkel makes its matrices from the stored quaternions
    return (wp.array(np.ascontiguousarray(arrays[0]), dtype=wp.quatf, device=device),
            wp.array(np.ascontiguousarray(arrays[1]), dtype=wp.vec3f, device=device),
            wp.array(np.ascontiguousarray(arrays[2]), dtype=wp.vec3f, device=device))


def _threads(device) -> int:
    return 1 if device.is_cuda else cpu_threads()


FkLayout = Literal["frames", "chains"]
FK_LAYOUTS: tuple[str, ...] = get_args(FkLayout)


def fk_layout(device, layout: str = "auto") -> str:
    """The FK kernel for a device: "frames" (a thread a frame, walking the joints in order:
    each joint composed once) on the CPU, "chains" (a thread a frame and joint, walking up
    its chain: coalesced, independent threads) on CUDA; or the one asked for."""
    if layout == "auto":
        return "chains" if device.is_cuda else "frames"
    if layout not in FK_LAYOUTS:
        raise ValueError(f"layout must be one of auto, {', '.join(FK_LAYOUTS)}; got {layout!r}")
    return layout


def world_transforms(rig: Rig, rotations: wp.array, translations: wp.array, scales: wp.array, *,
                     layout: str = "auto", out: tuple[wp.array, wp.array] | None = None):
    """(C, t) device arrays (F, J) of every joint's world transform (column-vector form):
    new ones, or `out` (mat33d and vec3d arrays of that shape on the rig's device) filled,
    for callers that run FK batch after batch into the same memory."""
    frames, dev = rotations.shape[0], rig.device
    shape = (frames, rig.joint_count)
    if out is None:
        world_c = new_array(shape, wp.mat33d, dev)
        world_t = new_array(shape, wp.vec3d, dev)
    else:
        world_c, world_t = out
        for name, arr, dtype in (("out[0]", world_c, wp.mat33d), ("out[1]", world_t, wp.vec3d)):
            if not isinstance(arr, wp.array) or arr.dtype != dtype or tuple(arr.shape) != shape or arr.device != dev:
                got = f"{getattr(arr, 'dtype', type(arr).__name__)} {getattr(arr, 'shape', '')}".strip()
                raise ValueError(f"{name} must be a {dtype.__name__} array of shape {shape} on {dev}; got {got}")
    if not frames:
        return world_c, world_t
    if fk_layout(dev, layout) == "chains":
        wp.launch(fk_k.fk_chains, dim=(frames, rig.joint_count), device=dev,
                  inputs=[rotations, translations, scales, rig.skeleton, world_c, world_t])
        return world_c, world_t
    index = wp.array(np.arange(frames, dtype=np.int32), dtype=wp.int32, device=dev)
    unused_points = wp.empty((1, 1, 4), dtype=wp.vec3f, device=dev)
    unused_origin = wp.empty(1, dtype=wp.vec3d, device=dev)
    unused_error = wp.empty((1, 1), dtype=wp.float32, device=dev)

    def launch(rot, tr, sc, idx, wc, wt):  # a row of the output per frame: it is its own scratch
        wp.launch(fk_k.fk_frames, dim=rot.shape[0], device=dev,
                  inputs=[rot, tr, sc, idx, rig.skeleton, wp.float64(0.0), fk_k.WORLD, wc, wt, unused_points,
                          unused_origin, unused_error])

    _over_frame_ranges(launch, frames, rig.joint_count * 4, _threads(dev), rotations, translations, scales, index,
                       world_c, world_t, load=(fk_k.fk_frames, dev))
    return world_c, world_t


def forward_kinematics(rotations, translations, scales, parents, *, joint_map=None, rest_transforms=None,
                       root_transforms=None, device=None, layout: str = "auto") -> np.ndarray:
    """Every joint's world transform at every frame, in one launch (one thread a frame).

    Parameters
    ----------
    rotations : array_like, shape (F, A, 4)
        The animation's local rotations, (x, y, z, w), as stored: not normalised, as UsdSkel
        makes its matrices from them (GfMatrix3f of the quaternion as it is, in float).
    translations, scales : array_like, shape (F, A, 3), or None
        Local translations (None: zero) and scales (None: one).
    parents : array_like of int, shape (J,)
        The skeleton's parent indices, -1 for a root, each before its children.
    joint_map, rest_transforms, root_transforms, device
        As for :func:`make_rig`: which animated joint drives each skeleton joint (default the
        identity), the local rest transforms of the others, the skeleton prim's
        local-to-world (default the identity: skeleton space).
    layout : {"auto", "frames", "chains"}, keyword-only
        The kernel (:func:`fk_layout`); the results agree to float64 rounding.

    Returns
    -------
    ndarray, shape (F, J, 4, 4), float64
        USD row-vector matrices, as UsdSkel's SkeletonQuery.ComputeJointWorldTransforms
        (and ComputeJointSkelTransforms with no root_transforms) gives them.
    """
    fk_layout(wp.get_device("cpu"), layout)  # an unknown layout fails before any work
    rot = np.asarray(rotations)
    frames = rot.shape[0] if rot.ndim == 3 else None
    animated = rot.shape[1] if rot.ndim == 3 else 0
    rig = make_rig(parents, animated_count=animated if joint_map is not None else None, joint_map=joint_map,
                   rest_transforms=rest_transforms, root_transforms=root_transforms, frame_count=frames,
                   device=device)
    arrays = local_arrays(rotations, translations, scales, rig.animated_count, rig.device)
    world_c, world_t = world_transforms(rig, *arrays, layout=layout)
    c, t = world_c.numpy(), world_t.numpy()
    out = np.zeros(c.shape[:2] + (4, 4))
    out[..., :3, :3] = np.swapaxes(c, -1, -2)
    out[..., 3, :3] = t
    out[..., 3, 3] = 1.0
    return out
