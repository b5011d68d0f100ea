"""Compare CUDA with CPU results of every method on random data (and both with float64).

    python benchmarks/cuda_check.py [--joints 256] [--keys 64] [--frames 4096]

Needs no pxr. Prints one line per method and dtype: max angle CUDA vs CPU, and each
against the float64 NumPy reference; exits 1 if CUDA differs from CPU beyond tolerance.
"""

from __future__ import annotations

import sys
import time

import numpy as np
import warp as wp
from options import parse_options  # the script's folder is on sys.path
from variants import sample_with, sampling_variant

import warpquat as wq
from warpquat import reference as R


def main(argv=None) -> int:
    args = parse_options(__doc__, argv, joints=256, keys=64, frames=4096, seed=2026)
    if not wp.is_cuda_available():
        print("cuda_check: no CUDA device; nothing to compare", file=sys.stderr)
        return 2
    rng = np.random.default_rng(args.seed)
    keys = rng.normal(size=(args.keys, args.joints, 4))
    keys /= np.linalg.norm(keys, axis=-1, keepdims=True)
    key_times = np.cumsum(rng.uniform(0.2, 2.0, size=args.keys))
    sample_times = rng.uniform(key_times[0] - 1, key_times[-1] + 1, size=args.frames)
    cuda = wp.get_device("cuda")
    print(f"device: {cuda.name} ({cuda.alias}); warp {wp.config.version}; "
          f"{args.keys} keys x {args.joints} joints -> {args.frames} frames; {time.strftime('%Y-%m-%d %H:%M %Z')}")
    tol = {np.float32: 2e-6, np.float64: 1e-12}
    failed = False
    for method in wq.METHODS:
        ref = R.sample(keys, key_times, sample_times, method=method)
        for dtype in (np.float32, np.float64):
            k = keys.astype(dtype)
            on_cpu = wq.sample(k, key_times, sample_times, method=method, device="cpu")
            on_cuda = wq.sample(k, key_times, sample_times, method=method, device="cuda")
            if method == "lerp":
                diff = float(np.abs(on_cuda - on_cpu).max())
                err = float(np.abs(on_cuda - ref).max())
            else:
                diff = float(R.rotation_angle(on_cuda, on_cpu).max())
                err = float(R.rotation_angle(on_cuda, ref).max())
            limit = tol[dtype] * (5 if method == "bezier" else 1)
            ok = diff <= limit and err <= limit
            failed |= not ok
            unit = "abs" if method == "lerp" else "rad"
            print(
                f"{method:7s} {np.dtype(dtype).name:8s} cuda-vs-cpu {diff:.3e} {unit}  "
                f"cuda-vs-float64-ref {err:.3e} {unit}  {'ok' if ok else 'FAIL'}"
            )
    # a wp.array in stays on the GPU
    wk = wp.array(keys.astype(np.float32), dtype=wp.quatf, device=cuda)
    out = wq.sample(wk, wp.array(key_times, dtype=wp.float64, device=cuda),
                    wp.array(sample_times, dtype=wp.float64, device=cuda), method="slerp")
    same = float(
        R.rotation_angle(out.numpy(), wq.sample(keys.astype(np.float32), key_times, sample_times, device="cpu")).max()
    )
    print(f"wp.array path: out on {out.device}, dtype {out.dtype.__name__}, vs cpu {same:.3e} rad")
    for form in ("arc", "polynomial", "trigonometric"):
        got = wq.sample(keys.astype(np.float32), key_times, sample_times, slerp_form=form, device="cuda")
        err = float(R.rotation_angle(got, R.sample(keys, key_times, sample_times)).max())
        failed |= err > 2e-6
        print(f"slerp_form={form:13s} cuda-vs-float64-ref {err:.3e} rad")
    # smooth keys: the Bezier's branch-free inner levels (every control leg under SHORT_ARC)
    smooth = R.normalize(
        rng.normal(size=(1, keys.shape[1], 4)) + np.cumsum(rng.normal(size=keys.shape) * 0.005, axis=0)
    )
    on_gpu = wq.Sampler(smooth.astype(np.float32), key_times, method="bezier", device="cuda")
    got = on_gpu(sample_times)
    cpu = wq.sample(smooth.astype(np.float32), key_times, sample_times, method="bezier", device="cpu")
    diff = float(R.rotation_angle(got, cpu).max())
    err = float(R.rotation_angle(got, R.sample(smooth, key_times, sample_times, method="bezier")).max())
    failed |= not (diff <= 1e-5 and err <= 1e-5)
    print(f"bezier, smooth keys (inner levels: {on_gpu.plan(sample_times.size).inner}) cuda-vs-cpu {diff:.3e} rad  "
          f"cuda-vs-float64-ref {err:.3e} rad")
    # the curve fitted once per segment (smooth keys: one piece; the random keys: one or two):
    # CUDA against the CPU's fit
    for name, k in (("smooth", smooth), ("random", keys)):
        fitted = wq.Sampler(k.astype(np.float32), key_times, method="bezier", device="cuda", bezier_evaluation="fitted",
                            block=wq.plan.CUDA_BEZIER_BLOCK)  # (CUDA's default, named for the lean loop below)
        got = fitted(sample_times)
        cpu = wq.sample(k.astype(np.float32), key_times, sample_times, method="bezier", device="cpu",
                        bezier_evaluation="fitted")
        diff = float(R.rotation_angle(got, cpu).max())
        err = float(R.rotation_angle(got, R.sample(k, key_times, sample_times, method="bezier")).max())
        misses, pieces = fitted.fit_misses()
        failed |= not (diff <= 1e-5 and err <= 2e-6)
        per_segment = pieces / ((fitted.key_count - 1) * fitted.joint_count)
        # the CPU's build with one joint a thread cuts the segments alike and counts alike
        # (float rounding may put a leg on the other side of a threshold, or a check's error)
        alike = wq.Sampler(k.astype(np.float32), key_times, method="bezier", device="cpu", bezier_evaluation="fitted",
                           block=wq.plan.CUDA_BEZIER_BLOCK)
        cpu_misses, cpu_pieces = alike.fit_misses()
        same_counts = abs(cpu_pieces - pieces) <= 2 + pieces // 1000 and abs(cpu_misses - misses) <= 2 + misses // 10
        # the default, the lean loop (pointer addressing, 16-byte stores: CUDA code of its own)
        # with its piece switch in place, writes the bits of the plain loop and of the lean
        # loop without the switch
        lean_same = True
        st = wp.array(sample_times, dtype=wp.float64, device=fitted.device)
        for family in ("bezier_fit", "bezier_fit_lean"):
            kernel = sampling_variant(family, terms=fitted._fit.terms)
            lean_same &= bool(np.array_equal(sample_with(fitted, kernel, st).numpy(), got))
        failed |= not (same_counts and lean_same)
        print(
            f"bezier fitted, {name} keys ({fitted._fit.terms} terms, {per_segment:.2f} pieces a segment, "
            f"{misses}/{pieces} exact; the CPU's {cpu_misses}/{cpu_pieces}) "
            f"cuda-vs-cpu {diff:.3e} rad  cuda-vs-float64-ref {err:.3e} rad  "
            f"plain, lean and switch loops same bits: {lean_same}"
        )
    sampler = wq.Sampler(keys.astype(np.float32), key_times, method="bezier", device="cuda")
    whole = sampler(sample_times)
    chunks = np.concatenate([b.copy() for _, _, b in sampler.iter_chunks(sample_times, chunk_frames=1000)])
    same = bool(np.array_equal(chunks, whole))
    failed |= not same
    print(f"iter_chunks on cuda (1000-frame chunks, overlapped copy-back) equals one launch: {same}")
    print("RESULT:", "FAIL" if failed else "all methods agree")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
