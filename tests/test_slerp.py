"""LERP, NLERP and SLERP: accuracy against float64, the paper's faults, measured speed."""

import numpy as np
import pytest
import warp as wp

import warpquat as wq
from warpquat import reference as R

from .conftest import random_unit_quats
from .test_bezier_fit import longest_legs


def axis_rotation(axis, angle):
    return R.from_axis_angle(np.asarray(axis, float), angle)


def step_angles(path):
    """Rotation angle between consecutive samples of a path (F, ..., 4)."""
    return R.rotation_angle(path[:-1], path[1:])


def test_float32_slerp_within_2e6_rad_of_float64(rng):
    keys = random_unit_quats(rng, (40, 64))
    key_times = np.cumsum(rng.uniform(0.1, 3.0, size=40))
    sample_times = rng.uniform(key_times[0] - 2, key_times[-1] + 2, size=3000)
    out = wq.sample(keys.astype(np.float32), key_times, sample_times, method="slerp", device="cpu")
    assert out.dtype == np.float32 and out.shape == (3000, 64, 4)
    err = R.rotation_angle(out, R.sample(keys, key_times, sample_times, method="slerp"))
    assert err.max() < 2e-6
    np.testing.assert_allclose(np.linalg.norm(out, axis=-1), 1.0, atol=1e-6)


@pytest.mark.parametrize("dtype, tol", [(np.float32, 2e-6), (np.float64, 1e-12)])
def test_sine_and_power_forms_agree(rng, dtype, tol):
    q0, q1 = random_unit_quats(rng, (2, 2000), dtype)
    t = rng.uniform(0, 1, size=2000).astype(dtype)
    sine = wq.slerp(q0, q1, t)
    power = wq.slerp(q0, q1, t, form="power")
    assert R.rotation_angle(sine, power).max() < tol
    assert R.rotation_angle(sine, R.slerp_power(q0, q1, t)).max() < tol


def test_shortest_path_is_taken():
    q0 = axis_rotation([0, 0, 1], 0.0)
    q1 = -axis_rotation([0, 0, 1], np.deg2rad(100))  # same pose as +, opposite hemisphere
    assert R.dot(q0, q1) < 0
    t = np.linspace(0, 1, 101)
    path = wq.slerp(np.broadcast_to(q0, (101, 4)), np.broadcast_to(q1, (101, 4)), t)
    # the path turns 100 degrees in all, not 260
    np.testing.assert_allclose(step_angles(path).sum(), np.deg2rad(100), rtol=1e-9)
    np.testing.assert_allclose(R.rotation_angle(path[50], axis_rotation([0, 0, 1], np.deg2rad(50))), 0, atol=1e-9)


def test_keys_hit_exactly(rng):
    keys = random_unit_quats(rng, (9, 11))
    key_times = np.cumsum(rng.uniform(0.5, 2, size=9))
    for method in wq.METHODS:
        out = wq.sample(keys, key_times, key_times, method=method, device="cpu")
        assert R.rotation_angle(out, keys).max() < 1e-12, method
        if method != "bezier":  # bezier returns hemisphere-aligned keys
            np.testing.assert_allclose(out, keys, rtol=0, atol=1e-15)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_degenerate_pairs_have_no_nan(dtype):
    t = np.linspace(0, 1, 33).astype(dtype)
    z = [0.0, 0.0, 1.0]
    cases = {
        "1e-7 rad apart": (axis_rotation(z, 0.3), axis_rotation(z, 0.3 + 1e-7), 1e-7),
        "equal": (axis_rotation(z, 0.3), axis_rotation(z, 0.3), 0.0),
        "q and -q": (axis_rotation(z, 0.3), -axis_rotation(z, 0.3), 0.0),
        "180 degrees apart": (axis_rotation(z, 0.0), axis_rotation(z, np.pi), np.pi),
    }
    for name, (q0, q1, total) in cases.items():
        q0b = np.broadcast_to(q0, (33, 4)).astype(dtype)
        q1b = np.broadcast_to(q1, (33, 4)).astype(dtype)
        for form in ("sine", "power"):
            path = wq.slerp(q0b, q1b, t, form=form)
            assert np.isfinite(path).all(), (name, form)
            np.testing.assert_allclose(np.linalg.norm(path, axis=-1), 1, atol=1e-6, err_msg=name)
            # angle from q0 grows linearly with t
            angle_from_start = R.rotation_angle(np.broadcast_to(q0, (33, 4)), path)
            tol = 2e-6 if dtype == np.float32 else 1e-12
            np.testing.assert_allclose(angle_from_start, t * total, atol=tol, err_msg=(name, form))
        nl = wq.nlerp(q0b, q1b, t)
        assert np.isfinite(nl).all(), name


def test_180_degree_pose_pair_is_deterministic():
    q0 = axis_rotation([1, 0, 0], 0.0)
    q1 = np.array([1.0, 0.0, 0.0, 0.0])  # 180 degrees about x: dot exactly 0
    assert R.dot(q0, q1) == 0
    mid = wq.slerp(q0[None], q1[None], np.array([0.5]))
    again = wq.slerp(q0[None], q1[None], np.array([0.5]))
    np.testing.assert_array_equal(mid, again)
    np.testing.assert_allclose(R.rotation_angle(mid, axis_rotation([1, 0, 0], np.pi / 2)[None]), 0, atol=1e-12)


@pytest.mark.parametrize("dtype, tol", [(np.float32, 1e-3), (np.float64, 1e-9)])
def test_slerp_has_constant_angular_speed(rng, dtype, tol):
    q0, q1 = random_unit_quats(rng, (2, 1))
    keys = np.stack([q0, q1]).astype(dtype)  # (2, 1, 4)
    times = np.linspace(0, 1, 201)
    path = wq.sample(keys, [0.0, 1.0], times, method="slerp", device="cpu")[:, 0]
    speed = step_angles(path.astype(np.float64))
    assert np.abs(speed / speed.mean() - 1).max() < tol


def test_nlerp_speed_peaks_mid_interval():
    keys = np.stack([axis_rotation([0, 1, 0], 0.0), axis_rotation([0, 1, 0], np.deg2rad(150))])[:, None]
    times = np.linspace(0, 1, 401)
    speed = step_angles(wq.sample(keys, [0.0, 1.0], times, method="nlerp", device="cpu")[:, 0])
    mid, ends = speed[195:205].mean(), min(speed[:5].mean(), speed[-5:].mean())
    assert speed.argmax() in range(190, 210)
    assert mid > 1.5 * ends  # highest in the middle, lowest at the ends (the paper says the opposite)
    # and the nlerp path still ends where slerp does
    np.testing.assert_allclose(speed.sum(), np.deg2rad(150), rtol=1e-9)


def test_lerp_is_not_unit_between_keys():
    keys = np.stack([axis_rotation([0, 0, 1], 0.0), axis_rotation([0, 0, 1], 2.0)])[:, None]
    out = wq.sample(keys, [0, 1], [0.5], method="lerp", device="cpu")
    assert np.linalg.norm(out) < 0.9


def test_held_takes_key_at_or_before_and_clamps(rng):
    keys = random_unit_quats(rng, (4, 3))
    key_times = np.array([0.0, 1.0, 3.0, 3.5])
    times = np.array([-5.0, 0.0, 0.99, 1.0, 2.9, 3.49, 3.5, 99.0])
    out = wq.sample(keys, key_times, times, method="held", device="cpu")
    np.testing.assert_allclose(out, keys[[0, 0, 0, 1, 1, 2, 3, 3]], rtol=0, atol=1e-15)


def test_outside_the_key_range_holds_first_and_last(rng):
    keys = random_unit_quats(rng, (5, 6))
    key_times = np.arange(5.0)
    for method in wq.METHODS:
        out = wq.sample(keys, key_times, [-10.0, -0.001, 4.0001, 1e6], method=method, device="cpu")
        assert R.rotation_angle(out[:2], keys[[0, 0]]).max() < 1e-12, method
        assert R.rotation_angle(out[2:], keys[[4, 4]]).max() < 1e-12, method


def test_edge_cases_are_defined(rng):
    one_key = random_unit_quats(rng, (1, 3))
    for method in wq.METHODS:
        out = wq.sample(one_key, [2.0], [0.0, 2.0, 5.0], method=method, device="cpu")
        assert R.rotation_angle(out, np.broadcast_to(one_key, (3, 3, 4))).max() < 1e-12
    assert wq.sample(np.zeros((3, 0, 4)), [0, 1, 2], [0.5, 1.5], device="cpu").shape == (2, 0, 4)
    assert wq.sample(random_unit_quats(rng, (3, 2)), [0, 1, 2], [], device="cpu").shape == (0, 2, 4)


@pytest.mark.parametrize("form", ["arc", "polynomial", "trigonometric"])
def test_both_slerp_forms_within_2e6_rad_everywhere(rng, form):
    """Random pairs at every angle up to 180 degrees, including nearly equal and opposite."""
    q0 = random_unit_quats(rng, (3000,))
    axis = rng.normal(size=(3000, 3))
    angle = np.concatenate(
        [rng.uniform(0, np.pi, 2000), rng.uniform(np.pi - 1e-3, np.pi, 500), 10.0 ** rng.uniform(-8, -2, 500)]
    )
    q1 = R.multiply(q0, R.from_axis_angle(axis, angle))
    q1[::3] *= -1
    keys = np.stack([q0, q1]).astype(np.float32)
    times = np.linspace(0, 1, 41)
    out = wq.sample(keys, [0.0, 1.0], times, method="slerp", slerp_form=form, device="cpu")
    assert R.rotation_angle(out, R.sample(keys.astype(np.float64), [0.0, 1.0], times)).max() < 2e-6
    np.testing.assert_allclose(np.linalg.norm(out, axis=-1), 1, atol=1e-6)
    stored = wq.sample(keys, [0.0, 1.0], [0.0, 1.0], method="held", device="cpu")
    np.testing.assert_array_equal(out[0], stored[0])  # keys hit bit for bit (up to the shortest-path sign)
    np.testing.assert_array_equal(np.abs(out[-1]), np.abs(stored[1]))


def test_polynomial_form_is_float32_only(rng):
    with pytest.raises(ValueError, match="float32 algorithm"):
        wq.Sampler(random_unit_quats(rng, (2, 2)), [0, 1], slerp_form="polynomial")


@pytest.mark.parametrize("method", ["held", "nlerp", "slerp", "bezier"])
def test_threaded_cpu_launches_equal_one_thread(rng, method):
    keys = random_unit_quats(rng, (30, 300), np.float32)
    key_times = np.cumsum(rng.uniform(0.5, 2, 30))
    times = rng.uniform(key_times[0], key_times[-1], 1500)  # 450,000 samples: split over threads
    one = wq.sample(keys, key_times, times, method=method, device="cpu", threads=1)
    many = wq.sample(keys, key_times, times, method=method, device="cpu", threads=3)
    np.testing.assert_array_equal(one, many)


@pytest.mark.parametrize("method", ["slerp", "bezier"])
def test_chunked_sampling_equals_one_launch(rng, method):
    keys = random_unit_quats(rng, (20, 7), np.float32)
    key_times = np.cumsum(rng.uniform(0.5, 2, 20))
    times = rng.uniform(key_times[0] - 1, key_times[-1] + 1, 1010)
    sampler = wq.Sampler(keys, key_times, method=method, device="cpu")
    whole = sampler(times)  # 50 frames per key: the arc form
    pieces, starts = [], []
    for start, stop, block in sampler.iter_chunks(times, chunk_frames=125):
        assert block.shape == (stop - start, 7, 4) and stop - start <= 125
        starts.append(start)
        pieces.append(block.copy())
    # the last chunk holds 10 frames, under 4 per key: it must still take the job's form
    assert starts == list(range(0, 1010, 125)) and 1010 - starts[-1] == 10
    np.testing.assert_array_equal(np.concatenate(pieces), whole)


@pytest.mark.parametrize("method", ["held", "lerp", "nlerp", "slerp", "bezier"])
def test_every_thread_block_shape_gives_the_same_bits(rng, method):
    keys = random_unit_quats(rng, (9, 37), np.float32)
    key_times = np.cumsum(rng.uniform(0.5, 2, 9))
    times = rng.uniform(key_times[0] - 1, key_times[-1] + 1, 203)
    base = wq.Sampler(keys, key_times, method=method, device="cpu", block=(1, 1), threads=1)(times)
    for block in [(1, 256), (4, 1), (7, 5), (300, 300)]:
        got = wq.Sampler(keys, key_times, method=method, device="cpu", block=block, threads=1)(times)
        np.testing.assert_array_equal(got, base, err_msg=str(block))
    with pytest.raises(ValueError, match="block must be two positive integers"):
        wq.Sampler(keys, key_times, block=(0, 4))


@pytest.mark.parametrize("method,form", [("held", "auto"), ("nlerp", "auto"), ("slerp", "arc"), ("slerp", "polynomial"),
                                         ("slerp", "trigonometric"), ("bezier", "arc"), ("bezier", "polynomial"),
                                         ("bezier", "trigonometric")])
def test_frames_of_one_thread_cross_segments_correctly(rng, method, form):
    """The CUDA block shape on the CPU: a thread walks 16 frames of one joint, keeping the
    segment in registers, across key times, jumps backwards and both clamped ends."""
    keys = random_unit_quats(rng, (12, 5), np.float32)
    key_times = np.cumsum(rng.uniform(0.5, 2, 12))
    ramp = np.linspace(key_times[0] - 1, key_times[-1] + 1, 300)
    times = np.concatenate([ramp, ramp[::-1], rng.uniform(key_times[0], key_times[-1], 100), key_times])
    sampler = wq.Sampler(keys, key_times, method=method, device="cpu", block=(16, 1), slerp_form=form, threads=1)
    got = sampler(times)
    ref = R.sample(keys.astype(np.float64), key_times, times, method=method)
    assert R.rotation_angle(got, ref).max() < (1e-5 if method == "bezier" else 2e-6)
    # the Bezier's moving SLERPs with eight series terms everywhere (CUDA's choice): the arc
    # form's inner levels, the polynomial form's six
    if method == "bezier" and form in ("arc", "polynomial"):
        full = sampler.plan(times.size)._replace(inner="full")
        got = sampler.sample_device(wp.array(times, dtype=wp.float64, device="cpu"), plan=full).numpy()
        assert R.rotation_angle(got, ref).max() < 1e-5


@pytest.mark.parametrize("method", ["held", "lerp", "nlerp", "slerp", "bezier"])
def test_one_joint_a_thread_float64_and_a_nan_time(rng, method):
    """The segment-by-segment kernels (one joint a thread, CUDA's default) in float64 match
    the frame loop's bits, and a NaN sample time (sample_device does not validate) gives a
    NaN row (held: the first key) and the frames after it are still written, instead of
    a thread that never leaves its loop."""
    keys = random_unit_quats(rng, (10, 6), np.float64)
    key_times = np.cumsum(rng.uniform(0.5, 2, 10))
    times = np.linspace(key_times[0] - 1, key_times[-1] + 1, 90)
    times[[17, 18, 60]] = np.nan
    want = wq.Sampler(keys, key_times, method=method, device="cpu", block=(1, 4), threads=1)
    got = wq.Sampler(keys, key_times, method=method, device="cpu", block=(32, 1), threads=1)
    st = wp.array(times, dtype=wp.float64, device="cpu")
    a, b = want.sample_device(st).numpy(), got.sample_device(st).numpy()
    np.testing.assert_array_equal(b, a)
    assert np.isfinite(np.delete(b, [17, 18, 60], axis=0)).all()
    if method == "held":  # no fraction to poison: a NaN time holds the first key, as before it
        np.testing.assert_array_equal(b[[17, 18, 60]], np.broadcast_to(b[0], (3, 6, 4)))  # b[0]: before the keys
    else:
        assert np.isnan(b[[17, 18, 60]]).all()


@pytest.mark.parametrize("step", [0.02, 0.04, 0.6])
def test_bezier_with_short_control_legs_takes_the_branch_free_inner_levels(rng, step):
    """When every control leg of the arc Bezier is shorter than SHORT_ARC, its inner SLERPs
    use four series terms with no branch (each inner pair of ends lies no farther apart
    than the longest leg): chosen from the arc tables, the same on both loops (the CPU's
    blocks of joints and CUDA's one joint a thread), within float precision of the float64
    curve, up to key steps whose legs approach the bound; wider legs keep the general form."""
    from warpquat._math import SHORT_ARC

    keys = R.normalize(rng.normal(size=(1, 16, 4)) + np.cumsum(rng.normal(size=(60, 16, 4)) * step, axis=0))
    keys = keys.astype(np.float32)
    key_times = np.cumsum(rng.uniform(0.5, 1.5, 60))
    times = np.concatenate([np.linspace(key_times[0] - 1, key_times[-1] + 1, 1500), key_times[::-1]])
    # (the exact curve: at 25 frames a key "auto" would fit such short legs)
    rows, one = (wq.Sampler(keys, key_times, method="bezier", device="cpu", slerp_form="arc", block=b, threads=1,
                            bezier_evaluation="exact") for b in ((1, 8), (16, 1)))
    got = rows(times)
    np.testing.assert_array_equal(one(times), got)
    longest = longest_legs(keys, key_times).max()  # from the float64 reference's handles
    plan = rows.plan(times.size)
    assert plan.form == "arc"
    if abs(longest - SHORT_ARC) > 1e-4:  # float32 legs may fall either side of the bound
        assert (plan.inner == "short") == (longest < SHORT_ARC)
    ref = R.sample(keys.astype(np.float64), key_times, times, method="bezier")
    assert R.rotation_angle(got, ref).max() < 1e-6
    if step == 0.02:
        assert plan.inner == "short"
    if step == 0.6:
        assert plan.inner == "near"
