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
#: how far the Bezier's handles go by default: a third of the way reproduces constant-speed
#: motion exactly (MATH.md)
DEFAULT_HANDLE_FRACTION = 1.0 / 3.0


@wp.func
def q_dot(a: Any, b: Any):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3]


#: a key whose squared norm, in its own precision, lies this close to 1 is unit to that
#: precision and is used as stored (USD's Get hands back the stored key); others are
#: normalised. 2**-20 for float32 is eight times the rounding of a unit key's components
#: (2**-23 on the squared norm): a norm within 4 ulps of 1
UNIT_TOLERANCE_FLOAT32 = 2.0**-20
UNIT_TOLERANCE_FLOAT64 = 2.0**-49
_UNIT_TOLERANCE_F32 = wp.constant(wp.float64(UNIT_TOLERANCE_FLOAT32))
_UNIT_TOLERANCE_F64 = wp.constant(wp.float64(UNIT_TOLERANCE_FLOAT64))


@wp.func
def unit_tolerance_of(q: wp.quatf):
    return _UNIT_TOLERANCE_F32


@wp.func
def unit_tolerance_of(q: wp.quatd):  # noqa: F811 (the float64 keys' overload)
    return _UNIT_TOLERANCE_F64


@wp.func
def is_unit(q: Any, unit_tolerance: wp.float64):
    """Whether q's squared norm, in its own precision, lies within unit_tolerance of 1 (a
    NaN or inf fails the test): unit_key then takes q as stored."""
    return wp.abs(q_dot(q, q) - type(q[0])(1.0)) <= type(q[0])(unit_tolerance)


@wp.func
def unit_key(q: Any, unit_tolerance: wp.float64):
    """(q made unit, whether q is bad), as every sampler prepares its keys: q as stored where
    it is unit to its precision (is_unit); else q over its norm taken in float64 (so that
    float32 keys too large to square are normalised too). Bad: NaN, inf or (near) zero,
    whose result is no unit key (the caller raises)."""
    if is_unit(q, unit_tolerance):
        return q, False
    q64 = wp.quatd(wp.float64(q[0]), wp.float64(q[1]), wp.float64(q[2]), wp.float64(q[3]))
    n2 = q_dot(q64, q64)
    # finite and over 1e-12 (a NaN fails both tests)
    bad = not (n2 > wp.float64(1.0e-12) and n2 <= wp.float64(1.7976931348623157e308))
    return q * type(q[0])(wp.float64(1.0) / wp.sqrt(n2)), bad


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
def q_log_vector(q: Any):
    """log q without its real part ln|q| (0 for a unit q): [v/|v| atan2(|v|, s), 0]; a
    negative real q takes the x axis."""
    vn = vec_len3(q[0], q[1], q[2])
    zero = type(vn)(0.0)
    theta = wp.atan2(vn, q[3])
    f = zero
    if vn > zero:
        f = theta / vn
    else:
        f = type(vn)(1.0) / q[3]
    r = wp.quaternion(q[0] * f, q[1] * f, q[2] * f, zero)
    if vn == zero and q[3] < zero:
        r = wp.quaternion(theta, zero, zero, zero)
    return r


@wp.func
def q_log(q: Any):
    """log q = [v/|v| atan2(|v|, s), ln|q|]; a negative real q takes the x axis."""
    r = q_log_vector(q)
    return wp.quaternion(r[0], r[1], r[2], wp.log(q_norm(q)))


@wp.func
def q_exp(q: Any):
    """exp [v, s] = e^s [v/|v| sin|v|, cos|v|]."""
    vn = vec_len3(q[0], q[1], q[2])
    e = wp.exp(q[3])
    f = e * sinc(vn)
    return wp.quaternion(q[0] * f, q[1] * f, q[2] * f, e * wp.cos(vn))


@wp.func
def q_exp_vector(q: Any):
    """exp [v, 0] = [v/|v| sin|v|, cos|v|]: q_exp of q's vector part (its real part is not read)."""
    vn = vec_len3(q[0], q[1], q[2])
    f = sinc(vn)
    return wp.quaternion(q[0] * f, q[1] * f, q[2] * f, wp.cos(vn))


@wp.func
def q_pow(q: Any, t: Any):
    """q^t = exp(t log q)."""
    return q_exp(q_log(q) * t)


@wp.func
def q_hemisphere(q0: Any, q1: Any):
    """q1 or -q1, whichever lies in q0's hemisphere (q0.q1 >= 0; exactly 0 keeps q1)."""
    d = q_dot(q0, q1)
    # q1 times a sign, not a branch (signs flip unpredictably) nor a select of quaternions,
    # which LLVM leaves scalar in the CPU's vectorised kernels: the same bits
    return q1 * wp.where(d < type(d)(0.0), type(d)(-1.0), type(d)(1.0))


@wp.func
def q_select(condition: bool, a: Any, b: Any):
    """a where condition, else b, a component at a time: selects of scalars, which LLVM
    vectorises in the CPU's flat kernels (an if that assigns a quaternion, or wp.where of
    two, it leaves scalar there)."""
    return wp.quaternion(wp.where(condition, a[0], b[0]), wp.where(condition, a[1], b[1]),
                         wp.where(condition, a[2], b[2]), wp.where(condition, a[3], b[3]))


@wp.func
def slerp_as_usd_arc(q0: wp.quatf, q1: wp.quatf):
    """The part of USD's GfSlerp(alpha, q0, q1) for GfQuatf that alpha does not change:
    (angle, its sine, sign of q1's weight), the angle -1 where GfSlerp mixes linearly
    (keys within about 0.5 degrees). Its float dot (vector part, then the real part) in
    double from there; acos in double rounded to float, that angle's float sine."""
    dot = q0[0] * q1[0] + q0[1] * q1[1] + q0[2] * q1[2]
    dot = dot + q0[3] * q1[3]
    cos_theta = wp.float64(dot)
    sign = wp.float32(1.0)
    if cos_theta < wp.float64(0.0):
        cos_theta = -cos_theta
        sign = wp.float32(-1.0)
    theta = wp.float32(-1.0)
    sin_theta = wp.float32(0.0)
    if wp.float64(1.0) - cos_theta > wp.float64(0.00001):
        theta = wp.float32(wp.acos(cos_theta))
        sin_theta = wp.sin(theta)
    return wp.vec3f(theta, sin_theta, sign)


@wp.func
def slerp_as_usd_mix(q0: wp.quatf, q1: wp.quatf, alpha: wp.float64, arc: wp.vec3f):
    """GfSlerp(alpha, q0, q1) from its arc (slerp_as_usd_arc): each weight sin(.) / sin(angle)
    in double (or 1 - alpha and alpha, where it mixes linearly), rounded to float; then the
    float sum of float products, not normalised."""
    scale0 = wp.float64(1.0) - alpha
    scale1 = alpha
    if arc[0] >= wp.float32(0.0):
        theta = wp.float64(arc[0])
        sin_theta = wp.float64(arc[1])
        scale0 = wp.sin((wp.float64(1.0) - alpha) * theta) / sin_theta
        scale1 = wp.sin(alpha * theta) / sin_theta
    s0 = wp.float32(scale0)
    s1 = wp.float32(scale1) * arc[2]  # the sign: exact, as GfSlerp's -scale1
    return wp.quatf(s0 * q0[0] + s1 * q1[0], s0 * q0[1] + s1 * q1[1], s0 * q0[2] + s1 * q1[2],
                    s0 * q0[3] + s1 * q1[3])


@wp.func
def q_slerp_as_usd(q0: wp.quatf, q1: wp.quatf, alpha: wp.float64):
    """USD's GfSlerp(alpha, q0, q1) for GfQuatf, operation for operation, so that on the
    CPU (the same libm) it gives the bits USD's Get returns between two quatf samples
    (slerp_as_usd_arc, then slerp_as_usd_mix). Keys within about 0.5 degrees are mixed
    linearly and not normalised, as USD does. alpha = 0 computes the formula, not q0:
    USD's Get returns a stored sample on its time without calling GfSlerp."""
    return slerp_as_usd_mix(q0, q1, alpha, slerp_as_usd_arc(q0, q1))


@wp.func
def vec3_lerp_as_usd(p0: wp.vec3f, p1: wp.vec3f, a: wp.float64, b: wp.float64):
    """GfLerp(a, p0, p1) of GfVec3f as USD computes it, b = 1 - a: each product in double
    rounded to float, then their float sum."""
    return wp.vec3f(
        wp.float32(wp.float64(p0[0]) * b) + wp.float32(wp.float64(p1[0]) * a),
        wp.float32(wp.float64(p0[1]) * b) + wp.float32(wp.float64(p1[1]) * a),
        wp.float32(wp.float64(p0[2]) * b) + wp.float32(wp.float64(p1[2]) * a),
    )


@wp.func
def half_round(x: wp.float32):
    """x rounded to the nearest half, as a float32."""
    return wp.float32(wp.float16(x))


@wp.func
def half3_lerp_as_usd(p0: wp.vec3f, p1: wp.vec3f, a: wp.float32, b: wp.float32):
    """GfLerp(a, p0, p1) of GfVec3h (halves held in float32), b = 1 - a rounded to
    float: each product in float rounded to a half, and their sum too."""
    return wp.vec3f(
        half_round(half_round(p0[0] * b) + half_round(p1[0] * a)),
        half_round(half_round(p0[1] * b) + half_round(p1[1] * a)),
        half_round(half_round(p0[2] * b) + half_round(p1[2] * a)),
    )


@wp.func
def q_lerp(q0: Any, q1: Any, t: Any):
    """(1 - t) q0 + t q1 after the hemisphere choice; NOT unit length in between."""
    q1s = q_hemisphere(q0, q1)
    return q0 * (type(t)(1.0) - t) + q1s * t


@wp.func
def q_nlerp(q0: Any, q1: Any, t: Any):
    """q_lerp normalised (by rsqrt: on CUDA within an ulp or two of a square root and a division)."""
    q = q_lerp(q0, q1, t)
    return q * rsqrt(q_dot(q, q))


@wp.func_native("""
#if defined(__CUDA_ARCH__)
    float r;
    asm("rsqrt.approx.ftz.f32 %0, %1;" : "=f"(r) : "f"(x));
    return r;
#else
    return 1.0f / sqrtf(x);
#endif
""")
def rsqrt_normal(x: wp.float32) -> wp.float32:
    """rsqrt for a normal (not subnormal) x: on CUDA the same bits without rsqrtf's
    rescaling of subnormal input (three instructions)."""
    ...


@wp.func_native("""
#if defined(__CUDA_ARCH__)
    return rsqrtf(x);
#else
    return 1.0f / sqrtf(x);
#endif
""")
def rsqrt(x: wp.float32) -> wp.float32:
    """1 / sqrt(x). On CUDA the hardware's reciprocal square root (rsqrtf, within 2 ulp)
    instead of a correctly rounded square root and division; on the CPU exactly those."""
    ...


@wp.func_native("return 1.0 / sqrt(x);")
def rsqrt(x: wp.float64) -> wp.float64:  # noqa: F811
    ...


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
        # the chord is off the arc by under w^2/8 < 2e-9: no normalisation, so t = 0 gives q0
        return q0 * (one - t) + q1s * t
    sin_w = wp.sin(w)  # divided, not multiplied by a reciprocal: sin(w) / sin(w) is exactly 1
    return q0 * (wp.sin((one - t) * w) / sin_w) + q1s * (wp.sin(t * w) / sin_w)


# Eberly, "A Fast and Accurate Algorithm for Computing SLERP" (2011): sin(t W) / sin W as
# t prod-nested sum_i b_i(t) (cos W - 1)^i with b_i = (t^2 - i^2) / (i (2i + 1)), eight terms,
# the last scaled by 1 + mu to balance the truncation error. No trigonometry, no branch.
_EB_ONE_PLUS_MU = 1.90110745351730037
EB_U = [wp.constant(1.0 / (i * (2 * i + 1)) * (_EB_ONE_PLUS_MU if i == 8 else 1.0)) for i in range(1, 9)]
EB_V = [wp.constant(i / (2 * i + 1) * (_EB_ONE_PLUS_MU if i == 8 else 1.0)) for i in range(1, 9)]
EB_U1, EB_U2, EB_U3, EB_U4, EB_U5, EB_U6, EB_U7, EB_U8 = EB_U
EB_V1, EB_V2, EB_V3, EB_V4, EB_V5, EB_V6, EB_V7, EB_V8 = EB_V


@wp.func
def eberly_low_terms(t: Any, t2: Any, xm1: Any, c: Any):
    """Terms 4 down to 1 of the nested series, applied to the partial value c of the
    higher terms (c = 1 when there are none); returns t times the result."""
    one = type(t)(1.0)
    c = one + (type(t)(EB_U4) * t2 - type(t)(EB_V4)) * xm1 * c
    c = one + (type(t)(EB_U3) * t2 - type(t)(EB_V3)) * xm1 * c
    c = one + (type(t)(EB_U2) * t2 - type(t)(EB_V2)) * xm1 * c
    c = one + (type(t)(EB_U1) * t2 - type(t)(EB_V1)) * xm1 * c
    return t * c


@wp.func
def eberly_weight(t: Any, xm1: Any):
    """sin(t W) / sin W from xm1 = cos W - 1, for cos W in [0, 1] (float32 precision)."""
    t2 = t * t
    one = type(t)(1.0)
    c = one + (type(t)(EB_U8) * t2 - type(t)(EB_V8)) * xm1
    c = one + (type(t)(EB_U7) * t2 - type(t)(EB_V7)) * xm1 * c
    c = one + (type(t)(EB_U6) * t2 - type(t)(EB_V6)) * xm1 * c
    c = one + (type(t)(EB_U5) * t2 - type(t)(EB_V5)) * xm1 * c
    return eberly_low_terms(t, t2, xm1, c)


@wp.func
def eberly_weight_short(t: Any, xm1: Any):
    """The first four terms of eberly_weight: float32 precision while cos W - 1 > -0.03
    (the fifth term is then under 2e-9)."""
    return eberly_low_terms(t, t * t, xm1, type(t)(1.0))


#: the 4D angle (rad) below which eberly_weight_short keeps float32 precision: cos W - 1
#: > -0.03 is W < 0.24498; a little under it
SHORT_ARC = 0.2440


@wp.func
def q_slerp_short(q0: Any, q1: Any, t: Any):
    """q_slerp_poly for ends known to lie within SHORT_ARC of each other: four series
    terms, no branch on the angle (the Bezier's inner levels when its control legs are
    that short: each inner end pair is no farther apart than the longest leg)."""
    d = q_dot(q0, q1)
    one = type(t)(1.0)
    q1s = q1
    if d < type(t)(0.0):
        q1s = -q1
    xm1 = wp.abs(d) - one
    return q0 * eberly_weight_short(one - t, xm1) + q1s * eberly_weight_short(t, xm1)


#: |q0.q1| - 1 above which q_slerp_near takes four series terms (the ends within 14
#: degrees in 4D: cos W - 1 > -0.03)
SHORT_SLERP_DOT = -0.03


@wp.func
def q_slerp_near(q0: Any, q1: Any, t: Any):
    """q_slerp_poly for the moving ends of the Bezier's inner levels, which lie close
    together: four series terms when the 4D angle is under 14 degrees, else the full one."""
    if wp.abs(q_dot(q0, q1)) - type(t)(1.0) > type(t)(SHORT_SLERP_DOT):
        return q_slerp_short(q0, q1, t)
    return q_slerp_poly(q0, q1, t)


@wp.func
def q_slerp_poly(q0: Any, q1: Any, t: Any):
    """Shortest-path SLERP with Eberly's polynomial weights and no trigonometric calls.

    Eight terms of the series reach float32 precision for 4D angles up to 45 degrees
    (cos W >= 0.707, rotations up to 90 degrees). Wider arcs are split at their midpoint
    m = (q0 + q1)/|q0 + q1| and the half that holds t is interpolated: the half-angle's
    cosine sqrt((1 + q0.q1) / 2) >= 0.707 puts every term under 0.15^i.
    """
    d = q_dot(q0, q1)
    zero = type(t)(0.0)
    one = type(t)(1.0)
    half = type(t)(0.5)
    q1s = q1
    if d < zero:
        q1s = -q1
    x = wp.abs(d)
    a = q0
    b = q1s
    u = t
    if x < type(t)(0.70710678):
        m = q0 + q1s
        m = m * rsqrt(q_dot(m, m))
        x = wp.sqrt((one + x) * half)
        a = m
        u = t + t - one
        if t < half:
            a = q0
            b = m
            u = t + t
    xm1 = x - one
    return a * eberly_weight(one - u, xm1) + b * eberly_weight(u, xm1)


@wp.func
def cephes_sin_terms(z: Any):
    """Cephes' sinf on |a| <= pi/4: sin a = a + a z (this), z = a^2 (float32 precision)."""
    return type(z)(-1.6666654611e-1) + z * (type(z)(8.3321608736e-3) + z * type(z)(-1.9515295891e-4))


@wp.func
def cephes_cos_terms(z: Any):
    """Cephes' cosf on |a| <= pi/4: cos a = 1 - z / 2 + z^2 (this), z = a^2."""
    return type(z)(4.166664568298827e-2) + z * (type(z)(-1.388731625493765e-3) + z * type(z)(2.443315711809948e-5))


@wp.func
def sincos_quarter(a: Any):
    """(sin a, cos a) for |a| <= pi/4 by Cephes' sinf/cosf polynomials (float32 precision)."""
    z = a * a
    s = a + a * z * cephes_sin_terms(z)
    c = type(a)(1.0) - type(a)(0.5) * z + z * z * cephes_cos_terms(z)
    return s, c


#: (pi/4)^2 and tan(pi/8)^2: where the polynomial exp and log of the Bezier's handles hold
QUARTER_PI_SQUARED = 0.6168502750680849
TAN_EIGHTH_PI_SQUARED = 0.17157287525381


@wp.func
def exp_vector_by_polynomial(q: Any):
    """(q_exp_vector_poly's polynomial value, whether it holds: |v| <= pi/4), computed
    whatever |v| is: no branch, for the CPU's vectorised kernels."""
    z = q[0] * q[0] + q[1] * q[1] + q[2] * q[2]
    f = type(z)(1.0) + z * cephes_sin_terms(z)  # sin |v| / |v|
    r = wp.quaternion(q[0] * f, q[1] * f, q[2] * f, type(z)(1.0) - type(z)(0.5) * z + z * z * cephes_cos_terms(z))
    return r, not (z > type(z)(QUARTER_PI_SQUARED))


@wp.func
def q_exp_vector_poly(q: Any):
    """q_exp_vector by polynomial in |v|^2 where |v| <= pi/4 (Cephes' sinf and cosf: no
    square root, no trigonometry; float32 precision), q_exp_vector elsewhere."""
    r, holds = exp_vector_by_polynomial(q)
    if not holds:
        return q_exp_vector(q)
    return r


@wp.func
def log_vector_by_polynomial(q: Any):
    """(q_log_vector_poly's polynomial value, whether it holds: q.w >= 0 and the angle
    within 90 degrees), computed whatever q is: no branch, for the CPU's vectorised kernels."""
    w = q[3]
    d = type(w)(1.0) + w
    v2 = q[0] * q[0] + q[1] * q[1] + q[2] * q[2]
    z = v2 / (d * d)
    atan_over_x = type(w)(1.0) + z * (((type(w)(8.05374449538e-2) * z - type(w)(1.38776856032e-1)) * z
                                       + type(w)(1.99777106478e-1)) * z - type(w)(3.33329491539e-1))
    f = type(w)(2.0) * atan_over_x / d
    return wp.quaternion(q[0] * f, q[1] * f, q[2] * f, w - w), w >= type(w)(0.0) and z <= type(w)(TAN_EIGHTH_PI_SQUARED)


@wp.func
def q_log_vector_poly(q: Any):
    """q_log_vector of a unit q with q.w >= 0 within 90 degrees of identity, by polynomial:
    its angle atan2(|v|, w) is 2 atan(x) with x = |v| / (1 + w) = tan(angle / 2) <= tan(pi/8),
    and atan(x) / x is Cephes' atanf polynomial in x^2 (no square root, no atan2; float32
    precision); q_log_vector elsewhere."""
    r, holds = log_vector_by_polynomial(q)
    if not holds:
        return q_log_vector(q)
    return r


@wp.func
def arc_perpendicular(q0: Any, q1: Any):
    """(q_perp, W) with slerp(q0, q1; t) = q0 cos(t W) + q_perp sin(t W) on the short arc.

    W in [0, pi/2] comes from atan2 (exact near 0); q_perp is the unit direction of
    q1 - (q0.q1) q0 (any unit vector orthogonal to q0 when the keys coincide: it is then
    multiplied by sin(0) = 0)."""
    q1s = q_hemisphere(q0, q1)
    w = type(q0[3])(2.0) * wp.atan2(q_norm(q1s - q0), q_norm(q1s + q0))
    p = q1s - q0 * q_dot(q0, q1s)
    n2 = q_dot(p, p)
    if n2 > type(n2)(0.0):
        p = p * (type(n2)(1.0) / wp.sqrt(n2))
    else:
        p = wp.quaternion(-q0[1], q0[0], -q0[3], q0[2])  # orthogonal to q0
    return p, w


@wp.func
def q_slerp_arc(q0: Any, perp: Any, w: Any, t: Any):
    """q0 cos(t W) + perp sin(t W), with sin and cos of the half angle by polynomial:
    sin 2a = 2 s c, cos 2a = 1 - 2 s^2. t = 0 gives q0 bit for bit."""
    s, c = sincos_quarter(type(t)(0.5) * t * w)
    return q0 * (type(t)(1.0) - type(t)(2.0) * s * s) + perp * (type(t)(2.0) * s * c)


def bezier_arcs_with(inner):
    """q_bezier with the first de Casteljau level from per-segment arc constants (its three
    SLERPs have fixed ends) and the SLERP `inner` for the two levels whose ends move."""

    @wp.func
    def bezier_arcs(p0: Any, p1: Any, p2: Any, perp01: Any, perp12: Any, perp23: Any, w: Any, t: Any):
        p01 = q_slerp_arc(p0, perp01, w[0], t)
        p11 = q_slerp_arc(p1, perp12, w[1], t)
        p21 = q_slerp_arc(p2, perp23, w[2], t)
        return inner(inner(p01, p11, t), inner(p11, p21, t), t)

    return bezier_arcs


#: inner levels by q_slerp_near (four series terms while the ends lie within 14 degrees:
#: the CPU's choice, and CUDA's, plan.CUDA_ARC_BEZIER_INNER) or by q_slerp_poly (eight
#: terms everywhere);
q_bezier_arcs = bezier_arcs_with(q_slerp_near)
q_bezier_arcs_full = bezier_arcs_with(q_slerp_poly)
#: and by q_slerp_short alone, for curves whose control legs all lie within SHORT_ARC
q_bezier_arcs_short = bezier_arcs_with(q_slerp_short)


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


def de_casteljau(slerp):
    """The Bezier of SLERPs on control points p0..p3, for a SLERP function `slerp` (a
    closure, so that each SLERP form gets its curve from one body)."""

    @wp.func
    def bezier(p0: Any, p1: Any, p2: Any, p3: Any, t: Any):
        p01 = slerp(p0, p1, t)
        p11 = slerp(p1, p2, t)
        p21 = slerp(p2, p3, t)
        return slerp(slerp(p01, p11, t), slerp(p11, p21, t), t)

    return bezier


#: de Casteljau of SLERPs on the control points p0, p1, p2, p3 (sine form; polynomial form)
q_bezier = de_casteljau(q_slerp)
q_bezier_poly = de_casteljau(q_slerp_poly)
_q_bezier_near = de_casteljau(q_slerp_near)


@wp.func
def q_slerp_half(q0: Any, q1: Any):
    """Shortest-path SLERP at t = 1/2: the bisector (q0 + q1) / |q0 + q1| of q0 and q1 in
    its hemisphere (Shoemake's Bisect), at any angle."""
    m = q0 + q_hemisphere(q0, q1)
    return m * rsqrt(q_dot(m, m))


@wp.func
def slerp_short_where_it_holds(q0: Any, q1: Any, t: Any):
    """(q_slerp_short, whether q_slerp_near takes it: the ends within 14 degrees)."""
    return q_slerp_short(q0, q1, t), wp.abs(q_dot(q0, q1)) - type(t)(1.0) > type(t)(SHORT_SLERP_DOT)


@wp.func
def bezier_poly_near_by_polynomial(p0: Any, p1: Any, p2: Any, p3: Any, t: Any):
    """(q_bezier_poly_near's value where its six SLERPs take four series terms, whether
    they all do), with no branch: both of its forms computed and one selected, for the
    CPU's vectorised kernels. Where it holds (always at t = 1/2) the bits are
    q_bezier_poly_near's."""
    p01, h01 = slerp_short_where_it_holds(p0, p1, t)
    p11, h11 = slerp_short_where_it_holds(p1, p2, t)
    p21, h21 = slerp_short_where_it_holds(p2, p3, t)
    p02, h02 = slerp_short_where_it_holds(p01, p11, t)
    p12, h12 = slerp_short_where_it_holds(p11, p21, t)
    near, h03 = slerp_short_where_it_holds(p02, p12, t)
    b11 = q_slerp_half(p1, p2)
    half = q_slerp_half(q_slerp_half(q_slerp_half(p0, p1), b11), q_slerp_half(b11, q_slerp_half(p2, p3)))
    at_half = t == type(t)(0.5)
    return q_select(at_half, half, near), at_half or (h01 and h11 and h21 and h02 and h12 and h03)


@wp.func
def q_bezier_poly_near(p0: Any, p1: Any, p2: Any, p3: Any, t: Any):
    """The polynomial form with q_slerp_near for all six SLERPs (four series terms where a
    SLERP's ends lie within 14 degrees, as a Bezier's control legs and inner ends mostly
    do; the CPU's choice: 2.2x the eight-term form a sample, with the same error), and at
    t = 1/2 (every sample a curve at twice its keys' rate takes between them) de Casteljau
    by bisectors, q_slerp_half: no series, a quarter less time a sample."""
    if t == type(t)(0.5):
        p11 = q_slerp_half(p1, p2)
        return q_slerp_half(q_slerp_half(q_slerp_half(p0, p1), p11), q_slerp_half(p11, q_slerp_half(p2, p3)))
    return _q_bezier_near(p0, p1, p2, p3, t)


# A Bezier segment's curve fitted once per segment, in one piece or in equal pieces of it:
# in each piece, the polynomial through the exact curve at Chebyshev-Lobatto points of the
# piece, in x on [-1, 1]: of degree 9 (ten terms) unless every control leg is short
# (warpquat._kernels builds and evaluates it; Sampler's bezier_evaluation says when it runs).
FIT_TERMS = 10
