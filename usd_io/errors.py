"""Errors of usd_io: each names the file and, where known, prim, attribute, time code and joint."""

from __future__ import annotations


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
