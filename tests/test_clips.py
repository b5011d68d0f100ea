"""Huge rigs: output written as value clips gives, through USD's own value resolution, the
same values as the single-layer output, and stays bounded in memory."""

import os
import signal
import subprocess
import sys

import numpy as np
import pytest
from pxr import Usd

import usd_io
from usd_io import clips, pipeline
from usd_io.cli import main
from warpquat import reference as R

from .conftest import random_unit_quats
from .interrupt_helpers import CutAfterAcquire, held_by_another_thread
from .usd_helpers import usd_values, write_animation, write_crowd

PRIM = "/Root/Skel/Anim"


def _smooth_keys(rng, keys, joints):
    q = random_unit_quats(rng, (keys, joints))
    return R.normalize(np.cumsum(q * 0.4, axis=0) + q).astype(np.float32)


@pytest.mark.parametrize("method,density", [("slerp", "dense"), ("bezier", "dense"), ("bezier", "sparse")])
def test_clipped_output_resolves_like_one_layer(tmp_path, rng, method, density):
    if density == "dense":  # ~280 time codes at 24 per s: ~700 frames at 60 fps from 23 keys
        keys, key_times, fps = _smooth_keys(rng, 23, 6), np.cumsum(rng.uniform(5.0, 20.0, 23)), "60"
    else:  # retiming down, 0.5 frames a key: the Bezier makes its handles where it samples
        keys, key_times, fps = _smooth_keys(rng, 1000, 6), np.cumsum(rng.uniform(0.8, 1.2, 1000)), "12"
    translations = rng.normal(size=(9, 6, 3)).astype(np.float32)
    src = write_animation(tmp_path / "in.usda", keys, key_times, translations=translations,
                          translation_times=np.linspace(key_times[0], key_times[-1], 9))
    one, clipped = tmp_path / "one.usdc", tmp_path / "clipped.usda"
    assert main(["resample", str(src), str(one), "--fps", fps, "--method", method, "--device", "cpu",
                 "--clip-frames", "0", "-q"]) == 0
    assert main(["resample", str(src), str(clipped), "--fps", fps, "--method", method, "--device", "cpu",
                 "--clip-frames", "97", "-q"]) == 0
    layer_text = clipped.read_text()
    assert "clips = {" in layer_text and "quatf[] rotations.timeSamples" not in layer_text
    folders = [p for p in tmp_path.iterdir() if p.name.startswith("clipped.clips-")]
    assert len(folders) == 1
    stage = Usd.Stage.Open(str(one))
    times = stage.GetPrimAtPath(PRIM).GetAttribute("rotations").GetTimeSamples()
    assert len(times) > 4 * 97  # several clips
    assert len(list(folders[0].glob("000_*.usdc"))) == -(-len(times) // 97)
    clip_stage = Usd.Stage.Open(str(clipped))
    assert clip_stage.GetPrimAtPath(PRIM).GetAttribute("rotations").GetTimeSamples() == times
    # at the samples, across every seam, and half way between samples (USD interpolates)
    between = (np.asarray(times[:-1]) + np.asarray(times[1:])) / 2
    for name in ("rotations", "translations"):
        for at in (times, between):
            a = usd_values(one, PRIM, name, at)
            b = usd_values(clipped, PRIM, name, at)
            np.testing.assert_array_equal(a, b, err_msg=f"{name}")
    assert clip_stage.GetFramesPerSecond() == float(fps)
    assert clip_stage.GetPrimAtPath("/Root").GetMetadata("comment") == "keep me"


def test_a_clipped_input_resampled_into_one_layer_no_longer_needs_its_clips(tmp_path, rng):
    """Retiming a value-clip bake (an earlier huge output) into one layer: the root layer's
    samples shadow the clips of every attribute they supplied, so the output drops the clip
    metadata that would still point at the input's clip folder; deleting that folder then
    changes nothing of what USD shows for the output, which is what USD showed for the bake."""
    keys, key_times = _smooth_keys(rng, 23, 6), np.cumsum(rng.uniform(5.0, 20.0, 23))
    translations = rng.normal(size=(9, 6, 3)).astype(np.float32)
    src = write_animation(tmp_path / "in.usda", keys, key_times, translations=translations,
                          translation_times=np.linspace(key_times[0], key_times[-1], 9))
    bake, out = tmp_path / "bake.usda", tmp_path / "out.usda"
    assert main(["resample", str(src), str(bake), "--fps", "60", "--device", "cpu", "--clip-frames", "97", "-q"]) == 0
    assert main(["resample", str(bake), str(out), "--fps", "24", "--device", "cpu", "--clip-frames", "0", "-q"]) == 0
    out_stage = Usd.Stage.Open(str(out))
    assert not out_stage.GetPrimAtPath(PRIM).HasMetadata("clips") and "clips" not in out.read_text()
    at = out_stage.GetPrimAtPath(PRIM).GetAttribute("rotations").GetTimeSamples()
    between = np.linspace(key_times[0], key_times[-1], 57)
    bake_values = usd_values(bake, PRIM, "rotations", at)
    before = {n: usd_values(out, PRIM, n, between) for n in ("rotations", "translations")}
    reduced = tmp_path / "reduced.usda"  # the same for reduce's output
    assert main(["reduce", str(bake), str(reduced), "--device", "cpu", "--max-angle", "0.5", "-q"]) == 0
    assert "clips" not in reduced.read_text()
    before_reduced = usd_values(reduced, PRIM, "rotations", between)
    for folder in tmp_path.glob("bake.clips-*"):
        for f in folder.iterdir():
            f.unlink()
        folder.rmdir()
    for name, values in before.items():
        np.testing.assert_array_equal(usd_values(out, PRIM, name, between), values)
    np.testing.assert_array_equal(usd_values(reduced, PRIM, "rotations", between), before_reduced)
    assert R.rotation_angle(usd_values(out, PRIM, "rotations", at), bake_values).max() < 1e-6


def test_rewriting_replaces_the_clip_folder_and_bad_options_fail_first(tmp_path, rng, capsys):
    keys = _smooth_keys(rng, 5, 3)
    src = write_animation(tmp_path / "in.usda", keys, np.arange(5.0) * 10)
    out = tmp_path / "out.usdc"
    for frames in ("50", "30"):
        assert main(["resample", str(src), str(out), "--fps", "24", "--device", "cpu", "--clip-frames", frames,
                     "-q"]) == 0
    folders = [p for p in tmp_path.iterdir() if p.name.startswith("out.clips-")]
    assert len(folders) == 1 and len(list(folders[0].glob("*.usdc"))) == -(-41 // 30)
    assert main(["resample", str(src), str(tmp_path / "x.usdc"), "--fps", "24", "--clip-frames", "1"]) == 1
    assert "--clip-frames must be auto, 0 or a number of frames of at least 2" in capsys.readouterr().err
    assert main(["resample", str(src), str(tmp_path / "x.usdz"), "--fps", "24", "--clip-frames", "10"]) == 1
    assert "value clips cannot go into a .usdz package" in capsys.readouterr().err
    assert not (tmp_path / "x.usdc").exists() and not (tmp_path / "x.usdz").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith((".warpquat-", "x.clips-"))]


def test_auto_switches_to_clips_for_large_output(tmp_path, rng, monkeypatch):
    keys = _smooth_keys(rng, 4, 50)
    src = write_animation(tmp_path / "in.usda", keys, np.arange(4.0) * 24)
    anim_file = usd_io.read_animations(src)
    total = clips.resampled_bytes(anim_file, 24)
    assert total == 73 * 50 * 16  # 73 frames of 50 quatf
    assert clips.auto_clip_frames(anim_file, 24) == 0
    monkeypatch.setattr(clips, "AUTO_CLIP_BYTES", total - 1)
    monkeypatch.setattr(clips, "CLIP_BYTES", 20 * 50 * 16)
    assert clips.auto_clip_frames(anim_file, 24) == 20
    summary = pipeline.resample_and_write(anim_file, tmp_path / "out.usda", fps=24, device="cpu")
    assert summary["clips"] == 4 and summary["samples"] == 73 * 50


@pytest.mark.skipif(sys.platform != "linux", reason="peak memory from /proc")
def test_memory_stays_bounded_by_a_clip(tmp_path):
    """The same rig written in clips of 200 frames and as one layer: 2,000 joints x 3,000
    frames (96 MB of rotations); the clipped run's peak memory grows far less."""
    script = tmp_path / "make.py"
    script.write_text(
        "import sys, numpy as np\n"
        "sys.path.insert(0, sys.argv[2])\n"
        "from tests.usd_helpers import write_animation\n"
        "rng = np.random.default_rng(3)\n"
        "q = rng.normal(size=(11, 2000, 4)); q /= np.linalg.norm(q, axis=-1, keepdims=True)\n"
        "write_animation(sys.argv[1], q, np.arange(11.0) * 60, extra=False)\n")
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    src = tmp_path / "rig.usdc"
    subprocess.run([sys.executable, str(script), str(src), root], check=True)
    small = tmp_path / "small.usda"
    write_animation(small, random_unit_quats(np.random.default_rng(0), (3, 2)), [0.0, 1.0, 2.0], extra=False)
    peaks = {}
    for frames in ("200", "0"):
        # a warm-up run loads (or compiles) the kernels; then the peak-RSS mark is reset
        code = (
            "import sys; from usd_io.cli import main; "
            f"main(['resample', {str(small)!r}, {str(tmp_path / 'w.usda')!r}, "
            "'--fps', '24', '--device', 'cpu', '-q']); "
            "open('/proc/self/clear_refs', 'w').write('5'); "
            f"rc = main(['resample', {str(src)!r}, {str(tmp_path / ('o' + frames + '.usdc'))!r}, '--fps', '120', "
            f"'--device', 'cpu', '--clip-frames', {frames!r}, '-q']); "
            "print([l for l in open('/proc/self/status') if l.startswith('VmHWM')][0].split()[1]); sys.exit(rc)"
        )
        done = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True, cwd=root)
        peaks[frames] = int(done.stdout.split()[-1]) * 1024
    rotations = 3001 * 2000 * 16
    assert peaks["0"] - peaks["200"] > rotations  # one layer holds every sample (and a copy); clips do not


@pytest.mark.parametrize("name", ["CesiumMan.usdz", "skeleton_66_joints.usda"])
def test_shared_files_in_clips_resolve_like_one_layer(name, tmp_path):
    """Real files (a .usdz package in, .usdc out; uneven keys): clips of 7 frames."""
    from .conftest import shared_file

    src = shared_file("usd", name)
    one, clipped = tmp_path / "one.usdc", tmp_path / "clipped.usdc"
    assert main(["resample", str(src), str(one), "--fps", "60", "--device", "cpu", "--clip-frames", "0", "-q"]) == 0
    assert main(["resample", str(src), str(clipped), "--fps", "60", "--device", "cpu", "--clip-frames", "7", "-q"]) == 0
    stage = Usd.Stage.Open(str(one))
    anims = [p for p in stage.Traverse() if p.GetTypeName() == "SkelAnimation"]
    assert anims
    for prim in anims:
        for attr in prim.GetAttributes():
            times = attr.GetTimeSamples()
            if len(times) < 2:
                continue
            between = (np.asarray(times[:-1]) + np.asarray(times[1:])) / 2
            for at in (times, between):
                np.testing.assert_array_equal(usd_values(clipped, prim.GetPath(), attr.GetName(), at),
                                              usd_values(one, prim.GetPath(), attr.GetName(), at))


def test_several_animations_with_their_own_times_in_clips(tmp_path, rng):
    specs = {"/A": (np.arange(6.0) * 20, 3), "/B": (np.array([5.0, 30.0, 31.0, 90.0]), 4)}
    src = write_crowd(tmp_path / "crowd.usda", specs, rng)
    one, clipped = tmp_path / "one.usda", tmp_path / "clipped.usda"
    for out, frames in ((one, "0"), (clipped, "25")):
        assert main(["resample", str(src), str(out), "--fps", "60", "--method", "bezier", "--device", "cpu",
                     "--clip-frames", frames, "-q"]) == 0
    for path, (times, _) in specs.items():
        at = np.linspace(times[0] - 1, times[-1] + 1, 777)
        np.testing.assert_array_equal(
            usd_values(clipped, path, "rotations", at), usd_values(one, path, "rotations", at)
        )
    folder = next(p for p in tmp_path.iterdir() if p.name.startswith("clipped.clips-"))
    assert {p.name[:3] for p in folder.glob("*.usdc")} == {"000", "001"}


def _clip_samples(folder):
    """{clip name: {attribute path: [(time, bytes of the value)]}} of every clip layer."""
    from pxr import Sdf

    out = {}
    for path in sorted(folder.glob("*.usdc")):
        layer = Sdf.Layer.FindOrOpen(str(path))
        samples = {}
        for prop in ("rotations", "translations"):
            attr = Sdf.Path(PRIM).AppendProperty(prop)
            samples[prop] = [(t, np.asarray(layer.QueryTimeSample(attr, t)).tobytes())
                             for t in layer.ListTimeSamplesForPath(attr)]
        out[path.name] = samples
    return out


def test_clip_writer_processes_write_the_same_bits(tmp_path, rng):
    keys = _smooth_keys(rng, 17, 5)
    key_times = np.cumsum(rng.uniform(5.0, 15.0, 17))
    src = write_animation(tmp_path / "in.usda", keys, key_times, translations=rng.normal(size=(17, 5, 3)),
                          translation_times=key_times)
    shm_before = set(os.listdir("/dev/shm")) if os.path.isdir("/dev/shm") else set()
    written = {}
    for jobs in ("1", "3"):
        out = tmp_path / f"out{jobs}.usda"
        assert main(["resample", str(src), str(out), "--fps", "60", "--device", "cpu", "--clip-frames", "40",
                     "--jobs", jobs, "-q"]) == 0
        written[jobs] = _clip_samples(next(tmp_path.glob(f"out{jobs}.clips-*")))
    assert len(written["1"]) > 4 and written["3"] == written["1"]
    assert all(len(s["rotations"]) == 41 for name, s in list(written["1"].items())[:-1])  # 40 and the seam
    if shm_before or os.path.isdir("/dev/shm"):
        assert set(os.listdir("/dev/shm")) == shm_before  # the slots are gone


def test_a_clip_writer_error_surfaces_and_the_slots_go(tmp_path):
    from usd_io.clip_writers import ClipWriterPool

    (tmp_path / "a_file").write_text("not a folder")
    # USD's error (not picklable) comes back as the OSError that atomic_output turns into one line
    with pytest.raises(OSError, match="USD could not write the clip layer") as caught:
        with ClipWriterPool(2, 1 << 12) as pool:
            folder = pool._folder  # where the slots live
            slot = pool.take()
            slot.array("rotations", (3, 2, 4), np.float32)[...] = [0, 0, 0, 1]
            pool.submit(slot, tmp_path / "a_file" / "a.usdc", PRIM, {"rotations": "quatf[]"}, np.arange(3.0), None)
            pool.drain()
    assert caught.value.filename.endswith("a.usdc")
    assert not os.path.exists(folder)
    with pytest.raises(ValueError, match="jobs must be an integer of at least 2"):
        ClipWriterPool(1, 10)


def test_a_signal_while_a_write_is_handed_to_a_worker_comes_once_the_hand_off_is_done(tmp_path):
    """Cut inside the executor's submit (where it spawns a worker), the writers lose track
    of a process they started, and a child's traceback or a shutdown that never ends
    follows: the signal is held until the write is handed over, then raised (and the
    workers all stop)."""
    import multiprocessing

    from usd_io import cli
    from usd_io.clip_writers import ClipWriterPool

    handed = []
    previous = signal.signal(signal.SIGTERM, cli._raise_terminated)
    try:
        with pytest.raises(cli.Terminated):
            with ClipWriterPool(2, 1 << 12) as pool:
                executor_submit = pool._executor.submit

                def submit_cut_by_a_signal(*args, **kwargs):
                    os.kill(os.getpid(), signal.SIGTERM)  # arrives inside the executor's own code
                    handed.append(executor_submit(*args, **kwargs))

                pool._executor.submit = submit_cut_by_a_signal
                slot = pool.take()
                slot.array("rotations", (3, 2, 4), np.float32)[...] = [0, 0, 0, 1]
                pool.submit(slot, tmp_path / "a.usdc", PRIM, {"rotations": "quatf[]"}, np.arange(3.0), None)
    finally:
        signal.signal(signal.SIGTERM, previous)
    assert len(handed) == 1  # the hand-off ran whole before the signal was raised
    assert multiprocessing.active_children() == []


def test_a_signal_while_waiting_for_a_write_leaves_no_lock_held_and_the_pool_stops(tmp_path):
    """A signal raised inside a Future's own locking (done(), result()) left its lock held:
    the executor's thread then waited on it for ever, and so did the writers' shutdown: a
    command signalled mid-write never exited. The writers wait with the signals held, in
    slices, and raise the signal between them."""
    from usd_io import cli
    from usd_io.clip_writers import ClipWriterPool

    previous = signal.signal(signal.SIGTERM, cli._raise_terminated)
    leaked = None
    try:
        with pytest.raises(cli.Terminated):
            with ClipWriterPool(2, 1 << 12) as pool:
                slot = pool.take()
                slot.array("rotations", (3, 2, 4), np.float32)[...] = [0, 0, 0, 1]
                pool.submit(slot, tmp_path / "a.usdc", PRIM, {"rotations": "quatf[]"}, np.arange(3.0), None)
                future = pool._pending[0][0]
                cut = future._condition = CutAfterAcquire(future._condition)
                try:
                    pool.drain()
                finally:
                    leaked = held_by_another_thread(cut.condition)
                    if leaked:  # let the writers shut down: the assertion below fails
                        cut.condition.release()
    finally:
        signal.signal(signal.SIGTERM, previous)
    assert cut.fired and leaked is False


def test_auto_jobs_take_the_cores_and_only_as_many_writers_as_memory_holds(tmp_path, rng, monkeypatch):
    from usd_io import pipeline

    keys = _smooth_keys(rng, 4, 50)
    src = write_animation(tmp_path / "in.usda", keys, np.arange(4.0) * 24)
    anim_file = usd_io.read_animations(src)
    out = tmp_path / "out.usdc"
    clip = 50 * 16 * 11  # a clip of 10 frames and its seam, 50 quatf a frame
    monkeypatch.setattr(pipeline, "available_cores", lambda: 4)
    monkeypatch.setattr(pipeline, "available_memory", lambda: None)
    plan = pipeline.plan_write(anim_file, out, fps=24, clip_frames=10, jobs="auto")
    assert (plan.clip_frames, plan.writers, plan.memory_bytes) == (10, 4, 9 * clip)  # 4 layers, 5 slots
    assert "value clips of 10 frames, 4 writers" in plan.describe()
    monkeypatch.setattr(pipeline, "available_memory", lambda: 6 * clip)
    assert pipeline.plan_write(anim_file, out, fps=24, clip_frames=10, jobs="auto").writers == 2
    plan = pipeline.plan_write(anim_file, out, fps=24, clip_frames=10, jobs=3)  # as asked: check_fits refuses it
    assert plan.writers == 3 and plan.memory_bytes == 7 * clip
    with pytest.raises(usd_io.OutputError, match="fewer jobs"):
        pipeline.check_fits(plan, out)
    monkeypatch.setattr(pipeline, "available_memory", lambda: None)
    assert pipeline.plan_write(anim_file, out, fps=24, clip_frames=0, jobs="auto").writers == 1  # one layer
    assert pipeline.plan_write(anim_file, out, fps=24, clip_frames=70, jobs="auto").writers == 2  # two clips
    with pytest.raises(ValueError, match="jobs must be auto or a positive integer; got 0"):
        pipeline.plan_write(anim_file, out, fps=24, clip_frames=10, jobs=0)


def test_no_room_for_the_writers_shared_memory_is_one_line_and_leaves_nothing(tmp_path, rng, monkeypatch, capsys):
    from usd_io import clip_writers

    keys = _smooth_keys(rng, 5, 3)
    src = write_animation(tmp_path / "in.usda", keys, np.arange(5.0) * 10)
    out = tmp_path / "out.usdc"
    slots = tmp_path / "shm"
    slots.mkdir()
    monkeypatch.setattr(clip_writers, "SLOT_FOLDERS", (str(slots),))
    monkeypatch.setattr(clip_writers, "_free_bytes", lambda folder: 1000)  # a small /dev/shm
    assert main(["resample", str(src), str(out), "--fps", "24", "--device", "cpu", "--clip-frames", "10",
                 "--jobs", "2", "-q"]) == 1
    err = capsys.readouterr().err
    assert f"{slots} has 0 MiB free" in err and "use a smaller --jobs, or --jobs 1" in err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not out.exists() and not list(slots.iterdir())
    assert not [p for p in tmp_path.iterdir() if p.name.startswith((".warpquat-", "out.clips-"))]
    # --jobs 1 needs no shared memory
    assert main(["resample", str(src), str(out), "--fps", "24", "--device", "cpu", "--clip-frames", "10",
                 "--jobs", "1", "-q"]) == 0


def test_signals_held_leave_an_ignored_signal_ignored():
    """A batch starts its Dask workers with Ctrl-C ignored, a disposition they inherit (a
    terminal's SIGINT reaches the whole group, and the command alone stops them): holding
    the signals over that start must not install a handler in place of SIG_IGN."""
    from usd_io.interrupts import signals_held

    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        with signals_held():
            assert signal.getsignal(signal.SIGINT) == signal.SIG_IGN
            assert callable(signal.getsignal(signal.SIGTERM))  # held: recorded, delivered after
        assert signal.getsignal(signal.SIGINT) == signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, previous)
