"""`warpquat resample` and usd_io end to end: what USD shows, nothing lost, bad input."""

import hashlib
import json
import shutil

import numpy as np
import pytest
from pxr import Sdf, Usd, UsdSkel

import usd_io
from usd_io import cli
from warpquat import reference as R

from .conftest import random_unit_quats, shared_file
from .test_usd_agreement import USD_FILES
from .usd_helpers import max_non_unit, normalized_copy, usd_values, write_animation, write_crowd


def run_cli(*args):
    return cli.main([str(a) for a in args])


def expected_times(stage, fps):
    """The documented rule, from USD's own view of the input's key range."""
    t0, t1 = np.inf, -np.inf
    for prim in stage.Traverse():
        if prim.IsA(UsdSkel.Animation):
            for name in usd_io.TRACKS:
                attr = prim.GetAttribute(name)
                ts = attr.GetTimeSamples() if attr else []
                if ts:
                    t0, t1 = min(t0, ts[0]), max(t1, ts[-1])
    step = stage.GetTimeCodesPerSecond() / fps
    times = [t0]
    while times[-1] < t1 - 1e-9:  # on to the first grid point at or after t1: the last pose is reached
        times.append(t0 + len(times) * step)
    return np.array(times)


@pytest.mark.parametrize("name", USD_FILES)
def test_every_shared_file_every_method_and_rate(name, tmp_path):
    src = shared_file("usd", name)
    unit_src = normalized_copy(src, tmp_path / "unit_input.usdc")  # USD's GfSlerp does not normalise
    eps = max_non_unit(src)
    in_stage = Usd.Stage.Open(str(src))
    for fps in (24, 30, 60, 7.5):
        for method in ("held", "lerp", "nlerp", "slerp", "bezier"):
            out = tmp_path / f"out_{fps}_{method}.usda"
            assert run_cli("resample", src, out, "--fps", fps, "--method", method, "--device", "cpu", "-q") == 0
            stage = Usd.Stage.Open(str(out))
            assert stage.GetFramesPerSecond() == fps
            assert stage.GetTimeCodesPerSecond() == in_stage.GetTimeCodesPerSecond()
            times = expected_times(in_stage, fps)
            for prim in in_stage.Traverse():
                if not prim.IsA(UsdSkel.Animation):
                    continue
                path = prim.GetPath()
                out_prim = stage.GetPrimAtPath(path)
                assert list(UsdSkel.Animation(out_prim).GetJointsAttr().Get()) == list(
                    UsdSkel.Animation(prim).GetJointsAttr().Get()
                )
                rot = out_prim.GetAttribute("rotations")
                if len(prim.GetAttribute("rotations").GetTimeSamples()) < 2:
                    continue
                np.testing.assert_allclose(rot.GetTimeSamples(), times, rtol=0, atol=1e-9)
                got = np.stack([np.asarray(rot.Get(t), dtype=np.float64) for t in times])
                assert np.isfinite(got).all()
                if method == "slerp":
                    assert R.rotation_angle(got, usd_values(unit_src, path, "rotations", times)).max() < 2e-6
                    assert R.rotation_angle(got, usd_values(src, path, "rotations", times)).max() < 2e-6 + 2 * eps
                    tr = prim.GetAttribute("translations")
                    if tr and len(tr.GetTimeSamples()) > 1:
                        want = usd_values(src, path, "translations", times)
                        have = np.stack([np.asarray(out_prim.GetAttribute("translations").Get(t)) for t in times])
                        np.testing.assert_allclose(have, want, rtol=1e-6, atol=1e-6 * np.abs(want).max())
                if method in ("slerp", "nlerp", "bezier", "held"):
                    np.testing.assert_allclose(np.linalg.norm(got, axis=-1), 1, atol=2e-6)


def test_resampling_at_the_source_key_times_gives_back_the_source(tmp_path):
    src = shared_file("usd", "bake_skinning_lbs.usda")  # keys every time code at 24 tcps
    out = tmp_path / "same.usdc"
    assert run_cli("resample", src, out, "--fps", 24, "--device", "cpu", "-q") == 0
    prim = "/Root/Skeleton/Animation"
    in_stage, out_stage = Usd.Stage.Open(str(src)), Usd.Stage.Open(str(out))
    times = in_stage.GetPrimAtPath(prim).GetAttribute("rotations").GetTimeSamples()
    assert out_stage.GetPrimAtPath(prim).GetAttribute("rotations").GetTimeSamples() == times
    a, b = usd_values(src, prim, "rotations", times), usd_values(out, prim, "rotations", times)
    assert R.rotation_angle(a, b).max() < 1e-7


def test_read_write_read_round_trip_is_exact(tmp_path, rng):
    keys = random_unit_quats(rng, (6, 5), np.float32)
    trans = rng.normal(size=(3, 5, 3)).astype(np.float32)
    src = write_animation(tmp_path / "in.usda", keys, np.arange(6.0), translations=trans, translation_times=[0, 2, 5])
    first = usd_io.read_animations(src)
    results = usd_io.resample_file(first, fps=24, method="slerp", device="cpu")
    out = usd_io.write_resampled(first, results, tmp_path / "out.usdc", fps=24)
    again = usd_io.read_animations(out)
    for name, values in results[0].tracks.items():
        np.testing.assert_array_equal(again.animations[0].tracks[name].values, values.astype(np.float32))
        np.testing.assert_array_equal(again.animations[0].tracks[name].times, results[0].sample_times)


def layer_fields(layer):
    """{(spec path, field): value} for every spec of a layer, time samples read per path."""
    fields = {}

    def visit(path):
        spec = layer.GetObjectAtPath(path)
        if spec is None:  # e.g. a relationship target path, which holds no fields of its own
            return
        for key in spec.ListInfoKeys():
            if key == "timeSamples":
                fields[(str(path), key)] = {
                    t: layer.QueryTimeSample(path, t) for t in layer.ListTimeSamplesForPath(path)
                }
            else:
                fields[(str(path), key)] = spec.GetInfo(key)

    layer.Traverse(Sdf.Path.absoluteRootPath, visit)
    return fields


@pytest.mark.parametrize("name", ["skel_skinning_uneven.usda", "skinned_arm.usda", "CesiumMan.usdz"])
def test_diff_shows_only_resampled_attributes_and_timing(name, tmp_path):
    src = shared_file("usd", name)
    out = tmp_path / ("out" + src.suffix)
    assert run_cli("resample", src, out, "--fps", 50, "--method", "bezier", "--device", "cpu", "-q") == 0
    before = layer_fields(Sdf.Layer.FindOrOpen(str(src)))
    after = layer_fields(Sdf.Layer.FindOrOpen(str(out)))
    changed = {k for k in before.keys() | after.keys() if before.get(k) != after.get(k)}
    animated = set()
    for key in changed:
        path, field = key
        if path == "/" and field == "customLayerData":  # only the stamp is added
            rest = {k: v for k, v in after[key].items() if k != "warpquat"}
            assert rest == (before.get(key) or {}) and after[key]["warpquat"]["options"]["method"] == "bezier"
        elif path == "/":
            assert field in ("framesPerSecond", "timeCodesPerSecond", "endTimeCode"), key
        else:
            assert field == "timeSamples" and path.rsplit(".", 1)[-1] in usd_io.TRACKS, key
            animated.add(path)
    assert animated  # something was resampled
    assert ("/", "framesPerSecond") in changed


def test_usdz_input_writes_a_new_package_and_leaves_the_input_untouched(tmp_path):
    src = tmp_path / "CesiumMan.usdz"
    shutil.copy(shared_file("usd", "CesiumMan.usdz"), src)
    digest = hashlib.sha256(src.read_bytes()).hexdigest()
    out = tmp_path / "resampled.usdz"
    assert run_cli("resample", src, out, "--fps", 60, "--device", "cpu", "-q") == 0
    assert hashlib.sha256(src.read_bytes()).hexdigest() == digest
    names = Sdf.ZipFile.Open(str(out)).GetFileNames()
    assert names == Sdf.ZipFile.Open(str(src)).GetFileNames()  # textures travel along
    stage = Usd.Stage.Open(str(out))
    rot = stage.GetPrimAtPath("/CesiumMan/Animations/skelAnim_0").GetAttribute("rotations")
    assert len(rot.GetTimeSamples()) == len(expected_times(Usd.Stage.Open(str(src)), 60))
    # a usdz to usda keeps the texture reachable inside the original package
    flat = tmp_path / "flat.usda"
    assert run_cli("resample", src, flat, "--fps", 60, "--device", "cpu", "-q") == 0
    assert "CesiumMan.usdz[" in flat.read_text()


def test_output_equal_to_input_is_refused_unless_in_place(tmp_path, rng, capsys):
    src = write_animation(tmp_path / "a.usda", random_unit_quats(rng, (3, 2)), [0, 1, 2])
    digest = src.read_bytes()
    assert run_cli("resample", src, src, "--fps", 48) == 1
    assert "OUTPUT is the INPUT; pass --in-place" in capsys.readouterr().err
    assert src.read_bytes() == digest
    assert run_cli("resample", src, src, "--fps", 48, "--in-place", "-q") == 0
    assert (
        len(Usd.Stage.Open(str(src)).GetPrimAtPath("/Root/Skel/Anim").GetAttribute("rotations").GetTimeSamples()) == 5
    )


def test_info_table_and_json(capsys):
    src = shared_file("usd", "skel_skinning_uneven.usda")
    assert run_cli("info", src, "--json") == 0
    summary = json.loads(capsys.readouterr().out)
    anim = summary["animations"][0]
    rot = next(a for a in anim["attributes"] if a["attribute"] == "rotations")
    tr = next(a for a in anim["attributes"] if a["attribute"] == "translations")
    assert (anim["prim"], anim["joints"], rot["keys"], tr["keys"]) == ("/Root/Skeleton/Animation", 3, 5, 2)
    assert rot["even"] is False and (rot["min_step"], rot["max_step"]) == (29.0, 30.0)
    stage = Usd.Stage.Open(str(src))
    attr = stage.GetPrimAtPath("/Root/Skeleton/Animation").GetAttribute("rotations")
    q = np.stack([np.asarray(attr.Get(t), dtype=np.float64) for t in attr.GetTimeSamples()])
    assert rot["largest_step_deg"] == pytest.approx(np.degrees(R.rotation_angle(q[:-1], q[1:]).max()), abs=1e-3)
    assert rot["largest_step_deg"] > 170  # the file's near-180-degree step
    assert summary["timeCodesPerSecond"] == 24
    assert run_cli("info", shared_file("usd", "skinned_arm.usda")) == 0
    table = capsys.readouterr().out
    assert "/Model/Skel/Anim: 1 joints" in table and "rotations" in table
    arm = usd_io.describe_file(usd_io.read_animations(shared_file("usd", "skinned_arm.usda")))
    assert arm["animations"][0]["attributes"][0]["non_unit"] == 1


def test_info_counts_sign_flips(tmp_path, rng):
    keys = random_unit_quats(rng, (6, 3), np.float32)
    keys = R.align_hemispheres(keys).astype(np.float32)
    keys[2, 1] *= -1  # two flips: into and out of key 2
    keys[4, 0] *= -1  # two more
    src = write_animation(tmp_path / "f.usda", keys, np.arange(6.0))
    rot = usd_io.describe_file(usd_io.read_animations(src))["animations"][0]["attributes"][0]
    assert rot["sign_flips"] == 4


def test_several_animations_with_shared_and_own_key_times(tmp_path, rng):
    """Animations that share key times go through the kernels together; the others alone."""
    specs = {"/A": (np.arange(5.0) * 3, 3), "/B": (np.arange(5.0) * 3, 5), "/C": (np.array([0.0, 2.0, 7.0, 9.0]), 2)}
    src = write_crowd(tmp_path / "crowd.usda", specs, rng, translations=True)
    out = tmp_path / "out.usda"
    assert run_cli("resample", src, out, "--fps", 40, "--device", "cpu", "-q") == 0
    for path, (times, joints) in specs.items():
        sample_times = usd_io.output_sample_times(times[0], times[-1], 24, 40)
        got = usd_values(out, path, "rotations", sample_times)
        assert got.shape == (sample_times.size, joints, 4)
        assert R.rotation_angle(got, usd_values(src, path, "rotations", sample_times)).max() < 2e-6
        np.testing.assert_allclose(usd_values(out, path, "translations", sample_times),
                                   usd_values(src, path, "translations", sample_times), atol=1e-5)


def test_blend_shape_weights_and_half_scales_are_resampled(tmp_path, rng):
    from pxr import UsdSkel, Vt

    src = tmp_path / "faces.usda"
    stage = Usd.Stage.CreateNew(str(src))
    stage.SetTimeCodesPerSecond(24)
    anim = UsdSkel.Animation.Define(stage, "/Face")
    anim.GetJointsAttr().Set(["jaw", "jaw/lip"])
    anim.GetBlendShapesAttr().Set(["smile", "blink", "frown"])
    weights = rng.uniform(0, 1, size=(4, 3)).astype(np.float32)
    scales = rng.uniform(0.5, 2, size=(4, 2, 3)).astype(np.float16)
    for k, t in enumerate([0.0, 4.0, 6.0, 12.0]):
        anim.GetBlendShapeWeightsAttr().Set(Vt.FloatArray.FromNumpy(weights[k]), t)
        anim.GetScalesAttr().Set(Vt.Vec3hArray.FromNumpy(scales[k]), t)
        anim.GetRotationsAttr().Set(Vt.QuatfArray.FromNumpy(random_unit_quats(rng, (2,), np.float32)), t)
    stage.GetRootLayer().Save()
    out = tmp_path / "out.usdc"
    assert run_cli("resample", src, out, "--fps", 48, "--device", "cpu", "-q") == 0
    times = usd_io.output_sample_times(0, 12, 24, 48)
    got_w = usd_values(out, "/Face", "blendShapeWeights", times)
    np.testing.assert_allclose(got_w, usd_values(src, "/Face", "blendShapeWeights", times), atol=1e-6)
    got_s = usd_values(out, "/Face", "scales", times)
    assert Usd.Stage.Open(str(out)).GetPrimAtPath("/Face").GetAttribute("scales").GetTypeName() == "half3[]"
    np.testing.assert_allclose(got_s, usd_values(src, "/Face", "scales", times), rtol=2e-3)  # half precision
    assert (
        run_cli("resample", src, tmp_path / "b.usda", "--fps", 48, "--method", "bezier", "--device", "cpu", "-q") == 0
    )
    keyed = usd_values(tmp_path / "b.usda", "/Face", "blendShapeWeights", [0.0, 4.0, 6.0, 12.0])
    np.testing.assert_allclose(keyed, weights, atol=1e-6)  # the cubic passes through the keys


@pytest.mark.parametrize("method", ["slerp", "held", "lerp", "nlerp", "bezier"])
def test_retiming_down_reads_the_keys_its_samples_read_and_gives_the_full_reads_bits(method):
    """`resample` reads only the keys its samples read (usd_io.keys_for_resampling; the
    Bezier only where every sample lands on a key): on the bundled 120 fps clip and every
    shared file, retimed down and up, each track's samples are those of a read of every
    key, bit for bit, and retiming 120 fps to 24 reads a fifth of the keys; the Bezier's
    samples there are the keys themselves."""
    from pathlib import Path

    from usd_io.resample import keys_for_resampling

    example = Path(__file__).resolve().parent.parent / "examples" / "cmu_walk_120fps.usda"
    for path in [example] + [shared_file("usd", n) for n in USD_FILES]:
        full = usd_io.read_animations(path)
        for fps in (7, 24, 30, 240):
            some = usd_io.read_animations(path, keys=keys_for_resampling(fps=fps, method=method))
            want = usd_io.resample_file(full, fps=fps, method=method, device="cpu")
            got = usd_io.resample_file(some, fps=fps, method=method, device="cpu")
            for w, g in zip(want, got, strict=True):
                assert np.array_equal(g.sample_times, w.sample_times)
                assert g.tracks.keys() == w.tracks.keys()
                for name in w.tracks:
                    assert np.array_equal(g.tracks[name].view(np.uint8), w.tracks[name].view(np.uint8)), \
                        (path.name, fps, name)
            if path == example and fps == 24:
                track = some.animations[0].tracks["rotations"]  # keys at 0, 1, ..., 343
                assert np.array_equal(track.times, np.append(np.arange(0.0, 341.0, 5.0), 343.0))  # 345 holds 343
                rows = np.minimum(np.arange(70) * 5, 343)
                for name, values in got[0].tracks.items() if method != "nlerp" else ():  # nlerp's rsqrt
                    keys = full.animations[0].tracks[name].sampled_values[rows]
                    assert np.array_equal(values.view(np.uint8), keys.view(np.uint8)), name


def test_a_key_no_sample_reads_is_not_read_and_one_that_is_names_its_time(tmp_path, rng):
    """A NaN key between the samples of a retiming down cannot change them: the command
    writes USD's own values at its times; a NaN key a sample reads is named, file and time."""
    keys = random_unit_quats(rng, (41, 3), np.float32)
    keys[3, 1] = np.nan  # 120 tcps keys to 24 fps: the samples lie on keys 0, 5, 10, ...
    src = write_animation(tmp_path / "in.usda", keys, np.arange(41.0), tcps=120.0)
    out = tmp_path / "out.usdc"
    assert run_cli("resample", src, out, "--fps", 24, "--device", "cpu", "-q") == 0
    times = np.arange(0.0, 41.0, 5.0)
    got = usd_values(out, "/Root/Skel/Anim", "rotations", times)
    assert np.array_equal(got, usd_values(src, "/Root/Skel/Anim", "rotations", times))
    keys[3, 1] = keys[5, 1]
    keys[5, 1] = np.nan
    src = write_animation(tmp_path / "read.usda", keys, np.arange(41.0), tcps=120.0)
    with pytest.raises(usd_io.InputError, match=r"read\.usda: /Root/Skel/Anim\.rotations at time code 5, joint 1 .*"
                       r"not finite"):
        from usd_io.resample import keys_for_resampling

        usd_io.read_animations(src, keys=keys_for_resampling(fps=24, method="slerp"))


def test_samples_on_keys_are_written_as_the_inputs_own_arrays_but_normalised_keys_are_not(tmp_path, rng):
    """The writer writes a sample equal to the input's at its time as USD's own array of
    it (usd_io.writer.stored_arrays): what USD shows for the output there is the input's
    bits; a key off unit length, which the reader normalises, is written unit."""
    joints = 300  # blocks past writer.STORED_MIN_VALUES, where the input's arrays are looked for
    keys = random_unit_quats(rng, (21, joints), np.float32)
    keys[10] *= np.float32(1.25)  # off unit length at a time a 24 fps sample lands on
    trans = rng.normal(size=(21, joints, 3)).astype(np.float32)
    src = write_animation(tmp_path / "in.usda", keys, np.arange(21.0), translations=trans,
                          translation_times=np.arange(21.0), tcps=48.0)
    out = tmp_path / "out.usdc"
    for fps in (24, 96):  # every sample on a key, and every second one
        assert run_cli("resample", src, out, "--fps", fps, "--device", "cpu", "-q") == 0
        times = np.arange(0.0, 21.0, 2.0)
        for name in ("rotations", "translations"):
            got = usd_values(out, "/Root/Skel/Anim", name, times).astype(np.float32)
            want = usd_values(src, "/Root/Skel/Anim", name, times).astype(np.float32)
            if name == "rotations":
                assert np.linalg.norm(got[5], axis=-1) == pytest.approx(1.0, abs=1e-6)  # key 10, normalised
                np.testing.assert_allclose(got[5], want[5] / 1.25, atol=2e-7)
                got, want = np.delete(got, 5, axis=0), np.delete(want, 5, axis=0)
            assert np.array_equal(got.view(np.uint32), want.view(np.uint32)), (fps, name)


def test_a_bezier_whose_samples_all_land_on_keys_writes_the_keys_as_usd_shows_them(tmp_path, rng):
    """Retimed so that every sample lands on a key, the Bezier (a curve through its keys)
    writes the keys as stored, bit for bit what USD shows at those times, even where
    consecutive keys lie in opposite hemispheres (which its alignment would flip)."""
    keys = random_unit_quats(rng, (41, 3), np.float32)
    keys[1::2] *= -1  # every other key in the other hemisphere
    src = write_animation(tmp_path / "in.usda", keys, np.arange(41.0), tcps=120.0)
    out = tmp_path / "out.usdc"
    assert run_cli("resample", src, out, "--fps", 24, "--method", "bezier", "--device", "cpu", "-q") == 0
    times = np.arange(0.0, 41.0, 5.0)
    got = usd_values(out, "/Root/Skel/Anim", "rotations", times).astype(np.float32)
    want = usd_values(src, "/Root/Skel/Anim", "rotations", times).astype(np.float32)
    assert np.array_equal(got.view(np.uint32), want.view(np.uint32))


def test_stored_arrays_are_the_inputs_own_for_samples_equal_to_them_bit_for_bit(rng):
    """writer.stored_arrays hands back the reader's own Vt array for a sample on a key time
    whose bits are the key's, and none for one that differs by a bit, one on a key the
    reader normalised (its sample None), one between keys, or a block too small to look."""
    from pxr import Vt

    from usd_io.reader import Track
    from usd_io.writer import STORED_MIN_VALUES, stored_arrays

    joints = STORED_MIN_VALUES // 4 // 3 + 1
    keys = random_unit_quats(rng, (6, joints), np.float32)
    samples = [Vt.QuatfArray.FromNumpy(k) for k in keys]
    samples[4] = None
    track = Track(name="rotations", type_name=Sdf.ValueTypeNames.QuatfArray, times=np.arange(6.0) * 2,
                  values=keys, samples=tuple(samples))
    times = np.array([0.0, 2.0, 3.0, 6.0, 8.0, 10.0])  # keys 0, 1, between, 3, 4 (normalised), 5
    block = np.stack([keys[0], keys[1], keys[1], keys[3], keys[4], keys[5]])
    block[3, 7, 2] = np.nextafter(block[3, 7, 2], np.float32(2))  # one bit off key 3
    found = stored_arrays(times, block, track, Vt.QuatfArray)
    assert sorted(found) == [0, 1, 5]
    assert all(found[i] is samples[k] for i, k in ((0, 0), (1, 1), (5, 5)))
    assert stored_arrays(times, block[:, :10], track, Vt.QuatfArray) == {}  # under STORED_MIN_VALUES


def test_an_animation_file_lets_go_of_usds_arrays_before_its_stage(tmp_path, rng):
    """The reader keeps USD's own arrays of each track (for the writer); a crate file's
    arrays share its memory map, which USD copies out for every one still held when the
    file closes, so the AnimationFile drops them first, even where a result still holds
    its animations (reduce's and resample's results do)."""
    keys = random_unit_quats(rng, (8, 3), np.float32)
    src = write_animation(tmp_path / "in.usdc", keys, np.arange(8.0))
    anim_file = usd_io.read_animations(src)
    animation = anim_file.animations[0]
    assert len(animation.tracks["rotations"].samples) == 8
    del anim_file
    assert animation.tracks["rotations"].samples == ()
