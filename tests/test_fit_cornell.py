"""Real data: one Cornell measurement, fitted on four incidence angles and judged on the other four."""

import numpy as np

import fitkit
import fitkit.io

from .helpers import max_albedo_grid

TRAIN_DEG = (10, 30, 50, 70)
TEST_DEG = (20, 40, 60, 80)


def heldout_error(model, samples):
    """Cosine-weighted relative RMSE (benchmarks/cornell_heldout.py, Ngan et al. 2005)."""
    y = np.asarray(samples.values)
    f = np.asarray(model(np.asarray(samples.wi), np.asarray(samples.wo)))
    c2 = np.asarray(samples.wi)[:, 2:3] ** 2
    return float(np.sqrt(np.sum(c2 * (f - y) ** 2) / np.sum(c2 * y**2)))


def test_garnet_red_heldout_incidence(cornell_dir):
    s = fitkit.io.read_cornell(cornell_dir / "garnet_red.brdf", rgb=True)
    deg = np.round(np.degrees(np.arccos(np.asarray(s.wi)[:, 2])))
    train, test = s.subset(np.isin(deg, TRAIN_DEG)), s.subset(np.isin(deg, TEST_DEG))
    assert train.n_samples > 700 and test.n_samples > 700
    r = fitkit.fit("lambert+ggx:fresnel", train, loss="cosine", throw=False)
    assert np.all(np.isfinite(r.params)), r
    # the scipy Lambert + Cook-Torrance peer reaches 0.0861 on these held-out angles
    # (docs/cornell_heldout.md); a diffuse-only or Fresnel-free model is above 0.9
    err = heldout_error(r.model, test)
    assert err < 0.10, (err, r)
    # fit() measured max albedo (the dense quadrature near the bound); an independent product-rule quadrature
    # agrees where it converges (it approaches the grazing maximum from below: 0.3 % low at α = 0.1, θi = 89.9°)
    assert np.all(r.max_albedo <= 1 + 1e-6), r.max_albedo
    independent, _ = max_albedo_grid(r.model, n_mu=512, n_phi=1024)
    assert np.all(independent <= r.max_albedo * (1 + 1e-3)) and np.all(independent >= 0.97 * r.max_albedo), \
        (independent, r.max_albedo)
    # the diffuse colour is red
    rho = r.coefficients[0]
    assert rho[0] > rho[1] and rho[0] > rho[2], rho


def test_cayman_coat_over_flakes(cornell_dir):
    """A clear coat (θh < 1°) over metallic flakes (~15° wide): the second lobe must find the flakes.

    With the second lobe started 4× wider than the coat alone (still a mirror), the cube-root fit of
    lambert+ggx:fresnel+poly4 ended at ½‖r‖² 10.5 (measured, 13 Dec 2026); the start taken from the
    samples outside the coat reaches 2.35 (both are solved, the lower kept: fitkit/_fit/_fit.py).
    """
    s = fitkit.io.read_cornell(cornell_dir / "cayman.brdf", rgb=True)
    r = fitkit.fit("lambert+ggx:fresnel+poly4", s, loss="cbrt", throw=False)
    assert float(r.loss) < 4.5, r
    flakes = r.coefficients[2]
    assert np.all(flakes[1:] > 0.01), flakes  # green and blue flakes carry energy (red has none: y_r ≈ 0)
    assert np.all(r.max_albedo <= 1 + 1e-6), r.max_albedo
