"""fitkit's Levenberg–Marquardt (fitkit/_fit/_lm.py) against MINPACK's (scipy's method="lm")."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.optimize

from fitkit._fit._lm import levenberg_marquardt


def _exp_residual(q, a):
    x, y = a
    return q[0] * jnp.exp(-q[1] * x) + q[2] - y


def _rosenbrock(q, a):
    return jnp.stack([10.0 * (q[1] - q[0] ** 2), 1.0 - q[0]])


def _badly_scaled(q, a):
    # two parameters whose columns differ by 10⁴: the damping must be scaled per parameter
    x, y = a
    return 1e4 * q[0] * x + jnp.exp(q[1]) * x**2 - y


@pytest.mark.parametrize("fn, x0, args", [
    (_exp_residual, [1.0, 0.5, 0.0], "exp"),
    (_rosenbrock, [-1.2, 1.0], None),
    (_badly_scaled, [1e-4, 0.0], "poly"),
])
def test_reaches_minpack_minimum(fn, x0, args):
    x = np.linspace(0.0, 3.0, 40)
    if args == "exp":
        args = (jnp.asarray(x), jnp.asarray(2.0 * np.exp(-1.3 * x) + 0.4 + 0.01 * np.sin(7 * x)))
    elif args == "poly":
        args = (jnp.asarray(x), jnp.asarray(3.0 * x + 2.0 * x**2 + 0.01 * np.cos(5 * x)))
    sol, converged, steps = jax.jit(lambda q: levenberg_marquardt(fn, q, args, rtol=1e-10, atol=1e-12,
                                                                   max_steps=500))(jnp.asarray(x0))
    assert bool(converged) and int(steps) < 200
    ref = scipy.optimize.least_squares(lambda q: np.asarray(fn(jnp.asarray(q), args)), x0, method="lm",
                                       xtol=1e-14, ftol=1e-14, gtol=1e-14)
    loss = 0.5 * float(jnp.sum(fn(sol, args) ** 2))
    assert loss <= ref.cost * (1 + 1e-8) + 1e-20
    np.testing.assert_allclose(np.asarray(sol), ref.x, rtol=1e-5, atol=1e-9)


def test_vmap_and_max_steps():
    x = jnp.linspace(0.0, 3.0, 40)
    ys = jnp.stack([a * jnp.exp(-b * x) for a, b in ((1.0, 0.5), (2.0, 1.5), (0.5, 3.0))])
    run = jax.vmap(lambda y: levenberg_marquardt(_exp_residual, jnp.array([1.0, 1.0, 0.0]), (x, y), rtol=1e-10,
                                                 atol=1e-12, max_steps=200))
    sol, converged, _ = run(ys)
    assert bool(jnp.all(converged))
    np.testing.assert_allclose(np.asarray(sol[:, :2]), [[1.0, 0.5], [2.0, 1.5], [0.5, 3.0]], rtol=1e-6)
    _, converged, steps = levenberg_marquardt(_rosenbrock, jnp.array([-1.2, 1.0]), None, rtol=1e-12, atol=1e-14,
                                              max_steps=2)
    assert not bool(converged) and int(steps) == 2


def test_nonfinite_start_is_not_converged():
    _, converged, steps = levenberg_marquardt(lambda q, a: jnp.log(q) - 1.0, jnp.array([-1.0]), None,
                                              rtol=1e-8, atol=1e-10, max_steps=50)
    assert not bool(converged) and int(steps) == 0


def test_float32():
    x = jnp.linspace(0.0, 3.0, 40, dtype=jnp.float32)
    y = (2.0 * jnp.exp(-1.3 * x) + 0.4).astype(jnp.float32)
    sol, converged, _ = levenberg_marquardt(_exp_residual, jnp.array([1.0, 0.5, 0.0], jnp.float32), (x, y),
                                            rtol=1e-5, atol=1e-7, max_steps=200)
    assert sol.dtype == jnp.float32 and bool(converged)
    np.testing.assert_allclose(np.asarray(sol), [2.0, 1.3, 0.4], rtol=1e-3)
