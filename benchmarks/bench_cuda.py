"""CUDA rows of the one-shot call, FK and reduce, against the device's write floor.

    python benchmarks/bench_cuda.py [--joints 1024] [--keys 10000] [--per-key 10,100] [--repeats 5]

- one-shot: set-up and one call together (as a job that samples once pays), at 10 frames
  a key (--per-key: at each rate, the frames kept), for slerp and bezier (exact, fitted,
  and what "auto" picks), as a share of the write floor (the copy bandwidth over the
  output's bytes): a fresh Sampler on device arrays and its sample_device into a given
  output, with CUDA's default memory pool (freed memory handed back at each
  synchronisation) and with the pool keeping it (the command line's set-up,
  usd_io.warp_setup); wq.sample, the one-shot call (its output allocated), with the pool
  keeping it; and the call alone (medians of 3 x --repeats runs, --repeats for the call);
- FK: world_transforms in both layouts (a thread a frame; a thread a frame and joint) on a
  31-joint CMU-like rig, as a share of the floor of its float64 output (96 bytes a joint);
- reduce: reduce_keys of a 200-joint x 10,000-key rig on CUDA beside the CPU, same process.

Needs only warp and numpy (no USD): it runs where usd-core is not installed.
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
from bench_kernels import copy_bandwidth, make_data
from options import parse_options

import warpquat as wq
from usd_io.warp_setup import KEEP_FREED_SHARE, keep_freed_device_memory
from warpquat import kinematics
from warpquat.reduce import reduce_keys


def timed(fn, device, repeats: int) -> float:
    fn()
    wp.synchronize_device(device)
    times = []
    for _ in range(repeats):
        wp.synchronize_device(device)
        t0 = time.perf_counter()
        fn()
        wp.synchronize_device(device)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


#: the one-shot rows: (method, label, options). slerp "auto": a Sampler takes the arc tables
#: at 10 frames a key, the one-shot wq.sample on CUDA the polynomial form, its keys checked
#: where read (plan.CUDA_ONE_SHOT_WHERE_READ); "arc" and "polynomial" ask for one form
CASES = (("slerp", "auto", {}), ("slerp", "arc", {"slerp_form": "arc"}),
         ("slerp", "polynomial", {"slerp_form": "polynomial"}),
         ("bezier", "exact", {"bezier_evaluation": "exact"}), ("bezier", "fitted", {"bezier_evaluation": "fitted"}),
         ("bezier", "auto", {}))


def oneshot_rows(device, joints, keys, repeats, floor, per_key=10):
    frames = keys * per_key
    for data in ("smooth", "wild"):
        q, kt, st = make_data(np.random.default_rng(3), joints, frames, keys, smooth=data == "smooth")
        kd = wp.array(q, dtype=wp.quatf, device=device)
        ktd = wp.array(kt, dtype=wp.float64, device=device)
        std = wp.array(st, dtype=wp.float64, device=device)
        out = wp.empty((frames, joints), dtype=wp.quatf, device=device)
        for method, name, option in CASES:
            def fresh(method=method, option=option, kd=kd, ktd=ktd):
                return wq.Sampler(kd, ktd, method=method, device=device, **option)

            sampler = fresh()
            plan = sampler.plan(frames)
            call = timed(lambda sampler=sampler, std=std, out=out: sampler.sample_device(std, out), device, repeats)
            one = timed(lambda fresh=fresh, std=std, out=out: fresh().sample_device(std, out), device,
                        3 * repeats)
            kept = pool_keeping_freed(device, lambda fresh=fresh, std=std, out=out: timed(
                lambda: fresh().sample_device(std, out), device, 3 * repeats))

            def one_shot(method=method, option=option, kd=kd, ktd=ktd, std=std):
                return wq.sample(kd, ktd, std, method=method, **option)

            once = pool_keeping_freed(device, lambda one_shot=one_shot: timed(one_shot, device, 3 * repeats))
            samples = frames * joints
            label = f"{method} {name}" + (f" -> {plan.bezier if method == 'bezier' else plan.form}, {plan.loop}"
                                          if name == "auto" else "")
            print(f"| one-shot, {data} keys | {label} | {joints} x {keys} keys -> {frames} ({per_key} a key) | "
                  f"{samples / one / 1e9:.2f} G/s, {100 * samples / one / floor:.1f}% | "
                  f"{samples / kept / 1e9:.2f} G/s, {100 * samples / kept / floor:.1f}% | "
                  f"{samples / once / 1e9:.2f} G/s, {100 * samples / once / floor:.1f}% | "
                  f"{samples / call / 1e9:.2f} G/s, {100 * samples / call / floor:.1f}% |", flush=True)


def pool_keeping_freed(device, fn):
    """fn() with the device's memory pool keeping what it frees, as the command line sets it
    (usd_io.warp_setup), and CUDA's default (keep none) restored after; on the CPU,
    which has no such pool, fn() as it is."""
    if not device.is_cuda:
        return fn()
    before = wp.get_mempool_release_threshold(device)
    keep_freed_device_memory(KEEP_FREED_SHARE)
    try:
        return fn()
    finally:
        wp.set_mempool_release_threshold(device, before)


def fk_rows(device, frames, repeats, bandwidth):
    rng = np.random.default_rng(5)
    joints = 31
    parents = np.array([-1, 0, 1, 2, 3, 4, 0, 6, 7, 8, 9, 0, 11, 12, 13, 14, 15, 13, 17, 18, 19, 20, 21, 20, 13, 24,
                        25, 26, 27, 28, 27])
    q = rng.normal(size=(frames, joints, 4)).astype(np.float32)
    t = rng.normal(size=(frames, joints, 3)).astype(np.float32) * 10
    s = np.ones((frames, joints, 3), np.float32)
    rig = kinematics.make_rig(parents, device=device)
    arrays = kinematics.local_arrays(q, t, s, joints, device)
    floor = bandwidth / 96  # float64 3x3 + 3 written per joint transform
    for layout in ("frames", "chains"):
        seconds = timed(lambda layout=layout: kinematics.world_transforms(rig, *arrays, layout=layout), device,
                        repeats)
        rate = frames * joints / seconds
        print(f"| FK world_transforms, {layout} | {joints} joints x {frames} frames | {rate / 1e6:.0f} M/s | "
              f"{100 * rate / floor:.1f}% of floor |", flush=True)


def reduce_case(joints: int, keys: int):
    """A smooth rig of `joints` joints (chains of ten from the root) and `keys` keys at 120 fps:
    (tracks for reduce_keys, a function of the device that makes its rig)."""
    rng = np.random.default_rng(7)
    parents = np.array([-1] + [0 if (j - 1) % 10 == 0 else j - 1 for j in range(1, joints)])
    times = np.arange(keys, dtype=np.float64)
    tt = times / 120.0
    freq, phase, amp = rng.uniform(0.2, 1.0, (joints, 3)), rng.uniform(0, 6.3, (joints, 3)), rng.uniform(0.05, 0.3,
                                                                                                          (joints, 3))
    angles = amp * np.sin(2 * np.pi * freq * tt[:, None, None] + phase)
    half = angles / 2  # x then y then z, as small rotations composed
    c, s_ = np.cos(half), np.sin(half)
    qx = np.stack([s_[..., 0], 0 * c[..., 0], 0 * c[..., 0], c[..., 0]], -1)
    qy = np.stack([0 * c[..., 1], s_[..., 1], 0 * c[..., 1], c[..., 1]], -1)
    q = wq.reference.multiply(qy, qx).astype(np.float32)
    tr = np.tile(np.array([0, 10.0, 0], np.float32), (keys, joints, 1))
    tr[:, 0] = np.stack([np.sin(tt) * 50, 0 * tt, tt * 100], -1)
    tracks = {"rotations": (times, q), "translations": (times, tr)}
    rest = np.tile(np.eye(4), (joints, 1, 1))
    return tracks, lambda device: kinematics.make_rig(parents, rest_transforms=rest, device=device)


def reduce_rows(devices, joints, keys):
    tracks, rig_of = reduce_case(joints, keys)
    for device in devices:
        rig = rig_of(device)
        reduce_keys(tracks, rigs=[rig], max_error=0.1, shell=3.0, device=device)
        t0 = time.perf_counter()
        r = reduce_keys(tracks, rigs=[rig], max_error=0.1, shell=3.0, device=device)
        print(f"| reduce_keys, 0.1 units | {joints} joints x {keys} keys | {device.alias} | "
              f"{time.perf_counter() - t0:.2f} s | {r.describe()} |", flush=True)


def main(argv=None) -> int:
    args = parse_options(__doc__, argv, joints=1024, keys=10000, per_key="10", fk_frames=200000, repeats=5,
                         parts="oneshot,fk,reduce")
    wp.config.quiet = True
    wp.init()
    device = wq.resolve_device("auto")
    bandwidth = copy_bandwidth(device, (1 << 30) if device.is_cuda else (1 << 28))
    floor = bandwidth / 16
    print(f"# bench_cuda, {_dt.datetime.now(_dt.timezone.utc):%Y-%m-%d %H:%M} UTC, warp {wp.__version__}, "
          f"{device.alias} {device.name}: copy {bandwidth / 1e9:.0f} GB/s, write floor {floor / 1e9:.1f} G quatf/s")
    parts = args.parts.split(",")
    if "oneshot" in parts:
        print("\n| rows | method | size | Sampler set-up + one call | the same, pool keeping freed memory | "
              "wq.sample one-shot, pool keeping freed memory | call alone |\n|---|---|---|---|---|---|---|")
        for per_key in (int(n) for n in str(args.per_key).split(",")):
            oneshot_rows(device, args.joints, args.keys * 10 // per_key, args.repeats, floor, per_key)
    if "fk" in parts:
        print("\n| FK | size | rate | share |\n|---|---|---|---|")
        fk_rows(device, args.fk_frames, args.repeats, bandwidth)
    if "reduce" in parts:
        print("\n| reduce | size | device | time | result |\n|---|---|---|---|---|")
        reduce_rows([device, wp.get_device("cpu")] if device.is_cuda else [device], 200, 10000)
    return 0


if __name__ == "__main__":
    sys.exit(main())
