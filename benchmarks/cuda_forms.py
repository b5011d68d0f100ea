"""The plan's choices on a GPU, measured side by side: slerp's arc tables against its
polynomial form by density (a Sampler's set-up + one call, and the call alone), and the
exact Bezier's inner levels ("short", four series terms, which the plan takes where every
control leg is short, against "full") with what the one-shot pays to know its longest leg.

    python benchmarks/cuda_forms.py [--joints 1024] [--frames 100000] [--per-key 10,20,40,100] [--repeats 7]

Rows: share of the write floor (the copy bandwidth over the output's bytes), medians of
--repeats, the memory pool keeping freed memory (as the command line sets it). Where the
polynomial form's set-up + one call beats the arc tables', "auto" should not take the
tables there (plan.ARC_DENSITY); where "full" inner levels cost little more than "short",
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

    for per_key in (int(n) for n in args.per_key.split(",")):
        keys = args.frames // per_key
        for data in ("smooth", "wild"):
            q, kt, st = make_data(np.random.default_rng(3), args.joints, args.frames, keys, smooth=data == "smooth")
            kd, ktd, std = (wp.array(q, dtype=wp.quatf, device=device), wp.array(kt, dtype=wp.float64, device=device),
                            wp.array(st, dtype=wp.float64, device=device))
            out = wp.empty((args.frames, args.joints), dtype=wp.quatf, device=device)
            cases = [("slerp arc", "slerp", {"slerp_form": "arc"}, None),
                     ("slerp polynomial", "slerp", {"slerp_form": "polynomial"}, None)]
            if per_key == 10:
                cases += [("bezier exact, inner as planned", "bezier", {"bezier_evaluation": "exact"}, None),
                          ("bezier exact, inner full", "bezier", {"bezier_evaluation": "exact"}, "full")]
            for label, method, options, inner in cases:
                def fresh(method=method, options=options):
                    return wq.Sampler(kd, ktd, method=method, device=device, **options)

                sampler = fresh()
                plan = sampler.plan(args.frames)
                if inner is not None:
                    plan = plan._replace(inner=inner)

                def once(fresh=fresh, inner=inner):
                    s = fresh()
                    p = s.plan(args.frames)
                    s.sample_device(std, out, plan=p if inner is None else p._replace(inner=inner))

                alone = timed(lambda sampler=sampler, plan=plan: sampler.sample_device(std, out, plan=plan), device,
                              args.repeats)
                first = pool_keeping_freed(device, lambda once=once: timed(once, device, args.repeats))
                print(f"| {data} {keys} | {per_key} | {label} (inner {plan.inner}) | {share(first)} | {share(alone)} |",
                      flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
