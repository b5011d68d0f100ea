"""The two-key interpolants as sampling kernels: held, lerp, nlerp and slerp (its sine,
polynomial and arc-table forms), frame by frame and segment by segment.

Each method's kernels are a Warp module of their own (warpquat._kernels.interpolate.slerp,
...), so that a call compiles only its method's.
"""

from typing import Any

import warp as wp

from .._math import arc_perpendicular, q_lerp, q_nlerp, q_slerp, q_slerp_arc, q_slerp_poly
from .lookup import advance, next_frame, sampling_args, segment_at, store_plain


def _module(method: str) -> str:
    return f"{__name__}.{method}"


# ---------------------------------------------------------------- sampling
# Every sampling kernel takes a block of frames x joints per thread (fper, jper) and finds
# its frames' segments itself (segment_at, again only when a frame leaves the last one's
# time range). The host picks (1, 256) on the CPU, where a thread writes a contiguous run
# of one frame, and runs these frame-by-frame kernels, which load each joint's segment
# data for each frame; on CUDA it picks (32, 1) (bezier (64, 1)), where neighbouring
# threads write neighbouring joints, and runs the segment-by-segment kernels further
# down (any block of one joint does). Each is built by a factory, which takes
# the output store (`store`) and the Warp module (`module`) to build it in.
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


sample_held = _held_kernel(module=_module("held"))
sample_held_by_segment = _held_by_segment(module=_module("held"))
sample_lerp = _two_key_kernel(q_lerp, module=_module("lerp"))
sample_lerp_by_segment = _two_key_by_segment(q_lerp, module=_module("lerp"))
sample_nlerp = _two_key_kernel(q_nlerp, module=_module("nlerp"))
sample_nlerp_by_segment = _two_key_by_segment(q_nlerp, module=_module("nlerp"))
sample_slerp = _two_key_kernel(q_slerp, module=_module("slerp"))
sample_slerp_by_segment = _two_key_by_segment(q_slerp, module=_module("slerp"))
sample_slerp_poly = _two_key_kernel(q_slerp_poly, module=_module("slerp"))
sample_slerp_poly_by_segment = _two_key_by_segment(q_slerp_poly, module=_module("slerp"))
sample_slerp_arc = _slerp_arc_kernel(module=_module("slerp"))
sample_slerp_arc_by_segment = _slerp_arc_by_segment(module=_module("slerp"))


def _declare_overloads():
    for q in (wp.quatf, wp.quatd):
        for k in (sample_held, sample_lerp, sample_nlerp, sample_slerp, sample_held_by_segment, sample_lerp_by_segment,
                  sample_nlerp_by_segment, sample_slerp_by_segment):
            wp.overload(k, sampling_args("keys", q))
    # the polynomial and arc forms are float32 algorithms
    for k in (sample_slerp_poly, sample_slerp_poly_by_segment):
        wp.overload(k, sampling_args("keys", wp.quatf))
    wp.overload(slerp_arcs, sampling_args("slerp_arcs", wp.quatf)[:3])
    for k in (sample_slerp_arc, sample_slerp_arc_by_segment):
        wp.overload(k, sampling_args("slerp_arcs", wp.quatf))


_declare_overloads()
