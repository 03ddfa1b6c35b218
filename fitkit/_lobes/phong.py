"""Phong lobe."""

import math

import jax.numpy as jnp

from .._geometry import dot, reflect
from ._base import AbstractLobe, QuadratureHint, as_float, check_scalar, pow_from_log, safe_log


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
