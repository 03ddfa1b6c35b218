"""fit_batch vs a loop of scipy.optimize.least_squares on the same problems, same process.

    python benchmarks/bench_fit_batch.py            # B = 1000 materials × N = 2000 samples
    python benchmarks/bench_fit_batch.py --B 64 --N 500

Lambert + normalized Blinn–Phong, RGB, 1% noise. The scipy peer fits the natural
parameters (ρ_d per channel, k_s per channel, log n) with ``method="trf"`` and a
finite-difference-free analytic Jacobian is NOT given (the hand-written-script
baseline). Prints per-material time ratio (median over chunks), final losses ½Σr² of
both (wall and CPU time: the CPU is shared), for each solver of ``--solvers``,
and a single 10⁵-sample fit: time to first result (with compilation) and warm.
The persistent compilation cache is enabled (``fitkit.enable_compilation_cache``), so
a second run skips compilation.
"""

import argparse
import math
import time

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402
import scipy.optimize  # noqa: E402

import fitkit  # noqa: E402


def problems(rng, B, N):
    ti = np.radians(rng.choice([10, 20, 30, 40, 50, 60, 70], (B, N)))
    wi = np.stack([np.sin(ti), np.zeros_like(ti), np.cos(ti)], -1)
    ct = rng.uniform(0.05, 1, (B, N))
    po = rng.uniform(0, 2 * np.pi, (B, N))
    # half the outgoing directions near the mirror direction
    near = rng.uniform(size=(B, N)) < 0.5
    th = np.where(near, np.arccos(ct) * 0.3, np.arccos(ct))
    wo = np.stack([np.sin(th) * np.cos(po), np.sin(th) * np.sin(po), np.cos(th)], -1)
    mirror = np.stack([-wi[..., 0], wi[..., 1], wi[..., 2]], -1)
    wo = np.where(near[..., None], mirror * 0.8 + wo * 0.2, wo)
    wo /= np.linalg.norm(wo, axis=-1, keepdims=True)
    wo[..., 2] = np.maximum(wo[..., 2], 0.05)
    wo /= np.linalg.norm(wo, axis=-1, keepdims=True)
    n = np.exp(rng.uniform(np.log(10), np.log(500), B))
    rho = rng.uniform(0.05, 0.7, (B, 3))
    ks = rng.uniform(0.02, 0.2, (B, 3))
    h = wi + wo
    h /= np.linalg.norm(h, axis=-1, keepdims=True)
    a = 8 * math.pi * (n + 2 ** (-n / 2)) / ((n + 2) * (n + 4))
    v = rho[:, None] / math.pi + (ks / a[:, None])[:, None] * (h[..., 2:3] ** n[:, None, None])
    v *= 1 + 0.01 * rng.standard_normal(v.shape)
    return wi, wo, v


def scipy_fit(wi, wo, v):
    h = wi + wo
    h /= np.linalg.norm(h, axis=-1, keepdims=True)
    u = h[:, 2]

    def model(p):
        rho, ks, n = p[:3], p[3:6], math.exp(p[6])
        a = 8 * math.pi * (n + 2 ** (-n / 2)) / ((n + 2) * (n + 4))
        return rho[None] / math.pi + (ks / a)[None] * (u[:, None] ** n)

    res = scipy.optimize.least_squares(lambda p: (model(p) - v).ravel(), np.r_[[0.3] * 3, [0.1] * 3, math.log(50)],
                                       bounds=(np.r_[[0] * 6, math.log(0.1)], np.r_[[1] * 6, math.log(1e5)]))
    return res.cost


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--B", type=int, default=1000)
    ap.add_argument("--N", type=int, default=2000)
    ap.add_argument("--chunk", type=int, default=20)
    ap.add_argument("--scipy-count", type=int, default=None, help="materials for the scipy loop (default: all)")
    ap.add_argument("--single-N", type=int, default=100_000)
    ap.add_argument("--solvers", nargs="+", default=["levenberg_marquardt", "dogleg"])
    args = ap.parse_args()
    print("compilation cache:", fitkit.enable_compilation_cache())
    rng = np.random.default_rng(0)
    wi, wo, v = problems(rng, args.B, args.N)
    batch = fitkit.Samples.stack([fitkit.Samples(wi[0], wo[0], v[0])])
    object.__setattr__(batch, "wi", wi)
    object.__setattr__(batch, "wo", wo)
    object.__setattr__(batch, "values", v)
    object.__setattr__(batch, "weights", np.ones(v.shape[:2]))
    count = args.scipy_count or args.B
    t, c = time.perf_counter(), time.process_time()
    costs = np.array([scipy_fit(wi[i], wo[i], v[i]) for i in range(count)])
    t_scipy, c_scipy = (time.perf_counter() - t) / count, (time.process_time() - c) / count
    print(f"scipy least_squares: {t_scipy * 1e3:.2f} ms/material wall, {c_scipy * 1e3:.2f} ms CPU (over {count})")
    for solver in args.solvers:
        t = time.perf_counter()
        res = fitkit.fit_batch("lambert+blinn", batch, chunk_size=args.chunk, solver=solver)
        t_first = time.perf_counter() - t
        t, c = time.perf_counter(), time.process_time()
        res = fitkit.fit_batch("lambert+blinn", batch, chunk_size=args.chunk, solver=solver)
        t_batch, c_batch = time.perf_counter() - t, time.process_time() - c
        per, cper = t_batch / args.B, c_batch / args.B
        print(f"[{solver}] B={args.B} N={args.N} chunk={args.chunk}: fit_batch {t_batch:.2f} s warm ({t_first:.2f} s "
              f"first, with compile), {per * 1e3:.2f} ms/material wall, {cper * 1e3:.2f} ms CPU; "
              f"ratio scipy/fitkit = {t_scipy / per:.1f}x wall, {c_scipy / cper:.1f}x CPU; "
              f"iterations median {np.median(res.iterations):.0f}, max {res.iterations.max()}")
        lk, ls = res.loss[:count], costs
        print(f"[{solver}] converged {int(res.converged.sum())}/{args.B}; median loss fitkit {np.median(lk):.4g}, "
              f"scipy {np.median(ls):.4g}; median ratio fitkit/scipy {np.median(lk / ls):.4f}; "
              f"fitkit ≤ scipy·(1+1e-6) on {np.mean(lk <= ls * (1 + 1e-6)) * 100:.0f}%", flush=True)
    wi1, wo1, v1 = problems(np.random.default_rng(1), 1, args.single_N)
    s = fitkit.Samples(wi1[0], wo1[0], v1[0])
    t = time.perf_counter()
    r = fitkit.fit("lambert+blinn", s)
    t1 = time.perf_counter() - t
    t = time.perf_counter()
    r = fitkit.fit("lambert+blinn", s)
    t2 = time.perf_counter() - t
    print(f"single fit N={args.single_N}: first {t1:.2f} s (incl. compile / cache load), warm {t2:.3f} s; {r}")


if __name__ == "__main__":
    main()
