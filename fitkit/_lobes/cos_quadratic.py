"""The seed paper's cosine-quadratic lobe."""

import jax.numpy as jnp

from ._abstract_polynomial import AbstractPolynomialLobe
from ._base import as_float, check_scalar


class CosQuadratic(AbstractPolynomialLobe):
    """f = x·u² + y·u + z, u = N·H = cos(α/2), over the whole hemisphere.

    Lyashenko, Romanyuk & Sysiuk (2010), eq. 4. Normal albedo, corrected
    (docs/errata.md; the printed eq. 16 has the wrong sign on 2^(−1/2) and 15x
    for 25x):

        A = π [25x + 16(1 + 2^(−1/2)) y + 30z] / 30.
    """

    x: object
    y: object
    z: object

    def __init__(self, x, y, z):
        for name, v in (("x", x), ("y", y), ("z", z)):
            check_scalar("CosQuadratic", name, v)
        self.x, self.y, self.z = as_float(x), as_float(y), as_float(z)

    def power_coeffs(self):
        return jnp.stack([self.z, self.y, self.x])

    def support_cutoff(self):
        return jnp.zeros((), dtype=self.x.dtype)
