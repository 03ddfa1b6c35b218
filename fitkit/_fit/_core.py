"""The fit of one material as pure, traceable functions: scan, local solve, energy, diagnostics.

A fit runs in two phases, each one compiled program (``fitkit.fit`` and ``fitkit.fit_batch``
call them):

**Free phase** (:func:`fit_free`): the best model with non-negative scales and no energy
constraint.

1. *Scan.* For every start of ``_starts.grid_starts`` (the data-driven guess and a grid over the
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

Both phases end in :func:`diagnostics` (error measures, standard errors, the energy estimate,
the vanished-lobe check) in the common parameter layout of ``_params``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from .._geometry import dot, halfway
from .._lobes import BlinnPhong
from .._lobes.fresnel import schlick_fresnel
from .._model import Model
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
from ._energy import albedo_bound, albedo_estimate_and_bound
from ._linear import solve_linear
from ._losses import get_loss, get_robust, robustify
from ._options import FitOptions
from ._projection import budget, loss_weights, project_scales
from ._result import RESULTS, code_of, solution_code
from ._solvers import solve
from ._starts import grid_starts

#: energy share below which a specular lobe counts as vanished (see :func:`diagnostics`)
VANISHED_SHARE = 1e-4
#: a vanished lobe is flagged when a lobe at one of the probe widths would explain this share of the loss
VANISHED_GAIN = 0.05
#: Blinn–Phong exponents of the vanished-lobe probe (80° to 0.7° wide at half maximum)
PROBE_WIDTHS = (3.0, 30.0, 300.0, 3000.0)


# -- weights ---------------------------------------------------------------------------------------

def proxy_weights(loss, data: FitData):
    """W (Cw, N), samples last: the loss's weighted least-squares form at f = y.

    Exact for the projectable losses; for cbrt (r = ∛(f+δ) − ∛(y+δ)) the Gauss–Newton weight at
    the data, (dr/df)² = 1/(9 (y+δ)^{4/3}), and for log (r = log(1+f) − log(1+y)) 1/(1+y)².
    """
    y = jnp.maximum(data.y, 0.0)
    if loss in ("l2", "cosine", "relative"):
        return loss_weights(loss, data.y, data.wi[:, 2], data.w, data.delta)
    if loss == "cbrt":
        return (data.w[:, None] / (9.0 * (y + data.delta[None]) ** (4.0 / 3.0))).T
    if loss == "log":
        return (data.w[:, None] / (1.0 + y) ** 2).T
    raise ValueError(f"no least-squares form for loss {loss!r}")  # pragma: no cover - names checked


# -- bases ------------------------------------------------------------------------------------------

def _geometry(spec, data):
    """Each term's parameter-free geometry (``AbstractLobe.prepare``), valid for any shape parameters."""
    theta = jnp.zeros((spec.n_shape,), data.y.dtype)
    return tuple(lobe.prepare(data.wi, data.wo) for lobe in lobes_of(spec, naturals_of(spec, theta)))


def _bounds(spec, naturals, lobes, dtype, strict: bool):
    if not strict:
        return normalizers(spec, naturals, dtype)
    return jnp.stack([albedo_bound(t, lobe, dtype, nat) for t, lobe, nat in zip(spec.terms, lobes, naturals)])


def basis(spec, theta, geometry, *, strict: bool = False):
    """ψ (L, N): each lobe over its normalizer (free) or its albedo bound (strict), for shapes θ."""
    naturals = naturals_of(spec, theta)
    lobes = lobes_of(spec, naturals)
    rows = jnp.stack([lobe.evaluate_prepared(g) for lobe, g in zip(lobes, geometry)])
    return rows / _bounds(spec, naturals, lobes, theta.dtype, strict)[:, None]


class LinearLayout:
    """The terms of a spec at fixed nonlinear parameters, for ``_linear.solve_linear``.

    Non-polynomial lobes contribute a fixed row ψ_l = lobe / normalizer; each polynomial lobe its
    Bernstein basis β (with its Fresnel factor) and normalizers n, so ψ_l(b) = β·b / n·b.
    """

    def __init__(self, spec, theta, data: FitData, geometry):
        self.spec, self.theta = spec, theta
        naturals = naturals_of(spec, theta)
        lobes = lobes_of(spec, naturals)
        norm = normalizers(spec, naturals, theta.dtype)
        ok = (data.wi[:, 2] > 0) & (data.wo[:, 2] > 0)
        self.fixed, self.rows, self.poly_index, self.coeffs0 = [], [], [], []
        for l, (term, nat, lobe, g) in enumerate(zip(spec.terms, naturals, lobes, geometry)):
            fam = term.family
            if fam.linear:
                beta_rows, moments = fam.linear_basis(nat, term.degree, data.wi, data.wo, term.masking_name)
                if term.fresnel:
                    f = schlick_fresnel(dot(data.wi, halfway(data.wi, data.wo)), nat[-1])
                    beta_rows = beta_rows * f[None]
                free = fam.free_coefficients(term.degree)
                beta_rows = jnp.where(ok[None], beta_rows, 0.0)[free]
                self.rows.append((beta_rows, moments[free], fam.monotone))
                self.poly_index.append(l)
                self.coeffs0.append(nat[free])
                self.fixed.append(None)
            else:
                self.fixed.append(lobe.evaluate_prepared(g) / norm[l])
        self.is_poly = jnp.asarray([r is None for r in self.fixed])

    def psi(self, coeffs):
        rows, j = [], 0
        for fixed in self.fixed:
            if fixed is None:
                beta_rows, moments, _ = self.rows[j]
                b = coeffs[j]
                rows.append((b @ beta_rows) / jnp.maximum(b @ moments, jnp.finfo(b.dtype).tiny))
                j += 1
            else:
                rows.append(fixed)
        return jnp.stack(rows)

    def theta_with(self, coeffs):
        return theta_with(self.spec, self.theta, coeffs)


def theta_with(spec, theta, coeffs):
    """The shape vector θ with each polynomial lobe's coefficient raws set from ``coeffs`` (one per such lobe)."""
    parts, j = [], 0
    for term, sl in zip(spec.terms, spec.shape_slices()):
        raw = theta[sl]
        if term.family.linear:
            n_base = term.n_base
            base = term.family.coefficients_to_raw(coeffs[j], raw[:n_base], term.degree)
            raw = jnp.concatenate([base, raw[n_base:]])
            j += 1
        parts.append(raw)
    return jnp.concatenate(parts) if parts else theta


def linearised(loss, f, data: FitData):
    """(target ỹ (C, N), weights W (C, N)) of the Gauss–Newton step of a nonlinear loss at model values f (C, N):
    r(f') ≈ r(f) + r'(f)(f' − f), so ½Σ w r² ≈ ½Σ W (f' − ỹ)² with W = w r'(f)², ỹ = f − r(f)/r'(f)."""
    y = jnp.maximum(data.y.T, 0.0)
    fp = jnp.maximum(f, 0.0)
    if loss == "cbrt":
        delta = data.delta[:, None]
        r = jnp.cbrt(fp + delta) - jnp.cbrt(y + delta)
        d = (1.0 / 3.0) * (fp + delta) ** (-2.0 / 3.0)
    else:  # log
        r = jnp.log1p(fp) - jnp.log1p(y)
        d = 1.0 / (1.0 + fp)
    return fp - r / d, data.w[None] * d * d


#: Gauss–Newton rounds of the scan's linear solve for the cbrt and log losses (each: linearise at the
#: current model, solve every linear parameter exactly)
SCAN_GN_ROUNDS = 2


def scan(spec, opts: FitOptions, data: FitData, candidates):
    """For each candidate shape vector: (shapes with solved coefficients, scales t (L, C), objective).

    The linear parameters are solved exactly under the loss's least-squares form: the loss itself for
    l2, cosine and relative; for cbrt and log first at their Gauss–Newton weights at the data, then
    ``SCAN_GN_ROUNDS`` times re-linearised at the current model (weights at f = y alone overweight
    dark samples by (y + δ)^(−4/3): a sharp lobe spilling into them looked far worse than it is, and
    the scan ranked the wrong widths first on the Cornell paints). The objective is the loss itself.
    """
    W = proxy_weights(opts.loss, data)
    geometry = _geometry(spec, data)
    y = data.y.T
    gauss_newton = not opts.projectable and opts.loss in ("cbrt", "log")

    def one(theta):
        layout = LinearLayout(spec, theta, data, geometry)
        coeffs, t, obj = solve_linear(layout, y, W, None)
        if gauss_newton:
            # one traced round in a loop (an unrolled Python loop repeated the whole linear solve in the
            # compiled program once per round); the carry is the layout's θ and the solved values
            def round_(_, carry):
                layout_theta, coeffs, t = carry
                theta = theta_with(spec, layout_theta, coeffs)
                layout = LinearLayout(spec, theta, data, geometry)
                f = _combine(t, layout.psi(layout.coeffs0))
                target, Wk = linearised(opts.loss, f, data)
                coeffs, t, _ = solve_linear(layout, target, Wk, None)
                return theta, tuple(coeffs), t

            theta, coeffs, t = jax.lax.fori_loop(0, SCAN_GN_ROUNDS, round_, (theta, tuple(coeffs), t))
            coeffs = list(coeffs)
            layout = LinearLayout(spec, theta, data, geometry)
            f = _combine(t, layout.psi(coeffs))
            r = get_loss(opts.loss)(f.T, data.y, data.wi[:, 2], data.delta) * jnp.sqrt(data.w)[:, None]
            obj = 0.5 * jnp.sum(r * r)
        theta = layout.theta_with(coeffs)
        ok = jnp.isfinite(obj) & jnp.all(jnp.isfinite(theta)) & jnp.all(jnp.isfinite(t))
        return theta, t, jnp.where(ok, obj, jnp.inf)

    return jax.lax.map(one, candidates)


# -- local solves -----------------------------------------------------------------------------------

class _Projected(NamedTuple):
    geometry: tuple
    y: jax.Array  # (C, N)
    weights: jax.Array  # (Cw, N)
    sqrt_w: jax.Array


def _projected_data(spec, opts, data: FitData) -> _Projected:
    W = loss_weights(opts.loss, data.y, data.wi[:, 2], data.w, data.delta)
    return _Projected(_geometry(spec, data), data.y.T, W, jnp.sqrt(W))


def _combine(t, psi):
    """f (C, N) = tᵀ ψ, as a broadcast sum over the few lobes."""
    return jnp.sum(t[:, :, None] * psi[:, None, :], axis=0)


def projected_parts(spec, opts, theta, pdata: _Projected, *, strict: bool = False):
    """(t* (L, C), residual (C·N,)) of the variable-projection fit at shapes θ."""
    psi = basis(spec, theta, pdata.geometry, strict=strict)
    beta = budget(pdata.y.dtype, "strict") if strict else None
    t = project_scales(psi, pdata.y, pdata.weights, beta)
    return t, (pdata.sqrt_w * (_combine(t, psi) - pdata.y)).reshape(-1)


def _model_values(spec, raw, data, C, strict):
    """f (N, C) of a raw vector: common layout, or [shapes | ρ] in the budget layout when ``strict``."""
    if not strict:
        lobes, _, _, weights = lobes_and_scales(spec, raw, C)
    else:
        k = spec.n_shape
        naturals = naturals_of(spec, raw[:k])
        lobes = lobes_of(spec, naturals)
        A = _bounds(spec, naturals, lobes, raw.dtype, True)
        weights = budget_fractions(raw[k:].reshape(len(spec.terms), C)) / A[:, None]
    return Model(lobes, weights)(data.wi, data.wo)


def _loss_residual(opts, f, data, ratio, scale):
    r = get_loss(opts.loss)(f, data.y, data.wi[:, 2], data.delta) * jnp.sqrt(data.w)[:, None]
    return robustify(r, ratio, scale)


def _robust_scale(spec, opts, data, raw0, strict):
    ratio = get_robust(opts.robust)
    dtype = data.y.dtype
    if ratio is not None and opts.robust_scale is None:
        f = _model_values(spec, raw0, data, data.y.shape[-1], strict)
        r0 = _loss_residual(opts, f, data, None, None)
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
        return _loss_residual(opts, _model_values(spec, raw, d, C, strict), d, ratio, scale).reshape(-1)

    sol = solve(opts.solver, lambda q, d: (residual(q, d), None), raw0, data, rtol=rtol, atol=atol,
                max_steps=opts.max_steps, has_aux=True)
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


def solve_reduced(spec, opts, data, pdata: _Projected, theta0):
    """Levenberg–Marquardt on the nonlinear shape parameters alone; (shapes, t, loss, code, steps).

    Everything linear is solved exactly inside the residual: the scales by the QP of
    ``_projection``, the polynomial coefficients by ``_linear.solve_linear``, both differentiated
    through (forward mode, the "full" Jacobian of Golub & Pereyra 1973; holding the coefficients
    fixed in the derivative took lambert+poly4 on a Blinn truth 131 steps instead of 13, to the same
    optimum). A polynomial lobe is then searched along its cutoff (and f0) only, instead of
    crawling along the curved valley its Bernstein coefficients make under the softmax
    parametrisation (232 steps on a plastic campaign before). Uses ``pdata``'s weights: the loss
    itself for l2, cosine and relative, its Gauss–Newton form otherwise.
    """
    nonlinear, coefficient = _coefficient_positions(spec)
    if not coefficient:
        return solve_projected(spec, opts, data, pdata, theta0, strict=False)
    rtol, atol = opts.tolerances
    idx = jnp.asarray(nonlinear, jnp.int32)
    y = data.y.T

    def full(q):
        theta = theta0.at[idx].set(q) if nonlinear else theta0
        layout = LinearLayout(spec, theta, data, pdata.geometry)
        coeffs, _, _ = solve_linear(layout, y, pdata.weights, None)
        solved = layout.theta_with(coeffs)
        # the coefficient raws from the solve, the nonlinear raws (and their derivatives) from q
        return solved.at[idx].set(q) if nonlinear else solved

    if nonlinear:
        def residual(q, a):
            theta = full(q)
            t, r = projected_parts(spec, opts, theta, a)
            return r, (theta, t)

        sol = solve(opts.solver, residual, theta0[idx], pdata, rtol=rtol, atol=atol, max_steps=opts.max_steps,
                    has_aux=True)
        code, steps = solution_code(sol.result), sol.num_steps
        if sol.aux is not None:  # the solver's own values at its solution (see solve_projected)
            (theta, t), r = sol.aux, sol.residual
        else:
            theta = full(sol.value)
            t, r = projected_parts(spec, opts, theta, pdata)
    else:
        code, steps = jnp.asarray(code_of(RESULTS.successful)), jnp.asarray(0)
        theta = full(theta0[idx])
        t, r = projected_parts(spec, opts, theta, pdata)
    loss = 0.5 * jnp.sum(r * r)
    return theta, t, jnp.where(jnp.isfinite(loss), loss, jnp.inf), code, steps


def _true_loss(spec, opts, data, raw, scale):
    f = _model_values(spec, raw, data, data.y.shape[-1], False)
    r = _loss_residual(opts, f, data, get_robust(opts.robust), scale)
    loss = 0.5 * jnp.sum(r * r)
    return jnp.where(jnp.isfinite(loss), loss, jnp.inf)


def needs_polish(spec, opts) -> bool:
    """A joint solve after the reduced one: where the reduced problem is not exactly linear in the
    coefficients (Smith masking of a polynomial NDF: the basis is linearised at the start's shape)."""
    return any(t.family.linear and t.masking_name in ("smith", "correlated") for t in spec.terms)


def local_solve(spec, opts, data, theta0, t0):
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
        f0 = _model_values(spec, raw0, data, data.y.shape[-1], False).T
        target, W = linearised(opts.loss, f0, data)
    pdata = _Projected(_geometry(spec, data), target, W, jnp.sqrt(W))
    theta, t, loss, code, steps = solve_reduced(spec, opts, data, pdata, theta0)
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


def fit_strict(spec, opts: FitOptions, data: FitData, raw_free):
    """The strict phase from a free solution (module docstring): same outputs as :func:`fit_free`."""
    dtype = data.y.dtype
    k = spec.n_shape
    L = len(spec.terms)
    C = data.y.shape[-1]
    theta = raw_free[:k]
    lobes, naturals, norm, weights = lobes_and_scales(spec, raw_free, C)
    A = _bounds(spec, naturals, lobes, dtype, True)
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
    A = _bounds(spec, naturals, lobes, dtype, True)
    norm = normalizers(spec, naturals, dtype)
    raw = jnp.concatenate([theta, raw_scales(t / A[:, None], norm).reshape(-1)])
    return raw, loss, code, steps, scale


# -- diagnostics ------------------------------------------------------------------------------------

def _vanished(spec, opts, data, f, weights, estimates):
    """True when a specular lobe carries no energy while a lobe at one of ``PROBE_WIDTHS`` would explain
    ≥ ``VANISHED_GAIN`` of the remaining loss (probed with Blinn–Phong lobes, whatever the family)."""
    share = jnp.max(weights * estimates[:, None], axis=1)  # (L,)
    specular = jnp.asarray([t.specular for t in spec.terms])
    dead = jnp.any(specular & (share < VANISHED_SHARE))
    W = proxy_weights(opts.loss, data)  # (Cw, N)
    resid = (data.y - f).T  # (C, N)
    loss = 0.5 * jnp.sum(W * resid**2)

    def gain(n):
        psi = BlinnPhong(n)._eval(data.wi, data.wo) * ((data.wi[:, 2] > 0) & (data.wo[:, 2] > 0))
        num = jnp.maximum(jnp.sum(W * psi[None] * resid, axis=-1), 0.0)  # (C,)
        den = jnp.maximum(jnp.sum(W * psi[None] ** 2, axis=-1), jnp.finfo(f.dtype).tiny)
        return jnp.sum(0.5 * num**2 / den)

    best = jnp.max(jax.vmap(gain)(jnp.asarray(PROBE_WIDTHS, f.dtype)))
    return dead & (best > VANISHED_GAIN * loss)


def diagnostics(spec, opts: FitOptions, data: FitData, raw, loss, solver_code, steps, scale):
    """Error measures, standard errors, energy estimate and result code of a raw vector (common layout)."""
    dtype = data.y.dtype
    C = data.y.shape[-1]
    P = spec.n_params(C)
    ratio = get_robust(opts.robust)
    M = data.y.size

    def diag(q):
        lobes, naturals, norm, weights = lobes_and_scales(spec, q, C)
        f = Model(lobes, weights)(data.wi, data.wo)
        r = _loss_residual(opts, f, data, ratio, scale).reshape(-1)
        nat = jnp.concatenate(naturals + [weights.reshape(-1)])
        return jnp.concatenate([r, nat]), (f, nat, lobes, naturals, weights)

    Jfull, (f, natural, lobes, naturals, weights) = jax.jacfwd(diag, has_aux=True)(raw)
    J, G = Jfull[:M], Jfull[M:]
    JtJ = J.T @ J  # P × P only: an SVD of the M × P Jacobian may allocate M × M
    good = data.w > 0
    w = data.w
    y = data.y
    err = (f - y) * good[:, None]
    sw = jnp.sum(w)
    rmse = jnp.sqrt(jnp.sum(w[:, None] * err**2) / jnp.maximum(C * sw, 1e-30))
    c2 = data.wi[:, 2] ** 2
    rel_rmse = jnp.sqrt(jnp.sum((w * c2)[:, None] * err**2) / jnp.maximum(jnp.sum((w * c2)[:, None] * y**2), 1e-300))
    # one eigendecomposition gives the condition number and the pseudo-inverse (as pinv(hermitian=True))
    ev, V = jnp.linalg.eigh(JtJ)
    big = jnp.max(jnp.abs(ev))
    cond = big / jnp.maximum(jnp.min(jnp.abs(ev)), jnp.finfo(dtype).tiny)
    dof = jnp.maximum(data.n_valid * C - P, 1)
    sigma2 = 2.0 * loss / dof
    keep = jnp.abs(ev) > jnp.finfo(dtype).eps * P * big
    inv = jnp.where(keep, 1.0 / jnp.where(keep, ev, 1.0), 0.0)
    cov = sigma2 * (V * inv[None]) @ V.T
    stderr = jnp.sqrt(jnp.maximum(jnp.diag(G @ cov @ G.T), 0.0))
    pairs = [albedo_estimate_and_bound(t, lobe, dtype, nat) for t, lobe, nat in zip(spec.terms, lobes, naturals)]
    estimates = jnp.stack([e for e, _ in pairs])
    bounds = jnp.stack([b for _, b in pairs])
    max_alb = jnp.sum(estimates[:, None] * weights, axis=0)
    energy = jnp.sum(bounds[:, None] * weights, axis=0)  # ≤ 1 per channel: the strict constraint holds
    vanished = _vanished(spec, opts, data, f, weights, estimates) if spec.n_specular else jnp.asarray(False)

    too_few = data.n_valid * C < P
    # a width at the end of its range counts only for a lobe that carries energy: at zero weight a
    # lobe's shape has no effect and no gradient (whether that zero is right is the vanished check's)
    share = jnp.max(weights * estimates[:, None], axis=1)
    bound = jnp.any(jnp.stack([jnp.asarray(t.at_bound(raw[sl])) & (share[k] >= VANISHED_SHARE)
                               for k, (t, sl) in enumerate(zip(spec.terms, spec.shape_slices()))]))
    nonfinite = ~jnp.all(jnp.isfinite(raw)) | ~jnp.isfinite(loss)
    code_v = jnp.asarray(code_of(RESULTS.successful))
    code_v = jnp.where(vanished, code_of(RESULTS.lobe_vanished), code_v)
    code_v = jnp.where(bound, code_of(RESULTS.parameter_at_bound), code_v)
    code_v = jnp.where(solver_code != 0, solver_code, code_v)
    code_v = jnp.where(nonfinite, code_of(RESULTS.nonfinite), code_v)
    code_v = jnp.where(too_few, code_of(RESULTS.too_few_samples), code_v)
    code_v = jnp.where(data.code != 0, data.code, code_v)
    return dict(params=raw, result=code_v, iterations=steps, loss=loss, rmse=rmse, rel_rmse=rel_rmse,
                max_albedo=max_alb, energy=energy, stderr=stderr, natural=natural, condition_number=cond)


# -- the two programs -------------------------------------------------------------------------------

def fit_free_core(spec, opts: FitOptions, wi, wo, y, w):
    """Pure, traceable free phase of one material; a dict of arrays (see FitResult)."""
    data = prepare(wi, wo, y, w, opts.dtype)
    raw, loss, code, steps, scale = fit_free(spec, opts, data)
    return diagnostics(spec, opts, data, raw, loss, code, steps, scale)


def fit_strict_core(spec, opts: FitOptions, wi, wo, y, w, raw_free):
    """Pure, traceable strict phase of one material from a free solution ``raw_free``."""
    data = prepare(wi, wo, y, w, opts.dtype)
    raw, loss, code, steps, scale = fit_strict(spec, opts, data, jnp.asarray(raw_free, opts.dtype))
    out = diagnostics(spec, opts, data, raw, loss, code, steps, scale)
    return out
