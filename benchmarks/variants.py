"""The kernel variants the benchmarks compare against the library's defaults, built from the
library's kernel factories and @wp.func pieces, each in a Warp module of its own (the
library neither compiles nor knows them).

- stores: "plain" (the library's), "vector" (one 16-byte store on CUDA where the address
  allows; rejected: level with the plain store, BENCHMARKS.md)
- "nlerp_sqrt": nlerp normalised by a square root and a division (against the rsqrt)
- the fitted Bezier's experiments: its halves (only the fitted pieces or only the exact
  ones, for a split into two launches), eager coefficient loads, two frames a loop, the
  lean loop without the piece switch, a register cap
- the frame-by-frame loops on the CUDA block shape

    sampler = wq.Sampler(keys, key_times, method="bezier", device="cuda")
    kernel = sampling_variant("bezier_fit_eager")
    sample_with(sampler, kernel, sample_times, out)

`python3 benchmarks/variants.py --check` checks on the CPU that every variant writes the
bits of the library's own kernel, across segments, backward jumps and clamped ends.
"""

from __future__ import annotations

import functools
import sys
from typing import Any

import numpy as np
import warp as wp

import warpquat as wq
from warpquat._kernels import bezier as bezier_k
from warpquat._kernels import interpolate as interp_k
from warpquat._kernels.fit import (
    FIT_TERMS,
    _fit_funcs,
    fit_piece,
    next_piece_frame,
    next_piece_frame_at,
)
from warpquat._kernels.lookup import sampling_args, segment_at, store_plain, store_quat16_at
from warpquat._math import q_bezier_arcs, q_bezier_arcs_full, q_lerp, q_nlerp, q_unit

wp.set_module_options({"enable_backward": False})


@wp.func
def q_nlerp_sqrt(q0: Any, q1: Any, t: Any):
    """q_nlerp normalised by a square root and a division."""
    return q_unit(q_lerp(q0, q1, t))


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


STORES = {"plain": store_plain, "vector": store_quat16}


def _fit_by_segment_experiment(*, terms=FIT_TERMS, store=store_plain, module=None, writes="all", registers=None,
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


#: the kernel families sampling_variant builds frame by frame, with their factories
FRAME_LOOP = {
    "held": lambda **o: interp_k._held_kernel(**o),
    "nlerp": lambda **o: interp_k._two_key_kernel(q_nlerp, **o),
    "nlerp_sqrt": lambda **o: interp_k._two_key_kernel(q_nlerp_sqrt, **o),
    "slerp_arc": lambda **o: interp_k._slerp_arc_kernel(**o),
    "bezier_arcs": lambda **o: bezier_k._bezier_arcs_kernel(q_bezier_arcs, **o),
    "bezier_arcs_full": lambda **o: bezier_k._bezier_arcs_kernel(q_bezier_arcs_full, **o),
}
#: the same, segment by segment (threads of one joint)
SEGMENT_LOOP = {
    "held": lambda **o: interp_k._held_by_segment(**o),
    "nlerp": lambda **o: interp_k._two_key_by_segment(q_nlerp, **o),
    "nlerp_sqrt": lambda **o: interp_k._two_key_by_segment(q_nlerp_sqrt, **o),
    "slerp_arc": lambda **o: interp_k._slerp_arc_by_segment(**o),
    "bezier_arcs": lambda **o: bezier_k._bezier_arcs_by_segment(q_bezier_arcs, **o),
    "bezier_arcs_full": lambda **o: bezier_k._bezier_arcs_by_segment(q_bezier_arcs_full, **o),
    "bezier_fit": lambda **o: _fit_by_segment_experiment(**o),
    "bezier_fit_fitted": lambda **o: _fit_by_segment_experiment(writes="fitted", **o),
    "bezier_fit_exact": lambda **o: _fit_by_segment_experiment(writes="exact", **o),
    "bezier_fit_eager": lambda **o: _fit_by_segment_experiment(eager=True, **o),
    "bezier_fit_pairs": lambda **o: _fit_by_segment_experiment(pairs=True, **o),
    "bezier_fit_lean": lambda **o: _fit_by_segment_experiment(lean=True, **o),
    "bezier_fit_fitted_lean": lambda **o: _fit_by_segment_experiment(writes="fitted", lean=True, **o),
}
#: the fitted Bezier's halves: each writes only part of the output
HALVES = ("bezier_fit_fitted", "bezier_fit_exact", "bezier_fit_fitted_lean")


@functools.cache
def sampling_variant(family: str, *, by_segment: bool = True, store: str = "plain", registers: int | None = None,
                     terms: int = FIT_TERMS):
    """The sampling kernel of `family` (a key of FRAME_LOOP or SEGMENT_LOOP) built with other
    options, in a Warp module of its own. by_segment: the segment-by-segment loop (one joint
    a thread), else the frame-by-frame one; store: "plain" or "vector" (STORES). Same
    arguments as the library's kernel of that family; float32 (held and nlerp also float64).
    registers (the Bezier families segment by segment): CUDA's __maxnreg__ for the kernel.
    terms (the "bezier_fit" families): the fit's number of terms."""
    factories = SEGMENT_LOOP if by_segment else FRAME_LOOP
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
        wp.overload(kernel, sampling_args(data, q))
    return kernel


def sample_with(sampler: wq.Sampler, kernel, sample_times: wp.array, out: wp.array | None = None, *,
                total_frames: int | None = None) -> wp.array:
    """What sampler.sample_device does, with `kernel` (a sampling_variant of the family the
    sampler's plan launches, Sampler.plan) in place of the library's kernel: the same data,
    the same launch shape. The sampler's tables (arc tables, the fit) are built as needed."""
    frames = sample_times.shape[0]
    if out is None:
        out = wp.empty((frames, sampler.joint_count), dtype=sampler._keys.dtype, device=sampler.device)
    times = wq._host._snapped(sampler._key_times, sample_times)
    plan = sampler.plan(total_frames or frames)
    fper, jper = plan.block
    dim = ((frames + fper - 1) // fper, (sampler.joint_count + jper - 1) // jper)
    if plan.bezier == "fitted":
        data = list(sampler._arc_tables()) + list(sampler._fit_tables())
    elif plan.form == "arc":
        data = list(sampler._arc_tables())
    elif sampler.method == "bezier":
        data = list(sampler.handles)
    else:
        data = [sampler._keys]
    wp.launch(kernel, dim=dim, inputs=data + [sampler._key_times, times, fper, jper, out], device=sampler.device)
    return out


def force_fit_terms(sampler: wq.Sampler, terms: int) -> None:
    """Make `sampler` fit with the scheme of `terms` terms only (before its fit is built)."""
    schemes = [c for c in wq.sampling._fit_schemes() if c[0] == terms]
    if not schemes:
        raise ValueError(f"no fit scheme has {terms} terms")
    sampler._fit_candidates = lambda: schemes


def check() -> int:
    """Every variant writes the library kernel's bits (CPU), on outputs that hold no earlier
    values: across segments, backward jumps and both clamped ends."""
    rng = np.random.default_rng(11)
    failures = []

    def unit(shape):
        q = rng.normal(size=tuple(shape) + (4,))
        return (q / np.linalg.norm(q, axis=-1, keepdims=True)).astype(np.float32)

    def smooth(keys, joints, step):
        q = np.cumsum(rng.normal(size=(keys, joints, 4)) * step, axis=0) + np.array([0.2, -0.1, 0.3, 1.0])
        return (q / np.linalg.norm(q, axis=-1, keepdims=True)).astype(np.float32)

    def compare(label, sampler, kernel, times, want):
        got = wp.array(np.full(want.shape, np.nan, dtype=np.float32), dtype=wp.quatf, device="cpu")
        got = sample_with(sampler, kernel, times, got).numpy()
        if not np.array_equal(got, want):
            failures.append(label)
        print(f"  {label:50s} {'same bits' if label not in failures else 'DIFFERENT'}")

    key_times = np.cumsum(rng.uniform(0.5, 2, 12))
    ramp = np.linspace(key_times[0] - 1, key_times[-1] + 1, 300)
    times = wp.array(np.concatenate([ramp, ramp[::-1], rng.uniform(key_times[0], key_times[-1], 100)]),
                     dtype=wp.float64, device="cpu")
    # the frame loops and the 16-byte store on the CUDA block shape (16 frames x 1 joint)
    for method, form, family in (("held", "auto", "held"), ("nlerp", "auto", "nlerp"), ("slerp", "arc", "slerp_arc"),
                                 ("bezier", "arc", "bezier_arcs")):
        exact = dict(bezier_evaluation="exact") if method == "bezier" else {}
        sampler = wq.Sampler(unit((12, 5)), key_times, method=method, device="cpu", block=(16, 1), slerp_form=form,
                             threads=1, **exact)
        want = sampler.sample_device(times).numpy()
        for by_segment, store in ((False, "plain"), (False, "vector"), (True, "vector")):
            kernel = sampling_variant(family, by_segment=by_segment, store=store)
            compare(f"{family}, {'segment' if by_segment else 'frame'} loop, {store} store", sampler, kernel, times,
                    want)
    # the fitted Bezier's experiments, on keys where some pieces fail (the literal handles)
    keys = unit((12, 40))
    keys[:, :20] = smooth(12, 20, 0.05)
    ramp = np.linspace(key_times[0] - 1, key_times[-1] + 1, 1500)
    times = wp.array(np.concatenate([ramp, ramp[::-1]]), dtype=wp.float64, device="cpu")
    sampler = wq.Sampler(keys, key_times, method="bezier", bezier_evaluation="fitted", device="cpu", block=(32, 1),
                         handles="shoemake", handle_fraction=1.0)
    misses, pieces = sampler.fit_misses()
    assert 0 < misses < pieces, (misses, pieces)
    whole = sampler.sample_device(times).numpy()
    halves = wp.zeros((3000, 40), dtype=wp.quatf, device="cpu")
    for family in ("bezier_fit_fitted", "bezier_fit_exact"):
        sample_with(sampler, sampling_variant(family), times, halves)
    same = np.array_equal(halves.numpy(), whole)
    print(f"  {'bezier_fit halves together':50s} {'same bits' if same else 'DIFFERENT'}")
    if not np.array_equal(halves.numpy(), whole):
        failures.append("halves")
    for family in ("bezier_fit", "bezier_fit_eager", "bezier_fit_pairs", "bezier_fit_lean"):
        compare(family, sampler, sampling_variant(family), times, whole)
    short = wq.Sampler(smooth(12, 40, 0.03), key_times, method="bezier", bezier_evaluation="fitted", device="cpu",
                       block=(32, 1))
    assert short.fit_misses()[0] == 0 and short._fit.terms == 6
    whole = short.sample_device(times).numpy()
    for family in ("bezier_fit", "bezier_fit_lean", "bezier_fit_pairs"):
        compare(f"{family}, 6 terms", short, sampling_variant(family, terms=6), times, whole)
    print(f"{len(failures)} variants differ" if failures else "every variant writes the library kernel's bits")
    return 1 if failures else 0


if __name__ == "__main__":
    if sys.argv[1:] != ["--check"]:
        print(__doc__)
        sys.exit(2)
    sys.exit(check())
