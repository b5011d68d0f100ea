"""The ``warpquat`` command line: resample UsdSkel animations, inspect them.

main() returns an exit code: 0 success, 1 bad input or a failed write, 2 bad usage, 3 a
report gate exceeded, 128 + N on signal N (130 for Ctrl-C, 143 for SIGTERM, 129 for
SIGHUP), each after the same clean-up: no temporary left, no output half-written. Errors
go to stderr prefixed with the program's name, one line, with no traceback.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import signal
import sys
import threading
import time
from pathlib import Path

from .help_text import BATCH_HELP, METHOD_HELP, REDUCE_HELP, REPORT_HELP, RESAMPLE_HELP

PROG = "warpquat"


class _Formatter(argparse.RawDescriptionHelpFormatter):
    pass


def _finite_number(unit: str, requirement: str, accept):
    """An argparse type: a finite float for which accept(value) holds, else a usage error
    saying `requirement`."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number of {unit}; got {text!r}") from None
        if not (math.isfinite(value) and accept(value)):
            raise argparse.ArgumentTypeError(f"must be {requirement}; got {text}")
        return value

    return parse


_fps = _finite_number("frames per second", "a positive finite number", lambda v: v > 0)
_degrees = _finite_number("degrees", "a finite number of degrees, 0 or more", lambda v: v >= 0)
_positive_degrees = _finite_number("degrees", "a positive finite number of degrees", lambda v: v > 0)


def _distance(text: str):
    """An argparse type: a usd_io.reduce.Distance ("0.01cm", or a number in the stage's units)."""
    from .reduce import parse_distance

    try:
        return parse_distance(text, "DIST")
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number; got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1; got {value}")
    return value


def _jobs(text: str):
    return "auto" if text == "auto" else _positive_int(text)


def _add_device(parser):
    parser.add_argument("--device", default="auto", metavar="auto|cpu|cuda[:i]",
                        help="where the kernels run: auto (CUDA if present, else CPU; default), cpu, cuda, cuda:1 ...")


def _add_method(parser):
    methods = "; ".join(f"{k}: {v}" for k, v in METHOD_HELP.items())
    parser.add_argument(
        "--method", default="slerp", choices=list(METHOD_HELP), help=f"rotation interpolation ({methods})"
    )


def _add_resample_options(parser):
    """The options that `resample` and `batch` share."""
    parser.add_argument(
        "--fps", type=_fps, required=parser.prog.split()[-1] != "batch",
        help="output frame rate, frames per second (e.g. 24, 30, 60)" + ("; batch: required unless --reduce"
                                                                         if parser.prog.split()[-1] == "batch" else "")
    )
    _add_method(parser)
    _add_device(parser)
    parser.add_argument("--prim", metavar="PATH", help="resample only this SkelAnimation prim (in every file)")
    parser.add_argument("--clip-frames", default="auto", metavar="auto|0|N",
                        help="huge rigs: write the time samples as USD value clips of N frames each, in a folder "
                             "OUTPUT_STEM.clips-*/ beside OUTPUT, so that memory stays bounded by one clip; auto "
                             "(default) does so when the resampled samples exceed 1 GiB (clips of about 256 MiB); "
                             "0 always writes one layer")


def _add_reduce_options(parser):
    parser.add_argument("--max-error", type=_distance, metavar="DIST",
                        help="the largest world-space distance between INPUT's and OUTPUT's joint points "
                             "(default 0.01cm)")
    parser.add_argument("--shell", type=_distance, metavar="DIST",
                        help="distance of the points from each joint along its axes (default 3cm)")
    parser.add_argument("--max-angle", type=_positive_degrees, metavar="DEG",
                        help="animations bound to no skeleton: the largest joint-local rotation error in degrees "
                             "(default 0.01)")


class _VersionAction(argparse.Action):
    """--version, importing warpquat (and so Warp) only when asked: --help stays instant."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS, help=None):
        super().__init__(option_strings, dest=dest, default=default, nargs=0,
                         help=help or "show the program's version and exit")

    def __call__(self, parser, namespace, values, option_string=None):
        from warpquat import __version__

        print(f"{PROG} {__version__}")
        parser.exit()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG,
        description="Quaternion keyframes to dense, smooth joint rotations (NVIDIA Warp kernels, UsdSkel I/O).",
        formatter_class=_Formatter,
    )
    parser.add_argument("--version", action=_VersionAction)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("resample", help="resample SkelAnimations to a frame rate", description=RESAMPLE_HELP,
                       formatter_class=_Formatter)
    p.add_argument("input", metavar="INPUT", help=".usd, .usda, .usdc or .usdz file")
    p.add_argument("output", metavar="OUTPUT", help="file to write (format by extension)")
    _add_resample_options(p)
    p.add_argument("--jobs", type=_jobs, default="auto", metavar="auto|N",
                   help="value clips: processes that write clip layers at once while the kernels sample the next "
                        "(default auto: one per core this process may use, as many as the available memory holds; "
                        "1 writes each in turn); same output")
    p.add_argument("--in-place", action="store_true", help="allow OUTPUT to be INPUT (still written atomically)")
    p.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")

    p = sub.add_parser("reduce", help="keep the fewest time codes that show the same motion within a bound",
                       description=REDUCE_HELP, formatter_class=_Formatter)
    p.add_argument("input", metavar="INPUT", help=".usd, .usda, .usdc or .usdz file")
    p.add_argument("output", metavar="OUTPUT", help="file to write (format by extension)")
    _add_reduce_options(p)
    _add_device(p)
    p.add_argument("--prim", metavar="PATH", help="reduce only this SkelAnimation prim")
    p.add_argument("--in-place", action="store_true", help="allow OUTPUT to be INPUT (still written atomically)")
    p.add_argument("--json", action="store_true", help="print the result per animation as JSON")
    p.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")

    p = sub.add_parser("batch", help="resample many files on Dask (local cluster or a farm's scheduler)",
                       formatter_class=_Formatter, description=BATCH_HELP)
    p.add_argument("inputs", nargs="+", metavar="INPUTS", help="files, directories or glob patterns ('clips/**/*.usd')")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory (created if missing)")
    _add_resample_options(p)
    p.add_argument("--reduce", action="store_true",
                   help="reduce each file (as `warpquat reduce`, with --max-error, --shell, --max-angle) instead of "
                        "resampling it")
    _add_reduce_options(p)
    p.add_argument("--format", choices=["usda", "usdc", "usdz"], help="output extension (default: the input's)")
    p.add_argument("--jobs", type=_positive_int, metavar="N",
                   help="local worker processes; 1: the files in this process, one after another (default: in this "
                        "process for up to 64 MiB of input, else one worker per core this process may use)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="submit to this Dask scheduler (tcp://host:8786) instead")
    p.add_argument("--force", action="store_true", help="redo every output, current or not")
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
    p.add_argument("--fps", type=_fps, help="resampling rate of the curves (default: 4x the stage's)")
    p.add_argument("-o", "--output", required=True, metavar="OUT.png", help=".png or .svg")

    p = sub.add_parser("report", help="compare a resampled OUTPUT with its INPUT", formatter_class=_Formatter,
                       description=REPORT_HELP)
    p.add_argument("input", metavar="INPUT")
    p.add_argument("output", metavar="OUTPUT")
    p.add_argument("--json", action="store_true", help="JSON instead of a table")
    p.add_argument("--max-sample-error", "--max-angle", dest="max_sample_error", type=_degrees, metavar="DEG",
                   help="fail (exit 3) where a sample error exceeds DEG degrees (--max-angle is the old name)")
    p.add_argument("--max-key-loss", type=_degrees, metavar="DEG",
                   help="fail (exit 3) where the loss at the input's keys exceeds DEG degrees")
    p.add_argument("--max-world-error", type=_distance, metavar="DIST",
                   help="fail (exit 3) where ACL's world-space error exceeds DIST (stage units, or 0.1mm, 0.01cm); "
                        "the share of time codes within it is reported (default bound 0.01cm)")
    p.add_argument("--shell", type=_distance, metavar="DIST",
                   help="the world-space error's distance of the points from each joint (default 3cm)")
    p.add_argument("--top", type=int, default=20, help="joints shown in the table (default 20; JSON has all)")

    p = sub.add_parser(
        "info",
        help="describe the SkelAnimations of a file",
        description="Per animation: prim path, joint count, and per attribute its key count, time range, "
        "key spacing, sign flips between consecutive keys, non-unit quaternions and the "
        "largest step angle; the stage's timeCodesPerSecond and framesPerSecond.",
        formatter_class=_Formatter,
    )
    p.add_argument("input", metavar="INPUT")
    p.add_argument("--prim", metavar="PATH", help="describe only this SkelAnimation prim")
    p.add_argument("--json", action="store_true", help="JSON instead of a table")
    return parser


#: the library's parameter names in its messages, and the flags that set them here
_FLAG_OF = ((re.compile(r"\bin_place=True\b"), "--in-place"), (re.compile(r"\bprim="), "--prim "),
            (re.compile(r"\bscheduler="), "--scheduler "),
            (re.compile(r"\bclip_frames\b"), "--clip-frames"), (re.compile(r"\bjobs=1\b"), "--jobs 1"),
            (re.compile(r"\bfewer jobs\b"), "a smaller --jobs"))


def _as_flags(message: str) -> str:
    """A library message with its parameters named as this command line's flags."""
    for pattern, flag in _FLAG_OF:
        message = pattern.sub(flag, message)
    return message


def _error(message: str) -> int:
    print(f"{PROG}: error: {_as_flags(message)}", file=sys.stderr)
    return 1


class Terminated(KeyboardInterrupt):
    """SIGTERM or SIGHUP, raised like Ctrl-C's KeyboardInterrupt so that every clean-up
    (temporaries, the batch's cluster) runs the same way; exit code 128 + signum."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def _in_finalizer(frame) -> bool:
    """Whether the interrupted code runs inside a __del__ (Warp frees arrays in one), where
    Python prints an exception raised by a signal handler and carries on."""
    while frame is not None:
        if frame.f_code.co_name == "__del__":
            return True
        frame = frame.f_back
    return False


def _raise_terminated(signum, frame):
    """SIGINT, SIGTERM, SIGHUP: raise where the exception will stop the run; inside a
    finalizer, the signal is sent again a moment later instead of being lost."""
    if _in_finalizer(frame):
        timer = threading.Timer(0.05, os.kill, (os.getpid(), signum))
        timer.daemon = True
        timer.start()
        return
    if signum == signal.SIGINT:
        raise KeyboardInterrupt
    raise Terminated(signum)


def _interrupt_code(exc: KeyboardInterrupt) -> int:
    return 128 + getattr(exc, "signum", signal.SIGINT)


def _needs(module: str, extra: str, *, load: bool = True):
    """Import an optional dependency (or, load False, only find it: a batch run in this
    process never starts Dask), or raise a one-line UsageError naming the pip extra."""
    import importlib
    import importlib.util

    try:
        if not load:
            if importlib.util.find_spec(module) is None:
                raise ImportError(module)
            return None
        return importlib.import_module(module)
    except ImportError:
        raise _Missing(f"this command needs {module}: pip install 'warpquat[{extra}]'") from None


class _Missing(Exception):
    pass


def _warn_rest_pose(anim_file, quiet: bool) -> None:
    """A warning for each animation UsdSkel shows in the rest pose (reader.rest_pose_warning)."""
    from .reader import rest_pose_warning

    for anim in anim_file.animations:
        line = rest_pose_warning(anim)
        if line and not quiet:
            print(f"{PROG}: warning: {anim_file.path}: {line}", file=sys.stderr)


def cmd_resample(args) -> int:
    from warpquat import resolve_device

    from . import check_output, read_animations
    from .clips import parse_clip_frames
    from .pipeline import resample_and_write
    from .resample import keys_for_resampling
    from .stamp import prefetch_digest

    started = time.perf_counter()
    check_output(args.input, args.output, in_place=args.in_place)
    clip_frames = parse_clip_frames(args.clip_frames)  # bad usage fails before the read
    device = resolve_device(args.device)  # so does an unknown device
    prefetch_digest(args.input)  # the stamp's, beside the read
    keys = keys_for_resampling(fps=args.fps, method=args.method)  # those its samples read
    anim_file = read_animations(args.input, prim=args.prim, keys=keys)
    _warn_rest_pose(anim_file, args.quiet)
    read_s = time.perf_counter()
    summary = resample_and_write(anim_file, args.output, fps=args.fps, method=args.method, device=device,
                                 clip_frames=clip_frames, jobs=args.jobs,
                                 progress=None if args.quiet else _clip_progress())
    done = time.perf_counter()
    if not args.quiet:
        writers = f" by {summary['writers']} writers" if summary["writers"] > 1 else ""
        clips = f"; {summary['clips']} value clips{writers} in {summary['clip_dir']}" if summary["clips"] else ""
        print(
            f"{args.output}: {summary['animations']} animation(s), {summary['joints']} joints, {summary['frames']} "
            f"samples at {args.fps:g} fps ({args.method}, {device.alias}); "
            f"read {read_s - started:.2f} s, resample and write {done - read_s:.2f} s{clips}"
        )
    return 0


def cmd_reduce(args) -> int:
    from warpquat import resolve_device

    from . import check_output, read_animations
    from .reduce import reduce_and_write
    from .stamp import prefetch_digest

    started = time.perf_counter()
    check_output(args.input, args.output, in_place=args.in_place)
    device = resolve_device(args.device)
    prefetch_digest(args.input)  # the stamp's, beside the read and the search
    anim_file = read_animations(args.input, prim=args.prim)
    _warn_rest_pose(anim_file, args.quiet)
    input_bytes = Path(args.input).stat().st_size
    bound, results = reduce_and_write(anim_file, args.output, max_error=args.max_error, shell=args.shell,
                                      max_angle=args.max_angle, device=device)
    elapsed = time.perf_counter() - started
    summaries = [r.summary() for r in results]
    if args.json:
        print(json.dumps({"input": str(args.input), "output": str(args.output), "bound": bound.__dict__,
                          "seconds": elapsed, "input_bytes": input_bytes,
                          "output_bytes": Path(args.output).stat().st_size, "animations": summaries}, indent=2))
    elif not args.quiet:
        print(f"{args.output}: bound {bound.describe()}")
        for s in summaries:
            keys = ", ".join(f"{n} {k['kept']}/{k['input']}" for n, k in s.get("keys", {}).items())
            unit = " units" if s["error_space"] == "world" else " of the bound"
            error = f"; max error {s['max_error']:.3g}{unit}" if "max_error" in s else ""
            print(f"  {s['prim']} ({s['error_space']}): {'kept ' + keys if keys else 'nothing to reduce'}{error}")
        print(f"  {input_bytes} -> {Path(args.output).stat().st_size} bytes in {elapsed:.2f} s ({device.alias})")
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
    from . import describe_file, read_animations
    from .info import format_table

    summary = describe_file(read_animations(args.input, prim=args.prim))
    print(json.dumps(summary, indent=2) if args.json else format_table(summary))
    return 0


def cmd_batch(args) -> int:
    from dataclasses import asdict

    from . import batch
    from .clips import parse_clip_frames

    if args.reduce == (args.fps is not None):
        print(f"{PROG} batch: error: give --fps to resample or --reduce to reduce, not both"
              if args.reduce else f"{PROG} batch: error: the following arguments are required: --fps (or --reduce)",
              file=sys.stderr)
        return 2
    _needs("distributed", "batch", load=False)  # imported where a cluster runs the files
    if not args.scheduler:  # a farm's workers may have devices this machine lacks (and Warp)
        from warpquat import resolve_device

        resolve_device(args.device)
    tqdm = None if args.quiet else _needs("tqdm", "batch").tqdm
    clip_frames = parse_clip_frames(args.clip_frames)
    out = Path(args.out)
    work = batch.plan(args.inputs, out, fmt=args.format)
    for missing in work.missing:
        print(f"{PROG}: warning: {missing}", file=sys.stderr)
    if work.collisions:
        for dst, sources in work.collisions[:10]:
            print(f"{PROG}: error: {dst} would be written by {len(sources)} inputs: {', '.join(map(str, sources))}",
                  file=sys.stderr)
        more = f" (and {len(work.collisions) - 10} more)" if len(work.collisions) > 10 else ""
        print(f"{PROG}: error: {len(work.collisions)} outputs collide{more}; nothing was done: name a common parent "
              "directory as the input (outputs mirror the tree below it) or batch the inputs separately",
              file=sys.stderr)
        return 2
    if work.inside_out:
        print(f"{PROG}: warning: {work.inside_out} files inside --out {out} are not inputs", file=sys.stderr)
    if not work.jobs:
        return _error("no USD files to resample")
    if args.report and not (args.report.parent if str(args.report.parent) else Path(".")).is_dir():
        return _error(f"--report {args.report}: directory {args.report.parent} does not exist")
    from .tempfiles import make_temp_file, missing_folders, remove_if_empty

    made = missing_folders(out)  # removed again if the batch writes nothing into them
    try:
        out.mkdir(parents=True, exist_ok=True)
        make_temp_file(out).unlink()
    except OSError as exc:
        remove_if_empty(made)
        return _error(f"output directory {out} is not writable: {exc.strerror or exc}")
    if args.reduce:
        from .reduce import reduce_options

        options = reduce_options(max_error=args.max_error, shell=args.shell, max_angle=args.max_angle, prim=args.prim)
        options["device"] = args.device
    else:
        options = {"fps": args.fps, "method": args.method, "device": args.device, "prim": args.prim,
                   "clip_frames": clip_frames}
    desc = "reduce" if args.reduce else "resample"
    runner = batch.choose_runner(work.jobs, workers=args.jobs, scheduler=args.scheduler)
    if not args.quiet:
        where = {"here": "in this process", "cluster": f"on a local cluster of {runner.workers} workers",
                 "scheduler": "on the scheduler's workers"}[runner.where]
        count = f"{len(work.jobs)} file{'s' if len(work.jobs) != 1 else ''}"
        print(f"{PROG}: {count} {where} ({runner.reason})", file=sys.stderr)
    bar = None if tqdm is None else tqdm(total=len(work.jobs), unit="file", desc=desc, file=sys.stderr,
                                         dynamic_ncols=True)

    def progress(done, failed, total):
        if bar is not None:
            bar.n = done
            bar.set_postfix(failed=failed)
            bar.refresh()

    started, code = time.perf_counter(), 0
    try:
        results = batch.run_batch(work.jobs, options, workers=args.jobs, scheduler=args.scheduler, force=args.force,
                                  progress=progress)
    except batch.BatchInterrupted as stopped:
        results, code = stopped.results, _interrupt_code(stopped.reason)
    finally:
        if bar is not None:
            bar.close()
        remove_if_empty(made)
    elapsed = time.perf_counter() - started
    print(batch_table(results, elapsed))
    if args.report:
        from .writer import write_text_atomic

        write_text_atomic(args.report, json.dumps({"seconds": elapsed, "options": {k: v if v is None or isinstance(
            v, (int, float, bool)) else str(v) for k, v in options.items()}, "interrupted": bool(code),
                                                   "files": [asdict(r) for r in results]}, indent=2))
    if code:
        print(f"{PROG}: interrupted; the table lists what finished, a rerun resumes", file=sys.stderr)
        return code
    return 1 if any(r.status == "failed" for r in results) else 0


def batch_table(results, elapsed: float) -> str:
    done = [r for r in results if r.status == "done"]
    lines = [f"{'file':40s} {'status':11s} {'anims':>5s} {'joints':>7s} {'samples':>11s} {'seconds':>8s}  device"]
    for r in results:
        name = r.input if len(r.input) <= 40 else "..." + r.input[-37:]
        lines.append(f"{name:40s} {r.status:11s} {r.animations:5d} {r.joints:7d} {r.samples:11d} {r.seconds:8.2f}  "
                     f"{r.device}")
    failed = [r for r in results if r.status == "failed"]
    skipped = sum(r.status == "skipped" for r in results)
    interrupted = sum(r.status == "interrupted" for r in results)
    lines.append(f"{len(done)} done, {skipped} skipped (current), {len(failed)} failed"
                 + (f", {interrupted} interrupted" if interrupted else "") + f" in {elapsed:.1f} s"
                 + (f" ({len(done) / elapsed:.1f} files/s)" if done and elapsed > 0 else ""))
    for r in failed:
        lines.append(_as_flags(f"FAILED {r.error if r.error.startswith(r.input) else r.input + ': ' + r.error}"))
    return "\n".join(lines)


def cmd_plot(args) -> int:
    from warpquat import METHODS

    from . import analysis, read_animations

    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    for m in methods:
        if m not in METHODS:
            print(f"{PROG}: error: --methods: {m!r} is not one of {', '.join(METHODS)}", file=sys.stderr)
            return 2
    out = Path(args.output)
    if out.suffix.lower() not in (".png", ".svg"):
        print(f"{PROG}: error: -o {out}: plot output must end in .png or .svg", file=sys.stderr)
        return 2
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir():
        return _error(f"-o {out}: directory {parent} does not exist")
    if out.is_dir():
        return _error(f"-o {out}: is a directory")
    _needs("matplotlib", "plot")
    from . import plot

    anim_file = read_animations(args.input, prim=args.prim)
    series = [analysis.joint_series(anim_file, j, methods=methods, fps=args.fps) for j in args.joint]
    plot.save(series, out)
    print(f"{out}: {len(series)} joint(s), methods {', '.join(methods)}")
    return 0


def cmd_report(args) -> int:
    from . import analysis

    result = analysis.compare(args.input, args.output)
    rows = result["joints"]
    from .reduce import world_error

    result["world"] = world_error(args.input, args.output, max_error=args.max_world_error, shell=args.shell)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(f"{args.output} against {args.input} (what USD shows for it); worst first")
        print(f"{'prim':32s} {'joint':30s} {'sample error':>13s} {'key loss':>11s} {'vel. jump':>12s}")
        for r in rows[: args.top]:
            joint = r["joint"] if len(r["joint"]) <= 30 else "..." + r["joint"][-27:]
            print(f"{r['prim']:32s} {joint:30s} {r['max_sample_error_deg']:11.2e} ° {r['max_key_loss_deg']:9.2e} ° "
                  f"{r['max_velocity_jump_deg_s']:8.2f} °/s")
        for prim, c in result["animations"].items():
            spacing = "even" if c["even"] else f"uneven {c['min_step']:g}..{c['max_step']:g}"
            print(f"{prim}: {c['keys']} keys, {spacing}, {c['sign_flips']} sign flips, {c['non_unit']} non-unit")
        for prim, w in result["world"].items():
            cm = 100.0 * w["meters_per_unit"]
            print(f"{prim}: world-space error (ACL's, shell {w['shell']:g} units) max {w['max']:.3g} units "
                  f"({w['max'] * cm:.3g} cm), p99 {w['p99']:.3g}; {100 * w['within']:.1f}% of {w['time_codes']} "
                  f"time codes within {w['bound']:g} units ({w['bound'] * cm:g} cm)")
            for r in w["joints"][: min(args.top, 5)]:
                joint = r["joint"] if len(r["joint"]) <= 40 else "..." + r["joint"][-37:]
                print(f"  {joint:40s} {r['max']:.3g} units")
    failed = False
    for key, flag, limit in (("max_sample_error_deg", "--max-sample-error", args.max_sample_error),
                             ("max_key_loss_deg", "--max-key-loss", args.max_key_loss)):
        if limit is None:
            continue
        over = [r for r in rows if not r[key] <= limit]  # NaN counts as over
        if over:
            worst = max(over, key=lambda r: r[key] if r[key] == r[key] else math.inf)
            print(f"{PROG}: {len(over)} joints exceed {flag} {limit:g}; worst {worst[key]:.3g} deg at "
                  f"{worst['prim']} joint {worst['joint']}", file=sys.stderr)
            failed = True
    if args.max_world_error is not None:
        for prim, w in result["world"].items():
            if not w["max"] <= w["bound"]:
                worst = w["joints"][0]
                print(f"{PROG}: {prim} exceeds --max-world-error {w['bound']:g} units at "
                      f"{100 * (1 - w['within']):.1f}% of its time codes; worst {w['max']:.3g} at joint "
                      f"{worst['joint']}", file=sys.stderr)
                failed = True
    return 3 if failed else 0


COMMANDS = {"resample": cmd_resample, "reduce": cmd_reduce, "batch": cmd_batch, "plot": cmd_plot,
            "report": cmd_report, "info": cmd_info}


def main(argv: list[str] | None = None) -> int:
    handled = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
    main_thread = threading.current_thread() is threading.main_thread()  # where handlers can be set
    previous = {sig: signal.signal(sig, _raise_terminated) for sig in handled} if main_thread else {}
    try:
        return _main(argv)
    except KeyboardInterrupt as exc:  # Ctrl-C, SIGTERM or SIGHUP, wherever it came
        name = str(exc) if isinstance(exc, Terminated) else "SIGINT"
        print(f"{PROG}: interrupted ({name}); no output was half-written", file=sys.stderr)
        return _interrupt_code(exc)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def run() -> int:
    """The console script's entry (``warpquat``, and ``python -m warpquat``): main(), then
    every object made so far frozen out of the garbage collector (gc.freeze), so that the
    interpreter's last collection at exit does not walk them: over Warp's tables it took
    0.25-0.45 s of every command. A call in a process that goes on (tests, benchmarks)
    calls main() itself."""
    import gc

    code = main()
    gc.freeze()
    return code


def _main(argv) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse exits 2 on bad usage, 0 for --help
        return int(exc.code or 0)
    if args.command is None:
        parser.print_help()
        return 2
    try:
        from pxr import Tf
    except ImportError as exc:
        return _error(f"this command needs usd-core (pip install usd-core): {exc}")
    from . import UsdIoError
    from .errors import is_disk_full, tf_reason
    from .warp_setup import init_warp

    try:
        # Warp's quiet set-up where a command samples here (info reads USD alone; a batch's
        # files run where its tasks set Warp up, and a scheduler's batch here submits them)
        if args.command != "info" and not (args.command == "batch" and args.scheduler):
            init_warp()
        return COMMANDS[args.command](args)
    except _Missing as exc:
        return _error(str(exc))
    except (UsdIoError, ValueError, TypeError) as exc:
        return _error(str(exc))
    except Tf.ErrorException as exc:  # a USD error that no step above names
        return _error(f"{getattr(args, 'input', '')}: USD: {tf_reason(exc)}")
    except BrokenPipeError:  # `warpquat info ... | head`: the reader has gone, as usdcat does
        sys.stdout = open(os.devnull, "w")
        return 0
    except OSError as exc:  # an error no step above names: the file and the system's reason, once
        name = exc.filename or getattr(args, "output", None) or getattr(args, "input", "")
        reason = "no space left on the device" if is_disk_full(exc) else (exc.strerror or str(exc))
        return _error(f"{name}: {reason}")
    finally:
        if "usd_io.stamp" in sys.modules:  # a digest begun for a stamp that a failure never made
            sys.modules["usd_io.stamp"].forget_prefetched()


if __name__ == "__main__":
    sys.exit(main())
