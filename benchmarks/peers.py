"""Peers that benchmarks run side by side with warpquat, on the same data.

Each peer is a callable factory: make(keys (K, J, 4) float32, key_times (K,), sample_times (F,))
returns (run, fetch): run() does the timed work, fetch() returns (F, J, 4) xyzw float64
for the accuracy check (not timed). Peers whose library is missing are skipped.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from warpquat import reference as R


@wp.kernel
def _builtin_slerp(keys: wp.array2d(dtype=wp.quatf), seg: wp.array(dtype=wp.int32), frac: wp.array(dtype=wp.float32),
                   out: wp.array2d(dtype=wp.quatf)):
    f, j = wp.tid()
    i = seg[f]
    i1 = wp.min(i + 1, keys.shape[0] - 1)
    out[f, j] = wp.quat_slerp(keys[i, j], keys[i1, j], frac[f])


def warp_builtin_slerp(keys, key_times, sample_times, device):
    """Warp's wp.quat_slerp in a plain kernel (one thread per frame and joint)."""
    seg_np, u_np = R.segments(key_times, sample_times)
    k = wp.array(keys, dtype=wp.quatf, device=device)
    seg = wp.array(seg_np.astype(np.int32), device=device)
    frac = wp.array(u_np.astype(np.float32), device=device)
    out = wp.empty((sample_times.size, keys.shape[1]), dtype=wp.quatf, device=device)

    def run():
        wp.launch(_builtin_slerp, dim=out.shape, inputs=[k, seg, frac, out], device=device)

    return run, lambda: out.numpy().astype(np.float64)


def torch_slerp(keys, key_times, sample_times, device):
    """A vectorised PyTorch shortest-path SLERP (acos/sin with a small-angle fallback)."""
    import torch

    dev = "cuda" if str(device).startswith("cuda") else "cpu"
    seg_np, u_np = R.segments(key_times, sample_times)
    k = torch.as_tensor(keys, device=dev)
    seg = torch.as_tensor(seg_np, device=dev)
    seg1 = torch.clamp(seg + 1, max=keys.shape[0] - 1)
    u = torch.as_tensor(u_np.astype(np.float32), device=dev)[:, None, None]
    result = {}

    def run():
        q0, q1 = k[seg], k[seg1]
        d = (q0 * q1).sum(-1, keepdim=True)
        q1 = torch.where(d < 0, -q1, q1)
        d = d.abs().clamp(max=1.0)
        w = torch.acos(d)
        s = torch.sin(w)
        small = s < 1e-4
        c0 = torch.where(small, 1 - u, torch.sin((1 - u) * w) / s)
        c1 = torch.where(small, u, torch.sin(u * w) / s)
        result["out"] = c0 * q0 + c1 * q1
        if dev == "cuda":
            torch.cuda.synchronize()

    return run, lambda: result["out"].double().cpu().numpy()


def numpy_quaternion_slerp(keys, key_times, sample_times, device=None):
    """numpy-quaternion's slerp_vectorized ufunc on pre-gathered, hemisphere-aligned pairs."""
    import quaternion

    seg_np, u_np = R.segments(key_times, sample_times)
    seg1 = np.minimum(seg_np + 1, keys.shape[0] - 1)
    q0 = keys[seg_np].astype(np.float64)
    q1 = R.hemisphere(q0, keys[seg1])
    a = quaternion.from_float_array(q0[..., [3, 0, 1, 2]])
    b = quaternion.from_float_array(q1[..., [3, 0, 1, 2]])
    tau = np.broadcast_to(u_np[:, None], a.shape)
    result = {}

    def run():
        result["out"] = np.slerp_vectorized(a, b, tau)

    return run, lambda: quaternion.as_float_array(result["out"])[..., [1, 2, 3, 0]]


def numpy_vectorized_slerp(keys, key_times, sample_times, device=None):
    """warpquat's float64 NumPy reference (vectorised NumPy)."""
    result = {}

    def run():
        result["out"] = R.sample(keys, key_times, sample_times, method="slerp")

    return run, lambda: result["out"]


def scipy_slerp(keys, key_times, sample_times, device=None):
    """scipy.spatial.transform.Slerp, one object per joint."""
    from scipy.spatial.transform import Rotation, Slerp

    times = np.clip(sample_times, key_times[0], key_times[-1])
    slerps = [Slerp(key_times, Rotation.from_quat(keys[:, j].astype(np.float64))) for j in range(keys.shape[1])]
    result = {}

    def run():
        result["out"] = np.stack([s(times).as_quat() for s in slerps], axis=1)

    return run, lambda: result["out"]


def usd_get_loop(keys, key_times, sample_times, device=None):
    """USD's own value resolution: Attribute.Get(t) on quatf[] time samples (C++ GfSlerp)."""
    from pxr import Sdf, Usd, Vt

    stage = Usd.Stage.CreateInMemory()
    attr = stage.DefinePrim("/Anim").CreateAttribute("rotations", Sdf.ValueTypeNames.QuatfArray)
    with Sdf.ChangeBlock():
        for k, t in enumerate(key_times):
            attr.Set(Vt.QuatfArray.FromNumpy(np.ascontiguousarray(keys[k])), Usd.TimeCode(float(t)))
    codes = [Usd.TimeCode(float(t)) for t in sample_times]
    result = {}

    def run():
        assert stage  # the stage must outlive its attribute
        result["out"] = [attr.Get(c) for c in codes]

    return run, lambda: np.stack([np.asarray(v) for v in result["out"]]).astype(np.float64)


CPU_PEERS = {
    "numpy-quaternion": numpy_quaternion_slerp,
    "numpy (vectorised, f64)": numpy_vectorized_slerp,
    "scipy Slerp": scipy_slerp,
    "USD Attribute.Get": usd_get_loop,
}
