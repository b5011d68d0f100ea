"""CUDA: the calls users make with NumPy in and device="cuda" give the CPU's samples, checked
against the float64 reference; arrays of another device are refused, never launched on.
Skipped where Warp finds no CUDA device (run them on a machine with a GPU)."""

import subprocess
import sys

import numpy as np
import pytest
import warp as wp

import warpquat as wq
from usd_io.warp_setup import KEEP_FREED_SHARE
from warpquat import reference as R

from .test_oneshot import walk

pytestmark = pytest.mark.skipif(not wp.is_cuda_available(), reason="no CUDA device")


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("method", wq.METHODS)
def test_a_one_shot_call_from_numpy_on_cuda_gives_the_cpus_samples(rng, method, dtype):
    # the one-shot paths: every key read (dense), a few read (sparse: the keys read copied),
    # samples on keys (copies) and outside the key range
    keys = walk(rng, 300, 20).astype(dtype)
    key_times = np.cumsum(rng.uniform(0.5, 1.5, 300))
    cases = {
        "dense": np.linspace(key_times[0] - 1, key_times[-1] + 1, 3000),
        "sparse, between keys": np.arange(key_times[0], key_times[-1], 4.95),
        "on keys": key_times[::5],
    }
    tolerance = 2e-6 if dtype == np.float32 else 1e-12
    for name, times in cases.items():
        got = wq.sample(keys, key_times, times, method=method, device="cuda")
        on_cpu = wq.sample(keys, key_times, times, method=method, device="cpu")
        assert got.dtype == on_cpu.dtype and got.shape == on_cpu.shape, name
        ref = R.sample(keys.astype(np.float64), key_times, wq.snap_times(times, key_times), method=method)
        if method == "lerp":
            assert np.abs(got - on_cpu).max() <= tolerance, name
            assert np.abs(got - ref).max() <= tolerance, name
        else:
            scale = 5 if method == "bezier" else 1
            assert R.rotation_angle(got, on_cpu).max() <= scale * tolerance, name
            assert R.rotation_angle(got, ref).max() <= scale * tolerance, name


def test_a_cuda_sampler_refuses_times_and_output_on_the_cpu(rng):
    keys = walk(rng, 10, 3)
    sampler = wq.Sampler(keys, np.arange(10.0), device="cuda")
    on_cpu = wp.array(np.linspace(0, 9, 50), dtype=wp.float64, device="cpu")
    with pytest.raises(ValueError, match="sample_times must be on the sampler's device cuda:0; got cpu"):
        sampler.sample_device(on_cpu)
    out = wp.empty((50, 3), dtype=wp.quatf, device="cpu")
    with pytest.raises(ValueError, match="out must be on the sampler's device"):
        sampler.sample_device(on_cpu.to("cuda"), out)


def test_the_command_lines_warp_set_up_keeps_freed_device_memory_and_the_library_sets_nothing():
    # each in a process of its own: the setting is the process's
    probe = """
import sys, warp as wp
wp.config.quiet = True
if sys.argv[1] == "cli":
    from usd_io.warp_setup import init_warp
    init_warp()
else:
    import warpquat
    wp.init()
d = wp.get_device("cuda:0")
print(wp.get_mempool_release_threshold(d), d.total_memory)
"""
    def threshold(kind):
        out = subprocess.run([sys.executable, "-c", probe, kind], capture_output=True, text=True, check=True)
        return [int(v) for v in out.stdout.split()[-2:]]

    kept, total = threshold("cli")
    assert kept == int(KEEP_FREED_SHARE * total)
    assert threshold("library")[0] == 0  # CUDA's default: the library changes no global setting


@pytest.mark.parametrize("reads_leg", [True, False])
def test_a_cuda_one_shot_bezier_without_its_longest_leg_takes_cudas_inner_levels_with_one_readback(
        rng, reads_leg, monkeypatch):
    # plan.CUDA_ONE_SHOT_READS_LONGEST_LEG False: the exact Bezier's one-shot on device arrays
    # over its tables waits on the device once (its checks, after its launch), not first for
    # its longest leg; its inner levels are then CUDA_ARC_BEZIER_INNER, the samples those of
    # a Sampler asked for that plan
    from warpquat import plan as wq_plan

    monkeypatch.setattr(wq_plan, "CUDA_ONE_SHOT_READS_LONGEST_LEG", reads_leg)
    monkeypatch.setattr(wq_plan, "CUDA_ONE_SHOT_WINDOW", False)  # the tables' one-shot (the window reads no leg)
    keys = walk(rng, 400, 16).astype(np.float32)
    key_times = np.cumsum(rng.uniform(0.5, 1.5, 400))
    times = np.linspace(key_times[0], key_times[-1], 4000)
    on_device = [wp.array(keys, dtype=wp.quatf, device="cuda"), wp.array(key_times, dtype=wp.float64, device="cuda"),
                 wp.array(times, dtype=wp.float64, device="cuda")]
    reads = []
    numpy_of = wp.array.numpy
    monkeypatch.setattr(wp.array, "numpy", lambda self: reads.append(self.shape) or numpy_of(self))
    got = wq.sample(*on_device, method="bezier", bezier_evaluation="exact", slerp_form="arc")
    assert len(reads) == (2 if reads_leg else 1), reads
    monkeypatch.setattr(wp.array, "numpy", numpy_of)
    sampler = wq.Sampler(*on_device[:2], method="bezier", bezier_evaluation="exact", slerp_form="arc")
    plan = sampler.plan(times.size)
    if not reads_leg:
        plan = plan._replace(inner=wq_plan.CUDA_ARC_BEZIER_INNER)
    snapped = wp.array(wq.snap_times(times, key_times), dtype=wp.float64, device="cuda")
    want = sampler.sample_device(snapped, plan=plan, snapped=True).numpy()
    assert np.array_equal(got.numpy(), want)
    ref = R.sample(keys.astype(np.float64), key_times, wq.snap_times(times, key_times), method="bezier")
    assert R.rotation_angle(got.numpy(), ref).max() < 2e-6


@pytest.mark.parametrize("kind", ["walk", "off unit length"])
def test_a_cuda_one_shot_bezier_makes_its_curve_once_a_segment_with_one_readback_and_checks_keys_where_read(
        rng, kind, monkeypatch):
    # plan.CUDA_ONE_SHOT_WINDOW: the exact arc Bezier's one-shot on device arrays builds no
    # table, checks its keys where its kernel reads them and reads back once; its samples are
    # those of a Sampler over its tables (the same curve, up to the sign of their alignment
    # and float rounding), within the float64 reference's bound; a NaN key read is named
    from warpquat import plan as wq_plan

    monkeypatch.setattr(wq_plan, "CUDA_ONE_SHOT_READS_LONGEST_LEG", False)
    keys = walk(rng, 400, 16).astype(np.float32)
    if kind == "off unit length":
        keys *= rng.choice([1.0, 0.25, 3.0], size=(400, 16, 1)).astype(np.float32)
    key_times = np.cumsum(rng.uniform(0.5, 1.5, 400))
    times = np.linspace(key_times[0] - 1, key_times[-1] + 1, 4000)
    device_arrays = [wp.array(keys, dtype=wp.quatf, device="cuda"),
                     wp.array(key_times, dtype=wp.float64, device="cuda"),
                     wp.array(times, dtype=wp.float64, device="cuda")]
    reads = []
    numpy_of = wp.array.numpy
    monkeypatch.setattr(wp.array, "numpy", lambda self: reads.append(self.shape) or numpy_of(self))
    got = wq.sample(*device_arrays, method="bezier", bezier_evaluation="exact", slerp_form="arc")
    assert len(reads) == 1, reads  # the checks'
    monkeypatch.setattr(wp.array, "numpy", numpy_of)
    got = got.numpy()
    tables = wq.Sampler(*device_arrays[:2], method="bezier", bezier_evaluation="exact", slerp_form="arc")
    plan = tables.plan(times.size)
    assert plan.handles == "tables"
    snapped = wq.snap_times(times, key_times)
    want = tables.sample_device(wp.array(snapped, dtype=wp.float64, device="cuda"),
                                plan=plan._replace(inner=wq_plan.CUDA_ARC_BEZIER_INNER), snapped=True).numpy()
    assert R.rotation_angle(got, want).max() < 1e-6
    assert R.rotation_angle(got, R.sample(keys.astype(np.float64), key_times, snapped, method="bezier")).max() < 2e-6
    keys[123, 5] = np.nan
    with pytest.raises(ValueError, match=r"keys\[123, 5\] must be a finite quaternion"):
        wq.sample(wp.array(keys, dtype=wp.quatf, device="cuda"), *device_arrays[1:], method="bezier",
                  bezier_evaluation="exact", slerp_form="arc")
