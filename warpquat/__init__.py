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
from .oneshot import sample
from .plan import SamplingPlan, plan_sampling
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
    "from_axis_angle",
    "inverse",
    "lerp",
    "log",
    "multiply",
    "nlerp",
    "norm",
    "normalize",
    "plan",
    "plan_sampling",
    "power",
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
