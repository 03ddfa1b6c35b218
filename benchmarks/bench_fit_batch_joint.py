"""The joint path in batches: fit_batch("lambert+ggx:fresnel") against a loop of scipy Cook–Torrance fits.

    python benchmarks/bench_fit_batch_joint.py                  # B = 100 materials × N = 1500 samples, RGB
    python benchmarks/bench_fit_batch_joint.py --B 20 --spec lambert+ndfpoly4:fresnel

The truths: Lambert + GGX(α) · Schlick(F0) with height-correlated Smith masking, α log-uniform in
[0.05, 0.5], F0 in [0.02, 0.9], diffuse albedo 0.02–0.6 per channel; 1500 directions, half within 3α
of the mirror direction, 2 % multiplicative noise. The loss is the cosine-weighted L2 of
``fitkit fit --loss cosine``. The scipy peer is the script a practitioner writes
(benchmarks/latency_scipy_fit.py): the same Lambert + Cook–Torrance model on the natural
parameters (kd, ks per channel, α, f0), ``least_squares`` with finite differences, from the same
data-driven start (kd from the 10th percentile, α 0.1, f0 0.05), once with ``method="trf"`` and
box bounds and once with MINPACK's ``method="lm"`` (unbounded); the faster one is the baseline.
Compilation of the fitkit programs is excluded from the ratio and reported beside it (a first
call on a batch of the same chunk shape). The accuracy of each side is the relative RMSE of the
fitted model against the data, computed the same way in NumPy for both.
"""

from __future__ import annotations

import argparse
import math
import time

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402
import scipy.optimize  # noqa: E402

import fitkit  # noqa: E402


def _ct(wi, wo, kd, ks, a, f0):
    h = wi + wo
    h = h / np.linalg.norm(h, axis=-1, keepdims=True)
    ci, co, u = wi[:, 2], wo[:, 2], h[:, 2]
    vh = np.clip(np.sum(wi * h, -1), 0, 1)
    a2 = a * a
    D = a2 / (math.pi * (u * u * (a2 - 1) + 1) ** 2)

    def lam(c):
        return 0.5 * (np.sqrt(1 + a2 * (1 - c * c) / (c * c)) - 1)

    G = 1 / (1 + lam(ci) + lam(co))
    F = f0 + (1 - f0) * (1 - vh) ** 5
    return kd[None] / math.pi + ks[None] * (D * G * F / (4 * ci * co))[:, None]


def problems(rng, B, N):
    out = []
    for _ in range(B):
        a = math.exp(rng.uniform(math.log(0.05), math.log(0.5)))
        f0 = rng.uniform(0.02, 0.9)
        kd = rng.uniform(0.02, 0.6, 3)
        ks = rng.uniform(0.3, 1.0) * np.ones(3)
        ti = np.arccos(rng.uniform(0.15, 1.0, N))
        pi = rng.uniform(0, 2 * np.pi, N)
        wi = np.stack([np.sin(ti) * np.cos(pi), np.sin(ti) * np.sin(pi), np.cos(ti)], -1)
        # half the outgoing directions within ≈ 3α of the mirror direction, the rest uniform
        mirror = np.stack([-wi[:, 0], -wi[:, 1], wi[:, 2]], -1)
        jitter = rng.normal(size=(N, 3)) * (1.5 * a)
        near = mirror + jitter
        far = rng.normal(size=(N, 3))
        far[:, 2] = np.abs(far[:, 2])
        wo = np.where((np.arange(N) % 2 == 0)[:, None], near, far)
        wo[:, 2] = np.maximum(wo[:, 2], 0.05 * np.linalg.norm(wo, axis=1))
        wo /= np.linalg.norm(wo, axis=1, keepdims=True)
        y = _ct(wi, wo, kd, ks, a, f0)
        y = y * (1 + 0.02 * rng.standard_normal(y.shape))
        out.append((wi, wo, y))
    return out


def rel_rmse(f, y, ci):
    return math.sqrt(np.sum(ci[:, None] ** 2 * (f - y) ** 2) / np.sum(ci[:, None] ** 2 * y**2))


def scipy_fit(wi, wo, y, method):
    ci = wi[:, 2]
    p0 = np.r_[np.maximum(math.pi * np.percentile(y, 10, 0), 1e-4), [0.5] * 3, 0.1, 0.05]

    def resid(p):
        return ((_ct(wi, wo, p[0:3], p[3:6], p[6], p[7]) - y) * ci[:, None]).ravel()

    if method == "lm":
        res = scipy.optimize.least_squares(resid, p0, method="lm")
    else:
        res = scipy.optimize.least_squares(resid, p0, method="trf", x_scale="jac",
                                           bounds=(np.r_[[0.0] * 6, 1e-3, 0.0], np.r_[[np.inf] * 6, 2.0, 1.0]))
    p = res.x
    return rel_rmse(_ct(wi, wo, p[0:3], p[3:6], p[6], p[7]), y, ci)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--B", type=int, default=100)
    ap.add_argument("--N", type=int, default=1500)
    ap.add_argument("--chunk", type=int, default=20)
    ap.add_argument("--spec", default="lambert+ggx:fresnel")
    args = ap.parse_args()
    print("compilation cache:", fitkit.enable_compilation_cache())
    data = problems(np.random.default_rng(0), args.B, args.N)
    samples = [fitkit.Samples(wi, wo, y) for wi, wo, y in data]

    # the same call once before the timed one: every program it needs (the free chunk, the strict chunk of
    # fit_batch's power_of_two_chunk for this batch) compiled or loaded from the cache
    t = time.perf_counter()
    fitkit.fit_batch(args.spec, samples, chunk_size=args.chunk, loss="cosine")
    compile_s = time.perf_counter() - t
    print(f"fitkit first call on the {args.B} materials (compile or cache load + run): {compile_s:.2f} s", flush=True)

    base = {}
    for method in ("trf", "lm"):
        t = time.perf_counter()
        errs = [scipy_fit(wi, wo, y, method) for wi, wo, y in data]
        base[method] = (time.perf_counter() - t, np.asarray(errs))
        print(f"scipy {method}: {base[method][0]:.2f} s ({base[method][0] / args.B * 1e3:.1f} ms/material); "
              f"rel-RMSE median {np.median(errs):.4f}, 90th percentile {np.percentile(errs, 90):.4f}", flush=True)

    t = time.perf_counter()
    res = fitkit.fit_batch(args.spec, samples, chunk_size=args.chunk, loss="cosine")
    fit_s = time.perf_counter() - t
    errs = np.asarray([rel_rmse(np.asarray(res.model(i)(wi, wo)), y, wi[:, 2]) for i, (wi, wo, y) in enumerate(data)])
    ok = int(np.sum(np.asarray(res.result) == 0))
    fastest = min(base, key=lambda m: base[m][0])
    print(f"fitkit fit_batch({args.spec!r}, cosine): {fit_s:.2f} s ({fit_s / args.B * 1e3:.1f} ms/material), "
          f"compilation excluded ({compile_s:.1f} s reported above); converged {ok}/{args.B}; rel-RMSE median "
          f"{np.median(errs):.4f}, 90th percentile {np.percentile(errs, 90):.4f}; "
          f"strict phase on {int(np.sum(np.asarray(res.constraint_active)))}")
    print(f"ratio: fastest scipy ({fastest}) / fitkit = {base[fastest][0] / fit_s:.1f}x; "
          f"fitkit rel-RMSE ≤ scipy's (+1e-4) on {np.mean(errs <= np.minimum(*(base[m][1] for m in base)) + 1e-4) * 100:.0f}%"
          " of the materials")


if __name__ == "__main__":
    main()
