"""Residual forms ("losses") and robust weights, selected by name.

Each loss maps model values f, data y (N, C), cos θi (N,) and a per-channel offset
δ = 1e-3 · mean(y) to a residual; the fit minimises ½ Σ w r² (w the sample weights).

- ``"l2"``: r = f − y.
- ``"cosine"``: r = (f − y) cos θi, the cosine-weighted metric of Ngan et al. (2005, §5,
  "we weight the BRDF by cos θi").
- ``"cbrt"``: r = (f + δ)^{1/3} − (y + δ)^{1/3}, the cube-root compression of Löw et al.
  (2012) that keeps the peak from swamping the tails; δ keeps the slope finite at 0.
- ``"log"``: r = log(1 + f) − log(1 + y) (Löw et al. 2012, the "log" metric).
- ``"relative"``: r = (f − y) / (y + δ).

Robust weighting (``robust="huber"|"cauchy"``) rescales each residual as
r̃ = r √(ρ(z)/z), z = (r/s)², so that ½ Σ r̃² = ½ s² Σ ρ(z), the form used by
``scipy.optimize.least_squares(loss=...)`` (Triggs et al. 2000, §4.3): Huber
ρ(z) = z (z ≤ 1), 2√z − 1 (z > 1); Cauchy ρ(z) = log(1 + z). The scale s is
``robust_scale`` or, by default, 1.4826 · median |r| at the initial guess (the MAD).
"""

from __future__ import annotations

import jax.numpy as jnp

from .._validate import validate_method


def residual_l2(f, y, cos_i, delta):
    return f - y


def residual_cosine_Ngan2005(f, y, cos_i, delta):
    return (f - y) * cos_i[..., None]


def residual_cbrt_Low2012(f, y, cos_i, delta):
    return jnp.cbrt(jnp.maximum(f, 0.0) + delta[None]) - jnp.cbrt(jnp.maximum(y, 0.0) + delta[None])


def residual_log_Low2012(f, y, cos_i, delta):
    return jnp.log1p(jnp.maximum(f, 0.0)) - jnp.log1p(jnp.maximum(y, 0.0))


def residual_relative(f, y, cos_i, delta):
    return (f - y) / (jnp.abs(y) + delta[None])


LOSS_METHODS = {
    "l2": residual_l2,
    "cosine": residual_cosine_Ngan2005,
    "cbrt": residual_cbrt_Low2012,
    "log": residual_log_Low2012,
    "relative": residual_relative,
}


def _huber_ratio(z):
    big = z > 1.0
    zs = jnp.where(big, z, 1.0)
    return jnp.where(big, (2.0 * jnp.sqrt(zs) - 1.0) / zs, 1.0)


def _cauchy_ratio(z):
    small = z < 1e-6
    zs = jnp.where(small, 1.0, z)
    return jnp.where(small, 1.0 - 0.5 * z, jnp.log1p(zs) / zs)


ROBUST_METHODS = {None: None, "huber": _huber_ratio, "cauchy": _cauchy_ratio}


def get_loss(name, owner: str = "fit"):
    """The residual function of a loss name (dispatcher; lists valid names on error)."""
    validate_method(name, LOSS_METHODS, owner, "loss")
    return LOSS_METHODS[name]


def get_robust(name, owner: str = "fit"):
    """The weight ratio ρ(z)/z of a robust weighting name (None: unweighted)."""
    validate_method(name, ROBUST_METHODS, owner, "robust")
    return ROBUST_METHODS[name]


def robustify(r, ratio, scale):
    """r √(ρ(z)/z), z = (r/s)² (identity when ``ratio`` is None)."""
    if ratio is None:
        return r
    z = (r / scale) ** 2
    return r * jnp.sqrt(ratio(z))
