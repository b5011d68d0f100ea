"""Where a one-shot call's time goes on CUDA: each kernel, copy and fill, and the host between.

    python benchmarks/cuda_profile.py [--joints 1024] [--keys 10000,1000] [--parts oneshot,phases,reduce] [--pool keep]

For each case (a one-shot wq.sample on device arrays, set-up included) it prints the
wall time, the device time of each activity Warp records (wp.timing_begin: kernels, copies,
fills), summed by name, and the host functions that took the most time of their own
(cProfile). "phases": the host's time in each step of the one-shot call (wq.sample's own
steps, nothing synchronised between them) to the moment its sampling launch returns, then to
its checks' readback (which waits for the device), medians of 21, at 10 frames a key and
for a 1-joint, 10-key call (the host's cost alone). "reduce": the same as "oneshot" for
reduce_keys of bench_cuda's 200-joint rig. --pool keep: with the memory pool keeping freed
memory, as the command line sets it (default: CUDA's default, keeping none). Needs CUDA.
"""

from __future__ import annotations

import collections
import cProfile
import io
import pstats
import re
import sys
import time
from pathlib import Path

import numpy as np
import warp as wp

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_cuda import reduce_case
from bench_kernels import make_data
from options import parse_options

import warpquat as wq
from usd_io.warp_setup import KEEP_FREED_SHARE, keep_freed_device_memory
from warpquat.reduce import reduce_keys


def profiled(fn, device, label: str) -> None:
    """Run fn once to warm up, then once timed (wall), once under Warp's activity timing and
    once under cProfile; print the three."""
    fn()
    wp.synchronize_device(device)
    t0 = time.perf_counter()
    fn()
    wp.synchronize_device(device)
    wall = time.perf_counter() - t0
    wp.timing_begin(cuda_filter=wp.TIMING_ALL)
    fn()
    results = wp.timing_end()
    by_name = collections.defaultdict(lambda: [0.0, 0])
    for r in results:
        by_name[r.name][0] += r.elapsed
        by_name[r.name][1] += 1
    busy = sum(v[0] for v in by_name.values())
    print(f"\n## {label}: wall {wall * 1e3:.3f} ms, device activity {busy:.3f} ms in {len(results)} activities")
    for name, (ms, n) in sorted(by_name.items(), key=lambda kv: -kv[1][0])[:14]:
        print(f"  {ms:8.3f} ms  x{n:<3d} {name}")
    profile = cProfile.Profile()
    profile.enable()
    fn()
    wp.synchronize_device(device)
    profile.disable()
    text = io.StringIO()
    pstats.Stats(profile, stream=text).sort_stats("tottime").print_stats(12)
    lines = [ln for ln in text.getvalue().splitlines() if ln.strip()]
    start = next(i for i, ln in enumerate(lines) if ln.lstrip().startswith("ncalls"))
    print("  host (cProfile, tottime):")
    for ln in lines[start : start + 13]:
        print("   ", re.sub(r"\S*/(\S+:\d+\()", r"\1", ln)[:130])


def phase_times(device, keys, key_times, sample_times, method: str, repeats: int = 21) -> list[float]:
    """Medians (ms) of the host's time in each step of wq.sample on device arrays (as
    oneshot._sampled_once runs them: "times" is the times' checks and snap, one launch),
    unsynchronised, and of their total."""
    from warpquat._host import _times_on_device, snapped_and_checked
    from warpquat.oneshot import _checks_where_read
    from warpquat.sampling import Sampler

    steps = []
    for _ in range(repeats + 1):
        wp.synchronize_device(device)
        t = [time.perf_counter()]
        as_given = _checks_where_read(keys, sample_times, {"method": method})
        sampler = Sampler._unresolved(keys, key_times, method=method, keys_as_given=as_given, key_times_later=True)
        t.append(time.perf_counter())
        times = _times_on_device(sample_times, "sample_times", device, strictly_increasing=False,
                                 checks=sampler._checks, check=False)
        times = snapped_and_checked(sampler._key_times, times, sampler._checks, check_key_times=True)
        t.append(time.perf_counter())
        plan = sampler.plan(times.shape[0], single_use=True, keys_as_given=as_given)
        t.append(time.perf_counter())
        sampler.sample_device(times, plan=plan, snapped=True)
        t.append(time.perf_counter())
        sampler._checks.resolve()
        t.append(time.perf_counter())
        steps.append(np.diff(t).tolist() + [t[-1] - t[0]])
    return [1e3 * float(np.median(column)) for column in zip(*steps[1:])]


def main(argv=None) -> int:
    args = parse_options(__doc__, argv, joints=1024, keys="10000,1000", parts="oneshot,reduce", pool="default")
    wp.config.quiet = True
    wp.init()
    device = wq.resolve_device("auto")
    if args.pool == "keep":
        keep_freed_device_memory(KEEP_FREED_SHARE)
    print(f"# cuda_profile, warp {wp.__version__}, {device.alias} {device.name}, memory pool: {args.pool}")
    if "oneshot" in args.parts:
        for keys in (int(k) for k in str(args.keys).split(",")):
            frames = 100_000
            q, kt, st = make_data(np.random.default_rng(3), args.joints, frames, keys, smooth=True)
            kd = wp.array(q, dtype=wp.quatf, device=device)
            ktd = wp.array(kt, dtype=wp.float64, device=device)
            std = wp.array(st, dtype=wp.float64, device=device)
            for method, evaluation in (("slerp", "auto"), ("bezier", "exact"), ("bezier", "fitted")):
                def one(method=method, evaluation=evaluation, kd=kd, ktd=ktd, std=std):
                    wq.sample(kd, ktd, std, method=method, bezier_evaluation=evaluation)
                profiled(one, device, f"one-shot {method} {evaluation}, {args.joints} joints x {keys} keys -> "
                                      f"{frames} frames ({frames // keys} a key)")
    if "phases" in args.parts:
        print("\n| one-shot phases (median ms) | Sampler | times | plan | sampling launch | checks' readback | total |"
              "\n|---|---|---|---|---|---|---|")
        for joints, keys in ((args.joints, int(str(args.keys).split(",")[0])), (1, 10)):
            q, kt, st = make_data(np.random.default_rng(3), joints, keys * 10, keys, smooth=True)
            arrays = (wp.array(q, dtype=wp.quatf, device=device), wp.array(kt, dtype=wp.float64, device=device),
                      wp.array(st, dtype=wp.float64, device=device))
            for method in ("slerp", "bezier"):
                print(f"| {method}, {joints} joints x {keys} keys -> {keys * 10} | "
                      + " | ".join(f"{ms:.3f}" for ms in phase_times(device, *arrays, method)) + " |", flush=True)
    if "reduce" in args.parts:
        tracks, rig_of = reduce_case(200, 10000)
        rig = rig_of(device)
        profiled(lambda: reduce_keys(tracks, rigs=[rig], max_error=0.1, shell=3.0, device=device), device,
                 "reduce_keys, 200 joints x 10000 keys, 0.1 units")
    return 0


if __name__ == "__main__":
    sys.exit(main())
