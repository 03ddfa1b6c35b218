"""Lyon's chord-length reformulation of cosⁿ."""

import math

import jax.numpy as jnp

from .._geometry import cos_theta, halfway
from ._base import AbstractLobe, QuadratureHint, as_float, check_scalar
from ._sampling import halfway_to_outgoing_pdf, profile_halfway_sample, upper_halfway
from ._polynomial import poly_normal_albedo


class Lyon(AbstractLobe):
    """Lyon's lobe f = max(0, 1 − n·|H − N|²/(2γ))^γ (Lyon 1993, Apple TR 43).

    Lyon replaces the angle in cosⁿ by the chord between the unit vectors,
    |H − N|² = 2(1 − N·H), and the power by a truncated limit of
    (1 − x/n)ⁿ → e^{−x}: cosⁿθ ≈ (1 − n(1 − cos θ)/γ)^γ for a small integer γ
    (γ = 2 by default: one multiply after the clamp). fitkit implements this form on
    the halfway vector (Blinn's variable), so that it compares directly with
    :class:`BlinnPhong`. With u0 = 1 − γ/n it is exactly the cut-off polynomial
    s^γ, s = (u − u0)/(1 − u0), so its normal albedo has the same closed form as
    :class:`PolyLobe`.

    Parameters
    ----------
    n : float > 0
        The cosⁿ exponent it stands for.
    gamma : int ≥ 1
        The power of the truncated limit.
    """

    n: object
    gamma: int

    def __init__(self, n, gamma: int = 2):
        check_scalar("Lyon", "n", n, lower=0.0, lower_open=True)
        if not isinstance(gamma, int) or gamma < 1:
            raise ValueError(f"Lyon(gamma={gamma!r}) must be an integer ≥ 1")
        self.n = as_float(n)
        self.gamma = gamma

    @property
    def cutoff(self):
        return 1.0 - self.gamma / self.n

    def _eval(self, wi, wo):
        u = cos_theta(halfway(wi, wo))
        base = jnp.maximum(1.0 - self.n * (1.0 - u) / self.gamma, 0.0)
        return base**self.gamma

    def _coeffs(self):
        return jnp.zeros(self.gamma + 1, dtype=self.n.dtype).at[self.gamma].set(1.0)

    def normal_albedo(self):
        return poly_normal_albedo(self._coeffs(), self.cutoff)

    def quadrature_hint(self):
        u0 = jnp.clip(self.cutoff, 0.0, 1.0)
        theta0 = jnp.arccos(u0)
        return QuadratureHint(frame="halfway", width=theta0 / 2, kinks=(theta0,))

    def _support(self):
        """(u0, s_lo, P(s_lo), P(1)): the cutoff, the support's lower end in s (u ≥ max(u0, 0)) and the
        integral P(s) = s^(γ+1)/(γ+1) of the lobe's profile s^γ at both ends."""
        u0 = self.cutoff
        s_lo = jnp.maximum(-u0, 0.0) / (1.0 - u0)
        g1 = self.gamma + 1.0
        return u0, s_lo, s_lo**g1 / g1, 1.0 / g1

    def sample(self, wi, u):
        """Half vectors with density ∝ the lobe's own profile s^γ on its support (it is the polynomial lobe
        of one monomial): the CDF in s is s^(γ+1) up to constants, inverted by bisection
        (``_sampling.invert_polynomial_cdf``) so that the exported code needs no ``pow`` either."""
        wi = jnp.asarray(wi)
        u0, s_lo, _, _ = self._support()
        wo = profile_halfway_sample(wi, jnp.asarray(u), self._coeffs(), u0, s_lo)
        return wo, self.pdf(wi, wo)

    def pdf(self, wi, wo):
        wi, wo = jnp.asarray(wi), jnp.asarray(wo)
        h = upper_halfway(wi, wo)
        u0, s_lo, p_lo, p_hi = self._support()
        s = (h[..., 2] - u0) / (1.0 - u0)
        pdf_h = jnp.where(s >= s_lo, jnp.maximum(s, 0.0) ** self.gamma, 0.0) / (2.0 * math.pi * (1.0 - u0)
                                                                              * (p_hi - p_lo))
        return halfway_to_outgoing_pdf(pdf_h, wi, wo, h)
