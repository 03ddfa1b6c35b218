"""fit_batch vs a loop of scipy.optimize.least_squares on the same problems, same process.

    python benchmarks/bench_fit_batch.py            # B = 1000 materials × N = 2000 samples
    python benchmarks/bench_fit_batch.py --B 64 --N 500

Lambert + normalized Blinn–Phong, RGB (``--channels 3``) or one channel (``--channels 1``), 1% noise.
Two scipy peers fit the natural parameters (ρ_d per channel, k_s per channel, log n) with the
Jacobian by finite differences (the hand-written-script baselines): ``method="trf"`` with box
bounds, and MINPACK's Levenberg–Marquardt ``method="lm"`` (unbounded: the same parameters, which
stay positive on these data). Every ratio is against the faster of the two in the same round. The
materials are processed in interleaved rounds (``--round``, default 250): each round fits
the same materials with scipy and then with each fitkit configuration, so the machine's load
(shared, noisy) is nearly the same on both sides of each round's ratio; the summary is
the median ratio over rounds, wall and CPU time, and the final losses ½Σr² of both.
The first fit_batch call after a long stretch of scipy pays a fixed 20–60 ms (measured:
100 materials 115–145 ms right after scipy, 84–91 ms when repeated; CPU time too, so
caches and XLA's thread pool rather than load): rounds of 250 keep that at a few percent
of a round, as in a pipeline where batches run back to back (``--round 100`` shows it).
After the rounds, where a material's time goes (per configuration, one chunk of the first materials, best of
20 calls each): the free phase's program, the diagnostics program on its solution, and the whole
``fit_batch`` call; the rest of the call (padding, stacking, the host copies, the result) is the difference.
Then a single 10⁵-sample fit: time to first result (with compilation) and warm.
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
# private on purpose: the split of a fit_batch call into its two compiled programs
from fitkit._fit import _batch as _fit_batch_programs  # noqa: E402
from fitkit._fit import _fit as _fit_programs  # noqa: E402
from fitkit._fit._core import diagnostic_options  # noqa: E402
from fitkit._fit._programs import pad_samples  # noqa: E402
from fitkit._spec import parse_spec  # noqa: E402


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


def scipy_fit(wi, wo, v, method="trf"):
    h = wi + wo
    h /= np.linalg.norm(h, axis=-1, keepdims=True)
    u = h[:, 2]
    C = v.shape[-1]

    def model(p):
        rho, ks, n = p[:C], p[C:2 * C], math.exp(p[2 * C])
        a = 8 * math.pi * (n + 2 ** (-n / 2)) / ((n + 2) * (n + 4))
        return rho[None] / math.pi + (ks / a)[None] * (u[:, None] ** n)

    p0 = np.r_[[0.3] * C, [0.1] * C, math.log(50)]
    if method == "lm":
        res = scipy.optimize.least_squares(lambda p: (model(p) - v).ravel(), p0, method="lm")
    else:
        res = scipy.optimize.least_squares(lambda p: (model(p) - v).ravel(), p0, method="trf",
                                           bounds=(np.r_[[0] * 2 * C, math.log(0.1)], np.r_[[1] * 2 * C, math.log(1e5)]))
    return res.cost


def _batch(wi, wo, v):
    batch = fitkit.Samples.stack([fitkit.Samples(wi[0], wo[0], v[0])])
    object.__setattr__(batch, "wi", wi)
    object.__setattr__(batch, "wo", wo)
    object.__setattr__(batch, "values", v)
    object.__setattr__(batch, "weights", np.ones(v.shape[:2]))
    return batch


def _best(f, repeat=20):
    f()
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        f()
        times.append(time.perf_counter() - t)
    return min(times)


def split(batch, chunk, solver, scales):
    """(free phase, diagnostics, whole fit_batch) seconds per material on one chunk of ``batch``."""
    spec = parse_spec("lambert+blinn")
    opts = _fit_programs.free_options(fitkit.FitOptions(solver=solver, scales=scales))
    arrays = pad_samples(np.asarray(batch.wi), np.asarray(batch.wo), np.asarray(batch.values),
                         np.asarray(batch.weights))
    free = _fit_batch_programs._free_vmapped
    sol = free(spec, opts, *arrays)
    t_free = _best(lambda: jax.block_until_ready(free(spec, opts, *arrays)))
    extra = (sol["raw"], sol["loss"], sol["code"], sol["steps"], sol["scale"])
    t_diag = _best(lambda: jax.block_until_ready(
        _fit_programs.DIAGNOSE_VMAPPED(spec, diagnostic_options(opts), *arrays, *extra)))
    t_all = _best(lambda: fitkit.fit_batch("lambert+blinn", batch, chunk_size=chunk, solver=solver, scales=scales))
    n = batch.values.shape[0]
    return t_free / n, t_diag / n, t_all / n


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--B", type=int, default=1000)
    ap.add_argument("--N", type=int, default=2000)
    ap.add_argument("--chunk", type=int, default=20)
    ap.add_argument("--round", type=int, default=250, help="materials per interleaved round")
    ap.add_argument("--single-N", type=int, default=100_000)
    ap.add_argument("--solvers", nargs="+", default=["levenberg_marquardt"])
    ap.add_argument("--scales", nargs="+", default=["projected", "joint"])
    ap.add_argument("--channels", type=int, choices=(1, 3), default=3)
    args = ap.parse_args()
    print("compilation cache:", fitkit.enable_compilation_cache())
    rng = np.random.default_rng(0)
    wi, wo, v = problems(rng, args.B, args.N)
    v = v[..., : args.channels]
    configs = [(solver, scales) for solver in args.solvers for scales in args.scales]
    # compile every configuration once, outside the timed rounds
    warm = _batch(wi[: args.chunk], wo[: args.chunk], v[: args.chunk])
    for solver, scales in configs:
        t = time.perf_counter()
        fitkit.fit_batch("lambert+blinn", warm, chunk_size=args.chunk, solver=solver, scales=scales)
        print(f"[{solver}, {scales}] first call (compile or cache load): {time.perf_counter() - t:.2f} s")
    # Interleaved rounds: each round fits the same materials with scipy and with every fitkit
    # configuration back to back, so a change of machine load hits both sides of a ratio.
    ratios = {c: [] for c in configs}
    cpu_ratios = {c: [] for c in configs}
    per = {c: [] for c in configs}
    losses = {c: [] for c in configs}
    iters = {c: [] for c in configs}
    codes = {c: [] for c in configs}
    costs, t_sc, t_method = [], [], {"trf": [], "lm": []}
    cost_method = {"trf": [], "lm": []}
    for start in range(0, args.B, args.round):
        sl = slice(start, min(start + args.round, args.B))
        n = sl.stop - sl.start
        best = None
        for method in ("trf", "lm"):
            t, c = time.perf_counter(), time.process_time()
            cm = [scipy_fit(wi[i], wo[i], v[i], method) for i in range(sl.start, sl.stop)]
            tm, cpu = (time.perf_counter() - t) / n, (time.process_time() - c) / n
            t_method[method].append(tm)
            cost_method[method] += cm
            if best is None or tm < best[0]:
                best = (tm, cpu, cm)
        ts, cs = best[0], best[1]
        costs += list(np.minimum(*(np.asarray(cost_method[m][-n:]) for m in ("trf", "lm"))))
        t_sc.append(ts)
        batch = _batch(wi[sl], wo[sl], v[sl])
        for cfg in configs:
            t, c = time.perf_counter(), time.process_time()
            res = fitkit.fit_batch("lambert+blinn", batch, chunk_size=args.chunk, solver=cfg[0], scales=cfg[1])
            tf, cf = (time.perf_counter() - t) / n, (time.process_time() - c) / n
            ratios[cfg].append(ts / tf)
            cpu_ratios[cfg].append(cs / cf)
            per[cfg].append(tf)
            losses[cfg].append(res.loss)
            iters[cfg].append(res.iterations)
            codes[cfg].append(res.result)
        print(f"round {start // args.round}: scipy trf {t_method['trf'][-1] * 1e3:.2f}, lm {t_method['lm'][-1] * 1e3:.2f} "
              f"ms/material (fastest {ts * 1e3:.2f}); " + "; ".join(
            f"{cfg[0]}/{cfg[1]} {per[cfg][-1] * 1e3:.2f} ms ({ratios[cfg][-1]:.1f}x)" for cfg in configs), flush=True)
    costs = np.asarray(costs)
    for method in ("trf", "lm"):
        cm = np.asarray(cost_method[method])
        print(f"scipy least_squares ({method}, finite differences, C={args.channels}): median "
              f"{np.median(t_method[method]) * 1e3:.2f} ms/material wall; median loss {np.median(cm):.4g}")
    print(f"baseline per round = the faster scipy method: median {np.median(t_sc) * 1e3:.2f} ms/material; "
          "its loss = the lower of the two per material")
    for cfg in configs:
        lk = np.concatenate(losses[cfg])
        it = np.concatenate(iters[cfg])
        ok = np.concatenate(codes[cfg]) == 0
        print(f"[{cfg[0]}, scales={cfg[1]}] B={args.B} N={args.N} chunk={args.chunk}: median "
              f"{np.median(per[cfg]) * 1e3:.2f} ms/material wall; median ratio scipy/fitkit over "
              f"{len(ratios[cfg])} rounds = {np.median(ratios[cfg]):.1f}x wall, {np.median(cpu_ratios[cfg]):.1f}x CPU "
              f"(min {np.min(ratios[cfg]):.1f}x, max {np.max(ratios[cfg]):.1f}x); iterations median "
              f"{np.median(it):.0f}, max {it.max()}")
        print(f"[{cfg[0]}, scales={cfg[1]}] converged {int(ok.sum())}/{args.B}; median loss fitkit "
              f"{np.median(lk):.4g}, scipy {np.median(costs):.4g}; median ratio fitkit/scipy "
              f"{np.median(lk / costs):.6f}, max {np.max(lk / costs):.6f}; fitkit ≤ scipy·(1+1e-6) on "
              f"{np.mean(lk <= costs * (1 + 1e-6)) * 100:.1f}%", flush=True)
    warm = _batch(wi[: args.chunk], wo[: args.chunk], v[: args.chunk])
    for solver, scales in configs:
        t_free, t_diag, t_all = split(warm, args.chunk, solver, scales)
        print(f"[{solver}, scales={scales}] where a material's time goes (one chunk of {args.chunk}, best of 20): "
              f"free phase {t_free * 1e3:.3f} ms, diagnostics {t_diag * 1e3:.3f} ms, the rest of the call "
              f"{(t_all - t_free - t_diag) * 1e3:.3f} ms; fit_batch {t_all * 1e3:.3f} ms/material", flush=True)
    wi1, wo1, v1 = problems(np.random.default_rng(1), 1, args.single_N)
    s = fitkit.Samples(wi1[0], wo1[0], v1[0][..., : args.channels])
    t = time.perf_counter()
    r = fitkit.fit("lambert+blinn", s)
    t1 = time.perf_counter() - t
    t = time.perf_counter()
    r = fitkit.fit("lambert+blinn", s)
    t2 = time.perf_counter() - t
    print(f"single fit N={args.single_N}: first {t1:.2f} s (incl. compile / cache load), warm {t2:.3f} s; {r}")


if __name__ == "__main__":
    main()
