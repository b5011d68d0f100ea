"""The CPU's one-shot Bezier with its handles made where it samples (plan handles "window",
loop "gathered"), in the one shape of kernel that Warp's CPU back end vectorises: a thread a
sample reading and writing flat arrays at its own index, no loop, no branch, no store under
a condition (LLVM then runs 8-16 samples at once, about 10x the frame loop's scalar code).

The host gathers each frame's four window rows of keys (q_{i-1}, q_i, q_{i+1}, q_{i+2}, all
joints) into flat buffers; window_by_polynomial evaluates every sample with the polynomial
logs, exps and four-term SLERPs of the frame loop's evaluation (bezier.evaluate_window),
both sides of each of its branches computed and one selected, and flags a sample where one
of those polynomials leaves its range; the flagged samples are evaluated again by
bezier.evaluate_window itself. Every sample has the frame loop's bits.
"""

import warp as wp

from .._math import (
    bezier_poly_near_by_polynomial,
    exp_vector_by_polynomial,
    log_vector_by_polynomial,
    q_conj,
    q_hemisphere,
    q_mul,
    q_select,
)
from .bezier import WINDOW_FRACTION, blended_velocity, evaluate_window
from .lookup import even_keys_hint, segment_at

# forward-only kernels: no adjoints to generate, so the module compiles in about half the time
wp.set_module_options({"enable_backward": False})


@wp.func
def window_by_polynomial(before: wp.quatf, q0: wp.quatf, next_key: wp.quatf, after: wp.quatf, hm: wp.float64,
                         h0: wp.float64, hp: wp.float64, u: wp.float64):
    """(bezier.evaluate_window's sample from the window's keys and intervals, whether its
    bits are that evaluation's): every polynomial in its range, or u = 0 (the key)."""
    zero = wp.float64(0.0)
    qm = q_hemisphere(q0, before)
    q1 = q_hemisphere(q0, next_key)
    q2 = q_hemisphere(q1, after)
    l0, holds_0 = log_vector_by_polynomial(q_mul(q_conj(q0), q1))
    lm, holds_m = log_vector_by_polynomial(q_mul(q_conj(qm), q0))
    lp, holds_p = log_vector_by_polynomial(q_mul(q_conj(q1), q2))
    lm = q_select(hm > zero, lm, l0)  # the evaluation reads these logs only where their interval is not 0
    lp = q_select(hp > zero, lp, l0)
    ea, holds_a = exp_vector_by_polynomial(blended_velocity(q0, lm, l0, hm, h0) * wp.float32(WINDOW_FRACTION * h0))
    eb, holds_b = exp_vector_by_polynomial(blended_velocity(q1, l0, lp, h0, hp) * wp.float32(-WINDOW_FRACTION * h0))
    sample, holds_curve = bezier_poly_near_by_polynomial(q0, q_mul(q0, ea), q_mul(q1, eb), q1, wp.float32(u))
    on_key = u == zero
    holds = holds_0 and (holds_m or not hm > zero) and (holds_p or not hp > zero) and holds_a and holds_b
    return q_select(on_key, q0, sample), on_key or (holds and holds_curve)


@wp.kernel
def window_frames(key_times: wp.array(dtype=wp.float64), sample_times: wp.array(dtype=wp.float64),
                  segment: wp.array(dtype=wp.int32), frame_data: wp.array2d(dtype=wp.float64)):
    """Frame f's segment (its first key) and frame_data[f]: the fraction of the way through
    it and the window's three intervals, as the frame loop computes them (segment_at, u =
    (t - lo) inv; an interval past an end is 0)."""
    f = wp.tid()
    t = sample_times[f]
    i, lo, hi, inv = segment_at(key_times, t, even_keys_hint(key_times, t))
    last = key_times.shape[0] - 1
    i1 = wp.min(i + 1, last)
    i0, i2 = wp.max(i - 1, 0), wp.min(i1 + 1, last)
    segment[f] = wp.int32(i)
    frame_data[f, 0] = (t - lo) * inv
    frame_data[f, 1] = key_times[i] - key_times[i0]
    frame_data[f, 2] = key_times[i1] - key_times[i]
    frame_data[f, 3] = key_times[i2] - key_times[i1]


@wp.func
def row_key(rows: wp.array(dtype=wp.float32), n: int):
    return wp.quatf(rows[4 * n], rows[4 * n + 1], rows[4 * n + 2], rows[4 * n + 3])


@wp.kernel
def sample_window_gathered(before: wp.array(dtype=wp.float32), keys: wp.array(dtype=wp.float32),
                           next_keys: wp.array(dtype=wp.float32), after: wp.array(dtype=wp.float32),
                           frame_data: wp.array(dtype=wp.float64), first_frame: int, joints: int,
                           out: wp.array(dtype=wp.float32)):
    """Sample n of the frames gathered from first_frame on (frame f = first_frame + n //
    joints, joint n mod joints) from their window rows (the keys before, at, after and two
    after the segment's start, flat x, y, z, w of every joint a frame) and
    frame_data[4f..4f+3] (window_frames): its quaternion to out[4n..4n+3] (the flat rows of
    those frames), with w NaN where bezier.evaluate_window must evaluate it. Four row
    arrays and one of frame data read, one written: with a second output (flags), or the
    rows in one array, LLVM's runtime checks that the arrays do not overlap pass its limit
    and it leaves the loop scalar (about 110 ns a sample against 26 here)."""
    n = wp.tid()
    d = 4 * (first_frame + n // joints)
    q, holds = window_by_polynomial(row_key(before, n), row_key(keys, n), row_key(next_keys, n), row_key(after, n),
                                    frame_data[d + 1], frame_data[d + 2], frame_data[d + 3], frame_data[d])
    out[4 * n] = q[0]
    out[4 * n + 1] = q[1]
    out[4 * n + 2] = q[2]
    out[4 * n + 3] = wp.where(holds, q[3], wp.float32(wp.nan))


@wp.kernel
def sample_window_listed(keys: wp.array2d(dtype=wp.quatf), segment: wp.array(dtype=wp.int32),
                         frame_data: wp.array2d(dtype=wp.float64), listed: wp.array(dtype=wp.int32),
                         out: wp.array2d(dtype=wp.quatf)):
    """The listed samples (flat f * J + j over the range's frames) by bezier.evaluate_window,
    from the keys themselves."""
    n = listed[wp.tid()]
    joints = keys.shape[1]
    f = n // joints
    j = n - f * joints
    last = keys.shape[0] - 1
    i = int(segment[f])
    i1 = wp.min(i + 1, last)
    i0, i2 = wp.max(i - 1, 0), wp.min(i1 + 1, last)
    window = (keys[i0, j], keys[i, j], keys[i1, j], keys[i2, j], frame_data[f, 1], frame_data[f, 2], frame_data[f, 3])
    out[f, j] = evaluate_window(window, frame_data[f, 0])
