"""warpquat: quaternion keyframes to dense, smooth joint rotations, as NVIDIA Warp kernels.

Quaternions are (x, y, z, w) everywhere.

The public names below are imported where a program first uses one (PEP 562): ``import
warpquat`` loads neither Warp nor NumPy, so that a command's ``--help`` or a tool that
imports warpquat and may never sample starts at once.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

#: each public name -> the module that defines it (a module itself where the name is one)
_DEFINED_IN = {
    **dict.fromkeys(("plan", "reference"), ""),
    **dict.fromkeys(("resolve_device", "snap_times"), "_host"),
    **dict.fromkeys(("bezier_point", "bisect", "conjugate", "dot", "double", "exp", "from_axis_angle", "inverse",
                     "lerp", "log", "multiply", "nlerp", "norm", "normalize", "power", "rotate_vectors", "slerp",
                     "to_axis_angle"), "algebra"),
    **dict.fromkeys(("Rig", "forward_kinematics", "make_rig"), "kinematics"),
    **dict.fromkeys(("sample", "bezier_handles", "keys_read"), "oneshot"),
    **dict.fromkeys(("SamplingPlan", "plan_sampling"), "plan"),
    **dict.fromkeys(("ReducedKeys", "measure_error", "reduce_keys"), "reduce"),
    **dict.fromkeys(("BEZIER_EVALUATIONS", "HANDLE_RULES", "METHODS", "SLERP_FORMS", "Sampler"),
                    "sampling"),
    **dict.fromkeys(("VALUE_METHOD_FOR", "VALUE_METHODS", "sample_values"), "values"),
}


def __getattr__(name: str):
    module = _DEFINED_IN.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    if module:
        value = getattr(importlib.import_module(f".{module}", __name__), name)
    else:
        value = importlib.import_module(f".{name}", __name__)
    globals()[name] = value  # found without __getattr__ from now on
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


if TYPE_CHECKING:  # the same names, for type checkers and editors
    from . import plan, reference
    from ._host import resolve_device, snap_times
    from .algebra import (
        bezier_point,
        bisect,
        conjugate,
        dot,
        double,
        exp,
        from_axis_angle,
        inverse,
        lerp,
        log,
        multiply,
        nlerp,
        norm,
        normalize,
        power,
        rotate_vectors,
        slerp,
        to_axis_angle,
    )
    from .kinematics import Rig, forward_kinematics, make_rig
    from .oneshot import bezier_handles, keys_read, sample
    from .plan import SamplingPlan, plan_sampling
    from .reduce import ReducedKeys, measure_error, reduce_keys
    from .sampling import BEZIER_EVALUATIONS, HANDLE_RULES, METHODS, SLERP_FORMS, Sampler
    from .values import VALUE_METHOD_FOR, VALUE_METHODS, sample_values

__version__ = "0.1.0"

__all__ = [
    "BEZIER_EVALUATIONS",
    "HANDLE_RULES",
    "METHODS",
    "ReducedKeys",
    "Rig",
    "SLERP_FORMS",
    "VALUE_METHODS",
    "VALUE_METHOD_FOR",
    "Sampler",
    "SamplingPlan",
    "bezier_handles",
    "bezier_point",
    "bisect",
    "conjugate",
    "dot",
    "double",
    "exp",
    "forward_kinematics",
    "from_axis_angle",
    "inverse",
    "keys_read",
    "lerp",
    "log",
    "make_rig",
    "measure_error",
    "multiply",
    "nlerp",
    "norm",
    "normalize",
    "plan",
    "plan_sampling",
    "power",
    "reduce_keys",
    "reference",
    "resolve_device",
    "rotate_vectors",
    "sample",
    "sample_values",
    "slerp",
    "snap_times",
    "to_axis_angle",
    "__version__",
]
