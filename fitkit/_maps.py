"""The parameter maps of the lobe families: unconstrained raws to constrained shape parameters and back.

Each map makes its constraint hold by construction (no clipping, no penalty): log-logistic ranges for
exponents and roughness, a logistic in log(1 − u0) for polynomial cutoffs, softmax weights for Bernstein
coefficients (non-negative, or non-decreasing through their increments), and the Bernstein basis with its
closed-form albedo and NDF moments used by the exact coefficient solve (``fitkit._fit._linear``). The
families (``fitkit._families``) compose them.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from ._lobes._polynomial import poly_ndf_normalization, poly_normal_albedo

CUTOFF_MAX = 0.9999
# The cutoff is mapped on log(1 − u0): 1 − u0 = (1 − CUTOFF_MAX)^σ(θ), so that sharp lobes (1 − u0 ~ 1/n) get
# the same resolution as wide ones, like the log-range exponents (a linear σ map squeezes every exponent above
# ~10³ into the last per mille of the logistic and stalls there).
LOG_GAP = math.log(1.0 - CUTOFF_MAX)
LOG_EPS = math.log(1e3)  # poly lobes: the cutoff keeps the lobe down to 1e-3 of its peak
def logit(p):
    return jnp.log(p) - jnp.log1p(-p)


def log_range(raw, lo, hi):
    """exp(log lo + (log hi − log lo)·σ(raw)) ∈ (lo, hi)."""
    return jnp.exp(math.log(lo) + (math.log(hi) - math.log(lo)) * jax.nn.sigmoid(raw))


def inv_log_range(value, lo, hi, dtype):
    s = (jnp.log(jnp.clip(value, lo, hi)) - math.log(lo)) / (math.log(hi) - math.log(lo))
    return logit(jnp.clip(s, 1e-4, 1 - 1e-4)).astype(dtype)


def cutoff_from_raw(raw):
    """u0 = 1 − (1 − CUTOFF_MAX)^σ(raw) ∈ (0, CUTOFF_MAX): uniform in log(1 − u0)."""
    return -jnp.expm1(LOG_GAP * jax.nn.sigmoid(raw))


def raw_from_cutoff(u0, dtype):
    return logit(jnp.clip(jnp.log1p(-u0) / LOG_GAP, 1e-4, 1 - 1e-4)).astype(dtype)


def cutoff_for_exponent(n):
    """The cutoff where (N·H)ⁿ falls to 1e-3 of its peak, kept inside the cutoff's range."""
    return jnp.clip(1.0 - LOG_EPS / n, 0.0, CUTOFF_MAX * (1 - 1e-3))


def bernstein_to_power(degree: int) -> np.ndarray:
    """Matrix M with power coefficients c = M @ b of Σₖ bₖ C(K,k) sᵏ (1−s)^{K−k}."""
    K = degree
    M = np.zeros((K + 1, K + 1))
    for k in range(K + 1):
        for j in range(k, K + 1):
            M[j, k] = math.comb(K, k) * math.comb(K - k, j - k) * (-1.0) ** (j - k)
    return M


def softmax_last_fixed(raw):
    """softmax(raw₀ … raw_{K−1}, 0): K + 1 non-negative weights summing to one."""
    full = jnp.concatenate([raw, jnp.zeros((1,), raw.dtype)])
    return jax.nn.softmax(full)


def monotone_bernstein(raw):
    """Non-decreasing Bernstein coefficients bₖ = Σ_{j≤k} wⱼ, w = softmax(raw, 0), so b_K = 1.

    Non-decreasing Bernstein coefficients make p(s) non-decreasing on [0, 1] (its derivative
    has the Bernstein coefficients K(b_{k+1} − bₖ) ≥ 0; Farouki 2012), and a lobe that does not
    decrease with N·H is a positive mixture of the steps 1[u ≥ c], each of which has its maximum
    directional albedo at normal incidence (tests/test_albedo.py::test_step_lobes_peak_at_normal).
    So the closed-form normal albedo bounds the albedo at every incidence, which the energy
    constraint relies on. A free non-negative polynomial does not have that property (a
    counterexample 3.6 % above its normal albedo was found by tests/test_properties.py).
    """
    return jnp.cumsum(softmax_last_fixed(raw))


def raw_from_weights(weights, floor: float = 1e-6):
    """Raw softmax parameters (K,) of K + 1 non-negative weights (any scale), the smallest lifted to
    ``floor`` × their sum so that none starts where the softmax has no gradient."""
    w = jnp.asarray(weights)
    total = jnp.maximum(jnp.sum(w), jnp.finfo(w.dtype).tiny)
    w = jnp.maximum(w / total, floor)
    return jnp.log(w[:-1]) - jnp.log(w[-1])


def exp_bernstein(L, degree, dtype):
    """Bernstein coefficients of exp(L (s − 1)): exp(L s) = (1 − s + s e^{L/K})^K, so bₖ ∝ e^{L k/K}."""
    k = jnp.arange(degree + 1, dtype=dtype)
    return jnp.exp(L * (k / degree - 1.0))


def bernstein_rows(K, s):
    """(K + 1, N): Bₖ^K(s) for every sample (s clipped to [0, 1] by the caller's mask)."""
    binom = np.array([math.comb(K, j) for j in range(K + 1)], dtype=np.float64)
    s = jnp.clip(s, 0.0, 1.0)
    # sᵏ (1 − s)^{K−k} as integer powers (exact at s = 0 and 1)
    pw = jnp.stack([s**j for j in range(K + 1)])
    qw = jnp.stack([(1.0 - s) ** (K - j) for j in range(K + 1)])
    return jnp.asarray(binom, s.dtype)[:, None] * pw * qw


def albedo_moments(K, u0):
    """(K + 1,): the closed-form normal albedo of each Bernstein basis polynomial at cutoff u0."""
    M = jnp.asarray(bernstein_to_power(K), jnp.result_type(u0))
    return jax.vmap(lambda col: poly_normal_albedo(col, u0))(M.T)


def ndf_moments(K, u0):
    """(K + 1,): 2π ∫ Bₖ(s(u)) u du, the projected area of each Bernstein basis polynomial as an NDF."""
    M = jnp.asarray(bernstein_to_power(K), jnp.result_type(u0))
    return jax.vmap(lambda col: poly_ndf_normalization(col, u0))(M.T)
