"""One-shot sampling: `sample()` prepares only the keys its samples read (the two-key
methods on the CPU: their kernel prepares each key where it reads it).

A Sampler validates, normalises and builds tables over every key once, for calls to come; a
one-shot call samples once, so its cost should grow with the samples it writes and the
segments they touch (retiming 3,000 keys to 600 frames reads at most 1,200 keys).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import warp as wp

from ._host import (
    _times_on_device,
    _to_device,
    check_choice,
    check_quat_shape,
    check_times,
    float_array,
    host_times,
    normalized_rows,
    resolve_device,
    snapped_and_checked,
    snapped_on_host,
)
from ._math import DEFAULT_HANDLE_FRACTION
from .fitting import fit_ruled_out
from .plan import checked_block, plan_sampling, window_allowed
from .sampling import METHODS, HandleRule, Sampler, SamplerOptions

if TYPE_CHECKING:
    from typing_extensions import Unpack  # typing.Unpack from Python 3.11


def sample(keys, key_times, sample_times, *, check_keys: bool = True, **options: Unpack[SamplerOptions]):
    """Sample keyframed joint rotations at many times in one launch.

    A one-shot call: with NumPy input it prepares only the keys its samples read
    (:func:`keys_read`), so that its cost grows with the samples it writes and the segments
    they touch, not with the keys (retiming 3,000 keys to 600 frames reads at most 1,200).
    A sample on a key time is a copy of that key, made unit as a Sampler makes it (a key
    already unit to float precision as stored, the bits USD's Get returns). On the CPU,
    held, lerp, nlerp and slerp prepare no keys under ARC_DENSITY frames a key, and in calls
    of under SMALL_ONE_SHOT samples at any density (slerp then in its polynomial or sine
    form): their kernel makes each key unit where it reads it, and slerp's sample at
    fraction 0 is that key as prepared (lerp's and nlerp's are their arithmetic's there, as
    a Sampler's). Elsewhere the kernel samples key times too: held's, slerp's and the exact
    Bezier's sample at fraction 0 is the key itself, as prepared (a fitted Bezier's call of
    over MIN_COPIES_TO_SPLIT samples on keys copies them, its curve there being its fit's).
    The samples are those of a Sampler over every key in the same SLERP form, bit for bit
    (a small call's polynomial form, and a Bezier's on the CPU under GATHERED_WINDOW_DENSITY
    frames a key, are within 1e-6 rad of the arc form a Sampler's dense call takes; a
    Bezier's on CUDA in the arc form, whose control points are made once a segment in its
    own loop, plan.CUDA_ONE_SHOT_WINDOW, is its tables' curve to float rounding), but for
    the Bezier's hemisphere sign, which its alignment along the keys read may choose
    otherwise (the same rotation).

    Parameters
    ----------
    keys : array_like, shape (K, J, 4), or wp.array2d of wp.quatf / wp.quatd, shape (K, J)
        Keys as (x, y, z, w) quaternions.
    key_times : array_like or wp.array, shape (K,)
        Strictly increasing; uneven spacing allowed.
    sample_times : array_like or wp.array, shape (F,)
        Any order; outside the key range the first or last key is held.
    check_keys : bool
        As for :class:`Sampler`, for the keys the call reads: with NumPy input, and with
        device arrays where the kernel checks the keys as it reads them (float32 slerp on
        CUDA; on the CPU where NumPy input would), a key that no sample reads is neither
        checked nor normalised (it cannot change a sample), where a Sampler, built for any
        call to come, checks every key. With device arrays the checks of the keys, key times
        and sample times run on the device and are read back once, after the sampling
        launch (the output is dropped where one fails).
    **options
        Sampler's method, device, handles, handle_fraction, slerp_form, threads and
        bezier_evaluation (SamplerOptions), with its defaults.

    Returns
    -------
    out : ndarray, shape (F, J, 4), or wp.array, shape (F, J)
        NumPy in gives NumPy out of the same dtype (float32 stays float32, else float64);
        a wp.array in gives a wp.array on the same device, with no copy through the host.

    Raises
    ------
    ValueError
        Wrong shapes, no keys, key_times not strictly increasing, NaN or inf, a zero
        quaternion among the keys read; the message names the key and joint index.
    """
    unknown = sorted(set(options) - set(SamplerOptions.__annotations__))
    if unknown:
        raise TypeError(f"sample() got unexpected keyword arguments {unknown}; its options are check_keys and "
                        f"{', '.join(SamplerOptions.__annotations__)}")
    method = options.get("method", "slerp")
    if isinstance(keys, wp.array) or isinstance(key_times, wp.array) or isinstance(sample_times, wp.array):
        return _sampled_once(keys, key_times, sample_times, options)
    check_choice(method, "method", METHODS)
    arr = float_array(keys, "keys")
    check_quat_shape(arr, "keys", "(K, J, 4)")
    if arr.ndim != 3 or arr.shape[0] == 0:
        return Sampler(arr, key_times, **options)(sample_times)  # its messages for these shapes
    kt = float_array(key_times, "key_times").astype(np.float64)
    if kt.ndim != 1 or kt.shape[0] != arr.shape[0]:
        return Sampler(arr, kt, **options)(sample_times)
    check_times(kt, "key_times", strictly_increasing=True)
    st = host_times(sample_times, "sample_times", strictly_increasing=False)
    if st.shape[0] == 0:
        return Sampler(arr, kt, **options)(st)
    times = snapped_on_host(kt, st)
    # a sample on a key time (or outside the key range, where the first or last is held) is a
    # copy of that key made unit (as stored where it is unit to float precision), as USD's
    # own Get returns the stored sample; lerp keeps the keys
    # as given, not unit length, and nlerp its kernel's rsqrt, bit for bit: they copy none
    at, on_key = _segments(kt, times)
    copied_frames = 0 if method in ("lerp", "nlerp") else int(np.count_nonzero(on_key))

    # the keys read, checked and made unit length as a sampler does (normalized_rows), and
    # those alone: a key no sample reads cannot change a sample
    def prepared(rows: np.ndarray) -> np.ndarray:  # called once a call
        if not check_keys:
            return arr[rows]
        return normalized_rows(arr, rows)

    if copied_frames == times.size:
        return prepared(at)
    snapped = _to_device(times, wp.float64, wp.get_device("cpu"))
    if check_keys and method != "bezier" and resolve_device(options.get("device")).is_cpu \
            and _key_check(arr.shape, float32=arr.dtype == np.float32, cuda=False, frames=times.size,
                           options=options) == "where_read":
        # the kernels that read two keys alone check and make unit each key where they read
        # it (plan key_check "where_read"): no pass over the keys, no copy of them, and no
        # split into copies and samples
        sampler = Sampler(arr, kt, check_keys=False, **options)  # the keys as given, read in place
        plan = sampler.plan(times.size, single_use=True, keys_as_given=True)
        if plan.key_check == "where_read":  # the same decision, from the sampler's own options
            return _sampled(sampler, snapped, plan)
    if not check_keys and method != "bezier":
        # keys known unit: a sampler over them all (the kernel samples every time)
        return _sampled(Sampler(arr, kt, check_keys=False, **options), snapped)
    used = _keys_read(kt, at, on_key, method)
    if method != "bezier" or copied_frames * arr.shape[1] < MIN_COPIES_TO_SPLIT \
            or not _may_fit(times.size, used.size, options):
        # the kernel samples every time: held's, slerp's and the exact Bezier's sample at
        # fraction 0 is the key itself (the Bezier's in its aligned hemisphere), and the
        # Bezier's handles take the keys read
        if used.size == kt.size:
            # every key read: the sampler's own pass on the device checks and normalises them
            # all at once (faster than the host's two passes)
            return _sampled(Sampler(arr, kt, check_keys=check_keys, **options), snapped)
        return _sampled(Sampler(prepared(used), kt[used], check_keys=False, **options), snapped)
    # a fitted Bezier's curve on a key is its fit's: the samples on keys are copies of them
    subset = prepared(used)
    out = np.empty((times.size,) + arr.shape[1:], dtype=subset.dtype)
    out[on_key] = subset[np.searchsorted(used, at[on_key])]
    between = wp.array(times[~on_key], dtype=wp.float64, device="cpu")
    out[~on_key] = _sampled(Sampler(subset, kt[used], check_keys=False, **options), between)
    return out


#: a Bezier call that may take the fitted curve and copies fewer samples (frames x joints
#: on key times) than this samples every time with the kernel, its fit's value on the
#: keys within 1e-6 rad of them: the split between copies and samples costs a sampler on
#: the keys read and the joining (0.2-0.3 ms here). Every other call samples its key times
#: in the kernel, which returns the key there; one that samples only key times is a copy.
MIN_COPIES_TO_SPLIT = 16_384


def _may_fit(frames: int, keys: int, options: dict) -> bool:
    """Whether a one-shot Bezier of `frames` frames over `keys` keys may take the fitted
    curve, whose samples on key times are its fit's, not the keys: asked for, or "auto"
    where the density does not rule it out (fitting.fit_ruled_out)."""
    evaluation = options.get("bezier_evaluation", "auto")
    return evaluation == "fitted" or (evaluation == "auto" and not fit_ruled_out(frames, keys))


def _key_check(shape: tuple, *, float32: bool, cuda: bool, frames: int, options: dict) -> str:
    """The key_check of the plan of a one-shot call of `frames` frames over keys as given of
    `shape` (K, J, ...) (plan_sampling), decided before any Sampler is built (one costs a
    few arrays, and one over keys as given prepares none)."""
    method = options.get("method", "slerp")
    window = window_allowed(float32=float32, handles=options.get("handles", "time"),
                            handle_fraction=float(options.get("handle_fraction", DEFAULT_HANDLE_FRACTION)),
                            bezier_evaluation=options.get("bezier_evaluation", "auto"))
    plan = plan_sampling(method, float32=float32, cuda=cuda, frames=frames, keys=shape[0], joints=shape[1],
                         slerp_form=options.get("slerp_form", "auto"),
                         block=checked_block(options.get("block"), method, cuda=cuda), keys_as_given=True,
                         single_use=True, window_handles=window)
    return plan.key_check


def _sampled_once(keys, key_times, sample_times, options: dict):
    """sample() of device arrays: a Sampler's one call whose checks of the keys, key times
    and sample times are read back once, after the launches they guard (DeviceChecks), so
    that on CUDA the host's set-up runs while the device works."""
    as_given = isinstance(keys, wp.array) and _checks_where_read(keys, sample_times, options)
    sampler = Sampler._unresolved(keys, key_times, keys_as_given=as_given, key_times_later=True, **options)
    checks = sampler._checks
    times = _times_on_device(sample_times, "sample_times", sampler.device, strictly_increasing=False, checks=checks,
                             check=False)
    # the key times' and sample times' checks and the snap: one launch
    snapped = snapped_and_checked(sampler._key_times, times, checks, check_key_times=True)
    plan = sampler.plan(times.shape[0], single_use=True, keys_as_given=as_given)
    out = sampler.sample_device(snapped, plan=plan, snapped=True)
    checks.resolve()
    if sampler._wp_in:
        return out
    return out.numpy().view(sampler.dtype).reshape(times.shape[0], sampler.joint_count, 4)


def _checks_where_read(keys: wp.array, sample_times, options: dict) -> bool:
    """Whether the plan of a one-shot call on the device array `keys` checks them where its
    kernel reads them (_key_check)."""
    if keys.dtype not in (wp.quatf, wp.quatd) or keys.ndim != 2 or keys.shape[0] == 0:
        return False  # the Sampler's messages
    if options.get("method", "slerp") not in METHODS:
        return False  # the Sampler's message
    shape = sample_times.shape if isinstance(sample_times, wp.array) else np.shape(sample_times)
    if len(shape) != 1:
        return False  # the Sampler's message
    return _key_check(keys.shape, float32=keys.dtype is wp.quatf, cuda=keys.device.is_cuda, frames=shape[0],
                      options=options) == "where_read"


def _sampled(sampler: Sampler, snapped: wp.array, plan=None) -> np.ndarray:
    """The sampler's (F, J, 4) samples at times already snapped to its key times, as the
    sampler's one call (a sparse Bezier makes its handles where it samples), or by `plan`."""
    plan = plan or sampler.plan(snapped.shape[0], single_use=True)
    out = sampler.sample_device(snapped.to(sampler.device), plan=plan, snapped=True)  # times snapped on the host
    return out.numpy().view(sampler.dtype).reshape(snapped.shape[0], sampler.joint_count, 4)


def keys_read(key_times, sample_times, method: str) -> np.ndarray:
    """The indices of the keys that sampling `method` at `sample_times` reads.

    Each sample's segment's two keys; only the key itself where the sample lies on a key
    time (after :func:`snap_times`) or outside the key range (a sample there is that key's
    copy); and for "bezier" the neighbours a segment's handles are made from (the keys
    before and after it). Sampling the keys at these indices alone, at their key times,
    gives the same samples for "held", "lerp", "nlerp" and "slerp", bit for bit: no sample
    lies between two of them that are not neighbours. (The Bezier's hemisphere alignment
    along the keys may choose other signs over fewer keys: the same rotations.)

    Parameters
    ----------
    key_times : array_like, shape (K,), strictly increasing
    sample_times : array_like, shape (F,)
    method : {"held", "lerp", "nlerp", "slerp", "bezier"}

    Returns
    -------
    ndarray of int64, shape (R,), sorted: every key a sample reads, R <= K
    """
    check_choice(method, "method", METHODS)
    kt = host_times(key_times, "key_times", strictly_increasing=True)
    return keys_read_snapped(kt, snapped_on_host(kt, host_times(sample_times, "sample_times",
                                                                strictly_increasing=False)), method)


def keys_read_snapped(key_times: np.ndarray, snapped: np.ndarray, method: str) -> np.ndarray:
    """keys_read for float64 key times already checked and sample times already snapped to
    them (snap_times)."""
    return _keys_read(key_times, *_segments(key_times, snapped), method)


def keys_copied(key_times, sample_times) -> np.ndarray | None:
    """Each sample's key where every sample is a copy of one (on a key time after
    :func:`snap_times`, or outside the key range, where the first or last key is held), as
    keys_read counts copies; None where a sample lies between two keys."""
    kt = host_times(key_times, "key_times", strictly_increasing=True)
    at, on_key = _segments(kt, snapped_on_host(kt, host_times(sample_times, "sample_times",
                                                                strictly_increasing=False)))
    return at if on_key.all() else None


def _segments(key_times: np.ndarray, sample_times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each (snapped) sample's segment, the index of its first key (clamped to the keys), and
    whether the sample is that key's copy: on a key time, or outside the key range (where
    the first or last key is held), or not finite."""
    i = np.clip(np.searchsorted(key_times, sample_times, side="right") - 1, 0, key_times.size - 1)
    on_key = (sample_times <= key_times[0]) | (sample_times >= key_times[-1]) | (sample_times == key_times[i])
    return i, on_key | ~np.isfinite(sample_times)


def _keys_read(key_times: np.ndarray, i: np.ndarray, on_key: np.ndarray, method: str) -> np.ndarray:
    """keys_read from the samples' segments and copies (_segments)."""
    last = key_times.size - 1
    read = np.zeros(key_times.size, dtype=bool)
    read[i] = True
    between = i[~on_key]
    read[np.minimum(between + 1, last)] = True
    if method == "bezier":
        read[np.maximum(between - 1, 0)] = True
        read[np.minimum(between + 2, last)] = True
    return np.flatnonzero(read)


def bezier_handles(keys, key_times, *, handles: HandleRule = "time", handle_fraction: float = DEFAULT_HANDLE_FRACTION,
                   device=None):
    """The Bezier's control points: (aligned keys, a, b), each (K, J, 4) for NumPy keys.

    Segment n has control points keys[n], a[n], b[n+1], keys[n+1]; see :class:`Sampler`.
    """
    sampler = Sampler(
        keys, key_times, method="bezier", device=device, handles=handles, handle_fraction=handle_fraction
    )
    return sampler.bezier_control_points()
