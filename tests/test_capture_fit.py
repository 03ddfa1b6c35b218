"""fitkit.fit_capture / fitkit fit-capture: one fit per texel of a synthetic capture with known truth maps;
warm starts, resumption, masks, saturation, normal maps; fit_batch(starts=...)."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time

import jax
import numpy as np
import pytest

import data_synth
import fitkit
from fitkit._capture.engines import start_ray
from fitkit._capture.stage import stage_capture, tile_arrays
from fitkit._geometry import orthonormal_basis
from fitkit._params import natural_names
from fitkit.export import read_exr_table

SPEC = "lambert+ggx:fresnel"
CLI = [shutil.which("fitkit")] if shutil.which("fitkit") else [sys.executable, "-m", "fitkit_cli.main"]
W, H = 20, 14


@pytest.fixture(scope="module")
def capture(tmp_path_factory):
    folder = tmp_path_factory.mktemp("capture")
    return data_synth.synthesize_capture(folder, width=W, height=H, spec=SPEC, noise=0.005, masked=0.05, seed=3,
                                         regions=4)


@pytest.fixture(scope="module")
def fitted(capture, tmp_path_factory):
    out = tmp_path_factory.mktemp("maps") / "maps"
    return fitkit.fit_capture(capture, SPEC, out, tile=8, stride=4, chunk_size=64)


def _truth(capture):
    cols, _ = read_exr_table(capture.parent / "truth.exr")
    return cols


def test_maps_recover_the_truth(capture, fitted):
    params, attrs = read_exr_table(fitted.outdir / "params.exr")
    assert list(params) == list(natural_names(fitkit.parse_spec(SPEC), 3))  # the fit's natural parameters
    assert attrs["fitkit.spec"] == SPEC
    fit, _ = read_exr_table(fitted.outdir / "fit.exr")
    mask, _ = read_exr_table(capture.parent / "mask.exr")
    inside = mask["Y"] > 0.5
    assert (~inside).any() and inside.sum() == fitted.n_fitted
    assert np.all(fit["result"][~inside] == -1) and np.all(np.isnan(params["1:ggx:fresnel.alpha"][~inside]))
    assert np.all(fit["result"][inside] == 0), fitted.results
    truth = _truth(capture)
    for name in ("0:lambert.scale[0]", "0:lambert.scale[2]", "1:ggx:fresnel.alpha", "1:ggx:fresnel.scale[1]"):
        error = np.abs(params[name][inside] / truth[name][inside] - 1)
        assert np.median(error) < 0.02, (name, np.median(error))
    assert np.all(fit["max_albedo.R"][inside] <= 1 + 1e-6)
    assert np.median(fit["rel_rmse"][inside]) < 0.01  # 0.5 % noise
    # the standard errors, same channels, are the size of the actual errors on a dome (delta method)
    stderr, _ = read_exr_table(fitted.outdir / "stderr.exr")
    assert list(stderr) == list(params)
    for name in ("1:ggx:fresnel.alpha", "0:lambert.scale[1]"):
        ratio = np.median(np.abs(params[name][inside] - truth[name][inside])) / np.median(stderr[name][inside])
        assert 0.3 < ratio < 3, (name, ratio)
    assert fitted.ill_conditioned == 0 and np.all(fit["condition_number"][inside] < 1e10)


def test_model_and_template(capture, fitted):
    template = json.loads((fitted.outdir / "template.json").read_text())
    assert template["spec"] == SPEC and template["channels"] == ["R", "G", "B"]
    assert [p["channel"] for p in template["parameters"]] == list(read_exr_table(fitted.outdir / "params.exr")[0])
    assert template["result_codes"]["-1"] == "masked" and template["result_codes"]["0"] == "successful"
    model = fitkit.load_model(fitted.outdir / "model.json")
    x, y = template["model_texel"]["x"], template["model_texel"]["y"]
    params, _ = read_exr_table(fitted.outdir / "params.exr")
    assert float(model.lobes[1].lobe.alpha) == pytest.approx(float(params["1:ggx:fresnel.alpha"][y, x]), rel=1e-6)


def test_warm_starts_reach_the_cold_fits(capture, fitted, tmp_path):
    cold = fitkit.fit_capture(capture, SPEC, tmp_path / "cold", tile=8, warm="none", chunk_size=64)
    a, _ = read_exr_table(fitted.outdir / "fit.exr")
    b, _ = read_exr_table(cold.outdir / "fit.exr")
    inside = a["result"] >= 0
    ratio = a["rmse"][inside] / b["rmse"][inside]
    assert np.median(ratio) == pytest.approx(1.0, abs=1e-4) and np.max(ratio) < 1.02, np.max(ratio)


def test_an_interrupted_run_resumes_and_ends_with_the_same_maps(capture, fitted, tmp_path):
    seen = []

    def stop(stage, done, total):
        if stage == "tiles":
            seen.append(done)
            if len(seen) == 3:
                raise KeyboardInterrupt

    out = tmp_path / "maps"
    with pytest.raises(KeyboardInterrupt):
        fitkit.fit_capture(capture, SPEC, out, tile=8, stride=4, chunk_size=64, progress=stop)
    assert len(list((out / "tiles").glob("*.npz"))) == 3 and not (out / "params.exr").exists()
    again = fitkit.fit_capture(capture, SPEC, out, tile=8, stride=4, chunk_size=64)
    assert again.tiles_reused == 3 and again.tiles_fitted == 3
    for name in ("params.exr", "fit.exr"):
        a, _ = read_exr_table(fitted.outdir / name)
        b, _ = read_exr_table(out / name)
        for k in a:
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    with pytest.raises(ValueError, match="another spec.*redo"):
        fitkit.fit_capture(capture, "lambert", out, tile=8, stride=4)
    with pytest.raises(ValueError, match="another tile"):
        fitkit.fit_capture(capture, SPEC, out, tile=4, stride=4)


def test_saturated_samples_are_not_used(tmp_path):
    path = data_synth.synthesize_capture(tmp_path / "c", width=6, height=5, spec=SPEC, noise=0.0, masked=0.0,
                                         saturation=0.2, seed=1, regions=2)
    c = fitkit.io.read_capture(path)
    stage = stage_capture(c, tmp_path / "stage")
    index, wi, wo, v, w = tile_arrays(stage, c, 0, 5, 0, 6)
    raw = np.stack([c.image(k) for k in range(c.n_configs)], 2).reshape(-1, c.n_configs, 3)  # (texels, K, C)
    clipped = np.any(raw >= c.saturation, axis=-1)
    assert clipped.any() and stage.n_saturated == clipped.sum()
    np.testing.assert_array_equal(w == 0, clipped)
    # the others are f = pixel · scale / cos θi
    k = np.argwhere(~clipped)[0]
    np.testing.assert_allclose(v[k[0], k[1]], raw[k[0], k[1]] * c.images[k[1]].scale / wi[k[0], k[1], 2],
                               rtol=1e-6)


def test_normal_maps_turn_the_directions_into_each_texels_frame(tmp_path):
    path = data_synth.synthesize_capture(tmp_path / "c", width=3, height=2, spec=SPEC, noise=0.0, masked=0.0,
                                         seed=1, regions=1)
    doc = json.loads(path.read_text())
    tilt = np.radians(20.0)
    n = np.broadcast_to([np.sin(tilt), 0.0, np.cos(tilt)], (2, 3, 3))
    fitkit.export.write_exr_table(path.parent / "normals.exr", {"N.X": n[..., 0], "N.Y": n[..., 1],
                                                                 "N.Z": n[..., 2]})
    doc["normals"] = "normals.exr"
    path.write_text(json.dumps(doc))
    c = fitkit.io.read_capture(path)
    index, wi, wo, v, w = tile_arrays(stage_capture(c, tmp_path / "stage"), c, 0, 2, 0, 3)
    given = np.array([im.wi for im in c.images])
    # the local z is the cosine with the texel's normal; lengths and angles between directions are kept
    np.testing.assert_allclose(wi[0, w[0] > 0, 2], (given @ n[0, 0])[w[0] > 0], atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(wi, axis=-1), 1.0, atol=1e-6)
    b1, b2 = orthonormal_basis(np.array([[0.0, 0.6, 0.8], [0.0, 0.0, -1.0]]), np)
    for a, b in ((b1, b2),):
        np.testing.assert_allclose(np.sum(a * b, -1), 0.0, atol=1e-12)
        np.testing.assert_allclose(np.linalg.norm(a, axis=-1), 1.0, atol=1e-12)


def test_fit_batch_starts(capture):
    """64 materials, chunks of 64: the programs of the capture fits above (shared, not compiled again)."""
    rng = np.random.default_rng(0)
    truth = fitkit.Model([fitkit.Lambert(), fitkit.SchlickFresnel(fitkit.GGX(0.25), 0.04)],
                         np.array([[0.3, 0.2, 0.1], [0.3, 0.3, 0.3]]))
    wi, wo = data_synth.capture_rig("dome")
    f = np.asarray(truth(wi, wo))
    batch = fitkit.Samples.stack([fitkit.Samples(wi, wo, f * (1 + 0.01 * rng.normal(size=f.shape)))
                                  for _ in range(64)])
    cold = fitkit.fit_batch(SPEC, batch, chunk_size=64)
    warm = fitkit.fit_batch(SPEC, batch, chunk_size=64, starts=cold.params)
    np.testing.assert_allclose(warm.loss, cold.loss, rtol=1e-6)
    assert np.all(warm.iterations <= cold.iterations)
    # a start from a wrong material, or not finite, still ends at the same optimum
    bad = np.stack([np.full_like(cold.params, np.nan), np.roll(cold.params, 1, axis=1)], axis=1)
    np.testing.assert_allclose(fitkit.fit_batch(SPEC, batch, chunk_size=64, starts=bad).loss, cold.loss, rtol=1e-4)
    with pytest.raises(ValueError, match=r"starts=.*shape \(64, 8\)"):
        fitkit.fit_batch(SPEC, batch, starts=cold.params[:, :5])
    with pytest.raises(ValueError, match="K in 1 … 16"):
        fitkit.fit_batch(SPEC, batch, starts=np.zeros((64, 17, 8)))
    for devices in ([], "cpu", [0]):
        with pytest.raises(ValueError, match=r"fit_batch\(devices=...\) must be a non-empty sequence of JAX devices"):
            fitkit.fit_batch(SPEC, batch, devices=devices)
    on_its_device = fitkit.fit_batch(SPEC, batch, chunk_size=64, devices=jax.devices())
    np.testing.assert_array_equal(on_its_device.params, cold.params)


def test_cli_fit_capture(capture, tmp_path):
    out = tmp_path / "cli-maps"
    run = subprocess.run([*CLI, "fit-capture", str(capture), "-m", SPEC, "-o", str(out),
                          "--tile", "8", "--json"], capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    summary = json.loads(run.stdout)
    assert summary["n_fitted"] + summary["n_masked"] == W * H and summary["results"]["successful"] == summary["n_fitted"]
    assert (out / "params.exr").is_file() and (out / "model.json").is_file()
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"format": "fitkit-capture", "version": 1, "width": 4}))
    run = subprocess.run([*CLI, "fit-capture", str(bad), "-m", SPEC, "-o",
                          str(tmp_path / "none")], capture_output=True, text=True, timeout=120)
    assert run.returncode == 1 and "'height'" in run.stderr and len(run.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "none").exists()


def _ray_workers():
    """PIDs of this machine's Ray worker processes running a tile (their titles: ``ray::_fit_tile_task``)."""
    pids = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/cmdline", "rb") as fh:
                    if fh.read().startswith(b"ray::_fit_tile_task"):
                        pids.append(int(entry))
            except OSError:
                pass
    return pids


def test_ray_engine_gives_the_local_maps_and_survives_a_killed_worker(capture, fitted, tmp_path, capfd):
    """A local Ray cluster of 2 CPUs: the maps are the local engine's, bit for bit, even when a worker process
    is killed while it fits a tile (Ray runs its task again; the driver alone writes tiles). Starting the
    cluster prints nothing (``fitkit -q`` stays quiet)."""
    ray = pytest.importorskip("ray", reason="the Ray engine needs Ray (pip install 'fitkit[ray]')")
    killed = []

    def kill_one(stage, done, total):
        if stage == "tiles" and not killed:
            deadline = time.monotonic() + 60
            while not killed and time.monotonic() < deadline:
                pids = _ray_workers()
                if pids:
                    os.kill(pids[0], signal.SIGKILL)
                    killed.append(pids[0])
                else:
                    time.sleep(0.05)

    capfd.readouterr()
    start_ray(num_cpus=2)
    started = capfd.readouterr()
    # Ray's C++ core says once per machine that it made the user's token file (~/.ray/auth_token), before any
    # log level applies: that line is Ray's own and worth seeing; no other word about authentication is
    notices = [line for line in started.err.splitlines() if "Generated new authentication token" not in line]
    assert not any("authentication" in line for line in notices), started.err
    try:
        out = tmp_path / "ray"
        result = fitkit.fit_capture(capture, SPEC, out, tile=8, stride=4, chunk_size=64, engine="ray",
                                    progress=kill_one)
    finally:
        ray.shutdown()
    assert killed, "no Ray worker was found running a tile"
    assert result.tiles_fitted == 6 and result.results == fitted.results
    for name in ("params.exr", "fit.exr"):
        a, _ = read_exr_table(fitted.outdir / name)
        b, _ = read_exr_table(out / name)
        for k in a:
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    assert len(list((out / "tiles").glob("*.npz"))) == 6


def test_engine_argument_is_checked(capture, tmp_path):
    for bad in ("dask", "local:x", "ray:", 3):
        with pytest.raises(ValueError, match="engine="):
            fitkit.fit_capture(capture, SPEC, tmp_path / "x", engine=bad)
    assert not (tmp_path / "x").exists()


_C_MAIN = """#include <stdio.h>
#include "shader.h"
#include "baked.h"
int main(void) {{
    const float params[{P}] = {{ {params} }};
    float wi[3], wo[3], a[3], b[3];
    while (scanf("%f %f %f %f %f %f", &wi[0], &wi[1], &wi[2], &wo[0], &wo[1], &wo[2]) == 6) {{
        {name}_eval_params(wi, wo, params, a);
        baked_eval(wi, wo, b);
        printf("%.9g %.9g %.9g %.9g %.9g %.9g\\n", (double)a[0], (double)a[1], (double)a[2], (double)b[0],
               (double)b[1], (double)b[2]);
    }}
    return 0;
}}
"""


@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not found on PATH")
def test_parameter_driven_c_shader_is_the_texels_model(fitted, tmp_path):
    """shader.h fed the median texel's params.exr values gives, in float32, what the baked export of that texel's
    model.json gives, and what fitkit evaluates in float64."""
    template = json.loads((fitted.outdir / "template.json").read_text())
    name = template["shaders"]["c"]["function"].removesuffix("_eval_params")
    params, _ = read_exr_table(fitted.outdir / "params.exr")
    x, y = template["model_texel"]["x"], template["model_texel"]["y"]
    values = [float(params[p["channel"]][y, x]) for p in template["parameters"]]
    model = fitkit.load_model(fitted.outdir / "model.json")
    shutil.copy(fitted.outdir / "shader.h", tmp_path / "shader.h")
    fitkit.export.write(model, tmp_path / "baked.h")
    (tmp_path / "main.c").write_text(_C_MAIN.format(P=len(values), params=", ".join(f"{v!r}f" for v in values),
                                                    name=name))
    build = subprocess.run(["gcc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-Wdouble-promotion", "-O2", "main.c",
                            "-o", "main", "-lm"], cwd=tmp_path, capture_output=True, text=True)
    assert build.returncode == 0, build.stderr
    rng = np.random.default_rng(2)
    d = rng.normal(size=(2, 500, 3))
    d[..., 2] = np.abs(d[..., 2]) + 0.05
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    lines = "\n".join(" ".join(f"{v:.9g}" for v in np.r_[a, b]) for a, b in zip(d[0], d[1]))
    out = subprocess.run(["./main"], cwd=tmp_path, input=lines, capture_output=True, text=True, check=True).stdout
    got = np.array([[float(v) for v in line.split()] for line in out.splitlines()])
    truth = np.asarray(model(d[0], d[1]))
    np.testing.assert_allclose(got[:, :3], got[:, 3:], rtol=2e-5, atol=1e-6)
    np.testing.assert_allclose(got[:, :3], truth, rtol=1e-4, atol=1e-6)


@pytest.mark.skipif(shutil.which("glslangValidator") is None, reason="glslangValidator not found (glslang-tools)")
def test_parameter_driven_shaders_compile(fitted, tmp_path):
    template = json.loads((fitted.outdir / "template.json").read_text())
    fn = template["shaders"]["glsl"]["function"]
    P = len(template["parameters"])
    glsl = (fitted.outdir / "shader.glsl").read_text()
    frag = (f"#version 450\n{glsl}\nlayout(location = 0) in vec3 wi;\nlayout(location = 1) in vec3 wo;\n"
            f"layout(location = 2) in float p[{P}];\nlayout(location = 0) out vec4 colour;\n"
            f"void main() {{ float q[{P}] = p; colour = vec4({fn}(normalize(wi), normalize(wo), q), 1.0); }}\n")
    hlsl = (fitted.outdir / "shader.hlsl").read_text()
    hlsl_main = (f"{hlsl}\nfloat4 main(float3 wi : TEXCOORD0, float3 wo : TEXCOORD1) : SV_Target\n{{\n"
                 f"    float p[{P}] = {{ {', '.join(['0.3f'] * P)} }};\n"
                 f"    return float4({fn}(normalize(wi), normalize(wo), p), 1.0f);\n}}\n")
    for filename, text, args in (("t.frag", frag, ["-V", "-S", "frag"]),
                                 ("t.hlsl", hlsl_main, ["-D", "-V", "-e", "main", "-S", "frag"])):
        (tmp_path / filename).write_text(text)
        proc = subprocess.run(["glslangValidator", *args, "-o", str(tmp_path / (filename + ".spv")),
                               str(tmp_path / filename)], capture_output=True, text=True)
        assert proc.returncode == 0, proc.stdout + proc.stderr


def test_export_params_refuses_unsupported_specs():
    with pytest.raises(ValueError, match="poly4"):
        fitkit.export.export_params("lambert+poly4", "glsl")
    with pytest.raises(ValueError, match="format"):
        fitkit.export.export_params("lambert+ggx", "mitsuba")


def test_a_tile_worker_never_restages(tmp_path):
    """A capture changed after staging: the driver stages it again, a tile's worker (create=False) refuses."""
    path = data_synth.synthesize_capture(tmp_path / "c", width=4, height=3, spec=SPEC, noise=0.0, masked=0.0, seed=1,
                                         regions=1)
    c = fitkit.io.read_capture(path)
    stage_capture(c, tmp_path / "stage")
    assert stage_capture(c, tmp_path / "stage", create=False).values.shape == (c.n_configs, 3, 4, 3)
    image = c.images[0].file
    os.utime(image, ns=(image.stat().st_atime_ns, image.stat().st_mtime_ns + 10**9))
    with pytest.raises(ValueError, match="no longer matches"):
        stage_capture(c, tmp_path / "stage", create=False)
    assert stage_capture(c, tmp_path / "stage").values.shape == (c.n_configs, 3, 4, 3)


def test_a_handheld_capture_is_flagged_ill_conditioned(tmp_path):
    """A flash beside the camera measures only f0 × the specular scale: the fit says so per texel."""
    path = data_synth.synthesize_capture(tmp_path / "c", width=8, height=6, spec=SPEC, rig="handheld", noise=0.005,
                                         masked=0.0, seed=2, regions=2)
    r = fitkit.fit_capture(path, SPEC, tmp_path / "maps", tile=8, stride=4, chunk_size=64)
    assert r.ill_conditioned > 0.9 * r.n_fitted, r
    fit, _ = read_exr_table(tmp_path / "maps" / "fit.exr")
    assert np.median(fit["condition_number"]) > 1e10
