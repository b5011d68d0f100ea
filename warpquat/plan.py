"""What a sampling call runs, decided by a pure function of the call and a few statistics of
its keys: a value to print and to test, never a set of private flags."""

from __future__ import annotations

from typing import Literal, NamedTuple

from ._math import DEFAULT_HANDLE_FRACTION, SHORT_ARC  # SHORT_ARC: the arc Bezier's inner levels take four terms

#: frames per key from which "auto" float32 slerp (and the exact Bezier) switches to the
#: arc tables (their set-up costs about one sample per key)
ARC_DENSITY = 4
#: the same for slerp on CUDA, where the polynomial form's kernel is as fast as the arc
#: tables' from 10 to 100 frames a key and has no tables to build (an H100's set-up + one
#: call 47.7-56.0% of the write floor against 39.5-49.5%, the call alone 65-75% against
#: 60-74%: benchmarks/cuda_forms.py, BENCHMARKS.md); an H200's call alone at 100 frames a key
#: favoured the tables (62-64% against 42-50%)
CUDA_SLERP_ARC_DENSITY = 100
#: samples (frames x joints) under which a single-use call on the CPU (a one-shot call's)
#: takes slerp's polynomial form (float32's "auto") at any density and, over keys as
#: given, checks them where its kernel reads them: the key pass and the arc tables cost a
#: few launches and arrays (0.1-0.25 ms), more than the arc form saves over so few samples
#: (measured break-even: about 16,000 samples at 10 frames a key, 8,000 at 30)
SMALL_ONE_SHOT = 8192
#: frames per key under which a one-call Bezier (the one-shot's) makes its handles where
#: it samples (handles "window"): a sample then computes the two of its segment, where the
#: tables compute two a key, align every key and write three arrays
WINDOW_DENSITY = 0.7
#: the exact float32 Bezier on the CPU of GATHERED_MIN_SAMPLES samples or more runs in the
#: vectorised loop "gathered" (warpquat._gathered: each frame's four rows of control data
#: gathered, then a launch whose samples LLVM runs 8-16 at once), in the polynomial form at
#: any density (the arc tables' frame loop is 2.2x slower at 10 frames a key on one core);
#: a one-call Bezier (the one-shot's, a file's resampling) under GATHERED_WINDOW_DENSITY
#: frames a key makes its handles where it samples there (about 26 ns a sample against the
#: frame loop's 110), in place of the tables or the fitted curve: measured 1.1-2.5x those
#: from 0.4 to 30 frames a key, even at 40-45, the fit ahead from 60 (0.73-0.90x there; 200
#: joints, 2 cores)
GATHERED_MIN_SAMPLES = 16_384
GATHERED_WINDOW_DENSITY = 40
#: ... over keys of which at most this share of consecutive pairs lie farther apart than a
#: four-term SLERP reaches (_gathered.wide_step_share): about the share of samples it would
#: evaluate again in the frame loop's scalar code (with 42% of them, keys of 25 degrees a key
#: and some near 180, it ran at half the frame loop's rate; with 1.1%, 2-3x it)
GATHERED_MAX_WIDE_STEPS = 0.05
#: whether a CUDA one-shot slerp over keys as given (float32, "auto") takes the polynomial
#: form with its keys checked where read at any density: one launch and no table, where the
#: arc form's keys pass, tables and their launches come first (the host's set-up of a CUDA
#: one-shot call outlasts its device work: BENCHMARKS.md)
CUDA_ONE_SHOT_WHERE_READ = True
#: the exact arc Bezier's inner levels on CUDA where its legs are not all short: "near"
#: (four series terms where a SLERP's ends lie within 14 degrees, eight elsewhere, as the
#: CPU's) over "full" (eight everywhere): its call alone 25.0% / 22.1% of an H200's floor
#: against 18.4% / 18.3% on smooth / wild keys (benchmarks/cuda_forms.py), though a warp
#: whose threads take both branches pays for both
CUDA_ARC_BEZIER_INNER = "near"
#: whether a CUDA one-shot exact Bezier in the arc form reads its longest control leg back
#: before its launch, to take the "short" inner levels where every leg is short (four
#: series terms); False: it takes CUDA_ARC_BEZIER_INNER without that wait (Sampler.plan;
#: the same curve within float rounding either way). On an H100 the wait cost more than it gave: the
#: one-shot 15.2-15.8% of the floor with it, 17.0% without (benchmarks/cuda_forms.py, keys
#: whose legs are not all short; short legs' kernel is about 1.2x, not measured one-shot)
CUDA_ONE_SHOT_READS_LONGEST_LEG = False
#: whether a one-call exact arc Bezier on CUDA (the one-shot's, a file's resampling) makes
#: its control points and first-level arcs where it samples, once a segment in the segment
#: loop (handles "window", bezier_window.window_arcs_kernel): no alignment, handle or arc tables,
#: whose passes and launches cost more than the per-segment work in the loop (the call
#: alone 17% slower): an H100's one-shot at 10 frames a key 20.4% / 19.1% of the floor to
#: 25.6% / 23.1% (smooth / wild keys; benchmarks/cuda_forms.py, BENCHMARKS.md)
CUDA_ONE_SHOT_WINDOW = True
#: frames x joints per kernel thread
CPU_BLOCK = (1, 256)
CUDA_BLOCK = (32, 1)
CUDA_BEZIER_BLOCK = (64, 1)  # the Bezier, bound by arithmetic, gains from fewer segment loads
#: ... and its one call's window (CUDA_ONE_SHOT_WINDOW), whose segments cost more: a thread's
#: first segment makes its control points anew, the next carry its log and velocity over
#: (an H100's kernel alone 29.6% / 27.3% of the floor at 64 frames a thread, 30.7% / 27.9%
#: at 256 before the carry; 32.1% / 29.3% with it at 256, smooth / wild keys)
CUDA_BEZIER_WINDOW_BLOCK = (256, 1)

Form = Literal["none", "trigonometric", "polynomial", "arc"]
BezierPlan = Literal["none", "exact", "fitted"]
Inner = Literal["none", "near", "full", "short"]
Loop = Literal["frames", "segments", "gathered"]
FitPieces = Literal["none", "uniform", "per_segment"]
Handles = Literal["none", "tables", "window"]
KeyCheck = Literal["before", "where_read"]


class SamplingPlan(NamedTuple):
    """What one call (or every chunk of one job) runs.

    form: how SLERP is evaluated ("none" for held, lerp and nlerp; the fitted Bezier builds
    on the arc tables); bezier: the exact curve or the fitted one ("none" for the other
    methods); inner: how the exact Bezier's moving SLERPs are evaluated, in the arc form
    its two inner levels ("short": four series terms, every leg is short; "near": four
    where they suffice, the CPU's and CUDA's, CUDA_ARC_BEZIER_INNER; "full": eight
    everywhere), in the polynomial form all six ("near" or "full": CUDA's, where a warp
    taking both branches pays for both), and the polynomial slerp's one ("near" or "full",
    the same rule);
    loop: "frames" (a thread writes a run of joints frame by frame, the CPU's), "segments"
    (a thread walks the frames of one joint segment by segment, any block of one joint) or
    "gathered" (the CPU's exact Bezier, gathered_handles: each frame's rows of control
    data gathered, then a thread a sample, vectorised; warpquat._gathered);
    block: frames x joints a thread (of the frame and segment loops);
    threads: CPU threads the launch is split over; fit_pieces: how the fitted curve's tables
    cut the segments ("uniform": all in as many pieces, the frame loop's, whose inner loop
    over joints then reads no joint's own count; "per_segment": each in as few as its legs
    allow, the segment loop's; "none" where nothing is fitted); handles: the Bezier's
    ("tables": built once a sampler over every key, aligned along them; "window": made
    where each sample is, from its segment's four keys, for a call of under WINDOW_DENSITY
    frames a key that the sampler makes once, as a one-shot call, and in CUDA's arc form
    once a segment with its first level's arcs, CUDA_ONE_SHOT_WINDOW; "none" for the other
    methods); key_check: where the keys are made unit ("before": the sampler's keys are,
    checked and normalised over every key before any launch, or vouched for by its caller;
    "where_read": the kernel checks and makes unit each key it reads, as the sampler would,
    for a one-shot call over keys as given, where the kernel reads two keys and no table
    (reads_keys_alone): no pass over the keys, no copy of them, no split of the call into
    copies and samples).
    """

    method: str
    form: Form
    bezier: BezierPlan
    inner: Inner
    loop: Loop
    block: tuple[int, int]
    threads: int
    fit_pieces: FitPieces = "none"
    handles: Handles = "none"
    key_check: KeyCheck = "before"

    @property
    def uses_arc_tables(self) -> bool:
        return (self.form == "arc" and self.handles != "window") or self.bezier == "fitted"

    def __str__(self) -> str:
        parts = [self.method]
        if self.form != "none":
            parts.append(f"{self.form} SLERP")
        if self.bezier == "fitted":
            parts.append("fitted curve")
        elif self.inner != "none":
            parts.append(f"{self.inner} {'SLERPs' if self.form == 'polynomial' else 'inner levels'}")
        if self.key_check == "where_read":
            parts.append("keys checked where read")
        if self.handles == "window":
            parts.append("handles where it samples")
        parts.append(f"{self.loop} loop, {self.block[0]}x{self.block[1]} a thread, {self.threads} thread(s)")
        return ", ".join(parts)


def default_block(method: str, *, cuda: bool) -> tuple[int, int]:
    if not cuda:
        return CPU_BLOCK
    return CUDA_BEZIER_BLOCK if method == "bezier" else CUDA_BLOCK


def checked_block(block, method: str, *, cuda: bool) -> tuple[int, int]:
    """`block` (frames x joints a thread) as a tuple, default_block where None; raises
    ValueError where it is not two positive integers."""
    if block is None:
        return default_block(method, cuda=cuda)
    if not (isinstance(block, (tuple, list)) and len(block) == 2 and all(isinstance(b, int) and b >= 1 for b in block)):
        raise ValueError(f"block must be two positive integers (frames, joints) per thread; got {block!r}")
    return tuple(block)


def plan_sampling(method: str, *, float32: bool, cuda: bool, frames: int, keys: int, slerp_form: str = "auto",
                  fitted: bool = False, longest_leg: float | None = None, block: tuple[int, int] | None = None,
                  threads: int = 1, window_handles: bool = False, keys_as_given: bool = False,
                  single_use: bool = False, joints: int | None = None,
                  wide_steps: float | None = None) -> SamplingPlan:
    """The plan of a call that samples `frames` frames (the whole job's) from `keys` keys.

    Parameters
    ----------
    method : {"held", "lerp", "nlerp", "slerp", "bezier"}
    float32, cuda : bool
        The keys' precision and the device.
    slerp_form : {"auto", "arc", "polynomial", "trigonometric"}
        "auto": on float32, the arc tables from ARC_DENSITY frames per key (slerp on CUDA
        from CUDA_SLERP_ARC_DENSITY), the polynomial below; on float64, the sine form.
    fitted : bool
        Bezier only: the fitted curve (whether it pays is the sampler's decision, from its
        keys' control legs and the fit's checks).
    longest_leg : float, optional
        The exact arc Bezier's longest control leg (4D angle, rad): where it is under
        SHORT_ARC the inner levels take their short form.
    block : (int, int), optional
        Frames x joints a thread; by default CPU_BLOCK, or on CUDA one joint a thread.
    threads : int
        CPU threads (1 on CUDA).
    window_handles : bool
        Bezier only: the call may make its handles where it samples (the sampler's one call,
        its tables not built, the time rule at the default fraction, float32 keys, the fit
        not asked for): taken on the CPU's polynomial form under WINDOW_DENSITY frames a
        key, in the vectorised loop where gathered_handles says "window", and by CUDA's
        exact arc Bezier in the segment loop at any density (CUDA_ONE_SHOT_WINDOW: once a
        segment, the first level's arcs with them) where its longest leg is not given.
    keys_as_given : bool
        The keys are as the caller gave them, not yet checked nor made unit (a one-shot
        call's): under ARC_DENSITY frames a key, the kernels that read two keys alone
        (reads_keys_alone) check them where they read them on the CPU's frame loop
        (key_check "where_read"); on CUDA float32 slerp ("auto") at any density takes the
        polynomial form checked where read (CUDA_ONE_SHOT_WHERE_READ); any other plan needs
        them prepared before.
    single_use, joints : bool, int, optional
        The sampler samples these frames once and serves no other call (a one-shot call's,
        as keys_as_given is), and the joints a frame samples: a single-use call of under
        SMALL_ONE_SHOT samples (frames x joints) on the CPU builds no arc tables (float32
        slerp's "auto" takes the polynomial form there, at any density), and with
        keys_as_given checks its keys where read; a window Bezier on the CPU may take the
        loop "gathered" (gathered_handles).
    wide_steps : float, optional
        Bezier only: the share of the keys' consecutive pairs farther apart than a four-term
        SLERP reaches (_gathered.wide_step_share), which the loop "gathered" needs known and
        small (gathered_handles).
    """
    gathered = gathered_handles(method, float32=float32, cuda=cuda, frames=frames, keys=keys, joints=joints,
                                slerp_form=slerp_form, fitted=fitted, block=block, window_handles=window_handles,
                                wide_steps=wide_steps)
    small = ((single_use or keys_as_given) and not cuda and joints is not None and frames * joints < SMALL_ONE_SHOT
             and method != "bezier")
    cuda_checked = (CUDA_ONE_SHOT_WHERE_READ and cuda and keys_as_given and method == "slerp" and float32
                    and slerp_form == "auto" and (block is None or block[1] == 1))
    form: Form = "none"
    if method in ("slerp", "bezier"):
        form = slerp_form
        if slerp_form == "auto":
            density = CUDA_SLERP_ARC_DENSITY if cuda and method == "slerp" else ARC_DENSITY
            dense = frames >= density * keys and not small and not cuda_checked
            form = ("arc" if dense and not gathered else "polynomial") if float32 else "trigonometric"
    bezier: BezierPlan = "none"
    inner: Inner = "none"
    if method == "bezier":
        bezier = "fitted" if fitted else "exact"
        if bezier == "exact" and form == "arc":
            short = longest_leg is not None and longest_leg < SHORT_ARC
            inner = "short" if short else CUDA_ARC_BEZIER_INNER if cuda else "near"
        elif bezier == "exact" and form == "polynomial":
            inner = "full" if cuda else "near"
    elif method == "slerp" and form == "polynomial":
        inner = "full" if cuda else "near"
    block_given = block is not None
    block = tuple(block) if block_given else default_block(method, cuda=cuda)
    handles: Handles = "none"
    if method == "bezier":
        window = window_handles and inner == "near" and form == "polynomial" and frames < WINDOW_DENSITY * keys
        # where the longest leg was read, its arc tables were built for it: they serve
        window_arcs = (CUDA_ONE_SHOT_WINDOW and window_handles and cuda and bezier == "exact" and form == "arc"
                       and inner == "near" and block[1] == 1 and longest_leg is None)
        handles = gathered or ("window" if window or window_arcs else "tables")
        if window_arcs and not block_given:
            block = CUDA_BEZIER_WINDOW_BLOCK
    loop: Loop = "gathered" if gathered is not None else "segments" if block[1] == 1 else "frames"
    fit_pieces = ("per_segment" if loop == "segments" else "uniform") if bezier == "fitted" else "none"
    # under ARC_DENSITY frames a key, where a key is read about twice: denser, a pass over
    # the keys costs less than checking each key at every sample that reads it, but for a
    # small call, where the pass's launch and arrays cost more
    # the arc Bezier made once a segment from its window reads four keys and no table
    checked = cuda_checked or (keys_as_given and handles == "window" and form == "arc") or (
        keys_as_given and not cuda and loop == "frames" and (frames < ARC_DENSITY * keys or small)
        and reads_keys_alone(method, form))
    return SamplingPlan(method=method, form=form, bezier=bezier, inner=inner, loop=loop, block=block,
                        threads=1 if cuda else threads, fit_pieces=fit_pieces, handles=handles,
                        key_check="where_read" if checked else "before")


def gathered_handles(method: str, *, float32: bool, cuda: bool, frames: int, keys: int, joints: int | None = None,
                     slerp_form: str = "auto", fitted: bool = False, block: tuple[int, int] | None = None,
                     window_handles: bool = False, wide_steps: float | None = None, **unrelated) -> Handles | None:
    """Whether plan_sampling's call (its arguments; those not named here do not bear on
    this) takes the CPU's vectorised Bezier (loop "gathered"), and with which handles: an
    exact float32 Bezier in the polynomial form on the CPU's frame loop, of at least
    GATHERED_MIN_SAMPLES samples, over keys whose share of wide steps (`wide_steps`,
    _gathered.wide_step_share; None: not known) is at most GATHERED_MAX_WIDE_STEPS, makes
    them where it samples ("window") where it may (window_handles) under
    GATHERED_WINDOW_DENSITY frames a key, else reads its tables ("tables"); None where it
    does not take the loop. A sampler asks (with wide_steps 0) before it measures its keys'
    steps, and before it decides on the fit (whose checks build it)."""
    if not (method == "bezier" and float32 and not cuda and not fitted and slerp_form in ("auto", "polynomial")
            and (block is None or block[1] > 1) and joints is not None and frames * joints >= GATHERED_MIN_SAMPLES
            and wide_steps is not None and wide_steps <= GATHERED_MAX_WIDE_STEPS):
        return None
    return "window" if window_handles and frames < GATHERED_WINDOW_DENSITY * keys else "tables"


def window_allowed(*, float32: bool, handles: str, handle_fraction: float, bezier_evaluation: str) -> bool:
    """Whether a single-use Bezier's handles may be made where it samples (plan_sampling's
    window_handles): the "time" rule at the default fraction, float32 keys, the fit not
    asked for."""
    return (float32 and handles == "time" and handle_fraction == DEFAULT_HANDLE_FRACTION
            and bezier_evaluation != "fitted")


def reads_keys_alone(method: str, form: str) -> bool:
    """Whether the kernel of `method` in SLERP form `form` reads a segment's two keys and no
    table (held, lerp, nlerp, slerp's polynomial and sine forms): the kernels that can check
    and make unit each key where they read it (key_check "where_read")."""
    return method in ("held", "lerp", "nlerp") or (method == "slerp" and form in ("polynomial", "trigonometric"))


def check_runnable(plan: SamplingPlan, *, method: str, float32: bool, cuda: bool = False) -> None:
    """Raise where `plan` is not one a sampler of `method`, dtype (float32 or float64) and
    device (`cuda` or the CPU) can run: a caller's plan (Sampler.sample_device(plan=...)) is
    checked against it."""
    if not isinstance(plan, SamplingPlan):
        raise TypeError(f"plan must be a SamplingPlan; got {type(plan).__name__}")
    if plan.method != method:
        raise ValueError(f"plan is for method {plan.method!r}; this sampler's is {method!r}")
    if (plan.form in ("arc", "polynomial") or plan.bezier == "fitted") and not float32:
        raise ValueError(f"plan ({plan}) runs float32 kernels; this sampler's keys are float64")
    if (plan.bezier == "fitted") != (plan.fit_pieces != "none"):
        raise ValueError(f"plan ({plan}): fit_pieces {plan.fit_pieces!r} does not go with bezier {plan.bezier!r}")
    polynomial_slerp = plan.method == "slerp" and plan.form == "polynomial"
    if plan.inner != "none" and not (plan.bezier == "exact" and plan.form in ("arc", "polynomial")) \
            and not polynomial_slerp:
        raise ValueError(f"plan ({plan}): inner levels {plan.inner!r} need the exact Bezier's arc or polynomial form "
                         "or the polynomial slerp")
    if polynomial_slerp and plan.inner not in ("near", "full"):
        raise ValueError(f"plan ({plan}): the polynomial slerp's SLERP is 'near' or 'full'; got {plan.inner!r}")
    if (plan.method == "bezier") == (plan.handles == "none"):
        raise ValueError(f"plan ({plan}): handles {plan.handles!r} does not go with method {plan.method!r}")
    if plan.handles == "window" and not (plan.inner == "near" and (plan.form == "polynomial" or (
            plan.form == "arc" and plan.loop == "segments"))):
        raise ValueError(f"plan ({plan}): handles 'window' runs the polynomial Bezier with near SLERPs, or the arc "
                         "Bezier with near inner levels in the segment loop (once a segment)")
    if plan.loop == "gathered" and not (plan.handles in ("window", "tables") and plan.form == "polynomial"
                                        and plan.inner == "near"):
        raise ValueError(f"plan ({plan}): the gathered loop runs the exact polynomial Bezier with near SLERPs")
    if plan.loop == "gathered" and cuda:
        raise ValueError(f"plan ({plan}): the gathered loop runs on the CPU (it gathers rows in host memory)")
    segment_checked = plan.method == "slerp" and plan.form == "polynomial" and plan.inner == "full"
    window_arcs = plan.handles == "window" and plan.form == "arc"
    if plan.key_check == "where_read" and not window_arcs and not (
            reads_keys_alone(plan.method, plan.form) and (plan.loop == "frames" or segment_checked)):
        raise ValueError(f"plan ({plan}): keys are checked where read by the kernels that read two keys alone "
                         "(held, lerp, nlerp, slerp's polynomial and sine forms), in the frame loop, by the "
                         "polynomial slerp's eight-term form in the segment loop, and by the arc Bezier made "
                         "from its windows")
    if plan.bezier == "exact" and plan.form == "polynomial" and plan.inner not in ("near", "full"):
        raise ValueError(f"plan ({plan}): the polynomial Bezier's SLERPs are 'near' or 'full'; got {plan.inner!r}")
