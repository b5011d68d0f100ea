"""Float64 NumPy reference of every operation and sampling method (tests, benchmarks).

Vectorised over leading axes; quaternions are (..., 4) in (x, y, z, w). SLERP uses
sin(a W)/sin W = a sinc(a W)/sinc(W), exact at every angle with no branch.
"""

from __future__ import annotations

import numpy as np


def _f64(a):
    return np.asarray(a, dtype=np.float64)


def dot(a, b):
    return np.sum(_f64(a) * _f64(b), axis=-1)


def multiply(a, b):
    a, b = np.broadcast_arrays(_f64(a), _f64(b))
    av, aw = a[..., :3], a[..., 3:]
    bv, bw = b[..., :3], b[..., 3:]
    v = aw * bv + bw * av + np.cross(av, bv)
    w = aw * bw - np.sum(av * bv, axis=-1, keepdims=True)
    return np.concatenate([v, w], axis=-1)


def conjugate(q):
    q = _f64(q)
    return np.concatenate([-q[..., :3], q[..., 3:]], axis=-1)


def norm(q):
    return np.sqrt(dot(q, q))


def normalize(q):
    q = _f64(q)
    return q / norm(q)[..., None]


def inverse(q):
    return conjugate(q) / dot(q, q)[..., None]


def rotate_vectors(q, v):
    v = _f64(v)
    p = np.concatenate([v, np.zeros(v.shape[:-1] + (1,))], axis=-1)
    return multiply(multiply(q, p), inverse(q))[..., :3]


def from_axis_angle(axis, angle):
    axis = _f64(axis)
    half = 0.5 * _f64(angle)
    n = np.linalg.norm(axis, axis=-1)
    s = np.where(n > 0, np.sin(half) / np.where(n > 0, n, 1.0), 0.0)
    return np.concatenate([axis * s[..., None], np.cos(half)[..., None]], axis=-1)


def to_axis_angle(q):
    q = _f64(q)
    vn = np.linalg.norm(q[..., :3], axis=-1)
    angle = 2.0 * np.arctan2(vn, q[..., 3])
    safe = np.where(vn > 0, vn, 1.0)
    axis = np.where((vn > 0)[..., None], q[..., :3] / safe[..., None], np.array([1.0, 0.0, 0.0]))
    return axis, angle


def log(q):
    q = _f64(q)
    vn = np.linalg.norm(q[..., :3], axis=-1)
    theta = np.arctan2(vn, q[..., 3])
    with np.errstate(divide="ignore", invalid="ignore"):
        f = np.where(vn > 0, theta / np.where(vn > 0, vn, 1.0), 1.0 / q[..., 3])
    v = q[..., :3] * f[..., None]
    negative_real = (vn == 0) & (q[..., 3] < 0)
    v = np.where(negative_real[..., None], np.stack([theta, 0 * theta, 0 * theta], axis=-1), v)
    return np.concatenate([v, np.log(norm(q))[..., None]], axis=-1)


def exp(q):
    q = _f64(q)
    vn = np.linalg.norm(q[..., :3], axis=-1)
    e = np.exp(q[..., 3])
    f = e * np.sinc(vn / np.pi)
    return np.concatenate([q[..., :3] * f[..., None], (e * np.cos(vn))[..., None]], axis=-1)


def power(q, t):
    return exp(log(q) * _f64(t)[..., None])


def hemisphere(q0, q1):
    """q1 flipped into q0's hemisphere (a dot of exactly 0 keeps q1)."""
    q1 = _f64(q1)
    return np.where((dot(q0, q1) < 0)[..., None], -q1, q1)


def lerp(q0, q1, t):
    t = _f64(t)[..., None]
    return (1.0 - t) * _f64(q0) + t * hemisphere(q0, q1)


def nlerp(q0, q1, t):
    return normalize(lerp(q0, q1, t))


def slerp(q0, q1, t):
    q0 = _f64(q0)
    q1s = hemisphere(q0, q1)
    w = 2.0 * np.arctan2(norm(q1s - q0), norm(q1s + q0))
    t = _f64(t)
    s = np.sinc(w / np.pi)
    c0 = (1.0 - t) * np.sinc((1.0 - t) * w / np.pi) / s
    c1 = t * np.sinc(t * w / np.pi) / s
    return c0[..., None] * q0 + c1[..., None] * q1s


def slerp_power(q0, q1, t):
    q1s = hemisphere(q0, q1)
    return multiply(q0, power(multiply(inverse(q0), q1s), t))


def bisect(p, q):
    return normalize(_f64(p) + _f64(q))


def double(p, q):
    return 2.0 * dot(p, q)[..., None] * _f64(q) - _f64(p)


def bezier_point(p0, p1, p2, p3, t):
    p01, p11, p21 = slerp(p0, p1, t), slerp(p1, p2, t), slerp(p2, p3, t)
    return slerp(slerp(p01, p11, t), slerp(p11, p21, t), t)


def rotation_angle(a, b):
    """Angle (rad) of the rotation taking unit a to unit b, for either sign of each."""
    a, b = normalize(a), normalize(b)
    b = hemisphere(a, b)
    return 2.0 * 2.0 * np.arctan2(norm(a - b), norm(a + b))


def align_hemispheres(keys):
    """keys (K, ...) with each key flipped into the hemisphere of the aligned one before it."""
    keys = _f64(keys)
    flips = np.where(dot(keys[:-1], keys[1:]) < 0, -1.0, 1.0)
    signs = np.concatenate([np.ones((1,) + keys.shape[1:-1]), np.cumprod(flips, axis=0)], axis=0)
    return keys * signs[..., None]


def bezier_handles(keys, key_times, *, handles="time", handle_fraction=1.0 / 3.0):
    """(aligned keys, a, b) for keys (K, J, 4); see warpquat.Sampler for the rules."""
    q = align_hemispheres(normalize(keys))
    kt = _f64(key_times)
    count = q.shape[0]
    if count == 1:
        return q, q.copy(), q.copy()
    if handles == "shoemake":
        prev = np.concatenate([double(q[1:2], q[0:1]), q[:-1]], axis=0)
        nxt = np.concatenate([q[1:], double(q[-2:-1], q[-1:])], axis=0)
        a = bisect(double(prev, q), nxt)
        b = double(a, q)
        return q, slerp(q, a, handle_fraction), slerp(q, b, handle_fraction)
    qc = conjugate(q)
    h = np.diff(kt)[:, None, None]
    zero = np.zeros_like(q[:1])
    v_plus = np.concatenate([log(multiply(qc[:-1], q[1:])) / h, zero], axis=0)
    v_minus = np.concatenate([zero, -log(multiply(qc[1:], q[:-1])) / h], axis=0)
    hp = np.concatenate([h, np.zeros((1, 1, 1))], axis=0)
    hm = np.concatenate([np.zeros((1, 1, 1)), h], axis=0)
    w = v_plus + v_minus
    inner = slice(1, count - 1)
    w[inner] = (v_minus[inner] * hp[inner] + v_plus[inner] * hm[inner]) / (hp[inner] + hm[inner])
    w[..., 3] = 0.0
    a = multiply(q, exp(w * handle_fraction * hp))
    b = multiply(q, exp(-w * handle_fraction * hm))
    return q, a, b


def segments(key_times, sample_times):
    """(segment index, fraction) per sample time, clamped as in the kernels."""
    kt, st = _f64(key_times), _f64(sample_times)
    last = kt.size - 1
    i = np.clip(np.searchsorted(kt, st, side="right") - 1, 0, last)
    inner = (st > kt[0]) & (st < kt[last])
    nxt = np.minimum(i + 1, last)
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.where(inner, (st - kt[i]) / (kt[nxt] - kt[i]), 0.0)
    i = np.where(st >= kt[last], last, i)
    return i, u


def sample(keys, key_times, sample_times, *, method="slerp", handles="time", handle_fraction=1.0 / 3.0):
    """Reference of warpquat.sample: keys (K, J, 4) -> (F, J, 4) float64."""
    keys = normalize(keys)
    i, u = segments(key_times, sample_times)
    i1 = np.minimum(i + 1, keys.shape[0] - 1)
    uu = np.broadcast_to(u[:, None], (u.size, keys.shape[1]))
    if method == "held":
        return keys[i]
    if method == "lerp":
        return lerp(keys[i], keys[i1], uu)
    if method == "nlerp":
        return nlerp(keys[i], keys[i1], uu)
    if method == "slerp":
        return slerp(keys[i], keys[i1], uu)
    if method == "bezier":
        q, a, b = bezier_handles(keys, key_times, handles=handles, handle_fraction=handle_fraction)
        return bezier_point(q[i], a[i], b[i1], q[i1], uu)
    raise ValueError(f"unknown method {method!r}")
