"""The Bezier fitted once per segment (bezier_evaluation="fitted" and "auto")."""

import numpy as np
import pytest

import warpquat as wq
from warpquat import reference as R

from .conftest import random_unit_quats


def smooth_keys(rng, keys=40, joints=24, step=0.05):
    """A random walk of about `step` (4D) a key from random starts, float32, uneven times."""
    q = random_unit_quats(rng, (1, joints)) + np.cumsum(rng.normal(size=(keys, joints, 4)) * step / 2, axis=0)
    q = R.normalize(q) * np.where(rng.random((keys, joints, 1)) < 0.2, -1.0, 1.0)  # sign flips too
    return q.astype(np.float32), np.cumsum(rng.uniform(0.4, 2.0, size=keys))


def test_fitted_matches_the_float64_curve_on_smooth_keys(rng):
    keys, key_times = smooth_keys(rng)
    times = np.concatenate([rng.uniform(key_times[0], key_times[-1], 5000), key_times,
                            [key_times[0] - 3.0, key_times[-1] + 2.0]])
    sampler = wq.Sampler(keys, key_times, method="bezier", bezier_evaluation="fitted", device="cpu")
    out = sampler(times)
    ref = R.sample(keys.astype(np.float64), key_times, times, method="bezier")
    assert R.rotation_angle(out, ref).max() < 1e-6
    fit = sampler.fit_summary()
    # short legs: the six-term fit, every segment in as many pieces on the CPU's frame loop
    assert fit.terms == wq.fitting.FIT_LOW_TERMS and (fit.pieces == fit.rows).all()
    assert fit.total == fit.rows * (keys.shape[0] - 1) * keys.shape[1] and fit.misses <= 0.01 * fit.total
    np.testing.assert_allclose(np.linalg.norm(out, axis=-1), 1.0, atol=1e-6)
    # through every key, and the first and last key held outside the key range
    assert R.rotation_angle(out[5000:5000 + keys.shape[0]], keys).max() < 1e-6
    assert R.rotation_angle(out[-2:], keys[[0, -1]]).max() < 1e-6


def test_fitted_curve_is_continuous_across_keys(rng):
    """Neighbouring segments are fitted apart; at each inner key their ends meet, and the
    angular speed just before a key matches the speed just after it."""
    keys, key_times = smooth_keys(rng, keys=12, joints=8)
    h = 1e-3
    times = np.stack([key_times[1:-1] - h, key_times[1:-1], key_times[1:-1] + h], -1).ravel()
    out = wq.sample(keys, key_times, times, method="bezier", bezier_evaluation="fitted", device="cpu")
    out = out.astype(np.float64).reshape(-1, 3, keys.shape[1], 4)
    before = R.rotation_angle(out[:, 0], out[:, 1]) / h
    after = R.rotation_angle(out[:, 1], out[:, 2]) / h
    assert np.abs(before - after).max() < 1e-2 * before.max()
    assert R.rotation_angle(out[:, 1], keys[1:-1]).max() < 1e-6


def longest_legs(keys, key_times):
    """Each segment's longest control leg (4D angle, rad) from the float64 reference handles."""
    q, a, b = R.bezier_handles(keys, key_times)
    legs = [(q[:-1], a[:-1]), (a[:-1], b[1:]), (b[1:], q[1:])]
    return np.max([np.arccos(np.minimum(np.abs(R.dot(x, y)), 1.0)) for x, y in legs], axis=0)


def test_independent_random_keys_fit_in_pieces_by_their_legs(rng):
    """Independent random keys (arcs up to 180 degrees 4D, long control legs): where a
    thread samples one joint, each segment is fitted in one piece where its control legs
    are short, else in two halves; they pass their checks, within the exact curve's
    accuracy. The CPU's frame loop cuts every segment in two."""
    keys = random_unit_quats(rng, (30, 32), np.float32)
    key_times = np.cumsum(rng.uniform(0.5, 1.5, size=30))
    times = np.concatenate([rng.uniform(key_times[0], key_times[-1], 6000), key_times])
    uniform = wq.Sampler(keys, key_times, method="bezier", bezier_evaluation="fitted", device="cpu")
    assert uniform.fit_misses()[1] == 2 * 29 * 32 and (uniform.fit_summary().pieces == 2).all()
    sampler = wq.Sampler(keys, key_times, method="bezier", bezier_evaluation="fitted", device="cpu", block=(32, 1))
    misses, pieces = sampler.fit_misses()
    (one, one_piece_leg), (two, _) = wq.fitting.FIT_PIECES
    legs = longest_legs(keys, key_times)
    expected = np.where(legs <= one_piece_leg, one, two)
    chosen = sampler.fit_summary().pieces
    clear = np.abs(legs - one_piece_leg) > 1e-5  # float32 legs may fall either side of it
    assert np.array_equal(chosen[clear], expected[clear]) and 0 < (expected == 1).sum() < expected.size
    assert sampler.fit_summary().rows == two and pieces == chosen.sum() and misses <= 0.01 * pieces
    out = sampler(times)
    ref = R.sample(keys.astype(np.float64), key_times, times, method="bezier")
    assert R.rotation_angle(out, ref).max() < 1e-6
    # continuous where the halves meet: at mid-segment times the two sides agree
    mid = (key_times[:-1] + key_times[1:]) / 2
    h = 1e-4 * np.diff(key_times).min()
    around = sampler(np.stack([mid - h, mid + h], -1).ravel()).astype(np.float64).reshape(-1, 2, 32, 4)
    speed = R.rotation_angle(around[:, 0], around[:, 1]) / (2 * h)
    ref_speed = R.rotation_angle(*[R.sample(keys.astype(np.float64), key_times, mid + d, method="bezier")
                                   for d in (-h, h)]) / (2 * h)
    np.testing.assert_allclose(speed, ref_speed, rtol=0.05, atol=0.05)


def test_pieces_whose_fit_fails_are_evaluated_exactly(rng, monkeypatch):
    """The same keys fitted in one piece a segment: many fits fail their check, and the
    result is still within the exact curve's accuracy class."""
    monkeypatch.setattr(wq.fitting, "FIT_PIECES", ((1, 0.6),))
    keys = random_unit_quats(rng, (30, 32), np.float32)
    key_times = np.cumsum(rng.uniform(0.5, 1.5, size=30))
    times = rng.uniform(key_times[0], key_times[-1], 6000)
    sampler = wq.Sampler(keys, key_times, method="bezier", bezier_evaluation="fitted", device="cpu")
    misses, pieces = sampler.fit_misses()
    assert pieces == 29 * 32 and 0.05 * pieces < misses < pieces  # some pass, many fail
    ref = R.sample(keys.astype(np.float64), key_times, times, method="bezier")
    assert R.rotation_angle(sampler(times), ref).max() < 1.5e-6


def test_auto_fits_dense_calls_only(rng, monkeypatch):
    keys, key_times = smooth_keys(rng, keys=20, joints=16)
    sparse = np.linspace(key_times[0], key_times[-1], 20 * 8)  # 8 frames a key
    dense = np.linspace(key_times[0], key_times[-1], 20 * wq.fitting.FIT_DENSITY)
    denser = np.linspace(key_times[0], key_times[-1], 20 * 2 * wq.fitting.FIT_DENSITY)

    def run(k, evaluation, times):
        return wq.Sampler(k, key_times, method="bezier", bezier_evaluation=evaluation, device="cpu")(times)

    assert np.array_equal(run(keys, "auto", dense), run(keys, "fitted", dense))
    assert not np.array_equal(run(keys, "auto", dense), run(keys, "exact", dense))
    assert np.array_equal(run(keys, "auto", sparse), run(keys, "exact", sparse))
    # independent random keys: long legs, so two pieces a segment, which take twice the frames
    wild = random_unit_quats(rng, (20, 16), np.float32)
    sampler = wq.Sampler(wild, key_times, method="bezier", device="cpu")
    assert np.array_equal(sampler(dense), run(wild, "exact", dense))
    assert sampler.fit_summary(build=False) is None and sampler.plan(dense.size).bezier == "exact"  # not built
    assert sampler.plan(denser.size).bezier == "fitted"
    assert np.array_equal(sampler(denser), run(wild, "fitted", denser))
    assert sampler.fit_summary(build=False).rows == 2  # rows a segment: some segments take two pieces
    # with one piece a segment only, those legs mean the fit is not even built
    monkeypatch.setattr(wq.fitting, "FIT_PIECES", ((1, 0.6),))
    sampler = wq.Sampler(wild, key_times, method="bezier", device="cpu")
    assert np.array_equal(sampler(denser), run(wild, "exact", denser))
    assert sampler.fit_summary(build=False) is None
    misses, pieces = sampler.fit_misses()  # built on request, and indeed often failing
    assert misses > 0.2 * pieces
    assert sampler(denser).shape == denser.shape + (16, 4) and sampler.fit_misses() == (misses, pieces)


@pytest.mark.parametrize("fit_pieces", ["uniform", "per_segment"])
def test_fitted_kernels_agree_bit_for_bit(rng, fit_pieces):
    """The frame-by-frame kernel (CPU default) and the segment-by-segment one (CUDA's), on
    the same tables (a plan's fit_pieces): every segment in two pieces (the CPU's) or each
    in its own; sample times that go back within a segment (from its second piece into its
    first) too."""
    import warp as wp

    keys, key_times = smooth_keys(rng, keys=10, joints=40)
    keys[:, 20:] = random_unit_quats(rng, (10, 20), np.float32)  # one or two pieces a segment, some failing
    ramp = np.sort(rng.uniform(key_times[0] - 1, key_times[-1] + 1, 1500))
    times = np.concatenate([ramp, ramp[::-1], rng.uniform(key_times[0], key_times[-1], 500)])  # jumps back too
    on_device = wp.array(times, dtype=wp.float64, device="cpu")
    samplers = [wq.Sampler(keys, key_times, method="bezier", bezier_evaluation="fitted", device="cpu", block=b,
                           handles="shoemake", handle_fraction=1.0) for b in (None, (32, 1), (7, 3))]
    plans = [s.plan(times.size)._replace(fit_pieces=fit_pieces) for s in samplers]
    assert [p.loop for p in plans] == ["frames", "segments", "frames"]
    runs = [s.sample_device(on_device, plan=p).numpy() for s, p in zip(samplers, plans)]
    fit = samplers[0].fit_summary()
    assert fit.rows == 2 and fit.misses > 0
    assert ((fit.pieces == 1).any() and (fit.pieces == 2).any()) if fit_pieces == "per_segment" else \
        (fit.pieces == 2).all()
    assert np.array_equal(runs[0], runs[1]) and np.array_equal(runs[0], runs[2])
    with pytest.raises(ValueError, match="fit_pieces 'none' does not go with bezier 'fitted'"):
        samplers[0].sample_device(on_device, plan=plans[0]._replace(fit_pieces="none"))


def test_fitted_is_float32_only_and_checked():
    keys = np.tile(np.array([0.0, 0.0, 0.0, 1.0]), (3, 2, 1))
    with pytest.raises(ValueError, match="float32 algorithm; got float64"):
        wq.Sampler(keys, [0.0, 1.0, 2.0], method="bezier", bezier_evaluation="fitted")
    with pytest.raises(ValueError, match="bezier_evaluation must be one of auto, exact, fitted; got 'fast'"):
        wq.Sampler(keys, [0.0, 1.0, 2.0], method="bezier", bezier_evaluation="fast")
    # float64 and other methods: "auto" is the exact curve, no fit exists
    with pytest.raises(ValueError, match="float32 method='bezier' only"):
        wq.Sampler(keys, [0.0, 1.0, 2.0], method="bezier").fit_misses()


def test_the_lean_loop_and_the_plain_loop_write_the_same_bits(rng):
    """One joint a thread (CUDA's block): the lean loop with its piece switch (16-byte stores,
    for outputs Warp allocates) and the plain loop (for a caller's output whose rows are not
    16-byte aligned) write the same bits, on keys where some pieces fail their check, for
    ten terms and six, over times that run forward and back."""
    import warp as wp

    keys = random_unit_quats(rng, (12, 40), np.float32)
    keys[:, :20] = smooth_keys(rng, keys=12, joints=20)[0]  # half the joints fit, some of the rest not
    key_times = np.cumsum(rng.uniform(0.5, 1.5, size=12))
    ramp = np.linspace(key_times[0] - 1, key_times[-1] + 1, 1500)
    times = wp.array(np.concatenate([ramp, ramp[::-1]]), dtype=wp.float64, device="cpu")
    literal = dict(handles="shoemake", handle_fraction=1.0)  # far-reaching legs: some pieces fail
    short = smooth_keys(rng, keys=12, joints=40, step=0.03)[0]
    for sampler_keys, options, terms in ((keys, literal, 10), (short, {}, 6)):
        sampler = wq.Sampler(sampler_keys, key_times, method="bezier", bezier_evaluation="fitted", device="cpu",
                             block=(32, 1), **options)
        misses, pieces = sampler.fit_misses()
        assert sampler.fit_summary().terms == terms and (misses > 0) == (terms == 10)
        lean = sampler.sample_device(times).numpy()  # Warp's own allocation: aligned
        backing = np.full(3000 * 40 * 4 + 1, np.nan, dtype=np.float32)[1:]  # 4 bytes past alignment
        unaligned = wp.array(backing.reshape(3000, 40, 4), dtype=wp.quatf, device="cpu", copy=False)
        assert unaligned.ptr % 16 != 0
        plain = sampler.sample_device(times, unaligned).numpy()
        assert np.array_equal(plain, lean)


def test_fit_built_over_threads_equals_one_thread(rng):
    """On the CPU a large fit is built over slices of joints in parallel."""
    keys, key_times = smooth_keys(rng, keys=64, joints=160)  # 10,240 segments: two slices
    times = rng.uniform(key_times[0], key_times[-1], 500)
    one, two = (wq.Sampler(keys, key_times, method="bezier", bezier_evaluation="fitted", device="cpu", threads=n)
                for n in (1, 2))
    assert np.array_equal(one(times), two(times))
    assert one.fit_misses() == two.fit_misses()


@pytest.mark.parametrize("step", [0.05, 0.8])
def test_the_control_legs_statistics_of_one_launch_are_numpys_of_the_arc_tables(rng, step):
    # the longest control leg (the plan's inner levels) and the segments past each of the
    # schemes' legs (the fit's layout), all from one launch: NumPy's over the same tables
    keys, key_times = smooth_keys(rng, keys=300, joints=7, step=step)
    sampler = wq.Sampler(keys, key_times, method="bezier", device="cpu")
    angle = sampler._arc_tables(leg_counts=True)[4].numpy()  # (K, J, 3): W01, W12, W23
    longest = angle.max(axis=-1)
    assert sampler._longest_leg == longest.max()
    legs = wq.fitting._fit_legs(wq.fitting._fit_schemes())
    assert sampler._leg_counts == {leg: int((longest[:-1] > np.float32(leg)).sum()) for leg in legs}
    segments = (keys.shape[0] - 1) * keys.shape[1]
    assert 0 < sampler._leg_counts[legs[0]] < segments  # the counts tell the keys apart
