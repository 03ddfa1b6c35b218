"""Property-based invariants (hypothesis) over random valid models and geometries (issue 8).

Random models are drawn through the fitter's own parametrisation
(``LobeSpec.natural`` / ``lobe_from_natural``): any raw vector gives a valid lobe of the
family (exponents in range, Bernstein coefficients ≥ 0, cutoffs < 1, f0 ∈ (0, 1)), so
every draw is a model fitkit can produce. Random per-channel weights are scaled to be
energy-conserving with the lobes' measured maximum albedo (``fitkit.max_albedo``).
Example counts are small and the quadrature-based checks (``fitkit.max_albedo``, ≈ 10 s of
compilation per model structure on a loaded 2-core machine) use few lobe structures, so the
file stays within a minute; the structure-cheap checks cover every family.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

import data_synth as ds
import fitkit
from fitkit import LobeSpec

TERMS = [LobeSpec("lambert"), LobeSpec("phong"), LobeSpec("blinn"), LobeSpec("schlick"), LobeSpec("lyon"),
         LobeSpec("cosquad"), LobeSpec("coscubic"), LobeSpec("poly", 2), LobeSpec("poly", 4), LobeSpec("poly", 6),
         LobeSpec("ndfpoly", 3), LobeSpec("ggx"), LobeSpec("blinn", fresnel=True), LobeSpec("poly", 3, fresnel=True)]
SETTINGS = dict(deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])


def _lobe(term, raw):
    return term.lobe_from_natural(term.natural(jnp.asarray(raw, jnp.float64)))


@st.composite
def lobes(draw, terms=TERMS):
    term = draw(st.sampled_from(terms))
    raw = draw(st.lists(st.floats(-6.0, 6.0), min_size=term.n_shape, max_size=term.n_shape))
    return term, _lobe(term, raw)


def _directions(seed, n, grazing=False):
    """Uniform pairs plus the hard cases: the exact mirror pair, grazing and retro pairs."""
    rng = np.random.default_rng(seed)

    def dirs(m):
        z = rng.uniform(1e-4, 1.0, m)
        phi = rng.uniform(0, 2 * math.pi, m)
        r = np.sqrt(1 - z * z)
        return np.stack([r * np.cos(phi), r * np.sin(phi), z], -1)

    wi, wo = dirs(n), dirs(n)
    mirror = wi * np.array([-1.0, -1.0, 1.0])
    extra_i = np.concatenate([wi[:8], np.array([[0.0, 0.0, 1.0], [math.sin(1.55), 0.0, math.cos(1.55)]])])
    extra_o = np.concatenate([mirror[:8], np.array([[0.0, 0.0, 1.0], [-math.sin(1.55), 0.0, math.cos(1.55)]])])
    return np.concatenate([wi, extra_i, wi[:4]]), np.concatenate([wo, extra_o, wi[:4]])


@settings(max_examples=15, **SETTINGS)
@given(lobes(), st.integers(0, 2**31 - 1))
def test_lobes_nonnegative_finite_and_reciprocal(term_lobe, seed):
    term, lobe = term_lobe
    wi, wo = _directions(seed, 256)
    f = np.asarray(lobe(wi, wo))
    assert np.all(np.isfinite(f)), f"{term}: non-finite values"
    assert np.all(f >= 0.0), f"{term}: min f = {f.min()}"
    if type(lobe).reciprocal:
        g = np.asarray(lobe(wo, wi))
        scale = max(float(np.max(np.abs(f))), 1e-300)
        assert np.max(np.abs(f - g)) <= 1e-9 * scale, f"{term}: not reciprocal"
    below = np.asarray(lobe(wi * np.array([1.0, 1.0, -1.0]), wo))
    assert np.all(below == 0.0), f"{term}: non-zero below the horizon"


@settings(max_examples=6, **SETTINGS)
@given(st.lists(st.sampled_from(TERMS), min_size=1, max_size=3), st.integers(0, 2**31 - 1))
def test_model_gradients_finite(terms, seed):
    """∂/∂θ of the model (fitter parametrisation, strict energy) is finite everywhere, mirror pairs included."""
    spec = fitkit.ModelSpec(tuple(terms))
    rng = np.random.default_rng(seed)
    C = 3
    raw = jnp.asarray(rng.normal(0.0, 3.0, spec.n_params(C)))
    wi, wo = _directions(seed, 64)

    def total(p):
        return jnp.sum(spec.model(p, C)(wi, wo))

    value, grad = jax.value_and_grad(total)(raw)
    assert np.isfinite(float(value)), f"{spec}: non-finite model"
    assert np.all(np.isfinite(np.asarray(grad))), f"{spec}: non-finite gradient {np.asarray(grad)}"


@settings(max_examples=4, **SETTINGS)
# polyN is left out: its max albedo can sit off normal incidence (test_stability_regressions.py)
@given(lobes([LobeSpec("blinn"), LobeSpec("schlick")]), st.lists(st.floats(0.0, 1.0), min_size=3, max_size=3), st.integers(0, 2**31 - 1))
def test_random_energy_conserving_model_is_below_one(term_lobe, budget, seed):
    """Lambert + a random lobe, per-channel weights scaled by the closed-form max albedo: ≤ 1 measured."""
    term, lobe = term_lobe
    rng = np.random.default_rng(seed)
    t = rng.dirichlet(np.ones(3), size=3).T[:2] * np.asarray(budget)[None]  # (2 lobes, 3 channels), Σ ≤ 1
    weights = t / np.array([[1.0], [float(lobe.normal_albedo())]])
    model = fitkit.Model([fitkit.Lambert(), lobe], weights)
    m = np.asarray(fitkit.max_albedo(model).value)
    assert np.all(m <= t.sum(axis=0) + 1e-6), f"{term}: max albedo {m} above budget {t.sum(axis=0)}"


@settings(max_examples=4, **SETTINGS)
@given(lobes([LobeSpec("blinn"), LobeSpec("ggx")]))
def test_normalized_lobe_has_max_albedo_one(term_lobe):
    term, lobe = term_lobe
    value = float(np.max(np.asarray(fitkit.max_albedo(fitkit.normalized(lobe)).value)))
    assert value == pytest.approx(1.0, abs=1e-6), f"{term}: max albedo of normalized lobe = {value}"


_FIT_N = 256


def _blinn_campaign(log_n, total, noise, seed):
    """Lambert + normalized Blinn–Phong(e^log_n) with albedo ``total`` split at random, _FIT_N samples."""
    rng = np.random.default_rng(seed)
    split = rng.uniform(0.05, 0.95)
    truth = fitkit.Model([fitkit.Lambert(), fitkit.normalized(fitkit.BlinnPhong(math.exp(log_n)))],
                         np.array([[total * split], [total * (1 - split)]]))
    return ds.synthesize(truth, f"hemisphere:n={_FIT_N}", noise=f"mult:{noise}" if noise > 0 else None,
                         seed=seed % 1000)


@settings(max_examples=3, **SETTINGS)
@given(st.just("lambert+blinn"), st.floats(math.log(5.0), math.log(2000.0)),
       st.floats(0.3, 0.99), st.floats(0.0, 0.1), st.integers(0, 10**6))
def test_energy_at_most_one_after_every_fit(spec, log_n, total, noise, seed):
    """Small random synthetic fits: the fitted model's max albedo (closed form and dense quadrature) ≤ 1."""
    r = fitkit.fit(spec, _blinn_campaign(log_n, total, noise, seed), throw=False)
    assert np.all(np.asarray(r.max_albedo) <= 1.0 + 1e-6), r
    dense = np.asarray(fitkit.max_albedo(r.model).value)
    assert np.all(dense <= 1.0 + 1e-6), f"{spec}: dense max albedo {dense}"


@settings(max_examples=4, **SETTINGS)
@given(st.sampled_from(["lambert+poly4", "lambert+poly3:fresnel"]), st.floats(math.log(5.0), math.log(3000.0)),
       st.floats(0.3, 1.6), st.floats(0.0, 0.05), st.integers(0, 10**6))
def test_fitted_polynomial_lobes_keep_their_shape_constraints(spec, log_n, total, noise, seed):
    """Random Blinn truths (some beyond the energy budget: total up to 1.6) fitted by polynomial lobes: the
    fitted Bernstein coefficients are ≥ 0, non-decreasing, start at b₀ = 0 and end at b_N = 1, the lobe is
    non-negative and non-decreasing in N·H on a dense grid, and the dense max albedo is ≤ 1."""
    r = fitkit.fit(spec, _blinn_campaign(log_n, total, noise, seed), throw=False)
    names = list(r.natural_names)
    b = np.asarray([r.natural[names.index(f"1:{r.spec.terms[1]}.b{k}")] for k in range(r.spec.terms[1].degree + 1)])
    assert b[0] == 0.0 and b[-1] == pytest.approx(1.0, abs=1e-12)
    assert np.all(np.diff(b) >= -1e-12), b
    lobe = r.model.lobes[1]
    base = lobe.lobe if hasattr(lobe, "lobe") else lobe  # the polynomial under the Fresnel factor
    u = np.linspace(0.0, 1.0, 2001)
    wi = np.stack([np.zeros_like(u), np.zeros_like(u), np.ones_like(u)], -1)
    wo = np.stack([2 * u * np.sqrt(1 - u * u), np.zeros_like(u), 2 * u * u - 1], -1)  # N·H = u for wi = N
    up = wo[:, 2] > 1e-6
    values = np.asarray(base(wi[up], wo[up]))
    assert np.all(values >= 0.0) and np.all(np.diff(values) >= -1e-9 * np.max(values)), spec
    dense = np.asarray(fitkit.max_albedo(r.model).value)
    assert np.all(dense <= 1.0 + 1e-6), f"{spec}: dense max albedo {dense}"
