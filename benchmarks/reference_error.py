"""Error of the data-derived reference (fitkit.tabulate_samples) itself: the table in docs/select.md.

    python benchmarks/reference_error.py [--methods idw,halfdiff,...] [--materials cayman,...]
        [--presets plastic,car_paint] [--holdout every5|theta50] [--size 48] [--scene studio]

Two measurements per tabulation method (:data:`fitkit.TABULATION_METHODS`):

* **held out** — build the table without some records (every 5th, or one θi), predict the
  held-out configurations with the table lookup, compare with the measured values: relative
  RMS error ‖p − y‖/‖y‖ over all channels, over all held-out records and over the highlight
  (θh < 10°), and the median relative error of the luminance.  On the Cornell files and on
  synthetic campaigns (data_synth presets, noiseless) sampled at the Cornell geometry.
* **floor** (synthetic only, all records) — ΔE2000 mean/p95 between the reference render
  (:func:`fitkit.render_sphere_from_samples`) and the render of the true model, over the
  covered pixels: the error no candidate of :func:`fitkit.select_model` can go below.
"""

from __future__ import annotations

import argparse
import math
import pathlib
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

import data_synth  # noqa: E402
import fitkit  # noqa: E402
import fitkit.io  # noqa: E402
from fitkit._geometry import half_diff_angles, reduced_angles  # noqa: E402
from fitkit._scene.tabulate import TABULATION_METHODS  # noqa: E402

HERE = pathlib.Path(__file__).resolve().parent
DEFAULT_DATA = HERE.parents[1] / "shared" / "data" / "cornell"
HIGHLIGHT = math.radians(10.0)


def holdout_mask(samples, holdout: str) -> np.ndarray:
    """True for the held-out records: ``every5`` (every 5th record) or ``thetaNN`` (θi = NN°)."""
    n = samples.n_samples
    if holdout == "every5":
        return (np.arange(n) % 5) == 2
    if holdout.startswith("theta"):
        ti, _, _ = reduced_angles(np.asarray(samples.wi), np.asarray(samples.wo), np)
        return np.abs(np.degrees(ti) - float(holdout[5:])) < 0.5
    raise ValueError(f"--holdout {holdout!r}: expected every5 or thetaNN")


def heldout_error(samples, method: str, holdout: str = "every5", truth=None) -> dict:
    """Table built without the held-out records vs the values there (or ``truth`` there)."""
    test = holdout_mask(samples, holdout)
    table = fitkit.tabulate_samples(samples.subset(~test), method=method)
    wi, wo = np.asarray(samples.wi)[test], np.asarray(samples.wo)[test]
    y = np.asarray(samples.values)[test] if truth is None else np.asarray(truth(wi, wo))
    p = np.asarray(table(wi, wo))
    th, _, _ = half_diff_angles(wi, wo, np)
    hl = th < HIGHLIGHT
    lum_p, lum_y = p.sum(-1), y.sum(-1)
    rel = np.abs(lum_p - lum_y) / np.maximum(np.abs(lum_y), 1e-3 * np.abs(lum_y).mean())

    def rrms(m):
        return float(np.linalg.norm(p[m] - y[m]) / max(np.linalg.norm(y[m]), 1e-30)) if m.any() else float("nan")

    return {"rrms": rrms(np.ones_like(hl)), "rrms_hl": rrms(hl), "med": float(np.median(rel)),
            "med_hl": float(np.median(rel[hl])) if hl.any() else float("nan"), "n": int(test.sum()),
            "n_hl": int(hl.sum())}


def floor_error(samples, truth, method: str, scene="studio", size: int = 48) -> dict:
    """ΔE2000 of the reference render (all records) against the true model's render."""
    sc = fitkit.load_scene(scene)
    ref = fitkit.render_sphere_from_samples(samples, sc, size=size, method=method)
    img = fitkit.render_sphere(truth, sc, size=size)
    d = fitkit.image_difference(img, ref.image, ref.covered, sc.exposure)
    return {"de_mean": float(d["delta_e_mean"]), "de_p95": float(d["delta_e_p95"]), "n_cov": int(ref.covered.sum())}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=pathlib.Path, default=DEFAULT_DATA)
    ap.add_argument("--methods", default=",".join(TABULATION_METHODS))
    ap.add_argument("--materials", default="acryl_blue,cayman,garnet_red,krylon_blue,mystique")
    ap.add_argument("--presets", default="plastic,car_paint,ggx_fresnel,near_mirror")
    ap.add_argument("--geometry-from", default="cayman", help="Cornell file whose directions the presets use")
    ap.add_argument("--holdout", default="every5")
    ap.add_argument("--scene", default="studio")
    ap.add_argument("--size", type=int, default=48)
    ap.add_argument("--no-floor", action="store_true", help="skip the renders")
    args = ap.parse_args(argv)
    methods = [m for m in args.methods.split(",") if m]
    print(f"held out: {args.holdout}; highlight θh < 10°\n")
    print("| data | method | rel-RMS | rel-RMS θh<10° | median rel | median rel θh<10° | ΔE floor mean | p95 |"
          " covered px | s |")
    print("| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    geo = None
    for name in [m for m in args.materials.split(",") if m]:
        s = fitkit.io.read_cornell(args.data / f"{name}.brdf", rgb=True)
        if name == args.geometry_from:
            geo = s
        for method in methods:
            t0 = time.perf_counter()
            e = heldout_error(s, method, args.holdout)
            print(f"| {name} | {method} | {e['rrms']:.3f} | {e['rrms_hl']:.3f} | {e['med']:.3f} | {e['med_hl']:.3f} |"
                  f" | | | {time.perf_counter() - t0:.0f} |", flush=True)
    if geo is None:
        geo = fitkit.io.read_cornell(args.data / f"{args.geometry_from}.brdf", rgb=True)
    wi, wo = np.asarray(geo.wi, np.float64), np.asarray(geo.wo, np.float64)
    for preset in [p for p in args.presets.split(",") if p]:
        truth = data_synth.preset(preset)
        s = data_synth.synthesize(truth, (wi, wo))
        for method in methods:
            t0 = time.perf_counter()
            e = heldout_error(s, method, args.holdout, truth=truth)
            f = {"de_mean": float("nan"), "de_p95": float("nan"), "n_cov": 0} if args.no_floor else \
                floor_error(s, truth, method, args.scene, args.size)
            print(f"| {preset} (Cornell geometry) | {method} | {e['rrms']:.3f} | {e['rrms_hl']:.3f} | {e['med']:.3f} |"
                  f" {e['med_hl']:.3f} | {f['de_mean']:.2f} | {f['de_p95']:.2f} | {f['n_cov']} |"
                  f" {time.perf_counter() - t0:.0f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
