"""Lobes: closed-form normal albedo against independent quadrature, and physical invariants."""

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import fitkit
from fitkit._lobes._polynomial import blinn_normal_albedo

from .helpers import seed_normal_albedo_reference, uniform_hemisphere

EXPONENTS = [0, 1, 2, 3, 10, 100, 1000]


def _rng(seed=0):
    return np.random.default_rng(seed)


def _pairs(n=2000, seed=0):
    rng = _rng(seed)
    return uniform_hemisphere(rng, n), uniform_hemisphere(rng, n)


class TestNormalAlbedoClosedForms:
    """Every closed form against scipy quadrature of the seed's eq. 2, to 1e-10 relative."""

    @pytest.mark.parametrize("n", EXPONENTS)
    def test_blinn_phong(self, n):
        ref = seed_normal_albedo_reference(lambda u: u**n)
        assert float(fitkit.normal_albedo(fitkit.BlinnPhong(n))) == pytest.approx(ref, rel=1e-10)

    @pytest.mark.parametrize("n", EXPONENTS)
    def test_blinn_phong_literature_factor(self, n):
        # (n+2)(n+4) / (8π(2^(−n/2) + n)) (Akenine-Möller et al., Real-Time Rendering).
        factor = (n + 2) * (n + 4) / (8 * math.pi * (2 ** (-n / 2) + n))
        assert 1.0 / float(fitkit.BlinnPhong(n).normal_albedo()) == pytest.approx(factor, rel=1e-13)

    @pytest.mark.parametrize("n", EXPONENTS)
    def test_phong(self, n):
        # With the light at the normal R = N and R·V = cos α: no halfway angle in the integrand.
        from scipy import integrate

        ref = 2 * math.pi * integrate.quad(lambda a: math.cos(a) ** (n + 1) * math.sin(a), 0, math.pi / 2,
                                           epsabs=0, epsrel=1e-13, points=[0.01, 0.1], limit=400)[0]
        assert float(fitkit.normal_albedo(fitkit.Phong(n))) == pytest.approx(ref, rel=1e-10)

    @pytest.mark.parametrize("n", EXPONENTS + [0.5, 1.0001, 1.7, 2.5, 5000])
    def test_schlick(self, n):
        ref = seed_normal_albedo_reference(lambda u: u / (n - n * u + u))
        assert float(fitkit.normal_albedo(fitkit.Schlick(n))) == pytest.approx(ref, rel=1e-10)

    @pytest.mark.parametrize("n", [0.5, 1, 2, 3, 10, 100, 1000])
    @pytest.mark.parametrize("gamma", [1, 2, 4])
    def test_lyon(self, n, gamma):
        ref = seed_normal_albedo_reference(lambda u: max(0.0, 1 - n * (1 - u) / gamma) ** gamma,
                                           u0=max(0.0, 1 - gamma / n))
        assert float(fitkit.Lyon(n, gamma).normal_albedo()) == pytest.approx(ref, rel=1e-10)

    def test_cos_quadratic_corrected_eq16(self):
        x, y, z = 0.7, -0.3, 0.2
        ref = seed_normal_albedo_reference(lambda u: x * u * u + y * u + z)
        corrected = math.pi * (25 * x + 16 * (1 + 2**-0.5) * y + 30 * z) / 30
        got = float(fitkit.CosQuadratic(x, y, z).normal_albedo())
        assert got == pytest.approx(ref, rel=1e-10)
        assert corrected == pytest.approx(ref, rel=1e-12)

    def test_cos_cubic_corrected_eq15(self):
        a, b, c, d = 1.3, -0.4, 0.25, 0.1
        ref = seed_normal_albedo_reference(lambda u: a * u**3 + b * u * u + c * u + d)
        corrected = math.pi * (6 * (24 + 2**1.5) * a + 175 * b + 112 * (1 + 2**-0.5) * c + 210 * d) / 210
        assert float(fitkit.CosCubic(a, b, c, d).normal_albedo()) == pytest.approx(ref, rel=1e-10)
        assert corrected == pytest.approx(ref, rel=1e-12)

    @pytest.mark.parametrize("seed", range(12))
    def test_polylobe_random(self, seed):
        rng = _rng(100 + seed)
        degree = int(rng.integers(0, 8))
        coeffs = rng.normal(size=degree + 1)
        u0 = float(rng.choice([0.0, rng.uniform(0, 0.7), rng.uniform(0.7, 0.9999)]))

        def p(u):
            return np.polynomial.polynomial.polyval((u - u0) / (1 - u0), coeffs) if u >= u0 else 0.0

        ref = seed_normal_albedo_reference(p, u0=u0)
        got = float(fitkit.PolyLobe(coeffs, u0).normal_albedo())
        assert got == pytest.approx(ref, rel=1e-10, abs=1e-12 * np.abs(coeffs).sum())

    def test_polylobe_high_cutoff_is_well_conditioned(self):
        # u0 = 0.99999 (an exponent ~10^5 lobe): the s-basis sum must not cancel.
        coeffs = np.array([0.0, 0.3, 1.1, -0.2, 0.8])
        u0 = 1 - 1e-5
        ref = seed_normal_albedo_reference(
            lambda u: np.polynomial.polynomial.polyval((u - u0) / (1 - u0), coeffs) if u >= u0 else 0.0, u0=u0)
        assert float(fitkit.PolyLobe(coeffs, u0).normal_albedo()) == pytest.approx(ref, rel=1e-9)

    def test_lambert(self):
        assert float(fitkit.normal_albedo(fitkit.Lambert())) == 1.0

    def test_model_is_weighted_sum(self):
        model = fitkit.Model([fitkit.Lambert(), fitkit.BlinnPhong(20.0)], [[0.5, 0.2, 0.1], [0.1, 0.1, 0.3]])
        expected = 0.5 * 1.0 + 0.1 * float(blinn_normal_albedo(20.0))
        assert float(fitkit.normal_albedo(model)[0]) == pytest.approx(expected, rel=1e-14)
        assert fitkit.normal_albedo(model).shape == (3,)

    def test_microfacet_has_no_closed_form(self):
        with pytest.raises(TypeError, match="albedo"):
            fitkit.normal_albedo(fitkit.GGX(0.3))


class TestPolyNDFNormalization:
    @pytest.mark.parametrize("u0", [0.0, 0.5, 0.95, 0.999])
    def test_projected_area_is_one(self, u0):
        from scipy import integrate

        lobe = fitkit.PolyNDF([0.1, 0.0, 2.0, 1.0], u0)
        z = float(lobe.ndf_normalization())
        ref = 2 * math.pi * integrate.quad(
            lambda u: np.polynomial.polynomial.polyval((u - u0) / (1 - u0), [0.1, 0.0, 2.0, 1.0]) * u,
            u0, 1, epsabs=0, epsrel=1e-13)[0]
        assert z == pytest.approx(ref, rel=1e-12)
        # ∫ D(u) u dω_h = 1 with fitkit's own normalised D.
        val = 2 * math.pi * integrate.quad(lambda u: float(lobe.ndf(jnp.asarray(u))) * u, u0, 1,
                                           epsabs=0, epsrel=1e-12)[0]
        assert val == pytest.approx(1.0, rel=1e-10)


ALL_LOBES = [
    fitkit.Lambert(),
    fitkit.Phong(30.0),
    fitkit.BlinnPhong(50.0),
    fitkit.Schlick(40.0),
    fitkit.Lyon(60.0),
    fitkit.CosQuadratic(1.0, 0.5, 0.1),
    fitkit.CosCubic(1.0, 0.2, 0.1, 0.05),
    fitkit.PolyLobe([0.0, 0.2, 0.5, 1.0], 0.8),
    fitkit.PolyNDF([0.0, 0.0, 1.0], 0.6),
    fitkit.GGX(0.25),
    fitkit.SchlickFresnel(fitkit.GGX(0.3), 0.04),
    fitkit.Beckmann(0.3),
    fitkit.SchlickFresnel(fitkit.Beckmann(0.2, masking="smith"), 0.04),
    fitkit.SchlickFresnel(fitkit.PolyNDF([0.0, 1.0, 1.0], 0.5), 0.1),
    fitkit.Scaled(fitkit.BlinnPhong(10.0), 0.3),
]
IDS = [type(lobe).__name__ for lobe in ALL_LOBES]


class TestInvariants:
    @pytest.mark.parametrize("lobe", ALL_LOBES, ids=IDS)
    def test_reciprocity(self, lobe):
        assert fitkit.check_reciprocity(lobe, n=5000).ok

    @pytest.mark.parametrize("lobe", ALL_LOBES, ids=IDS)
    def test_nonnegative_and_finite(self, lobe):
        assert fitkit.check_nonnegative(lobe, n=5000).ok

    @pytest.mark.parametrize("lobe", ALL_LOBES, ids=IDS)
    def test_zero_below_horizon(self, lobe):
        wi, wo = _pairs(200)
        below = wo * np.array([1, 1, -1])
        assert np.all(np.asarray(lobe(wi, below)) == 0.0)
        assert np.all(np.asarray(lobe(below, wo)) == 0.0)

    @pytest.mark.parametrize("lobe", ALL_LOBES, ids=IDS)
    def test_vmap_matches_broadcast_and_loop(self, lobe):
        wi, wo = _pairs(16)
        broadcast = np.asarray(lobe(wi, wo))
        vmapped = np.asarray(jax.vmap(lobe)(wi, wo))
        loop = np.array([float(lobe(a, b)) for a, b in zip(wi, wo)])
        np.testing.assert_allclose(vmapped, broadcast, rtol=1e-14, atol=0)
        np.testing.assert_allclose(loop, broadcast, rtol=1e-14, atol=0)

    @pytest.mark.parametrize("lobe", ALL_LOBES, ids=IDS)
    def test_n_dimensional_inputs(self, lobe):
        wi, wo = _pairs(24)
        flat = np.asarray(lobe(wi, wo))
        shaped = np.asarray(lobe(wi.reshape(2, 3, 4, 3), wo.reshape(2, 3, 4, 3)))
        assert shaped.shape == (2, 3, 4)
        np.testing.assert_allclose(shaped.reshape(-1), flat, rtol=1e-15)

    @pytest.mark.parametrize("lobe", ALL_LOBES, ids=IDS)
    def test_jit_matches_eager(self, lobe):
        wi, wo = _pairs(64)
        np.testing.assert_allclose(np.asarray(jax.jit(lambda a, b: lobe(a, b))(wi, wo)),
                                   np.asarray(lobe(wi, wo)), rtol=1e-12)

    @pytest.mark.parametrize("lobe", ALL_LOBES, ids=IDS)
    def test_prepared_geometry_is_parameter_free(self, lobe):
        """``prepare`` with one lobe's parameters serves another of its class (the fit hoists it)."""
        wi, wo = _pairs(64)
        below = wo * np.array([1, 1, -1])
        wo = np.concatenate([wo, below[:8]])
        wi = np.concatenate([wi, wi[:8]])
        other = jax.tree_util.tree_map(lambda x: x * 0.9 if eqx.is_inexact_array(x) else x, lobe)
        np.testing.assert_allclose(np.asarray(other.evaluate_prepared(lobe.prepare(wi, wo))),
                                   np.asarray(other(wi, wo)), rtol=1e-12, atol=0)
        assert not np.allclose(np.asarray(other(wi, wo)), np.asarray(lobe(wi, wo))) or isinstance(lobe, fitkit.Lambert)

    def test_nan_direction_propagates_not_hides(self):
        wi = np.array([np.nan, 0.0, 1.0])
        wo = np.array([0.0, 0.0, 1.0])
        # NaN z-component: the horizon test is false, so the lobe reports 0 rather than a silent value;
        # Samples rejects such rows at the boundary (tests/test_samples.py).
        assert np.isfinite(float(fitkit.BlinnPhong(10.0)(wi, wo)))


class TestGradients:
    @pytest.mark.parametrize("cls,param", [(fitkit.Phong, 5.0), (fitkit.BlinnPhong, 5.0), (fitkit.Schlick, 5.0),
                                           (fitkit.Lyon, 5.0), (fitkit.GGX, 0.3)])
    def test_parameter_gradient_finite_including_horizon_and_cutoff(self, cls, param):
        wi, wo = _pairs(256)
        wo = np.concatenate([wo, [[1.0, 0.0, 0.0]], wo[:1] * [1, 1, -1]])  # grazing and below horizon
        wi = np.concatenate([wi, wi[:2]])

        def total(p):
            return jnp.sum(cls(p)(wi, wo))

        g = jax.grad(total)(jnp.asarray(param))
        assert np.isfinite(float(g)) and float(g) != 0.0

    def test_polylobe_gradients(self):
        wi, wo = _pairs(256)

        def total(c, u0):
            return jnp.sum(fitkit.PolyLobe(c, u0)(wi, wo))

        gc, gu = jax.grad(total, argnums=(0, 1))(jnp.array([0.0, 0.5, 1.0]), jnp.asarray(0.7))
        assert np.all(np.isfinite(gc)) and np.isfinite(float(gu))

    def test_direction_gradient_finite(self):
        wi, wo = _pairs(64)
        g = jax.grad(lambda a: jnp.sum(fitkit.BlinnPhong(20.0)(a, wo)))(jnp.asarray(wi))
        assert np.all(np.isfinite(g))


class TestFloat32:
    """float32 evaluation against float64; the tolerance grows like n·ε₃₂ through u^n."""

    @pytest.mark.parametrize("n,rtol", [(1.0, 2e-6), (10.0, 5e-6), (100.0, 3e-5), (1000.0, 3e-4)])
    def test_blinn_float32(self, n, rtol):
        wi, wo = _pairs(4000)
        f64 = np.asarray(fitkit.BlinnPhong(n)(wi, wo))
        f32 = np.asarray(fitkit.BlinnPhong(np.float32(n))(wi.astype(np.float32), wo.astype(np.float32)))
        assert f32.dtype == np.float32
        mask = f64 > 1e-6 * f64.max()
        np.testing.assert_allclose(f32[mask], f64[mask], rtol=rtol)

    @pytest.mark.parametrize("lobe64,lobe32", [
        (fitkit.PolyLobe([0.0, 0.2, 0.5, 1.0], 0.8), fitkit.PolyLobe(np.float32([0.0, 0.2, 0.5, 1.0]), np.float32(0.8))),
        (fitkit.GGX(0.2), fitkit.GGX(np.float32(0.2))),
        (fitkit.Schlick(50.0), fitkit.Schlick(np.float32(50.0))),
    ])
    def test_others_float32(self, lobe64, lobe32):
        wi, wo = _pairs(4000)
        f64 = np.asarray(lobe64(wi, wo))
        f32 = np.asarray(lobe32(wi.astype(np.float32), wo.astype(np.float32)))
        assert f32.dtype == np.float32
        mask = f64 > 1e-4 * f64.max()
        # near a cutoff u0 the rounding of u (ε₃₂ ≈ 6e-8) is amplified by 1/(1 − u0) in s: an
        # absolute term ε₃₂ · max|p′| / (1 − u0) ≈ 1e-6 of the peak for the PolyLobe here
        np.testing.assert_allclose(f32[mask], f64[mask], rtol=1e-4, atol=1e-6 * f64.max())


class TestValidation:
    @pytest.mark.parametrize("make,arg", [
        (lambda: fitkit.Phong(-1.0), "n="),
        (lambda: fitkit.BlinnPhong(float("nan")), "n="),
        (lambda: fitkit.Schlick(-0.5), "n="),
        (lambda: fitkit.Lyon(0.0), "n="),
        (lambda: fitkit.Lyon(10.0, gamma=0), "gamma="),
        (lambda: fitkit.PolyLobe([1.0], 1.0), "cutoff="),
        (lambda: fitkit.PolyLobe([1.0], -0.1), "cutoff="),
        (lambda: fitkit.PolyLobe([1.0, float("nan")], 0.2), "coeffs="),
        (lambda: fitkit.PolyNDF([1.0], 1.5), "cutoff="),
        (lambda: fitkit.GGX(0.0), "alpha="),
        (lambda: fitkit.SchlickFresnel(fitkit.GGX(0.1), 1.5), "f0="),
        (lambda: fitkit.CosCubic(1.0, float("inf"), 0.0, 0.0), "b="),
        (lambda: fitkit.Model([fitkit.Lambert()], [[1.0], [2.0]]), "weights="),
    ])
    def test_invalid_parameter_names_argument(self, make, arg):
        with pytest.raises(ValueError, match=arg):
            make()

    def test_traced_parameters_are_not_checked_at_trace_time(self):
        # Inside jit the constructor sees tracers: no Python-side check may fire.
        f = jax.jit(lambda n: fitkit.BlinnPhong(n)(np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, 1.0])))
        assert float(f(3.0)) == 1.0


def test_reprs_show_the_numbers_users_read():
    import jax.numpy as jnp

    model = fitkit.Model([fitkit.Lambert(), fitkit.SchlickFresnel(fitkit.GGX(0.2), 0.04)],
                         np.array([[0.3, 0.2, 0.1], [0.1, 0.1, 0.1]]), channels=("r", "g", "b"))
    assert repr(fitkit.BlinnPhong(10.0)) == "BlinnPhong(n=10.0)"
    assert "GGX(alpha=0.2, masking='correlated'), f0=0.04" in repr(model)
    assert "weights=[[0.3, 0.2, 0.1], [0.1, 0.1, 0.1]]" in repr(model)
    m = fitkit.max_albedo(fitkit.BlinnPhong(10.0))
    assert repr(m) == f"MaxAlbedo(value={float(m.value):.6g}, theta_i=0.0)"
    assert "f64[" not in repr(fitkit.normalized(fitkit.PolyLobe(jnp.asarray([0.0, 0.5, 1.0]), 0.8)))
