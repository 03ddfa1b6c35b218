"""The Jacobians the fit's solvers use, through the solver's own linearisation, against central differences.

    python benchmarks/jacobian_check.py                         # every default-ladder spec, cosine loss
    python benchmarks/jacobian_check.py --specs lambert+ndfpoly4:fresnel --losses cosine,cbrt --points 10

A wrong derivative on the fitting path does not raise: the Levenberg–Marquardt solve rejects steps until its
damping is huge and stops "successful" away from the optimum. The albedo table's maximum taken as ``max()``
did this to every strict Fresnel GGX fit (tests/test_albedo_table.py); with it put back, this script finds 12
bad columns of 100 on ``lambert+ggx:fresnel`` (the strict and the joint strict residuals), and none with the
table's argmax. For each spec and loss, on one synthetic campaign (Lambert + GGX(0.2)·Schlick(0.04), max albedo
1.1–1.3 per channel: beyond the budget; 600 samples), it builds each residual a solver of the fit differentiates:

- ``free``: the reduced residual of the free phase's local solve (``_core.solve_reduced``: the nonlinear shapes
  only, the polynomial coefficients solved exactly inside, the scales projected), for projectable losses;
- ``strict``: the strict phase's projected residual (every shape, the scales projected under the budget, each
  lobe over its albedo bound: ``_core.projected_parts(strict=True)``);
- ``joint``: the joint residual (shapes and scale raws; the cube-root and log losses, the polish of
  Smith-masked polynomial NDFs), free and in the strict phase's budget layout (``joint strict``);

and at the free fit's solution and ``--points`` random points around it compares the Jacobian of
``_lm.linearisation`` (the Levenberg–Marquardt loop's ``jacfwd``), jitted, with central differences of the
jitted residual. A column is "bad" when it differs by more than 1e-4·(1 + max |difference quotient|) at both
steps h = 1e-5 and 1e-6 (a kink of the loss between x ± h, a sample crossing a polynomial cutoff, moves one
step's quotient, not both). Not a timed test; the fit's own programs compile the same functions inside larger
ones, which this does not reproduce: ``fit_optimum.py``'s stationarity check judges the fits themselves.
"""

from __future__ import annotations

import argparse
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import data_synth as ds  # noqa: E402
import fitkit  # noqa: E402
from fitkit._fit._core import (  # noqa: E402
    COLD_ROUNDS,
    _coefficient_positions,
    _projected_data,
    projected_parts,
)
from fitkit._fit._data import prepare  # noqa: E402
from fitkit._fit._linear import solve_linear  # noqa: E402
from fitkit._fit._lm import linearisation  # noqa: E402
from fitkit._fit._losses import get_robust  # noqa: E402
from fitkit._fit._options import fit_options  # noqa: E402
from fitkit._fit._scan import LinearLayout, loss_residual, model_values, scale_bounds  # noqa: E402
from fitkit._params import budget_raw, lobes_and_scales  # noqa: E402


def campaign(seed=1):
    truth = fitkit.Model([fitkit.Lambert(), fitkit.SchlickFresnel(fitkit.GGX(0.2), 0.04)],
                         np.array([[0.5, 0.4, 0.3], [3.0, 3.0, 3.0]]), channels=("r", "g", "b"))
    return ds.synthesize(truth, "cosine:n=600", noise="mult:0.01", seed=seed)


def residuals(spec, opts, data, result):
    """name -> (residual function of x, x at the fit's solution) for every residual a solver differentiates."""
    out = {}
    k = spec.n_shape
    C = data.y.shape[-1]
    theta = jnp.asarray(result.params[:k])
    if opts.projectable and k:
        pdata = _projected_data(spec, opts, data)
        nonlinear, coefficient = _coefficient_positions(spec)
        if not coefficient:
            out["free"] = (lambda q: projected_parts(spec, opts, q, pdata)[1], theta)
        elif nonlinear:
            idx = jnp.asarray(nonlinear, jnp.int32)

            def free(q):
                th = theta.at[idx].set(q)
                layout = LinearLayout(spec, th, data, pdata.geometry)
                coeffs, _, _ = solve_linear(layout, data.y.T, pdata.weights, None, iterations=COLD_ROUNDS)
                solved = layout.theta_with(coeffs).at[idx].set(q)
                return projected_parts(spec, opts, solved, pdata)[1]

            out["free"] = (free, theta[idx])
        out["strict"] = (lambda q: projected_parts(spec, opts, q, pdata, strict=True)[1], theta)
    ratio = get_robust(opts.robust)
    scale = jnp.asarray(1.0, data.y.dtype)  # the robust scale (unused without robust weights)
    raw = jnp.asarray(result.params)
    out["joint"] = (lambda q: loss_residual(opts, model_values(spec, q, data, C, False), data, ratio,
                                            scale).reshape(-1), raw)
    lobes, naturals, norm, weights = lobes_and_scales(spec, raw, C)
    A = scale_bounds(spec, naturals, lobes, data.y.dtype, True)
    t = weights * A[:, None]  # the free solution scaled into the budget, as the strict phase starts
    t = t * jnp.minimum(1.0, 0.999 / jnp.maximum(jnp.sum(t, axis=0, keepdims=True), 1e-300))
    raw_strict = jnp.concatenate([theta, budget_raw(t).reshape(-1)])
    out["joint strict"] = (lambda q: loss_residual(opts, model_values(spec, q, data, C, True), data, ratio,
                                                   scale).reshape(-1), raw_strict)
    return out


def check(fn, x0, points, rng, step=0.05):
    """(bad columns, columns checked, worst relative difference) over x0 and ``points`` random points near it."""
    linearise, _, _ = linearisation(lambda q, _: fn(q), jnp.asarray(x0), None, False)
    jac = jax.jit(lambda x: linearise(x)[1])  # the Levenberg–Marquardt loop's own linearisation
    f = jax.jit(fn)
    bad = checked = 0
    worst = 0.0
    xs = [np.asarray(x0)] + [np.asarray(x0) + step * rng.standard_normal(np.shape(x0)) for _ in range(points)]
    for x in xs:
        x = jnp.asarray(x)
        J = np.asarray(jac(x))
        if not np.all(np.isfinite(J)):
            bad += J.shape[1]
            checked += J.shape[1]
            continue
        for j in range(J.shape[1]):
            errs = []
            for h in (1e-5, 1e-6):
                e = jnp.zeros_like(x).at[j].set(h * max(1.0, abs(float(x[j]))))
                fd = (np.asarray(f(x + e)) - np.asarray(f(x - e))) / (2 * float(e[j]))
                errs.append(float(np.max(np.abs(J[:, j] - fd))) / (1.0 + float(np.max(np.abs(fd)))))
            err = min(errs)
            worst = max(worst, err)
            checked += 1
            bad += err > 1e-4
    return bad, checked, worst


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--specs", default=",".join(fitkit.DEFAULT_LADDER))
    ap.add_argument("--losses", default="cosine")
    ap.add_argument("--points", type=int, default=5)
    args = ap.parse_args(argv)
    fitkit.enable_compilation_cache()
    s = campaign()
    data = prepare(s.wi, s.wo, s.values, s.weights, jnp.float64)
    rng = np.random.default_rng(0)
    rows = []
    t0 = time.perf_counter()
    for loss in args.losses.split(","):
        for text in args.specs.split(","):
            spec = fitkit.parse_spec(text)
            opts = fit_options("jacobian_check", None, {"loss": loss})
            r = fitkit.fit(text, s, loss=loss, energy="none", throw=False)
            for name, (fn, x0) in residuals(spec, opts, data, r).items():
                bad, n, worst = check(fn, x0, args.points, rng)
                rows.append((text, loss, name, bad, n, worst))
                print(f"{text:32s} {loss:7s} {name:13s} bad {bad:3d} of {n:4d} columns, worst {worst:.1e} "
                      f"({time.perf_counter() - t0:.0f} s)", flush=True)
    print(f"\n{sum(r[3] for r in rows)} bad columns of {sum(r[4] for r in rows)} "
          f"({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
