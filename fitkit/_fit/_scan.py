"""The scan of a fit, and the linear structure it rests on.

For every start of ``_starts.grid_starts`` the linear parameters — every scale, every polynomial lobe's
Bernstein coefficients — are solved exactly (``_linear.solve_linear``) under the loss's Gauss–Newton
weights at the data (:func:`proxy_weights`: the loss itself for l2, cosine and relative; the linearised
residual for cbrt and log). :func:`basis` and :class:`LinearLayout` give a spec's model as a linear map
of those parameters at fixed shapes; :func:`model_values` and :func:`loss_residual` evaluate a raw vector
in either parameter layout (``fitkit._fit._core`` runs the local solves from the scan's best starts).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .._geometry import dot, halfway
from .._lobes.fresnel import schlick_fresnel
from .._model import Model
from .._params import (
    budget_fractions,
    lobes_of,
    naturals_of,
    normalizers,
)
from ._data import FitData
from ._energy import albedo_bound
from ._linear import solve_linear
from ._losses import get_loss, robustify
from ._options import FitOptions
from ._projection import loss_weights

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

def spec_geometry(spec, data):
    """Each term's parameter-free geometry (``AbstractLobe.prepare``), valid for any shape parameters."""
    theta = jnp.zeros((spec.n_shape,), data.y.dtype)
    return tuple(lobe.prepare(data.wi, data.wo) for lobe in lobes_of(spec, naturals_of(spec, theta)))


def scale_bounds(spec, naturals, lobes, dtype, strict: bool):
    if not strict:
        return normalizers(spec, naturals, dtype)
    return jnp.stack([albedo_bound(t, lobe, dtype, nat) for t, lobe, nat in zip(spec.terms, lobes, naturals)])


def basis(spec, theta, geometry, *, strict: bool = False):
    """ψ (L, N): each lobe over its normalizer (free) or its albedo bound (strict), for shapes θ."""
    naturals = naturals_of(spec, theta)
    lobes = lobes_of(spec, naturals)
    rows = jnp.stack([lobe.evaluate_prepared(g) for lobe, g in zip(lobes, geometry)])
    return rows / scale_bounds(spec, naturals, lobes, theta.dtype, strict)[:, None]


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
        self.fixed, self.rows, self.poly_index = [], [], []
        self.coeffs0 = list(linear_coefficients(spec, theta))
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


def linear_coefficients(spec, theta) -> tuple:
    """Each polynomial lobe's free Bernstein coefficients at θ (``LinearLayout.coeffs0``, the linear solve's start)."""
    return tuple(nat[term.family.free_coefficients(term.degree)]
                 for term, nat in zip(spec.terms, naturals_of(spec, theta)) if term.family.linear)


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
    geometry = spec_geometry(spec, data)
    y = data.y.T
    gauss_newton = not opts.projectable and opts.loss in ("cbrt", "log")
    y_energy = 0.5 * jnp.sum(W * y * y)  # the objective's constant part, once for every candidate

    def one(theta):
        layout = LinearLayout(spec, theta, data, geometry)
        coeffs, t, obj = solve_linear(layout, y, W, None, y_energy=y_energy)
        if gauss_newton:
            # one traced round in a loop (an unrolled Python loop repeated the whole linear solve in the
            # compiled program once per round); the carry is the layout's θ and the solved values
            def round_(_, carry):
                layout_theta, coeffs, t = carry
                theta = theta_with(spec, layout_theta, coeffs)
                layout = LinearLayout(spec, theta, data, geometry)
                f = combine(t, layout.psi(layout.coeffs0))
                target, Wk = linearised(opts.loss, f, data)
                coeffs, t, _ = solve_linear(layout, target, Wk, None)
                return theta, tuple(coeffs), t

            theta, coeffs, t = jax.lax.fori_loop(0, SCAN_GN_ROUNDS, round_, (theta, tuple(coeffs), t))
            coeffs = list(coeffs)
            layout = LinearLayout(spec, theta, data, geometry)
            f = combine(t, layout.psi(coeffs))
            r = get_loss(opts.loss)(f.T, data.y, data.wi[:, 2], data.delta) * jnp.sqrt(data.w)[:, None]
            obj = 0.5 * jnp.sum(r * r)
        theta = layout.theta_with(coeffs)
        ok = jnp.isfinite(obj) & jnp.all(jnp.isfinite(theta)) & jnp.all(jnp.isfinite(t))
        return theta, t, jnp.where(ok, obj, jnp.inf)

    return jax.lax.map(one, candidates)


# -- local solves -----------------------------------------------------------------------------------

def model_values(spec, raw, data, C, strict):
    """f (N, C) of a raw vector: common layout, or [shapes | ρ] in the budget layout when ``strict``.

    ``raw`` may also be the pair (shapes, scale raws): a Jacobian taken with respect to one block then does not
    carry tangents through the other (``_lm``'s ``split``: slicing one vector sends every column's tangent, zeros
    included, through every lobe)."""
    k = spec.n_shape
    theta, scales = raw if isinstance(raw, tuple) else (raw[:k], raw[k:])
    naturals = naturals_of(spec, theta)
    lobes = lobes_of(spec, naturals)
    r = scales.reshape(len(spec.terms), C)
    if not strict:
        weights = jnp.exp(r) / normalizers(spec, naturals, theta.dtype)[:, None]
    else:
        A = scale_bounds(spec, naturals, lobes, theta.dtype, True)
        weights = budget_fractions(r) / A[:, None]
    return Model(lobes, weights)(data.wi, data.wo)


def loss_residual(opts, f, data, ratio, scale):
    r = get_loss(opts.loss)(f, data.y, data.wi[:, 2], data.delta) * jnp.sqrt(data.w)[:, None]
    return robustify(r, ratio, scale)




def combine(t, psi):
    """f (C, N) = tᵀ ψ, as a broadcast sum over the few lobes."""
    return jnp.sum(t[:, :, None] * psi[:, None, :], axis=0)
