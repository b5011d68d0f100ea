"""The fitted Bezier's host side: the schemes a fit may take, its layout from the control
legs, its tables, and the constants of its build."""

from __future__ import annotations

import functools
from typing import NamedTuple

import numpy as np
import warp as wp

from ._kernels import lazy
from ._math import FIT_TERMS

_bezier_k = lazy("bezier")

#: frames per key and piece from which "auto" bezier fits its segments (a ten-term fit
#: costs fifteen exact samples a piece and joint, once per sampler, a six-term one seven,
#: and the density scales with it; a fitted sample costs a fraction of one)
FIT_DENSITY = 32
#: ... and the most pieces (fraction) whose fit may fail for "auto" to use it: those are
#: evaluated exactly, and on CUDA a warp with one of them pays for both
FIT_MAX_MISSES = 0.01
#: whether "auto" fits on CUDA too. Off: on an H100 the fitted curve samples 2.0-2.5x as fast
#: as the exact one, but a one-shot call with its build gave at 100 frames a key 16.5% / 9.5%
#: of the write floor (smooth / wild keys) against the exact curve's 18.6% / 18.7%, and at
#: 1,000 frames a key 21.7% / 19.7% against 20.3% / 19.1% (BENCHMARKS.md, 2026-12-25): within
#: one call it pays nowhere by more than 7%; ask for "fitted" for a sampler called again
FIT_AUTO_ON_CUDA = False
#: the pieces a segment's fit may be cut into, fewest first, each with the control leg
#: (4D angle, rad) past which a segment's fit in that many pieces may fail: each segment
#: takes the first its longest leg does not pass (else the last), and "auto" does not
#: build the fit where more than FIT_MAX_MISSES of the segments pass the last. float64
#: fits of the benchmark's wild keys: in one piece 8% fail from legs of 0.6 rad, 92% from
#: 0.9; in two none, up to legs of 4 rad. Its float32 fits (1,024 joints x 1,000 keys) with
#: one piece up to 0.5 rad: 1.12 pieces a segment, 4 of 1.15 million fail (0.6: 1.08, 153)
FIT_PIECES = ((1, 0.5), (2, 2.0))
#: the fit of fewer terms (a degree-5 polynomial: 16 fewer multiply-adds a sample, 16 fewer
#: registers, a build of 7 exact samples a piece against 15) and its pieces, for keys whose
#: control legs are all short, as motion capture's are. float64 fits of the benchmark's
#: keys: in one piece 0.08% fail within legs of 0.05 rad, 3.8% within 0.1 (ten terms: none
#: up to 0.5)
FIT_LOW_TERMS = 6
FIT_LOW_PIECES = ((1, 0.05), (2, 0.1))
#: a piece's fit passes where it lies this close (4D distance) to the exact curve at the
#: checks (0.8e-6 rad of rotation; the exact float32 curve is within 3.7e-7 rad of float64)
FIT_TOLERANCE = 4.0e-7


def _fit_schemes():
    """The fit's schemes, in the order tried: (terms, pieces of FIT_PIECES' form)."""
    return ((FIT_LOW_TERMS, FIT_LOW_PIECES), (FIT_TERMS, FIT_PIECES))


def _fit_legs(schemes) -> tuple[float, ...]:
    """Every scheme's control legs, in order: the fit's layout counts the segments past
    each of them, all in one launch (bezier_k.leg_statistics)."""
    return tuple(sorted({leg for _, scheme in schemes for _, leg in scheme}))


# the build's constants on a device, made once a process (their copy to a GPU is a
# synchronous upload of a few hundred bytes each, five a build), by (what, device alias)
_ON_DEVICE: dict = {}


def _on_device(key: tuple, device: wp.Device, make):
    entry = key + (device.alias,)
    if entry not in _ON_DEVICE:
        _ON_DEVICE[entry] = make()
    return _ON_DEVICE[entry]


def _legs_on(legs: tuple[float, ...], device: wp.Device) -> wp.array:
    return _on_device(("legs", legs), device, lambda: wp.array(legs, dtype=wp.float32, device=device))


def leg_statistics(angle: wp.array, legs: tuple[float, ...]) -> tuple[float, dict]:
    """(the longest control leg, {leg: segments past it} for each of `legs`) of the Bezier
    arc tables' angles `angle` (K, J) vec3f, from one launch of _bezier_k.leg_statistics and
    one readback."""
    d = angle.device
    if len(legs) > _bezier_k.MAX_LEG_THRESHOLDS:
        raise ValueError(f"the fit's schemes have {len(legs)} legs; a launch counts {_bezier_k.MAX_LEG_THRESHOLDS}")
    longest = wp.zeros(1, dtype=wp.float32, device=d)
    counts = wp.zeros(max(len(legs), 1), dtype=wp.int32, device=d)
    if angle.size:
        dim = (-(-angle.shape[0] // _bezier_k.KEYS_PER_STATS_THREAD), angle.shape[1])
        wp.launch(_bezier_k.leg_statistics, dim=dim, inputs=[angle, _legs_on(legs, d), longest, counts], device=d)
    found = float(longest.numpy()[0])
    return found, dict(zip(legs, (int(n) for n in counts.numpy()))) if legs else {}


def _scheme_on(scheme: tuple, device: wp.Device) -> tuple[wp.array, wp.array]:
    """A scheme's (pieces, legs) as the fit's build takes them."""
    return _on_device(("scheme", scheme), device, lambda: (
        wp.array([n for n, _ in scheme], dtype=wp.int32, device=device),
        wp.array([leg for _, leg in scheme], dtype=wp.float32, device=device)))


def _fit_constants_on(terms: int, device: wp.Device) -> tuple[wp.array, ...]:
    return _on_device(("constants", terms), device,
                      lambda: tuple(wp.array(a, device=device) for a in _fit_constants(terms)))


def fit_ruled_out(frames: int, keys: int) -> bool:
    """Whether the density alone rules "auto"'s fit out for a call of `frames` frames over
    `keys` keys, before anything is built: under FIT_DENSITY frames a piece of the cheapest
    scheme, every segment taking a piece at least."""
    cheapest = min((2 * terms - 5) / (2 * FIT_TERMS - 5) for terms, _ in _fit_schemes())
    return frames < FIT_DENSITY * cheapest * keys


class FitSummary(NamedTuple):
    """The fitted curve's tables as built (Sampler.fit_summary): terms of its polynomials,
    rows a segment (the most pieces any takes), pieces (K - 1, J) each segment's, misses and
    total (pieces whose check failed, pieces)."""

    terms: int
    rows: int
    pieces: np.ndarray
    misses: int
    total: int


class _FitLayout(NamedTuple):
    """The fit's plan, from the control legs before it is built (Sampler._fit_layout)."""

    terms: int
    scheme: tuple  # its pieces, of FIT_PIECES' form
    rows: int  # rows a segment in the tables
    pieces: int  # pieces over every segment and joint


class _FitTables(NamedTuple):
    """The fit's tables (Sampler._fit_tables), in the order the fitted kernels take them."""

    coef: wp.array  # (keys * rows, terms, joints) monomial coefficients of each piece
    fit_ok: wp.array  # (keys * rows, joints) 1 where the piece's check passed
    fit_pieces: wp.array  # (keys, joints) each segment's pieces
    rows: int  # rows a segment
    joint_misses: wp.array  # (joints,) each joint's failed pieces

    @property
    def terms(self) -> int:
        return self.coef.shape[1]


@functools.cache
def _fit_constants(terms: int):
    """(node_u, check_x, from_nodes) of the Bezier's fit of degree d = terms - 1: the
    Chebyshev-Lobatto nodes x_n = -cos(n pi / d) as u = (x + 1) / 2 (float32), the checks
    (the interpolation error's d - 2 largest lobes, x = cos((2m + 1) pi / 2d), m = 1..d-2;
    on the benchmark's keys the error between them was at most 1.004 times the largest
    there) and the inverse of the nodes' Vandermonde matrix (float64), which takes node
    values to coefficients."""
    degree = terms - 1
    x = -np.cos(np.arange(terms) * np.pi / degree)
    x[0], x[-1] = -1.0, 1.0
    checks = np.cos((2 * np.arange(1, degree - 1) + 1) * np.pi / (2 * degree))
    from_nodes = np.linalg.inv(np.vander(x, terms, increasing=True))
    return ((x + 1.0) / 2.0).astype(np.float32), checks.astype(np.float32), from_nodes
