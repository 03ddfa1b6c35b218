"""The Mitsuba 3 plugin (``fitkit export … --format mitsuba``) and renders in Mitsuba (``fitkit render``), checked
by the real renderer: the plugin against fitkit's own evaluation, pdf and sampler, in the JIT and the scalar
variant; Mitsuba's χ² test through its ``BSDFAdapter``; a white furnace rendered by Mitsuba for fitted models; and
fitkit's sphere render against Mitsuba's of the same model and scene.

Needs Mitsuba's LLVM variant (``llvm_ad_rgb``), whose JIT needs an LLVM it supports (.ci/run installs libllvm19;
``fitkit._scene.mitsuba_render.use_supported_llvm`` points Dr.Jit at it); the module probes it in a child
process and skips with the reason when it does not run.
"""

import dataclasses
import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import data_synth
import fitkit
from fitkit._scene.mitsuba_render import environment_bitmap, footprint_view_angles, load_plugin, render_mitsuba
from fitkit._scene.imagemetrics import image_difference
from fitkit._scene.render import sphere_normals

from .test_sampling import _SKIP, COAT, LOBES, TWO_LOBES  # _SKIP: why Mitsuba's LLVM variant cannot run here

pytestmark = pytest.mark.skipif(_SKIP is not None, reason=_SKIP or "")

MODELS = {**LOBES, "lambert+ggx:fresnel": TWO_LOBES, "lambert+poly4+blinn": COAT}


def _model(m):
    return m if isinstance(m, fitkit.Model) else fitkit.Model([m], [1.0])


def _directions(rng, n):
    """Random upper-hemisphere directions, rounded to float32 (what the plugin sees)."""
    theta = np.arccos(rng.random(n) * 0.999 + 0.001)
    phi = rng.random(n) * 2 * np.pi
    w = np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], -1)
    return w.astype(np.float32).astype(np.float64)


def _compare(model, wi, wo_in, u, f_cos, pdf_in, wo, weight, pdf_s):
    """Problems of the plugin's eval (f cos θo), pdf, and sample (direction, weight) against fitkit in float64."""
    m = _model(model)
    w64, u = jnp.asarray(wi, jnp.float64), np.asarray(u, np.float64)
    # each compiled once per comparison: at the plugin's input directions and at its sampled ones
    eval_j, pdf_j = jax.jit(lambda a, b: m(a, b)), jax.jit(lambda a, b: m.pdf(a, b))
    f = np.asarray(eval_j(w64, jnp.asarray(wo_in)))
    f = np.repeat(f, 3, axis=1) if f.shape[1] == 1 else f
    ref_fc = f * wo_in[:, 2:3]
    ref_pdf = np.asarray(pdf_j(w64, jnp.asarray(wo_in)))
    problems = []
    scale = np.abs(ref_fc).max()
    if np.any(np.abs(f_cos - ref_fc) > 2e-5 * np.abs(ref_fc) + 1e-6 * scale):
        problems.append(f"eval: worst {np.max(np.abs(f_cos - ref_fc) / (np.abs(ref_fc) + 1e-6 * scale)):.2e}")
    peak = ref_pdf.max()
    if np.any(np.abs(pdf_in - ref_pdf) > 1e-4 * ref_pdf + 1e-6 * peak):
        problems.append(f"pdf: worst {np.max(np.abs(pdf_in - ref_pdf) / (ref_pdf + 1e-6 * peak)):.2e}")
    ref_wo = np.asarray(jax.jit(lambda a, b, c: m.sample(a, b, c)[0])(w64, jnp.asarray(u[:, 0]), jnp.asarray(u[:, 1:])))
    cdf = np.cumsum(np.asarray(m.lobe_probabilities(w64)), axis=0)[:-1]
    clear = np.all(np.abs(u[:, :1].T - cdf) > 1e-5, axis=0) if cdf.size else np.ones(len(u), bool)
    d_wo = np.abs(wo[clear] - ref_wo[clear]).max(axis=1)
    if not (np.quantile(d_wo, 0.999) <= 2e-5 and d_wo.max() <= 1e-4):
        problems.append(f"sample: |Δwo| 99.9 % {np.quantile(d_wo, 0.999):.2e}, max {d_wo.max():.2e}")
    # the sampled weight is f cos / pdf at the plugin's own direction
    fs = np.asarray(eval_j(w64, jnp.asarray(wo)))
    fs = np.repeat(fs, 3, axis=1) if fs.shape[1] == 1 else fs
    ps = np.asarray(pdf_j(w64, jnp.asarray(wo)))
    keep = (wo[:, 2] > 1e-4) & (ps > 1e-3 * ps.max())
    ref_w = fs[keep] * wo[keep, 2:3] / ps[keep, None]
    d_w = np.abs(weight[keep] / ref_w - 1).max() if keep.any() else 0.0
    if d_w > 2e-4:
        problems.append(f"sample weight: worst relative {d_w:.2e}")
    bad = np.abs(pdf_s[keep] - ps[keep]) > 1e-4 * ps[keep] + 1e-6 * ps.max()
    if np.any(bad):
        problems.append(f"sample pdf: {bad.sum()} differ, worst {np.max(np.abs(pdf_s[keep] / ps[keep] - 1)):.2e}")
    return problems


def _through_mitsuba(mi, dr, bsdf, wi, wo, u, vector: bool):
    ctx = mi.BSDFContext()
    if vector:
        n = len(wi)
        si = dr.zeros(mi.SurfaceInteraction3f, n)
        si.wi = mi.Vector3f(*wi.T.astype(np.float32))
        w = mi.Vector3f(*wo.T.astype(np.float32))
        f_cos = np.array(bsdf.eval(ctx, si, w)).T
        pdf = np.array(bsdf.pdf(ctx, si, w))
        bs, weight = bsdf.sample(ctx, si, mi.Float(u[:, 0].astype(np.float32)),
                                 mi.Point2f(u[:, 1].astype(np.float32), u[:, 2].astype(np.float32)))
        return f_cos, pdf, np.array(bs.wo).T, np.array(weight).T, np.array(bs.pdf)
    rows = []
    for a, b, c in zip(wi, wo, u):
        si = dr.zeros(mi.SurfaceInteraction3f)
        si.wi = mi.Vector3f(*a)
        f = bsdf.eval(ctx, si, mi.Vector3f(*b))
        p = bsdf.pdf(ctx, si, mi.Vector3f(*b))
        bs, weight = bsdf.sample(ctx, si, float(c[0]), mi.Point2f(float(c[1]), float(c[2])))
        rows.append([*f, p, *bs.wo, *weight, bs.pdf])
    r = np.array(rows, dtype=np.float64)
    return r[:, :3], r[:, 3], r[:, 4:7], r[:, 7:10], r[:, 10]


def test_plugin_matches_fitkit_in_the_jit_variant(tmp_path):
    """Every lobe form and two multi-lobe models through Mitsuba's BSDF interface (``llvm_ad_rgb``, float32):
    eval = f cos θo, pdf, and the sampled direction, weight and pdf against fitkit's JAX model in float64 on
    4000 random (wi, wo, u): directions to 2e-5 on 99.9 % (float32 rounding; GGX α = 0.05 and Beckmann the
    worst at 1.2e-5), f and pdf to 2e-5 and 1e-4 relative."""
    import drjit as dr
    import mitsuba as mi

    mi.set_variant("llvm_ad_rgb")
    rng = np.random.default_rng(5)
    wi, wo, u = _directions(rng, 4000), _directions(rng, 4000), rng.random((4000, 3)).astype(np.float32)
    problems = []
    for k, (name, model) in enumerate(MODELS.items()):
        load_plugin(model, tmp_path, f"plug{k}")
        bsdf = mi.load_dict({"type": f"plug{k}"})
        got = _through_mitsuba(mi, dr, bsdf, wi, wo, u, vector=True)
        problems += [f"{name}: {p}" for p in _compare(model, wi, wo, u, *got)]
    assert not problems, "\n".join(problems)


def test_plugin_matches_fitkit_in_the_scalar_variant(tmp_path):
    """The same module in ``scalar_rgb`` (Python floats, one call per direction) on 150 random triples."""
    import drjit as dr
    import mitsuba as mi

    mi.set_variant("scalar_rgb")
    try:
        rng = np.random.default_rng(6)
        wi, wo, u = _directions(rng, 150), _directions(rng, 150), rng.random((150, 3)).astype(np.float32)
        problems = []
        for k, name in enumerate(("lambert+ggx:fresnel", "lambert+poly4+blinn", "ndfpoly4", "lyon", "beckmann",
                                  "poly4:fresnel", "phong")):
            load_plugin(MODELS[name], tmp_path, f"sca{k}")
            bsdf = mi.load_dict({"type": f"sca{k}"})
            got = _through_mitsuba(mi, dr, bsdf, wi, wo, u, vector=False)
            problems += [f"{name}: {p}" for p in _compare(MODELS[name], wi, wo, u, *got)]
        assert not problems, "\n".join(problems)
    finally:
        mi.set_variant("llvm_ad_rgb")


CHI2_MODELS = ("lambert", "blinn:fresnel", "ggx", "ndfpoly4", "poly4", "lyon", "lambert+ggx:fresnel",
               "lambert+poly4+blinn")


@pytest.mark.parametrize("name", CHI2_MODELS)
def test_chi2_of_the_plugin(name, tmp_path):
    """Mitsuba's χ² test (``mitsuba.chi2.BSDFAdapter``: the plugin's own ``sample`` against its ``pdf``) at
    θi = 0°, 30°, 60°, 85°."""
    import mitsuba as mi

    mi.set_variant("llvm_ad_rgb")
    from mitsuba.chi2 import BSDFAdapter, ChiSquareTest, SphericalDomain

    plugin = f"chi{CHI2_MODELS.index(name)}"
    load_plugin(MODELS[name], tmp_path, plugin)
    failed = []
    for deg in (0, 30, 60, 85):
        t = math.radians(deg)
        sample_func, pdf_func = BSDFAdapter(plugin, {"type": plugin}, wi=[math.sin(t), 0.0, math.cos(t)])
        test = ChiSquareTest(domain=SphericalDomain(), sample_func=sample_func, pdf_func=pdf_func, sample_dim=3,
                             res=101, ires=16)
        if not test.run():
            failed.append(f"θi = {deg}°: p = {test.p_value}\n{test.messages[-600:]}")
    assert not failed, "\n".join(failed)


def test_environment_bitmap_follows_mitsubas_mapping():
    """The sun scene's sky and the studio as Mitsuba's ``envmap`` sees them, looked up by the emitter itself at random
    directions, against fitkit's procedural radiance there (bilinear texel interpolation error only)."""
    import drjit as dr
    import mitsuba as mi

    from fitkit._scene.scene import SCENES, environment_radiance

    mi.set_variant("llvm_ad_rgb")
    env = SCENES["sun"].environment
    em = mi.load_dict({"type": "envmap", "bitmap": mi.Bitmap(environment_bitmap(env))})
    rng = np.random.default_rng(0)
    q = rng.normal(size=(4000, 3))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q = q[np.abs(q[:, 1]) > 0.02]  # away from the ground/sky edge at the horizon, a discontinuity
    si = dr.zeros(mi.SurfaceInteraction3f, len(q))
    si.wi = mi.Vector3f(*(-q).T.astype(np.float32))
    got = np.array(em.eval(si)).T
    want = np.asarray(environment_radiance(env, jnp.asarray(q)))
    assert np.max(np.abs(got - want)) < 2e-3 * want.max()
    # the studio's soft boxes are not mirror-symmetric: the lookup matches them, and not their mirror image
    studio = SCENES["studio"].environment
    em2 = mi.load_dict({"type": "envmap", "bitmap": mi.Bitmap(environment_bitmap(studio))})
    got2 = np.array(em2.eval(si)).T
    want2 = np.asarray(environment_radiance(studio, jnp.asarray(q)))
    flipped2 = np.asarray(environment_radiance(studio, jnp.asarray(q * [-1, 1, 1])))
    assert np.mean(np.abs(got2 - want2)) < 0.1 * np.mean(np.abs(got2 - flipped2))


@pytest.fixture(scope="module")
def fitted():
    """Models fitted here: a material brighter than energy allows (the strict fit ends on the bound, max albedo
    1) and a plastic, each by a polynomial and a microfacet spec."""
    truth = fitkit.Model([fitkit.Lambert(), fitkit.SchlickFresnel(fitkit.GGX(0.25), 0.9)],
                         jnp.array([[0.95, 0.9, 0.8], [0.9, 0.9, 0.9]]))
    bright = data_synth.synthesize(truth, "hemisphere:n=600", seed=4)
    plastic = data_synth.synthesize("plastic", "hemisphere:n=600", seed=5)
    out = {}
    for label, samples in (("bright", bright), ("plastic", plastic)):
        for spec in ("lambert+ggx:fresnel", "lambert+poly4"):
            out[f"{label} {spec}"] = fitkit.fit(spec, samples, loss="cosine").model
    return out


def test_white_furnace_in_mitsuba(fitted):
    """Mitsuba renders each fitted model in a white furnace (constant radiance 1): the mean over each ring of
    pixels at one view angle is the directional albedo a(θo) — at most 1 + 1e-2 per channel, and equal to
    fitkit's albedo over the ring's pixels' footprints
    (Mitsuba's box filter) within 1.5 %."""
    size, spp = 32, 1024
    n, _ = sphere_normals(size)
    theta = np.degrees(np.arccos(np.clip(n[..., 2], -1, 1)))
    edges = np.arange(0, 80, 10.0)
    problems = []
    for name, model in fitted.items():
        img, mask, cov = render_mitsuba(model, "furnace", size=size, spp=spp, seed=1)
        full = mask & (cov > 0.999)
        assert img[mask].max() < 1.1, name  # per pixel, within the noise of 1024 samples
        grid = np.linspace(0.0, 89.9, 900)
        curve = np.asarray(fitkit.albedo(model, jnp.asarray(np.radians(grid)))).reshape(len(grid), -1)
        foot = footprint_view_angles(size)
        for lo in edges:
            ring = full & (theta >= lo) & (theta < lo + 10)
            a = img[ring].mean(axis=0)
            # fitkit's albedo over each pixel's footprint (the box filter's), averaged over the ring's pixels
            ref = np.broadcast_to(np.stack([np.nanmean(np.interp(foot[ring], grid, c), axis=1) for c in curve.T])
                                  .mean(axis=1), (3,))
            if a.max() > 1 + 1e-2 or np.any(np.abs(a - ref) > 0.015 * np.maximum(ref, 0.05)):
                problems.append(f"{name} θo {lo:g}-{lo + 10:g}°: Mitsuba {a.round(4)} fitkit {ref.round(4)}")
    assert not problems, "\n".join(problems)


@pytest.mark.parametrize("scene,samples", [("point", None), ("sun", 512), ("grazing", None), ("studio", 512)])
def test_fitkit_sphere_agrees_with_mitsuba(fitted, scene, samples):
    """fitkit's sphere render and Mitsuba's, same model, same scene, equal sample counts per pixel (fitkit's
    environment directions = Mitsuba's samples; 512, the scenes' default): CIEDE2000 mean ≤ 1 over the pixels
    the sphere covers whole. (The studio needs fitkit's cones about its soft boxes: with the BRDF-side
    mixture alone its 512 directions were ΔE 1.2–2.0 from Mitsuba's converged render.)"""
    from fitkit._scene.scene import load_scene

    sc = load_scene(scene)
    if samples is not None:
        sc = dataclasses.replace(sc, environment=dataclasses.replace(sc.environment, samples=samples))
    size = 48
    c = (np.arange(size) + 0.5) / size * 2 - 1
    x, y = np.meshgrid(c, -c)
    whole = np.sqrt(x * x + y * y) + 1.5 * 2 / size < 1  # the pixel's box-filter footprint inside the disc
    worst = []
    for name in ("bright lambert+ggx:fresnel", "plastic lambert+poly4"):
        model = fitted[name]
        ref = np.asarray(fitkit.render_sphere(model, sc, size=size))
        img, mask, _ = render_mitsuba(model, sc, size=size, spp=samples or 64, seed=2)
        d = image_difference(img, ref, mask & whole, sc.exposure)
        worst.append((name, d["delta_e_mean"]))
    assert all(de <= 1.0 for _, de in worst), worst


def test_cli_export_and_render(tmp_path, capsys):
    """``fitkit export m.json -o m.py`` (and ``--format mitsuba``) writes an importable plugin module;
    ``fitkit render`` writes the EXR and its PNG preview; bad arguments fail in one line before any work and
    leave an existing render untouched."""
    from fitkit_cli.main import main

    from fitkit.export import read_exr_table

    model = fitkit.Model([fitkit.Lambert(), fitkit.SchlickFresnel(fitkit.GGX(0.3), 0.04)],
                         jnp.array([[0.4, 0.3, 0.2], [0.5, 0.5, 0.5]]))
    fitkit.save_model(model, tmp_path / "m.json")
    assert main(["export", str(tmp_path / "m.json"), "-o", str(tmp_path / "garnet.py")]) == 0
    assert main(["export", str(tmp_path / "m.json"), "--format", "mitsuba", "-o", str(tmp_path / "other.txt")]) == 0
    text = (tmp_path / "garnet.py").read_text()
    assert "def register(name: str = 'garnet')" in text and "import fitkit" not in text
    compile((tmp_path / "other.txt").read_text(), "other", "exec")
    out = tmp_path / "sphere.exr"
    assert main(["render", str(tmp_path / "m.json"), "--scene", "sun", "--size", "24", "--spp", "16",
                 "-o", str(out)]) == 0
    cols, _ = read_exr_table(out)
    assert set(cols) == {"R", "G", "B", "A"} and cols["R"].shape == (24, 24)
    assert (tmp_path / "sphere.png").stat().st_size > 0
    assert cols["A"].sum() > 0 and np.all(np.isfinite(cols["R"]))
    before = out.read_bytes()
    capsys.readouterr()
    for argv, words in ((["--scene", "nowhere"], "--scene 'nowhere'"), (["--spp", "0"], "--spp 0"),
                        (["--size", "4"], "--size 4")):
        assert main(["render", str(tmp_path / "m.json"), *argv, "-o", str(out)]) == 1
        err = capsys.readouterr().err.strip()
        assert words in err and len(err.splitlines()) == 1, err
    assert main(["render", str(tmp_path / "missing.json"), "-o", str(out)]) == 1
    assert out.read_bytes() == before
    json.loads((tmp_path / "m.json").read_text())
