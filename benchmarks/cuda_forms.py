"""The plan's choices on a GPU, measured side by side: slerp's arc tables against its
polynomial form by density (a Sampler's set-up + one call, and the call alone), and the
exact Bezier's inner levels ("short", four series terms, which the plan takes where every
control leg is short, against "full") with what the one-shot pays to know its longest leg,
against the handles made where it samples (the CPU's one-call plan, "window"), and the
one call's exact arc Bezier made once a segment from its window (CUDA_ONE_SHOT_WINDOW)
against the same over its tables.

    python benchmarks/cuda_forms.py [--joints 1024] [--frames 100000] [--per-key 10,20,40,100] [--repeats 7]

Rows: share of the write floor (the copy bandwidth over the output's bytes), medians of
--repeats, the memory pool keeping freed memory (as the command line sets it). Where the
polynomial form's set-up + one call beats the arc tables', "auto" should not take the
tables there (plan.CUDA_SLERP_ARC_DENSITY); where "full" inner levels cost little more than "short",
the one-shot need not read its longest leg back before its launch.
"""

from __future__ import annotations

import datetime as _dt
import sys
from pathlib import Path

import numpy as np
import warp as wp

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_cuda import pool_keeping_freed, timed
from bench_kernels import copy_bandwidth, make_data
from options import parse_options

import warpquat as wq
from usd_io.warp_setup import KEEP_FREED_SHARE, keep_freed_device_memory
from warpquat import plan as wq_plan


def rows(device, arrays, frames: int, method: str, options: dict, changes: dict,
         repeats: int, *, single_use: bool = False) -> tuple[float, float, str]:
    """(a fresh Sampler's set-up + one call, the call alone on a built one, the plan's inner
    levels) in seconds, the plan's fields replaced by `changes` (SamplingPlan._replace);
    `single_use`: the plan of the sampler's one call (a one-shot's)."""
    keys, key_times, sample_times, out = arrays

    def planned(sampler):
        plan = sampler.plan(frames, single_use=single_use)
        if changes and plan.loop == "gathered":  # the CPU's vectorised loop runs one form: compare the frame loop's
            plan = plan._replace(loop="frames")
        return plan._replace(**changes)

    def once():
        sampler = wq.Sampler(keys, key_times, method=method, device=device, **options)
        sampler.sample_device(sample_times, out, plan=planned(sampler))

    built = wq.Sampler(keys, key_times, method=method, device=device, **options)
    plan = planned(built)
    alone = timed(lambda: built.sample_device(sample_times, out, plan=plan), device, repeats)
    first = pool_keeping_freed(device, lambda: timed(once, device, repeats))
    return first, alone, plan.inner


def one_shot_bezier(device, arrays, repeats: int, **constants) -> float:
    """wq.sample's exact Bezier (its output allocated) with the plan's `constants`
    (CUDA_ONE_SHOT_READS_LONGEST_LEG, CUDA_ONE_SHOT_WINDOW) set for the run."""
    keys, key_times, sample_times, _ = arrays
    saved = {name: getattr(wq_plan, name) for name in constants}
    for name, value in constants.items():
        setattr(wq_plan, name, value)
    try:
        return pool_keeping_freed(device, lambda: timed(
            lambda: wq.sample(keys, key_times, sample_times, method="bezier", bezier_evaluation="exact"), device,
            repeats))
    finally:
        for name, value in saved.items():
            setattr(wq_plan, name, value)


def window_kernels(device, arrays, repeats: int) -> list[tuple[str, float]]:
    """(label, seconds) of the one-call exact Bezier's window kernel alone (keys prepared,
    the one call's plan) at several frames a thread."""
    keys, key_times, sample_times, out = arrays
    sampler = wq.Sampler(keys, key_times, method="bezier", bezier_evaluation="exact", device=device)
    plan = sampler.plan(sample_times.shape[0], single_use=True)
    rows = []
    for fper in (64, 128, 256, 512):
        run = plan._replace(block=(fper, 1), loop="segments")
        seconds = timed(lambda r=run: sampler.sample_device(sample_times, out, plan=r), device, repeats)
        rows.append((f"{plan.handles} handles, {fper} frames a thread", seconds))
    return rows


def main(argv=None) -> int:
    args = parse_options(__doc__, argv, joints=1024, frames=100000, per_key="10,20,40,100", repeats=7)
    wp.config.quiet = True
    wp.init()
    device = wq.resolve_device("auto")
    floor = copy_bandwidth(device, (1 << 30) if device.is_cuda else (1 << 26)) / 16
    keep_freed_device_memory(KEEP_FREED_SHARE)
    print(f"# cuda_forms, {_dt.datetime.now(_dt.timezone.utc):%Y-%m-%d %H:%M} UTC, warp {wp.__version__}, "
          f"{device.alias} {device.name}: write floor {floor / 1e9:.1f} G quatf/s\n")
    print("| keys | frames a key | case | Sampler set-up + one call | call alone |\n|---|---|---|---|---|")
    samples = args.frames * args.joints

    def share(seconds: float) -> str:
        return f"{100 * samples / seconds / floor:.1f}%"

    densities = [int(n) for n in args.per_key.split(",")]
    for per_key in densities:
        keys = args.frames // per_key
        sparsest = per_key == min(densities)  # the Bezier's rows: at the lowest density alone
        for data in ("smooth", "wild"):
            q, kt, st = make_data(np.random.default_rng(3), args.joints, args.frames, keys, smooth=data == "smooth")
            arrays = (wp.array(q, dtype=wp.quatf, device=device), wp.array(kt, dtype=wp.float64, device=device),
                      wp.array(st, dtype=wp.float64, device=device),
                      wp.empty((args.frames, args.joints), dtype=wp.quatf, device=device))
            cases = [("slerp arc", "slerp", {"slerp_form": "arc"}, {}),
                     ("slerp polynomial", "slerp", {"slerp_form": "polynomial"}, {})]
            if sparsest:
                exact = {"bezier_evaluation": "exact"}
                cases += [("bezier exact, inner as planned", "bezier", exact, {}),
                          ("bezier exact, inner full", "bezier", exact, {"inner": "full"}),
                          # the CPU's inner levels: four terms where a SLERP's ends lie within 14 degrees
                          ("bezier exact, inner near", "bezier", exact, {"inner": "near"}),
                          # the CPU's one-call plan: handles made where it samples, no tables
                          ("bezier window, polynomial", "bezier", {**exact, "slerp_form": "polynomial"},
                           {"handles": "window", "inner": "near"})]
            for label, method, options, changes in cases:
                first, alone, planned = rows(device, arrays, args.frames, method, options, changes, args.repeats)
                print(f"| {data} {keys} | {per_key} | {label} (inner {planned}) | {share(first)} | {share(alone)} |",
                      flush=True)
            if sparsest:
                for label, seconds in window_kernels(device, arrays, args.repeats):
                    print(f"| {data} {keys} | {per_key} | bezier one call's kernel alone, {label} | | "
                          f"{share(seconds)} |", flush=True)
            if sparsest:
                # the one call's plan: the arc curve made once a segment from its window
                # (CUDA_ONE_SHOT_WINDOW), against the same plan over the arc tables
                for label, changes in (("one call's plan", {}), ("one call's plan over the tables",
                                                                 {"handles": "tables"})):
                    first, alone, planned = rows(device, arrays, args.frames, "bezier", exact, changes, args.repeats,
                                                 single_use=True)
                    print(f"| {data} {keys} | {per_key} | bezier exact, {label} (inner {planned}) | {share(first)} "
                          f"| {share(alone)} |", flush=True)
                for constants in ({"CUDA_ONE_SHOT_READS_LONGEST_LEG": True, "CUDA_ONE_SHOT_WINDOW": False},
                                  {"CUDA_ONE_SHOT_WINDOW": False}, {"CUDA_ONE_SHOT_WINDOW": True}):
                    seconds = one_shot_bezier(device, arrays, args.repeats, **constants)
                    told = ", ".join(f"{name} {value}" for name, value in constants.items())
                    print(f"| {data} {keys} | {per_key} | wq.sample bezier exact, {told} | {share(seconds)} | |",
                          flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
