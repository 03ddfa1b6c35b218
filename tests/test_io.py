"""fitkit.io: readers/writers of measured data, their error messages, and spectral → RGB."""

import math

import colour
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import fitkit
import fitkit.io as fio
from fitkit.io import FormatError

WL = np.arange(400.0, 701.0, 10.0)
CORNELL_FILES = ("acryl_blue", "cayman", "garnet_red", "krylon_blue", "mystique")


def _samples(n=50, channels=("r", "g", "b"), seed=0, weights=True):
    rng = np.random.default_rng(seed)
    ti = rng.uniform(0, 89, n)
    to = rng.uniform(0, 89, n)
    pi_ = rng.uniform(-179, 179, n)
    po = rng.uniform(-179, 179, n)
    values = rng.lognormal(-2, 2, (n, len(channels)))
    w = rng.uniform(0.1, 3.0, n) if weights else None
    return fitkit.Samples.from_angles(ti, pi_, to, po, values, w, degrees=True, channels=channels,
                                      source="test", notes=("synthetic for test_io",))


def _same_samples(a, b, dir_tol=1e-13):
    assert a.channels == b.channels
    np.testing.assert_array_equal(np.asarray(a.values), np.asarray(b.values))  # bit-exact
    np.testing.assert_array_equal(np.asarray(a.weights), np.asarray(b.weights))
    np.testing.assert_allclose(np.asarray(a.wi), np.asarray(b.wi), rtol=0, atol=dir_tol)
    np.testing.assert_allclose(np.asarray(a.wo), np.asarray(b.wo), rtol=0, atol=dir_tol)


def _error(func, *args, **kwargs):
    with pytest.raises(FormatError) as info:
        func(*args, **kwargs)
    return str(info.value)


# ----------------------------------------------------------------------------- spectral → RGB

class TestSpectralToRGB:
    @pytest.mark.parametrize("illuminant", ["D65", "A", "D50", "FL2"])
    def test_flat_spectrum_gives_equal_channels(self, illuminant):
        for v in (1e-3, 0.5, 650.0):
            rgb = fio.spectral_to_rgb(np.full(31, v), WL, illuminant=illuminant)
            np.testing.assert_allclose(rgb, v, rtol=1e-12)

    def test_matches_colour_science_integration(self):
        # colour's own pipeline (CIE integration, then XYZ→sRGB) differs from ours by the
        # white normalisation (ours = theirs / theirs(flat) per channel, to first order) and
        # our CAT02 adaptation of the tabulated D65 white to sRGB's nominal one (~1e-3).
        shape = colour.SpectralShape(400, 700, 10)
        cmfs = colour.MSDS_CMFS["CIE 1931 2 Degree Standard Observer"].copy().align(shape)
        ill = colour.SDS_ILLUMINANTS["D65"].copy().align(shape)

        def theirs(v):
            sd = colour.SpectralDistribution(dict(zip(WL, v)))
            xyz = colour.sd_to_XYZ(sd, cmfs, ill, method="Integration") / 100
            return colour.XYZ_to_RGB(xyz, "sRGB", apply_cctf_encoding=False)

        rng = np.random.default_rng(3)
        flat = theirs(np.ones(31))
        assert np.all(np.abs(flat - 1) < 5e-3)
        for _ in range(3):
            v = rng.random(31)
            np.testing.assert_allclose(fio.spectral_to_rgb(v, WL), theirs(v) / flat, rtol=2e-3)

    def test_batched_and_linear(self):
        rng = np.random.default_rng(4)
        v = rng.random((2, 5, 31))
        out = fio.spectral_to_rgb(v, WL)
        assert out.shape == (2, 5, 3)
        np.testing.assert_allclose(fio.spectral_to_rgb(2 * v[0, 0] + v[1, 1], WL),
                                   2 * out[0, 0] + out[1, 1], rtol=1e-12)

    def test_errors_name_argument(self):
        with pytest.raises(ValueError, match=r"illuminant='D66'\) must be one of: .*D65"):
            fio.spectral_to_rgb(np.ones(31), WL, illuminant="D66")
        with pytest.raises(ValueError, match="outside the illuminant"):
            fio.spectral_to_rgb(np.ones(2), [400.0, 800.0])
        with pytest.raises(ValueError, match="31 values on its last axis"):
            fio.spectral_to_rgb(np.ones(30), WL)


class TestChannelNames:
    """One grammar of spectral channel names (fitkit.io.channel_wavelength), used by every part that reads them."""

    @pytest.mark.parametrize("name, nm", [("400nm", 400.0), (" 412.5 NM", 412.5), ("700", 700.0), ("1e3nm", 1000.0),
                                          ("r", None), ("c0", None), ("0nm", None), ("-5nm", None), ("nan", None),
                                          ("400 mm", None), ("٤٠٠nm", None)])
    def test_grammar(self, name, nm):
        assert fio.channel_wavelength(name) == nm

    def test_names_round_trip(self):
        for w in (380.0, 412.5, 555.0, 780.0):
            assert fio.channel_wavelength(fio.wavelength_channel(w)) == w
        assert fio.wavelength_channel(400.0) == "400nm"

    def test_every_reader_of_channel_names_agrees(self, tmp_path):
        """The render's colour conversion, data_synth.to_rgb and write_cornell accept the same names (with or
        without the unit) and give the same colours; a name that is not a wavelength is refused by each."""
        import data_synth as ds
        from fitkit._scene.colour import rgb_matrix_for

        wl = np.array([450.0, 550.0, 650.0, 700.0])
        rng = np.random.default_rng(0)
        wi, wo = np.tile([0.0, 0.0, 1.0], (5, 1)), np.tile([0.0, 0.0, 1.0], (5, 1))
        v = rng.uniform(0.1, 1.0, (5, 4))
        expected = v @ fio.spectral_to_rgb_matrix(wl)
        for names in (["450nm", "550nm", "650nm", "700nm"], ["450", "550", "650", "700"], ["450 nm", "550NM", "650",
                                                                                            "700nm"]):
            s = fitkit.Samples(wi, wo, v, channels=tuple(names))
            np.testing.assert_allclose(v @ rgb_matrix_for(names), expected, rtol=1e-12)
            np.testing.assert_allclose(np.asarray(ds.to_rgb(s).values), expected, rtol=1e-12)
            back = fio.read_cornell(fio.write_cornell(tmp_path / "s.brdf", s))
            assert back.channels == tuple(fio.wavelength_channel(w) for w in wl)
        bad = fitkit.Samples(wi, wo, v, channels=("450nm", "550nm", "650nm", "x"))
        for call in (lambda: rgb_matrix_for(bad.channels), lambda: ds.to_rgb(bad),
                     lambda: fio.write_cornell(tmp_path / "b.brdf", bad)):
            with pytest.raises(ValueError, match="'x'"):
                call()


# ----------------------------------------------------------------------------- CSV

class TestCSV:
    def test_round_trip_bit_exact(self, tmp_path):
        s = _samples()
        for degrees in (True, False):
            p = tmp_path / f"s{degrees}.csv"
            fio.write_csv(p, s, degrees=degrees)
            back = fio.read_csv(p, degrees=degrees)
            _same_samples(s, back)
            assert back.provenance.source == str(p)
            assert "synthetic for test_io" in back.provenance.notes
            assert ("angles: degrees" if degrees else "angles: radians") in back.provenance.notes

    def test_tsv_and_dispatch(self, tmp_path):
        s = _samples(channels=("value",), weights=False)
        p = tmp_path / "s.tsv"
        fio.write(p, s)
        assert "\t" in p.read_text().splitlines()[-1]
        assert "weight" not in p.read_text()  # unit weights are not written
        back = fio.read(p)
        _same_samples(s, back)
        assert back.channels == ("value",)

    def test_whitespace_sigma_and_comments(self, tmp_path):
        p = tmp_path / "g.txt"
        p.write_text("# my goniometer\n\ntheta_i phi_i theta_o phi_o  red green  sigma\n"
                     "10 0 20 180 0.5 0.25 0.5\n# a comment between rows\n30 0 30 180 1.5 1.0 2\n")
        s = fio.read(p)
        assert s.channels == ("red", "green")
        np.testing.assert_array_equal(np.asarray(s.weights), [4.0, 0.25])
        np.testing.assert_array_equal(np.asarray(s.values), [[0.5, 0.25], [1.5, 1.0]])
        ti, pi_, to, po = s.angles(degrees=True)
        np.testing.assert_allclose(ti, [10, 30], atol=1e-12)
        np.testing.assert_allclose(np.abs(po), [180, 180], atol=1e-9)

    def test_column_mapping_and_headerless(self, tmp_path):
        p = tmp_path / "other.csv"
        p.write_text("id,ThetaIn,PhiIn,ThetaOut,PhiOut,Y,junk\n7,10,0,20,90,0.3,x\n8,40,0,50,0,0.6,y\n")
        s = fio.read_csv(p, columns={"theta_i": "ThetaIn", "phi_i": "PhiIn", "theta_o": "ThetaOut",
                                     "phi_o": "PhiOut", "channels": ["Y"]})
        assert s.channels == ("Y",)
        np.testing.assert_array_equal(np.asarray(s.values)[:, 0], [0.3, 0.6])
        q = tmp_path / "bare.csv"
        q.write_text("0.1,0.2,0.5,0.0,0.3,3.0\n0.3,0.0,0.4,1.0,0.6,3.0\n")
        s = fio.read_csv(q, degrees=False, columns={"theta_i": 2, "phi_i": 3, "theta_o": 0, "phi_o": 1,
                                                    "channels": {"lum": 4}})
        assert s.channels == ("lum",)
        ti, _, to, _ = s.angles()
        np.testing.assert_allclose(ti, [0.5, 0.4], atol=1e-12)
        np.testing.assert_allclose(to, [0.1, 0.3], atol=1e-12)

    def test_negative_policies(self, tmp_path):
        p = tmp_path / "n.csv"
        p.write_text("theta_i,phi_i,theta_o,phi_o,value\n10,0,10,180,0.5\n20,0,20,180,-0.01\n")
        assert np.asarray(fio.read(p).values)[1, 0] == 0.0
        assert fio.read(p, negative="drop").n_samples == 1
        msg = _error(fio.read, p, negative="error")
        assert f"{p}: line 3, column 'value' (5): expected a non-negative BRDF value, found '-0.01'" == msg

    @pytest.mark.parametrize(
        "text, expected",
        [
            ("theta_i,phi_i,theta_o,phi_o,value\n10,0,20,0,0.5\n10,0,2O,0,0.5\n",
             "line 3, column 'theta_o' (3): expected a number, found '2O'"),
            ("theta_i,phi_i,theta_o,value\n10,0,20,0.5\n",
             "line 1 (header): expected a column 'phi_o' (header must name theta_i, phi_i, theta_o, phi_o), "
             "found columns ['theta_i', 'phi_i', 'theta_o', 'value']"),
            ("# c\ntheta_i,phi_i,theta_o,phi_o,value\n10,0,20,0,0.5\n10,0,20,0\n",
             "line 4: expected 5 columns (as in the header on line 2), found 4"),
            ("theta_i,phi_i,theta_o,phi_o,value\n10,0,95.5,0,0.5\n",
             "line 2, column 'theta_o' (3): expected theta_o (θ) in [0, 90] degrees, found '95.5'"),
            ("theta_i,phi_i,theta_o,phi_o,value\n-1,0,5,0,0.5\n",
             "line 2, column 'theta_i' (1): expected theta_i (θ) in [0, 90] degrees, found '-1'"),
            ("theta_i,phi_i,theta_o,phi_o,value\n10,400,5,0,0.5\n",
             "line 2, column 'phi_i' (2): expected phi_i (φ) in [-360, 360] degrees, found '400'"),
            ("theta_i,phi_i,theta_o,phi_o,value\n10,0,5,0,nan\n",
             "line 2, column 'value' (5): expected a finite number, found 'nan'"),
            ("theta_i,phi_i,theta_o,phi_o,value,weight\n10,0,5,0,1,-2\n",
             "line 2, column 'weight' (6): expected a non-negative weight, found '-2'"),
            ("theta_i,phi_i,theta_o,phi_o,value,sigma\n10,0,5,0,1,0\n",
             "line 2, column 'sigma' (6): expected a positive sigma (weight = 1/sigma^2), found '0'"),
            ("theta_i,phi_i,theta_o,phi_o,value,weight,sigma\n10,0,5,0,1,1,1\n",
             "line 1 (header): expected at most one of 'weight' and 'sigma', found both ('weight', 'sigma')"),
            ("theta_i,phi_i,theta_o,phi_o\n10,0,5,0\n",
             "line 1 (header): expected at least one value column besides the angles"),
            ("theta_i,phi_i,theta_o,phi_o,v,v\n10,0,5,0,1,1\n",
             "line 1 (header): expected distinct column names, found duplicates ['v']"),
            ("# only comments\n", "end of file: expected a header row and at least one data row"),
        ],
    )
    def test_malformed(self, tmp_path, text, expected):
        p = tmp_path / "bad.csv"
        p.write_text(text)
        msg = _error(fio.read, p)
        assert msg.startswith(f"{p}: {expected}"), msg

    def test_radians_hint(self, tmp_path):
        p = tmp_path / "deg.csv"
        p.write_text("theta_i,phi_i,theta_o,phi_o,value\n10,0,20,0,0.5\n")
        msg = _error(fio.read_csv, p, degrees=False)
        assert "line 2, column 'theta_i' (1): expected theta_i (θ) in [0, π/2] radians, found '10'" in msg
        assert "pass degrees=True" in msg

    def test_unwritable_channel_names(self, tmp_path):
        s = _samples(channels=("a,b", "g", "b"))
        with pytest.raises(ValueError, match="channel name 'a,b' cannot be a CSV column"):
            fio.write_csv(tmp_path / "x.csv", s)
        assert not list(tmp_path.iterdir())


# ----------------------------------------------------------------------------- Cornell

def _cornell_text(n_records=3, n_wl=4, drop=0, bad=None):
    wl = " ".join(str(400 + 100 * k) for k in range(n_wl))
    rows = []
    for r in range(n_records):
        nums = [f"{0.1 * (r + 1):.6f}", "0.000000", "0.5", f"{-0.3 * r:.6f}"] + [f"{0.01 * (k + 1)}" for k in
                                                                                 range(n_wl)]
        rows.append(" ".join(nums))
    if drop:
        rows[1] = " ".join(rows[1].split()[:-drop])
    if bad:
        rows[2] = rows[2].replace("0.5", bad, 1)
    return f"# a test material\n\n# num wls\n{n_wl}\n# wls\n{wl}\n\n" + "\n".join(rows) + "\n"


class TestCornell:
    def test_real_files(self, cornell_dir):
        tenths = np.deg2rad(np.arange(10.0, 81.0, 10.0))
        for name in CORNELL_FILES:
            path = cornell_dir / f"{name}.brdf"
            s = fio.read(path)
            assert s.n_samples == 1439 and s.n_channels == 31
            assert s.channels[0] == "400nm" and s.channels[-1] == "700nm"
            assert s.provenance.source == str(path)
            assert s.provenance.n_dropped == 0
            ti, pi_, to, po = s.angles()
            # θi on the 10°…80° grid (file holds 6-digit radians), φi = 0, θs up to 79°.
            assert np.all(np.min(np.abs(ti[:, None] - tenths[None, :]), axis=1) < 1e-5)
            assert set(np.round(np.rad2deg(ti)).astype(int)) == set(range(10, 81, 10))
            np.testing.assert_allclose(pi_, 0.0, atol=1e-12)
            assert 78.9 < np.rad2deg(to.max()) < 79.1
            counts = np.bincount(np.round(np.rad2deg(ti) / 10).astype(int))[1:]
            assert counts.sum() == 1439 and counts.min() > 150
        peak = float(np.asarray(fio.read(cornell_dir / "mystique.brdf").values).max())
        assert 600 < peak < 700

    def test_real_rgb(self, cornell_dir):
        spec = fio.read_cornell(cornell_dir / "garnet_red.brdf", negative="keep")
        rgb = fio.read_cornell(cornell_dir / "garnet_red.brdf", rgb=True, negative="keep")
        assert rgb.channels == ("r", "g", "b") and rgb.n_samples == 1439
        np.testing.assert_allclose(np.asarray(rgb.values), fio.spectral_to_rgb(np.asarray(spec.values), WL),
                                   rtol=1e-12)
        mean = np.asarray(rgb.values).mean(axis=0)
        assert mean[0] > 1.3 * mean[1] and mean[0] > 1.3 * mean[2]  # garnet red is red
        assert any("illuminant D65" in n for n in rgb.provenance.notes)

    def test_round_trip(self, tmp_path, cornell_dir):
        s = fio.read(cornell_dir / "krylon_blue.brdf")
        p = tmp_path / "k.brdf"
        fio.write(p, s)
        back = fio.read(p)
        _same_samples(s, back, dir_tol=1e-15)
        assert any("Krylon" in n for n in back.provenance.notes)
        q = tmp_path / "k2.brdf"
        fio.write_cornell(q, back, WL)
        _same_samples(back, fio.read(q), dir_tol=1e-15)
        assert q.read_text().split("# wls")[1].splitlines()[1] == " ".join(map(repr, WL.tolist()))

    def test_round_trip_small(self, tmp_path):
        s = _samples(channels=tuple(f"{w:g}nm" for w in WL[:5]), weights=False)
        p = tmp_path / "s.brdf"
        fio.write_cornell(p, s, WL[:5])
        _same_samples(s, fio.read_cornell(p))

    @pytest.mark.parametrize(
        "text, expected",
        [
            (_cornell_text(drop=2), "record 3 (line 10): expected 8 numbers per record (θi φi θs φs + 4 values); "
                                    "the 22 numbers after the wavelengths are not a multiple of 8, found 6 numbers "
                                    "in the last record (line 9 holds 6 numbers, not 8)"),
            (_cornell_text(bad="O.5"), "line 10: expected a number, found 'O.5'"),
            (_cornell_text(bad="1.7"), "record 3 (line 10): expected θs in [0, π/2] radians, found '1.7'"),
            ("# x\n3.5\n1 2 3\n", "line 2: expected the count of wavelengths (an integer in 1..10000), found '3.5'"),
            ("4\n400 500\n", "line 2 (end of file): expected 4 wavelengths after the count, found 2"),
            ("2\n500 400\n0 0 0 0 1 1\n", "line 2: expected positive, strictly increasing wavelengths in nm"),
            ("2\n400 500\n", "line 2 (end of file): expected records of 6 numbers after the wavelengths, found none"),
            ("# nothing\n", "line 1: expected the count of wavelengths, found no numbers"),
        ],
    )
    def test_malformed(self, tmp_path, text, expected):
        p = tmp_path / "bad.brdf"
        p.write_text(text)
        msg = _error(fio.read, p)
        assert msg.startswith(f"{p}: {expected}"), msg

    def test_write_needs_wavelengths(self, tmp_path):
        with pytest.raises(ValueError, match="channel 'r' is not a wavelength"):
            fio.write(tmp_path / "x.brdf", _samples())
        assert not list(tmp_path.iterdir())


# ----------------------------------------------------------------------------- MERL

def _merl_lookup_reference(wi, wo):
    """Transcription of MERL's BRDFRead.cpp (std_coords_to_half_diff_coords + index functions)."""
    def rotate(v, axis, angle):
        c, s = math.cos(angle), math.sin(angle)
        return v * c + axis * np.dot(axis, v) * (1 - c) + np.cross(axis, v) * s

    h = (wi + wo) / np.linalg.norm(wi + wo)
    th, fh = math.acos(h[2]), math.atan2(h[1], h[0])
    tmp = rotate(wi, np.array([0.0, 0, 1]), -fh)
    d = rotate(tmp, np.array([0.0, 1, 0]), -th)
    td, fd = math.acos(min(1.0, max(-1.0, d[2]))), math.atan2(d[1], d[0])
    ih = 0 if th <= 0 else min(89, max(0, int(math.sqrt(th / (math.pi / 2) * 90 * 90))))
    jd = min(89, max(0, int(td / (math.pi / 2) * 90)))
    if fd < 0:
        fd += math.pi
    kd = min(179, max(0, int(fd / math.pi * 180)))
    return kd + jd * 180 + ih * 180 * 90


@pytest.fixture(scope="module")
def merl_model():
    return fitkit.Model([fitkit.Lambert(), fitkit.BlinnPhong(40.0)], jnp.array([[0.4, 0.3, 0.2], [0.2, 0.25, 0.3]]),
                        channels=("r", "g", "b"))


@pytest.fixture(scope="module")
def merl_file(tmp_path_factory, merl_model):
    path = tmp_path_factory.mktemp("merl") / "model.binary"
    fio.write_merl(path, merl_model)
    return path


class TestMERL:
    def test_cell_geometry(self):
        wi, wo, above = fio.merl_cell_directions()
        np.testing.assert_allclose(np.linalg.norm(wi, axis=-1), 1.0, atol=1e-15)
        np.testing.assert_allclose(np.linalg.norm(wo, axis=-1), 1.0, atol=1e-15)
        np.testing.assert_array_equal(fio.merl_cell_index(wi.reshape(-1, 3), wo.reshape(-1, 3)),
                                      np.arange(90 * 90 * 180))
        assert 0.7 < above.mean() < 0.8
        # Against a transcription of MERL's reference code, on random directions.
        rng = np.random.default_rng(5)
        w = rng.normal(size=(2, 400, 3))
        w[..., 2] = np.abs(w[..., 2])
        w /= np.linalg.norm(w, axis=-1, keepdims=True)
        ours = fio.merl_cell_index(w[0], w[1])
        ref = [_merl_lookup_reference(a, b) for a, b in zip(w[0], w[1])]
        np.testing.assert_array_equal(ours, ref)
        # Reciprocity: swapping wi and wo lands in the same cell.
        np.testing.assert_array_equal(ours, fio.merl_cell_index(w[1], w[0]))

    def test_model_round_trip(self, merl_file, merl_model):
        assert merl_file.stat().st_size == 12 + 3 * 8 * 90 * 90 * 180
        assert fio.detect_format(merl_file) == "merl"
        s = fio.read(merl_file)
        assert s.channels == ("r", "g", "b") and s.provenance.source == str(merl_file)
        _, _, above = fio.merl_cell_directions()
        assert s.n_samples == int(above.sum())
        ref = np.asarray(jax.vmap(merl_model)(s.wi, s.wo))
        np.testing.assert_allclose(np.asarray(s.values), ref, rtol=1e-12, atol=0)
        assert any("1.15/1500" in n for n in s.provenance.notes)

    def test_table_round_trip_bit_exact(self, tmp_path, merl_file):
        table = fio.read_merl_table(merl_file)
        assert np.all(table.stored[:, ~fio.merl_cell_directions()[2]] == -1.0)
        p = tmp_path / "copy.binary"
        fio.write_merl(p, table)
        assert p.read_bytes() == merl_file.read_bytes()
        rng = np.random.default_rng(6)
        stored = rng.lognormal(0, 3, (3, 90, 90, 180))
        stored[:, 3, 4, 5] = -1.0
        fio.write_merl(p, fio.MerlTable(stored))
        back = fio.read_merl_table(p)
        np.testing.assert_array_equal(back.stored, stored)
        s = fio.read_merl(p)
        assert any("1 unmeasured (negative) dropped" in n for n in s.provenance.notes)
        # Samples → cells → file → samples: values back to one ulp, directions the same.
        q = tmp_path / "samples.binary"
        fio.write(q, s)
        s2 = fio.read(q)
        np.testing.assert_array_equal(np.asarray(s2.wi), np.asarray(s.wi))
        np.testing.assert_allclose(np.asarray(s2.values), np.asarray(s.values), rtol=4.5e-16, atol=0)

    def test_subsample(self, merl_file):
        full = fio.read_merl(merl_file)
        a = fio.read_merl(merl_file, subsample=1000, seed=1)
        b = fio.read_merl(merl_file, subsample=1000, seed=1)
        c = fio.read_merl(merl_file, subsample=slice(None, None, 1000))
        assert a.n_samples == 1000 and c.n_samples == -(-full.n_samples // 1000)
        np.testing.assert_array_equal(np.asarray(a.values), np.asarray(b.values))
        np.testing.assert_array_equal(np.asarray(c.values), np.asarray(full.values)[::1000])
        with pytest.raises(ValueError, match=r"subsample=0\) must be None, a positive int"):
            fio.read_merl(merl_file, subsample=0)

    def test_malformed(self, tmp_path, merl_file):
        good = merl_file.read_bytes()
        cases = {
            "short.binary": (good[:8], "byte offset 0: expected a 12-byte header of three int32 dims (90, 90, 180), "
                                       "found a 8-byte file (truncated)"),
            "dims.binary": (np.array([90, 90, 360], "<i4").tobytes() + good[12:],
                            "byte offset 0: expected dims (90, 90, 180) (int32, little-endian: θh, θd, φd), "
                            "found dims (90, 90, 360)"),
            "trunc.binary": (good[:12 + 8 * 1458000 + 800],
                             "byte offset 11664812 (end of file, inside plane G): expected 34992012 bytes "
                             "(12-byte header + 3 float64 planes of 1458000 cells), found 11664812 bytes (truncated)"),
            "long.binary": (good + b"\0" * 8, "byte offset 34992012: expected 34992012 bytes"),
        }
        nan = bytearray(good)
        nan[12 + 8 * (1458000 * 2 + 7):12 + 8 * (1458000 * 2 + 8)] = np.array([np.nan]).tobytes()
        cases["nan.binary"] = (bytes(nan), f"byte offset {12 + 8 * (2 * 1458000 + 7)} (plane B, cell 7): "
                                           "expected a finite float64, found nan")
        for name, (data, expected) in cases.items():
            p = tmp_path / name
            p.write_bytes(data)
            msg = _error(fio.read, p)
            assert msg.startswith(f"{p}: {expected}"), msg

    def test_writer_errors_leave_no_file(self, tmp_path):
        def broken(wi, wo):
            return -jnp.ones(wi.shape[:-1])

        with pytest.raises(ValueError, match="finite non-negative values"):
            fio.write_merl(tmp_path / "x.binary", broken)
        with pytest.raises(ValueError, match="must return"):
            fio.write_merl(tmp_path / "x.binary", lambda wi, wo: jnp.ones(wi.shape[:-1] + (2,)))
        with pytest.raises(ValueError, match="same MERL cell"):
            s = fitkit.Samples.from_angles([30, 30], [0, 0], [30, 30], [180, 180], np.ones((2, 3)), degrees=True)
            fio.write_merl(tmp_path / "x.binary", s)
        assert not list(tmp_path.iterdir())


# ----------------------------------------------------------------------------- dispatch

class TestDispatch:
    def test_unknown_format(self, tmp_path):
        p = tmp_path / "data.xyz"
        p.write_text("hello world\n")  # a word row: treated as a CSV header, which lacks the angles
        assert "expected a column 'theta_i'" in str(pytest.raises(FormatError, fio.read, p).value)
        q = tmp_path / "empty.dat"
        q.write_text("# nothing\n")
        with pytest.raises(ValueError, match=r"empty.dat: cannot tell the file format .* csv .* cornell .* merl"):
            fio.read(q)
        r = tmp_path / "m.bsdf"
        r.write_bytes(b"tensor_file\x00\x01\x00")  # an RGL header cut short (tests/test_io_databases.py has more)
        with pytest.raises(FormatError, match="m.bsdf: byte offset 12: expected the version and field count"):
            fio.read(r)
        with pytest.raises(ValueError, match=r"^fitkit.io.read\(format='exr'\) must be one of: csv, cornell, merl, rgl, "
                                             r"astm, alta$"):
            fio.read(q, format="exr")
        with pytest.raises(ValueError, match="from the extension '.dat'"):
            fio.write(q, _samples())

    def test_format_override_and_options(self, tmp_path, cornell_dir):
        p = tmp_path / "cornell.dat"
        p.write_bytes((cornell_dir / "cayman.brdf").read_bytes())
        assert fio.detect_format(p) == "cornell"
        assert fio.read(p, format="cornell", rgb=True).channels == ("r", "g", "b")
        with pytest.raises(TypeError, match=r"options \['subsample'\] do not apply to the 'cornell' format"):
            fio.read(p, subsample=10)

    def test_headerless_csv_by_extension(self, tmp_path):
        p = tmp_path / "bare.csv"
        p.write_text("10,0,20,0,0.5\n")
        assert fio.detect_format(p) == "csv"
        s = fio.read(p, columns={"theta_i": 0, "phi_i": 1, "theta_o": 2, "phi_o": 3, "channels": [4]})
        assert s.n_samples == 1
