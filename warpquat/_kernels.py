"""Kernels: sampling many joints at many times, Bezier handles, validation, algebra.

Pure device code. Every kernel is generic over float32 / float64 and both overloads are
declared here, so that the module compiles once per device with both instantiated.
Sampling kernels run one thread per block of (frames, joints), joint fastest, so that the
16-byte quaternion stores of neighbouring threads are contiguous; each finds its frames'
key segments itself, so that a call is one launch.
"""

import functools
from typing import Any

import warp as wp

# forward-only kernels: no adjoints to generate, so the module compiles in about half the time
wp.set_module_options({"enable_backward": False})

from ._math import (  # noqa: E402
    FIT_TERMS,
    arc_perpendicular,
    q_bezier,
    q_bezier_arcs,
    q_bezier_arcs_full,
    q_bezier_arcs_short,
    q_bezier_poly,
    q_bisect,
    q_conj,
    q_dot,
    q_double,
    q_exp,
    q_from_axis_angle,
    q_hemisphere,
    q_inv,
    q_lerp,
    q_log,
    q_mul,
    q_nlerp,
    q_nlerp_sqrt,
    q_norm,
    q_pow,
    q_rotate,
    q_slerp,
    q_slerp_arc,
    q_slerp_poly,
    q_slerp_power,
    q_to_axis_angle,
    q_unit,
    rsqrt_normal,
)

# op codes of the element-wise kernels (host: warpquat.algebra)
OP_CONJ, OP_INV, OP_UNIT, OP_LOG, OP_EXP = 0, 1, 2, 3, 4
OP_MUL, OP_BISECT, OP_DOUBLE = 0, 1, 2
OP_LERP, OP_NLERP, OP_SLERP, OP_SLERP_POWER, OP_POW = 0, 1, 2, 3, 4


# ---------------------------------------------------------------- segment lookup
@wp.func
def interval_of(key_times: wp.array(dtype=wp.float64), t: wp.float64, hint: int):
    """The i with key_times[i] <= t < key_times[i + 1], for t inside the key range.

    `hint` is the previous frame's interval: sorted sample times usually stay in it or
    move to the next, so the binary search runs only on a jump.
    """
    last = key_times.shape[0] - 1
    lo = wp.clamp(hint, 0, last - 1)
    if not (key_times[lo] <= t and t < key_times[lo + 1]):
        lo = wp.min(lo + 1, last - 1)
        if not (key_times[lo] <= t and t < key_times[lo + 1]):
            lo = int(0)
            hi = last
            while hi - lo > 1:
                mid = (lo + hi) // 2
                if key_times[mid] <= t:
                    lo = mid
                else:
                    hi = mid
    return lo


@wp.func
def locate(key_times: wp.array(dtype=wp.float64), t: wp.float64, hint: int):
    """(i, u): the key at or before t (clamped) and the fraction of the way to the next.

    Before the first key: key 0, fraction 0; at or after the last: key K-1, fraction 0.
    """
    last = key_times.shape[0] - 1
    i = int(0)
    u = wp.float64(0.0)
    if t >= key_times[last]:
        i = last
    elif t > key_times[0]:
        i = interval_of(key_times, t, hint)
        u = (t - key_times[i]) / (key_times[i + 1] - key_times[i])
    return i, u


@wp.func
def segment_at(key_times: wp.array(dtype=wp.float64), t: wp.float64, hint: int):
    """(i, lo, hi, inv) for time t: the key i at or before it (clamped), the time range
    [lo, hi) over which that answer holds, and the fraction of the way to the next key as
    u = (t - lo) * inv there (inv = 0 where the first or last key is held).

    A sampling thread keeps the range and calls this again only when a frame leaves it:
    per sample it then does two comparisons, a subtraction and a multiplication.
    """
    last = key_times.shape[0] - 1
    big = wp.float64(1.0e300)
    zero = wp.float64(0.0)
    if t >= key_times[last]:
        return last, key_times[last], big, zero
    if not (t >= key_times[0]):
        return 0, -big, key_times[0], zero
    i = interval_of(key_times, t, hint)
    return i, key_times[i], key_times[i + 1], wp.float64(1.0) / (key_times[i + 1] - key_times[i])


@wp.func
def advance(key_times: wp.array(dtype=wp.float64), t: wp.float64, i: int, lo: wp.float64, hi: wp.float64,
            inv: wp.float64):
    """A sampling thread's segment state (i, lo, hi, inv) for its next frame's time t."""
    if t >= lo and t < hi:
        return i, lo, hi, inv
    return segment_at(key_times, t, i)



@wp.func
def next_frame(sample_times: wp.array(dtype=wp.float64), f: int, f_end: int, lo: wp.float64, hi: wp.float64):
    """(f + 1, its time, whether it is a frame of this thread inside [lo, hi)): the step of
    the segment-by-segment kernels' inner loop."""
    f = f + 1
    if f >= f_end:
        return f, lo, False
    t = sample_times[f]
    return f, t, t >= lo and t < hi

@wp.kernel
def segments(
    key_times: wp.array(dtype=wp.float64),
    sample_times: wp.array(dtype=wp.float64),
    seg: wp.array(dtype=wp.int32),
    frac: wp.array(dtype=Any),
):
    """locate() for each sample time, into arrays (the scalar channels' kernels read them)."""
    f = wp.tid()
    i, u = locate(key_times, sample_times[f], 0)
    seg[f] = i
    frac[f] = frac.dtype(u)


#: a sample time this close to a key time counts as that key time (exporters write key
#: times with float drift, such as 1.0000000521540642 * k): two float32 steps of the key
#: time's magnitude (2**-22 |t|), but at least 1e-6 and at most 1e-3 of the interval
SNAP_TIME_RELATIVE = wp.constant(wp.float64(2.0**-22))
SNAP_INTERVAL_MIN = wp.constant(wp.float64(1.0e-6))
SNAP_INTERVAL_MAX = wp.constant(wp.float64(1.0e-3))


@wp.func
def snap_tolerance(key_time: wp.float64, interval: wp.float64):
    return wp.clamp(SNAP_TIME_RELATIVE * wp.abs(key_time), SNAP_INTERVAL_MIN * interval, SNAP_INTERVAL_MAX * interval)


@wp.kernel
def snap_to_keys(key_times: wp.array(dtype=wp.float64), times: wp.array(dtype=wp.float64),
                 out: wp.array(dtype=wp.float64)):
    """Each time, or the key time of its interval that it lies within snap_tolerance of."""
    f = wp.tid()
    t = times[f]
    out[f] = t
    last = key_times.shape[0] - 1
    if last >= 1 and t >= key_times[0] and t < key_times[last]:
        i = interval_of(key_times, t, 0)
        lo = key_times[i]
        hi = key_times[i + 1]
        if t - lo <= snap_tolerance(lo, hi - lo):
            out[f] = lo
        elif hi - t <= snap_tolerance(hi, hi - lo):
            out[f] = hi


# ---------------------------------------------------------------- output stores
# Warp's quaternion is a plain struct of four floats (4-byte alignment), so `out[f, j] = q`
# compiles to four 4-byte stores. store_quat16 writes a float32 quaternion as one 16-byte
# vector store on CUDA when its address allows (always, for arrays Warp allocates), and as
# the plain assignment on the CPU and for float64.
_STORE_QUATF = """
#if defined(__CUDA_ARCH__)
    wp::quatf* p = &wp::index(out, f, j);
    if ((reinterpret_cast<uint64_t>(p) & 15) == 0) {
        float4 v;
        v.x = q.x; v.y = q.y; v.z = q.z; v.w = q.w;
        *reinterpret_cast<float4*>(p) = v;
    } else {
        *p = q;
    }
#else
    wp::index(out, f, j) = q;
#endif
"""


@wp.func_native(_STORE_QUATF)
def store_quat16(out: wp.array2d(dtype=wp.quatf), f: int, j: int, q: wp.quatf): ...


@wp.func_native("wp::index(out, f, j) = q;")
def store_quat16(out: wp.array2d(dtype=wp.quatd), f: int, j: int, q: wp.quatd): ...  # noqa: F811


@wp.func
def store_plain(out: wp.array2d(dtype=Any), f: int, j: int, q: Any):
    out[f, j] = q


STORES = {"plain": store_plain, "vector": store_quat16}

# The fitted Bezier's lean loop (its variant "bezier_fit_lean"): Warp's a[i] wraps a
# negative index and recomputes the whole address each frame (about 20 integer
# instructions of the fitted loop's 100 a sample, sm_90); these address the element from
# the array's pointer and strides, for indices known to be in range.
_LOAD_TIME = """
#if defined(__CUDA_ARCH__)
    return *reinterpret_cast<const double*>(reinterpret_cast<const char*>(times.data)
                                            + static_cast<size_t>(static_cast<unsigned>(f)) * times.strides[0]);
#else
    return wp::index(times, f);
#endif
"""
_STORE_QUATF_AT = """
#if defined(__CUDA_ARCH__)
    char* p = reinterpret_cast<char*>(out.data) + static_cast<size_t>(static_cast<unsigned>(f)) * out.strides[0]
              + static_cast<size_t>(static_cast<unsigned>(j)) * out.strides[1];
    float4 v;
    v.x = q.x; v.y = q.y; v.z = q.z; v.w = q.w;
    *reinterpret_cast<float4*>(p) = v;
#else
    wp::index(out, f, j) = q;
#endif
"""


@wp.func_native(_LOAD_TIME)
def load_time(times: wp.array(dtype=wp.float64), f: int) -> wp.float64:
    """times[f] for 0 <= f < len(times), without the negative index's wrap."""
    ...


@wp.func_native(_STORE_QUATF_AT)
def store_quat16_at(out: wp.array2d(dtype=wp.quatf), f: int, j: int, q: wp.quatf):
    """out[f, j] = q for 0 <= f, j within out, addressed from its pointer and strides, on
    CUDA as one 16-byte store: out's pointer and strides must be multiples of 16 bytes
    (as Warp allocates them; Sampler checks a caller's)."""
    ...


# ---------------------------------------------------------------- sampling
# Every sampling kernel takes a block of frames x joints per thread (fper, jper) and finds
# its frames' segments itself (segment_at, again only when a frame leaves the last one's
# time range). The host picks (1, 256) on the CPU, where a thread writes a contiguous run
# of one frame, and runs these frame-by-frame kernels, which load each joint's segment
# data for each frame; on CUDA it picks (32, 1) (bezier (64, 1)), where neighbouring
# threads write neighbouring joints, and runs the segment-by-segment kernels further
# down (any block of one joint does). Each is built by a factory whose `store` (the
# output store) the benchmark varies (sampling_variant).
def _held_kernel(*, store=store_plain, module=None):
    @wp.kernel(module=module, enable_backward=False)
    def sample_held(
        keys: wp.array2d(dtype=Any), key_times: wp.array(dtype=wp.float64), sample_times: wp.array(dtype=wp.float64),
        fper: int, jper: int, out: wp.array2d(dtype=Any),
    ):
        g, h = wp.tid()
        j0 = h * jper
        i, lo, hi, inv = int(0), wp.float64(0.0), wp.float64(0.0), wp.float64(0.0)
        for f in range(g * fper, wp.min(g * fper + fper, out.shape[0])):
            i, lo, hi, inv = advance(key_times, sample_times[f], i, lo, hi, inv)
            for j in range(j0, wp.min(j0 + jper, out.shape[1])):
                store(out, f, j, keys[i, j])

    return sample_held


def _two_key_kernel(interp, *, store=store_plain, module=None):
    """A sampling kernel for a two-key interpolation `interp(q0, q1, t)` (a closure: one
    kernel per function, the body written once)."""

    @wp.kernel(module=module, enable_backward=False)
    def sample_two_keys(
        keys: wp.array2d(dtype=Any), key_times: wp.array(dtype=wp.float64), sample_times: wp.array(dtype=wp.float64),
        fper: int, jper: int, out: wp.array2d(dtype=Any),
    ):
        g, h = wp.tid()
        last = keys.shape[0] - 1
        j0 = h * jper
        i, lo, hi, inv = int(0), wp.float64(0.0), wp.float64(0.0), wp.float64(0.0)
        for f in range(g * fper, wp.min(g * fper + fper, out.shape[0])):
            t = sample_times[f]
            i, lo, hi, inv = advance(key_times, t, i, lo, hi, inv)
            i1 = wp.min(i + 1, last)
            for j in range(j0, wp.min(j0 + jper, out.shape[1])):
                q0 = keys[i, j]
                store(out, f, j, interp(q0, keys[i1, j], type(q0[3])((t - lo) * inv)))

    return sample_two_keys


def _bezier_kernel(bezier):
    """A sampling kernel for a Bezier evaluation `bezier(p0, p1, p2, p3, t)`; segment i runs
    q_i, a_i, b_{i+1}, q_{i+1} (keys already hemisphere-aligned)."""

    @wp.kernel
    def sample_bezier_segments(
        keys: wp.array2d(dtype=Any), handle_out: wp.array2d(dtype=Any), handle_in: wp.array2d(dtype=Any),
        key_times: wp.array(dtype=wp.float64), sample_times: wp.array(dtype=wp.float64), fper: int, jper: int,
        out: wp.array2d(dtype=Any),
    ):
        g, h = wp.tid()
        last = keys.shape[0] - 1
        j0 = h * jper
        i, lo, hi, inv = int(0), wp.float64(0.0), wp.float64(0.0), wp.float64(0.0)
        for f in range(g * fper, wp.min(g * fper + fper, out.shape[0])):
            t = sample_times[f]
            i, lo, hi, inv = advance(key_times, t, i, lo, hi, inv)
            i1 = wp.min(i + 1, last)
            for j in range(j0, wp.min(j0 + jper, out.shape[1])):
                p0 = keys[i, j]
                u = type(p0[3])((t - lo) * inv)
                out[f, j] = bezier(p0, handle_out[i, j], handle_in[i1, j], keys[i1, j], u)

    return sample_bezier_segments


sample_held = _held_kernel()
sample_lerp = _two_key_kernel(q_lerp)
sample_nlerp = _two_key_kernel(q_nlerp)
sample_slerp = _two_key_kernel(q_slerp)
sample_slerp_poly = _two_key_kernel(q_slerp_poly)
sample_bezier = _bezier_kernel(q_bezier)
sample_bezier_poly = _bezier_kernel(q_bezier_poly)


@wp.kernel
def slerp_arcs(keys: wp.array2d(dtype=Any), perp: wp.array2d(dtype=Any), angle: wp.array2d(dtype=Any)):
    """Per interval and joint, the constants of q_slerp_arc; the last key gets angle 0."""
    k, j = wp.tid()
    q0 = keys[k, j]
    k1 = wp.min(k + 1, keys.shape[0] - 1)
    p, w = arc_perpendicular(q0, keys[k1, j])
    perp[k, j] = p
    angle[k, j] = w
    if k1 == k:
        angle[k, j] = w - w


def _slerp_arc_kernel(*, store=store_plain, module=None):
    """The arc-table SLERP sampling kernel."""

    @wp.kernel(module=module, enable_backward=False)
    def sample_slerp_arc(
        keys: wp.array2d(dtype=Any),
        perp: wp.array2d(dtype=Any),
        angle: wp.array2d(dtype=Any),
        key_times: wp.array(dtype=wp.float64),
        sample_times: wp.array(dtype=wp.float64),
        fper: int,
        jper: int,
        out: wp.array2d(dtype=Any),
    ):
        g, h = wp.tid()
        j0 = h * jper
        i, lo, hi, inv = int(0), wp.float64(0.0), wp.float64(0.0), wp.float64(0.0)
        for f in range(g * fper, wp.min(g * fper + fper, out.shape[0])):
            t = sample_times[f]
            i, lo, hi, inv = advance(key_times, t, i, lo, hi, inv)
            for j in range(j0, wp.min(j0 + jper, out.shape[1])):
                w = angle[i, j]
                store(out, f, j, q_slerp_arc(keys[i, j], perp[i, j], w, type(w)((t - lo) * inv)))

    return sample_slerp_arc


sample_slerp_arc = _slerp_arc_kernel()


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


def _bezier_arcs_kernel(bezier_arcs, *, store=store_plain, module=None):
    """The arc-table Bezier sampling kernel for one evaluation of its inner levels."""

    @wp.kernel(module=module, enable_backward=False)
    def sample_bezier_arcs(
        keys: wp.array2d(dtype=Any),
        handle_out: wp.array2d(dtype=Any),
        handle_in: wp.array2d(dtype=Any),
        perp: wp.array3d(dtype=Any),
        angle: wp.array2d(dtype=Any),
        key_times: wp.array(dtype=wp.float64),
        sample_times: wp.array(dtype=wp.float64),
        fper: int,
        jper: int,
        out: wp.array2d(dtype=Any),
    ):
        g, h = wp.tid()
        last = keys.shape[0] - 1
        j0 = h * jper
        i, lo, hi, inv = int(0), wp.float64(0.0), wp.float64(0.0), wp.float64(0.0)
        for f in range(g * fper, wp.min(g * fper + fper, out.shape[0])):
            t = sample_times[f]
            i, lo, hi, inv = advance(key_times, t, i, lo, hi, inv)
            i1 = wp.min(i + 1, last)
            for j in range(j0, wp.min(j0 + jper, out.shape[1])):
                p0 = keys[i, j]
                u = type(p0[3])((t - lo) * inv)
                q = bezier_arcs(p0, handle_out[i, j], handle_in[i1, j], perp[i, j, 0], perp[i, j, 1], perp[i, j, 2],
                                angle[i, j], u)
                store(out, f, j, q)

    return sample_bezier_arcs


sample_bezier_arcs = _bezier_arcs_kernel(q_bezier_arcs)
sample_bezier_arcs_full = _bezier_arcs_kernel(q_bezier_arcs_full)
sample_bezier_arcs_short = _bezier_arcs_kernel(q_bezier_arcs_short)


@wp.kernel
def max_arc_angle(angle: wp.array2d(dtype=wp.vec3f), out: wp.array(dtype=wp.float32)):
    """The largest of the Bezier's control-leg angles (W01, W12, W23) into out[0]."""
    k, j = wp.tid()
    w = angle[k, j]
    wp.atomic_max(out, 0, wp.max(w[0], wp.max(w[1], w[2])))


@wp.kernel
def count_long_arcs(angle: wp.array2d(dtype=wp.vec3f), threshold: wp.float32, out: wp.array(dtype=wp.int32)):
    """How many segments (not the last key's row) have a control leg longer than
    threshold, into out[0]."""
    k, j = wp.tid()
    w = angle[k, j]
    if k < angle.shape[0] - 1 and wp.max(w[0], wp.max(w[1], w[2])) > threshold:
        wp.atomic_add(out, 0, 1)

# ---------------------------------------------------------------- sampling, segment by segment
# The same kernels for threads of one joint (jper = 1, CUDA's block shape), with the loops
# the other way round: a thread finds the segment of its next frame, loads its joint's data
# for it once, then writes frames until one leaves the segment's time range. A sample then
# costs the time load, two float64 comparisons, the fraction and the interpolation: no
# per-frame bookkeeping of segment state and reload flags.
def _held_by_segment(*, store=store_plain, module=None):
    @wp.kernel(module=module, enable_backward=False)
    def sample_held_by_segment(
        keys: wp.array2d(dtype=Any), key_times: wp.array(dtype=wp.float64), sample_times: wp.array(dtype=wp.float64),
        fper: int, jper: int, out: wp.array2d(dtype=Any),
    ):
        g, j = wp.tid()
        f = g * fper
        f_end = wp.min(f + fper, out.shape[0])
        i = int(0)
        while f < f_end:
            t = sample_times[f]
            i, lo, hi, inv = segment_at(key_times, t, i)
            q = keys[i, j]
            more = bool(True)
            while more:
                store(out, f, j, q)
                f, t, more = next_frame(sample_times, f, f_end, lo, hi)

    return sample_held_by_segment


def _two_key_by_segment(interp, *, store=store_plain, module=None):
    @wp.kernel(module=module, enable_backward=False)
    def sample_two_keys_by_segment(
        keys: wp.array2d(dtype=Any), key_times: wp.array(dtype=wp.float64), sample_times: wp.array(dtype=wp.float64),
        fper: int, jper: int, out: wp.array2d(dtype=Any),
    ):
        g, j = wp.tid()
        f = g * fper
        f_end = wp.min(f + fper, out.shape[0])
        i = int(0)
        while f < f_end:
            t = sample_times[f]
            i, lo, hi, inv = segment_at(key_times, t, i)
            q0 = keys[i, j]
            q1 = keys[wp.min(i + 1, keys.shape[0] - 1), j]
            more = bool(True)
            while more:
                store(out, f, j, interp(q0, q1, type(q0[3])((t - lo) * inv)))
                f, t, more = next_frame(sample_times, f, f_end, lo, hi)

    return sample_two_keys_by_segment


def _slerp_arc_by_segment(*, store=store_plain, module=None):
    @wp.kernel(module=module, enable_backward=False)
    def sample_slerp_arc_by_segment(
        keys: wp.array2d(dtype=Any), perp: wp.array2d(dtype=Any), angle: wp.array2d(dtype=Any),
        key_times: wp.array(dtype=wp.float64), sample_times: wp.array(dtype=wp.float64), fper: int, jper: int,
        out: wp.array2d(dtype=Any),
    ):
        g, j = wp.tid()
        f = g * fper
        f_end = wp.min(f + fper, out.shape[0])
        i = int(0)
        while f < f_end:
            t = sample_times[f]
            i, lo, hi, inv = segment_at(key_times, t, i)
            q0 = keys[i, j]
            p = perp[i, j]
            w = angle[i, j]
            more = bool(True)
            while more:
                store(out, f, j, q_slerp_arc(q0, p, w, type(w)((t - lo) * inv)))
                f, t, more = next_frame(sample_times, f, f_end, lo, hi)

    return sample_slerp_arc_by_segment


def _bezier_arcs_by_segment(bezier_arcs, *, store=store_plain, module=None, registers=None):
    @wp.kernel(module=module, enable_backward=False, cuda_max_registers=registers)
    def sample_bezier_arcs_by_segment(
        keys: wp.array2d(dtype=Any), handle_out: wp.array2d(dtype=Any), handle_in: wp.array2d(dtype=Any),
        perp: wp.array3d(dtype=Any), angle: wp.array2d(dtype=Any), key_times: wp.array(dtype=wp.float64),
        sample_times: wp.array(dtype=wp.float64), fper: int, jper: int, out: wp.array2d(dtype=Any),
    ):
        g, j = wp.tid()
        f = g * fper
        f_end = wp.min(f + fper, out.shape[0])
        i = int(0)
        while f < f_end:
            t = sample_times[f]
            i, lo, hi, inv = segment_at(key_times, t, i)
            i1 = wp.min(i + 1, keys.shape[0] - 1)
            p0 = keys[i, j]
            p1 = handle_out[i, j]
            p2 = handle_in[i1, j]
            r01 = perp[i, j, 0]
            r12 = perp[i, j, 1]
            r23 = perp[i, j, 2]
            w = angle[i, j]
            more = bool(True)
            while more:
                store(out, f, j, bezier_arcs(p0, p1, p2, r01, r12, r23, w, type(p0[3])((t - lo) * inv)))
                f, t, more = next_frame(sample_times, f, f_end, lo, hi)

    return sample_bezier_arcs_by_segment



def _bezier_by_segment(bezier, *, store=store_plain, module=None):
    @wp.kernel(module=module, enable_backward=False)
    def sample_bezier_by_segment(
        keys: wp.array2d(dtype=Any), handle_out: wp.array2d(dtype=Any), handle_in: wp.array2d(dtype=Any),
        key_times: wp.array(dtype=wp.float64), sample_times: wp.array(dtype=wp.float64), fper: int, jper: int,
        out: wp.array2d(dtype=Any),
    ):
        g, j = wp.tid()
        f = g * fper
        f_end = wp.min(f + fper, out.shape[0])
        i = int(0)
        while f < f_end:
            t = sample_times[f]
            i, lo, hi, inv = segment_at(key_times, t, i)
            i1 = wp.min(i + 1, keys.shape[0] - 1)
            p0 = keys[i, j]
            p1 = handle_out[i, j]
            p2 = handle_in[i1, j]
            p3 = keys[i1, j]
            more = bool(True)
            while more:
                store(out, f, j, bezier(p0, p1, p2, p3, type(p0[3])((t - lo) * inv)))
                f, t, more = next_frame(sample_times, f, f_end, lo, hi)

    return sample_bezier_by_segment


# the library's kernels for threads of one joint (the CUDA default)
sample_held_by_segment = _held_by_segment()
sample_lerp_by_segment = _two_key_by_segment(q_lerp)
sample_nlerp_by_segment = _two_key_by_segment(q_nlerp)
sample_slerp_by_segment = _two_key_by_segment(q_slerp)
sample_slerp_poly_by_segment = _two_key_by_segment(q_slerp_poly)
sample_bezier_by_segment = _bezier_by_segment(q_bezier)
sample_bezier_poly_by_segment = _bezier_by_segment(q_bezier_poly)
sample_slerp_arc_by_segment = _slerp_arc_by_segment()
sample_bezier_arcs_by_segment = _bezier_arcs_by_segment(q_bezier_arcs)
sample_bezier_arcs_full_by_segment = _bezier_arcs_by_segment(q_bezier_arcs_full)
sample_bezier_arcs_short_by_segment = _bezier_arcs_by_segment(q_bezier_arcs_short)

# ---------------------------------------------------------------- Bezier, fitted per segment
# Once per segment and joint, bezier_fit cuts the segment into n equal pieces of u and in
# each evaluates the exact curve at `terms` Chebyshev-Lobatto points, fits them with a
# polynomial of degree terms - 1 (ten terms, or six where every control leg is short:
# sampling._fit_schemes) and checks it against the curve at terms - 3 points between them;
# a sample of a piece whose fit passed is then a Horner evaluation and a normalisation (a
# fraction of the exact curve's arithmetic). Pieces whose fit did not pass are evaluated
# exactly. n comes from the segment's longest control leg (the fewest of the scheme's
# pieces that may do) where a thread samples one joint; it is the same for every segment
# for the frame loop, whose inner loop over joints then has no branch on it. The tables
# hold `pieces` rows a segment (the most any segment takes), row i * pieces + p for its
# piece p, and fit_pieces[i, j] its n: a segment of fewer pieces reads only its own rows.
# float32. Each kernel below is built for one number of terms (FIT_TERM_CHOICES).


@functools.cache
def _fit_funcs(terms: int):
    """(coefficient matrix type, fit_coefficients, fitted) for `terms` terms."""
    coefficients = wp.types.matrix(shape=(terms, 4), dtype=wp.float32)

    @wp.func
    def fit_coefficients(coef: wp.array3d(dtype=wp.quatf), row: int, j: int):
        """A piece's coefficients (rows of a matrix that stays in registers: its indices
        are constants once Warp unrolls the loop)."""
        c = coefficients()
        for m in range(wp.static(terms)):
            q = coef[row, m, j]
            c[m] = wp.vec4f(q[0], q[1], q[2], q[3])
        return c

    @wp.func
    def fitted(c: coefficients, x: wp.float32):
        """sum_m c_m x^m by Horner's rule, normalised: a fitted piece at x in [-1, 1]."""
        q = c[terms - 1]
        for k in range(wp.static(terms - 1)):
            q = q * x + c[terms - 2 - k]
        return wp.quatf(q[0], q[1], q[2], q[3]) * rsqrt_normal(wp.dot(q, q))

    return coefficients, fit_coefficients, fitted


@wp.func
def fit_piece(s: wp.float64, pieces: int):
    """For s = u * pieces (u in [0, 1] along the segment, cut in `pieces`): (the piece p
    holding it, 2p + 1, the s where that piece ends); a sample's x in the piece is
    s * 2 - (2p + 1)."""
    p = wp.min(int(s), pieces - 1)
    end = wp.float64(1.0e300)
    if p < pieces - 1:
        end = wp.float64(p + 1)
    return p, wp.float64(2 * p + 1), end


@wp.func
def fit_position(t: wp.float64, lo: wp.float64, inv: wp.float64, pieces: int):
    """Where time t lies in a segment from lo (inv: its reciprocal length) cut in `pieces`:
    (the piece p, x in [-1, 1] within it, float32)."""
    s = (t - lo) * (inv * wp.float64(pieces))
    p, b, end = fit_piece(s, pieces)
    return p, wp.float32(s * wp.float64(2.0) - b)


@wp.func
def next_piece_frame(sample_times: wp.array(dtype=wp.float64), f: int, f_end: int, lo: wp.float64, hi: wp.float64,
                     scale: wp.float64, begin: wp.float64, end: wp.float64):
    """next_frame within one piece of a segment: (f + 1, its time t, its s = (t - lo) *
    scale, whether it is a frame of this thread in the piece, that is, begin <= s < end
    too: sample times need not be sorted)."""
    f, t, more = next_frame(sample_times, f, f_end, lo, hi)
    s = (t - lo) * scale
    return f, t, s, more and s >= begin and s < end


@wp.func
def next_piece_frame_at(sample_times: wp.array(dtype=wp.float64), f: int, f_end: int, lo: wp.float64,
                        hi: wp.float64, scale: wp.float64, begin: wp.float64, end: wp.float64):
    """next_piece_frame, its time read by load_time (the lean loop's)."""
    f = f + 1
    t = lo
    if f < f_end:
        t = load_time(sample_times, f)
    s = (t - lo) * scale
    return f, t, s, f < f_end and t >= lo and t < hi and s >= begin and s < end


def _bezier_fit_build(terms: int):
    coefficients, _, fitted = _fit_funcs(terms)
    nodes = wp.types.matrix(shape=(terms, 4), dtype=wp.float64)

    @wp.kernel(enable_backward=False)
    def bezier_fit(
        keys: wp.array2d(dtype=wp.quatf), handle_out: wp.array2d(dtype=wp.quatf), handle_in: wp.array2d(dtype=wp.quatf),
        perp: wp.array3d(dtype=wp.quatf), angle: wp.array2d(dtype=wp.vec3f), node_u: wp.array(dtype=wp.float32),
        check_x: wp.array(dtype=wp.float32), from_nodes: wp.array2d(dtype=wp.float64), tolerance: wp.float32,
        piece_counts: wp.array(dtype=wp.int32), piece_legs: wp.array(dtype=wp.float32), pieces: int, uniform: int,
        coef: wp.array3d(dtype=wp.quatf), fit_ok: wp.array2d(dtype=wp.int32), fit_pieces: wp.array2d(dtype=wp.int32),
        counts: wp.array2d(dtype=wp.int32), joint_misses: wp.array(dtype=wp.int32),
    ):
        """Per segment k and joint j: its n pieces into fit_pieces[k, j], the first of
        piece_counts whose piece_legs (rad) its longest control leg does not pass (else the
        last), at most `pieces` (the rows a segment), and `pieces` itself where uniform is 1.
        Then for each piece p < n: coef[k * pieces + p, :, j], the monomial coefficients in x
        of the polynomial through the exact curve at the nodes node_u of the piece (each value
        in the hemisphere of the one before, across pieces too, so that the fitted curve is
        continuous), from the node values by the matrix from_nodes (float64); fit_ok[k *
        pieces + p, j] = 1 where the fit lies within `tolerance` (4D distance, either sign) of
        the exact curve at every check_x, else 0 and counts[., 0] counts it; counts[., 1]
        counts the pieces, in the row (k * joints + j) mod its rows (counters spread so that
        a million threads do not queue on one address; their sum is the count), and
        joint_misses[j] counts joint j's failed pieces. The last key is one piece, that key,
        constant (and not counted)."""
        k, j = wp.tid()
        last = keys.shape[0] - 1
        p0 = keys[k, j]
        if k == last:
            coef[k * pieces, 0, j] = p0
            for m in range(1, wp.static(terms)):
                coef[k * pieces, m, j] = p0 * 0.0
            fit_ok[k * pieces, j] = 1
            fit_pieces[k, j] = 1
            return
        w = angle[k, j]
        longest = wp.max(w[0], wp.max(w[1], w[2]))
        n = pieces
        if uniform == 0:
            n = piece_counts[piece_counts.shape[0] - 1]
            chosen = bool(False)
            for e in range(piece_counts.shape[0]):
                if not chosen and longest <= piece_legs[e]:  # false for NaN: the most pieces
                    n = piece_counts[e]
                    chosen = True
            n = wp.min(n, pieces)
        fit_pieces[k, j] = n
        slot = (k * keys.shape[1] + j) % counts.shape[0]
        wp.atomic_add(counts, slot, 1, n)
        p1 = handle_out[k, j]
        p2 = handle_in[k + 1, j]
        r01 = perp[k, j, 0]
        r12 = perp[k, j, 1]
        r23 = perp[k, j, 2]
        width = 1.0 / wp.float32(n)
        # Nodes and checks use the exact curve with the inner levels' short-arc branch
        # (q_bezier_arcs): within float rounding of the fallback's q_bezier_arcs_full, and a
        # quarter faster to build on the CPU. The Lobatto nodes include both ends: a piece's
        # first node is the one before it (at the segment's start, its key) and the segment's
        # last is the next key, so neither is evaluated.
        prev = p0
        for p in range(n):
            start = wp.float32(p) * width
            y = nodes()
            for i in range(wp.static(terms)):
                q = prev
                if i == terms - 1 and p == n - 1:
                    q = q_hemisphere(prev, keys[k + 1, j])
                elif i > 0:
                    q = q_hemisphere(prev, q_bezier_arcs(p0, p1, p2, r01, r12, r23, w, start + node_u[i] * width))
                prev = q
                y[i] = wp.vec4d(wp.float64(q[0]), wp.float64(q[1]), wp.float64(q[2]), wp.float64(q[3]))
            c = coefficients()
            row = k * pieces + p
            for m in range(wp.static(terms)):
                row_m = wp.vec4d()
                for i in range(wp.static(terms)):
                    row_m = row_m + from_nodes[m, i] * y[i]
                c[m] = wp.vec4f(wp.float32(row_m[0]), wp.float32(row_m[1]), wp.float32(row_m[2]), wp.float32(row_m[3]))
                coef[row, m, j] = wp.quatf(c[m, 0], c[m, 1], c[m, 2], c[m, 3])
            err = wp.float32(0.0)
            for i in range(check_x.shape[0]):
                x = check_x[i]
                q = fitted(c, x)
                exact = q_bezier_arcs(p0, p1, p2, r01, r12, r23, w, start + (x + 1.0) * 0.5 * width)
                err = wp.max(err, wp.min(q_norm(q - exact), q_norm(q + exact)))
            if err <= tolerance:  # false for NaN too
                fit_ok[row, j] = 1
            else:
                fit_ok[row, j] = 0
                wp.atomic_add(counts, slot, 0, 1)
                wp.atomic_add(joint_misses, j, 1)

    return bezier_fit


def _bezier_fit_kernel(*, terms=FIT_TERMS, store=store_plain, module=None, per_segment=False):
    """The fitted Bezier's sampling kernel, frame by frame (the CPU's block shape), for
    tables whose segments are all cut in `pieces` (per_segment False: its inner loop over
    joints reads no joint's own piece count) or each in its own."""
    _, fit_coefficients, fitted = _fit_funcs(terms)

    @wp.kernel(module=module, enable_backward=False)
    def sample_bezier_fit(
        keys: wp.array2d(dtype=wp.quatf), handle_out: wp.array2d(dtype=wp.quatf), handle_in: wp.array2d(dtype=wp.quatf),
        perp: wp.array3d(dtype=wp.quatf), angle: wp.array2d(dtype=wp.vec3f), coef: wp.array3d(dtype=wp.quatf),
        fit_ok: wp.array2d(dtype=wp.int32), fit_pieces: wp.array2d(dtype=wp.int32), pieces: int,
        joint_misses: wp.array(dtype=wp.int32), key_times: wp.array(dtype=wp.float64),
        sample_times: wp.array(dtype=wp.float64), fper: int, jper: int, out: wp.array2d(dtype=wp.quatf),
    ):
        g, h = wp.tid()
        last = keys.shape[0] - 1
        j0 = h * jper
        i, lo, hi, inv = int(0), wp.float64(0.0), wp.float64(0.0), wp.float64(0.0)
        for f in range(g * fper, wp.min(g * fper + fper, out.shape[0])):
            t = sample_times[f]
            i, lo, hi, inv = advance(key_times, t, i, lo, hi, inv)
            i1 = wp.min(i + 1, last)
            u = wp.float32((t - lo) * inv)
            # a segment cut in `pieces` (every one where the fit is uniform, the frame loop's
            # own) needs nothing of the joint's own
            p_all, x_all = fit_position(t, lo, inv, pieces)
            for j in range(j0, wp.min(j0 + jper, out.shape[1])):
                p = p_all
                x = x_all
                if wp.static(per_segment):
                    n = fit_pieces[i, j]
                    if n != pieces:
                        p, x = fit_position(t, lo, inv, n)
                row = i * pieces + p
                if fit_ok[row, j] != 0:
                    q = fitted(fit_coefficients(coef, row, j), x)
                else:
                    q = q_bezier_arcs_full(keys[i, j], handle_out[i, j], handle_in[i1, j], perp[i, j, 0],
                                           perp[i, j, 1], perp[i, j, 2], angle[i, j], u)
                store(out, f, j, q)

    return sample_bezier_fit


def _bezier_fit_by_segment(*, terms=FIT_TERMS, store=store_plain, module=None, writes="all", registers=None,
                           eager=False, pairs=False, lean=False, switch=False):
    """The fitted Bezier's sampling kernel, segment by segment (threads of one joint), a
    piece of a segment at a time. writes "fitted" or "exact" makes a kernel that writes
    only the pieces whose fit passed or only those whose fit failed (the benchmark's split
    into two launches, each with the registers of its own path). eager: a piece's
    coefficients are loaded before its fit_ok is known, in parallel with it (one round trip
    to memory fewer at each piece's start); pairs: the fitted loop writes two frames an
    iteration where both lie in the piece (two independent Horner chains in flight). Both
    are the benchmark's variants, with the same results. lean: the fitted loop reads the
    next frame's time before it stores this one's sample, and addresses both from the
    arrays' pointers (load_time, store_quat16_at: no index wrap, one 16-byte store); the
    same bits too. switch (with lean): the fitted loop runs to the segment's end and takes
    the next piece's coefficients in place where a frame crosses into it (leaving the loop
    only where that piece's fit failed), so that a warp whose joints cut one segment in
    different pieces stays on the same frame instead of parting at each piece's end; the
    same bits again."""
    fitted_path, exact_path = writes != "exact", writes != "fitted"
    _, fit_coefficients, fitted = _fit_funcs(terms)

    @wp.kernel(module=module, enable_backward=False, cuda_max_registers=registers)
    def sample_bezier_fit_by_segment(
        keys: wp.array2d(dtype=wp.quatf), handle_out: wp.array2d(dtype=wp.quatf), handle_in: wp.array2d(dtype=wp.quatf),
        perp: wp.array3d(dtype=wp.quatf), angle: wp.array2d(dtype=wp.vec3f), coef: wp.array3d(dtype=wp.quatf),
        fit_ok: wp.array2d(dtype=wp.int32), fit_pieces: wp.array2d(dtype=wp.int32), pieces: int,
        joint_misses: wp.array(dtype=wp.int32), key_times: wp.array(dtype=wp.float64),
        sample_times: wp.array(dtype=wp.float64), fper: int, jper: int, out: wp.array2d(dtype=wp.quatf),
    ):
        g, j = wp.tid()
        f = g * fper
        f_end = wp.min(f + fper, out.shape[0])
        if wp.static(not fitted_path):
            if joint_misses[j] == 0:  # the second launch of a split: only joints with exact pieces
                f = f_end
        i = int(0)
        while f < f_end:
            t = sample_times[f]
            i, lo, hi, inv = segment_at(key_times, t, i)
            n = fit_pieces[i, j]
            scale = inv * wp.float64(n)
            s = (t - lo) * scale
            p, b, end = fit_piece(s, n)
            begin = wp.float64(p)
            row = i * pieces + p
            more = bool(True)
            span = wp.vec3d(begin, b, end)  # (the piece switch's)
            if wp.static(eager and fitted_path):
                c = fit_coefficients(coef, row, j)
            ok = fit_ok[row, j] != 0
            if wp.static(fitted_path) and ok:
                if wp.static(not eager):
                    c = fit_coefficients(coef, row, j)
                while more:
                    x = wp.float32(s * wp.float64(2.0) - b)
                    if wp.static(lean and switch):
                        # the piece's (begin, 2p + 1, end) and its coefficients change in place: a
                        # name assigned again in a branch makes Warp select between its two
                        # values every frame (for the coefficients, 211 registers and 95 moves)
                        q = fitted(c, wp.float32(s * wp.float64(2.0) - span[1]))
                        f_at = f
                        f, t, s, more = next_piece_frame_at(sample_times, f, f_end, lo, hi, scale, wp.float64(-1.0e300),
                                                            wp.float64(1.0e300))
                        store_quat16_at(out, f_at, j, q)
                        if more and (s < span[0] or s >= span[2]):  # another piece of this segment
                            p_next, b_next, end_next = fit_piece(s, n)
                            row_next = i * pieces + p_next
                            if fit_ok[row_next, j] != 0:
                                span[0] = wp.float64(p_next)
                                span[1] = b_next
                                span[2] = end_next
                                for m in range(wp.static(terms)):
                                    coefficient = coef[row_next, m, j]
                                    c[m] = wp.vec4f(coefficient[0], coefficient[1], coefficient[2], coefficient[3])
                            else:  # the outer loop evaluates it exactly
                                more = False
                    elif wp.static(lean):
                        q = fitted(c, x)
                        f_at = f
                        f, t, s, more = next_piece_frame_at(sample_times, f, f_end, lo, hi, scale, begin, end)
                        store_quat16_at(out, f_at, j, q)
                    elif wp.static(pairs):
                        f2, t2, s2, more2 = next_piece_frame(sample_times, f, f_end, lo, hi, scale, begin, end)
                        if more2:
                            q2 = fitted(c, wp.float32(s2 * wp.float64(2.0) - b))
                            store(out, f, j, fitted(c, x))
                            store(out, f2, j, q2)
                            f, t, s, more = next_piece_frame(sample_times, f2, f_end, lo, hi, scale, begin, end)
                        else:
                            store(out, f, j, fitted(c, x))
                            f, t, s, more = f2, t2, s2, more2
                    else:
                        store(out, f, j, fitted(c, x))
                        f, t, s, more = next_piece_frame(sample_times, f, f_end, lo, hi, scale, begin, end)
            elif wp.static(exact_path) and not ok:
                i1 = wp.min(i + 1, keys.shape[0] - 1)
                p0 = keys[i, j]
                p1 = handle_out[i, j]
                p2 = handle_in[i1, j]
                r01 = perp[i, j, 0]
                r12 = perp[i, j, 1]
                r23 = perp[i, j, 2]
                w = angle[i, j]
                while more:
                    store(out, f, j, q_bezier_arcs_full(p0, p1, p2, r01, r12, r23, w, wp.float32((t - lo) * inv)))
                    f, t, s, more = next_piece_frame(sample_times, f, f_end, lo, hi, scale, begin, end)
            else:  # a piece this kernel does not write
                while more:
                    f, t, s, more = next_piece_frame(sample_times, f, f_end, lo, hi, scale, begin, end)

    return sample_bezier_fit_by_segment


#: the numbers of terms a fit's polynomial may have (sampling._fit_schemes), and for each
#: its kernels: (build, frame by frame for tables cut alike, the same for a count per
#: segment, segment by segment: its lean loop with the piece switch, for outputs whose
#: rows are 16-byte aligned; the plain loop is sampling_variant's "bezier_fit")
FIT_TERM_CHOICES = (6, FIT_TERMS)
FIT_KERNELS = {n: (_bezier_fit_build(n), _bezier_fit_kernel(terms=n), _bezier_fit_kernel(terms=n, per_segment=True),
                   _bezier_fit_by_segment(terms=n, lean=True, switch=True)) for n in FIT_TERM_CHOICES}
bezier_fit, sample_bezier_fit, sample_bezier_fit_per_segment, sample_bezier_fit_by_segment = FIT_KERNELS[FIT_TERMS]

#: the kernel families that sampling_variant rebuilds, with their factories
_VARIANT_FAMILIES = {
    "held": lambda **o: _held_kernel(**o),
    "nlerp": lambda **o: _two_key_kernel(q_nlerp, **o),
    "nlerp_sqrt": lambda **o: _two_key_kernel(q_nlerp_sqrt, **o),
    "slerp_arc": lambda **o: _slerp_arc_kernel(**o),
    "bezier_arcs": lambda **o: _bezier_arcs_kernel(q_bezier_arcs, **o),
    "bezier_arcs_full": lambda **o: _bezier_arcs_kernel(q_bezier_arcs_full, **o),
}
#: the same, segment by segment (threads of one joint)
_BY_SEGMENT = {
    "held": lambda **o: _held_by_segment(**o),
    "nlerp": lambda **o: _two_key_by_segment(q_nlerp, **o),
    "nlerp_sqrt": lambda **o: _two_key_by_segment(q_nlerp_sqrt, **o),
    "slerp_arc": lambda **o: _slerp_arc_by_segment(**o),
    "bezier_arcs": lambda **o: _bezier_arcs_by_segment(q_bezier_arcs, **o),
    "bezier_arcs_full": lambda **o: _bezier_arcs_by_segment(q_bezier_arcs_full, **o),
    "bezier_fit": lambda **o: _bezier_fit_by_segment(**o),
    "bezier_fit_fitted": lambda **o: _bezier_fit_by_segment(writes="fitted", **o),
    "bezier_fit_exact": lambda **o: _bezier_fit_by_segment(writes="exact", **o),
    "bezier_fit_eager": lambda **o: _bezier_fit_by_segment(eager=True, **o),
    "bezier_fit_pairs": lambda **o: _bezier_fit_by_segment(pairs=True, **o),
    "bezier_fit_lean": lambda **o: _bezier_fit_by_segment(lean=True, **o),
    "bezier_fit_fitted_lean": lambda **o: _bezier_fit_by_segment(writes="fitted", lean=True, **o),
}


@functools.cache
def sampling_variant(family: str, *, by_segment: bool = True, store: str = "plain", registers: int | None = None,
                     terms: int = FIT_TERMS):
    """The sampling kernel of `family` (a key of _VARIANT_FAMILIES) built with other options,
    in a Warp module of its own so that the library's module does not compile it: what the
    benchmark compares the defaults against. by_segment: the segment-by-segment loop (one
    joint a thread), else the frame-by-frame one; store: "plain" or "vector" (STORES).
    Same arguments as the default kernel; float32 (held and nlerp also float64).
    "nlerp_sqrt" normalises by a square root and a division. "bezier_fit" (segment by
    segment only) and its halves "bezier_fit_fitted" / "bezier_fit_exact" are float32
    kernels with the fitted Bezier's arguments. registers (the Bezier families segment by
    segment): CUDA's __maxnreg__ for the kernel, more threads an SM for spills elsewhere.
    terms (the "bezier_fit" families): the fit's number of terms (FIT_TERM_CHOICES)."""
    factories = _BY_SEGMENT if by_segment else _VARIANT_FAMILIES
    options = dict(store=STORES[store], module="unique")
    if registers is not None:
        options["registers"] = registers
    if family.startswith("bezier_fit"):
        options["terms"] = terms
    kernel = factories[family](**options)
    if family.startswith("bezier_fit"):
        return kernel  # typed already
    data = {"slerp_arc": "slerp_arcs", "bezier_arcs": "bezier_arcs", "bezier_arcs_full": "bezier_arcs"}.get(
        family, "keys"
    )
    for q in (wp.quatf,) if data != "keys" else (wp.quatf, wp.quatd):
        wp.overload(kernel, _sampling_args(data, q))
    return kernel



# ---------------------------------------------------------------- key preparation
@wp.kernel
def normalize_keys(
    keys_in: wp.array2d(dtype=Any), keys_out: wp.array2d(dtype=Any), first_bad: wp.array(dtype=wp.int32)
):
    """Unit keys out; the smallest flat index of a NaN, inf or (near) zero key goes to first_bad.
    The norm is taken in float64, so that float32 keys too large to square are normalised."""
    k, j = wp.tid()
    q = keys_in[k, j]
    q64 = wp.quatd(wp.float64(q[0]), wp.float64(q[1]), wp.float64(q[2]), wp.float64(q[3]))
    n2 = q_dot(q64, q64)
    if wp.isfinite(n2) and n2 > wp.float64(1.0e-12):
        keys_out[k, j] = q * type(q[0])(wp.float64(1.0) / wp.sqrt(n2))
    else:
        keys_out[k, j] = q
        wp.atomic_min(first_bad, 0, k * keys_in.shape[1] + j)


@wp.kernel
def check_times(times: wp.array(dtype=wp.float64), strictly_increasing: int, first_bad: wp.array(dtype=wp.int32)):
    i = wp.tid()
    t = times[i]
    bad = not wp.isfinite(t)
    if strictly_increasing != 0 and i > 0:
        if not (t > times[i - 1]):
            bad = True
    if bad:
        wp.atomic_min(first_bad, 0, i)


@wp.kernel
def to_float64(src: wp.array(dtype=Any), dst: wp.array(dtype=wp.float64)):
    i = wp.tid()
    dst[i] = wp.float64(src[i])


@wp.kernel
def align_hemispheres(keys: wp.array2d(dtype=Any), aligned: wp.array2d(dtype=Any)):
    """Per joint, flip each key into the hemisphere of the (aligned) key before it."""
    j = wp.tid()
    prev = keys[0, j]
    aligned[0, j] = prev
    for k in range(1, keys.shape[0]):
        q = q_hemisphere(prev, keys[k, j])
        aligned[k, j] = q
        prev = q


@wp.kernel
def bezier_handles_time(
    keys: wp.array2d(dtype=Any),
    key_times: wp.array(dtype=wp.float64),
    fraction: wp.float64,
    handle_out: wp.array2d(dtype=Any),
    handle_in: wp.array2d(dtype=Any),
):
    """Handles from one angular velocity per key, scaled by the neighbouring intervals.

    In q_n's frame, v- = log(q_{n-1}^-1 q_n) / h_{n-1} and v+ = log(q_n^-1 q_{n+1}) / h_n;
    w_n = (h_n v- + h_{n-1} v+) / (h_{n-1} + h_n) (the slope of the parabola through the
    three keys; v+ or v- alone at the ends). a_n = q_n exp(fraction h_n w_n) and
    b_n = q_n exp(-fraction h_{n-1} w_n): with fraction 1/3 the curve leaves and enters
    every key with velocity w_n in time, on both sides.
    """
    n, j = wp.tid()
    last = keys.shape[0] - 1
    q = keys[n, j]
    qc = q_conj(q)
    s0 = q[3] - q[3]
    vp = q * s0
    vm = q * s0
    hp = wp.float64(0.0)
    hm = wp.float64(0.0)
    if n < last:
        hp = key_times[n + 1] - key_times[n]
        vp = q_log(q_mul(qc, keys[n + 1, j])) * (type(s0)(1.0) / type(s0)(hp))
    if n > 0:
        hm = key_times[n] - key_times[n - 1]
        vm = q_log(q_mul(qc, keys[n - 1, j])) * (type(s0)(-1.0) / type(s0)(hm))
    w = vp + vm
    if n > 0 and n < last:
        w = (vm * type(s0)(hp) + vp * type(s0)(hm)) * (type(s0)(1.0) / type(s0)(hp + hm))
    w = wp.quaternion(w[0], w[1], w[2], s0)
    handle_out[n, j] = q_mul(q, q_exp(w * type(s0)(fraction * hp)))
    handle_in[n, j] = q_mul(q, q_exp(w * type(s0)(-fraction * hm)))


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


# ---------------------------------------------------------------- scalar channels
# translations, scales and blend shape weights: (K, M) scalars, one column per channel
VALUES_HELD, VALUES_LINEAR, VALUES_CUBIC = 0, 1, 2


@wp.kernel
def value_tangents(
    values: wp.array3d(dtype=Any), key_times: wp.array(dtype=wp.float64), tangents: wp.array3d(dtype=Any)
):
    """Slope per key in time, the same rule as the rotation handles: the parabola through
    the key and its neighbours (the one neighbouring chord slope at an end)."""
    n, e = wp.tid()
    last = values.shape[0] - 1
    hp = wp.float64(0.0)
    hm = wp.float64(0.0)
    if n < last:
        hp = key_times[n + 1] - key_times[n]
    if n > 0:
        hm = key_times[n] - key_times[n - 1]
    for c in range(values.shape[2]):
        x = values[n, e, c]
        zero = x - x
        sp = zero
        sm = zero
        if n < last:
            sp = (values[n + 1, e, c] - x) / type(x)(hp)
        if n > 0:
            sm = (x - values[n - 1, e, c]) / type(x)(hm)
        slope = sp + sm
        if n > 0 and n < last:
            slope = (sm * type(x)(hp) + sp * type(x)(hm)) / type(x)(hp + hm)
        tangents[n, e, c] = slope


@wp.kernel
def sample_values(
    mode: int,
    values: wp.array3d(dtype=Any),
    tangents: wp.array3d(dtype=Any),
    key_times: wp.array(dtype=wp.float64),
    seg: wp.array(dtype=wp.int32),
    frac: wp.array(dtype=Any),
    out: wp.array3d(dtype=Any),
):
    """Held, linear, or the C1 cubic Hermite with `tangents` (slopes per time unit);
    one thread per (frame, element), looping over the element's channels."""
    f, e = wp.tid()
    i = seg[f]
    i1 = wp.min(i + 1, values.shape[0] - 1)
    u = frac[f]
    one = type(u)(1.0)
    two = type(u)(2.0)
    three = type(u)(3.0)
    u2 = u * u
    u3 = u2 * u
    h = type(u)(key_times[i1] - key_times[i])
    for c in range(values.shape[2]):
        p0 = values[i, e, c]
        p1 = values[i1, e, c]
        if mode == VALUES_HELD:
            out[f, e, c] = p0
        elif mode == VALUES_LINEAR:
            out[f, e, c] = p0 * (one - u) + p1 * u
        else:
            out[f, e, c] = (
                p0 * (two * u3 - three * u2 + one)
                + tangents[i, e, c] * h * (u3 - two * u2 + u)
                + p1 * (three * u2 - two * u3)
                + tangents[i1, e, c] * h * (u3 - u2)
            )


# ---------------------------------------------------------------- element-wise algebra
@wp.kernel
def unary_quat(op: int, q: wp.array(dtype=Any), out: wp.array(dtype=Any)):
    i = wp.tid()
    x = q[i]
    if op == OP_CONJ:
        out[i] = q_conj(x)
    elif op == OP_INV:
        out[i] = q_inv(x)
    elif op == OP_UNIT:
        out[i] = q_unit(x)
    elif op == OP_LOG:
        out[i] = q_log(x)
    else:
        out[i] = q_exp(x)


@wp.kernel
def binary_quat(op: int, a: wp.array(dtype=Any), b: wp.array(dtype=Any), out: wp.array(dtype=Any)):
    i = wp.tid()
    if op == OP_MUL:
        out[i] = q_mul(a[i], b[i])
    elif op == OP_BISECT:
        out[i] = q_bisect(a[i], b[i])
    else:
        out[i] = q_double(a[i], b[i])


@wp.kernel
def interp_pair(
    op: int, q0: wp.array(dtype=Any), q1: wp.array(dtype=Any), t: wp.array(dtype=Any), out: wp.array(dtype=Any)
):
    """Two-key interpolation element-wise; OP_POW ignores q1 and returns q0^t."""
    i = wp.tid()
    if op == OP_LERP:
        out[i] = q_lerp(q0[i], q1[i], t[i])
    elif op == OP_NLERP:
        out[i] = q_nlerp(q0[i], q1[i], t[i])
    elif op == OP_SLERP:
        out[i] = q_slerp(q0[i], q1[i], t[i])
    elif op == OP_SLERP_POWER:
        out[i] = q_slerp_power(q0[i], q1[i], t[i])
    else:
        out[i] = q_pow(q0[i], t[i])


@wp.kernel
def bezier_pair(
    p0: wp.array(dtype=Any), p1: wp.array(dtype=Any), p2: wp.array(dtype=Any), p3: wp.array(dtype=Any),
    t: wp.array(dtype=Any), out: wp.array(dtype=Any),
):
    i = wp.tid()
    out[i] = q_bezier(p0[i], p1[i], p2[i], p3[i], t[i])


@wp.kernel
def quat_scalar(op: int, a: wp.array(dtype=Any), b: wp.array(dtype=Any), out: wp.array(dtype=Any)):
    """op 0: |a|; op 1: a.b."""
    i = wp.tid()
    if op == 0:
        out[i] = q_norm(a[i])
    else:
        out[i] = q_dot(a[i], b[i])


@wp.kernel
def rotate_vectors(q: wp.array(dtype=Any), v: wp.array(dtype=Any), out: wp.array(dtype=Any)):
    i = wp.tid()
    out[i] = q_rotate(q[i], v[i])


@wp.kernel
def axis_angle_to_quat(axis: wp.array(dtype=Any), angle: wp.array(dtype=Any), out: wp.array(dtype=Any)):
    i = wp.tid()
    out[i] = q_from_axis_angle(axis[i], angle[i])


@wp.kernel
def quat_to_axis_angle(q: wp.array(dtype=Any), axis: wp.array(dtype=Any), angle: wp.array(dtype=Any)):
    i = wp.tid()
    u, a = q_to_axis_angle(q[i])
    axis[i] = u
    angle[i] = a


# ---------------------------------------------------------------- overloads
def _sampling_args(data: str, q) -> list:
    """Argument types of a sampling kernel for quaternion type q: its data arrays (keys;
    keys and both handles; keys, q_perp and W of the slerp arc tables; keys, handles, the
    three q_perp and W of the Bezier's), then key_times, sample_times, fper, jper, out.
    The arc tables' builders take the data part alone."""
    Q2, f64 = wp.array2d(dtype=q), wp.array(dtype=wp.float64)
    scalar, vec3 = (wp.float32, wp.vec3f) if q is wp.quatf else (wp.float64, wp.vec3d)
    arrays = {
        "keys": [Q2],
        "handles": [Q2, Q2, Q2],
        "slerp_arcs": [Q2, Q2, wp.array2d(dtype=scalar)],
        "bezier_arcs": [Q2, Q2, Q2, wp.array3d(dtype=q), wp.array2d(dtype=vec3)],
    }[data]
    return arrays + [f64, f64, int, int, Q2]


def _declare_overloads():
    A1, A2 = wp.array, wp.array2d
    i32 = A1(dtype=wp.int32)
    f64 = A1(dtype=wp.float64)
    for s, q, v in ((wp.float32, wp.quatf, wp.vec3f), (wp.float64, wp.quatd, wp.vec3d)):
        Q1, Q2, S1, V1 = A1(dtype=q), A2(dtype=q), A1(dtype=s), A1(dtype=v)
        wp.overload(segments, [f64, f64, i32, S1])
        for k in (sample_held, sample_lerp, sample_nlerp, sample_slerp, sample_held_by_segment, sample_lerp_by_segment,
                  sample_nlerp_by_segment, sample_slerp_by_segment):
            wp.overload(k, _sampling_args("keys", q))
        for k in (sample_bezier, sample_bezier_by_segment):
            wp.overload(k, _sampling_args("handles", q))
        if s is wp.float32:  # the polynomial SLERP is a float32 algorithm
            for k in (sample_slerp_poly, sample_slerp_poly_by_segment):
                wp.overload(k, _sampling_args("keys", q))
            wp.overload(slerp_arcs, _sampling_args("slerp_arcs", q)[:3])
            for k in (sample_slerp_arc, sample_slerp_arc_by_segment):
                wp.overload(k, _sampling_args("slerp_arcs", q))
            wp.overload(bezier_arcs, _sampling_args("bezier_arcs", q)[:5])
            for k in (
                sample_bezier_arcs,
                sample_bezier_arcs_full,
                sample_bezier_arcs_short,
                sample_bezier_arcs_by_segment,
                sample_bezier_arcs_full_by_segment,
                sample_bezier_arcs_short_by_segment,
            ):
                wp.overload(k, _sampling_args("bezier_arcs", q))
            for k in (sample_bezier_poly, sample_bezier_poly_by_segment):
                wp.overload(k, _sampling_args("handles", q))
        wp.overload(normalize_keys, [Q2, Q2, i32])
        wp.overload(to_float64, [S1, f64])
        wp.overload(align_hemispheres, [Q2, Q2])
        wp.overload(bezier_handles_time, [Q2, f64, wp.float64, Q2, Q2])
        wp.overload(bezier_handles_shoemake, [Q2, wp.float64, Q2, Q2])
        S3 = wp.array3d(dtype=s)
        wp.overload(value_tangents, [S3, f64, S3])
        wp.overload(sample_values, [int, S3, S3, f64, i32, S1, S3])
        wp.overload(unary_quat, [int, Q1, Q1])
        wp.overload(binary_quat, [int, Q1, Q1, Q1])
        wp.overload(interp_pair, [int, Q1, Q1, S1, Q1])
        wp.overload(bezier_pair, [Q1, Q1, Q1, Q1, S1, Q1])
        wp.overload(quat_scalar, [int, Q1, Q1, S1])
        wp.overload(rotate_vectors, [Q1, V1, V1])
        wp.overload(axis_angle_to_quat, [V1, S1, Q1])
        wp.overload(quat_to_axis_angle, [Q1, V1, S1])


_declare_overloads()
