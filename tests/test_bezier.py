"""Shoemake's Bezier of SLERPs, made production-safe."""

import numpy as np
import pytest
import warp as wp

import warpquat as wq
from warpquat import reference as R

from .conftest import random_unit_quats


def constant_speed_motion(rng, key_times, joints=5):
    """q(t) = q0 exp(t w / 2): exactly constant angular velocity w (body frame)."""
    q0 = random_unit_quats(rng, (joints,))
    w = rng.normal(size=(joints, 3))
    w *= rng.uniform(0.3, 1.0, size=(joints, 1)) / np.linalg.norm(w, axis=-1, keepdims=True)  # < pi per key step
    def at(times):
        times = np.asarray(times, float)
        half = np.concatenate([0.5 * times[:, None, None] * w[None], np.zeros((times.size, joints, 1))], -1)
        return R.multiply(q0[None], R.exp(half))
    return at


@pytest.mark.parametrize("spacing", ["even", "uneven"])
@pytest.mark.parametrize("dtype, tol", [(np.float32, 1e-5), (np.float64, 1e-10)])
def test_reproduces_constant_angular_speed(rng, spacing, dtype, tol):
    key_times = np.arange(8.0) if spacing == "even" else np.cumsum(rng.uniform(0.2, 2.5, size=8))
    motion = constant_speed_motion(rng, key_times)
    keys = motion(key_times)
    times = np.linspace(key_times[0], key_times[-1], 997)
    out = wq.sample(keys.astype(dtype), key_times, times, method="bezier", device="cpu")
    assert R.rotation_angle(out, motion(times)).max() < tol


def test_literal_shoemake_handles_stutter():
    """The trap MATH.md names: literal handles overshoot and stop mid-interval."""
    rng = np.random.default_rng(7)
    key_times = np.arange(6.0)
    motion = constant_speed_motion(rng, key_times, joints=1)
    times = np.linspace(1, 2, 201)
    literal = wq.sample(motion(key_times), key_times, times, method="bezier", handles="shoemake", handle_fraction=1.0)
    speed = R.rotation_angle(literal[:-1, 0], literal[1:, 0])
    assert speed[95:105].mean() < 0.2 * speed[:5].mean()
    third = wq.sample(motion(key_times), key_times, times, method="bezier", handles="shoemake")
    assert R.rotation_angle(third, motion(times)).max() < 1e-10


def angular_velocity(q_a, q_b, dt):
    """World-frame angular velocity from q_a to q_b over dt (float64)."""
    rel = R.multiply(R.hemisphere(q_a, q_b), R.conjugate(q_a))
    return 2.0 * R.log(rel)[..., :3] / dt


def velocity_jumps(keys, key_times, **options):
    """Relative jump of angular velocity across each inner key: one-sided derivatives from
    steps h and 2h, Richardson-extrapolated (2 D(h) - D(2h), error O(h^2)). h lies past the
    sampler's snap to key times (wq.snap_times: 2**-22 |t|, under 4e-6 here)."""
    h = 1e-5
    jumps = []
    for t in key_times[1:-1]:
        q = wq.sample(keys, key_times, t + h * np.arange(-2, 3), method="bezier", device="cpu", **options)
        left = 2 * angular_velocity(q[1], q[2], h) - angular_velocity(q[0], q[2], 2 * h)
        right = 2 * angular_velocity(q[2], q[3], h) - angular_velocity(q[2], q[4], 2 * h)
        scale = np.linalg.norm(left + right, axis=-1) / 2
        jumps.append(np.linalg.norm(left - right, axis=-1) / scale)
    return np.array(jumps)


def test_angular_velocity_continuous_in_time_with_uneven_keys(rng):
    keys = random_unit_quats(rng, (10, 6))
    keys = R.align_hemispheres(keys) * 0.3 + random_unit_quats(rng, (1, 6)) * 0.7  # moderate steps
    keys = R.normalize(keys)
    key_times = np.cumsum(rng.uniform(0.3, 3.0, size=10))
    assert velocity_jumps(keys, key_times).max() < 1e-4
    # and the check can fail: time-blind Shoemake handles jump at uneven keys
    assert velocity_jumps(keys, key_times, handles="shoemake").max() > 1e-2


def test_sign_flips_give_the_same_rotation(rng):
    keys = random_unit_quats(rng, (12, 8))
    key_times = np.cumsum(rng.uniform(0.5, 1.5, size=12))
    flips = np.where(rng.random((12, 8, 1)) < 0.5, -1.0, 1.0)
    times = rng.uniform(key_times[0], key_times[-1], size=500)
    a = wq.sample(keys, key_times, times, method="bezier", device="cpu")
    b = wq.sample(keys * flips, key_times, times, method="bezier", device="cpu")
    assert R.rotation_angle(a, b).max() < 1e-10
    assert (flips < 0).any()


def test_two_keys_give_slerp(rng):
    keys = random_unit_quats(rng, (2, 20))
    times = rng.uniform(-0.2, 2.2, size=300)
    for handles in wq.HANDLE_RULES:
        bez = wq.sample(keys, [0.0, 2.0], times, method="bezier", handles=handles, device="cpu")
        sl = wq.sample(keys, [0.0, 2.0], times, method="slerp", device="cpu")
        assert R.rotation_angle(bez, sl).max() < 1e-10


@pytest.mark.parametrize("form", ["arc", "polynomial", "trigonometric"])
def test_hits_keys_and_matches_reference_float32(rng, form):
    keys = random_unit_quats(rng, (15, 32))
    key_times = np.cumsum(rng.uniform(0.1, 2, size=15))
    times = np.concatenate([key_times, rng.uniform(key_times[0], key_times[-1], 2000)])
    out = wq.sample(keys.astype(np.float32), key_times, times, method="bezier", device="cpu", slerp_form=form)
    ref = R.sample(keys, key_times, times, method="bezier")
    assert R.rotation_angle(out, ref).max() < 1e-5
    assert R.rotation_angle(out[:15], keys).max() < 1e-6
    np.testing.assert_allclose(np.linalg.norm(out, axis=-1), 1, atol=2e-6)


@pytest.mark.parametrize("step", [0.02, 0.4, 1.5])
def test_the_curve_at_one_half_by_bisectors_is_the_curve(rng, step):
    """At t = 1/2 of a segment (every sample between the keys of a curve at twice their
    rate) the CPU's polynomial Bezier takes de Casteljau by bisectors: SLERP at 1/2 is
    (q0 + q1) / |q0 + q1|, Shoemake's Bisect. On keys a few degrees to tens of degrees a key
    apart, with sign flips, its samples lie within 1e-6 rad of the float64 curve, and of the
    series form's a hair away (t = 1/2 + 2^-30)."""
    keys = R.normalize(np.cumsum(R.normalize(rng.normal(size=(40, 16, 4))) * step, axis=0) + rng.normal(size=(16, 4)))
    keys *= np.where(rng.random((40, 16, 1)) < 0.2, -1.0, 1.0)
    key_times = np.arange(40.0)  # the fraction of a midpoint is 1/2 exactly
    half = key_times[:-1] + 0.5
    sampler = wq.Sampler(keys.astype(np.float32), key_times, method="bezier", slerp_form="polynomial", device="cpu")
    got = sampler(half)
    assert R.rotation_angle(got, R.sample(keys, key_times, half, method="bezier")).max() < 1e-6
    assert R.rotation_angle(got, sampler(half + 2.0**-30)).max() < 1e-6
    np.testing.assert_allclose(np.linalg.norm(got.astype(np.float64), axis=-1), 1.0, atol=3e-7)


@pytest.mark.parametrize("step", [0.01, 0.3, 1.2])
@pytest.mark.parametrize("handle_fraction", [1.0 / 3.0, 1.0])
def test_float32_handles_match_the_float64_rule(rng, step, handle_fraction):
    """float32 keys take the handles' log and exp by polynomial where those hold (angles
    under 90 degrees between neighbours, exp arguments under pi/4) and libm elsewhere:
    steps of under a degree to over 100 degrees a key, uneven times (the exp's argument
    grows with the ratio of neighbouring intervals) and the literal fraction 1 reach both
    branches of both; every handle stays within float32 precision of the float64 rule."""
    axis = R.normalize(rng.normal(size=(60, 8, 4)) * step + np.array([0.0, 0.0, 0.0, 1.0]))
    keys = R.normalize(np.cumsum(axis, axis=0)).astype(np.float32)
    key_times = np.cumsum(rng.choice([0.2, 1.0, 3.0], size=60))
    aligned, a, b = wq.bezier_handles(keys, key_times, handle_fraction=handle_fraction, device="cpu")
    _, ra, rb = R.bezier_handles(aligned.astype(np.float64), key_times, handle_fraction=handle_fraction)
    # against float64, as close as libm's float32 log and exp on the same keys (big steps
    # with the literal fraction amplify float32 rounding: both reach 2-3e-6 there)
    from warpquat._kernels import bezier as bezier_k
    from warpquat._kernels.overloads import overload

    keys_wp = wp.array(aligned, dtype=wp.quatf, device="cpu")
    times_wp = wp.array(key_times, dtype=wp.float64, device="cpu")
    out = [wp.empty(keys_wp.shape, dtype=wp.quatf, device="cpu") for _ in range(2)]
    wp.launch(overload(bezier_k.bezier_handles_time, wp.quatf), dim=keys_wp.shape,
              inputs=[keys_wp, times_wp, wp.float64(handle_fraction), 1, *out], device="cpu")
    for got, libm, want in ((a, out[0].numpy(), ra), (b, out[1].numpy(), rb)):
        error, libm_error = R.rotation_angle(got, want).max(), R.rotation_angle(libm, want).max()
        assert error < 2 * libm_error + 5e-8 and error < 3e-6
    # the angles this case covers: neighbours' relative rotation (the log's branch), and
    # the exp's argument, |log a_n / q_n|, against pi/4
    rel = R.rotation_angle(aligned[1:].astype(np.float64), aligned[:-1].astype(np.float64))
    arg = R.rotation_angle(ra, aligned.astype(np.float64)) / 2
    if step == 1.2:
        assert rel.max() > np.pi / 2 and arg.max() > np.pi / 4
    if step == 0.01:
        assert rel.max() < np.pi / 2 and arg.max() < np.pi / 4


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_handles_do_not_depend_on_how_the_keys_are_split_over_threads(rng, dtype):
    """A thread of the handle kernel walks a run of keys, each segment's log serving both its
    keys: runs of 1 (every log computed twice), 7 and 32 keys (the library's), over 70 keys
    of uneven times, give the same bits."""
    from warpquat._kernels import bezier as bezier_k
    from warpquat._kernels.overloads import overload

    q = R.normalize(np.cumsum(rng.normal(size=(70, 5, 4)) * 0.3, axis=0)).astype(dtype)
    aligned, _, _ = wq.bezier_handles(q, np.arange(70.0), device="cpu")
    key_times = np.cumsum(rng.uniform(0.1, 3.0, size=70))
    qtype = wp.quatf if dtype == np.float32 else wp.quatd
    kernel = overload(bezier_k.bezier_handles_time_poly if dtype == np.float32 else bezier_k.bezier_handles_time, qtype)
    keys_wp = wp.array(aligned, dtype=qtype, device="cpu")
    times_wp = wp.array(key_times, dtype=wp.float64, device="cpu")
    got = []
    for per_thread in (1, 7, bezier_k.KEYS_PER_HANDLE_THREAD):
        out = [wp.empty(keys_wp.shape, dtype=qtype, device="cpu") for _ in range(2)]
        wp.launch(kernel, dim=(-(-70 // per_thread), 5),
                  inputs=[keys_wp, times_wp, wp.float64(1 / 3), per_thread, *out], device="cpu")
        got.append(np.stack([o.numpy() for o in out]).view(np.uint8))
    assert all(np.array_equal(got[0], g) for g in got[1:])
    _, ra, rb = R.bezier_handles(aligned.astype(np.float64), key_times)
    assert R.rotation_angle(got[0].view(dtype)[0], ra).max() < (3e-6 if dtype == np.float32 else 1e-12)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_the_scan_alignment_gives_the_walks_bits(rng, dtype):
    """CUDA aligns the hemispheres as a scan in chunks of keys: the same bits as the CPU's walk
    along each joint's keys, at chunk ends and on keys whose dot is exactly zero (a
    180-degree turn, where the walk keeps the key as stored), and a hemisphere-aligned
    sequence (each key within 90 degrees of the one before)."""
    from warpquat._kernels import bezier as bezier_k
    from warpquat.sampling import align_hemispheres

    chunk = bezier_k.KEYS_PER_ALIGN_CHUNK
    qtype = wp.quatf if dtype == np.float32 else wp.quatd
    for count in (1, 2, chunk - 1, chunk, chunk + 1, 3 * chunk + 5):
        keys = rng.normal(size=(count, 6, 4)).astype(dtype)
        keys[: count // 2, :3] = R.align_hemispheres(keys[: count // 2, :3])  # long runs without a flip
        for k in range(1, count - 1, 37):  # zero dots, one at a chunk's first key
            keys[k], keys[k + 1] = [1, 0, 0, 0], [0, 1, 0, 0]
        if count > chunk:
            keys[chunk - 1, 4], keys[chunk, 4] = [0, 0, 1, 0], [0, 0, 0, 1]
        given = wp.array(keys, dtype=qtype, device="cpu")
        walked, scanned = wp.empty_like(given), wp.empty_like(given)
        align_hemispheres(given, walked, by_scan=False)
        align_hemispheres(given, scanned, by_scan=True)
        assert np.array_equal(scanned.numpy().view(np.uint8), walked.numpy().view(np.uint8)), count
        out = scanned.numpy()
        assert (np.abs(out) == np.abs(keys)).all()
        assert (R.dot(out[:-1].astype(np.float64), out[1:].astype(np.float64)) >= 0).all()


def test_control_points_are_exposed(rng):
    keys = random_unit_quats(rng, (6, 3))
    key_times = np.arange(6.0)
    aligned, a, b = wq.bezier_handles(keys, key_times)
    ref = R.bezier_handles(keys, key_times)
    for got, want in zip((aligned, a, b), ref):
        assert got.shape == (6, 3, 4)
        assert R.rotation_angle(got, want).max() < 1e-12
    # segment n evaluated from the exposed points equals the sampler
    u = 0.37
    p = wq.bezier_point(aligned[2], a[2], b[3], aligned[3], np.full(3, u))
    s = wq.sample(keys, key_times, [2 + u], method="bezier", device="cpu")[0]
    assert R.rotation_angle(p, s).max() < 1e-12


def test_values_linear_matches_numpy_interp_and_cubic_is_c1(rng):
    key_times = np.cumsum(rng.uniform(0.3, 2.0, size=9))
    values = rng.normal(size=(9, 4, 3))
    times = rng.uniform(key_times[0] - 1, key_times[-1] + 1, size=400)
    lin = wq.sample_values(values, key_times, times, method="linear", device="cpu")
    flat = values.reshape(9, -1)
    expected = np.stack([np.interp(times, key_times, flat[:, m]) for m in range(flat.shape[1])], -1)
    np.testing.assert_allclose(lin.reshape(400, -1), expected, atol=1e-12)
    held = wq.sample_values(values, key_times, times, method="held", device="cpu")
    idx = np.clip(np.searchsorted(key_times, times, side="right") - 1, 0, 8)
    np.testing.assert_array_equal(held, values[idx])
    # cubic: hits keys, reproduces a straight line at constant speed, C1 at uneven keys
    cub = wq.sample_values(values, key_times, key_times, method="cubic", device="cpu")
    np.testing.assert_allclose(cub, values, atol=1e-12)
    line = 2.0 + 3.0 * key_times
    np.testing.assert_allclose(wq.sample_values(line, key_times, times, method="cubic", device="cpu"),
                               2.0 + 3.0 * np.clip(times, key_times[0], key_times[-1]), atol=1e-10)
    h = 1e-5  # past the snap to key times; Richardson-extrapolated slopes, as in velocity_jumps
    for t in key_times[1:-1]:
        v = wq.sample_values(values, key_times, t + h * np.arange(-2, 3), method="cubic", device="cpu")
        left = 2 * (v[2] - v[1]) / h - (v[2] - v[0]) / (2 * h)
        right = 2 * (v[3] - v[2]) / h - (v[4] - v[2]) / (2 * h)
        assert np.abs(left - right).max() < 1e-4 * max(1.0, np.abs(left).max())


def test_float32_vectors_every_mode_as_the_float64_values_give(rng):
    """Translations and scales (float32 and half 3-vectors, sampled on the CPU by their own
    kernel) give what the same values in float64 give, to their rounding, in every mode:
    on keys, between them and outside the range; held is the key itself."""
    key_times = np.cumsum(rng.uniform(0.3, 3.0, size=40))
    times = np.concatenate([rng.uniform(key_times[0] - 2, key_times[-1] + 2, size=900), key_times])
    moves = (rng.normal(size=(40, 70, 3)) * np.logspace(-2, 3, 70)[None, :, None]).astype(np.float32)
    scales = rng.uniform(0.2, 3.0, size=(40, 70, 3)).astype(np.float16)
    idx = np.clip(np.searchsorted(key_times, times, side="right") - 1, 0, 39)
    for values, rel in ((moves, 2e-6), (scales, 2e-3)):
        for method in ("held", "linear", "cubic"):
            got = wq.sample_values(values, key_times, times, method=method, device="cpu")
            want = wq.sample_values(values.astype(np.float64), key_times, times, method=method, device="cpu")
            assert got.dtype == values.dtype and got.shape == want.shape
            scale = np.abs(values).max(axis=0)[None]
            assert np.abs(got.astype(np.float64) - want).max(initial=0) <= rel * scale.max()
            assert (np.abs(got.astype(np.float64) - want) <= rel * scale).all(), method
            if method == "held":
                np.testing.assert_array_equal(got, values[idx])


def test_values_into_out_are_the_returned_bits_and_bad_out_is_named(rng):
    key_times = np.cumsum(rng.uniform(0.3, 2.0, size=7))
    values = rng.normal(size=(7, 5, 3)).astype(np.float32)
    times = np.sort(rng.uniform(key_times[0], key_times[-1], size=300))
    for method in ("held", "linear", "cubic"):
        fresh = wq.sample_values(values, key_times, times, method=method, device="cpu")
        out = np.full((300, 5, 3), np.nan, np.float32)
        assert wq.sample_values(values, key_times, times, method=method, device="cpu", out=out) is out
        np.testing.assert_array_equal(out, fresh)
    for bad in (np.empty((300, 5, 3)), np.empty((299, 5, 3), np.float32), np.empty((3, 5, 300), np.float32).T):
        with pytest.raises(ValueError, match=r"out must be a writeable C-contiguous float32 array of shape \(300, 5"):
            wq.sample_values(values, key_times, times, device="cpu", out=bad)


def test_a_sparse_cubic_call_reads_the_keys_it_needs_and_samples_what_every_key_gives(rng):
    """Retiming values down, the cubic's tangents are taken over the keys the samples read
    (a segment's two keys and their neighbours; the key alone for a sample on its time):
    the same values as with every key's tangents (a dense call over the same keys), on keys,
    between them, in the first and last segments and outside the range."""
    keys = 400
    values = np.cumsum(rng.normal(size=(keys, 7, 3)), axis=0).astype(np.float32)
    key_times = np.cumsum(rng.uniform(0.5, 2.0, keys))
    sparse = np.concatenate([key_times[::37], rng.uniform(key_times[0], key_times[-1], 40),
                             [key_times[0] - 1, (key_times[0] + key_times[1]) / 2, (key_times[-2] + key_times[-1]) / 2,
                              key_times[-1] + 1]])
    dense = np.linspace(key_times[0], key_times[-1], 4 * keys)  # every key read: every tangent
    got = wq.sample_values(values, key_times, sparse, method="cubic", device="cpu")
    want = wq.sample_values(values, key_times, np.concatenate([sparse, dense]), method="cubic", device="cpu")
    np.testing.assert_array_equal(got, want[: sparse.size])
