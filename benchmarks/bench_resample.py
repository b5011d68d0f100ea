"""End-to-end resampling: `warpquat resample` against a script using USD's own Get/Set loop.

    python benchmarks/bench_resample.py [--joints 200] [--keys 10000] [--factor 2] [--device cpu]
    python benchmarks/bench_resample.py --files [PATH ...] [--fps 30 60]

Builds a .usdc with one SkelAnimation (rotations and translations, --keys uniform keys),
resamples it to --factor times the density with slerp both ways, in the same process,
checks that the two outputs agree, and prints the times (read, kernels, write) and ratio.
With --files: the same two ways on real files (default: the bundled example and the shared
USD files) at each --fps, a row a file and rate (both resample rotations, translations and
scales).
"""

from __future__ import annotations

import argparse
import datetime as _dt
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from pxr import Sdf, Usd, UsdSkel, Vt

import usd_io
from usd_io import cli
from usd_io.resample import keys_for_resampling
from warpquat import reference as R


def new_rig(path: Path, joints: int):
    """(stage, SkelAnimation /Rig/Anim) of a new file at 24 time codes and frames per second."""
    stage = Usd.Stage.CreateNew(str(path))
    stage.SetTimeCodesPerSecond(24)
    stage.SetFramesPerSecond(24)
    UsdSkel.Root.Define(stage, "/Rig")
    anim = UsdSkel.Animation.Define(stage, "/Rig/Anim")
    anim.GetJointsAttr().Set([f"j{i}" for i in range(joints)])
    return stage, anim


def make_clip(path: Path, joints: int, keys: int, rng) -> None:
    stage, anim = new_rig(path, joints)
    q = R.normalize(
        np.cumsum(rng.normal(size=(keys, joints, 4)) * 0.1, axis=0) + rng.normal(size=(1, joints, 4))
    ).astype(np.float32)
    t = np.cumsum(rng.normal(size=(keys, joints, 3)) * 0.01, axis=0).astype(np.float32)
    rot, tr = anim.GetRotationsAttr(), anim.GetTranslationsAttr()
    with Sdf.ChangeBlock():
        for k in range(keys):
            rot.Set(Vt.QuatfArray.FromNumpy(q[k]), float(k))
            tr.Set(Vt.Vec3fArray.FromNumpy(t[k]), float(k))
    stage.GetRootLayer().Save()


def run_warpquat(src: Path, dst: Path, fps: float, device: str, method: str = "slerp") -> dict:
    t0 = time.perf_counter()
    usd_io.check_output(src, dst)
    anim_file = usd_io.read_animations(src, keys=keys_for_resampling(fps=fps, method=method))  # as the command reads
    t1 = time.perf_counter()
    results = usd_io.resample_file(anim_file, fps=fps, method=method, device=device)
    t2 = time.perf_counter()
    usd_io.write_resampled(anim_file, results, dst, fps=fps)
    t3 = time.perf_counter()
    return dict(read=t1 - t0, kernels=t2 - t1, write=t3 - t2, total=t3 - t0)


def run_command(src: Path, dst: Path, fps: float, device: str, method: str = "slerp") -> dict:
    """`warpquat resample` as a user runs it, in this process: the output checked, the
    input read and validated, stamped (its XXH3-128 digest), sampled and written. One phase: the
    command's own."""
    t0 = time.perf_counter()
    code = cli.main(["resample", str(src), str(dst), "--fps", f"{fps:g}", "--method", method, "--device", device,
                     "-q"])
    if code:
        raise SystemExit(f"warpquat resample failed ({code})")
    return dict(total=time.perf_counter() - t0)


def run_usd_loop(src: Path, dst: Path, fps: float) -> dict:
    """What a pipeline script does with USD alone: Get(t) at each output time, Set it, for
    every SkelAnimation attribute warpquat resamples (rotations, translations, scales)."""
    t0 = time.perf_counter()
    stage = Usd.Stage.Open(str(src))
    out_layer = Sdf.Layer.CreateNew(str(dst))
    out_layer.TransferContent(stage.GetRootLayer())
    out_stage = Usd.Stage.Open(out_layer)
    tcps = stage.GetTimeCodesPerSecond()
    jobs = []
    for prim in stage.Traverse():
        if prim.IsA(UsdSkel.Animation):
            for name in ("rotations", "translations", "scales"):
                attr = prim.GetAttribute(name)
                samples = attr.GetTimeSamples()
                if len(samples) > 1:
                    times = usd_io.output_sample_times(samples[0], samples[-1], tcps, fps)
                    jobs.append((attr, out_stage.GetPrimAtPath(prim.GetPath()).GetAttribute(name), times))
    t1 = time.perf_counter()
    values = [[attr.Get(Usd.TimeCode(float(t))) for t in times] for attr, _, times in jobs]
    t2 = time.perf_counter()
    with Sdf.ChangeBlock():
        for (_, out_attr, times), vals in zip(jobs, values):
            out_attr.Clear()
            for t, v in zip(times, vals):
                out_attr.Set(v, Usd.TimeCode(float(t)))
        out_layer.framesPerSecond = fps
    out_layer.Save()
    t3 = time.perf_counter()
    return dict(read=t1 - t0, kernels=t2 - t1, write=t3 - t2, total=t3 - t0)


ROOT = Path(__file__).resolve().parent.parent
# the shared files, where the tests find them (WARPQUAT_SHARED_DATA, else beside the project)
SHARED = Path(os.environ.get("WARPQUAT_SHARED_DATA", ROOT.parent / "shared" / "data")) / "usd"
DEFAULT_FILES = [ROOT / "examples" / "cmu_walk_120fps.usda", *sorted(SHARED.glob("*.usd*"))]


def _medians(runs: list[dict]) -> dict:
    return {k: statistics.median(r[k] for r in runs) for k in runs[0]}


def bench_files(paths, rates, device, repeats: int) -> None:
    print(f"warpquat resample against the USD Get/Set script on real files, "
          f"{_dt.datetime.now(_dt.timezone.utc):%Y-%m-%d %H:%M UTC}, device {device}, median of {repeats}")
    print("\n| file | fps | warpquat: total (read+validate / sample / write) | script: total (read / Get / write) "
          "| ratio |\n|---|---:|---|---|---:|")
    with tempfile.TemporaryDirectory(dir="/dev/shm" if Path("/dev/shm").is_dir() else None) as tmp:
        tmp = Path(tmp)
        for path in paths:
            for fps in rates:
                runs = {"warpquat": [], "script": []}
                for r in range(repeats + 1):
                    a = run_warpquat(path, tmp / f"ours{r}.usdc", fps, device)
                    b = run_usd_loop(path, tmp / f"usd{r}.usdc", fps)
                    if r:
                        runs["warpquat"].append(a)
                        runs["script"].append(b)
                ours, theirs = _medians(runs["warpquat"]), _medians(runs["script"])
                print(f"| {path.name} | {fps:g} | {ours['total'] * 1e3:.1f} ms ({ours['read'] * 1e3:.1f} / "
                      f"{ours['kernels'] * 1e3:.1f} / {ours['write'] * 1e3:.1f}) | {theirs['total'] * 1e3:.1f} ms "
                      f"({theirs['read'] * 1e3:.1f} / {theirs['kernels'] * 1e3:.1f} / {theirs['write'] * 1e3:.1f}) | "
                      f"{theirs['total'] / ours['total']:.2f}x |", flush=True)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--joints", type=int, default=200)
    parser.add_argument("--keys", type=int, default=10_000)
    parser.add_argument("--factor", type=float, default=2.0, help="output density over input density")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--method", default="slerp", help="warpquat's method on the synthetic clip (the script's is "
                        "USD's own slerp: other methods compare times, not values)")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--files", nargs="*", type=Path, default=None,
                        help="real files instead of the synthetic clip (none named: the bundled and shared ones)")
    parser.add_argument("--fps", type=float, nargs="+", default=[30.0, 60.0], help="with --files: output rates")
    args = parser.parse_args(argv)
    if args.files is not None:
        import warp as wp

        wp.config.quiet = True
        bench_files(args.files or [p for p in DEFAULT_FILES if p.exists()], args.fps, args.device, args.repeats)
        return 0
    rng = np.random.default_rng(3)
    # files in memory when the machine has /dev/shm: disk write-back noise hides the work otherwise
    with tempfile.TemporaryDirectory(dir="/dev/shm" if Path("/dev/shm").is_dir() else None) as tmp:
        tmp = Path(tmp)
        src = tmp / "clip.usdc"
        make_clip(src, args.joints, args.keys, rng)
        fps = 24 * args.factor
        print(
            f"warpquat end-to-end resample benchmark, {_dt.datetime.now(_dt.timezone.utc):%Y-%m-%d %H:%M UTC}; "
            f"{args.joints} joints x {args.keys} keys ({src.stat().st_size / 1e6:.1f} MB .usdc) -> {fps:g} fps, "
            f"{args.method}, "
            f"device {args.device}; command: {' '.join(sys.argv)}"
        )
        runs = {"warpquat": [], "USD Get/Set loop": [], "the command": []}
        for r in range(args.repeats + 1):  # the first round warms up (kernel load, file cache)
            a = run_warpquat(src, tmp / f"ours{r}.usdc", fps, args.device, args.method)  # new files on both sides
            b = run_usd_loop(src, tmp / f"usd{r}.usdc", fps)
            c = run_command(src, tmp / f"cmd{r}.usdc", fps, args.device, args.method)
            if r:
                runs["warpquat"].append(a)
                runs["USD Get/Set loop"].append(b)
                runs["the command"].append(c)
        ours_stage, theirs_stage = Usd.Stage.Open(str(tmp / "ours1.usdc")), Usd.Stage.Open(str(tmp / "usd1.usdc"))
        ours = ours_stage.GetAttributeAtPath("/Rig/Anim.rotations")
        theirs = theirs_stage.GetAttributeAtPath("/Rig/Anim.rotations")
        times = ours.GetTimeSamples()
        assert times == theirs.GetTimeSamples()
        pick = times[:: max(1, len(times) // 500)]
        err = max(float(R.rotation_angle(np.asarray(ours.Get(t)), np.asarray(theirs.Get(t))).max()) for t in pick)
        samples = len(times) * args.joints
        print(f"output: {len(times)} samples x {args.joints} joints; max angle warpquat ({args.method}) vs USD's slerp "
              f"{err:.2e} rad")
        command = statistics.median(r["total"] for r in runs.pop("the command"))
        med = {name: {k: statistics.median(r[k] for r in rs) for k in rs[0]} for name, rs in runs.items()}
        for name, m in med.items():
            print(f"  {name:18s} total {m['total']:7.3f} s   read {m['read']:6.3f}  kernels/Get {m['kernels']:6.3f}  "
                  f"write {m['write']:6.3f}   {samples / m['total'] / 1e6:7.1f} M rotation samples/s end to end")
        print(f"  {'warpquat resample':18s} total {command:7.3f} s   (the command in this process: the check, read, "
              "stamp, samples and write as a user runs them)")
        ratio = med["USD Get/Set loop"]["total"] / med["warpquat"]["total"]
        print(f"ratio: warpquat is {ratio:.2f}x the USD Get/Set loop end to end "
              f"({med['USD Get/Set loop']['kernels'] / med['warpquat']['kernels']:.1f}x on the interpolation alone); "
              f"the command {med['USD Get/Set loop']['total'] / command:.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
