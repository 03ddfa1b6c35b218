"""Directional albedo by quadrature, its maximum over incidence, normalization, white furnace."""

import math

import numpy as np
import pytest

import fitkit

from .helpers import albedo_reference, ref_blinn, ref_ggx, ref_phong


class TestAlbedoAgainstClosedForms:
    """At normal incidence the quadrature must reproduce every closed form (1e-9 relative)."""

    @pytest.mark.parametrize("lobe", [
        fitkit.BlinnPhong(0.0), fitkit.BlinnPhong(1.0), fitkit.BlinnPhong(10.0), fitkit.BlinnPhong(1000.0),
        fitkit.BlinnPhong(10000.0), fitkit.Phong(3.0), fitkit.Phong(10000.0), fitkit.Schlick(100.0),
        fitkit.Lyon(500.0), fitkit.CosCubic(1.0, 0.3, 0.2, 0.1), fitkit.PolyLobe([0.5, 0.0, 1.0], 0.99),
        fitkit.PolyLobe([0.0, 0.3, 1.2], 0.9999),
    ], ids=lambda lobe: f"{type(lobe).__name__}")
    def test_normal_incidence(self, lobe):
        assert float(fitkit.albedo(lobe, 0.0)) == pytest.approx(float(lobe.normal_albedo()), rel=1e-9)

    @pytest.mark.parametrize("theta_deg", [0.0, 30.0, 70.0, 89.0])
    def test_lambert_is_one_everywhere(self, theta_deg):
        assert float(fitkit.albedo(fitkit.Lambert(), math.radians(theta_deg))) == pytest.approx(1.0, rel=1e-10)


class TestAlbedoAgainstIndependentQuadrature:
    """Oblique incidence: nested scipy quadrature in (θo, φo) of independent formulas."""

    @pytest.mark.parametrize("n,theta_deg", [(10.0, 30.0), (100.0, 60.0), (1000.0, 45.0)])
    def test_blinn(self, n, theta_deg):
        t = math.radians(theta_deg)
        ref = albedo_reference(ref_blinn(n), t)
        assert float(fitkit.albedo(fitkit.BlinnPhong(n), t)) == pytest.approx(ref, rel=1e-6)

    @pytest.mark.parametrize("n,theta_deg", [(20.0, 40.0), (300.0, 75.0)])
    def test_phong(self, n, theta_deg):
        t = math.radians(theta_deg)
        ref = albedo_reference(ref_phong(n), t)
        assert float(fitkit.albedo(fitkit.Phong(n), t)) == pytest.approx(ref, rel=1e-6)

    @pytest.mark.parametrize("alpha,theta_deg", [(0.3, 45.0), (0.5, 80.0)])
    def test_ggx(self, alpha, theta_deg):
        t = math.radians(theta_deg)
        ref = albedo_reference(ref_ggx(alpha), t)
        assert float(fitkit.albedo(fitkit.GGX(alpha), t)) == pytest.approx(ref, rel=1e-6)

    def test_high_exponent_converged(self):
        # n = 10⁴ (width ≈ 0.01 rad): doubling the node counts changes nothing at 1e-9.
        lobe = fitkit.BlinnPhong(1e4)
        t = np.radians([30.0, 60.0, 85.0, 89.5])
        coarse = np.asarray(fitkit.albedo(lobe, t))
        fine = np.asarray(fitkit.albedo(lobe, t, radial_order=20, azimuth_order=96))
        np.testing.assert_allclose(coarse, fine, rtol=1e-9)


class TestAlbedoShapes:
    def test_vectorised_over_theta(self):
        t = np.radians(np.linspace(0, 80, 12)).reshape(3, 4)
        a = fitkit.albedo(fitkit.BlinnPhong(20.0), t)
        assert a.shape == (3, 4)
        loop = [float(fitkit.albedo(fitkit.BlinnPhong(20.0), x)) for x in t.reshape(-1)]
        np.testing.assert_allclose(np.asarray(a).reshape(-1), loop, rtol=1e-13)

    def test_model_gives_channels(self):
        model = fitkit.Model([fitkit.Lambert(), fitkit.Phong(50.0)], [[0.5, 0.4, 0.3], [0.1, 0.2, 0.3]])
        a = fitkit.albedo(model, np.radians([0.0, 45.0]))
        assert a.shape == (2, 3)
        expected0 = 0.5 + 0.1 * 2 * math.pi / 52
        assert float(a[0, 0]) == pytest.approx(expected0, rel=1e-9)

    @pytest.mark.parametrize("bad", [-0.1, math.pi / 2, float("nan")])
    def test_invalid_theta(self, bad):
        with pytest.raises(ValueError, match="theta_i"):
            fitkit.albedo(fitkit.Lambert(), bad)


class TestMaxAlbedo:
    @pytest.mark.parametrize("lobe", [fitkit.BlinnPhong(5.0), fitkit.BlinnPhong(500.0), fitkit.Phong(50.0),
                                      fitkit.PolyLobe([0.0, 0.5, 1.0], 0.9)], ids=lambda x: type(x).__name__)
    def test_plain_lobes_peak_at_normal(self, lobe):
        # What fitkit's closed-form normalization relies on: measured, not assumed.
        m = fitkit.max_albedo(lobe)
        assert float(m.value) == pytest.approx(float(lobe.normal_albedo()), rel=1e-9)

    @pytest.mark.parametrize("cutoff", [0.0, 0.5, 0.7, 0.72, 0.8, 0.9, 0.97, 0.995])
    def test_step_lobes_peak_at_normal(self, cutoff):
        # 1[N·H ≥ c]: every non-decreasing lobe in N·H is a positive mixture of these, so this is why
        # the fitter's non-decreasing polynomial lobes may use the closed-form normal albedo as bound.
        m = fitkit.max_albedo(fitkit.PolyLobe([1.0], cutoff))
        assert float(m.value) <= float(fitkit.PolyLobe([1.0], cutoff).normal_albedo()) * (1 + 1e-9)

    def test_fresnel_moves_the_maximum_to_grazing(self):
        lobe = fitkit.SchlickFresnel(fitkit.GGX(0.3), 0.04)
        m = fitkit.max_albedo(lobe)
        assert float(m.theta_i) > math.radians(80)
        assert float(m.value) > 2 * float(fitkit.albedo(lobe, 0.0))

    def test_per_channel(self):
        model = fitkit.Model([fitkit.Lambert(), fitkit.SchlickFresnel(fitkit.GGX(0.2), 0.04)],
                             [[0.8, 0.1], [0.0, 0.9]])
        m = fitkit.max_albedo(model)
        assert m.value.shape == (2,)
        assert float(m.value[0]) == pytest.approx(0.8, rel=1e-9)
        assert float(m.theta_i[1]) > math.radians(80)


class TestEnergy:
    @pytest.mark.parametrize("lobe", [fitkit.GGX(0.05), fitkit.GGX(0.5), fitkit.PolyNDF([0.0, 0.0, 1.0], 0.6),
                                      fitkit.PolyNDF([1.0, 2.0, 0.5, 3.0], 0.0),
                                      fitkit.SchlickFresnel(fitkit.PolyNDF([0.0, 1.0], 0.9), 0.5)],
                             ids=lambda x: type(x).__name__)
    def test_microfacet_white_furnace(self, lobe):
        # NDF normalized in closed form + G ≤ 1 + F ≤ 1 ⇒ albedo ≤ 1 at every incidence.
        assert fitkit.white_furnace(lobe).ok

    @pytest.mark.parametrize("lobe", [fitkit.BlinnPhong(30.0), fitkit.Phong(1000.0), fitkit.CosCubic(1.0, 0.3, 0.2, 0.1),
                                      fitkit.PolyLobe([0.0, 0.1, 1.0], 0.95),
                                      fitkit.SchlickFresnel(fitkit.GGX(0.3), 0.04)],
                             ids=lambda x: type(x).__name__)
    def test_normalized_conserves_energy_exactly(self, lobe):
        m = fitkit.max_albedo(fitkit.normalized(lobe))
        assert float(m.value) == pytest.approx(1.0, rel=1e-9)

    def test_normalized_uses_seed_factor_when_normal_is_max(self):
        lobe = fitkit.BlinnPhong(40.0)
        assert float(fitkit.normalized(lobe).scale) == pytest.approx(1.0 / float(lobe.normal_albedo()), rel=1e-14)

    def test_normalized_rejects_zero_lobe(self):
        with pytest.raises(ValueError, match="positive"):
            fitkit.normalized(fitkit.PolyLobe([0.0], 0.5))
