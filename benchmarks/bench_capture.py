"""A spatially varying capture fitted texel by texel: time, memory, accuracy against the truth maps, and scipy.

    python benchmarks/bench_capture.py                                  # 1024 × 1024, 64 configurations, two specs
    python benchmarks/bench_capture.py --size 256 --specs lambert+ggx:fresnel --warm none
    python benchmarks/bench_capture.py --size 256 --specs lambert+ggx:fresnel --engines local,ray:1,ray:2
    python benchmarks/bench_capture.py --size 256 --specs lambert+ggx:fresnel --engines local,local:2

For each spec: ``data_synth.synthesize_capture`` writes a capture whose truth is of that spec (a dome of
8 lights × 8 views, 1 % noise, 2 % of the texels masked, seed 0); ``fitkit.fit_capture`` fits it in a
fresh Python process with an empty compilation cache (so the time includes JAX's start-up and every
compilation; the process's peak resident memory is its own ``ru_maxrss``). The recovered maps are
compared with the truth maps on the unmasked texels (the median relative error of each natural
parameter; absolute where the truth is 0; a polynomial lobe's Bernstein coefficients also in units of its
peak and against their standard errors in ``stderr.exr``). The baseline, in this process: the script a practitioner
writes for one texel — Lambert + Cook–Torrance (GGX, Schlick Fresnel) on the natural parameters, scipy's
``least_squares`` with MINPACK's ``lm`` and with ``trf`` (bounded), same samples, same (l2) loss — run on
``--peer`` texels drawn at random and scaled to the whole capture; the ratio is against the faster one.
``--engines`` runs the same fit on other engines (``ray:N``: a local Ray cluster of N CPUs started in the
child process; ``local:D``: the local engine with D CPU host devices, XLA's
``--xla_force_host_platform_device_count``, over which ``fit_batch`` spreads its chunks), each in its own fresh
process and empty cache; the peak memory is then the driver's.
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

import jax
import numpy as np
import scipy.optimize

jax.config.update("jax_enable_x64", True)  # float64 for the reference values
ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import data_synth  # noqa: E402
import fitkit  # noqa: E402
from bench_fit_batch_joint import _ct  # noqa: E402  the peer's Lambert + Cook–Torrance (GGX, height-correlated Smith)
from fitkit._capture.stage import stage_capture, tile_arrays  # noqa: E402
from fitkit.export import read_exr_table  # noqa: E402

_CHILD = """
import json, resource, sys, time
t = time.perf_counter()
import jax
jax.config.update("jax_enable_x64", True)
import fitkit
fitkit.enable_compilation_cache(sys.argv[4])
engine, workers = sys.argv[7], int(sys.argv[8])
if engine == "ray":
    from fitkit._capture.engines import start_ray
    start_ray(num_cpus=workers)
r = fitkit.fit_capture(sys.argv[1], sys.argv[2], sys.argv[3], warm=sys.argv[5], chunk_size=int(sys.argv[6]),
                       engine=engine)
print(json.dumps({"seconds": time.perf_counter() - t, "fit_seconds": r.seconds, "n_fitted": r.n_fitted,
                  "results": r.results, "median_rel_rmse": r.median_rel_rmse,
                  "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                  "cpu_seconds": sum(resource.getrusage(resource.RUSAGE_SELF)[:2])}))
"""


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


def accuracy(capture: pathlib.Path, outdir: pathlib.Path, spec: str) -> dict:
    """Median error of each recovered map (relative; absolute where the truth is 0), and the BRDF error."""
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
    stderr, _ = read_exr_table(outdir / "stderr.exr")
    out["stderr"] = {n: float(np.median(stderr[n][ok] / np.maximum(np.abs(params[n][ok]), 1e-12))) for n in params}
    # a polynomial lobe's Bernstein coefficients are in units of its peak (b_N = 1): their error in those units,
    # and against the fit's own standard error (what the capture can determine: ≈ 0.67 for Gaussian errors)
    out["bernstein"] = {}
    for n in params:
        if ".b" in n and n.rsplit(".b", 1)[1].isdigit() and not np.all(np.abs(truth[n][ok]) < 1e-12):
            e = np.abs(params[n][ok].astype(np.float64) - truth[n][ok])
            s = stderr[n][ok].astype(np.float64)
            live = s > 0
            if not live.any() or not np.any(e > 0):  # b_N = 1 exactly: fixed by the normalisation
                continue
            out["bernstein"][n] = (float(np.median(e)), float(np.median(s)), float(np.median(e[live] / s[live])))
    out["condition"] = float(np.median(fit["condition_number"][ok]))
    out["brdf"] = brdf_error(spec, np.stack([truth[n][ok] for n in params], -1),
                             np.stack([p[ok] for p in params.values()], -1), capture)
    return out


def brdf_error(spec, truth, fitted, capture, n_texels=20000, n_dirs=256):
    """Median over texels of ‖f_fit − f_true‖ / ‖f_true‖ (noise-free truth) at the capture's configurations and
    at ``n_dirs`` random direction pairs it did not measure: the error of the maps as a material, which the
    coefficient maps alone do not show (a polynomial lobe's Bernstein coefficients are poorly conditioned:
    different coefficients draw the same lobe within the noise)."""
    import jax.numpy as jnp

    from data_synth._capture import _model, _spec_kind

    _, mspec, kind = _spec_kind(spec)
    degree = mspec.terms[1].degree or 0
    masking = mspec.terms[1].masking_name or "smith"
    rng = np.random.default_rng(1)
    pick = rng.choice(truth.shape[0], size=min(n_texels, truth.shape[0]), replace=False)
    S = truth.shape[1] - 6
    c = fitkit.io.read_capture(capture)
    wi_c = np.array([im.wi for im in c.images])
    wo_c = np.array([im.wo for im in c.images])

    def hemisphere(n):
        v = rng.normal(size=(n, 3))
        v[:, 2] = np.abs(v[:, 2]) + 0.05
        return v / np.linalg.norm(v, axis=1, keepdims=True)

    sets = {"at the capture's configurations": (wi_c, wo_c), "at random held-out directions": (hemisphere(n_dirs),
                                                                                                hemisphere(n_dirs))}
    out = {}
    for label, (wi, wo) in sets.items():
        def one(nat):
            nat = nat.astype(jnp.float64)
            return _model(kind, degree, masking, nat[:S], nat[S:].reshape(2, 3))(wi, wo)

        ev = jax.jit(jax.vmap(one))
        ft, ff = np.asarray(ev(truth[pick])), np.asarray(ev(fitted[pick]))
        err = np.linalg.norm((ff - ft).reshape(len(pick), -1), axis=1) / np.linalg.norm(ft.reshape(len(pick), -1), axis=1)
        out[label] = float(np.median(err))
    return out


def peer(capture: pathlib.Path, outdir: pathlib.Path, n: int, rng) -> dict:
    """Seconds per texel of the scipy script on ``n`` random unmasked texels (read from the fit's own stage)."""
    c = fitkit.io.read_capture(capture)
    stage = stage_capture(c, outdir / "stage", create=False)
    ys, xs = np.nonzero(np.asarray(stage.mask))
    pick = rng.choice(ys.size, size=min(n, ys.size), replace=False)
    texels = []
    for i in pick:
        _, wi, wo, v, w = tile_arrays(stage, c, ys[i], ys[i] + 1, xs[i], xs[i] + 1)
        texels.append((wi[0], wo[0], v[0], w[0]))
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
    ap.add_argument("--engines", default="local",
                    help="comma-separated: local, local:D (D CPU host devices), ray:N (a local Ray cluster of N "
                         "CPUs): each fits the capture")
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
        runs = {}
        for engine in args.engines.split(","):
            name, _, workers = engine.partition(":")
            outdir = root / f"maps-{tag}-{engine.replace(':', '')}"
            with tempfile.TemporaryDirectory() as cache:
                env = {k: v for k, v in os.environ.items() if k != "FITKIT_NO_CACHE"}  # the child's own empty cache
                if name == "local" and workers:
                    env["XLA_FLAGS"] = f"{env.get('XLA_FLAGS', '')} --xla_force_host_platform_device_count={workers}"
                run = subprocess.run([sys.executable, "-c", _CHILD, str(capture), spec, str(outdir), cache, args.warm,
                                      str(args.chunk), name, workers or "1"], capture_output=True, text=True, env=env,
                                     cwd=ROOT)
            if run.returncode:
                print(run.stderr[-3000:])
                raise SystemExit(f"{spec}: fit_capture ({engine}) failed")
            runs[engine] = (json.loads(run.stdout.strip().splitlines()[-1]), outdir)
        r, outdir = next(iter(runs.values()))
        acc = accuracy(capture, outdir, spec)
        brdf, stderr, condition = acc.pop("brdf"), acc.pop("stderr"), acc.pop("condition")
        bernstein = acc.pop("bernstein")
        base = peer(capture, outdir, args.peer, np.random.default_rng(0))
        fastest = min(base, key=base.get)
        per_texel = r["seconds"] / r["n_fitted"]
        print(f"\n{spec}: synthesized in {synth_s:.1f} s")
        print(f"  fitkit fit_capture, fresh process, empty cache: {r['seconds']:.1f} s wall "
              f"({r['fit_seconds']:.1f} s inside fit_capture), {r['n_fitted']} texels, "
              f"{r['n_fitted'] / r['seconds']:.0f} texels/s, peak RSS {r['peak_rss_mb']:.0f} MB, "
              f"{r['cpu_seconds'] / r['seconds']:.2f} cores busy on average; results {r['results']}; "
              f"median rel-RMSE {r['median_rel_rmse']:.4f}")
        print("  recovered maps, median error on the converged texels: " +
              ", ".join(f"{k} {v:.4f}{'' if kind == 'rel' else ' (abs)'}" for k, (v, kind) in acc.items()))
        print("  stderr.exr, median standard error / value: " + ", ".join(f"{k} {v:.4f}" for k, v in stderr.items()) +
              f"; fit.exr condition number, median {condition:.3g}")
        if bernstein:
            print("  Bernstein coefficients in units of the lobe's peak (b_N = 1), median |error|, median standard "
                  "error, median |error| / standard error: " +
                  ", ".join(f"{k} {e:.4f} / {sd:.4f} / {z:.2f}" for k, (e, sd, z) in bernstein.items()))
        print("  the maps as a material, median relative BRDF error against the noise-free truth: " +
              ", ".join(f"{v:.4f} {k}" for k, v in brdf.items()))
        print(f"  scipy least_squares per texel ({args.peer} texels, Lambert + Cook–Torrance): " +
              ", ".join(f"{m} {s * 1e3:.2f} ms" for m, s in base.items()) +
              f" -> {base[fastest] * r['n_fitted'] / 60:.1f} min for the capture")
        print(f"  ratio: fastest scipy ({fastest}) / fitkit = {base[fastest] / per_texel:.1f}x per texel "
              "(fitkit's start-up and compilation included)")
        if len(runs) > 1:
            print("  engines: " + "; ".join(f"{e}: {x['seconds']:.1f} s, {x['n_fitted'] / x['seconds']:.0f} texels/s, "
                                            f"peak RSS {x['peak_rss_mb']:.0f} MB (driver)" for e, (x, _) in runs.items()))


if __name__ == "__main__":
    main()
