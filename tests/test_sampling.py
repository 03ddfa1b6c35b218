"""Importance sampling of every lobe and of a model: Mitsuba 3's own χ² goodness-of-fit test on the sampler
and its pdf, and the model sampler's weights against fitkit's albedo quadrature.

The χ² test (``mitsuba.chi2.ChiSquareTest``, default significance 1 %) histograms 10⁶ directions drawn by
``lobe.sample`` on the sphere and compares them with ``lobe.pdf`` integrated over each cell; directions the
sampler sends below the horizon get weight 0, as a Mitsuba BSDF discards them. It needs Mitsuba's LLVM
variant (``llvm_ad_rgb``), whose JIT needs an LLVM it supports (Debian 12's default LLVM 15 aborts the
process: .ci/run installs libllvm19); the module probes it in a child process and skips with the reason
when it does not work.
"""

import math
import os
import re
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import fitkit
from fitkit._scene.mitsuba_render import use_supported_llvm

use_supported_llvm()  # DRJIT_LIBLLVM_PATH → the newest libLLVM ≥ 16, unless set

_PROBE = ("import mitsuba as mi, drjit as dr; mi.set_variant('llvm_ad_rgb'); "
          "x = dr.maximum(mi.Float([1.0, -2.0]), 0.5); print(float(dr.sum(x)[0] if hasattr(dr.sum(x), '__len__') "
          "else dr.sum(x)))")


def _mitsuba_llvm():
    try:
        import mitsuba  # noqa: F401
    except ImportError:
        return "mitsuba is not installed (pip install -e '.[test]')"
    probe = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True, timeout=120,
                           env=os.environ.copy())
    if probe.returncode != 0 or probe.stdout.strip() != "1.5":
        tail = (probe.stderr.strip().splitlines() or ["no output"])[-1][:200]
        return f"Mitsuba's llvm_ad_rgb variant does not run here (its LLVM JIT: {tail}); install libllvm19"
    return None


_SKIP = _mitsuba_llvm()
needs_mitsuba = pytest.mark.skipif(_SKIP is not None, reason=_SKIP or "")


def chi2_passes(sample_j, pdf_j, wi, *, res=101, ires=16):
    """Mitsuba's χ² test of ``sample_j(wi, u) -> wo`` against ``pdf_j(wi, wo)``: (passed, p-value, messages).

    The two are jitted by the caller once per lobe or model, not per incidence: wi is an argument, so the four
    incidences of a test share one compiled sampler and one pdf."""
    import mitsuba as mi

    mi.set_variant("llvm_ad_rgb")
    from mitsuba.chi2 import ChiSquareTest, SphericalDomain

    wi = jnp.asarray(wi, jnp.float64)[None]

    def sample_func(u):
        uu = np.stack([np.asarray(u.x), np.asarray(u.y)], -1).astype(np.float64)
        wo = np.asarray(sample_j(wi, jnp.asarray(uu)))
        return mi.Vector3f(wo[:, 0], wo[:, 1], wo[:, 2]), mi.Float((wo[:, 2] > 0).astype(np.float32))

    def pdf_func(w):
        wo = np.stack([np.asarray(w.x), np.asarray(w.y), np.asarray(w.z)], -1).astype(np.float64)
        wo /= np.linalg.norm(wo, axis=-1, keepdims=True)
        return mi.Float(np.asarray(pdf_j(wi, jnp.asarray(wo)), np.float32))

    test = ChiSquareTest(domain=SphericalDomain(), sample_func=sample_func, pdf_func=pdf_func, sample_dim=2,
                         res=res, ires=ires)
    passed = test.run()
    # the pdf's integral over the sphere (0 below the horizon) against the fraction of samples above it
    sums = re.search(r"Histogram sum = ([0-9.]+).*PDF sum = ([0-9.]+)", test.messages)
    if passed and sums and abs(float(sums.group(2)) - float(sums.group(1))) > 0.005:
        passed = False
        test.messages += f"\npdf integral {sums.group(2)} against {sums.group(1)} of the samples above the horizon"
    return passed, test.p_value, test.messages


def _incidence(deg):
    t = math.radians(deg)
    return [math.sin(t), 0.0, math.cos(t)]


LOBES = {
    "lambert": fitkit.Lambert(),
    "phong": fitkit.Phong(30.0),
    "blinn": fitkit.BlinnPhong(20.0),
    "blinn-sharp": fitkit.BlinnPhong(300.0),
    "schlick": fitkit.Schlick(40.0),
    "lyon": fitkit.Lyon(40.0, 4),
    "cosquad": fitkit.CosQuadratic(0.2, 0.3, 0.5),
    "coscubic": fitkit.CosCubic(0.1, 0.2, 0.3, 0.4),
    **{f"poly{n}": fitkit.PolyLobe(jnp.linspace(0.0, 1.0, n + 1) ** 2, 0.5) for n in range(2, 7)},
    "poly4-full": fitkit.PolyLobe(jnp.array([0.0, 0.1, 0.3, 0.6, 1.0]), 0.0),
    "ndfpoly4": fitkit.PolyNDF(jnp.array([0.0, 0.2, 0.1, 0.5, 1.0]), 0.7),
    "ggx": fitkit.GGX(0.3),
    "ggx-sharp": fitkit.GGX(0.05),
    "beckmann": fitkit.Beckmann(0.2),
    "ggx:fresnel": fitkit.SchlickFresnel(fitkit.GGX(0.2), 0.04),
    "blinn:fresnel": fitkit.SchlickFresnel(fitkit.BlinnPhong(50.0), 0.5),
    "poly4:fresnel": fitkit.SchlickFresnel(fitkit.PolyLobe(jnp.linspace(0.0, 1.0, 5) ** 3, 0.8), 0.04),
}
#: finer histograms for the sharpest lobes (their pdf integral over a cell needs it)
_RES = {"ggx-sharp": 201, "blinn-sharp": 201}


@needs_mitsuba
@pytest.mark.parametrize("name", list(LOBES))
def test_chi2_of_every_lobe_sampler(name):
    lobe = LOBES[name]
    failed = []
    sample_j, pdf_j = jax.jit(lambda wi, u: lobe.sample(wi, u)[0]), jax.jit(lambda wi, wo: lobe.pdf(wi, wo))
    for deg in (0, 30, 60, 85):
        passed, p, messages = chi2_passes(sample_j, pdf_j, _incidence(deg), res=_RES.get(name, 101))
        if not passed:
            failed.append(f"θi = {deg}°: p = {p:.3g}; " + " | ".join(messages.strip().splitlines()[-3:]))
    assert not failed, f"{name}: " + "\n".join(failed)


TWO_LOBES = fitkit.Model([fitkit.Lambert(), fitkit.SchlickFresnel(fitkit.GGX(0.2), 0.04)],
                         np.array([[0.3, 0.2, 0.1], [0.5, 0.5, 0.5]]))
COAT = fitkit.Model([fitkit.Lambert(), fitkit.PolyLobe(jnp.linspace(0.0, 1.0, 5) ** 2, 0.6),
                     fitkit.BlinnPhong(400.0)], np.array([[0.2], [0.3], [0.05]]))


@needs_mitsuba
@pytest.mark.parametrize("name, model", [("lambert+ggx:fresnel", TWO_LOBES), ("lambert+poly4+blinn", COAT)])
def test_chi2_of_a_model_sampler(name, model):
    """The mixture: one uniform number picks the lobe (fixed per test: the χ² test gives two), the other two
    draw the direction; its pdf is the mixture's."""
    failed = []
    mixture = jax.jit(lambda wi, u, u1: model.sample(jnp.broadcast_to(wi, (u.shape[0], 3)), u1, u)[0])
    pdf_j = jax.jit(lambda wi, wo: model.pdf(wi, wo))
    for deg in (0, 30, 60, 85):
        def sample(wi, u, deg=deg):
            return mixture(wi, u, jnp.asarray(np.random.default_rng(deg).random(u.shape[0])))

        passed, p, messages = chi2_passes(sample, pdf_j, _incidence(deg), res=201)
        if not passed:
            failed.append(f"θi = {deg}°: p = {p:.3g}; " + " | ".join(messages.strip().splitlines()[-3:]))
    assert not failed, f"{name}: " + "\n".join(failed)


@pytest.mark.parametrize("name, model", [("lambert+ggx:fresnel", TWO_LOBES), ("lambert+poly4+blinn", COAT)])
@pytest.mark.parametrize("deg", [0.0, 45.0, 80.0])
def test_model_sampler_weights_estimate_the_albedo(name, model, deg):
    """E[weight] = ∫ f cos θo dωo, the directional albedo: the sampler's Monte Carlo estimate against fitkit's
    albedo quadrature, within 4 standard errors (and 2 % of the albedo)."""
    n = 200_000
    key = jax.random.PRNGKey(int(deg))
    u = jax.random.uniform(key, (n, 3), jnp.float64)
    wi = jnp.broadcast_to(jnp.asarray(_incidence(deg)), (n, 3))
    wo, pdf, weight = jax.jit(lambda *a: model.sample(*a))(wi, u[:, 0], u[:, 1:])
    assert np.all(np.isfinite(np.asarray(weight))) and np.all(np.asarray(pdf) >= 0)
    est = np.asarray(jnp.mean(weight, axis=0))
    err = np.asarray(jnp.std(weight, axis=0)) / math.sqrt(n)
    exact = np.asarray(fitkit.albedo(model, math.radians(deg))).reshape(-1)
    assert np.all(np.abs(est - exact) <= np.maximum(4 * err, 0.0)) or np.all(np.abs(est - exact) <= 0.02 * exact), \
        (est, exact, err)


def test_samplers_are_jit_vmap_and_grad_safe():
    """No NaN at normal or grazing incidence, under jit and vmap, and a finite derivative of the pdf in a
    lobe parameter."""
    u = jnp.asarray(np.random.default_rng(0).random((64, 2)))
    for name, lobe in LOBES.items():
        sample_j = jax.jit(lambda w, x, lobe=lobe: lobe.sample(w, x))  # one program per lobe, both incidences
        for wi in ([0.0, 0.0, 1.0], _incidence(89.9)):
            wi = jnp.broadcast_to(jnp.asarray(wi), (64, 3))
            wo, pdf = sample_j(wi, u)
            assert np.all(np.isfinite(np.asarray(wo))) and np.all(np.isfinite(np.asarray(pdf))), name
            np.testing.assert_allclose(np.linalg.norm(np.asarray(wo), axis=-1), 1.0, atol=1e-9, err_msg=name)
            np.testing.assert_allclose(np.asarray(jax.vmap(lambda w, o: lobe.pdf(w, o))(wi, wo)), np.asarray(pdf), rtol=1e-9,
                                       err_msg=name)
    wi = jnp.asarray(_incidence(40.0))
    wo = jnp.asarray([-0.5, 0.1, 0.86]) / jnp.linalg.norm(jnp.asarray([-0.5, 0.1, 0.86]))
    for make in (fitkit.GGX, fitkit.Beckmann, fitkit.BlinnPhong, fitkit.Phong):
        g = jax.grad(lambda p: make(p).pdf(wi, wo))(jnp.asarray(0.3 if make in (fitkit.GGX, fitkit.Beckmann)
                                                                   else 20.0))
        assert np.isfinite(float(g)), make.__name__


# --- the exported samplers against the JAX ones -------------------------------------------------------------

_SAMPLE_DRIVER = r"""
#include <stdio.h>
{includes}
int main(int argc, char **argv)
{{
    FILE *f;
    float d[6], wo[3], weight[3], pdf, pdf2;
    if (argc < 3 || !(f = fopen(argv[2], "rb"))) return 2;
    int which = argv[1][0] - 'a';
    while (fread(d, sizeof(float), 6, f) == 6) {{
        switch (which) {{
{cases}
        default: return 3;
        }}
        printf("%.9g %.9g %.9g %.9g %.9g %.9g %.9g %.9g\n", (double)wo[0], (double)wo[1], (double)wo[2],
               (double)pdf, (double)weight[0], (double)weight[1], (double)weight[2], (double)pdf2);
    }}
    fclose(f);
    return 0;
}}
"""

SAMPLED = {**{k: LOBES[k] for k in ("lambert", "phong", "blinn", "schlick", "lyon", "cosquad", "coscubic", "poly4",
                                    "ndfpoly4", "ggx", "beckmann", "ggx:fresnel", "poly4:fresnel")},
           "lambert+ggx:fresnel": TWO_LOBES, "lambert+poly4+blinn": COAT}


def test_exported_c_sampler_matches_jax(tmp_path):
    """``NAME_sample`` and ``NAME_pdf``, compiled with gcc -Werror, against ``Model.sample`` / ``Model.pdf`` on
    10⁴ random (wi, u): the same lobe, direction to 1e-5, pdf and weight to float32 accuracy."""
    import fitkit.export as fe
    from tests.test_export import GCC, CFLAGS

    if GCC is None:
        pytest.skip("gcc not found on PATH")
    names = list(SAMPLED)
    includes, cases = [], []
    for k, name in enumerate(names):
        (tmp_path / f"m{k}.h").write_text(fe.export(SAMPLED[name], "c", name=f"m{k}"))
        includes.append(f'#include "m{k}.h"')
        cases.append(f"        case {k}: pdf = m{k}_sample(d, d[3], d[4], d[5], wo, weight); "
                     f"pdf2 = m{k}_pdf(d, wo); break;")
    (tmp_path / "main.c").write_text(_SAMPLE_DRIVER.format(includes="\n".join(includes), cases="\n".join(cases)))
    exe = tmp_path / "main"
    proc = subprocess.run([GCC, *CFLAGS, str(tmp_path / "main.c"), "-o", str(exe), "-lm"], capture_output=True,
                          text=True)
    assert proc.returncode == 0, proc.stderr
    n = 10_000
    rng = np.random.default_rng(3)
    theta = np.arccos(rng.random(n) * 0.999 + 0.001)
    phi = rng.random(n) * 2 * np.pi
    wi = np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], -1).astype(np.float32)
    u = rng.random((n, 3)).astype(np.float32)
    path = tmp_path / "in.bin"
    np.concatenate([wi, u], 1).astype("<f4").tofile(path)
    problems = []
    for k, name in enumerate(names):
        run = subprocess.run([str(exe), chr(ord("a") + k), str(path)], capture_output=True, text=True, check=True)
        got = np.loadtxt(run.stdout.splitlines())
        model = SAMPLED[name] if isinstance(SAMPLED[name], fitkit.Model) else fitkit.Model([SAMPLED[name]], [1.0])
        w64, u64 = jnp.asarray(wi, jnp.float64), jnp.asarray(u, jnp.float64)
        wo = np.asarray(jax.jit(lambda a, b, c: model.sample(a, b, c)[0])(w64, u64[:, 0], u64[:, 1:]))
        # the lobe choice can differ only where u0 sits on a boundary of the cumulative probabilities
        cdf = np.cumsum(np.asarray(model.lobe_probabilities(w64)), axis=0)[:-1]
        clear = np.all(np.abs(u[:, :1].T.astype(np.float64) - cdf) > 1e-5, axis=0) if cdf.size else np.ones(n, bool)
        d_wo = np.abs(got[clear, :3] - wo[clear]).max(axis=1)
        # the pdf and weight functions at the C code's own directions, against float64 at the same directions
        wo_c = jnp.asarray(got[:, :3])
        pdf = np.asarray(jax.jit(lambda a, b: model.pdf(a, b))(w64, wo_c))
        f = np.asarray(jax.jit(lambda a, b: model(a, b))(w64, wo_c))
        f = np.repeat(f, 3, axis=1) if f.shape[1] == 1 else f
        up = (got[:, 2] > 0) & (pdf > 0)
        weight = np.where(up[:, None], f * got[:, 2:3] / np.where(up, pdf, 1.0)[:, None], 0.0)
        peak = pdf.max()
        bad_pdf = np.abs(got[:, 3] - pdf) > 1e-4 * pdf + 1e-6 * peak
        bad_pdf2 = np.abs(got[:, 7] - pdf) > 1e-4 * pdf + 1e-6 * peak
        keep = up & (pdf > 1e-3 * peak)  # the weight where the pdf is not in its float32 floor
        d_w = np.abs(got[keep, 4:7] / weight[keep] - 1).max() if keep.any() else 0.0
        if not (np.quantile(d_wo, 0.999) <= 1e-5 and d_wo.max() <= 1e-4 and not bad_pdf.any()
                and not bad_pdf2.any() and d_w <= 2e-4):
            problems.append(f"{name}: |Δwo| 99.9 % {np.quantile(d_wo, 0.999):.2e} max {d_wo.max():.2e}; pdf off "
                            f"on {bad_pdf.sum()} / {bad_pdf2.sum()} (worst rel "
                            f"{np.max(np.abs(got[:, 3] - pdf) / (pdf + 1e-6 * peak)):.2e}); weight {d_w:.2e}")
    assert not problems, "\n".join(problems)


def test_exported_shader_samplers_compile(tmp_path):
    """The GLSL and HLSL ``NAME_sample`` / ``NAME_pdf`` of every lobe, called from a shader, pass glslang."""
    import fitkit.export as fe
    from tests.test_export import ALL_LOBES, GLSLANG, glslang

    if GLSLANG is None:
        pytest.skip("glslangValidator not found (apt-get install glslang-tools; CI installs it)")
    glsl = fe.export(ALL_LOBES, "glsl", name="m") + """
layout(location = 0) in vec3 wi_in;
layout(location = 1) in vec3 u_in;
layout(location = 0) out vec4 colour;
void main() {
    vec3 wo, weight;
    float pdf = m_sample(normalize(wi_in), u_in, wo, weight);
    colour = vec4(weight * m_pdf(normalize(wi_in), wo), pdf);
}
"""
    proc = glslang(tmp_path, "t.frag", "#version 450\n" + glsl, "-V", "-S", "frag")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    hlsl = fe.export(ALL_LOBES, "hlsl", name="m") + """
float4 main(float3 wi : TEXCOORD0, float3 u : TEXCOORD1) : SV_Target
{
    float3 wo, weight;
    float pdf = m_sample(normalize(wi), u, wo, weight);
    return float4(weight * m_pdf(normalize(wi), wo), pdf);
}
"""
    proc = glslang(tmp_path, "t.hlsl", hlsl, "-D", "-V", "-e", "main", "-S", "frag")
    assert proc.returncode == 0, proc.stdout + proc.stderr
