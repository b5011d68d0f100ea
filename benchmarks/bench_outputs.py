"""Calls that return a new array, as users make them, beside the same work into memory
written before (the kernels' steady state): what a fresh output's first writes cost.

    python3 benchmarks/bench_outputs.py [--joints 1024] [--keys 1000] [--frames 10000] [--repeats 5]

Rows (CPU, all cores): a Sampler's call returning a new NumPy array (slerp, bezier), the
same into a preallocated output (`sample_device(times, out)`); a Bezier sampler's set-up
(normalised keys, alignment, handles: new arrays of the keys' size); FK `world_transforms`
with a new output and into `out=` (31 joints x 20,000 frames, 60 MB of float64). Medians of
--repeats after one warm-up call.
"""

from __future__ import annotations

import datetime as _dt
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import warp as wp

sys.path.insert(0, str(Path(__file__).resolve().parent))
from options import parse_options

import warpquat as wq
from warpquat import kinematics

CMU_PARENTS = [-1, 0, 1, 2, 3, 4, 0, 6, 7, 8, 9, 0, 11, 12, 13, 14, 15, 13, 17, 18, 19, 20, 21, 20, 13, 24, 25, 26, 27,
               28, 27]


def median_ms(fn, repeats: int) -> float:
    fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times) * 1e3


def main(argv=None) -> int:
    args = parse_options(__doc__, argv, joints=1024, keys=1000, frames=10000, repeats=5)
    wp.config.quiet = True
    wp.init()
    cpu = wp.get_device("cpu")
    rng = np.random.default_rng(3)
    keys = rng.normal(size=(args.keys, args.joints, 4)).astype(np.float32)
    key_times = np.arange(args.keys, dtype=np.float64)
    times = np.linspace(0, args.keys - 1, args.frames)
    mb = args.frames * args.joints * 16 / 1e6
    print(f"# bench_outputs, {_dt.datetime.now(_dt.timezone.utc):%Y-%m-%d %H:%M} UTC, warp {wp.__version__}, "
          f"numpy {np.__version__}; {args.joints} joints x {args.keys} keys -> {args.frames} frames ({mb:.0f} MB out)")
    print("\n| call | new output | into memory written before | new / before |\n|---|---:|---:|---:|")
    for method in ("slerp", "bezier"):
        sampler = wq.Sampler(keys, key_times, method=method, device="cpu")
        st = wp.array(times, dtype=wp.float64, device=cpu)
        out = sampler.sample_device(st)
        fresh = median_ms(lambda sampler=sampler: sampler(times), args.repeats)
        steady = median_ms(lambda sampler=sampler, st=st, out=out: sampler.sample_device(st, out), args.repeats)
        print(f"| Sampler({method})(times) | {fresh:.1f} ms | {steady:.1f} ms | {fresh / steady:.2f}x |", flush=True)
    setup = median_ms(lambda: wq.Sampler(keys, key_times, method="bezier", device="cpu"), args.repeats)
    print(f"| Sampler(method='bezier') set-up, {keys.shape[0] * keys.shape[1]:,} keys | {setup:.1f} ms | | |")
    frames = 20000
    q = rng.normal(size=(frames, 31, 4)).astype(np.float32)
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    t = rng.normal(size=(frames, 31, 3)).astype(np.float32)
    s = np.ones((frames, 31, 3), np.float32)
    rig = kinematics.make_rig(np.array(CMU_PARENTS), device="cpu")
    arrays = kinematics.local_arrays(q, t, s, 31, cpu)
    into = kinematics.world_transforms(rig, *arrays)
    fresh = median_ms(lambda: kinematics.world_transforms(rig, *arrays), args.repeats)
    steady = median_ms(lambda: kinematics.world_transforms(rig, *arrays, out=into), args.repeats)
    print(f"| FK world_transforms, 31 joints x {frames:,} frames | {fresh:.1f} ms | {steady:.1f} ms | "
          f"{fresh / steady:.2f}x |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
