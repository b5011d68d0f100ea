"""`warpquat batch` on a real Dask LocalCluster of two workers."""

import json
import math
import os
import socket
import subprocess
import sys

import numpy as np
import pytest
from pxr import Usd

from usd_io import batch, cli
from warpquat import reference as R

from .conftest import random_unit_quats
from .usd_helpers import usd_values, write_animation

distributed = pytest.importorskip("distributed")


def make_library(root, rng, count=6, *, joints=4, keys=6):
    """count good clips in a tree, plus one corrupt file and one with a NaN key."""
    paths = []
    for i in range(count):
        sub = root / ("a" if i % 2 else "b") / ("deep" if i % 3 == 0 else "")
        sub.mkdir(parents=True, exist_ok=True)
        q = random_unit_quats(rng, (keys, joints), np.float32)
        paths.append(write_animation(sub / f"clip{i}.usda", q, np.arange(keys) * 4.0, extra=False))
    (root / "corrupt.usdc").write_bytes(b"PXR-USDC" + b"\x00" * 40)
    q = random_unit_quats(rng, (keys, joints), np.float32)
    q[2, 1, 0] = np.nan
    write_animation(root / "a" / "nan.usda", q, np.arange(keys) * 4.0, extra=False)
    return paths


def check_output(src, dst):
    """The output shows, at its own sample times, what USD shows for the input."""
    stage, source = Usd.Stage.Open(str(dst)), Usd.Stage.Open(str(src))
    attr = stage.GetPrimAtPath("/Root/Skel/Anim").GetAttribute("rotations")
    times = attr.GetTimeSamples()
    last_key = source.GetPrimAtPath("/Root/Skel/Anim").GetAttribute("rotations").GetTimeSamples()[-1]
    assert len(times) == math.ceil(last_key * 30 / 24 - 1e-9) + 1  # from 0 at 24 tcps, at 30 fps, on past the last key
    got = np.stack([np.asarray(attr.Get(t), dtype=np.float64) for t in times])
    assert R.rotation_angle(got, usd_values(src, "/Root/Skel/Anim", "rotations", times)).max() < 2e-6


@pytest.fixture(scope="module")
def cluster():
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0",
                                  silence_logs=40) as c:
        yield c


def test_directory_batch_with_failures_then_rerun_does_nothing(tmp_path, rng, cluster, capsys):
    lib = tmp_path / "lib"
    good = make_library(lib, rng)
    out = tmp_path / "out"
    report = tmp_path / "report.json"
    args = ["batch", str(lib), "--out", str(out), "--fps", "30", "--device", "cpu", "-q",
            "--scheduler", cluster.scheduler_address, "--report", str(report)]
    assert cli.main(args) == 1  # two files failed
    text = capsys.readouterr().out
    assert "FAILED " in text and "corrupt.usdc: truncated" in text
    assert "nan.usda: /Root/Skel/Anim.rotations at time code 8, joint 1 (j0/j1)" in text
    for src in good:
        dst = out / src.relative_to(lib)
        check_output(src, dst)
    files = json.loads(report.read_text())["files"]
    assert sorted(f["status"] for f in files) == ["done"] * 6 + ["failed"] * 2
    assert {f["worker"] for f in files if f["status"] == "done"} <= {str(w) for w in range(2)} | set(cluster.workers)
    assert not (out / "corrupt.usdc").exists() and not (out / "a" / "nan.usda").exists()
    mtimes = {p: p.stat().st_mtime for p in out.rglob("*.usda")}
    assert cli.main(args) == 1
    files = json.loads(report.read_text())["files"]
    assert sorted(f["status"] for f in files) == ["failed"] * 2 + ["skipped"] * 6
    assert {p: p.stat().st_mtime for p in out.rglob("*.usda")} == mtimes  # nothing rewritten
    assert cli.main(args + ["--force"]) == 1
    assert sorted(f["status"] for f in json.loads(report.read_text())["files"]) == ["done"] * 6 + ["failed"] * 2


def test_a_batch_submitted_to_a_scheduler_loads_no_warp_where_it_is_submitted(tmp_path, rng, cluster):
    """With --scheduler the files run on the farm's workers: the submitting process plans,
    submits and gathers, and neither imports nor initialises Warp (0.7 s, and no device of
    its own is needed)."""
    src = make_library(tmp_path / "lib", rng, count=1)[0]
    probe = f"""
import contextlib, io, json, sys
from usd_io.cli import main
with contextlib.redirect_stdout(io.StringIO()):
    code = main(["batch", {str(src)!r}, "--out", {str(tmp_path / "out")!r}, "--fps", "30", "-q",
                 "--scheduler", {cluster.scheduler_address!r}])
print(json.dumps({{"code": code, "warp": "warp" in sys.modules}}))
"""
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120)
    assert json.loads(done.stdout.strip().splitlines()[-1]) == {"code": 0, "warp": False}, done.stderr[-2000:]
    check_output(src, tmp_path / "out" / src.name)


def test_one_job_runs_here_without_a_cluster(tmp_path, rng, monkeypatch):
    """--jobs 1 with no scheduler: the files one after another in this process (a cluster's
    start is most of a batch of small files), failures still a line each."""
    lib = tmp_path / "lib"
    good = make_library(lib, rng, count=3)

    def no_cluster(*args, **kwargs):
        raise AssertionError("a cluster was started")

    monkeypatch.setattr(distributed, "LocalCluster", no_cluster)
    out, report = tmp_path / "out", tmp_path / "report.json"
    args = ["batch", str(lib), "--out", str(out), "--fps", "30", "--device", "cpu", "-q", "--jobs", "1",
            "--report", str(report)]
    assert cli.main(args) == 1
    files = json.loads(report.read_text())["files"]
    assert sorted(f["status"] for f in files) == ["done"] * 3 + ["failed"] * 2
    assert {f["worker"] for f in files} == {""}
    assert any("corrupt.usdc: truncated" in (f["error"] or "") for f in files)
    for src in good:
        check_output(src, out / src.relative_to(lib))
    assert cli.main(args) == 1  # a rerun skips what is current
    assert sorted(f["status"] for f in json.loads(report.read_text())["files"]) == ["failed"] * 2 + ["skipped"] * 3


def test_the_runner_is_chosen_from_the_flags_the_cores_and_the_input_size(tmp_path, rng):
    small = [(p, tmp_path / "out" / p.name) for p in make_library(tmp_path / "lib", rng, count=2)]
    assert batch.choose_runner(small, cores=2) == ("here", 1, batch.choose_runner(small, cores=2).reason)
    assert "MiB of input" in batch.choose_runner(small, cores=2).reason
    assert batch.choose_runner(small, cores=1).where == "here"
    assert batch.choose_runner(small, workers=2, cores=1)[:2] == ("cluster", 2)
    assert batch.choose_runner(small, workers=1, cores=8)[:2] == ("here", 1)
    assert batch.choose_runner(small, scheduler="tcp://farm:8786", workers=1).where == "scheduler"
    big = tmp_path / "big.usdc"
    with open(big, "wb") as f:  # a sparse file: its size is what counts
        f.truncate(batch.SMALL_BATCH_BYTES + 1)
    assert batch.choose_runner(small + [(big, tmp_path / "out" / "big.usdc")], cores=4)[:2] == ("cluster", 4)


def test_the_cores_counted_are_those_the_process_may_run_on(tmp_path, rng, monkeypatch):
    """A farm's worker pinned to one core of a 64-core node (taskset, Slurm, a container's
    cpuset) must not start a cluster of 64, nor split its launches over 64 threads."""
    import warpquat._cores as host

    if not hasattr(os, "sched_getaffinity"):
        pytest.skip("no CPU affinity on this system")
    monkeypatch.setattr(os, "cpu_count", lambda: 64)
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {3})
    big = tmp_path / "big.usdc"
    with open(big, "wb") as f:  # a sparse file: its size is what counts
        f.truncate(batch.SMALL_BATCH_BYTES + 1)
    host.cpu_threads.cache_clear()  # read once a process: again under the patched affinity
    try:
        assert batch.choose_runner([(big, tmp_path / "out" / "big.usdc")])[:2] == ("here", 1)
        assert host.cpu_threads() == 1
        monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1, 2})
        host.cpu_threads.cache_clear()
        assert host.cpu_threads() == 3
    finally:
        host.cpu_threads.cache_clear()


def test_worker_killed_mid_batch_still_finishes(tmp_path, rng):
    lib = tmp_path / "lib"
    good = make_library(lib, rng, count=16, joints=60, keys=40)
    jobs = [(p, tmp_path / "out" / p.relative_to(lib)) for p in good]
    killed = []
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0",
                                  silence_logs=50) as cl:
        def kill_one(result, client):
            if not killed:
                nanny = next(iter(cl.workers.values()))
                killed.append(nanny.name)
                os.kill(nanny.process.process.pid, 9)  # the worker process dies; its nanny restarts it

        results = batch.run_batch(
            jobs, {"fps": 30, "device": "cpu"}, scheduler=cl.scheduler_address, on_result=kill_one
        )
    assert killed
    assert [r.status for r in results] == ["done"] * len(good)
    for src, dst in jobs:
        check_output(src, dst)


def test_a_signal_while_a_batch_waits_for_its_files_stops_it_and_leaves_no_lock_held(tmp_path, rng, cluster,
                                                                                       monkeypatch):
    """Dask's as_completed hands its finished futures over through a queue whose Condition
    its event loop takes next: a signal's exception raised inside that Condition's __enter__
    left the lock held, the loop waited on it for ever and so did the batch's clean-up. The
    batch takes what has finished with the signals held, waits between, and stops."""
    import signal
    import threading

    from .interrupt_helpers import CutAfterAcquire, held_by_another_thread

    good = make_library(tmp_path / "lib", rng, count=4)
    jobs = [(p, tmp_path / "out" / p.name) for p in good]
    cuts = []

    class CutAsCompleted(distributed.as_completed):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            cuts.append(CutAfterAcquire(self.queue.not_empty))
            self.queue.not_empty = cuts[-1]

    leaked = []

    def unblock():  # were the lock left held, let the loop go on: the assertion below fails
        if cuts and held_by_another_thread(cuts[0].condition):
            leaked.append(True)
            cuts[0].condition.release()  # the queue's plain Lock: any thread may release it

    watchdog = threading.Timer(20.0, unblock)
    watchdog.start()
    monkeypatch.setattr(distributed, "as_completed", CutAsCompleted)
    previous = signal.signal(signal.SIGTERM, cli._raise_terminated)
    try:
        with pytest.raises(batch.BatchInterrupted) as stopped:
            batch.run_batch(jobs, {"fps": 30, "device": "cpu"}, scheduler=cluster.scheduler_address)
    finally:
        signal.signal(signal.SIGTERM, previous)
        watchdog.cancel()
    assert cuts[0].fired and not leaked and not held_by_another_thread(cuts[0].condition)
    assert {r.status for r in stopped.value.results} <= {"done", "interrupted"}


def test_plan_globs_formats_and_missing(tmp_path, rng):
    lib = tmp_path / "lib"
    make_library(lib, rng, count=3)
    work = batch.plan([str(lib / "**" / "clip*.usda"), str(tmp_path / "nope.usda")], tmp_path / "o", fmt="usdc")
    assert sorted(d.relative_to(tmp_path / "o").as_posix() for _, d in work.jobs) == [
        "a/clip1.usdc", "b/clip2.usdc", "b/deep/clip0.usdc"]
    assert work.missing == [f"{tmp_path / 'nope.usda'} (no such file or directory)"]


def test_unwritable_output_directory_is_a_clear_error(tmp_path, rng, capsys):
    make_library(tmp_path / "lib", rng, count=1)
    blocker = tmp_path / "file.txt"
    blocker.write_text("not a directory")
    assert cli.main(["batch", str(tmp_path / "lib"), "--out", str(blocker / "out"), "--fps", "30"]) == 1
    assert f"output directory {blocker / 'out'} is not writable" in capsys.readouterr().err


def test_a_scheduler_that_does_not_answer_is_named_and_leaves_nothing(tmp_path, rng, monkeypatch, capsys):
    """--scheduler at an address where no scheduler listens: one line naming the flag and
    the address, exit 1, and no output directory made for nothing."""
    make_library(tmp_path / "lib", rng, count=2)
    monkeypatch.setattr(batch, "SCHEDULER_TIMEOUT_S", 1.0)
    with socket.socket() as s:  # a port that was free a moment ago: nothing listens there
        s.bind(("127.0.0.1", 0))
        address = f"tcp://127.0.0.1:{s.getsockname()[1]}"
    out = tmp_path / "out"
    code = cli.main(["batch", str(tmp_path / "lib"), "--out", str(out), "--fps", "30", "-q", "--scheduler", address])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1
    assert len(err) == 1 and err[0].startswith(f"warpquat: error: --scheduler {address}: no Dask scheduler answered")
    assert "Traceback" not in err[0] and not out.exists()


def test_gpu_pinning_for_simulated_device_lists():
    assert batch.worker_device("auto", 0, 0) == "cpu"
    assert [batch.worker_device("auto", w, 4) for w in range(6)] == [
        "cuda:0",
        "cuda:1",
        "cuda:2",
        "cuda:3",
        "cuda:0",
        "cuda:1",
    ]
    assert batch.worker_device("auto", "tcp://10.0.0.5:4242", 2) == "cuda:0"  # a farm worker: its visible GPU 0
    assert batch.worker_device("cuda:1", 0, 4) == "cuda:1"  # an explicit device wins
    assert batch.worker_device("cpu", 3, 8) == "cpu"
