"""Physical checks: non-negativity, reciprocity, energy (white furnace)."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._albedo import max_albedo


class CheckResult(eqx.Module):
    """Outcome of a physical check: ``ok`` plus the worst value found and where."""

    ok: bool = eqx.field(static=True)
    worst: float = eqx.field(static=True)
    detail: str = eqx.field(static=True)

    def __bool__(self) -> bool:
        return self.ok


def random_directions(key, n: int, dtype=jnp.float64):
    """``n`` directions uniformly distributed over the upper hemisphere."""
    k1, k2 = jax.random.split(key)
    z = jax.random.uniform(k1, (n,), dtype=dtype, minval=1e-6, maxval=1.0)
    phi = jax.random.uniform(k2, (n,), dtype=dtype, maxval=2 * jnp.pi)
    r = jnp.sqrt(1.0 - z * z)
    return jnp.stack([r * jnp.cos(phi), r * jnp.sin(phi), z], axis=-1)


def _pairs(n: int, seed: int):
    k1, k2 = jax.random.split(jax.random.PRNGKey(seed))
    return random_directions(k1, n), random_directions(k2, n)


def check_nonnegative(brdf, n: int = 20000, seed: int = 0, tol: float = 0.0) -> CheckResult:
    """f(wi, wo) ≥ −tol on ``n`` random direction pairs (and finite)."""
    wi, wo = _pairs(n, seed)
    v = np.asarray(brdf(wi, wo))
    worst = float(np.nanmin(v)) if np.isfinite(v).any() else float("nan")
    ok = bool(np.all(np.isfinite(v)) and worst >= -tol)
    return CheckResult(ok, worst, f"min f = {worst:.3e} over {n} random pairs")


def check_reciprocity(brdf, n: int = 20000, seed: int = 1, rtol: float = 1e-10) -> CheckResult:
    """|f(wi, wo) − f(wo, wi)| ≤ rtol·max(|f|) on ``n`` random pairs (Helmholtz reciprocity)."""
    wi, wo = _pairs(n, seed)
    a = np.asarray(brdf(wi, wo))
    b = np.asarray(brdf(wo, wi))
    scale = max(float(np.max(np.abs(a))), 1e-300)
    worst = float(np.max(np.abs(a - b))) / scale
    return CheckResult(bool(worst <= rtol), worst, f"max |f(wi,wo) − f(wo,wi)| / max f = {worst:.3e}")


def white_furnace(brdf, limit: float = 1.0, tol: float = 1e-6) -> CheckResult:
    """Energy conservation: the maximum directional albedo over incidence ≤ limit (+tol), per channel."""
    m = max_albedo(brdf)
    worst = float(np.max(np.asarray(m.value)))
    return CheckResult(
        bool(worst <= limit + tol), worst,
        f"max albedo {np.asarray(m.value)} at θi = {np.rad2deg(np.asarray(m.theta_i))}°",
    )
