"""The ``warpquat`` command line: resample UsdSkel animations, inspect them.

main() returns an exit code: 0 success, 1 bad input or a failed write, 2 bad usage.
Errors go to stderr prefixed with the program's name, with no traceback.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

PROG = "warpquat"

RESAMPLE_HELP = """\
Resample every SkelAnimation of INPUT (or the one --prim names) to --fps and write OUTPUT.

Output sample times, in the stage's time codes: t0 + k * timeCodesPerSecond / FPS for
k = 0, 1, ... up to the last one not after t1, where [t0, t1] is the animation's key range
over all its attributes. The duration in seconds is unchanged; framesPerSecond becomes FPS.

Rotations use --method. The default, slerp, is the value USD itself shows between two
quatf samples, so the bake matches what any USD viewer displays. Translations, scales
and blend shape weights are linear for lerp/nlerp/slerp, held for held, and a C1 cubic
for bezier. Attributes with a single sample or only a default are copied unchanged.

OUTPUT is INPUT with only those time samples and framesPerSecond changed; everything
else (prims, attributes, relationships, metadata, variants, sublayers) is kept. The
format follows OUTPUT's extension (.usda, .usdc, .usdz; .usd keeps the input's). The
write is atomic and the input is never modified (OUTPUT = INPUT needs --in-place).
Outputs of over 1 GiB of samples (huge rigs) are written as USD value clips in a folder
beside OUTPUT, in bounded memory; see --clip-frames.
"""

METHOD_HELP = {
    "held": "the key at or before each time (stepped)",
    "lerp": "component-wise, shortest path, not unit length",
    "nlerp": "normalised lerp: cheap, speeds up mid-interval",
    "slerp": "great arc at constant angular speed; what USD shows (default)",
    "bezier": "Shoemake's Bezier of SLERPs: passes through the keys, C1 in time",
}


class _Formatter(argparse.RawDescriptionHelpFormatter):
    pass


def _add_device(parser):
    parser.add_argument("--device", default="auto", metavar="auto|cpu|cuda[:i]",
                        help="where the kernels run: auto (CUDA if present, else CPU; default), cpu, cuda, cuda:1 ...")


def _add_method(parser):
    methods = "; ".join(f"{k}: {v}" for k, v in METHOD_HELP.items())
    parser.add_argument("--method", default="slerp", choices=list(METHOD_HELP), help=f"rotation interpolation ({methods})")


def _add_resample_options(parser):
    """The options that `resample` and `batch` share."""
    parser.add_argument("--fps", type=float, required=True, help="output frame rate, frames per second (e.g. 24, 30, 60)")
    _add_method(parser)
    _add_device(parser)
    parser.add_argument("--prim", metavar="PATH", help="resample only this SkelAnimation prim (in every file)")
    parser.add_argument("--clip-frames", default="auto", metavar="auto|0|N",
                        help="huge rigs: write the time samples as USD value clips of N frames each, in a folder "
                             "OUTPUT_STEM.clips-*/ beside OUTPUT, so that memory stays bounded by one clip; auto "
                             "(default) does so when the resampled samples exceed 1 GiB (clips of about 256 MiB); "
                             "0 always writes one layer")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG,
        description="Quaternion keyframes to dense, smooth joint rotations (NVIDIA Warp kernels, UsdSkel I/O).",
        formatter_class=_Formatter,
    )
    from . import __version__

    parser.add_argument("--version", action="version", version=f"{PROG} {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("resample", help="resample SkelAnimations to a frame rate", description=RESAMPLE_HELP,
                       formatter_class=_Formatter)
    p.add_argument("input", metavar="INPUT", help=".usd, .usda, .usdc or .usdz file")
    p.add_argument("output", metavar="OUTPUT", help="file to write (format by extension)")
    _add_resample_options(p)
    p.add_argument("--in-place", action="store_true", help="allow OUTPUT to be INPUT (still written atomically)")
    p.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")

    p = sub.add_parser(
        "batch", help="resample many files on Dask (local cluster or a farm's scheduler)", formatter_class=_Formatter,
        description="Resample every USD file that INPUTS name (files, directories searched recursively, glob "
                    "patterns) into DIR, mirroring the input tree. One Dask task per file; without --scheduler a "
                    "local cluster of --jobs worker processes runs them. A bad file does not stop the batch: it is "
                    "listed at the end with its reason and the exit code is 1. Outputs are atomic, so a rerun skips "
                    "outputs that exist and are newer than their input (--force redoes them) and an interrupted "
                    "batch resumes where it stopped. Where GPUs are present each local worker is pinned to one "
                    "(worker i to GPU i mod count); a farm's workers use GPU 0 of what CUDA_VISIBLE_DEVICES shows.")
    p.add_argument("inputs", nargs="+", metavar="INPUTS", help="files, directories or glob patterns ('clips/**/*.usd')")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory (created if missing)")
    _add_resample_options(p)
    p.add_argument("--format", choices=["usda", "usdc", "usdz"], help="output extension (default: the input's)")
    p.add_argument("--jobs", type=int, metavar="N", help="local worker processes (default: one per core)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="submit to this Dask scheduler (tcp://host:8786) instead")
    p.add_argument("--force", action="store_true", help="redo outputs that are already complete")
    p.add_argument("--report", type=Path, metavar="FILE", help="also write the per-file results as JSON")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")

    p = sub.add_parser(
        "plot", help="plot quaternion components and angular speed of joints", formatter_class=_Formatter,
        description="For each --joint: its quaternion components and its angular speed (deg/s) over time, for the "
                    "source keys (markers) and each of --methods resampled at --fps. Angular speed is where SLERP's "
                    "constancy, NLERP's mid-interval peak and the Bezier's smoothness show, and where a sign flip or "
                    "a stutter jumps out. PNG or SVG by OUTPUT's extension.")
    p.add_argument("input", metavar="INPUT")
    p.add_argument("--joint", action="append", required=True, metavar="NAME",
                   help="joint path or its last element; repeat for several")
    p.add_argument("--prim", metavar="PATH", help="the SkelAnimation to read (default: every one)")
    p.add_argument("--methods", default="slerp,nlerp,bezier", help="comma-separated (default: slerp,nlerp,bezier)")
    p.add_argument("--fps", type=float, help="resampling rate of the curves (default: 4x the stage's)")
    p.add_argument("-o", "--output", required=True, metavar="OUT.png", help=".png or .svg")

    p = sub.add_parser(
        "report", help="compare a resampled OUTPUT with its INPUT", formatter_class=_Formatter,
        description="Per animation and joint: the largest angle between OUTPUT and what USD shows for INPUT at the "
                    "same times, the largest angle at the INPUT's own key times, the largest jump of OUTPUT's "
                    "angular velocity at the input's keys, and the counts that `info` gives. Worst first. With "
                    "--max-angle DEG the exit code is 3 when any joint exceeds it, so that a pipeline can gate on it.")
    p.add_argument("input", metavar="INPUT")
    p.add_argument("output", metavar="OUTPUT")
    p.add_argument("--json", action="store_true", help="JSON instead of a table")
    p.add_argument("--max-angle", type=float, metavar="DEG", help="fail (exit 3) above this many degrees")
    p.add_argument("--top", type=int, default=20, help="joints shown in the table (default 20; JSON has all)")

    p = sub.add_parser("info", help="describe the SkelAnimations of a file",
                       description="Per animation: prim path, joint count, and per attribute its key count, time range, "
                                   "key spacing, sign flips between consecutive keys, non-unit quaternions and the "
                                   "largest step angle; the stage's timeCodesPerSecond and framesPerSecond.",
                       formatter_class=_Formatter)
    p.add_argument("input", metavar="INPUT")
    p.add_argument("--prim", metavar="PATH", help="describe only this SkelAnimation prim")
    p.add_argument("--json", action="store_true", help="JSON instead of a table")
    return parser


def _error(message: str) -> int:
    print(f"{PROG}: error: {message}", file=sys.stderr)
    return 1


def cmd_resample(args) -> int:
    import usd_io

    from ._host import resolve_device

    if not args.fps > 0:
        return _error(f"--fps must be a positive number; got {args.fps:g}")
    started = time.perf_counter()
    usd_io.check_output(args.input, args.output, in_place=args.in_place)
    from usd_io.clips import parse_clip_frames, resample_and_write

    clip_frames = parse_clip_frames(args.clip_frames)  # bad usage fails before the read
    anim_file = usd_io.read_animations(args.input, prim=args.prim)
    read_s = time.perf_counter()
    summary = resample_and_write(anim_file, args.output, fps=args.fps, method=args.method, device=args.device,
                                 clip_frames=clip_frames, progress=None if args.quiet else _clip_progress())
    done = time.perf_counter()
    if not args.quiet:
        clips = f"; {summary['clips']} value clips in {summary['clip_dir']}" if summary["clips"] else ""
        print(
            f"{args.output}: {summary['animations']} animation(s), {summary['joints']} joints, {summary['frames']} "
            f"samples at {args.fps:g} fps ({args.method}, {resolve_device(args.device).alias}); "
            f"read {read_s - started:.2f} s, resample and write {done - read_s:.2f} s{clips}"
        )
    return 0


def _clip_progress():
    """progress(done, total) for clip writing: a line on stderr every tenth of the way."""
    started = time.perf_counter()
    shown = [-1]

    def progress(done, total):
        tenth = done * 10 // max(total, 1)
        if tenth != shown[0]:
            shown[0] = tenth
            rate = done / max(time.perf_counter() - started, 1e-9)
            print(f"{PROG}: clip {done}/{total} written ({rate:.1f} clips/s)", file=sys.stderr, flush=True)

    return progress


def cmd_info(args) -> int:
    import usd_io
    from usd_io.info import format_table

    summary = usd_io.describe_file(usd_io.read_animations(args.input, prim=args.prim))
    print(json.dumps(summary, indent=2) if args.json else format_table(summary))
    return 0


def cmd_batch(args) -> int:
    from dataclasses import asdict

    from usd_io import batch

    if not args.fps > 0:
        return _error(f"--fps must be a positive number; got {args.fps:g}")
    if args.jobs is not None and args.jobs < 1:
        return _error(f"--jobs must be at least 1; got {args.jobs}")
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / f".warpquat-write-test-{os.getpid()}"
        probe.touch()
        probe.unlink()
    except OSError as exc:
        return _error(f"output directory {out} is not writable: {exc.strerror or exc}")
    work = batch.plan(args.inputs, out, fmt=args.format)
    for missing in work.missing:
        print(f"{PROG}: warning: {missing}", file=sys.stderr)
    if not work.jobs:
        return _error("no USD files to resample")
    from usd_io.clips import parse_clip_frames

    options = {"fps": args.fps, "method": args.method, "device": args.device, "prim": args.prim,
               "clip_frames": parse_clip_frames(args.clip_frames)}
    bar = None
    if not args.quiet:
        from tqdm import tqdm

        bar = tqdm(total=len(work.jobs), unit="file", desc="resample", file=sys.stderr, dynamic_ncols=True)
        skipped = sum(1 for s, d in work.jobs if not args.force and batch.is_complete(s, d))
        bar.update(skipped)

    def progress(done, failed, total):
        if bar is not None:
            bar.update(1)
            bar.set_postfix(failed=failed)

    started = time.perf_counter()
    results = batch.run_batch(work.jobs, options, workers=args.jobs, scheduler=args.scheduler, force=args.force,
                              progress=progress)
    elapsed = time.perf_counter() - started
    if bar is not None:
        bar.close()
    print(batch_table(results, elapsed))
    if args.report:
        args.report.write_text(json.dumps({"seconds": elapsed, "options": options,
                                           "files": [asdict(r) for r in results]}, indent=2))
    return 1 if any(r.status == "failed" for r in results) else 0


def batch_table(results, elapsed: float) -> str:
    done = [r for r in results if r.status == "done"]
    lines = [f"{'file':40s} {'status':8s} {'anims':>5s} {'joints':>7s} {'samples':>11s} {'seconds':>8s}  device"]
    for r in results:
        name = r.input if len(r.input) <= 40 else "..." + r.input[-37:]
        lines.append(f"{name:40s} {r.status:8s} {r.animations:5d} {r.joints:7d} {r.samples:11d} {r.seconds:8.2f}  {r.device}")
    failed = [r for r in results if r.status == "failed"]
    skipped = sum(r.status == "skipped" for r in results)
    lines.append(f"{len(done)} done, {skipped} skipped (already complete), {len(failed)} failed in {elapsed:.1f} s"
                 + (f" ({len(done) / elapsed:.1f} files/s)" if done and elapsed > 0 else ""))
    for r in failed:
        lines.append(f"FAILED {r.error if r.error.startswith(r.input) else r.input + ': ' + r.error}")
    return "\n".join(lines)


def cmd_plot(args) -> int:
    import usd_io
    from usd_io import analysis, plot

    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    from . import METHODS

    for m in methods:
        if m not in METHODS:
            return _error(f"--methods: {m!r} is not one of {', '.join(METHODS)}")
    out = Path(args.output)
    if out.suffix.lower() not in (".png", ".svg"):
        return _error(f"{out}: plot output must end in .png or .svg")
    anim_file = usd_io.read_animations(args.input, prim=args.prim)
    series = [analysis.joint_series(anim_file, j, methods=methods, fps=args.fps) for j in args.joint]
    plot.save(series, out)
    print(f"{out}: {len(series)} joint(s), methods {', '.join(methods)}")
    return 0


def cmd_report(args) -> int:
    from usd_io import analysis

    result = analysis.compare(args.input, args.output)
    worst = max((r["max_angle_deg"] for r in result["joints"]), default=0.0)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(f"{args.output} against {args.input} (what USD shows for it); worst first")
        print(f"{'prim':32s} {'joint':30s} {'max angle':>11s} {'at keys':>11s} {'vel. jump':>12s}")
        for r in result["joints"][: args.top]:
            joint = r["joint"] if len(r["joint"]) <= 30 else "..." + r["joint"][-27:]
            print(f"{r['prim']:32s} {joint:30s} {r['max_angle_deg']:9.2e} ° {r['max_key_angle_deg']:9.2e} ° "
                  f"{r['max_velocity_jump_deg_s']:8.2f} °/s")
        for prim, c in result["animations"].items():
            spacing = "even" if c["even"] else f"uneven {c['min_step']:g}..{c['max_step']:g}"
            print(f"{prim}: {c['keys']} keys, {spacing}, {c['sign_flips']} sign flips, {c['non_unit']} non-unit")
    if args.max_angle is not None and worst > args.max_angle:
        print(f"{PROG}: worst angle {worst:.3g} deg exceeds --max-angle {args.max_angle:g}", file=sys.stderr)
        return 3
    return 0


COMMANDS = {"resample": cmd_resample, "batch": cmd_batch, "plot": cmd_plot, "report": cmd_report, "info": cmd_info}


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse exits 2 on bad usage, 0 for --help
        return int(exc.code or 0)
    if args.command is None:
        parser.print_help()
        return 2
    try:
        import usd_io
    except ImportError as exc:
        return _error(f"this command needs usd-core (pip install usd-core): {exc}")
    from ._host import init_warp

    init_warp()
    try:
        return COMMANDS[args.command](args)
    except (usd_io.UsdIoError, ValueError, TypeError) as exc:
        return _error(str(exc))
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
