"""Phong lobe."""

import math

import jax.numpy as jnp

from .._geometry import dot, reflect
from ._base import AbstractLobe, QuadratureHint, as_float, check_scalar, pow_from_log, safe_log
from ._sampling import around, spherical


class Phong(AbstractLobe):
    """Phong's lobe f = max(0, R·V)ⁿ, R the mirror direction of wi (Phong 1975).

    Unnormalised: multiply by ``1 / normal_albedo()`` = (n + 2) / (2π) for the
    energy-conserving form (Lewis 1994). Normal albedo: 2π ∫₀^{π/2} cosⁿα cos α sin α dα
    = 2π / (n + 2). The albedo falls with incidence as the lobe dips below the horizon,
    so normal incidence is the maximum (checked by ``tests/test_albedo.py``).

    Parameters
    ----------
    n : float ≥ 0
        Specular exponent.
    """

    n: object

    def __init__(self, n):
        check_scalar("Phong", "n", n, lower=0.0)
        self.n = as_float(n)

    @classmethod
    def geometry(cls, wi, wo):
        return safe_log(dot(reflect(wi), wo))

    def shade(self, geometry):
        return pow_from_log(geometry, self.n)

    def _eval(self, wi, wo):
        return self.shade(self.geometry(wi, wo))

    def normal_albedo(self):
        return 2.0 * math.pi / (self.n + 2.0)

    def quadrature_hint(self):
        return QuadratureHint(frame="reflect", width=1.0 / jnp.sqrt(self.n + 1.0))

    def sample(self, wi, u):
        """Directions about the mirror direction R with pdf = (n + 1)/(2π) max(0, R·wo)ⁿ: cos α = u₀^(1/(n + 1))
        (Lafortune & Willems 1994, "Using the modified Phong reflectance model for physically based
        rendering", KU Leuven CW 197)."""
        wi, u = jnp.asarray(wi), jnp.asarray(u)
        local = spherical(jnp.power(u[..., 0], 1.0 / (self.n + 1.0)), 2.0 * math.pi * u[..., 1])
        r = reflect(wi)
        wo = around(jnp.broadcast_to(local, jnp.broadcast_shapes(local.shape, r.shape)), r)
        return wo, self.pdf(wi, wo)

    def pdf(self, wi, wo):
        wo = jnp.asarray(wo)
        c = jnp.maximum(dot(reflect(jnp.asarray(wi)), wo), 0.0)
        return jnp.where(wo[..., 2] > 0.0, (self.n + 1.0) / (2.0 * math.pi) * jnp.power(c, self.n), 0.0)
