"""Fits with PolyNDF microfacet lobes (ndfpolyN): recovery on synthetic data, energy by dense quadrature."""

import numpy as np
import pytest

import fitkit
from fitkit._fit._energy import albedo_bound, unit_bound

from .test_fit import RHO, assert_energy, synth


def test_lambert_ndfpoly3_recovers_polyndf_truth():
    rng = np.random.default_rng(3)
    ndf = fitkit.PolyNDF(np.array([0.0, 0.0, 1.0, 2.0]), 0.9)
    truth = fitkit.Model([fitkit.Lambert(), ndf], np.stack([RHO, [0.05, 0.06, 0.07]]))
    s = synth(rng, truth, width=0.3)
    r = fitkit.fit("lambert+ndfpoly3", s)
    assert r.converged and r.result == 0, r
    assert r.rel_rmse < 0.015, r  # 1% noise
    np.testing.assert_allclose(r.coefficients[0], RHO, rtol=0.02)
    value = assert_energy(r.model)
    np.testing.assert_allclose(r.max_albedo, value)


def test_lambert_ndfpoly4_fresnel_fits_ggx_fresnel_truth():
    rng = np.random.default_rng(4)
    spec_lobe = fitkit.SchlickFresnel(fitkit.GGX(0.2), 0.05)
    truth = fitkit.Model([fitkit.Lambert(), spec_lobe], np.stack([RHO, [0.3, 0.35, 0.4]]))
    s = synth(rng, truth, width=0.2)
    r = fitkit.fit("lambert+ndfpoly4:fresnel", s, loss="cosine")  # the loss (and program) of test_fit_optimum.py
    assert r.converged and r.result == 0, r
    # GGX's long tails are outside the cut-off polynomial family: 1% noise, 3.1% fit (3.2% with the l2 loss)
    assert r.rel_rmse < 0.05, r
    assert_energy(r.model)
    assert np.all(r.max_albedo <= 1 + 1e-6)


@pytest.mark.parametrize("name, lobe", [
    ("ggx", fitkit.GGX(2.0)),
    ("ndfpoly3", fitkit.PolyNDF(np.array([0.0, 0.0, 0.0, 1.0]), 0.999)),
])
def test_microfacet_unit_bound_is_an_upper_bound(name, lobe):
    """A_l = 1 for microfacet terms without Fresnel (the masking normalization, _fit/_energy.py)."""
    term = fitkit.parse_spec(name).terms[0]
    assert unit_bound(term)
    assert float(albedo_bound(term, lobe, np.float64)) == 1.0
    value = float(fitkit.max_albedo(lobe).value)
    assert 0.97 < value <= 1 + 1e-9
