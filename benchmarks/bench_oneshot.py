"""One-shot calls as users make them: `wq.sample(...)` with its set-up (validation, handles,
tables) included, against USD's own `Attribute.Get(t)` loop on the same keys, in one process.

    python3 benchmarks/bench_oneshot.py                 # 200 joints x 3,000 keys at 120 fps, CPU
    python3 benchmarks/bench_oneshot.py --joints 64 --keys 1000 --repeats 3

Rows: retiming 120 fps keys to 24, 30, 50, 240 and 1,200 fps (0.2 to 10 frames a key), on
keys like motion capture (a few degrees a key) and wild ones (tens of degrees). Rates are
output samples (one joint at one time) a second, medians of --repeats calls after one
warm-up call each (which compiles the kernels), USD's loop and each method timed in turn
within every repeat; ratios are against USD's loop in the same run.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import warp as wp

sys.path.insert(0, str(Path(__file__).resolve().parent))
import peers

import warpquat as wq
from warpquat import reference as R

RATES = (24, 30, 50, 240, 1200)


def make_keys(rng, keys: int, joints: int, kind: str) -> np.ndarray:
    """(K, J, 4) float32 unit keys: "mocap", a random walk of a few degrees a key; "wild",
    steps of tens of degrees (independent random axes), with sign flips in both."""
    if kind == "mocap":
        q = rng.normal(size=(1, joints, 4)) + np.cumsum(rng.normal(size=(keys, joints, 4)) * 0.02, axis=0)
    else:
        step = rng.normal(size=(keys, joints, 4))
        q = np.cumsum(step / np.linalg.norm(step, axis=-1, keepdims=True) * 0.4, axis=0)
    q = R.normalize(q)
    q *= np.where(rng.random((keys, joints, 1)) < 0.05, -1.0, 1.0)
    return q.astype(np.float32)


def interleaved_seconds(calls: dict, repeats: int) -> dict:
    """Median seconds of each call, timed in turn within each repeat (USD's loop, then each
    method), after one warm-up call each (which compiles the kernels): a burst of load on a
    shared machine then slows all of them alike."""
    for fn in calls.values():
        fn()
    times = {name: [] for name in calls}
    for _ in range(repeats):
        for name, fn in calls.items():
            start = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - start)
    return {name: statistics.median(ts) for name, ts in times.items()}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--joints", type=int, default=200)
    parser.add_argument("--keys", type=int, default=3000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--methods", default="slerp,bezier")
    args = parser.parse_args(argv)
    wp.config.quiet = True
    wp.config.log_level = wp.LOG_WARNING
    wp.init()
    methods = args.methods.split(",")
    now = _dt.datetime.now(_dt.timezone.utc)
    print(f"warpquat one-shot benchmark, {now:%Y-%m-%d %H:%M UTC}; {platform.machine()}, "
          f"{os.cpu_count()} cores, Warp {wp.config.version}, device {args.device}; {args.joints} joints x {args.keys} "
          f"keys at 120 fps; command: {' '.join(sys.argv)}")
    rng = np.random.default_rng(25)
    key_times = np.arange(args.keys, dtype=np.float64)  # time codes at 120 tcps
    header = f"{'keys':6s} {'to fps':>6s} {'frames/key':>10s} {'USD Get loop':>14s}"
    for m in methods:
        header += f" {m + ' M/s':>12s} {'ratio':>7s}"
    print(header)
    worst = {m: np.inf for m in methods}
    for kind in ("mocap", "wild"):
        keys = make_keys(rng, args.keys, args.joints, kind)
        for rate in RATES:
            times = np.arange(0.0, key_times[-1] + 1e-9, 120.0 / rate)
            samples = times.size * args.joints
            run, _ = peers.usd_get_loop(keys, key_times, times)
            calls = {"usd": run}
            for m in methods:
                def call(m=m, keys=keys, times=times):
                    wq.sample(keys, key_times, times, method=m, device=args.device)
                calls[m] = call
            seconds = interleaved_seconds(calls, args.repeats)
            usd = samples / seconds["usd"]
            line = f"{kind:6s} {rate:6d} {times.size / args.keys:10.2f} {usd / 1e6:11.1f} M/s"
            for m in methods:
                got = samples / seconds[m]
                worst[m] = min(worst[m], got / usd)
                line += f" {got / 1e6:12.1f} {got / usd:6.2f}x"
            print(line, flush=True)
    print("worst ratio to USD's loop: " + ", ".join(f"{m} {worst[m]:.2f}x" for m in methods))
    return 0


if __name__ == "__main__":
    sys.exit(main())
