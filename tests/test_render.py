"""Sphere renders against closed forms, the white furnace, the data-derived reference, metrics, scene files."""

import json
import math

import numpy as np
import pytest

import data_synth
import fitkit
import fitkit.io
from fitkit._scene.render import sphere_normals
from fitkit._scene.scene import Light, Scene, scene_to_dict

SIZE = 32


def _lambert(rgb=(0.8, 0.5, 0.2)):
    return fitkit.Model([fitkit.Lambert()], np.array([rgb]), channels=("r", "g", "b"))


class TestLights:
    def test_lambert_directional_is_albedo_over_pi_cos(self):
        d = np.array([0.3, 0.5, 0.8])
        d = d / np.linalg.norm(d)
        scene = Scene("t", lights=(Light("directional", tuple(d), (2.0, 1.0, 0.5)),))
        img = fitkit.render_sphere(_lambert(), scene, size=SIZE)
        n, inside = sphere_normals(SIZE)
        expect = (np.array([0.8, 0.5, 0.2]) * np.array([2.0, 1.0, 0.5]) / math.pi
                  * np.clip(n @ d, 0.0, None)[..., None] * inside[..., None])
        assert img.shape == (SIZE, SIZE, 3)
        np.testing.assert_allclose(img, expect, rtol=1e-12, atol=1e-15)
        assert np.all(img[~inside] == 0.0)

    def test_point_light_inverse_square(self):
        p = np.array([0.0, 0.0, 3.0])
        scene = Scene("t", lights=(Light("point", tuple(p), (9.0, 9.0, 9.0)),))
        img = fitkit.render_sphere(fitkit.Lambert(), scene, size=SIZE)  # a lobe renders grey
        n, inside = sphere_normals(SIZE)
        d = p - n
        d2 = np.sum(d * d, -1)
        cos = np.sum(n * d, -1) / np.sqrt(d2)
        expect = 9.0 / math.pi * np.clip(cos, 0, None) / d2 * inside
        np.testing.assert_allclose(img[..., 1], expect, rtol=1e-12, atol=1e-15)
        np.testing.assert_array_equal(img[..., 0], img[..., 2])

    def test_view_range_masks_pixels(self):
        img = fitkit.render_sphere(_lambert(), "grazing", size=SIZE)
        alpha = fitkit.sphere_alpha(SIZE, "grazing")
        n, inside = sphere_normals(SIZE)
        theta_o = np.degrees(np.arccos(np.clip(n[..., 2], -1, 1)))
        assert np.all(img[~alpha] == 0)
        assert np.all(theta_o[alpha] >= 60.0) and 0.2 < alpha.sum() / inside.sum() < 0.3  # 1 − sin²60° = 0.25


class TestFurnace:
    def test_white_furnace_is_directional_albedo(self):
        lobe = fitkit.normalized(fitkit.BlinnPhong(100.0))
        img = fitkit.render_sphere(lobe, "furnace", size=24)
        n, inside = sphere_normals(24)
        albedo = np.asarray(fitkit.albedo(lobe, np.arccos(n[..., 2][inside])))
        err = np.abs(img[inside][:, 0] - albedo)
        assert err.max() < 0.01, err.max()
        assert img.max() <= 1.002

    def test_white_furnace_lambert(self):
        img = fitkit.render_sphere(fitkit.Lambert(), "furnace", size=16)
        _, inside = sphere_normals(16)
        err = np.abs(img[inside] - 1.0)
        assert err.max() < 0.015 and err.mean() < 0.005, (err.max(), err.mean())


class TestStudio:
    def test_studio_converges_at_its_default_directions(self):
        """Under the studio (small bright soft boxes) the 512 default directions, a cone about each box among
        them, give the render of 16384 directions within ΔE2000 0.5 mean (the BRDF-side mixture alone was
        1.2–2.0 from Mitsuba's converged render at 512: tests/test_mitsuba.py, docs/mitsuba_spheres.md), for a
        glossy and a diffuse model; and the cones are in the plan."""
        import dataclasses

        from fitkit._scene.render import _sampler_plan
        from fitkit._scene.scene import SCENES

        studio = SCENES["studio"]
        kinds = [kind for kind, *_ in _sampler_plan(512, studio.environment)]
        assert kinds.count("cone") == len(studio.environment.softboxes)
        dense = dataclasses.replace(studio, environment=dataclasses.replace(studio.environment, samples=16384))
        glossy = fitkit.Model([fitkit.Lambert(), fitkit.SchlickFresnel(fitkit.GGX(0.15), 0.04)],
                              [[0.3, 0.2, 0.1], [0.6, 0.6, 0.6]])
        for model in (glossy, fitkit.Model([fitkit.Lambert()], [[0.5, 0.4, 0.3]])):
            a = fitkit.render_sphere(model, studio, size=32)
            b = fitkit.render_sphere(model, dense, size=32)
            d = fitkit.image_difference(a, b, fitkit.sphere_alpha(32, studio), studio.exposure)
            assert d["delta_e_mean"] < 0.5, d


class TestReference:
    def test_reference_matches_model_where_covered(self):
        model = fitkit.Model([fitkit.Lambert(), fitkit.normalized(fitkit.BlinnPhong(20.0))],
                             np.array([[0.5, 0.3, 0.2], [0.3, 0.3, 0.3]]), channels=("r", "g", "b"))
        samples = data_synth.synthesize(model, "hemisphere:n=20000", seed=1)
        ref = fitkit.render_sphere_from_samples(samples, "point", size=SIZE)
        img = fitkit.render_sphere(model, "point", size=SIZE)
        alpha = fitkit.sphere_alpha(SIZE, "point")
        c = ref.covered
        assert c.sum() > 0.9 * alpha.sum() and not np.any(c & ~alpha)
        rel = np.abs(ref.image - img).sum(-1)[c] / np.maximum(img.sum(-1)[c], 1e-3)
        assert np.median(rel) < 5e-3 and np.percentile(rel, 95) < 0.03, (np.median(rel), np.percentile(rel, 95))
        d = fitkit.image_difference(img, ref.image, c)
        assert d["ssim"] > 0.99 and d["delta_e_mean"] < 0.5

    def test_sparse_data_leaves_pixels_uncovered(self):
        samples = data_synth.synthesize(_lambert(), "hemisphere:n=3000,max_theta=40", seed=2)
        ref = fitkit.render_sphere_from_samples(samples, "front", size=SIZE)
        n, inside = sphere_normals(SIZE)
        theta = np.degrees(np.arccos(np.clip(n[..., 2], -1, 1)))
        assert not ref.covered[inside & (theta > 55)].any()
        assert ref.covered[inside & (theta < 30)].mean() > 0.9  # sparse only right at the pole

    def test_mirror_twins_do_not_shrink_the_coverage(self):
        """Data symmetric in azimuth (every sample and its φ → −φ twin, as an RGL table holds them)
        cover the same pixels as the data alone: coinciding configurations count once in the
        default coverage radius (they made it fall to its floor, and an RGL file covered no pixel)."""
        samples = data_synth.synthesize(_lambert(), "hemisphere:n=1500", seed=3)
        flip = np.array([1.0, -1.0, 1.0])
        twins = fitkit.Samples(np.concatenate([samples.wi, np.asarray(samples.wi) * flip]),
                               np.concatenate([samples.wo, np.asarray(samples.wo) * flip]),
                               np.concatenate([samples.values, samples.values]), channels=samples.channels)
        alone = fitkit.render_sphere_from_samples(samples, "front", size=SIZE)
        doubled = fitkit.render_sphere_from_samples(twins, "front", size=SIZE)
        assert alone.covered.sum() > 0.5 * fitkit.sphere_alpha(SIZE, "front").sum()
        np.testing.assert_array_equal(doubled.covered, alone.covered)

    def test_tabulated_is_reciprocal_and_zero_below_horizon(self):
        samples = data_synth.synthesize("rough_clay", "hemisphere:n=2000", seed=3)
        table = fitkit.tabulate_samples(samples)
        rng = np.random.default_rng(0)
        w = rng.normal(size=(2, 50, 3))
        w[..., 2] = np.abs(w[..., 2]) + 0.05
        wi, wo = w / np.linalg.norm(w, axis=-1, keepdims=True)
        np.testing.assert_allclose(np.asarray(table(wi, wo)), np.asarray(table(wo, wi)), rtol=1e-12)
        below = wi * [1, 1, -1]
        assert np.all(np.asarray(table(below, wo)) == 0)


def _ring_geometry(step=8.0):
    """Cornell-like campaign: θi = 10°…80°, wo on rings θo = 0, 8, …, 80° with ≈ 8° arcs in φo ∈ [0°, 180°]."""
    rows = []
    for ti in range(10, 81, 10):
        for to in np.arange(0.0, 80.1, step):
            n = 1 if to == 0 else int(math.ceil(180 * math.sin(math.radians(to)) / step)) + 1
            rows += [(ti, 0.0, to, po) for po in np.linspace(0.0, 180.0, n)]
    a = np.radians(np.array(rows))

    def unit(t, p):
        return np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], axis=-1)

    return unit(a[:, 0], a[:, 1]), unit(a[:, 2], a[:, 3])


def _heldout_highlight_error(samples, truth, method):
    """Median relative luminance error at the held-out records (every 5th) with θh < 10°."""
    from fitkit._geometry import half_diff_angles

    test = (np.arange(samples.n_samples) % 5) == 2
    table = fitkit.tabulate_samples(samples.subset(~test), method=method)
    wi, wo = np.asarray(samples.wi)[test], np.asarray(samples.wo)[test]
    p, y = np.asarray(table(wi, wo)).sum(-1), np.asarray(truth(wi, wo)).sum(-1)
    hl = half_diff_angles(wi, wo)[0] < math.radians(10.0)
    assert hl.sum() >= 10
    return float(np.median(np.abs(p[hl] - y[hl]) / y[hl]))


class TestReferenceMethods:
    """The reference interpolant where the data are sparse (benchmarks/reference_error.py)."""

    def test_halfdiff_predicts_held_out_highlight(self):
        truth = data_synth.preset("car_paint")
        samples = data_synth.synthesize(truth, _ring_geometry())
        new = _heldout_highlight_error(samples, truth, "halfdiff")
        old = _heldout_highlight_error(samples, truth, "idw")
        assert new < 0.03, new  # measured 0.014
        assert old > 5 * new, (old, new)  # idw: 0.236

    def test_halfdiff_floor_on_a_sharp_peak(self):
        # Blinn n = 5000 sampled on Cornell-like rings: the (θi, θo, φd) table smears the
        # peak (ΔE 7.2 against the true render); in (√θh, θd, φd) it stays put (0.41).
        truth = data_synth.preset("near_mirror")
        samples = data_synth.synthesize(truth, _ring_geometry())
        scene = fitkit.load_scene("studio")
        img = fitkit.render_sphere(truth, scene, size=SIZE)
        de = {}
        for method in ("idw", "halfdiff"):
            ref = fitkit.render_sphere_from_samples(samples, scene, size=SIZE, method=method)
            assert ref.covered.sum() > 700
            de[method] = fitkit.image_difference(img, ref.image, ref.covered, scene.exposure)["delta_e_mean"]
        assert de["halfdiff"] < 1.0 and de["idw"] > 4 * de["halfdiff"], de

    def test_default_method_table_is_jit_safe(self):
        import equinox as eqx

        samples = data_synth.synthesize("plastic", _ring_geometry(16.0))
        table = fitkit.tabulate_samples(samples)
        assert fitkit.DEFAULT_TABULATION == "halfdiff" and table.param == "halfdiff"
        wi, wo = np.asarray(samples.wi[:20]), np.asarray(samples.wo[:20])
        jitted = eqx.filter_jit(lambda t, a, b: t(a, b))(table, wi, wo)
        np.testing.assert_allclose(np.asarray(jitted), np.asarray(table(wi, wo)), rtol=1e-12)
        np.testing.assert_allclose(np.asarray(table(wi, wo)), np.asarray(samples.values[:20]), rtol=0.08)  # 0.053 measured

    def test_unknown_method_lists_the_valid_ones(self):
        samples = data_synth.synthesize("plastic", "hemisphere:n=200", seed=0)
        with pytest.raises(ValueError, match=r"method='nearest'.*idw, idw_log, halfdiff, halfdiff_log"):
            fitkit.tabulate_samples(samples, method="nearest")


class TestSpectral:
    def test_spectral_model_renders_as_its_rgb_conversion(self):
        spec = data_synth.spectral_preset("rough_clay")
        wl = np.array([float(c[:-2]) for c in spec.channels])
        T = fitkit.io.spectral_to_rgb_matrix(wl)
        rgb = fitkit.Model(spec.lobes, np.asarray(spec.weights) @ T, channels=("r", "g", "b"))
        a = fitkit.render_sphere(spec, "point", size=16)
        b = fitkit.render_sphere(rgb, "point", size=16)
        np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-14)

    def test_unknown_channels_are_an_error(self):
        m = fitkit.Model([fitkit.Lambert()], np.ones((1, 5)))
        with pytest.raises(ValueError, match="wavelength channels named like '400nm'"):
            fitkit.render_sphere(m, "point", size=16)


class TestMetrics:
    def test_identical_images(self):
        img = fitkit.render_sphere(_lambert(), "point", size=SIZE)
        d = fitkit.image_difference(img, img, fitkit.sphere_alpha(SIZE, "point"))
        assert d["ssim"] == pytest.approx(1.0, abs=1e-12)
        assert d["delta_e_mean"] == 0.0 and d["delta_e_p95"] == 0.0 and d["delta_e_max"] == 0.0

    def test_uniform_shift(self):
        a = np.full((16, 16, 3), 0.2)
        b = a * [1.2, 1.0, 1.0]
        d = fitkit.image_difference(a, b)
        assert 1.0 < d["delta_e_mean"] < 20.0 and d["delta_e_p95"] == pytest.approx(d["delta_e_mean"])
        assert d["ssim"] < 1.0
        with pytest.raises(ValueError, match=r"a=\.\.\.\) must be a linear RGB image"):
            fitkit.image_difference(a[..., 0], b)


class TestScenes:
    def test_presets_and_round_trip(self, tmp_path):
        for name in ("studio", "sun", "overcast", "grazing", "point", "furnace"):
            scene = fitkit.load_scene(name)
            path = tmp_path / f"{name}.json"
            path.write_text(json.dumps(scene_to_dict(scene)))
            back = fitkit.load_scene(path)
            assert back.lights == scene.lights and back.environment == scene.environment or (
                back.environment.softboxes[0].radius == pytest.approx(scene.environment.softboxes[0].radius))
            assert back.exposure == scene.exposure and back.max_angle == scene.max_angle

    def test_unknown_preset(self):
        with pytest.raises(ValueError, match=r"must be one of the presets \[.*'studio'"):
            fitkit.load_scene("nope")

    def test_missing_file(self, tmp_path):
        with pytest.raises(FileNotFoundError, match="no such scene file"):
            fitkit.load_scene(tmp_path / "missing.json")

    @pytest.mark.parametrize("doc, field, expected", [
        ({"lights": [{"type": "spot", "direction": [0, 0, 1]}]}, "lights[0].type", "one of"),
        ({"lights": [{"type": "directional", "direction": [0, 0]}]}, "lights[0].direction", "a list of 3 numbers"),
        ({"lights": [{"type": "directional", "direction": [0, 0, 0]}]}, "lights[0].direction", "a non-zero"),
        ({"lights": [{"type": "point", "position": [0, 0, 0.5]}]}, "lights[0].position", "outside the unit sphere"),
        ({"lights": [{"type": "directional", "direction": [0, 0, 1], "irradiance": -1}]},
         "lights[0].irradiance[0]", "a number in"),
        ({"environment": {"type": "sky", "radiance": 1}}, "environment.radiance", "one of the keys"),
        ({"environment": {"type": "studio", "softboxes": [{"direction": [0, 1, 0], "radius": 0}]}},
         "environment.softboxes[0].radius", "a number in"),
        ({"environment": {"type": "constant", "samples": 3}}, "environment.samples", "an integer in"),
        ({"environment": {"type": "constant"}, "view": {"min_angle": 50, "max_angle": 40}}, "view.max_angle", "above"),
        ({"environment": {"type": "constant"}, "exposure": 0}, "exposure", "a number in"),
        ({"name": "x"}, "lights", "at least one light"),
        ({"lights": [], "colour": 1}, "colour", "one of the keys"),
    ])
    def test_malformed_fields(self, tmp_path, doc, field, expected):
        path = tmp_path / "scene.json"
        path.write_text(json.dumps(doc))
        with pytest.raises(ValueError) as err:
            fitkit.load_scene(path)
        msg = str(err.value)
        assert msg.startswith(f"{path}: field '{field}': expected") and expected in msg, msg

    def test_not_json(self, tmp_path):
        path = tmp_path / "scene.json"
        path.write_text("{lights: ")
        with pytest.raises(ValueError, match="not a JSON scene file"):
            fitkit.load_scene(path)


class TestTrendReference:
    """tabulate_samples(trend=...): trend + interpolated residual (regression kriging)."""

    def test_exact_trend_gives_the_truth_between_samples(self):
        truth = data_synth.preset("car_paint")
        samples = data_synth.synthesize(truth, _ring_geometry())
        test = (np.arange(samples.n_samples) % 5) == 2
        table = fitkit.tabulate_samples(samples.subset(~test), trend=truth)
        wi, wo = np.asarray(samples.wi)[test], np.asarray(samples.wo)[test]
        np.testing.assert_allclose(np.asarray(table(wi, wo)), np.asarray(truth(wi, wo)), rtol=1e-9, atol=1e-12)

    def test_a_wrong_trend_still_passes_through_the_samples(self):
        # trend = half the truth: the residuals carry the rest, at the samples the table is the data
        truth = data_synth.preset("plastic")
        samples = data_synth.synthesize(truth, _ring_geometry(16.0))
        half = fitkit.Model(truth.lobes, np.asarray(truth.weights) * 0.5, channels=truth.channels)
        table = fitkit.tabulate_samples(samples, trend=half)
        wi, wo = np.asarray(samples.wi[:40]), np.asarray(samples.wo[:40])
        got, want = np.asarray(table(wi, wo)), np.asarray(samples.values[:40])
        assert np.all(got >= 0)
        np.testing.assert_allclose(got, want, rtol=0.08)
        wi_below = wi * [1, 1, -1]
        assert np.all(np.asarray(table(wi_below, wo)) == 0)

    def test_log_methods_refuse_a_trend(self):
        samples = data_synth.synthesize("plastic", "hemisphere:n=200", seed=0)
        with pytest.raises(ValueError, match="halfdiff_log.*linear method"):
            fitkit.tabulate_samples(samples, method="halfdiff_log", trend=data_synth.preset("plastic"))
