"""fitkit._fit._small.solve: the elimination that replaces LAPACK for the fit's small systems, against NumPy."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fitkit._fit._small import MAX_ELIMINATED, solve


def _spd(rng, shape, n, cond=1e3):
    Q = np.linalg.qr(rng.normal(size=shape + (n, n)))[0]
    d = np.geomspace(1.0, 1.0 / cond, n)
    return Q @ (d[:, None] * np.swapaxes(Q, -1, -2))


@pytest.mark.parametrize("n", [1, 2, 3, 5, 8, MAX_ELIMINATED])
def test_positive_definite_systems_match_numpy(n):
    rng = np.random.default_rng(n)
    A = _spd(rng, (7,), n, cond=1e6)
    b = rng.normal(size=(7, n))
    x = np.asarray(solve(jnp.asarray(A), jnp.asarray(b)))
    ref = np.linalg.solve(A, b[..., None])[..., 0]
    # stable: the error is about the condition number (10⁶) times the rounding unit
    assert np.max(np.abs(x - ref) / np.max(np.abs(ref), axis=-1, keepdims=True)) < 1e-8


def test_kkt_faces_and_identity_rows_match_numpy():
    """The QP faces of ``_projection``: fixed coordinates as identity rows and columns, and the budget row."""
    rng = np.random.default_rng(1)
    G = _spd(rng, (), 4, cond=1e4)
    for free in ([True, True, True, True], [True, False, True, False], [False, True, True, True]):
        m = np.asarray(free)
        K = np.where(m[:, None] & m[None], G, np.eye(4))
        a = m.astype(float)
        A = np.block([[K, a[:, None]], [a[None], np.zeros((1, 1))]])
        b = np.append(np.where(m, rng.normal(size=4), 0.0), 0.7)
        x = np.asarray(solve(jnp.asarray(A), jnp.asarray(b)))
        np.testing.assert_allclose(x, np.linalg.solve(A, b), rtol=1e-10, atol=1e-12)
        assert np.sum(x[:4]) == pytest.approx(0.7)


def test_matrix_right_hand_sides_and_broadcast_batches():
    rng = np.random.default_rng(2)
    A = _spd(rng, (3, 1), 3)  # broadcast against b's (3, 5) batch
    b = rng.normal(size=(3, 5, 3, 2))
    x = np.asarray(solve(jnp.asarray(A), jnp.asarray(b)))
    assert x.shape == (3, 5, 3, 2)
    np.testing.assert_allclose(x, np.linalg.solve(np.broadcast_to(A, (3, 5, 3, 3)), b), rtol=1e-10)


def test_float32_non_finite_and_fallback():
    rng = np.random.default_rng(3)
    A = _spd(rng, (4,), 5, cond=1e2)
    b = rng.normal(size=(4, 5))
    x32 = np.asarray(solve(jnp.asarray(A, jnp.float32), jnp.asarray(b, jnp.float32)))
    assert x32.dtype == np.float32
    np.testing.assert_allclose(x32, np.linalg.solve(A, b[..., None])[..., 0], rtol=1e-3, atol=1e-4)
    bad = A.copy()
    bad[1, 2, 2] = np.nan
    x = np.asarray(solve(jnp.asarray(bad), jnp.asarray(b)))
    assert not np.any(np.isfinite(x[1])) and np.all(np.isfinite(x[[0, 2, 3]]))
    n = MAX_ELIMINATED + 1  # LAPACK beyond the limit: the same answer
    A = _spd(rng, (), n)
    b = rng.normal(size=n)
    np.testing.assert_allclose(np.asarray(solve(jnp.asarray(A), jnp.asarray(b))), np.linalg.solve(A, b), rtol=1e-9)


def test_derivatives_match_lapack_under_jit_and_vmap():
    rng = np.random.default_rng(4)
    A = jnp.asarray(_spd(rng, (6,), 4))
    dA = jnp.asarray(rng.normal(size=(6, 4, 4)))
    b = jnp.asarray(rng.normal(size=(6, 4)))
    db = jnp.asarray(rng.normal(size=(6, 4)))

    def tangent(f):
        return jax.jit(jax.vmap(lambda A, b, dA, db: jax.jvp(f, (A, b), (dA, db))[1]))(A, b, dA, db)

    np.testing.assert_allclose(np.asarray(tangent(solve)), np.asarray(tangent(jnp.linalg.solve)), rtol=1e-9,
                               atol=1e-12)
