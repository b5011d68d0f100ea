"""One-shot calls (wq.sample) prepare only the keys their samples read, and copy the keys that
samples land on: the same samples as a sampler over every key, checked against it and against
the float64 reference."""

import numpy as np
import pytest
import warp as wp

import warpquat as wq
from warpquat import oneshot
from warpquat import reference as R
from warpquat.oneshot import keys_read

from .conftest import random_unit_quats


def walk(rng, keys, joints, step=0.3):
    q = R.normalize(rng.normal(size=(1, joints, 4)) + np.cumsum(rng.normal(size=(keys, joints, 4)) * step, axis=0))
    q[::7] *= -1  # sign flips
    return q.astype(np.float32)


@pytest.mark.parametrize("split", ["always", "never"])
@pytest.mark.parametrize("check_keys", [True, False])
@pytest.mark.parametrize("method", wq.METHODS)
def test_a_one_shot_call_samples_what_a_sampler_over_every_key_samples(rng, method, check_keys, split, monkeypatch):
    # copies and samples split at every size, or at none (the kernel's fraction 0 on keys)
    monkeypatch.setattr(oneshot, "MIN_COPIES_TO_SPLIT", 0 if split == "always" else 10**9)
    keys = walk(rng, 300, 20)
    if not check_keys:  # keys known unit, as the file reader gives them
        keys = R.normalize(keys.astype(np.float64)).astype(np.float32)
    key_times = np.cumsum(rng.uniform(0.5, 1.5, 300))
    cases = {
        "sparse, between keys": np.arange(key_times[0], key_times[-1], 4.95),
        "on keys": key_times[::5],
        "on keys and outside the range": np.concatenate([key_times[::3], [key_times[0] - 1, key_times[-1] + 1]]),
        "mixed, unsorted": rng.permutation(np.concatenate([rng.uniform(key_times[0] - 2, key_times[-1] + 2, 77),
                                                           key_times[::9]])),
        "dense": np.linspace(key_times[0], key_times[-1], 3000),
    }
    full = wq.Sampler(keys, key_times, method=method, device="cpu", check_keys=check_keys)
    for name, times in cases.items():
        got = wq.sample(keys, key_times, times, method=method, device="cpu", check_keys=check_keys)
        want = full(times)
        if method != "bezier":
            assert np.array_equal(got, want), name
        else:  # the hemisphere sign of the keys read may differ: the same rotations
            assert R.rotation_angle(got, want).max() < 1e-7, name
        if method != "lerp":
            ref = R.sample(keys.astype(np.float64), key_times, wq.snap_times(times, key_times), method=method)
            assert R.rotation_angle(got, ref).max() < 2e-6, name


def test_one_shot_options_reach_the_sampler_and_others_are_refused(rng):
    keys = walk(rng, 40, 5)
    key_times = np.arange(40.0)
    times = np.linspace(0, 39, 157)
    options = dict(method="bezier", handles="shoemake", handle_fraction=0.5, bezier_evaluation="exact", threads=1)
    want = wq.Sampler(keys, key_times, device="cpu", **options)(times)
    got = wq.sample(keys, key_times, times, device="cpu", **options)
    assert R.rotation_angle(got, want).max() < 1e-7
    # the literal Shoemake handles differ from the default ones: the options did arrive
    assert R.rotation_angle(got, wq.sample(keys, key_times, times, method="bezier", device="cpu")).max() > 1e-3
    with pytest.raises(TypeError, match=r"unexpected keyword arguments \['block'\]"):
        wq.sample(keys, key_times, times, block=(1, 1))


def test_keys_read_are_the_segments_keys_and_the_bezier_neighbours(rng):
    key_times = np.arange(20.0)
    times = np.array([3.0, 7.5, -1.0, 25.0])  # on key 3, inside segment 7, before and after the range
    assert keys_read(key_times, times, "slerp").tolist() == [0, 3, 7, 8, 19]
    assert keys_read(key_times, times, "bezier").tolist() == [0, 3, 6, 7, 8, 9, 19]


def test_a_one_shot_error_names_the_callers_key(rng):
    keys = random_unit_quats(rng, (200, 6), np.float32)
    keys[123, 4] = np.nan
    key_times = np.arange(200.0)
    with pytest.raises(ValueError, match=r"keys\[123, 4\] must be a finite quaternion"):
        wq.sample(keys, key_times, [123.5], device="cpu")
    # every key read and no sample on one: the sampler's own check, with the same message
    with pytest.raises(ValueError, match=r"keys\[123, 4\] must be a finite quaternion"):
        wq.sample(keys, key_times, key_times[:-1] + 0.5, device="cpu")
    keys[123, 4] = 0.0
    with pytest.raises(ValueError, match=r"keys\[123, 4\] must be a non-zero quaternion"):
        wq.sample(keys, key_times, [123.0], device="cpu")
    # a key that no sample reads cannot change a sample, and a one-shot call neither reads
    # nor checks it (its cost grows with the keys read); a Sampler, built for any call to
    # come, checks every key
    times = [10.5, 50.0, 199.0]
    repaired = keys.copy()
    repaired[123, 4] = (0, 0, 0, 1)
    assert np.array_equal(wq.sample(keys, key_times, times, device="cpu"),
                          wq.Sampler(repaired, key_times, device="cpu")(times))
    with pytest.raises(ValueError, match=r"keys\[123, 4\] must be a non-zero quaternion"):
        wq.Sampler(keys, key_times, device="cpu")
    keys[123, 4] = (3e19, 0, 0, 0)  # its float32 square overflows: a valid key, normalised in float64
    assert np.isfinite(wq.sample(keys, key_times, [123.0], device="cpu")).all()


def test_bezier_handles_built_over_threads_equal_one_thread(rng):
    """On the CPU the handles of a large sampler are built over slices of joints in parallel."""
    keys = walk(rng, 64, 320)  # 20,480 keys: two slices (_MIN_KEYS_PER_THREAD each)
    key_times = np.cumsum(rng.uniform(0.5, 1.5, 64))
    for rule in ("time", "shoemake"):
        one, two = (wq.Sampler(keys, key_times, method="bezier", handles=rule, device="cpu",
                               threads=n).bezier_control_points() for n in (1, 2))
        for a, b in zip(one, two):
            assert np.array_equal(a, b)


@pytest.mark.parametrize("method", ["slerp", "bezier"])
def test_arc_tables_built_over_threads_equal_one_thread(rng, method):
    """The arc tables of a large sampler are built over slices of joints too: a dense call
    (arc form, exact Bezier) on one thread and on two writes the same bits."""
    keys = walk(rng, 64, 320)  # two slices
    key_times = np.cumsum(rng.uniform(0.5, 1.5, 64))
    times = np.linspace(key_times[0], key_times[-1], 640)  # 10 frames a key: the arc tables
    one, two = (wq.Sampler(keys, key_times, method=method, device="cpu", threads=n, bezier_evaluation="exact",
                           slerp_form="arc") for n in (1, 2))  # asked for: the Bezier's "auto" is its gathered loop
    assert one.plan(times.size).form == "arc"
    assert np.array_equal(one(times), two(times))



def test_keys_normalised_over_threads_equal_one_thread_and_name_the_first_bad_key(rng):
    """Keys the one-pass kernel normalises on the CPU (not contiguous: a view of every other
    joint) split rows over threads from _MIN_NORMALIZED_KEYS_PER_THREAD keys a thread: the
    same bits as one thread, and as the two vectorised passes over the same keys contiguous
    (normalized_keys of a copy, normalized_rows of the host keys), and the bad key named is
    the first in (key, joint) order whichever part met it first."""
    import warp as wp

    from warpquat._host import _MIN_NORMALIZED_KEYS_PER_THREAD, normalized_keys, normalized_rows

    joints = 100
    count = 2 * _MIN_NORMALIZED_KEYS_PER_THREAD // joints + 8  # two parts
    wide = rng.normal(size=(count, 2 * joints, 4)).astype(np.float32)
    wide[::3] /= np.linalg.norm(wide[::3], axis=-1, keepdims=True)  # some unit as stored
    keys = np.ascontiguousarray(wide[:, ::2])
    strided = wp.array(wide, dtype=wp.quatf, device="cpu")[:, ::2]
    assert not strided.is_contiguous
    one, two = (normalized_keys(strided, threads=n).numpy() for n in (1, 2))
    assert np.array_equal(one, two)
    np.testing.assert_allclose(one, R.normalize(keys.astype(np.float64)), atol=5e-7)
    assert np.array_equal(normalized_keys(wp.array(keys, dtype=wp.quatf, device="cpu")).numpy(), one)
    rows = np.arange(count)[::-1].copy()  # the rows read, in another order
    assert np.array_equal(normalized_rows(keys, rows), one[rows])
    wide[count - 3, 14] = np.nan  # key (count - 3, 7) of the view: read first by the second part...
    wide[2, 10] = 0.0  # ...but key (2, 5) comes first in (key, joint) order
    strided = wp.array(wide, dtype=wp.quatf, device="cpu")[:, ::2]
    for n in (1, 2):
        with pytest.raises(ValueError, match=r"keys\[2, 5\] must be a non-zero quaternion"):
            normalized_keys(strided, threads=n)
    with pytest.raises(ValueError, match=r"keys\[2, 5\] must be a non-zero quaternion"):
        normalized_rows(np.ascontiguousarray(wide[:, ::2]), rows)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("per_launch", [None, 997])
def test_keys_flagged_then_normalised_are_the_one_pass_kernels_bits(rng, dtype, per_launch, monkeypatch):
    """On the CPU contiguous keys are checked in two passes (_host._normalize_flagged: a
    vectorised flag of the keys not unit as stored, then those normalised): the bits of the
    one-pass kernel (prep_k.normalize_keys) over keys unit, off unit and within a few
    rounding steps of the unit test's tolerance either side, and the same first bad key;
    also where the flags take several launches (per_launch keys each)."""
    import warp as wp

    import warpquat._host as host
    from warpquat._host import QUAT_OF, DeviceChecks, normalized_keys
    from warpquat._kernels import prepare as prep_k
    from warpquat._kernels.overloads import overload
    from warpquat._math import UNIT_TOLERANCE_FLOAT32, UNIT_TOLERANCE_FLOAT64

    if per_launch:
        monkeypatch.setattr(host, "_FLAGGED_KEYS_PER_LAUNCH", per_launch)
    tolerance = UNIT_TOLERANCE_FLOAT32 if dtype == np.float32 else UNIT_TOLERANCE_FLOAT64
    count, joints = 300, 70
    unit = R.normalize(rng.normal(size=(count, joints, 4)))
    # squared norms 1 + s: s spread over twice the tolerance either side, some far off, some exact
    s = rng.uniform(-2 * tolerance, 2 * tolerance, size=(count, joints, 1))
    s[::7] = rng.uniform(-0.5, 3.0, size=s[::7].shape)
    s[::11] = 0.0
    keys = (unit * np.sqrt(1.0 + s)).astype(dtype)
    n2 = np.einsum("...i,...i->...", keys, keys, dtype=dtype)  # in the keys' precision
    near = np.abs(np.abs(n2 - 1) - tolerance) < 8 * np.finfo(dtype).eps
    assert near.sum() > 20 and (np.abs(n2 - 1) > tolerance).sum() > 1000  # both sides of the test are met

    def one_pass(arr):
        d = wp.get_device("cpu")
        src = wp.array(arr, dtype=QUAT_OF[arr.dtype], device=d)
        out = wp.empty(src.shape, dtype=src.dtype, device=d)
        checks = DeviceChecks(d)
        first_bad = checks.slot(lambda flat: (_ for _ in ()).throw(ValueError(f"bad {divmod(flat, joints)}")))
        wp.launch(overload(prep_k.normalize_keys, src.dtype), dim=(count, 1), device=d,
                  inputs=[src, None, 0, joints, 0, out, first_bad])
        checks.resolve()
        return out.numpy()

    flagged = normalized_keys(wp.array(keys, dtype=QUAT_OF[keys.dtype], device="cpu")).numpy()
    assert np.array_equal(flagged.view(np.uint8), one_pass(keys).view(np.uint8))
    inside = np.abs(n2 - 1) <= tolerance - 8 * np.finfo(dtype).eps  # unit as stored, whatever the sum's order
    assert np.array_equal(flagged[inside], keys[inside]) and not np.array_equal(flagged[~inside], keys[~inside])
    rows = np.arange(count)[::-1].copy()
    assert np.array_equal(host.normalized_rows(keys, rows), flagged[rows])
    keys[200, 3] = np.inf
    keys[150, 9] = 0.0
    with pytest.raises(ValueError, match=r"bad \(150, 9\)"):
        one_pass(keys)
    with pytest.raises(ValueError, match=r"keys\[150, 9\] must be a non-zero quaternion"):
        normalized_keys(wp.array(keys, dtype=QUAT_OF[keys.dtype], device="cpu"))
    with pytest.raises(ValueError, match=r"keys\[150, 9\] must be a non-zero quaternion"):  # read after [200, 3]
        host.normalized_rows(keys, rows)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_samples_on_key_times_are_the_stored_unit_keys_as_usd_gets_them(rng, dtype):
    """USD's Get at a key time hands back the stored key. A key unit to its precision (here
    normalised in float64, then rounded to its dtype) comes out as stored, bit for bit, from
    a one-shot call and from a Sampler (the Bezier's up to the sign its hemisphere alignment
    gives a key: the same rotation); a key off unit length comes out normalised."""
    keys = R.normalize(rng.normal(size=(40, 30, 4))).astype(dtype)
    keys[7, 3] *= 3.0  # off unit length
    key_times = np.cumsum(rng.uniform(0.5, 1.5, 40))
    times = np.concatenate([key_times, [key_times[0] - 1.0, key_times[-1] + 1.0]])
    stored = np.concatenate([keys, keys[:1], keys[-1:]])
    unit = np.ones(stored.shape[:2], dtype=bool)
    unit[7, 3] = False
    for method in ("held", "slerp", "bezier"):
        for got in (wq.sample(keys, key_times, times, method=method, device="cpu"),
                    wq.Sampler(keys, key_times, method=method, device="cpu")(times)):
            assert got.dtype == dtype
            if method == "bezier":
                got = np.where(np.sum(got * stored, axis=-1, keepdims=True) < 0, -got, got)
            assert np.array_equal(got[unit], stored[unit]), method
            np.testing.assert_allclose(got[7, 3], R.normalize(keys[7, 3].astype(np.float64)), atol=2e-7)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_a_one_shot_slerp_makes_the_keys_it_reads_unit_in_its_kernel_and_copies_keys_bit_for_bit(rng, dtype):
    """Retiming under ARC_DENSITY frames a key, slerp's kernel checks and makes unit each key
    where it reads it (plan key_check "where_read"), as a Sampler prepares its keys: between
    keys the samples are a Sampler's over every key, bit for bit, and a sample on a key time
    (or outside the key range) is that key as prepared, bit for bit (as stored where it is
    unit, a -0.0 component included, which a SLERP at fraction 0 can turn into +0.0;
    normalised where it is off unit length), with no split into copies and samples."""
    keys = R.normalize(rng.normal(size=(300, 12, 4)))
    keys *= rng.choice([1.0, 1.0, 0.25, 3.0], size=(300, 12, 1))  # half of them off unit length
    keys[:, :3, 0] = -0.0  # joints turning in a plane, stored with a negative zero
    keys = keys.astype(dtype)
    key_times = np.cumsum(rng.uniform(0.5, 1.5, 300))
    times = rng.permutation(np.concatenate([key_times[::4], np.linspace(key_times[0] - 1, key_times[-1] + 1, 150)]))
    as_given = wq.Sampler(keys, key_times, device="cpu", check_keys=False)
    assert as_given.plan(times.size, single_use=True, keys_as_given=True).key_check == "where_read"
    got = wq.sample(keys, key_times, times, device="cpu")
    snapped = wq.snap_times(times, key_times)
    on_key = np.isin(snapped, key_times) | (snapped < key_times[0]) | (snapped > key_times[-1])
    assert 50 < np.count_nonzero(on_key) < times.size - 100
    bits = np.uint32 if dtype == np.float32 else np.uint64
    between = wq.Sampler(keys, key_times, device="cpu")(times[~on_key])
    assert np.array_equal(got[~on_key].view(bits), between.view(bits))
    prepared = wq.Sampler(keys, key_times, method="held", device="cpu")(times[on_key])  # the keys as prepared
    assert np.array_equal(got[on_key].view(bits), prepared.view(bits))
    unit = np.abs(np.sum(keys.astype(np.float64) ** 2, axis=-1) - 1) < 1e-6
    assert np.signbit(prepared[..., :3, 0]).all() and unit.mean() > 0.3  # the stored -0.0 came through
    np.testing.assert_allclose(np.linalg.norm(got.astype(np.float64), axis=-1), 1.0, atol=4e-7)


@pytest.mark.parametrize("form", ["arc", "polynomial", "trigonometric"])
def test_slerp_on_key_times_gives_the_stored_keys_bits_in_every_form(rng, form):
    """USD's Get at a key time hands back the stored key; so do slerp's kernels, at fraction
    0, in each SLERP form, a stored -0.0 included (the SLERP's arithmetic there gives +0.0).
    A Sampler's call and a dense one-shot call (10 frames a key, a tenth of its samples on
    keys, more than MIN_COPIES_TO_SPLIT), which samples its key times in the kernel, with no
    copies of the keys joined in."""
    from warpquat.oneshot import MIN_COPIES_TO_SPLIT

    dtype = np.float64 if form == "trigonometric" else np.float32
    keys = np.cumsum(rng.normal(size=(60, 300, 4)) * 0.05, axis=0) + rng.normal(size=(300, 4))
    keys[:, :40, 2] = 0.0
    keys = R.normalize(keys)
    keys[::2, :40, 2] = -0.0  # joints turning in a plane, stored with negative zeros
    keys = keys.astype(dtype)
    key_times = np.arange(60.0)
    times = np.arange(0.0, 59.0 + 1e-9, 0.1)
    on_key = slice(None, None, 10)
    assert 60 * 300 >= MIN_COPIES_TO_SPLIT
    bits = np.uint32 if dtype == np.float32 else np.uint64
    sampler = wq.Sampler(keys, key_times, slerp_form=form, device="cpu")
    assert sampler.plan(times.size).form == form
    for got in (sampler(times), wq.sample(keys, key_times, times, slerp_form=form, device="cpu")):
        assert np.array_equal(got[on_key].view(bits), keys.view(bits)), form
    held = wq.sample(keys, key_times, times, method="held", device="cpu")
    assert np.array_equal(held[on_key].view(bits), keys.view(bits))


def test_a_one_shot_bezier_at_twice_the_key_rate_samples_its_keys_in_the_kernel(rng):
    """Doubling a clip's rate, half the samples land on keys (more than MIN_COPIES_TO_SPLIT):
    the exact Bezier's kernel returns the key itself at fraction 0, so the call samples
    every time in one launch, with no split into copies and samples. Its samples on keys
    are the stored keys up to the sign the hemisphere alignment gives, bit for bit, and
    between them a Sampler's, bit for bit."""
    from warpquat.oneshot import MIN_COPIES_TO_SPLIT

    keys = R.normalize(np.cumsum(rng.normal(size=(80, 240, 4)) * 0.05, axis=0) + rng.normal(size=(240, 4)))
    keys = keys.astype(np.float32)
    key_times = np.arange(80.0)
    times = np.arange(0.0, 79.0 + 1e-9, 0.5)
    assert 80 * 240 >= MIN_COPIES_TO_SPLIT
    got = wq.sample(keys, key_times, times, method="bezier", device="cpu")
    on_key = got[::2]
    aligned = np.where(np.sum(on_key * keys, axis=-1, keepdims=True) < 0, -on_key, on_key)
    assert np.array_equal(aligned.view(np.uint32), keys.view(np.uint32))
    want = wq.Sampler(keys, key_times, method="bezier", device="cpu")(times)
    assert np.array_equal(got[1::2].view(np.uint32), want[1::2].view(np.uint32))
    assert R.rotation_angle(got, R.sample(keys.astype(np.float64), key_times, times, method="bezier")).max() < 1e-6


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_a_small_dense_one_shot_checks_its_keys_where_read_and_gives_the_polynomial_samplers_bits(rng, dtype):
    """A one-shot slerp of a few samples at many frames a key (a short clip densified, as the
    real files are) checks its keys where it reads them, where a call as dense over more
    samples builds the arc tables: between keys its samples are those of a Sampler over
    every key in the polynomial form (float32; float64's sine form), bit for bit, and on a
    key time the key as prepared, keys off unit length and a stored -0.0 included; a NaN
    key among those read is named by key and joint."""
    from warpquat.plan import ARC_DENSITY, SMALL_ONE_SHOT

    keys = R.normalize(rng.normal(size=(6, 5, 4)))
    keys *= rng.choice([1.0, 0.25, 3.0], size=(6, 5, 1))
    keys[:, :2, 0] = -0.0
    keys = keys.astype(dtype)
    key_times = np.cumsum(rng.uniform(0.5, 1.5, 6))
    times = np.linspace(key_times[0] - 0.5, key_times[-1] + 0.5, 30 * ARC_DENSITY)
    assert times.size >= ARC_DENSITY * 6 and times.size * 5 < SMALL_ONE_SHOT
    as_given = wq.Sampler(keys, key_times, device="cpu", check_keys=False)
    assert as_given.plan(times.size, single_use=True, keys_as_given=True).key_check == "where_read"
    bits = np.uint32 if dtype == np.float32 else np.uint64
    form = "polynomial" if dtype == np.float32 else "trigonometric"
    got = wq.sample(keys, key_times, times, device="cpu")
    snapped = wq.snap_times(times, key_times)
    on_key = np.isin(snapped, key_times) | (snapped < key_times[0]) | (snapped > key_times[-1])
    assert 10 < np.count_nonzero(on_key) < times.size - 50
    between = wq.Sampler(keys, key_times, device="cpu", slerp_form=form)(times[~on_key])
    assert np.array_equal(got[~on_key].view(bits), between.view(bits))
    prepared = wq.Sampler(keys, key_times, method="held", device="cpu")(times[on_key])  # the keys as prepared
    assert np.array_equal(got[on_key].view(bits), prepared.view(bits))
    assert np.signbit(got[on_key][..., :2, 0]).all()  # the stored -0.0 came through
    truth = R.sample(keys.astype(np.float64), key_times, times)
    assert R.rotation_angle(got, truth).max() < 2e-6
    keys[3, 4] = np.nan
    with pytest.raises(ValueError, match=r"keys\[3, 4\] must be a finite quaternion"):
        wq.sample(keys, key_times, times, device="cpu")


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("method", ["held", "lerp", "nlerp"])
def test_one_shot_held_lerp_and_nlerp_check_their_keys_where_read_and_give_a_samplers_bits(rng, method, dtype):
    """held, lerp and nlerp read a segment's two keys alone: retiming, their kernel makes
    each key unit where it reads it (plan key_check "where_read"), and the call gives a
    Sampler's samples over every key, bit for bit, keys off unit length included."""
    keys = R.normalize(rng.normal(size=(200, 9, 4)))
    keys *= rng.choice([1.0, 0.5, 2.0], size=(200, 9, 1))
    keys[:, :2, 1] = -0.0
    keys = keys.astype(dtype)
    key_times = np.cumsum(rng.uniform(0.5, 1.5, 200))
    times = rng.permutation(np.concatenate([key_times[::3], np.linspace(key_times[0] - 1, key_times[-1] + 1, 90)]))
    as_given = wq.Sampler(keys, key_times, method=method, device="cpu", check_keys=False)
    assert as_given.plan(times.size, single_use=True, keys_as_given=True).key_check == "where_read"
    bits = np.uint32 if dtype == np.float32 else np.uint64
    got = wq.sample(keys, key_times, times, method=method, device="cpu")
    want = wq.Sampler(keys, key_times, method=method, device="cpu")(times)
    assert np.array_equal(got.view(bits), want.view(bits))


@pytest.mark.parametrize("kind", ["walk", "wild"])
def test_handles_made_where_a_sparse_one_shot_bezier_samples_are_the_tables_curve(rng, kind):
    """Under WINDOW_DENSITY frames a key a one-shot Bezier makes each segment's handles where
    it samples, from the four keys around it aligned to the segment's first: the tables'
    curve bit for bit, up to the sign the tables' alignment along every key gives; uneven
    times, both ends held, samples on keys and in the first and last segments."""
    from warpquat.plan import WINDOW_DENSITY

    keys = walk(rng, 200, 12) if kind == "walk" else random_unit_quats(rng, (200, 12), np.float32)
    key_times = np.cumsum(rng.uniform(0.2, 3.0, 200))
    times = np.concatenate([[key_times[0] - 1, key_times[0], key_times[-1], key_times[-1] + 1],
                            rng.uniform(key_times[0], key_times[1], 3), rng.uniform(key_times[-2], key_times[-1], 3),
                            rng.uniform(key_times[0], key_times[-1], 90), key_times[::40]])
    assert times.size < WINDOW_DENSITY * 200
    sampler = wq.Sampler(keys, key_times, method="bezier", device="cpu")
    window = sampler.plan(times.size, single_use=True)
    assert window.handles == "window" and sampler.plan(times.size).handles == "tables"
    st = wp.array(wq.snap_times(times, key_times), dtype=wp.float64, device="cpu")
    got = sampler.sample_device(st, plan=window).numpy().view(np.float32).reshape(-1, 12, 4)
    assert sampler._handles is None  # no tables were built
    want = sampler.sample_device(st).numpy().view(np.float32).reshape(-1, 12, 4)
    sign = np.where(np.sum(got.astype(np.float64) * want, axis=-1, keepdims=True) < 0, -1.0, 1.0).astype(np.float32)
    assert np.array_equal(got * sign, want)
    # and the one-shot call takes it
    assert R.rotation_angle(wq.sample(keys, key_times, times, method="bezier", device="cpu"), want).max() < 1e-7


@pytest.mark.parametrize("block", [(1, 1), (6, 1), (256, 1)])
@pytest.mark.parametrize("kind", ["walk", "wild"])
def test_cudas_one_call_arc_bezier_made_from_each_segments_window_is_the_tables_curve(rng, kind, block):
    """The exact arc Bezier whose control points and first-level arcs are made once a
    segment from its window of keys in the segment loop (plan handles "window" in the arc
    form, CUDA's one-shot call, run here on the CPU) gives the arc tables' curve bit for bit,
    up to the sign their alignment along every key gives: uneven times, both ends held,
    samples on keys, several in a segment and in the first and last segments, a thread's
    segments made anew (one frame a thread) or carried on from the last (a thread's log
    and velocity); no table is built."""
    keys = walk(rng, 120, 9) if kind == "walk" else random_unit_quats(rng, (120, 9), np.float32)
    key_times = np.cumsum(rng.uniform(0.2, 3.0, 120))
    times = np.sort(np.concatenate([[key_times[0] - 1, key_times[0], key_times[-1], key_times[-1] + 1],
                                    rng.uniform(key_times[0], key_times[1], 5),
                                    rng.uniform(key_times[-2], key_times[-1], 5),
                                    rng.uniform(key_times[0], key_times[-1], 900), key_times[::7]]))
    options = dict(method="bezier", bezier_evaluation="exact", slerp_form="arc", device="cpu", block=block)
    with_tables = wq.Sampler(keys, key_times, **options)
    tables = with_tables.plan(times.size)._replace(inner="near")  # its plan reads its longest leg: builds them
    assert (tables.form, tables.handles, tables.loop) == ("arc", "tables", "segments")
    sampler = wq.Sampler(keys, key_times, **options)
    st = wp.array(wq.snap_times(times, key_times), dtype=wp.float64, device="cpu")
    got = sampler.sample_device(st, plan=tables._replace(handles="window")).numpy().view(np.float32).reshape(-1, 9, 4)
    assert sampler._handles is None and sampler._arcs is None  # no tables were built
    want = with_tables.sample_device(st, plan=tables).numpy().view(np.float32).reshape(-1, 9, 4)
    sign = np.where(np.sum(got.astype(np.float64) * want, axis=-1, keepdims=True) < 0, -1.0, 1.0).astype(np.float32)
    assert np.array_equal(got * sign, want)
    reference = R.sample(keys.astype(np.float64), key_times, wq.snap_times(times, key_times), method="bezier")
    assert R.rotation_angle(got, reference).max() < 2e-6


def test_the_window_arc_bezier_over_keys_as_given_checks_and_makes_unit_each_key_where_read(rng):
    """CUDA's one-shot exact arc Bezier on device arrays (its window made once a segment)
    checks and makes unit each key its segments read (plan key_check "where_read"), as a
    Sampler prepares its keys: over keys as given, half of them off unit length, the samples
    are those of the same plan over the prepared keys, bit for bit; a NaN key read is named
    by key and joint, where a NaN key no segment reads changes nothing. Run here on the CPU."""
    from warpquat.plan import check_runnable

    keys = walk(rng, 80, 6) * rng.choice([1.0, 0.25, 3.0], size=(80, 6, 1)).astype(np.float32)
    key_times = np.cumsum(rng.uniform(0.5, 1.5, 80))
    times = np.linspace(key_times[0] - 1, key_times[-1] + 1, 700)
    st = wp.array(wq.snap_times(times, key_times), dtype=wp.float64, device="cpu")
    options = dict(method="bezier", bezier_evaluation="exact", slerp_form="arc", device="cpu", block=(64, 1))
    prepared = wq.Sampler(keys, key_times, **options)
    plan = prepared.plan(times.size)._replace(inner="near", handles="window")  # CUDA's one call's, keys prepared
    want = prepared.sample_device(st, plan=plan).numpy()
    checked = plan._replace(key_check="where_read")
    check_runnable(checked, method="bezier", float32=True)
    as_given = wq.Sampler(keys, key_times, check_keys=False, **options)
    assert np.array_equal(as_given.sample_device(st, plan=checked).numpy().view(np.uint32), want.view(np.uint32))
    bad = keys.copy()
    bad[37, 4] = np.nan
    with pytest.raises(ValueError, match=r"keys\[37, 4\] must be a finite quaternion"):
        wq.Sampler(bad, key_times, check_keys=False, **options).sample_device(st, plan=checked)
    inside = wp.array(wq.snap_times(np.linspace(key_times[50], key_times[60], 90), key_times), dtype=wp.float64,
                      device="cpu")  # segments 50 to 59 read keys 49 to 61
    unread = wq.Sampler(bad, key_times, check_keys=False, **options).sample_device(inside, plan=checked).numpy()
    assert np.array_equal(unread.view(np.uint32), prepared.sample_device(inside, plan=plan).numpy().view(np.uint32))


def test_a_beziers_first_call_split_over_threads_builds_its_handles_before_the_launch(rng):
    """The handle tables are built on a sampler's first call that needs them: before its
    launch is split over the thread pool, not inside a part (whose own split over the same
    pool would wait on itself: a hang, caught here as a call that does not return)."""
    import threading

    keys = walk(rng, 400, 200)
    key_times = np.arange(400.0)
    times = np.linspace(0, 399, 700)  # polynomial form, 140,000 samples: two frame ranges
    sampler = wq.Sampler(keys, key_times, method="bezier", device="cpu", threads=2)
    assert sampler.plan(times.size).handles == "tables"
    done = []
    worker = threading.Thread(target=lambda: done.append(sampler(times)), daemon=True)
    worker.start()
    worker.join(timeout=60)
    assert done, "the first call did not return"
    np.testing.assert_array_equal(done[0], wq.Sampler(keys, key_times, method="bezier", device="cpu", threads=1)(times))


@pytest.mark.parametrize("handles", ["window", "tables"])
@pytest.mark.parametrize("frames", ["mixed", "between keys"])
@pytest.mark.parametrize("kind", ["walk", "wild"])
def test_the_vectorised_bezier_has_the_frame_loops_bits(rng, kind, frames, handles, monkeypatch):
    """A CPU Bezier of GATHERED_MIN_SAMPLES samples or more (plan loop "gathered",
    warpquat._gathered), its handles made where it samples (a one-call Bezier's) or read
    from its tables (a sampler's for calls to come), gives the frame loop's bits: where its
    polynomials hold (every sample of a walk) and where it evaluates a sample again (wild
    keys: arcs past their ranges); frames between keys alone, or mixed with frames on keys
    and outside them (copies of the keys); uneven times, fractions 1/2, in many launches
    with a short last one and over threads; and the float64 curve."""
    from warpquat import _gathered

    keys = walk(rng, 300, 64, step=0.01) if kind == "walk" else random_unit_quats(rng, (300, 64), np.float32)
    key_times = np.cumsum(rng.uniform(0.5, 1.5, 300) if kind == "walk" else rng.uniform(0.2, 3.0, 300))
    times = rng.uniform(key_times[0], key_times[-1], 600)
    if frames == "mixed":
        times = np.concatenate([[key_times[0] - 1, key_times[-1] + 1], key_times[::5],
                                (key_times[:-1] + key_times[1:])[::3] / 2, times])
    sampler = wq.Sampler(keys, key_times, method="bezier", device="cpu", threads=2)
    plan = sampler.plan(times.size, single_use=handles == "window")
    if kind == "wild":  # most steps too wide for it: the frame loop's plan; asked for, the gathered loop's bits
        assert plan.loop == "frames" and sampler._wide_steps > 0.5
        plan = plan._replace(loop="gathered", handles=handles)
    assert plan.loop == "gathered" and plan.handles == handles and "gathered loop" in str(plan)
    st = wp.array(wq.snap_times(times, key_times), dtype=wp.float64, device="cpu")
    want = sampler.sample_device(st, plan=plan._replace(loop="frames")).numpy()
    monkeypatch.setattr(_gathered, "GATHER_BYTES", 64 * 64 * 7)  # 7 frames a launch
    out = wp.empty((times.size, 64), dtype=wp.quatf, device="cpu")
    tables = sampler.handles if handles == "tables" else None
    again = _gathered.sample_gathered(sampler._keys, tables, sampler._key_times, st, out)
    assert (again > 0) == (kind == "wild"), again
    assert np.array_equal(out.numpy().view(np.uint32), want.view(np.uint32))
    threaded = sampler.sample_device(st, plan=plan).numpy()  # two frame ranges on two threads
    assert np.array_equal(threaded.view(np.uint32), want.view(np.uint32))
    strided = wp.empty((times.size, 128), dtype=wp.quatf, device="cpu")[:, ::2]  # not contiguous: sampled beside
    _gathered.sample_gathered(sampler._keys, tables, sampler._key_times, st, strided)
    assert np.array_equal(strided.numpy().view(np.uint32), want.view(np.uint32))
    reference = R.sample(keys.astype(np.float64), key_times, times, method="bezier")
    assert R.rotation_angle(threaded, reference).max() < (2e-6 if kind == "walk" else 2e-5)
