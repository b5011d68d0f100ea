"""The kernel variants the benchmarks compare against the library's defaults, built from the
library's loop skeleton (lookup.sampling_kernel) and @wp.func pieces, each in a Warp module of its own (the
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
from warpquat._kernels import interpolate as interp_k
from warpquat._kernels.bezier_curve import arc_tables
from warpquat._kernels.fit import (
    FIT_TERMS,
    _fit_funcs,
    fit_piece,
    next_piece_frame,
    next_piece_frame_at,
)
from warpquat._kernels.lookup import (
    sampling_args,
    sampling_inputs,
    sampling_kernel,
    segment_at,
    store_plain,
    store_quat16_at,
)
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
                           eager=False, pairs=False, lean=False):
    """The fitted Bezier's sampling kernel, segment by segment (threads of one joint), a
    piece of a segment at a time. writes "fitted" or "exact" makes a kernel that writes
    only the pieces whose fit passed or only those whose fit failed (the benchmark's split
    into two launches, each with the registers of its own path). eager: a piece's
    coefficients are loaded before its fit_ok is known, in parallel with it (one round trip
    to memory fewer at each piece's start); pairs: the fitted loop writes two frames an
    iteration where both lie in the piece (two independent Horner chains in flight). Both
    are the benchmark's variants, with the same results. lean: the fitted loop reads the
    next frame's time before it stores this one's sample, and addresses both from the
    arrays' pointers (load_time, store_quat16_at: no index wrap, one 16-byte store), without the
    library's piece switch; the same bits too."""
    fitted_path, exact_path = writes != "exact", writes != "fitted"
    _, fit_coefficients, fitted = _fit_funcs(terms)
    exact = arc_tables(q_bezier_arcs_full)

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
            if wp.static(eager and fitted_path):
                c = fit_coefficients(coef, row, j)
            ok = fit_ok[row, j] != 0
            if wp.static(fitted_path) and ok:
                if wp.static(not eager):
                    c = fit_coefficients(coef, row, j)
                while more:
                    x = wp.float32(s * wp.float64(2.0) - b)
                    if wp.static(lean):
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
                segment = (keys[i, j], handle_out[i, j], handle_in[i1, j], perp[i, j, 0], perp[i, j, 1], perp[i, j, 2],
                           angle[i, j])
                while more:
                    store(out, f, j, exact(segment, (t - lo) * inv))
                    f, t, s, more = next_piece_frame(sample_times, f, f_end, lo, hi, scale, begin, end)
            else:  # a piece this kernel does not write
                while more:
                    f, t, s, more = next_piece_frame(sample_times, f, f_end, lo, hi, scale, begin, end)

    return sample_bezier_fit_by_segment


#: the kernel families sampling_variant builds with the library's loop skeleton: (evaluate,
#: data layout)
FAMILIES = {
    "held": (interp_k.held, "keys"),
    "nlerp": (interp_k.two_keys(q_nlerp), "keys"),
    "nlerp_sqrt": (interp_k.two_keys(q_nlerp_sqrt), "keys"),
    "slerp_arc": (interp_k.slerp_arc, "slerp_arcs"),
    "bezier_arcs": (arc_tables(q_bezier_arcs), "bezier_arcs"),
    "bezier_arcs_full": (arc_tables(q_bezier_arcs_full), "bezier_arcs"),
}
#: the fitted Bezier's experiments (segment by segment only)
FIT_EXPERIMENTS = {
    "bezier_fit": {},
    "bezier_fit_fitted": dict(writes="fitted"),
    "bezier_fit_exact": dict(writes="exact"),
    "bezier_fit_eager": dict(eager=True),
    "bezier_fit_pairs": dict(pairs=True),
    "bezier_fit_lean": dict(lean=True),
    "bezier_fit_fitted_lean": dict(writes="fitted", lean=True),
}
#: the fitted Bezier's halves: each writes only part of the output
HALVES = ("bezier_fit_fitted", "bezier_fit_exact", "bezier_fit_fitted_lean")


@functools.cache
def sampling_variant(family: str, *, by_segment: bool = True, store: str = "plain", registers: int | None = None,
                     terms: int = FIT_TERMS):
    """The sampling kernel of `family` (a key of FAMILIES or FIT_EXPERIMENTS) built with other
    options, in a Warp module of its own. by_segment (FAMILIES): the segment-by-segment loop
    (one joint a thread), else the frame-by-frame one; store: "plain" or "vector" (STORES). Same
    arguments as the library's kernel of that family; float32 (held and nlerp also float64).
    registers: CUDA's __maxnreg__ for the kernel.
    terms (the "bezier_fit" families): the fit's number of terms."""
    store_func = STORES[store]
    if family in FIT_EXPERIMENTS:
        return _fit_by_segment_experiment(terms=terms, store=store_func, module="unique", registers=registers,
                                          **FIT_EXPERIMENTS[family])
    evaluate, data = FAMILIES[family]
    kernel = sampling_kernel(evaluate, data, by_segment=by_segment, store=store_func, module="unique",
                             registers=registers)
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
    q = sampler._keys.dtype
    if plan.bezier == "fitted":
        data = list(sampler._arc_tables()) + list(sampler._fit_tables())
    elif plan.form == "arc":
        layout = "bezier_arcs" if sampler.method == "bezier" else "slerp_arcs"
        kernel, data = wp.overload(kernel, sampling_args(layout, q)), sampling_inputs(sampler._arc_tables())
    elif sampler.method == "bezier":
        kernel, data = wp.overload(kernel, sampling_args("handles", q)), sampling_inputs(sampler.handles)
    else:
        kernel, data = wp.overload(kernel, sampling_args("keys", q)), sampling_inputs([sampler._keys])
    wp.launch(kernel, dim=dim, inputs=data + [sampler._key_times, times, fper, jper, out], device=sampler.device)
    return out


def force_fit_terms(sampler: wq.Sampler, terms: int) -> None:
    """Make `sampler` fit with the scheme of `terms` terms only (before its fit is built)."""
    schemes = [c for c in wq.fitting._fit_schemes() if c[0] == terms]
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
