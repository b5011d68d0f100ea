"""Value clips written by worker processes while the kernels stream the next chunk.

A huge rig's resample is nearly all USD's own work: a Vt array per time sample and the
crate write of each clip layer, under the GIL. Clip layers are independent, so with
jobs > 1 the main process samples each chunk into a slot of shared memory (files in
/dev/shm where it exists) and a pool of `jobs` spawned processes builds and saves the
layers from there. jobs + 1 slots, each the size of one clip's samples, bound the memory:
the main process waits for a free slot before it samples further.
"""

from __future__ import annotations

import errno
import os
import shutil
import signal
import tempfile
import threading
import time
from collections import deque
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures import TimeoutError as FutureTimeout
from multiprocessing import get_context
from pathlib import Path

import numpy as np
from pxr import Sdf, Tf

from warpquat._cores import cpu_threads

from .errors import OutputError, is_disk_full, tf_reason
from .interrupts import WAIT_SLICE, signals_held
from .tempfiles import make_temp_dir
from .writer import ensure_attribute_specs, set_time_samples


def write_clip(path, prim_path, type_names: dict, times: np.ndarray, values: dict, seam: tuple | None) -> None:
    """One clip layer at `path`: the chunk's samples of the prim's attributes (values:
    name -> (frames, N, C)), plus `seam` = (time, {name: (1, N, C)}), the next chunk's
    first frame, so that USD interpolates across the seam."""
    layer = Sdf.Layer.CreateNew(str(path))
    if layer is None:
        raise OutputError(f"{path}: USD could not create the clip layer")
    prim_path = Sdf.Path(str(prim_path))
    ensure_attribute_specs(layer, prim_path, {n: type_names[n] for n in values})
    with Sdf.ChangeBlock():
        for name, block in values.items():
            attr_path = prim_path.AppendProperty(name)
            set_time_samples(layer, attr_path, str(type_names[name]), times, block)
            if seam is not None:
                set_time_samples(layer, attr_path, str(type_names[name]), np.array([seam[0]]), seam[1][name],
                                 clear=False)
    if not layer.Save():
        raise OutputError(f"{path}: USD could not write the clip layer")


def split_layout(memory: np.ndarray, layout: list) -> tuple[dict, dict]:
    """({name: values}, {name: seam values}) of a ChunkBuffers layout over its memory."""
    values, seam = {}, {}
    for name, is_seam, offset, shape, dtype in layout:
        count = int(np.prod(shape))
        block = np.frombuffer(memory, dtype=dtype, count=count, offset=offset).reshape(shape)
        (seam if is_seam else values)[name] = block
    return values, seam


#: a worker's mappings of the slot files, kept across its tasks: mapped pages stay mapped
_SLOT_MAPS: dict[str, np.memmap] = {}


def _write_from_slot(slot: str, layout: list, path: str, prim_path: str, type_names: dict, times: np.ndarray,
                     seam_time: float | None) -> str:
    """A worker's task: the arrays described by `layout` ((name, is_seam, offset, shape,
    dtype) each) from the slot file, then write_clip."""
    if slot not in _SLOT_MAPS:
        _SLOT_MAPS[slot] = np.memmap(slot, mode="r", dtype=np.uint8)
    values, seam = split_layout(_SLOT_MAPS[slot], layout)
    try:
        write_clip(path, prim_path, type_names, times, values, None if seam_time is None else (seam_time, seam))
    except Tf.ErrorException as exc:  # not picklable: the main process gets it as the OSError it maps
        code = errno.ENOSPC if is_disk_full(exc) else errno.EIO
        raise OSError(code, f"USD could not write the clip layer: {tf_reason(exc)}", path) from None
    return path


def available_cores() -> int:
    """The cores this process may run on (its affinity where the system has one): warpquat's
    default thread count, read once a process."""
    return cpu_threads()


#: where the slots may go, the first with room: memory, then the system's temporary folder
SLOT_FOLDERS: tuple[str | None, ...] = ("/dev/shm", None)


def _free_bytes(folder: Path) -> int:
    return shutil.disk_usage(folder).free


def _slot_files(count: int, size: int) -> tuple[Path, list[str]]:
    """A temporary folder (named after its owner, so that a killed run's slots go at the
    next run: usd_io.tempfiles) holding `count` slot files of `size` bytes, their space
    reserved up front (posix_fallocate: a full tmpfs fails here, not later inside a write
    to the mapping), in the first of SLOT_FOLDERS with room."""
    need = count * size
    tried = []
    for candidate in SLOT_FOLDERS:
        base = Path(candidate or tempfile.gettempdir())
        if not base.is_dir() or not os.access(base, os.W_OK):
            continue
        free = _free_bytes(base)
        if free < need:
            tried.append(f"{base} has {free / 2**20:.0f} MiB free")
            continue
        folder = make_temp_dir(base)
        try:
            paths = []
            for k in range(count):
                paths.append(str(folder / f"slot{k}"))
                with open(paths[-1], "wb") as fh:
                    if hasattr(os, "posix_fallocate"):
                        os.posix_fallocate(fh.fileno(), 0, size)
                    else:
                        fh.truncate(size)
            return folder, paths
        except OSError as exc:
            shutil.rmtree(folder, ignore_errors=True)
            tried.append(f"{base}: {exc.strerror or exc}")
    raise OutputError(f"{count} slots of shared memory for the clip writers need {need / 2**20:.0f} MiB, and "
                      f"{'; '.join(tried) or 'no temporary folder is writable'}; nothing was written (use fewer "
                      "jobs, or jobs=1: no shared memory)")


def _worker_start(parent_pid: int) -> None:
    """Each writer ignores SIGINT (its parent shuts the writers down) and exits once its parent
    has gone: a killed command leaves no writers behind."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)

    def watch():
        while os.getppid() == parent_pid:
            time.sleep(0.25)
        os._exit(1)

    threading.Thread(target=watch, daemon=True).start()


class ChunkBuffers:
    """Where a chunk's samples go: arrays carved one after another from `memory` (a byte
    array), their layout recorded as (name, is_seam, offset, shape, dtype) for a worker.
    new() starts the next chunk at offset 0: the previous chunk's arrays are overwritten."""

    def __init__(self, memory: np.ndarray, name: str = ""):
        self.memory, self.name = memory, name
        self.layout: list[tuple] = []
        self._offset = 0

    def new(self) -> ChunkBuffers:
        self.layout, self._offset = [], 0
        return self

    def array(self, name: str, shape: tuple, dtype, *, seam: bool = False) -> np.ndarray:
        dtype = np.dtype(dtype)
        count = int(np.prod(shape))
        nbytes = count * dtype.itemsize
        if self._offset + nbytes > self.memory.nbytes:
            raise ValueError(f"a chunk of over {self.memory.nbytes} bytes does not fit its buffer")
        view = np.frombuffer(self.memory, dtype=dtype, count=count, offset=self._offset).reshape(shape)
        self.layout.append((name, seam, self._offset, tuple(shape), dtype.str))
        self._offset += -(-nbytes // 64) * 64
        return view


def local_buffers(chunk_bytes: int) -> ChunkBuffers:
    """Buffers in this process's memory, reused chunk after chunk (the serial write)."""
    return ChunkBuffers(np.empty(max(1, int(chunk_bytes)), dtype=np.uint8))


class ClipWriterPool:
    """`jobs` processes writing clip layers; use as a context manager.

    take() waits for a free slot of shared memory (the oldest write to finish where none
    is) and returns its ChunkBuffers, for the kernels to sample a chunk into; submit()
    hands that slot to a worker to write. A worker's error is raised in the main process
    at the next take() or drain(); leaving the block stops the workers and removes the
    slots, whatever happened.

    Starting the workers uses multiprocessing's spawn: a script that writes through a pool
    must guard its entry point with ``if __name__ == "__main__":``.

    Parameters
    ----------
    jobs : int
        Worker processes, at least 2 (one writes in the calling process: write_clip).
    slot_bytes : int
        The largest chunk's samples, seam included, in bytes (ChunkBuffers pads each array
        to 64 bytes).
    progress : callable, optional
        progress(clips_written) after each finished write.
    """

    def __init__(self, jobs: int, slot_bytes: int, *, progress=None):
        if not (isinstance(jobs, int) and jobs >= 2):
            raise ValueError(f"jobs must be an integer of at least 2; got {jobs!r}")
        self.jobs, self.slot_bytes, self.progress = jobs, max(1, int(slot_bytes)), progress
        self.written = 0
        self._folder = None
        self._executor = None
        self._free: list[ChunkBuffers] = []
        self._pending: deque = deque()

    def __enter__(self):
        self._folder, slots = _slot_files(self.jobs + 1, self.slot_bytes)
        try:
            for slot in slots:
                memory = np.memmap(slot, mode="r+", dtype=np.uint8, shape=(self.slot_bytes,))
                self._free.append(ChunkBuffers(memory, slot))
            with signals_held():
                self._executor = ProcessPoolExecutor(self.jobs, mp_context=get_context("spawn"),
                                                     initializer=_worker_start, initargs=(os.getpid(),))
        except BaseException:
            self.__exit__(None, None, None)
            raise
        return self

    def __exit__(self, *exc):
        try:
            if self._executor is not None:
                with signals_held():
                    self._executor.shutdown(wait=True, cancel_futures=True)
        finally:
            self._free.clear()
            self._pending.clear()
            shutil.rmtree(self._folder, ignore_errors=True)
        return False

    def _finish_oldest(self) -> None:
        """Wait for the oldest write: in slices of WAIT_SLICE seconds with the signals held
        over each (usd_io.interrupts: a Future's done() and result() take its Condition),
        delivered between them."""
        future, slot = self._pending[0]
        while True:
            with signals_held():
                try:
                    future.result(timeout=WAIT_SLICE)  # a worker's OutputError (or any error) surfaces here
                    break
                except FutureTimeout:
                    continue
        self._pending.popleft()
        self._free.append(slot)
        self.written += 1
        if self.progress is not None:
            self.progress(self.written)

    def _oldest_done(self) -> bool:
        with signals_held():  # see _finish_oldest
            return self._pending[0][0].done()

    def take(self) -> ChunkBuffers:
        """A free slot's buffers, emptied for the next chunk."""
        while self._pending and self._oldest_done():
            self._finish_oldest()
        if not self._free:
            self._finish_oldest()
        return self._free.pop().new()

    def submit(self, slot: ChunkBuffers, path: Path, prim_path, type_names: dict, times: np.ndarray,
               seam_time: float | None) -> None:
        """Write the clip whose samples `slot` holds (write_clip's values and seam, as the
        slot's layout describes them) in a worker."""
        with signals_held():  # a signal is raised once the write is handed over and recorded
            future = self._executor.submit(_write_from_slot, slot.name, list(slot.layout), str(path),
                                           str(prim_path), dict(type_names), np.asarray(times, dtype=np.float64),
                                           None if seam_time is None else float(seam_time))
            self._pending.append((future, slot))

    def drain(self) -> None:
        """Wait for every submitted write."""
        while self._pending:
            self._finish_oldest()
