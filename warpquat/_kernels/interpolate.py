"""The two-key interpolants as sampling kernels: held, lerp, nlerp and slerp (its sine,
polynomial and arc-table forms), frame by frame and segment by segment.

Each sampling family (a method's evaluation over one data layout: sample_slerp,
sample_slerp_poly_checked, ...) is a Warp module of its own
(warpquat._kernels.interpolate.sample_slerp, ...), and slerp's arc tables' builders another
(.slerp_arcs), each defined where a call first asks for one of its kernels, so that a call
defines and compiles only the families it launches.
"""

import functools
import threading
from typing import Any

import warp as wp

from .._math import (
    arc_perpendicular,
    q_lerp,
    q_nlerp,
    q_slerp,
    q_slerp_arc,
    q_slerp_near,
    q_slerp_poly,
    unit_key,
    unit_tolerance_of,
)
from .lookup import sampling_args, sampling_kernel, sampling_kernels
from .overloads import declare


def _module(family: str) -> str:
    return f"{__name__}.{family}"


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


@functools.cache
def two_keys_keyed(interp):
    """two_keys(interp), but a sample at fraction 0 (on a key time, or where the first or
    last key is held) is that key as prepared, bit for bit, as USD's Get hands back a stored
    key (slerp's arithmetic there gives the key but for a zero's sign); over keys checked
    where read (layout "keys_checked"), the key as that check made it unit."""

    @wp.func
    def evaluate_two_keys_keyed(segment: Any, u: wp.float64):
        q0 = segment[0]
        if u == wp.float64(0.0):
            return q0
        return interp(q0, segment[1], type(q0[3])(u))

    return evaluate_two_keys_keyed


def _arc_kernels() -> dict:
    """slerp's arc tables' builders (defined on first use, as the families are)."""

    @wp.kernel(module=_module("slerp_arcs"), enable_backward=False)
    def _slerp_arcs(keys: wp.array2d(dtype=Any), perp: wp.array2d(dtype=Any), angle: wp.array2d(dtype=Any)):
        """Per interval and joint, the constants of q_slerp_arc; the last key gets angle 0
        (found as slerp_arcs, with its overload)."""
        k, j = wp.tid()
        q0 = keys[k, j]
        k1 = wp.min(k + 1, keys.shape[0] - 1)
        p, w = arc_perpendicular(q0, keys[k1, j])
        perp[k, j] = p
        angle[k, j] = w
        if k1 == k:
            angle[k, j] = w - w

    @wp.kernel(module=_module("slerp_arcs"), enable_backward=False)
    def _slerp_arcs_unit(keys_in: wp.array2d(dtype=Any), keys: wp.array2d(dtype=Any), perp: wp.array2d(dtype=Any),
                         angle: wp.array2d(dtype=Any), joint_base: int, joint_count: int,
                         first_bad: wp.array(dtype=wp.int32)):
        """_slerp_arcs of keys_in made unit as prepare.normalize_keys makes them (_math.unit_key),
        into `keys` as well: one pass over the keys for both (found as slerp_arcs_unit). Each key
        is made unit by its interval's thread, and again by the one before's (the same bits);
        the smallest flat index k * joint_count + joint_base + j of a NaN, inf or (near) zero
        key goes to first_bad[0] (the arrays hold joints joint_base.. of joint_count; the tables
        are then garbage: the caller raises)."""
        k, j = wp.tid()
        q0, bad = unit_key(keys_in[k, j], unit_tolerance_of(keys_in[k, j]))
        keys[k, j] = q0
        if bad:
            wp.atomic_min(first_bad, 0, k * joint_count + joint_base + j)
        k1 = wp.min(k + 1, keys_in.shape[0] - 1)
        q1, _ = unit_key(keys_in[k1, j], unit_tolerance_of(keys_in[k1, j]))  # its own thread reports it
        p, w = arc_perpendicular(q0, q1)
        perp[k, j] = p
        angle[k, j] = w
        if k1 == k:
            angle[k, j] = w - w

    return {"slerp_arcs": _slerp_arcs, "slerp_arcs_unit": _slerp_arcs_unit}


@wp.func
def slerp_arc(segment: Any, u: wp.float64):
    """The arc-table SLERP (layout "slerp_arcs"); at fraction 0 the key itself, bit for bit
    (two_keys_keyed)."""
    q0 = segment[0]
    if u == wp.float64(0.0):
        return q0
    w = segment[2]
    return q_slerp_arc(q0, segment[1], w, type(w)(u))


BOTH, FLOAT32 = (wp.quatf, wp.quatd), (wp.quatf,)

#: each method's sampling families: (kernel name, its segment evaluation, the layout it
#: reads, the key types its algorithm holds for: the polynomial and arc forms are float32's)
FAMILIES = {
    "held": (("sample_held", held, "keys", BOTH),
             ("sample_held_checked", held, "keys_checked", BOTH)),
    # lerp and nlerp over keys checked where read evaluate fraction 0 too, as their
    # samplers do (nlerp's rsqrt of a key is not the key's bits)
    "lerp": (("sample_lerp", two_keys(q_lerp), "keys", BOTH),
             ("sample_lerp_checked", two_keys(q_lerp), "keys_checked", BOTH)),
    "nlerp": (("sample_nlerp", two_keys(q_nlerp), "keys", BOTH),
              ("sample_nlerp_checked", two_keys(q_nlerp), "keys_checked", BOTH)),
    # slerp's samples at fraction 0 are the keys' bits (two_keys_keyed), so a one-shot call
    # whose samples land on keys needs no copies of them
    "slerp": (("sample_slerp", two_keys_keyed(q_slerp), "keys", BOTH),
              ("sample_slerp_poly", two_keys_keyed(q_slerp_poly), "keys", FLOAT32),
              ("sample_slerp_poly_near", two_keys_keyed(q_slerp_near), "keys", FLOAT32),
              ("sample_slerp_arc", slerp_arc, "slerp_arcs", FLOAT32),
              # the one-shot's, over keys as given, checked and made unit where read
              ("sample_slerp_checked", two_keys_keyed(q_slerp), "keys_checked", BOTH),
              ("sample_slerp_poly_checked", two_keys_keyed(q_slerp_poly), "keys_checked", FLOAT32),
              ("sample_slerp_poly_near_checked", two_keys_keyed(q_slerp_near), "keys_checked", FLOAT32)),
}
#: layouts whose families take the frame loop alone (the CPU one-shot's keys checked where
#: read: plan key_check "where_read"), which halves what they add to the module's first
#: compile, but for CHECKED_SEGMENT_LOOPS
FRAME_LOOP_ONLY = {"keys_checked"}
#: ... the families checked where read that CUDA's one-shot takes (slerp's polynomial form,
#: its eight series terms), in the segment loop too
CHECKED_SEGMENT_LOOPS = {"sample_slerp_poly_checked"}


def _frame_loop_only(name: str, data: str) -> bool:
    return data in FRAME_LOOP_ONLY and name not in CHECKED_SEGMENT_LOOPS


_DEFINED: dict = {}
_DEFINING = threading.Lock()  # a call's launches may fetch their kernel from the thread pool
#: each family's (evaluation, layout, key types), by its kernel name
_FAMILY = {name: (evaluate, data, dtypes) for families in FAMILIES.values()
           for name, evaluate, data, dtypes in families}


def _define(family: str) -> dict:
    """Define a family's kernels (its frame loop, and but for keys checked where read its
    segment loop) with every overload, in its own Warp module, or for "slerp_arcs" the arc
    tables' builders' overloads: a module then holds the same kernels whichever call comes
    first, and one cached binary serves them. A family no call launches costs nothing (a
    slerp command's first call defined slerp's eight families: 25 overloads, about 0.25 s)."""
    with _DEFINING:
        if family in _DEFINED:
            return _DEFINED[family]
        if family == "slerp_arcs":
            kernels = _arc_kernels()
            declare(kernels["slerp_arcs"], wp.quatf, sampling_args("slerp_arcs", wp.quatf)[:3])
            q2 = wp.array2d(dtype=wp.quatf)
            declare(kernels["slerp_arcs_unit"], wp.quatf, [q2] + sampling_args("slerp_arcs", wp.quatf)[:3]
                    + [int, int, wp.array(dtype=wp.int32)])
        else:
            evaluate, data, dtypes = _FAMILY[family]
            if _frame_loop_only(family, data):
                kernels = {family: sampling_kernel(evaluate, data, by_segment=False, module=_module(family))}
            else:
                frame_loop, segment_loop = sampling_kernels(evaluate, data, module=_module(family))
                kernels = {family: frame_loop, family + "_by_segment": segment_loop}
            for q in dtypes:
                for kernel in kernels.values():
                    declare(kernel, q, sampling_args(data, q))
        _DEFINED[family] = kernels
        return kernels


#: each kernel's name (a family's frame and segment loops, the arc tables' builders) -> its family
_FAMILY_OF = {name + loop: name for name, (_, data, _) in _FAMILY.items()
              for loop in ("",) + (() if _frame_loop_only(name, data) else ("_by_segment",))} | {
                  "slerp_arcs": "slerp_arcs", "slerp_arcs_unit": "slerp_arcs"}


def __getattr__(name: str):
    """A family's kernel by name (sample_slerp, sample_lerp_by_segment, slerp_arcs, ...),
    defined with its family's others on first access."""
    if name not in _FAMILY_OF:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return _define(_FAMILY_OF[name])[name]
