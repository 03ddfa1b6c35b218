"""GGX (Trowbridge–Reitz) microfacet lobe: height-correlated Smith, separable Smith or V-cavity masking."""

import math

import equinox as eqx
import jax.numpy as jnp

from .._geometry import cos_theta, halfway
from .._validate import validate_method
from ._base import AbstractLobe, QuadratureHint, as_float, check_scalar
from ._microfacet import MASKINGS, masking_term, microfacet
from ._sampling import halfway_to_outgoing_pdf, mirror, upper_halfway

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

    def sample(self, wi, u):
        """Visible-normal sampling (Heitz 2018, "Sampling the GGX Distribution of Visible Normals", JCGT 7(4),
        listing 1): h drawn with the density of visible normals D_wi(h) = G₁(wi) max(0, wi·h) D(h) / cos θi
        (Heitz & d'Eon 2014, "Importance Sampling Microfacet-Based BSDFs using the Distribution of Visible
        Normals"), wo its mirror of wi, so pdf = G₁(wi) D(h) / (4 cos θi) whatever the masking variant of
        the lobe (G₁ the Smith term)."""
        wi, u = jnp.asarray(wi), jnp.asarray(u)
        a = self.alpha
        z = jnp.maximum(wi[..., 2], 1e-7)  # the view direction above the horizon
        vh = jnp.stack([a * wi[..., 0], a * wi[..., 1], z], axis=-1)
        vh = vh / jnp.linalg.norm(vh, axis=-1, keepdims=True)
        lensq = vh[..., 0] ** 2 + vh[..., 1] ** 2
        has = lensq > 0.0
        inv = jnp.where(has, 1.0 / jnp.sqrt(jnp.where(has, lensq, 1.0)), 0.0)
        t1 = jnp.where(has[..., None], jnp.stack([-vh[..., 1] * inv, vh[..., 0] * inv, jnp.zeros_like(z)], -1),
                       jnp.stack([jnp.ones_like(z), jnp.zeros_like(z), jnp.zeros_like(z)], -1))
        t2 = jnp.cross(vh, t1)
        r = jnp.sqrt(u[..., 0])
        phi = 2.0 * math.pi * u[..., 1]
        p1, p2 = r * jnp.cos(phi), r * jnp.sin(phi)
        s = 0.5 * (1.0 + vh[..., 2])
        p2 = (1.0 - s) * jnp.sqrt(jnp.maximum(1.0 - p1 * p1, 0.0)) + s * p2
        nh = p1[..., None] * t1 + p2[..., None] * t2 + \
            jnp.sqrt(jnp.maximum(1.0 - p1 * p1 - p2 * p2, 0.0))[..., None] * vh
        h = jnp.stack([a * nh[..., 0], a * nh[..., 1], jnp.maximum(nh[..., 2], 0.0)], axis=-1)
        h = h / jnp.linalg.norm(h, axis=-1, keepdims=True)
        wo = mirror(wi, h)
        return wo, self.pdf(wi, wo)

    def pdf(self, wi, wo):
        wi, wo = jnp.asarray(wi), jnp.asarray(wo)
        h = upper_halfway(wi, wo)
        z = wi[..., 2]
        up = z > 0.0
        g1 = 1.0 / (1.0 + smith_lambda(jnp.where(up, z, 1.0), self.alpha))
        visible = up & (jnp.sum(wi * h, axis=-1) > 0.0)
        pdf_h = jnp.where(visible, g1 * ggx_ndf(h[..., 2], self.alpha) * jnp.sum(wi * h, axis=-1)
                          / jnp.where(up, z, 1.0), 0.0)
        return halfway_to_outgoing_pdf(pdf_h, wi, wo, h)
