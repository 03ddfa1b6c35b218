"""Closed-form integrals of polynomial lobes (shared by every polynomial form).

A polynomial lobe is p(s) = Σₖ cₖ sᵏ in the rescaled variable s = (u − u0)/(1 − u0),
u = N·H, on the support u ≥ u0 and zero below. The seed's full-hemisphere
cos-quadratic and cos-cubic lobes are the case u0 = 0 (then s = u).

Normal-incidence albedo (Lyashenko, Romanyuk & Sysiuk 2010, eq. 5–6, the energy
condition; the closed forms below are fitkit's own, the printed eqs. 9–16 carry a
sign error, see docs/errata.md). With the light at the normal, u = cos(α/2) for an
outgoing polar angle α, and t = cos α = 2u² − 1, dt = 4u du:

    A = 2π ∫₀^{π/2} p(cos(α/2)) cos α sin α dα = 8π ∫_{max(u0, 1/√2)}^{1} p(u) (2u³ − u) du.

Substituting u = u0 + δs, δ = 1 − u0, the integrand is a polynomial in s, so

    A = 8π δ Σₖ cₖ Σⱼ wⱼ M_{k+j},   M_m = (1 − s_lo^{m+1}) / (m + 1),

with w = (2u0³ − u0, (6u0² − 1)δ, 6u0δ², 2δ³) the coefficients of 2u³ − u in s and
s_lo = max(0, (1/√2 − u0)/δ). Integrating in s rather than expanding p in powers of
u keeps the sum well conditioned as u0 → 1 (high exponents), where the power-basis
coefficients in u would grow like δ^−k with alternating signs.
"""

import math

import jax.numpy as jnp

INV_SQRT2 = 1.0 / math.sqrt(2.0)


def horner(coeffs, s):
    """Σₖ cₖ sᵏ by Horner's rule; ``coeffs`` ascending, last axis."""
    coeffs = jnp.asarray(coeffs)
    acc = jnp.zeros_like(s) + coeffs[-1]
    for k in range(coeffs.shape[-1] - 2, -1, -1):
        acc = acc * s + coeffs[k]
    return acc


def _moments(s_lo, count):
    m = jnp.arange(count, dtype=jnp.result_type(s_lo))
    return (1.0 - s_lo ** (m + 1)) / (m + 1)


def poly_normal_albedo(coeffs, u0):
    """8π ∫_{max(u0,1/√2)}^1 p(s(u)) (2u³ − u) du in closed form (module docstring).

    ``u0`` may be negative (Lyon's form for n < γ): the support is then the whole
    hemisphere and the formula still holds.
    """
    coeffs = jnp.asarray(coeffs)
    u0 = jnp.asarray(u0, dtype=coeffs.dtype)
    d = 1.0 - u0
    w = jnp.stack([2 * u0**3 - u0, (6 * u0**2 - 1) * d, 6 * u0 * d**2, 2 * d**3])
    s_lo = jnp.maximum(0.0, (INV_SQRT2 - u0) / d)
    deg = coeffs.shape[-1]
    moments = _moments(s_lo, deg + 4)
    total = 0.0
    for k in range(deg):
        total = total + coeffs[k] * jnp.dot(w, moments[k : k + 4])
    return 8.0 * math.pi * d * total


def poly_ndf_normalization(coeffs, u0):
    """2π ∫_{u0}^1 p(s(u)) u du: the projected area of an unnormalised NDF p(s(u)), u0 ≥ 0.

    With u = u0 + δs this is 2π δ Σₖ cₖ (u0/(k+1) + δ/(k+2)).
    """
    coeffs = jnp.asarray(coeffs)
    u0 = jnp.asarray(u0, dtype=coeffs.dtype)
    d = 1.0 - u0
    k = jnp.arange(coeffs.shape[-1], dtype=coeffs.dtype)
    return 2.0 * math.pi * d * jnp.sum(coeffs * (u0 / (k + 1) + d / (k + 2)))


def blinn_normal_albedo(n):
    """Normal albedo of (N·H)ⁿ: 8π (n + 2^(−n/2)) / ((n + 2)(n + 4)).

    Derived in docs/errata.md; the seed's eq. 9 prints n − 2^(−n/2) (−π at n = 0).
    Its reciprocal is the known Blinn–Phong factor (n+2)(n+4) / (8π(2^(−n/2) + n)).
    """
    n = jnp.asarray(n)
    return 8.0 * math.pi * (n + 2.0 ** (-n / 2)) / ((n + 2) * (n + 4))
