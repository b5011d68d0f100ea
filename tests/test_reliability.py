"""Nothing silently wrong: one test (or more) per defect of the reliability issue, each
checked against an independent truth (USD's own value resolution, file digests, exit codes,
the file system), most through the command line as a user runs it."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import warp as wp
from pxr import Sdf, Usd

from usd_io import cli
from warpquat import reference as R
from warpquat._host import _snapped

from .conftest import random_unit_quats, shared_file
from .usd_helpers import usd_values, write_animation

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "examples" / "cmu_walk_120fps.usda"
ANIM = "/Root/Skel/Anim"


def digest(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def temporaries(folder) -> list[str]:
    return sorted(p.name for p in Path(folder).iterdir() if p.name.startswith(".warpquat-"))


def run_warpquat(*args, timeout=120, **popen):
    """The installed command line in a process of its own, as a user runs it."""
    return subprocess.run([sys.executable, "-m", "warpquat", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, cwd=popen.pop("cwd", None), **popen)


def time_samples(path, prim=ANIM, attribute="rotations") -> list[float]:
    stage = Usd.Stage.Open(str(path))  # held while its prim is used
    return stage.GetPrimAtPath(prim).GetAttribute(attribute).GetTimeSamples()


def small_clip(path, rng, *, keys=6, joints=4, step=4.0, tcps=24.0):
    q = random_unit_quats(rng, (keys, joints), np.float32)
    return write_animation(path, q, np.arange(keys) * step, tcps=tcps, extra=False)


# ---------------------------------------------------------------- 1. batch reruns


distributed = pytest.importorskip("distributed")


@pytest.fixture(scope="module")
def cluster():
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=":0",
                                  silence_logs=50) as c:
        yield c


def batch_statuses(report):
    return {Path(f["input"]).name: f["status"] for f in json.loads(Path(report).read_text())["files"]}


def test_batch_rerun_redoes_outputs_made_with_other_options_or_from_other_content(tmp_path, rng, cluster, capsys):
    lib = tmp_path / "lib"
    lib.mkdir()
    a, b = small_clip(lib / "a.usda", rng), small_clip(lib / "b.usda", rng)
    out, report = tmp_path / "out", tmp_path / "r.json"
    base = ["batch", str(lib), "--out", str(out), "--device", "cpu", "-q", "--scheduler", cluster.scheduler_address,
            "--report", str(report)]
    assert cli.main(base + ["--fps", "60"]) == 0
    assert batch_statuses(report) == {"a.usda": "done", "b.usda": "done"}
    assert cli.main(base + ["--fps", "60"]) == 0
    assert batch_statuses(report) == {"a.usda": "skipped", "b.usda": "skipped"}
    # changed options: everything again, and the outputs are at the new rate
    assert cli.main(base + ["--fps", "24", "--method", "bezier"]) == 0
    assert batch_statuses(report) == {"a.usda": "done", "b.usda": "done"}
    assert Usd.Stage.Open(str(out / "a.usda")).GetFramesPerSecond() == 24
    capsys.readouterr()
    # other content with an older modification time (cp -p of a restored backup)
    before = os.stat(a)
    small_clip(tmp_path / "other.usda", rng)
    shutil.copyfile(tmp_path / "other.usda", a)
    os.utime(a, ns=(before.st_atime_ns - 10**10, before.st_mtime_ns - 10**10))
    assert cli.main(base + ["--fps", "24", "--method", "bezier"]) == 0
    assert batch_statuses(report) == {"a.usda": "done", "b.usda": "skipped"}
    key_times = time_samples(a)  # on the output's grid, where the Bezier passes through the new content's keys
    assert R.rotation_angle(usd_values(out / "a.usda", ANIM, "rotations", key_times),
                            usd_values(a, ANIM, "rotations", key_times)).max() < 2e-6
    # the same content with a new mtime (touch): the digest decides, nothing redone
    os.utime(b)
    assert cli.main(base + ["--fps", "24", "--method", "bezier"]) == 0
    assert batch_statuses(report) == {"a.usda": "skipped", "b.usda": "skipped"}
    assert cli.main(base + ["--fps", "24", "--method", "bezier", "--force"]) == 0
    assert batch_statuses(report) == {"a.usda": "done", "b.usda": "done"}


# ---------------------------------------------------------------- 2. output-name collisions


def test_batch_refuses_inputs_that_would_write_one_output(tmp_path, rng, capsys):
    for sub in ("a", "b"):
        (tmp_path / sub).mkdir()
        small_clip(tmp_path / sub / "walk.usda", rng)
    out = tmp_path / "out"
    code = cli.main(["batch", str(tmp_path / "a" / "walk.usda"), str(tmp_path / "b" / "walk.usda"), "--out", str(out),
                     "--fps", "30", "-q"])
    err = capsys.readouterr().err
    assert code == 2 and str(tmp_path / "a" / "walk.usda") in err and str(tmp_path / "b" / "walk.usda") in err
    assert not out.exists()  # refused before any work
    # the same stem in two formats, written to one format
    small_clip(tmp_path / "a" / "walk.usdc", rng)
    assert cli.main(["batch", str(tmp_path / "a"), "--out", str(out), "--format", "usdc", "--fps", "30", "-q"]) == 2
    assert "walk.usdc would be written by 2 inputs" in capsys.readouterr().err
    assert not out.exists()


# ---------------------------------------------------------------- 3 and 6. report's figures and gates


@pytest.fixture
def resampled_pair(tmp_path, rng):
    keys = R.normalize(np.cumsum(random_unit_quats(rng, (9, 3)) * 0.5, axis=0)).astype(np.float32)
    src = write_animation(tmp_path / "in.usda", keys, np.arange(9) * 5.0)
    out = tmp_path / "out.usda"
    assert cli.main(["resample", str(src), str(out), "--fps", "7", "--method", "bezier", "-q", "--device", "cpu"]) == 0
    return src, out, keys


def test_report_fails_when_the_output_lacks_an_animation_or_a_joint(tmp_path, resampled_pair, capsys):
    src, out, _ = resampled_pair
    capsys.readouterr()
    layer = Sdf.Layer.FindOrOpen(str(out))
    moved = tmp_path / "moved.usda"
    edit = Sdf.Layer.CreateNew(str(moved))
    edit.TransferContent(layer)
    del edit.GetPrimAtPath("/Root/Skel").nameChildren["Anim"]  # the animation is gone
    edit.Save()
    assert cli.main(["report", str(src), str(moved), "--max-sample-error", "1"]) == 1
    assert f"{moved}: {ANIM}: OUTPUT has nothing there" in capsys.readouterr().err
    fewer = tmp_path / "fewer.usda"
    stage = Usd.Stage.Open(str(out))
    stage.GetPrimAtPath(ANIM).GetAttribute("joints").Set(["j0", "j0/j1"])
    stage.GetRootLayer().Export(str(fewer))
    assert cli.main(["report", str(src), str(fewer)]) == 1
    assert "lacks 1 of the INPUT's joints (first: j0/j2)" in capsys.readouterr().err


@pytest.mark.parametrize("bad", ["nan", "-1", "inf", "x"])
def test_report_gate_thresholds_must_be_finite_and_non_negative(resampled_pair, capsys, bad):
    src, out, _ = resampled_pair
    for flag in ("--max-angle", "--max-sample-error", "--max-key-loss"):
        assert cli.main(["report", str(src), str(out), flag, bad]) == 2
        assert "must be a finite number of degrees" in capsys.readouterr().err or bad == "x"


def test_report_names_its_two_figures_and_gates_each(resampled_pair, capsys):
    """The Bezier passes through the keys it samples, yet at 7 fps its samples miss most key
    times: 'key loss' is that loss, 'sample error' what its samples differ from USD's view."""
    src, out, keys = resampled_pair
    capsys.readouterr()
    assert cli.main(["report", str(src), str(out), "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)["joints"]
    out_times = time_samples(out)
    error = np.degrees(R.rotation_angle(usd_values(out, ANIM, "rotations", out_times),
                                        usd_values(src, ANIM, "rotations", out_times)).max(axis=0))
    loss = np.degrees(R.rotation_angle(usd_values(out, ANIM, "rotations", np.arange(9) * 5.0), keys).max(axis=0))
    by_joint = {r["joint_index"]: r for r in rows}
    for j in range(3):
        assert by_joint[j]["max_sample_error_deg"] == pytest.approx(error[j], rel=1e-9, abs=1e-12)
        assert by_joint[j]["max_key_loss_deg"] == pytest.approx(loss[j], rel=1e-9, abs=1e-12)
    worst_error, worst_loss = error.max(), loss.max()
    assert worst_error > 0.1 and worst_loss > 0.1
    gate = ["report", str(src), str(out)]
    assert cli.main(gate + ["--max-sample-error", f"{worst_error * 1.01}"]) == 0
    assert cli.main(gate + ["--max-sample-error", f"{worst_error * 0.99}"]) == 3
    assert cli.main(gate + ["--max-key-loss", f"{worst_loss * 1.01}"]) == 0
    assert cli.main(gate + ["--max-key-loss", f"{worst_loss * 0.99}"]) == 3
    assert "exceed --max-key-loss" in capsys.readouterr().err


# ---------------------------------------------------------------- 4. the clip's last pose


def test_resampled_clip_ends_on_the_last_pose(tmp_path):
    src = shared_file("usd", "CesiumMan.usdz")
    out = tmp_path / "cesium60.usda"
    assert cli.main(["resample", str(src), str(out), "--fps", "60", "-q", "--device", "cpu"]) == 0
    prim = "/CesiumMan/Animations/skelAnim_0"
    key_times, out_times = time_samples(src, prim), time_samples(out, prim)
    assert out_times[-1] >= key_times[-1] > out_times[-2]
    last = usd_values(out, prim, "rotations", [out_times[-1]])
    assert R.rotation_angle(last, usd_values(src, prim, "rotations", [key_times[-1]])).max() < 1e-6


def test_a_60_tcps_file_at_24_fps_reaches_its_last_key_and_end_time_code(tmp_path, rng):
    keys = R.normalize(np.cumsum(random_unit_quats(rng, (12, 3)) * 0.6, axis=0)).astype(np.float32)
    src = write_animation(tmp_path / "in.usda", keys, np.arange(12) * 6.0, tcps=60.0, extra=False)  # last key 66
    stage = Usd.Stage.Open(str(src))
    stage.SetStartTimeCode(0)
    stage.SetEndTimeCode(66)
    stage.GetRootLayer().Save()
    out = tmp_path / "out.usda"
    assert cli.main(["resample", str(src), str(out), "--fps", "24", "-q", "--device", "cpu"]) == 0
    result = Usd.Stage.Open(str(out))
    times = result.GetPrimAtPath(ANIM).GetAttribute("rotations").GetTimeSamples()
    assert times[-1] == pytest.approx(67.5) and times[-2] == pytest.approx(65.0)  # 2.5 time codes a frame
    assert result.GetEndTimeCode() >= times[-1]
    assert R.rotation_angle(usd_values(out, ANIM, "rotations", [times[-1]]), keys[-1:]).max() < 1e-6


# ---------------------------------------------------------------- 5. key-time drift


def test_held_resampling_of_drifted_key_times_keeps_every_key(tmp_path, rng):
    """Key times 1.0000000521540642 * k (float32 seconds baked back to time codes)."""
    count = 3023
    keys = random_unit_quats(rng, (count, 2), np.float32)
    drift = 1.0000000521540642
    src = write_animation(tmp_path / "in.usdc", keys, np.arange(count) * drift, tcps=60.0, fps=60.0, extra=False)
    out = tmp_path / "out.usdc"
    assert cli.main(["resample", str(src), str(out), "--fps", "60", "--method", "held", "-q", "--device", "cpu"]) == 0
    times = time_samples(out)
    values = usd_values(out, ANIM, "rotations", times[:count])
    wrong = R.rotation_angle(values, keys[: len(values)]).max(axis=1) > 1e-6
    assert not wrong.any(), f"{wrong.sum()} of {len(values)} frames hold the previous key"


def test_snap_is_within_its_tolerance_and_nowhere_else(rng):
    import warpquat as wq

    key_times = np.cumsum(rng.uniform(0.5, 2.0, size=50)) + 1000.0
    near = key_times[5:-5] + rng.uniform(-1, 1, size=40) * 1e-4  # within 2**-22 * 1000 = 2.4e-4
    far = key_times[5:-5] + np.where(rng.uniform(size=40) < 0.5, -1, 1) * rng.uniform(3e-3, 0.2, size=40)
    np.testing.assert_array_equal(wq.snap_times(near, key_times), key_times[5:-5])
    np.testing.assert_array_equal(wq.snap_times(far, key_times), far)


@pytest.mark.parametrize("spacing", ["even", "drifted", "uneven"])
def test_snap_follows_its_rule_on_even_drifted_and_uneven_keys(rng, spacing):
    """wq.snap_times against the rule it documents, written here with NumPy: a time inside
    the key range within max(2**-22 |key time|, 1e-6 of its interval), capped at 1e-3 of
    it, of either key of its interval is that key time; others are kept. On even keys, on
    a drifted bake (1.0000000521540642 * k) and on uneven ones, at every key time, a hair
    either side of it, inside and outside the tolerance, at random and outside the range
    (the kernel guesses each time's interval from even spacing, and searches where the
    guess fails)."""
    import warpquat as wq

    count = 3000
    key_times = {"even": np.arange(count, dtype=np.float64),
                 "drifted": np.arange(count) * 1.0000000521540642,
                 "uneven": np.cumsum(rng.uniform(0.1, 3.0, count))}[spacing] + 7.0
    step = np.diff(key_times).min()
    times = np.concatenate([key_times, key_times + 1e-9 * step, key_times - 1e-9 * step,
                            key_times + 5e-3 * step, key_times - 5e-3 * step,
                            rng.uniform(key_times[0] - 10, key_times[-1] + 10, 5000)])
    inside = (times >= key_times[0]) & (times < key_times[-1])
    i = np.searchsorted(key_times, times[inside], side="right") - 1
    lo, hi, t = key_times[i], key_times[i + 1], times[inside]
    h = hi - lo

    def tolerance(k):
        return np.clip(2.0**-22 * np.abs(k), 1e-6 * h, 1e-3 * h)

    want = times.copy()
    want[inside] = np.where(t - lo <= tolerance(lo), lo, np.where(hi - t <= tolerance(hi), hi, t))
    got = wq.snap_times(times, key_times)  # NumPy, as one-shot calls snap
    np.testing.assert_array_equal(got, want)
    # the kernel every Sampler call and device array snaps with
    on_device = _snapped(wp.array(key_times, dtype=wp.float64, device="cpu"),
                         wp.array(times, dtype=wp.float64, device="cpu")).numpy()
    np.testing.assert_array_equal(on_device, want)
    near = slice(0, 3 * count)  # on and a hair off every key: snapped, inside the range
    assert np.isin(got[near][inside[near]], key_times).all() and inside[near].sum() >= 3 * count - 3


# ---------------------------------------------------------------- 7. temporaries and signals


def long_clip(path, rng):
    """A job whose clip-by-clip write lasts seconds: time to signal it mid-write."""
    keys = R.normalize(np.cumsum(random_unit_quats(rng, (120, 60)) * 0.2, axis=0)).astype(np.float32)
    return write_animation(path, keys, np.arange(120.0), tcps=24.0, extra=False)


def start_and_wait_for_clips(src, out, *, clips=3):
    args = [sys.executable, "-m", "warpquat", "resample", str(src), str(out), "--fps", "4800", "--clip-frames", "40",
            "--device", "cpu", "-q"]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline and proc.poll() is None:
        written = list(out.parent.glob(".warpquat-tmp-*/*.clips-*/*.usdc"))
        if len(written) >= clips:
            return proc
        time.sleep(0.05)
    proc.kill()
    raise AssertionError(f"the write never got under way: {proc.communicate()}")


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP, signal.SIGINT])
def test_a_signal_mid_write_cleans_up_and_keeps_the_previous_output(tmp_path, rng, sig):
    src = long_clip(tmp_path / "in.usda", rng)
    out = tmp_path / "out.usda"
    out.write_text("#usda 1.0\n")  # the previous output
    before = digest(out)
    proc = start_and_wait_for_clips(src, out)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + sig, err
    assert "interrupted" in err and "Traceback" not in err
    assert temporaries(tmp_path) == [] and not list(tmp_path.glob("out.clips-*"))
    assert digest(out) == before


def test_a_signal_that_lands_in_a_finalizer_is_delivered_again():
    """Python prints and drops an exception raised inside __del__ (Warp frees arrays in one):
    there the handler raises nothing and sends the signal again, which then stops the run."""

    def __del__():  # a frame of a finalizer, as the handler sees it
        return sys._getframe()

    previous = signal.signal(signal.SIGTERM, cli._raise_terminated)
    try:
        assert cli._raise_terminated(signal.SIGTERM, __del__()) is None  # no exception there
        with pytest.raises(cli.Terminated):
            time.sleep(5)  # the signal comes again, in ordinary code
        with pytest.raises(cli.Terminated):
            cli._raise_terminated(signal.SIGTERM, sys._getframe())
    finally:
        signal.signal(signal.SIGTERM, previous)


def test_a_killed_run_leaves_a_temporary_that_the_next_run_removes(tmp_path, rng):
    src = long_clip(tmp_path / "in.usda", rng)
    out = tmp_path / "out.usda"
    proc = start_and_wait_for_clips(src, out)
    proc.kill()
    # its clip writers go with it: they hold its stdout and stderr, which close only then
    proc.communicate(timeout=30)
    assert temporaries(tmp_path) and not out.exists()  # what SIGKILL leaves
    shm = Path("/dev/shm")
    slots = [p for p in shm.glob(f".warpquat-tmp-*-{proc.pid}-*")] if shm.is_dir() else []
    result = run_warpquat("resample", src, out, "--fps", "480", "--clip-frames", "40", "--jobs", "2", "--device",
                          "cpu", "-q")
    assert result.returncode == 0, result.stderr
    assert temporaries(tmp_path) == [] and out.exists()
    assert not [p for p in slots if p.exists()]  # the killed run's shared memory, swept by the next


def test_only_temporaries_of_dead_owners_are_removed(tmp_path, rng):
    from usd_io.tempfiles import PREFIX, _host

    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    live = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        names = {
            "dead": f"{PREFIX}{_host()}-{dead.pid}-abcdefgh",
            "live": f"{PREFIX}{_host()}-{live.pid}-abcdefgh",
            "other_host": f"{PREFIX}elsewhere-{dead.pid}-abcdefgh",
        }
        for name in names.values():
            (tmp_path / name).mkdir()
            (tmp_path / name / "out.usdc").write_bytes(b"x" * 100)
        (tmp_path / f"{PREFIX}{_host()}-{dead.pid}-zzzzzzzz.png").write_bytes(b"x")  # plot's temporary file
        src = small_clip(tmp_path / "in.usda", rng)
        assert cli.main(["resample", str(src), str(tmp_path / "out.usda"), "--fps", "30", "-q", "--device", "cpu"]) == 0
        assert temporaries(tmp_path) == sorted([names["live"], names["other_host"]])
    finally:
        live.kill()
        live.wait()


def test_two_runs_to_one_output_both_finish_and_leave_a_whole_output(tmp_path, rng):
    src = long_clip(tmp_path / "in.usda", rng)
    out = tmp_path / "out.usda"
    args = [sys.executable, "-m", "warpquat", "resample", str(src), str(out), "--fps", "2400", "--clip-frames", "200",
            "--device", "cpu", "-q"]
    procs = [subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for _ in range(2)]
    for proc in procs:
        _, err = proc.communicate(timeout=120)
        assert proc.returncode == 0, err
    assert temporaries(tmp_path) == [] and len(list(tmp_path.glob("out.clips-*"))) == 1
    stage = Usd.Stage.Open(str(out))
    times = np.linspace(0, 119, 37)
    got = np.stack([np.asarray(stage.GetPrimAtPath(ANIM).GetAttribute("rotations").Get(t)) for t in times])
    assert R.rotation_angle(got, usd_values(src, ANIM, "rotations", times)).max() < 2e-6


# ---------------------------------------------------------------- 8. messages, never tracebacks


CORRUPTION_DRIVER = """
import io, json, sys, contextlib
from usd_io.cli import main
results = []
for argv in json.loads(sys.argv[1]):
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            code = main(argv)
    except BaseException as exc:
        code = "uncaught " + type(exc).__name__
    results.append([argv, code, err.getvalue()])
print(json.dumps(results))
"""


def test_corrupt_bytes_at_many_offsets_give_one_line_errors(tmp_path):
    source = tmp_path / "walk.usdc"
    Sdf.Layer.FindOrOpen(str(EXAMPLE)).Export(str(source))
    data = source.read_bytes()
    rng = np.random.default_rng(23)
    runs = []
    for i, fraction in enumerate(np.linspace(0.05, 0.95, 12)):
        for size in (64, 4096):
            offset = int(len(data) * fraction)
            bad = bytearray(data)
            bad[offset : offset + size] = rng.integers(0, 256, size=len(bad[offset : offset + size]),
                                                       dtype=np.uint8).tobytes()
            path = tmp_path / f"corrupt{i}_{size}.usdc"
            path.write_bytes(bytes(bad))
            runs += [["resample", str(path), str(tmp_path / f"out{i}_{size}.usda"), "--fps", "30", "-q",
                      "--device", "cpu"], ["info", str(path)], ["report", str(source), str(path)]]
    proc = subprocess.run([sys.executable, "-c", CORRUPTION_DRIVER, json.dumps(runs)], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    results = json.loads(proc.stdout)
    failed = 0
    for argv, code, err in results:
        assert code in (0, 1, 3), (argv, code, err[-500:])
        assert "Traceback" not in err
        if code == 1:
            failed += 1
            lines = err.strip().splitlines()
            assert len(lines) == 1 and lines[0].startswith("warpquat: error: ") and len(lines[0]) < 800, err
            assert "corrupt" in lines[0] or "truncated" in lines[0] or "cannot be" in lines[0], lines[0]
    assert failed >= 6  # the check can fail: USD does refuse many of these files
    assert not list(tmp_path.glob(".warpquat-*"))


def test_an_output_that_cannot_be_replaced_is_one_line(tmp_path, rng, capsys, monkeypatch):
    import usd_io.writer

    src = small_clip(tmp_path / "in.usda", rng)
    out = tmp_path / "out.usda"
    out.write_text("#usda 1.0\n")
    before = digest(out)

    def refuse(a, b):
        raise PermissionError(13, "Permission denied", str(b))

    monkeypatch.setattr(usd_io.writer.os, "replace", refuse)
    assert cli.main(["resample", str(src), str(out), "--fps", "30", "-q", "--device", "cpu"]) == 1
    err = capsys.readouterr().err
    assert err.strip() == (f"warpquat: error: {out}: Permission denied; nothing was written, and a previous output "
                           "there is kept")
    assert digest(out) == before and temporaries(tmp_path) == []


def test_report_with_a_missing_output_and_ctrl_c_during_start_up(tmp_path, rng, capsys, monkeypatch):
    src = small_clip(tmp_path / "in.usda", rng)
    assert cli.main(["report", str(src), str(tmp_path / "missing.usda")]) == 1
    assert capsys.readouterr().err.strip() == f"warpquat: error: {tmp_path / 'missing.usda'}: no such file"
    import usd_io.warp_setup

    def interrupted():
        raise KeyboardInterrupt

    monkeypatch.setattr(usd_io.warp_setup, "init_warp", interrupted)
    assert cli.main(["resample", str(src), str(tmp_path / "out.usda"), "--fps", "30"]) == 130
    assert capsys.readouterr().err.strip() == "warpquat: interrupted (SIGINT); no output was half-written"


def full_disk(tmp_path):
    mount = tmp_path / "full"
    mount.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mount)], capture_output=True).returncode:
        pytest.skip("cannot mount a small tmpfs here (needs root)")
    return mount


def test_a_full_disk_is_one_short_line_and_keeps_the_previous_output(tmp_path, rng, capsys, monkeypatch):
    import usd_io.pipeline

    mount = full_disk(tmp_path)
    try:
        out = mount / "out.usda"
        out.write_text("#usda 1.0\n")
        before = digest(out)
        monkeypatch.setattr(usd_io.pipeline, "check_fits", lambda *a, **k: None)  # past the estimate, to the write
        assert cli.main(["resample", str(EXAMPLE), str(out), "--fps", "240", "-q", "--device", "cpu"]) == 1
        err = capsys.readouterr().err
        assert err.strip() == (f"warpquat: error: {out}: no space left on the device; nothing was written, and a "
                               "previous output there is kept")
        assert digest(out) == before and temporaries(mount) == []
    finally:
        subprocess.run(["umount", str(mount)], check=False)


# ---------------------------------------------------------------- 9. output size


def test_a_rate_whose_output_cannot_fit_is_refused_with_the_estimate(tmp_path, capsys, monkeypatch):
    import usd_io.pipeline

    out = tmp_path / "out.usda"
    started = time.perf_counter()
    for fps in ("1e9", "1e300"):
        assert cli.main(["resample", str(EXAMPLE), str(out), "--fps", fps, "--device", "cpu"]) == 1
        err = capsys.readouterr().err
        assert "the output would hold" in err and "TiB" in err or "PiB" in err
        assert "free" in err and not out.exists()
    assert time.perf_counter() - started < 10  # refused before any work
    # one layer that fits the disk but not memory
    monkeypatch.setattr(usd_io.pipeline, "available_memory", lambda: 1 << 20)
    assert cli.main(["resample", str(EXAMPLE), str(out), "--fps", "240", "--clip-frames", "0", "--device", "cpu"]) == 1
    err = capsys.readouterr().err
    assert "needs about" in err and "1.0 MiB available" in err and "--clip-frames" in err and not out.exists()


# ---------------------------------------------------------------- 10. .usdz and missing assets


def test_a_usdz_of_a_layer_with_missing_assets_names_them(tmp_path, rng, capsys):
    src = small_clip(tmp_path / "in.usda", rng)
    stage = Usd.Stage.Open(str(src))
    stage.GetRootLayer().subLayerPaths.append("./missing_sub.usda")
    stage.GetPrimAtPath("/Root").CreateAttribute("tex", Sdf.ValueTypeNames.Asset).Set(Sdf.AssetPath("./missing.png"))
    stage.GetRootLayer().Save()
    out = tmp_path / "out.usdz"
    assert cli.main(["resample", str(src), str(out), "--fps", "30", "-q", "--device", "cpu"]) == 1
    err = capsys.readouterr().err
    assert "2 cannot be found" in err and "missing.png" in err and "missing_sub.usda" in err
    assert "write a .usda or .usdc OUTPUT" in err and len(err.strip().splitlines()) == 1
    assert not out.exists() and temporaries(tmp_path) == []


# ---------------------------------------------------------------- 11. batch failures and Ctrl-C


def test_a_corrupt_file_in_a_batch_is_one_line_of_the_table(tmp_path, rng):
    lib = tmp_path / "lib"
    lib.mkdir()
    small_clip(lib / "good.usda", rng)
    Sdf.Layer.FindOrOpen(str(EXAMPLE)).Export(str(tmp_path / "walk.usdc"))
    data = bytearray((tmp_path / "walk.usdc").read_bytes())
    offset = int(len(data) * np.linspace(0.05, 0.95, 12)[8])  # inside a time sample: USD raises reading it
    data[offset : offset + 64] = bytes(b ^ 0x5A for b in data[offset : offset + 64])
    (lib / "bad.usdc").write_bytes(bytes(data))
    result = run_warpquat("batch", lib, "--out", tmp_path / "out", "--fps", "30", "--jobs", "1", "--device", "cpu",
                          "-q", timeout=180)
    assert result.returncode == 1
    assert "Traceback" not in result.stderr and len(result.stderr) < 2000, result.stderr[-3000:]
    failed = [line for line in result.stdout.splitlines() if line.startswith("FAILED")]
    assert len(failed) == 1 and "bad.usdc" in failed[0], result.stdout


def test_ctrl_c_in_a_batch_prints_the_table_and_writes_the_report(tmp_path, rng):
    lib = tmp_path / "lib"
    lib.mkdir()
    long_clip(lib / "slow.usda", rng)
    for i in range(3):
        small_clip(lib / f"quick{i}.usda", rng)
    out, report = tmp_path / "out", tmp_path / "report.json"
    args = [sys.executable, "-m", "warpquat", "batch", str(lib), "--out", str(out), "--fps", "4800", "--jobs", "1",
            "--clip-frames", "40", "--device", "cpu", "-q", "--report", str(report)]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not list(out.glob(".warpquat-tmp-*/*.clips-*/*.usdc")):
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C reaches the whole foreground group
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr[-2000:]
    assert "interrupted" in stdout and "Traceback" not in stderr
    files = json.loads(report.read_text())
    assert files["interrupted"] and {f["status"] for f in files["files"]} <= {"done", "interrupted"}
    assert "interrupted" in {f["status"] for f in files["files"]}
    # no temporaries; and the folder the batch made is gone if nothing finished in it
    assert (temporaries(out) == []) if out.exists() else "done" not in {f["status"] for f in files["files"]}


@pytest.mark.skipif(__import__("warp").is_cuda_available(), reason="needs a machine without CUDA")
@pytest.mark.parametrize("command", ["resample", "reduce", "batch"])
def test_a_cuda_device_on_a_machine_without_one_is_one_line_before_any_work(tmp_path, rng, command):
    """--device cuda where there is no CUDA driver: the one line naming the devices there
    are (not Warp's own CUDA errors from its C code before it), exit 1, nothing written; a
    batch says so once, before its first file, not once a file."""
    src = small_clip(tmp_path / "in.usda", rng)
    out = tmp_path / "out"
    args = {"resample": ["resample", src, out / "o.usda", "--fps", "30"],
            "reduce": ["reduce", src, out / "o.usda"],
            "batch": ["batch", src, "--out", out, "--fps", "30", "-q"]}[command]
    out.mkdir()
    done = run_warpquat(*args, "--device", "cuda")
    assert done.returncode == 1
    assert done.stderr.splitlines() == ["warpquat: error: device 'cuda' is not on this machine (Warp found no CUDA "
                                        "driver); available: auto, cpu"], done.stderr
    assert done.stdout == "" and os.listdir(out) == []


# ---------------------------------------------------------------- 12, 13. set-up


def test_every_command_works_after_the_base_install():
    from importlib.metadata import requires

    base = [r.split(";")[0].strip() for r in requires("warpquat") if "extra ==" not in r]
    names = {r.split("[")[0].split(">")[0].split("=")[0].strip().lower() for r in base}
    assert {"dask", "tqdm", "matplotlib", "usd-core", "warp-lang"} <= names


def test_a_missing_optional_dependency_is_one_line_before_anything_is_created(tmp_path, rng, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "tqdm", None)  # an import of tqdm now raises ImportError
    small_clip(tmp_path / "in.usda", rng)
    out = tmp_path / "out"
    assert cli.main(["batch", str(tmp_path / "in.usda"), "--out", str(out), "--fps", "30"]) == 1
    assert capsys.readouterr().err.strip() == "warpquat: error: this command needs tqdm: pip install 'warpquat[batch]'"
    assert not out.exists()


def test_python_dash_m_warpquat_is_the_command_line(tmp_path):
    result = run_warpquat("resample", EXAMPLE, tmp_path / "walk.usda", "--fps", "30", "--device", "cpu")
    assert result.returncode == 0, result.stderr
    assert "31 joints, 87 samples at 30 fps" in result.stdout
    assert run_warpquat("--version").stdout.startswith("warpquat ")


def test_an_animation_usdskel_cannot_pose_is_named(tmp_path, capsys):
    """UsdSkel poses joints only from translations, rotations and scales together: with
    scales missing it shows the rest pose, whatever the keys (its own
    ComputeJointLocalTransforms gives nothing). info, resample and reduce say so, and a
    file with all three does not draw the warning."""
    from pxr import UsdSkel

    keys = 5
    rot = np.tile(np.array([0.0, 0.0, 0.38268343, 0.9238795], np.float32), (keys, 2, 1))
    tr = np.tile(np.array([[0, 0, 0], [10, 0, 0]], np.float32), (keys, 1, 1))
    src = write_animation(tmp_path / "unposed.usda", rot, np.arange(keys), translations=tr,
                          translation_times=np.arange(keys))
    stage = Usd.Stage.Open(str(src))
    query = UsdSkel.Cache().GetSkelQuery(UsdSkel.Skeleton(stage.GetPrimAtPath("/Root/Skel")))
    assert len(query.GetAnimQuery().ComputeJointLocalTransforms(0.0)) == 0  # UsdSkel's own view
    warning = "/Root/Skel/Anim has no scales: UsdSkel poses joints only from translations, rotations and scales"
    assert cli.main(["info", str(src)]) == 0
    assert warning in capsys.readouterr().out
    assert cli.main(["info", str(src), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["animations"][0]["missing_for_pose"] == ["scales"]
    for args in (["resample", str(src), str(tmp_path / "r.usda"), "--fps", "48"],
                 ["reduce", str(src), str(tmp_path / "d.usda")]):
        assert cli.main(args) == 0
        assert warning in capsys.readouterr().err
    complete = write_animation(tmp_path / "posed.usda", rot, np.arange(keys), translations=tr,
                               translation_times=np.arange(keys), scales=np.ones((2, 3)))
    assert cli.main(["resample", str(complete), str(tmp_path / "p.usda"), "--fps", "48"]) == 0
    assert "warning" not in capsys.readouterr().err


def test_the_stamp_records_the_inputs_digest_taken_beside_the_read(tmp_path, monkeypatch):
    """resample and reduce begin the input's digest (XXH3-128) on a thread of their own
    before they read it; the stamp holds the digest of the bytes on disk, and a file
    replaced since a digest was begun (another size or mtime) is hashed again, not given the
    old digest. A stamp of before the XXH3 digest (its SHA-256) still says whether the
    input changed."""
    import xxhash

    from usd_io import stamp

    monkeypatch.setattr(stamp, "PREFETCH_MIN_BYTES", 0)  # the bundled file is under it: begin its digest too
    src = tmp_path / "walk.usda"
    shutil.copy("examples/cmu_walk_120fps.usda", src)
    want = xxhash.xxh3_128(src.read_bytes()).hexdigest()
    for args in (["resample", str(src), str(tmp_path / "r.usdc"), "--fps", "30", "-q"],
                 ["reduce", str(src), str(tmp_path / "d.usdc"), "-q"]):
        assert cli.main(args) == 0
        assert stamp.read_stamp(args[2])["input_xxh3_128"] == want
    assert not stamp._PREFETCHED  # each begun digest taken by its stamp, or dropped by a command that failed
    stamp.prefetch_digest(src)
    src.write_text(src.read_text() + "\n")  # replaced before the stamp is made
    assert stamp.make_stamp(src, {"fps": 30})["input_xxh3_128"] == xxhash.xxh3_128(src.read_bytes()).hexdigest()
    # an output stamped with the input's SHA-256: current while the content is, whatever its mtime
    old = tmp_path / "old.usdc"
    assert cli.main(["resample", str(src), str(old), "--fps", "30", "-q"]) == 0
    layer = Sdf.Layer.FindOrOpen(str(old))
    data = dict(layer.customLayerData)
    record = dict(data["warpquat"])
    del record["input_xxh3_128"]
    record["input_sha256"] = hashlib.sha256(src.read_bytes()).hexdigest()
    data["warpquat"] = record
    layer.customLayerData = data
    layer.Save()
    os.utime(src, ns=(1, 1))  # another mtime: the digest decides
    assert stamp.why_not_current(src, old, {"fps": 30}) is None
    src.write_text(src.read_text() + "\n")
    assert stamp.why_not_current(src, old, {"fps": 30}) == "the input changed"
    stamp._PREFETCHED.clear()
