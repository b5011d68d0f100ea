"""The fitted Bezier: each segment's exact curve fitted once by a polynomial, sampled by
Horner's rule where the fit passed its check, exactly elsewhere."""

import functools

import warp as wp

from .._math import FIT_TERMS, q_bezier_arcs, q_bezier_arcs_full, q_hemisphere, q_norm, rsqrt_normal
from .lookup import advance, load_time, next_frame, segment_at, store_plain, store_quat16_at

# forward-only kernels: no adjoints to generate, so the module compiles in about half the time
wp.set_module_options({"enable_backward": False})


# ---------------------------------------------------------------- Bezier, fitted per segment
# Once per segment and joint, bezier_fit cuts the segment into n equal pieces of u and in
# each evaluates the exact curve at `terms` Chebyshev-Lobatto points, fits them with a
# polynomial of degree terms - 1 (ten terms, or six where every control leg is short:
# fitting._fit_schemes) and checks it against the curve at terms - 3 points between them;
# a sample of a piece whose fit passed is then a Horner evaluation and a normalisation (a
# fraction of the exact curve's arithmetic). Pieces whose fit did not pass are evaluated
# exactly. n comes from the segment's longest control leg (the fewest of the scheme's
# pieces that may do) where a thread samples one joint; it is the same for every segment
# for the frame loop, whose inner loop over joints then has no branch on it. The tables
# hold `pieces` rows a segment (the most any segment takes), row i * pieces + p for its
# piece p, and fit_pieces[i, j] its n: a segment of fewer pieces reads only its own rows.
# float32. Each kernel below is built for one number of terms (FIT_TERM_CHOICES).


@functools.cache
def _fit_funcs(terms: int):
    """(coefficient matrix type, fit_coefficients, fitted) for `terms` terms."""
    coefficients = wp.types.matrix(shape=(terms, 4), dtype=wp.float32)

    @wp.func
    def fit_coefficients(coef: wp.array3d(dtype=wp.quatf), row: int, j: int):
        """A piece's coefficients (rows of a matrix that stays in registers: its indices
        are constants once Warp unrolls the loop)."""
        c = coefficients()
        for m in range(wp.static(terms)):
            q = coef[row, m, j]
            c[m] = wp.vec4f(q[0], q[1], q[2], q[3])
        return c

    @wp.func
    def fitted(c: coefficients, x: wp.float32):
        """sum_m c_m x^m by Horner's rule, normalised: a fitted piece at x in [-1, 1]."""
        q = c[terms - 1]
        for k in range(wp.static(terms - 1)):
            q = q * x + c[terms - 2 - k]
        return wp.quatf(q[0], q[1], q[2], q[3]) * rsqrt_normal(wp.dot(q, q))

    return coefficients, fit_coefficients, fitted


@wp.func
def fit_piece(s: wp.float64, pieces: int):
    """For s = u * pieces (u in [0, 1] along the segment, cut in `pieces`): (the piece p
    holding it, 2p + 1, the s where that piece ends); a sample's x in the piece is
    s * 2 - (2p + 1)."""
    p = wp.min(int(s), pieces - 1)
    end = wp.float64(1.0e300)
    if p < pieces - 1:
        end = wp.float64(p + 1)
    return p, wp.float64(2 * p + 1), end


@wp.func
def fit_position(t: wp.float64, lo: wp.float64, inv: wp.float64, pieces: int):
    """Where time t lies in a segment from lo (inv: its reciprocal length) cut in `pieces`:
    (the piece p, x in [-1, 1] within it, float32)."""
    s = (t - lo) * (inv * wp.float64(pieces))
    p, b, end = fit_piece(s, pieces)
    return p, wp.float32(s * wp.float64(2.0) - b)


@wp.func
def next_piece_frame(sample_times: wp.array(dtype=wp.float64), f: int, f_end: int, lo: wp.float64, hi: wp.float64,
                     scale: wp.float64, begin: wp.float64, end: wp.float64):
    """next_frame within one piece of a segment: (f + 1, its time t, its s = (t - lo) *
    scale, whether it is a frame of this thread in the piece, that is, begin <= s < end
    too: sample times need not be sorted)."""
    f, t, more = next_frame(sample_times, f, f_end, lo, hi)
    s = (t - lo) * scale
    return f, t, s, more and s >= begin and s < end


@wp.func
def next_piece_frame_at(sample_times: wp.array(dtype=wp.float64), f: int, f_end: int, lo: wp.float64,
                        hi: wp.float64, scale: wp.float64, begin: wp.float64, end: wp.float64):
    """next_piece_frame, its time read by load_time (the lean loop's)."""
    f = f + 1
    t = lo
    if f < f_end:
        t = load_time(sample_times, f)
    s = (t - lo) * scale
    return f, t, s, f < f_end and t >= lo and t < hi and s >= begin and s < end


def _bezier_fit_build(terms: int):
    coefficients, _, fitted = _fit_funcs(terms)
    nodes = wp.types.matrix(shape=(terms, 4), dtype=wp.float64)

    @wp.kernel(enable_backward=False)
    def bezier_fit(
        keys: wp.array2d(dtype=wp.quatf), handle_out: wp.array2d(dtype=wp.quatf), handle_in: wp.array2d(dtype=wp.quatf),
        perp: wp.array3d(dtype=wp.quatf), angle: wp.array2d(dtype=wp.vec3f), node_u: wp.array(dtype=wp.float32),
        check_x: wp.array(dtype=wp.float32), from_nodes: wp.array2d(dtype=wp.float64), tolerance: wp.float32,
        piece_counts: wp.array(dtype=wp.int32), piece_legs: wp.array(dtype=wp.float32), pieces: int, uniform: int,
        coef: wp.array3d(dtype=wp.quatf), fit_ok: wp.array2d(dtype=wp.int32), fit_pieces: wp.array2d(dtype=wp.int32),
        counts: wp.array2d(dtype=wp.int32), joint_misses: wp.array(dtype=wp.int32),
    ):
        """Per segment k and joint j: its n pieces into fit_pieces[k, j], the first of
        piece_counts whose piece_legs (rad) its longest control leg does not pass (else the
        last), at most `pieces` (the rows a segment), and `pieces` itself where uniform is 1.
        Then for each piece p < n: coef[k * pieces + p, :, j], the monomial coefficients in x
        of the polynomial through the exact curve at the nodes node_u of the piece (each value
        in the hemisphere of the one before, across pieces too, so that the fitted curve is
        continuous), from the node values by the matrix from_nodes (float64); fit_ok[k *
        pieces + p, j] = 1 where the fit lies within `tolerance` (4D distance, either sign) of
        the exact curve at every check_x, else 0 and counts[., 0] counts it; counts[., 1]
        counts the pieces, in the row (k * joints + j) mod its rows (counters spread so that
        a million threads do not queue on one address; their sum is the count), and
        joint_misses[j] counts joint j's failed pieces. The last key is one piece, that key,
        constant (and not counted)."""
        k, j = wp.tid()
        last = keys.shape[0] - 1
        p0 = keys[k, j]
        if k == last:
            coef[k * pieces, 0, j] = p0
            for m in range(1, wp.static(terms)):
                coef[k * pieces, m, j] = p0 * 0.0
            fit_ok[k * pieces, j] = 1
            fit_pieces[k, j] = 1
            return
        w = angle[k, j]
        longest = wp.max(w[0], wp.max(w[1], w[2]))
        n = pieces
        if uniform == 0:
            n = piece_counts[piece_counts.shape[0] - 1]
            chosen = bool(False)
            for e in range(piece_counts.shape[0]):
                if not chosen and longest <= piece_legs[e]:  # false for NaN: the most pieces
                    n = piece_counts[e]
                    chosen = True
            n = wp.min(n, pieces)
        fit_pieces[k, j] = n
        slot = (k * keys.shape[1] + j) % counts.shape[0]
        wp.atomic_add(counts, slot, 1, n)
        p1 = handle_out[k, j]
        p2 = handle_in[k + 1, j]
        r01 = perp[k, j, 0]
        r12 = perp[k, j, 1]
        r23 = perp[k, j, 2]
        width = 1.0 / wp.float32(n)
        # Nodes and checks use the exact curve with the inner levels' short-arc branch
        # (q_bezier_arcs): within float rounding of the fallback's q_bezier_arcs_full, and a
        # quarter faster to build on the CPU. The Lobatto nodes include both ends: a piece's
        # first node is the one before it (at the segment's start, its key) and the segment's
        # last is the next key, so neither is evaluated.
        prev = p0
        for p in range(n):
            start = wp.float32(p) * width
            y = nodes()
            for i in range(wp.static(terms)):
                q = prev
                if i == terms - 1 and p == n - 1:
                    q = q_hemisphere(prev, keys[k + 1, j])
                elif i > 0:
                    q = q_hemisphere(prev, q_bezier_arcs(p0, p1, p2, r01, r12, r23, w, start + node_u[i] * width))
                prev = q
                y[i] = wp.vec4d(wp.float64(q[0]), wp.float64(q[1]), wp.float64(q[2]), wp.float64(q[3]))
            c = coefficients()
            row = k * pieces + p
            for m in range(wp.static(terms)):
                row_m = wp.vec4d()
                for i in range(wp.static(terms)):
                    row_m = row_m + from_nodes[m, i] * y[i]
                c[m] = wp.vec4f(wp.float32(row_m[0]), wp.float32(row_m[1]), wp.float32(row_m[2]), wp.float32(row_m[3]))
                coef[row, m, j] = wp.quatf(c[m, 0], c[m, 1], c[m, 2], c[m, 3])
            err = wp.float32(0.0)
            for i in range(check_x.shape[0]):
                x = check_x[i]
                q = fitted(c, x)
                exact = q_bezier_arcs(p0, p1, p2, r01, r12, r23, w, start + (x + 1.0) * 0.5 * width)
                err = wp.max(err, wp.min(q_norm(q - exact), q_norm(q + exact)))
            if err <= tolerance:  # false for NaN too
                fit_ok[row, j] = 1
            else:
                fit_ok[row, j] = 0
                wp.atomic_add(counts, slot, 0, 1)
                wp.atomic_add(joint_misses, j, 1)

    return bezier_fit


def _bezier_fit_sampler(*, by_segment: bool, terms=FIT_TERMS, store=store_plain, module=None, per_segment=False,
                        lean=True):
    """The fitted Bezier's sampling kernel.

    Frame by frame (by_segment False, the CPU's block shape), for tables whose segments are
    all cut in `pieces` (per_segment False: its inner loop over joints reads no joint's own
    piece count) or each in its own.

    Segment by segment (by_segment True, threads of one joint), a piece of a segment at a
    time. lean (the default): the fitted loop reads the next frame's time before it stores
    this one's sample, and addresses both from the arrays' pointers (load_time,
    store_quat16_at: no index wrap, one 16-byte store, so `out`'s rows must be 16-byte
    aligned), and runs to the segment's end, taking the next piece's coefficients in place
    where a frame crosses into it (leaving the loop only where that piece's fit failed), so
    that a warp whose joints cut one segment in different pieces stays on the same frame
    instead of parting at each piece's end. lean=False: the plain loop, for any `out`; the
    same bits.
    """
    _, fit_coefficients, fitted = _fit_funcs(terms)

    @wp.kernel(module=module, enable_backward=False)
    def sample_bezier_fit(
        keys: wp.array2d(dtype=wp.quatf), handle_out: wp.array2d(dtype=wp.quatf), handle_in: wp.array2d(dtype=wp.quatf),
        perp: wp.array3d(dtype=wp.quatf), angle: wp.array2d(dtype=wp.vec3f), coef: wp.array3d(dtype=wp.quatf),
        fit_ok: wp.array2d(dtype=wp.int32), fit_pieces: wp.array2d(dtype=wp.int32), pieces: int,
        joint_misses: wp.array(dtype=wp.int32), key_times: wp.array(dtype=wp.float64),
        sample_times: wp.array(dtype=wp.float64), fper: int, jper: int, out: wp.array2d(dtype=wp.quatf),
    ):
        g, h = wp.tid()
        if wp.static(by_segment):
            j = h
            f = g * fper
            f_end = wp.min(f + fper, out.shape[0])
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
                ok = fit_ok[row, j] != 0
                if ok:
                    c = fit_coefficients(coef, row, j)
                    while more:
                        x = wp.float32(s * wp.float64(2.0) - b)
                        if wp.static(lean):
                            # the piece's (begin, 2p + 1, end) and its coefficients change in place: a
                            # name assigned again in a branch makes Warp select between its two
                            # values every frame (for the coefficients, 211 registers and 95 moves)
                            q = fitted(c, wp.float32(s * wp.float64(2.0) - span[1]))
                            f_at = f
                            f, t, s, more = next_piece_frame_at(sample_times, f, f_end, lo, hi, scale,
                                                                wp.float64(-1.0e300), wp.float64(1.0e300))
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
                        else:
                            store(out, f, j, fitted(c, x))
                            f, t, s, more = next_piece_frame(sample_times, f, f_end, lo, hi, scale, begin, end)
                else:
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

        else:
            last = keys.shape[0] - 1
            j0 = h * jper
            i, lo, hi, inv = int(0), wp.float64(0.0), wp.float64(0.0), wp.float64(0.0)
            f = g * fper
            f_end = wp.min(f + fper, out.shape[0])
            j_end = wp.min(j0 + jper, out.shape[1])
            while f < f_end:  # while loops: Warp's range loop costs a few instructions an iteration
                t = sample_times[f]
                i, lo, hi, inv = advance(key_times, t, i, lo, hi, inv)
                i1 = wp.min(i + 1, last)
                # a segment cut in `pieces` (every one where the fit is uniform, the frame loop's
                # own) needs nothing of the joint's own
                p_all, x_all = fit_position(t, lo, inv, pieces)
                j = j0
                while j < j_end:
                    p = p_all
                    x = x_all
                    if wp.static(per_segment):
                        n = fit_pieces[i, j]
                        if n != pieces:
                            p, x = fit_position(t, lo, inv, n)
                    row = i * pieces + p
                    if fit_ok[row, j] != 0:
                        q = fitted(fit_coefficients(coef, row, j), x)
                    else:
                        q = q_bezier_arcs_full(keys[i, j], handle_out[i, j], handle_in[i1, j], perp[i, j, 0],
                                               perp[i, j, 1], perp[i, j, 2], angle[i, j], wp.float32((t - lo) * inv))
                    store(out, f, j, q)
                    j += 1
                f += 1


    return sample_bezier_fit


#: the numbers of terms a fit's polynomial may have (fitting._fit_schemes), and for each
#: its kernels: (build, frame by frame for tables cut alike, the same for a count per
#: segment, segment by segment: its lean loop with the piece switch, for outputs whose
#: rows are 16-byte aligned, and the plain loop for any other)
FIT_TERM_CHOICES = (6, FIT_TERMS)
FIT_KERNELS = {n: (_bezier_fit_build(n), _bezier_fit_sampler(by_segment=False, terms=n),
                   _bezier_fit_sampler(by_segment=False, terms=n, per_segment=True),
                   _bezier_fit_sampler(by_segment=True, terms=n),
                   _bezier_fit_sampler(by_segment=True, terms=n, lean=False))
               for n in FIT_TERM_CHOICES}
