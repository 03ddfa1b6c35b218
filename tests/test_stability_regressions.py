"""Regression tests for what the stability study (benchmarks/stability.py, docs/stability.md) found."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import data_synth as ds
import fitkit


def _campaign(n=200):
    truth = fitkit.Model([fitkit.Lambert(), fitkit.normalized(fitkit.BlinnPhong(100.0))], np.array([[0.5], [0.4]]))
    return ds.synthesize(truth, f"hemisphere:n={n}", noise="mult:0.01", seed=1)


def test_fit_batch_float32_under_x64():
    """Found: fit_batch(precision='float32') raised 'Vector and operator structures do not match'
    under jax_enable_x64 (optimistix's trust-region step size is a float64 constant that
    leaks into the vmapped damped system). Fixed in fitkit/_fit/_batch.py: float32
    batches trace with x64 off, as fit() already did."""
    s = _campaign()
    b = fitkit.fit_batch("lambert+blinn", [s, s.subset(np.arange(s.n_samples) < 150)], precision="float32")
    assert b.params.dtype == np.float32
    assert list(b.result) == [0, 0]
    ref = fitkit.fit("lambert+blinn", s)
    assert b.rel_rmse[0] == pytest.approx(ref.rel_rmse, rel=1e-3)
    assert jax.config.jax_enable_x64  # the scope did not leak


def test_dogleg_float32_under_x64():
    """Same leak broke dogleg in float32 ('cond branches must have equal output types')."""
    s = _campaign()
    r = fitkit.fit("lambert+blinn", s, solver="dogleg", precision="float32")
    assert r.converged and r.rel_rmse < 0.05


def test_non_monotone_poly_lobe_breaks_the_normal_incidence_bound():
    """Found by tests/test_properties.py: this non-negative but non-monotone lobe (Bernstein
    coefficients peaked mid-support, cutoff 0.5) reaches 3.6 % more than its normal albedo at
    grazing incidence. Why the fitter restricts polyN to non-decreasing lobes (next test)."""
    lobe = fitkit.PolyLobe(np.array([0.14884758, 0.0, 1.53457256, -3.06914513, 1.53457256]), 0.49995)
    measured = float(fitkit.max_albedo(lobe).value)
    assert measured > float(lobe.normal_albedo()) * 1.03


@pytest.mark.parametrize("spec", ["poly4", "poly2", "coscubic", "cosquad"])
def test_fitted_poly_lobes_peak_at_normal_incidence(spec):
    """Fix: plain polynomial lobes are parametrised with non-decreasing Bernstein coefficients
    (fitkit._spec._monotone_bernstein), so for any parameters the closed-form normal albedo the
    strict energy constraint uses is the maximum over incidence."""
    term = fitkit.parse_spec(spec).terms[0]
    rng = np.random.default_rng(7)
    for _ in range(3):
        raw = jnp.asarray(rng.normal(scale=2.0, size=term.n_shape))
        lobe = term.lobe_from_natural(term.natural(raw))
        assert float(fitkit.max_albedo(lobe).value) <= float(lobe.normal_albedo()) * (1 + 1e-9)
        assert lobe.min_on_support() >= -1e-12
