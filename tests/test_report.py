"""The fit report: written completely, every image present, and loading in headless Chromium."""

import json
import pathlib
import re
import shutil
import subprocess

import numpy as np
import pytest

import data_synth
import fitkit
import fitkit.io
from fitkit.export import read_exr_table

SIZE = 32
ARTIFACTS = pathlib.Path(__file__).resolve().parents[1] / "test-artifacts"
CHROMIUM = shutil.which("chromium") or ("/usr/bin/chromium" if pathlib.Path("/usr/bin/chromium").exists() else None)
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def _check_files(index: pathlib.Path):
    text = index.read_text(encoding="utf-8")
    srcs = re.findall(r"<img src='([^']+)'", text)
    assert len(srcs) >= 9
    for src in srcs:
        p = index.parent / src
        assert p.is_file() and p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", src
    for href in re.findall(r"href='([^']+)'", text):
        assert (index.parent / href).is_file(), href
    assert not list(index.parent.glob(".*")), "temporary files left behind"
    numbers = json.loads((index.parent / "report.json").read_text())
    # every colour scale spans its data (computed, not a screenshot): the residual scale within the residuals'
    # range, the θh×θd scale over their 2nd–98th percentiles with most of the image above its bottom colour
    res = numbers["scales"]["residuals"]
    assert 0 < res["scale"] <= res["abs_max_data"] + 1e-12
    hd = numbers["scales"]["halfdiff"]
    lo, hi = hd["log10_range"]
    assert lo <= hd["p2_p98"][0] and hd["p2_p98"][1] <= hi and hd["fraction_at_bottom"] < 0.5
    if "fit" in numbers:  # the model named in full: its spec, then every lobe with its parameters
        assert f"Model: <code>{numbers['fit']['spec']}: " in text
    return numbers


def _chromium(index: pathlib.Path, tmp_path: pathlib.Path, screenshot: pathlib.Path):
    if CHROMIUM is None:
        pytest.skip("headless Chromium not installed (Debian: apt-get install -y chromium)")
    profile = tmp_path / "chromium-profile"
    url = index.resolve().as_uri()
    dom = subprocess.run([CHROMIUM, *FLAGS, f"--user-data-dir={profile}", "--enable-logging=stderr", "--v=0",
                          "--virtual-time-budget=10000", "--dump-dom", url],
                         capture_output=True, text=True, timeout=60)
    assert dom.returncode == 0, dom.stderr[-2000:]
    body = re.search(r"<body([^>]*)>", dom.stdout)
    assert body, dom.stdout[:500]
    attrs = dict(re.findall(r'([\w-]+)="([^"]*)"', body.group(1)))
    assert attrs.get("data-checked") == "yes", attrs
    assert int(attrs["data-images"]) >= 9
    assert attrs["data-broken-images"] == "", f"broken images: {attrs['data-broken-images']}"
    assert attrs["data-errors"] == "", f"page errors: {attrs['data-errors']}"
    console_errors = [ln for ln in dom.stderr.splitlines() if "CONSOLE" in ln and ("Error" in ln or "Uncaught" in ln)]
    assert not console_errors, console_errors
    ARTIFACTS.mkdir(exist_ok=True)
    shot = subprocess.run([CHROMIUM, *FLAGS, f"--user-data-dir={profile}", "--hide-scrollbars",
                           f"--screenshot={screenshot}", "--window-size=1280,2000", "--virtual-time-budget=10000", url],
                          capture_output=True, text=True, timeout=60)
    assert shot.returncode == 0 and screenshot.is_file() and screenshot.stat().st_size > 10_000, shot.stderr[-2000:]


def test_report_synthetic_fit(tmp_path):
    samples = data_synth.synthesize("plastic", "hemisphere:n=1500", seed=0)
    result = fitkit.fit("lambert+blinn", samples)
    index = fitkit.write_report(result.model, samples, tmp_path / "report", fit_result=result, size=SIZE,
                                title="synthetic plastic")
    assert index == tmp_path / "report" / "index.html"
    numbers = _check_files(index)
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
        assert 0.5 < m["ssim"] <= 1.0 and 0.0 <= m["delta_e_mean"] < 10.0 and m["covered_fraction"] > 0.5
        cols, attrs = read_exr_table(index.parent / f"render_{tag}_model.exr")
        assert list(cols) == ["R", "G", "B", "A"] and cols["R"].shape == (SIZE, SIZE)
        ref = fitkit.render_sphere(result.model, tag, size=SIZE)
        np.testing.assert_allclose(cols["G"], ref[..., 1].astype(np.float32), rtol=1e-6)


def test_report_spectral_truth(tmp_path):
    truth = data_synth.spectral_preset("rough_clay")
    samples = data_synth.synthesize("rough_clay", "hemisphere:n=600", seed=1, spectral=True)
    index = fitkit.write_report(truth, samples, tmp_path / "spectral", scene="overcast", size=16)
    numbers = _check_files(index)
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


def test_report_cornell_in_chromium(tmp_path, cornell_dir):
    samples = fitkit.io.read_cornell(cornell_dir / "garnet_red.brdf", rgb=True)
    result = fitkit.fit("lambert+blinn", samples)
    index = fitkit.write_report(result, samples, tmp_path / "cornell", size=SIZE)
    numbers = _check_files(index)
    assert numbers["n_samples"] == samples.n_samples and numbers["fit"]["converged"] == result.converged
    for m in numbers["renders"].values():
        assert np.isfinite(m["ssim"]) and np.isfinite(m["delta_e_p95"]) and m["n_pixels"] > 0
    _chromium(index, tmp_path, ARTIFACTS / "report_cornell_garnet_red.png")
