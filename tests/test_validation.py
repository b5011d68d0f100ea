"""Bad input raises ValueError saying what was expected and what was got."""

import numpy as np
import pytest
import warp as wp

import warpquat as wq
from warpquat import reference as R

from .conftest import random_unit_quats


@pytest.fixture
def good(rng):
    return random_unit_quats(rng, (4, 3)), np.array([0.0, 1.0, 2.5, 3.0])


def test_wrong_shapes(good):
    keys, kt = good
    with pytest.raises(ValueError, match=r"keys must have shape \(K, J, 4\).*got shape \(4, 3, 3\)"):
        wq.sample(keys[..., :3], kt, [0.5])
    with pytest.raises(ValueError, match=r"keys must have shape \(K, J, 4\).*got shape \(4, 4\)"):
        wq.sample(keys[:, 0], kt, [0.5])
    with pytest.raises(ValueError, match=r"key_times must have one entry per key \(4\); got 3"):
        wq.sample(keys, kt[:3], [0.5])
    with pytest.raises(ValueError, match=r"sample_times must be one-dimensional; got shape \(2, 2\)"):
        wq.sample(keys, kt, np.zeros((2, 2)))
    with pytest.raises(ValueError, match=r"key_times must be one-dimensional"):
        wq.sample(keys, kt[:, None], [0.5])


def test_no_keys():
    with pytest.raises(ValueError, match=r"at least one key; got shape \(0, J, 4\)"):
        wq.sample(np.zeros((0, 3, 4)), [], [0.5])


def test_key_times_not_strictly_increasing(good):
    keys, _ = good
    with pytest.raises(ValueError, match=r"strictly increasing; got key_times\[2\] = 1.0 after key_times\[1\] = 1.0"):
        wq.sample(keys, [0.0, 1.0, 1.0, 2.0], [0.5])
    with pytest.raises(ValueError, match=r"key_times\[3\] = 0.5 after key_times\[2\] = 2.0"):
        wq.sample(keys, [0.0, 1.0, 2.0, 0.5], [0.5])


def test_nan_inf_and_zero_keys_name_key_and_joint(good):
    keys, kt = good
    for bad_value, word in ((np.nan, "finite"), (np.inf, "finite")):
        k = keys.copy()
        k[2, 1, 0] = bad_value
        with pytest.raises(ValueError, match=rf"keys\[2, 1\] must be a {word} quaternion.*got \((nan|inf), "):
            wq.sample(k, kt, [1.5])  # the segment from key 1 to key 2
    k = keys.copy()
    k[3, 2] = 0.0
    with pytest.raises(ValueError, match=r"keys\[3, 2\] must be a non-zero quaternion.*got \(0, 0, 0, 0\)"):
        wq.sample(k, kt, [0.5, 3.0])  # a copy of key 3


def test_non_finite_times(good):
    keys, kt = good
    with pytest.raises(ValueError, match=r"key_times\[1\] must be finite; got nan"):
        wq.sample(keys, [0.0, np.nan, 2.0, 3.0], [0.5])
    with pytest.raises(ValueError, match=r"sample_times\[2\] must be finite; got inf"):
        wq.sample(keys, kt, [0.5, 1.0, np.inf])


def test_bad_options(good):
    keys, kt = good
    with pytest.raises(ValueError, match=r"method must be one of held, lerp, nlerp, slerp, bezier; got 'cubic'"):
        wq.sample(keys, kt, [0.5], method="cubic")
    with pytest.raises(ValueError, match=r"handle_fraction must be a number in \(0, 1\]; got 2"):
        wq.sample(keys, kt, [0.5], method="bezier", handle_fraction=2)
    with pytest.raises(ValueError, match=r"unknown device 'tpu'"):
        wq.sample(keys, kt, [0.5], device="tpu")
    with pytest.raises(TypeError, match="real numbers"):
        wq.sample(keys.astype(complex), kt, [0.5])


def test_slightly_non_unit_keys_are_normalised(rng, good):
    keys, kt = good
    scaled = keys * rng.uniform(0.999, 1.001, size=(4, 3, 1))
    times = rng.uniform(0, 3, 100)
    out = wq.sample(scaled, kt, times, device="cpu")
    np.testing.assert_allclose(np.linalg.norm(out, axis=-1), 1, atol=1e-12)
    assert R.rotation_angle(out, wq.sample(keys, kt, times, device="cpu")).max() < 1e-12


def test_wp_array_in_gives_wp_array_out_on_same_device(rng, good):
    keys, kt = good
    times = rng.uniform(-1, 4, 50)
    for dtype, qtype in ((np.float32, wp.quatf), (np.float64, wp.quatd)):
        wk = wp.array(keys.astype(dtype), dtype=qtype, device="cpu")
        out = wq.sample(
            wk,
            wp.array(kt, dtype=wp.float64, device="cpu"),
            wp.array(times, dtype=wp.float64, device="cpu"),
            method="bezier",
        )
        assert isinstance(out, wp.array) and out.dtype == qtype and out.device == wk.device and out.shape == (50, 3)
        expected = wq.sample(keys.astype(dtype), kt, times, method="bezier", device="cpu")
        assert R.rotation_angle(out.numpy(), expected).max() < (1e-6 if dtype == np.float32 else 1e-14)
    # float32 wp time arrays are accepted; numpy times with wp keys too
    wk = wp.array(keys, dtype=wp.quatd, device="cpu")
    out = wq.sample(wk, wp.array(kt.astype(np.float32), dtype=wp.float32, device="cpu"), times)
    assert isinstance(out, wp.array)


DEVICES = ["cpu", pytest.param("cuda", marks=pytest.mark.skipif(not wp.is_cuda_available(), reason="no CUDA device"))]


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("method", wq.METHODS)
def test_a_one_shot_call_on_device_arrays_reads_its_checks_back_once_after_its_launch(rng, good, method, device,
                                                                                    monkeypatch):
    # keys, key times and sample times checked on the device and read back together, after the
    # sampling launch (one wait: on CUDA the host's set-up runs while the device works); the
    # float32 Bezier reads its longest control leg before (its plan's inner levels)
    from warpquat.plan import CUDA_ONE_SHOT_READS_LONGEST_LEG

    keys, kt = good
    times = rng.uniform(-1, 4, 50)
    reads, launched = [], []
    numpy_of, launch = wp.array.numpy, wp.launch
    monkeypatch.setattr(wp.array, "numpy", lambda self: reads.append(self.shape) or numpy_of(self))
    monkeypatch.setattr(wp, "launch", lambda kernel, *a, **k: launched.append(kernel.key) or launch(kernel, *a, **k))
    for dtype, qtype in ((np.float32, wp.quatf), (np.float64, wp.quatd)):
        on_device = [wp.array(keys.astype(dtype), dtype=qtype, device=device),
                     wp.array(kt, dtype=wp.float64, device=device), wp.array(times, dtype=wp.float64, device=device)]
        launched.clear()
        reads.clear()
        out = wq.sample(*on_device, method=method)
        # the float32 Bezier's longest leg: read where its plan asks for it (on CUDA a one-shot
        # takes the full inner levels without it, plan.CUDA_ONE_SHOT_READS_LONGEST_LEG)
        leg_read = method == "bezier" and dtype == np.float32 and (device == "cpu" or CUDA_ONE_SHOT_READS_LONGEST_LEG)
        assert len(reads) == (2 if leg_read else 1), reads
        # the key times' and sample times' checks in the launch that snaps them
        assert [k for k in launched if "times" in k or "snap" in k] == ["check_and_snap"], launched
        sampler = wq.Sampler(*on_device[:2], method=method)
        reads.clear()
        launched.clear()
        sampler(on_device[2])  # a built sampler's call on device times: checked in the launch that snaps them
        assert len(reads) == (2 if method == "bezier" and dtype == np.float32 else 1), reads  # and its longest leg
        assert [k for k in launched if "times" in k or "snap" in k] == ["check_and_snap"], launched
        expected = wq.sample(keys.astype(dtype), kt, times, method=method, device="cpu")
        assert R.rotation_angle(numpy_of(out), expected).max() < (2e-6 if dtype == np.float32 else 1e-12)


@pytest.mark.parametrize("device", DEVICES)
def test_checks_read_back_together_raise_in_the_order_of_the_arguments(good, device):
    # the first bad argument is named, as where each check raised at once: keys, then key
    # times, then sample times; a call with bad input launched on them and the next call works
    # (the bad key is one the samples read: a one-shot call checks those alone)
    keys, kt = good
    bad_keys = keys.copy()
    bad_keys[1, 1] = np.nan
    bad_key_times = np.array([0.0, 1.0, 1.0, 3.0])
    bad_times = np.array([0.5, np.inf])
    cases = [((bad_keys, bad_key_times, bad_times), r"keys\[1, 1\] must be a finite quaternion"),
             ((keys, bad_key_times, bad_times), r"key_times\[2\] = 1.0 after key_times\[1\] = 1.0"),
             ((keys, kt, bad_times), r"sample_times\[1\] must be finite")]
    for method in ("slerp", "bezier"):
        for (k, t, s), message in cases:
            arrays = (wp.array(k, dtype=wp.quatd, device=device), wp.array(t, dtype=wp.float64, device=device),
                      wp.array(s, dtype=wp.float64, device=device))
            with pytest.raises(ValueError, match=message):
                wq.sample(*arrays, method=method)
            with pytest.raises(ValueError, match=message):
                wq.Sampler(*arrays[:2], method=method)(arrays[2])
            with pytest.raises(ValueError, match=message):  # host times, checked on the host, in their turn
                wq.sample(arrays[0], t, s, method=method)
        good_call = wq.sample(wp.array(keys, dtype=wp.quatd, device=device), wp.array(kt, device=device),
                              wp.array([0.5, 2.5], dtype=wp.float64, device=device), method=method)
        expected = wq.sample(keys, kt, [0.5, 2.5], method=method, device="cpu")
        assert R.rotation_angle(good_call.numpy(), expected).max() < 1e-12


@pytest.mark.parametrize("device", DEVICES)
def test_a_one_shot_slerp_makes_its_keys_unit_in_its_arc_tables_pass_with_a_samplers_bits(rng, device, monkeypatch):
    # device arrays, float32, dense (the arc form): the arc tables' builder makes the keys unit
    # in its own pass (no normalize_keys launch); the samples are a Sampler's, whose keys were
    # made unit first, bit for bit, and a bad key is named as a Sampler names it
    keys = (random_unit_quats(rng, (40, 5)) * rng.uniform(0.5, 2.0, (40, 5, 1))).astype(np.float32)
    keys[::3] /= np.linalg.norm(keys[::3], axis=-1, keepdims=True)  # some unit as stored
    key_times = np.cumsum(rng.uniform(0.5, 1.5, 40))
    times = np.linspace(key_times[0] - 1, key_times[-1] + 1, 2000)  # 10,000 samples: over SMALL_ONE_SHOT
    on_device = [wp.array(keys, dtype=wp.quatf, device=device), wp.array(key_times, dtype=wp.float64, device=device),
                 wp.array(times, dtype=wp.float64, device=device)]
    launched = []
    launch = wp.launch
    monkeypatch.setattr(wp, "launch", lambda kernel, *a, **k: launched.append(kernel.key) or launch(kernel, *a, **k))
    form = {"slerp_form": "arc"}  # CUDA's "auto" one-shot takes the polynomial form (CUDA_ONE_SHOT_WHERE_READ)
    got = wq.sample(*on_device, **form).numpy()
    assert any(k.endswith("_slerp_arcs_unit") for k in launched) and "normalize_keys" not in launched, launched
    monkeypatch.setattr(wp, "launch", launch)
    sampler = wq.Sampler(*on_device[:2], **form)
    assert sampler.plan(times.size, single_use=True).form == "arc"
    np.testing.assert_array_equal(got, sampler(on_device[2]).numpy())
    keys[7, 3] = [0, 0, 0, 0]
    with pytest.raises(ValueError, match=r"keys\[7, 3\] must be a non-zero quaternion"):
        wq.sample(wp.array(keys, dtype=wp.quatf, device=device), *on_device[1:], **form)


@pytest.mark.skipif(not wp.is_cuda_available(), reason="no CUDA device")
def test_a_cuda_one_shot_slerp_checks_its_keys_where_read_with_the_polynomial_samplers_bits(rng):
    keys = (random_unit_quats(rng, (40, 5)) * rng.uniform(0.5, 2.0, (40, 5, 1))).astype(np.float32)
    key_times = np.cumsum(rng.uniform(0.5, 1.5, 40))
    times = np.linspace(key_times[0] - 1, key_times[-1] + 1, 2000)
    on_device = [wp.array(keys, dtype=wp.quatf, device="cuda"), wp.array(key_times, dtype=wp.float64, device="cuda"),
                 wp.array(times, dtype=wp.float64, device="cuda")]
    got = wq.sample(*on_device).numpy()
    expected = wq.Sampler(*on_device[:2], slerp_form="polynomial")(on_device[2]).numpy()
    np.testing.assert_array_equal(got, expected)
    keys[7, 3] = np.inf
    with pytest.raises(ValueError, match=r"keys\[7, 3\] must be a finite quaternion"):
        wq.sample(wp.array(keys, dtype=wp.quatf, device="cuda"), *on_device[1:])


def test_the_segment_loop_checking_keys_where_read_gives_the_prepared_keys_polynomial_bits(rng):
    # CUDA's one-shot slerp (plan_sampling's CUDA_ONE_SHOT_WHERE_READ), run here on the CPU:
    # the segment loop over keys as given, each made unit where it is read, gives the bits of
    # the same polynomial form over keys made unit first; a bad key read is named
    from warpquat.sampling import Sampler

    keys = (random_unit_quats(rng, (30, 4)) * rng.uniform(0.5, 2.0, (30, 4, 1))).astype(np.float32)
    key_times = np.cumsum(rng.uniform(0.5, 1.5, 30))
    times = wp.array(np.linspace(key_times[0] - 1, key_times[-1] + 1, 700), dtype=wp.float64, device="cpu")
    as_given = [wp.array(keys, dtype=wp.quatf, device="cpu"), wp.array(key_times, dtype=wp.float64, device="cpu")]
    one_shot = Sampler._unresolved(*as_given, keys_as_given=True, block=(32, 1))
    plan = one_shot.plan(700)._replace(form="polynomial", inner="full", key_check="where_read")
    got = one_shot.sample_device(times, plan=plan, snapped=False).numpy()
    one_shot._checks.resolve()
    prepared = Sampler(*as_given, block=(32, 1))
    expected = prepared.sample_device(times, plan=plan._replace(key_check="before")).numpy()
    np.testing.assert_array_equal(got, expected)
    keys[11, 2] = np.nan
    bad = Sampler._unresolved(wp.array(keys, dtype=wp.quatf, device="cpu"), as_given[1], keys_as_given=True,
                              block=(32, 1))
    bad.sample_device(times, plan=plan)
    with pytest.raises(ValueError, match=r"keys\[11, 2\] must be a finite quaternion"):
        bad._checks.resolve()


def test_wp_array_validation_names_indices(good):
    keys, kt = good
    k = keys.copy()
    k[1, 2, 3] = np.nan
    with pytest.raises(ValueError, match=r"keys\[1, 2\] must be a finite quaternion"):
        wq.sample(wp.array(k, dtype=wp.quatd, device="cpu"), kt, [0.5])
    k = keys.copy()
    k[0, 1] = 0
    with pytest.raises(ValueError, match=r"keys\[0, 1\] must be a non-zero quaternion"):
        wq.sample(wp.array(k, dtype=wp.quatd, device="cpu"), kt, [0.5])
    wk = wp.array(keys, dtype=wp.quatd, device="cpu")
    with pytest.raises(ValueError, match=r"key_times\[2\] = 0.5 after key_times\[1\] = 1.0"):
        wq.sample(wk, wp.array([0.0, 1.0, 0.5, 3.0], dtype=wp.float64, device="cpu"), [0.5])
    with pytest.raises(ValueError, match=r"sample_times\[1\] must be finite"):
        wq.sample(wk, kt, wp.array([0.0, np.nan], dtype=wp.float64, device="cpu"))
    with pytest.raises(TypeError, match=r"dtype wp.quatf or wp.quatd; got vec4f"):
        wq.sample(wp.array(keys.astype(np.float32), dtype=wp.vec4f, device="cpu"), kt, [0.5])


def test_check_keys_false_skips_validation_but_samples_the_same(rng, good):
    keys, kt = good
    times = rng.uniform(-1, 4, 80)
    checked = wq.Sampler(keys, kt, device="cpu")(times)
    unchecked = wq.Sampler(keys, kt, device="cpu", check_keys=False)(times)
    assert R.rotation_angle(checked, unchecked).max() < 1e-12
    bad = keys.copy()
    bad[0, 0] = np.nan
    wq.Sampler(bad, kt, device="cpu", check_keys=False)  # the caller's promise: no error raised
    with pytest.raises(ValueError):
        wq.Sampler(bad, kt, device="cpu")


def test_the_reader_normalises_exactly_the_keys_off_unit_in_float64(tmp_path):
    # norms spread across the tolerance (1e-6 on the norm), huge keys whose float32 squares
    # overflow, and unit ones: the reader rewrites a key iff its float64 norm is off 1 by
    # more than 1e-6, as the float64 rule alone decides
    import usd_io
    from usd_io.reader import NON_UNIT_TOLERANCE

    from .usd_helpers import write_animation

    rng = np.random.default_rng(5)
    q = rng.normal(size=(40, 50, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    scale = 1.0 + rng.uniform(-4e-6, 4e-6, size=(40, 50, 1))
    scale[:, :10] = 1.0 + np.linspace(-2.5e-6, 2.5e-6, 10)[None, :, None]  # the edge, both sides
    keys = (q * scale).astype(np.float32)
    keys[3, 7] = np.float32([1e20, -2e20, 3e19, 1e20])
    src = write_animation(tmp_path / "in.usda", keys, np.arange(40.0))
    got = usd_io.read_animations(src).animations[0].tracks["rotations"]
    wide = keys.astype(np.float64)
    norms = np.linalg.norm(wide, axis=-1)
    off = np.abs(norms - 1.0) > NON_UNIT_TOLERANCE
    expected = keys.copy()
    expected[off] = (wide[off] / norms[off][:, None]).astype(np.float32)
    assert 100 < off.sum() < 1900 and off[3, 7]
    np.testing.assert_array_equal(got.values, expected)
    assert got.non_unit == int(off.sum())
