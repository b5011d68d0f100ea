"""Device code, in modules by concern; each module is a Warp module of its own (interpolate
one per method), compiled on its first launch, so that a call compiles only what it uses.

- lookup: device functions every sampling kernel shares (segment lookup, the snap of
  sample times to key times, the output stores); compiles nothing by itself
- prepare: key normalisation, time checks, the float64 copy of times, the snap
- interpolate: held, lerp, nlerp, slerp (sine, polynomial and arc forms), frame by frame
  and segment by segment
- bezier: hemisphere alignment, the handles, the Bezier's arc tables and exact kernels
- fit: the fitted Bezier (the fit's build and its sampling kernels)
- values: translations, scales and weights (held, linear, the C1 cubic)
- elementwise: the quaternion algebra over arrays

Every sampling kernel is generic over float32 / float64 where its algorithm is, with both
overloads declared in its module. Sampling kernels run one thread per block of (frames,
joints); each finds its frames' key segments itself, so that a call is one launch.
"""
