"""The dense max albedo (``fitkit.max_albedo``) of Smith-masked polynomial NDFs: wi shared by the quadrature's
nodes against wi broadcast to every node.

    python benchmarks/bench_dense_albedo.py [--reps 3]

``fitkit.max_albedo`` evaluates each incidence angle's quadrature with wi of shape (1, 1, 3) against the
outgoing nodes, so what depends on wi alone is computed once per angle: Smith's Λ(wi) of a polynomial NDF is a
16-node integral (``fitkit._lobes.poly_ndf.back_facing_area``). The baseline, in the same process, is the same
quadrature with wi broadcast to every node (the lobe wrapped so that it broadcasts wi before evaluating), which
computes Λ(wi) per node. Prints warm seconds per call (best of ``--reps``), the ratio and both values (equal).
"""

from __future__ import annotations

import argparse
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import fitkit  # noqa: E402
from fitkit._lobes._base import AbstractLobe  # noqa: E402


class Broadcast(AbstractLobe):
    """``lobe`` with wi broadcast to wo's shape before it is evaluated (the baseline)."""

    lobe: AbstractLobe

    def __call__(self, wi, wo):
        wo = jnp.asarray(wo)
        return self.lobe(jnp.broadcast_to(jnp.asarray(wi), wo.shape), wo)

    def _eval(self, wi, wo):  # pragma: no cover - __call__ delegates
        return self.lobe._eval(wi, wo)

    def quadrature_hint(self):
        return self.lobe.quadrature_hint()


def _best(fn, reps):
    jax.block_until_ready(fn())  # compile
    best, value = np.inf, None
    for _ in range(reps):
        t0 = time.perf_counter()
        value = jax.block_until_ready(fn())
        best = min(best, time.perf_counter() - t0)
    return best, np.asarray(value)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=3)
    args = ap.parse_args(argv)
    coeffs, cutoff = (0.1, 0.5, 1.0, 0.3, 0.2), 0.8
    ndf = fitkit.PolyNDF(coeffs, cutoff)  # correlated masking (the default)
    cases = {"PolyNDF lobe (correlated)": ndf, "PolyNDF lobe (smith)": fitkit.PolyNDF(coeffs, cutoff, masking="smith")}
    for name, lobe in cases.items():
        shared, v1 = _best(lambda: fitkit.max_albedo(lobe).value, args.reps)
        broadcast, v0 = _best(lambda: fitkit.max_albedo(Broadcast(lobe)).value, args.reps)
        print(f"{name}: wi shared {shared:.2f} s, wi broadcast {broadcast:.2f} s per call: {broadcast / shared:.2f}x; "
              f"max albedo {float(v1):.12f} vs {float(v0):.12f}")
    # a model: Lambert beside a Fresnel polynomial NDF, three channels (the golden-section refinement runs per
    # channel); the baseline broadcasts wi for the microfacet lobe
    weights = np.array([[0.5, 0.4, 0.3], [0.5, 0.5, 0.5]])
    fresnel = fitkit.SchlickFresnel(ndf, 0.04)
    model = fitkit.Model([fitkit.Lambert(), fresnel], weights)
    baseline = fitkit.Model([fitkit.Lambert(), Broadcast(fresnel)], weights)
    shared, v1 = _best(lambda: fitkit.max_albedo(model).value, args.reps)
    broadcast, v0 = _best(lambda: fitkit.max_albedo(baseline).value, args.reps)
    print(f"Lambert + Fresnel PolyNDF model, 3 channels: wi shared {shared:.2f} s, wi broadcast {broadcast:.2f} s "
          f"per call: {broadcast / shared:.2f}x; max albedo {np.round(v1, 12)} vs {np.round(v0, 12)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
