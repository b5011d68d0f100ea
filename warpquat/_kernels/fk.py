"""Forward kinematics of UsdSkel skeletons, and the world-space error of ACL's virtual
vertices, in float64: a thread a frame walking the joints in order (a parent before its
children, as UsdSkel's topology requires), or a thread a frame and joint walking its chain.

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
    """(C, t) of the local transform scale, rotate, translate, as UsdSkel makes it
    (UsdSkelMakeTransform): GfMatrix3f(q), the unit quaternion's formula on q as it is
    (not normalised: USD's own SLERP of close keys is not unit length), its products and
    sums in float, each entry 1 - 2 (..) or 2 (..) rounded to float; each row (column
    here) times its float scale, in float; then float64."""
    x, y, z, w = q[0], q[1], q[2], q[3]
    one, two = wp.float64(1.0), wp.float32(2.0)
    sx, sy, sz = s[0], s[1], s[2]
    xy, zw, zx, yw, yz, xw = x * y, z * w, z * x, y * w, y * z, x * w
    c00 = wp.float32(one - wp.float64(two * (y * y + z * z)))
    c11 = wp.float32(one - wp.float64(two * (z * z + x * x)))
    c22 = wp.float32(one - wp.float64(two * (y * y + x * x)))
    c = wp.mat33d(wp.float64(c00 * sx), wp.float64(two * (xy - zw) * sy), wp.float64(two * (zx + yw) * sz),
                  wp.float64(two * (xy + zw) * sx), wp.float64(c11 * sy), wp.float64(two * (yz - xw) * sz),
                  wp.float64(two * (zx - yw) * sx), wp.float64(two * (yz + xw) * sy), wp.float64(c22 * sz))
    return c, wp.vec3d(wp.float64(t[0]), wp.float64(t[1]), wp.float64(t[2]))


@wp.struct
class Skeleton:
    """A skeleton on the device: for each joint the animated joint that drives it (source,
    -1 for its rest transform), its parent (-1 for a root, before its children), its rest
    transform; and the skeleton prim's local-to-world, one or one per frame."""

    source: wp.array(dtype=wp.int32)
    parent: wp.array(dtype=wp.int32)
    rest_c: wp.array(dtype=wp.mat33d)
    rest_t: wp.array(dtype=wp.vec3d)
    root_c: wp.array(dtype=wp.mat33d)
    root_t: wp.array(dtype=wp.vec3d)


@wp.func
def joint_local(skel: Skeleton, j: int, f: int, rotations: wp.array2d(dtype=wp.quatf),
                translations: wp.array2d(dtype=wp.vec3f), scales: wp.array2d(dtype=wp.vec3f)):
    """Joint j's local transform at frame f: from the animation where it drives the joint,
    else its rest transform."""
    a = skel.source[j]
    c = skel.rest_c[j]
    u = skel.rest_t[j]
    if a >= 0:
        c, u = local_transform(rotations[f, a], translations[f, a], scales[f, a])
    return c, u


#: what fk_frames writes: the world transforms only, ACL's virtual vertices, or their error
WORLD, VERTICES, ERROR = 0, 1, 2


@wp.kernel
def fk_frames(
    rotations: wp.array2d(dtype=wp.quatf),
    translations: wp.array2d(dtype=wp.vec3f),
    scales: wp.array2d(dtype=wp.vec3f),
    frames: wp.array(dtype=wp.int32),
    skel: Skeleton,
    shell: wp.float64,
    mode: int,
    world_c: wp.array2d(dtype=wp.mat33d),
    world_t: wp.array2d(dtype=wp.vec3d),
    points: wp.array3d(dtype=wp.vec3f),
    origin: wp.array(dtype=wp.vec3d),
    error: wp.array2d(dtype=wp.float32),
):
    """One thread a frame walks the joints in order: each joint's world transform is its
    parent's times its local one (the root's: the skeleton prim's local-to-world at frame
    frames[f], the time the row f of the local arrays holds).

    world_c/world_t hold a row per thread that runs at once: frame f uses row f mod rows.
    With a row per frame (mode WORLD) they are the output; on the CPU, where a launch runs
    its threads one after another, one row serves a launch and stays in cache. Mode
    VERTICES writes ACL's virtual vertices, each joint's world origin and the points
    `shell` along its three (scaled) world axes, to points[frames[f]], as float32 offsets
    from the first joint's world origin, itself in float64 in origin[frames[f]] (so that
    their rounding is that of the skeleton's own size, wherever it stands in the world);
    mode ERROR writes per joint the largest distance from those (the reference's) to
    error[f]."""
    f = wp.tid()
    g = frames[f]
    w = f % world_c.shape[0]
    r = wp.min(g, skel.root_c.shape[0] - 1)
    o = wp.vec3d()
    if mode == ERROR:
        o = origin[g]
    j = int(0)
    while j < skel.parent.shape[0]:  # a while loop: Warp's range loop costs a few instructions an iteration
        lc, lt = joint_local(skel, j, f, rotations, translations, scales)
        p = skel.parent[j]
        pc = skel.root_c[r]
        pt = skel.root_t[r]
        if p >= 0:
            pc = world_c[w, p]
            pt = world_t[w, p]
        c = pc * lc
        t = pc * lt + pt
        world_c[w, j] = c
        world_t[w, j] = t
        if mode == VERTICES:
            if j == 0:
                o = t
                origin[g] = t
            u = t - o
            points[g, j, 0] = wp.vec3f(u)
            for k in range(3):
                points[g, j, k + 1] = wp.vec3f(u + shell * wp.vec3d(c[0, k], c[1, k], c[2, k]))
        elif mode == ERROR:
            u = t - o
            worst = wp.length_sq(u - wp.vec3d(points[g, j, 0]))
            for k in range(3):
                v = u + shell * wp.vec3d(c[0, k], c[1, k], c[2, k])
                worst = wp.max(worst, wp.length_sq(v - wp.vec3d(points[g, j, k + 1])))
            error[f, j] = wp.float32(wp.sqrt(worst))
        j += 1


@wp.kernel
def fk_chains(
    rotations: wp.array2d(dtype=wp.quatf),
    translations: wp.array2d(dtype=wp.vec3f),
    scales: wp.array2d(dtype=wp.vec3f),
    skel: Skeleton,
    world_c: wp.array2d(dtype=wp.mat33d),
    world_t: wp.array2d(dtype=wp.vec3d),
):
    """The world transforms, one thread a frame and joint, each walking its chain up to the
    root: depth times the work, but every thread independent and neighbouring threads
    writing neighbouring joints (the CUDA layout)."""
    f, j = wp.tid()
    c, t = joint_local(skel, j, f, rotations, translations, scales)
    p = skel.parent[j]
    while p >= 0:
        pc, pt = joint_local(skel, p, f, rotations, translations, scales)
        t = pc * t + pt
        c = pc * c
        p = skel.parent[p]
    r = wp.min(f, skel.root_c.shape[0] - 1)
    world_c[f, j] = skel.root_c[r] * c
    world_t[f, j] = skel.root_c[r] * t + skel.root_t[r]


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
