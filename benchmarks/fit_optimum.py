"""Fits at their optimum under the energy constraint: the long version of tests/test_fit_optimum.py.

    python benchmarks/fit_optimum.py                       # all studies
    python benchmarks/fit_optimum.py --study strict --truths 34
    python benchmarks/fit_optimum.py --write docs/fit_optimum.md

Studies:

- ``strict``: random glossy truths (Lambert + GGX(α)·Schlick(F0), α log-uniform in [0.01, 0.5],
  F0 uniform in [0.02, 0.9], every other one without diffuse; 1500 samples, half within 2α of the
  mirror direction, 2 % noise), the data_synth presets and the Cornell files (``../shared``): for
  every spec of the default ladder, the free fit (``energy="none"``) and the strict fit
  (``energy="strict"``, cosine loss). Where the free fit conserves energy (dense max albedo ≤ 1) the
  strict loss must equal it within 1e-6 relative; elsewhere the strict fit is on the bound
  (``constraint_active``). Counts and the worst relative gaps are reported.
- ``polynomial``: GGX truths (α 0.1–0.5, F0 0.02–0.08, height-correlated Smith) fitted by
  ``lambert+ndfpoly4:fresnel`` and ``lambert+ndfpoly4:fresnel+ndfpoly2:fresnel``, Blinn–Phong truths
  (n = 140, 850) by ``lambert+poly4``: the relative RMSE on held-out directions (a second draw of the
  same geometry) against the noise-free truth. ``lambert+ndfpoly8:fresnel`` shows what degree buys.
- ``basins``: the two-lobe polynomial spec on the GGX α = 0.1 truth from the six best of 296 starts
  (a dense grid over both cutoffs and f0): whether its held-out error is a local minimum or the spec's.
"""

from __future__ import annotations

import argparse
import math
import pathlib
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import data_synth as ds  # noqa: E402
import fitkit  # noqa: E402
import fitkit.io  # noqa: E402
from fitkit._fit._core import _projected_data, projected_parts  # noqa: E402
from fitkit._fit._data import prepare  # noqa: E402
from fitkit._fit._options import fit_options  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[1]
CORNELL = ROOT.parent / "shared" / "data" / "cornell"


def glossy_geometry(rng, n, alpha):
    """Half the pairs uniform over the hemisphere, half with the halfway vector within ~2α of the normal."""
    def unif(k):
        z = rng.uniform(0.02, 1, k)
        phi = rng.uniform(0, 2 * np.pi, k)
        r = np.sqrt(1 - z * z)
        return np.stack([r * np.cos(phi), r * np.sin(phi), z], -1)

    m = n // 2
    wi1, wo1 = unif(m), unif(m)
    wi2 = unif(4 * (n - m))
    th = np.abs(rng.normal(0, 2 * alpha, wi2.shape[0]))
    ph = rng.uniform(0, 2 * np.pi, wi2.shape[0])
    h = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], -1)
    wo2 = 2 * np.sum(wi2 * h, -1, keepdims=True) * h - wi2
    ok = np.flatnonzero(wo2[:, 2] > 0.02)[: n - m]
    return np.concatenate([wi1, wi2[ok]]), np.concatenate([wo1, wo2[ok]])


def glossy_truth(rng, diffuse):
    alpha = float(np.exp(rng.uniform(np.log(0.01), np.log(0.5))))
    f0 = float(rng.uniform(0.02, 0.9))
    kd = rng.uniform(0.0, 0.5, 3) if diffuse else np.zeros(3)
    ks = rng.uniform(0.3, 1.0) * np.ones(3)
    return fitkit.Model([fitkit.Lambert(), fitkit.SchlickFresnel(fitkit.GGX(alpha), f0)], np.stack([kd, ks])), alpha


def noisy(model, wi, wo, rng, sigma=0.02):
    v = np.asarray(model(jnp.asarray(wi), jnp.asarray(wo)))
    return fitkit.Samples(wi, wo, v * (1 + sigma * rng.standard_normal(v.shape)), channels=("r", "g", "b"),
                          negative="keep")


def held_out(model, truth, wi, wo):
    f = np.asarray(model(jnp.asarray(wi), jnp.asarray(wo)))
    y = np.asarray(truth(jnp.asarray(wi), jnp.asarray(wo)))
    c2 = wi[:, 2:3] ** 2
    return float(np.sqrt(np.sum(c2 * (f - y) ** 2) / np.sum(c2 * y**2)))


def strict_stationarity(spec_text, s, r, n_search=200, step=0.02):
    """Is the strict fit ``r`` a stationary point of its strict objective, with nothing lower around it?

    The objective is the strict phase's own (fitkit/_fit/_core.py: shapes θ, the scales projected under the
    budget, each lobe over its albedo bound), so the check needs a projected fit with shapes; ``None``
    otherwise. Returns (max |∂/∂θ| / max(loss, 1), the largest relative drop below ``r.loss`` of ``n_search``
    random points θ + N(0, step²), the relative gap between the objective at θ and ``r.loss``).
    """
    spec = fitkit.parse_spec(spec_text)
    opts = fit_options("fit_optimum", None, {"loss": "cosine"})
    if spec.n_shape == 0 or not opts.projected(spec):
        return None
    pdata = _projected_data(spec, opts, prepare(s.wi, s.wo, s.values, s.weights, jnp.float64))

    def objective(theta):
        return 0.5 * jnp.sum(projected_parts(spec, opts, theta, pdata, strict=True)[1] ** 2)

    theta = jnp.asarray(r.params[: spec.n_shape])
    at = float(objective(theta))
    grad = np.asarray(jax.jit(jax.grad(objective))(theta))
    around = np.asarray(theta) + np.random.default_rng(0).normal(size=(n_search, spec.n_shape)) * step
    lowest = float(np.nanmin(np.asarray(jax.jit(jax.vmap(objective))(jnp.asarray(around)))))
    return (float(np.max(np.abs(grad))) / max(r.loss, 1.0), max(0.0, (r.loss - lowest) / r.loss),
            abs(at - r.loss) / max(r.loss, 1e-300))


def study_strict(n_truths, specs, out):
    rng = np.random.default_rng(14)
    cases = []
    for k in range(n_truths):
        truth, alpha = glossy_truth(rng, diffuse=k % 2 == 0)
        wi, wo = glossy_geometry(rng, 1500, alpha)
        cases.append((f"glossy {k} (α {alpha:.3f})", noisy(truth, wi, wo, rng)))
    for preset in ds.PRESETS:
        cases.append((f"preset {preset}", ds.synthesize(preset, "merl:step_h=6,step_d=12,step_phi=24",
                                                        noise="mult:sigma=0.02", seed=1)))
    if (CORNELL / "cayman.brdf").is_file():
        for path in sorted(CORNELL.glob("*.brdf")):
            cases.append((f"cornell {path.stem}", fitkit.io.read(path, rgb=True)))
    rows = []
    t0 = time.perf_counter()
    for spec in specs:
        feasible = equal = active = stuck = checked = stationary = 0
        worst = 0.0
        worst_grad = worst_drop = 0.0
        for name, s in cases:
            free = fitkit.fit(spec, s, loss="cosine", energy="none", throw=False)
            strict = fitkit.fit(spec, s, loss="cosine", throw=False)
            dense = np.asarray(fitkit.max_albedo(free.model).value)
            strict_dense = np.asarray(fitkit.max_albedo(strict.model).value)
            if np.any(strict_dense > 1 + 1e-6):
                print(f"  ENERGY {spec} {name}: strict max albedo {strict_dense}", flush=True)
            if np.all(dense <= 1.0):
                feasible += 1
                gap = abs(strict.loss - free.loss) / max(free.loss, 1e-300)
                worst = max(worst, gap)
                equal += gap <= 1e-6
                if gap > 1e-6:
                    print(f"  GAP {spec} {name}: strict {strict.loss:.6g} free {free.loss:.6g}", flush=True)
            else:
                active += strict.constraint_active
                stuck += strict.rel_rmse > 0.9 and free.rel_rmse < 0.5
                check = strict_stationarity(spec, s, strict)
                if check is not None:
                    grad, drop, mismatch = check
                    checked += 1
                    ok = grad <= 1e-3 and drop <= 1e-6 and mismatch <= 1e-9
                    stationary += ok
                    worst_grad, worst_drop = max(worst_grad, grad), max(worst_drop, drop)
                    if not ok:
                        print(f"  NOT STATIONARY {spec} {name}: loss {strict.loss:.6g}, gradient {grad:.2e}, "
                              f"search drop {drop:.2e}, objective mismatch {mismatch:.1e}", flush=True)
        station = f"{stationary} of {checked}" if checked else "—"
        rows.append((spec, len(cases), feasible, equal, worst, len(cases) - feasible, active, stuck, station,
                     worst_grad, worst_drop))
        print(f"{spec}: {len(cases)} cases, free feasible {feasible}, strict = free {equal}, worst gap {worst:.2e}; "
              f"infeasible {len(cases) - feasible}, on the bound {active}, explaining nothing {stuck}, "
              f"stationary {station} (worst gradient {worst_grad:.1e}, search drop {worst_drop:.1e}) "
              f"({time.perf_counter() - t0:.0f} s)", flush=True)
    out.append(f"### Strict = free where feasible ({len(rows[0:1]) and rows[0][1]} cases per spec: {n_truths} glossy "
               "truths, the data_synth presets, the Cornell files)\n")
    out.append("| spec | cases | free fit feasible | strict loss = free (1e-6) | worst relative gap | infeasible | "
               "strict on the bound | strict rel-RMSE > 0.9 where free < 0.5 | strict stationary (infeasible) | "
               "worst gradient | worst search drop |")
    out.append("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for spec, n, feas, eq, worst, inf, act, stk, station, wg, wd in rows:
        grads = f"{wg:.1e} | {wd:.1e}" if station != "—" else "— | —"  # nothing checked: no figure
        out.append(f"| `{spec}` | {n} | {feas} | {eq} | {worst:.1e} | {inf} | {act} | {stk} | {station} | {grads} |")
    out.append("")


def study_polynomial(out):
    ggx = [(0.1, 0.04, (0.3, 0.2, 0.1)), (0.2, 0.02, (0.1, 0.1, 0.1)), (0.3, 0.08, (0.2, 0.3, 0.4)),
           (0.5, 0.02, (0.5, 0.4, 0.3))]
    rows = []
    for alpha, f0, kd in ggx:
        rng = np.random.default_rng(int(alpha * 100))
        truth = fitkit.Model([fitkit.Lambert(), fitkit.SchlickFresnel(fitkit.GGX(alpha), f0)], np.stack([kd, [1, 1, 1]]))
        wi, wo = glossy_geometry(rng, 1500, alpha)
        wit, wot = glossy_geometry(rng, 1500, alpha)
        s = noisy(truth, wi, wo, rng)
        for spec in ("lambert+ndfpoly4:fresnel", "lambert+ndfpoly4:fresnel+ndfpoly2:fresnel", "lambert+ndfpoly8:fresnel",
                     "lambert+ggx:fresnel"):
            t = time.perf_counter()
            r = fitkit.fit(spec, s, loss="cosine", throw=False)
            rows.append((f"GGX α {alpha}, F0 {f0}", spec, r.result_name, r.rel_rmse, held_out(r.model, truth, wit, wot),
                         time.perf_counter() - t))
            print(*rows[-1], flush=True)
    for n in (140.0, 850.0):
        rng = np.random.default_rng(int(n))
        lobe = fitkit.BlinnPhong(n)
        truth = fitkit.Model([fitkit.Lambert(), lobe], np.stack([[0.3, 0.2, 0.1], np.full(3, 0.05 / float(lobe.normal_albedo()))]))
        a = 1 / math.sqrt(n)
        wi, wo = glossy_geometry(rng, 1500, a)
        wit, wot = glossy_geometry(rng, 1500, a)
        s = noisy(truth, wi, wo, rng)
        for spec in ("lambert+poly4", "lambert+blinn"):
            t = time.perf_counter()
            r = fitkit.fit(spec, s, loss="cosine", throw=False)
            rows.append((f"Blinn n {n:g}", spec, r.result_name, r.rel_rmse, held_out(r.model, truth, wit, wot),
                         time.perf_counter() - t))
            print(*rows[-1], flush=True)
    out.append("### Polynomial lobes on GGX and Blinn–Phong truths (held-out directions, noise-free truth)\n")
    out.append("| truth | spec | result | training rel-RMSE | held-out rel-RMSE | seconds |")
    out.append("| --- | --- | --- | ---: | ---: | ---: |")
    for truth, spec, res, tr, ho, sec in rows:
        out.append(f"| {truth} | `{spec}` | {res} | {tr:.4f} | {ho:.4f} | {sec:.1f} |")
    out.append("")


def study_basins(out, spec="lambert+ndfpoly4:fresnel+ndfpoly2:fresnel", alpha=0.1, f0=0.04, kd=(0.3, 0.2, 0.1)):
    """Is the two-lobe polynomial fit of a GGX α = 0.1 truth a poor local minimum? A dense grid of starts
    (both cutoffs, the first f0; every linear parameter solved exactly at each), then the local solve from
    the six best: where they all end at one loss, that is the spec's optimum on these data."""
    import itertools

    from fitkit._fit._core import local_solve
    from fitkit._fit._scan import scan
    from fitkit._fit._data import prepare
    from fitkit._fit._options import FitOptions
    from fitkit._params import lobes_and_scales
    from fitkit._fit._starts import shapes_from_exponents

    rng = np.random.default_rng(int(alpha * 100))  # the polynomial study's draw of this truth
    truth = fitkit.Model([fitkit.Lambert(), fitkit.SchlickFresnel(fitkit.GGX(alpha), f0)], np.stack([kd, [1, 1, 1]]))
    wi, wo = glossy_geometry(rng, 1500, alpha)
    wit, wot = glossy_geometry(rng, 1500, alpha)
    s = noisy(truth, wi, wo, rng)
    parsed = fitkit.parse_spec(spec)
    opts = FitOptions(loss="cosine")
    data = prepare(s.wi, s.wo, s.values, s.weights, jnp.float64)
    rows = [shapes_from_exponents(parsed, jnp.asarray([a, b]), jnp.asarray([fa, f0]), jnp.float64)
            for a, b in itertools.product(np.geomspace(30, 5000, 14), np.geomspace(2, 800, 14)) if a >= 1.5 * b
            for fa in (f0, 0.2)]
    thetas, ts, objs = jax.jit(lambda c: scan(parsed, opts, data, c))(jnp.stack(rows))
    order = np.argsort(np.asarray(objs))[:6]
    solve = jax.jit(lambda th, t: local_solve(parsed, opts, data, th, t))
    y = np.asarray(s.values)
    f_truth = np.asarray(truth(jnp.asarray(wi), jnp.asarray(wo)))
    floor = 0.5 * float(np.sum(wi[:, 2:3] ** 2 * (f_truth - y) ** 2))
    out.append(f"### Basins: `{spec}` on the GGX α {alpha} truth, {len(rows)} starts\n")
    out.append(f"The truth's own loss on the training samples (the noise floor): {floor:.2f}.\n")
    out.append("| start (scan objective) | local-solve loss | held-out rel-RMSE |")
    out.append("| ---: | ---: | ---: |")
    for i in order:
        raw, loss, _, _, _ = solve(thetas[i], ts[i])
        lobes, _, _, w = lobes_and_scales(parsed, raw, 3)
        out.append(f"| {float(objs[i]):.2f} | {float(loss):.4f} | {held_out(fitkit.Model(lobes, w), truth, wit, wot):.4f} |")
        print(out[-1], flush=True)
    out.append("")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--study", choices=("all", "strict", "polynomial", "basins"), default="all")
    ap.add_argument("--truths", type=int, default=34)
    ap.add_argument("--specs", default=",".join(fitkit.DEFAULT_LADDER))
    ap.add_argument("--write", default=None)
    args = ap.parse_args(argv)
    fitkit.enable_compilation_cache()
    out = [f"Command: `python benchmarks/fit_optimum.py {' '.join(sys.argv[1:])}`\n"]
    if args.study in ("all", "strict"):
        study_strict(args.truths, args.specs.split(","), out)
    if args.study in ("all", "polynomial"):
        study_polynomial(out)
    if args.study in ("all", "basins"):
        study_basins(out)
    text = "\n".join(out)
    print(text)
    if args.write:
        pathlib.Path(args.write).write_text(text + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
