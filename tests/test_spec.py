"""Model specs: grammar, round trip, parametrisation constraints, closed-form energy bounds."""

import math

import jax.numpy as jnp
import numpy as np
import pytest

import fitkit
from fitkit._params import model_from_params


@pytest.mark.parametrize("text", ["lambert", "lambert+blinn", "lambert+poly4+poly2", "lambert+ndfpoly4:fresnel",
                                  "phong+schlick+lyon+cosquad+coscubic+ggx:fresnel", "lambert+ggx:smith:fresnel",
                                  "lambert+ndfpoly3:vcavity+ggx:vcavity"])
def test_round_trip(text):
    spec = fitkit.parse_spec(text)
    assert str(spec) == text and fitkit.parse_spec(str(spec)) == spec


def test_normalises_case_and_spaces():
    assert str(fitkit.parse_spec(" Lambert + Poly3:Fresnel ")) == "lambert+poly3:fresnel"
    # the default masking has one canonical form
    assert fitkit.parse_spec("ggx:correlated") == fitkit.parse_spec("ggx")
    assert str(fitkit.parse_spec("ndfpoly2:correlated:fresnel")) == "ndfpoly2:fresnel"


@pytest.mark.parametrize("bad", ["", "lambert+", "lamb", "poly", "poly0", "poly99", "blinn7", "blinn:fres",
                                 "lambert:fresnel", "blinn:smith", "ggx:fresnel:smith", "ggx:smith:vcavity",
                                 "poly\u0663", "+".join(["blinn"] * 9)])
def test_bad_specs_list_valid_names(bad):
    with pytest.raises(ValueError, match="parse_spec"):
        fitkit.parse_spec(bad)
    if bad in ("lamb", "poly"):
        with pytest.raises(ValueError, match="lambert, phong, blinn"):
            fitkit.parse_spec(bad)


def test_bernstein_to_power_is_exact():
    b = np.array([0.2, 0.0, 0.5, 0.3])
    s = np.linspace(0, 1, 11)
    bern = sum(b[k] * math.comb(3, k) * s**k * (1 - s) ** (3 - k) for k in range(4))
    power = np.polynomial.polynomial.polyval(s, fitkit._spec.bernstein_to_power(3) @ b)
    np.testing.assert_allclose(power, bern, atol=1e-14)


def test_random_parameters_give_physical_models():
    """Any raw vector gives non-negative, continuous, non-decreasing polynomial lobes, and each scale
    raw r is the log of the lobe's share of the energy: normal albedo = Σ_l exp(r_l) per channel."""
    rng = np.random.default_rng(0)
    spec = fitkit.parse_spec("lambert+poly4+blinn")
    for _ in range(5):
        raw = jnp.asarray(3 * rng.standard_normal(spec.n_params(3)))
        model = model_from_params(spec, raw, 3)
        poly = model.lobes[1]
        assert poly.min_on_support() >= -1e-12
        s = np.linspace(0.0, 1.0, 201)
        p = np.polynomial.polynomial.polyval(s, np.asarray(poly.coeffs))
        assert abs(p[0]) < 1e-12 and np.all(np.diff(p) >= -1e-12)  # zero at the cutoff, non-decreasing
        shares = np.exp(np.asarray(raw[spec.n_shape:]).reshape(3, 3))
        np.testing.assert_allclose(np.asarray(model.normal_albedo()), shares.sum(axis=0), rtol=1e-12)
        assert 0 <= float(poly.cutoff) <= fitkit._spec.CUTOFF_MAX


@pytest.mark.parametrize("lobe", [fitkit.BlinnPhong(3.0), fitkit.Phong(20.0), fitkit.PolyLobe([0.0, 0.3, 1.0], 0.8),
                                  fitkit.CosCubic(0.5, 0.1, 0.2, 0.1)])
def test_closed_form_is_the_max_over_incidence(lobe):
    """The energy bound uses normal_albedo for these families: normal incidence must be the max."""
    assert float(fitkit.max_albedo(lobe).value) <= float(lobe.normal_albedo()) * (1 + 1e-9)


def test_quadrature_bound_covers_fresnel_max():
    from fitkit._fit._energy import MARGIN, quadrature_max_albedo

    lobe = fitkit.SchlickFresnel(fitkit.BlinnPhong(40.0), 0.05)
    dense = float(fitkit.max_albedo(lobe).value)
    assert MARGIN * float(quadrature_max_albedo(lobe, jnp.float64)) >= dense


def test_quadrature_bound_covers_a_fresnel_peak_between_grid_angles():
    """A Fresnel polynomial lobe (from a strict fit on a glossy truth, benchmarks/fit_optimum.py) whose
    albedo peaks near 77°, between the grid's 75° and 80°: the reduced estimate without its bracket
    refinement was 2.7 % low, beyond MARGIN, and the strict fit ended at a dense max albedo of 1.0025."""
    from fitkit._fit._energy import MARGIN, quadrature_max_albedo

    lobe = fitkit.SchlickFresnel(fitkit.PolyLobe([0.0, 0.51687354, -0.77531032, 0.51687354, 0.74156323],
                                                 0.9771120425840404), 0.012159005882933966)
    dense = float(fitkit.max_albedo(lobe).value)
    reduced = float(quadrature_max_albedo(lobe, jnp.float64))
    assert reduced == pytest.approx(dense, rel=0.01)
    assert MARGIN * reduced >= dense
    assert float(quadrature_max_albedo(lobe, jnp.float64, refine=0)) < dense / MARGIN  # what the grid alone gives


def test_validate_method_one_message_for_every_family():
    from fitkit._validate import validate_method

    assert validate_method("cosine", {"l2": 1, "cosine": 2}, "fit", "loss") == "cosine"
    assert validate_method(None, {None: 0, "huber": 1}, "fit", "robust") is None
    for bad in ("l3", ["l2"], {"l2": 1}, 1.5):  # unknown, unhashable, a number
        with pytest.raises(ValueError, match=r"^fit\(loss=.*\) must be one of: l2, cosine$"):
            validate_method(bad, {"l2": 1, "cosine": 2}, "fit", "loss")
    with pytest.raises(ValueError, match=r"^f\(degree=True\) must be one of: 1, 2$"):  # True == 1, not a degree
        validate_method(True, (1, 2), "f", "degree")
