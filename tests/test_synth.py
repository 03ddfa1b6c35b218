"""data_synth: geometries, presets, noise statistics, determinism, spectral → RGB, writers."""

import math

import numpy as np
import pytest

import data_synth as ds
import fitkit

GEOMETRY_CASES = [
    "hemisphere:n=3000",
    "cosine:n=3000",
    "inplane",
    "sweep:theta_i=60",
    "merl",
    "instrument",
    "instrument:base=merl,step_h=10,step_d=10,step_phi=20",
    "hemisphere:n=3000,min_retro_angle=20,max_theta=60",
    "inplane:min_retro_angle=8,max_theta=70",
    "sweep:theta_i=45,min_retro_angle=15",
    "merl:min_retro_angle=10,max_theta=75",
]


def _theta_deg(w):
    return np.rad2deg(np.arccos(np.clip(w[:, 2], -1, 1)))


class TestGeometry:
    @pytest.mark.parametrize("text", GEOMETRY_CASES)
    def test_inside_hemisphere_and_limits(self, text):
        wi, wo = ds.geometry(text)
        assert wi.shape == wo.shape and wi.shape[1] == 3 and wi.shape[0] > 100
        for w in (wi, wo):
            assert np.all(w[:, 2] > 0), "strictly above the horizon"
            np.testing.assert_allclose(np.linalg.norm(w, axis=1), 1.0, atol=1e-15)
        _, params = ds.parse_geometry(text)
        retro = params.get("min_retro_angle", 5.0 if text.startswith("instrument") else 0.0)
        tmax = params.get("max_theta", 80.0 if text.startswith("instrument") else 90.0)
        angle = np.rad2deg(np.arccos(np.clip(np.sum(wi * wo, axis=1), -1, 1)))
        assert angle.min() >= retro - 1e-9
        assert max(_theta_deg(wi).max(), _theta_deg(wo).max()) <= tmax + 1e-9
        if retro > 0:  # the limit binds: the unrestricted geometry has pairs closer to retro
            wi0, wo0 = ds.geometry(text.split(":")[0] + ":" + ",".join(
                f"{k}={v}" for k, v in params.items() if k not in ("min_retro_angle", "max_theta")),
                min_retro_angle=0.0, max_theta=90.0)
            angle0 = np.rad2deg(np.arccos(np.clip(np.sum(wi0 * wo0, axis=1), -1, 1)))
            assert angle0.min() < retro

    def test_random_keeps_n_and_seed(self):
        a = ds.geometry("hemisphere:n=500,min_retro_angle=30,max_theta=50,seed=4")
        b = ds.geometry("hemisphere", n=500, min_retro_angle=30, max_theta=50, seed=4)
        c = ds.geometry("hemisphere", n=500, min_retro_angle=30, max_theta=50, seed=5)
        assert a[0].shape == (500, 3)
        assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
        assert not np.array_equal(a[0], c[0])

    def test_distributions(self):
        # uniform over the hemisphere: E[cos θ] = 1/2; cosine-weighted: E[cos θ] = 2/3.
        n = 40000
        wi, wo = ds.geometry("hemisphere", n=n, seed=1)
        assert abs(wi[:, 2].mean() - 0.5) < 4 * math.sqrt(1 / 12 / n)
        assert abs(wo[:, 2].mean() - 0.5) < 4 * math.sqrt(1 / 12 / n)
        wi, wo = ds.geometry("cosine", n=n, seed=1)
        sd = math.sqrt(0.5 - (2 / 3) ** 2)
        assert abs(wi[:, 2].mean() - 2 / 3) < 4 * sd / math.sqrt(n)
        # azimuths uniform: mean of cos φ and sin φ near 0
        assert abs(np.mean(wo[:, 0] / np.hypot(wo[:, 0], wo[:, 1]))) < 0.03

    def test_inplane_steps(self):
        wi, wo = ds.geometry("inplane")
        ti, po = _theta_deg(wi), np.rad2deg(np.arctan2(wo[:, 1], wo[:, 0]))
        np.testing.assert_allclose(np.unique(np.round(ti, 9)), np.arange(10, 81, 10))
        assert np.allclose(wi[:, 1], 0) and np.all(wi[:, 0] > 0)  # φi = 0
        assert np.all(np.isclose(np.abs(po), 180) | np.isclose(po, 0))
        np.testing.assert_allclose(np.unique(np.round(_theta_deg(wo), 9)), np.arange(0, 81, 2))
        assert wi.shape[0] == 8 * (41 + 40)

    def test_sweep_fixed_incidence(self):
        wi, wo = ds.geometry("sweep:theta_i=35,to_step=5,po_step=30")
        np.testing.assert_allclose(_theta_deg(wi), 35.0)
        assert wo.shape[0] == 1 + 17 * 12  # pole + 17 rings × 12 azimuths
        assert np.any(wo[:, 0] < 0) and np.any(wo[:, 1] < 0)  # whole hemisphere

    def test_merl_grid_maps_back_to_bins(self):
        wi, wo = ds.geometry("merl", step_h=3, step_d=5, step_phi=7)
        h = wi + wo
        h /= np.linalg.norm(h, axis=1, keepdims=True)
        th = np.arccos(np.clip(h[:, 2], -1, 1))
        # MERL index functions (Matusik et al. 2003, BRDFRead.cpp)
        ih = np.floor(np.sqrt(th / (math.pi / 2)) * 90)
        assert np.all((ih % 3) == 0)
        # θd = angle between wi and h
        td = np.arccos(np.clip(np.sum(wi * h, axis=1), -1, 1))
        idd = np.floor(td / (math.pi / 2) * 90)
        assert np.all((idd % 5) == 0)
        thc, tdc, _ = ds.merl_bin_centres()
        assert np.all(np.diff(thc) > 0) and np.all(np.diff(np.diff(thc)) > 0)  # non-linear θh
        np.testing.assert_allclose(np.rad2deg(tdc[:2]), [0.5, 1.5])

    def test_errors_name_valid_choices(self):
        with pytest.raises(ValueError, match=r"^geometry\(name='sphere'\) must be one of: hemisphere, cosine"):
            ds.geometry("sphere")
        with pytest.raises(ValueError, match="min_retro_angle"):
            ds.geometry("inplane", min_retro_angle=-1)
        with pytest.raises(ValueError, match="key=value"):
            ds.geometry("inplane:ti_step")
        with pytest.raises(ValueError, match="no pairs"):
            ds.geometry("inplane", max_theta=5)


class TestPresets:
    @pytest.mark.parametrize("name", sorted(ds.PRESETS))
    def test_energy_and_nonnegative(self, name):
        model = ds.preset(name)
        assert model.channels == ("r", "g", "b")
        m = np.asarray(fitkit.max_albedo(model).value)
        assert m.shape == (3,) and np.all(m <= 1.0) and np.all(m > 0.1)
        assert fitkit.check_nonnegative(model, n=2000).ok
        # Spectral presets: albedo is linear in the weights, so per-lobe albedo curves
        # (one lobe per channel of an identity-weight model) give every channel's curve.
        L = len(model.lobes)
        theta = np.arcsin(np.linspace(0.0, math.sin(math.radians(89.9)), 64))
        curves = np.asarray(fitkit.albedo(fitkit.Model(model.lobes, np.eye(L)), theta))  # (T, L)
        rgb_grid_max = (curves @ np.asarray(model.weights)).max(axis=0)
        assert np.all(rgb_grid_max <= m + 1e-9) and np.all(rgb_grid_max >= m - 2e-3)
        spec = ds.spectral_preset(name)
        assert spec.n_channels == 31 and spec.channels[0] == "400nm" and spec.channels[-1] == "700nm"
        assert np.all(np.asarray(spec.weights) >= 0)
        assert np.all((curves @ np.asarray(spec.weights)).max(axis=0) <= 1.0 - 0.05)

    def test_near_mirror_is_sharp(self):
        wi = np.array([[math.sin(0.5), 0.0, math.cos(0.5)]])
        wo_mirror = wi * np.array([-1.0, -1.0, 1.0])
        off = np.array([[-math.sin(0.6), 0.0, math.cos(0.6)]])  # 0.1 rad off the mirror
        f = ds.preset("near_mirror")
        assert float(f(wi, wo_mirror)[0, 0]) > 100 * float(f(wi, off)[0, 0])

    def test_unknown_preset(self):
        with pytest.raises(ValueError, match=r"^preset\(name='velvet'\) must be one of: plastic, "):
            ds.preset("velvet")


class TestSynthesize:
    @pytest.mark.parametrize("material,geom", [
        ("plastic", "inplane"), ("ggx_fresnel", "hemisphere:n=2000"), ("car_paint", "merl"),
        ("near_mirror", "sweep:theta_i=40,to_step=1,po_step=2"),
    ])
    def test_noise_free_equals_truth_exactly(self, material, geom):
        s = ds.synthesize(material, geom, seed=7)
        truth = ds.preset(material)
        assert np.array_equal(np.asarray(s.values), np.asarray(truth(s.wi, s.wo)))
        assert s.channels == ("r", "g", "b") and s.provenance.source == f"synthetic:{material}"

    def test_explicit_directions_and_model(self):
        rng = np.random.default_rng(0)
        w = rng.normal(size=(300, 3))
        w[:, 2] = np.abs(w[:, 2]) + 0.1
        wi = w / np.linalg.norm(w, axis=1, keepdims=True)
        wo = wi[::-1] * np.array([1.0, -1.0, 1.0])
        model = fitkit.Model([fitkit.Lambert(), fitkit.BlinnPhong(37.0)], [[0.3], [0.05]])
        s = ds.synthesize(model, (wi, wo))
        np.testing.assert_allclose(np.asarray(s.wi), wi, rtol=0, atol=3e-16)
        assert np.array_equal(np.asarray(s.values), np.asarray(model(s.wi, s.wo)))

    def test_deterministic_bytes(self, tmp_path):
        noise = "mult:0.02,poisson:1e4,jitter:0.2,gain:0.01,outliers:0.01,grazing:75,p=0.5,dark:1e-3"
        paths = []
        for k, seed in enumerate((11, 11, 12)):
            s = ds.synthesize("painted_metal", "hemisphere:n=800", noise=noise, seed=seed)
            paths.append(ds.write_campaign(s, tmp_path / f"c{k}.csv"))
        a, b, c = (p.read_bytes() for p in paths)
        assert a == b and len(a) > 10000
        assert a != c

    def test_csv_round_trip(self, tmp_path):
        s = ds.synthesize("rough_clay", "inplane:ti_step=20", noise="add:1e-2", seed=2)
        assert s.provenance.n_negative == 0 or np.any(np.asarray(s.values) < 0)
        path = ds.write_campaign(s, tmp_path / "clay.csv")
        back = fitkit.io.read_csv(path, negative="keep")
        assert back.channels == s.channels and back.n_samples == s.n_samples
        assert np.array_equal(np.asarray(back.values), np.asarray(s.values))
        np.testing.assert_allclose(np.asarray(back.wo), np.asarray(s.wo), atol=1e-13)

    def test_cornell_round_trip(self, tmp_path):
        import fitkit.io as fio

        s = ds.synthesize("car_paint", "inplane", spectral=True, noise="mult:0.01", seed=1)
        back = fio.read(ds.write_campaign(s, tmp_path / "paint.brdf"))
        assert back.channels == s.channels and back.n_samples == s.n_samples == 648
        assert np.array_equal(np.asarray(back.values), np.asarray(s.values))
        np.testing.assert_allclose(np.asarray(back.wo), np.asarray(s.wo), atol=1e-13)

    def test_merl_round_trip(self, tmp_path):
        import fitkit.io as fio

        s = ds.synthesize("plastic", "merl:step_h=9,step_d=9,step_phi=18")
        back = fio.read(ds.write_campaign(s, tmp_path / "plastic.binary"))
        assert back.n_samples == s.n_samples > 500
        ci = fio.merl_cell_index(np.asarray(s.wi), np.asarray(s.wo))
        cb = fio.merl_cell_index(np.asarray(back.wi), np.asarray(back.wo))
        assert np.unique(ci).size == ci.size  # one sample per MERL cell
        o1, o2 = np.argsort(ci), np.argsort(cb)
        assert np.array_equal(ci[o1], cb[o2])
        np.testing.assert_allclose(np.asarray(back.values)[o2], np.asarray(s.values)[o1], rtol=1e-14)
        np.testing.assert_allclose(np.asarray(back.wi)[o2], np.asarray(s.wi)[o1], atol=1e-14)

    def test_bad_inputs(self):
        with pytest.raises(ValueError, match="preset"):
            ds.synthesize("velvet", "inplane")
        with pytest.raises(ValueError, match="seed"):
            ds.synthesize("plastic", "inplane", seed=-1)
        with pytest.raises(ValueError, match="dropped every sample"):
            ds.synthesize("plastic", "inplane", noise="grazing:5")
        with pytest.raises(ValueError, match="not wavelengths"):
            ds.synthesize(ds.preset("plastic"), "inplane", spectral=True)


def _campaign(n, value, channels=1, wi=None, wo=None):
    if wi is None:
        wi, wo = ds.geometry("hemisphere", n=n, seed=99)
    values = np.full((wi.shape[0], channels), value, dtype=np.float64)
    return ds.Campaign(wi, wo, wi, wo, values, np.ones(wi.shape[0], dtype=bool))


class TestNoise:
    N = 100_000

    def _stats_ok(self, x, mean, var, k=5):
        n = x.size
        assert abs(x.mean() - mean) < k * math.sqrt(var / n), (x.mean(), mean)
        # variance of the sample variance ≈ 2σ⁴/n for near-Gaussian data
        assert abs(x.var() - var) < k * var * math.sqrt(2.0 / n) + 1e-300, (x.var(), var)

    def test_parse(self):
        terms = ds.parse_noise("mult:0.01,poisson:1e4,ref=0.5,outliers:0.001,scale=20,dark")
        assert [t.name for t in terms] == ["mult", "poisson", "outliers", "dark"]
        assert terms[1].kwargs() == {"counts": 1e4, "ref": 0.5}
        assert ds.parse_noise(ds.format_noise(terms)) == terms
        assert ds.parse_noise(None) == () and ds.parse_noise("none") == ()
        for bad, match in [("foo:1", "must be one of"), ("mult:x", "number"), ("ref=1", "before any term"),
                           ("mult:0.1,zz=3", "unknown parameter"), ("mult:-1", ">= 0|≥ 0")]:
            with pytest.raises(ValueError, match=match):
                ds.apply_noise(_campaign(10, 1.0), bad)

    def test_mult(self):
        v = 0.4
        out = ds.apply_noise(_campaign(self.N, v), "mult:0.05", seed=1).values
        self._stats_ok(out, v, (0.05 * v) ** 2)

    def test_add(self):
        out = ds.apply_noise(_campaign(self.N, 0.2), "add:0.003", seed=1).values
        self._stats_ok(out, 0.2, 0.003**2)

    def test_poisson(self):
        v, counts, ref = 0.05, 2e4, 1 / math.pi
        out = ds.apply_noise(_campaign(self.N, v), f"poisson:{counts}", seed=1).values
        self._stats_ok(out, v, ref * v / counts)
        q = out * counts / ref  # integer photon counts
        np.testing.assert_allclose(q, np.round(q), atol=1e-6)

    def test_gain_once_per_campaign(self):
        out = ds.apply_noise(_campaign(1000, 0.3, channels=3), "gain:0.05", seed=3).values
        assert np.all(out == out[0, 0]) and out[0, 0] != 0.3
        per = ds.apply_noise(_campaign(1000, 0.3, channels=3), "gain:0.05,per_channel=1", seed=3).values
        assert len(np.unique(per[0])) == 3 and np.all(per == per[0])
        gains = [ds.apply_noise(_campaign(2, 1.0), "gain:0.05", seed=s).values[0, 0] for s in range(400)]
        self._stats_ok(np.asarray(gains), 1.0, 0.05**2, k=6)

    def test_outliers(self):
        rate, scale = 0.01, 20.0
        out = ds.apply_noise(_campaign(self.N, 1.0), f"outliers:{rate},scale={scale}", seed=5).values[:, 0]
        hit = out != 1.0
        assert abs(hit.mean() - rate) < 5 * math.sqrt(rate * (1 - rate) / self.N)
        r = np.abs(np.log(out[hit]) / math.log(scale))
        assert r.min() >= 0.5 - 1e-12 and r.max() <= 1.0 + 1e-12
        assert 0.35 < np.mean(out[hit] > 1) < 0.65

    def test_grazing(self):
        c = ds.apply_noise(_campaign(self.N, 1.0), "grazing:70", seed=1)
        t = np.maximum(_theta_deg(c.wi), _theta_deg(c.wo))
        assert np.all(~c.keep[t > 70]) and np.all(c.keep[t <= 70])
        half = ds.apply_noise(_campaign(self.N, 1.0), "grazing:70,p=0.5", seed=1)
        frac = (~half.keep[t > 70]).mean()
        assert abs(frac - 0.5) < 0.02

    def test_dark_gives_small_negatives(self):
        out = ds.apply_noise(_campaign(self.N, 0.0), "dark:1e-3", seed=2).values
        self._stats_ok(out, -1e-3, 1e-6)
        s = ds.synthesize("plastic", "inplane", noise="dark:0.02", seed=2)
        vals = np.asarray(s.values)
        assert s.provenance.n_negative > 0 and vals.min() < 0 and vals.min() > -0.2

    def test_jitter_moves_reported_directions_only(self):
        sigma = 0.2
        wi, wo = ds.geometry("sweep:theta_i=30,to_step=1,po_step=1,max_theta=70")
        c = ds.apply_noise(_campaign(0, 1.0, wi=wi, wo=wo), f"jitter:{sigma}", seed=4)
        assert np.array_equal(c.wi, wi) and np.all(c.values == 1.0)
        d = _theta_deg(c.wo_reported) - _theta_deg(wo)
        mask = _theta_deg(wo) > 5
        self._stats_ok(d[mask], 0.0, sigma**2)
        assert np.all(c.wi_reported[:, 2] > 0) and np.all(c.wo_reported[:, 2] > 0)
        # the campaign reports the jittered directions, values are the truth at the true ones
        s = ds.synthesize("plastic", "hemisphere:n=500", noise="jitter:0.5", seed=1)
        clean = ds.synthesize("plastic", "hemisphere:n=500", seed=1)
        assert np.array_equal(np.asarray(s.values), np.asarray(clean.values))
        assert not np.array_equal(np.asarray(s.wi), np.asarray(clean.wi))
        ang = np.rad2deg(np.arccos(np.clip(np.sum(np.asarray(s.wo) * np.asarray(clean.wo), axis=1), -1, 1)))
        assert 0.1 < np.median(ang) < 2.0

    def test_terms_have_independent_streams(self):
        a = ds.apply_noise(_campaign(1000, 1.0), "mult:0.1,add:0.1", seed=3).values
        b = ds.apply_noise(_campaign(1000, 1.0), "add:0.1", seed=3).values
        m = ds.apply_noise(_campaign(1000, 1.0), "mult:0.1", seed=3).values
        np.testing.assert_allclose(a, m + (b - 1.0), rtol=0, atol=1e-14)
        own = ds.apply_noise(_campaign(1000, 1.0), "add:0.1,seed=42", seed=0).values
        own2 = ds.apply_noise(_campaign(1000, 1.0), "add:0.1,seed=42", seed=9).values
        assert np.array_equal(own, own2)


class TestSpectral:
    def test_flat_spectrum_equal_channels(self):
        wl = ds.WAVELENGTHS
        flat = fitkit.Model([fitkit.Lambert()], np.full((1, wl.size), 0.5),
                            channels=tuple(f"{w:g}nm" for w in wl))
        s = ds.synthesize(flat, "inplane:ti_step=40", spectral=True)
        rgb = ds.to_rgb(s)
        v = np.asarray(rgb.values)
        assert rgb.channels == ("r", "g", "b")
        np.testing.assert_allclose(v, 0.5 / math.pi, rtol=1e-12)
        assert any("D65" in n for n in rgb.provenance.notes)

    def test_rgb_matrix(self):
        m = ds.rgb_matrix(ds.WAVELENGTHS)
        assert m.shape == (31, 3)
        np.testing.assert_array_equal(m, fitkit.io.spectral_to_rgb_matrix(ds.WAVELENGTHS))
        np.testing.assert_allclose(m.sum(axis=0), 1.0, rtol=1e-12)
        # a red spectrum (ColorChecker red patch) is red in sRGB
        red = ds.SPECTRA["red"]() @ m
        assert red[0] > 2 * red[1] and red[0] > 2 * red[2]

    def test_spectral_campaign(self, tmp_path):
        s = ds.synthesize("plastic", "inplane:ti_step=30", spectral=True, noise="mult:0.01", seed=1)
        assert s.n_channels == 31 and s.channels[5] == "450nm"
        rgb = ds.to_rgb(s)
        np.testing.assert_allclose(np.asarray(rgb.values), np.asarray(s.values) @ ds.rgb_matrix(ds.WAVELENGTHS))
        assert np.mean(np.asarray(rgb.values)[:, 0]) > 2 * np.mean(np.asarray(rgb.values)[:, 2])  # red plastic
        clean = ds.synthesize("plastic", "inplane:ti_step=30", spectral=True)
        assert np.array_equal(np.asarray(clean.values), np.asarray(ds.spectral_preset("plastic")(clean.wi, clean.wo)))


def test_run_demo(tmp_path):
    out = ds.run_demo(tmp_path / "demo", seed=0, quick=True)
    assert out["model"].is_file() and out["campaign"].is_file()
    if out["header"] is not None:
        assert "static inline void brdf_eval(" in out["header"].read_text()  # the name from brdf.h
    truth = out["truth"]
    fitted = out["result"].model
    s = out["samples"]
    rel = np.linalg.norm(np.asarray(fitted(s.wi, s.wo) - truth(s.wi, s.wo))) / np.linalg.norm(np.asarray(truth(s.wi, s.wo)))
    assert rel < 0.1
