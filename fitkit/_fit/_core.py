"""The fit of one material as pure, traceable functions: scan, local solve, energy, diagnostics.

A fit runs in two phases, each one compiled program (``fitkit.fit`` and ``fitkit.fit_batch``
call them):

**Free phase** (:func:`fit_free`): the best model with non-negative scales and no energy
constraint.

1. *Scan* (``_scan``). For every start of ``_starts.grid_starts`` (the data-driven guess and a grid over the
   lobes' widths and f0) the linear parameters — every scale, every polynomial lobe's Bernstein
   coefficients — are solved exactly (``_linear.solve_linear``) under the loss's Gauss–Newton
   weights at the data (the loss itself for l2, cosine and relative; the linearised residual for
   cbrt and log). A lobe that would carry no energy from a poor start is tried at every width
   before anything is decided.
2. *Local solve* from the best ``1 + restarts`` starts (two for specs whose starts are not
   reliable alone): Levenberg–Marquardt on the shapes with the scales projected out
   (``_projection``) when the loss is linear in the scales, else on shapes and scales together;
   the lowest loss wins.

**Strict phase** (:func:`fit_strict`), only when the free optimum breaks the energy constraint:
the free solution scaled into the budget is the start of a solve under the constraint (the
budget QP of ``_projection`` per step, or the softmax budget parametrisation of ``_params``),
with each lobe's tight albedo bound (``_energy.albedo_bound``). Where the free optimum is
feasible it *is* the constrained optimum, so the strict fit returns exactly it: same loss, no
basin of its own (before this split, the softmax budget let a Lambert term take the whole
budget on glossy data while the free fit found a feasible, much better optimum).

Both phases end in ``_diagnostics.diagnostics`` (error measures, standard errors, the energy estimate,
the vanished-lobe check) in the common parameter layout of ``_params``, compiled as a program of its own
(:func:`fit_diagnostics_core`) that the phases share: a fit that needs its strict phase compiles its
diagnostics once, not twice.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from .._params import (
    budget_fractions,
    budget_raw,
    lobes_and_scales,
    lobes_of,
    naturals_of,
    normalizers,
    raw_scales,
)
from ._data import FitData, prepare
from ._diagnostics import diagnostics
from ._linear import solve_linear
from ._losses import get_robust
from ._options import FitOptions
from ._projection import budget, loss_weights, project_scales
from ._result import RESULTS, code_of, solution_code
from ._scan import (
    LinearLayout,
    basis,
    combine,
    linear_coefficients,
    linearised,
    loss_residual,
    model_values,
    proxy_weights,
    scale_bounds,
    scan,
    spec_geometry,
)
from ._solvers import solve
from ._starts import grid_starts


class _Projected(NamedTuple):
    geometry: tuple
    y: jax.Array  # (C, N)
    weights: jax.Array  # (Cw, N)
    sqrt_w: jax.Array


def _projected_data(spec, opts, data: FitData) -> _Projected:
    W = loss_weights(opts.loss, data.y, data.wi[:, 2], data.w, data.delta)
    return _Projected(spec_geometry(spec, data), data.y.T, W, jnp.sqrt(W))


def projected_parts(spec, opts, theta, pdata: _Projected, *, strict: bool = False):
    """(t* (L, C), residual (C·N,)) of the variable-projection fit at shapes θ."""
    psi = basis(spec, theta, pdata.geometry, strict=strict)
    beta = budget(pdata.y.dtype, "strict") if strict else None
    t = project_scales(psi, pdata.y, pdata.weights, beta)
    return t, (pdata.sqrt_w * (combine(t, psi) - pdata.y)).reshape(-1)


def _robust_scale(spec, opts, data, raw0, strict):
    ratio = get_robust(opts.robust)
    dtype = data.y.dtype
    if ratio is not None and opts.robust_scale is None:
        f = model_values(spec, raw0, data, data.y.shape[-1], strict)
        r0 = loss_residual(opts, f, data, None, None)
        mad = 1.4826 * jnp.nanmedian(jnp.where((data.w > 0)[:, None], jnp.abs(r0), jnp.nan))
        return jnp.maximum(mad, 1e-12 * jnp.max(jnp.abs(r0)) + jnp.finfo(dtype).tiny)
    return jnp.asarray(opts.robust_scale or 1.0, dtype)


def solve_projected(spec, opts, data, pdata, theta0, *, strict: bool):
    """Local solve over the shapes; returns (shapes, t (L, C), loss, code, steps)."""
    rtol, atol = opts.tolerances
    if spec.n_shape == 0:
        theta, code, steps = theta0, jnp.asarray(code_of(RESULTS.successful)), jnp.asarray(0)
        t, r = projected_parts(spec, opts, theta, pdata, strict=strict)
    else:
        def residual(q, a):
            t, r = projected_parts(spec, opts, q, a, strict=strict)
            return r, t

        sol = solve(opts.solver, residual, theta0, pdata, rtol=rtol, atol=atol, max_steps=opts.max_steps,
                    has_aux=True)
        theta, code, steps = sol.value, solution_code(sol.result), sol.num_steps
        # the solver's own residual and scales at its solution where it keeps them (fitkit's LM); else
        # recomputed: optimistix's Gauss–Newton family returns the aux of the previous accepted step
        t, r = (sol.aux, sol.residual) if sol.aux is not None else projected_parts(spec, opts, theta, pdata,
                                                                                  strict=strict)
    loss = 0.5 * jnp.sum(r * r)
    return theta, t, jnp.where(jnp.isfinite(loss), loss, jnp.inf), code, steps


def solve_joint(spec, opts, data, raw0, scale, *, strict: bool):
    """Local solve over shapes and scales together; returns (raw, loss, code, steps)."""
    rtol, atol = opts.tolerances
    ratio = get_robust(opts.robust)
    C = data.y.shape[-1]

    def residual(raw, d):
        return loss_residual(opts, model_values(spec, raw, d, C, strict), d, ratio, scale).reshape(-1)

    # split: the shapes' and the scales' Jacobian columns taken apart (``_lm``), the scales' skipping the lobes
    sol = solve(opts.solver, lambda q, d: (residual(q, d), None), raw0, data, rtol=rtol, atol=atol,
                max_steps=opts.max_steps, has_aux=True, split=spec.n_shape)
    r = sol.residual if sol.residual is not None else residual(sol.value, data)
    loss = 0.5 * jnp.sum(r * r)
    return sol.value, jnp.where(jnp.isfinite(loss), loss, jnp.inf), solution_code(sol.result), \
        sol.num_steps


def _coefficient_positions(spec):
    """(positions of the nonlinear raws, positions of the polynomial-coefficient raws) in the shape vector."""
    nonlinear, coefficient, start = [], [], 0
    for term in spec.terms:
        n_coef = term.family.n_coefficient_raws(term.degree)
        coefficient += list(range(start, start + n_coef))
        nonlinear += list(range(start + n_coef, start + term.n_shape))
        start += term.n_shape
    return tuple(nonlinear), tuple(coefficient)


#: block-coordinate rounds of the exact linear solve inside a reduced step: from the start's coefficients
#: (every evaluation of a free or strict solve; the first of a warm-started one, and its final evaluation)
COLD_ROUNDS = 6
#: … and from the first-order prediction of the start's coefficients (the later trials of a warm-started solve)
WARM_ROUNDS = 2


def solve_reduced(spec, opts, data, pdata: _Projected, theta0, *, warm_rounds: int | None = None):
    """Levenberg–Marquardt on the nonlinear shape parameters alone; (shapes, t, loss, code, steps).

    Everything linear is solved exactly inside the residual: the scales by the QP of
    ``_projection``, the polynomial coefficients by ``_linear.solve_linear``, both differentiated
    through (forward mode, the "full" Jacobian of Golub & Pereyra 1973; holding the coefficients
    fixed in the derivative took lambert+poly4 on a Blinn truth 131 steps instead of 13, to the same
    optimum). A polynomial lobe is then searched along its cutoff (and f0) only, instead of
    crawling along the curved valley its Bernstein coefficients make under the softmax
    parametrisation (232 steps on a plastic campaign before). Uses ``pdata``'s weights: the loss
    itself for l2, cosine and relative, its Gauss–Newton form otherwise.

    ``warm_rounds`` (a warm-started solve, :func:`fit_warm`: a start next to the solution): with one nonlinear
    parameter, every trial after the first starts its linear solve from the start's coefficients moved to
    first order (carry + dcarry · Δx, anchored at the start, ``_bracket.Hint``), so that its primal and its
    tangent begin near their fixed point, and runs ``warm_rounds`` block-coordinate rounds instead of
    ``COLD_ROUNDS``. The solution is then evaluated once more with ``COLD_ROUNDS`` rounds from its own
    coefficients: the returned shapes, scales and loss are those of the full linear solve at its cutoff.
    Measured on 12 022 warm-started texels of a 256² lambert+poly4 capture (``WARM_ROUNDS`` = 2, back to back):
    0.33–0.39 against 0.49–0.58 ms per texel, the total loss 1.5·10⁻⁵ lower, 61 texels more than 10⁻⁶ above
    (8 more than 10⁻⁴, at most 3.9 %: other minima of the kinked loss) and 276 below (docs/scale.md). From the
    grid's far starts the prediction is poor: the free and strict phases keep ``COLD_ROUNDS`` at every trial.
    """
    nonlinear, coefficient = _coefficient_positions(spec)
    if not coefficient:
        return solve_projected(spec, opts, data, pdata, theta0, strict=False)
    rtol, atol = opts.tolerances
    idx = jnp.asarray(nonlinear, jnp.int32)
    y = data.y.T

    def full(q, start=None, rounds=COLD_ROUNDS):
        theta = theta0.at[idx].set(q) if nonlinear else theta0
        layout = LinearLayout(spec, theta, data, pdata.geometry)
        if start is not None:
            layout.coeffs0 = list(start)
        coeffs, _, _ = solve_linear(layout, y, pdata.weights, None, iterations=rounds)
        solved = layout.theta_with(coeffs)
        # the coefficient raws from the solve, the nonlinear raws (and their derivatives) from q
        return (solved.at[idx].set(q) if nonlinear else solved), tuple(coeffs)

    if len(nonlinear) == 1 and warm_rounds is not None:
        def residual(q, a, hint):
            moved = tuple(jnp.maximum(c + dc * (q[0] - hint.x), 0.0) for c, dc in zip(hint.carry, hint.dcarry))
            theta, coeffs = full(q, moved, jnp.where(hint.warm, warm_rounds, COLD_ROUNDS))
            t, r = projected_parts(spec, opts, theta, a)
            return r, coeffs, coeffs

        sol = solve(opts.solver, residual, theta0[idx], pdata, rtol=rtol, atol=atol, max_steps=opts.max_steps,
                    has_aux=True, piecewise=True, carry0=linear_coefficients(spec, theta0))
        code, steps = solution_code(sol.result), sol.num_steps
        # the full solve at the solution, from its coefficients (the bracketed search's aux; other solvers keep
        # none, and it starts from the start's)
        theta, _ = full(sol.value, sol.aux)
        t, r = projected_parts(spec, opts, theta, pdata)
    elif nonlinear:
        def residual(q, a):
            theta, _ = full(q)
            t, r = projected_parts(spec, opts, theta, a)
            return r, (theta, t)

        sol = solve(opts.solver, residual, theta0[idx], pdata, rtol=rtol, atol=atol, max_steps=opts.max_steps,
                    has_aux=True, piecewise=True)
        code, steps = solution_code(sol.result), sol.num_steps
        if sol.aux is not None:  # the solver's own values at its solution (see solve_projected)
            (theta, t), r = sol.aux, sol.residual
        else:
            theta, _ = full(sol.value)
            t, r = projected_parts(spec, opts, theta, pdata)
    else:
        code, steps = jnp.asarray(code_of(RESULTS.successful)), jnp.asarray(0)
        theta, _ = full(theta0[idx])
        t, r = projected_parts(spec, opts, theta, pdata)
    loss = 0.5 * jnp.sum(r * r)
    return theta, t, jnp.where(jnp.isfinite(loss), loss, jnp.inf), code, steps


def _true_loss(spec, opts, data, raw, scale):
    f = model_values(spec, raw, data, data.y.shape[-1], False)
    r = loss_residual(opts, f, data, get_robust(opts.robust), scale)
    loss = 0.5 * jnp.sum(r * r)
    return jnp.where(jnp.isfinite(loss), loss, jnp.inf)


def needs_polish(spec, opts) -> bool:
    """A joint solve after the reduced one: where the reduced problem is not exactly linear in the
    coefficients (Smith masking of a polynomial NDF: the basis is linearised at the start's shape)."""
    return any(t.family.linear and t.masking_name in ("smith", "correlated") for t in spec.terms)


def local_solve(spec, opts, data, theta0, t0, *, warm_rounds: int | None = None):
    """From a scan start: (raw in the common layout, loss, code, steps, robust scale).

    The reduced solve over the nonlinear parameters (:func:`solve_reduced`) on the loss's
    least-squares form: the loss itself for l2, cosine and relative; for cbrt and log (and robust
    weights) its Gauss–Newton form at the start's model (``linearised``; at the data, f = y, it moved
    a Cornell cayman fit from ½‖r‖² 13.8 to 24.4). Smith-masked polynomial NDFs, whose basis is a
    linearisation, then get a joint polish. For cbrt, log and robust weights the loss itself is solved
    jointly from both the scan start and the reduced solution: on the cayman cube-root fits neither
    won everywhere (lambert+poly4+poly2: 55.2 from the reduced solution against 75.3 from the start;
    lambert+poly4: 63.8 against 62.1). A solve never returns worse than its start.
    """
    dtype = data.y.dtype
    L = len(spec.terms)
    ones = jnp.ones((L,), dtype)
    raw0 = jnp.concatenate([theta0, raw_scales(t0, ones).reshape(-1)])
    scale = _robust_scale(spec, opts, data, raw0, False)
    if opts.scales == "joint":
        raw, loss, code, steps = solve_joint(spec, opts, data, raw0, scale, strict=False)
        loss0 = _true_loss(spec, opts, data, raw0, scale)
        keep = loss0 < loss
        return jnp.where(keep, raw0, raw), jnp.where(keep, loss0, loss), code, steps, scale
    if opts.projectable:
        W = proxy_weights(opts.loss, data)
        target = data.y.T
    else:
        f0 = model_values(spec, raw0, data, data.y.shape[-1], False).T
        target, W = linearised(opts.loss, f0, data)
    pdata = _Projected(spec_geometry(spec, data), target, W, jnp.sqrt(W))
    theta, t, loss, code, steps = solve_reduced(spec, opts, data, pdata, theta0, warm_rounds=warm_rounds)
    raw = jnp.concatenate([theta, raw_scales(t, ones).reshape(-1)])
    if opts.projectable and not needs_polish(spec, opts):
        return raw, loss, code, steps, scale
    if opts.projectable:  # Smith-masked polynomial NDF: polish the reduced solution
        loss = _true_loss(spec, opts, data, raw, scale)
        raw2, loss2, code2, steps2 = solve_joint(spec, opts, data, raw, scale, strict=False)
        better = loss2 < loss
        # the polish only improves a converged reduced solve; its own failure to settle within max_steps
        # (a crawl along the coefficients) is not the fit's failure, a non-finite end is
        code = jnp.where(better & (code2 == code_of(RESULTS.nonfinite)), code2, code)
        return (jnp.where(better, raw2, raw), jnp.where(better, loss2, loss), code, steps + steps2, scale)
    # cbrt, log, robust: the loss itself from both the scan start and the reduced solution, as one vmapped
    # solve; the lowest of the four points wins
    starts = jnp.stack([raw0, raw])
    raws, losses, codes, steps2 = jax.vmap(lambda r: solve_joint(spec, opts, data, r, scale, strict=False))(starts)
    start_losses = jax.vmap(lambda r: _true_loss(spec, opts, data, r, scale))(starts)
    cand = jnp.concatenate([starts, raws])
    cand_loss = jnp.concatenate([start_losses, losses])
    best = jnp.argmin(cand_loss)
    solved = jnp.where(best >= 2, codes[jnp.maximum(best - 2, 0)], jnp.asarray(code_of(RESULTS.successful)))
    code = jnp.where(solved == code_of(RESULTS.nonfinite), solved, code)
    return cand[best], cand_loss[best], code, steps + jnp.max(steps2), scale


def n_local_solves(spec, opts) -> int:
    """1 + restarts, and at least 2 where a single start is not reliable: more than one specular lobe,
    a Fresnel or microfacet term, or a polynomial lobe with a cutoff."""
    simple = spec.n_specular <= 1 and all(
        not t.fresnel and t.family.closed_form_max and not t.family.has_degree for t in spec.terms)
    return 1 + opts.restarts if simple else max(2, 1 + opts.restarts)


def fit_free(spec, opts: FitOptions, data: FitData):
    """The free phase (module docstring): (raw in the common layout, loss, code, steps, robust scale)."""
    dtype = data.y.dtype
    candidates = grid_starts(spec, data, dtype)
    thetas, ts, objs = scan(spec, opts, data, candidates)
    S = min(n_local_solves(spec, opts), candidates.shape[0])
    order = jnp.argsort(objs)[:S]
    # the S local solves as one vmapped solve: one compiled Levenberg–Marquardt loop, not S
    raws, losses, codes, steps, scales = jax.vmap(lambda th, t: local_solve(spec, opts, data, th, t))(
        thetas[order], ts[order])
    best = jnp.argmin(losses)
    return raws[best], losses[best], codes[best], steps[best], scales[best]


def fit_warm(spec, opts: FitOptions, data: FitData, starts):
    """The free phase from given starts instead of the grid: (raw, loss, code, steps, robust scale).

    ``starts`` (K, P) are solutions in the common layout (a neighbouring texel's, a coarser level's). The
    scan solves their linear parameters again for this data and ranks them with the data-driven start
    (so a start that is not finite, or from another material across an edge, loses to a better one); one
    local solve runs from the best. A spatially varying capture is fitted this way (``fitkit.fit_capture``):
    neighbours share a basin, and the grid's dozens of linear solves per texel are not needed.
    """
    dtype = data.y.dtype
    k = spec.n_shape
    given = starts[:, :k]
    own = grid_starts(spec, data, dtype)[:1]
    candidates = jnp.concatenate([jnp.where(jnp.isfinite(given), given, own), own])
    thetas, ts, objs = scan(spec, opts, data, candidates)
    best = jnp.argmin(objs)
    return local_solve(spec, opts, data, thetas[best], ts[best], warm_rounds=WARM_ROUNDS)


def fit_strict(spec, opts: FitOptions, data: FitData, raw_free):
    """The strict phase from a free solution (module docstring): same outputs as :func:`fit_free`."""
    dtype = data.y.dtype
    k = spec.n_shape
    L = len(spec.terms)
    C = data.y.shape[-1]
    theta = raw_free[:k]
    lobes, naturals, norm, weights = lobes_and_scales(spec, raw_free, C)
    A = scale_bounds(spec, naturals, lobes, dtype, True)
    t = weights * A[:, None]
    beta = budget(dtype, "strict")
    total = jnp.sum(t, axis=0, keepdims=True)
    t = t * jnp.minimum(1.0, 0.999 * beta / jnp.maximum(total, jnp.finfo(dtype).tiny))
    if opts.projected(spec):
        pdata = _projected_data(spec, opts, data)
        theta, t, loss, code, steps = solve_projected(spec, opts, data, pdata, theta, strict=True)
        scale = jnp.asarray(1.0, dtype)
    else:
        raw0 = jnp.concatenate([theta, budget_raw(t).reshape(-1)])
        scale = _robust_scale(spec, opts, data, raw0, True)
        raw, loss, code, steps = solve_joint(spec, opts, data, raw0, scale, strict=True)
        theta = raw[:k]
        t = budget_fractions(raw[k:].reshape(L, C))
    naturals = naturals_of(spec, theta)
    lobes = lobes_of(spec, naturals)
    A = scale_bounds(spec, naturals, lobes, dtype, True)
    norm = normalizers(spec, naturals, dtype)
    raw = jnp.concatenate([theta, raw_scales(t / A[:, None], norm).reshape(-1)])
    return raw, loss, code, steps, scale


# -- the programs -----------------------------------------------------------------------------------
# Each phase is one program of arrays that ends at its solution (raw in the common layout, loss, solver code,
# steps, robust scale); the diagnostics are a program of their own (:func:`fit_diagnostics_core`), which depends
# only on the spec, the loss, the robust weighting, the precision and the shapes: the free, warm and strict
# phases of a spec share it, and so do fits that differ in solver, restarts, step limits or tolerances.

def _solution(raw, loss, code, steps, scale):
    return dict(raw=raw, loss=loss, code=code, steps=steps, scale=scale)


def fit_free_core(spec, opts: FitOptions, wi, wo, y, w):
    """Pure, traceable free phase of one material: its solution (see :func:`fit_diagnostics_core`)."""
    data = prepare(wi, wo, y, w, opts.dtype)
    return _solution(*fit_free(spec, opts, data))


def fit_warm_core(spec, opts: FitOptions, wi, wo, y, w, starts):
    """Pure, traceable free phase of one material from given starts (K, P) (:func:`fit_warm`)."""
    data = prepare(wi, wo, y, w, opts.dtype)
    return _solution(*fit_warm(spec, opts, data, jnp.asarray(starts, opts.dtype)))


def fit_strict_core(spec, opts: FitOptions, wi, wo, y, w, raw_free):
    """Pure, traceable strict phase of one material from a free solution ``raw_free``."""
    data = prepare(wi, wo, y, w, opts.dtype)
    return _solution(*fit_strict(spec, opts, data, jnp.asarray(raw_free, opts.dtype)))


def diagnostic_options(opts: FitOptions) -> FitOptions:
    """The options :func:`fit_diagnostics_core` depends on (loss, robust weighting, precision), the rest default:
    one compiled diagnostics program per spec, loss, robust weighting, precision and shapes."""
    return FitOptions(loss=opts.loss, robust=opts.robust, precision=opts.precision)


def fit_diagnostics_core(spec, opts: FitOptions, wi, wo, y, w, raw, loss, code, steps, scale):
    """Pure, traceable end of every phase: a dict of arrays (see FitResult) from a phase's solution."""
    data = prepare(wi, wo, y, w, opts.dtype)
    return diagnostics(spec, opts, data, jnp.asarray(raw, opts.dtype), jnp.asarray(loss, opts.dtype), code, steps,
                       jnp.asarray(scale, opts.dtype))
