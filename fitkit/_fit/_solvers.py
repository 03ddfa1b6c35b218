"""Optimistix solvers selected by name, and one call that runs any of them.

Levenberg–Marquardt (Moré 1978), Powell's dogleg (Nocedal & Wright 2006, §4.1) and
Gauss–Newton run through ``optx.least_squares`` on the residual vector; BFGS
(Nocedal & Wright 2006, §6.1) through ``optx.minimise`` on ½‖r‖².
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import lineax as lx
import optimistix as optx
from equinox.internal import ω


class RoundingTolerantTrustRegion(optx.ClassicalTrustRegion):
    """optimistix's classical trust region, accepting steps whose loss change is rounding noise.

    The classical rule accepts a step when the true reduction is at least 1 % of the
    predicted one (Gould et al. 2005). At the minimum both are below the loss's floating-
    point resolution, so acceptance becomes a coin flip; every rejection shrinks the region
    and costs an iteration, and optimistix only tests convergence on accepted steps
    (measured: lambert+blinn batches took a median 6 and up to 23 iterations for a
    5-iteration problem). Here a step whose loss changes by no more than ``rounding``
    × the loss is also accepted — it cannot be told apart from an exact one — so the
    Cauchy test of the solver sees it and stops.
    """

    rounding: float = 64.0
    relative_damping: float | None = None

    def step(self, first_step, y, y_eval, f_info, f_eval_info, state):
        if self.relative_damping is not None:
            # First step: λ₀ = τ · max diag(J₀ᵀJ₀) (Madsen, Nielsen & Tingleff 2004, eq. 3.14) instead of
            # optimistix's λ₀ = 1 in the residual's units; the step size is 1/λ. Formed at every step
            # (selected on the first): one small product with a `materialised_jacobian` residual.
            J = f_eval_info.jac.as_matrix()
            top = jnp.max(jnp.sum(J * J, axis=0))
            ok = jnp.isfinite(top) & (top > 0)
            first = jnp.where(ok, 1.0 / (self.relative_damping * jnp.where(ok, top, 1.0)), 1.0)
            state = eqx.tree_at(lambda s: s.step_size, state,
                                jnp.where(first_step, first.astype(state.step_size.dtype), state.step_size))
        step_size, accept, result, new_state = super().step(first_step, y, y_eval, f_info, f_eval_info, state)
        f_min = f_info.as_min()
        noise = jnp.abs(f_eval_info.as_min() - f_min) <= self.rounding * jnp.finfo(f_min.dtype).eps * jnp.abs(f_min)
        rescued = noise & ~accept
        # a rescued step keeps the region's size (neither "good" nor "rejected")
        step_size = jnp.where(rescued, state.step_size, step_size)
        return step_size, accept | noise, result, eqx.tree_at(lambda s: s.step_size, new_state, step_size)


class LevenbergMarquardt(optx.AbstractGaussNewton):
    """Levenberg–Marquardt (Moré 1978) as ``optx.LevenbergMarquardt``, with three changes measured in
    benchmarks/bench_fit_batch.py: the damped normal equations (JᵀJ + λI)δ = −Jᵀr are solved by
    Cholesky (λ > 0 keeps them positive definite; the P × P factorisation is cheaper than the QR
    of the (M + P) × P augmented system: 64 fits × 2000 samples, lambert+blinn, warm 0.91 s vs
    1.45 s, same loss and iterations), steps at the rounding floor are accepted
    (:class:`RoundingTolerantTrustRegion`), and MINPACK's ``ftol`` test (:meth:`step`).
    """

    rtol: float
    atol: float
    norm: Callable = optx.max_norm
    descent: optx.DampedNewtonDescent = optx.DampedNewtonDescent(linear_solver=lx.Normal(lx.Cholesky()))
    search: optx.ClassicalTrustRegion = RoundingTolerantTrustRegion()
    verbose: Callable = lambda **kwargs: None  # noqa: E731

    def step(self, fn, y, args, options, state, tags):
        """optimistix's step, plus MINPACK's ``ftol`` test (Moré, Garbow & Hillstrom 1980, §2).

        optimistix stops when both the step and every residual's change (in the max norm) are
        below ``atol + rtol·|·|``, which a well-determined loss can satisfy long after it has
        settled. This also stops on an accepted step whose actual and predicted reductions of
        ½‖r‖² are both ≤ rtol × the loss (measured: 1000 projected lambert+blinn fits, median / max
        iterations 5 / 6 → 4 / 4, same losses). It does not shorten a genuine crawl: lambert+poly4
        on the 300-sample plastic campaign still takes 232 steps, each still gaining ~4e-8 of the
        loss along a curved valley of the Bernstein coefficients.
        """
        y_new, new_state, aux = super().step(fn, y, args, options, state, tags)
        accepted = new_state.num_accepted_steps > state.num_accepted_steps
        loss_old = 0.5 * jnp.sum(state.f_info.residual**2)
        loss_new = 0.5 * jnp.sum(new_state.f_info.residual**2)
        predicted = -self.search.predict_reduction((state.y_eval**ω - y**ω).ω, state.f_info)
        small = (loss_old - loss_new <= self.rtol * loss_old) & (predicted <= self.rtol * loss_old)
        settled = accepted & ~state.first_step & small
        return y_new, eqx.tree_at(lambda s: s.terminate, new_state, new_state.terminate | settled), aux


def materialised_jacobian(residual_fn):
    """``residual_fn(y, args)`` whose forward-mode derivative is one stored Jacobian matrix.

    optimistix linearises the residual at every trial point and then applies the linear map
    several times per step (materialising the damped normal equations, the transpose for
    Jᵀr, the predicted reduction), each a pass over every sample. For the few parameters of
    a projected fit it is cheaper to compute J once with ``jax.jacfwd`` (P pushes, together
    with the value) and let every later application be a small matrix product (measured in
    benchmarks/bench_fit_batch.py, docs/fitting.md). Derivatives with respect to ``args``
    are passed through (a JVP of ``residual_fn`` in ``args``).
    """

    @jax.custom_jvp
    def fn(y, args):
        return residual_fn(y, args)

    def is_zero(d):
        return isinstance(d, jax.custom_derivatives.SymbolicZero)

    def fn_jvp(primals, tangents):
        y, args = primals
        dy, dargs = tangents
        J, r = jax.jacfwd(lambda q: (residual_fn(q, args),) * 2, has_aux=True)(y)
        dr = jnp.zeros_like(r) if is_zero(dy) else J @ dy
        if not all(is_zero(d) for d in jax.tree_util.tree_leaves(dargs, is_leaf=is_zero)):
            dargs = jax.tree_util.tree_map(lambda d, a: jnp.zeros_like(a) if is_zero(d) else d,
                                           dargs, args, is_leaf=is_zero)
            dr = dr + jax.jvp(lambda a: residual_fn(y, a), (args,), (dargs,))[1]
        return r, dr

    fn.defjvp(fn_jvp, symbolic_zeros=True)
    return fn


SOLVER_METHODS = {
    "levenberg_marquardt": (LevenbergMarquardt, "least_squares"),  # Gauss–Newton (no damping) keeps QR
    "dogleg": (optx.Dogleg, "least_squares"),
    "gauss_newton": (optx.GaussNewton, "least_squares"),
    "bfgs": (optx.BFGS, "minimise"),
}


def check_solver(name):
    if name not in SOLVER_METHODS:
        raise ValueError(f"fit(solver={name!r}) must be one of {tuple(SOLVER_METHODS)}")


# Initial Levenberg–Marquardt damping relative to the curvature: λ₀ = τ · max diag(J₀ᵀJ₀)
# (Madsen, Nielsen & Tingleff 2004, "Methods for non-linear least squares problems", eq. 3.14).
_TAU = 1e-3


class Solved(NamedTuple):
    """The outcome of :func:`solve`: the solution, optimistix's result and the number of steps."""

    value: jax.Array
    result: optx.RESULTS
    num_steps: jax.Array


def solve(name, residual_fn, y0, args, *, rtol, atol, max_steps, scale_damping=False,
          scale_variables=False) -> Solved:
    """Run solver ``name`` (``throw=False``).

    ``scale_damping``: start Levenberg–Marquardt at λ₀ = τ · max diag(J₀ᵀJ₀)
    (``RoundingTolerantTrustRegion.relative_damping``) instead of optimistix's λ₀ = 1 in the
    residual's units: a problem whose JᵀJ is 1e-4 otherwise first takes 10⁴× too short steps
    and spends iterations growing the trust region (200 lambert+blinn fits: at most 6
    iterations unscaled, 4 scaled). The fit uses it for the projected (shape-only) problems;
    on the joint problems of glossy Cornell fits the near-Gauss–Newton first steps jumped to
    worse basins (mystique, lambert+ndfpoly4:fresnel, log loss: ½‖r‖² 15.05 scaled vs 4.13
    unscaled).

    ``scale_variables``: solve in the variables z = D⁻¹(y − y0) with D = diag(1/‖J₀ₖ‖), the column
    norms of the first Jacobian (MINPACK's ``mode=1`` scaling, Moré 1978, §6), so that the damping
    λI acts on every parameter alike. optimistix damps with λI in the raw variables; on a
    polynomial lobe (Bernstein raws and a cutoff whose columns differ by 10⁴ in norm) the
    unscaled solver's steps in the weak directions were below the ftol test and it stopped after
    2 steps at its start (lambert+poly4 on a Blinn n = 140 truth: ½‖r‖² 8.8e-3, against 7e-4 at the
    optimum).
    """
    check_solver(name)
    cls, kind = SOLVER_METHODS[name]
    if name == "levenberg_marquardt" and scale_damping:
        solver = cls(rtol=rtol, atol=atol, search=RoundingTolerantTrustRegion(relative_damping=_TAU))
    else:
        solver = cls(rtol=rtol, atol=atol)
    fn, start = residual_fn, y0
    if scale_variables and y0.shape[0]:
        J0 = jax.jacfwd(residual_fn)(y0, args)
        norms = jnp.sqrt(jnp.sum(J0 * J0, axis=0))
        ok = jnp.isfinite(norms) & (norms > 1e-6 * jnp.max(jnp.where(jnp.isfinite(norms), norms, 0.0)))
        D = jnp.where(ok, 1.0 / jnp.where(ok, norms, 1.0), 1.0)

        def fn(z, a):
            return residual_fn(y0 + D * z, a)

        start = jnp.zeros_like(y0)
    if kind == "least_squares":
        sol = optx.least_squares(fn, solver, start, args, max_steps=max_steps, throw=False)
    else:
        def objective(y, a):
            r = fn(y, a)
            return 0.5 * jnp.sum(r * r)

        sol = optx.minimise(objective, solver, start, args, max_steps=max_steps, throw=False)
    value = y0 + D * sol.value if (scale_variables and y0.shape[0]) else sol.value
    return Solved(value, sol.result, sol.stats["num_steps"])
