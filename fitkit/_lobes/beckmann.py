"""Beckmann microfacet lobe: height-correlated Smith, separable Smith or V-cavity masking."""

import math

import equinox as eqx
import jax.numpy as jnp
from jax.scipy.special import erfc

from .._geometry import cos_theta, halfway
from .._validate import validate_method
from ._base import AbstractLobe, QuadratureHint, as_float, check_scalar
from ._sampling import halfway_to_outgoing_pdf, mirror_of_halfway, upper_halfway
from ._microfacet import MASKINGS, masking_term, microfacet

#: Shadowing–masking functions of :class:`Beckmann` (the first is the default).
BECKMANN_MASKINGS = MASKINGS
# tan²θ is kept in [1e-30, 1e100]: a = 1/(α tan θ) stays finite at normal incidence (Λ = 0 there to float64)
# and D stays 0 rather than 0·∞ at the horizon; cos²θ is floored before the division so that no derivative
# passes through an infinity.
_TAN2_RANGE = (1e-30, 1e100)


def _tan2(cos_t):
    c2 = jnp.maximum(cos_t * cos_t, 1e-100)
    return jnp.clip((1.0 - c2) / c2, *_TAN2_RANGE)


def beckmann_ndf(u, alpha):
    """D(u) = exp(−tan²θh/α²) / (π α² cos⁴θh), u = cos θh (Beckmann 1963; Walter et al. 2007, eq. 25).

    Written with t = tan²θh as exp(−t/α²)(1 + t)²/(π α²), finite at the horizon (D → 0)."""
    t = _tan2(u)
    a2 = alpha * alpha
    return jnp.exp(-t / a2) * (1.0 + t) ** 2 / (math.pi * a2)


def beckmann_lambda(cos_t, alpha):
    """Λ(ω) = (exp(−a²)/(a√π) − erfc(a))/2, a = 1/(α tan θ) (Walter et al. 2007, eq. 27 with
    G₁ = 1/(1 + Λ); Heitz 2014, eq. 80). erfc avoids the cancellation of erf(a) − 1 at large a, and
    Λ ≥ 0 since erfc(a) ≤ exp(−a²)/(a√π)."""
    a = 1.0 / (alpha * jnp.sqrt(_tan2(cos_t)))
    return 0.5 * (jnp.exp(-a * a) / (a * math.sqrt(math.pi)) - erfc(a))


class Beckmann(AbstractLobe):
    """f = D·G₂ / (4 cos θi cos θo) with the Beckmann NDF D (Walter et al. 2007, eq. 25): the
    microfacet lobe of Cook & Torrance (1982).

    No Fresnel factor: compose with :class:`SchlickFresnel` (``beckmann:fresnel`` in a model spec).

    Parameters
    ----------
    alpha : float > 0
        RMS slope of the microfacets (Beckmann's m).
    masking : {"correlated", "smith", "vcavity"}
        The shadowing–masking term G₂, as for :class:`GGX`: height-correlated Smith (default,
        Heitz 2014, eq. 99), separable Smith G₁(wi) G₁(wo) (eq. 98), or Cook & Torrance's V-cavity.
        All satisfy the projected-area normalization (Heitz 2014, §5): albedo ≤ 1 at every incidence.
    """

    alpha: object
    masking: str = eqx.field(static=True)

    def __init__(self, alpha, masking: str = "correlated"):
        check_scalar("Beckmann", "alpha", alpha, lower=0.0, lower_open=True)
        validate_method(masking, BECKMANN_MASKINGS, "Beckmann", "masking")
        self.alpha = as_float(alpha)
        self.masking = masking

    def _eval(self, wi, wo):
        h = halfway(wi, wo)
        g = masking_term(self.masking, lambda c: beckmann_lambda(c, self.alpha), wi, wo, h)
        return microfacet(beckmann_ndf(cos_theta(h), self.alpha), g, wi, wo)

    def quadrature_hint(self):
        return QuadratureHint(frame="halfway", width=jnp.arctan(self.alpha) / 2)

    def sample(self, wi, u):
        """Half vectors with density D(h) cos θh: tan²θh = −α² log(1 − u₀), φh = 2π u₁ (Walter et al. 2007,
        eqs. 28–29); wo their mirror of wi."""
        wi, u = jnp.asarray(wi), jnp.asarray(u)
        tan2 = -self.alpha * self.alpha * jnp.log1p(-u[..., 0])
        wo = mirror_of_halfway(wi, 1.0 / jnp.sqrt(1.0 + tan2), u[..., 1])
        return wo, self.pdf(wi, wo)

    def pdf(self, wi, wo):
        wi, wo = jnp.asarray(wi), jnp.asarray(wo)
        h = upper_halfway(wi, wo)
        c = jnp.maximum(h[..., 2], 1e-12)
        pdf_h = jnp.where(h[..., 2] > 0.0, beckmann_ndf(c, self.alpha) * c, 0.0)
        return halfway_to_outgoing_pdf(pdf_h, wi, wo, h)
