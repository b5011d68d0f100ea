"""The two-key interpolants as sampling kernels: held, lerp, nlerp and slerp (its sine,
polynomial and arc-table forms), frame by frame and segment by segment.

Each method's kernels are a Warp module of their own (warpquat._kernels.interpolate.slerp,
...), so that a call compiles only its method's.
"""

import functools
from typing import Any

import warp as wp

from .._math import arc_perpendicular, q_lerp, q_nlerp, q_slerp, q_slerp_arc, q_slerp_poly
from .lookup import sampling_args, sampling_kernels
from .overloads import declare


def _module(method: str) -> str:
    return f"{__name__}.{method}"


# ---------------------------------------------------------------- sampling
# Each family is an evaluation of a segment's constants, as lookup.sampling_kernel loads
# them, at the fraction u (float64) of the way: the frame loop for the CPU's block shape,
# the segment loop for CUDA's. Each converts u to the keys' scalar type.
@wp.func
def held(segment: Any, u: wp.float64):
    """The segment's first key (layout "keys")."""
    return segment[0]


@functools.cache
def two_keys(interp):
    """The evaluation of a two-key interpolation interp(q0, q1, t) (layout "keys"; one
    function per interp)."""

    @wp.func
    def evaluate_two_keys(segment: Any, u: wp.float64):
        q0 = segment[0]
        return interp(q0, segment[1], type(q0[3])(u))

    return evaluate_two_keys


@wp.kernel(module=_module("slerp"), enable_backward=False)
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


@wp.func
def slerp_arc(segment: Any, u: wp.float64):
    """The arc-table SLERP (layout "slerp_arcs")."""
    w = segment[2]
    return q_slerp_arc(segment[0], segment[1], w, type(w)(u))


sample_held, sample_held_by_segment = sampling_kernels(held, module=_module("held"))
sample_lerp, sample_lerp_by_segment = sampling_kernels(two_keys(q_lerp), module=_module("lerp"))
sample_nlerp, sample_nlerp_by_segment = sampling_kernels(two_keys(q_nlerp), module=_module("nlerp"))
sample_slerp, sample_slerp_by_segment = sampling_kernels(two_keys(q_slerp), module=_module("slerp"))
sample_slerp_poly, sample_slerp_poly_by_segment = sampling_kernels(two_keys(q_slerp_poly),
                                                           module=_module("slerp"))
sample_slerp_arc, sample_slerp_arc_by_segment = sampling_kernels(slerp_arc, "slerp_arcs",
                                                         module=_module("slerp"))


def _declare_overloads():
    for q in (wp.quatf, wp.quatd):
        for k in (sample_held, sample_lerp, sample_nlerp, sample_slerp, sample_held_by_segment, sample_lerp_by_segment,
                  sample_nlerp_by_segment, sample_slerp_by_segment):
            declare(k, q, sampling_args("keys", q))
    # the polynomial and arc forms are float32 algorithms
    for k in (sample_slerp_poly, sample_slerp_poly_by_segment):
        declare(k, wp.quatf, sampling_args("keys", wp.quatf))
    declare(slerp_arcs, wp.quatf, sampling_args("slerp_arcs", wp.quatf)[:3])
    for k in (sample_slerp_arc, sample_slerp_arc_by_segment):
        declare(k, wp.quatf, sampling_args("slerp_arcs", wp.quatf))


_declare_overloads()
