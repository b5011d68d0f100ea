"""The CPU's exact Bezier in the one shape of kernel that Warp's CPU back end vectorises
(plan loop "gathered", warpquat._gathered): a thread a sample reading and writing flat
arrays at its own index, no loop, no branch, no store under a condition (LLVM then runs
8-16 samples at once, 2-4x the frame loop's scalar code).

The host gathers each frame's four rows of control data (all joints) into flat buffers:
the window of keys around its segment (q_{i-1}, q_i, q_{i+1}, q_{i+2}: handles made where
it samples, plan handles "window") or the segment's key, handles and next key from the
tables (q_i, a_i, b_{i+1}, q_{i+1}: "tables"). The kernels evaluate every sample with the
polynomial logs, exps and four-term SLERPs of the frame loop's evaluation
(bezier_curve.evaluate_window; bezier_curve.control_points(q_bezier_poly_near)), both sides of each
of its branches computed and one selected, and mark a sample (w NaN) where one of those
polynomials leaves its range; the marked samples are evaluated again by the frame loop's
evaluation itself. Every sample has the frame loop's bits.
"""

import warp as wp

from .._math import (
    SHORT_SLERP_DOT,
    bezier_poly_near_by_polynomial,
    exp_vector_by_polynomial,
    log_vector_by_polynomial,
    q_bezier_poly_near,
    q_conj,
    q_dot,
    q_hemisphere,
    q_mul,
    q_select,
)
from .bezier_curve import WINDOW_FRACTION, blended_velocity, control_points, evaluate_window
from .lookup import even_keys_hint, segment_at

# forward-only kernels: no adjoints to generate, so the module compiles in about half the time
wp.set_module_options({"enable_backward": False})

#: the frame loop's evaluation of the tables' polynomial Bezier (layout "handles")
evaluate_handles = control_points(q_bezier_poly_near)


@wp.func
def window_by_polynomial(before: wp.quatf, q0: wp.quatf, next_key: wp.quatf, after: wp.quatf, hm: wp.float64,
                         h0: wp.float64, hp: wp.float64, u: wp.float64):
    """(bezier_curve.evaluate_window's sample from the window's keys and intervals, whether its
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
def flag_wide_steps(before: wp.array(dtype=wp.float32), after: wp.array(dtype=wp.float32),
                    flags: wp.array(dtype=wp.uint8)):
    """flags[n] 1 where the keys before[4n..4n+3] and after[4n..4n+3] (a key and the next,
    flat views of the keys from row 0 and from row 1) lie farther apart than a four-term
    SLERP reaches (14 degrees in 4D): where the vectorised Bezier evaluates its samples
    again."""
    n = wp.tid()
    d = q_dot(row_key(before, n), row_key(after, n))
    flags[n] = wp.where(wp.abs(d) - wp.float32(1.0) > wp.float32(SHORT_SLERP_DOT), wp.uint8(0), wp.uint8(1))


@wp.kernel
def sample_window_gathered(before: wp.array(dtype=wp.float32), keys: wp.array(dtype=wp.float32),
                           next_keys: wp.array(dtype=wp.float32), after: wp.array(dtype=wp.float32),
                           frame_data: wp.array(dtype=wp.float64), first_frame: int, joints: int,
                           out: wp.array(dtype=wp.float32)):
    """Sample n of the frames gathered from first_frame on (frame f = first_frame + n //
    joints, joint n mod joints) from their window rows (the keys before, at, after and two
    after the segment's start, flat x, y, z, w of every joint a frame) and
    frame_data[4f..4f+3] (window_frames): its quaternion to out[4n..4n+3] (the flat rows of
    those frames), with w NaN where bezier_curve.evaluate_window must evaluate it. Four row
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
    """The listed samples (flat f * J + j over the range's frames) by bezier_curve.evaluate_window,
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


@wp.kernel
def sample_handles_gathered(keys: wp.array(dtype=wp.float32), out_handles: wp.array(dtype=wp.float32),
                            in_handles: wp.array(dtype=wp.float32), next_keys: wp.array(dtype=wp.float32),
                            frame_data: wp.array(dtype=wp.float64), first_frame: int, joints: int,
                            out: wp.array(dtype=wp.float32)):
    """The Bezier from its tables (layout "handles": q_i, a_i, b_{i+1}, q_{i+1} gathered a row
    of every joint a frame, as sample_window_gathered gathers its window) where every one of
    q_bezier_poly_near's SLERPs takes four series terms (the frame loop's evaluation,
    bezier_curve.control_points(q_bezier_poly_near)); w NaN where one does not."""
    n = wp.tid()
    u = frame_data[4 * (first_frame + n // joints)]
    q0 = row_key(keys, n)
    sample, holds = bezier_poly_near_by_polynomial(q0, row_key(out_handles, n), row_key(in_handles, n),
                                                   row_key(next_keys, n), wp.float32(u))
    on_key = u == wp.float64(0.0)
    q = q_select(on_key, q0, sample)
    out[4 * n] = q[0]
    out[4 * n + 1] = q[1]
    out[4 * n + 2] = q[2]
    out[4 * n + 3] = wp.where(on_key or holds, q[3], wp.float32(wp.nan))


@wp.kernel
def sample_handles_listed(keys: wp.array2d(dtype=wp.quatf), out_handles: wp.array2d(dtype=wp.quatf),
                          in_handles: wp.array2d(dtype=wp.quatf), segment: wp.array(dtype=wp.int32),
                          frame_data: wp.array2d(dtype=wp.float64), listed: wp.array(dtype=wp.int32),
                          out: wp.array2d(dtype=wp.quatf)):
    """The listed samples (flat f * J + j over the range's frames) by the frame loop's
    evaluation of the tables, bezier_curve.control_points(q_bezier_poly_near)."""
    n = listed[wp.tid()]
    joints = keys.shape[1]
    f = n // joints
    j = n - f * joints
    i = int(segment[f])
    i1 = wp.min(i + 1, keys.shape[0] - 1)
    out[f, j] = evaluate_handles((keys[i, j], out_handles[i, j], in_handles[i1, j], keys[i1, j]), frame_data[f, 0])
