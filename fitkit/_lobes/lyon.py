"""Lyon's chord-length reformulation of cosⁿ."""

import jax.numpy as jnp

from .._geometry import cos_theta, halfway
from ._base import AbstractLobe, QuadratureHint, as_float, check_scalar
from ._sampling import power_halfway_pdf, power_halfway_sample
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

    def sample(self, wi, u):
        """Half-vector sampling of (N·H)ⁿ, the lobe Lyon's substitute for (N·H)ⁿ approximates (``_sampling.power_halfway_sample``)."""
        return power_halfway_sample(jnp.asarray(wi), jnp.asarray(u), self.n)

    def pdf(self, wi, wo):
        return power_halfway_pdf(jnp.asarray(wi), jnp.asarray(wo), self.n)
