"""fitkit's sphere renders against Mitsuba 3's, and Mitsuba's white furnace of fitted models: the long version
of tests/test_mitsuba.py.

    python benchmarks/mitsuba_spheres.py                  # the tables below, printed
    python benchmarks/mitsuba_spheres.py --write docs/mitsuba_spheres.md

Models: the Cornell garnet_red file fitted with ``lambert+ggx:fresnel`` and ``lambert+poly4`` (cosine loss,
RGB; ``../shared/data``), and a synthetic material brighter than energy allows fitted with the same specs (the
strict fit ends on the bound, max albedo 1). For each preset scene and each number of environment samples
(fitkit's deterministic directions = Mitsuba's samples per pixel), CIEDE2000 between the two renders over the
pixels the sphere covers whole (48 px), after the scene's exposure and tone mapping (``fitkit.image_difference``),
and both renderers' wall times. Then Mitsuba's own convergence: its render at 512 spp against 16384 spp, which
tells how much of a difference is Mitsuba's noise. The furnace table: ring means of Mitsuba's white-furnace
render (32 px, 4096 spp) against ``fitkit.albedo`` averaged over the ring's pixels' footprints (Mitsuba's box filter).
"""

from __future__ import annotations

import argparse
import dataclasses
import pathlib
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import data_synth  # noqa: E402
import fitkit  # noqa: E402
from fitkit._scene.imagemetrics import image_difference  # noqa: E402
from fitkit._scene.mitsuba_render import footprint_view_angles, render_mitsuba  # noqa: E402
from fitkit._scene.render import sphere_normals  # noqa: E402
from fitkit._scene.scene import SCENES  # noqa: E402

SHARED = pathlib.Path(__file__).resolve().parents[2] / "shared" / "data"
SIZE = 48


def models():
    out = {}
    garnet = SHARED / "cornell" / "garnet_red.brdf"
    if garnet.is_file():
        samples = fitkit.read_samples(garnet, rgb=True)
        for spec in ("lambert+ggx:fresnel", "lambert+poly4"):
            out[f"garnet_red {spec}"] = fitkit.fit(spec, samples, loss="cosine", throw=False).model
    truth = fitkit.Model([fitkit.Lambert(), fitkit.SchlickFresnel(fitkit.GGX(0.25), 0.9)],
                         jnp.array([[0.95, 0.9, 0.8], [0.9, 0.9, 0.9]]))
    bright = data_synth.synthesize(truth, "hemisphere:n=600", seed=4)
    for spec in ("lambert+ggx:fresnel", "lambert+poly4"):
        out[f"bright {spec}"] = fitkit.fit(spec, bright, loss="cosine").model
    return out


def _whole(size):
    c = (np.arange(size) + 0.5) / size * 2 - 1
    x, y = np.meshgrid(c, -c)
    return np.sqrt(x * x + y * y) + 1.5 * 2 / size < 1


def spheres(ms):
    rows = []
    whole = _whole(SIZE)
    for name, model in ms.items():
        for scene in ("point", "grazing", "sun", "overcast", "studio"):
            sc = SCENES[scene]
            counts = [None] if sc.environment is None else [512, 2048, 8192]
            for n in counts:
                s = sc if n is None else dataclasses.replace(sc, environment=dataclasses.replace(sc.environment,
                                                                                                  samples=n))
                t = time.perf_counter()
                ref = np.asarray(fitkit.render_sphere(model, s, size=SIZE))
                t_fit = time.perf_counter() - t
                t = time.perf_counter()
                img, mask, _ = render_mitsuba(model, s, size=SIZE, spp=n or 64, seed=2)
                t_mi = time.perf_counter() - t
                d = image_difference(img, ref, mask & whole, s.exposure)
                conv = None
                if n == 512:
                    hi, _, _ = render_mitsuba(model, s, size=SIZE, spp=16384, seed=7)
                    conv = image_difference(img, hi, mask & whole, s.exposure)["delta_e_mean"]
                rows.append((name, scene, n or "-", n or 64, d["delta_e_mean"], d["delta_e_p95"],
                             "-" if conv is None else f"{conv:.3f}", t_fit, t_mi))
                print(*rows[-1], flush=True)
    return rows


def furnace(ms):
    size, spp = 32, 4096
    n, _ = sphere_normals(size)
    theta = np.degrees(np.arccos(np.clip(n[..., 2], -1, 1)))
    rows = []
    for name, model in ms.items():
        img, mask, cov = render_mitsuba(model, "furnace", size=size, spp=spp, seed=1)
        full = mask & (cov > 0.999)
        worst, top = 0.0, 0.0
        grid = np.linspace(0.0, 89.9, 900)
        curve = np.asarray(fitkit.albedo(model, jnp.asarray(np.radians(grid)))).reshape(len(grid), -1)
        foot = footprint_view_angles(size)
        for lo in range(0, 80, 10):
            ring = full & (theta >= lo) & (theta < lo + 10)
            a = img[ring].mean(axis=0)
            # fitkit's albedo over each pixel's footprint (the box filter's), averaged over the ring's pixels
            ref = np.broadcast_to(np.stack([np.nanmean(np.interp(foot[ring], grid, c), axis=1) for c in curve.T])
                                  .mean(axis=1), (3,))
            worst = max(worst, float(np.max(np.abs(a - ref) / np.maximum(ref, 0.05))))
            top = max(top, float(a.max()))
        rows.append((name, top, float(np.asarray(fitkit.max_albedo(model).value).max()), worst))
        print(*rows[-1], flush=True)
    return rows


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", type=pathlib.Path, default=None)
    args = ap.parse_args()
    ms = models()
    t = time.perf_counter()
    s_rows = spheres(ms)
    f_rows = furnace(ms)
    lines = ["# fitkit's sphere renders against Mitsuba 3", "",
             f"`python benchmarks/mitsuba_spheres.py --write docs/mitsuba_spheres.md` ({time.perf_counter() - t:.0f} s). "
             f"{SIZE} px; CIEDE2000 over the pixels the sphere covers whole; \"Mitsuba noise\" is Mitsuba's render "
             "at that count against its own at 16384 spp.", "",
             "| model | scene | fitkit samples | Mitsuba spp | ΔE mean | ΔE p95 | Mitsuba noise (ΔE mean) | fitkit s | Mitsuba s |",
             "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for r in s_rows:
        lines.append(f"| {r[0]} | {r[1]} | {r[2]} | {r[3]} | {r[4]:.3f} | {r[5]:.3f} | {r[6]} | {r[7]:.1f} | {r[8]:.1f} |")
    lines += ["", "White furnace in Mitsuba (32 px, 4096 spp): the largest ring mean (directional albedo at the ring's "
              "view angle, any channel), fitkit's dense max albedo, and the worst relative difference of a ring "
              "mean from `fitkit.albedo` averaged over the ring's pixels' footprints (the box filter).", "",
              "| model | Mitsuba max ring mean | fitkit max albedo | worst ring vs fitkit.albedo |",
              "| --- | ---: | ---: | ---: |"]
    for r in f_rows:
        lines.append(f"| {r[0]} | {r[1]:.4f} | {r[2]:.4f} | {r[3]:.2%} |")
    text = "\n".join(lines) + "\n"
    print(text)
    if args.write:
        args.write.write_text(text, encoding="utf-8")


if __name__ == "__main__":
    main()
