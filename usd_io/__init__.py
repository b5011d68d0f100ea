"""usd_io: read, resample and write UsdSkel SkelAnimations without losing anything else.

Quaternions cross the USD boundary as Vt.QuatfArray memory, which is (x, y, z, w) like
Warp's wp.quat; only Gf.Quatf(w, x, y, z) takes the real part first.
"""

from .errors import InputError, OutputError, UsdIoError
from .info import describe_file
from .pipeline import WritePlan, plan_write, resample_and_write
from .reader import TRACKS, Animation, AnimationFile, Track, open_stage, read_animations
from .resample import ResampledAnimation, output_sample_times, resample_file
from .writer import check_output, write_resampled

__all__ = [
    "TRACKS",
    "Animation",
    "AnimationFile",
    "InputError",
    "OutputError",
    "ResampledAnimation",
    "Track",
    "UsdIoError",
    "WritePlan",
    "check_output",
    "describe_file",
    "open_stage",
    "output_sample_times",
    "plan_write",
    "read_animations",
    "resample_and_write",
    "resample_file",
    "write_resampled",
]
