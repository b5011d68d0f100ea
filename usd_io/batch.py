"""Batch resampling of many files on Dask distributed: a local cluster or a farm's scheduler.

One task per file (read, resample, write, return a summary). A bad file becomes a failed
summary, not a failed batch; a worker that dies has its tasks rerun elsewhere. Outputs are
atomic and stamped with what made them (usd_io.stamp), so a rerun skips exactly the
outputs made from the same input content with the same options by the same version.
"""

from __future__ import annotations

import glob
import signal
import sys
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Literal, NamedTuple

from .errors import UsdIoError
from .interrupts import WAIT_SLICE, signals_held
from .reader import USD_EXTENSIONS

FORMATS = ("usda", "usdc", "usdz")


@dataclass
class FileResult:
    input: str
    output: str
    status: str  # "done", "skipped", "failed" or "interrupted" (not finished when the batch was stopped)
    animations: int = 0
    joints: int = 0
    samples: int = 0
    seconds: float = 0.0
    device: str = ""
    worker: str = ""
    error: str = ""


@dataclass
class BatchPlan:
    jobs: list[tuple[Path, Path]] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)  # inputs that matched nothing
    #: output paths that more than one input maps to: (output, [inputs])
    collisions: list[tuple[Path, list[Path]]] = field(default_factory=list)
    #: inputs skipped because they lie inside the output directory (earlier outputs)
    inside_out: int = 0


#: a batch whose inputs total at most this many bytes runs in the command's own process
#: when --jobs is not given: its work (USD's read and write, tens of MB/s) is then shorter
#: than a local cluster's start (about 2 s here: its processes' imports and kernel load),
#: which parallel workers would have to win back (200 small clips, 2 cores: 63 files/s
#: here against 37 on a cluster of two, BENCHMARKS.md)
SMALL_BATCH_BYTES = 64 << 20

#: how long a batch waits for --scheduler's Dask scheduler to answer before it gives up
SCHEDULER_TIMEOUT_S = 30.0
#: seconds the client and the local cluster each get to close, also when interrupted
CLOSE_TIMEOUT_S = 10.0


class SchedulerError(UsdIoError):
    """The Dask scheduler a batch was given did not answer."""


class Runner(NamedTuple):
    """Where a batch's files run: "here" (one after another in this process), "cluster" (a
    local cluster of `workers` processes) or "scheduler" (an existing Dask scheduler's
    workers); `reason` says why, for the command line to print."""

    where: Literal["here", "cluster", "scheduler"]
    workers: int
    reason: str


def choose_runner(jobs: list[tuple[Path, Path]], *, workers: int | None = None, scheduler: str | None = None,
                  cores: int | None = None) -> Runner:
    """Where `jobs` run: on `scheduler` if given; with `workers` given, here for 1 and on a
    local cluster of that many otherwise; with neither, here when there is one core or the
    inputs total at most SMALL_BATCH_BYTES, else on a local cluster of one worker a core
    (`cores`: by default those this process may run on, its CPU affinity)."""
    if scheduler:
        return Runner("scheduler", 0, f"submitted to {scheduler}")
    from .clip_writers import available_cores

    cores = cores or available_cores()
    if workers is not None:
        return Runner("here", 1, "--jobs 1") if workers == 1 else Runner("cluster", workers, f"--jobs {workers}")
    if cores == 1:
        return Runner("here", 1, "one core")
    size = sum(src.stat().st_size for src, _ in jobs if src.exists())
    if size <= SMALL_BATCH_BYTES:
        return Runner("here", 1, f"{size / 2**20:.1f} MiB of input: less work than a cluster's start")
    return Runner("cluster", cores, f"{size / 2**20:.0f} MiB of input, one worker a core")


class BatchInterrupted(KeyboardInterrupt):
    """A batch stopped by Ctrl-C or a signal: ``results`` holds every file, the unfinished
    ones as "interrupted"; ``reason`` is the KeyboardInterrupt that stopped it."""

    def __init__(self, results, reason):
        super().__init__(str(reason))
        self.results, self.reason = results, reason


def _is_usd(path: Path) -> bool:
    return path.suffix.lower() in USD_EXTENSIONS and path.is_file()


def _glob_root(pattern: str) -> Path:
    """The folder before the first wildcard: outputs mirror the tree below it."""
    parts = Path(pattern).parts
    fixed = []
    for part in parts:
        if glob.has_magic(part):
            break
        fixed.append(part)
    return Path(*fixed) if fixed else Path(".")


def plan(inputs: list[str], out_dir, *, fmt: str | None = None) -> BatchPlan:
    """Expand files, directories (recursively) and glob patterns into (input, output) pairs.

    Outputs mirror each input's tree under `out_dir` with the same names, or the
    extension of `fmt`. A file named twice is done once; files inside `out_dir` (outputs of
    an earlier run) are not inputs. Two inputs that would write one output are listed in
    `collisions` (compared without case, as some file systems do), for the caller to refuse.
    """
    out_dir = Path(out_dir)
    out_root = out_dir.resolve()
    result, seen = BatchPlan(), set()

    def add(src: Path, root: Path) -> None:
        key = src.resolve()
        if key in seen:
            return
        seen.add(key)
        if key.is_relative_to(out_root):
            result.inside_out += 1
            return
        rel = src.relative_to(root) if root != src else Path(src.name)
        dst = out_dir / rel
        if fmt:
            dst = dst.with_suffix("." + fmt)
        result.jobs.append((src, dst))

    for item in inputs:
        path = Path(item)
        if path.is_dir():
            found = sorted(p for p in path.rglob("*") if _is_usd(p))
            if not found:
                result.missing.append(f"{item} (a directory with no {', '.join(USD_EXTENSIONS)} files)")
            for p in found:
                add(p, path)
        elif path.is_file():
            add(path, path)
        elif glob.has_magic(item):
            found = sorted(Path(p) for p in glob.glob(item, recursive=True) if _is_usd(Path(p)))
            if not found:
                result.missing.append(f"{item} (a pattern that matches no USD file)")
            root = _glob_root(item)
            for p in found:
                add(p, root)
        else:
            result.missing.append(f"{item} (no such file or directory)")
    by_output: dict[str, list[tuple[Path, Path]]] = {}
    for src, dst in result.jobs:
        by_output.setdefault(str(dst.resolve()).casefold(), []).append((src, dst))
    result.collisions = [(group[0][1], [src for src, _ in group]) for group in by_output.values() if len(group) > 1]
    return result


def is_complete(src: Path, dst: Path, options: dict) -> bool:
    """Whether `dst` was made from `src`'s present content with `options` by this version
    (its stamp says so; usd_io.stamp)."""
    from .stamp import why_not_current

    return why_not_current(src, dst, options) is None


def pick_gpu(worker_name, gpu_count: int) -> int | None:
    """The GPU a worker is pinned to: worker i of a local cluster gets GPU i mod count;
    a farm's worker (any other name) takes GPU 0 of what CUDA_VISIBLE_DEVICES shows it."""
    if gpu_count <= 0:
        return None
    try:
        return int(worker_name) % gpu_count
    except (TypeError, ValueError):
        return 0


def worker_device(requested: str, worker_name, gpu_count: int) -> str:
    if requested not in (None, "", "auto"):
        return requested
    gpu = pick_gpu(worker_name, gpu_count)
    return "cpu" if gpu is None else f"cuda:{gpu}"


def resample_one(src: str, dst: str, options: dict) -> dict:
    """The task: resample (or, options["command"] "reduce", reduce) one file; failures come
    back as a summary with the reason."""
    from . import InputError, OutputError, check_output, read_animations
    from .pipeline import resample_and_write
    from .warp_setup import init_warp

    init_warp()
    started = time.perf_counter()
    worker, gpu_count = "", 0
    distributed = sys.modules.get("distributed")  # a Dask worker has it loaded; this process may not
    if distributed is not None:
        try:
            worker = distributed.get_worker().name
        except ValueError:  # not inside a worker
            pass
    result = FileResult(input=src, output=dst, status="failed", worker=str(worker))
    try:
        if options.get("device", "auto") in ("auto", "", None):
            import warp as wp

            gpu_count = wp.get_cuda_device_count()
        device = worker_device(options.get("device", "auto"), worker, gpu_count)
        result.device = device
        Path(dst).parent.mkdir(parents=True, exist_ok=True)
        check_output(src, dst)
        keys = None
        if options.get("command") != "reduce":  # a resampling reads only the keys its samples read
            from .resample import keys_for_resampling

            keys = keys_for_resampling(fps=options["fps"], method=options.get("method", "slerp"))
        anim_file = read_animations(src, prim=options.get("prim"), keys=keys)
        if options.get("command") == "reduce":
            from .reduce import parse_distance, reduce_and_write

            def given(name):  # the stamp's text of a distance: "" for the default
                return parse_distance(options[name], name) if options.get(name) else None

            _, reduced = reduce_and_write(anim_file, dst, max_error=given("max_error"), shell=given("shell"),
                                          max_angle=float(options["max_angle"]) if options.get("max_angle") else None,
                                          device=device)
            summary = {"animations": len(reduced), "joints": sum(r.animation.joint_count for r in reduced),
                       "samples": sum(int(k.size) for r in reduced if r.result for k in r.result.kept.values())}
        else:
            summary = resample_and_write(anim_file, dst, fps=options["fps"], method=options.get("method", "slerp"),
                                         device=device, clip_frames=options.get("clip_frames", "auto"))
        result.status = "done"
        result.animations = summary["animations"]
        result.joints = summary["joints"]
        result.samples = summary["samples"]
    except (InputError, OutputError, ValueError, TypeError, OSError) as exc:
        result.error = str(exc)
    except Exception as exc:  # anything else is one line of the table too, never a worker's traceback
        from .errors import tf_reason

        result.error = f"{src}: {type(exc).__name__}: {tf_reason(exc)}"
    result.seconds = time.perf_counter() - started
    return asdict(result)


def run_batch(jobs: list[tuple[Path, Path]], options: dict, *, workers: int | None = None, scheduler: str | None = None,
              force: bool = False, progress=None, on_result=None) -> list[FileResult]:
    """Submit one task per file whose output is not current; gather the summaries. Where
    choose_runner says "here" the files run in this process, one after another.

    progress(done, failed, total) is called once the current outputs are counted (as
    done) and then as results come in; on_result(result, client) too (tests use it to
    kill a worker mid-batch). Tasks of a worker that dies are retried on the others (up
    to 3 times). Ctrl-C (or a signal the command line turns into KeyboardInterrupt)
    cancels what is left and raises BatchInterrupted with every file's result.
    """
    results: list[FileResult] = []
    todo = []
    for src, dst in jobs:
        if not force and is_complete(src, dst, options):
            results.append(FileResult(input=str(src), output=str(dst), status="skipped"))
        else:
            todo.append((src, dst))
    done = failed = 0
    if progress:
        progress(len(results), 0, len(jobs))
    order = {str(s): i for i, (s, _) in enumerate(jobs)}
    if not todo:
        return results
    runner = choose_runner(jobs, workers=workers, scheduler=scheduler)  # as the command line prints it
    if runner.where == "here":
        return _run_here(todo, options, results, order, progress=progress, on_result=on_result, total=len(jobs))
    from distributed import Client, LocalCluster, as_completed  # 0.4 s of imports: only where a cluster runs

    cluster = client = None
    futures = []
    try:
        if scheduler:
            try:
                # not held: Ctrl-C stops the wait for an answer at once (no client yet to close)
                client = Client(scheduler, timeout=f"{SCHEDULER_TIMEOUT_S}s")
            except OSError as exc:  # distributed's TimeoutError and refused connections alike
                raise SchedulerError(f"scheduler={scheduler}: no Dask scheduler answered within "
                                     f"{SCHEDULER_TIMEOUT_S:g} s ({' '.join(str(exc).split())[:300]}); "
                                     "nothing was submitted") from None
        else:
            count = runner.workers
            # the workers start with Ctrl-C ignored (a disposition that processes inherit): a
            # terminal's SIGINT reaches the whole process group, and this process alone stops them
            ignored = signal.signal(signal.SIGINT, signal.SIG_IGN) if _main_thread() else None
            try:
                with signals_held():  # Dask's own threads and locks (usd_io.interrupts); 2 s or so
                    cluster = LocalCluster(n_workers=count, threads_per_worker=1, processes=True,
                                           dashboard_address=":0", silence_logs=50)
            finally:
                if ignored is not None:
                    signal.signal(signal.SIGINT, ignored)
            with signals_held():
                client = Client(cluster)
        with signals_held():
            futures = [client.submit(resample_one, str(s), str(d), options, key=f"resample-{i}-{s.name}", retries=3,
                                     pure=False) for i, (s, d) in enumerate(todo)]
        for future in _as_completed(as_completed(futures)):
            try:
                summary = FileResult(**future.result())
            except Exception as exc:  # the task itself could not run (worker lost too often, ...)
                index = futures.index(future)
                summary = FileResult(input=str(todo[index][0]), output=str(todo[index][1]), status="failed",
                                     error=f"task failed: {type(exc).__name__}: {' '.join(str(exc).split())[:300]}")
            results.append(summary)
            done += 1
            failed += summary.status == "failed"
            if progress:
                progress(len(jobs) - len(todo) + done, failed, len(jobs))
            if on_result:
                on_result(summary, client)
    except KeyboardInterrupt as exc:
        with signals_held():  # a second signal waits for the clean-up (each step has a timeout)
            for future, (src, _) in zip(futures, todo):
                if future.status == "finished" and str(src) not in {r.input for r in results}:
                    try:  # done before the interrupt, not yet gathered
                        results.append(FileResult(**future.result(timeout=1)))
                    except Exception:
                        pass
            _close(client, cluster)
        raise _interrupted(results, todo, order, exc) from None
    _close(client, cluster)
    results.sort(key=lambda r: order.get(r.input, 0))
    return results


def _run_here(todo, options: dict, results: list, order: dict, *, progress, on_result, total: int) -> list:
    """One worker and no scheduler: the files one after another in this process, with no
    cluster to start (its start, a worker process's imports and kernel load, is most of a
    batch of small files). A file's failure is its summary, as from a worker; Ctrl-C
    raises BatchInterrupted with what finished."""
    failed = 0
    try:
        for done, (src, dst) in enumerate(todo, 1):
            summary = FileResult(**resample_one(str(src), str(dst), options))
            results.append(summary)
            failed += summary.status == "failed"
            if progress:
                progress(total - len(todo) + done, failed, total)
            if on_result:
                on_result(summary, None)
    except KeyboardInterrupt as exc:
        raise _interrupted(results, todo, order, exc) from None
    results.sort(key=lambda r: order.get(r.input, 0))
    return results


def _interrupted(results: list, todo, order: dict, reason) -> BatchInterrupted:
    """The BatchInterrupted of a batch stopped by `reason`: every file of `todo` without a
    result "interrupted", in the batch's order."""
    finished = {r.input for r in results}
    results += [FileResult(input=str(s), output=str(d), status="interrupted") for s, d in todo
                if str(s) not in finished]
    results.sort(key=lambda r: order.get(r.input, 0))
    return BatchInterrupted(results, reason)


def _as_completed(completed):
    """The futures of a Dask as_completed as they finish, taken with the signals held and
    waited for in slices of WAIT_SLICE seconds between which a signal is delivered: its own
    iteration waits on a threading.Condition that Dask's event loop needs next
    (usd_io.interrupts)."""
    while True:
        with signals_held():
            batch = completed.next_batch(block=False)
            left = completed.count()
        yield from batch
        if not batch:
            if not left:
                return
            time.sleep(WAIT_SLICE)


def _main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


def _close(client, cluster) -> None:
    """Close the client and the local cluster, quietly (also while interrupted)."""
    import contextlib
    import logging

    logging.getLogger("distributed").setLevel(logging.CRITICAL)
    for closing in (client, cluster):
        if closing is not None:
            with contextlib.suppress(Exception):
                closing.close(timeout=CLOSE_TIMEOUT_S)
