"""`warpquat reduce` and the FK kernels, checked through USD's own interpolation and
UsdSkel's own FK, never through warpquat's evaluation alone."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import warp as wp
from pxr import Sdf, Usd, UsdGeom, UsdSkel

from usd_io import cli
from warpquat import reference as R
from warpquat.kinematics import forward_kinematics, make_rig
from warpquat.reduce import reduce_keys

from .conftest import random_unit_quats, shared_file
from .usd_helpers import usd_values, write_animation

EXAMPLE = "examples/cmu_walk_120fps.usda"


def run_cli(*args):
    return cli.main([str(a) for a in args])


def input_time_codes(stage):
    return sorted({t for p in stage.Traverse() if p.IsA(UsdSkel.Animation)
                   for n in ("rotations", "translations", "scales") if p.GetAttribute(n)
                   for t in p.GetAttribute(n).GetTimeSamples()})


def usdskel_points(path, times, shell):
    """skeleton path -> (T, J, 4, 3): UsdSkel's world origin of every joint and the points
    `shell` along its world axes, at `times`, through the stage's own bindings."""
    stage = Usd.Stage.Open(str(path))
    cache, xforms, out = UsdSkel.Cache(), UsdGeom.XformCache(), {}
    for prim in stage.Traverse():
        if not prim.IsA(UsdSkel.Skeleton):
            continue
        query = cache.GetSkelQuery(UsdSkel.Skeleton(prim))
        if not query.GetAnimQuery():
            continue
        # UsdSkel poses a skeleton from its animation only where that has translations,
        # rotations and scales all three (else it shows the rest pose, whatever the keys)
        assert len(query.GetAnimQuery().ComputeJointLocalTransforms(times[0])), f"{path} poses no joints"
        frames = []
        for t in times:
            xforms.SetTime(t)
            m = np.array(query.ComputeJointWorldTransforms(xforms))
            origin = m[:, 3, :3]
            frames.append(np.stack([origin] + [origin + shell * m[:, k, :3] for k in range(3)], axis=1))
        out[str(prim.GetPath())] = np.array(frames)
    return out


def usdskel_world_error(src, dst, shell):
    """The largest distance between src's and dst's UsdSkel points at src's time codes."""
    times = input_time_codes(Usd.Stage.Open(str(src)))
    a, b = usdskel_points(src, times, shell), usdskel_points(dst, times, shell)
    assert a.keys() == b.keys() and a
    return max(float(np.linalg.norm(a[k] - b[k], axis=-1).max()) for k in a)


def kept_times(path, prim, attribute):
    stage = Usd.Stage.Open(str(path))
    return list(stage.GetPrimAtPath(prim).GetAttribute(attribute).GetTimeSamples())


def with_rest_pose(path, translations):
    """Author the Skeleton's rest and bind transforms (translations (J, 3)), which UsdSkel
    needs to pose it."""
    stage = Usd.Stage.Open(str(path))
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath("/Root/Skel"))
    from pxr import Gf, Vt

    rest = Vt.Matrix4dArray([Gf.Matrix4d(1.0).SetTranslateOnly(Gf.Vec3d(*map(float, t))) for t in translations])
    skel.GetRestTransformsAttr().Set(rest)
    skel.GetBindTransformsAttr().Set(rest)
    stage.GetRootLayer().Save()
    return path


# ---------------------------------------------------------------- FK against UsdSkel


def usdskel_inputs(path):
    """(skeleton query, times, local rotations/translations/scales, parents, joint map,
    rest transforms, root transforms per time, UsdSkel's world transforms)."""
    stage = Usd.Stage.Open(str(path))
    cache, xforms = UsdSkel.Cache(), UsdGeom.XformCache()
    prim = next(p for p in stage.Traverse() if p.IsA(UsdSkel.Skeleton)
                and cache.GetSkelQuery(UsdSkel.Skeleton(p)).GetAnimQuery())
    query = cache.GetSkelQuery(UsdSkel.Skeleton(prim))
    anim = query.GetAnimQuery()
    times = anim.GetJointTransformTimeSamples()
    skel_joints = [str(j) for j in query.GetJointOrder()]
    anim_joints = [str(j) for j in anim.GetJointOrder()]
    joint_map = np.array([anim_joints.index(j) if j in anim_joints else -1 for j in skel_joints])
    rot, tr, sc, world, root = [], [], [], [], []
    for t in times:
        translations, rotations, scales = anim.ComputeJointLocalTransformComponents(t)
        rot.append([[q.imaginary[0], q.imaginary[1], q.imaginary[2], q.real] for q in rotations])
        tr.append(np.array(translations))
        sc.append(np.array(scales))
        xforms.SetTime(t)
        world.append(np.array(query.ComputeJointWorldTransforms(xforms)))
        root.append(np.array(UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(t)))
    rest = np.array(UsdSkel.Skeleton(prim).GetRestTransformsAttr().Get())
    parents = np.array(query.GetTopology().GetParentIndices())
    return (np.array(rot, np.float32), np.array(tr, np.float32), np.array(sc, np.float32), parents, joint_map, rest,
            np.array(root), np.array(world))


def float64_fk(rot, tr, sc, parents, joint_map, rest, root):
    """The same composition in float64 NumPy, from the float32 inputs: S R T, local times parent."""
    q = rot.astype(np.float64)
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = np.moveaxis(q, -1, 0)
    r = np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y + z * w), 2 * (x * z - y * w)], -1),
                  np.stack([2 * (x * y - z * w), 1 - 2 * (x * x + z * z), 2 * (y * z + x * w)], -1),
                  np.stack([2 * (x * z + y * w), 2 * (y * z - x * w), 1 - 2 * (x * x + y * y)], -1)], -2)
    local = np.zeros(rot.shape[:2] + (4, 4))
    local[..., :3, :3] = sc.astype(np.float64)[..., :, None] * r
    local[..., 3, :3] = tr
    local[..., 3, 3] = 1
    out = np.zeros((rot.shape[0], parents.size, 4, 4))
    for j, p in enumerate(parents):
        m = local[:, joint_map[j]] if joint_map[j] >= 0 else np.broadcast_to(rest[j], (rot.shape[0], 4, 4))
        out[:, j] = m @ (out[:, p] if p >= 0 else root)
    return out


@pytest.mark.parametrize("layout", ["frames", "chains"])
@pytest.mark.parametrize("name", ["usd/CesiumMan.usdz", "usd/skeleton_66_joints.usda",
                                  "usd/skel_skinning_uneven.usda", "usd/RiggedFigure.usdz", "example"])
def test_forward_kinematics_matches_usdskel(name, layout):
    path = EXAMPLE if name == "example" else shared_file(*name.split("/"))
    rot, tr, sc, parents, joint_map, rest, root, world = usdskel_inputs(path)
    ours = forward_kinematics(rot, tr, sc, parents, joint_map=joint_map, rest_transforms=rest, root_transforms=root,
                              device="cpu", layout=layout)
    assert ours.shape == world.shape
    scale = np.abs(world).max()
    # UsdSkel builds each local rotation matrix in float (GfMatrix3f of the quaternion as
    # stored, not normalised: these files' are up to 1.7e-6 off unit length), and so does
    # ours: the same transforms to float64's rounding (they were 1.7e-6 of the scale apart)
    assert np.abs(ours - world).max() <= 1e-13 * scale
    # and both within 2e-6 of the float64 composition of the normalised quaternions
    exact = float64_fk(rot, tr, sc, parents, joint_map, rest, root)
    assert np.abs(ours - exact).max() <= 2e-6 * scale


def test_forward_kinematics_validates_parents():
    q = np.tile([0, 0, 0, 1.0], (2, 3, 1))
    with pytest.raises(ValueError, match=r"parents\[1\] must be -1 or a joint before it"):
        forward_kinematics(q, None, None, [-1, 2, 0], device="cpu")
    with pytest.raises(ValueError, match="rest_transforms are required"):
        forward_kinematics(q, None, None, [-1, 0, 1, 1], joint_map=[0, 1, 2, -1], device="cpu")
    with pytest.raises(ValueError, match=r"rotations must have shape \(F, 3, 4\)"):
        forward_kinematics(q[..., :3], None, None, [-1, 0, 1], device="cpu")


def test_world_transforms_into_out_are_the_same_bits(rng):
    import warp as wp

    from warpquat import kinematics

    parents = np.array([-1, 0, 1, 1, 3])
    q = random_unit_quats(rng, (7, 5)).astype(np.float32)
    t = rng.normal(size=(7, 5, 3)).astype(np.float32)
    rig = kinematics.make_rig(parents, device="cpu")
    arrays = kinematics.local_arrays(q, t, None, 5, rig.device)
    fresh = kinematics.world_transforms(rig, *arrays)
    out = (wp.zeros((7, 5), dtype=wp.mat33d, device="cpu"), wp.zeros((7, 5), dtype=wp.vec3d, device="cpu"))
    filled = kinematics.world_transforms(rig, *arrays, out=out)
    assert filled[0] is out[0] and filled[1] is out[1]
    for a, b in zip(fresh, out):
        np.testing.assert_array_equal(a.numpy(), b.numpy())
    with pytest.raises(ValueError, match=r"out\[1\] must be a vec3d array of shape \(7, 5\)"):
        kinematics.world_transforms(rig, *arrays, out=(out[0], wp.zeros((6, 5), dtype=wp.vec3d, device="cpu")))


# ---------------------------------------------------------------- known answers


def test_constant_speed_rotation_reduces_to_its_end_keys(tmp_path):
    """A joint turning at constant speed about one axis: SLERP between the end keys is the
    motion itself, and a constant translation needs one key."""
    keys = 41
    angles = np.linspace(0.0, math.radians(150.0), keys)
    rot = np.zeros((keys, 2, 4), np.float32)
    rot[:, 0] = np.stack([np.zeros(keys), np.zeros(keys), np.sin(angles / 2), np.cos(angles / 2)], -1)
    rot[:, 1] = [0, 0, 0, 1]
    tr = np.tile(np.array([[0, 0, 0], [10, 0, 0]], np.float32), (keys, 1, 1))
    src = with_rest_pose(write_animation(tmp_path / "turn.usda", rot, np.arange(keys), translations=tr,
                                         translation_times=np.arange(keys), scales=np.ones((2, 3))), tr[0])
    dst = tmp_path / "out.usda"
    assert run_cli("reduce", src, dst, "-q") == 0
    assert kept_times(dst, "/Root/Skel/Anim", "rotations") == [0.0, keys - 1.0]
    assert len(kept_times(dst, "/Root/Skel/Anim", "translations")) == 1
    assert usdskel_world_error(src, dst, 3.0) <= 0.01


def test_a_slow_turn_keeps_the_keys_usds_unnormalised_slerp_needs(tmp_path):
    """A joint held at 90 degrees that turns a further 0.5 degrees at constant speed, with a
    child 2 m out: a unit SLERP between the end keys is the motion, but USD's GfSlerp mixes
    keys under about 0.5 degrees apart linearly and does not normalise, and UsdSkel makes
    its matrix from that shorter quaternion as it is: 1.4e-3 cm off at the child, mid-way.
    The search measures USD's own arithmetic, so the 1e-3 cm bound holds through UsdSkel
    (it kept the end keys alone, at 1.4e-3 cm, when it measured warpquat's SLERP)."""
    keys = 41
    turn = math.radians(0.5) * np.linspace(0.0, 1.0, keys)
    base = R.from_axis_angle(np.array([1.0, 0.0, 0.0]), math.radians(90.0))
    spin = np.stack([np.zeros(keys), np.zeros(keys), np.sin(turn / 2), np.cos(turn / 2)], -1)
    rot = np.zeros((keys, 2, 4), np.float32)
    rot[:, 0] = R.multiply(spin, np.broadcast_to(base, (keys, 4)))
    rot[:, 1] = [0, 0, 0, 1]
    tr = np.tile(np.array([[0, 0, 0], [0, 200, 0]], np.float32), (keys, 1, 1))
    src = with_rest_pose(write_animation(tmp_path / "slow.usda", rot, np.arange(keys), translations=tr,
                                         translation_times=np.arange(keys), scales=np.ones((2, 3))), tr[0])
    dst = tmp_path / "out.usda"
    assert run_cli("reduce", src, dst, "-q", "--max-error", "0.001") == 0
    assert len(kept_times(dst, "/Root/Skel/Anim", "rotations")) > 2
    assert usdskel_world_error(src, dst, 3.0) <= 0.001


def test_a_minimal_file_keeps_its_keys(tmp_path):
    """A zigzag whose every key is a corner far over the bound keeps every key."""
    keys = 9
    sign = np.where(np.arange(keys) % 2 == 0, 1.0, -1.0)
    half = math.radians(20.0) * sign / 2
    rot = np.stack([np.sin(half), np.zeros(keys), np.zeros(keys), np.cos(half)], -1)[:, None].astype(np.float32)
    src = with_rest_pose(write_animation(tmp_path / "zigzag.usda", rot, np.arange(keys) * 2.0), [[0, 0, 0]])
    dst = tmp_path / "out.usda"
    assert run_cli("reduce", src, dst, "-q", "--max-error", "0.1") == 0
    assert kept_times(dst, "/Root/Skel/Anim", "rotations") == list(np.arange(keys) * 2.0)


# ---------------------------------------------------------------- the bound, through UsdSkel


@pytest.mark.parametrize("name,max_error,shell", [
    ("example", "0.5cm", 3.0),  # a 31-joint CMU walk in centimetres
    ("example", None, 3.0),  # ACL's default, 0.01 cm
    ("usd/CesiumMan.usdz", "0.5cm", 0.03),  # metres, in a package
    ("usd/skeleton_66_joints.usda", "2cm", 3.0),  # bound through its SkelRoot, a moving root
])
def test_the_bound_holds_through_usdskel(tmp_path, name, max_error, shell):
    src = EXAMPLE if name == "example" else shared_file(*name.split("/"))
    dst = tmp_path / ("out.usdz" if str(src).endswith(".usdz") else "out.usdc")
    args = ["reduce", src, dst, "-q"] + (["--max-error", max_error] if max_error else [])
    assert run_cli(*args) == 0
    mpu = UsdGeom.GetStageMetersPerUnit(Usd.Stage.Open(str(src)))
    bound = (float(max_error[:-2]) if max_error else 0.01) * 0.01 / mpu
    assert usdskel_world_error(src, dst, shell) <= bound
    stage_in, stage_out = Usd.Stage.Open(str(src)), Usd.Stage.Open(str(dst))
    for prim in stage_in.Traverse():
        if prim.IsA(UsdSkel.Animation):
            for attr_name in ("rotations", "translations", "scales"):
                before = prim.GetAttribute(attr_name).GetTimeSamples()
                after = stage_out.GetPrimAtPath(prim.GetPath()).GetAttribute(attr_name).GetTimeSamples()
                assert set(after) <= set(before)  # kept time codes are input time codes
                assert bool(after) == bool(before)


def test_reduce_reduces_the_bundled_example(tmp_path):
    dst = tmp_path / "out.usda"
    assert run_cli("reduce", EXAMPLE, dst, "-q", "--max-error", "0.5cm") == 0
    before = len(kept_times(EXAMPLE, "/Walk/Skeleton/Motion", "rotations"))
    after = len(kept_times(dst, "/Walk/Skeleton/Motion", "rotations"))
    assert after < before / 3


def test_no_skeleton_keeps_the_joint_local_angle(tmp_path, rng):
    """An animation bound to no Skeleton: every joint within --max-angle of the input,
    through USD's own SLERP between the kept samples."""
    keys = 60
    t = np.linspace(0, 1, keys)[:, None]
    axis = random_unit_quats(rng, (4,))[:, :3]
    angle = 0.3 * np.sin(2 * np.pi * t + np.arange(4))
    half = angle[..., None] / 2
    rot = np.concatenate([axis * np.sin(half), np.cos(half)], axis=-1).astype(np.float32)
    src = tmp_path / "free.usda"
    stage = Usd.Stage.CreateNew(str(src))
    anim = UsdSkel.Animation.Define(stage, "/Anim")
    anim.GetJointsAttr().Set([f"j{i}" for i in range(4)])
    from pxr import Vt

    for k in range(keys):
        anim.GetRotationsAttr().Set(Vt.QuatfArray.FromNumpy(rot[k]), float(k))
    stage.GetRootLayer().Save()
    dst = tmp_path / "out.usda"
    assert run_cli("reduce", src, dst, "-q", "--max-angle", "0.5") == 0
    times = np.arange(keys, dtype=float)
    a = usd_values(src, "/Anim", "rotations", times)
    b = usd_values(dst, "/Anim", "rotations", times)
    # Gf.Quatf arrays read back as (w, x, y, z)? No: as (x, y, z, w) memory; the angle either way
    dots = np.abs(np.einsum("tjc,tjc->tj", a, b)) / np.linalg.norm(a, axis=-1) / np.linalg.norm(b, axis=-1)
    assert np.degrees(2 * np.arccos(np.minimum(dots, 1))).max() <= 0.5 + 1e-3
    assert len(kept_times(dst, "/Anim", "rotations")) < keys / 2


# ---------------------------------------------------------------- the rest of the file, bad input


def test_everything_else_is_unchanged(tmp_path):
    dst = tmp_path / "out.usda"
    assert run_cli("reduce", EXAMPLE, dst, "-q", "--max-error", "1cm") == 0
    a, b = Sdf.Layer.FindOrOpen(EXAMPLE), Sdf.Layer.FindOrOpen(str(dst))
    anim = Sdf.Path("/Walk/Skeleton/Motion")
    reduced = {anim.AppendProperty(n) for n in ("rotations", "translations")}
    paths = []
    a.Traverse(Sdf.Path.absoluteRootPath, paths.append)
    for path in paths:
        if path in reduced or path == Sdf.Path.absoluteRootPath:
            continue
        if path.IsTargetPath():  # a relationship's target: its relationship's info holds it
            continue
        spec_a, spec_b = a.GetObjectAtPath(path), b.GetObjectAtPath(path)
        assert spec_b is not None, path
        for key in spec_a.ListInfoKeys():
            assert spec_a.GetInfo(key) == spec_b.GetInfo(key), (path, key)
    for key in ("timeCodesPerSecond", "framesPerSecond", "startTimeCode", "endTimeCode", "metersPerUnit"):
        assert a.pseudoRoot.GetInfo(key) == b.pseudoRoot.GetInfo(key)
    assert "warpquat" in b.customLayerData
    # the kept samples are the input's, bit for bit
    for path in reduced:
        for t in b.ListTimeSamplesForPath(path):
            assert np.array_equal(np.asarray(a.QueryTimeSample(path, t)), np.asarray(b.QueryTimeSample(path, t)))


def test_bad_input_is_named_as_for_resample(tmp_path, capsys, rng):
    keys = random_unit_quats(rng, (4, 2), np.float32)
    keys[2, 1] = np.nan
    src = write_animation(tmp_path / "bad.usda", keys, [0.0, 1.0, 2.0, 3.0])
    dst = tmp_path / "out.usda"
    assert run_cli("reduce", src, dst) == 1
    err = capsys.readouterr().err
    assert err.startswith("warpquat: error: ") and "bad.usda" in err and "/Root/Skel/Anim" in err
    assert "time code 2" in err and "j0/j1" in err and "Traceback" not in err
    assert not dst.exists() and list(tmp_path.iterdir()) == [src]
    assert run_cli("reduce", tmp_path / "missing.usda", dst) == 1
    assert "no such file" in capsys.readouterr().err
    assert run_cli("reduce", EXAMPLE, dst, "--max-error", "0") == 2
    assert "--max-error" in capsys.readouterr().err
    for angle in ("0", "-1", "nan"):  # a bound of no angle at all is a usage error, named by its flag
        assert run_cli("reduce", EXAMPLE, dst, "--max-angle", angle) == 2
        assert "argument --max-angle: must be a positive" in capsys.readouterr().err
    assert run_cli("reduce", EXAMPLE, EXAMPLE) == 1
    assert "--in-place" in capsys.readouterr().err


def _fewest_translation_keys(times, values, bound):
    """By brute force over every subset: the fewest keys whose linear interpolation (the
    first and last value held beyond them, as USD holds them) stays within `bound` (float64
    distance) at every key time."""
    for size in range(1, times.size + 1):
        for chosen in itertools.combinations(range(times.size), size):
            kept = np.array(chosen)
            curve = np.stack([np.interp(times, times[kept], values[kept, c]) for c in range(3)], -1)
            if np.linalg.norm(curve - values, axis=-1).max() <= bound:
                return kept.size
    return times.size


@pytest.mark.parametrize("device", ["cpu", pytest.param("cuda", marks=pytest.mark.skipif(
    not wp.is_cuda_available(), reason="no CUDA device"))])  # CUDA: candidates stacked past the frames
@pytest.mark.parametrize("seed", [2, 10])  # seeds where removal alone keeps one or two keys more
def test_a_root_translation_keeps_the_fewest_keys_brute_force_finds(seed, device):
    # one joint that only moves: every virtual vertex moves with it, so the world error is
    # the translation's own distance, and the fewest keys can be found by trying them all
    rng = np.random.default_rng(seed)
    times = np.arange(14, dtype=np.float64)
    values = np.cumsum(rng.normal(size=(14, 3)), axis=0).astype(np.float32).astype(np.float64)
    rotations = np.tile([0, 0, 0, 1.0], (14, 1, 1))
    rig = make_rig(np.array([-1]), device=device)
    for bound in (0.5, 1.0, 2.0):
        fewest = _fewest_translation_keys(times, values, bound * (1 - 1e-3))
        for near in (0.98, 1.02):  # no subset near the bound: float32 rounding cannot decide
            assert fewest == _fewest_translation_keys(times, values, bound * near), (bound, near)
        result = reduce_keys({"rotations": (times, rotations), "translations": (times, values[:, None])},
                             rigs=[rig], max_error=bound, shell=3.0, device=device)
        assert result.kept["translations"].size == fewest, bound
        assert result.max_error <= bound


def _turns(angles) -> np.ndarray:
    """(K, 1, 4) quaternions about z by `angles`."""
    half = np.asarray(angles, dtype=np.float64) / 2
    return np.stack([np.zeros_like(half), np.zeros_like(half), np.sin(half), np.cos(half)], -1)[:, None]


@pytest.mark.parametrize("corners", [300, 240, 100])
def test_a_long_track_keeps_its_corners_and_the_ends_of_its_steady_turn(corners):
    """300 keys: a zigzag whose every key is a corner far over the bound, then a turn at
    constant speed. The fewest keys are every corner and the turn's last key. This holds
    where the corners are every key (the search then keeps them all without splitting),
    most of them (it keeps them all and removes the turn's keys) and a third."""
    keys = 300
    zig = np.where(np.arange(corners) % 2 == 0, 0.0, math.radians(5.0))
    turn = zig[-1] + math.radians(0.5) * np.arange(1, keys - corners + 1)
    times = np.arange(keys, dtype=np.float64)
    rotations = _turns(np.r_[zig, turn]).astype(np.float32)
    result = reduce_keys({"rotations": (times, rotations)}, max_error=1.0, shell=1.0,
                         max_angle=math.radians(0.01), device="cpu")
    want = np.arange(corners) if corners == keys else np.r_[np.arange(corners), keys - 1]
    np.testing.assert_array_equal(result.kept["rotations"], want)
    assert result.max_error <= 1.0


def test_the_density_test_on_a_sample_of_keys():
    """The search's test of a long attribute on a sample of its keys: a zigzag needs most of
    its keys, a steady turn does not, nor a track shorter than the test's minimum."""
    from warpquat.reduce import DENSE_TEST_KEYS, _dense_by_sample, _prepare

    def dense(angles):
        times = np.arange(len(angles), dtype=np.float64)
        tracks = {"rotations": (times, _turns(angles).astype(np.float32))}
        ev = _prepare(tracks, (), max_error=1.0, shell=1.0, max_angle=math.radians(0.01), device="cpu")
        return _dense_by_sample(ev, {}, ev.tracks["rotations"], ev.frame_times, 1.0)

    zigzag = np.where(np.arange(400) % 2 == 0, 0.0, math.radians(5.0))
    assert dense(zigzag)
    assert not dense(math.radians(0.5) * np.arange(400))
    assert not dense(zigzag[: DENSE_TEST_KEYS - 1])


def test_an_evaluation_at_a_few_frames_reads_the_keys_around_them_alone(rng):
    """The search's evaluations hand the interpolation only the kept keys either side of
    their frames: the errors are those of every kept key, bit for bit, at frames spread,
    bunched, before the first kept key and after the last."""
    from warpquat.reduce import _prepare

    keys = 400
    times = np.cumsum(rng.uniform(0.5, 1.5, keys))
    rotations = R.normalize(np.cumsum(rng.normal(size=(keys, 5, 4)) * 0.05, axis=0)
                            + rng.normal(size=(1, 5, 4))).astype(np.float32)
    translations = np.cumsum(rng.normal(size=(keys, 5, 3)), axis=0).astype(np.float32)
    tracks = {"rotations": (times, rotations), "translations": (times, translations)}
    rig = make_rig(np.array([-1, 0, 1, 1, 3]), device="cpu")
    ev = _prepare(tracks, [rig], max_error=0.1, shell=3.0, max_angle=1e-4, device="cpu")
    kept = {"rotations": np.sort(rng.choice(np.arange(5, keys - 5), 120, replace=False)),
            "translations": np.r_[0, np.sort(rng.choice(np.arange(1, keys - 1), 60, replace=False)), keys - 1]}
    for frames in (np.sort(rng.choice(keys, 30, replace=False)), np.arange(200, 212), np.r_[0, 1, 2, keys - 1]):
        got = ev.errors(frames, kept)
        want = ev.curve_errors(frames, {n: (ev.tracks[n].times[k], ev.tracks[n].values[k]) for n, k in kept.items()})
        np.testing.assert_array_equal(got, want)


def test_reduce_keys_validates_its_parameters():
    q = np.tile([0, 0, 0, 1.0], (3, 2, 1))
    with pytest.raises(ValueError, match="max_error must be a positive finite number"):
        reduce_keys({"rotations": ([0, 1, 2], q)}, max_error=0.0, shell=1.0, device="cpu")
    with pytest.raises(ValueError, match="tracks must hold rotations"):
        reduce_keys({"translations": ([0, 1, 2], q[..., :3])}, max_error=1.0, shell=1.0, device="cpu")
    with pytest.raises(ValueError, match=r"tracks may hold rotations, translations, scales; got weights"):
        reduce_keys({"rotations": ([0, 1, 2], q), "weights": ([0], q)}, max_error=1.0, shell=1.0, device="cpu")


# ---------------------------------------------------------------- report and batch


def test_report_gives_the_world_error_usdskel_measures(tmp_path, capsys):
    """report's world-space error of a resampled output, against UsdSkel's own FK of both
    files at the input's time codes; its gate exits 3 past the bound."""
    dst = tmp_path / "out.usda"
    assert run_cli("resample", EXAMPLE, dst, "--fps", "40", "-q") == 0
    capsys.readouterr()
    assert run_cli("report", EXAMPLE, dst, "--json") == 0
    import json

    world = json.loads(capsys.readouterr().out)["world"]["/Walk/Skeleton/Motion"]
    truth = usdskel_world_error(EXAMPLE, dst, 3.0)
    assert world["max"] == pytest.approx(truth, rel=1e-4)
    assert world["joints"][0]["max"] == world["max"]
    assert 0 < world["within"] < 1
    assert run_cli("report", EXAMPLE, dst, "--max-world-error", f"{truth * 1.01}") == 0
    assert run_cli("report", EXAMPLE, dst, "--max-world-error", f"{truth * 0.99}") == 3
    assert "exceeds --max-world-error" in capsys.readouterr().err


def far_from_the_origin(tmp_path, offset):
    """The bundled example with its SkelRoot translated by `offset` (its units, cm)."""
    stage = Usd.Stage.Open(EXAMPLE)
    UsdGeom.Xformable(stage.GetPrimAtPath("/Walk")).AddTranslateOp().Set((offset, 0.0, offset))
    path = tmp_path / "far.usdc"
    stage.GetRootLayer().Export(str(path))
    return path


def test_the_world_error_does_not_grow_with_the_distance_from_the_origin(tmp_path, capsys):
    """A walk 1 km from the origin (1e5 cm): report's world error of the file against itself
    stays at float32's rounding of the character's own size, not of its world position (a
    world coordinate of 1e5 rounds to 4e-3 cm in float32, 40% of ACL's 0.01 cm bound), and
    reduce's 0.01 cm bound holds there through UsdSkel's own FK."""
    src = far_from_the_origin(tmp_path, 1.0e5)
    import json

    assert run_cli("report", src, src, "--json") == 0
    world = json.loads(capsys.readouterr().out)["world"]["/Walk/Skeleton/Motion"]
    assert world["max"] < 2e-5  # 2e-6 at the origin
    dst, near = tmp_path / "reduced.usdc", tmp_path / "near.usdc"
    assert run_cli("reduce", src, dst, "-q") == 0
    assert usdskel_world_error(src, dst, 3.0) <= 0.01
    # the same time codes kept as at the origin (where the base kept 199 translations
    # against 147 at 1 km, and all 344 with a reported error of 0.044 cm at 10 km)
    assert run_cli("reduce", EXAMPLE, near, "-q") == 0
    for name in ("rotations", "translations"):
        assert kept_times(dst, "/Walk/Skeleton/Motion", name) == kept_times(near, "/Walk/Skeleton/Motion", name)


def test_the_bound_holds_for_a_root_that_travels_far(tmp_path):
    """The walk with its root joint's translations 1 km out in skeleton space (1e5 cm, as a
    long walk or a vehicle travels): there float32 translations are 7.8e-3 cm apart, and the
    bound holds through USD's own interpolation only if the search evaluates the kept keys
    with USD's arithmetic, (1 - a) x0 + a x1 with each product rounded to float32 (it was
    0.018 cm against 0.01)."""
    from pxr import Vt

    layer = Sdf.Layer.OpenAsAnonymous(EXAMPLE)
    attr = Sdf.Path("/Walk/Skeleton/Motion.translations")
    for t in layer.ListTimeSamplesForPath(attr):
        v = np.array(layer.QueryTimeSample(attr, t), dtype=np.float64)
        v[0] += (1.0e5, 0.0, 1.0e5)
        layer.SetTimeSample(attr, t, Vt.Vec3fArray.FromNumpy(v.astype(np.float32)))
    src, dst = tmp_path / "far.usdc", tmp_path / "reduced.usdc"
    layer.Export(str(src))
    assert run_cli("reduce", src, dst, "-q") == 0
    assert usdskel_world_error(src, dst, 3.0) <= 0.01


def with_animated_half_scales(path):
    """The walk with half3 scales animated on the hips and the lower back (the whole upper
    body scales), as squash and stretch does."""
    from pxr import Vt

    layer = Sdf.Layer.OpenAsAnonymous(EXAMPLE)
    attr = Sdf.Path("/Walk/Skeleton/Motion.scales")
    layer.GetAttributeAtPath(attr).ClearInfo("default")
    for t in layer.ListTimeSamplesForPath(Sdf.Path("/Walk/Skeleton/Motion.rotations")):
        s = np.ones((31, 3))
        s[0], s[11] = 1 + 0.2 * np.cos(t / 11.0), 1 + 0.3 * np.sin(t / 7.0)
        layer.SetTimeSample(attr, t, Vt.Vec3hArray.FromNumpy(s.astype(np.float16)))
    layer.Export(str(path))
    return path


def test_the_bound_holds_with_animated_half_scales(tmp_path):
    """UsdSkel's scales are half3, and USD interpolates them in half precision (a half's
    spacing near 1 is 1e-3, 0.04 cm at the end of a 40 cm chain): the search evaluates kept
    scales with USD's half arithmetic, so the bound holds through UsdSkel (0.018 cm against
    0.01 when it interpolated them in float32)."""
    src, dst = with_animated_half_scales(tmp_path / "scaled.usdc"), tmp_path / "reduced.usdc"
    assert run_cli("reduce", src, dst, "-q") == 0
    assert len(kept_times(dst, "/Walk/Skeleton/Motion", "scales")) < 344
    assert usdskel_world_error(src, dst, 3.0) <= 0.01


def test_batch_reduce_and_its_reruns(tmp_path):
    pytest.importorskip("distributed")  # batch's extra, as in test_batch.py
    folder = tmp_path / "in"
    folder.mkdir()
    for name in ("a.usda", "b.usda"):
        (folder / name).write_bytes(open(EXAMPLE, "rb").read())
    out = tmp_path / "out"
    assert run_cli("batch", folder, "--out", out, "--reduce", "--max-error", "0.5cm", "--jobs", "1", "-q") == 0
    for name in ("a.usda", "b.usda"):
        assert usdskel_world_error(folder / name, out / name, 3.0) <= 0.5
        assert len(kept_times(out / name, "/Walk/Skeleton/Motion", "rotations")) < 344
    mtime = (out / "a.usda").stat().st_mtime_ns
    assert run_cli("batch", folder, "--out", out, "--reduce", "--max-error", "0.5cm", "--jobs", "1", "-q") == 0
    assert (out / "a.usda").stat().st_mtime_ns == mtime  # current: skipped
    assert run_cli("batch", folder, "--out", out, "--reduce", "--max-error", "0.2cm", "--jobs", "1", "-q") == 0
    assert (out / "a.usda").stat().st_mtime_ns != mtime  # another bound: made again
    assert run_cli("batch", folder, "--out", out, "--jobs", "1", "-q") == 2  # neither --fps nor --reduce
