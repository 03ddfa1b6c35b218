"""Schlick's Fresnel factor as a term composable with any lobe."""

import jax.numpy as jnp

from .._geometry import dot, halfway
from ._base import AbstractLobe, as_float, check_scalar


def schlick_fresnel(cos_d, f0):
    """F = F0 + (1 − F0)(1 − cos θd)⁵ (Schlick 1994, eq. 24)."""
    m = jnp.clip(1.0 - cos_d, 0.0, 1.0)
    m2 = m * m
    return f0 + (1.0 - f0) * m2 * m2 * m


class SchlickFresnel(AbstractLobe):
    """f = F(wi·h) × lobe(wi, wo): a lobe with Schlick's Fresnel factor.

    F ≤ 1, so the albedo of the product never exceeds the lobe's, but it grows
    towards grazing relative to normal incidence: the maximum albedo over incidence
    is no longer at the normal (``fitkit.max_albedo`` measures it). Reciprocal:
    wi·h = wo·h.

    Parameters
    ----------
    lobe : AbstractLobe
    f0 : float in [0, 1]
        Reflectance at normal incidence.
    """

    lobe: AbstractLobe
    f0: object

    def __init__(self, lobe: AbstractLobe, f0=0.04):
        if not isinstance(lobe, AbstractLobe):
            raise TypeError(f"SchlickFresnel(lobe=...) must be a fitkit lobe, got {type(lobe).__name__}")
        check_scalar("SchlickFresnel", "f0", f0, lower=0.0, upper=1.0)
        self.lobe = lobe
        self.f0 = as_float(f0)

    def _eval(self, wi, wo):
        return schlick_fresnel(dot(wi, halfway(wi, wo)), self.f0) * self.lobe._eval(wi, wo)

    def quadrature_hint(self):
        return self.lobe.quadrature_hint()

    def sample(self, wi, u):
        """The wrapped lobe's sampler (F varies slowly next to the lobe)."""
        return self.lobe.sample(wi, u)

    def pdf(self, wi, wo):
        return self.lobe.pdf(wi, wo)

    def sampling_weight(self, wi):
        """The wrapped lobe's estimate times F at the incidence angle."""
        return schlick_fresnel(jnp.asarray(wi)[..., 2], self.f0) * self.lobe.sampling_weight(wi)
