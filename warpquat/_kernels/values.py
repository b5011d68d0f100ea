"""Translations, scales and blend shape weights: held, linear and the C1 cubic; and
rotations as USD's own Get interpolates them (GfSlerp), to measure what USD shows."""

from typing import Any

import warp as wp

from .._math import half3_lerp_as_usd, half_round, q_slerp_as_usd, slerp_as_usd_arc, slerp_as_usd_mix, vec3_lerp_as_usd
from .lookup import even_keys_hint, locate
from .overloads import declare

# forward-only kernels: no adjoints to generate, so the module compiles in about half the time
wp.set_module_options({"enable_backward": False})


@wp.kernel
def segments(
    key_times: wp.array(dtype=wp.float64),
    sample_times: wp.array(dtype=wp.float64),
    seg: wp.array(dtype=wp.int32),
    frac: wp.array(dtype=wp.float64),
):
    """locate() for each sample time, into arrays (the scalar channels' kernels read them):
    the fraction in float64, (t - t_i) / (t_i+1 - t_i), as USD computes it."""
    f = wp.tid()
    t = sample_times[f]
    i, u = locate(key_times, t, even_keys_hint(key_times, t))
    seg[f] = i
    frac[f] = u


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
    half: int,
    values: wp.array3d(dtype=Any),
    tangents: wp.array3d(dtype=Any),
    key_times: wp.array(dtype=wp.float64),
    seg: wp.array(dtype=wp.int32),
    frac: wp.array(dtype=wp.float64),
    eper: int,
    out: wp.array3d(dtype=Any),
):
    """Held, linear, or the C1 cubic Hermite with `tangents` (slopes per time unit);
    one thread per frame and block of `eper` elements (the CPU's 256: a contiguous run of
    the output; CUDA's 1: neighbouring threads write neighbouring elements), looping over
    each element's channels. Linear is USD's own arithmetic (GfLerp): (1 - a) x0 + a x1,
    for a vector's channels each product in float64 rounded to the values' precision and
    then their sum, for scalars (one channel: float[]) all in float64 rounded once, so that
    a float32 sample is the bits USD's Get returns between two keys;
    with `half` (float32 values that are halves, as half3 scales), each product in float32
    rounded to a half, and their sum too, as USD's GfVec3h does. Every mode's output is then
    a half."""
    f, g = wp.tid()
    i = seg[f]
    i1 = wp.min(i + 1, values.shape[0] - 1)
    a = frac[f]
    u = values.dtype(a)
    one = type(u)(1.0)
    two = type(u)(2.0)
    three = type(u)(3.0)
    u2 = u * u
    u3 = u2 * u
    h = type(u)(key_times[i1] - key_times[i])
    e = g * eper
    e_end = wp.min(e + eper, out.shape[1])
    while e < e_end:  # while loops: Warp's range loop costs a few instructions an iteration
        c = int(0)
        while c < values.shape[2]:
            p0 = values[i, e, c]
            p1 = values[i1, e, c]
            x = p0
            if mode == VALUES_LINEAR:
                if half != 0:
                    x0 = wp.float32(wp.float16(wp.float32(p0) * wp.float32(wp.float64(1.0) - a)))
                    x = type(p0)(x0 + wp.float32(wp.float16(wp.float32(p1) * wp.float32(a))))
                elif values.shape[2] == 1:  # a scalar (float[]): GfLerp all in double, rounded once
                    x = type(p0)(wp.float64(p0) * (wp.float64(1.0) - a) + wp.float64(p1) * a)
                else:  # a vector's channels (GfVec3f): each product rounded, then their sum
                    x = type(p0)(wp.float64(p0) * (wp.float64(1.0) - a)) + type(p0)(wp.float64(p1) * a)
            elif mode == VALUES_CUBIC:
                x = (
                    p0 * (two * u3 - three * u2 + one)
                    + tangents[i, e, c] * h * (u3 - two * u2 + u)
                    + p1 * (three * u2 - two * u3)
                    + tangents[i1, e, c] * h * (u3 - u2)
                )
            if half != 0:
                x = type(p0)(wp.float16(wp.float32(x)))
            out[f, e, c] = x
            c += 1
        e += 1


@wp.kernel
def sample_vec3f(
    mode: int,
    half: int,
    values: wp.array2d(dtype=wp.vec3f),
    tangents: wp.array2d(dtype=wp.vec3f),
    key_times: wp.array(dtype=wp.float64),
    seg: wp.array(dtype=wp.int32),
    frac: wp.array(dtype=wp.float64),
    out: wp.array2d(dtype=wp.vec3f),
):
    """sample_values' bits for float32 3-vectors (translations, scales; halves held in
    float32 where `half`), for the CPU: one thread a frame, its loop over the elements
    chosen once per launch, so that each loop is free of branches and LLVM vectorises it
    (4-6x the generic kernel's loop over channels)."""
    f = wp.tid()
    i = seg[f]
    i1 = wp.min(i + 1, values.shape[0] - 1)
    a = frac[f]
    b = wp.float64(1.0) - a
    n = out.shape[1]
    e = int(0)
    if mode == VALUES_LINEAR and half == 0:
        while e < n:
            out[f, e] = vec3_lerp_as_usd(values[i, e], values[i1, e], a, b)
            e += 1
    elif mode == VALUES_LINEAR:
        a32 = wp.float32(a)
        b32 = wp.float32(b)
        while e < n:
            out[f, e] = half3_lerp_as_usd(values[i, e], values[i1, e], a32, b32)
            e += 1
    elif mode == VALUES_CUBIC:  # the generic kernel's arithmetic, in the same order
        u = wp.float32(a)
        u2 = u * u
        u3 = u2 * u
        h = wp.float32(key_times[i1] - key_times[i])
        w0 = wp.float32(2.0) * u3 - wp.float32(3.0) * u2 + wp.float32(1.0)
        w1 = u3 - wp.float32(2.0) * u2 + u
        w2 = wp.float32(3.0) * u2 - wp.float32(2.0) * u3
        w3 = u3 - u2
        while e < n:
            x = values[i, e] * w0 + (tangents[i, e] * h) * w1 + values[i1, e] * w2 + (tangents[i1, e] * h) * w3
            if half != 0:
                x = wp.vec3f(half_round(x[0]), half_round(x[1]), half_round(x[2]))
            out[f, e] = x
            e += 1
    else:
        while e < n:
            out[f, e] = values[i, e]
            e += 1


@wp.kernel
def arcs_as_usd(keys: wp.array2d(dtype=wp.quatf), row_base: int, arcs: wp.array2d(dtype=wp.vec3f)):
    """Per segment and joint, what GfSlerp computes of its two keys once (slerp_as_usd_arc),
    for the rows from row_base; the last key's row is unused."""
    i, j = wp.tid()
    k = i + row_base
    arcs[k, j] = slerp_as_usd_arc(keys[k, j], keys[wp.min(k + 1, keys.shape[0] - 1), j])


@wp.kernel
def sample_rotations_as_usd(
    keys: wp.array2d(dtype=wp.quatf),
    arcs: wp.array2d(dtype=wp.vec3f),
    seg: wp.array(dtype=wp.int32),
    frac: wp.array(dtype=wp.float64),
    out: wp.array2d(dtype=wp.quatf),
):
    """What USD's Get returns for quatf keys (key, joint) at each sample (segments' seg,
    frac): the stored key on a key time or outside the key range (fraction 0), else
    GfSlerp's arithmetic from the segment's arc (arcs_as_usd; made here where `arcs` is
    empty, for samples fewer than the keys); one thread a frame, looping over the joints."""
    f = wp.tid()
    i = seg[f]
    a = frac[f]
    i1 = wp.min(i + 1, keys.shape[0] - 1)
    j = int(0)
    while j < keys.shape[1]:
        q = keys[i, j]
        if a > wp.float64(0.0):
            q1 = keys[i1, j]
            if arcs.shape[0] > 0:
                q = slerp_as_usd_mix(q, q1, a, arcs[i, j])
            else:
                q = slerp_as_usd_mix(q, q1, a, slerp_as_usd_arc(q, q1))
        out[f, j] = q
        j += 1


@wp.kernel
def slerp_pairs_as_usd(
    q0: wp.array(dtype=wp.quatf),
    q1: wp.array(dtype=wp.quatf),
    alpha: wp.array(dtype=wp.float64),
    out: wp.array(dtype=wp.quatf),
):
    """GfSlerp(alpha[i], q0[i], q1[i]) as USD computes it between two samples (0 < alpha
    < 1); q0 itself where alpha is 0, as Get returns a sample on its time."""
    i = wp.tid()
    q = q0[i]
    if alpha[i] > wp.float64(0.0):
        q = q_slerp_as_usd(q, q1[i], alpha[i])
    out[i] = q


def _declare_overloads():
    i32, f64 = wp.array(dtype=wp.int32), wp.array(dtype=wp.float64)
    for s in (wp.float32, wp.float64):
        S3 = wp.array3d(dtype=s)
        declare(value_tangents, s, [S3, f64, S3])
        declare(sample_values, s, [int, int, S3, S3, f64, i32, f64, int, S3])


_declare_overloads()
