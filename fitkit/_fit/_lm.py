"""Levenberg–Marquardt for the fitter's small problems: few parameters, many residuals.

A fitkit solve has at most a few dozen parameters (after variable projection usually 1–6) and
thousands of residuals, is run inside ``jit`` and ``vmap`` thousands of times, and is compiled
for every spec. This is MINPACK's method (Moré 1978; ``lmder``) in one ``lax.while_loop``:

- at every accepted point the Jacobian J and the residual r come from one ``jax.jacfwd``
  (P forward passes), and the damped normal equations (JᵀJ + λ D²) δ = −Jᵀr are solved by
  Cholesky (P × P);
- D = the running maximum of J's column norms (MINPACK's ``mode = 1`` scaling, Moré 1978 §6),
  so the damping acts on every parameter alike however differently they are scaled (a
  polynomial's cutoff and its coefficients differ by 10⁴ in column norm);
- λ₀ = τ · max(JᵀJ / D²) with τ = 1e-3, and λ is updated by the gain ratio
  ρ = actual / predicted reduction as in Nielsen (1999) (Madsen, Nielsen & Tingleff 2004,
  eq. 3.13): ρ > 0 accepts and scales λ by max(⅓, 1 − (2ρ − 1)³), a rejection multiplies it by
  ν (doubling each time);
- a step whose change of ½‖r‖² is within 64 ε of the loss is accepted (at the minimum the actual
  and predicted reductions are rounding noise; rejecting them only shrinks the region), and the
  solve stops on MINPACK's tests: ftol (actual and predicted reductions ≤ rtol · loss), xtol
  (‖Dδ‖ ≤ rtol · (‖Dx‖ + rtol)) or gtol (the scaled gradient ≤ atol).

It replaces optimistix's ``LevenbergMarquardt`` for the default solver: the same iterations on
the benchmark problems, and a compiled program 3× smaller (docs/fitting.md, Performance). The other
solvers (``dogleg``, ``gauss_newton``, ``bfgs``) are optimistix's.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

TAU = 1e-3
ROUNDING = 64.0


class LMState(NamedTuple):
    x: jax.Array
    r: jax.Array
    J: jax.Array
    loss: jax.Array
    D: jax.Array
    lam: jax.Array
    nu: jax.Array
    steps: jax.Array
    done: jax.Array
    converged: jax.Array


def levenberg_marquardt(residual_fn, x0, args, *, rtol, atol, max_steps: int):
    """Minimise ½‖residual_fn(x, args)‖² from ``x0``; returns (x, converged, steps).

    ``converged`` is False when ``max_steps`` ran out or the residual is not finite at the start.
    """
    dtype = x0.dtype
    eps = jnp.finfo(dtype).eps
    tiny = jnp.finfo(dtype).tiny

    def linearise(x):
        J, r = jax.jacfwd(lambda q: (residual_fn(q, args),) * 2, has_aux=True)(x)
        return r, J

    r0, J0 = linearise(x0)
    loss0 = 0.5 * jnp.sum(r0 * r0)
    D0 = jnp.sqrt(jnp.sum(J0 * J0, axis=0))
    D0 = jnp.where(D0 > 0, D0, 1.0)
    A0 = J0.T @ J0
    lam0 = TAU * jnp.max(jnp.diagonal(A0) / (D0 * D0))
    finite0 = jnp.isfinite(loss0) & jnp.all(jnp.isfinite(J0))
    state = LMState(x0, r0, J0, loss0, D0, jnp.where(finite0 & (lam0 > 0), lam0, 1.0), jnp.asarray(2.0, dtype),
                    jnp.asarray(0), ~finite0, jnp.asarray(False))

    def step(s: LMState) -> LMState:
        A = s.J.T @ s.J
        g = s.J.T @ s.r
        D2 = s.D * s.D
        M = A + s.lam * jnp.diag(D2)
        chol = jnp.linalg.cholesky(M)
        delta = -jax.scipy.linalg.cho_solve((chol, True), g)
        ok = jnp.all(jnp.isfinite(delta))
        delta = jnp.where(ok, delta, 0.0)
        x_new = s.x + delta
        r_new, J_new = linearise(x_new)
        loss_new = 0.5 * jnp.sum(r_new * r_new)
        loss_new = jnp.where(ok & jnp.isfinite(loss_new) & jnp.all(jnp.isfinite(J_new)), loss_new, jnp.inf)
        predicted = -(g @ delta + 0.5 * delta @ (A @ delta))
        actual = s.loss - loss_new
        rho = actual / jnp.where(predicted > 0, predicted, tiny)
        noise = jnp.abs(actual) <= ROUNDING * eps * s.loss
        accept = ok & jnp.isfinite(loss_new) & ((rho > 1e-4) | noise)
        # Nielsen's damping update on the gain ratio
        lam_good = s.lam * jnp.maximum(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
        lam = jnp.where(accept, jnp.where(noise & ~(rho > 1e-4), s.lam, lam_good), s.lam * s.nu)
        nu = jnp.where(accept, 2.0, s.nu * 2.0)
        x = jnp.where(accept, x_new, s.x)
        r = jnp.where(accept, r_new, s.r)
        J = jnp.where(accept, J_new, s.J)
        loss = jnp.where(accept, loss_new, s.loss)
        D = jnp.where(accept, jnp.maximum(s.D, jnp.sqrt(jnp.sum(J_new * J_new, axis=0))), s.D)
        # MINPACK's convergence tests (Moré, Garbow & Hillstrom 1980, §2)
        ftol = accept & (jnp.abs(actual) <= rtol * s.loss) & (predicted <= rtol * s.loss)
        xtol = accept & (jnp.linalg.norm(s.D * delta) <= rtol * (jnp.linalg.norm(s.D * s.x) + rtol))
        gtol = jnp.max(jnp.abs(g) / s.D) <= atol * jnp.maximum(jnp.sqrt(2.0 * s.loss), 1.0)
        stuck = ~jnp.isfinite(lam) | (lam > jnp.sqrt(jnp.finfo(dtype).max))
        converged = ftol | xtol | gtol | (loss <= tiny)
        return LMState(x, r, J, loss, D, lam, nu, s.steps + 1, converged | stuck, converged)

    def cond(s: LMState):
        return ~s.done & (s.steps < max_steps)

    out = jax.lax.while_loop(cond, step, state)
    return out.x, out.converged, out.steps
