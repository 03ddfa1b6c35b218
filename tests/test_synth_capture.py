"""data_synth.synthesize_capture: the capture folder format, the truth maps' meaning, rigs, noise, mask, errors."""

import json
import math

import numpy as np
import pytest

import data_synth as ds
import fitkit
from fitkit._params import natural_names
from fitkit.export import read_exr_table

W, H = 32, 24


def _capture(tmp_path, name="cap", **kw):
    kw.setdefault("width", W)
    kw.setdefault("height", H)
    return ds.synthesize_capture(tmp_path / name, **kw)


def _load(manifest_path):
    """(manifest, truth columns, images (K, H, W, C) float32, wi, wo, scales) of a capture folder."""
    folder = manifest_path.parent
    m = json.loads(manifest_path.read_text())
    truth, _ = read_exr_table(folder / "truth.exr")
    images = []
    for entry in m["images"]:
        cols, _ = read_exr_table(folder / entry["file"])
        images.append(np.stack([cols[c] for c in m["channels"]], axis=-1))
    wi = np.array([e["wi"] for e in m["images"]])
    wo = np.array([e["wo"] for e in m["images"]])
    scales = np.array([e.get("scale", 1.0) for e in m["images"]])
    return m, truth, np.stack(images), wi, wo, scales


def _truth_model(spec, truth, x, y):
    """The Model of texel (x, y) built from the truth maps through the fitter's own natural → lobe map."""
    parsed = fitkit.parse_spec(spec)
    names = natural_names(parsed, 3)
    nat = np.array([float(truth[n][y, x]) for n in names])
    lobes, start = [], 0
    for term in parsed.terms:
        n = len(term.shape_names())
        lobes.append(term.lobe_from_natural(nat[start:start + n]))
        start += n
    return fitkit.Model(lobes, nat[start:].reshape(len(parsed.terms), 3))


def _mirror(w):
    return w * np.array([-1.0, -1.0, 1.0])


def _angle_deg(a, b):
    return np.degrees(np.arccos(np.clip(np.sum(a * b, axis=-1), -1.0, 1.0)))


# -- the format ---------------------------------------------------------------------------------------------------


def test_manifest_images_and_truth_maps(tmp_path):
    path = _capture(tmp_path, noise=0.0)
    assert path == tmp_path / "cap" / "capture.json"
    m, truth, _, wi, wo, scales = _load(path)
    assert set(m) == {"format", "version", "width", "height", "channels", "values", "mask", "images"}
    assert (m["format"], m["version"], m["width"], m["height"]) == ("fitkit-capture", 1, W, H)
    assert m["channels"] == ["R", "G", "B"] and m["values"] == "radiance" and m["mask"] == "mask.exr"
    assert len(m["images"]) == 64 and len({e["file"] for e in m["images"]}) == 64
    for entry in m["images"]:
        assert set(entry) == {"file", "wi", "wo", "scale"} and "/" not in entry["file"]
        cols, _ = read_exr_table(path.parent / entry["file"])
        assert sorted(cols) == ["B", "G", "R"] and all(c.shape == (H, W) and c.dtype == np.float32 for c in cols.values())
    np.testing.assert_allclose(np.linalg.norm(wi, axis=1), 1.0, atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(wo, axis=1), 1.0, atol=1e-15)
    assert np.all(wi[:, 2] >= math.cos(math.radians(75.0)) - 1e-12) and np.all(wo[:, 2] > 0.2)
    assert np.all(scales == 1.0)
    expected = list(natural_names(fitkit.parse_spec("lambert+ggx:fresnel"), 3)) + ["region"]
    assert list(truth) == expected
    assert expected[:3] == ["1:ggx:fresnel.alpha", "1:ggx:fresnel.f0", "0:lambert.scale[0]"]
    assert all(v.shape == (H, W) for v in truth.values())
    # parameter ranges of the procedural material
    assert 0.12 <= truth["1:ggx:fresnel.alpha"].min() and truth["1:ggx:fresnel.alpha"].max() <= 0.5
    assert 0.02 <= truth["1:ggx:fresnel.f0"].min() and truth["1:ggx:fresnel.f0"].max() <= 0.08
    for c in range(3):
        d, s = truth[f"0:lambert.scale[{c}]"], truth[f"1:ggx:fresnel.scale[{c}]"]
        assert 0.05 <= d.min() and d.max() <= 0.8 and 0.2 <= s.min() and s.max() <= 1.0
    # regions: a handful of integer labels, each with a narrow spread (smooth variation), different from each other
    region = truth["region"]
    labels = np.unique(region)
    assert np.all(labels == np.round(labels)) and 6 <= labels.size <= 8
    alpha = truth["1:ggx:fresnel.alpha"]
    centres = [np.median(alpha[region == r]) for r in labels]
    for r, centre in zip(labels, centres):
        assert np.all(np.abs(np.log(alpha[region == r] / centre)) <= 0.21)
    assert max(centres) / min(centres) > 1.5
    # sharp edges: alpha jumps across region borders; inside a region it moves by at most the slope of the
    # smooth field, 0.1 (amplitude in log α) × 2π × 2 cycles per image / 32 texels = 0.039 per texel
    same = region[:, 1:] == region[:, :-1]
    step = np.abs(np.log(alpha[:, 1:] / alpha[:, :-1]))
    assert step[same].max() <= 0.04 and step[~same].max() > 0.2


@pytest.mark.parametrize("spec, rig, scale", [
    ("lambert+ggx:fresnel", "dome", 0.25),
    ("lambert+poly4", "handheld:n=20", "per-image"),
    ("lambert+ggx:smith", "dome:lights=3,views=5", 1.0),
])
def test_pixels_are_fitkit_truth_times_cosine_over_scale(tmp_path, spec, rig, scale):
    k = ds.capture_rig(rig)[0].shape[0]
    if scale == "per-image":
        scale = list(np.linspace(0.5, 2.0, k))
    m, truth, images, wi, wo, scales = _load(_capture(tmp_path, spec=spec, rig=rig, noise=0.0, scale=scale))
    assert len(m["images"]) == k
    np.testing.assert_array_equal(scales, np.broadcast_to(np.asarray(scale, dtype=float), (k,)))
    mask, _ = read_exr_table(tmp_path / "cap" / "mask.exr")
    checked = 0
    for x, y in ((0, 0), (W - 1, H - 1), (7, 11), (20, 3)):
        if mask["Y"][y, x] <= 0.5:
            continue
        model = _truth_model(spec, truth, x, y)
        expected = np.asarray(model(wi, wo)) * (wi[:, 2] / scales)[:, None]
        np.testing.assert_allclose(images[:, y, x, :], expected, rtol=2e-6, atol=0)
        checked += 1
    assert checked >= 3


def test_poly_truth_has_the_fitters_coefficient_form(tmp_path):
    _, truth, *_ = _load(_capture(tmp_path, spec="lambert+poly4", noise=0.0))
    b = np.stack([truth[f"1:poly4.b{k}"] for k in range(5)])
    assert np.all(b[0] == 0.0) and np.all(b[4] == 1.0) and np.all(np.diff(b, axis=0) > 0)
    assert np.all((truth["1:poly4.cutoff"] > 0.8) & (truth["1:poly4.cutoff"] < 0.99))


def test_energy_of_the_brightest_texel_and_the_fresnel_bound(tmp_path):
    """The diffuse ceiling uses 0.42 ≥ 1.02 × max albedo of GGX(0.12)·F(0.08): check both against fitkit."""
    worst = fitkit.max_albedo(fitkit.Model([fitkit.SchlickFresnel(fitkit.GGX(0.12), 0.08)], np.ones((1, 1))))
    assert 1.02 * float(np.max(worst.value)) <= 0.42
    _, truth, *_ = _load(_capture(tmp_path, noise=0.0))
    load = np.max([truth[f"0:lambert.scale[{c}]"] + 0.42 * truth[f"1:ggx:fresnel.scale[{c}]"] for c in range(3)], 0)
    assert load.max() <= 0.95 + 1e-6
    y, x = np.unravel_index(np.argmax(load), load.shape)
    assert float(np.max(fitkit.max_albedo(_truth_model("lambert+ggx:fresnel", truth, x, y)).value)) < 0.95


# -- determinism, noise, saturation, mask -------------------------------------------------------------------------


def _files(folder):
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def test_same_seed_same_bytes_other_seed_other_capture(tmp_path):
    a = _files(_capture(tmp_path, "a", seed=3).parent)
    b = _files(_capture(tmp_path, "b", seed=3).parent)
    c = _files(_capture(tmp_path, "c", seed=4).parent)
    assert a == b and len(a) == 64 + 3
    assert a["truth.exr"] != c["truth.exr"] and a["img_000.exr"] != c["img_000.exr"]
    assert a["mask.exr"] != c["mask.exr"]


def test_noise_is_multiplicative_with_relative_sigma(tmp_path):
    clean = _load(_capture(tmp_path, "clean", noise=0.0, masked=0.0))[2].astype(np.float64)
    noisy = _load(_capture(tmp_path, "noisy", noise=0.03, masked=0.0))[2].astype(np.float64)
    rel = noisy / clean - 1.0
    assert abs(np.mean(rel)) < 1e-3
    assert np.std(rel) == pytest.approx(0.03, rel=0.02)  # 147 456 values: the estimate's own spread is 0.2 %


def test_saturation_clips_and_is_recorded(tmp_path):
    clean = _load(_capture(tmp_path, "clean", noise=0.0))[2]
    level = float(np.quantile(clean[clean > 0], 0.9)) * (1 + 1e-9)  # not a float32 value
    m, _, clipped, *_ = _load(_capture(tmp_path, "sat", noise=0.0, saturation=level))
    sat = m["saturation"]
    assert sat == float(np.float32(level))  # stored as the nearest float32: clipped pixels equal it exactly
    over = clean >= np.float32(level)
    assert 0.05 < over.mean() < 0.15
    # the reader's rule: a value >= saturation is saturated, and finds exactly the clipped pixels
    np.testing.assert_array_equal(clipped >= sat, over)
    assert np.all(clipped[over] == sat)
    np.testing.assert_array_equal(clipped[~over], clean[~over])


def test_mask_file_and_masked_texels_are_zero(tmp_path):
    path = _capture(tmp_path, masked=0.1)
    m, _, images, *_ = _load(path)
    mask, _ = read_exr_table(path.parent / m["mask"])
    assert list(mask) == ["Y"] and mask["Y"].shape == (H, W)
    hole = mask["Y"] <= 0.5
    assert set(np.unique(mask["Y"])) == {0.0, 1.0}
    assert 0.1 <= hole.mean() < 0.1 + 30 / (W * H)  # drawn until the fraction is reached, one disc over at most
    assert np.all(images[:, hole, :] == 0.0) and np.all(images[:, ~hole, :] > 0.0)
    none = _capture(tmp_path, "none", masked=0.0)
    assert "mask" not in json.loads(none.read_text()) and not (none.parent / "mask.exr").exists()


# -- rigs ---------------------------------------------------------------------------------------------------------------


def test_dome_layout_and_mirror_pairs():
    wi, wo = ds.capture_rig("dome")
    assert wi.shape == wo.shape == (64, 3)
    assert len(np.unique(wi, axis=0)) == 8 and len(np.unique(wo, axis=0)) == 8
    cos75 = math.cos(math.radians(75.0))
    assert np.all(wi[:, 2] >= cos75 - 1e-12) and np.all(wo[:, 2] >= cos75 - 1e-12)
    off = _angle_deg(wo, _mirror(wi))
    assert np.sum(off <= 12.0) >= 8 and np.sum(off <= 20.0) >= 8
    assert off.max() > 60.0  # the other pairs spread
    a, _ = ds.capture_rig("dome:lights=4,views=6")
    assert a.shape == (24, 3)
    np.testing.assert_array_equal(np.unique(a, axis=0).shape, (4, 3))
    c, _ = ds.capture_rig("dome:lights=4", views=6)
    np.testing.assert_array_equal(a, c)
    assert set(ds.RIGS) == {"dome", "handheld"}


def test_handheld_flash_beside_the_camera():
    wi, wo = ds.capture_rig("handheld")
    assert wi.shape == (64, 3)
    np.testing.assert_allclose(_angle_deg(wi, wo), 5.0, atol=1e-9)
    assert np.all(np.degrees(np.arccos(wo[:, 2])) <= 70.0 + 1e-9) and np.all(wi[:, 2] > 0)
    again, _ = ds.capture_rig("handheld")
    other, _ = ds.capture_rig("handheld:seed=1")
    np.testing.assert_array_equal(wi, again)
    assert not np.array_equal(wi, other)
    wi8, wo8 = ds.capture_rig("handheld:n=8,flash=10")
    np.testing.assert_allclose(_angle_deg(wi8, wo8), 10.0, atol=1e-9)


@pytest.mark.parametrize("call, fragment", [
    (lambda: ds.capture_rig("ring"), "capture_rig(name='ring') must be one of: dome, handheld"),
    (lambda: ds.capture_rig("dome:lights=0"), "dome(lights=0)"),
    (lambda: ds.capture_rig("dome:lights=40,views=40"), "1600 configurations"),
    (lambda: ds.capture_rig("dome:spin=2"), "spin"),
    (lambda: ds.capture_rig("dome:lights"), "key=value"),
    (lambda: ds.capture_rig("handheld:flash=45"), "handheld(flash=45)"),
    (lambda: ds.capture_rig(""), "capture_rig(name=''"),
])
def test_rig_errors(call, fragment):
    with pytest.raises(ValueError) as err:
        call()
    assert fragment in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize("kw, fragment", [
    ({"width": 0}, "synthesize_capture(width=0)"),
    ({"height": 9000}, "synthesize_capture(height=9000)"),
    ({"width": 2.5}, "synthesize_capture(width=2.5)"),
    ({"noise": -0.1}, "synthesize_capture(noise=-0.1)"),
    ({"masked": 0.9}, "synthesize_capture(masked=0.9)"),
    ({"saturation": 0.0}, "synthesize_capture(saturation=0.0)"),
    ({"saturation": float("inf")}, "synthesize_capture(saturation=inf)"),
    ({"seed": -1}, "synthesize_capture(seed=-1)"),
    ({"regions": 0}, "synthesize_capture(regions=0)"),
    ({"spec": "lambert+blinn"}, "synthesize_capture(spec='lambert+blinn')"),
    ({"spec": "lambert+nope"}, "spec='lambert+nope'"),
    ({"rig": "ring"}, "synthesize_capture(rig='ring') must be one of: dome, handheld"),
    ({"rig": "dome:views=x"}, "dome(views='x')"),
    ({"scale": [1.0, 2.0]}, "synthesize_capture(scale=[1.0, 2.0])"),
    ({"scale": -1.0}, "synthesize_capture(scale=-1.0)"),
])
def test_argument_errors_name_the_argument(tmp_path, kw, fragment):
    with pytest.raises(ValueError) as err:
        ds.synthesize_capture(tmp_path / "out", width=kw.pop("width", W), height=kw.pop("height", H), **kw)
    assert fragment in str(err.value) and "\n" not in str(err.value)
    assert not (tmp_path / "out").exists()  # nothing written


# -- the truth maps mean what fitkit's fitter reports ----------------------------------------------------------------


@pytest.mark.parametrize("spec, texels", [
    ("lambert+ggx:fresnel", ((5, 7), (26, 18))),
    ("lambert+poly4", ((20, 13),)),
])
def test_fitting_one_texel_recovers_its_truth_map_values(tmp_path, spec, texels):
    """What a reader does: f = pixel · scale / cos θi at the manifest's directions, fitted with fitkit.fit."""
    _, truth, images, wi, wo, scales = _load(_capture(tmp_path, spec=spec, noise=0.0, masked=0.0, seed=1))
    for x, y in texels:
        f = images[:, y, x, :].astype(np.float64) * (scales / wi[:, 2])[:, None]
        result = fitkit.fit(spec, fitkit.Samples(wi, wo, f))
        assert result.natural_names == natural_names(fitkit.parse_spec(spec), 3)
        want = np.array([truth[n][y, x] for n in result.natural_names], dtype=np.float64)
        np.testing.assert_allclose(result.natural, want, rtol=2e-3, atol=1e-4)
