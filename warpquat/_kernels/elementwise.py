"""Element-wise quaternion algebra over arrays (host: warpquat.algebra)."""

from typing import Any

import warp as wp

from .._math import (
    q_bezier,
    q_bisect,
    q_conj,
    q_dot,
    q_double,
    q_exp,
    q_from_axis_angle,
    q_inv,
    q_lerp,
    q_log,
    q_mul,
    q_nlerp,
    q_norm,
    q_pow,
    q_rotate,
    q_slerp,
    q_slerp_power,
    q_to_axis_angle,
    q_unit,
)

# forward-only kernels: no adjoints to generate, so the module compiles in about half the time
wp.set_module_options({"enable_backward": False})

# op codes of the element-wise kernels
OP_CONJ, OP_INV, OP_UNIT, OP_LOG, OP_EXP = 0, 1, 2, 3, 4
OP_MUL, OP_BISECT, OP_DOUBLE = 0, 1, 2
OP_LERP, OP_NLERP, OP_SLERP, OP_SLERP_POWER, OP_POW = 0, 1, 2, 3, 4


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


def _declare_overloads():
    for s, q, v in ((wp.float32, wp.quatf, wp.vec3f), (wp.float64, wp.quatd, wp.vec3d)):
        Q1, S1, V1 = wp.array(dtype=q), wp.array(dtype=s), wp.array(dtype=v)
        wp.overload(unary_quat, [int, Q1, Q1])
        wp.overload(binary_quat, [int, Q1, Q1, Q1])
        wp.overload(interp_pair, [int, Q1, Q1, S1, Q1])
        wp.overload(bezier_pair, [Q1, Q1, Q1, Q1, S1, Q1])
        wp.overload(quat_scalar, [int, Q1, Q1, S1])
        wp.overload(rotate_vectors, [Q1, V1, V1])
        wp.overload(axis_angle_to_quat, [V1, S1, Q1])
        wp.overload(quat_to_axis_angle, [Q1, V1, S1])


_declare_overloads()
