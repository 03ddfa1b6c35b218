"""Readers of the field's databases: RGL (EPFL) .bsdf, ASTM E1392 text, ALTA text.

The RGL samples are checked against Mitsuba 3's own ``measured`` plugin (an independent
implementation of the same tables); ASTM against the Cornell file of the same measurement;
ALTA's parametrisations against ALTA's ``from_cartesian`` formulas written out here.
"""

import math
import pathlib
import tracemalloc

import numpy as np
import pytest

import fitkit.io as io
from fitkit.io import FormatError

from .conftest import SHARED_DATA
from .helpers import uniform_hemisphere, write_tensor_file

RGL = SHARED_DATA / "rgl"
RGL_FILES = ("acrylic_felt_green_rgb.bsdf", "cc_ibiza_sunset_rgb.bsdf", "paper_white_rgb.bsdf",
             "satin_rosaline_rgb.bsdf")
ASTM = SHARED_DATA / "astm" / "krylon_blue_RGB.astm"
ALTA = SHARED_DATA / "alta" / "retro-gray-tape.dat"


def _need(path: pathlib.Path) -> pathlib.Path:
    if not path.exists():
        pytest.skip(f"shared data not found at {path} (set FITKIT_SHARED_DATA to the shared/data folder)")
    return path


# ---------------------------------------------------------------- RGL


@pytest.fixture(scope="module")
def rgl_tables():
    """The fields of one real RGL file, to build variants from."""
    from fitkit.io._tensorfile import read_tensor_file

    fields = read_tensor_file(_need(RGL / "satin_rosaline_rgb.bsdf"))
    return {name: f.data.copy() for name, f in fields.items()}


@pytest.mark.parametrize("name", RGL_FILES)
def test_rgl_samples_match_mitsuba_measured_plugin(name):
    """fitkit's samples against Mitsuba 3's ``measured`` eval / cos θo at the same directions."""
    mi = pytest.importorskip("mitsuba", reason="mitsuba (the test extra) evaluates RGL files independently")
    mi.set_variant("scalar_rgb")
    path = _need(RGL / name)
    assert io.detect_format(path) == "rgl"
    samples = io.read(path, negative="keep")
    assert samples.channels == ("r", "g", "b")
    assert 5000 < samples.n_samples <= 7 * 1024
    wi, wo, values = (np.asarray(a) for a in (samples.wi, samples.wo, samples.values))
    assert np.all(wi[:, 2] > 0) and np.all(wo[:, 2] > 0) and np.all(np.isfinite(values))
    bsdf = mi.load_dict({"type": "measured", "filename": str(path)})
    ctx, si = mi.BSDFContext(), mi.SurfaceInteraction3f()
    pick = np.random.default_rng(0).choice(samples.n_samples, 600, replace=False)
    ref = np.empty((pick.size, 3))
    for row, k in enumerate(pick):
        si.wi = mi.Vector3f(*wi[k])
        ref[row] = np.array(bsdf.eval(ctx, si, mi.Vector3f(*wo[k]))) / wo[k, 2]
    mine = values[pick]
    big = ref > 0.01 * ref.max()
    rel = np.abs(mine - ref)[big] / ref[big]
    assert np.median(rel) <= 0.01, np.median(rel)
    assert np.percentile(rel, 90) <= 0.05


def test_rgl_provenance_and_negative_policy():
    path = _need(RGL / "cc_ibiza_sunset_rgb.bsdf")
    kept = io.read_rgl(path, negative="keep")
    clamped = io.read_rgl(path)
    dropped = io.read_rgl(path, negative="drop")
    n_neg = int(np.sum(np.asarray(kept.values) < 0))
    assert n_neg > 0 and clamped.provenance.n_negative == n_neg
    assert float(np.min(clamped.values)) == 0.0
    assert dropped.n_samples == kept.n_samples - int(np.sum(np.any(np.asarray(kept.values) < 0, axis=1)))
    notes = " ".join(kept.provenance.notes)
    assert "TeckWrap" in notes and "1/sr" in notes and "θi = 90°" in notes
    with pytest.raises(FormatError, match="non-negative"):
        io.read_rgl(path, negative="error")


def test_rgl_spectral_file_reads_per_wavelength_and_as_rgb(tmp_path, rgl_tables):
    """A spectral variant (``spectra`` + ``wavelengths``) holding the RGB tables as three bands."""
    fields = {k: v for k, v in rgl_tables.items() if k != "rgb"}
    fields["wavelengths"] = np.array([450.0, 550.0, 650.0], np.float32)
    fields["spectra"] = rgl_tables["rgb"]
    path = write_tensor_file(tmp_path / "spectral.bsdf", fields)
    rgb = io.read_rgl(_need(RGL / "satin_rosaline_rgb.bsdf"))
    bands = io.read_rgl(path, rgb=False)
    assert bands.channels == ("450nm", "550nm", "650nm")
    np.testing.assert_array_equal(np.asarray(bands.values), np.asarray(rgb.values))
    np.testing.assert_array_equal(np.asarray(bands.wo), np.asarray(rgb.wo))
    converted = io.read_rgl(path)
    expected = io.spectral_to_rgb(np.asarray(rgb.values), [450.0, 550.0, 650.0])
    np.testing.assert_allclose(np.asarray(converted.values), np.maximum(expected, 0), rtol=1e-12, atol=1e-15)


def test_rgl_anisotropic_file_is_rejected_by_name(tmp_path, rgl_tables):
    fields = dict(rgl_tables)
    fields["phi_i"] = np.array([0.0, 0.5, 1.0], np.float32)
    for key in ("vndf", "luminance", "rgb"):
        fields[key] = np.concatenate([rgl_tables[key]] * 3, axis=0)
    path = write_tensor_file(tmp_path / "aniso.bsdf", fields)
    with pytest.raises(FormatError, match="anisotropic") as err:
        io.read(path)
    assert str(path) in str(err.value) and "phi_i" in str(err.value)


@pytest.mark.parametrize("case", ["truncated", "magic", "version", "offset", "shape", "huge", "missing", "dtype",
                                  "nan", "count"])
def test_rgl_malformed_variants_are_refused_in_one_line(tmp_path, rgl_tables, case):
    path = tmp_path / f"{case}.bsdf"
    fields = dict(rgl_tables)
    good = write_tensor_file(tmp_path / "good.bsdf", fields).read_bytes()
    if case == "truncated":
        path.write_bytes(good[: len(good) // 2])
        pattern = "inside the file"
    elif case == "magic":
        path.write_bytes(b"tensor_fil3\x00" + good[12:])
        pattern = "tensor_file"
    elif case == "version":
        write_tensor_file(path, fields, version=(2, 0))
        pattern = "version 1.0"
    elif case == "offset":
        write_tensor_file(path, fields, offsets={"vndf": len(good) + 16})
        pattern = "field 'vndf'"
    elif case == "shape":
        fields["vndf"] = rgl_tables["vndf"][:, :5]
        write_tensor_file(path, fields)
        pattern = "field 'vndf'.*shape"
    elif case == "huge":
        # A header declaring a 2^40-entry field in a file of a few hundred kB: refused before allocating.
        import struct

        raw = bytearray(good)
        at = raw.index(b"vndf") + 4 + 2 + 1 + 8
        raw[at:at + 8] = struct.pack("<Q", 1 << 40)
        path.write_bytes(bytes(raw))
        pattern = "field 'vndf'.*inside the file"
    elif case == "missing":
        del fields["ndf"]
        write_tensor_file(path, fields)
        pattern = "'ndf'"
    elif case == "dtype":
        fields["sigma"] = rgl_tables["sigma"].astype(np.float64)
        write_tensor_file(path, fields)
        pattern = "field 'sigma'.*float32"
    elif case == "nan":
        fields["ndf"] = rgl_tables["ndf"].copy()
        fields["ndf"][0, 3] = np.nan
        write_tensor_file(path, fields)
        pattern = "field 'ndf'.*finite"
    else:  # a field count no file of this size can hold
        import struct

        path.write_bytes(good[:14] + struct.pack("<I", 10**9) + good[18:])
        pattern = "field count"
    tracemalloc.start()
    try:
        with pytest.raises(FormatError, match=pattern) as err:
            io.read(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    message = str(err.value)
    assert message.startswith(str(path)) and "\n" not in message
    assert peak < 64 * 2**20, peak


def test_bsdf_extension_without_the_magic_names_what_was_found(tmp_path):
    path = tmp_path / "x.bsdf"
    path.write_bytes(b"\x00\x01garbage" * 10)
    with pytest.raises(ValueError, match="tensor_file") as err:
        io.read(path)
    assert str(path) in str(err.value)


# ---------------------------------------------------------------- ASTM


def test_astm_reads_the_cornell_measurement_at_the_cornell_directions():
    path = _need(ASTM)
    assert io.detect_format(path) == "astm"
    samples = io.read(path, negative="keep")
    assert samples.n_samples == 1439 and samples.channels == ("r", "g", "b")
    values = np.asarray(samples.values)
    assert 0.15 < np.mean(values < 0) < 0.25  # "about a fifth are negative" (the data's README)
    assert io.read(path).provenance.n_negative == int(np.sum(values < 0))
    notes = " ".join(samples.provenance.notes)
    assert "Krylon Blue" in notes and "1/sr" in notes
    # The same measurement as the Cornell spectral file: the same 1439 direction pairs.
    cornell = SHARED_DATA / "cornell" / "krylon_blue.brdf"
    if cornell.exists():
        spectral = io.read(cornell)
        a = np.round(np.concatenate([samples.wi, samples.wo], axis=1), 5)
        b = np.round(np.concatenate([spectral.wi, spectral.wo], axis=1), 5)
        assert set(map(tuple, a)) == set(map(tuple, b))
        # Blue paint: blue channel above red on average in both files.
        rgb = io.read(cornell, rgb=True)
        assert np.mean(values[:, 2]) > np.mean(values[:, 0])
        assert np.mean(np.asarray(rgb.values)[:, 2]) > np.mean(np.asarray(rgb.values)[:, 0])


_ASTM_HEAD = "SAMPLE_NAME test\nNUM_POINTS {n}\nVARS {vars}\n\n"


@pytest.mark.parametrize("case, text, pattern", [
    ("count", _ASTM_HEAD.format(n=3, vars="theta_i,phi_i,theta_s,phi_s,R") + "0.1,0,0.2,3.1,0.5\n",
     "NUM_POINTS = 3"),
    ("no_vars", "SAMPLE_NAME x\nNUM_POINTS 1\n\n0.1,0,0.2,3.1,0.5\n", "VARS"),
    ("no_angle", _ASTM_HEAD.format(n=1, vars="theta_i,phi_i,theta_s,R") + "0.1,0,0.2,0.5\n", "theta_s"),
    ("width", _ASTM_HEAD.format(n=1, vars="theta_i,phi_i,theta_s,phi_s,R") + "0.1,0,0.2,3.1\n", "line 5.*5 numbers"),
    ("number", _ASTM_HEAD.format(n=1, vars="theta_i,phi_i,theta_s,phi_s,R") + "0.1,0,zz,3.1,0.5\n",
     "line 5, column 'theta_s'.*a number"),
    ("angle", _ASTM_HEAD.format(n=1, vars="theta_i,phi_i,theta_s,phi_s,R") + "1.9,0,0.2,3.1,0.5\n",
     "theta_i in"),
    ("num_points", "SAMPLE_NAME x\nNUM_POINTS many\nVARS theta_i,phi_i,theta_s,phi_s,R\n\n0.1,0,0.2,3.1,0.5\n",
     "positive integer"),
])
def test_astm_malformed_variants_name_the_line(tmp_path, case, text, pattern):
    path = tmp_path / f"{case}.astm"
    path.write_text(text)
    with pytest.raises(FormatError, match=pattern) as err:
        io.read(path)
    assert str(err.value).startswith(str(path)) and "\n" not in str(err.value)


# ---------------------------------------------------------------- ALTA


def test_alta_retro_reflection_file_reads_with_its_peak_on_the_retro_direction():
    path = _need(ALTA)
    assert io.detect_format(path) == "alta"
    samples = io.read(path)
    assert samples.channels == ("value",)
    assert 7300 < samples.n_samples <= 7405
    wi, wo, v = np.asarray(samples.wi), np.asarray(samples.wo), np.asarray(samples.values)[:, 0]
    incidences = np.round(np.degrees(np.arccos(wi[:, 2])))
    assert set(incidences.tolist()) == {15.0, 30.0, 60.0}  # the data's README
    for deg in (15.0, 30.0):  # retro-reflective: the brightest view is the light's own direction
        k = np.flatnonzero(incidences == deg)[np.argmax(v[incidences == deg])]
        assert wi[k] @ wo[k] > math.cos(math.radians(2.0))
    notes = " ".join(samples.provenance.notes)
    assert "UNKNOWN_OUTPUT" in notes and "Gray Tape" in notes


def _alta_from_cartesian(name, light, view):
    """ALTA's ``params::from_cartesian`` (sources/core/params.cpp), written out independently."""
    tl, tv = np.arccos(light[:, 2]), np.arccos(view[:, 2])
    pl, pv = np.arctan2(light[:, 1], light[:, 0]), np.arctan2(view[:, 1], view[:, 0])
    if name == "ISOTROPIC_TL_TV_PROJ_DPHI":
        dphi = pl - pv
        return np.stack([tl, tv * np.cos(dphi), tv * np.sin(dphi)], axis=1)
    if name == "SPHERICAL_TL_PL_TV_PV":
        return np.stack([tl, pl, tv, pv], axis=1)
    if name == "ISOTROPIC_TV_TL_DPHI":
        return np.stack([tv, tl, pl - pv], axis=1)
    if name == "CARTESIAN":
        return np.concatenate([view, light], axis=1)
    h = light + view
    h /= np.linalg.norm(h, axis=1, keepdims=True)
    th, ph = np.arccos(h[:, 2]), np.arctan2(h[:, 1], h[:, 0])
    # rotate V by −φh about z, then by −θh about y: the difference vector
    x = np.cos(ph) * view[:, 0] + np.sin(ph) * view[:, 1]
    y = -np.sin(ph) * view[:, 0] + np.cos(ph) * view[:, 1]
    z = view[:, 2]
    dx = np.cos(th) * x - np.sin(th) * z
    dz = np.sin(th) * x + np.cos(th) * z
    td, pd = np.arccos(np.clip(dz, -1, 1)), np.arctan2(y, dx)
    if name == "RUSIN_TH_TD_PD":
        return np.stack([th, td, pd], axis=1)
    return np.stack([th, ph, td, pd], axis=1)


@pytest.mark.parametrize("name", ["ISOTROPIC_TL_TV_PROJ_DPHI", "SPHERICAL_TL_PL_TV_PV", "ISOTROPIC_TV_TL_DPHI",
                                  "RUSIN_TH_TD_PD", "RUSIN_TH_PH_TD_PD", "CARTESIAN"])
def test_alta_parametrisations_give_back_the_directions(tmp_path, name):
    rng = np.random.default_rng(1)
    view = uniform_hemisphere(rng, 200)
    light = uniform_hemisphere(rng, 200)
    light[:, 2] = np.maximum(light[:, 2], 0.05)
    light /= np.linalg.norm(light, axis=1, keepdims=True)
    if name in ("ISOTROPIC_TL_TV_PROJ_DPHI", "ISOTROPIC_TV_TL_DPHI", "RUSIN_TH_TD_PD"):
        # isotropic parametrisations carry no absolute azimuth: rotate each pair so that
        # L (or H) lies at φ = 0, as the readers return it
        ref = {"ISOTROPIC_TL_TV_PROJ_DPHI": light, "ISOTROPIC_TV_TL_DPHI": view}.get(name, light + view)
        a = -np.arctan2(ref[:, 1], ref[:, 0])
        rot = lambda w: np.stack([np.cos(a) * w[:, 0] - np.sin(a) * w[:, 1],  # noqa: E731
                                  np.sin(a) * w[:, 0] + np.cos(a) * w[:, 1], w[:, 2]], axis=1)
        light, view = rot(light), rot(view)
    coords = _alta_from_cartesian(name, light, view)
    values = rng.uniform(0.1, 2.0, (200, 3))
    lines = ["#DIM %d 3" % coords.shape[1], f"#PARAM_IN {name}", "#PARAM_OUT RGB_COLOR", "#VS 0"]
    lines += [" ".join(repr(float(x)) for x in row) for row in np.concatenate([coords, values], axis=1)]
    path = tmp_path / "data.alta"
    path.write_text("\n".join(lines) + "\n")
    samples = io.read(path)
    assert samples.channels == ("r", "g", "b")
    if name == "ISOTROPIC_TL_TV_PROJ_DPHI":
        # ALTA's to_cartesian puts V at φ = Δφ while its from_cartesian writes Δφ = φl − φv: the
        # two disagree on the sign of Δφ, which an isotropic BRDF does not see. The reader follows
        # to_cartesian (what ALTA does when it reads a file): V mirrored across the plane of L.
        view = view * np.array([1.0, -1.0, 1.0])
    np.testing.assert_allclose(np.asarray(samples.wi), light, atol=1e-9)
    np.testing.assert_allclose(np.asarray(samples.wo), view, atol=1e-9)
    np.testing.assert_allclose(np.asarray(samples.values), values, rtol=1e-15)


def test_alta_cosine_factor_output_and_confidence_intervals(tmp_path):
    rows = ["#DIM 4 1", "#PARAM_IN SPHERICAL_TL_PL_TV_PV", "#PARAM_OUT INV_STERADIAN_COSINE_FACTOR", "#VS 1",
            "0.3 0 1.0471975511965976 3.14159 0.25 0.05", "0.3 0 0.0 0.0 0.5 0.1"]
    path = tmp_path / "c.dat"
    path.write_text("\n".join(rows) + "\n")
    samples = io.read(path)
    np.testing.assert_allclose(np.asarray(samples.values)[:, 0], [0.5, 0.5], rtol=1e-5)  # 0.25 / cos 60°
    np.testing.assert_allclose(np.asarray(samples.weights), [1 / 0.05**2, 1 / 0.1**2])
    # #VS 2 with three outputs: one min/max pair after them (ALTA reads it as the first output's interval)
    rows = ["#DIM 4 3", "#PARAM_IN SPHERICAL_TL_PL_TV_PV", "#PARAM_OUT RGB_COLOR", "#VS 2",
            "0.3 0 0.5 3.14159 0.2 0.3 0.4 0.1 0.3"]
    path.write_text("\n".join(rows) + "\n")
    samples = io.read(path)
    assert samples.channels == ("r", "g", "b")
    np.testing.assert_allclose(np.asarray(samples.values)[0], [0.2, 0.3, 0.4])
    np.testing.assert_allclose(np.asarray(samples.weights), [1 / 0.1**2])


@pytest.mark.parametrize("text, pattern", [
    ("#PARAM_IN CARTESIAN\n0 0 1 0 0 1 0.5\n", "#DIM"),
    ("#DIM 3 1\n#PARAM_IN STARK_3D\n0.1 0.2 0.3 0.4\n", "PARAM_IN one of .*ISOTROPIC_TL_TV_PROJ_DPHI.*'STARK_3D'"),
    ("#DIM 3 1\n#PARAM_IN ISOTROPIC_TL_TV_PROJ_DPHI\n#PARAM_OUT ENERGY\n0.1 0.2 0.3 0.4\n", "PARAM_OUT one of"),
    ("#DIM 4 1\n#PARAM_IN ISOTROPIC_TL_TV_PROJ_DPHI\n0.1 0.2 0.3 0.4 0.5\n", "#DIM 3"),
    ("#DIM 3 1\n#PARAM_IN ISOTROPIC_TL_TV_PROJ_DPHI\n0.1 0.2 0.3\n", "line 3.*4 numbers"),
    ("#DIM 3 1\n#PARAM_IN ISOTROPIC_TL_TV_PROJ_DPHI\n0.1 0.2 x 0.4\n", "line 3, column 'theta_v_sin_dphi'"),
    ("#DIM 3 1\n#PARAM_IN ISOTROPIC_TL_TV_PROJ_DPHI\n0.1 0.2 inf 0.4\n", "finite"),
    ("#DIM 3 3\n#PARAM_IN ISOTROPIC_TL_TV_PROJ_DPHI\n#PARAM_OUT RGB_COLOR\n#VS 7\n0.1 0.2 0.3 0.4 0.4 0.4\n", "#VS"),
])
def test_alta_malformed_variants_name_the_line(tmp_path, text, pattern):
    path = tmp_path / "bad.alta"
    path.write_text(text)
    with pytest.raises(FormatError, match=pattern) as err:
        io.read(path)
    assert str(err.value).startswith(str(path)) and "\n" not in str(err.value)


def test_database_formats_are_read_only(tmp_path):
    samples = io.read(_need(ASTM))
    for ext in (".astm", ".bsdf", ".alta"):
        with pytest.raises(ValueError, match="read only"):
            io.write(tmp_path / f"x{ext}", samples)


@pytest.mark.parametrize("name, content", [("x.dat", b",\n"), ("x.bsdf", b","), ("x.bsdf", b""), ("x.astm", b",,\n")])
def test_separator_only_files_are_one_line_errors(tmp_path, name, content):
    """Found by tests/test_fuzz.py: a file of separators made the detector index an empty row."""
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(ValueError) as err:
        io.read(path)
    assert str(path) in str(err.value) and "\n" not in str(err.value)
