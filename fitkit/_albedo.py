"""Directional albedo by quadrature, its maximum over incidence, and normalization.

The directional albedo of a BRDF f at incidence θi is

    a(θi) = ∫_{H²} f(wi, wo) cos θo dωo.

fitkit integrates it in polar coordinates centred on the lobe's peak, so the grid
follows the lobe however sharp it is (a fixed coarse grid misses a highlight of
exponent 10⁴, whose width is about 0.01 rad):

- the ``"halfway"`` frame (lobes in N·H, microfacet lobes): polar angle θh of the
  halfway vector H around the normal, wo = 2(wi·H)H − wi, dωo = 4 (wi·H) dωh;
- the ``"reflect"`` frame (lobes in R·V, Lambert): polar angle ψ of wo around the
  mirror direction R.

In both, the horizon cos θo > 0 is an azimuth limit in closed form, cos β > c(ρ), so
the integrand has no jump inside the domain; the polar axis is cut into panels that
grade geometrically from the lobe's width, with extra panels at the polynomial
cutoffs and at the two polar angles where the azimuth limit is singular; each panel
gets Gauss–Legendre nodes. Sums of lobes are integrated lobe by lobe (albedo is
linear) so that each lobe uses its own frame.
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._geometry import dot
from ._lobes import AbstractLobe, Scaled
from ._model import Model
from ._pretty import readable

HALF_PI = 0.5 * math.pi
_THETA_MAX = math.radians(89.9)


def _leggauss(order: int, dtype):
    x, w = np.polynomial.legendre.leggauss(order)
    return jnp.asarray(x, dtype=dtype), jnp.asarray(w, dtype=dtype)


def _breakpoints(width, kinks, rho_c, rho_max, dtype):
    """Sorted panel boundaries on [0, rho_max] (fixed count, traced values)."""
    # Geometric grading from 1/128 of the lobe width up to the end of the domain (ratio ≤ ~1.5 per panel
    # for the sharpest lobes), so no breakpoint is wasted beyond rho_max; plus a uniform floor.
    start = jnp.minimum(width / 128.0, rho_max / 256.0)
    geo = start * (rho_max / start) ** jnp.linspace(0.0, 1.0, 24, dtype=dtype)
    uniform = rho_max * jnp.linspace(0.0, 1.0, 13, dtype=dtype)
    refine = rho_max * 4.0 ** -jnp.arange(1, 7, dtype=dtype)
    special = jnp.concatenate(
        [rho_c - refine, rho_c + refine, rho_max - refine, jnp.stack([rho_c])]
        + [jnp.reshape(jnp.asarray(k, dtype=dtype), (1,)) for k in kinks]
    )
    pts = jnp.concatenate([geo, uniform, special])
    return jnp.sort(jnp.clip(pts, 0.0, rho_max))


def _frame(frame: str, theta_i, dtype):
    """(wi, rho_c, rho_max, direction map, azimuth-limit function) of a quadrature frame."""
    st, ct = jnp.sin(theta_i), jnp.cos(theta_i)
    wi = jnp.stack([st, jnp.zeros_like(st), ct])
    if frame == "halfway":
        rho_c = 0.5 * (HALF_PI - theta_i)
        rho_max = 0.5 * (HALF_PI + theta_i)

        def directions(rho, beta):
            sr = jnp.sin(rho)
            h = jnp.stack([sr * jnp.cos(beta), sr * jnp.sin(beta), jnp.cos(rho) + 0 * beta], axis=-1)
            wi_b = jnp.broadcast_to(wi, h.shape)
            ih = dot(wi_b, h)
            wo = 2.0 * ih[..., None] * h - wi_b
            return wo, 4.0 * ih * sr

        def limit(rho):
            # wo.z > 0  <=>  cos β · 2 sinθi sinρ cosρ > −cosθi cos 2ρ
            a = 2.0 * st * jnp.sin(rho) * jnp.cos(rho)
            b = -ct * jnp.cos(2.0 * rho)
            return a, b
    elif frame == "reflect":
        rho_c = HALF_PI - theta_i
        rho_max = HALF_PI + theta_i
        r = jnp.stack([-st, jnp.zeros_like(st), ct])
        e1 = jnp.stack([ct, jnp.zeros_like(st), st])
        e2 = jnp.array([0.0, 1.0, 0.0], dtype=dtype)

        def directions(rho, beta):
            cr, sr = jnp.cos(rho) + 0 * beta, jnp.sin(rho) + 0 * beta
            shape = cr.shape + (3,)
            wo = (cr[..., None] * jnp.broadcast_to(r, shape)
                  + (sr * jnp.cos(beta))[..., None] * jnp.broadcast_to(e1, shape)
                  + (sr * jnp.sin(beta))[..., None] * jnp.broadcast_to(e2, shape))
            return wo, sr

        def limit(rho):
            # wo.z > 0  <=>  cos β · sinρ sinθi > −cosρ cosθi
            return jnp.sin(rho) * st, -jnp.cos(rho) * ct
    else:  # pragma: no cover - hints are internal
        raise ValueError(f"unknown quadrature frame {frame!r}")
    return wi, rho_c, rho_max, directions, limit


def _lobe_albedo_one(lobe: AbstractLobe, theta_i, radial_order: int, azimuth_order: int):
    dtype = jnp.result_type(theta_i)
    hint = lobe.quadrature_hint()
    wi, rho_c, rho_max, directions, limit = _frame(hint.frame, theta_i, dtype)
    # The grid follows the lobe, but only the integrand is differentiated (the derivative of the
    # quadrature rule): the node positions go through stop_gradient, which also keeps the infinite slope
    # of the azimuth limit's arccos at ±1 out of parameter gradients (the fitter differentiates this).
    edges = jax.lax.stop_gradient(_breakpoints(jnp.asarray(hint.width, dtype), hint.kinks, rho_c, rho_max, dtype))
    xr, wr = _leggauss(radial_order, dtype)
    lo, hi = edges[:-1], edges[1:]
    rho = (0.5 * (hi - lo))[:, None] * (xr + 1.0)[None, :] + lo[:, None]  # (panels, order)
    w_rho = (0.5 * (hi - lo))[:, None] * wr[None, :]
    rho, w_rho = rho.reshape(-1), w_rho.reshape(-1)
    a, b = limit(rho)
    ratio = jnp.where(a > 1e-300, b / jnp.where(a > 1e-300, a, 1.0), jnp.where(b < 0, -2.0, 2.0))
    beta_max = jnp.arccos(jnp.clip(ratio, -1.0, 1.0))
    xb, wb = _leggauss(azimuth_order, dtype)
    beta = 0.5 * beta_max[:, None] * (xb + 1.0)[None, :]
    w_beta = 0.5 * beta_max[:, None] * wb[None, :]
    wo, jac = directions(rho[:, None], beta)
    # wi unbroadcast (1, 1, 3): what depends on it alone is computed once per angle, not per node (Smith's Λ(wi)
    # of a polynomial NDF is a 16-node integral; benchmarks/bench_dense_albedo.py)
    integrand = lobe(wi.reshape((1,) * (wo.ndim - 1) + (3,)), wo) * jnp.maximum(wo[..., 2], 0.0) * jac
    return 2.0 * jnp.sum(w_rho * jnp.sum(w_beta * integrand, axis=1))


def _flatten(brdf):
    """(lobes, weights (L, C) or None) of a lobe or a Model."""
    if isinstance(brdf, Model):
        return brdf.lobes, brdf.weights
    if isinstance(brdf, AbstractLobe):
        return (brdf,), None
    raise TypeError(f"expected a fitkit lobe or Model, got {type(brdf).__name__}")


@eqx.filter_jit
def _albedo_curves(brdf, theta, radial_order: int, azimuth_order: int):
    lobes, weights = _flatten(brdf)
    per_lobe = jnp.stack([
        jax.vmap(lambda t, lobe=lobe: _lobe_albedo_one(lobe, t, radial_order, azimuth_order))(theta)
        for lobe in lobes
    ])  # (L, T)
    if weights is None:
        return per_lobe[0]
    return jnp.einsum("lt,lc->tc", per_lobe, weights.astype(per_lobe.dtype))


def albedo(brdf, theta_i, *, radial_order: int = 10, azimuth_order: int = 48):
    """Directional albedo a(θi) = ∫ f(wi, wo) cos θo dωo by adaptive-grid quadrature.

    Parameters
    ----------
    brdf : AbstractLobe or Model
    theta_i : array_like
        Incidence angles in radians, any shape, in [0, π/2).
    radial_order, azimuth_order : int
        Gauss–Legendre nodes per radial panel and over the azimuth.

    Returns
    -------
    Array
        ``theta_i.shape`` for a lobe, ``theta_i.shape + (C,)`` for a Model. In float64: within
        1e-9 of the closed forms at normal incidence for exponents up to 10⁴, within 1e-6 of
        nested scipy quadrature at oblique incidence, and converged to 1e-9 under doubled
        node counts at n = 10⁴ (``tests/test_albedo.py``).
    """
    theta = jnp.asarray(theta_i)
    if not jnp.issubdtype(theta.dtype, jnp.inexact):
        theta = theta.astype(jnp.result_type(float))
    if not isinstance(theta, jax.core.Tracer):
        t = np.asarray(theta)
        if np.any(~np.isfinite(t)) or np.any(t < 0) or np.any(t >= HALF_PI):
            raise ValueError("albedo(theta_i=...) must be finite and in [0, π/2) radians")
    flat = theta.reshape(-1)
    out = _albedo_curves(brdf, flat, radial_order, azimuth_order)
    return out.reshape(theta.shape + out.shape[1:])


class MaxAlbedo(eqx.Module):
    """The maximum directional albedo over incidence, per channel.

    Attributes
    ----------
    value : Array
        Maximum albedo, () for a lobe, (C,) for a Model.
    theta_i : Array
        Incidence angle (radians) where it is reached.
    """

    value: jax.Array
    theta_i: jax.Array

    def __repr__(self) -> str:
        return readable(self)


@eqx.filter_jit
def _max_albedo_impl(brdf, grid_t, refine: int, radial_order: int, azimuth_order: int):
    """Grid bracket plus golden-section refinement, per channel, in one compiled program."""
    lobes, weights = _flatten(brdf)

    def f(t):  # (T,) -> (T, C)
        a = _albedo_curves(brdf, t, radial_order, azimuth_order)
        return a if weights is not None else a[:, None]

    curves = f(grid_t)  # (T, C)
    n_grid = grid_t.shape[0]
    k = jnp.argmax(curves, axis=0)  # (C,)
    lo = grid_t[jnp.maximum(k - 1, 0)]
    hi = grid_t[jnp.minimum(k + 1, n_grid - 1)]
    value = jnp.max(curves, axis=0)
    theta = grid_t[k]
    golden = (math.sqrt(5.0) - 1.0) / 2.0
    channel = jnp.arange(curves.shape[1])

    def fc(t):  # one trial angle per channel -> that channel's albedo
        return f(t)[channel, channel]

    x1 = hi - golden * (hi - lo)
    x2 = lo + golden * (hi - lo)
    # the two first trial values are evaluated by the loop's own body (its steps 0 and 1), so the program holds
    # two copies of the albedo quadrature (the grid's and the loop's) instead of four: the same trial angles and
    # values as evaluating them before the loop, at half the compilation
    nan = jnp.full_like(value, jnp.nan)

    def step(i, s):
        lo, hi, x1, x2, f1, f2 = s
        left = f1 > f2  # the maximum is in [lo, x2]
        hi_n = jnp.where(left, x2, hi)
        lo_n = jnp.where(left, lo, x1)
        x1n = hi_n - golden * (hi_n - lo_n)
        x2n = lo_n + golden * (hi_n - lo_n)
        fn = fc(jnp.where(i == 0, x1, jnp.where(i == 1, x2, jnp.where(left, x1n, x2n))))
        searched = (lo_n, hi_n, jnp.where(left, x1n, x2), jnp.where(left, x1, x2n), jnp.where(left, fn, f2),
                    jnp.where(left, f1, fn))
        started = (lo, hi, x1, x2, jnp.where(i == 0, fn, f1), jnp.where(i == 1, fn, f2))
        return tuple(jnp.where(i >= 2, a, b) for a, b in zip(searched, started))

    lo, hi, x1, x2, f1, f2 = jax.lax.fori_loop(0, refine + 2, step, (lo, hi, x1, x2, nan, nan))
    best_refined = jnp.maximum(f1, f2)
    t_refined = jnp.where(f1 > f2, x1, x2)
    better = best_refined > value
    return jnp.where(better, best_refined, value), jnp.where(better, t_refined, theta)


def max_albedo(brdf, *, grid: int = 46, refine: int = 24, theta_max: float = _THETA_MAX,
               radial_order: int = 10, azimuth_order: int = 48) -> MaxAlbedo:
    """max over θi ∈ [0, θmax] of the directional albedo, measured, not assumed.

    Normal incidence is where the seed paper stops; with a Fresnel factor or a
    microfacet lobe the maximum can lie elsewhere. A grid of ``grid`` incidence
    angles (denser towards grazing) brackets the maximum, then golden-section search
    refines it inside the bracket, for each channel.
    """
    _, weights = _flatten(brdf)
    dtype = jnp.result_type(float)
    # arcsin-spaced grid: denser towards grazing, where Fresnel growth happens.
    grid_t = jnp.asarray(np.arcsin(np.linspace(0.0, math.sin(theta_max), grid)), dtype=dtype)
    value, theta = _max_albedo_impl(brdf, grid_t, refine, radial_order, azimuth_order)
    if weights is None:
        value, theta = value[0], theta[0]
    return MaxAlbedo(value=value, theta_i=theta)


def normalized(lobe: AbstractLobe) -> Scaled:
    """The lobe scaled so that its maximum directional albedo is exactly 1.

    The factor is 1/normal_albedo (the seed's normalizing coefficient, in closed
    form) where normal incidence is the maximum; when the measured maximum over
    incidence exceeds the normal albedo (Fresnel factors, microfacet lobes) or no
    closed form exists, the factor is 1/max_albedo instead.
    """
    if not isinstance(lobe, AbstractLobe):
        raise TypeError(f"normalized(lobe=...) must be a fitkit lobe, got {type(lobe).__name__}")
    measured = max_albedo(lobe).value
    try:
        exact = lobe.normal_albedo()
    except TypeError:
        exact = None
    if exact is not None and bool(measured <= exact * (1.0 + 1e-9)):
        factor = 1.0 / exact
    else:
        factor = 1.0 / measured
    if not bool(jnp.isfinite(factor)) or not bool(factor > 0):
        raise ValueError(f"normalized(lobe=...): the lobe's albedo is {float(1.0 / factor)!r}; "
                         "it must be positive and finite to normalize")
    return Scaled(lobe, factor)


def normal_albedo(brdf):
    """Closed-form directional albedo at normal incidence (no quadrature).

    Lambert, Phong, Blinn–Phong (real n), Schlick, Lyon and every polynomial lobe
    (any degree and cutoff); a Model gives one value per channel. Microfacet lobes
    and Fresnel products have no closed form and raise ``TypeError`` pointing to
    :func:`albedo`.
    """
    if isinstance(brdf, (Model, AbstractLobe)):
        return brdf.normal_albedo()
    raise TypeError(f"normal_albedo(brdf=...) expects a fitkit lobe or Model, got {type(brdf).__name__}")
