"""Schlick's rational substitute for cosⁿ."""

import math

import jax.numpy as jnp

from .._geometry import cos_theta, halfway
from ._base import AbstractLobe, QuadratureHint, as_float, check_scalar
from ._sampling import power_halfway_pdf, power_halfway_sample
from ._polynomial import INV_SQRT2

# q(x) = u²(2u² − 1) with u = 1 − x, ascending powers of x.
_Q = (1.0, -6.0, 11.0, -8.0, 2.0)
_X = 1.0 - INV_SQRT2  # x range at normal incidence: u ∈ [1/√2, 1]
_SERIES_TERMS = 64
# Σ_j q_j X^{j+m+1}/(j+m+1) for m = 0..63: the series coefficients in (−k)^m.
_SERIES_COEFFS = [sum(q * _X ** (j + m + 1) / (j + m + 1) for j, q in enumerate(_Q)) for m in range(_SERIES_TERMS)]


def _schlick_normal_albedo(n):
    """8π ∫₀^X q(x) / (1 + kx) dx with k = n − 1, X = 1 − 1/√2.

    The integrand is u·(2u³ − u)/(n − (n − 1)u) after the substitution of
    ``fitkit._lobes._polynomial``. Two exact evaluations: a geometric series in kx
    where |k|X ≤ 1/2 (no cancellation as k → 0), and the logarithmic antiderivative
    (y = 1 + kx) elsewhere.
    """
    k = jnp.asarray(n) - 1.0
    # Series branch: Σ_m (−k)^m Σ_j q_j X^{j+m+1}/(j+m+1); |kX| ≤ 1/2 → 2^-64 truncation.
    k_ser = jnp.clip(k, -0.5 / _X, 0.5 / _X)
    series = jnp.polyval(jnp.asarray(_SERIES_COEFFS[::-1], dtype=k_ser.dtype), -k_ser)
    # Log branch: q((y−1)/k) = Σ_i r_i y^i, r_i = Σ_{j≥i} q_j C(j,i) (−1)^{j−i} / k^j.
    k_log = jnp.where(k > 0.5 / _X, k, 1.0)
    y_hi = 1.0 + k_log * _X
    total = 0.0
    for i in range(len(_Q)):
        r_i = sum(
            q * math.comb(j, i) * (-1.0) ** (j - i) / k_log**j
            for j, q in enumerate(_Q) if j >= i
        )
        term = r_i * jnp.log(y_hi) if i == 0 else r_i * (y_hi**i - 1.0) / i
        total = total + term
    log_form = total / k_log
    return 8.0 * math.pi * jnp.where(k > 0.5 / _X, log_form, series)


class Schlick(AbstractLobe):
    """Schlick's rational lobe f = u / (n − n·u + u), u = N·H (Schlick 1994, Graphics Gems IV).

    A division instead of pow(); it matches cosⁿ near the peak but falls off far too
    slowly away from it (the seed paper's criticism). Normal albedo in closed form,
    see :func:`_schlick_normal_albedo`.

    Parameters
    ----------
    n : float ≥ 0
        The cosⁿ exponent it stands for.
    """

    n: object

    def __init__(self, n):
        check_scalar("Schlick", "n", n, lower=0.0)
        self.n = as_float(n)

    def _eval(self, wi, wo):
        u = jnp.maximum(cos_theta(halfway(wi, wo)), 0.0)
        return u / (self.n - self.n * u + u)

    def normal_albedo(self):
        return _schlick_normal_albedo(self.n)

    def quadrature_hint(self):
        return QuadratureHint(frame="halfway", width=1.0 / jnp.sqrt(self.n + 1.0))

    def sample(self, wi, u):
        """Half-vector sampling of (N·H)ⁿ, the lobe Schlick's substitute for (N·H)ⁿ approximates (``_sampling.power_halfway_sample``)."""
        return power_halfway_sample(jnp.asarray(wi), jnp.asarray(u), self.n)

    def pdf(self, wi, wo):
        return power_halfway_pdf(jnp.asarray(wi), jnp.asarray(wo), self.n)
