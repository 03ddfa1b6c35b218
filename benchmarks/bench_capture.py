"""A spatially varying capture fitted texel by texel: time, memory, accuracy against the truth maps, and scipy.

    python benchmarks/bench_capture.py                                  # 1024 × 1024, 64 configurations, two specs
    python benchmarks/bench_capture.py --size 256 --specs lambert+ggx:fresnel --warm none

For each spec: ``data_synth.synthesize_capture`` writes a capture whose truth is of that spec (a dome of
8 lights × 8 views, 1 % noise, 2 % of the texels masked, seed 0); ``fitkit.fit_capture`` fits it in a
fresh Python process with an empty compilation cache (so the time includes JAX's start-up and every
compilation; the process's peak resident memory is its own ``ru_maxrss``). The recovered maps are
compared with the truth maps on the unmasked texels (the median relative error of each natural
parameter; absolute where the truth is 0). The baseline, in this process: the script a practitioner
writes for one texel — Lambert + Cook–Torrance (GGX, Schlick Fresnel) on the natural parameters, scipy's
``least_squares`` with MINPACK's ``lm`` and with ``trf`` (bounded), same samples, same (l2) loss — run on
``--peer`` texels drawn at random and scaled to the whole capture; the ratio is against the faster one.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import pathlib
import subprocess
import sys
import tempfile
import time

import numpy as np
import scipy.optimize

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import data_synth  # noqa: E402
import fitkit  # noqa: E402
from fitkit.export import read_exr_table  # noqa: E402

_CHILD = """
import json, resource, sys, time
t = time.perf_counter()
import jax
jax.config.update("jax_enable_x64", True)
import fitkit
fitkit.enable_compilation_cache(sys.argv[4])
r = fitkit.fit_capture(sys.argv[1], sys.argv[2], sys.argv[3], warm=sys.argv[5], chunk_size=int(sys.argv[6]))
print(json.dumps({"seconds": time.perf_counter() - t, "fit_seconds": r.seconds, "n_fitted": r.n_fitted,
                  "results": r.results, "median_rel_rmse": r.median_rel_rmse,
                  "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def _ct(wi, wo, kd, ks, a, f0):
    """Lambert + Cook–Torrance with GGX, separable Smith and Schlick Fresnel (the peer's own model)."""
    h = wi + wo
    h = h / np.linalg.norm(h, axis=-1, keepdims=True)
    ci, co, u = wi[:, 2], wo[:, 2], h[:, 2]
    vh = np.clip(np.sum(wi * h, -1), 0, 1)
    a2 = a * a
    D = a2 / (math.pi * (u * u * (a2 - 1) + 1) ** 2)

    def g1(c):
        return 2 * c / (c + np.sqrt(a2 + (1 - a2) * c * c))

    F = f0 + (1 - f0) * (1 - vh) ** 5
    return kd[None] / math.pi + ks[None] * (D * g1(ci) * g1(co) * F / (4 * ci * co))[:, None]


def scipy_texel(wi, wo, y, w, method):
    keep = w > 0
    wi, wo, y = wi[keep], wo[keep], y[keep]
    p0 = np.r_[np.maximum(math.pi * np.percentile(y, 10, 0), 1e-4), [0.5] * 3, 0.2, 0.05]

    def resid(p):
        return (_ct(wi, wo, p[0:3], p[3:6], p[6], p[7]) - y).ravel()

    if method == "lm":
        return scipy.optimize.least_squares(resid, p0, method="lm").x
    return scipy.optimize.least_squares(resid, p0, method="trf", x_scale="jac",
                                        bounds=(np.r_[[0.0] * 6, 1e-3, 0.0], np.r_[[np.inf] * 6, 2.0, 1.0])).x


def accuracy(capture: pathlib.Path, outdir: pathlib.Path) -> dict:
    truth, _ = read_exr_table(capture.parent / "truth.exr")
    params, _ = read_exr_table(outdir / "params.exr")
    fit, _ = read_exr_table(outdir / "fit.exr")
    ok = fit["result"] == 0
    out = {}
    for name, p in params.items():
        t = truth[name][ok].astype(np.float64)
        e = np.abs(p[ok].astype(np.float64) - t)
        zero = np.abs(t) < 1e-12
        out[name] = (float(np.median(e[zero])), "abs") if zero.all() else (float(np.median(e[~zero] / np.abs(t[~zero]))), "rel")
    return out


def peer(capture: pathlib.Path, n: int, rng) -> dict:
    c = fitkit.io.read_capture(capture)
    from fitkit._capture.stage import stage_capture, tile_arrays

    with tempfile.TemporaryDirectory() as tmp:
        stage = stage_capture(c, tmp)
        mask = np.asarray(stage.mask)
        ys, xs = np.nonzero(mask)
        pick = rng.choice(ys.size, size=min(n, ys.size), replace=False)
        texels = []
        for i in pick:
            _, wi, wo, v, w = tile_arrays(stage, c, ys[i], ys[i] + 1, xs[i], xs[i] + 1)
            texels.append((wi[0], wo[0], v[0], w[0]))
        del stage
    out = {}
    for method in ("lm", "trf"):
        t = time.perf_counter()
        for wi, wo, v, w in texels:
            scipy_texel(wi, wo, v, w, method)
        out[method] = (time.perf_counter() - t) / len(texels)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=1024)
    ap.add_argument("--rig", default="dome:lights=8,views=8")
    ap.add_argument("--specs", default="lambert+ggx:fresnel,lambert+poly4")
    ap.add_argument("--warm", default="coarse", choices=("coarse", "none"))
    ap.add_argument("--chunk", type=int, default=256)
    ap.add_argument("--peer", type=int, default=200, help="texels fitted by the scipy baseline")
    ap.add_argument("--keep", default=None, help="folder to keep the captures and maps in")
    args = ap.parse_args()
    root = pathlib.Path(args.keep or tempfile.mkdtemp(prefix="bench-capture-"))
    root.mkdir(parents=True, exist_ok=True)
    print(f"{args.size}×{args.size} capture, rig {args.rig}, warm={args.warm}, chunk {args.chunk}; files in {root}")
    for spec in args.specs.split(","):
        tag = spec.replace("+", "_").replace(":", "-")
        t = time.perf_counter()
        capture = data_synth.synthesize_capture(root / f"capture-{tag}", width=args.size, height=args.size, spec=spec,
                                                rig=args.rig, noise=0.01, masked=0.02, seed=0)
        synth_s = time.perf_counter() - t
        outdir = root / f"maps-{tag}"
        with tempfile.TemporaryDirectory() as cache:
            env = {**os.environ, "FITKIT_NO_CACHE": "0"}
            run = subprocess.run([sys.executable, "-c", _CHILD, str(capture), spec, str(outdir), cache, args.warm,
                                  str(args.chunk)], capture_output=True, text=True, env=env, cwd=ROOT)
        if run.returncode:
            print(run.stderr[-3000:])
            raise SystemExit(f"{spec}: fit_capture failed")
        r = json.loads(run.stdout.strip().splitlines()[-1])
        acc = accuracy(capture, outdir)
        base = peer(capture, args.peer, np.random.default_rng(0))
        fastest = min(base, key=base.get)
        per_texel = r["seconds"] / r["n_fitted"]
        print(f"\n{spec}: synthesized in {synth_s:.1f} s")
        print(f"  fitkit fit_capture, fresh process, empty cache: {r['seconds']:.1f} s wall "
              f"({r['fit_seconds']:.1f} s inside fit_capture), {r['n_fitted']} texels, "
              f"{r['n_fitted'] / r['seconds']:.0f} texels/s, peak RSS {r['peak_rss_mb']:.0f} MB; results {r['results']}; "
              f"median rel-RMSE {r['median_rel_rmse']:.4f}")
        print("  recovered maps, median error on the converged texels: " +
              ", ".join(f"{k} {v:.4f}{'' if kind == 'rel' else ' (abs)'}" for k, (v, kind) in acc.items()))
        print(f"  scipy least_squares per texel ({args.peer} texels, Lambert + Cook–Torrance): " +
              ", ".join(f"{m} {s * 1e3:.2f} ms" for m, s in base.items()) +
              f" -> {base[fastest] * r['n_fitted'] / 60:.1f} min for the capture")
        print(f"  ratio: fastest scipy ({fastest}) / fitkit = {base[fastest] / per_texel:.1f}x per texel "
              "(fitkit's start-up and compilation included)")


if __name__ == "__main__":
    main()
