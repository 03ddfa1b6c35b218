"""fitkit.export: the generated C is compiled with gcc and run, the GLSL/HLSL are compiled by glslang.

Accuracy criterion for the C header (float32) against fitkit's float64 evaluation on the
same (float32-rounded) directions, per channel c:

    |f_C − f_fitkit| ≤ 1e-5 · |f_fitkit| + 1e-6 · peak_c,

peak_c the largest |f_fitkit| over the 10⁴ pairs. The absolute floor covers values near
zero (polynomial cutoffs, Phong's R·V → 0, the Schlick-Fresnel tail), where float32
cannot hold a relative error: an input rounding of 6e-8 in a cosine changes p(s) by
p'(s)·6e-8 however small p(s) is. Exact zeros (below the horizon) must be exact.
"""

import math
import pathlib
import shutil
import subprocess

import jax
import numpy as np
import pytest

import fitkit as fk
import fitkit.export as fe

GCC = shutil.which("gcc")
GLSLANG = shutil.which("glslangValidator")
VALGRIND = shutil.which("valgrind")
CFLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-O2", "-Wdouble-promotion", "-pedantic-errors"]
RTOL, FLOOR = 1e-5, 1e-6
N_PAIRS = 10_000

needs_gcc = pytest.mark.skipif(GCC is None, reason="gcc not found on PATH")
needs_glslang = pytest.mark.skipif(
    GLSLANG is None, reason="glslangValidator not found (Debian/Ubuntu: apt-get install glslang-tools; CI installs it)"
)

RGB = [[0.5, 0.4, 0.3], [1.0, 0.9, 0.8]]
MODELS = {
    "lambert+blinn": fk.Model([fk.Lambert(), fk.BlinnPhong(40.0)], RGB, channels="RGB"),
    "lambert+poly4-cutoff": fk.Model([fk.Lambert(), fk.PolyLobe([0.0, 0.5, 1.0, 3.0, 5.0], 0.8)], RGB),
    "coscubic": fk.CosCubic(1.0, -0.5, 0.3, 0.1),
    "cosquadratic": fk.Model([fk.CosQuadratic(1.0, -0.5, 0.3)], [0.7]),
    "schlick": fk.Schlick(30.0),
    "lyon": fk.Model([fk.Lyon(40.0, gamma=3), fk.Lyon(1.5)], [[1.0, 1.0, 1.0], [0.2, 0.3, 0.4]]),
    "phong": fk.Phong(20.0),
    "polyndf:fresnel": fk.SchlickFresnel(fk.PolyNDF([0.0, 0.0, 1.0, 2.0], 0.7), 0.05),
    "lambert+ggx:fresnel": fk.Model([fk.Lambert(), fk.SchlickFresnel(fk.GGX(0.15), 0.04)], RGB),
    "ggx-rough": fk.GGX(0.6),
    "lambert+beckmann:fresnel": fk.Model([fk.Lambert(), fk.SchlickFresnel(fk.Beckmann(0.15), 0.04)], RGB),
    "beckmann-vcavity": fk.Beckmann(0.5, masking="vcavity"),
    # every other (microfacet family, masking) pair: the emitters share one G2 (export/_codegen.py::_masked)
    "ggx-smith": fk.GGX(0.3, masking="smith"),
    "ggx-vcavity": fk.GGX(0.3, masking="vcavity"),
    "beckmann-smith": fk.Beckmann(0.3, masking="smith"),
    "polyndf-smith": fk.PolyNDF([0.0, 0.0, 1.0, 2.0], 0.7, masking="smith"),
    "polyndf-vcavity": fk.PolyNDF([0.0, 0.0, 1.0, 2.0], 0.7, masking="vcavity"),
    "scaled": fk.Model(
        [fk.Scaled(fk.BlinnPhong(10.0), 2.5), fk.SchlickFresnel(fk.Scaled(fk.Phong(5.0), 0.5), 0.1)],
        [[1.0, 0.5, 0.2], [0.3, 0.3, 0.3]],
    ),
}

DRIVER = r"""
#include <stdio.h>
#include "model.h"
int main(int argc, char **argv)
{
    FILE *f;
    float d[6], out[3];
    if (argc < 2 || !(f = fopen(argv[1], "rb"))) return 2;
    while (fread(d, sizeof(float), 6, f) == 6) {
        m_eval(d, d + 3, out);
        printf("%.9g %.9g %.9g\n", (double)out[0], (double)out[1], (double)out[2]);
    }
    fclose(f);
    return 0;
}
"""


def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def random_pairs(n, seed=0):
    """float32 direction pairs: 70 % near the mirror direction at four spreads, 30 % uniform, 5 % below the horizon."""
    rng = np.random.default_rng(seed)
    wi = _unit(rng.normal(size=(n, 3)))
    wi[:, 2] = np.abs(wi[:, 2])
    sigma = rng.choice([0.01, 0.05, 0.15, 0.4], size=(n, 1))
    wo = _unit(wi * np.array([-1.0, -1.0, 1.0]) + sigma * rng.normal(size=(n, 3)))
    uniform = rng.random(n) < 0.3
    wo[uniform] = _unit(rng.normal(size=(uniform.sum(), 3)))
    wo[:, 2] = np.abs(wo[:, 2])
    wi[rng.random(n) < 0.05, 2] *= -1
    wo[rng.random(n) < 0.05, 2] *= -1
    return wi.astype(np.float32), wo.astype(np.float32)


def fitkit_rgb(model, wi, wo):
    model = model if isinstance(model, fk.Model) else fk.Model([model], [1.0])
    ref = np.asarray(jax.jit(jax.vmap(model))(wi.astype(np.float64), wo.astype(np.float64)))  # one sample at a time
    return np.repeat(ref, 3, axis=1) if ref.shape[1] == 1 else ref


@pytest.fixture(scope="module")
def pairs(tmp_path_factory):
    wi, wo = random_pairs(N_PAIRS)
    path = tmp_path_factory.mktemp("pairs") / "dirs.bin"
    np.concatenate([wi, wo], axis=1).astype("<f4").tofile(path)
    return wi, wo, path


def build(tmp_path, header: str, main: str = DRIVER) -> pathlib.Path:
    (tmp_path / "model.h").write_text(header)
    (tmp_path / "main.c").write_text(main)
    exe = tmp_path / "main"
    proc = subprocess.run([GCC, *CFLAGS, str(tmp_path / "main.c"), "-o", str(exe), "-lm"],
                          capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stderr
    return exe


class TestC:
    @needs_gcc
    @pytest.mark.parametrize("key", list(MODELS))
    def test_matches_fitkit(self, key, pairs, tmp_path):
        wi, wo, path = pairs
        model = MODELS[key]
        exe = build(tmp_path, fe.export(model, "c", name="m"))
        run = subprocess.run([str(exe), str(path)], capture_output=True, text=True, check=True)
        got = np.array([line.split() for line in run.stdout.splitlines()], dtype=np.float64)
        ref = fitkit_rgb(model, wi, wo)
        assert got.shape == (N_PAIRS, 3)
        peak = np.abs(ref).max(axis=0)
        assert np.all(peak > 0)
        err = np.abs(got - ref)
        bad = err > RTOL * np.abs(ref) + FLOOR * peak
        assert not bad.any(), f"{key}: {bad.sum()} values off, worst rel {np.max(err / (np.abs(ref) + FLOOR * peak)):.3g}"
        horizon = (wi[:, 2] <= 0) | (wo[:, 2] <= 0)
        assert horizon.sum() > 500
        assert np.all(got[horizon] == 0.0) and np.all(ref[horizon] == 0.0)
        assert np.count_nonzero(got[~horizon]) > 0.5 * got[~horizon].size

    @needs_gcc
    def test_header_alone_and_twice(self, tmp_path):
        """Unused include (no warnings from unused statics), include guard, a C++-free plain C TU."""
        src = fe.export(MODELS["lambert+ggx:fresnel"], "c", name="m")
        main = '#include "model.h"\n#include "model.h"\nint main(void) { return 0; }\n'
        build(tmp_path, src, main)

    def test_header_shape(self):
        src = fe.export(MODELS["lambert+poly4-cutoff"], "c", name="brdf1")
        assert "static inline void brdf1_eval(const float wi[3], const float wo[3], float out[3])" in src
        assert "#ifndef BRDF1_H" in src and "#endif" in src
        assert "static const float brdf1_weights[6]" in src
        assert "powf" not in src and "pow(" not in src  # polynomial lobes: Horner only
        assert "powf" in fe.export(fk.BlinnPhong(10.0), "c")
        assert "powf" in fe.export(fk.Phong(10.0), "c")
        assert "powf" not in fe.export(fk.Lyon(10.0, gamma=4), "c")

    def test_polyndf_normalization_baked(self):
        lobe = fk.PolyNDF([1.0, 2.0], 0.5)
        z = float(lobe.ndf_normalization())
        src = fe.export(lobe, "c", name="m")
        expected = ", ".join(str(np.float32(c / (4 * z))) + "f" for c in (1.0, 2.0))
        assert f"m_p0[2] = {{ {expected} }}" in src

    @needs_gcc
    def test_compiler_catches_broken_header(self, tmp_path):
        """The compile check can fail: a header with an unused local is rejected by -Werror."""
        src = fe.export(fk.Lambert(), "c", name="m").replace("return;\n    }", "return;\n    }\n    float unused = 1.0f;")
        (tmp_path / "model.h").write_text(src)
        (tmp_path / "main.c").write_text(DRIVER)
        proc = subprocess.run([GCC, *CFLAGS, str(tmp_path / "main.c"), "-o", str(tmp_path / "x"), "-lm"],
                              capture_output=True, text=True, check=False)
        assert proc.returncode != 0 and "unused" in proc.stderr


ALL_LOBES = fk.Model(
    [fk.Lambert(), fk.BlinnPhong(40.0), fk.PolyLobe([0.0, 0.5, 1.0, 3.0, 5.0], 0.8), fk.CosCubic(1.0, -0.5, 0.3, 0.1),
     fk.CosQuadratic(1.0, -0.5, 0.3), fk.Schlick(30.0), fk.Lyon(40.0, gamma=3), fk.Phong(20.0),
     fk.SchlickFresnel(fk.PolyNDF([0.0, 0.0, 1.0, 2.0], 0.7), 0.05), fk.SchlickFresnel(fk.GGX(0.15), 0.04),
     fk.Scaled(fk.BlinnPhong(10.0), 2.5), fk.Beckmann(0.2, masking="smith")],
    np.full((12, 3), 0.1),
)

GLSL_FRAG = """#version 450
{snippet}
layout(location = 0) in vec3 v_wi;
layout(location = 1) in vec3 v_wo;
layout(location = 0) out vec4 color;
void main() {{ color = vec4(m_eval(normalize(v_wi), normalize(v_wo)), 1.0); }}
"""
GLSL_COMP = """#version 450
layout(local_size_x = 64) in;
layout(std430, binding = 0) buffer Pairs {{ vec4 d[]; }};
{snippet}
void main() {{ uint i = gl_GlobalInvocationID.x; d[3u * i + 2u] = vec4(m_eval(d[3u * i].xyz, d[3u * i + 1u].xyz), 1.0); }}
"""
HLSL_FRAG = """{snippet}
float4 main(float3 wi : TEXCOORD0, float3 wo : TEXCOORD1) : SV_Target
{{
    return float4(m_eval(normalize(wi), normalize(wo)), 1.0f);
}}
"""


def glslang(tmp_path, filename, text, *args):
    path = tmp_path / filename
    path.write_text(text)
    return subprocess.run([GLSLANG, *args, "-o", str(tmp_path / (filename + ".spv")), str(path)],
                          capture_output=True, text=True, check=False)


class TestShaders:
    @needs_glslang
    @pytest.mark.parametrize("stage,wrapper", [("frag", GLSL_FRAG), ("comp", GLSL_COMP)])
    def test_glsl_compiles(self, stage, wrapper, tmp_path):
        snippet = fe.export(ALL_LOBES, "glsl", name="m")
        assert "#version" not in snippet and "main" not in snippet
        proc = glslang(tmp_path, f"t.{stage}", wrapper.format(snippet=snippet), "-V", "-S", stage)
        assert proc.returncode == 0, proc.stdout + proc.stderr

    @needs_glslang
    def test_hlsl_compiles(self, tmp_path):
        snippet = fe.export(ALL_LOBES, "hlsl", name="m")
        assert "main" not in snippet
        proc = glslang(tmp_path, "t.hlsl", HLSL_FRAG.format(snippet=snippet), "-D", "-V", "-e", "main", "-S", "frag")
        assert proc.returncode == 0, proc.stdout + proc.stderr

    @needs_glslang
    def test_validator_rejects_broken_snippet(self, tmp_path):
        snippet = fe.export(fk.Lambert(), "glsl", name="m").replace("return vec3(", "return vec2(", 1)
        proc = glslang(tmp_path, "t.frag", GLSL_FRAG.format(snippet=snippet), "-V", "-S", "frag")
        assert proc.returncode != 0


class TestWrite:
    @pytest.mark.parametrize("suffix,marker", [(".h", "static inline void"), (".glsl", "vec3 x_eval"),
                                               (".hlsl", "float3 x_eval")])
    def test_extension(self, suffix, marker, tmp_path):
        out = fe.write(MODELS["phong"], tmp_path / f"m{suffix}", name="x")
        assert marker in out.read_text()
        assert sorted(p.name for p in tmp_path.iterdir()) == [f"m{suffix}"]  # no temporary left

    @pytest.mark.parametrize("filename,name", [("garnet.h", "garnet"), ("garnet-red v2.glsl", "garnet_red_v2"),
                                               ("3d.hlsl", "brdf_3d"), ("float.h", "brdf_float"),
                                               ("__x__.h", "x"), ("é.h", "brdf")])
    def test_default_name_is_the_file_stem(self, filename, name, tmp_path):
        text = fe.write(MODELS["phong"], tmp_path / filename).read_text()
        assert f" {name}_eval(" in text

    @needs_gcc
    def test_two_headers_in_one_file_do_not_collide(self, tmp_path):
        """Each header's guard, function and constants carry its own name (the file stem by default)."""
        fe.write(MODELS["phong"], tmp_path / "paint.h")
        fe.write(fk.Model([fk.Lambert()], [[0.2, 0.4, 0.6]]), tmp_path / "clay.h")
        (tmp_path / "main.c").write_text(
            '#include <stdio.h>\n#include "paint.h"\n#include "clay.h"\n'
            "int main(void) { const float wi[3] = {0.0f, 0.0f, 1.0f}; float a[3], b[3];\n"
            "paint_eval(wi, wi, a); clay_eval(wi, wi, b); printf(\"%g %g\\n\", (double)a[0], (double)b[2]); return 0; }\n")
        exe = tmp_path / "main"
        proc = subprocess.run([GCC, *CFLAGS, str(tmp_path / "main.c"), "-o", str(exe), "-lm"],
                              capture_output=True, text=True, check=False)
        assert proc.returncode == 0, proc.stderr
        a, b = (float(x) for x in subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.split())
        assert a > 0 and b == pytest.approx(0.6 / math.pi, rel=1e-6)

    def test_failed_export_leaves_nothing(self, tmp_path):
        two = fk.Model([fk.Lambert()], [[0.5, 0.5]])
        with pytest.raises(ValueError, match="2 channels"):
            fe.write(two, tmp_path / "m.h")
        target = tmp_path / "keep.h"
        target.write_text("old")
        with pytest.raises(ValueError, match="2 channels"):
            fe.write(two, target)
        assert target.read_text() == "old"
        assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.h"]

    @pytest.mark.parametrize("name", ["1abc", "a-b", "", "float", "gl_x", "a__b", "x y"])
    def test_bad_name(self, name, tmp_path):
        with pytest.raises(ValueError, match="name="):
            fe.write(fk.Lambert(), tmp_path / "m.h", name=name)
        with pytest.raises(ValueError, match="name="):
            fe.export(fk.Lambert(), "c", name=name)
        assert not any(tmp_path.iterdir())

    def test_bad_format(self, tmp_path):
        with pytest.raises(ValueError, match=r"^export\(format='cuda'\) must be one of: c, glsl, hlsl, mitsuba$"):
            fe.export(fk.Lambert(), "cuda")
        with pytest.raises(ValueError, match="extension '.txt'"):
            fe.write(fk.Lambert(), tmp_path / "m.txt")
        assert "glsl" in fe.write(fk.Lambert(), tmp_path / "m.txt", format="glsl").read_text().lower()


class TestEXR:
    @pytest.mark.parametrize("shape", [(7,), (4, 5)])
    def test_round_trip_float32_bit_exact(self, shape, tmp_path):
        rng = np.random.default_rng(1)
        cols = {"b.coeff": rng.normal(size=shape).astype(np.float32),
                "a": (rng.random(shape) * 1e30).astype(np.float32),
                "z": np.full(shape, np.float32(1e-40))}  # a float32 subnormal
        path = fe.write_exr_table(tmp_path / "t.exr", cols, attributes={"fitkit.source": "test", "note": "é ok"})
        back, attrs = fe.read_exr_table(path)
        assert list(back) == ["b.coeff", "a", "z"]
        for k, v in cols.items():
            assert back[k].dtype == np.float32 and back[k].shape == shape
            assert back[k].tobytes() == v.tobytes()
        assert attrs == {"fitkit.source": "test", "note": "é ok"}

    def test_half(self, tmp_path):
        v = np.linspace(-2.0, 3.0, 11)
        fe.write_exr_table(tmp_path / "h.exr", {"v": v}, pixel_type="half")
        back, _ = fe.read_exr_table(tmp_path / "h.exr")
        assert back["v"].dtype == np.float16
        np.testing.assert_array_equal(back["v"], v.astype(np.float16))
        with pytest.raises(ValueError, match="half range"):
            fe.write_exr_table(tmp_path / "o.exr", {"v": [1e5]}, pixel_type="half")
        assert not (tmp_path / "o.exr").exists()

    def test_bad_arguments(self, tmp_path):
        with pytest.raises(ValueError, match="pixel_type='double'"):
            fe.write_exr_table(tmp_path / "t.exr", {"a": [1.0]}, pixel_type="double")
        with pytest.raises(ValueError, match="all columns must share"):
            fe.write_exr_table(tmp_path / "t.exr", {"a": [1.0], "b": [1.0, 2.0]})
        with pytest.raises(ValueError, match="reserved"):
            fe.write_exr_table(tmp_path / "t.exr", {"a": [1.0]}, attributes={"compression": "x"})
        assert not any(tmp_path.iterdir())

    def test_read_rejects_non_exr(self, tmp_path):
        bad = tmp_path / "not.exr"
        bad.write_text("theta_i,phi_i\n")
        with pytest.raises(ValueError, match=r"not\.exr: not an OpenEXR file"):
            fe.read_exr_table(bad)
        good = fe.write_exr_table(tmp_path / "good.exr", {"a": np.arange(4096, dtype=np.float32)})
        cut = tmp_path / "cut.exr"
        cut.write_bytes(good.read_bytes()[:200])
        with pytest.raises(ValueError, match=r"cut\.exr"):
            fe.read_exr_table(cut)
        with pytest.raises(FileNotFoundError, match="missing.exr"):
            fe.read_exr_table(tmp_path / "missing.exr")

    def test_model_table(self, tmp_path):
        model = MODELS["scaled"]  # layout test values, not a physical model (max albedo 3.77): exported marked
        with pytest.warns(UserWarning, match="not physical"):
            path = fe.write(model, tmp_path / "m.exr", allow_unphysical=True)
        cols, layout = fe.read_model_exr(path)
        assert layout["lobes"][0]["type"] == "Scaled" and layout["lobes"][1]["lobe"]["lobe"]["type"] == "Phong"
        assert cols["weight.c0"].tolist() == [1.0, np.float32(0.3)]  # float32 table
        assert cols["lobe0.lobe.n"].tolist() == [10.0] and cols["lobe1.lobe.lobe.n"].tolist() == [5.0]
        poly = fk.Model([fk.PolyLobe([0.25, 0.5, 1.0, 3.0, 5.0], 0.8)], [[1.0, 2.0, 3.0]], channels="RGB")
        with pytest.warns(UserWarning, match="not physical"):
            cols, _ = fe.read_model_exr(fe.write(poly, tmp_path / "p.exr", allow_unphysical=True))
        assert cols["lobe0.coeffs"].tolist() == [0.25, 0.5, 1.0, 3.0, 5.0]
        assert cols["lobe0.cutoff"].tolist() == [np.float32(0.8)]
        assert cols["weight.B"].tolist() == [3.0]
        raw, _ = fe.read_exr_table(tmp_path / "p.exr")
        assert raw["lobe0.cutoff"].shape == (5,)  # 1 × K image, zero-padded


@pytest.mark.skipif(VALGRIND is None or GCC is None, reason="valgrind or gcc not found on PATH")
def test_instruction_count_poly_cheaper_than_blinn():
    blinn = fe.instruction_count(fk.BlinnPhong(40.0), n=500)
    poly = fe.instruction_count(fk.PolyLobe([0.0, 1.0, 2.0, 3.0], 0.8), n=500)
    assert 5 < poly < blinn, (poly, blinn)
