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


def microfacet(d, g, wi, wo):
    """D·G / (4 cos θi cos θo) on directions above the horizon."""
    return d * g / (4.0 * cos_theta(wi) * cos_theta(wo))
