"""What made an output: recorded in its root layer, so that a rerun knows whether it is current.

The stamp sits in the root layer's customLayerData under ``warpquat``: the warpquat
version, the options that change the result (fps, method, prim, clip frames) and the
input file's digest (XXH3-128, hex: about 60 ms less than a SHA-256 for a 56 MB input,
most of a retiming down's own time), size and modification time. An output is up to date
for an input and options when its stamp has the same version and options and the input
has the same digest; where the input's size and modification time (in nanoseconds) both
match the stamp's, the digest is taken as matching without reading the input again. A
stamp written before the digest was XXH3 (its input_sha256) is checked by SHA-256.
"""

from __future__ import annotations

import hashlib
import os
import threading
from collections.abc import Callable
from concurrent.futures import Future
from pathlib import Path

from pxr import Sdf, Tf

STAMP_KEY = "warpquat"
#: the options that change an output's content (the device does not, beyond float rounding)
STAMPED_OPTIONS = ("fps", "method", "prim", "clip_frames")


#: the stamp's key for its input's digest (XXH3-128, hex)
DIGEST_KEY = "input_xxh3_128"


def file_digest(path, algorithm: str = "xxh3_128") -> str:
    """The file's digest, hex: XXH3-128 (the stamp's), or "sha256" (stamps written before)."""
    if algorithm == "sha256":
        digest = hashlib.sha256()
    else:
        import xxhash

        digest = xxhash.xxh3_128()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


#: inputs smaller than this are not hashed ahead of their stamp (prefetch_digest)
PREFETCH_MIN_BYTES = 1 << 20
#: digests begun ahead of their stamp (prefetch_digest): (real path, size, mtime ns) -> Future
_PREFETCHED: dict[tuple, Future] = {}


def _digest_key(path, stat: os.stat_result | None = None) -> tuple:
    stat = stat or os.stat(path)
    return os.path.realpath(path), stat.st_size, stat.st_mtime_ns


def prefetch_digest(path) -> None:
    """Begin file_digest(path) on a thread of its own, so that a stamp made later
    (make_stamp) waits for it rather than reading the whole input again then: xxhash
    releases the GIL over large blocks, so on a machine with a core to spare the digest
    costs nothing beside the read (the command line begins it before it reads the input).
    A daemon thread: a command that fails first does not wait for it at exit. An input
    under PREFETCH_MIN_BYTES is hashed where the stamp is made instead (0.1 ms a MiB; a
    thread's start costs about 0.3 ms)."""
    try:
        key = _digest_key(path)
    except OSError:
        return  # the reader names what is wrong with the input
    if key in _PREFETCHED or key[1] < PREFETCH_MIN_BYTES:
        return
    future: Future = Future()

    def run():
        try:
            future.set_result(file_digest(path))
        except BaseException as exc:  # handed to the stamp, which raises it
            future.set_exception(exc)

    _PREFETCHED[key] = future
    threading.Thread(target=run, name="warpquat-digest", daemon=True).start()


def forget_prefetched() -> None:
    """Drop the digests begun (prefetch_digest) that no stamp took: a command that failed."""
    _PREFETCHED.clear()


def _input_digest(path, stat: os.stat_result) -> str:
    """file_digest(path), from prefetch_digest where one was begun for this content (`stat`,
    the file's as the stamp records it)."""
    future = _PREFETCHED.pop(_digest_key(path, stat), None)
    return future.result() if future is not None else file_digest(path)


def stamped_options(options: dict) -> dict:
    """The options that change the result, as USD dictionary values (strings and floats)."""
    if options.get("command") == "reduce":
        return {"command": "reduce", "max_error": str(options.get("max_error") or ""),
                "shell": str(options.get("shell") or ""), "max_angle": str(options.get("max_angle") or ""),
                "prim": str(options.get("prim") or "")}
    return {
        "fps": float(options["fps"]),
        "method": str(options.get("method", "slerp")),
        "prim": str(options.get("prim") or ""),
        "clip_frames": str(options.get("clip_frames", "auto")),
    }


def make_stamp(input_path, options: dict) -> dict:
    """The stamp for an output made from `input_path` with `options` (fps, method, ...)."""
    return begin_stamp(input_path, options)()


def begin_stamp(input_path, options: dict) -> Callable[[], dict]:
    """make_stamp in two steps: the input's size and modification time now, and a function
    that returns the stamp, waiting for the input's digest (prefetch_digest) where it is
    called: at the write, so that the digest runs beside the read and the samples, not
    ahead of them."""
    from warpquat import __version__

    stat = Path(input_path).stat()

    def finish() -> dict:
        return {
            "version": __version__,
            DIGEST_KEY: _input_digest(input_path, stat),
            "input_size": str(stat.st_size),  # strings: USD dictionaries hold ints of 32 bits or 64
            "input_mtime_ns": str(stat.st_mtime_ns),
            "options": stamped_options(options),
        }

    return finish


def read_stamp(output_path) -> dict | None:
    """The stamp of an output file, or None where there is none or the file is unreadable."""
    path = Path(output_path)
    if not path.is_file():
        return None
    try:
        layer = Sdf.Layer.OpenAsAnonymous(str(path), True)  # metadata only
    except Tf.ErrorException:
        return None
    if layer is None:
        return None
    stamp = dict(layer.customLayerData).get(STAMP_KEY)
    return dict(stamp) if stamp else None


def why_not_current(input_path, output_path, options: dict) -> str | None:
    """None where `output_path` was made from this input's content with these options by
    this version; else why it must be made again."""
    from warpquat import __version__

    stamp = read_stamp(output_path)
    if stamp is None:
        return "no output" if not Path(output_path).exists() else "the output has no warpquat stamp"
    if stamp.get("version") != __version__:
        return f"made by warpquat {stamp.get('version')}"
    if dict(stamp.get("options", {})) != stamped_options(options):
        return "made with other options"
    stat = os.stat(input_path)
    if stamp.get("input_size") == str(stat.st_size) and stamp.get("input_mtime_ns") == str(stat.st_mtime_ns):
        return None
    if DIGEST_KEY in stamp:
        same = stamp[DIGEST_KEY] == file_digest(input_path)
    else:  # a stamp of before the XXH3 digest
        same = stamp.get("input_sha256") == file_digest(input_path, "sha256")
    if not same:
        return "the input changed"
    return None
