"""The pieces the lobes' samplers share: frames, the cosine hemisphere, half-vector sampling and the
inversion of a polynomial CDF.

Conventions of every sampler (``AbstractLobe.sample`` / ``AbstractLobe.pdf``): directions in the z-up
local frame pointing away from the surface; ``u`` uniform in [0, 1)² with shape ``(..., 2)``; ``pdf`` is the
density in solid angle of the sampler's ``wo`` over the upper hemisphere, and zero below it. A half-vector
or mirror sampler also sends some directions below the horizon, where the BRDF is zero and a renderer
discards the sample (as Mitsuba's BSDFs do): the integral of ``pdf`` over the upper hemisphere is 1 minus
that fraction. (Below the horizon the density is not even bounded: it grows without limit towards
wo = −wi, where the half vector is perpendicular to wi.) Everything is jit-, vmap- and grad-safe (no
division by zero on any path).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from .._geometry import dot

#: bisection steps of :func:`invert_polynomial_cdf` (each halves the bracket in [0, 1]: 2⁻⁵⁰ < 1e-15)
CDF_BISECTIONS = 50


def spherical(cos_t, phi):
    """The unit vector of polar cosine ``cos_t`` and azimuth ``phi`` about z."""
    sin_t = jnp.sqrt(jnp.maximum(1.0 - cos_t * cos_t, 0.0))
    return jnp.stack([sin_t * jnp.cos(phi), sin_t * jnp.sin(phi), cos_t], axis=-1)


def orthonormal_basis(n):
    """Two unit vectors (t, b) with (t, b, n) a right-handed orthonormal frame, continuous except at
    n.z = 0⁻ (Duff et al. 2017, "Building an Orthonormal Basis, Revisited", JCGT 6(1), listing 3)."""
    x, y, z = n[..., 0], n[..., 1], n[..., 2]
    sign = jnp.where(z >= 0.0, 1.0, -1.0)
    a = -1.0 / (sign + z)
    b = x * y * a
    t = jnp.stack([1.0 + sign * x * x * a, sign * b, -sign * x], axis=-1)
    bt = jnp.stack([b, sign + y * y * a, -y], axis=-1)
    return t, bt


def around(local, n):
    """``local`` (a vector in the frame whose z axis is ``n``) in the frame of ``n``'s coordinates."""
    t, b = orthonormal_basis(n)
    return local[..., :1] * t + local[..., 1:2] * b + local[..., 2:] * n


def cosine_hemisphere(u):
    """Directions with density cos θ / π over the upper hemisphere (Malley's method; Pharr, Jakob &
    Humphreys, Physically Based Rendering, 4th ed., §A.5.3: a uniform disk point projected up)."""
    r = jnp.sqrt(u[..., 0])
    phi = 2.0 * math.pi * u[..., 1]
    return jnp.stack([r * jnp.cos(phi), r * jnp.sin(phi), jnp.sqrt(jnp.maximum(1.0 - u[..., 0], 0.0))], axis=-1)


def cosine_hemisphere_pdf(wo):
    return jnp.maximum(wo[..., 2], 0.0) / math.pi


def mirror(wi, h):
    """wi reflected about the unit vector h: 2 (wi·h) h − wi."""
    return 2.0 * dot(wi, h)[..., None] * h - wi


def upper_halfway(wi, wo):
    """The unit h of the upper hemisphere with ``mirror(wi, h) = wo`` (±(wi + wo)/|wi + wo|); the normal
    where wi = −wo."""
    s = wi + wo
    norm2 = jnp.sum(s * s, axis=-1, keepdims=True)
    ok = norm2 > 1e-30
    h = jnp.where(ok, s, jnp.zeros_like(s).at[..., 2].set(1.0)) / jnp.sqrt(jnp.where(ok, norm2, 1.0))
    return jnp.where(h[..., 2:] < 0.0, -h, h)


def halfway_to_outgoing_pdf(pdf_h, wi, wo, h):
    """Density of wo = mirror(wi, h) from the density of h: pdf_h / (4 |wi·h|) (Walter et al. 2007,
    "Microfacet Models for Refraction through Rough Surfaces", eq. 14); zero where wo is not above the
    horizon."""
    c = jnp.abs(dot(wi, h))
    ok = (c > 0.0) & (wo[..., 2] > 0.0)
    return jnp.where(ok, pdf_h / (4.0 * jnp.where(ok, c, 1.0)), 0.0)


def invert_polynomial_cdf(coeffs, target):
    """The s ∈ [0, 1] with P(s) = target, P(s) = Σ cₖ sᵏ⁺¹/(k + 1) the integral of a polynomial p ≥ 0 on
    [0, 1] (so P is non-decreasing), by :data:`CDF_BISECTIONS` bisection steps (exact to 2⁻⁵⁰; a ``lax``
    loop, so any degree compiles to one small program). ``coeffs`` ascending, ``target`` in [0, P(1)]."""
    k = jnp.arange(coeffs.shape[-1], dtype=coeffs.dtype)
    icoeffs = coeffs / (k + 1.0)

    def integral(s):
        return s * jnp.polyval(icoeffs[::-1], s)

    def step(_, bracket):
        lo, hi = bracket
        mid = 0.5 * (lo + hi)
        below = integral(mid) < target
        return jnp.where(below, mid, lo), jnp.where(below, hi, mid)

    lo, hi = jax.lax.fori_loop(0, CDF_BISECTIONS, step, (jnp.zeros_like(target), jnp.ones_like(target)))
    return 0.5 * (lo + hi)


def mirror_of_halfway(wi, cos_h, u1):
    """wo = mirror(wi, h) for the half vector h of polar cosine ``cos_h`` and azimuth 2π ``u1``."""
    h = spherical(cos_h, 2.0 * math.pi * u1)
    return mirror(wi, jnp.broadcast_to(h, jnp.broadcast_shapes(h.shape, jnp.shape(wi))))


def profile_halfway_sample(wi, u, coeffs, cutoff, s_lo=0.0):
    """wo for a half vector drawn with density ∝ p(s) on s ∈ [s_lo, 1], p the polynomial of ascending
    ``coeffs`` in s = (N·H − cutoff)/(1 − cutoff): s solves P(s) = P(s_lo) + u₀ (P(1) − P(s_lo)) for the
    integral P of p (:func:`invert_polynomial_cdf`)."""
    k = jnp.arange(coeffs.shape[-1], dtype=coeffs.dtype)
    icoeffs = (coeffs / (k + 1.0))[::-1]
    p_lo, p_hi = s_lo * jnp.polyval(icoeffs, s_lo), jnp.polyval(icoeffs, 1.0)
    s = invert_polynomial_cdf(coeffs, p_lo + u[..., 0] * (p_hi - p_lo))
    return mirror_of_halfway(wi, cutoff + (1.0 - cutoff) * s, u[..., 1])


def power_halfway_sample(wi, u, n):
    """Half-vector sampling of (N·H)ⁿ: pdf_h = (n + 1)/(2π) (N·H)ⁿ, so cos θh = u₀^(1/(n + 1)) (the Blinn
    microfacet distribution's sampler: Pharr & Humphreys, Physically Based Rendering, 2nd ed., §14.5)."""
    wo = mirror_of_halfway(wi, jnp.power(u[..., 0], 1.0 / (n + 1.0)), u[..., 1])
    return wo, power_halfway_pdf(wi, wo, n)


def power_halfway_pdf(wi, wo, n):
    h = upper_halfway(wi, wo)
    pdf_h = (n + 1.0) / (2.0 * math.pi) * jnp.power(jnp.maximum(h[..., 2], 0.0), n)
    return halfway_to_outgoing_pdf(pdf_h, wi, wo, h)
