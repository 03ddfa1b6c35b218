"""The abstract cut-off polynomial lobe shared by PolyLobe, CosQuadratic and CosCubic."""

import abc
import math

import jax.numpy as jnp
import numpy as np

from .._geometry import cos_theta, halfway
from ._base import AbstractLobe, QuadratureHint, is_concrete
from ._polynomial import horner, poly_normal_albedo
from ._sampling import halfway_to_outgoing_pdf, profile_halfway_sample, upper_halfway


class AbstractPolynomialLobe(AbstractLobe):
    """f = p(s), s = (u − u0)/(1 − u0), u = N·H ≥ u0; zero below the cutoff u0.

    Subclasses provide the ascending coefficients in s and the cutoff. The normal
    albedo is the closed form of ``fitkit._lobes._polynomial.poly_normal_albedo``.
    """

    @abc.abstractmethod
    def power_coeffs(self):
        """Coefficients cₖ of p(s) = Σ cₖ sᵏ, ascending."""

    @abc.abstractmethod
    def support_cutoff(self):
        """The cutoff u0 ∈ [0, 1)."""

    @classmethod
    def geometry(cls, wi, wo):
        return cos_theta(halfway(wi, wo))

    def _eval(self, wi, wo):
        return self.shade(self.geometry(wi, wo))

    def shade(self, u):
        u0 = self.support_cutoff()
        s = (u - u0) / (1.0 - u0)
        return jnp.where(u >= u0, horner(self.power_coeffs(), s), 0.0)

    def normal_albedo(self):
        return poly_normal_albedo(self.power_coeffs(), self.support_cutoff())

    def quadrature_hint(self):
        theta0 = jnp.arccos(self.support_cutoff())
        return QuadratureHint(frame="halfway", width=theta0 / 3, kinks=(theta0,))

    def _profile_integral(self):
        """∫₀¹ p(s) ds, the lobe's integral over its support in s."""
        c = jnp.asarray(self.power_coeffs())
        return jnp.sum(c / jnp.arange(1, c.shape[-1] + 1, dtype=c.dtype))

    def sample(self, wi, u):
        """Half-vector sampling of the polynomial itself: pdf_h ∝ p(s) on u ≥ u0, so s solves
        P(s) = u₀ P(1) for the polynomial integral P (``_sampling.invert_polynomial_cdf``, bisection to
        2⁻⁵⁰). Needs p ≥ 0 on the support (every fitted lobe has it; docs/fitting.md)."""
        wi = jnp.asarray(wi)
        wo = profile_halfway_sample(wi, jnp.asarray(u), jnp.asarray(self.power_coeffs()), self.support_cutoff())
        return wo, self.pdf(wi, wo)

    def pdf(self, wi, wo):
        wi, wo = jnp.asarray(wi), jnp.asarray(wo)
        h = upper_halfway(wi, wo)
        u0 = self.support_cutoff()
        total = 2.0 * math.pi * (1.0 - u0) * self._profile_integral()
        value = jnp.maximum(self.shade(h[..., 2]), 0.0)
        pdf_h = jnp.where(total > 0.0, value / jnp.where(total > 0.0, total, 1.0), 0.0)
        return halfway_to_outgoing_pdf(pdf_h, wi, wo, h)

    def min_on_support(self, samples: int = 4097):
        """Minimum of p(s) over s ∈ [0, 1] (a dense grid plus the polynomial's critical points)."""
        c = np.asarray(self.power_coeffs(), dtype=np.float64)
        s = np.linspace(0.0, 1.0, samples)
        candidates = [np.polynomial.polynomial.polyval(s, c).min()]
        if c.size > 2:
            roots = np.polynomial.polynomial.polyroots(np.polynomial.polynomial.polyder(c))
            real = roots[np.abs(roots.imag) < 1e-12].real
            real = real[(real >= 0) & (real <= 1)]
            if real.size:
                candidates.append(np.polynomial.polynomial.polyval(real, c).min())
        return float(min(candidates))


def check_coeffs(owner: str, name: str, coeffs):
    if not is_concrete(coeffs):
        return
    arr = np.asarray(coeffs)
    if arr.ndim != 1 or arr.size == 0:
        raise ValueError(f"{owner}({name}=...) must be a non-empty 1-D sequence, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{owner}({name}={arr.tolist()!r}) must be finite")
