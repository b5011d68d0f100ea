"""Host helpers shared by the public API: devices, dtypes, validation of NumPy input."""

from __future__ import annotations

import functools
import os
import queue
import threading
from typing import NamedTuple

import numpy as np
import warp as wp

from ._kernels import lazy
from ._kernels import prepare as prep_k
from ._kernels.overloads import overload

#: below this many samples a CPU launch is not split over threads
_MIN_SAMPLES_PER_THREAD = 65_536
#: the same for the set-up kernels a key at a time: the Bezier handles and the arc tables
#: (60-120 ns a key), and the keys' check and normalisation in one pass (normalize_keys,
#: 7 ns a key then; on the CPU now only for keys that are not contiguous, or too many for
#: the vectorised two passes' int32 indices, _normalize_flagged). A thread pays for
#: its dispatch (0.1-0.2 ms on the 2-core development VM, where two threads give 1.6x) from
#: about 1 ms of work: measured, the split lost below 10,000 keys for the first and below
#: 240,000 for the second
_MIN_KEYS_PER_THREAD = 8_192
_MIN_NORMALIZED_KEYS_PER_THREAD = 200_000

QUAT_OF = {np.dtype(np.float32): wp.quatf, np.dtype(np.float64): wp.quatd}
VEC3_OF = {np.dtype(np.float32): wp.vec3f, np.dtype(np.float64): wp.vec3d}
SCALAR_OF = {np.dtype(np.float32): wp.float32, np.dtype(np.float64): wp.float64}
NP_OF_QUAT = {wp.quatf: np.dtype(np.float32), wp.quatd: np.dtype(np.float64)}


def resolve_device(device=None) -> wp.Device:
    """``None`` or ``"auto"``: CUDA when available, else CPU; otherwise Warp's own name."""
    if device is None or device == "auto":
        return wp.get_device("cuda" if wp.is_cuda_available() else "cpu")
    if isinstance(device, wp.Device):
        return device
    available = f"available: auto, {', '.join(d.alias for d in wp.get_devices())}"
    # with no CUDA driver, Warp's own lookup of a CUDA name prints its driver errors first
    if isinstance(device, str) and device.startswith("cuda") and not wp.is_cuda_available():
        raise ValueError(f"device {device!r} is not on this machine (Warp found no CUDA driver); {available}")
    try:
        return wp.get_device(device)
    except Exception as exc:  # Warp raises plain RuntimeError/ValueError variants
        raise ValueError(f"unknown device {device!r}; {available}") from exc


def float_array(value, name: str) -> np.ndarray:
    """``value`` as a float32 array if it is one, else as float64 (lists, ints, float16)."""
    try:
        arr = np.asarray(value)
    except Exception as exc:
        raise TypeError(f"{name} must be array_like of numbers; got {type(value).__name__}") from exc
    if arr.dtype == np.float32:
        return arr
    if not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
        raise TypeError(f"{name} must hold real numbers; got dtype {arr.dtype}")
    return arr.astype(np.float64)


def check_quat_shape(arr: np.ndarray, name: str, layout: str) -> None:
    if arr.ndim < 1 or arr.shape[-1] != 4:
        raise ValueError(f"{name} must have shape {layout} with (x, y, z, w) last; got shape {arr.shape}")


def check_times(times: np.ndarray, name: str, *, strictly_increasing: bool, offset: int = 0) -> None:
    """Finite entries, and strictly increasing ones where asked; messages name the index
    (`offset` is the index of times[0] when times is a slice of a longer array)."""
    bad = np.flatnonzero(~np.isfinite(times))
    if bad.size:
        i = int(bad[0])
        raise ValueError(f"{name}[{i + offset}] must be finite; got {times[i]}")
    if strictly_increasing and times.size > 1:
        steps = np.flatnonzero(np.diff(times) <= 0)
        if steps.size:
            i = int(steps[0]) + 1
            n = i + offset
            raise ValueError(
                f"{name} must be strictly increasing; got {name}[{n}] = {times[i]} "
                f"after {name}[{n - 1}] = {times[i - 1]}"
            )


def describe_bad_key(name: str, index: tuple[int, ...], value, *, nonfinite: bool) -> str:
    where = ", ".join(str(i) for i in index)
    got = "(" + ", ".join(f"{float(c):.6g}" for c in value) + ")"
    if nonfinite:
        return f"{name}[{where}] must be a finite quaternion (x, y, z, w); got {got}"
    return f"{name}[{where}] must be a non-zero quaternion (x, y, z, w); got {got}"


class _Workers:
    """Daemon threads that run the parts of a call in parallel (Warp's CPU launches release
    the GIL). Work goes to them through a SimpleQueue and each part reports on a plain lock
    of its own, which the caller acquires: the caller waits on no Condition (a Future's),
    so an exception a signal handler raises in it (Ctrl-C, the command line's SIGTERM) can
    leave no lock held that a worker needs next, and no worker is joined at exit. A forked
    child starts its own workers (it inherits none of the parent's threads)."""

    def __init__(self):
        self._reset()
        if hasattr(os, "register_at_fork"):  # a forked child has none of its parent's threads
            os.register_at_fork(after_in_child=self._reset)

    def _reset(self) -> None:
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._started = 0
        self._starting = threading.Lock()

    def _serve(self) -> None:
        while True:
            call, done, errors = self._queue.get()
            try:
                call()
            except BaseException as exc:  # handed to the caller, which raises it
                errors.append(exc)
            finally:
                done.release()

    def run(self, calls: list) -> None:
        """Run every call of `calls` (no arguments), the first on this thread and the others
        on workers; return once all have, or raise the first error, this thread's first."""
        rest = calls[1:]
        with self._starting:
            while self._started < len(rest):
                threading.Thread(target=self._serve, name=f"warpquat-{self._started}", daemon=True).start()
                self._started += 1
        errors: list[BaseException] = []
        finished = []
        for call in rest:
            done = threading.Lock()
            done.acquire()
            finished.append(done)
            self._queue.put((call, done, errors))
        try:
            calls[0]()
        finally:  # the others finish first, even where this one failed
            for done in finished:
                done.acquire()
        if errors:
            raise errors[0]


_WORKERS = _Workers()


def _load_first(kernel, device) -> None:
    """Load `kernel`'s Warp module on `device` here, before a call splits its launches over
    threads: Warp's module load takes no lock, so the first launches of a module on several
    threads at once would each compile it (a cold cache's first call compiled its module
    once a thread, in parallel). About 4 us where it is loaded already."""
    wp.load_module(kernel.module, device)


def _in_parallel(calls: list) -> None:
    """Every call of `calls` (no arguments) at once, on this thread and the workers' (_Workers)."""
    _WORKERS.run(calls)


def _to_device(arr: np.ndarray, dtype, device) -> wp.array:
    """A contiguous array of our own on `device`: aliased, not copied, on the CPU."""
    return wp.array(arr, dtype=dtype, device=device, copy=not device.is_cpu)


def new_array(shape, dtype, device) -> wp.array:
    """wp.empty(shape, dtype, device), but on the CPU in NumPy's memory (wrapped, not copied):
    NumPy asks Linux for transparent huge pages on large allocations, so a fresh array's
    first writes fault once every 2 MB rather than every 4 KB page (a new 164 MB output
    written by a kernel: 134 against 35 ms on the development machine)."""
    device = wp.get_device(device)
    if not device.is_cpu:
        return wp.empty(shape, dtype=dtype, device=device)
    shape = (shape,) if isinstance(shape, int) else tuple(shape)
    scalar = getattr(dtype, "_wp_scalar_type_", dtype)
    host = np.empty(shape + tuple(getattr(dtype, "_shape_", ())), dtype=wp.dtype_to_numpy(scalar))
    return wp.array(host, dtype=dtype, shape=shape, device=device, copy=False)


def new_array_like(arr: wp.array) -> wp.array:
    return new_array(arr.shape, arr.dtype, arr.device)


def _in_parts(run, count: int, parts: int, *, load=None) -> None:
    """run(lo, hi) over `parts` contiguous ranges of range(count), in parallel (_in_parallel:
    Warp's CPU launches release the GIL); one call run(0, count) where parts <= 1. `load`:
    (kernel, device), the kernel run launches, whose module is loaded first (_load_first)."""
    if parts <= 1:
        run(0, count)
        return
    if load is not None:
        _load_first(*load)
    bounds = np.linspace(0, count, parts + 1).astype(int)
    _in_parallel([functools.partial(run, lo, hi) for lo, hi in zip(bounds[:-1], bounds[1:])])


def _over_frame_ranges(launch, frames: int, width: int, threads: int, *arrays, load=None) -> None:
    """launch(*slices) over `threads` frame ranges in parallel (_in_parts, `load` as there);
    a single call on the whole arrays when the work is small or threads is 1."""
    parts = min(threads, max(1, frames * width // _MIN_SAMPLES_PER_THREAD), frames)
    if parts <= 1:
        launch(*arrays)
        return
    _in_parts(lambda lo, hi: launch(*(a[lo:hi] for a in arrays)), frames, parts, load=load)


class KeysToNormalize(NamedTuple):
    """Keys whose check and normalisation into `out` are still to launch (normalize_into),
    or to be made by a kernel that makes them unit where it reads them for tables of its
    own (the slerp arc tables' builder); `first_bad` is the check's DeviceChecks slot."""

    keys: wp.array
    out: wp.array
    first_bad: wp.array


def keys_to_normalize(keys: wp.array, checks: DeviceChecks) -> KeysToNormalize:
    """The keys' output array and their check's slot in `checks`, which raises naming the
    first NaN, inf or (near) zero key, by its index in `keys` (key, joint)."""
    joints = keys.shape[1]
    return KeysToNormalize(keys, new_array(keys.shape, keys.dtype, keys.device),
                           checks.slot(lambda flat: raise_bad_key(keys, divmod(flat, joints))))


def normalize_into(pending: KeysToNormalize, *, threads: int = 1) -> wp.array:
    """Launch the keys' check and normalisation (prep_k.normalize_keys); their output."""
    _normalize(pending.keys, pending.out, threads=threads, first_bad=pending.first_bad)
    return pending.out


def normalized_keys(keys: wp.array, *, threads: int = 1, checks: DeviceChecks | None = None) -> wp.array:
    """Unit keys (prep_k.normalize_keys), checked: a new (K, J) array of `keys`, on their
    device; a key already unit to its precision (_math.unit_tolerance_of) as stored, the
    others normalised. On the CPU a thread takes whole rows and the rows are split over up
    to `threads` threads; on CUDA a thread a key.

    Raises ValueError naming the first NaN, inf or (near) zero key, by its index in `keys`
    (key, joint): here, or where `checks` is given, when it is resolved (the keys out are
    then not unit until it has passed).
    """
    own = checks is None
    if own:
        checks = DeviceChecks(keys.device)
    out = normalize_into(keys_to_normalize(keys, checks), threads=threads)
    if own:
        checks.resolve()
    return out


def normalized_rows(keys: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """normalized_keys of the host keys (K, J, 4) at rows `rows` (a row may repeat), on the
    CPU: a new (R, J, 4) array, NumPy's copy of the rows normalised in place, where a key
    unit as stored (nearly all) is read and not written again (a kernel's copy costs about
    twice NumPy's); the check is the two vectorised passes of _normalize_flagged.

    Raises ValueError naming the first NaN, inf or (near) zero key read in (key, joint)
    order, by its index in `keys`.
    """
    out = np.take(keys, rows, axis=0)
    if not out.size:
        return out
    cpu = wp.get_device("cpu")
    checks = DeviceChecks(cpu)

    def first_bad() -> wp.array:  # a check's slot, taken where a key is not unit as stored
        return checks.slot(lambda flat: raise_bad_key(_to_device(np.ascontiguousarray(keys), QUAT_OF[keys.dtype], cpu),
                                                      divmod(flat, keys.shape[1])))

    _normalize_flagged(out.ctypes.data, QUAT_OF[out.dtype], out.shape[0], out.shape[1], rows=rows,
                       first_bad=first_bad)
    checks.resolve()
    return out


def _normalize(keys: wp.array, out: wp.array, *, rows: np.ndarray | None = None, threads: int,
               first_bad: wp.array) -> None:
    """Launch prep_k.normalize_keys of `keys` into `out` (in place where they are the same
    array), split over up to `threads` threads on the CPU; the flat index k * J + j of the
    first bad key (key, joint) in that order goes to first_bad[0] (a DeviceChecks slot), the
    key being rows[r] for keys' row r where `rows` is given."""
    row_count, joints = keys.shape
    if row_count == 0 or joints == 0:
        return
    d = keys.device
    if d.is_cpu and keys.is_contiguous and out.is_contiguous and row_count * joints < 2**31:
        if out.ptr != keys.ptr:
            wp.copy(out, keys)
        _normalize_flagged(out.ptr, out.dtype, row_count, joints, rows=rows, first_bad=lambda: first_bad)
        return
    kernel = overload(prep_k.normalize_keys, keys.dtype)
    per_thread = 1 if d.is_cuda else joints
    in_place = int(out.ptr == keys.ptr)
    picked = None if rows is None else wp.array(rows, dtype=wp.int32, device=d)  # None: an empty array

    def launch(lo: int, hi: int) -> None:
        wp.launch(kernel, dim=(hi - lo, joints // per_thread),
                  inputs=[keys, picked, lo, per_thread, in_place, out, first_bad], device=d)

    parts = 1 if d.is_cuda else min(threads, row_count * joints // _MIN_NORMALIZED_KEYS_PER_THREAD, row_count)
    _in_parts(launch, row_count, parts, load=(kernel, d))


#: keys a CPU launch of prep_k.flag_not_unit takes at most: its flags' buffer, and its
#: flat index (4 components a key) within int32
_FLAGGED_KEYS_PER_LAUNCH = 1 << 24


def _normalize_flagged(ptr: int, dtype, row_count: int, joints: int, *, rows: np.ndarray | None,
                       first_bad) -> None:
    """_normalize in place of contiguous CPU keys (R, J) of quaternion type `dtype` at address
    `ptr`, in two passes: prep_k.flag_not_unit marks the keys not unit as stored (one
    vectorised pass: nearly all keys are unit as stored), then prep_k.normalize_listed makes
    those unit and records the first bad one, as normalize_keys does: the same bits, 4-6x
    faster over unit keys. `first_bad()` gives the check's slot, asked for where a key is
    listed."""
    d = wp.get_device("cpu")
    count = row_count * joints
    flat = wp.array(ptr=ptr, dtype=dtype._wp_scalar_type_, shape=(4 * count,), device=d)
    flags = np.empty(min(count, _FLAGGED_KEYS_PER_LAUNCH), dtype=np.uint8)
    flags_wp = wp.array(flags, dtype=wp.uint8, device=d, copy=False)
    flat_keys = picked = slot = None  # made where a key is listed (picked None: an empty array)
    for lo in range(0, count, flags.size):
        hi = min(count, lo + flags.size)
        part = flat if hi - lo == count else flat[4 * lo:4 * hi]
        wp.launch(overload(prep_k.flag_not_unit, dtype), dim=hi - lo, inputs=[part, flags_wp], device=d)
        if not flags[:hi - lo].any():
            continue
        listed = np.flatnonzero(flags[:hi - lo]).astype(np.int32) + np.int32(lo)
        if flat_keys is None:
            flat_keys = wp.array(ptr=ptr, dtype=dtype, shape=(count,), device=d)
            picked = None if rows is None else wp.array(rows, dtype=wp.int32, device=d)
            slot = first_bad()
        wp.launch(overload(prep_k.normalize_listed, dtype), dim=listed.size, device=d,
                  inputs=[flat_keys, wp.array(listed, dtype=wp.int32, device=d), picked, joints, slot])


def view_at(owner: wp.array, offset: int, shape: tuple, dtype) -> wp.array:
    """An array of `shape` and `dtype` over the memory of the contiguous `owner` from byte
    `offset`, which keeps `owner` alive (a third of a slice's cost, and any shape)."""
    view = wp.array(ptr=int(owner.ptr) + offset, dtype=dtype, shape=shape, device=owner.device)
    view._ref = owner
    return view


class DeviceChecks:
    """Checks of a call's inputs launched on one device, read back together: one
    synchronisation for all of them, after whatever the caller launches meanwhile (a
    kernel over unchecked keys or times reads no memory outside its arrays; what it
    writes is thrown away where a check fails).

    Each check's kernel writes the smallest bad index it finds into its slot (int32's
    largest where it finds none); :meth:`resolve` reads the slots and calls the `raise_for`
    of the first check, in the order they were taken, that found one.
    """

    #: a slot's value where its check found nothing
    NONE = int(np.iinfo(np.int32).max)
    #: slots a set holds (a call checks its keys, key times and sample times)
    CAPACITY = 4

    def __init__(self, device: wp.Device):
        self.device = device
        self._slots = None
        self._checks = []  # (raise_for, its slot's index, or None for an error found on the host)
        self._taken = 0

    def slot(self, raise_for, *, two_d: bool = False) -> wp.array:
        """A one-entry int32 array on the device for a check's smallest bad index, (1,) or
        where two_d (1, 1); raise_for(index) raises its error when resolve finds one there."""
        if self._taken == self.CAPACITY:
            raise RuntimeError(f"a DeviceChecks holds {self.CAPACITY} checks")
        if self._slots is None:  # one fill for every slot (on the CPU NumPy's, a launch less)
            if self.device.is_cpu:
                self._slots = _to_device(np.full(self.CAPACITY, self.NONE, dtype=np.int32), wp.int32, self.device)
            else:
                self._slots = wp.full(self.CAPACITY, self.NONE, dtype=wp.int32, device=self.device)
        n = self._taken
        self._taken += 1
        self._checks.append((raise_for, n))
        # a view from the slot's address: a third of the cost of slicing (and of a reshape)
        return view_at(self._slots, 4 * n, (1, 1) if two_d else (1,), wp.int32)

    def failed(self, error: Exception) -> None:
        """A check made on the host that found `error`: raised by resolve in its turn, so
        that the first bad argument is named whichever check found it."""
        def raise_for(_index: int) -> None:
            raise error

        self._checks.append((raise_for, None))

    def resolve(self) -> None:
        """Wait for the checks (one readback), raise the first failed check's error; the
        set is then empty."""
        checks, slots = self._checks, self._slots
        self._checks, self._slots, self._taken = [], None, 0
        found = slots.numpy() if slots is not None else ()
        for raise_for, n in checks:
            if n is None or found[n] != self.NONE:
                raise_for(-1 if n is None else int(found[n]))


def raise_bad_key(keys: wp.array, index: tuple[int, int]) -> None:
    """Raise ValueError naming the bad key keys[index] (key, joint) and its value."""
    k, j = index
    value = keys[k : k + 1, j : j + 1].numpy().reshape(4)
    nonfinite = not np.isfinite(value).all()
    raise ValueError(describe_bad_key("keys", (k, j), value, nonfinite=nonfinite) + " (index: key, joint)")


def _snapped(key_times: wp.array, sample_times: wp.array) -> wp.array:
    """A copy of float64 `sample_times` with the times within a float drift of a key time
    set to that key time (prep_k.snap_to_keys), on their device."""
    out = wp.empty_like(sample_times)
    if sample_times.shape[0]:
        wp.launch(prep_k.snap_to_keys, dim=sample_times.shape, inputs=[key_times, sample_times, out],
                  device=sample_times.device)
    return out


#: the snap's tolerance, as prep_k.snap_to_keys takes it (lookup.snap_tolerance): a time within
#: SNAP_TIME_RELATIVE |key time|, at least SNAP_INTERVAL_MIN and at most SNAP_INTERVAL_MAX of
#: its interval, of a key time counts as that key time
SNAP_TIME_RELATIVE, SNAP_INTERVAL_MIN, SNAP_INTERVAL_MAX = 2.0**-22, 1.0e-6, 1.0e-3


def snapped_on_host(key_times: np.ndarray, sample_times: np.ndarray) -> np.ndarray:
    """prep_k.snap_to_keys' result, bit for bit, for float64 host arrays already checked
    (key_times strictly increasing, sample_times finite): a new array. NumPy's few passes
    cost less than a Warp launch and its arrays, most where a call finds its caches cold
    (0.19-0.28 against 0.56-0.78 ms for 600 times over 3,000 keys after 64 MB of other reads)."""
    out = sample_times.copy()
    last = key_times.size - 1
    if last < 1 or out.size == 0:
        return out
    i = np.searchsorted(key_times, out, side="right") - 1
    inside = np.flatnonzero((i >= 0) & (i < last))  # key_times[0] <= t < key_times[last]
    i, t = i[inside], out[inside]
    lo, hi = key_times[i], key_times[i + 1]
    interval = hi - lo
    low, high = SNAP_INTERVAL_MIN * interval, SNAP_INTERVAL_MAX * interval
    to_lo = t - lo <= np.minimum(np.maximum(SNAP_TIME_RELATIVE * np.abs(lo), low), high)
    to_hi = hi - t <= np.minimum(np.maximum(SNAP_TIME_RELATIVE * np.abs(hi), low), high)
    out[inside] = np.where(to_lo, lo, np.where(to_hi, hi, t))
    return out


def snap_times(sample_times, key_times) -> np.ndarray:
    """`sample_times` with each time that lies within a float drift of a key time set to it.

    Exporters write key times with float drift (1.0000000521540642 * k for a 60 fps clip
    baked through float32 seconds), so a sample meant to land on a key falls a hair before
    it, and "held" would give the previous key. Every sampling entry point applies this
    rule: a time within max(2**-22 |key time|, 1e-6 of the interval), capped at 1e-3 of the
    interval, of a key time counts as that key time.

    Parameters
    ----------
    sample_times : array_like, shape (F,)
    key_times : array_like, shape (K,), strictly increasing

    Returns
    -------
    ndarray, shape (F,), float64
    """
    kt = host_times(key_times, "key_times", strictly_increasing=True)
    return snapped_on_host(kt, host_times(sample_times, "sample_times", strictly_increasing=False))


def check_choice(value, name: str, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise ValueError(f"{name} must be one of {', '.join(choices)}; got {value!r}")


def host_times(times, name: str, *, strictly_increasing: bool, checks: DeviceChecks | None = None) -> np.ndarray:
    """float64 times as a one-dimensional NumPy array, validated (finite; strictly
    increasing where asked): a bad value raised here, or where `checks` is given when it is
    resolved, in its turn (DeviceChecks.failed)."""
    arr = float_array(times, name).astype(np.float64)
    if arr.ndim != 1:
        raise ValueError(f"{name} must be one-dimensional; got shape {arr.shape}")
    try:
        check_times(arr, name, strictly_increasing=strictly_increasing)
    except ValueError as error:
        if checks is None:
            raise
        checks.failed(error)  # raised in its turn, after a bad argument before it
    return arr


def _times_on_device(times, name: str, device, *, strictly_increasing: bool, checks: DeviceChecks | None = None,
                     check: bool = True) -> wp.array:
    """float64 times on `device`, validated (finite; strictly increasing where asked): a
    wp.array's check on its device, host times' on the host; raised here, or where `checks`
    is given when it is resolved. `check` False: their shape and type alone (a wp.array's
    values checked by a launch of the caller's, snapped_and_checked)."""
    if isinstance(times, wp.array):
        if times.ndim != 1:
            raise ValueError(f"{name} must be one-dimensional; got shape {times.shape}")
        if times.device != device:
            raise ValueError(f"{name} is on {times.device}, the keys are on {device}")
        if times.dtype not in (wp.float32, wp.float64):
            raise TypeError(f"{name} must be float32 or float64; got {times.dtype.__name__}")
        t64 = times
        if times.dtype != wp.float64:
            t64 = wp.empty(times.shape, dtype=wp.float64, device=device)
            wp.launch(prep_k.to_float64, dim=times.shape, inputs=[times, t64], device=device)
        if t64.shape[0] and check:
            own = checks is None
            if own:
                checks = DeviceChecks(device)
            slot = checks.slot(_times_raiser(t64, name, strictly_increasing))
            wp.launch(prep_k.check_times, dim=t64.shape, inputs=[t64, int(strictly_increasing), slot], device=device)
            if own:
                checks.resolve()
        return t64
    return wp.array(host_times(times, name, strictly_increasing=strictly_increasing, checks=checks),
                    dtype=wp.float64, device=device)


def _times_raiser(t64: wp.array, name: str, strictly_increasing: bool):
    """The raise_for of a device check of float64 times `t64` (prep_k.check_times'): the
    message check_times gives for the bad entry found and the one before it."""
    def raise_for(i: int) -> None:
        start = max(i - 1, 0)
        window = t64[start : i + 1].numpy()
        check_times(window, name, strictly_increasing=strictly_increasing, offset=start)
        raise ValueError(f"{name}[{i}] is invalid")  # not reached: the check above raises

    return raise_for


def snapped_and_checked(key_times: wp.array, sample_times: wp.array, checks: DeviceChecks, *,
                        check_key_times: bool) -> wp.array:
    """A one-shot call's float64 times in one launch (prep_k.check_and_snap): the sample
    times snapped to the key times as _snapped snaps them, and checked (finite), and where
    `check_key_times` the key times checked too (strictly increasing), their checks'
    slots taken in `checks`, the key times' first."""
    d = sample_times.device
    key_slot = checks.slot(_times_raiser(key_times, "key_times", True)) if check_key_times else None
    time_slot = checks.slot(_times_raiser(sample_times, "sample_times", False))
    out = wp.empty_like(sample_times)
    threads = max(key_times.shape[0] if check_key_times else 0, sample_times.shape[0])
    if threads:
        wp.launch(prep_k.check_and_snap, dim=threads, device=d,
                  inputs=[key_times, sample_times, int(check_key_times), out,
                          time_slot if key_slot is None else key_slot, time_slot])
    return out


_bezier_k = lazy("bezier")


def align_hemispheres(keys: wp.array, aligned: wp.array, *, by_scan: bool) -> None:
    """Each joint's keys (K, J) into `aligned`, each flipped into the hemisphere of the aligned
    key before it. By a walk along the keys, every joint's in one thread row by row
    (_bezier_k.align_hemispheres: the CPU's, whose threads take slices of joints), or
    `by_scan`, as a scan in chunks of KEYS_PER_ALIGN_CHUNK keys (CUDA's: a thread a joint
    walks K / KEYS_PER_ALIGN_CHUNK chunks, not K keys, and the chunks' two passes run a
    thread a chunk and joint); the same bits."""
    q = keys.dtype
    if not by_scan:
        wp.launch(overload(_bezier_k.align_hemispheres, q), dim=1, inputs=[keys, aligned], device=keys.device)
        return
    per_chunk = _bezier_k.KEYS_PER_ALIGN_CHUNK
    dim = (-(-keys.shape[0] // per_chunk), keys.shape[1])
    signs = wp.empty(dim, dtype=wp.int32, device=keys.device)
    wp.launch(overload(_bezier_k.align_chunk_signs, q), dim=dim, inputs=[keys, per_chunk, signs], device=keys.device)
    wp.launch(_bezier_k.align_chunk_prefix, dim=dim[1], inputs=[signs], device=keys.device)
    wp.launch(overload(_bezier_k.align_from_signs, q), dim=dim, inputs=[keys, per_chunk, signs, aligned],
              device=keys.device)
