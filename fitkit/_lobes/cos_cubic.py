"""The seed paper's cosine-cubic lobe."""

import jax.numpy as jnp

from ._abstract_polynomial import AbstractPolynomialLobe
from ._base import as_float, check_scalar


class CosCubic(AbstractPolynomialLobe):
    """f = a·u³ + b·u² + c·u + d, u = N·H = cos(α/2), over the whole hemisphere.

    Lyashenko, Romanyuk & Sysiuk (2010), eq. 3. Normal albedo, corrected
    (docs/errata.md; the printed eq. 15 differs in every term but d):

        A = π [6(24 + 2^(3/2)) a + 175b + 112(1 + 2^(−1/2)) c + 210d] / 210.
    """

    a: object
    b: object
    c: object
    d: object

    def __init__(self, a, b, c, d):
        for name, v in (("a", a), ("b", b), ("c", c), ("d", d)):
            check_scalar("CosCubic", name, v)
        self.a, self.b, self.c, self.d = (as_float(v) for v in (a, b, c, d))

    def power_coeffs(self):
        return jnp.stack([self.d, self.c, self.b, self.a])

    def support_cutoff(self):
        return jnp.zeros((), dtype=self.a.dtype)
