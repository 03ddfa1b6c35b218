"""GGX (Trowbridge–Reitz) microfacet lobe with height-correlated Smith masking."""

import math

import jax.numpy as jnp

from .._geometry import cos_theta, halfway
from ._base import AbstractLobe, QuadratureHint, as_float, check_scalar
from ._microfacet import microfacet


def ggx_ndf(u, alpha):
    """D(u) = α² / (π ((α² − 1)u² + 1)²) (Trowbridge & Reitz 1975; Walter et al. 2007, eq. 33)."""
    a2 = alpha * alpha
    t = (a2 - 1.0) * u * u + 1.0
    return a2 / (math.pi * t * t)


def smith_lambda(cos_t, alpha):
    """Λ(ω) = (√(1 + α² tan²θ) − 1)/2 for GGX (Heitz 2014, eq. 72)."""
    c2 = cos_t * cos_t
    tan2 = jnp.maximum(1.0 - c2, 0.0) / c2
    return 0.5 * (jnp.sqrt(1.0 + alpha * alpha * tan2) - 1.0)


class GGX(AbstractLobe):
    """f = D·G₂ / (4 cos θi cos θo), GGX NDF and height-correlated Smith G₂ (Heitz 2014, eq. 99).

    G₂ = 1 / (1 + Λ(wi) + Λ(wo)). No Fresnel factor: compose with
    :class:`SchlickFresnel` (``ggx:fresnel`` in a model spec).

    Parameters
    ----------
    alpha : float > 0
        Roughness (the GGX α, not squared).
    """

    alpha: object

    def __init__(self, alpha):
        check_scalar("GGX", "alpha", alpha, lower=0.0, lower_open=True)
        self.alpha = as_float(alpha)

    def _eval(self, wi, wo):
        h = halfway(wi, wo)
        d = ggx_ndf(cos_theta(h), self.alpha)
        g = 1.0 / (1.0 + smith_lambda(cos_theta(wi), self.alpha) + smith_lambda(cos_theta(wo), self.alpha))
        return microfacet(d, g, wi, wo)

    def quadrature_hint(self):
        return QuadratureHint(frame="halfway", width=jnp.arctan(self.alpha) / 2)
