"""Device functions: quaternion algebra and interpolation (pure math, no validation).

Layout everywhere is (x, y, z, w): ``q[0], q[1], q[2]`` is the vector part and ``q[3]``
the scalar part. Every function is generic over the scalar type (float32 and float64);
literals are made in the argument's own type with ``type(s)(...)``.
"""

from typing import Any

import warp as wp

# Below this 4D half-angle (radians) SLERP falls back to NLERP, whose deviation from the
# true arc is O(angle^3), far under float64 precision here; sinc uses its series below it.
SMALL_ANGLE = 1.0e-4


@wp.func
def q_dot(a: Any, b: Any):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3]


@wp.func
def q_mul(a: Any, b: Any):
    """Hamilton product [s1 s2 - v1.v2, s1 v2 + s2 v1 + v1 x v2]."""
    return wp.quaternion(
        a[3] * b[0] + b[3] * a[0] + (a[1] * b[2] - a[2] * b[1]),
        a[3] * b[1] + b[3] * a[1] + (a[2] * b[0] - a[0] * b[2]),
        a[3] * b[2] + b[3] * a[2] + (a[0] * b[1] - a[1] * b[0]),
        a[3] * b[3] - (a[0] * b[0] + a[1] * b[1] + a[2] * b[2]),
    )


@wp.func
def q_norm(q: Any):
    return wp.sqrt(q_dot(q, q))


@wp.func
def q_unit(q: Any):
    n = q_norm(q)
    return q * (type(n)(1.0) / n)


@wp.func
def q_pure(v: Any):
    """The pure quaternion [0, v] of a 3-vector."""
    return wp.quaternion(v[0], v[1], v[2], type(v[0])(0.0))


@wp.func
def q_conj(q: Any):
    return wp.quaternion(-q[0], -q[1], -q[2], q[3])


@wp.func
def q_inv(q: Any):
    """q* / |q|^2: the two-sided inverse of any non-zero quaternion."""
    n2 = q_dot(q, q)
    return q_conj(q) * (type(n2)(1.0) / n2)


@wp.func
def q_rotate(q: Any, p: Any):
    """p' = q [0, p] q^-1, also for non-unit q (the scale cancels)."""
    r = q_mul(q_mul(q, q_pure(p)), q_inv(q))
    return wp.vector(r[0], r[1], r[2])


@wp.func
def vec_len3(x: Any, y: Any, z: Any):
    return wp.sqrt(x * x + y * y + z * z)


@wp.func
def sinc(x: Any):
    """sin(x) / x, with its series near 0."""
    if wp.abs(x) < type(x)(SMALL_ANGLE):
        return type(x)(1.0) - x * x / type(x)(6.0)
    return wp.sin(x) / x


@wp.func
def q_from_axis_angle(axis: Any, angle: Any):
    """[sin(angle/2) u, cos(angle/2)] with u the unit axis; a zero axis gives identity."""
    n = vec_len3(axis[0], axis[1], axis[2])
    zero = type(angle)(0.0)
    half = angle * type(angle)(0.5)
    s = zero
    if n > zero:
        s = wp.sin(half) / n
    return wp.quaternion(axis[0] * s, axis[1] * s, axis[2] * s, wp.cos(half))


@wp.func
def q_to_axis_angle(q: Any):
    """(unit axis, angle in [0, 2 pi)) of a quaternion of any length; identity gives x axis."""
    vn = vec_len3(q[0], q[1], q[2])
    zero = type(vn)(0.0)
    angle = type(vn)(2.0) * wp.atan2(vn, q[3])
    axis = wp.vector(type(vn)(1.0), zero, zero)
    if vn > zero:
        axis = wp.vector(q[0] / vn, q[1] / vn, q[2] / vn)
    return axis, angle


@wp.func
def q_log(q: Any):
    """log q = [v/|v| atan2(|v|, s), ln|q|]; a negative real q takes the x axis."""
    vn = vec_len3(q[0], q[1], q[2])
    zero = type(vn)(0.0)
    theta = wp.atan2(vn, q[3])
    f = zero
    if vn > zero:
        f = theta / vn
    else:
        f = type(vn)(1.0) / q[3]
    r = wp.quaternion(q[0] * f, q[1] * f, q[2] * f, wp.log(q_norm(q)))
    if vn == zero and q[3] < zero:
        r = wp.quaternion(theta, zero, zero, r[3])
    return r


@wp.func
def q_exp(q: Any):
    """exp [v, s] = e^s [v/|v| sin|v|, cos|v|]."""
    vn = vec_len3(q[0], q[1], q[2])
    e = wp.exp(q[3])
    f = e * sinc(vn)
    return wp.quaternion(q[0] * f, q[1] * f, q[2] * f, e * wp.cos(vn))


@wp.func
def q_pow(q: Any, t: Any):
    """q^t = exp(t log q)."""
    return q_exp(q_log(q) * t)


@wp.func
def q_hemisphere(q0: Any, q1: Any):
    """q1 or -q1, whichever lies in q0's hemisphere (q0.q1 >= 0; exactly 0 keeps q1)."""
    d = q_dot(q0, q1)
    if d < type(d)(0.0):
        return -q1
    return q1


@wp.func
def q_lerp(q0: Any, q1: Any, t: Any):
    """(1 - t) q0 + t q1 after the hemisphere choice; NOT unit length in between."""
    q1s = q_hemisphere(q0, q1)
    return q0 * (type(t)(1.0) - t) + q1s * t


@wp.func
def q_nlerp(q0: Any, q1: Any, t: Any):
    return q_unit(q_lerp(q0, q1, t))


@wp.func
def q_slerp(q0: Any, q1: Any, t: Any):
    """Shortest-path SLERP in the sine form, sin((1-t)W)/sin W q0 + sin(tW)/sin W q1.

    The angle comes from atan2 (no acos of a dot past 1), nearly equal keys fall back to
    NLERP (no jump to the midpoint), and t = 0 returns q0 bit for bit.
    """
    q1s = q_hemisphere(q0, q1)
    w = type(t)(2.0) * wp.atan2(q_norm(q1s - q0), q_norm(q1s + q0))
    one = type(t)(1.0)
    if w < type(t)(SMALL_ANGLE):
        return q_unit(q0 * (one - t) + q1s * t)
    inv_s = one / wp.sin(w)
    return q0 * (wp.sin((one - t) * w) * inv_s) + q1s * (wp.sin(t * w) * inv_s)


@wp.func
def q_slerp_power(q0: Any, q1: Any, t: Any):
    """Shortest-path SLERP in the power form q0 (q0^-1 q1)^t."""
    q1s = q_hemisphere(q0, q1)
    return q_mul(q0, q_pow(q_mul(q_inv(q0), q1s), t))


@wp.func
def q_bisect(p: Any, q: Any):
    return q_unit(p + q)


@wp.func
def q_double(p: Any, q: Any):
    """2 (p.q) q - p: p reflected through q on the sphere."""
    return q * (type(p[0])(2.0) * q_dot(p, q)) - p


@wp.func
def q_bezier(p0: Any, p1: Any, p2: Any, p3: Any, t: Any):
    """De Casteljau of SLERPs on the control points p0, p1, p2, p3."""
    p01 = q_slerp(p0, p1, t)
    p11 = q_slerp(p1, p2, t)
    p21 = q_slerp(p2, p3, t)
    p02 = q_slerp(p01, p11, t)
    p12 = q_slerp(p11, p21, t)
    return q_slerp(p02, p12, t)
