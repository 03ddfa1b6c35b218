"""fitkit.fit: one energy-conserving lobe fit with optimistix.

The whole fit (data checks, data-driven initial guess, multi-start solve, diagnostics)
is one pure function of arrays, ``fit_core``, jitted with the spec and options
static; :func:`fit` wraps it for one material and ``fit_batch`` vmaps it.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._albedo import max_albedo as dense_max_albedo
from .._geometry import halfway
from .._model import Model
from .._samples import Samples
from .._spec import ModelSpec, parse_spec
from ._energy import MARGIN, albedo_bound, unit_bound
from ._losses import get_loss, get_robust, robustify
from ._projection import MAX_PROJECTED_LOBES, PROJECTABLE_LOSSES, budget, loss_weights, project_scales
from ._params import (
    at_bound,
    check_energy,
    fractions,
    lobes_and_scales,
    natural_names,
    raw_scales_from_fractions,
)
from ._result import RESULTS, FitResult, result_message
from ._solvers import check_solver, materialised_jacobian, solve

PRECISIONS = {"float64": jnp.float64, "float32": jnp.float32}
# "projected": scales solved exactly for the current shapes at every step (Golub & Pereyra 1973);
# "joint": scales optimised with the shapes; "auto": projected where the loss allows it and
# every term is closed-form (FitOptions.projected).
SCALE_METHODS = ("auto", "projected", "joint")
_TOL = {"float64": (1e-8, 1e-10), "float32": (1e-5, 1e-7)}
_SINGLE_INCIDENCE_RAD = math.radians(0.5)
_ENERGY_TOL = 1e-6


@dataclasses.dataclass(frozen=True)
class FitOptions:
    """Static (hashable) options of a fit; validated once at the boundary."""

    loss: str = "l2"
    robust: str | None = None
    robust_scale: float | None = None
    solver: str = "levenberg_marquardt"
    energy: str = "strict"
    restarts: int = 0
    precision: str = "float64"
    max_steps: int = 256
    rtol: float | None = None
    atol: float | None = None
    scales: str = "auto"

    def __post_init__(self):
        get_loss(self.loss)
        get_robust(self.robust)
        check_solver(self.solver)
        check_energy(self.energy)
        if self.precision not in PRECISIONS:
            raise ValueError(f"fit(precision={self.precision!r}) must be one of {tuple(PRECISIONS)}")
        if not isinstance(self.restarts, int) or self.restarts < 0:
            raise ValueError(f"fit(restarts={self.restarts!r}) must be an integer ≥ 0")
        if not isinstance(self.max_steps, int) or self.max_steps < 1:
            raise ValueError(f"fit(max_steps={self.max_steps!r}) must be an integer ≥ 1")
        if self.robust_scale is not None and not self.robust_scale > 0:
            raise ValueError(f"fit(robust_scale={self.robust_scale!r}) must be positive")
        if self.scales not in SCALE_METHODS:
            raise ValueError(f"fit(scales={self.scales!r}) must be one of {SCALE_METHODS}")
        if self.scales == "projected" and not self._projectable:
            raise ValueError(f"fit(scales='projected') needs a loss linear in the scales "
                             f"({', '.join(PROJECTABLE_LOSSES)}) and robust=None; got loss={self.loss!r}, "
                             f"robust={self.robust!r}; use scales='joint' or 'auto'")

    @property
    def _projectable(self) -> bool:
        return self.loss in PROJECTABLE_LOSSES and self.robust is None

    def projected(self, spec: ModelSpec) -> bool:
        """True when the scales are solved exactly per step (variable projection, ``_projection``)."""
        if self.scales == "joint":
            return False
        if self.scales == "projected" and len(spec.terms) > MAX_PROJECTED_LOBES:
            raise ValueError(f"fit(scales='projected') supports at most {MAX_PROJECTED_LOBES} lobes, "
                             f"got {len(spec.terms)} in '{spec}'")
        if self.scales == "projected":
            return True
        # "auto": projected for closed-form terms only. With Fresnel or microfacet terms the joint
        # path reached better minima on Cornell garnet_red (cosine loss, 3 starts: rel-RMSE
        # lambert+ndfpoly4:fresnel 0.081 joint vs 0.277 projected; ndfpoly2:fresnel 0.123 vs 0.311).
        closed = all(t.closed_form_max for t in spec.terms)
        return self._projectable and closed and len(spec.terms) <= MAX_PROJECTED_LOBES

    @property
    def dtype(self):
        return PRECISIONS[self.precision]

    @property
    def tolerances(self):
        rtol, atol = _TOL[self.precision]
        return (self.rtol or rtol, self.atol or atol)


def _restart_factor(s: int) -> float:
    """Exponent multipliers of the starts: 1, 4, 1/4, 16, 1/16, …"""
    if s == 0:
        return 1.0
    k = (s + 1) // 2
    return 4.0 ** (k if s % 2 else -k)


def data_code(wi, wo, y, w):
    """(cleaned weights, RESULTS code) of the data checks (traceable, per element)."""
    finite = jnp.all(jnp.isfinite(y), axis=-1) & jnp.all(jnp.isfinite(wi), axis=-1) & jnp.all(jnp.isfinite(wo), axis=-1)
    nonfinite = jnp.any(~finite & (w > 0))
    w = jnp.where(finite, w, 0.0)
    valid = w > 0
    y0 = jnp.where(finite[:, None], y, 0.0)
    zero = jnp.sum(jnp.where(valid[:, None], jnp.abs(y0), 0.0)) <= 0
    theta = jnp.arccos(jnp.clip(jnp.where(finite, wi[:, 2], 1.0), -1.0, 1.0))
    spread = jnp.max(jnp.where(valid, theta, -jnp.inf)) - jnp.min(jnp.where(valid, theta, jnp.inf))
    single = ~(spread >= _SINGLE_INCIDENCE_RAD)
    code = RESULTS.successful
    code = RESULTS.where(single, RESULTS.single_incidence, code)
    code = RESULTS.where(zero, RESULTS.all_zero_data, code)
    code = RESULTS.where(nonfinite, RESULTS.nonfinite_data, code)
    return w, code


def masked_quantile(y, valid, q, *, iterations: int = 20):
    """Per-column q-quantile of y (N, C) over the valid rows, by bisection on the count (traceable).

    A sort costs ~0.9 ms for 2000 × 3 values on XLA's CPU backend (measured: more than the
    whole solve of a lambert+blinn fit); 20 bisections of an O(N) count cost 0.058 ms and
    resolve the value to 2⁻²⁰ of the range. Fewer would do for a start, but the start moves:
    with 12 (0.05 ms) the joint lambert+ggx:fresnel+ggx fit of Cornell mystique (four fifths,
    cosine loss) ended at ½‖r‖² 7145 at a parameter bound instead of 97. NaN where no row is valid.
    """
    big = jnp.finfo(y.dtype).max
    lo = jnp.min(jnp.where(valid[:, None], y, big), axis=0)
    hi = jnp.max(jnp.where(valid[:, None], y, -big), axis=0)
    target = q * jnp.sum(valid)

    def step(_, bounds):
        lo, hi = bounds
        mid = 0.5 * (lo + hi)
        below = jnp.sum(valid[:, None] & (y <= mid[None]), axis=0)
        return jnp.where(below >= target, lo, mid), jnp.where(below >= target, mid, hi)

    # unrolled: the same bisections as one straight-line program (0.076 → 0.058 ms, bit-identical)
    lo, hi = jax.lax.fori_loop(0, iterations, step, (lo, hi), unroll=True)
    return jnp.where(jnp.any(valid), hi, jnp.nan)


def _lobe_starts(excess, valid, u, count: int, floor, separate: bool):
    """[(Blinn exponent n, peak (C,))] for ``count`` specular terms, sharpest first (traceable).

    Term 1: the brightest sample above the floor, n = ln ½ / ln cos θ½ with θ½ the widest
    halfway angle whose value is above half that peak. Each further term starts 4× wider at
    half the height of the one before (``separate=False``: a second lobe as the first one's
    tail), or (``separate=True``) the same as term 1 over the samples whose halfway angle is
    beyond 4 θ½ of the term before (a Blinn lobe is down to 2⁻¹⁶ there), at least 4× wider:
    a lobe under the first at its own width and height (a clear coat over metallic flakes).
    With no sample left there, the nested rule.
    """
    lum = jnp.mean(excess, axis=-1)
    tiny = 1e-6 * jnp.maximum(jnp.max(jnp.abs(floor)), 1e-12)
    theta = jnp.arccos(jnp.clip(u, -1.0, 1.0))
    region = valid
    out, prev = [], None
    for _ in range(count):
        masked = jnp.where(region, lum, -jnp.inf)
        k = jnp.argmax(masked)
        have = jnp.any(region) & jnp.isfinite(masked[k]) & (masked[k] > 0)
        above = region & (lum >= 0.5 * masked[k])
        u_half = jnp.clip(jnp.min(jnp.where(above, u, 1.0)), 0.05, 1.0 - 1e-6)
        n = jnp.clip(jnp.log(0.5) / jnp.log(u_half), 1.0, 1e4)
        peak = jnp.maximum(excess[k], tiny)
        if prev is not None:
            have = have & separate
            n = jnp.where(have, jnp.minimum(n, prev[0] / 4.0), prev[0] / 4.0)
            peak = jnp.where(have, peak, prev[1] / 2.0)
        out.append((n, peak))
        prev = (n, peak)
        half_width = jnp.arccos(0.5 ** (1.0 / n))  # of the exponent kept, cap included
        region = region & (theta > 4.0 * half_width)
    return out


def initial_guess(spec: ModelSpec, opts: FitOptions, wi, wo, y, w, start: int, *, shapes_only: bool = False,
                  separate: bool = False):
    """Data-driven starting point (traceable).

    Diffuse floor: the 10th percentile of each channel (ρ_d = π · floor). Peak: the
    brightest sample above the floor; width: the widest halfway angle whose value is
    above half the peak, giving a Blinn exponent n = ln ½ / ln cos θh. Further specular
    terms: :func:`_lobe_starts` (``separate`` picks its rule). Start ``start`` multiplies
    every exponent by ``_restart_factor(start)``. ``shapes_only``: the shape block alone
    (the projected fit solves the scales itself).
    """
    dtype = y.dtype
    valid = w > 0
    floor = jnp.nan_to_num(masked_quantile(y, valid, 0.1), nan=0.0)
    excess = jnp.where(valid[:, None], y - floor[None], -jnp.inf)
    u = halfway(wi, wo)[..., 2]
    n_specular = sum(term.name != "lambert" for term in spec.terms)
    starts = _lobe_starts(excess, valid, u, max(n_specular, 1), floor, separate)
    factor = _restart_factor(start)
    shapes, t_rows = [], []
    j = 0
    for term in spec.terms:
        if term.name == "lambert":
            raw = term.init_raw(starts[0][0] * factor, dtype)
            shapes.append(raw)
            t_rows.append(jnp.maximum(math.pi * floor, 1e-4 * jnp.max(starts[0][1])))
            continue
        n_j, peak_j = starts[j]
        raw = term.init_raw(n_j * factor, dtype)
        shapes.append(raw)
        j += 1
        if shapes_only:
            continue
        lobe = term.lobe_from_natural(term.natural(raw))
        z = jnp.array([0.0, 0.0, 1.0], dtype)
        top = jnp.maximum(lobe(z, z), 1e-12)
        t_rows.append(peak_j / top * albedo_bound(term, lobe, dtype))
    if shapes_only:
        return jnp.concatenate(shapes).astype(dtype) if shapes else jnp.zeros((0,), dtype)
    t = jnp.maximum(jnp.stack(t_rows), 1e-6)
    r = raw_scales_from_fractions(t, opts.energy)
    return jnp.concatenate(shapes + [r.reshape(-1)]).astype(dtype)


def _residual_parts(spec, opts, raw, args):
    wi, wo, y, w, delta = args
    C = y.shape[-1]
    lobes, _, _, weights = lobes_and_scales(spec, raw, C, opts.energy)
    f = Model(lobes, weights)(wi, wo)
    r = get_loss(opts.loss)(f, y, wi[:, 2], delta)
    return f, r * jnp.sqrt(w)[:, None]


def _lobes_at(spec, theta):
    return [term.lobe_from_natural(term.natural(theta[sl])) for term, sl in zip(spec.terms, spec.shape_slices())]


class _ProjectedData(NamedTuple):
    """The data of a projected fit in the layout the solver loop uses, computed once per fit.

    ``geometry``: each term's parameter-free geometry (``AbstractLobe.prepare``): the solver
    evaluates the basis at the same samples at every step, and with the halfway cosine and
    its logarithm hoisted out of the loop a step of lambert+blinn is one exp() per sample.
    ``y`` (C, N), ``weights`` W and ``sqrt_w`` √W (Cw, N): samples last (``_projection.gram``).
    """

    geometry: tuple
    y: jax.Array
    weights: jax.Array
    sqrt_w: jax.Array


def _projected_data(spec, opts, theta, wi, wo, y, w, delta) -> _ProjectedData:
    W = loss_weights(opts.loss, y, wi[:, 2], w, delta)
    geometry = tuple(lobe.prepare(wi, wo) for lobe in _lobes_at(spec, theta))
    return _ProjectedData(geometry, y.T, W, jnp.sqrt(W))


def _basis(spec, theta, geometry):
    """ψ (L, N): each lobe over its albedo bound, for the shape block θ (traceable)."""
    rows = [lobe.evaluate_prepared(g) / albedo_bound(term, lobe, theta.dtype)
            for term, lobe, g in zip(spec.terms, _lobes_at(spec, theta), geometry)]
    return jnp.stack(rows, axis=0)


def _combine(t, psi):
    """f (C, N) = tᵀ ψ, as a broadcast sum over the few lobes."""
    return jnp.sum(t[:, :, None] * psi[:, None, :], axis=0)


def _projected_parts(spec, opts, theta, data: _ProjectedData):
    """(t* (L, C), residual (C·N,)) of the variable-projection fit at shapes θ."""
    psi = _basis(spec, theta, data.geometry)
    t = project_scales(psi, data.y, data.weights, budget(data.y.dtype, opts.energy))
    return t, (data.sqrt_w * (_combine(t, psi) - data.y)).reshape(-1)


def _projected_jacobians(spec, opts, raw, data: _ProjectedData):
    """(JᵀJ (P, P), G (P, P), f (N, C), natural, bounds, weights) at ``raw`` for a projectable loss.

    J is the Jacobian of the residual √W (f − y) in the flat parameters (shapes, raw
    scales) — the matrix ``jax.jacfwd`` gives — and only JᵀJ is formed, block by block from
    its structure: f = Ψ(θ) t(r) with t the softmax (or exp) of the raw scales per channel,
    so ∂f/∂θ needs k JVPs of the basis at fixed t (``Js``, (C, k, N)), and ∂f_c/∂r_{·,c} =
    Ψᵀ ∂t_c/∂r_c touches channel c only (``D``, (C, L, N)): the scale block of JᵀJ is block
    diagonal by channel. That is N·(k² + kL + L²) products per channel instead of the
    (N·C) × P² of a dense J (measured: 0.11 → 0.05 ms per lambert+blinn fit). G =
    ∂(natural)/∂(raw), sample-free.
    """
    C, N = data.y.shape
    L = len(spec.terms)
    k = spec.n_shape
    theta, r = raw[:k], raw[k:].reshape(L, C)
    t = fractions(r, opts.energy)
    psi = _basis(spec, theta, data.geometry)
    f = _combine(t, psi)  # (C, N)
    W = data.weights  # (Cw, N), broadcasts over channels
    if opts.energy == "strict":  # t = softmax([r, 0])[:L]: ∂t_m/∂r_l = t_m (δ_ml − t_l)
        S = jnp.eye(L, dtype=t.dtype)[None] * t.T[:, :, None] - t.T[:, :, None] * t.T[:, None, :]
    else:  # t = exp(r)
        S = jnp.eye(L, dtype=t.dtype)[None] * t.T[:, :, None]
    D = jnp.sum(psi[None, :, None, :] * S[:, :, :, None], axis=1)  # (C, L, N): ∂f_{c,n}/∂r_{l,c}
    # scale block: channel c's L × L block Σ_n W D_l D_m on the diagonal
    B_rr = jnp.sum((W[:, None, None, :] * D[:, :, None, :]) * D[:, None, :, :], axis=-1)  # (C, L, L)
    rr = jnp.einsum("clm,cd->lcmd", B_rr, jnp.eye(C, dtype=f.dtype)).reshape(L * C, L * C)
    if k:
        Js = jnp.moveaxis(jax.jacfwd(lambda q: _combine(t, _basis(spec, q, data.geometry)))(theta), -1, 1)  # (C, k, N)
        WJs = W[:, None, :] * Js
        ss = jnp.sum(jnp.sum(WJs[:, :, None, :] * Js[:, None, :, :], axis=-1), axis=0)  # (k, k)
        sr = jnp.sum(WJs[:, :, None, :] * D[:, None, :, :], axis=-1)  # (C, k, L)
        sr = jnp.transpose(sr, (1, 2, 0)).reshape(k, L * C)  # column (l, c) = l·C + c
        JtJ = jnp.concatenate([jnp.concatenate([ss, sr], axis=1), jnp.concatenate([sr.T, rr], axis=1)], axis=0)
    else:
        JtJ = rr

    def nat_fn(q):
        _, naturals, bounds, weights = lobes_and_scales(spec, q, C, opts.energy)
        nat = jnp.concatenate(naturals + [weights.reshape(-1)])
        return nat, (nat, bounds, weights)

    G, (natural, bounds, weights) = jax.jacfwd(nat_fn, has_aux=True)(raw)
    return JtJ, G, f.T, natural, bounds, weights


def _raw_scales(t, energy):
    """Raw scale block (L, C) whose ``fractions`` give back the budget t (t ≥ 0, Σt < 1 when strict)."""
    small = jnp.finfo(t.dtype).tiny ** 0.5  # a scale at its bound 0: exp(−354) in float64
    tt = jnp.maximum(t, small)
    if energy == "strict":
        return jnp.log(tt) - jnp.log(jnp.maximum(1.0 - jnp.sum(t, axis=0, keepdims=True), small))
    return jnp.log(tt)


def fit_core(spec: ModelSpec, opts: FitOptions, wi, wo, y, w):
    """Pure, traceable fit of one material; returns a dict of arrays (see FitResult)."""
    dtype = opts.dtype
    wi, wo, y, w = (jnp.asarray(a, dtype) for a in (wi, wo, y, w))
    w, dcode = data_code(wi, wo, y, w)
    good = w > 0
    up = jnp.array([0.0, 0.0, 1.0], dtype)
    wi = jnp.where(good[:, None], wi, up)
    wo = jnp.where(good[:, None], wo, up)
    y = jnp.where(good[:, None], y, 0.0)
    C = y.shape[-1]
    P = spec.n_params(C)
    n_valid = jnp.sum(good)
    too_few = n_valid * C < P
    mean_y = jnp.sum(jnp.abs(y) * w[:, None], axis=0) / jnp.maximum(jnp.sum(w), 1e-30)
    delta = 1e-3 * mean_y + jnp.finfo(dtype).tiny
    ratio = get_robust(opts.robust)
    rtol, atol = opts.tolerances

    def make_residual(scale):
        def residual(raw, args):
            _, r = _residual_parts(spec, opts, raw, args)
            return robustify(r, ratio, scale).reshape(-1)
        return residual

    args = (wi, wo, y, w, delta)

    def one_start_projected(start, separate):
        theta0 = initial_guess(spec, opts, wi, wo, y, w, start, shapes_only=True, separate=separate)
        if spec.n_shape == 0:  # Lambert alone: nothing nonlinear left
            theta, code, steps = theta0, RESULTS.successful._value, jnp.asarray(0)
        else:
            residual = materialised_jacobian(lambda q, a: _projected_parts(spec, opts, q, a)[1])
            sol = solve(opts.solver, residual, theta0, data, rtol=rtol, atol=atol, max_steps=opts.max_steps,
                        scale_damping=True)
            theta, code, steps = sol.value, RESULTS.promote(sol.result)._value, sol.stats["num_steps"]
        # recomputed, not the solver's aux: optimistix's Gauss–Newton family returns the aux of the
        # previous accepted step (measured: losses off by up to 1e-9 relative)
        t, r = _projected_parts(spec, opts, theta, data)
        loss = 0.5 * jnp.sum(r * r)
        raw = jnp.concatenate([theta, _raw_scales(t, opts.energy).reshape(-1)])
        loss = jnp.where(jnp.isfinite(loss), loss, jnp.inf)
        return raw, loss, code, steps, jnp.asarray(1.0, dtype)

    def one_start(start, separate):
        raw0 = initial_guess(spec, opts, wi, wo, y, w, start, separate=separate)
        if ratio is not None and opts.robust_scale is None:
            _, r0 = _residual_parts(spec, opts, raw0, args)
            mad = 1.4826 * jnp.nanmedian(jnp.where(good[:, None], jnp.abs(r0), jnp.nan))
            scale = jnp.maximum(mad, 1e-12 * jnp.max(jnp.abs(r0)) + jnp.finfo(dtype).tiny)
        else:
            scale = jnp.asarray(opts.robust_scale or 1.0, dtype)
        residual = make_residual(scale)
        sol = solve(opts.solver, residual, raw0, args, rtol=rtol, atol=atol, max_steps=opts.max_steps)
        raw = sol.value
        r = residual(raw, args)
        loss = 0.5 * jnp.sum(r * r)
        loss = jnp.where(jnp.isfinite(loss), loss, jnp.inf)
        return raw, loss, RESULTS.promote(sol.result)._value, sol.stats["num_steps"], scale

    if opts.projected(spec):
        # the geometry depends on the lobe classes only: any shape parameters will do
        data = _projected_data(spec, opts, jnp.zeros((spec.n_shape,), dtype), wi, wo, y, w, delta)
    start_fn = one_start_projected if opts.projected(spec) else one_start
    # Two or more specular lobes: is the second the first one's tail or a lobe under it (coat over
    # flakes)? Neither start wins on the Cornell paints (docs/fitting.md), so both are solved.
    rules = (False, True) if sum(t.name != "lambert" for t in spec.terms) > 1 else (False,)
    starts = [start_fn(s, rule) for s in range(opts.restarts + 1) for rule in rules]
    losses = jnp.stack([s[1] for s in starts])
    best = jnp.argmin(losses)
    pick = lambda i: jnp.stack([s[i] for s in starts])[best]  # noqa: E731
    raw, loss, solver_code, steps, scale = (pick(i) for i in range(5))

    # Diagnostics: one trace of the model (residual, natural parameters and albedo bounds
    # together), so specs with a quadrature bound compile it once here, not five times.
    M = y.size

    def diag(q):
        lobes, naturals, bounds, weights = lobes_and_scales(spec, q, C, opts.energy)
        f = Model(lobes, weights)(wi, wo)
        r = get_loss(opts.loss)(f, y, wi[:, 2], delta) * jnp.sqrt(w)[:, None]
        r = robustify(r, ratio, scale).reshape(-1)
        nat = jnp.concatenate(naturals + [weights.reshape(-1)])
        return jnp.concatenate([r, nat]), (f, nat, bounds, weights)

    if opts.projected(spec):
        JtJ, G, f, natural, bounds, weights = _projected_jacobians(spec, opts, raw, data)
    else:
        Jfull, (f, natural, bounds, weights) = jax.jacfwd(diag, has_aux=True)(raw)
        J, G = Jfull[:M], Jfull[M:]
        JtJ = J.T @ J  # P × P only: an SVD of the M × P Jacobian may allocate M × M
    err = (f - y) * good[:, None]
    sw = jnp.sum(w)
    rmse = jnp.sqrt(jnp.sum(w[:, None] * err**2) / jnp.maximum(C * sw, 1e-30))
    c2 = wi[:, 2] ** 2
    rel_rmse = jnp.sqrt(jnp.sum((w * c2)[:, None] * err**2) / jnp.maximum(jnp.sum((w * c2)[:, None] * y**2), 1e-300))
    # one eigendecomposition gives the condition number and the pseudo-inverse (as pinv(hermitian=True))
    ev, V = jnp.linalg.eigh(JtJ)
    big = jnp.max(jnp.abs(ev))
    cond = big / jnp.maximum(jnp.min(jnp.abs(ev)), jnp.finfo(dtype).tiny)
    dof = jnp.maximum(n_valid * C - P, 1)
    sigma2 = 2.0 * loss / dof
    keep = jnp.abs(ev) > jnp.finfo(dtype).eps * P * big
    inv = jnp.where(keep, 1.0 / jnp.where(keep, ev, 1.0), 0.0)
    cov = sigma2 * (V * inv[None]) @ V.T
    stderr = jnp.sqrt(jnp.maximum(jnp.diag(G @ cov @ G.T), 0.0))
    # per-lobe max albedo: exact (closed form), the unit bound, or the quadrature bound / MARGIN
    per_lobe = jnp.stack([
        bounds[k] if (term.closed_form_max or unit_bound(term)) else bounds[k] / MARGIN
        for k, term in enumerate(spec.terms)
    ])
    max_alb = jnp.sum(per_lobe[:, None] * weights, axis=0)

    bound = at_bound(spec, raw)
    nonfinite = ~jnp.all(jnp.isfinite(raw)) | ~jnp.isfinite(loss)
    code_v = jnp.asarray(RESULTS.successful._value)
    code_v = jnp.where(bound, RESULTS.parameter_at_bound._value, code_v)
    code_v = jnp.where(solver_code != 0, solver_code, code_v)
    code_v = jnp.where(nonfinite, RESULTS.nonfinite._value, code_v)
    code_v = jnp.where(too_few, RESULTS.too_few_samples._value, code_v)
    code_v = jnp.where(dcode._value != 0, dcode._value, code_v)
    return dict(params=raw, result=code_v, iterations=steps, loss=loss, rmse=rmse, rel_rmse=rel_rmse,
                max_albedo=max_alb, stderr=stderr, natural=natural, condition_number=cond)


_fit_core_jit = jax.jit(fit_core, static_argnums=(0, 1))
_data_code_jit = jax.jit(lambda wi, wo, y, w: data_code(wi, wo, y, w)[1]._value)


def _hash_samples(samples: Samples) -> str:
    h = hashlib.sha256()
    for a in (samples.wi, samples.wo, samples.values, samples.weights):
        h.update(np.ascontiguousarray(np.asarray(a, dtype=np.float64)).tobytes())
    return "sha256:" + h.hexdigest()


def _spec_of(spec_or_model) -> ModelSpec:
    if isinstance(spec_or_model, (str, ModelSpec)):
        return parse_spec(spec_or_model)
    if isinstance(spec_or_model, Model):
        from .._model_file import spec_of_model

        return spec_of_model(spec_or_model)
    raise TypeError(f"fit(spec_or_model=...) must be a spec string, a ModelSpec or a fitkit.Model, "
                    f"got {type(spec_or_model).__name__}")


def fit(spec_or_model, samples: Samples, *, loss: str = "l2", robust: str | None = None,
        robust_scale: float | None = None, solver: str = "levenberg_marquardt", energy: str = "strict",
        restarts: int = 0, precision: str = "float64", max_steps: int = 256, rtol: float | None = None,
        atol: float | None = None, scales: str = "auto", throw: bool = True,
        check_energy: bool = True) -> FitResult:
    """Fit a sum of lobes to BRDF samples under the energy constraint.

    Parameters
    ----------
    spec_or_model : str, ModelSpec or Model
        ``"lambert+blinn"`` etc. (grammar in docs/fitting.md); a Model whose lobe types
        map to a spec (its values are not used as a start: the start is data-driven).
    samples : fitkit.Samples
    loss : {"l2", "cosine", "cbrt", "log", "relative"}
    robust : {None, "huber", "cauchy"}, robust_scale : float, optional
    solver : {"levenberg_marquardt", "dogleg", "gauss_newton", "bfgs"}
    energy : {"strict", "none"}
        ``"strict"``: max albedo over incidence ≤ 1 per channel, by construction.
    restarts : int
        Extra starts with exponents ×4, ×¼, ×16, …; the lowest loss wins.
    precision : {"float64", "float32"}
        Needs ``jax_enable_x64`` for float64 (the library never flips it).
    max_steps : int
    scales : {"auto", "projected", "joint"}
        ``"projected"``: variable projection (Golub & Pereyra 1973): the solver moves the
        shape parameters only and the per-channel scales are the exact constrained
        least-squares optimum at every step (``fitkit/_fit/_projection.py``); needs a loss
        linear in the scales (l2, cosine, relative) and no robust weighting. ``"joint"``:
        scales and shapes optimised together. ``"auto"`` (default): projected where allowed
        and every term has a closed-form albedo (no Fresnel, no microfacet term: those reached
        better minima jointly, docs/fitting.md).
    throw : bool
        Raise ``ValueError`` for bad data and ``RuntimeError`` for a failed fit; with
        ``throw=False`` the result carries the code and ``converged=False``.
    check_energy : bool
        For specs with microfacet or Fresnel terms, measure the fitted model's max
        albedo with the dense ``fitkit.max_albedo`` (≈ 1 s) and flag
        ``energy_violation`` above 1 + 1e-6. Other specs use the exact closed form.

    Returns
    -------
    FitResult

    References
    ----------
    Ngan, Durand & Matusik (2005), Experimental analysis of BRDF models, EGSR.
    Moré (1978), The Levenberg–Marquardt algorithm: implementation and theory.
    """
    t0 = time.perf_counter()
    spec = _spec_of(spec_or_model)
    opts = FitOptions(loss=loss, robust=robust, robust_scale=robust_scale, solver=solver, energy=energy,
                      restarts=restarts, precision=precision, max_steps=max_steps, rtol=rtol, atol=atol,
                      scales=scales)
    if not isinstance(samples, Samples):
        raise TypeError(f"fit(samples=...) must be a fitkit.Samples, got {type(samples).__name__}")
    if samples.values.ndim != 2:
        raise ValueError(f"fit(samples=...): expected one material (values of shape (N, C)), got shape "
                         f"{samples.values.shape}; use fitkit.fit_batch for a batch")
    if precision == "float64" and not jax.config.jax_enable_x64:
        raise ValueError("fit(precision='float64') needs jax.config.update('jax_enable_x64', True); "
                         "or pass precision='float32'")
    src = samples.provenance.source
    if throw:
        code = int(_data_code_jit(samples.wi, samples.wo, samples.values, samples.weights))
        if code != 0:
            raise ValueError(f"fit(samples={src!r}): {result_message(code)}")
    if precision == "float32" and jax.config.jax_enable_x64:
        # optimistix mixes float64 constants into float32 solves when x64 is on; run the
        # float32 fit in float32 mode (scoped: the global setting is left as it is).
        with jax.enable_x64(False):
            out = _fit_core_jit(spec, opts, *(np.asarray(a, np.float32) for a in
                                              (samples.wi, samples.wo, samples.values, samples.weights)))
            out = {k: np.asarray(v) for k, v in out.items()}
    else:
        out = _fit_core_jit(spec, opts, samples.wi, samples.wo, samples.values, samples.weights)
    out = {k: np.asarray(v) for k, v in out.items()}
    C = samples.n_channels
    model = spec.model(out["params"], C, channels=samples.channels, energy=energy)
    code = int(out["result"])
    max_alb = out["max_albedo"]
    closed = all(t.closed_form_max for t in spec.terms)
    if check_energy and not closed and np.all(np.isfinite(out["params"])):
        max_alb = np.asarray(dense_max_albedo(model).value)
        if code == 0 and np.any(max_alb > 1.0 + _ENERGY_TOL):
            code = int(RESULTS.energy_violation._value)
    result = FitResult(
        model=model, spec=spec, params=out["params"], converged=code == 0, result=code,
        iterations=int(out["iterations"]), loss=float(out["loss"]), rmse=float(out["rmse"]),
        rel_rmse=float(out["rel_rmse"]), max_albedo=max_alb, stderr=out["stderr"], natural=out["natural"],
        natural_names=natural_names(spec, C), condition_number=float(out["condition_number"]),
        wall_time=time.perf_counter() - t0, energy=energy, loss_name=loss, source=src,
        source_hash=_hash_samples(samples),
    )
    if throw and code != 0:
        raise RuntimeError(f"fit('{spec}', samples={src!r}) did not converge: {result.message} "
                           "(pass throw=False to get the result with its code)")
    return result
