"""Levenberg–Marquardt for the fitter's small problems: few parameters, many residuals.

A fitkit solve has at most a few dozen parameters (after variable projection usually 1–6) and
thousands of residuals, is run inside ``jit`` and ``vmap`` thousands of times, and is compiled
for every spec. This is MINPACK's method (Moré 1978; ``lmder``) in one ``lax.while_loop``:

- at every accepted point the Jacobian J and the residual r come from ``jax.jacfwd`` (P forward
  passes; a fit's shapes and scales as two blocks, :func:`linearisation`), and the damped normal equations (JᵀJ + λ D²) δ = −Jᵀr (P × P, positive
  definite) are solved by elimination without pivoting (``_small.solve``: as array operations over the
  batch, where LAPACK's Cholesky ran lane after lane);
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

from ._small import solve

TAU = 1e-3
ROUNDING = 64.0


class LMState(NamedTuple):
    x: jax.Array
    r: jax.Array
    A: jax.Array  # JᵀJ at x
    g: jax.Array  # Jᵀr at x
    loss: jax.Array
    D: jax.Array
    lam: jax.Array
    nu: jax.Array
    steps: jax.Array
    done: jax.Array
    converged: jax.Array
    aux: object


def linearisation(residual_fn, x0, args, has_aux: bool, split: int | None = None):
    """(linearise, zero residual, zero aux) of ``residual_fn`` for a solver's loop state.

    ``linearise(x)`` is (r, J, aux) from one ``jax.jacfwd`` (aux None without ``has_aux``); the zeros
    have the shapes of r and aux at ``x0`` (traced abstractly, not evaluated), for the state before the
    loop's first pass evaluates x0.

    ``split`` = s (0 < s < P): ``residual_fn`` also takes the pair (x[:s], x[s:]), and J is two ``jacfwd``, each
    block's columns with the other block held constant. A fit's shapes and scales (``_core.solve_joint``): the
    scales' tangents then run through the weights and the final sum only, where one ``jacfwd`` of the vector
    sent all P tangents through every lobe.

    ``with_aux`` is jitted so that JAX traces the residual once: the shapes of r and aux come from tracing it
    (``jax.eval_shape``), and the loop body's ``jacfwd`` reuses that trace (JAX caches a jitted function's
    jaxpr by its argument types) instead of tracing the Python code again under the transformation. The
    compiled program is the same (XLA inlines the call); tracing a free program took 10–20 % less (a session
    script, 24 Dec 2026, 384 × 3 samples: lambert+poly4 with the cube-root loss 2.73–2.86 → 2.28–2.34 s,
    lambert+ggx:fresnel+ggx 1.67–1.74 → 1.34–1.46 s; with the cosine loss 1.70–1.77 → 1.50–1.51 s and
    0.82 → 0.65–0.67 s).
    """
    @jax.jit
    def with_aux(q):
        out = residual_fn(q, args)
        return out if has_aux else (out, None)

    def linearise(x):
        def both(q):
            r, aux = with_aux(q)
            return r, (r, aux)

        if split is None or not 0 < split < x.shape[0]:
            J, (r, aux) = jax.jacfwd(both, has_aux=True)(x)
            return r, J, aux
        head, tail = x[:split], x[split:]
        J_tail, (r, aux) = jax.jacfwd(lambda b: both((head, b)), has_aux=True)(tail)
        J_head = jax.jacfwd(lambda a: with_aux((a, tail))[0])(head)
        return r, jnp.concatenate([J_head, J_tail], axis=1), aux

    r_shape, aux_shape = jax.eval_shape(with_aux, x0)
    zero_r = jnp.zeros(r_shape.shape, x0.dtype)
    zero_aux = jax.tree_util.tree_map(lambda a: jnp.zeros(a.shape, a.dtype), aux_shape)
    return linearise, zero_r, zero_aux


def levenberg_marquardt(residual_fn, x0, args, *, rtol, atol, max_steps: int, has_aux: bool = False,
                        split: int | None = None):
    """Minimise ½‖residual_fn(x, args)‖² from ``x0``; returns (x, converged, steps).

    ``converged`` is False when ``max_steps`` ran out or the residual is not finite at the start.
    With ``has_aux``, ``residual_fn`` returns (residual, aux) and the result is
    (x, converged, steps, residual, aux), the last two at the returned x: a caller need not evaluate
    its residual (and whatever it solved inside it) once more after the solve. ``split``: see
    :func:`linearisation`.
    """
    dtype = x0.dtype
    eps = jnp.finfo(dtype).eps
    tiny = jnp.finfo(dtype).tiny
    linearise, zero_r, zero_aux = linearisation(residual_fn, x0, args, has_aux, split)

    # The residual and its Jacobian are traced once, inside the loop: the first pass evaluates x0
    # (``steps`` = −1, accepted unconditionally, sets D₀ and λ₀), every later pass a trial step. Tracing
    # ``linearise`` outside the loop as well doubled the compiled program (the Jacobian of a fit's
    # residual runs through its exact linear solves) for the same arithmetic.
    # The state keeps JᵀJ and Jᵀr (P × P and P), formed once where J is evaluated, not J itself (N × P): a
    # rejected step then selects P² + P numbers instead of N·P, and no step forms them again from the state.
    P = x0.shape[0]
    state = LMState(x0, zero_r, jnp.zeros((P, P), dtype), jnp.zeros((P,), dtype), jnp.asarray(jnp.inf, dtype),
                    jnp.ones((P,), dtype), jnp.asarray(1.0, dtype), jnp.asarray(2.0, dtype),
                    jnp.asarray(-1), jnp.asarray(False), jnp.asarray(False), zero_aux)

    def step(s: LMState) -> LMState:
        first = s.steps < 0
        A, g = s.A, s.g
        D2 = s.D * s.D
        M = A + s.lam * jnp.diag(D2)
        delta = -solve(M, g)  # M is positive definite (λ > 0, D > 0): elimination without pivoting
        ok = jnp.all(jnp.isfinite(delta)) | first
        delta = jnp.where(ok & ~first, delta, 0.0)
        x_new = s.x + delta
        r_new, J_new, aux_new = linearise(x_new)
        A_new, g_new = J_new.T @ J_new, J_new.T @ r_new
        norms_new = jnp.sqrt(jnp.sum(J_new * J_new, axis=0))
        loss_new = 0.5 * jnp.sum(r_new * r_new)
        finite_new = jnp.isfinite(loss_new) & jnp.all(jnp.isfinite(J_new))
        loss_new = jnp.where(ok & finite_new, loss_new, jnp.inf)
        # the start: D₀ = J's column norms (1 where zero), λ₀ = τ · max(JᵀJ / D²); a start whose residual
        # or Jacobian is not finite ends the solve there, not converged
        D0 = jnp.where(norms_new > 0, norms_new, 1.0)
        lam0 = TAU * jnp.max(jnp.diagonal(A_new) / (D0 * D0))
        start = LMState(x0, r_new, A_new, g_new, 0.5 * jnp.sum(r_new * r_new), D0,
                        jnp.where(finite_new & (lam0 > 0), lam0, 1.0), jnp.asarray(2.0, dtype), jnp.asarray(0),
                        ~finite_new, jnp.asarray(False), aux_new)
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
        A_kept = jnp.where(accept, A_new, s.A)
        g_kept = jnp.where(accept, g_new, s.g)
        loss = jnp.where(accept, loss_new, s.loss)
        aux = jax.tree_util.tree_map(lambda a, b: jnp.where(accept, a, b), aux_new, s.aux)
        D = jnp.where(accept, jnp.maximum(s.D, norms_new), s.D)
        # MINPACK's convergence tests (Moré, Garbow & Hillstrom 1980, §2)
        ftol = accept & (jnp.abs(actual) <= rtol * s.loss) & (predicted <= rtol * s.loss)
        xtol = accept & (jnp.linalg.norm(s.D * delta) <= rtol * (jnp.linalg.norm(s.D * s.x) + rtol))
        gtol = jnp.max(jnp.abs(g) / s.D) <= atol * jnp.maximum(jnp.sqrt(2.0 * s.loss), 1.0)
        stuck = ~jnp.isfinite(lam) | (lam > jnp.sqrt(jnp.finfo(dtype).max))
        converged = ftol | xtol | gtol | (loss <= tiny)
        later = LMState(x, r, A_kept, g_kept, loss, D, lam, nu, s.steps + 1, converged | stuck, converged, aux)
        return jax.tree_util.tree_map(lambda a, b: jnp.where(first, a, b), start, later)

    def cond(s: LMState):
        return ~s.done & (s.steps < max_steps)

    out = jax.lax.while_loop(cond, step, state)
    if has_aux:
        return out.x, out.converged, out.steps, out.r, out.aux
    return out.x, out.converged, out.steps
