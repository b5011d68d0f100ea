"""Huge rig: one file of --joints joints resampled to --frames output frames in bounded memory.

    python benchmarks/bench_huge_rig.py --joints 10000 --frames 100000 --device cpu
    python benchmarks/bench_huge_rig.py --joints 10000 --frames 100000 --device cuda --workdir /tmp/rig

Builds (once per size, in --workdir) a .usdc rig: rotations keyed every --key-step time
codes on every joint, translations keyed ten times as sparsely, 24 time codes per second.
Then runs `warpquat resample IN OUT --fps 24 [--jobs N]` as a user would, in a child
process (on the first --cores cores, where given), with the default --clip-frames auto
(value clips once the output passes 1 GiB), and reports wall time, the peak resident
memory of the child with its clip writers (summed over the process tree every 0.2 s)
against the output's size, the clips, and
the largest angle between what USD resolves from the output and the float64 SLERP of
the keys, at output frames and half-way between them, for 64 joints across every clip seam.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import platform
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from warpquat import reference as R  # noqa: E402


def make_rig(path: Path, joints: int, frames: int, key_step: int, seed: int = 11) -> None:
    from bench_resample import new_rig
    from pxr import Sdf, Vt

    rng = np.random.default_rng(seed)
    keys = -(-(frames - 1) // key_step) + 1  # the last key at or after frame frames - 1
    stage, anim = new_rig(path, joints)
    rot, tr = anim.GetRotationsAttr(), anim.GetTranslationsAttr()
    q = rng.normal(size=(joints, 4))
    t = rng.normal(size=(joints, 3)).astype(np.float32)
    with Sdf.ChangeBlock():
        for k in range(keys):  # a random walk of about 10 degrees a key
            q = q / np.linalg.norm(q, axis=-1, keepdims=True) + rng.normal(size=(joints, 4)) * 0.09
            rot.Set(Vt.QuatfArray.FromNumpy(R.normalize(q).astype(np.float32)), float(k * key_step))
            if k % 10 == 0 or k == keys - 1:
                tr.Set(Vt.Vec3fArray.FromNumpy(t + np.float32(0.01 * k)), float(k * key_step))
    stage.GetRootLayer().Save()


def check_output(src: Path, dst: Path, joints: int, rng) -> dict:
    """Largest angle, USD's resolution of the output vs the float64 SLERP of the input keys."""
    from pxr import Usd

    stage = Usd.Stage.Open(str(src))
    attr = stage.GetPrimAtPath("/Rig/Anim").GetAttribute("rotations")
    key_times = np.asarray(attr.GetTimeSamples())
    cols = np.sort(rng.choice(joints, size=min(64, joints), replace=False))
    keys = np.stack([np.asarray(attr.Get(t), dtype=np.float64)[cols] for t in key_times])
    out = Usd.Stage.Open(str(dst))
    clips = out.GetPrimAtPath("/Rig/Anim").GetMetadata("clips") or {}
    oattr = out.GetPrimAtPath("/Rig/Anim").GetAttribute("rotations")
    times = np.asarray(oattr.GetTimeSamples())
    active = [a[0] for a in clips.get("default", {}).get("active", [])]
    picks = set(rng.choice(times.size, size=min(200, times.size), replace=False).tolist())
    for seam in active[1:]:  # both sides of every clip seam
        i = int(np.searchsorted(times, seam))
        picks.update({max(i - 1, 0), i})
    at = np.array(sorted(times[i] for i in picks))
    at = np.concatenate([at, (at[:-1] + at[1:]) / 2 if at.size > 1 else at])
    got = np.stack([np.asarray(oattr.Get(float(t)), dtype=np.float64)[cols] for t in at])
    ref = R.sample(keys, key_times, at, method="slerp")
    return dict(checked_times=int(at.size), checked_joints=int(cols.size), samples_in_output=int(times.size),
                clips=len(active), max_err_rad=float(R.rotation_angle(got, ref).max()))


def _tree_rss(pid: int) -> int:
    """Resident bytes of a process and its descendants (Linux /proc), 0 where unreadable."""
    total, todo = 0, [pid]
    while todo:
        p = todo.pop()
        try:
            with open(f"/proc/{p}/status") as fh:
                total += next((int(line.split()[1]) * 1024 for line in fh if line.startswith("VmRSS:")), 0)
            for task in os.listdir(f"/proc/{p}/task"):
                with open(f"/proc/{p}/task/{task}/children") as fh:
                    todo += [int(c) for c in fh.read().split()]
        except (OSError, ValueError):
            continue
    return total


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--joints", type=int, default=10_000)
    parser.add_argument("--frames", type=int, default=100_000, help="output frames (at 24 fps)")
    parser.add_argument("--key-step", type=int, default=100, help="time codes between rotation keys")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--workdir", type=Path, default=Path("/tmp/warpquat-huge-rig"))
    parser.add_argument("--json", type=Path)
    parser.add_argument("--keep", action="store_true", help="keep the output (it is large)")
    parser.add_argument("--jobs", default=None, help="resample's --jobs (default: its own, auto)")
    parser.add_argument("--cores", type=int, default=None, help="run the command on the first N cores only")
    args = parser.parse_args(argv)
    args.workdir.mkdir(parents=True, exist_ok=True)
    src = args.workdir / f"rig_{args.joints}x{args.frames}_{args.key_step}.usdc"
    if not src.exists():
        t0 = time.perf_counter()
        make_rig(src, args.joints, args.frames, args.key_step)
        print(f"built {src} ({src.stat().st_size / 1e6:.0f} MB) in {time.perf_counter() - t0:.1f} s", flush=True)
    dst = args.workdir / "out.usdc"
    stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    cmd = [sys.executable, "-m", "warpquat", "resample", str(src), str(dst), "--fps", "24", "--device", args.device]
    if args.jobs:
        cmd += ["--jobs", str(args.jobs)]
    cores = sorted(os.sched_getaffinity(0))[: args.cores] if args.cores else None
    print(f"huge rig, {stamp}; {platform.processor() or platform.machine()}, {os.cpu_count()} cores"
          f"{f', the command on {len(cores)}' if cores else ''}; command: {' '.join(cmd)}", flush=True)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    t0 = time.perf_counter()
    child = subprocess.Popen(cmd, env=env, cwd=ROOT,
                             preexec_fn=(lambda: os.sched_setaffinity(0, cores)) if cores else None)
    peak_tree = 0
    while child.poll() is None:
        peak_tree = max(peak_tree, _tree_rss(child.pid))
        time.sleep(0.2)
    wall = time.perf_counter() - t0
    if child.returncode != 0:
        print(f"resample failed with exit code {child.returncode}", file=sys.stderr)
        return 1
    peak = max(peak_tree, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * 1024)
    out_bytes = dst.stat().st_size + sum(
        f.stat().st_size for d in args.workdir.glob("out.clips-*") for f in d.iterdir()
    )
    samples = args.joints * args.frames
    row = dict(date=stamp, device=args.device, joints=args.joints, frames=args.frames, wall_s=wall,
               jobs=args.jobs or "auto", cores=len(cores) if cores else os.cpu_count(),
               peak_rss_bytes=peak, output_bytes=out_bytes, samples_per_s=samples / wall,
               input_bytes=src.stat().st_size)
    row.update(check_output(src, dst, args.joints, np.random.default_rng(0)))
    print(f"{args.joints} joints x {args.frames} frames on {args.device}, jobs {row['jobs']}, {row['cores']} cores: "
          f"{wall:.1f} s "
          f"({samples / wall / 1e6:.1f} M rotations/s, with translations and the USD write), "
          f"peak memory {peak / 2**30:.2f} GiB for {out_bytes / 2**30:.1f} GiB of output in {row['clips']} clips "
          f"(input {row['input_bytes'] / 2**20:.0f} MiB); max error {row['max_err_rad']:.2e} rad over "
          f"{row['checked_times']} times x {row['checked_joints']} joints", flush=True)
    if args.json:
        args.json.write_text(json.dumps(row, indent=1))
    if not args.keep:
        dst.unlink()
        for d in args.workdir.glob("out.clips-*"):
            shutil.rmtree(d)
    return 0


if __name__ == "__main__":
    sys.exit(main())
