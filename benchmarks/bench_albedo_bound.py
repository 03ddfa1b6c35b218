"""The energy bound of GGX · Fresnel inside the fit: the table in α against the reduced quadrature it replaced.

    python benchmarks/bench_albedo_bound.py

Both jitted and vmapped over 20 (α, f0) pairs, value and gradient, warm, in the same process; prints the time
per material and the ratio.
"""

import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402

import fitkit  # noqa: E402
from fitkit._fit._albedo_table import table_max_albedo  # noqa: E402
from fitkit._fit._energy import quadrature_max_albedo  # noqa: E402


def quadrature(a, f0):
    return quadrature_max_albedo(fitkit.SchlickFresnel(fitkit.GGX(a), f0), jnp.float64)


def table(a, f0):
    return table_max_albedo(a, f0, "correlated", jnp.float64)


def per_material(fn, a, f0, reps):
    jax.block_until_ready(fn(a, f0))
    t = time.perf_counter()
    for _ in range(reps):
        jax.block_until_ready(fn(a, f0))
    return (time.perf_counter() - t) / reps / a.shape[0]


def main():
    a, f0 = jnp.linspace(0.05, 0.5, 20), jnp.linspace(0.02, 0.9, 20)
    for what, wrap in (("value", lambda f: f), ("value and gradient", lambda f: jax.grad(f, argnums=(0, 1)))):
        q = per_material(jax.jit(jax.vmap(wrap(quadrature))), a, f0, 10)
        t = per_material(jax.jit(jax.vmap(wrap(table))), a, f0, 200)
        print(f"{what}: reduced quadrature {q * 1e3:.3f} ms, table {t * 1e3:.4f} ms per material -> {q / t:.0f}x")


if __name__ == "__main__":
    main()
