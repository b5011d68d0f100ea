"""warpquat's SLERP and held against USD's own value resolution."""

import numpy as np
import pytest
from pxr import Gf, Sdf, Usd, Vt

import warpquat as wq
from warpquat import reference as R

from .conftest import SHARED_DATA, random_unit_quats, shared_file
from .usd_helpers import max_non_unit, normalized_copy, skel_animations

USD_FILES = ["CesiumMan.usdz", "RiggedFigure.usdz", "RiggedSimple.usdz", "bake_skinning_lbs.usda",
             "skel_skinning_uneven.usda", "skeleton_66_joints.usda", "skinned_arm.usda"]


def test_quaternion_layout_at_the_gf_boundary():
    """Gf.Quatf takes w first; Vt.QuatfArray memory is (x, y, z, w) like wp.quat."""
    arr = Vt.QuatfArray([Gf.Quatf(0.1, 0.2, 0.3, 0.4)])
    np.testing.assert_allclose(np.asarray(arr), [[0.2, 0.3, 0.4, 0.1]], rtol=1e-6)
    back = Vt.QuatfArray.FromNumpy(np.array([[0.2, 0.3, 0.4, 0.1]], dtype=np.float32))[0]
    assert back.GetReal() == pytest.approx(0.1) and tuple(back.GetImaginary()) == pytest.approx((0.2, 0.3, 0.4))


def in_memory_attr(keys, key_times):
    stage = Usd.Stage.CreateInMemory()
    attr = stage.DefinePrim("/A").CreateAttribute("rotations", Sdf.ValueTypeNames.QuatfArray)
    for k, t in enumerate(key_times):
        attr.Set(Vt.QuatfArray.FromNumpy(np.ascontiguousarray(keys[k], dtype=np.float32)), float(t))
    return stage, attr


def usd_get(attr, times):
    return np.stack([np.asarray(attr.Get(Usd.TimeCode(float(t))), dtype=np.float64) for t in times])


def test_slerp_and_held_match_usd_on_random_keys(rng):
    keys = random_unit_quats(rng, (12, 40), np.float32)
    keys[rng.random((12, 40)) < 0.3] *= -1  # sign flips: USD takes the shortest path too
    key_times = np.cumsum(rng.uniform(0.3, 4.0, size=12))
    times = np.concatenate([rng.uniform(key_times[0] - 3, key_times[-1] + 3, size=400), key_times])
    stage, attr = in_memory_attr(keys, key_times)
    ours = wq.sample(keys, key_times, times, method="slerp", device="cpu")
    assert R.rotation_angle(ours, usd_get(attr, times)).max() < 2e-6
    stage.SetInterpolationType(Usd.InterpolationTypeHeld)
    held = wq.sample(keys, key_times, times, method="held", device="cpu")
    assert R.rotation_angle(held, usd_get(attr, times)).max() < 1e-6


def test_linear_values_are_the_bits_usd_returns(rng):
    """float32 translations sampled linearly are USD's own Get between two keys, bit for
    bit (GfLerp: each product in double, rounded to float, then their float sum), from
    values near zero to a root a kilometre out, at uneven key times; and the same for
    float64 values, where USD's arithmetic is all double, float16 (half3 scales), where
    its products are float32 rounded to halves, and float[] scalars (blend shape weights),
    where the whole sum is double, rounded once."""
    values = (rng.normal(size=(15, 30, 3)) * np.logspace(-3, 5, 30)[None, :, None]).astype(np.float32)
    key_times = np.cumsum(rng.uniform(0.3, 4.0, size=15))
    times = rng.uniform(key_times[0], key_times[-1], size=500)
    scales = rng.uniform(0.2, 3.0, size=(15, 30, 3))
    for dtype, vt, type_name in ((np.float32, Vt.Vec3fArray, Sdf.ValueTypeNames.Float3Array),
                                 (np.float64, Vt.Vec3dArray, Sdf.ValueTypeNames.Double3Array),
                                 (np.float16, Vt.Vec3hArray, Sdf.ValueTypeNames.Half3Array)):
        if dtype == np.float16:
            values = scales
        stage = Usd.Stage.CreateInMemory()
        attr = stage.DefinePrim("/P").CreateAttribute("v", type_name)
        for t, v in zip(key_times, values.astype(dtype)):
            attr.Set(vt.FromNumpy(v), float(t))
        want = np.stack([np.asarray(attr.Get(float(t)), dtype=dtype) for t in times])
        got = wq.sample_values(values.astype(dtype), key_times, times, method="linear", device="cpu")
        assert got.dtype == dtype
        np.testing.assert_array_equal(got, want)
    # a float[] (blend shape weights): GfLerp on a scalar is all double, rounded once
    weights = rng.normal(size=(15, 40)).astype(np.float32) * 100
    stage = Usd.Stage.CreateInMemory()
    attr = stage.DefinePrim("/P").CreateAttribute("w", Sdf.ValueTypeNames.FloatArray)
    for t, v in zip(key_times, weights):
        attr.Set(Vt.FloatArray.FromNumpy(v), float(t))
    want = np.stack([np.asarray(attr.Get(float(t)), dtype=np.float32) for t in times])
    for shape in ((15, 40), (15, 40, 1)):  # as a (K, N) array or with its one channel
        got = wq.sample_values(weights.reshape(shape), key_times, times, method="linear", device="cpu")
        np.testing.assert_array_equal(got.reshape(want.shape), want)


def test_reduce_evaluates_rotations_with_usds_own_slerp(rng):
    """What reduce measures of kept rotations is the bits USD's Get returns: GfSlerp's own
    arithmetic (a float dot, acos in double rounded to float, that angle's float sine;
    keys under about 0.5 degrees apart mixed linearly and not normalised), on keys near
    and far apart, with sign flips, at uneven key times, on key times and outside their
    range. warpquat's own SLERP, exact in float64, differs from it by an ulp or more on
    about a third of these samples, which on a long chain is a share of the bound."""
    from warpquat._reduce_error import _interpolate
    from warpquat.values import rotations_as_usd, slerp_as_usd

    base = random_unit_quats(rng, (1, 60), np.float64)
    steps = rng.normal(size=(10, 60, 4)) * np.where(rng.random((10, 60, 1)) < 0.5, 0.002, 0.3)
    keys = R.normalize(base + np.cumsum(steps, axis=0)).astype(np.float32)
    keys[rng.random((10, 60)) < 0.3] *= -1
    key_times = np.cumsum(rng.uniform(0.3, 4.0, size=10))
    times = np.concatenate([rng.uniform(key_times[0] - 1, key_times[-1] + 1, size=300), key_times])
    stage, attr = in_memory_attr(keys, key_times)
    want = np.stack([np.asarray(attr.Get(float(t)), dtype=np.float32) for t in times])
    np.testing.assert_array_equal(rotations_as_usd(keys, key_times, times, device="cpu"), want)
    # fewer samples than keys: each sample's arc made where it is, not a table of them all
    np.testing.assert_array_equal(rotations_as_usd(keys, key_times, times[:7], device="cpu"), want[:7])
    assert rotations_as_usd(keys, key_times, times[:0], device="cpu").shape == (0, 60, 4)  # no samples
    np.testing.assert_array_equal(_interpolate("rotations", key_times, keys, times, wp_cpu()), want)
    i = np.clip(np.searchsorted(key_times, times, side="right") - 1, 0, key_times.size - 2)
    inside = (times > key_times[i]) & (times < key_times[i + 1])
    alpha = (times - key_times[i]) / (key_times[i + 1] - key_times[i])
    pairs = slerp_as_usd(keys[i][inside].reshape(-1, 4), keys[i + 1][inside].reshape(-1, 4),
                         np.repeat(alpha[inside], 60), device="cpu")
    np.testing.assert_array_equal(pairs.reshape(-1, 60, 4), want[inside])


def wp_cpu():
    import warp as wp

    return wp.get_device("cpu")


def test_resampled_half_scales_are_the_bits_usd_shows(tmp_path):
    """A resampled file's half3 scales, between the input's keys, are what USD's own Get
    gives for the input there, bit for bit (halves interpolated as USD does)."""
    from usd_io import cli

    from .test_reduce import with_animated_half_scales

    src = with_animated_half_scales(tmp_path / "scaled.usdc")
    dst = tmp_path / "out.usdc"
    assert cli.main(["resample", str(src), str(dst), "--fps", "100", "--device", "cpu", "-q"]) == 0
    got_stage, want_stage = Usd.Stage.Open(str(dst)), Usd.Stage.Open(str(src))  # held while their prims are used
    got_attr = got_stage.GetPrimAtPath("/Walk/Skeleton/Motion").GetAttribute("scales")
    want_attr = want_stage.GetPrimAtPath("/Walk/Skeleton/Motion").GetAttribute("scales")
    times = got_attr.GetTimeSamples()
    assert str(got_attr.GetTypeName()) == "half3[]" and len(times) > 200
    got = np.stack([np.asarray(got_attr.Get(t), dtype=np.float16) for t in times])
    want = np.stack([np.asarray(want_attr.Get(t), dtype=np.float16) for t in times])
    np.testing.assert_array_equal(got.view(np.uint16), want.view(np.uint16))


@pytest.mark.parametrize("name", USD_FILES)
def test_slerp_and_held_match_usd_on_shared_files(name, rng, tmp_path):
    """Within 2e-6 rad of what USD shows, on unit keys; warpquat normalises keys, USD's
    GfSlerp does not, so on the file as it is the bound grows by the keys' non-unit error."""
    original = shared_file("usd", name)
    eps = max_non_unit(original)
    for path, tol in ((normalized_copy(original, tmp_path / "unit.usdc"), 2e-6), (original, 2e-6 + 2 * eps)):
        check_file_against_usd(path, tol, rng)


def check_file_against_usd(path, tol, rng):
    stage, prims = skel_animations(path)
    assert prims
    for prim in prims:
        attr = prim.GetAttribute("rotations")
        key_times = np.array(attr.GetTimeSamples())
        keys = np.stack([np.asarray(attr.Get(t)) for t in key_times])
        times = np.concatenate([rng.uniform(key_times[0] - 2, key_times[-1] + 2, size=300), key_times])
        ours = wq.sample(keys, key_times, times, method="slerp", device="cpu")
        assert R.rotation_angle(ours, usd_get(attr, times)).max() < tol, prim.GetPath()
        stage.SetInterpolationType(Usd.InterpolationTypeHeld)
        held = wq.sample(keys, key_times, times, method="held", device="cpu")
        assert R.rotation_angle(held, usd_get(attr, times)).max() < 1e-6
        stage.SetInterpolationType(Usd.InterpolationTypeLinear)


def test_shared_files_are_all_listed():
    present = sorted(p.name for p in (SHARED_DATA / "usd").glob("*")) if (SHARED_DATA / "usd").exists() else USD_FILES
    assert present == sorted(USD_FILES)


@pytest.mark.parametrize("name", USD_FILES)
def test_the_reader_holds_what_usd_returns_at_every_key(name):
    """The reader stacks each attribute's time samples (float32 buffers joined, half3 scales
    widened): every value is USD's own Get at that time, bit for bit (but rotations off unit
    length, which it normalises and counts)."""
    import usd_io

    path = shared_file("usd", name)
    stage = Usd.Stage.Open(str(path))
    for anim in usd_io.read_animations(path).animations:
        prim = stage.GetPrimAtPath(anim.path)
        for track_name, track in anim.tracks.items():
            attr = prim.GetAttribute(track_name)
            want = np.stack([np.asarray(attr.Get(Usd.TimeCode(float(t))), dtype=np.float32) for t in track.times])
            got = track.values[..., 0] if want.ndim == 2 else track.values
            assert got.dtype == np.float32 and got.shape == want.shape, (track_name, got.shape, want.shape)
            if track_name == "rotations" and track.non_unit:
                unit = np.abs(np.linalg.norm(want.astype(np.float64), axis=-1) - 1) <= 1e-6
                assert np.array_equal(got[unit], want[unit]), track_name
            else:
                assert np.array_equal(got, want), track_name


def test_the_reader_reads_a_root_layers_own_samples_from_it_and_composed_ones_through_usd(rng, tmp_path,
                                                                                        monkeypatch):
    """Where an attribute's one opinion is time samples in the stage's root layer, the reader
    takes them from the layer (usd_io.reader.read_own_samples); where layers compose it (a
    sublayer with an offset and scale, a stronger layer's samples over a weaker one's) it
    asks USD, as where the root layer's samples at another path reach it through a reference
    with an offset. Either way each value is USD's own Get at the time USD lists, bit for bit."""
    import usd_io
    from usd_io import reader

    from .usd_helpers import write_animation

    keys = random_unit_quats(rng, (6, 3), np.float32)
    anim_file = write_animation(tmp_path / "anim.usda", keys, [0, 1, 2, 4, 8, 9], extra=False)
    shot = Sdf.Layer.CreateNew(str(tmp_path / "shot.usda"))
    shot.subLayerPaths.append("./anim.usda")
    shot.subLayerOffsets[0] = Sdf.LayerOffset(offset=10, scale=2)
    shot.Save()
    over = Sdf.Layer.CreateNew(str(tmp_path / "over.usda"))
    over.subLayerPaths.append("./anim.usda")
    over.Save()
    stage = Usd.Stage.Open(over)
    stage.GetPrimAtPath("/Root/Skel/Anim").GetAttribute("rotations").Set(
        Vt.QuatfArray.FromNumpy(keys[5]), 3.0)  # the stronger layer's one sample masks the weaker's
    over.Save()
    # the root layer's samples at another path, referenced with an offset (one spec, in the root layer)
    inner = Usd.Stage.CreateNew(str(tmp_path / "inner.usda"))
    inner.GetRootLayer().TransferContent(Sdf.Layer.FindOrOpen(str(anim_file)))
    Sdf.CopySpec(inner.GetRootLayer(), "/Root/Skel/Anim", inner.GetRootLayer(), "/Source")
    anim_spec = inner.GetRootLayer().GetPrimAtPath("/Root/Skel/Anim")
    anim_spec.RemoveProperty(anim_spec.attributes["rotations"])
    inner.GetPrimAtPath("/Root/Skel/Anim").GetReferences().AddInternalReference("/Source", Sdf.LayerOffset(offset=5))
    inner.GetRootLayer().Save()
    asked = []
    read_values = reader.read_values
    monkeypatch.setattr(reader, "read_values", lambda *args: asked.append(args[0].GetName()) or read_values(*args))
    for path, through_usd in ((anim_file, False), (tmp_path / "shot.usda", True), (tmp_path / "over.usda", True),
                              (tmp_path / "inner.usda", True)):
        asked.clear()
        track = usd_io.read_animations(path).animations[0].tracks["rotations"]
        assert bool(asked) == through_usd, (path.name, asked)
        composed = Usd.Stage.Open(str(path))
        attr = composed.GetPrimAtPath("/Root/Skel/Anim").GetAttribute("rotations")
        assert track.times.tolist() == attr.GetTimeSamples(), path.name
        want = np.stack([np.asarray(attr.Get(Usd.TimeCode(t)), dtype=np.float32) for t in track.times])
        assert np.array_equal(track.values, want), path.name
    for name, times in (("shot.usda", [10, 12, 14, 18, 26, 28]), ("inner.usda", [5, 6, 7, 9, 13, 14])):
        assert usd_io.read_animations(tmp_path / name).animations[0].tracks["rotations"].times.tolist() == times
