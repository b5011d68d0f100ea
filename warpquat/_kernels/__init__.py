"""Device code, in modules by concern; each module is a Warp module of its own (interpolate
one per method), compiled on its first launch, so that a call compiles only what it uses.

- lookup: segment lookup, the snap of sample times to key times, the output stores, and
  the loop skeleton every sampling kernel but the fitted Bezier's is built from
  (sampling_kernel); compiles nothing by itself
- overloads: the generic kernels' overloads, declared per dtype and launched as they are
- prepare: key normalisation, time checks, the float64 copy of times, the snap
- interpolate: held, lerp, nlerp, slerp (sine, polynomial and arc forms) as evaluations
  of a segment, and their kernels from the skeleton, frame by frame and segment by segment
- bezier_curve: the Bezier's device functions (its evaluations, the handle rule's pieces,
  the window's evaluation); defines no kernel
- bezier_window: the one-call Bezier's kernels made from each segment's window of keys
- bezier: hemisphere alignment, the handles, the Bezier's arc tables and its exact
  sampling kernels over them
- fit: the fitted Bezier (the fit's build and its sampling kernels)
- values: translations, scales and weights (held, linear, the C1 cubic)
- elementwise: the quaternion algebra over arrays

Every sampling kernel is generic over float32 / float64 where its algorithm is, with both
overloads declared in its module (overloads.declare) and launched as the overload of the
keys' dtype (overloads.overload). Sampling kernels run one thread per block of (frames,
joints); each finds its frames' key segments itself, so that a call is one launch.
"""

import importlib


class _LazyModule:
    """A kernel module imported on its first attribute access (Python's import lock makes
    that safe from the CPU thread pool)."""

    def __init__(self, name: str):
        self._name = name
        self._module = None

    def __getattr__(self, attr: str):
        module = self._module
        if module is None:
            module = self._module = importlib.import_module(self._name)
        return getattr(module, attr)

    def __repr__(self) -> str:
        return f"<kernel module {self._name} ({'loaded' if self._module else 'not yet imported'})>"


def lazy(name: str) -> _LazyModule:
    """The kernel module `name` of this package, imported where a call first uses it: so
    importing warpquat builds no sampling kernel (the fitted Bezier's module alone takes 0.1
    s to define), and the command line's start is that much shorter."""
    return _LazyModule(f"{__name__}.{name}")
