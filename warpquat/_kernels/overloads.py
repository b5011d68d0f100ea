"""The generic kernels' overloads, declared once per dtype by each kernel module and found
again at launch: a kernel launched as its overload skips Warp's inference of the argument
types (on the CPU about 27 of a launch's 43 us), and may take None for an array it does
not read. Functions only: this module compiles nothing."""

import warp as wp

_DECLARED: dict = {}


def declare(kernel, dtype, arg_types: list) -> None:
    """Declare `kernel`'s overload for `arg_types`, to be found as overload(kernel, dtype)."""
    _DECLARED[kernel, dtype] = wp.overload(kernel, arg_types)


def overload(kernel, dtype):
    """The overload of `kernel` its module declared for `dtype` (the keys' quaternion type,
    or the values' scalar type)."""
    return _DECLARED[kernel, dtype]
