"""Smith masking of the polynomial NDF: Λ against an independent integral, and the Smith identities."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import integrate

import fitkit
from fitkit._lobes import poly_ndf
from fitkit._lobes.ggx import ggx_ndf, smith_lambda as ggx_lambda


def _lambda_dblquad(lobe, cos_o):
    """Λ(ωo) = (1/cos θo) ∫ max(0, −ωo·ωm) D(ωm) dωm by scipy's adaptive 2-D quadrature (Heitz 2014, eq. 72)."""
    theta_o = math.acos(cos_o)
    u0 = float(lobe.cutoff)
    theta_c = math.acos(u0)
    coeffs = np.asarray(lobe.coeffs, float)
    z = float(lobe.ndf_normalization())
    # D(u) = p((u − u0)/(1 − u0)) / Z in NumPy (the integrand is called ~10⁵ times)
    D = lambda c: np.polynomial.polynomial.polyval((c - u0) / (1.0 - u0), coeffs) / z  # noqa: E731

    def integrand(phi, theta_m):
        a = -(math.cos(theta_o) * math.cos(theta_m) + math.sin(theta_o) * math.sin(theta_m) * math.cos(phi))
        return max(0.0, a) * D(math.cos(theta_m)) * math.sin(theta_m)

    # only microfacets beyond π/2 − θo can face away: integrate from there (the kink of max(0, ·) is in φ)
    lo = max(0.0, math.pi / 2 - theta_o)
    if lo >= theta_c:
        return 0.0
    value, _ = integrate.dblquad(integrand, lo, theta_c, 0.0, 2 * math.pi, epsabs=1e-12, epsrel=1e-10)
    return value / cos_o


@pytest.mark.parametrize("coeffs,cutoff", [((0.0, 0.3, 1.0), 0.2), ((0.0, 1.0, 0.2, 0.7), 0.6), ((1.0,), 0.0)])
@pytest.mark.parametrize("theta_deg", [40.0, 70.0, 85.0, 89.0])
def test_poly_ndf_lambda_matches_an_independent_integral(coeffs, cutoff, theta_deg):
    lobe = fitkit.PolyNDF(coeffs, cutoff, masking="correlated")
    c = math.cos(math.radians(theta_deg))
    got = float(lobe.smith_lambda(jnp.asarray(c)))
    want = _lambda_dblquad(lobe, c)
    # 16 Gauss–Legendre nodes: ≤ 1e-7 relative except for the NDF reaching the horizon (cutoff 0) seen from
    # 85–89°, measured 1.0e-7 and 4.7e-7 (the same with 24 nodes)
    assert got == pytest.approx(want, rel=1e-6, abs=1e-12)


def test_poly_ndf_lambda_is_zero_where_no_microfacet_faces_away():
    lobe = fitkit.PolyNDF((0.0, 1.0), 0.9)  # support θm < 25.8°: every direction above 64.2° sees them all
    assert float(lobe.smith_lambda(jnp.asarray(math.cos(math.radians(60.0))))) == 0.0
    assert float(lobe.smith_lambda(jnp.asarray(math.cos(math.radians(75.0))))) > 0.0


def test_poly_ndf_matching_ggx_has_ggx_lambda():
    """A polynomial NDF fitted (least squares in the Bernstein basis) to a GGX NDF has nearly GGX's Λ:
    the quadrature integrates the NDF it is given, not an assumed shape."""
    alpha = 0.5
    K = 8
    u = np.linspace(0.0, 1.0, 400)
    target = np.asarray(ggx_ndf(jnp.asarray(u), alpha))
    basis = np.stack([np.polynomial.polynomial.polyval(u, np.eye(K + 1)[k]) for k in range(K + 1)], axis=1)
    c, *_ = np.linalg.lstsq(basis, target, rcond=None)
    lobe = fitkit.PolyNDF(c, 0.0)
    assert float(lobe.ndf_normalization()) == pytest.approx(1.0, rel=1e-3)  # the fit is a normalised NDF
    for theta_deg in (60.0, 75.0, 85.0):
        cos_t = math.cos(math.radians(theta_deg))
        want = float(ggx_lambda(jnp.asarray(cos_t), alpha))
        assert float(lobe.smith_lambda(jnp.asarray(cos_t))) == pytest.approx(want, rel=2e-3)


@pytest.mark.parametrize("masking", ["smith", "vcavity"])  # correlated: tests/test_albedo.py's white furnace
def test_poly_ndf_albedo_never_exceeds_one(masking):
    # one coefficient count: max_albedo compiles once per lobe structure
    for coeffs, cutoff in (((0.0, 0.0, 1.0), 0.0), ((0.0, 1.0, 0.0), 0.3), ((0.0, 0.2, 1.0), 0.99)):
        lobe = fitkit.PolyNDF(coeffs, cutoff, masking=masking)
        assert 0.0 < float(fitkit.max_albedo(lobe).value) <= 1.0 + 1e-6


def test_masking_order_of_the_three_terms():
    """G2 correlated ≥ separable Smith (1 + a + b ≤ (1 + a)(1 + b)) at every pair of directions."""
    rng = np.random.default_rng(3)
    wi = rng.normal(size=(200, 3)); wi[:, 2] = np.abs(wi[:, 2]); wi /= np.linalg.norm(wi, axis=1, keepdims=True)
    wo = rng.normal(size=(200, 3)); wo[:, 2] = np.abs(wo[:, 2]); wo /= np.linalg.norm(wo, axis=1, keepdims=True)
    corr = np.asarray(fitkit.PolyNDF((0.0, 0.5, 1.0), 0.1, masking="correlated")(wi, wo))
    sep = np.asarray(fitkit.PolyNDF((0.0, 0.5, 1.0), 0.1, masking="smith")(wi, wo))
    assert np.all(np.isfinite(corr)) and np.all(corr >= 0.0)
    assert np.all(corr >= sep - 1e-12) and np.any(corr > sep * (1 + 1e-6))


@pytest.mark.parametrize("cutoff", [0.05, 0.5, 0.93, 0.999])
def test_lambda_derivatives_are_those_of_its_quadrature(cutoff):
    """The JVP rule of the Λ quadrature (coefficients: the same sum; cutoff: Leibniz's rule; directions: through
    the quadrature) against automatic differentiation of the quadrature itself, forward and reverse, at
    directions from the normal to the horizon (many with a part of the range that faces away)."""
    coeffs = jnp.asarray([0.2, 0.0, 1.3, 0.4])
    cos_o = jnp.cos(jnp.linspace(0.0, 0.5 * math.pi, 97))
    u0 = jnp.asarray(cutoff)
    rule = lambda c, u, q: poly_ndf.back_facing_area(c, u, 1.0, q)  # noqa: E731
    plain = lambda c, u, q: poly_ndf._back_facing_plain(c, u, q)  # noqa: E731
    assert np.any(np.asarray(rule(coeffs, u0, cos_o)) > 0) and np.any(np.asarray(rule(coeffs, u0, cos_o)) == 0)
    for args in ((0, 1), (2,)):
        got = jax.jacfwd(rule, argnums=args)(coeffs, u0, cos_o)
        want = jax.jacfwd(plain, argnums=args)(coeffs, u0, cos_o)
        for g, w in zip(got, want):
            np.testing.assert_allclose(g, w, rtol=1e-7, atol=1e-9 * float(np.max(np.abs(w))))
    loss = lambda f: jax.grad(lambda c, u: jnp.sum(f(c, u, cos_o) ** 2), argnums=(0, 1))(coeffs, u0)  # noqa: E731
    for g, w in zip(loss(rule), loss(plain)):
        np.testing.assert_allclose(g, w, rtol=1e-7)


@pytest.mark.parametrize("lobe", [
    fitkit.GGX(0.3), fitkit.GGX(0.3, masking="smith"), fitkit.GGX(0.3, masking="vcavity"), fitkit.Beckmann(0.3),
    fitkit.PolyNDF([0.0, 0.0, 1.0], 0.6), fitkit.PolyNDF([0.0, 0.0, 1.0], 0.6, masking="smith"),
    fitkit.PolyNDF([0.0, 0.0, 1.0], 0.6, masking="vcavity"), fitkit.SchlickFresnel(fitkit.GGX(0.3), 0.5),
], ids=lambda lobe: repr(lobe)[:40])
def test_microfacet_formula_is_finite_on_the_horizon(lobe):
    """The formula itself (without the horizon mask of ``AbstractLobe.prepare``) is finite and non-negative with
    either direction exactly on the horizon. Without the cosine floor its denominator 4 cos θi cos θo is 0 there
    and every lobe here gives NaN or inf at these points; a program computing directions and lobe together can
    produce that value despite the mask (at LLVM -O0 with the IR emitters the max albedo of the PolyNDF lobe
    here came out NaN: fitkit/_lobes/_microfacet.py)."""
    phi = np.linspace(0.0, 2.0 * np.pi, 7)
    on = np.stack([np.cos(phi), np.sin(phi), np.zeros_like(phi)], -1)
    up = np.broadcast_to([math.sin(0.5), 0.0, math.cos(0.5)], on.shape)
    for wi, wo in ((up, on), (on, up), (on, on[::-1])):
        v = np.asarray(lobe.shade(lobe.geometry(jnp.asarray(wi), jnp.asarray(wo))))
        assert np.all(np.isfinite(v)) and np.all(v >= 0), v
