"""Host layer of the sampler: validate, allocate, launch."""

from __future__ import annotations

import functools
from typing import Literal, NamedTuple, TypedDict, get_args

import numpy as np
import warp as wp

from . import plan as _plan
from ._cores import cpu_threads
from ._gathered import gathered_kernel, sample_gathered, wide_step_share
from ._host import (
    _MIN_KEYS_PER_THREAD,
    _MIN_SAMPLES_PER_THREAD,
    NP_OF_QUAT,
    QUAT_OF,
    DeviceChecks,
    _in_parallel,
    _in_parts,
    _load_first,
    _over_frame_ranges,
    _snapped,
    _times_on_device,
    _to_device,
    align_hemispheres,
    check_choice,
    check_quat_shape,
    float_array,
    keys_to_normalize,
    new_array,
    new_array_like,
    normalize_into,
    normalized_keys,
    raise_bad_key,
    resolve_device,
    snapped_and_checked,
)
from ._kernel_tables import (
    _ARC_KERNELS,
    _CHECKED_KERNELS,
    _POLY_BEZIER_KERNELS,
    _SAMPLE_KERNELS,
    _WINDOW_KERNELS,
    _joints,
    _kernel,
    bezier_k,
    fit_k,
    interp_k,
)
from ._kernels.lookup import sampling_inputs
from ._kernels.overloads import overload
from ._math import DEFAULT_HANDLE_FRACTION, FIT_TERMS
from .fitting import (
    FIT_AUTO_ON_CUDA,
    FIT_DENSITY,
    FIT_MAX_MISSES,
    FIT_TOLERANCE,
    FitSummary,
    _fit_constants_on,
    _fit_legs,
    _fit_schemes,
    _FitLayout,
    _FitTables,
    _scheme_on,
    fit_ruled_out,
    leg_statistics,
)
from .plan import SamplingPlan, check_runnable, checked_block, gathered_handles, plan_sampling, window_allowed
from .streaming import chunks_of

Method = Literal["held", "lerp", "nlerp", "slerp", "bezier"]
HandleRule = Literal["time", "shoemake"]
SlerpForm = Literal["auto", "arc", "polynomial", "trigonometric"]
BezierEvaluation = Literal["auto", "exact", "fitted"]


class SamplerOptions(TypedDict, total=False):
    """The options sample() passes on to Sampler (there, their meaning and defaults)."""

    method: Method
    device: object
    handles: HandleRule
    handle_fraction: float
    slerp_form: SlerpForm
    threads: int | None
    bezier_evaluation: BezierEvaluation


METHODS: tuple[str, ...] = get_args(Method)
HANDLE_RULES: tuple[str, ...] = get_args(HandleRule)
SLERP_FORMS: tuple[str, ...] = get_args(SlerpForm)
BEZIER_EVALUATIONS: tuple[str, ...] = get_args(BezierEvaluation)



class _OneShotChecks(NamedTuple):
    """How a one-shot call's sampler (Sampler._unresolved) leaves its checks: all of them
    launched, read back by the call after its own launch; keys_as_given: the keys neither
    checked nor made unit (the call's kernel checks them where it reads them);
    key_times_later: the key times' values checked by the call's launch that snaps its
    sample times."""

    keys_as_given: bool
    key_times_later: bool


class Sampler:
    """Keyframed rotations of many joints, ready to be sampled at any times.

    Validation and normalisation happen once, here, the Bezier's hemisphere alignment and
    handles once, at the first call that needs them; each call is then one launch.

    Parameters
    ----------
    keys : array_like, shape (K, J, 4), or wp.array2d of wp.quatf / wp.quatd, shape (K, J)
        Rotation keys as (x, y, z, w) quaternions, key-major. float32 stays float32,
        anything else becomes float64. Keys of any non-zero length are normalised; a key
        already unit to its precision (its squared norm within 2**-20 of 1 in float32,
        2**-49 in float64) is used as stored, as USD's Get hands back a stored key.
    key_times : array_like or wp.array, shape (K,)
        Strictly increasing key times; uneven spacing is fine.
    method : {"held", "lerp", "nlerp", "slerp", "bezier"}, keyword-only
        "held" takes the key at or before the time; "lerp" is component-wise after the
        hemisphere choice (not unit length); "nlerp" normalises it; "slerp" is the
        shortest-path great arc at constant angular speed (what USD shows between two
        quatf samples); "bezier" is Shoemake's Bezier of SLERPs, C1 in time.
    device : str or wp.Device, optional
        None or "auto": CUDA when available, else CPU. A wp.array's own device is used
        when keys is one (a different `device` is an error).
    handles : {"time", "shoemake"}, keyword-only
        Bezier handle rule. "time" (default) derives one angular velocity per key from
        both neighbouring intervals, weighted by their durations, so angular velocity is
        continuous in time at every key, with uneven key times too. "shoemake" is the
        paper's Bisect/Double construction, which ignores key times.
    handle_fraction : float, keyword-only
        How far the handles go: 1/3 (default) reproduces constant-speed motion exactly;
        with handles="shoemake", 1.0 is the literal paper (which stutters).
    slerp_form : {"auto", "arc", "polynomial", "trigonometric"}, keyword-only
        How slerp and bezier evaluate SLERP. "arc" precomputes per interval the arc's
        angle W and the unit quaternion q_perp orthogonal to its start, so that a sample
        is q0 cos(tW) + q_perp sin(tW) with polynomial sine and cosine (bezier: for its
        first de Casteljau level, whose ends are fixed per interval); "polynomial" is
        Eberly's trig-free series (split at the midpoint for wide arcs); both are float32
        algorithms within 1e-6 rad (measured: arc 7.5e-7, polynomial 3.4e-7). "trigonometric"
        is the sine form with an atan2 angle.
        "auto" (default): on float32, "arc" for calls of at least 4 frames per key and
        "polynomial" below; on float64, "trigonometric".
    threads : int, optional, keyword-only
        CPU only: launches are split over this many threads by frame ranges (Warp's CPU
        kernels run serially and release the GIL). Default: every core this process may
        run on (its CPU affinity).
    block : (int, int), optional, keyword-only
        Frames x joints that one kernel thread writes. Default (1, 256) on the CPU, where a
        thread then writes a contiguous run of one frame (2.1x over one sample a thread),
        and on CUDA (32, 1), (64, 1) for bezier: a thread walks consecutive frames of one
        joint segment by segment, loading the joint's data once a segment, and
        neighbouring threads write neighbouring joints. Any block of one joint runs the
        segment-by-segment kernels (BENCHMARKS.md has the measurements).
    bezier_evaluation : {"auto", "exact", "fitted"}, keyword-only
        How bezier evaluates its curve (float32). "exact": de Casteljau's six SLERPs at
        every sample. "fitted": once per segment and joint, in one piece or in two halves,
        the exact curve at ten Chebyshev-Lobatto points of the piece is fitted by a
        degree-9 polynomial, checked against the curve at seven points between them; where
        the fit is within 1e-6 rad there, a sample is the normalised polynomial (a fraction
        of the arithmetic), elsewhere exact. Halves where a segment's control legs are long
        (over 0.5 rad): for that segment alone where a thread samples one joint (blocks of
        one joint, CUDA's), for every segment where a thread writes many joints (the CPU's)
        and more than 1% of the segments have such legs. Where at most 1% of the segments
        have a control leg over 0.1 rad (motion capture's keys, smooth animation), a
        degree-5 polynomial through six points, checked at three, instead: in one piece
        up to legs of 0.05 rad, else in halves (FIT_LOW_PIECES); its samples take 16
        fewer multiply-adds. Smooth animation passes everywhere; keys tens of degrees
        apart, even independent random keys, nearly everywhere in one or two pieces.
        "auto" (default): on the CPU, "fitted" for calls of at least 32 frames per key and
        piece (on average) when at most 1% of the pieces fail their check, else "exact";
        "exact" on CUDA, where the fit's build is dear (FIT_AUTO_ON_CUDA: ask for "fitted"
        for a sampler called more than a few times); "exact" on float64 and where
        slerp_form asks for the polynomial or trigonometric SLERP (the fit is built on the
        arc form, which also evaluates the segments whose check failed).
    check_keys : bool, keyword-only
        False skips the NaN/inf/zero checks and the normalisation of NumPy keys, for
        callers that did both already (a file reader that validated its keys); like
        scipy's check_finite, the results are undefined for keys that are not finite and
        unit length. The CPU device then reads a contiguous float32/float64 `keys` in
        place, without a copy: leave it unchanged while the sampler is in use.

    Notes
    -----
    Outside [key_times[0], key_times[-1]] the first or last key is held (USD's rule). At a
    key time every method returns that key (bezier: up to its hemisphere-aligned sign).
    Zero joints or zero sample times give empty output; one key gives that key everywhere.
    """

    def __init__(
        self,
        keys,
        key_times,
        *,
        method: Method = "slerp",
        device=None,
        handles: HandleRule = "time",
        handle_fraction: float = DEFAULT_HANDLE_FRACTION,
        slerp_form: SlerpForm = "auto",
        threads: int | None = None,
        check_keys: bool = True,
        block: tuple[int, int] | None = None,
        bezier_evaluation: BezierEvaluation = "auto",
    ):
        check_choice(method, "method", METHODS)
        check_choice(bezier_evaluation, "bezier_evaluation", BEZIER_EVALUATIONS)
        check_choice(handles, "handles", HANDLE_RULES)
        check_choice(slerp_form, "slerp_form", SLERP_FORMS)
        if threads is not None and (not isinstance(threads, int) or threads < 1):
            raise ValueError(f"threads must be a positive integer; got {threads!r}")
        if not (isinstance(handle_fraction, (int, float)) and 0.0 < float(handle_fraction) <= 1.0):
            raise ValueError(f"handle_fraction must be a number in (0, 1]; got {handle_fraction!r}")
        self.method = method
        self._wp_in = isinstance(keys, wp.array)
        if self._wp_in and device is not None and resolve_device(device) != keys.device:
            raise ValueError(f"keys are on {keys.device} but device={device!r} was asked for")
        self.device = keys.device if self._wp_in else resolve_device(device)
        self.threads = 1 if self.device.is_cuda else (threads or cpu_threads())
        # the checks of the keys and key times launched on the device, read back together
        # (one wait) at the end, or by the one-shot call after its launch (_unresolved)
        self._checks = DeviceChecks(self.device)
        # a one-shot slerp's keys are made unit by its arc tables' build, in the same pass,
        # where its plan takes them (their check is then read back after the launch)
        self._keys_to_normalize = None
        self._keys_slot = None  # keys as given: their check where read reports here
        # a one-shot call's sampler (_unresolved): how its checks are made, else None
        self._one_shot = one_shot = getattr(self, "_one_shot", None)
        fuse = one_shot is not None and method == "slerp" and slerp_form in ("auto", "arc")
        as_given = one_shot is not None and one_shot.keys_as_given
        if self._wp_in:
            self._keys = self._normalized_wp_keys(keys, fuse=fuse, as_given=as_given)
        else:
            arr = float_array(keys, "keys")
            check_quat_shape(arr, "keys", "(K, J, 4)")
            if arr.ndim != 3:
                raise ValueError(f"keys must have shape (K, J, 4) (key, joint, xyzw); got shape {arr.shape}")
            if arr.shape[0] == 0:
                raise ValueError("keys must hold at least one key; got shape (0, J, 4)")
            self._keys = _to_device(np.ascontiguousarray(arr), QUAT_OF[arr.dtype], self.device)
            if check_keys:  # checked and normalised on the device (a NumPy pass costs more)
                self._keys = self._normalized_wp_keys(self._keys, fuse=fuse)
        self.dtype = NP_OF_QUAT[self._keys.dtype]
        if slerp_form in ("arc", "polynomial") and self.dtype != np.float32:
            raise ValueError(f"slerp_form={slerp_form!r} is a float32 algorithm; got float64 keys")
        if bezier_evaluation == "fitted" and self.dtype != np.float32:
            raise ValueError("bezier_evaluation='fitted' is a float32 algorithm; got float64 keys")
        if method != "bezier" or self.dtype != np.float32 or (
                bezier_evaluation == "auto" and slerp_form not in ("auto", "arc")):
            bezier_evaluation = "exact"  # "auto" fits only the float32 arc-form curve
        self.bezier_evaluation = bezier_evaluation
        self.slerp_form = slerp_form  # "auto": each call's plan picks the form (plan_sampling)
        self.block = checked_block(block, method, cuda=self.device.is_cuda)
        # the arc Bezier's longest control leg, once its arc tables are built (the plan's
        # inner levels follow from it)
        self._longest_leg = None
        self._wide_steps = None  # the share of wide key steps (_gathered.wide_step_share), measured on first use
        self._leg_counts = None  # {leg: segments past it} of the fit's schemes, where its layout asked
        self.key_count, self.joint_count = self._keys.shape
        self._key_times = _times_on_device(key_times, "key_times", self.device, strictly_increasing=True,
                                           checks=self._checks, check=one_shot is None or not one_shot.key_times_later)
        if self._key_times.shape[0] != self.key_count:
            raise ValueError(
                f"key_times must have one entry per key ({self.key_count}); got {self._key_times.shape[0]}"
            )
        # the Bezier's handle tables, built where a call first needs them (a one-shot call
        # under WINDOW_DENSITY frames a key makes its handles where it samples instead)
        self._handle_rule = (handles, float(handle_fraction))
        self._handles = None
        self._arcs = None
        self._fit = None  # _FitTables while in use
        # the layout of the fit's tables (SamplingPlan.fit_pieces): at first the default
        # plan's, each segment in its own pieces where a thread samples one joint
        self._fit_per_segment = self.block[1] == 1
        self._fit_plan = None  # _FitLayout, or () where none will do
        self._fit_counts = None  # (pieces whose fit failed, pieces), once it was built
        self._fit_chosen = None  # "auto"'s decision, once made
        if one_shot is None:
            self._checks.resolve()

    @classmethod
    def _unresolved(cls, keys, key_times, *, keys_as_given: bool = False, key_times_later: bool = False,
                    **options) -> Sampler:
        """A Sampler whose device checks of keys and key times are launched but not read
        back (self._checks): a one-shot call launches its sampling first and then resolves
        them with its own, one wait for all (its output is dropped where one fails).
        `keys_as_given` (wp.array keys): neither checked nor made unit here, for a plan
        that checks them where its kernel reads them (plan_sampling's keys_as_given);
        `key_times_later`: a wp.array's values not checked here, for the caller's launch
        that checks them with its sample times' (snapped_and_checked)."""
        self = cls.__new__(cls)
        self._one_shot = _OneShotChecks(keys_as_given, key_times_later)
        self.__init__(keys, key_times, **options)
        return self

    def _fit_tables(self, per_segment: bool | None = None) -> _FitTables:
        """Per piece of a segment and joint, the fitted Bezier's coefficients and whether
        its check passed, each segment's pieces, the rows a segment the tables hold and
        each joint's failed pieces (fit_k.bezier_fit); built on first use with the arc tables
        it needs, each segment in its own pieces where per_segment (default: the layout
        in use), and built again where a plan asks for the other layout."""
        if per_segment is not None and per_segment != self._fit_per_segment:
            self._fit_per_segment = per_segment
            self._fit = self._fit_plan = self._fit_counts = None
        if self._fit is None:
            layout = self._fit_layout()
            if layout:
                terms, scheme, rows = layout.terms, layout.scheme, layout.rows
            else:  # no scheme's legs fit (fitted on request): the last scheme, in its most pieces
                terms, scheme = self._fit_candidates()[-1]
                rows = scheme[-1][0]
            arcs = self._arc_tables()
            shape, d = self._keys.shape, self.device
            coef = new_array((shape[0] * rows, terms, shape[1]), wp.quatf, d)
            fit_ok = new_array((shape[0] * rows, shape[1]), wp.int32, d)
            fit_pieces = new_array(shape, wp.int32, d)
            joint_misses = wp.zeros(shape[1], dtype=wp.int32, device=d)
            # CPU: over slices of joints in parallel (_in_parallel), each with counters of its own
            parts = max(1, min(self.threads, self._keys.size * 16 // _MIN_SAMPLES_PER_THREAD, shape[1]))
            slots = 512  # per part: rows of (misses, pieces), summed after
            counts = wp.zeros((parts * slots, 2), dtype=wp.int32, device=d)
            constants = list(_fit_constants_on(terms, d)) + [wp.float32(FIT_TOLERANCE), *_scheme_on(scheme, d), rows,
                                                             0 if self._fit_per_segment else 1]

            def fit(part: int, first: int, stop: int) -> None:
                """Joints first..stop-1 (every table is per key, then joint)."""
                columns = [table[:, first:stop] for table in arcs]
                wp.launch(
                    fit_k.FIT_KERNELS[terms][0],
                    dim=(shape[0], stop - first),
                    device=d,
                    inputs=columns
                    + constants
                    + [
                        coef[:, :, first:stop],
                        fit_ok[:, first:stop],
                        fit_pieces[:, first:stop],
                        counts[part * slots : (part + 1) * slots],
                        joint_misses[first:stop],
                    ],
                )

            if self._keys.size:
                bounds = np.linspace(0, shape[1], parts + 1).astype(int)
                if parts == 1:
                    fit(0, 0, shape[1])
                else:
                    _load_first(fit_k.FIT_KERNELS[terms][0], d)
                    _in_parallel([functools.partial(fit, p, lo, hi)
                                  for p, (lo, hi) in enumerate(zip(bounds[:-1], bounds[1:]))])
            self._fit = _FitTables(coef, fit_ok, fit_pieces, rows, joint_misses)
            self._fit_count_slots = counts  # read where asked (fit_misses): a wait for the device
        return self._fit

    def fit_summary(self, *, build: bool = True) -> FitSummary | None:
        """The fitted curve's tables in use (float32 "bezier"): their terms, rows a segment,
        each segment's pieces and the pieces whose check failed; built first where build,
        else None while none are built."""
        if build:
            self.fit_misses()
        if self._fit is None:
            return None
        return FitSummary(self._fit.terms, self._fit.rows, self._fit.fit_pieces.numpy()[:-1], *self.fit_misses())

    def fit_misses(self) -> tuple[int, int]:
        """(pieces whose fit failed its check, pieces): both over every segment and joint;
        builds the fit (method "bezier", float32) if it is not built yet."""
        if self.method != "bezier" or self.dtype != np.float32:
            raise ValueError("the fitted curve exists for float32 method='bezier' only")
        if self._fit_counts is None:
            self._fit_tables()
            misses, pieces = self._fit_count_slots.numpy().sum(axis=0)  # over segments, not the last key
            self._fit_counts = (int(misses), int(pieces))
        return self._fit_counts

    def _fit_candidates(self):
        """The schemes (terms, pieces) this sampler may fit with, in the order tried."""
        return list(_fit_schemes())

    def _fit_layout(self) -> _FitLayout | None:
        """The fit's terms, pieces, rows a segment and pieces over every segment and joint,
        from the control legs before it is built: the first of the schemes (_fit_schemes)
        where at most FIT_MAX_MISSES of the segments pass one of its legs. The rows are the
        fewest of its pieces whose leg at most that many pass (the rest are cut in that many
        pieces too, and may fail their check); None where no scheme is so. Each segment
        takes as few of them as its legs allow where _fit_per_segment, else all."""
        if self._fit_plan is None:
            self._fit_plan = ()
            segments = max(self.key_count - 1, 0) * self.joint_count
            for terms, scheme in self._fit_candidates():
                longer = [self._long_arcs(leg) for _, leg in scheme]  # segments past each leg
                counts = [n for n, _ in scheme]
                rows = next((n for n, c in zip(counts, longer) if c <= FIT_MAX_MISSES * segments), None)
                if rows is not None:
                    within = [segments - longer[0]] + [a - b for a, b in zip(longer, longer[1:])]
                    pieces = (sum(min(n, rows) * m for n, m in zip(counts, within))
                              + min(counts[-1], rows) * longer[-1])
                    self._fit_plan = _FitLayout(terms, scheme, rows,
                                                pieces if self._fit_per_segment else rows * segments)
                    break
        return self._fit_plan or None

    def _long_arcs(self, threshold: float) -> int:
        """Segments with a control leg longer than threshold (4D angle, rad), a leg of the
        fit's schemes (_fit_candidates): all of them counted in one launch (_arc_tables)."""
        self._arc_tables(leg_counts=True)
        return self._leg_counts[threshold]

    def _use_fit(self, total_frames: int) -> bool:
        if self.bezier_evaluation == "fitted":
            return True
        if self.bezier_evaluation != "auto" or self.key_count < 2 or (self.device.is_cuda and not FIT_AUTO_ON_CUDA):
            return False
        if fit_ruled_out(total_frames, self.key_count):  # decided before anything is built
            return False
        # where too many legs are long the fit is not even built; else built and counted
        layout = self._fit_layout()
        if layout is None:
            return False
        segments = (self.key_count - 1) * self.joint_count
        # a piece's build evaluates the exact curve at its 2 terms - 5 inner nodes and checks
        cost = (2 * layout.terms - 5) / (2 * FIT_TERMS - 5)
        if total_frames * segments < FIT_DENSITY * cost * layout.pieces * self.key_count:
            return False  # fewer than FIT_DENSITY frames a ten-term piece (fewer for fewer terms) on average
        if self._fit_chosen is None:
            misses, pieces = self.fit_misses()
            self._fit_chosen = misses <= FIT_MAX_MISSES * pieces
            if not self._fit_chosen:
                self._fit = None  # the tables are not used: let them go
        return self._fit_chosen

    def _arc_tables(self, *, leg_counts: bool = False, longest_leg: bool = True):
        """Per interval and joint, the constants of the arc SLERPs, built on first use (on
        the CPU over slices of joints, as the handles): slerp (keys, q_perp, W); bezier
        (keys, a, b, q_perp x 3, W x 3) for the curve's first de Casteljau level, whose three
        SLERPs have fixed ends. The Bezier's longest control leg with them, and where
        `leg_counts` the segments past each leg of the fit's schemes (_fit_legs) in the same
        launch: read back at once (a plan's inner levels and the fit's layout need them;
        `longest_leg` False: the tables alone, where neither is asked for)."""
        if self._arcs is None:
            shape, d = self._keys.shape, self.device
            if self.method == "bezier":
                perp = new_array(shape + (3,), wp.quatf, d)
                angle = new_array(shape, wp.vec3f, d)
                tables = tuple(self.handles) + (perp, angle)
                kernel = overload(bezier_k.bezier_arcs, wp.quatf)
            else:
                perp = new_array_like(self._keys)
                angle = new_array(shape, wp.float32, d)
                tables = (self._keys, perp, angle)
                kernel = overload(interp_k.slerp_arcs, wp.quatf)
            # keys still to be made unit: the slerp tables' builder makes them in its pass
            pending, self._keys_to_normalize = self._keys_to_normalize, None
            if pending is not None:
                kernel = overload(interp_k.slerp_arcs_unit, wp.quatf)

            def build(first: int, stop: int) -> None:
                inputs = [_joints(t, first, stop) for t in tables]
                if pending is not None:
                    inputs = [_joints(pending.keys, first, stop)] + inputs + [first, shape[1], pending.first_bad]
                wp.launch(kernel, dim=(shape[0], stop - first), inputs=inputs, device=d)

            self._over_joints(build, kernel)
            self._arcs = tables
        if self.method == "bezier" and ((longest_leg and self._longest_leg is None)
                                        or (leg_counts and self._leg_counts is None)):
            legs = _fit_legs(self._fit_candidates()) if leg_counts else ()
            self._longest_leg, counts = leg_statistics(self._arcs[4], legs)
            if leg_counts:
                self._leg_counts = counts
        return self._arcs

    def _over_joints(self, build, kernel) -> None:
        """build(first, stop) over slices of joints: on the CPU in parallel (_in_parts) where the
        keys are many (Warp's CPU launches are serial and release the GIL), else once;
        `kernel`'s module (what build launches) loaded first."""
        if not self._keys.size:
            return
        _in_parts(build, self.joint_count, min(self.threads, self._keys.size // _MIN_KEYS_PER_THREAD, self.joint_count),
                  load=(kernel, self.device))

    def _normalized_wp_keys(self, keys: wp.array, *, fuse: bool = False, as_given: bool = False) -> wp.array:
        """The keys checked and made unit, launched now, or where `fuse` (float32 keys)
        left pending (_normalize_pending_keys) for the arc tables' build to make, or where
        `as_given` the keys themselves (a plan that checks them where read)."""
        if keys.dtype not in NP_OF_QUAT:
            raise TypeError(f"keys as a wp.array must have dtype wp.quatf or wp.quatd; got {keys.dtype.__name__}")
        if keys.ndim != 2:
            raise ValueError(f"keys as a wp.array must have shape (K, J) of quaternions; got shape {keys.shape}")
        if keys.shape[0] == 0:
            raise ValueError("keys must hold at least one key; got shape (0, J)")
        if as_given:  # checked where read: the check's slot taken in the arguments' order
            self._keys_slot = self._checks.slot(lambda flat: raise_bad_key(keys, divmod(flat, keys.shape[1])),
                                                two_d=True)
            return keys
        if not (fuse and keys.dtype is wp.quatf):
            return normalized_keys(keys, threads=self.threads, checks=self._checks)
        self._keys_to_normalize = keys_to_normalize(keys, self._checks)
        return self._keys_to_normalize.out

    def _normalize_pending_keys(self) -> None:
        """Launch the keys' check and normalisation where they are still pending (a
        one-shot slerp's whose plan took no arc tables)."""
        pending, self._keys_to_normalize = self._keys_to_normalize, None
        if pending is not None:
            normalize_into(pending, threads=self.threads)

    def _bezier_handles(self, rule: str, fraction: float):
        """(aligned keys, a, b): the hemisphere alignment along each joint's keys, then the
        handles; on the CPU over slices of joints in parallel (Warp's CPU launches
        are serial and release the GIL)."""
        aligned = new_array_like(self._keys)
        handle_out = new_array_like(self._keys)
        handle_in = new_array_like(self._keys)
        d, q = self.device, self._keys.dtype

        def build(first: int, stop: int) -> None:
            keys, out = _joints(self._keys, first, stop), _joints(aligned, first, stop)
            align_hemispheres(keys, out, by_scan=d.is_cuda)
            a, b = _joints(handle_out, first, stop), _joints(handle_in, first, stop)
            if rule == "time":  # float32 keys: the log and exp by polynomial where they hold
                kernel = bezier_k.bezier_handles_time_poly if q is wp.quatf else bezier_k.bezier_handles_time
                per_thread = bezier_k.KEYS_PER_HANDLE_THREAD
                wp.launch(overload(kernel, q), dim=(-(-self.key_count // per_thread), stop - first),
                          inputs=[out, self._key_times, wp.float64(fraction), per_thread, a, b], device=d)
            else:
                wp.launch(overload(bezier_k.bezier_handles_shoemake, q), dim=(self.key_count, stop - first),
                          inputs=[out, wp.float64(fraction), a, b], device=d)

        self._over_joints(build, overload(bezier_k.align_hemispheres, q))  # the handles' module
        return aligned, handle_out, handle_in

    @property
    def handles(self):
        """The Bezier's (aligned keys, a, b) on the device, built on first use; None for the
        other methods."""
        if self._handles is None and self.method == "bezier":
            self._handles = self._bezier_handles(*self._handle_rule)
        return self._handles

    def bezier_control_points(self):
        """(aligned keys, out-handles a_n, in-handles b_n), each like the keys given.

        Segment n of the curve has control points keys[n], a[n], b[n+1], keys[n+1].
        """
        if self.handles is None:
            raise ValueError(f"control points exist for method='bezier' only; this sampler uses {self.method!r}")
        if self._wp_in:
            return self.handles
        return tuple(h.numpy().view(self.dtype).reshape(self.key_count, self.joint_count, 4) for h in self.handles)

    def sample_device(self, sample_times: wp.array, out: wp.array | None = None, *,
                      total_frames: int | None = None, plan: SamplingPlan | None = None,
                      snapped: bool = False) -> wp.array:
        """Sample at float64 `sample_times` already on this device into `out` (F, J) quats.

        The fast path (no validation of sample_times, no host copies), for benchmarks and
        for callers that stream chunks. `total_frames` (default F) is the size of the whole
        job that this call is a chunk of: "auto" picks its SLERP form from it, so that every
        chunk of one job is computed alike. Like every entry point, it takes a sample time
        within a float drift of a key time as that key time (:func:`snap_times`). `plan`
        (default: :meth:`plan` of the job) runs another plan of this sampler's, such as
        ``sampler.plan(n)._replace(inner="full")`` (CUDA's inner levels) on the CPU, for
        tests and benchmarks that compare kernels on the same data. `snapped`: the times
        went through :func:`snap_times` against these key times already (a second snap
        changes nothing, so this saves its launch alone).
        """
        if plan is not None:
            check_runnable(plan, method=self.method, float32=self.dtype == np.float32, cuda=self.device.is_cuda)
        # a kernel launched on arrays of another device reads wild memory (on CUDA an illegal
        # access that ends the process's CUDA context): the one check this path keeps
        for name, array in (("sample_times", sample_times), ("out", out)):
            if array is not None and array.device != self.device:
                raise ValueError(f"{name} must be on the sampler's device {self.device}; got {array.device}")
        frames = sample_times.shape[0]
        if out is None:
            out = new_array((frames, self.joint_count), self._keys.dtype, self.device)
        if frames == 0 or self.joint_count == 0:
            self._normalize_pending_keys()  # its check is read back all the same
            return out
        if not snapped:
            sample_times = _snapped(self._key_times, sample_times)
        plan = plan or self.plan(total_frames or frames)
        # every table the launch reads, built here: a part of the launch runs in the thread
        # pool, where a build split over the same pool would wait on itself
        handles = self.handles if plan.handles == "tables" else None
        arcs = self._arc_tables(longest_leg=False) if plan.uses_arc_tables else None  # the plan read what it needs
        fit = self._fit_tables(plan.fit_pieces == "per_segment") if plan.bezier == "fitted" else None
        self._normalize_pending_keys()  # where no table's build made them
        first_bad = None
        deferred = self._one_shot is not None  # a one-shot's checks: read back after the launch
        if (self._keys_slot is not None) != (plan.key_check == "where_read" and deferred):
            raise RuntimeError(f"keys as given need a one-shot's plan that checks them where read; got {plan}")
        if plan.key_check == "where_read":  # the smallest bad key's flat index the kernel read
            first_bad = self._keys_slot if self._keys_slot is not None else self._checks.slot(
                lambda flat: raise_bad_key(self._keys, divmod(flat, self.joint_count)), two_d=True)
        if plan.loop == "gathered":  # the CPU's exact Bezier, vectorised: warpquat._gathered
            _over_frame_ranges(functools.partial(sample_gathered, self._keys, handles, self._key_times), frames,
                               self.joint_count, plan.threads, sample_times, out, load=(gathered_kernel(), self.device))
            return out
        # one kernel for every frame range: a range's rows keep the whole output's alignment
        kernel, data = self._kernel_and_data(out, plan=plan, handles=handles, arcs=arcs, fit=fit, first_bad=first_bad)
        _over_frame_ranges(functools.partial(self._launch, plan=plan, kernel=kernel, data=data), frames,
                           self.joint_count, plan.threads, sample_times, out, load=(kernel, self.device))
        if first_bad is not None and not deferred:
            self._checks.resolve()
        return out

    def plan(self, frames: int, *, single_use: bool = False, keys_as_given: bool = False) -> SamplingPlan:
        """What a call (or a job of chunks) of `frames` frames runs (plan_sampling), from
        the key statistics it needs: whether the fitted Bezier pays ("auto": its density
        and, where that passes, the fit's own checks, which build it), and the exact arc
        Bezier's longest control leg (which builds the arc tables the call needs anyway).
        `single_use`: the sampler serves this job alone and samples its frames once (a
        one-shot call; a file's resampling, in one call or in chunks), so that a sparse
        Bezier may make its handles where it samples rather than build their tables.
        `keys_as_given`: this sampler's keys were not checked (check_keys False) because its
        caller asks the kernel to check them where it reads them, where it can (a one-shot
        call; plan_sampling's key_check)."""
        window = single_use and self._handles is None and window_allowed(
            float32=self.dtype == np.float32, handles=self._handle_rule[0], handle_fraction=self._handle_rule[1],
            bezier_evaluation=self.bezier_evaluation)
        options = dict(float32=self.dtype == np.float32, cuda=self.device.is_cuda, frames=frames,
                       keys=self.key_count, slerp_form=self.slerp_form, block=self.block, threads=self.threads,
                       window_handles=window, keys_as_given=keys_as_given, single_use=single_use,
                       joints=self.joint_count)
        asked_fit = self.bezier_evaluation == "fitted"  # the vectorised loop is for the exact curve
        if gathered_handles(self.method, wide_steps=0.0, fitted=asked_fit, **options):  # the keys' steps decide
            if self._wide_steps is None:
                self._normalize_pending_keys()
                self._wide_steps = wide_step_share(self._keys)
            options["wide_steps"] = self._wide_steps
        # the vectorised window's plan is decided before the fit's checks, which build it
        fitted = self.method == "bezier" and gathered_handles(self.method, **options) != "window" \
            and self._use_fit(frames)
        plan = plan_sampling(self.method, fitted=fitted, **options)
        if plan.inner != "none" and plan.form == "arc" and plan.handles != "window":  # the arc Bezier's inner levels
            if single_use and self.device.is_cuda and not _plan.CUDA_ONE_SHOT_READS_LONGEST_LEG:
                return plan  # CUDA_ARC_BEZIER_INNER over its tables, not waiting for the longest leg
            self._arc_tables()
            plan = plan_sampling(self.method, fitted=fitted, longest_leg=self._longest_leg, **options)
        return plan

    def _launch(self, sample_times: wp.array, out: wp.array, *, plan: SamplingPlan, kernel, data: list) -> None:
        """One launch of the plan's kernel (_kernel_and_data): each thread finds its frames'
        segments and samples its block."""
        frames = sample_times.shape[0]
        fper, jper = plan.block
        dim = ((frames + fper - 1) // fper, (self.joint_count + jper - 1) // jper)
        wp.launch(kernel, dim=dim, inputs=data + [self._key_times, sample_times, fper, jper, out], device=self.device)

    def _kernel_and_data(self, out: wp.array, *, plan: SamplingPlan, handles=None, arcs=None, fit=None,
                         first_bad=None) -> tuple:
        """The plan's kernel (the overload of the keys' dtype) and its data inputs, for a
        launch into `out`."""
        single = plan.loop == "segments"
        if plan.key_check == "where_read":  # the Bezier's: its window's arc curve (check_runnable)
            kernel, data = _kernel(_CHECKED_KERNELS[(self.method, plan.inner)], single), [self._keys, first_bad]
        elif self.method == "held":
            kernel, data = _kernel(_SAMPLE_KERNELS[("held", "none")], single), [self._keys]
        elif fit is not None:
            _, frames_alike, frames_each, lean, plain = fit_k.FIT_KERNELS[fit.terms]
            kernel = frames_each if plan.fit_pieces == "per_segment" else frames_alike
            if single:  # the lean loop's 16-byte stores need 16-byte aligned rows (as Warp allocates them)
                aligned = out.ptr % 16 == 0 and all(stride % 16 == 0 for stride in out.strides)
                kernel = lean if aligned else plain
            data = list(arcs) + list(fit)
        elif plan.handles == "window":  # arc: its first level's arcs made once a segment too
            kernel, data = _kernel(_WINDOW_KERNELS[plan.form], single), [self._keys]
        elif plan.form == "arc":
            inner = plan.inner if self.method == "bezier" else None
            kernel, data = _kernel(_ARC_KERNELS[(self.method, inner)], single), list(arcs)
        elif self.method == "bezier" and plan.form == "polynomial":
            kernel, data = _kernel(_POLY_BEZIER_KERNELS[plan.inner], single), list(handles)
        else:
            kernel = _kernel(_SAMPLE_KERNELS[(self.method, plan.inner)], single)
            data = list(handles) if self.method == "bezier" else [self._keys]
        if fit is None:  # the skeleton's kernels, as the keys' dtype's overload, with their padded data
            kernel, data = overload(kernel, self._keys.dtype), sampling_inputs(data)
        return kernel, data

    def iter_chunks(self, sample_times, *, chunk_frames: int | None = None, chunk_bytes: int = 256 << 20):
        """Sample in chunks of frames with bounded memory: yields (start, stop, block).

        block is a NumPy (stop - start, J, 4) view, valid until the next step (copy what you
        keep). On CUDA two device buffers and two pinned host buffers alternate: the copy
        back of one chunk overlaps the computation of the next, so outputs far larger than
        device memory stream through. On the CPU each chunk is computed in place.

        Parameters
        ----------
        sample_times : array_like, shape (F,)
        chunk_frames : int, optional
            Frames per chunk; by default as many as fit in `chunk_bytes` of output.
        """
        return chunks_of(self, sample_times, chunk_frames=chunk_frames, chunk_bytes=chunk_bytes)

    def __call__(self, sample_times, *, single_use: bool = False):
        """Rotations at `sample_times` (F,), any order: (F, J, 4) NumPy, or (F, J) wp.array
        when the keys were a wp.array. `single_use`: this call is all the sampler serves
        (see :meth:`plan`)."""
        checks = DeviceChecks(self.device)  # a wp.array's check, read back after the launch
        on_device = isinstance(sample_times, wp.array)
        times = _times_on_device(sample_times, "sample_times", self.device, strictly_increasing=False, checks=checks,
                                 check=not on_device)
        if on_device:  # checked in the launch that snaps them
            times = snapped_and_checked(self._key_times, times, checks, check_key_times=False)
        out = self.sample_device(times, plan=self.plan(times.shape[0], single_use=single_use), snapped=on_device)
        checks.resolve()
        if self._wp_in:
            return out
        return out.numpy().view(self.dtype).reshape(times.shape[0], self.joint_count, 4)

