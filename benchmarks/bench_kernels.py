"""Kernel benchmark suite: warpquat's methods against peers, on the same data, in one process.

    python benchmarks/bench_kernels.py                  # CPU, and CUDA when present
    python benchmarks/bench_kernels.py --full           # the issue's sizes on every device
    python benchmarks/bench_kernels.py --device cuda --json out.json

For each device it first measures copy bandwidth (read + write counted), which over 16
bytes is the write-only floor in float32 samples/s; then every kernel's median time
over repeats after a warm-up, its samples/s, bytes written per second, ratio to the
floor, and accuracy (max angle against the float64 reference, on a subset). Ratios
between peers come last. Needs no pxr (the USD peer is skipped without it).
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import warp as wp

wp.config.log_level = wp.LOG_WARNING
sys.path.insert(0, str(Path(__file__).resolve().parent))
import peers  # noqa: E402
from variants import HALVES, force_fit_terms, sample_with, sampling_variant  # noqa: E402

import warpquat as wq  # noqa: E402
from warpquat import plan as P  # noqa: E402
from warpquat import reference as R  # noqa: E402

# (method, slerp_form): the default form first, then the forms it replaced, side by side
VARIANTS = [("held", "auto"), ("nlerp", "auto"), ("slerp", "arc"), ("slerp", "polynomial"), ("slerp", "trigonometric"),
            ("bezier", "arc"), ("bezier", "polynomial"), ("bezier", "trigonometric")]
GPU_SIZES = [(64, 10_000), (1_024, 100_000), (10_000, 10_000)]
CPU_SIZES = [(64, 10_000), (1_024, 10_000)]
KEYS = 1_000


def median_time(run, sync, repeats: int, *, min_seconds: float = 0.0) -> float:
    """Median seconds per call of run(), after a warm-up call.

    With min_seconds, each repeat times enough back-to-back calls to last about that long
    and divides: on CUDA the host then queues the next launch while the GPU runs the last
    one, as a stream of calls does, so a kernel of a millisecond is not timed as one
    launch-and-synchronise round trip.
    """
    run()
    sync()
    calls = 1
    if min_seconds > 0:
        start = time.perf_counter()
        run()
        sync()
        calls = max(1, min(1000, int(min_seconds / max(time.perf_counter() - start, 1e-6))))
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(calls):
            run()
        sync()
        times.append((time.perf_counter() - start) / calls)
    return statistics.median(times)


def copy_bandwidth(device, nbytes: int) -> float:
    """Bytes per second moved by a device-to-device copy, read and write both counted."""
    n = nbytes // 16
    src = wp.zeros(n, dtype=wp.vec4f, device=device)
    dst = wp.empty_like(src)
    seconds = median_time(lambda: wp.copy(dst, src), lambda: wp.synchronize_device(device), 5,
                          min_seconds=0.02 if device.is_cuda else 0.0)
    return 2 * n * 16 / seconds


def make_data(rng, joints: int, frames: int, keys: int = KEYS, *, smooth: bool = False, dense: bool = False):
    """Keys, key times (uneven), sample times. The default keys are wild (median 25 degrees
    from one key to the next, some near 180, with sign flips): the worst case for the
    Bezier's branches. smooth=True is a random walk of about 2.5 degrees a key from random
    starts (some steps are much wider); dense=True one of about 1 degree (4D) a key from
    unit starts, like motion capture keys: every Bezier control leg stays under SHORT_ARC
    (under 0.16 rad at the benchmark's sizes), so its inner levels run branch-free."""
    if dense:
        start = R.normalize(rng.normal(size=(1, joints, 4)))
        q = R.normalize(start + np.cumsum(rng.normal(size=(keys, joints, 4)) * 0.01, axis=0)).astype(np.float32)
    elif smooth:
        q = rng.normal(size=(1, joints, 4)) + np.cumsum(rng.normal(size=(keys, joints, 4)) * 0.03, axis=0)
        q = R.normalize(q).astype(np.float32)
    else:
        q = rng.normal(size=(keys, joints, 4)).astype(np.float32)
        q /= np.linalg.norm(q, axis=-1, keepdims=True)
        q = R.normalize(np.cumsum(q * 0.3, axis=0) + q).astype(np.float32)
    q *= np.where(rng.random((keys, joints, 1)) < 0.1, -1, 1).astype(np.float32)
    key_times = np.cumsum(rng.uniform(0.5, 1.5, size=keys))
    sample_times = np.linspace(key_times[0], key_times[-1], frames)
    return q, key_times, sample_times


def accuracy(sampler, keys, key_times, sample_times, method, dtype, kernel=None, plan=None) -> float:
    """Max angle against the float64 reference on up to 256 joints x 2048 frames; with
    `kernel` (a variant), of that kernel's output; with `plan`, of that plan's."""
    sub_t = sample_times[:: max(1, sample_times.size // 2048)]
    if plan is not None:
        sub = wp.array(sub_t, dtype=wp.float64, device=sampler.device)
        out = sampler.sample_device(sub, plan=plan).numpy()
    elif kernel is None:
        out = sampler(sub_t)
    else:
        out = sample_with(sampler, kernel, wp.array(sub_t, dtype=wp.float64, device=sampler.device)).numpy()
    out = np.asarray(out, dtype=np.float64)[:, :256]
    # the reference at the times the sampler samples: a time within float drift of a key is
    # that key's (wq.snap_times), which the float64 reference is not told
    ref = R.sample(keys[:, :256].astype(np.float64), key_times, wq.snap_times(sub_t, key_times), method=method)
    return float(R.rotation_angle(out, ref).max())


def variant_rows(is_cuda: bool):
    """(method, data, inner, variant) rows beside the defaults at one size.

    A variant is a dict of variants.sampling_variant's options (by_segment: the
    segment-by-segment loop of the one-joint-a-thread default, else the frame-by-frame
    loop, which loads the segment data every sample; store "vector": one 16-byte store
    instead of quaternion assignment's four 4-byte ones); None is the default kernel.
    Data "smooth": keys where the Bezier's inner SLERPs all take their short branch.
    Inner (bezier) "fitted": the curve fitted once per segment (bezier_evaluation), "exact":
    de Casteljau at every sample with the inner levels chosen from the data, "near" /
    "full": exact with those inner levels. Inner "sqrt" (nlerp): normalised by a square root
    and a division instead of the reciprocal square root. The CPU (whose threads write runs of joints) gets the frame
    loop's variants only."""
    inner_of = {"bezier": "full" if is_cuda else "near"}
    seg, frames = dict(by_segment=True), dict(by_segment=False)
    rows = []
    for method in ("held", "nlerp", "slerp", "bezier"):
        variants = [frames, dict(seg, store="vector")]
        rows += [(method, "wild", inner_of.get(method), v) for v in variants if is_cuda or not v["by_segment"]]
    if is_cuda:
        rows += [("nlerp", "wild", "sqrt", v) for v in (frames, seg)]
        rows += [("slerp", "smooth", None, v) for v in (None, frames)]
        rows += [("bezier", "wild", inner, None) for inner in ("near", "fitted")]
        rows += [("bezier", data, inner, None) for data in ("smooth", "dense") for inner in ("exact", "fitted")]
        rows += [("bezier", "dense", "full", None)]
        # the lean loop without its piece switch in place (the default)
        rows += [("bezier", data, "fitted", dict(switch=False)) for data in ("wild", "smooth", "dense")]
        # the fitted kernel's halves alone (what a split into two launches would cost; the
        # fitted-only kernel needs no exact path's registers: 94 a thread against 115, Warp
        # 1.19.0 for sm_90, sass_report.py); --lean keeps the wild keys' one (LEAN_VARIANTS)
        rows += [
            ("bezier", data, "fitted", dict(seg, family="bezier_fit_fitted")) for data in ("wild", "smooth", "dense")
        ]
        rows += [
            ("bezier", data, "fitted", dict(seg, family=f))
            for f in ("bezier_fit_lean", "bezier_fit_eager", "bezier_fit_pairs")
            for data in ("wild", "smooth")
        ]
        rows += [("bezier", "dense", "fitted", dict(seg, family="bezier_fit_lean"))]
        # short legs take the six-term fit: the ten-term one beside it
        rows += [("bezier", data, "fitted", dict(terms=10)) for data in ("smooth", "dense")]
        rows += [("bezier", "dense", "fitted", dict(seg, family="bezier_fit_exact"))]
        rows += [("bezier", "smooth", "fitted", dict(block=b)) for b in ((32, 1), (128, 1))]
        # a register cap (more warps an SM; the exact path may spill)
        rows += [("bezier", data, "fitted", dict(seg, family="bezier_fit", registers=r))
                 for data in ("wild", "smooth") for r in (64, 80)]
        rows += [("bezier", "wild", "full", dict(seg, registers=r)) for r in (80, 64)]
        rows += [r for r in LEAN_VARIANTS if r not in rows]
    return rows


#: the fitted Bezier's kernel variants: their labels, and those that write half the output
FIT_FAMILY_LABELS = {"bezier_fit_fitted": " fitted-only", "bezier_fit_exact": " exact-only",
                     "bezier_fit_eager": " eager", "bezier_fit_pairs": " pairs", "bezier_fit_lean": " lean",
                     "bezier_fit_fitted_lean": " fitted-only lean"}
#: variant rows that --lean keeps, the rows that decide the defaults first. On an H100
#: (runs 11-12, 2026-12-17, BENCHMARKS.md) the lean loop was 1.08-1.29x the plain one and
#: its piece switch in place (a warp whose joints cut a segment in different pieces, 98% of
#: the wild keys' warps, stays on one frame) 1.28x the lean loop on the wild keys, 1.15x
#: on smooth keys: both are the default now, and the split launches lost. So: the lean
#: loop without the switch; the ten-term fit on the keys where the six-term one is chosen
#: (level with six terms once the switch keeps the warps together); the plain loop; the
#: fitted-only lean half on the wild keys (what no exact path at all would give: run 12,
#: as fast as the kernel with both); then the older variants: capped at 80 registers, the
#: coefficients loaded eagerly, two frames an iteration.
LEAN_VARIANTS = [("bezier", data, "fitted", dict(switch=False)) for data in ("wild", "smooth", "dense")] + [
                 ("bezier", "smooth", "fitted", dict(terms=10)), ("bezier", "dense", "fitted", dict(terms=10)),
                 ("bezier", "wild", "fitted", dict(lean=False)),
                 ("bezier", "wild", "fitted", dict(by_segment=True, family="bezier_fit_fitted_lean")),
                 ("bezier", "wild", "fitted", dict(by_segment=True, family="bezier_fit", registers=80)),
                 ("bezier", "wild", "fitted", dict(by_segment=True, family="bezier_fit_eager")),
                 ("bezier", "wild", "fitted", dict(by_segment=True, family="bezier_fit_pairs"))]


#: the first of them, which decide the defaults (--few: the shortest run)
DECIDING = LEAN_VARIANTS[:5]


def fit_label(sampler) -> str:
    """A fitted Bezier row's label: pieces a segment (on average), and the share of pieces
    evaluated exactly."""
    misses, pieces = sampler.fit_misses()
    segments = (sampler.key_count - 1) * sampler.joint_count
    terms = sampler._fit_tables().terms
    return f" ({terms} terms, {pieces / segments:.2f} pieces a segment, {100 * misses / pieces:.2g}% exact)"


def densify_rows(device, joints, frames, repeats, add, sync, min_seconds):
    """Keys densified at 100 frames a key (bezier, float32), smooth keys and the wild ones,
    exact beside fitted: the sampling call alone (median), and one fresh sampler's set-up
    and first call together (its arc tables and, fitted, the fit), as a one-shot job pays."""
    out = wp.empty((frames, joints), dtype=wp.quatf, device=device)
    for data in ("smooth", "wild"):
        keys, key_times, sample_times = make_data(np.random.default_rng(9), joints, frames, frames // 100,
                                                  smooth=data == "smooth")
        st = wp.array(sample_times, dtype=wp.float64, device=device)
        for evaluation in ("exact", "fitted"):
            def fresh(keys=keys, key_times=key_times, evaluation=evaluation):
                return wq.Sampler(keys, key_times, method="bezier", device=device, bezier_evaluation=evaluation)
            sampler = fresh()
            seconds = median_time(lambda sampler=sampler, st=st: sampler.sample_device(st, out), sync, repeats,
                                  min_seconds=min_seconds)
            err = accuracy(sampler, keys, key_times, sample_times, "bezier", np.float32)
            label = f"warpquat {evaluation}, {data} keys, 100 frames/key"
            if evaluation == "fitted":
                label += fit_label(sampler)
            add(label, "bezier", "float32", seconds, err, keys=keys.shape[0])
            one_shot = median_time(lambda fresh=fresh, st=st: fresh().sample_device(st, out), sync,
                                   max(1, repeats // 2))
            # where a one-shot call's set-up goes: the constructor (key checks, handles), then
            # the tables the first call builds (arc tables; fitted: the fit too)
            start = time.perf_counter()
            sampler = fresh()
            sync()
            built = time.perf_counter()
            sampler._arc_tables()
            if evaluation == "fitted":
                sampler.fit_misses()
            sync()
            print(f"  set-up, {evaluation}, {data} keys: constructor {1e3 * (built - start):.2f} ms, tables "
                  f"{1e3 * (time.perf_counter() - built):.2f} ms; one sampling call {1e3 * seconds:.2f} ms", flush=True)
            add(f"warpquat {evaluation}, {data} keys, 100 frames/key, set-up + call", "bezier", "float32", one_shot,
                None, keys=keys.shape[0])


def bench_device(device, sizes, repeats, rng, *, dtypes, with_peers, log, extra_at=(1_024, 100_000), methods=None,
                 lean=False, few=False):
    """methods: only these methods' rows (None: all); the peers run regardless. lean: no
    variants (block shapes, other forms, kernel variants) but LEAN_VARIANTS, only the rows
    the targets read; few: of those only DECIDING."""
    kept = DECIDING if few else LEAN_VARIANTS
    wanted = (lambda method: True) if methods is None else (lambda method: method in methods)
    rows = []
    is_cuda = device.is_cuda
    def sync():
        wp.synchronize_device(device)

    min_seconds = 0.02 if is_cuda else 0.0  # back-to-back calls on CUDA (see median_time)
    bw = copy_bandwidth(device, (1 << 30) if is_cuda else (1 << 28))
    # a write-only kernel may spend all the bandwidth that a copy splits between its reads
    # and its writes: the floor is the copy's bytes/s (read + write) over 16 bytes a sample
    floor = bw / 16
    log(
        f"[{device.alias}] {device.name}: copy {bw / 1e9:.1f} GB/s (read+write) -> write-only floor "
        f"{floor / 1e9:.2f} G samples/s"
    )
    for joints, frames in sizes:
        keys, key_times, sample_times = make_data(rng, joints, frames)
        samples = joints * frames
        st = wp.array(sample_times, dtype=wp.float64, device=device)

        def add(impl, method, dtype, seconds, err, keys=KEYS, samples=samples, joints=joints, frames=frames):
            rate = samples / seconds
            row = dict(device=device.alias, card=device.name, impl=impl, method=method, dtype=dtype,
                       joints=joints, frames=frames, keys=keys, seconds=seconds, samples_per_s=rate,
                       bytes_per_s=rate * (16 if dtype == "float32" else 32), floor_ratio=rate / floor
                       if dtype == "float32" else None, max_err_rad=err)
            rows.append(row)
            log(f"  {joints:>6} x {frames:<7} {impl:24s} {method:7s} {dtype:7s} {rate / 1e6:10.1f} M/s"
                + (f"  {100 * row['floor_ratio']:5.1f}% of floor" if row["floor_ratio"] is not None else "")
                + (f"  err {err:.2e} rad" if err is not None else ""))

        for dtype in dtypes:
            k = keys.astype(dtype)
            for method, form in [v for v in VARIANTS if wanted(v[0]) and not (lean and v[1] not in ("arc", "auto"))]:
                if dtype == np.float64 and form in ("arc", "polynomial"):
                    continue
                thread_counts = (
                    [None] if is_cuda or method in ("held", "nlerp") or form not in ("arc", "polynomial") else [1, None]
                )
                # on CUDA, also threads that write several consecutive frames of one joint
                default_block = P.CUDA_BEZIER_BLOCK if method == "bezier" else P.CUDA_BLOCK
                blocks = [None] + ([b for b in ((32, 1), (64, 1), (128, 1)) if b != default_block]
                                   if is_cuda and form in ("arc", "auto") and not lean else [])
                for threads, block in [(t, b) for t in thread_counts for b in blocks]:
                    sampler = wq.Sampler(k, key_times, method=method, device=device, slerp_form=form, threads=threads,
                                         block=block)
                    out = wp.empty((frames, joints), dtype=wp.quatf if dtype == np.float32 else wp.quatd, device=device)
                    seconds = median_time(
                        lambda sampler=sampler, st=st, out=out: sampler.sample_device(st, out), sync, repeats,
                        min_seconds=min_seconds,
                    )
                    err = accuracy(sampler, keys, key_times, sample_times, method, dtype) if method != "held" else 0.0
                    label = "warpquat" if form == "auto" else f"warpquat {form}"
                    if not is_cuda:
                        label += f" x{sampler.threads}"
                    if block is not None:
                        label += f" {block[0]}x{block[1]}/thread"
                    add(label, method, np.dtype(dtype).name, seconds, err)
                    del out
        if (is_cuda or extra_at != (1_024, 100_000)) and (joints, frames) == extra_at:
            smooth = make_data(np.random.default_rng(7), joints, frames, smooth=True)
            dense = make_data(np.random.default_rng(8), joints, frames, dense=True)
            for method, data, inner, variant in [r for r in variant_rows(is_cuda) if wanted(r[0])
                                                 and not (lean and r not in kept
                                                          and (r[3] is not None or r[2] in ("near", "full")))]:
                k, kt = {"wild": (keys, key_times), "smooth": smooth[:2], "dense": dense[:2]}[data]
                # the arc form for slerp and bezier also on the accuracy check's sparser frames
                form = "arc" if method in ("slerp", "bezier") else "auto"
                evaluation = "fitted" if inner == "fitted" else "exact"
                # a variant of the sampler's own (its block shape, the fit's terms), or of the
                # fitted kernel's loop (no lean loop: the plain one; no switch: the lean loop
                # without its piece switch)
                own = {key: (variant or {}).get(key) for key in ("block", "terms", "lean", "switch")}
                block, terms = own["block"], own["terms"]
                if own["lean"] is False:
                    variant = dict(by_segment=True, family="bezier_fit")
                elif own["switch"] is False:
                    variant = dict(by_segment=True, family="bezier_fit_lean")
                elif any(v is not None for v in own.values()):
                    variant = None
                sampler = wq.Sampler(k, kt, method=method, device=device, slerp_form=form, bezier_evaluation=evaluation,
                                     block=block)
                if terms:
                    force_fit_terms(sampler, terms)
                plan = None  # the sampler's own, unless the row names the Bezier's inner levels
                if method == "bezier" and inner in ("near", "full", "short"):
                    plan = sampler.plan(frames)._replace(inner=inner)
                label = (
                    "warpquat" + (f" {inner}" if inner else "") + (f" {block[0]}x{block[1]}/thread" if block else "")
                )
                label += f" {terms} terms only" if terms else ""
                label += "".join(f" no {key}" if own[key] is False else "" for key in ("lean", "switch"))
                if variant is not None:
                    family = {"held": "held", "nlerp": "nlerp", "slerp": "slerp_arc"}.get(
                        method, f"bezier_arcs_{inner}"
                    )
                    family = family.replace("_near", "") + ("_sqrt" if inner == "sqrt" else "")
                    options = dict(variant)
                    family = options.pop("family", family)
                    label += (" seg" if options["by_segment"] else " frames") + \
                        (" v16" if options.get("store") == "vector" else "") + \
                        (f" {options['registers']} regs" if options.get("registers") else "") + \
                        FIT_FAMILY_LABELS.get(family, "")
                if inner == "fitted":
                    label += fit_label(sampler)
                label += "" if data == "wild" else f", {data}"
                try:
                    kernel = None
                    if variant is not None:
                        if family.startswith("bezier_fit"):
                            options["terms"] = sampler._fit_tables().terms
                        kernel = sampling_variant(family, **options)
                    out = wp.empty((frames, joints), dtype=wp.quatf, device=device)
                    if kernel is None:
                        def call(sampler=sampler, st=st, out=out, plan=plan):
                            sampler.sample_device(st, out, plan=plan)
                    else:
                        def call(sampler=sampler, kernel=kernel, st=st, out=out):
                            sample_with(sampler, kernel, st, out)
                    seconds = median_time(call, sync, repeats, min_seconds=min_seconds)
                    err = None if variant is not None and family in HALVES else (  # a half writes half
                        accuracy(sampler, k, kt, sample_times, method, np.float32, kernel, plan=plan)
                        if method != "held" else 0.0)
                except Exception as exc:  # a variant that does not build is reported, not fatal
                    log(f"  {label} {method}: failed: {type(exc).__name__}: {exc}")
                    continue
                add(label, method, "float32", seconds, err)
                del out
        if dtype == np.float32 and is_cuda:
            # the hardware's own write: cudaMemset of the same output (what no kernel beats)
            out = wp.empty((frames, joints), dtype=wp.quatf, device=device)
            add(
                "memset (write ceiling)",
                "held",
                "float32",
                median_time(out.zero_, sync, repeats, min_seconds=min_seconds),
                None,
            )
            del out
        if with_peers:  # before the densify rows: a run cut short still has the peers' ratios
            peer_list = [("wp.quat_slerp kernel", peers.warp_builtin_slerp)]
            try:
                import torch  # noqa: F401
                peer_list.append(("torch vectorised", peers.torch_slerp))
            except ImportError:
                log("  (torch not importable: PyTorch peer skipped)")
            if not is_cuda:
                peer_list += list(peers.CPU_PEERS.items())
            for name, make in peer_list:
                # slow CPU peers run on a slice of the frames; rates are per sample
                sub = sample_times
                if (
                    name
                    in (
                        "scipy Slerp",
                        "USD Attribute.Get",
                        "numpy (vectorised, f64)",
                        "numpy-quaternion",
                        "torch vectorised",
                    )
                    and not is_cuda
                ):
                    sub = sample_times[: max(1, min(frames, 2_000_000 // joints))]
                try:
                    run, fetch = make(keys, key_times, sub, device)
                except ImportError as exc:
                    log(f"  ({name} skipped: {exc})")
                    continue
                seconds = median_time(run, sync, repeats if name not in ("scipy Slerp", "USD Attribute.Get") else 1,
                                      min_seconds=min_seconds)
                got = fetch()[:: max(1, sub.size // 2048), :256]
                ref = R.sample(
                    keys[:, :256].astype(np.float64), key_times, sub[:: max(1, sub.size // 2048)], method="slerp"
                )
                err = float(R.rotation_angle(got, ref).max())
                add(name, "slerp", "float32", seconds * samples / (joints * sub.size), err)
        if wanted("bezier") and ((joints, frames) == extra_at or (not is_cuda and (joints, frames) == CPU_SIZES[-1])):
            densify_rows(device, joints, frames, repeats, add, sync, min_seconds)
    return rows, dict(device=device.alias, card=device.name, copy_bytes_per_s=bw, floor_samples_per_s=floor)


def ratio_lines(rows):
    lines = []
    by = {(r["device"], r["joints"], r["frames"], r["impl"], r["method"], r["dtype"]): r for r in rows}
    for (dev, j, f, impl, method, dtype), r in sorted(by.items()):
        if not impl.startswith(("warpquat", "memset")) or dtype != "float32":
            continue
        name = f"{impl} {method}"
        for peer in (
            "wp.quat_slerp kernel",
            "torch vectorised",
            "USD Attribute.Get",
            "numpy-quaternion",
            "scipy Slerp",
        ):
            p = by.get((dev, j, f, peer, "slerp", "float32"))
            if p and method in ("slerp", "bezier", "nlerp"):
                lines.append(
                    f"{dev:6s} {j:>6} x {f:<7} {name:34s} / {peer:22s} = "
                    f"{r['samples_per_s'] / p['samples_per_s']:8.2f}x"
                )
        one = by.get((dev, j, f, impl.replace(f" x{os.cpu_count()}", " x1"), method, dtype))
        if one is not None and one is not r:
            lines.append(
                f"{dev:6s} {j:>6} x {f:<7} {name:34s} / same on 1 thread       = "
                f"{r['samples_per_s'] / one['samples_per_s']:8.2f}x"
            )
        if r["floor_ratio"] is not None:
            lines.append(
                f"{dev:6s} {j:>6} x {f:<7} {name:34s} / write-only floor       = {100 * r['floor_ratio']:7.1f}%"
            )
    return lines


def stream_benchmark(device, joints, frames, log):
    """Output far larger than device memory, streamed in chunks (slerp, float32)."""
    rng = np.random.default_rng(5)
    keys, key_times, _ = make_data(rng, joints, 2)
    sampler = wq.Sampler(keys, key_times, method="slerp", device=device)
    times = np.linspace(key_times[0], key_times[-1], frames)
    checksum, chunks = 0.0, 0
    start = time.perf_counter()
    for _, _, block in sampler.iter_chunks(times, chunk_bytes=1 << 30):
        checksum += float(block[-1, 0, 3])  # touch each chunk, as a consumer would
        chunks += 1
    seconds = time.perf_counter() - start
    out_bytes = joints * frames * 16
    log(
        f"[{device.alias}] stream {joints} x {frames} slerp float32: {out_bytes / 1e9:.0f} GB out in {chunks} chunks, "
        f"{seconds:.1f} s, {joints * frames / seconds / 1e9:.2f} G samples/s, "
        f"{out_bytes / seconds / 1e9:.1f} GB/s to host"
    )
    return dict(device=device.alias, card=device.name, joints=joints, frames=frames, chunks=chunks, seconds=seconds,
                samples_per_s=joints * frames / seconds, bytes_to_host_per_s=out_bytes / seconds)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--device", choices=["all", "cpu", "cuda"], default="all")
    parser.add_argument("--full", action="store_true", help="the issue's sizes on CPU too (slow)")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--no-peers", action="store_true")
    parser.add_argument("--json", type=Path, help="write every row here")
    parser.add_argument(
        "--stream", metavar="JxF", help="also stream J joints x F frames in chunks (e.g. 10000x1000000)"
    )
    parser.add_argument("--sizes", metavar="JxF,...", help="only these sizes (e.g. 1024x100000)")
    parser.add_argument("--methods", metavar="M,...", help="only these methods' rows (e.g. bezier); peers still run")
    parser.add_argument(
        "--lean",
        action="store_true",
        help="each method's default kernel and the fitted Bezier's rows only, no variants but "
        "LEAN_VARIANTS (the fitted Bezier without its piece switch, ten terms against six, the plain loop, its "
        "half, register cap, eager and pairs; short runs)",
    )
    parser.add_argument("--few", action="store_true", help="with --lean: of its variants only those that decide "
                        "the defaults (DECIDING: the lean loop without its piece switch, ten terms; the shortest run)")
    args = parser.parse_args(argv)
    methods = set(args.methods.split(",")) if args.methods else None
    rng = np.random.default_rng(1)
    devices = []
    if args.device in ("all", "cpu"):
        devices.append(wp.get_device("cpu"))
    if args.device in ("all", "cuda") and wp.is_cuda_available():
        devices.append(wp.get_device("cuda"))
    stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    print(
        f"warpquat kernel benchmark, {stamp}; warp {wp.config.version}; {platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} cores; keys {KEYS}; command: {' '.join(sys.argv)}",
        flush=True,
    )
    all_rows, rooflines = [], []
    for device in devices:
        sizes = GPU_SIZES if (device.is_cuda or args.full) else CPU_SIZES
        if args.sizes:
            sizes = [tuple(int(x) for x in s.lower().split("x")) for s in args.sizes.split(",")]
        dtypes = (np.float32,) if device.is_cuda else (np.float32, np.float64)
        rows, roof = bench_device(device, sizes, args.repeats, rng, dtypes=dtypes, with_peers=not args.no_peers,
                                  methods=methods, lean=args.lean, few=args.few,
                                  log=lambda s: print(s, flush=True))
        all_rows += rows
        rooflines.append(roof)
    streams = []
    if args.stream:
        joints, frames = (int(x) for x in args.stream.lower().split("x"))
        for device in devices:
            streams.append(stream_benchmark(device, joints, frames if device.is_cuda else min(frames, 100_000),
                                            lambda s: print(s, flush=True)))
    print("\nratios (higher is better for warpquat)")
    for line in ratio_lines(all_rows):
        print(" ", line)
    if args.json:
        args.json.write_text(
            json.dumps(dict(date=stamp, rooflines=rooflines, rows=all_rows, streams=streams), indent=1)
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
