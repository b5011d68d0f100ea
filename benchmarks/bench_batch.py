"""Batch throughput: files/s for small clips with --jobs 1 and 2, and through a separately
started `dask scheduler` and `dask worker` processes on loopback (the --scheduler path).

    python benchmarks/bench_batch.py [--clips 200] [--joints 30] [--keys 48]
"""

from __future__ import annotations

import datetime as _dt
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from options import parse_options

from tests.usd_helpers import write_animation
from warpquat import reference as R


def run(cmd: list[str]) -> float:
    start = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"failed: {' '.join(cmd)}\n{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}")
    return time.perf_counter() - start


def wait_for_port(port: int, timeout: float = 60.0) -> None:
    import socket

    end = time.time() + timeout
    while time.time() < end:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.2)
    raise SystemExit(f"nothing listens on 127.0.0.1:{port} after {timeout} s")


def main(argv=None) -> int:
    args = parse_options(__doc__, argv, clips=200, joints=30, keys=48, fps=60.0)
    rng = np.random.default_rng(11)
    exe = [sys.executable, "-m", "warpquat"]
    with tempfile.TemporaryDirectory(dir="/dev/shm" if Path("/dev/shm").is_dir() else None) as tmp:
        tmp = Path(tmp)
        lib = tmp / "lib"
        for i in range(args.clips):
            sub = lib / f"set{i % 10}"
            sub.mkdir(parents=True, exist_ok=True)
            q = R.normalize(rng.normal(size=(args.keys, args.joints, 4))).astype(np.float32)
            write_animation(sub / f"clip{i:04d}.usda", q, np.arange(args.keys, dtype=float), extra=False)
        print(
            f"warpquat batch benchmark, {_dt.datetime.now(_dt.timezone.utc):%Y-%m-%d %H:%M UTC}; {args.clips} clips of "
            f"{args.joints} joints x {args.keys} keys at 24 tcps -> {args.fps:g} fps slerp on CPU; "
            f"{os.cpu_count()} cores; "
            f"command: {' '.join(sys.argv)}"
        )
        rows = []
        for jobs in (1, 2):
            out = tmp / f"out{jobs}"
            seconds = run(exe + ["batch", str(lib), "--out", str(out), "--fps", str(args.fps), "--device", "cpu",
                                 "--jobs", str(jobs), "-q"])
            rows.append((f"--jobs {jobs} ({'this process' if jobs == 1 else 'local cluster'})", seconds))
            again = run(exe + ["batch", str(lib), "--out", str(out), "--fps", str(args.fps), "--device", "cpu",
                               "--jobs", str(jobs), "-q"])
            rows.append((f"  rerun (all skipped), --jobs {jobs}", again))
        port = 18786
        env = dict(os.environ)
        dask = shutil.which("dask") or "dask"
        sched = subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
        workers = []
        try:
            wait_for_port(port)
            for _ in range(2):
                workers.append(subprocess.Popen([dask, "worker", f"tcp://127.0.0.1:{port}", "--nthreads", "1",
                                                 "--no-dashboard", "--host", "127.0.0.1"],
                                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env))
            from distributed import Client

            with Client(f"tcp://127.0.0.1:{port}", timeout="60s") as client:
                client.wait_for_workers(2, timeout=60)
            seconds = run(
                exe
                + [
                    "batch",
                    str(lib),
                    "--out",
                    str(tmp / "outs"),
                    "--fps",
                    str(args.fps),
                    "--device",
                    "cpu",
                    "--scheduler",
                    f"tcp://127.0.0.1:{port}",
                    "-q",
                ]
            )
            rows.append(("dask scheduler + 2 dask workers (loopback)", seconds))
        finally:
            for p in workers + [sched]:
                p.terminate()
            for p in workers + [sched]:
                p.wait(timeout=30)
        base = rows[0][1]
        for name, seconds in rows:
            print(
                f"  {name:44s} {seconds:7.2f} s  {args.clips / seconds:7.1f} files/s  "
                f"ratio to --jobs 1: {base / seconds:5.2f}x"
            )
        print("  (times are whole commands: start-up of the cluster and the kernels' first load included)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
