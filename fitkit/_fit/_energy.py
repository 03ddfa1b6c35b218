"""The albedo bound A_l of each lobe, used to make energy conservation hold by construction.

With scale_{l,c} = t_{l,c} / A_l and Σ_l t_{l,c} < 1 (``_params``), every channel has
max_θi Σ_l scale_{l,c} a_l(θi) ≤ Σ_l t_{l,c} · max_θi a_l(θi) / A_l ≤ 1 as soon as A_l is
an upper bound of the lobe's maximum directional albedo over incidence.

- Lobes in N·H or R·V without Fresnel (Lambert, Phong, Blinn, Schlick, Lyon and the
  polynomial lobes) reach their maximum at normal incidence, so A_l is the core's
  closed-form ``normal_albedo`` (exact; verified against ``fitkit.max_albedo`` in
  tests/test_fit.py).
- Microfacet lobes (GGX, PolyNDF) and Fresnel products have no closed form and the
  maximum can sit away from the normal. A_l is then a reduced-order version of
  fitkit's peak-following quadrature (``fitkit._albedo``), evaluated inside jit on
  ``_THETA_GRID`` incidence angles, maximised, and inflated by ``MARGIN``; it is
  differentiable in the lobe parameters. The final model is re-checked with the dense
  ``fitkit.max_albedo`` by :func:`fitkit.fit`.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from .._albedo import _breakpoints, _frame, _leggauss

MARGIN = 1.02
RADIAL_ORDER = 4
AZIMUTH_ORDER = 16
# cos-spaced, dense towards grazing where Fresnel growth happens
_THETA_GRID = tuple(float(t) for t in np.arcsin(np.linspace(0.0, math.sin(math.radians(89.0)), 12)))


def _lobe_albedo_fixed_grid(lobe, theta_i, radial_order, azimuth_order):
    """``fitkit._albedo._lobe_albedo_one`` with the grid held fixed under differentiation.

    The panel layout follows the lobe's width, but its derivative is not wanted (and the
    azimuth limit arccos has an infinite slope at ±1, giving NaN gradients): the nodes
    go through ``stop_gradient`` and only the integrand is differentiated, which is the
    derivative of the quadrature rule itself.
    """
    dtype = jnp.result_type(theta_i)
    hint = lobe.quadrature_hint()
    wi, rho_c, rho_max, directions, limit = _frame(hint.frame, theta_i, dtype)
    edges = jax.lax.stop_gradient(
        _breakpoints(jnp.asarray(hint.width, dtype), tuple(jnp.asarray(k, dtype) for k in hint.kinks),
                     rho_c, rho_max, dtype))
    xr, wr = _leggauss(radial_order, dtype)
    lo, hi = edges[:-1], edges[1:]
    rho = ((0.5 * (hi - lo))[:, None] * (xr[None] + 1.0) + lo[:, None]).reshape(-1)
    w_rho = ((0.5 * (hi - lo))[:, None] * wr[None]).reshape(-1)
    a, b = limit(rho)
    ratio = jnp.where(a > 1e-300, b / jnp.where(a > 1e-300, a, 1.0), jnp.where(b < 0, -2.0, 2.0))
    beta_max = jnp.arccos(jnp.clip(ratio, -1.0, 1.0))
    xb, wb = _leggauss(azimuth_order, dtype)
    beta = 0.5 * beta_max[:, None] * (xb[None] + 1.0)
    w_beta = 0.5 * beta_max[:, None] * wb[None]
    wo, jac = directions(rho[:, None], beta)
    integrand = lobe(jnp.broadcast_to(wi, wo.shape), wo) * jnp.maximum(wo[..., 2], 0.0) * jac
    return 2.0 * jnp.sum(w_rho * jnp.sum(w_beta * integrand, axis=1))


def quadrature_max_albedo(lobe, dtype, *, grid=_THETA_GRID, radial_order=RADIAL_ORDER,
                          azimuth_order=AZIMUTH_ORDER):
    """max over a fixed θi grid of the reduced-order quadrature albedo (traceable)."""
    theta = jnp.asarray(grid, dtype)
    curve = jax.vmap(lambda t: _lobe_albedo_fixed_grid(lobe, t, radial_order, azimuth_order))(theta)
    return jnp.max(curve)


def albedo_bound(term, lobe, dtype):
    """A_l for one spec term and its lobe (traceable)."""
    if term.closed_form_max:
        return jnp.asarray(lobe.normal_albedo(), dtype)
    return MARGIN * quadrature_max_albedo(lobe, dtype)
