"""Blinn–Phong lobe."""

import jax.numpy as jnp

from .._geometry import cos_theta, halfway
from ._base import AbstractLobe, QuadratureHint, as_float, check_scalar, pow_from_log, safe_log
from ._polynomial import blinn_normal_albedo
from ._sampling import power_halfway_pdf, power_halfway_sample


class BlinnPhong(AbstractLobe):
    """Blinn's lobe f = (N·H)ⁿ (Blinn 1977).

    Normal albedo in closed form (docs/errata.md, the corrected seed eq. 9):

        A(n) = 8π (n + 2^(−n/2)) / ((n + 2)(n + 4)),

    so the normalizing factor is (n + 2)(n + 4) / (8π (2^(−n/2) + n)), the factor
    known from the literature (Akenine-Möller et al., Real-Time Rendering).

    Parameters
    ----------
    n : float ≥ 0
        Specular exponent.
    """

    n: object

    def __init__(self, n):
        check_scalar("BlinnPhong", "n", n, lower=0.0)
        self.n = as_float(n)

    @classmethod
    def geometry(cls, wi, wo):
        return safe_log(cos_theta(halfway(wi, wo)))

    def shade(self, geometry):
        return pow_from_log(geometry, self.n)

    def _eval(self, wi, wo):
        return self.shade(self.geometry(wi, wo))

    def normal_albedo(self):
        return blinn_normal_albedo(self.n)

    def quadrature_hint(self):
        return QuadratureHint(frame="halfway", width=1.0 / jnp.sqrt(self.n + 1.0))

    def sample(self, wi, u):
        """Half-vector sampling of (N·H)ⁿ (``_sampling.power_halfway_sample``)."""
        return power_halfway_sample(jnp.asarray(wi), jnp.asarray(u), self.n)

    def pdf(self, wi, wo):
        return power_halfway_pdf(jnp.asarray(wi), jnp.asarray(wo), self.n)
