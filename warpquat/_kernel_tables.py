"""Which kernel runs a plan: the sampling families' kernels by method and form, and the
helpers that pick a family's loop and a table's joints."""

from __future__ import annotations

import warp as wp

from ._kernels import lazy

bezier_k, fit_k, interp_k = lazy("bezier"), lazy("fit"), lazy("interpolate")
window_k = lazy("bezier_window")  # the one-call Bezier's kernels, apart from the tables' module

# Each family's kernels are a pair, the frame loop `name` and the segment loop
# `name_by_segment` (threads of one joint, the CUDA default): the tables give the module and
# `name`, _kernel the loop.
# (method, the polynomial SLERP's terms: SamplingPlan.inner, "none" for the sine form) ->
# held, lerp, nlerp, slerp and the sine-form Bezier
_SAMPLE_KERNELS = {
    ("held", "none"): (interp_k, "sample_held"),
    ("lerp", "none"): (interp_k, "sample_lerp"),
    ("nlerp", "none"): (interp_k, "sample_nlerp"),
    ("slerp", "none"): (interp_k, "sample_slerp"),
    ("slerp", "full"): (interp_k, "sample_slerp_poly"),
    ("slerp", "near"): (interp_k, "sample_slerp_poly_near"),
    ("bezier", "none"): (bezier_k, "sample_bezier"),
}
# the polynomial Bezier's SLERPs (SamplingPlan.inner) -> its kernels
_POLY_BEZIER_KERNELS = {"near": (bezier_k, "sample_bezier_poly_near"), "full": (bezier_k, "sample_bezier_poly")}
#: (method, inner) -> the two-key methods' kernels over keys as given, checked and made
#: unit where read (plan key_check "where_read"): each `name`'s family `name_checked`
_CHECKED_KERNELS = {key: (module, name + "_checked") for key, (module, name) in _SAMPLE_KERNELS.items()
                    if module is interp_k} | {
    ("bezier", "near"): (window_k, "sample_bezier_window_arcs_checked"),  # CUDA's one-call arc Bezier's
}
#: the one-call Bezier's kernels made from each segment's window (plan handles "window"), by form
_WINDOW_KERNELS = {"polynomial": (window_k, "sample_bezier_window"), "arc": (window_k, "sample_bezier_window_arcs")}
# (method, the Bezier's inner levels) -> the arc-table kernels
_ARC_KERNELS = {
    ("slerp", None): (interp_k, "sample_slerp_arc"),
    ("bezier", "near"): (bezier_k, "sample_bezier_arcs"),
    ("bezier", "full"): (bezier_k, "sample_bezier_arcs_full"),
    ("bezier", "short"): (bezier_k, "sample_bezier_arcs_short"),
}


def _joints(table: wp.array, first: int, stop: int) -> wp.array:
    """Joints first..stop-1 of a per-key table (key, joint, ...): the table itself where that
    is all of them (a slice is a new wp.array, about 7 us on the CPU)."""
    return table if first == 0 and stop == table.shape[1] else table[:, first:stop]


def _kernel(entry, single: bool):
    """The kernel of a table's entry: its segment loop where `single` (one joint a thread)."""
    module, name = entry
    return getattr(module, name + "_by_segment" if single else name)
