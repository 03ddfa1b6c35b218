"""GGX (Trowbridge–Reitz) microfacet lobe: height-correlated Smith, separable Smith or V-cavity masking."""

import math

import equinox as eqx
import jax.numpy as jnp

from .._geometry import cos_theta, halfway
from .._validate import validate_method
from ._base import AbstractLobe, QuadratureHint, as_float, check_scalar
from ._microfacet import MASKINGS, masking_term, microfacet

#: Shadowing–masking functions of :class:`GGX` (the first is the default).
GGX_MASKINGS = MASKINGS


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
    """f = D·G₂ / (4 cos θi cos θo) with the GGX NDF D (Walter et al. 2007, eq. 33).

    No Fresnel factor: compose with :class:`SchlickFresnel` (``ggx:fresnel`` in a model spec).

    Parameters
    ----------
    alpha : float > 0
        Roughness (the GGX α, not squared).
    masking : {"correlated", "smith", "vcavity"}
        The shadowing–masking term G₂. ``"correlated"`` (default): height-correlated Smith,
        G₂ = 1/(1 + Λ(wi) + Λ(wo)) (Heitz 2014, eq. 99); ``"smith"``: separable Smith,
        G₂ = G₁(wi) G₁(wo), G₁ = 1/(1 + Λ) (Heitz 2014, eq. 98; Walter et al. 2007, eq. 34, as
        many engines use it); ``"vcavity"``: Cook & Torrance's V-cavity term (1982), independent of
        the NDF. All three satisfy the projected-area normalization (Heitz 2014, §5), so the
        directional albedo is ≤ 1 at every incidence.
    """

    alpha: object
    masking: str = eqx.field(static=True)

    def __init__(self, alpha, masking: str = "correlated"):
        check_scalar("GGX", "alpha", alpha, lower=0.0, lower_open=True)
        validate_method(masking, GGX_MASKINGS, "GGX", "masking")
        self.alpha = as_float(alpha)
        self.masking = masking

    def _eval(self, wi, wo):
        h = halfway(wi, wo)
        g = masking_term(self.masking, lambda c: smith_lambda(c, self.alpha), wi, wo, h)
        return microfacet(ggx_ndf(cos_theta(h), self.alpha), g, wi, wo)

    def quadrature_hint(self):
        return QuadratureHint(frame="halfway", width=jnp.arctan(self.alpha) / 2)
