"""What a sampling call runs, decided by a pure function of the call and a few statistics of
its keys: a value to print and to test, never a set of private flags."""

from __future__ import annotations

from typing import Literal, NamedTuple

from ._math import SHORT_ARC  # the arc Bezier's inner levels take four series terms alone under it

#: frames per key from which "auto" float32 slerp (and the exact Bezier) switches to the
#: arc tables (their set-up costs about one sample per key)
ARC_DENSITY = 4
#: frames x joints per kernel thread
CPU_BLOCK = (1, 256)
CUDA_BLOCK = (32, 1)
CUDA_BEZIER_BLOCK = (64, 1)  # the Bezier, bound by arithmetic, gains from fewer segment loads

Form = Literal["none", "trigonometric", "polynomial", "arc"]
BezierPlan = Literal["none", "exact", "fitted"]
Inner = Literal["none", "near", "full", "short"]
Loop = Literal["frames", "segments"]


class SamplingPlan(NamedTuple):
    """What one call (or every chunk of one job) runs.

    form: how SLERP is evaluated ("none" for held, lerp and nlerp; the fitted Bezier builds
    on the arc tables); bezier: the exact curve or the fitted one ("none" for the other
    methods); inner: the arc Bezier's inner levels ("short": four series terms, every leg
    is short; "near": four where they suffice, the CPU's; "full": eight everywhere, CUDA's,
    where a warp taking both branches pays for both); loop: "frames" (a thread writes a run
    of joints frame by frame, the CPU's) or "segments" (a thread walks the frames of one
    joint segment by segment, any block of one joint); block: frames x joints a thread;
    threads: CPU threads the launch is split over.
    """

    method: str
    form: Form
    bezier: BezierPlan
    inner: Inner
    loop: Loop
    block: tuple[int, int]
    threads: int

    @property
    def uses_arc_tables(self) -> bool:
        return self.form == "arc" or self.bezier == "fitted"

    def __str__(self) -> str:
        parts = [self.method]
        if self.form != "none":
            parts.append(f"{self.form} SLERP")
        if self.bezier == "fitted":
            parts.append("fitted curve")
        elif self.inner != "none":
            parts.append(f"{self.inner} inner levels")
        parts.append(f"{self.loop} loop, {self.block[0]}x{self.block[1]} a thread, {self.threads} thread(s)")
        return ", ".join(parts)


def default_block(method: str, *, cuda: bool) -> tuple[int, int]:
    if not cuda:
        return CPU_BLOCK
    return CUDA_BEZIER_BLOCK if method == "bezier" else CUDA_BLOCK


def plan_sampling(method: str, *, float32: bool, cuda: bool, frames: int, keys: int, slerp_form: str = "auto",
                  fitted: bool = False, longest_leg: float | None = None, block: tuple[int, int] | None = None,
                  threads: int = 1) -> SamplingPlan:
    """The plan of a call that samples `frames` frames (the whole job's) from `keys` keys.

    Parameters
    ----------
    method : {"held", "lerp", "nlerp", "slerp", "bezier"}
    float32, cuda : bool
        The keys' precision and the device.
    slerp_form : {"auto", "arc", "polynomial", "trigonometric"}
        "auto": on float32, the arc tables from ARC_DENSITY frames per key, the polynomial
        below; on float64, the sine form.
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
    """
    form: Form = "none"
    if method in ("slerp", "bezier"):
        form = slerp_form
        if slerp_form == "auto":
            form = ("arc" if frames >= ARC_DENSITY * keys else "polynomial") if float32 else "trigonometric"
    bezier: BezierPlan = "none"
    inner: Inner = "none"
    if method == "bezier":
        bezier = "fitted" if fitted else "exact"
        if bezier == "exact" and form == "arc":
            short = longest_leg is not None and longest_leg < SHORT_ARC
            inner = "short" if short else "full" if cuda else "near"
    block = tuple(block) if block is not None else default_block(method, cuda=cuda)
    return SamplingPlan(method=method, form=form, bezier=bezier, inner=inner,
                        loop="segments" if block[1] == 1 else "frames", block=block, threads=1 if cuda else threads)
