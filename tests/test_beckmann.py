"""The Beckmann family: the worked example of adding a lobe family (docs/fitting.md, "Adding a lobe family").

One lobe file (fitkit/_lobes/beckmann.py), one record (fitkit/_families.py) and one emitter
(fitkit/export/_codegen.py); everything else (the spec grammar, the fitter, the energy bound, the model
file, the lobe strings, the selection cost, the exports) comes from the record. These tests check the lobe
against independent formulas and that each derived part knows it; the shared suites (tests/test_lobes.py
invariants, tests/test_export.py compiled C/GLSL/HLSL, tests/test_model_file.py) list it too.
"""

import math

import jax.numpy as jnp
import numpy as np
import pytest
from scipy import integrate

import fitkit
from fitkit._lobes.beckmann import beckmann_lambda, beckmann_ndf

from .helpers import gonio_directions


def _reference_ndf(cos_h, alpha):
    """Beckmann (1963): D = exp(−tan²θ/m²)/(π m² cos⁴θ), in the math module."""
    tan2 = (1 - cos_h * cos_h) / (cos_h * cos_h)
    return math.exp(-tan2 / alpha**2) / (math.pi * alpha**2 * cos_h**4)


@pytest.mark.parametrize("alpha", [0.05, 0.3, 1.0])
def test_ndf_is_the_formula_and_projects_to_unit_area(alpha):
    for c in (0.2, 0.7, 0.999):
        assert float(beckmann_ndf(jnp.asarray(c), alpha)) == pytest.approx(_reference_ndf(c, alpha), rel=1e-12)
    area, _ = integrate.quad(lambda t: _reference_ndf(math.cos(t), alpha) * math.cos(t) * math.sin(t) * 2 * math.pi,
                             0, math.pi / 2, points=[min(alpha, 1.0)], limit=400)
    assert area == pytest.approx(1.0, rel=1e-8)


@pytest.mark.parametrize("alpha, theta", [(0.3, 1.0), (0.6, 1.3), (1.0, 0.5), (0.05, 1.5)])
def test_smith_lambda_is_the_integral_over_slopes(alpha, theta):
    """Λ(μ) = (1/μ) ∫_μ^∞ (q − μ) P(q) dq, μ = cot θ, with Beckmann's 1-D slope distribution
    P(q) = exp(−q²/α²)/(α√π) (Smith 1967; Heitz 2014, §5.2), by scipy — not the erfc closed form."""
    mu = 1.0 / math.tan(theta)
    tail, _ = integrate.quad(lambda q: (q - mu) * math.exp(-q * q / alpha**2) / (alpha * math.sqrt(math.pi)),
                             mu, math.inf, epsabs=0.0, epsrel=1e-12)
    assert float(beckmann_lambda(jnp.asarray(math.cos(theta)), alpha)) == pytest.approx(tail / mu, rel=1e-9)


def test_every_derived_part_knows_the_family(tmp_path):
    spec = fitkit.parse_spec("lambert+beckmann:smith:fresnel")
    assert [t.name for t in spec.terms] == ["lambert", "beckmann"] and spec.terms[1].masking == "smith"
    lobe = fitkit.lobe_from_string("beckmann(0.2):fresnel(0.04)")
    assert isinstance(lobe.lobe, fitkit.Beckmann) and float(lobe.lobe.alpha) == 0.2
    model = fitkit.Model([fitkit.Lambert(), lobe], np.array([[0.3], [0.5]]))
    fitkit.save_model(model, tmp_path / "m.json")
    assert fitkit.load_model(tmp_path / "m.json").lobes[1].lobe.alpha == 0.2
    assert fitkit.model_to_dict(model)["spec"] == "lambert+beckmann:fresnel"  # the default masking left out
    with pytest.raises(ValueError, match=r"lobes\[0\].params.alpha': expected a number in \[0.0001, 10\]"):
        fitkit.model_from_dict({**fitkit.model_to_dict(fitkit.Model([fitkit.Beckmann(0.2)], [[0.5]])),
                                "lobes": [{"type": "Beckmann", "params": {"alpha": 50.0, "masking": "smith"}}]})
    # the microfacet unit bound: a Beckmann lobe's albedo is ≤ 1 at every incidence
    assert float(np.max(fitkit.max_albedo(fitkit.Model([fitkit.Beckmann(0.4)], [[1.0]])).value)) <= 1.0
    # the selection cost estimate ranks like the measured one
    from fitkit._scene.cost import estimate_cost

    assert estimate_cost("lambert+ggx") < estimate_cost("lambert+beckmann") < estimate_cost("lambert+beckmann:fresnel")


def test_a_beckmann_truth_is_recovered():
    rng = np.random.default_rng(7)
    truth = fitkit.Model([fitkit.Lambert(), fitkit.SchlickFresnel(fitkit.Beckmann(0.2), 0.05)],
                         np.array([[0.4, 0.3, 0.2], [1.0, 1.0, 1.0]]), channels=("r", "g", "b"))
    wi, wo = gonio_directions(rng, 1200, 0.3, (10, 30, 50, 70))
    v = np.asarray(truth(jnp.asarray(wi), jnp.asarray(wo))) * (1 + 0.01 * rng.standard_normal((1200, 3)))
    r = fitkit.fit("lambert+beckmann:fresnel", fitkit.Samples(wi, wo, v, channels=("r", "g", "b")), loss="cosine")
    assert r.converged and r.rel_rmse < 0.03, r
    assert float(r.model.lobes[1].lobe.alpha) == pytest.approx(0.2, rel=0.03)
    np.testing.assert_allclose(r.coefficients[0], [0.4, 0.3, 0.2], rtol=0.05)
    assert np.all(np.asarray(r.max_albedo) <= 1 + 1e-6)
