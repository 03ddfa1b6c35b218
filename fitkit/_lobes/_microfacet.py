"""Shared pieces of microfacet lobes: f = D(h)·G(wi, wo, h) / (4 cos θi cos θo)."""

import jax.numpy as jnp

from .._geometry import cos_theta, dot


def vcavity_masking(wi, wo, h):
    """Cook–Torrance V-cavity shadowing–masking, independent of the NDF (Cook & Torrance 1982).

    G = min(1, 2(N·H)(N·V)/(V·H), 2(N·H)(N·L)/(L·H)); symmetric in wi, wo since
    wi·h = wo·h for the halfway vector.
    """
    nh = cos_theta(h)
    vh = jnp.maximum(dot(wo, h), 1e-30)
    g_o = 2.0 * nh * cos_theta(wo) / vh
    g_i = 2.0 * nh * cos_theta(wi) / vh
    return jnp.minimum(1.0, jnp.minimum(g_o, g_i))


#: The shadowing–masking functions of every microfacet lobe (the first is the default): height-correlated
#: Smith G₂ = 1/(1 + Λ(wi) + Λ(wo)) (Heitz 2014, eq. 99), separable Smith G₁(wi) G₁(wo), G₁ = 1/(1 + Λ)
#: (eq. 98), and Cook & Torrance's V-cavity term, independent of the NDF.
MASKINGS = ("correlated", "smith", "vcavity")


def masking_term(masking, smith_lambda, wi, wo, h):
    """G₂(wi, wo, h) of ``masking`` (one of :data:`MASKINGS`) for an NDF whose Smith Λ is ``smith_lambda(cos θ)``."""
    if masking == "vcavity":
        return vcavity_masking(wi, wo, h)
    li, lo = smith_lambda(cos_theta(wi)), smith_lambda(cos_theta(wo))
    if masking == "smith":
        return 1.0 / ((1.0 + li) * (1.0 + lo))
    return 1.0 / (1.0 + li + lo)


#: The smallest cos θ the microfacet denominator divides by (Smith's Λ takes the same floor: ``poly_ndf``).
COS_FLOOR = 1e-7


def microfacet(d, g, wi, wo):
    """D·G / (4 cos θi cos θo) on directions above the horizon, each cosine at least :data:`COS_FLOOR`.

    Finite on the horizon itself. A lobe's value there is masked out (``AbstractLobe.prepare``), yet a program
    that computes the directions and evaluates the lobe in one can still produce the formula's value there:
    compiled at LLVM -O0 with XLA:CPU's IR emitters, the albedo quadrature of a PolyNDF lobe gave NaN at its
    nodes on the horizon (wo = (1, ε, 0)) with the directions computed in the program, and finite values with
    the same directions passed in, so its max albedo came out NaN. Only directions within 10⁻⁷ rad of the
    horizon (cos θ < 10⁻⁷) change.
    """
    return d * g / (4.0 * jnp.maximum(cos_theta(wi), COS_FLOOR) * jnp.maximum(cos_theta(wo), COS_FLOOR))
