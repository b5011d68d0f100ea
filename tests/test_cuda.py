"""CUDA: the calls users make with NumPy in and device="cuda" give the CPU's samples, checked
against the float64 reference; arrays of another device are refused, never launched on.
Skipped where Warp finds no CUDA device (run them on a machine with a GPU)."""

import numpy as np
import pytest
import warp as wp

import warpquat as wq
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
