"""Quaternion algebra: axioms, rotation against an independent matrix, float32 and float64."""

import numpy as np
import pytest

import warpquat as wq
from warpquat import reference as R

from .conftest import random_unit_quats

DTYPES = [np.float32, np.float64]
TOL = {np.float32: 2e-5, np.float64: 1e-12}


def rotation_matrix(axis, angle):
    """Rodrigues' formula, built without quaternions."""
    u = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
    x, y, z = u[..., 0], u[..., 1], u[..., 2]
    c, s = np.cos(angle), np.sin(angle)
    C = 1 - c
    return np.stack(
        [
            np.stack([c + x * x * C, x * y * C - z * s, x * z * C + y * s], -1),
            np.stack([y * x * C + z * s, c + y * y * C, y * z * C - x * s], -1),
            np.stack([z * x * C - y * s, z * y * C + x * s, c + z * z * C], -1),
        ],
        -2,
    )


@pytest.fixture(params=DTYPES, ids=["f32", "f64"])
def dtype(request):
    return request.param


def rand_quats(rng, n, dtype, scale=True):
    q = rng.normal(size=(n, 4))
    if scale:
        q *= rng.uniform(0.2, 3.0, size=(n, 1))
    return q.astype(dtype)


def test_basis_products_and_non_commutativity():
    i, j, k, one = np.eye(4)[0], np.eye(4)[1], np.eye(4)[2], np.eye(4)[3]
    for a, b, c in [(i, j, k), (j, k, i), (k, i, j)]:
        np.testing.assert_array_equal(wq.multiply(a, b), c)
        np.testing.assert_array_equal(wq.multiply(b, a), -c)
    for e in (i, j, k):
        np.testing.assert_array_equal(wq.multiply(e, e), -one)
    np.testing.assert_array_equal(wq.multiply(wq.multiply(i, j), k), -one)  # ijk = -1


def test_associative_distributive_inverse(rng, dtype):
    a, b, c = (rand_quats(rng, 200, dtype) for _ in range(3))
    tol = TOL[dtype] * 10
    ab_c = wq.multiply(wq.multiply(a, b), c)
    a_bc = wq.multiply(a, wq.multiply(b, c))
    np.testing.assert_allclose(ab_c, a_bc, atol=tol * np.abs(ab_c).max())
    np.testing.assert_allclose(wq.multiply(a, b + c), wq.multiply(a, b) + wq.multiply(a, c), atol=tol * 10)
    np.testing.assert_allclose(wq.multiply(a + b, c), wq.multiply(a, c) + wq.multiply(b, c), atol=tol * 10)
    inv = wq.inverse(a)
    one = np.broadcast_to([0, 0, 0, 1], a.shape)
    np.testing.assert_allclose(wq.multiply(a, inv), one, atol=tol)
    np.testing.assert_allclose(wq.multiply(inv, a), one, atol=tol)
    # the product is not commutative on generic quaternions
    assert np.abs(wq.multiply(a, b) - wq.multiply(b, a)).max() > 0.1
    assert wq.multiply(a, b).dtype == dtype


def test_every_operation_matches_float64_reference(rng, dtype):
    a, b = rand_quats(rng, 300, dtype), rand_quats(rng, 300, dtype)
    t = rng.uniform(-0.5, 1.5, size=300).astype(dtype)
    tol = TOL[dtype]
    for name in ("conjugate", "inverse", "normalize", "log", "exp"):
        np.testing.assert_allclose(
            getattr(wq, name)(a), getattr(R, name)(a), rtol=tol * 10, atol=tol * 10, err_msg=name
        )
    for name in ("multiply", "bisect", "double"):
        np.testing.assert_allclose(getattr(wq, name)(a, b), getattr(R, name)(a, b), atol=tol * 30, err_msg=name)
    np.testing.assert_allclose(wq.norm(a), R.norm(a), rtol=tol)
    np.testing.assert_allclose(wq.dot(a, b), R.dot(a, b), atol=tol * 30)
    ua, ub = R.normalize(a).astype(dtype), R.normalize(b).astype(dtype)
    np.testing.assert_allclose(wq.power(ua, t), R.power(ua, t), atol=tol * 10)
    for name in ("lerp", "nlerp"):
        np.testing.assert_allclose(getattr(wq, name)(ua, ub, t), getattr(R, name)(ua, ub, t), atol=tol * 10)


def test_pure_quaternion_product_is_not_pure(rng):
    v1, v2 = rng.normal(size=(2, 50, 3))
    p1 = np.concatenate([v1, np.zeros((50, 1))], -1)
    p2 = np.concatenate([v2, np.zeros((50, 1))], -1)
    prod = wq.multiply(p1, p2)
    np.testing.assert_allclose(prod[:, 3], -np.sum(v1 * v2, -1), atol=1e-12)  # s = -v1.v2
    np.testing.assert_allclose(prod[:, :3], np.cross(v1, v2), atol=1e-12)


def test_rotation_matches_independent_matrix(rng, dtype):
    axis = rng.normal(size=(400, 3))
    angle = rng.uniform(-2 * np.pi, 2 * np.pi, size=400)
    p = rng.normal(size=(400, 3))
    q = wq.from_axis_angle(axis.astype(dtype), angle.astype(dtype))
    expected = np.einsum("nij,nj->ni", rotation_matrix(axis, angle), p)
    tol = TOL[dtype] * 10
    np.testing.assert_allclose(wq.rotate_vectors(q, p.astype(dtype)), expected, atol=tol)
    # non-unit q rotates the same way: the scale cancels in q p q^-1
    scaled = q * rng.uniform(0.1, 5.0, size=(400, 1)).astype(dtype)
    np.testing.assert_allclose(wq.rotate_vectors(scaled, p.astype(dtype)), expected, atol=tol * 5)
    # rotation by theta about u equals rotation by -theta about -u; q and -q rotate alike
    q2 = wq.from_axis_angle(-axis.astype(dtype), -angle.astype(dtype))
    np.testing.assert_allclose(wq.rotate_vectors(q2, p.astype(dtype)), expected, atol=tol)
    np.testing.assert_allclose(wq.rotate_vectors(-q, p.astype(dtype)), expected, atol=tol)


def test_composition(rng, dtype):
    q1, q2 = random_unit_quats(rng, (300,), dtype), random_unit_quats(rng, (300,), dtype)
    p = rng.normal(size=(300, 3)).astype(dtype)
    lhs = wq.rotate_vectors(q2, wq.rotate_vectors(q1, p))
    rhs = wq.rotate_vectors(wq.multiply(q2, q1), p)
    np.testing.assert_allclose(lhs, rhs, atol=TOL[dtype] * 10)


def test_axis_angle_log_exp_power_round_trips(rng, dtype):
    q = random_unit_quats(rng, (300,), dtype)
    axis, angle = wq.to_axis_angle(q)
    np.testing.assert_allclose(np.linalg.norm(axis, axis=-1), 1, atol=TOL[dtype])
    assert ((angle >= 0) & (angle <= 2 * np.pi)).all()
    np.testing.assert_allclose(wq.from_axis_angle(axis, angle), q, atol=TOL[dtype] * 10)
    np.testing.assert_allclose(wq.exp(wq.log(q)), q, atol=TOL[dtype] * 10)
    half = wq.power(q, np.full(300, 0.5, dtype))
    np.testing.assert_allclose(wq.multiply(half, half), q, atol=TOL[dtype] * 10)
    np.testing.assert_allclose(wq.power(q, np.ones(300, dtype)), q, atol=TOL[dtype] * 10)
    ident = wq.power(q, np.zeros(300, dtype))
    np.testing.assert_allclose(ident, np.broadcast_to([0, 0, 0, 1], q.shape), atol=TOL[dtype])


def test_log_of_negative_real_and_identity_are_defined():
    out = wq.log(np.array([[0, 0, 0, -2.0], [0, 0, 0, 1.0]]))
    assert np.isfinite(out).all()
    np.testing.assert_allclose(wq.exp(out), [[0, 0, 0, -2.0], [0, 0, 0, 1.0]], atol=1e-12)


def test_broadcasting_and_shape_errors(rng):
    q = random_unit_quats(rng, (5, 1))
    v = rng.normal(size=(1, 7, 3))
    assert wq.rotate_vectors(q, v).shape == (5, 7, 3)
    with pytest.raises(ValueError, match=r"q must have shape \(\.\.\., 4\); got shape \(5, 3\)"):
        wq.normalize(np.ones((5, 3)))
    with pytest.raises(ValueError, match="do not broadcast"):
        wq.multiply(np.ones((2, 4)), np.ones((3, 4)))
    with pytest.raises(TypeError, match="real numbers"):
        wq.normalize(np.array([["a", "b", "c", "d"]]))
