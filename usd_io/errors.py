"""Errors of usd_io: each names the file and, where known, prim, attribute, time code and joint."""

from __future__ import annotations

import errno
import re


class UsdIoError(Exception):
    """Base of every usd_io error; ``str()`` is the full message."""


def where(file, prim=None, attribute=None, time=None, joint=None, joint_name=None) -> str:
    """'FILE: /Prim.attribute at time code T, joint J (name)' with the parts that are known."""
    text = str(file)
    if prim is not None:
        text += f": {prim}" + (f".{attribute}" if attribute else "")
    if time is not None:
        text += f" at time code {time:g}"
    if joint is not None:
        text += f", joint {joint}" + (f" ({joint_name})" if joint_name else "")
    return text


class InputError(UsdIoError, ValueError):
    """The input file cannot be read or holds invalid animation data."""

    def __init__(self, message: str, *, file, prim=None, attribute=None, time=None, joint=None, joint_name=None):
        self.file, self.prim, self.attribute, self.time, self.joint = file, prim, attribute, time, joint
        super().__init__(f"{where(file, prim, attribute, time, joint, joint_name)}: {message}")


class OutputError(UsdIoError):
    """The output cannot be written where asked."""


#: the longest reason a message quotes from USD or the operating system
REASON_CHARS = 300


def tf_reason(exc: Exception) -> str:
    """The quoted reasons of a Tf error, each once, without C++ function names and source
    lines, cut to REASON_CHARS (a full disk repeats its reason thousands of times)."""
    text = " ".join(str(exc).split())
    reasons = re.findall(r" : '(.*?)'(?= Error in |$)", text)
    text = "; ".join(dict.fromkeys(reasons)) or text
    return text if len(text) <= REASON_CHARS else text[: REASON_CHARS - 3] + "..."


def is_disk_full(exc: BaseException) -> bool:
    """An OSError for a full disk or quota, or a USD error that says so."""
    if isinstance(exc, OSError) and exc.errno in (errno.ENOSPC, errno.EDQUOT):
        return True
    return "No space left on device" in str(exc) or "Disk quota exceeded" in str(exc)


def write_failure(dst, exc: BaseException) -> OutputError:
    """The one-line OutputError for a write of `dst` that failed with `exc` (an OSError or a
    Tf error): a full disk says so once; the previous output is kept either way."""
    if is_disk_full(exc):
        reason = "no space left on the device"
    elif isinstance(exc, OSError):
        reason = exc.strerror or str(exc)
        if exc.filename and str(exc.filename) != str(dst):
            reason += f" ({exc.filename})"
    else:
        reason = f"USD could not write it: {tf_reason(exc)}"
    return OutputError(f"{dst}: {reason}; nothing was written, and a previous output there is kept")
