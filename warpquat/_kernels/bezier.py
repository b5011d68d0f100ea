"""The Bezier of SLERPs: hemisphere alignment, the handles, its arc tables and its exact
sampling kernels (de Casteljau's six SLERPs a sample; the fitted curve is in .fit), each
sampling family defined where a call first asks for it (FAMILIES)."""

import threading
from typing import Any

import warp as wp

from .._math import (
    arc_perpendicular,
    q_bezier,
    q_bezier_arcs,
    q_bezier_arcs_full,
    q_bezier_arcs_short,
    q_bezier_poly,
    q_bezier_poly_near,
    q_bisect,
    q_dot,
    q_double,
    q_hemisphere,
    q_slerp,
)
from .bezier_curve import (
    TIME_RULE,
    TIME_RULE_POLY,
    TimeRule,
    arc_tables,
    blended_velocity,
    control_points,
)
from .lookup import sampling_args, sampling_kernels
from .overloads import declare

# forward-only kernels: no adjoints to generate, so the module compiles in about half the time
wp.set_module_options({"enable_backward": False})


# ---------------------------------------------------------------- sampling
# The Bezier's families for lookup's loop skeletons (sampling_kernel): segment i runs q_i,
# a_i, b_{i+1}, q_{i+1} (keys already hemisphere-aligned); their evaluations, the handle
# rule's pieces and the window's evaluation are in .bezier_curve.
@wp.kernel
def bezier_arcs(
    keys: wp.array2d(dtype=Any),
    handle_out: wp.array2d(dtype=Any),
    handle_in: wp.array2d(dtype=Any),
    perp: wp.array3d(dtype=Any),
    angle: wp.array2d(dtype=Any),
):
    """Per segment and joint: the arc constants of the three first-level SLERPs
    (q_n, a_n), (a_n, b_n+1), (b_n+1, q_n+1); angle holds (W01, W12, W23)."""
    k, j = wp.tid()
    k1 = wp.min(k + 1, keys.shape[0] - 1)
    q0 = keys[k, j]
    a = handle_out[k, j]
    b = handle_in[k1, j]
    p01, w01 = arc_perpendicular(q0, a)
    p12, w12 = arc_perpendicular(a, b)
    p23, w23 = arc_perpendicular(b, keys[k1, j])
    perp[k, j, 0] = p01
    perp[k, j, 1] = p12
    perp[k, j, 2] = p23
    angle[k, j] = wp.vector(w01, w12, w23)


#: keys a thread of leg_statistics walks: its counts and longest leg are added once, not
#: once a segment (a GPU's atomics on a few addresses from every segment of a wild
#: 10-million-key table serialise)
KEYS_PER_STATS_THREAD = 32
#: the most thresholds leg_statistics counts in one launch
MAX_LEG_THRESHOLDS = 4


@wp.kernel
def leg_statistics(angle: wp.array2d(dtype=wp.vec3f), thresholds: wp.array(dtype=wp.float32),
                   longest: wp.array(dtype=wp.float32), longer: wp.array(dtype=wp.int32)):
    """The longest of the Bezier's control-leg angles (W01, W12, W23) into longest[0] (0 or
    more to start with), and for each of the (at most MAX_LEG_THRESHOLDS) thresholds[n] the
    segments (not the last key's row) with a leg longer than it added into longer[n];
    thread (c, j) takes joint j's keys c * KEYS_PER_STATS_THREAD up to the next thread's,
    and skips its atomic max where longest[0] holds as long a leg already (a stale read
    only costs an atomic)."""
    c, j = wp.tid()
    rows = angle.shape[0]
    k = c * KEYS_PER_STATS_THREAD
    k_end = wp.min(k + KEYS_PER_STATS_THREAD, rows)
    n_thresholds = thresholds.shape[0]
    t0, t1, t2, t3 = wp.float32(3.0e38), wp.float32(3.0e38), wp.float32(3.0e38), wp.float32(3.0e38)
    if n_thresholds > 0:
        t0 = thresholds[0]
    if n_thresholds > 1:
        t1 = thresholds[1]
    if n_thresholds > 2:
        t2 = thresholds[2]
    if n_thresholds > 3:
        t3 = thresholds[3]
    most = wp.float32(0.0)
    n0, n1, n2, n3 = int(0), int(0), int(0), int(0)
    while k < k_end:  # a while loop: Warp's range loop costs a few instructions an iteration
        w = angle[k, j]
        leg = wp.max(w[0], wp.max(w[1], w[2]))
        most = wp.max(most, leg)
        if k < rows - 1:
            n0 += wp.where(leg > t0, 1, 0)
            n1 += wp.where(leg > t1, 1, 0)
            n2 += wp.where(leg > t2, 1, 0)
            n3 += wp.where(leg > t3, 1, 0)
        k += 1
    if most > longest[0]:
        wp.atomic_max(longest, 0, most)
    counts = wp.vec4i(n0, n1, n2, n3)
    for n in range(n_thresholds):
        if counts[n] > 0:
            wp.atomic_add(longer, n, counts[n])


@wp.kernel
def align_hemispheres(keys: wp.array2d(dtype=Any), aligned: wp.array2d(dtype=Any)):
    """Per joint, flip each key into the hemisphere of the (aligned) key before it: one
    thread walks every joint's keys row by row (the CPU's: a row's joints are independent
    chains, neighbours in memory, where a walk along one joint's keys waits on each step
    and strides over the rows)."""
    joints = keys.shape[1]
    j = int(0)
    while j < joints:  # while loops: Warp's range loop costs a few instructions an iteration
        aligned[0, j] = keys[0, j]
        j += 1
    k = int(1)
    while k < keys.shape[0]:
        j = int(0)
        while j < joints:
            aligned[k, j] = q_hemisphere(aligned[k - 1, j], keys[k, j])
            j += 1
        k += 1


#: keys a thread of the scan's alignment walks (align_chunk_signs, align_from_signs): about
#: the square root of a clip's keys, so that the joint-a-thread pass over the chunks
#: (align_chunk_prefix) is as short as the chunks
KEYS_PER_ALIGN_CHUNK = 128


@wp.func
def hemisphere_sign_after(prev: Any, q: Any, odd: int):
    """Along align_hemispheres, q's sign against its stored value (1: negated, 0: as stored)
    from prev's (`odd`), where prev is the key before q as stored: the dot of -a and b is
    exactly minus that of a and b, so q_hemisphere's test against the aligned key before
    flips with that key's sign. A negative dot negates q against prev's sign; a zero one
    (or NaN: never a checked key's) keeps q as stored whatever that sign was."""
    d = q_dot(prev, q)
    if d < type(d)(0.0):
        return odd ^ 1
    if d > type(d)(0.0):
        return odd
    return 0


@wp.kernel
def align_chunk_signs(keys: wp.array2d(dtype=Any), keys_per_chunk: int, chunk_sign: wp.array2d(dtype=wp.int32)):
    """align_hemispheres as a scan, pass 1 of 3, a thread a chunk and joint (every chunk
    holds a key: c * keys_per_chunk < K, as for pass 3): thread (c, j) writes what joint
    j's keys c * keys_per_chunk up to the next chunk's make of the sign of the key before
    the chunk (hemisphere_sign_after along them): bit s the sign of the chunk's last key
    where that sign was s."""
    c, j = wp.tid()
    first = c * keys_per_chunk
    stop = wp.min(first + keys_per_chunk, keys.shape[0])
    from_0 = int(0)
    from_1 = int(1)
    prev = keys[wp.max(first - 1, 0), j]
    for k in range(wp.max(first, 1), stop):
        q = keys[k, j]
        from_0 = hemisphere_sign_after(prev, q, from_0)
        from_1 = hemisphere_sign_after(prev, q, from_1)
        prev = q
    chunk_sign[c, j] = from_0 | (from_1 << 1)


@wp.kernel
def align_chunk_prefix(chunk_sign: wp.array2d(dtype=wp.int32)):
    """Pass 2 of 3, a thread a joint: each chunk's entry in place becomes the sign (0 or 1)
    of the key before the chunk, the chunks before applied in order from key 0's (0)."""
    j = wp.tid()
    before = int(0)
    for c in range(chunk_sign.shape[0]):
        step = chunk_sign[c, j]
        chunk_sign[c, j] = before
        before = (step >> before) & 1


@wp.kernel
def align_from_signs(keys: wp.array2d(dtype=Any), keys_per_chunk: int, chunk_sign: wp.array2d(dtype=wp.int32),
                     aligned: wp.array2d(dtype=Any)):
    """Pass 3 of 3: thread (c, j) writes joint j's keys of chunk c, each negated where its
    sign (hemisphere_sign_after, from the key before the chunk's) is 1: align_hemispheres'
    keys bit for bit (a negation is exact)."""
    c, j = wp.tid()
    first = c * keys_per_chunk
    stop = wp.min(first + keys_per_chunk, keys.shape[0])
    odd = chunk_sign[c, j]
    prev = keys[wp.max(first - 1, 0), j]
    for k in range(first, stop):
        q = keys[k, j]
        if k > 0:
            odd = hemisphere_sign_after(prev, q, odd)
        prev = q
        if odd != 0:
            q = -q
        aligned[k, j] = q


#: keys a thread of the "time" handle kernel walks: each segment's log serves both its keys,
#: and a thread computes one log more than its keys (the segment before its first)
KEYS_PER_HANDLE_THREAD = 32


def handles_time_kernel(rule: TimeRule):
    """The "time" rule's handle kernel from its pieces (time_rule)."""
    segment_log, handle_at = rule.segment_log, rule.handle_at

    @wp.kernel(module=__name__)
    def bezier_handles_time(
        keys: wp.array2d(dtype=Any),
        key_times: wp.array(dtype=wp.float64),
        fraction: wp.float64,
        keys_per_thread: int,
        handle_out: wp.array2d(dtype=Any),
        handle_in: wp.array2d(dtype=Any),
    ):
        """Each key's handles a_n and b_n from its velocity w_n (time_rule), thread (c, j)
        for joint j's keys c * keys_per_thread up to the next thread's, in order: the log of
        the segment after a key is that before the next."""
        c, j = wp.tid()
        last = keys.shape[0] - 1
        first = c * keys_per_thread
        hm = wp.float64(0.0)
        lm = keys[first, j]  # read only where hm is not 0
        if first > 0:
            hm = key_times[first] - key_times[first - 1]
            lm = segment_log(keys[first - 1, j], keys[first, j])
        for n in range(first, wp.min(first + keys_per_thread, last + 1)):
            q = keys[n, j]
            hp = wp.float64(0.0)
            lp = q
            if n < last:
                hp = key_times[n + 1] - key_times[n]
                lp = segment_log(q, keys[n + 1, j])
            w = blended_velocity(q, lm, lp, hm, hp)
            handle_out[n, j] = handle_at(q, w, fraction * hp)
            handle_in[n, j] = handle_at(q, w, -fraction * hm)
            lm = lp
            hm = hp

    return bezier_handles_time


bezier_handles_time = handles_time_kernel(TIME_RULE)
bezier_handles_time_poly = handles_time_kernel(TIME_RULE_POLY)

@wp.kernel
def bezier_handles_shoemake(
    keys: wp.array2d(dtype=Any),
    fraction: wp.float64,
    handle_out: wp.array2d(dtype=Any),
    handle_in: wp.array2d(dtype=Any),
):
    """Shoemake's a_n = Bisect(Double(q_{n-1}, q_n), q_{n+1}), b_n = Double(a_n, q_n),
    moved `fraction` of the way from q_n (1 is the literal construction). A missing
    neighbour at an end is the other neighbour reflected through q_n."""
    n, j = wp.tid()
    last = keys.shape[0] - 1
    q = keys[n, j]
    a = q
    b = q
    if last > 0:
        prev = q
        nxt = q
        if n > 0:
            prev = keys[n - 1, j]
        if n < last:
            nxt = keys[n + 1, j]
        if n == 0:
            prev = q_double(nxt, q)
        if n == last:
            nxt = q_double(prev, q)
        a = q_bisect(q_double(prev, q), nxt)
        b = q_double(a, q)
    t = type(q[3])(fraction)
    handle_out[n, j] = q_slerp(q, a, t)
    handle_in[n, j] = q_slerp(q, b, t)




#: the tables' sampling families: each kernel pair's name -> (its evaluation, made on first
#: use, the tables it reads, the key types it is declared for; the polynomial and arc forms
#: are float32 algorithms). Each family is a Warp module of its own
#: (warpquat._kernels.bezier.sample_bezier_arcs, ...), defined where a call first asks for
#: it: a Bezier call defines one family's two kernels, not the six families' twelve (0.15-0.17
#: s of a Bezier command's start).
FAMILIES = {
    "sample_bezier": (lambda: control_points(q_bezier), "handles", (wp.quatf, wp.quatd)),
    "sample_bezier_poly": (lambda: control_points(q_bezier_poly), "handles", (wp.quatf,)),
    "sample_bezier_poly_near": (lambda: control_points(q_bezier_poly_near), "handles", (wp.quatf,)),
    "sample_bezier_arcs": (lambda: arc_tables(q_bezier_arcs), "bezier_arcs", (wp.quatf,)),
    "sample_bezier_arcs_full": (lambda: arc_tables(q_bezier_arcs_full), "bezier_arcs", (wp.quatf,)),
    "sample_bezier_arcs_short": (lambda: arc_tables(q_bezier_arcs_short), "bezier_arcs", (wp.quatf,)),
}
_DEFINED: dict = {}
_DEFINING = threading.Lock()  # a call's launches may fetch their kernel from the thread pool


def _define(family: str) -> dict:
    """The family's frame and segment loops, with every overload, in its own Warp module."""
    with _DEFINING:
        if family not in _DEFINED:
            evaluation, data, dtypes = FAMILIES[family]
            frame_loop, segment_loop = sampling_kernels(evaluation(), data, module=f"{__name__}.{family}")
            for q in dtypes:
                for kernel in (frame_loop, segment_loop):
                    declare(kernel, q, sampling_args(data, q))
            _DEFINED[family] = {family: frame_loop, family + "_by_segment": segment_loop}
        return _DEFINED[family]


_FAMILY_OF = {name + loop: name for name in FAMILIES for loop in ("", "_by_segment")}


def __getattr__(name: str):
    """A sampling family's kernel by name (sample_bezier_arcs, sample_bezier_by_segment, ...),
    defined with its other loop on first access."""
    if name not in _FAMILY_OF:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return _define(_FAMILY_OF[name])[name]


def _declare_overloads():
    f64 = wp.array(dtype=wp.float64)
    for q in (wp.quatf, wp.quatd):
        Q2 = wp.array2d(dtype=q)
        declare(align_hemispheres, q, [Q2, Q2])
        declare(align_chunk_signs, q, [Q2, int, wp.array2d(dtype=wp.int32)])
        declare(align_from_signs, q, [Q2, int, wp.array2d(dtype=wp.int32), Q2])
        declare(bezier_handles_time, q, [Q2, f64, wp.float64, int, Q2, Q2])
        declare(bezier_handles_shoemake, q, [Q2, wp.float64, Q2, Q2])
    # the polynomial handles and the polynomial and arc forms are float32 algorithms
    Q2f = wp.array2d(dtype=wp.quatf)
    declare(bezier_handles_time_poly, wp.quatf, [Q2f, f64, wp.float64, int, Q2f, Q2f])
    declare(bezier_arcs, wp.quatf, sampling_args("bezier_arcs", wp.quatf)[:5])


_declare_overloads()
