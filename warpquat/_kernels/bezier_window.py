"""The one-call Bezier's kernels, whose control points are made where they sample from each
segment's window of keys (plan handles "window"): the window's evaluation in the frame and
segment loops (the CPU's calls under GATHERED_MIN_SAMPLES samples, and where the vectorised
loop does not hold) and CUDA's exact arc Bezier made once a segment. A Warp module of
their own, apart from .bezier's tables and their kernels: a one-call Bezier defines,
hashes and loads these alone (.bezier's definitions take 0.2-0.3 s)."""

from typing import Any

import warp as wp

from .._math import arc_perpendicular, q_bezier_arcs, q_hemisphere
from .bezier_curve import TIME_RULE_POLY, WINDOW_FRACTION, TimeRule, arc_tables, blended_velocity, evaluate_window
from .lookup import checked_key, next_frame, sampling_args, sampling_kernels, segment_at
from .overloads import declare

# forward-only kernels: no adjoints to generate, so the module compiles in about half the time
wp.set_module_options({"enable_backward": False})


def window_arcs_kernel(rule: TimeRule, *, checked: bool):
    """The one-call exact arc Bezier's segment loop (plan handles "window" in the arc form,
    CUDA's one-shot; one joint a thread, fper frames): each segment's control points (the
    time rule's handles as window_evaluation makes them) and the arc constants of its first
    de Casteljau level (as bezier_arcs builds them) made from its window of keys once a
    segment, then its
    frames evaluated as the arc tables' kernel evaluates them (near inner levels). Where a
    thread's next segment follows its last one, that segment's log (the new segment's own)
    and its next key's velocity (the new first key's) carry over: one log and one velocity
    a segment, not three and two (the same bits: the logs and velocities are of relative
    rotations, the same whichever hemisphere a window gives its keys; an H100's kernel
    alone 7-8% faster, with 256 frames a thread). The tables' curve to the bit but for the
    sign (their alignment along every key; here q_i's hemisphere is the key's as stored),
    with no alignment, handle or arc tables built. `checked`: over keys as given (layout
    "keys_checked"), each checked and made unit where read (lookup.checked_key)."""
    segment_log, handle_at = rule.segment_log, rule.handle_at
    evaluate = arc_tables(q_bezier_arcs)

    @wp.func
    def key_at(keys: wp.array2d(dtype=wp.quatf), k: int, j: int, first_bad: wp.array2d(dtype=wp.int32)):
        if wp.static(checked):
            return checked_key(keys, k, j, first_bad)
        return keys[k, j]

    @wp.kernel(module=__name__, enable_backward=False)
    def sample(keys: wp.array2d(dtype=Any), first_bad: wp.array2d(dtype=wp.int32), b: wp.array2d(dtype=Any),
               c: wp.array3d(dtype=Any), d: wp.array2d(dtype=Any), key_times: wp.array(dtype=wp.float64),
               sample_times: wp.array(dtype=wp.float64), fper: int, jper: int, out: wp.array2d(dtype=Any)):
        g, j = wp.tid()
        last = keys.shape[0] - 1
        f = g * fper
        f_end = wp.min(f + fper, out.shape[0])
        i = int(0)
        previous = int(-2)
        zero = wp.float64(0.0)
        carried_log = wp.quatf()
        carried_velocity = wp.quatf()
        while f < f_end:
            t = sample_times[f]
            i, lo, hi, inv = segment_at(key_times, t, i)
            i1 = wp.min(i + 1, last)
            i0, i2 = wp.max(i - 1, 0), wp.min(i1 + 1, last)
            hm = key_times[i] - key_times[i0]
            h0 = key_times[i1] - key_times[i]
            hp = key_times[i2] - key_times[i1]
            q0 = key_at(keys, i, j, first_bad)
            q1 = q_hemisphere(q0, key_at(keys, i1, j, first_bad))
            q2 = q_hemisphere(q1, key_at(keys, i2, j, first_bad))
            l0 = carried_log
            w0 = carried_velocity
            if not (i == previous + 1 and h0 > zero):  # else the last segment's log and velocity
                qm = q_hemisphere(q0, key_at(keys, i0, j, first_bad))
                l0 = segment_log(q0, q1)
                lm = l0  # read only where its interval is not 0
                if hm > zero:
                    lm = segment_log(qm, q0)
                w0 = blended_velocity(q0, lm, l0, hm, h0)
            lp = l0
            if hp > zero:
                lp = segment_log(q1, q2)
            w1 = blended_velocity(q1, l0, lp, h0, hp)
            a = handle_at(q0, w0, WINDOW_FRACTION * h0)
            b1 = handle_at(q1, w1, -WINDOW_FRACTION * h0)
            p01, w01 = arc_perpendicular(q0, a)
            p12, w12 = arc_perpendicular(a, b1)
            p23, w23 = arc_perpendicular(b1, q1)
            segment = (q0, a, b1, p01, p12, p23, wp.vector(w01, w12, w23))
            previous = i
            carried_log = lp
            carried_velocity = w1
            more = bool(True)
            while more:
                out[f, j] = evaluate(segment, (t - lo) * inv)
                f, t, more = next_frame(sample_times, f, f_end, lo, hi)

    return sample


#: the window's evaluation (bezier_curve.evaluate_window) in the frame and segment loops
sample_bezier_window, sample_bezier_window_by_segment = sampling_kernels(evaluate_window, "key_window",
                                                                         module=__name__)
#: the arc Bezier with its near inner levels made once a segment from its window (plan
#: handles "window" in the arc form: CUDA's one-shot exact Bezier), in the segment loop alone,
#: over prepared keys and over keys as given, each checked and made unit where read (plan
#: key_check "where_read")
sample_bezier_window_arcs_by_segment, sample_bezier_window_arcs_checked_by_segment = (
    window_arcs_kernel(TIME_RULE_POLY, checked=checked) for checked in (False, True))


def _declare_overloads():
    for k in (sample_bezier_window, sample_bezier_window_by_segment):
        declare(k, wp.quatf, sampling_args("key_window", wp.quatf))
    for k in (sample_bezier_window_arcs_by_segment, sample_bezier_window_arcs_checked_by_segment):
        declare(k, wp.quatf, sampling_args("keys_checked", wp.quatf))  # keys, first_bad (None where prepared)


_declare_overloads()
