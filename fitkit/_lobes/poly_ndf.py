"""PolyNDF: a cut-off polynomial used as a microfacet normal distribution."""

import math

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from .._geometry import cos_theta, halfway
from .._validate import validate_method
from ._abstract_polynomial import check_coeffs
from ._base import AbstractLobe, QuadratureHint, as_float, check_scalar
from ._microfacet import MASKINGS, masking_term, microfacet
from ._polynomial import horner, poly_ndf_normalization
from ._sampling import halfway_to_outgoing_pdf, profile_halfway_sample, upper_halfway

#: Shadowing–masking functions of :class:`PolyNDF` (the first is the default).
POLY_NDF_MASKINGS = MASKINGS
#: Gauss–Legendre nodes of the Smith Λ quadrature (in t, θm = θ_lo + (θ_c − θ_lo) t²).
LAMBDA_NODES = 24
_X, _W = np.polynomial.legendre.leggauss(LAMBDA_NODES)
_T, _WT = 0.5 * (_X + 1.0), 0.5 * _W


def back_facing_area(coeffs, u0, z, cos_o):
    """∫ max(0, −ωo·ωm) p(s(ωm·n)) dωm over the NDF's support (unnormalised D = p), per direction.

    With a = cos θo cos θm and b = sin θo sin θm the azimuthal integral of max(0, −a − b cos φ) is
    2(√(b² − a²) − a·arccos(a/b)) for b > a and zero otherwise, so only microfacets with θm beyond
    π/2 − θo face away; the remaining integral over θm ∈ [π/2 − θo, arccos u0] is taken with
    ``LAMBDA_NODES`` Gauss–Legendre nodes in t, θm = θ_lo + (θ_c − θ_lo) t², which removes the
    square-root behaviour at θ_lo. ``z`` is the normalization 2π∫p u du (unused here, for the caller).
    """
    del z
    # data directions: kept off cos θ = 1, where arccos has an infinite slope (a zero tangent times it
    # would be NaN in forward-mode derivatives with respect to the NDF's parameters)
    cos_o = jnp.clip(cos_o, 1e-7, 1.0 - 1e-12)
    theta_o = jnp.arccos(cos_o)
    theta_c = jnp.arccos(jnp.clip(u0, 0.0, 1.0))
    lo = 0.5 * math.pi - theta_o
    span = jnp.maximum(theta_c - lo, 0.0)
    lead = (1,) * cos_o.ndim
    t = jnp.asarray(_T, cos_o.dtype).reshape(lead + (-1,))
    wt = jnp.asarray(_WT, cos_o.dtype).reshape(lead + (-1,))
    theta_m = lo[..., None] + span[..., None] * t * t
    jac = span[..., None] * 2.0 * t
    cm, sm = jnp.cos(theta_m), jnp.sin(theta_m)
    so = jnp.sqrt(1.0 - cos_o * cos_o)[..., None]
    a = cos_o[..., None] * cm
    b = so * sm
    x = b * b - a * a
    pos = x > 1e-12 * b * b  # b > a: back-facing microfacets exist at this θm
    bs = jnp.where(pos, b, 1.0)
    as_ = jnp.where(pos, a, 0.0)
    xs = jnp.where(pos, x, 1.0)
    az = jnp.where(pos, 2.0 * (jnp.sqrt(xs) - as_ * jnp.arccos(as_ / bs)), 0.0)
    s = (cm - u0) / (1.0 - u0)
    p = jnp.where(cm >= u0, horner(coeffs, s), 0.0)
    return jnp.sum(wt * jac * p * sm * az, axis=-1)


class PolyNDF(AbstractLobe):
    """Microfacet lobe f = D(h)·G / (4 cos θi cos θo) with a polynomial NDF.

    D(u) = p(s) / Z on u = N·H ≥ u0, s = (u − u0)/(1 − u0), zero below, with the
    closed-form normalization Z = 2π ∫_{u0}^1 p(s(u)) u du = 2π δ Σₖ cₖ (u0/(k+1) + δ/(k+2)),
    δ = 1 − u0, so that ∫ D(h) (N·H) dωh = 1 (Torrance & Sparrow 1967; Walter et al.
    2007, eq. 4). G, the shadowing–masking term (``masking``):

    - ``"correlated"`` (default): height-correlated Smith, G = 1/(1 + Λ(wi) + Λ(wo)) (Heitz 2014,
      eq. 99), the convention of GGX in most engines and of fitkit's ``ggx``;
    - ``"smith"``: separable Smith, G = G₁(wi) G₁(wo), G₁ = 1/(1 + Λ) (Heitz 2014, eq. 98);
    - ``"vcavity"``: the NDF-independent V-cavity term of Cook & Torrance (1982).

    Smith's Λ(ω) = (1/cos θ) ∫ max(0, −ω·ωm) D(ωm) dωm, the back-facing projected area of the
    microsurface (Heitz 2014, §5.1; it makes G₁ satisfy the projected-area normalization), has no
    closed form for a polynomial NDF and is integrated per direction (:func:`back_facing_area`);
    it is zero for every direction with θ < π/2 − arccos u0, so a narrow lobe is unmasked except at
    grazing angles. With any of the three G the directional albedo stays ≤ 1
    (``tests/test_albedo.py`` checks it numerically). ``ndf_normalization`` is the closed form Z.

    Parameters
    ----------
    coeffs : sequence of float
        Ascending coefficients of p(s); p must be non-negative on [0, 1] with a
        positive integral.
    cutoff : float in [0, 1)
        u0.
    masking : {"correlated", "smith", "vcavity"}
        Shadowing–masking term. Match the convention of the data and of the engine: a V-cavity NDF
        fitted to Smith-masked data leaves a grazing error its shape cannot absorb.
    """

    coeffs: object
    cutoff: object
    masking: str = eqx.field(static=True)

    def __init__(self, coeffs, cutoff=0.0, masking: str = "correlated"):
        check_coeffs("PolyNDF", "coeffs", coeffs)
        check_scalar("PolyNDF", "cutoff", cutoff, lower=0.0, upper=1.0, upper_open=True)
        validate_method(masking, POLY_NDF_MASKINGS, "PolyNDF", "masking")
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

    def smith_lambda(self, cos_t):
        """Λ(ω) of the normalised NDF for a direction with cos θ = ``cos_t`` (see the class docstring)."""
        z = self.ndf_normalization()
        return back_facing_area(self.coeffs, self.cutoff, z, cos_t) / (z * jnp.clip(cos_t, 1e-7, 1.0 - 1e-12))

    def masking_term(self, wi, wo, h):
        """G(wi, wo, h) of the chosen masking function."""
        return masking_term(self.masking, self.smith_lambda, wi, wo, h)

    def _eval(self, wi, wo):
        h = halfway(wi, wo)
        return microfacet(self.ndf(cos_theta(h)), self.masking_term(wi, wo, h), wi, wo)

    def quadrature_hint(self):
        theta0 = jnp.arccos(self.cutoff)
        return QuadratureHint(frame="halfway", width=theta0 / 3, kinks=(theta0,))

    def sample(self, wi, u):
        """Half vectors with density D(h) cos θh, the normalised NDF's projected density: in s the density is
        q(s) = p(s)(u0 + (1 − u0)s), a polynomial, inverted by ``_sampling.invert_polynomial_cdf``
        (bisection to 2⁻⁵⁰); wo the mirror of wi."""
        wi = jnp.asarray(wi)
        c, u0 = self.coeffs, self.cutoff
        zero = jnp.zeros_like(c[..., :1])
        q = u0 * jnp.concatenate([c, zero], -1) + (1.0 - u0) * jnp.concatenate([zero, c], -1)
        wo = profile_halfway_sample(wi, jnp.asarray(u), q, u0)
        return wo, self.pdf(wi, wo)

    def pdf(self, wi, wo):
        wi, wo = jnp.asarray(wi), jnp.asarray(wo)
        h = upper_halfway(wi, wo)
        pdf_h = jnp.maximum(self.ndf(h[..., 2]), 0.0) * jnp.maximum(h[..., 2], 0.0)
        return halfway_to_outgoing_pdf(pdf_h, wi, wo, h)
