"""warpquat: quaternion keyframes to dense, smooth joint rotations, as NVIDIA Warp kernels.

Quaternions are (x, y, z, w) everywhere.
"""

import warp as _wp

# no banner or per-module load lines; warnings and errors still show
_wp.config.log_level = max(_wp.config.log_level, _wp.LOG_WARNING)

from . import reference  # noqa: E402
from .algebra import (  # noqa: E402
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
from .sampling import BEZIER_EVALUATIONS, HANDLE_RULES, METHODS, SLERP_FORMS, VALUE_METHOD_FOR, VALUE_METHODS, Sampler, bezier_handles, sample, sample_values

__version__ = "0.1.0"

__all__ = [
    "BEZIER_EVALUATIONS",
    "HANDLE_RULES",
    "METHODS",
    "SLERP_FORMS",
    "VALUE_METHODS",
    "VALUE_METHOD_FOR",
    "Sampler",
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
    "power",
    "reference",
    "rotate_vectors",
    "sample",
    "sample_values",
    "slerp",
    "to_axis_angle",
    "__version__",
]
