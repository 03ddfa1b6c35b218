"""PolyNDF: a cut-off polynomial used as a microfacet normal distribution."""

import jax.numpy as jnp

from .._geometry import cos_theta, halfway
from ._abstract_polynomial import check_coeffs
from ._base import AbstractLobe, QuadratureHint, as_float, check_scalar
from ._microfacet import microfacet, vcavity_masking
from ._polynomial import horner, poly_ndf_normalization

_MASKING = ("vcavity",)


class PolyNDF(AbstractLobe):
    """Microfacet lobe f = D(h)·G / (4 cos θi cos θo) with a polynomial NDF.

    D(u) = p(s) / Z on u = N·H ≥ u0, s = (u − u0)/(1 − u0), zero below, with the
    closed-form normalization Z = 2π ∫_{u0}^1 p(s(u)) u du = 2π δ Σₖ cₖ (u0/(k+1) + δ/(k+2)),
    δ = 1 − u0, so that ∫ D(h) (N·H) dωh = 1 (Torrance & Sparrow 1967; Walter et al.
    2007, eq. 4). G is the NDF-independent V-cavity term of Cook & Torrance (1982).
    With G ≤ 1 the directional albedo stays ≤ 1; ``tests/test_albedo.py`` checks it
    numerically. ``normal_albedo`` has no closed form here (the V-cavity term is
    min(1, 2 cos θo) at normal incidence); ``ndf_normalization`` is the closed form.

    Parameters
    ----------
    coeffs : sequence of float
        Ascending coefficients of p(s); p must be non-negative on [0, 1] with a
        positive integral.
    cutoff : float in [0, 1)
        u0.
    masking : {"vcavity"}
        Shadowing–masking term.
    """

    coeffs: object
    cutoff: object
    masking: str

    def __init__(self, coeffs, cutoff=0.0, masking: str = "vcavity"):
        check_coeffs("PolyNDF", "coeffs", coeffs)
        check_scalar("PolyNDF", "cutoff", cutoff, lower=0.0, upper=1.0, upper_open=True)
        if masking not in _MASKING:
            raise ValueError(f"PolyNDF(masking={masking!r}) must be one of {_MASKING}")
        self.coeffs = as_float(coeffs)
        self.cutoff = as_float(cutoff).astype(self.coeffs.dtype)
        self.masking = masking

    def ndf_normalization(self):
        """Z = 2π ∫ p(s(u)) u du, the closed-form factor that normalises D."""
        return poly_ndf_normalization(self.coeffs, self.cutoff)

    def ndf(self, u):
        """D(u), normalised: ∫ D (N·H) dωh = 1."""
        s = (u - self.cutoff) / (1.0 - self.cutoff)
        p = jnp.where(u >= self.cutoff, horner(self.coeffs, s), 0.0)
        return p / self.ndf_normalization()

    def _eval(self, wi, wo):
        h = halfway(wi, wo)
        return microfacet(self.ndf(cos_theta(h)), vcavity_masking(wi, wo, h), wi, wo)

    def quadrature_hint(self):
        theta0 = jnp.arccos(self.cutoff)
        return QuadratureHint(frame="halfway", width=theta0 / 3, kinks=(theta0,))
