"""The bracketed Gauss–Newton search of one parameter (fitkit/_fit/_bracket.py) against LM and MINPACK."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.optimize

from fitkit._fit._bracket import bracketed_gauss_newton
from fitkit._fit._lm import levenberg_marquardt

KINK = 0.3


def _kinked(q, a):
    """½‖r‖² smooth on each side of x = KINK, its minimum at that kink (as where an inner NNLS's active set
    changes): the slopes there are −0.2 on the left and +0.6 on the right."""
    x = q[0]
    return jnp.stack([3.0 * jnp.maximum(x - KINK, 0.0) + 0.2, jnp.maximum(KINK - x, 0.0) + 0.2])


def _rate(q, a):
    x, y = a
    return 2.0 * jnp.exp(-q[0] * x) + 0.4 - y


def _run(method, fn, x0, args=None, max_steps=200):
    return jax.jit(lambda q: method(fn, q, args, rtol=1e-8, atol=1e-10, max_steps=max_steps))(jnp.asarray([x0]))


@pytest.mark.parametrize("x0", [KINK - 0.2, KINK + 0.15, KINK + 2.0])
def test_a_kinked_minimum_is_found_in_few_steps(x0):
    x, converged, steps = _run(bracketed_gauss_newton, _kinked, x0)
    assert bool(converged)
    assert abs(float(x[0]) - KINK) <= 1e-7
    # the cutting plane at the kink is exact: a handful of evaluations, where LM's one-sided Gauss–Newton model
    # overshoots and creeps
    x_lm, converged_lm, steps_lm = _run(levenberg_marquardt, _kinked, x0)
    assert int(steps) <= 12 and int(steps) < int(steps_lm)
    loss = lambda q: 0.5 * float(jnp.sum(_kinked(q, None) ** 2))  # noqa: E731
    assert loss(x) <= loss(x_lm) * (1 + 1e-12)


def test_a_smooth_minimum_is_minpacks():
    t = np.linspace(0.0, 3.0, 40)
    args = (jnp.asarray(t), jnp.asarray(2.0 * np.exp(-1.3 * t) + 0.4 + 0.01 * np.sin(7 * t)))
    x, converged, steps = _run(bracketed_gauss_newton, _rate, 0.2, args)
    assert bool(converged) and int(steps) < 30
    ref = scipy.optimize.least_squares(lambda q: np.asarray(_rate(jnp.asarray(q), args)), [0.2], method="lm",
                                       xtol=1e-14, ftol=1e-14, gtol=1e-14)
    np.testing.assert_allclose(np.asarray(x), ref.x, rtol=1e-6)
    assert 0.5 * float(jnp.sum(_rate(x, args) ** 2)) <= ref.cost * (1 + 1e-9)


def test_never_worse_than_its_start_and_vmapped():
    starts = jnp.asarray([[KINK - 0.5], [KINK], [KINK + 1e-3], [KINK + 5.0]])
    run = jax.vmap(lambda q: bracketed_gauss_newton(_kinked, q, None, rtol=1e-8, atol=1e-10, max_steps=100,
                                                    has_aux=False))
    x, converged, steps = run(starts)
    assert bool(jnp.all(converged))
    loss = jax.vmap(lambda q: 0.5 * jnp.sum(_kinked(q, None) ** 2))
    assert bool(jnp.all(loss(x) <= loss(starts)))
    np.testing.assert_allclose(np.asarray(x[:, 0]), KINK, atol=1e-7)


def test_max_steps_aux_and_nonfinite_start():
    def with_aux(q, a):
        r = _kinked(q, a)
        return r, {"twice": 2.0 * r}

    x, converged, steps, r, aux = bracketed_gauss_newton(with_aux, jnp.asarray([KINK - 0.2]), None, rtol=1e-8,
                                                         atol=1e-10, max_steps=2, has_aux=True)
    assert not bool(converged) and int(steps) == 2
    np.testing.assert_array_equal(np.asarray(r), np.asarray(_kinked(x, None)))  # at the returned x
    np.testing.assert_array_equal(np.asarray(aux["twice"]), 2.0 * np.asarray(r))
    bad = lambda q, a: jnp.stack([jnp.log(q[0]), q[0]])  # noqa: E731 - NaN at a negative start
    x, converged, steps = bracketed_gauss_newton(bad, jnp.asarray([-1.0]), None, rtol=1e-8, atol=1e-10, max_steps=10)
    assert not bool(converged) and int(steps) == 0 and float(x[0]) == -1.0
    with pytest.raises(ValueError, match="shape"):
        bracketed_gauss_newton(_kinked, jnp.zeros(2), None, rtol=1e-8, atol=1e-10, max_steps=10)


def _inner(x, z, rounds):
    """``rounds`` steps of the contraction z ← (cos(x z) + 2x) / 3 from z (its fixed point z*(x) is the
    inner solution a residual depends on, as a polynomial's coefficients on its cutoff)."""
    return jax.lax.fori_loop(0, rounds, lambda _, v: (jnp.cos(x * v) + 2.0 * x) / 3.0, z)


def _anchored(q, a, hint):
    """A residual whose inner solve starts from the hint's first-order prediction: 2 rounds when warm, 60 (to
    rounding) from carry0 at the first evaluation; the aux says which anchor it was given."""
    x = q[0]
    z = _inner(x, hint.carry + hint.dcarry * (x - hint.x), jnp.where(hint.warm, 2, 60))
    return jnp.stack([z - 0.9, 0.3 * (x - 1.0)]), (z, hint.x, hint.warm, hint.dcarry), z


def _cold(q, a):
    z = _inner(q[0], jnp.asarray(0.0), 60)
    return jnp.stack([z - 0.9, 0.3 * (q[0] - 1.0)]), z


@pytest.mark.parametrize("x0", [0.98, 1.0, 1.05])
def test_an_anchored_inner_solve_reaches_the_cold_minimum(x0):
    """bracketed_gauss_newton(carry0=...): every trial after the first starts its inner solve from x0's solution
    moved along its derivative (the anchor stays at x0: one function of x for the search). From a start within
    0.05 of the minimiser, two rounds from there find, to 10⁻⁴, the minimiser that sixty rounds from 0 at every
    trial find, in as few steps (the error grows with the distance: 10⁻¹ from x0 = 3); two rounds from 0 miss
    it by 10⁻²."""
    run = jax.jit(lambda q: bracketed_gauss_newton(_anchored, q, None, rtol=1e-10, atol=1e-12, max_steps=60,
                                                   has_aux=True, carry0=jnp.asarray(0.0)))
    x, converged, steps, r, (z, anchor, warm, dz) = run(jnp.asarray([x0]))
    x_c, converged_c, steps_c, _, _ = jax.jit(
        lambda q: bracketed_gauss_newton(_cold, q, None, rtol=1e-10, atol=1e-12, max_steps=60, has_aux=True))(
        jnp.asarray([x0]))
    assert bool(converged) and bool(converged_c)
    assert abs(float(x[0]) - float(x_c[0])) <= 1e-4 * abs(float(x_c[0]))
    assert int(steps) <= int(steps_c) + 1
    # the best point is a later trial: it was given the anchor at x0, with the derivative of x0's inner solution
    assert bool(warm) and float(anchor) == x0
    z0 = lambda v: _inner(v, jnp.asarray(0.0), 60)  # noqa: E731
    np.testing.assert_allclose(float(dz), float(jax.jvp(z0, (jnp.asarray(x0),), (jnp.asarray(1.0),))[1]), rtol=1e-9)
    np.testing.assert_allclose(float(z), float(z0(x[0])), rtol=1e-3)  # two rounds (a caller re-solves in full)

    def short(q, a):
        z = _inner(q[0], jnp.asarray(0.0), 2)
        return jnp.stack([z - 0.9, 0.3 * (q[0] - 1.0)])

    x_s, _, _ = _run(bracketed_gauss_newton, short, x0, max_steps=60)
    assert abs(float(x_s[0]) - float(x_c[0])) > 1e-3


def test_a_hint_needs_the_aux():
    with pytest.raises(ValueError, match="carry0"):
        bracketed_gauss_newton(_cold, jnp.asarray([1.0]), None, rtol=1e-8, atol=1e-10, max_steps=5,
                               carry0=jnp.asarray(0.0))
