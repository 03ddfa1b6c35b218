"""Smith's Λ of a polynomial NDF (``fitkit._lobes.poly_ndf.back_facing_area``) and the fits that use it, against
the previous formulation of the same integral run in the same invocation.

    python benchmarks/bench_smith_lambda.py [--reps 5] [--file ../shared/data/cornell/garnet_red.brdf]

The baseline is the formulation fitkit had before (kept here, :func:`baseline_back_facing_area`): 24
Gauss–Legendre nodes, arccos(a/b) with selects around it, and JAX's automatic derivatives through every node
(a Jacobian over the NDF's coefficients and cutoff pushes each column's tangent through the node angles'
cosines, sines and arccos). fitkit's: 16 nodes (as accurate, tests/test_masking.py), atan2 without selects,
and a JVP rule that reuses the nodes (linear in the coefficients; Leibniz's rule in the cutoff).

Prints, best of ``--reps`` (warm):
- Λ's quadrature for 1536 directions: the value, and the Jacobian over (coefficients, cutoff);
- a ``lambert+ndfpoly4:fresnel`` (correlated Smith masking, the default) fit of a Cornell file, RGB, with the
  cosine and the log loss: warm seconds, and the first fit with each loss in the process (tracing and compilation included).
  Each variant runs in a child process of its own (the module's function swapped for the baseline's there),
  baseline and fitkit alternating, twice;
each as seconds and the ratio baseline / fitkit, with the largest relative difference of the values and the
fits' losses (the fits reach the same optimum).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from fitkit._lobes import poly_ndf  # noqa: E402
from fitkit._lobes._polynomial import horner  # noqa: E402

_XB, _WB = np.polynomial.legendre.leggauss(24)
_TB, _WTB = 0.5 * (_XB + 1.0), 0.5 * _WB
DEFAULT_FILE = Path(__file__).resolve().parents[2] / "shared" / "data" / "cornell" / "garnet_red.brdf"


def baseline_back_facing_area(coeffs, u0, z, cos_o):
    """The previous formulation (module docstring), same signature as ``poly_ndf.back_facing_area``."""
    del z
    cos_o = jnp.clip(cos_o, 1e-7, 1.0 - 1e-12)
    theta_o = jnp.arccos(cos_o)
    theta_c = jnp.arccos(jnp.clip(u0, 0.0, 1.0))
    lo = 0.5 * math.pi - theta_o
    span = jnp.maximum(theta_c - lo, 0.0)
    lead = (1,) * cos_o.ndim
    t = jnp.asarray(_TB, cos_o.dtype).reshape(lead + (-1,))
    wt = jnp.asarray(_WTB, cos_o.dtype).reshape(lead + (-1,))
    theta_m = lo[..., None] + span[..., None] * t * t
    jac = span[..., None] * 2.0 * t
    cm, sm = jnp.cos(theta_m), jnp.sin(theta_m)
    so = jnp.sqrt(1.0 - cos_o * cos_o)[..., None]
    a = cos_o[..., None] * cm
    b = so * sm
    x = b * b - a * a
    pos = x > 1e-12 * b * b
    bs = jnp.where(pos, b, 1.0)
    as_ = jnp.where(pos, a, 0.0)
    xs = jnp.where(pos, x, 1.0)
    az = jnp.where(pos, 2.0 * (jnp.sqrt(xs) - as_ * jnp.arccos(as_ / bs)), 0.0)
    s = (cm - u0) / (1.0 - u0)
    p = jnp.where(cm >= u0, horner(coeffs, s), 0.0)
    return jnp.sum(wt * jac * p * sm * az, axis=-1)


def _best(fn, reps):
    value = jax.block_until_ready(fn())  # compile
    best = np.inf
    for _ in range(reps):
        t0 = time.perf_counter()
        value = jax.block_until_ready(fn())
        best = min(best, time.perf_counter() - t0)
    return best, value


def _quadrature(reps):
    rng = np.random.default_rng(0)
    cos_o = jnp.asarray(rng.uniform(0.0, 1.0, 1536))
    coeffs, cutoff = jnp.asarray([0.1, 0.5, 1.0, 0.3, 0.2]), jnp.asarray(0.3)
    rows = []
    for name, f in (("baseline", baseline_back_facing_area), ("fitkit", poly_ndf.back_facing_area)):
        value = jax.jit(lambda c, u, q, f=f: f(c, u, 1.0, q))
        jacobian = jax.jit(lambda c, u, q, f=f: jax.jacfwd(lambda c, u: f(c, u, 1.0, q), argnums=(0, 1))(c, u))
        tv, v = _best(lambda: value(coeffs, cutoff, cos_o), reps)
        tj, j = _best(lambda: jacobian(coeffs, cutoff, cos_o), reps)
        rows.append((name, tv, tj, np.asarray(v), [np.asarray(x) for x in j]))
    (_, bv, bj, v0, j0), (_, fv, fj, v1, j1) = rows
    dv = float(np.max(np.abs(v1 - v0)) / np.max(np.abs(v0)))
    dj = max(float(np.max(np.abs(a - b)) / np.max(np.abs(a))) for a, b in zip(j0, j1))
    print(f"Λ quadrature, 1536 directions: value baseline {bv * 1e3:.2f} ms, fitkit {fv * 1e3:.2f} ms "
          f"({bv / fv:.1f}x); Jacobian over 5 coefficients and the cutoff baseline {bj * 1e3:.2f} ms, fitkit "
          f"{fj * 1e3:.2f} ms ({bj / fj:.1f}x); largest relative difference: value {dv:.1e}, Jacobian {dj:.1e}")


def _child(variant, path, reps):
    """One variant's fits in this process: JSON of (first fit s, warm s, loss) per loss."""
    import fitkit
    import fitkit.io

    if variant == "baseline":
        poly_ndf.back_facing_area = baseline_back_facing_area
    samples = fitkit.io.read(path, rgb=True)
    out = {}
    for loss in ("cosine", "log"):
        t0 = time.perf_counter()
        r = fitkit.fit("lambert+ndfpoly4:fresnel", samples, loss=loss, throw=False)
        first = time.perf_counter() - t0
        warm = np.inf
        for _ in range(reps):
            t0 = time.perf_counter()
            r = fitkit.fit("lambert+ndfpoly4:fresnel", samples, loss=loss, throw=False)
            warm = min(warm, time.perf_counter() - t0)
        out[loss] = (first, warm, r.loss)
    print(json.dumps(out))


def _fits(path, reps):
    runs = {"baseline": [], "fitkit": []}
    env = dict(os.environ, JAX_ENABLE_X64="1")
    for _ in range(2):
        for variant in ("baseline", "fitkit"):
            proc = subprocess.run([sys.executable, __file__, "--child", variant, "--file", str(path), "--reps",
                                   str(reps)], capture_output=True, text=True, env=env, check=True)
            runs[variant].append(json.loads(proc.stdout.strip().splitlines()[-1]))
    for loss in ("cosine", "log"):
        first = {v: min(r[loss][0] for r in runs[v]) for v in runs}
        warm = {v: min(r[loss][1] for r in runs[v]) for v in runs}
        losses = {v: runs[v][0][loss][2] for v in runs}
        rel = abs(losses["fitkit"] - losses["baseline"]) / abs(losses["baseline"])
        print(f"lambert+ndfpoly4:fresnel, {loss} loss, {Path(path).name} RGB: warm baseline {warm['baseline']:.2f} s, "
              f"fitkit {warm['fitkit']:.2f} s ({warm['baseline'] / warm['fitkit']:.1f}x); first fit with this loss in the process "
              f"baseline {first['baseline']:.1f} s, fitkit {first['fitkit']:.1f} s "
              f"({first['baseline'] / first['fitkit']:.2f}x); loss {losses['baseline']:.6f} / {losses['fitkit']:.6f} "
              f"(relative difference {rel:.1e})")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--file", default=str(DEFAULT_FILE))
    ap.add_argument("--child", choices=("baseline", "fitkit"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        _child(args.child, args.file, args.reps)
        return 0
    _quadrature(args.reps)
    if not Path(args.file).is_file():
        print(f"{args.file}: not found; the fits are skipped (pass --file)")
        return 0
    _fits(args.file, max(1, args.reps // 2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
