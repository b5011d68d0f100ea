"""Bad input: a clear message naming file, prim, attribute, time and joint; exit 1; no output."""

import os

import numpy as np
import pytest
from pxr import Usd, Vt

from usd_io import cli

from .conftest import random_unit_quats, shared_file
from .usd_helpers import write_animation


@pytest.fixture
def clip(tmp_path, rng):
    keys = random_unit_quats(rng, (4, 3), np.float32)
    return write_animation(tmp_path / "clip.usda", keys, [0.0, 10.0, 20.0, 30.0])


def set_sample(path, attribute, time, values, vt=Vt.QuatfArray):
    stage = Usd.Stage.Open(str(path))
    stage.GetPrimAtPath("/Root/Skel/Anim").GetAttribute(attribute).Set(
        vt.FromNumpy(np.asarray(values, np.float32)), time
    )
    stage.GetRootLayer().Save()


def fails(capsys, tmp_path, src, *extra, match):
    out = tmp_path / "out" / "result.usdc"
    out.parent.mkdir(exist_ok=True)
    code = cli.main(["resample", str(src), str(out), "--fps", "30", "--device", "cpu", *extra])
    err = capsys.readouterr().err
    assert code == 1
    assert err.startswith("warpquat: error: ") and "Traceback" not in err
    assert match in err, err
    assert os.listdir(out.parent) == []  # nothing written, no temporary left behind
    return err


def test_array_length_differs_from_joint_count(clip, capsys, tmp_path, rng):
    set_sample(clip, "rotations", 20.0, random_unit_quats(rng, (2,)))
    fails(capsys, tmp_path, clip, match=f"{clip}: /Root/Skel/Anim.rotations at time code 20: has 2 entries; expected 3")


def test_a_blocked_time_sample(clip, capsys, tmp_path):
    """A time sample authored as a block (None): USD's Get gives no array there."""
    from pxr import Sdf

    layer = Sdf.Layer.FindOrOpen(str(clip))
    layer.SetTimeSample(Sdf.Path("/Root/Skel/Anim.rotations"), 20.0, Sdf.ValueBlock())
    layer.Save()
    fails(capsys, tmp_path, clip,
          match=f"{clip}: /Root/Skel/Anim.rotations at time code 20: the time sample is blocked or empty")


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_nan_or_inf(clip, capsys, tmp_path, rng, bad):
    q = random_unit_quats(rng, (3,))
    q[1, 2] = bad
    set_sample(clip, "rotations", 10.0, q)
    fails(capsys, tmp_path, clip, match="/Root/Skel/Anim.rotations at time code 10, joint 1 (j0/j1): value (")
    assert "not finite (NaN or inf)" in fails(capsys, tmp_path, clip, match="clip.usda")


def test_nan_translation(clip, capsys, tmp_path):
    stage = Usd.Stage.Open(str(clip))
    attr = stage.GetPrimAtPath("/Root/Skel/Anim").GetAttribute("translations")
    attr.Set(Vt.Vec3fArray.FromNumpy(np.array([[0, 0, 0], [1, 2, 3], [0, np.nan, 0]], np.float32)), 5.0)
    attr.Set(Vt.Vec3fArray.FromNumpy(np.zeros((3, 3), np.float32)), 6.0)
    stage.GetRootLayer().Save()
    fails(
        capsys,
        tmp_path,
        clip,
        match="Anim.translations at time code 5, joint 2 (j0/j2): value (0.0, nan, 0.0) is not finite",
    )


def test_zero_quaternion(clip, capsys, tmp_path, rng):
    q = random_unit_quats(rng, (3,))
    q[0] = 0
    set_sample(clip, "rotations", 30.0, q)
    fails(capsys, tmp_path, clip, match="rotations at time code 30, joint 0 (j0): is a zero quaternion")


def test_no_skel_animation_says_what_the_file_holds(capsys, tmp_path):
    src = tmp_path / "mesh.usda"
    stage = Usd.Stage.CreateNew(str(src))
    stage.DefinePrim("/World", "Xform")
    stage.DefinePrim("/World/Ball", "Sphere")
    stage.DefinePrim("/World/Box", "Cube")
    stage.GetRootLayer().Save()
    fails(capsys, tmp_path, src, match="no SkelAnimation in the file; it holds 3 prims: 1 Xform, 1 Sphere, 1 Cube")


def test_unreadable_file(capsys, tmp_path):
    src = tmp_path / "garbage.usdc"
    src.write_bytes(b"this is not a crate file\x00\x01" * 10)
    fails(capsys, tmp_path, src, match="garbage.usdc: cannot be opened as USD (unreadable or truncated?)")


@pytest.mark.parametrize("fraction", [0.02, 0.5, 0.97])
def test_truncated_crate_file(capsys, tmp_path, fraction):
    """USD itself aborts the process on such files; the tool must answer instead."""
    full = tmp_path / "full.usdc"
    stage = Usd.Stage.Open(str(shared_file("usd", "bake_skinning_lbs.usda")))  # keep it alive for its layer
    stage.GetRootLayer().Export(str(full))
    src = tmp_path / "cut.usdc"
    src.write_bytes(full.read_bytes()[: int(full.stat().st_size * fraction)])
    fails(capsys, tmp_path, src, match="cut.usdc: truncated: the crate file is")


@pytest.mark.parametrize("name", ["cut.usda", "cut.usdz"])
def test_truncated_text_and_package(capsys, tmp_path, name):
    source = shared_file("usd", "skel_skinning_uneven.usda" if name.endswith("a") else "CesiumMan.usdz")
    src = tmp_path / name
    src.write_bytes(source.read_bytes()[: source.stat().st_size // 2])
    fails(capsys, tmp_path, src, match=f"{name}: cannot be opened as USD")


def test_missing_file_and_prim(clip, capsys, tmp_path):
    fails(capsys, tmp_path, tmp_path / "nope.usda", match="nope.usda: no such file")
    fails(capsys, tmp_path, clip, "--prim", "/Root/Missing", match="no prim at --prim /Root/Missing")
    fails(capsys, tmp_path, clip, "--prim", "/Root/Skel", match="--prim /Root/Skel is a Skeleton, not a SkelAnimation")


def test_output_checked_before_work(clip, capsys, tmp_path):
    code = cli.main(["resample", str(clip), str(tmp_path / "missing_dir" / "o.usda"), "--fps", "30"])
    assert code == 1 and "does not exist" in capsys.readouterr().err
    code = cli.main(["resample", str(clip), str(tmp_path / "o.txt"), "--fps", "30"])
    assert code == 1 and "output must end in one of .usd, .usda, .usdc, .usdz" in capsys.readouterr().err
    if os.geteuid() != 0:  # root writes anywhere
        locked = tmp_path / "locked"
        locked.mkdir(mode=0o500)
        code = cli.main(["resample", str(clip), str(locked / "o.usda"), "--fps", "30"])
        assert code == 1 and "is not writable" in capsys.readouterr().err


def test_usage_errors_and_help(capsys):
    assert cli.main(["resample", "a.usda"]) == 2
    assert "required" in capsys.readouterr().err
    assert cli.main(["resample", "--help"]) == 0
    text = capsys.readouterr().out
    assert "the value USD itself shows" in text and "--method" in text and "timeCodesPerSecond" in text
    assert cli.main(["--help"]) == 0
    assert "resample" in capsys.readouterr().out
    for bad in ("-3", "0", "nan", "inf", "abc"):
        assert cli.main(["resample", "a.usda", "b.usda", "--fps", bad]) == 2
        assert "argument --fps:" in capsys.readouterr().err


def test_animations_inside_instances_are_not_edited(tmp_path, rng, capsys):
    """Opinions at instance-proxy paths are ignored by USD: skip them, refuse --prim there."""
    proto = write_animation(tmp_path / "proto.usda", random_unit_quats(rng, (3, 2), np.float32), [0.0, 5.0, 10.0],
                            extra=False)
    src = tmp_path / "scene.usda"
    stage = Usd.Stage.CreateNew(str(src))
    inst = stage.DefinePrim("/Crowd/Agent")
    inst.GetReferences().AddReference(str(proto), "/Root")
    inst.SetInstanceable(True)
    stage.GetRootLayer().Save()
    assert Usd.Stage.Open(str(src)).GetPrimAtPath("/Crowd/Agent/Skel/Anim").IsInstanceProxy()
    fails(capsys, tmp_path, src, match="1 SkelAnimation(s) lie inside instances (first: /Crowd/Agent/Skel/Anim)")
    fails(capsys, tmp_path, src, "--prim", "/Crowd/Agent/Skel/Anim", match="lies inside an instance")


def test_library_errors_name_parameters_and_the_cli_names_flags(clip, tmp_path, capsys):
    """usd_io says prim=, in_place=True, clip_frames; the command line says --prim, --in-place,
    --clip-frames for the same faults."""
    import usd_io
    from usd_io.clips import parse_clip_frames

    with pytest.raises(usd_io.InputError, match="no prim at prim=/Root/Missing"):
        usd_io.read_animations(clip, prim="/Root/Missing")
    with pytest.raises(usd_io.OutputError, match="pass in_place=True to overwrite it"):
        usd_io.check_output(clip, clip)
    with pytest.raises(ValueError, match="^clip_frames must be auto, 0 or a number"):
        parse_clip_frames("1")
    assert cli.main(["resample", str(clip), str(clip), "--fps", "30"]) == 1
    assert "pass --in-place to overwrite it" in capsys.readouterr().err

