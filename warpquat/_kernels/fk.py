"""Forward kinematics of UsdSkel skeletons, and the world-space error of ACL's virtual
vertices: one thread per frame walks the joints in order (a parent before its children,
as UsdSkel's topology requires), in float64.

Transforms are kept in column-vector form, p' = C p + t: a joint's local C is R(q) diag(s)
(UsdSkel's scale, then rotate, then translate), its skeleton-space C the parent's times its
own, and the world the skeleton prim's local-to-world times that. The host converts from
and to USD's row-vector matrices.
"""

import warp as wp

# forward-only kernels: no adjoints to generate, so the module compiles in about half the time
wp.set_module_options({"enable_backward": False})


@wp.func
def local_transform(q: wp.quatf, t: wp.vec3f, s: wp.vec3f):
    """(C, t) of the local transform scale, rotate (unit q), translate, in float64."""
    x, y, z, w = wp.float64(q[0]), wp.float64(q[1]), wp.float64(q[2]), wp.float64(q[3])
    sx, sy, sz = wp.float64(s[0]), wp.float64(s[1]), wp.float64(s[2])
    one, two = wp.float64(1.0), wp.float64(2.0)
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    c = wp.mat33d((one - two * (yy + zz)) * sx, two * (xy - wz) * sy, two * (xz + wy) * sz,
                  two * (xy + wz) * sx, (one - two * (xx + zz)) * sy, two * (yz - wx) * sz,
                  two * (xz - wy) * sx, two * (yz + wx) * sy, (one - two * (xx + yy)) * sz)
    return c, wp.vec3d(wp.float64(t[0]), wp.float64(t[1]), wp.float64(t[2]))


@wp.func
def joint_local(a: int, q: wp.quatf, t: wp.vec3f, s: wp.vec3f, rest_c: wp.mat33d, rest_t: wp.vec3d):
    """A joint's local transform: from the animation where it drives the joint (a >= 0),
    else its rest transform."""
    c = rest_c
    u = rest_t
    if a >= 0:
        c, u = local_transform(q, t, s)
    return c, u


@wp.kernel
def world_transforms(
    rotations: wp.array2d(dtype=wp.quatf),
    translations: wp.array2d(dtype=wp.vec3f),
    scales: wp.array2d(dtype=wp.vec3f),
    source: wp.array(dtype=wp.int32),
    parent: wp.array(dtype=wp.int32),
    rest_c: wp.array(dtype=wp.mat33d),
    rest_t: wp.array(dtype=wp.vec3d),
    root_c: wp.array(dtype=wp.mat33d),
    root_t: wp.array(dtype=wp.vec3d),
    world_c: wp.array2d(dtype=wp.mat33d),
    world_t: wp.array2d(dtype=wp.vec3d),
):
    """World transforms of every joint at every frame; root_c/root_t hold one transform,
    or one per frame."""
    f = wp.tid()
    r = wp.min(f, root_c.shape[0] - 1)
    for j in range(parent.shape[0]):
        a = source[j]
        b = wp.max(a, 0)
        c, t = joint_local(a, rotations[f, b], translations[f, b], scales[f, b], rest_c[j], rest_t[j])
        p = parent[j]
        pc = root_c[r]
        pt = root_t[r]
        if p >= 0:
            pc = world_c[f, p]
            pt = world_t[f, p]
        world_c[f, j] = pc * c
        world_t[f, j] = pc * t + pt


@wp.kernel
def world_transforms_chains(
    rotations: wp.array2d(dtype=wp.quatf),
    translations: wp.array2d(dtype=wp.vec3f),
    scales: wp.array2d(dtype=wp.vec3f),
    source: wp.array(dtype=wp.int32),
    parent: wp.array(dtype=wp.int32),
    rest_c: wp.array(dtype=wp.mat33d),
    rest_t: wp.array(dtype=wp.vec3d),
    root_c: wp.array(dtype=wp.mat33d),
    root_t: wp.array(dtype=wp.vec3d),
    world_c: wp.array2d(dtype=wp.mat33d),
    world_t: wp.array2d(dtype=wp.vec3d),
):
    """The same transforms, one thread per frame and joint, each walking its chain up to
    the root (depth times the work, but every thread independent and neighbouring threads
    writing neighbouring joints: the CUDA layout)."""
    f, j = wp.tid()
    a = source[j]
    c, t = joint_local(a, rotations[f, wp.max(a, 0)], translations[f, wp.max(a, 0)], scales[f, wp.max(a, 0)],
                       rest_c[j], rest_t[j])
    p = parent[j]
    while p >= 0:
        b = source[p]
        pc, pt = joint_local(b, rotations[f, wp.max(b, 0)], translations[f, wp.max(b, 0)], scales[f, wp.max(b, 0)],
                             rest_c[p], rest_t[p])
        t = pc * t + pt
        c = pc * c
        p = parent[p]
    r = wp.min(f, root_c.shape[0] - 1)
    world_c[f, j] = root_c[r] * c
    world_t[f, j] = root_c[r] * t + root_t[r]


@wp.kernel
def shell_vertices(
    rotations: wp.array2d(dtype=wp.quatf),
    translations: wp.array2d(dtype=wp.vec3f),
    scales: wp.array2d(dtype=wp.vec3f),
    frames: wp.array(dtype=wp.int32),
    source: wp.array(dtype=wp.int32),
    parent: wp.array(dtype=wp.int32),
    rest_c: wp.array(dtype=wp.mat33d),
    rest_t: wp.array(dtype=wp.vec3d),
    root_c: wp.array(dtype=wp.mat33d),
    root_t: wp.array(dtype=wp.vec3d),
    shell: wp.float64,
    measure: int,
    points: wp.array3d(dtype=wp.vec3f),
    world_c: wp.array2d(dtype=wp.mat33d),
    world_t: wp.array2d(dtype=wp.vec3d),
    error: wp.array2d(dtype=wp.float32),
):
    """ACL's virtual vertices of every joint at frame frames[f]: its world origin and the
    points `shell` along its three (scaled) world axes. measure 0 writes them to
    points[frames[f]]; measure 1 writes, per joint, the largest distance from those in
    points[frames[f]] (the reference's) to error[f].

    world_c/world_t are scratch rows, one per thread that runs at once: frame f uses row
    f mod rows. On the CPU, where a launch runs its threads one after another, one row
    serves a launch and stays in cache; on CUDA there is a row per frame."""
    f = wp.tid()
    g = frames[f]
    w = f % world_c.shape[0]
    r = wp.min(g, root_c.shape[0] - 1)
    for j in range(parent.shape[0]):
        a = source[j]
        b = wp.max(a, 0)
        lc, lt = joint_local(a, rotations[f, b], translations[f, b], scales[f, b], rest_c[j], rest_t[j])
        p = parent[j]
        pc = root_c[r]
        pt = root_t[r]
        if p >= 0:
            pc = world_c[w, p]
            pt = world_t[w, p]
        c = pc * lc
        t = pc * lt + pt
        world_c[w, j] = c
        world_t[w, j] = t
        if measure == 0:
            points[g, j, 0] = wp.vec3f(t)
            for k in range(3):
                points[g, j, k + 1] = wp.vec3f(t + shell * wp.vec3d(c[0, k], c[1, k], c[2, k]))
        else:
            worst = wp.length_sq(t - wp.vec3d(points[g, j, 0]))
            for k in range(3):
                v = t + shell * wp.vec3d(c[0, k], c[1, k], c[2, k])
                worst = wp.max(worst, wp.length_sq(v - wp.vec3d(points[g, j, k + 1])))
            error[f, j] = wp.float32(wp.sqrt(worst))


@wp.func
def as_vec4d(q: wp.quatf):
    return wp.vec4d(wp.float64(q[0]), wp.float64(q[1]), wp.float64(q[2]), wp.float64(q[3]))


@wp.kernel
def local_error(
    rotations: wp.array2d(dtype=wp.quatf),
    translations: wp.array2d(dtype=wp.vec3f),
    scales: wp.array2d(dtype=wp.vec3f),
    frames: wp.array(dtype=wp.int32),
    truth_rotations: wp.array2d(dtype=wp.quatf),
    truth_translations: wp.array2d(dtype=wp.vec3f),
    truth_scales: wp.array2d(dtype=wp.vec3f),
    max_angle: wp.float64,
    max_distance: wp.float64,
    shell: wp.float64,
    error: wp.array2d(dtype=wp.float32),
):
    """Joint-local error for animations bound to no skeleton, as a fraction of its bound:
    the rotation's angle over max_angle (radians), the translation's distance and `shell`
    times the scale's change over max_distance; the largest of the three."""
    f, j = wp.tid()
    g = frames[f]
    q = as_vec4d(rotations[f, j])
    v = as_vec4d(truth_rotations[g, j])
    # the angle from the chord, 4 asin(|q - v| / 2) (q against v's nearer sign): exact to
    # float rounding near zero, where acos of the dot product loses half the digits
    chord = wp.min(wp.length(q - v), wp.length(q + v))
    angle = wp.float64(4.0) * wp.asin(wp.min(chord * wp.float64(0.5), wp.float64(1.0)))
    dt = wp.length(wp.vec3d(translations[f, j]) - wp.vec3d(truth_translations[g, j]))
    ds = shell * wp.length(wp.vec3d(scales[f, j]) - wp.vec3d(truth_scales[g, j]))
    error[f, j] = wp.float32(wp.max(angle / max_angle, wp.max(dt, ds) / max_distance))
