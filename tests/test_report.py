"""The fit report: written completely, every image present, and loading in headless Chromium."""

import numpy as np
import pytest

import data_synth
import fitkit
import fitkit.io
from fitkit.export import read_exr_table

from .helpers import ARTIFACTS, check_report_files, open_in_chromium

SIZE = 32


def _delta_e_mean(folder, tag):
    from skimage.color import deltaE_ciede2000, rgb2lab

    def display(name):
        cols, _ = read_exr_table(folder / f"render_{tag}_{name}.exr")
        x = np.clip(np.stack([cols[c] for c in "RGB"], -1).astype(float) * fitkit.load_scene(tag).exposure, 0, None)
        x = np.clip(x * (1 + x / 16.0) / (1 + x), 0.0, 1.0)
        srgb = np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055)  # IEC 61966-2-1
        return rgb2lab(srgb), cols["A"]

    (lab_m, _), (lab_d, covered) = display("model"), display("measured")
    mask = covered > 0.5
    return float(np.mean(deltaE_ciede2000(lab_m[mask], lab_d[mask])))
def test_report_synthetic_fit(tmp_path):
    samples = data_synth.synthesize("plastic", "hemisphere:n=1500", seed=0)
    result = fitkit.fit("lambert+blinn", samples)
    index = fitkit.write_report(result.model, samples, tmp_path / "report", fit_result=result, size=SIZE,
                                title="synthetic plastic")
    assert index == tmp_path / "report" / "index.html"
    numbers = check_report_files(index)
    assert numbers["fit"]["spec"] == "lambert+blinn" and numbers["fit"]["rel_rmse"] < 1e-6
    assert numbers["rel_rmse"] < 1e-6
    # one energy figure, the dense maximum (the fit's own figure is the closed form here: equal)
    dense = fitkit.max_albedo(result.model)
    np.testing.assert_allclose(numbers["max_albedo"]["value"], np.asarray(dense.value), rtol=1e-12)
    np.testing.assert_allclose(numbers["max_albedo"]["value"], result.max_albedo, rtol=1e-6)
    assert numbers["scales"]["residuals"]["scale"] < 1e-3  # a ±1 scale left residuals this small blank
    page = index.read_text()
    assert page.count("max albedo") == 1 and "lambert+blinn: Lambert() + BlinnPhong(n=" in page
    for tag in ("point", "studio"):
        m = numbers["renders"][tag]
        assert 0.5 < m["ssim"] <= 1.0 and m["covered_fraction"] > 0.5
        # ΔE2000 recomputed from the two EXR renders with scikit-image's CIELAB and CIEDE2000 (the report
        # uses colour-science's): the same exposure and extended-Reinhard tone map (white 4), covered pixels
        assert m["delta_e_mean"] == pytest.approx(_delta_e_mean(index.parent, tag), rel=2e-2, abs=1e-3)
        assert m["delta_e_mean"] < 10.0
        cols, attrs = read_exr_table(index.parent / f"render_{tag}_model.exr")
        assert list(cols) == ["R", "G", "B", "A"] and cols["R"].shape == (SIZE, SIZE)
        ref = fitkit.render_sphere(result.model, tag, size=SIZE)
        np.testing.assert_allclose(cols["G"], ref[..., 1].astype(np.float32), rtol=1e-6)


def test_report_spectral_truth(tmp_path):
    truth = data_synth.spectral_preset("rough_clay")
    samples = data_synth.synthesize("rough_clay", "hemisphere:n=600", seed=1, spectral=True)
    index = fitkit.write_report(truth, samples, tmp_path / "spectral", scene="overcast", size=16)
    numbers = check_report_files(index)
    assert len(numbers["max_albedo"]["value"]) == 31 and max(numbers["max_albedo"]["value"]) < 1.0
    assert numbers["rel_rmse"] < 1e-12 and "overcast" in numbers["renders"]


def test_report_errors(tmp_path):
    samples = data_synth.synthesize("plastic", "hemisphere:n=50", seed=0)
    with pytest.raises(ValueError, match="the model has 1 channels"):
        fitkit.write_report(fitkit.Lambert(), samples, tmp_path / "r")
    with pytest.raises(FileNotFoundError, match="does not exist"):
        fitkit.write_report(data_synth.preset("plastic"), samples, tmp_path / "no" / "r")
    with pytest.raises(ValueError, match="must be one of the presets"):
        fitkit.write_report(data_synth.preset("plastic"), samples, tmp_path / "r", scene="nowhere")
    assert not (tmp_path / "r" / "index.html").exists()


def test_report_cornell_inopen_in_chromium(tmp_path, cornell_dir):
    samples = fitkit.io.read_cornell(cornell_dir / "garnet_red.brdf", rgb=True)
    result = fitkit.fit("lambert+blinn", samples)
    index = fitkit.write_report(result, samples, tmp_path / "cornell", size=SIZE)
    numbers = check_report_files(index)
    assert numbers["n_samples"] == samples.n_samples and numbers["fit"]["converged"] == result.converged
    for m in numbers["renders"].values():
        assert np.isfinite(m["ssim"]) and np.isfinite(m["delta_e_p95"]) and m["n_pixels"] > 0
    open_in_chromium(index, tmp_path, ARTIFACTS / "report_cornell_garnet_red.png")
