"""Device functions every sampling kernel shares: segment lookup, the snap of sample times to
key times, and the output stores. Functions only: this module compiles nothing by itself."""

from typing import Any

import warp as wp

from .._math import unit_key, unit_tolerance_of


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
def even_keys_hint(key_times: wp.array(dtype=wp.float64), t: wp.float64):
    """A hint for interval_of where a thread has no previous frame's: the interval before
    the one t would lie in were the keys evenly spaced, so that on even keys (rounding either
    way) interval_of's first two tests find it, and on uneven ones it searches as from any
    hint."""
    last = key_times.shape[0] - 1
    first = key_times[0]
    span = key_times[last] - first
    g = int(0)
    if span > wp.float64(0.0):
        x = (t - first) / span * wp.float64(last)
        if x >= wp.float64(1.0) and x < wp.float64(last):  # and not NaN
            g = int(x) - 1
    return g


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


#: a sample time this close to a key time counts as that key time (exporters write key
#: times with float drift, such as 1.0000000521540642 * k): two float32 steps of the key
#: time's magnitude (2**-22 |t|), but at least 1e-6 and at most 1e-3 of the interval
SNAP_TIME_RELATIVE = wp.constant(wp.float64(2.0**-22))
SNAP_INTERVAL_MIN = wp.constant(wp.float64(1.0e-6))
SNAP_INTERVAL_MAX = wp.constant(wp.float64(1.0e-3))


@wp.func
def snap_tolerance(key_time: wp.float64, interval: wp.float64):
    return wp.clamp(SNAP_TIME_RELATIVE * wp.abs(key_time), SNAP_INTERVAL_MIN * interval, SNAP_INTERVAL_MAX * interval)


# ---------------------------------------------------------------- output stores
# Warp's quaternion is a plain struct of four floats (4-byte alignment), so `out[f, j] = q`
@wp.func
def store_plain(out: wp.array2d(dtype=Any), f: int, j: int, q: Any):
    out[f, j] = q


# ---------------------------------------------------------------- keys checked where read
@wp.func
def checked_key(keys: wp.array2d(dtype=Any), k: int, j: int, first_bad: wp.array2d(dtype=wp.int32)):
    """keys[k, j] made unit as a sampler prepares its keys (unit_key, at its precision's
    tolerance); where it is NaN, inf or (near) zero its flat index k * J + j goes to
    first_bad[0, 0] (the smallest such index read, as the keys' own check reports it)."""
    q = keys[k, j]
    unit, bad = unit_key(q, unit_tolerance_of(q))
    if bad:
        wp.atomic_min(first_bad, 0, 0, k * keys.shape[1] + j)
    return unit


# ---------------------------------------------------------------- the loop skeleton
#: the data layouts of the sampling kernels: the arrays each family reads (sampling_args)
DATA_LAYOUTS = ("keys", "keys_checked", "handles", "slerp_arcs", "bezier_arcs", "key_window")
#: how many data arrays every sampling kernel but the fitted Bezier's takes; a layout of
#: fewer passes None for the rest
DATA_ARRAYS = 5


def sampling_kernel(evaluate, data: str, *, by_segment: bool, module: str, store=store_plain,
                    registers: int | None = None):
    """The sampling kernel of a family: evaluate(segment, u) gives the sample at the fraction
    u (float64) of the way through a segment, from the segment's constants of one joint as
    the layout `data` loads them (a tuple; i the segment's key, i1 the next, clamped):

    - "keys" (keys): (keys[i], keys[i1])
    - "keys_checked" (keys as given, first_bad): (keys[i], keys[i1]), each checked and made
      unit where it is read (checked_key), for a one-shot call that prepares no keys
    - "handles" (keys, handle_out, handle_in): the four control points q_i, a_i, b_i1, q_i1
    - "slerp_arcs" (keys, perp, angle): (keys[i], perp[i], angle[i])
    - "bezier_arcs" (keys, handle_out, handle_in, perp, angle): (q_i, a_i, b_i1, the three
      perp[i, ., 0..2], angle[i])
    - "key_window" (keys): (keys[i - 1], keys[i], keys[i1], keys[i1 + 1], and the intervals
      t_i - t_{i-1}, t_i1 - t_i, t_{i1+1} - t_i1 in float64), clamped at the ends, where
      an interval is then 0

    The kernel takes DATA_ARRAYS data arrays (the layout's, then None), key_times,
    sample_times, fper, jper, out; it is built in the Warp module named `module`.

    The frame loop (by_segment False: a block of fper frames x jper joints a thread, the
    CPU's shape, where a thread writes a contiguous run of one frame) loads each joint's
    segment for each frame. The segment loop (one joint a thread, CUDA's shape) loads it
    once and writes frames until one leaves the segment's time range: a sample then costs
    the time load, two float64 comparisons, the fraction and the evaluation. The loads stay
    in the kernel's own body, once in each loop: arrays indexed inside a function, or one
    joint loop around both, cost CUDA registers (sass_report: the exact Bezier's 76 to 92
    and 94). registers: CUDA's register cap, if any.
    """
    if data not in DATA_LAYOUTS:
        raise ValueError(f"data must be one of {DATA_LAYOUTS}, got {data!r}")

    @wp.kernel(module=module, enable_backward=False, cuda_max_registers=registers)
    def sample(keys: wp.array2d(dtype=Any), a: wp.array2d(dtype=Any), b: wp.array2d(dtype=Any),
               c: wp.array3d(dtype=Any), d: wp.array2d(dtype=Any), key_times: wp.array(dtype=wp.float64),
               sample_times: wp.array(dtype=wp.float64), fper: int, jper: int, out: wp.array2d(dtype=Any)):
        g, h = wp.tid()
        last = keys.shape[0] - 1
        f = g * fper
        f_end = wp.min(f + fper, out.shape[0])
        i = int(0)
        if wp.static(by_segment):
            j = h
            while f < f_end:
                t = sample_times[f]
                i, lo, hi, inv = segment_at(key_times, t, i)
                i1 = wp.min(i + 1, last)
                if wp.static(data == "bezier_arcs"):
                    segment = (keys[i, j], a[i, j], b[i1, j], c[i, j, 0], c[i, j, 1], c[i, j, 2], d[i, j])
                elif wp.static(data == "handles"):
                    segment = (keys[i, j], a[i, j], b[i1, j], keys[i1, j])
                elif wp.static(data == "slerp_arcs"):
                    segment = (keys[i, j], a[i, j], b[i, j])
                elif wp.static(data == "key_window"):
                    i0, i2 = wp.max(i - 1, 0), wp.min(i1 + 1, last)
                    segment = (keys[i0, j], keys[i, j], keys[i1, j], keys[i2, j], key_times[i] - key_times[i0],
                               key_times[i1] - key_times[i], key_times[i2] - key_times[i1])
                elif wp.static(data == "keys_checked"):
                    segment = (checked_key(keys, i, j, a), checked_key(keys, i1, j, a))
                else:
                    segment = (keys[i, j], keys[i1, j])
                more = bool(True)
                while more:
                    store(out, f, j, evaluate(segment, (t - lo) * inv))
                    f, t, more = next_frame(sample_times, f, f_end, lo, hi)
        else:
            lo, hi, inv = wp.float64(0.0), wp.float64(0.0), wp.float64(0.0)
            j_first = h * jper
            j_end = wp.min(j_first + jper, out.shape[1])
            while f < f_end:
                t = sample_times[f]
                i, lo, hi, inv = advance(key_times, t, i, lo, hi, inv)
                i1 = wp.min(i + 1, last)
                j = j_first
                while j < j_end:
                    if wp.static(data == "bezier_arcs"):
                        segment = (keys[i, j], a[i, j], b[i1, j], c[i, j, 0], c[i, j, 1], c[i, j, 2], d[i, j])
                    elif wp.static(data == "handles"):
                        segment = (keys[i, j], a[i, j], b[i1, j], keys[i1, j])
                    elif wp.static(data == "slerp_arcs"):
                        segment = (keys[i, j], a[i, j], b[i, j])
                    elif wp.static(data == "key_window"):
                        i0, i2 = wp.max(i - 1, 0), wp.min(i1 + 1, last)
                        segment = (keys[i0, j], keys[i, j], keys[i1, j], keys[i2, j], key_times[i] - key_times[i0],
                                   key_times[i1] - key_times[i], key_times[i2] - key_times[i1])
                    elif wp.static(data == "keys_checked"):
                        segment = (checked_key(keys, i, j, a), checked_key(keys, i1, j, a))
                    else:
                        segment = (keys[i, j], keys[i1, j])
                    store(out, f, j, evaluate(segment, (t - lo) * inv))
                    j += 1
                f += 1

    return sample


def sampling_kernels(evaluate, data: str = "keys", *, module: str) -> tuple:
    """A family's (frame loop, segment loop) kernels (sampling_kernel), in one module."""
    return tuple(sampling_kernel(evaluate, data, by_segment=s, module=module) for s in (False, True))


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


_QUAT_AT = """
    return *reinterpret_cast<const {T}*>(reinterpret_cast<const char*>(a.data)
                                         + static_cast<size_t>(static_cast<unsigned>(i)) * a.strides[0]
                                         + static_cast<size_t>(static_cast<unsigned>(j)) * a.strides[1]);
"""
_SET_QUAT_AT = """
    *reinterpret_cast<{T}*>(reinterpret_cast<char*>(a.data)
                            + static_cast<size_t>(static_cast<unsigned>(i)) * a.strides[0]
                            + static_cast<size_t>(static_cast<unsigned>(j)) * a.strides[1]) = q;
"""


@wp.func_native(_QUAT_AT.format(T="wp::quatf"))
def quat_at(a: wp.array2d(dtype=wp.quatf), i: int, j: int) -> wp.quatf:
    """a[i, j] for 0 <= i, j within a, addressed from its pointer and strides, without the
    negative index's wrap that Warp's a[i, j] computes (5% of the keys' normalisation pass
    on the CPU)."""
    ...


@wp.func_native(_QUAT_AT.format(T="wp::quatd"))
def quat_at(a: wp.array2d(dtype=wp.quatd), i: int, j: int) -> wp.quatd:  # noqa: F811 (the float64 overload)
    ...


@wp.func_native(_SET_QUAT_AT.format(T="wp::quatf"))
def set_quat_at(a: wp.array2d(dtype=wp.quatf), i: int, j: int, q: wp.quatf):
    """a[i, j] = q for 0 <= i, j within a (quat_at's addressing)."""
    ...


@wp.func_native(_SET_QUAT_AT.format(T="wp::quatd"))
def set_quat_at(a: wp.array2d(dtype=wp.quatd), i: int, j: int, q: wp.quatd):  # noqa: F811 (the float64 overload)
    ...


def sampling_args(data: str, q) -> list:
    """Argument types of a sampling kernel for quaternion type q: its data arrays (keys;
    keys and the (1, 1) first bad key's index; keys and both handles; keys, q_perp and W of
    the slerp arc tables; keys, handles, the three q_perp and W of the Bezier's), padded
    to DATA_ARRAYS with the types of the arrays it does not read, then key_times,
    sample_times, fper, jper, out. The arc tables' builders take the layout's arrays alone
    (sampling_args(data, q)[:len(layout)])."""
    Q2, f64 = wp.array2d(dtype=q), wp.array(dtype=wp.float64)
    scalar, vec3 = (wp.float32, wp.vec3f) if q is wp.quatf else (wp.float64, wp.vec3d)
    arrays = {
        "keys": [Q2],
        "keys_checked": [Q2, wp.array2d(dtype=wp.int32)],
        "key_window": [Q2],
        "handles": [Q2, Q2, Q2],
        "slerp_arcs": [Q2, Q2, wp.array2d(dtype=scalar)],
        "bezier_arcs": [Q2, Q2, Q2, wp.array3d(dtype=q), wp.array2d(dtype=vec3)],
    }[data]
    padding = [Q2, Q2, Q2, wp.array3d(dtype=q), Q2][len(arrays):]
    return arrays + padding + [f64, f64, int, int, Q2]


def sampling_inputs(arrays: list) -> list:
    """A sampling kernel's data inputs: the layout's arrays, then None up to DATA_ARRAYS."""
    return list(arrays) + [None] * (DATA_ARRAYS - len(arrays))
