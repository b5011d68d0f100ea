"""Kernels that check and prepare a call's inputs: key normalisation, time checks, the
float64 copy of float32 times, and the snap of sample times to key times."""

from typing import Any

import warp as wp

from .._math import is_unit, unit_key, unit_tolerance_of
from .lookup import even_keys_hint, interval_of, quat_at, set_quat_at, snap_tolerance
from .overloads import declare

# forward-only kernels: no adjoints to generate, so the module compiles in about half the time
wp.set_module_options({"enable_backward": False})


@wp.func
def time_is_bad(times: wp.array(dtype=wp.float64), i: int, strictly_increasing: int):
    """Whether times[i] is not finite, or where strictly_increasing not after the one before."""
    t = times[i]
    bad = not wp.isfinite(t)
    if strictly_increasing != 0 and i > 0:
        if not (t > times[i - 1]):
            bad = True
    return bad


@wp.func
def snapped_time(key_times: wp.array(dtype=wp.float64), t: wp.float64):
    """t, or the key time of its interval that it lies within snap_tolerance of (t itself
    outside the key range, and where it is NaN)."""
    last = key_times.shape[0] - 1
    if last >= 1 and t >= key_times[0] and t < key_times[last]:
        i = interval_of(key_times, t, even_keys_hint(key_times, t))
        lo = key_times[i]
        hi = key_times[i + 1]
        if t - lo <= snap_tolerance(lo, hi - lo):
            return lo
        if hi - t <= snap_tolerance(hi, hi - lo):
            return hi
    return t


@wp.kernel
def snap_to_keys(key_times: wp.array(dtype=wp.float64), times: wp.array(dtype=wp.float64),
                 out: wp.array(dtype=wp.float64)):
    """Each time, or the key time of its interval that it lies within snap_tolerance of."""
    f = wp.tid()
    out[f] = snapped_time(key_times, times[f])


@wp.kernel
def check_and_snap(key_times: wp.array(dtype=wp.float64), times: wp.array(dtype=wp.float64), check_key_times: int,
                   out: wp.array(dtype=wp.float64), key_times_bad: wp.array(dtype=wp.int32),
                   times_bad: wp.array(dtype=wp.int32)):
    """A one-shot call's times in one launch, thread i: where check_key_times, key time i
    checked (finite, strictly after the one before: its index to key_times_bad[0]); sample
    time i checked (finite: its index to times_bad[0]) and snapped as snap_to_keys snaps it
    (a launch over key times not yet checked reads no memory outside them)."""
    i = wp.tid()
    if check_key_times != 0 and i < key_times.shape[0]:
        if time_is_bad(key_times, i, 1):
            wp.atomic_min(key_times_bad, 0, i)
    if i < times.shape[0]:
        t = times[i]
        if not wp.isfinite(t):
            wp.atomic_min(times_bad, 0, i)
        out[i] = snapped_time(key_times, t)


@wp.kernel
def normalize_keys(
    keys_in: wp.array2d(dtype=Any),
    rows: wp.array(dtype=wp.int32),
    row_base: int,
    joints_per_thread: int,
    in_place: int,
    keys_out: wp.array2d(dtype=Any),
    first_bad: wp.array(dtype=wp.int32),
):
    """Unit keys out: key (r, j) of keys_out is key (r, j) of keys_in, thread (r - row_base,
    c) taking joints c * joints_per_thread up to the next, made unit as _math.unit_key makes
    it at its precision's tolerance (unit_tolerance_of): as stored where it is unit to that
    precision (as USD's Get hands back a stored key), else normalised in float64. With
    in_place 1 (keys_out is keys_in) a key unit as stored is not written again. The
    smallest flat index (k, j) of a NaN, inf or (near) zero key goes to first_bad, k the
    caller's index of row r, rows[r] (r where rows is empty); its entry out is then no unit
    key: the caller raises."""
    i, c = wp.tid()
    r = i + row_base
    k = r
    if rows.shape[0] > 0:
        k = rows[r]
    joints = keys_in.shape[1]
    j = c * joints_per_thread
    j_end = wp.min(joints, j + joints_per_thread)
    while j < j_end:  # a while loop: Warp's range loop costs a few instructions an iteration
        q = quat_at(keys_in, r, j)
        write = in_place == 0
        if not write:
            write = not is_unit(q, unit_tolerance_of(q))
        if write:
            q, bad = unit_key(q, unit_tolerance_of(q))
            set_quat_at(keys_out, r, j, q)  # garbage where bad: the caller raises
            if bad:
                wp.atomic_min(first_bad, 0, k * joints + j)
        j += 1


@wp.kernel
def flag_not_unit(components: wp.array(dtype=Any), flags: wp.array(dtype=wp.uint8)):
    """flags[i] 1 where key i (components 4i to 4i + 3, x y z w) is not unit as stored
    (_math.is_unit: unit_key would rewrite it, or it is bad), else 0. A thread a key over
    flat arrays with no store under a branch: on the CPU LLVM vectorises the launch's loop
    (about 0.25 ns a key on the development machine, against 1-1.6 ns for normalize_keys,
    whose 2-D quaternion arrays and conditional stores it leaves scalar)."""
    i = wp.tid()
    q = wp.quaternion(components[4 * i], components[4 * i + 1], components[4 * i + 2], components[4 * i + 3])
    flags[i] = wp.where(is_unit(q, unit_tolerance_of(q)), wp.uint8(0), wp.uint8(1))


@wp.kernel
def normalize_listed(
    keys: wp.array(dtype=Any),
    listed: wp.array(dtype=wp.int32),
    rows: wp.array(dtype=wp.int32),
    joints: int,
    first_bad: wp.array(dtype=wp.int32),
):
    """normalize_keys in place of the keys listed (flat indices r * joints + j into keys, a
    (R, joints) array's flat view) by flag_not_unit: each made unit (_math.unit_key); the
    smallest flat index k * joints + j of a bad one goes to first_bad, k being rows[r] (r
    where rows is empty)."""
    n = wp.tid()
    f = listed[n]
    r = f // joints
    j = f - r * joints
    k = r
    if rows.shape[0] > 0:
        k = rows[r]
    q, bad = unit_key(keys[f], unit_tolerance_of(keys[f]))
    keys[f] = q  # garbage where bad: the caller raises
    if bad:
        wp.atomic_min(first_bad, 0, k * joints + j)


@wp.kernel
def check_times(times: wp.array(dtype=wp.float64), strictly_increasing: int, first_bad: wp.array(dtype=wp.int32)):
    i = wp.tid()
    if time_is_bad(times, i, strictly_increasing):
        wp.atomic_min(first_bad, 0, i)


@wp.kernel
def to_float64(src: wp.array(dtype=Any), dst: wp.array(dtype=wp.float64)):
    i = wp.tid()
    dst[i] = wp.float64(src[i])


def _declare_overloads():
    f64 = wp.array(dtype=wp.float64)
    for s, q in ((wp.float32, wp.quatf), (wp.float64, wp.quatd)):
        declare(normalize_keys, q, [wp.array2d(dtype=q), wp.array(dtype=wp.int32), int, int, int, wp.array2d(dtype=q),
                                     wp.array(dtype=wp.int32)])
        declare(to_float64, s, [wp.array(dtype=s), f64])
        declare(flag_not_unit, q, [wp.array(dtype=s), wp.array(dtype=wp.uint8)])
        declare(normalize_listed, q, [wp.array(dtype=q), wp.array(dtype=wp.int32), wp.array(dtype=wp.int32), int,
                                      wp.array(dtype=wp.int32)])


_declare_overloads()
