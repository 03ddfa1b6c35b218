"""PolyNDF: a cut-off polynomial used as a microfacet normal distribution."""

import functools
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.custom_derivatives import SymbolicZero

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
LAMBDA_NODES = 16
_X, _W = np.polynomial.legendre.leggauss(LAMBDA_NODES)
_T, _WT = 0.5 * (_X + 1.0), 0.5 * _W


def _back_facing_nodes(u0, cos_o):
    """The quadrature of :func:`back_facing_area` without the polynomial: per direction and node, s(θm) and the
    weight (node weight · dθm/dt · sin θm · azimuthal integral), and per direction the azimuthal integral at the
    cutoff (the integrand's end, where s = 0; zero where the range is empty). Independent of the coefficients,
    so the value and every tangent reuse it."""
    # data directions: kept off cos θ = 1, where arccos has an infinite slope (a zero tangent times it
    # would be NaN in forward-mode derivatives)
    cos_o = jnp.clip(cos_o, 1e-7, 1.0 - 1e-12)
    theta_o = jnp.arccos(cos_o)
    u0c = jnp.clip(u0, 0.0, 1.0)
    theta_c = jnp.arccos(u0c)
    lo = 0.5 * math.pi - theta_o
    span = jnp.maximum(theta_c - lo, 0.0)
    lead = (1,) * cos_o.ndim
    t = jnp.asarray(_T, cos_o.dtype).reshape(lead + (-1,))
    wt = jnp.asarray(_WT, cos_o.dtype).reshape(lead + (-1,))
    theta_m = lo[..., None] + span[..., None] * t * t
    jac = span[..., None] * 2.0 * t
    cm, sm = jnp.cos(theta_m), jnp.sin(theta_m)
    so = jnp.sqrt(1.0 - cos_o * cos_o)

    def azimuthal(a, b):
        """2(√(b² − a²) − a·arccos(a/b)) where b > a, else 0: arccos(a/b) = atan2(√(b² − a²), a) for b > 0, and
        with √ of max(b² − a², tiny) the expression is 0 where b ≤ a (a ≥ 0 here) and its derivatives finite,
        without a select (with the selects, XLA's fusions recomputed the node angles' cosine 3 times and sine 4
        times per evaluation; without them, 2 and 1 in the optimised HLO)."""
        r = jnp.sqrt(jnp.maximum(b * b - a * a, jnp.finfo(a.dtype).tiny))
        return 2.0 * (r - a * jnp.arctan2(r, a))

    az = azimuthal(cos_o[..., None] * cm, so[..., None] * sm)
    s = (cm - u0) / (1.0 - u0)
    inside = cm >= u0
    weight = jnp.where(inside, wt * jac * sm * az, 0.0)
    az_c = jnp.where(span > 0.0, azimuthal(cos_o * u0c, so * jnp.sqrt(1.0 - u0c * u0c)), 0.0)
    return s, weight, az_c


def _weighted_sum(coeffs, s, weight):
    """Σ over the nodes of weight · p(s): the quadrature of the polynomial with ascending ``coeffs``."""
    return jnp.sum(weight * horner(coeffs, s), axis=-1)


def _back_facing_plain(coeffs, u0, cos_o):
    s, weight, _ = _back_facing_nodes(u0, cos_o)
    return _weighted_sum(coeffs, s, weight)


@jax.custom_jvp
def _back_facing(coeffs, u0, cos_o):
    return _back_facing_plain(coeffs, u0, cos_o)


@functools.partial(_back_facing.defjvp, symbolic_zeros=True)
def _back_facing_jvp(primals, tangents):
    """Tangents that reuse the primal's nodes. The integral is linear in the coefficients (its tangent is the same
    sum with the tangent's coefficients); in u0, by Leibniz's rule, the integrand's end moves (θc = arccos u0,
    where p = c₀ and dθc/du0 = −1/sin θc, so the term is −c₀ times the azimuthal integral at θc) and p moves inside
    (∂s/∂u0 = (s − 1)/(1 − u0)). That is the derivative of the exact integral, and so of the computed value up to
    the quadrature's error (tests/test_masking.py compares it with automatic differentiation of the quadrature).
    A tangent in the direction (never a fit's: its directions are data) goes through the whole quadrature."""
    coeffs, u0, cos_o = primals
    dc, du0, dcos = tangents
    s, weight, az_c = _back_facing_nodes(u0, cos_o)
    out = _weighted_sum(coeffs, s, weight)
    tan = jnp.zeros_like(out)
    if not isinstance(dc, SymbolicZero):
        tan = tan + _weighted_sum(dc, s, weight)
    if not isinstance(du0, SymbolicZero):
        k = jnp.arange(1, coeffs.shape[-1], dtype=coeffs.dtype)
        dp = horner(coeffs[1:] * k, s) if coeffs.shape[-1] > 1 else jnp.zeros_like(s)
        inside = jnp.sum(weight * dp * (s - 1.0), axis=-1) / (1.0 - u0)
        tan = tan + du0 * (inside - coeffs[0] * az_c) * ((u0 >= 0.0) & (u0 <= 1.0))
    if not isinstance(dcos, SymbolicZero):
        tan = tan + jax.jvp(lambda c: _back_facing_plain(coeffs, u0, c), (cos_o,), (dcos,))[1]
    return out, tan


def back_facing_area(coeffs, u0, z, cos_o):
    """∫ max(0, −ωo·ωm) p(s(ωm·n)) dωm over the NDF's support (unnormalised D = p), per direction.

    With a = cos θo cos θm and b = sin θo sin θm the azimuthal integral of max(0, −a − b cos φ) is
    2(√(b² − a²) − a·arccos(a/b)) for b > a and zero otherwise, so only microfacets with θm beyond
    π/2 − θo face away; the remaining integral over θm ∈ [π/2 − θo, arccos u0] is taken with
    ``LAMBDA_NODES`` Gauss–Legendre nodes in t, θm = θ_lo + (θ_c − θ_lo) t², which removes the
    square-root behaviour at θ_lo. ``z`` is the normalization 2π∫p u du (unused here, for the caller).
    Its derivatives reuse the nodes (:func:`_back_facing_jvp`): a Jacobian over the coefficients and the
    cutoff costs about one evaluation, not one per column.
    """
    del z
    coeffs = jnp.asarray(coeffs)
    dtype = jnp.result_type(coeffs, u0, cos_o)
    return _back_facing(coeffs.astype(dtype), jnp.asarray(u0, dtype), jnp.asarray(cos_o, dtype))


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
