"""Lambertian lobe."""

import math

import jax.numpy as jnp

from .._geometry import cos_theta
from ._base import AbstractLobe, QuadratureHint
from ._sampling import cosine_hemisphere, cosine_hemisphere_pdf


class Lambert(AbstractLobe):
    """The normalized Lambertian lobe f = 1/π (Lambert 1760).

    Its directional albedo is 1 at every incidence; ``normal_albedo`` is exactly 1.
    Scale it by a colour in a :class:`fitkit.Model` for a diffuse albedo ρ.
    """

    @classmethod
    def geometry(cls, wi, wo):
        # a zero of the samples' dtype, not a per-sample array: a fit carries nothing for this lobe
        return jnp.zeros((), jnp.asarray(wi).dtype)

    def shade(self, geometry):
        return geometry + 1.0 / math.pi

    def _eval(self, wi, wo):
        return jnp.zeros_like(cos_theta(wi)) + 1.0 / math.pi

    def normal_albedo(self):
        return jnp.asarray(1.0)

    def quadrature_hint(self):
        return QuadratureHint(frame="reflect", width=jnp.asarray(math.pi / 4))

    def sample(self, wi, u):
        """Cosine-weighted directions: pdf = cos θo / π, exactly the lobe's shape times cos θo."""
        wo = cosine_hemisphere(jnp.asarray(u))
        wo = jnp.broadcast_to(wo, jnp.broadcast_shapes(wo.shape, jnp.shape(wi)))
        return wo, cosine_hemisphere_pdf(wo)

    def pdf(self, wi, wo):
        return cosine_hemisphere_pdf(jnp.asarray(wo))
