"""warpquat: quaternion keyframes to dense, smooth joint rotations, as NVIDIA Warp kernels.

Quaternions are (x, y, z, w) everywhere.
"""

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
from .oneshot import sample
from .plan import SamplingPlan, plan_sampling
from .reduce import ReducedKeys, measure_error, reduce_keys
from .sampling import (
    BEZIER_EVALUATIONS,
    HANDLE_RULES,
    METHODS,
    SLERP_FORMS,
    Sampler,
    bezier_handles,
)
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
