"""Key reduction against its peers, at the same measured world-space error; FK against UsdSkel.

    python benchmarks/bench_reduce.py [--files ...] [--big-joints 200] [--big-keys 10000] [--device cpu]

Per file (the bundled example, the shared USD files, a synthetic rig of --big-joints x
--big-keys smooth keys): warpquat's reduce at ACL's bound (0.01 cm, shell 3 cm), then each
peer with its tolerance tuned (bisection) until its measured max world error is at most
warpquat's, all measured by the same FK and error kernels (tests check those against
UsdSkel):

- gltf: glTF-Transform's resample rule (reimplemented from its algorithm): one greedy pass
  per joint; a key goes when interpolating between the last kept key and the next raw key
  matches it per component within the tolerance; the joints' kept times merged, as UsdSkel
  shares time codes;
- rdp: Ramer-Douglas-Peucker per joint (angle for rotations, distance for the others), the
  joints' kept times merged;
- sparse: USD's own UsdUtils.SparseValueWriter (drops samples equal to the one before).

Prints kept time codes, the output's size, max and 99th-percentile error, and time. Then
FK: warpquat's kernel (one thread per frame, one core and all) against UsdSkel's
SkeletonQuery.ComputeJointSkelTransforms loop, on the same file, same process.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import warp as wp
from pxr import Gf, Sdf, Usd, UsdSkel, UsdUtils, Vt

import usd_io
import warpquat
from usd_io.reduce import ReducedAnimation, make_rigs, skeleton_bindings, stage_bound, write_reduced
from warpquat import kinematics
from warpquat.reduce import ReducedKeys, evaluation_times, measure_error, reduce_keys

ROOT = Path(__file__).resolve().parents[1]
# the shared files, where the tests find them (WARPQUAT_SHARED_DATA, else beside the project)
SHARED = Path(os.environ.get("WARPQUAT_SHARED_DATA", ROOT.parent / "shared" / "data")) / "usd"
DEFAULT_FILES = [ROOT / "examples" / "cmu_walk_120fps.usda", SHARED / "CesiumMan.usdz", SHARED / "RiggedSimple.usdz",
                 SHARED / "bake_skinning_lbs.usda"]


# ---------------------------------------------------------------- peers' rules, per joint


def _slerp(q0, q1, u):
    """Shortest-path SLERP of (n, 4) quaternions at fractions u (n,), float64."""
    d = np.einsum("nc,nc->n", q0, q1)
    q1 = np.where(d[:, None] < 0, -q1, q1)
    d = np.abs(d)
    theta = np.arccos(np.clip(d, -1.0, 1.0))
    s = np.sin(theta)
    small = s < 1e-9
    a = np.where(small, 1 - u, np.sin((1 - u) * theta) / np.where(small, 1, s))
    b = np.where(small, u, np.sin(u * theta) / np.where(small, 1, s))
    return a[:, None] * q0 + b[:, None] * q1


def _interp(name, v0, v1, u):
    return _slerp(v0, v1, u) if name == "rotations" else v0 + (v1 - v0) * u[:, None]


def gltf_kept(name, times, values, tolerance):
    """glTF-Transform's rule per joint, the kept times merged (indices, sorted)."""
    keys, joints = values.shape[:2]
    keep = np.zeros(keys, dtype=bool)
    keep[[0, -1]] = True
    v = values.astype(np.float64)
    last = np.zeros(joints, dtype=np.int64)
    cols = np.arange(joints)
    for i in range(1, keys - 1):
        u = (times[i] - times[last]) / (times[i + 1] - times[last])
        guess = _interp(name, v[last, cols], v[i + 1], u)
        value = v[i]
        if name == "rotations":  # compare in the key's own hemisphere
            value = np.where(np.einsum("nc,nc->n", guess, value)[:, None] < 0, -value, value)
        over = (np.abs(guess - value) > tolerance).any(axis=1)
        keep[i] |= over.any()
        last = np.where(over, i, last)
    return np.flatnonzero(keep)


def _deviation(name, times, v, lo, hi):
    u = (times[lo + 1 : hi] - times[lo]) / (times[hi] - times[lo])
    n = hi - lo - 1
    guess = _interp(name, np.repeat(v[lo][None], n, 0), np.repeat(v[hi][None], n, 0), u)
    if name == "rotations":
        return 2 * np.arccos(np.clip(np.abs(np.einsum("nc,nc->n", guess, v[lo + 1 : hi]))
                                     / np.linalg.norm(guess, axis=1), -1, 1))
    return np.linalg.norm(guess - v[lo + 1 : hi], axis=1)


def rdp_kept(name, times, values, tolerance):
    """Ramer-Douglas-Peucker per joint, the kept times merged."""
    keys, joints = values.shape[:2]
    keep = np.zeros(keys, dtype=bool)
    keep[[0, -1]] = True
    for j in range(joints):
        v = values[:, j].astype(np.float64)
        stack = [(0, keys - 1)]
        while stack:
            lo, hi = stack.pop()
            if hi - lo < 2:
                continue
            d = _deviation(name, times, v, lo, hi)
            k = int(np.argmax(d))
            if d[k] > tolerance:
                keep[lo + 1 + k] = True
                stack += [(lo, lo + 1 + k), (lo + 1 + k, hi)]
    return np.flatnonzero(keep)


def sparse_kept(name, times, values, type_name):
    """What USD's UsdUtils.SparseValueWriter keeps of the samples (indices)."""
    stage = Usd.Stage.CreateInMemory()
    attr = stage.DefinePrim("/P").CreateAttribute(name, type_name)
    writer = UsdUtils.SparseValueWriter()
    vt = {"rotations": Vt.QuatfArray, "translations": Vt.Vec3fArray, "scales": Vt.Vec3hArray}[name]
    dtype = np.float16 if name == "scales" else np.float32
    for t, v in zip(times, values):
        writer.SetAttribute(attr, vt.FromNumpy(np.ascontiguousarray(v, dtype=dtype)), float(t))
    kept = set(attr.GetTimeSamples())
    return np.array([i for i, t in enumerate(times) if float(t) in kept], dtype=np.int64)


# ---------------------------------------------------------------- one file


def _tracks(anim):
    return {n: (anim.tracks[n].times, anim.tracks[n].values) for n in ("rotations", "translations", "scales")
            if n in anim.tracks}


def _errors(tracks, kept, rigs, shell, device):
    curves = {n: (tracks[n][0][k], tracks[n][1][k]) for n, k in kept.items()}
    err = measure_error(tracks, curves, rigs=rigs, shell=shell, device=device).max(axis=1)
    return float(err.max()), float(np.percentile(err, 99))


def _tuned(rule, tracks, rigs, shell, target, device):
    """The rule's kept keys at the largest tolerance whose max error is at most `target`:
    one tolerance for quaternion components (rdp: radians), that times 2 * shell for
    translations and times 2 for scales (what the same rotation error moves a shell point)."""
    def kept_at(tol):
        factor = {"rotations": 1.0, "translations": 2.0 * shell, "scales": 2.0}
        return {n: rule(n, t, v, tol * factor[n]) for n, (t, v) in tracks.items()}

    lo, hi = -9.0, 0.0  # log10 tolerance; lo must meet the target
    best = kept_at(10**lo)
    for _ in range(18):
        mid = (lo + hi) / 2
        kept = kept_at(10**mid)
        if _errors(tracks, kept, rigs, shell, device)[0] <= target:
            lo, best = mid, kept
        else:
            hi = mid
    t0 = time.perf_counter()
    best = kept_at(10**lo)
    return best, time.perf_counter() - t0, 10**lo


def _size(anim_file, anim, kept, tmp: Path, tag: str) -> int:
    res = ReducedKeys(kept=kept, key_counts={n: anim.tracks[n].key_count for n in kept}, max_error=0.0,
                      joint_error=np.zeros(0), error_times=np.zeros(0))
    times = {n: anim.tracks[n].times[k] for n, k in kept.items()}
    others = [ReducedAnimation(a, None) for a in anim_file.animations if a is not anim]
    dst = tmp / f"{tag}{anim_file.path.suffix if anim_file.path.suffix != '.usdz' else '.usdc'}"
    write_reduced(anim_file, [ReducedAnimation(anim, res, times=times)] + others, dst)
    return dst.stat().st_size


def bench_file(path: Path, device, tmp: Path, bound_cm: float) -> list[str]:
    anim_file = usd_io.read_animations(path)
    mpu = stage_bound(anim_file.stage).meters_per_unit
    bound = stage_bound(anim_file.stage, max_error=bound_cm * 0.01 / mpu)
    bindings = skeleton_bindings(anim_file.stage)
    rows = []
    for anim in anim_file.animations:
        tracks = _tracks(anim)
        if "rotations" not in tracks:
            continue
        rigs = make_rigs(anim, bindings.get(anim.path, []), evaluation_times(tracks), path, device)
        if not rigs:
            continue
        total = sum(t.size for t, _ in tracks.values())
        t0 = time.perf_counter()
        ours = reduce_keys(tracks, rigs=rigs, max_error=bound.max_error, shell=bound.shell, device=device)
        ours_s = time.perf_counter() - t0
        target = max(ours.max_error, 1e-12)
        results = [("warpquat", ours.kept, ours_s, None)]
        for name, rule in (("gltf", gltf_kept), ("rdp", rdp_kept)):
            kept, seconds, tol = _tuned(rule, tracks, rigs, bound.shell, target, device)
            results.append((name, kept, seconds, tol))
        t0 = time.perf_counter()
        sparse = {n: sparse_kept(n, t, v, anim.tracks[n].type_name) for n, (t, v) in tracks.items()}
        results.append(("sparse", sparse, time.perf_counter() - t0, None))
        for name, kept, seconds, tol in results:
            count = sum(k.size for k in kept.values())
            worst, p99 = _errors(tracks, kept, rigs, bound.shell, device)
            size = _size(anim_file, anim, kept, tmp, name)
            ratio = count / max(sum(k.size for k in ours.kept.values()), 1)
            rows.append(f"| {path.name} | {bound_cm:g} cm | {anim.joint_count} x {total // len(tracks)} | {name} | "
                        f"{count}/{total} ({ratio:.2f}x ours) | {size / 1024:.1f} KiB | {worst:.3g} | {p99:.3g} | "
                        f"{seconds:.3f} s | {'' if tol is None else f'{tol:.3g}'} |")
    return rows


# ---------------------------------------------------------------- a big smooth rig


def make_big_rig(path: Path, joints: int, keys: int, rng) -> None:
    """A skeleton of `joints` joints in limbs of 10 from the root, 10 cm bones, each turning
    smoothly (a few sines), at 120 time codes a second; in centimetres."""
    stage = Usd.Stage.CreateNew(str(path))
    stage.SetTimeCodesPerSecond(120)
    stage.SetFramesPerSecond(120)
    from pxr import UsdGeom

    UsdGeom.SetStageMetersPerUnit(stage, 0.01)
    UsdSkel.Root.Define(stage, "/Rig")
    skel = UsdSkel.Skeleton.Define(stage, "/Rig/Skel")
    anim = UsdSkel.Animation.Define(stage, "/Rig/Skel/Anim")
    # 20 limbs of up to 10 joints from the root: depth at most 11, as in a character
    parents = [-1] + [0 if (j - 1) % 10 == 0 else j - 1 for j in range(1, joints)]
    names = []
    for j, p in enumerate(parents):
        names.append(f"j{j}" if p < 0 else f"{names[p]}/j{j}")
    skel.GetJointsAttr().Set(names)
    anim.GetJointsAttr().Set(names)
    offset = np.tile(np.array([0.0, 10.0, 0.0]), (joints, 1))
    rest = Vt.Matrix4dArray([Gf.Matrix4d(1.0).SetTranslateOnly(Gf.Vec3d(*o)) for o in offset])
    skel.GetRestTransformsAttr().Set(rest)
    skel.GetBindTransformsAttr().Set(rest)
    UsdSkel.BindingAPI.Apply(skel.GetPrim()).CreateAnimationSourceRel().SetTargets([anim.GetPath()])
    t = np.arange(keys) / 120.0
    freq = rng.uniform(0.2, 1.0, size=(3, joints))
    phase = rng.uniform(0, 2 * np.pi, size=(3, joints))
    amp = rng.uniform(0.05, 0.3, size=(3, joints))
    angles = (amp[None] * np.sin(2 * np.pi * freq[None] * t[:, None, None] + phase[None])).astype(np.float64)
    from scipy.spatial.transform import Rotation

    q = Rotation.from_euler("xyz", angles.transpose(0, 2, 1).reshape(-1, 3)).as_quat().reshape(keys, joints, 4)
    tr = np.tile(offset.astype(np.float32), (keys, 1, 1))
    tr[:, 0] = np.stack([np.sin(t) * 50, np.zeros_like(t), t * 100], -1)
    rot_attr, tr_attr = anim.GetRotationsAttr(), anim.GetTranslationsAttr()
    with Sdf.ChangeBlock():
        for k in range(keys):
            rot_attr.Set(Vt.QuatfArray.FromNumpy(q[k].astype(np.float32)), float(k))
            tr_attr.Set(Vt.Vec3fArray.FromNumpy(tr[k]), float(k))
    stage.GetRootLayer().Save()


def time_reduce_vs_resample(path: Path, tmp: Path, device, repeats: int = 7) -> list[str]:
    """The CLI's reduce and resample (2x the key density) on the same file, end to end,
    interleaved (resample, reduce, resample, ...), the best of `repeats` of each: called in
    this process (set-up done once), and as a user runs them, each a fresh
    `python -m warpquat` process (its imports and first kernel loads included)."""
    from usd_io import cli

    commands = (("resample --fps 240", ["resample", path, tmp / "r.usdc", "--fps", "240", "-q"]),
                ("reduce", ["reduce", path, tmp / "d.usdc", "-q"]))
    rows = []
    for where in ("in this process", "a fresh process each"):
        best = {label: math.inf for label, _ in commands}
        for _ in range(repeats if where == "in this process" else 3):
            for label, args in commands:
                argv = [str(a) for a in args] + ["--device", str(device)]
                t0 = time.perf_counter()
                if where == "in this process":
                    code = cli.main(argv)
                else:
                    code = subprocess.run([sys.executable, "-m", "warpquat", *argv], cwd=ROOT,
                                          capture_output=True).returncode
                best[label] = min(best[label], time.perf_counter() - t0)
                assert code == 0, label
        ratio = best["reduce"] / best["resample --fps 240"]
        rows += [f"| {label}, {where} | {s:.2f} s |" for label, s in best.items()]
        rows.append(f"| reduce / resample, {where} | {ratio:.2f}x |")
    return rows


# ---------------------------------------------------------------- FK


def bench_fk(path: Path, device, frames_wanted: int = 20000) -> list[str]:
    stage = Usd.Stage.Open(str(path))
    cache = UsdSkel.Cache()
    prim = next(p for p in stage.Traverse() if p.IsA(UsdSkel.Skeleton)
                and cache.GetSkelQuery(UsdSkel.Skeleton(p)).GetAnimQuery())
    query = cache.GetSkelQuery(UsdSkel.Skeleton(prim))
    anim = query.GetAnimQuery()
    times = list(anim.GetJointTransformTimeSamples())
    joints = len(query.GetJointOrder())
    best_usd = math.inf
    for _ in range(3):
        t0 = time.perf_counter()
        for t in times:
            query.ComputeJointSkelTransforms(t)
        best_usd = min(best_usd, time.perf_counter() - t0)
    usd_rate = len(times) * joints / best_usd
    anim_joints = [str(j) for j in anim.GetJointOrder()]
    joint_map = np.array([anim_joints.index(str(j)) if str(j) in anim_joints else -1 for j in query.GetJointOrder()])
    rot, tr, sc = [], [], []
    for t in times:
        a, b, c = anim.ComputeJointLocalTransformComponents(t)
        rot.append([[q.imaginary[0], q.imaginary[1], q.imaginary[2], q.real] for q in b])
        tr.append(np.array(a))
        sc.append(np.array(c))
    reps = max(1, frames_wanted // len(times))
    rot, tr, sc = (np.tile(np.array(x, np.float32), (reps, 1, 1)) for x in (rot, tr, sc))
    rest = np.array(UsdSkel.Skeleton(prim).GetRestTransformsAttr().Get())
    parents = np.array(query.GetTopology().GetParentIndices())
    rig = kinematics.make_rig(parents, animated_count=len(anim_joints), joint_map=joint_map, rest_transforms=rest,
                              device=device)
    arrays = kinematics.local_arrays(rot, tr, sc, rig.animated_count, rig.device)
    rows = [f"| {path.name} | {joints} | UsdSkel ComputeJointSkelTransforms loop | {usd_rate / 1e6:.2f} M/s | 1.00x |"]
    cores = os.cpu_count() or 1
    for threads in sorted({1, cores}):
        original = kinematics._threads
        kinematics._threads = lambda d, n=threads: n
        try:
            kinematics.world_transforms(rig, *arrays)
            best = math.inf
            for _ in range(5):
                wp.synchronize_device(rig.device)
                t0 = time.perf_counter()
                kinematics.world_transforms(rig, *arrays)
                wp.synchronize_device(rig.device)
                best = min(best, time.perf_counter() - t0)
        finally:
            kinematics._threads = original
        rate = rot.shape[0] * joints / best
        where = f"{threads} core{'s' if threads > 1 else ''}" if rig.device.is_cpu else rig.device.alias
        rows.append(f"| {path.name} | {joints} | warpquat world_transforms (float64 matrices out), {where} | "
                    f"{rate / 1e6:.2f} M/s | {rate / usd_rate:.1f}x |")
        original = kinematics._threads
        kinematics._threads = lambda d, n=threads: n
        try:
            out = kinematics.world_transforms(rig, *arrays)
            best = math.inf
            for _ in range(5):
                wp.synchronize_device(rig.device)
                t0 = time.perf_counter()
                kinematics.world_transforms(rig, *arrays, out=out)
                wp.synchronize_device(rig.device)
                best = min(best, time.perf_counter() - t0)
        finally:
            kinematics._threads = original
        rate = rot.shape[0] * joints / best
        rows.append(f"| {path.name} | {joints} | the same into a preallocated output (out=), {where} | "
                    f"{rate / 1e6:.2f} M/s | {rate / usd_rate:.1f}x |")
        floor = _write_floor(out, threads)
        rows.append(f"| {path.name} | {joints} | the output's write floor: constants into the same out= (96 B a "
                    f"joint), {where} | {floor / 1e6:.2f} M/s | {floor / usd_rate:.1f}x (FK out= at "
                    f"{rate / floor:.0%} of it) |")
        rate = _error_rate(rot, tr, sc, rig, threads)
        rows.append(f"| {path.name} | {joints} | warpquat FK + virtual-vertex error (reduce's kernel), {where} | "
                    f"{rate / 1e6:.2f} M/s | {rate / usd_rate:.1f}x |")
        if not rig.device.is_cpu:
            break
    return rows


@wp.kernel
def _write_constants(out: wp.array(dtype=wp.float64)):
    """A constant into every float64 of an output's memory, a thread an element: a flat 1-D
    launch, which Warp's CPU back end vectorises (FK's own layout, a thread a frame storing
    its joints' 3x3s and 3-vectors, writes the same bytes at half this rate or less)."""
    i = wp.tid()
    out[i] = wp.float64(1.0)


def _write_floor(out, threads: int) -> float:
    """Joint transforms a second that writing FK's output (float64 3x3 and 3-vector a joint)
    takes at best, into memory already written once: FK cannot beat it."""
    device = out[0].device
    frames, joints = out[0].shape
    flats = [wp.array(ptr=a.ptr, dtype=wp.float64, shape=(a.size * n,), device=device)
             for a, n in zip(out, (9, 3))]

    def launch() -> None:
        parts = 1 if device.is_cuda else max(1, threads)
        calls = []
        for flat in flats:
            bounds = np.linspace(0, flat.shape[0], parts + 1).astype(int)
            calls += [(flat, int(lo), int(hi)) for lo, hi in zip(bounds[:-1], bounds[1:])]
        if parts == 1:
            for flat, _, _ in calls:
                wp.launch(_write_constants, dim=flat.shape[0], inputs=[flat], device=device)
            return
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(parts) as pool:
            list(pool.map(lambda c: wp.launch(_write_constants, dim=c[2] - c[1], inputs=[c[0][c[1]:c[2]]],
                                              device=device), calls))

    launch()
    best = math.inf
    for _ in range(5):
        wp.synchronize_device(device)
        t0 = time.perf_counter()
        launch()
        wp.synchronize_device(device)
        best = min(best, time.perf_counter() - t0)
    return frames * joints / best


def _error_rate(rot, tr, sc, rig, threads) -> float:
    """Joint transforms a second of reduce's evaluation: FK and the error of every joint's
    virtual vertices against the reference, at every frame (the input's own curve)."""
    from warpquat import _reduce_error
    from warpquat import reduce as reduce_module

    times = np.arange(rot.shape[0], dtype=np.float64)
    tracks = {"rotations": (times, rot), "translations": (times, tr), "scales": (times, sc)}
    original = _reduce_error._threads  # the evaluator's launches split over `threads` cores
    _reduce_error._threads = lambda d, n=threads: n
    try:
        ev = reduce_module._prepare(tracks, [rig], max_error=1.0, shell=3.0, max_angle=1e-4, device=rig.device)
        frames = np.arange(times.size)
        ev.curve_errors(frames, {})
        best = math.inf
        for _ in range(5):
            t0 = time.perf_counter()
            ev.curve_errors(frames, {})
            best = min(best, time.perf_counter() - t0)
    finally:
        _reduce_error._threads = original
    return times.size * rig.joint_count / best


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--files", nargs="*", type=Path, default=DEFAULT_FILES)
    parser.add_argument("--big-joints", type=int, default=200)
    parser.add_argument("--big-keys", type=int, default=10000)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--skip-peers", action="store_true")
    parser.add_argument("--fk-only", action="store_true", help="the FK table alone")
    parser.add_argument("--bounds-cm", type=float, nargs="+", default=[0.01, 0.1],
                        help="max world error, centimetres (default ACL's 0.01 and 0.1)")
    args = parser.parse_args(argv)
    wp.config.quiet = True
    wp.init()
    device = warpquat.resolve_device(args.device)
    print(f"# bench_reduce, {_dt.datetime.now(_dt.timezone.utc):%Y-%m-%d %H:%M} UTC, warp {wp.__version__}, "
          f"usd {'.'.join(map(str, Usd.GetVersion()))}, {device.alias}, {os.cpu_count()} cores")
    with tempfile.TemporaryDirectory() as tmp_name:
        if args.fk_only:
            return _print_fk(args.files, device)
        tmp = Path(tmp_name)
        big = tmp / "big_rig.usdc"
        t0 = time.perf_counter()
        make_big_rig(big, args.big_joints, args.big_keys, np.random.default_rng(7))
        seconds = time.perf_counter() - t0
        print(f"(built {big.name}: {args.big_joints} x {args.big_keys} keys in {seconds:.1f} s)", file=sys.stderr)
        if not args.skip_peers:
            print("\n| file | bound | joints x keys | rule | kept time codes | size | max error | p99 error | time | "
                  "tolerance |")
            print("|---|---|---|---|---|---|---|---|---|---|")
            for path in [p for p in args.files if p.exists()]:
                for bound_cm in args.bounds_cm:
                    for row in bench_file(path, device, tmp, bound_cm):
                        print(row, flush=True)
        print(f"\n| {big.name} ({args.big_joints} x {args.big_keys}), CLI end to end | best, interleaved |\n"
              "|---|---|")
        for row in time_reduce_vs_resample(big, tmp, device):
            print(row, flush=True)
    return _print_fk(args.files, device)


def _print_fk(files, device) -> int:
    print("\n| file | joints | FK | joint transforms/s | vs UsdSkel |\n|---|---|---|---|---|")
    for path in [p for p in files if p.exists()][:2]:
        for row in bench_fk(path, device):
            print(row, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
